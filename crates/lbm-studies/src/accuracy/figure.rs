//! The figure: error against wall time, log-log, one panel per case and one
//! curve per configuration (colour = layout, line and marker = device).

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::cases::{Case, Layout};
use super::report::{Fit, curve};
use super::runner::{Config, Device, GpuStatus, Outcome};
use crate::plot;

const PANEL_W: u32 = 760;
const PANEL_H: u32 = 560;
const TITLE_H: u32 = 50;
const LEGEND_H: u32 = 154;

fn colour(l: Layout) -> RGBColor {
    match l {
        Layout::Coarse => RGBColor(31, 119, 180),
        Layout::Fine => RGBColor(44, 160, 44),
        Layout::PatchPopulations => RGBColor(214, 39, 40),
        Layout::PatchMoments => RGBColor(148, 103, 189),
        Layout::PatchTwoWay => RGBColor(255, 127, 14),
        Layout::TwoLevel => RGBColor(23, 190, 207),
    }
}

fn what(case: Case) -> &'static str {
    match case {
        Case::Sphere => "velocity near the sphere, rel. L2 vs uniform fine reference",
        _ => "velocity, rel. L2 vs analytic",
    }
}

/// Draws the figure into an RGB buffer: (width, height, pixels).
pub fn draw(o: &Outcome, fits: &[Fit]) -> Result<(u32, u32, Vec<u8>), String> {
    plot::register_fonts();
    let n = o.cases.len().max(1);
    let cols = n.min(2);
    let rows = n.div_ceil(2);
    // Two panels wide whatever the number of cases, so the legend fits.
    let (w, h) = (2 * PANEL_W, TITLE_H + rows as u32 * PANEL_H + LEGEND_H);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let e = |x: DrawingAreaErrorKind<_>| x.to_string();
        root.fill(&WHITE).map_err(e)?;
        let (top, rest) = root.split_vertically(TITLE_H);
        let (panels, legend) = rest.split_vertically(rows as u32 * PANEL_H);
        let title = TextStyle::from((plot::FONT, 24).into_font().style(FontStyle::Bold))
            .pos(Pos::new(HPos::Center, VPos::Center));
        top.draw_text(
            &format!(
                "Error against wall time{} (log-log; wall times are single measurements)",
                if o.quick { ", --quick" } else { "" }
            ),
            &title,
            (w as i32 / 2, TITLE_H as i32 / 2),
        )
        .map_err(e)?;
        for (area, &case) in panels.split_evenly((rows, cols)).iter().zip(&o.cases) {
            panel(area, o, fits, case).map_err(|x| format!("{} panel: {x}", case.name()))?;
        }
        draw_legend(&legend, o).map_err(e)?;
        root.present().map_err(e)?;
    }
    Ok((w, h, buf))
}

/// Range of positive values with a margin of a factor 1.6, at least a decade wide.
fn log_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v.filter(|x| *x > 0.0 && x.is_finite()).fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    if lo > hi {
        return (1e-3, 1.0);
    }
    let (lo, hi) = (lo / 1.6, hi * 1.6);
    if hi / lo < 10.0 {
        let g = (hi * lo).sqrt();
        return (g / 10f64.sqrt(), g * 10f64.sqrt());
    }
    (lo, hi)
}

/// Axis numbers: plain for seconds, 1e-3 style for errors.
fn plain(v: &f64) -> String {
    if *v >= 1.0 { format!("{v:.0}") } else { format!("{}", (v * 1e6).round() / 1e6) }
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    o: &Outcome,
    fits: &[Fit],
    case: Case,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let rows: Vec<_> = o.rows.iter().filter(|r| r.case == case && r.on_curve()).collect();
    let (x0, x1) = log_range(rows.iter().map(|r| r.wall_s()));
    let (y0, y1) = log_range(rows.iter().map(|r| r.error));
    // Orders of the CPU f64 curves (CPU f32 where f64 has none), under the title.
    let orders: Vec<String> = Layout::ALL
        .iter()
        .filter_map(|&l| {
            let f = |d: Device| fits.iter().find(|f| f.case == case && f.config == Config { layout: l, device: d });
            match f(Device::CpuF64).and_then(|f| f.order) {
                Some(p) => Some(format!("{} {p:.2}", l.short())),
                None => Some(format!("{} {:.2} (f32)", l.short(), f(Device::CpuF32)?.order?)),
            }
        })
        .collect();
    let area = area.margin(8, 8, 12, 16);
    let (head, body) = area.split_vertically(74);
    let bold =
        TextStyle::from((plot::FONT, 20).into_font().style(FontStyle::Bold)).pos(Pos::new(HPos::Center, VPos::Top));
    let small = TextStyle::from((plot::FONT, 15).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
    let mid = head.dim_in_pixel().0 as i32 / 2;
    head.draw_text(&format!("{}: {}", case.name(), what(case)), &bold, (mid, 4)).map_err(e)?;
    // Two lines of orders, so that six layouts fit the panel's width.
    let half = orders.len().div_ceil(2);
    head.draw_text(&format!("fitted order (CPU f64): {}", orders[..half].join(", ")), &small, (mid, 30)).map_err(e)?;
    if half < orders.len() {
        head.draw_text(&orders[half..].join(", "), &small, (mid, 50)).map_err(e)?;
    }
    let mut chart = ChartBuilder::on(&body)
        .x_label_area_size(48)
        .y_label_area_size(78)
        .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
        .map_err(|x| x.to_string())?;
    chart
        .configure_mesh()
        .x_desc("wall seconds (set-up + stepping + evaluation)")
        .y_desc("error")
        .x_labels(8)
        .y_labels(8)
        .x_label_formatter(&plain)
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style((plot::FONT, 15))
        .axis_desc_style((plot::FONT, 16))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(200, 200, 200))
        .draw()
        .map_err(|x| x.to_string())?;
    for device in Device::ALL {
        for layout in Layout::ALL {
            let pts: Vec<(f64, f64)> =
                curve(&o.rows, case, Config { layout, device }).iter().map(|r| (r.wall_s(), r.error)).collect();
            if pts.is_empty() {
                continue;
            }
            let c = colour(layout);
            let line = c.stroke_width(2);
            let ce = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
            match device {
                Device::CpuF32 => {
                    chart.draw_series(LineSeries::new(pts.clone(), line)).map_err(ce)?;
                    chart.draw_series(pts.iter().map(|&p| Circle::new(p, 5, c.filled()))).map_err(ce)?;
                }
                Device::CpuF64 => {
                    chart.draw_series(DashedLineSeries::new(pts.clone(), 9, 6, line)).map_err(ce)?;
                    chart
                        .draw_series(
                            pts.iter()
                                .map(|&p| EmptyElement::at(p) + Rectangle::new([(-5, -5), (5, 5)], c.stroke_width(2))),
                        )
                        .map_err(ce)?;
                }
                Device::GpuF32 => {
                    chart.draw_series(DashedLineSeries::new(pts.clone(), 2, 5, line)).map_err(ce)?;
                    chart.draw_series(pts.iter().map(|&p| TriangleMarker::new(p, 7, c.filled()))).map_err(ce)?;
                }
            }
        }
    }
    Ok(())
}

fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    o: &Outcome,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let text = TextStyle::from((plot::FONT, 17).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    let (y1, y2, y3, y4) = (18, 78, 108, 136);
    let width = area.dim_in_pixel().0 as i32;
    let (mut x, mut y) = (30, y1);
    area.draw_text("colour:", &text, (x, y))?;
    x += 80;
    // The layouts' swatches, wrapped onto a second line where they run out of width.
    for l in Layout::ALL {
        let c = colour(l);
        let (tw, _) = area.estimate_text_size(l.name(), &text)?;
        if x + 36 + tw as i32 > width - 20 {
            (x, y) = (110, y + 30);
        }
        area.draw(&Rectangle::new([(x, y - 8), (x + 28, y + 8)], c.filled()))?;
        area.draw_text(l.name(), &text, (x + 36, y))?;
        x += 36 + tw as i32 + 30;
    }
    let grey = RGBColor(60, 60, 60);
    area.draw_text("line:", &text, (30, y2))?;
    for (i, d) in Device::ALL.into_iter().enumerate() {
        let x = 110 + 170 * i as i32;
        let seg = vec![(x, y2), (x + 50, y2)];
        match d {
            Device::CpuF32 => {
                area.draw(&PathElement::new(seg, grey.stroke_width(2)))?;
                area.draw(&Circle::new((x + 25, y2), 5, grey.filled()))?;
            }
            Device::CpuF64 => {
                area.draw(&PathElement::new(vec![(x, y2), (x + 18, y2)], grey.stroke_width(2)))?;
                area.draw(&PathElement::new(vec![(x + 32, y2), (x + 50, y2)], grey.stroke_width(2)))?;
                area.draw(&Rectangle::new([(x + 20, y2 - 5), (x + 30, y2 + 5)], grey.stroke_width(2)))?;
            }
            Device::GpuF32 => {
                for k in 0..8 {
                    let a = x + 7 * k;
                    area.draw(&PathElement::new(vec![(a, y2), (a + 2, y2)], grey.stroke_width(2)))?;
                }
                area.draw(&TriangleMarker::new((x + 25, y2), 7, grey.filled()))?;
            }
        }
        area.draw_text(d.name(), &text, (x + 60, y2))?;
    }
    let note = match &o.gpu {
        GpuStatus::Used(n) => format!("GPU = {n}: a software Vulkan on the same 2 CPU cores, not a GPU"),
        GpuStatus::Skipped => "GPU configurations not run (not asked for)".to_string(),
        GpuStatus::Unavailable(_) => "GPU configurations not run: no adapter".to_string(),
    };
    area.draw_text(&note, &text, (30, y3))?;
    area.draw_text(
        &format!(
            "x: wall time of one run (single measurement, {}); points: resolutions; the sphere's reference run is \
             not a point",
            o.cpu
        ),
        &text,
        (30, y4),
    )?;
    Ok(())
}
