//! `img/stability.png`: one panel per model and grid, a cell per (tau, u),
//! coloured by how the case ended.

use lbm_core::error::GridId;

use super::Plan;
use super::cases::{Config, DIMS, Model, RADIUS};
use super::runner::{CaseResult, Kind, Outcome, find};
use crate::plot;

const CELL_W: i32 = 66;
const CELL_H: i32 = 34;
const PANEL_LEFT: i32 = 80;
const PANEL_TOP: i32 = 62;
const PANEL_BOTTOM: i32 = 52;
const PANEL_MIN_W: i32 = 480;
const TITLE_H: i32 = 70;
const STABLE_RGB: (u8, u8, u8) = (120, 198, 121);
const NOT_RUN_RGB: (u8, u8, u8) = (235, 235, 235);

/// One panel per model (rows) and grid (columns), a cell per (tau, u):
/// green if stable, else coloured by the check that fired, with its step.
pub(super) fn draw_png(plan: &Plan, results: &[CaseResult]) -> Result<(u32, u32, Vec<u8>), String> {
    use plotters::prelude::*;
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    plot::register_fonts();
    let (nu, nt) = (plan.us.len() as i32, plan.taus.len() as i32);
    let pw = (PANEL_LEFT + nu * CELL_W + 20).max(PANEL_MIN_W);
    let ph = PANEL_TOP + nt * CELL_H + PANEL_BOTTOM;
    let legend_h = 100;
    let ncol = Config::ALL.len() as i32;
    let (w, h) = (ncol * pw, TITLE_H + 3 * ph + legend_h);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w as u32, h as u32)).into_drawing_area();
        let e = |x: DrawingAreaErrorKind<_>| x.to_string();
        root.fill(&WHITE).map_err(e)?;
        let centre = Pos::new(HPos::Center, VPos::Center);
        let title = TextStyle::from((plot::FONT, 24).into_font().style(FontStyle::Bold)).pos(centre);
        let head = TextStyle::from((plot::FONT, 18).into_font().style(FontStyle::Bold)).pos(centre);
        let label = TextStyle::from((plot::FONT, 15).into_font()).pos(centre);
        let sub = TextStyle::from((plot::FONT, 15).into_font()).pos(centre).color(&RGBColor(90, 90, 90));
        let right = TextStyle::from((plot::FONT, 15).into_font()).pos(Pos::new(HPos::Right, VPos::Center));
        let left = TextStyle::from((plot::FONT, 16).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
        let small = (plot::FONT, 14).into_font();
        root.draw_text(
            &format!(
                "Flow past a sphere ({}x{}x{} coarse cells, r = {RADIUS}): stable for {} coarse steps?",
                DIMS[0], DIMS[1], DIMS[2], plan.steps
            ),
            &title,
            (w / 2, 24),
        )
        .map_err(e)?;
        root.draw_text(
            "rows: coarse tau, roughly log-spaced in tau - 1/2; columns: inlet velocity; CPU backend, f32, D3Q19, \
             the solver's default checks every 50 steps",
            &sub,
            (w / 2, 54),
        )
        .map_err(e)?;
        for (row, m) in Model::ALL.iter().enumerate() {
            for (col, cfg) in Config::ALL.iter().enumerate() {
                let x0 = col as i32 * pw + PANEL_LEFT;
                let y0 = TITLE_H + row as i32 * ph + PANEL_TOP;
                let xc = x0 + nu * CELL_W / 2;
                let name = format!("{}, {}", m.name(), cfg.name());
                root.draw_text(&name, &head, (xc, y0 - 42)).map_err(e)?;
                let frontier = if cfg.full_map() { "" } else { "; frontier cells only" };
                let note = match (cfg, cfg.ratio()) {
                    (Config::Uniform, _) => "the coarse grid alone".to_string(),
                    (Config::OneWay(_), Some(n)) => format!("one-way, tau_f = {n} (tau - 1/2) + 1/2"),
                    (_, Some(n)) => format!("two-way, finest tau_f = {n} (tau - 1/2) + 1/2{frontier}"),
                    (_, None) => String::new(),
                };
                root.draw_text(&note, &sub, (xc, y0 - 20)).map_err(e)?;
                root.draw_text("tau", &right, (x0 - 8, y0 - 8)).map_err(e)?;
                // Rows: smallest tau at the bottom.
                for (it, &tau) in plan.taus.iter().enumerate() {
                    let cy = y0 + (nt - 1 - it as i32) * CELL_H;
                    root.draw_text(&format!("{tau}"), &right, (x0 - 8, cy + CELL_H / 2)).map_err(e)?;
                    for (iu, &u) in plan.us.iter().enumerate() {
                        let cx = x0 + iu as i32 * CELL_W;
                        let rect = [(cx + 1, cy + 1), (cx + CELL_W - 1, cy + CELL_H - 1)];
                        let Some(r) = find(results, *m, *cfg, tau, u) else {
                            let (gr, gg, gb) = NOT_RUN_RGB;
                            root.draw(&Rectangle::new(rect, RGBColor(gr, gg, gb).filled())).map_err(e)?;
                            continue;
                        };
                        let (cr, cg, cb) = match &r.outcome {
                            Outcome::Stable { .. } => STABLE_RGB,
                            Outcome::Unstable { kind, .. } => kind.rgb(),
                        };
                        root.draw(&Rectangle::new(rect, RGBColor(cr, cg, cb).filled())).map_err(e)?;
                        if let Outcome::Unstable { step, grid, .. } = &r.outcome {
                            let on_patch = matches!(grid, GridId::Patch(_));
                            if on_patch {
                                let inner = [(cx + 3, cy + 3), (cx + CELL_W - 3, cy + CELL_H - 3)];
                                root.draw(&Rectangle::new(inner, BLACK.stroke_width(3))).map_err(e)?;
                            }
                            let dark = u32::from(cr) + u32::from(cg) + u32::from(cb) < 400;
                            let ink = if dark { WHITE } else { BLACK };
                            let st = TextStyle::from(small.clone()).pos(centre).color(&ink);
                            let star = match grid {
                                GridId::Coarse => "",
                                GridId::Patch(0) => "*",
                                GridId::Patch(_) => "**",
                            };
                            let text = format!("{step}{star}");
                            root.draw_text(&text, &st, (cx + CELL_W / 2, cy + CELL_H / 2)).map_err(e)?;
                        }
                    }
                }
                let yb = y0 + nt * CELL_H;
                for (iu, &u) in plan.us.iter().enumerate() {
                    root.draw_text(&format!("{u}"), &label, (x0 + iu as i32 * CELL_W + CELL_W / 2, yb + 13))
                        .map_err(e)?;
                }
                root.draw_text("inlet velocity (lattice units)", &label, (xc, yb + 36)).map_err(e)?;
            }
        }
        // Legend: swatches with their meaning, wrapped to the figure's width.
        let items: [((u8, u8, u8), &str); 6] = [
            (STABLE_RGB, "stable"),
            (NOT_RUN_RGB, "not run (frontier rows)"),
            (Kind::Negative.rgb(), "a population below -0.05 (early warning)"),
            (Kind::Growth.rgb(), "max |u| grew over 4x in 50 steps (early warning)"),
            (Kind::Speed.rgb(), "max |u| above c_s"),
            (Kind::NonFinite.rgb(), "NaN / Inf"),
        ];
        let (mut lx, mut ly) = (30, TITLE_H + 3 * ph + 6);
        for ((r, g, b), text) in items {
            let (tw, _) = root.estimate_text_size(text, &left).map_err(e)?;
            if lx + 40 + tw as i32 > w - 20 {
                (lx, ly) = (30, ly + 32);
            }
            root.draw(&Rectangle::new([(lx, ly), (lx + 28, ly + 22)], RGBColor(r, g, b).filled())).map_err(e)?;
            root.draw_text(text, &left, (lx + 36, ly + 11)).map_err(e)?;
            lx += 36 + tw as i32 + 40;
        }
        let note = "Number in a cell: the coarse step at which a check stopped the run.  \
                    * with a black frame: the check fired on the patch, not on the coarse grid (**: on the \
                    nested inner patch).";
        root.draw_text(note, &left, (30, ly + 50)).map_err(e)?;
        root.present().map_err(e)?;
    }
    Ok((w as u32, h as u32, buf))
}
