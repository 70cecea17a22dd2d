//! Convergence orders, the CSV, the printed time breakdown and the document.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Duration;

use super::cases::{self, Case, Layout, SP_RE};
use super::reading::{goal_check, reading};
use super::runner::{Config, Device, GPU_RESOLUTIONS, GpuStatus, Outcome, Row, update_cap};

/// A least-squares fit of `log(error) = p log(h) + c` over one curve.
#[derive(Clone, Debug)]
pub struct Fit {
    /// The case.
    pub case: Case,
    /// The configuration.
    pub config: Config,
    /// Fitted order `p`; `None` with fewer than two points.
    pub order: Option<f64>,
    /// Points used (the sphere's reference run is not one).
    pub points: usize,
    /// Order from the two finest points alone (the local slope there).
    pub last_order: Option<f64>,
}

/// The points of a curve, coarsest first.
pub fn curve(rows: &[Row], case: Case, config: Config) -> Vec<&Row> {
    let mut v: Vec<&Row> = rows.iter().filter(|r| r.case == case && r.config == config && r.on_curve()).collect();
    v.sort_by_key(|r| r.res);
    v
}

/// Fits every curve that has points.
pub fn fits(rows: &[Row]) -> Vec<Fit> {
    fit_by(rows, |r| Some(r.error))
}

/// The sphere's C_d against the reference's, fitted as the velocity error is.
pub fn drag_fits(rows: &[Row]) -> Vec<Fit> {
    fit_by(rows, |r| r.drag_error)
}

/// Fits `log(err) = p log(h) + c` over every curve's points that have an error.
fn fit_by(rows: &[Row], err: impl Fn(&Row) -> Option<f64>) -> Vec<Fit> {
    let mut keys: Vec<(Case, Config)> = rows.iter().filter(|r| err(r).is_some()).map(|r| (r.case, r.config)).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .map(|(case, config)| {
            let pts = curve(rows, case, config);
            let xy: Vec<(f64, f64)> = pts
                .iter()
                .filter_map(|r| err(r).filter(|e| *e > 0.0 && e.is_finite()).map(|e| (r.h.ln(), e.ln())))
                .collect();
            let last_order = (xy.len() >= 2).then(|| {
                let (a, b) = (xy[xy.len() - 2], xy[xy.len() - 1]);
                (a.1 - b.1) / (a.0 - b.0)
            });
            Fit { case, config, order: slope(&xy), points: xy.len(), last_order }
        })
        .collect()
}

/// The order `p` of `e(h) = C |h^p - h_ref^p|` fitted to a curve's points
/// by least squares in `log e`: its error against a reference at `h_ref`
/// if both runs have an error `C h^p` of the same shape (the same sign for
/// a scalar), which the plain fit reads as too steep (the reference's own
/// error cancels the most at the finest point). A scan over `p` in
/// [0.2, 6] by 0.005; `None` with fewer than two points coarser than `h_ref`.
pub fn reference_corrected_order(pts: &[(f64, f64)], h_ref: f64) -> Option<f64> {
    let pts: Vec<(f64, f64)> = pts.iter().copied().filter(|&(h, e)| h > h_ref && e > 0.0 && e.is_finite()).collect();
    if pts.len() < 2 {
        return None;
    }
    let misfit = |p: f64| {
        let r: Vec<f64> = pts.iter().map(|&(h, e)| e.ln() - (h.powf(p) - h_ref.powf(p)).ln()).collect();
        let m = r.iter().sum::<f64>() / r.len() as f64;
        r.iter().map(|x| (x - m).powi(2)).sum::<f64>()
    };
    (40..=1200).map(|i| i as f64 * 0.005).map(|p| (p, misfit(p))).min_by(|a, b| a.1.total_cmp(&b.1)).map(|(p, _)| p)
}

/// Least-squares slope of y on x.
fn slope(xy: &[(f64, f64)]) -> Option<f64> {
    if xy.len() < 2 {
        return None;
    }
    let n = xy.len() as f64;
    let (mx, my) = (xy.iter().map(|p| p.0).sum::<f64>() / n, xy.iter().map(|p| p.1).sum::<f64>() / n);
    let sxy: f64 = xy.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = xy.iter().map(|p| (p.0 - mx).powi(2)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// The fit of one curve, if it has one.
pub(super) fn find(fits: &[Fit], case: Case, config: Config) -> Option<&Fit> {
    fits.iter().find(|f| f.case == case && f.config == config)
}

fn fmt_order(f: Option<&Fit>) -> String {
    match f {
        Some(Fit { order: Some(p), points, last_order, .. }) => {
            format!("{p:.2} ({points} pts; last pair {:.2})", last_order.unwrap_or(f64::NAN))
        }
        Some(Fit { points, .. }) => format!("- ({points} pt)"),
        None => "-".into(),
    }
}

/// Prints the fitted orders.
pub fn print_orders(fits: &[Fit], drag: &[Fit]) {
    eprintln!("convergence orders (least squares of log error on log h):");
    for f in fits {
        eprintln!("  {:<22} {:<48} {}", f.case.name(), f.config.name(), fmt_order(Some(f)));
    }
    for f in drag {
        eprintln!("  {:<22} {:<48} {}", format!("C_d, {}", f.case.name()), f.config.name(), fmt_order(Some(f)));
    }
}

/// The error norm of a case, as the CSV names it.
fn norm_key(case: Case) -> &'static str {
    match case {
        Case::Sphere => "rel_l2_velocity_vs_reference",
        _ => "rel_l2_velocity_vs_analytic",
    }
}

/// One line per run.
pub fn csv(rows: &[Row]) -> String {
    let mut s = String::from(
        "case,layout,device,resolution,h,cells,cell_updates,coarse_steps,bytes,setup_s,step_s,eval_s,wall_s,\
         error,error_norm,error_outside_patch,reference,cd_at_90pct,cd,cd_schiller_naumann,cd_error_vs_reference\n",
    );
    for r in rows {
        let (cd90, cd, sn) = match r.drag {
            Some(d) => {
                (format!("{:.5}", d[0]), format!("{:.5}", d[1]), format!("{:.5}", cases::schiller_naumann(SP_RE)))
            }
            None => (String::new(), String::new(), String::new()),
        };
        let _ = writeln!(
            s,
            "{},{},{},{},{:.6e},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.6e},{},{},{},{cd90},{cd},{sn},{}",
            r.case.key(),
            r.config.layout.key(),
            r.config.device.key(),
            r.res,
            r.h,
            r.cells,
            r.updates,
            r.steps,
            r.bytes,
            r.setup_s,
            r.step_s,
            r.eval_s,
            r.wall_s(),
            r.error,
            norm_key(r.case),
            r.error_outside.map_or(String::new(), |e| format!("{e:.6e}")),
            r.reference,
            r.drag_error.map_or(String::new(), |e| format!("{e:.6e}")),
        );
    }
    s
}

/// Seconds per part of the runs of one group.
#[derive(Clone, Copy, Default)]
struct Parts {
    runs: usize,
    setup: f64,
    coarse: f64,
    spatial: f64,
    temporal: f64,
    fine: f64,
    lifecycle: f64,
    restrict: f64,
    step_other: f64,
    eval: f64,
}

impl Parts {
    fn add(&mut self, r: &Row) {
        let s = |d: Duration| d.as_secs_f64();
        let st = &r.stages;
        let staged =
            s(st.coarse) + s(st.spatial) + s(st.temporal_rescale) + s(st.fine) + s(st.lifecycle) + s(st.restrict);
        self.runs += 1;
        self.setup += r.setup_s;
        self.coarse += s(st.coarse);
        self.spatial += s(st.spatial);
        self.temporal += s(st.temporal_rescale);
        self.fine += s(st.fine);
        self.lifecycle += s(st.lifecycle);
        self.restrict += s(st.restrict);
        self.step_other += (r.step_s - staged).max(0.0);
        self.eval += r.eval_s;
    }
    fn total(&self) -> f64 {
        self.setup
            + self.coarse
            + self.spatial
            + self.temporal
            + self.fine
            + self.lifecycle
            + self.restrict
            + self.step_other
            + self.eval
    }
    fn cells(&self) -> [f64; 10] {
        [
            self.total(),
            self.setup,
            self.coarse,
            self.spatial,
            self.temporal,
            self.fine,
            self.lifecycle,
            self.restrict,
            self.step_other,
            self.eval,
        ]
    }
}

const PART_NAMES: [&str; 10] = [
    "total",
    "set-up",
    "coarse step",
    "spatial interp",
    "temporal + rescale",
    "fine steps",
    "patch start",
    "restriction",
    "sync + checks",
    "evaluation",
];

/// Time parts per (case, configuration), per device, and over all runs.
type Groups = (BTreeMap<(Case, Config), Parts>, BTreeMap<Device, Parts>, Parts);

fn groups(rows: &[Row]) -> Groups {
    let mut by = BTreeMap::new();
    let mut dev = BTreeMap::new();
    let mut all = Parts::default();
    for r in rows {
        by.entry((r.case, r.config)).or_insert_with(Parts::default).add(r);
        dev.entry(r.config.device).or_insert_with(Parts::default).add(r);
        all.add(r);
    }
    (by, dev, all)
}

/// Prints where the time went.
pub fn print_times(o: &Outcome, draw_s: f64) {
    let (by, dev, all) = groups(&o.rows);
    eprintln!("where the time went (wall seconds, single measurements):");
    let head: String = PART_NAMES.iter().map(|n| format!("{n:>12} ")).collect();
    eprintln!("  {:<70} {:>4} {head}", "case / configuration", "runs");
    let line = |name: &str, p: &Parts| {
        let cells: String = p.cells().iter().map(|v| format!("{v:>12.2} ")).collect();
        eprintln!("  {name:<70} {:>4} {cells}", p.runs);
    };
    for ((case, config), p) in &by {
        line(&format!("{} / {}", case.name(), config.name()), p);
    }
    for (d, p) in &dev {
        line(&format!("all cases on {}", d.name()), p);
    }
    line("all runs", &all);
    eprintln!(
        "  outside the runs: GPU warm-up {:.2} s; probes and reference sampling {:.2} s; fits, CSV and figure {:.2} s; \
         command total {:.1} s",
        o.warmup_s,
        o.other_s,
        draw_s,
        o.total_s + draw_s
    );
    if matches!(o.gpu, GpuStatus::Used(_)) {
        eprintln!(
            "  (GPU: the stage timers measure submission; the queue is drained at the checks every 50 steps and \
             at the end, counted in 'sync + checks')"
        );
    }
}

/// A number in three-digit scientific notation, 0 as "0".
pub(super) fn sci(v: f64) -> String {
    if v == 0.0 { "0".into() } else { format!("{v:.3e}") }
}

/// The operator in words, for "All cases are D3Q19 ...": its name and, for
/// TRT, Lambda and the command-line option that set it.
fn operator(c: lbm_core::grid::Collision) -> String {
    let name = c.name();
    match c {
        lbm_core::grid::Collision::Bgk => name.into(),
        lbm_core::grid::Collision::Trt { magic } => format!(
            "{name} (two relaxation times, `--collision trt`; magic parameter Lambda = (tau+ - 1/2)(tau- - 1/2) = \
             {magic:.6}, held at every tau, so the bounce-back walls' place does not move with the viscosity)"
        ),
        lbm_core::grid::Collision::Regularized => format!("{name} (`--collision regularized`)"),
    }
}

/// The document.
pub fn markdown(o: &Outcome, fits: &[Fit], draw_s: f64) -> String {
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "# Accuracy against run time\n");
    let _ = writeln!(
        w,
        "Produced by `{}` (the `lbm` binary of `cargo build --release -p lbm-cli`, run from the repository root; \
         this file, `accuracy.csv` and `img/accuracy.png` are written by it, and every number below is from that \
         run{}). Machine: {} (the project's 2-core machine{}), CPU backend on {} rayon threads; GPU: {}. Wall \
         times are single measurements, not benchmarks (see `docs/performance.md` and `cargo bench` for those); \
         the command took {:.0} s in all.\n",
        o.command,
        if o.quick { "; `--quick`: tiny resolutions and short runs, not converged" } else { "" },
        o.cpu,
        match o.load {
            Some([a, b]) => format!(
                "; one-minute load average {a:.1} at the start and {b:.1} at the end of the runs, so other work \
                 shared the cores{}",
                if a.max(b) > 2.5 { " and the wall times are inflated and noisy" } else { "" }
            ),
            None => String::new(),
        },
        o.threads,
        match &o.gpu {
            GpuStatus::Used(n) => format!(
                "{n}, i.e. Mesa's lavapipe (llvmpipe), a software Vulkan driver running the shaders on the same \
                 2 CPU cores: a correctness target, not a speed target, and no GPU"
            ),
            GpuStatus::Skipped => "not run (`--no-gpu` or `--devices` without gpu-f32)".into(),
            GpuStatus::Unavailable(e) => format!("not run: no adapter opened ({e})"),
        },
        o.total_s + draw_s
    );
    let _ = writeln!(w, "![error against wall time, one panel per case](img/accuracy.png)\n");
    let _ = writeln!(w, "## What runs\n");
    let _ = writeln!(
        w,
        "All cases are D3Q19 {} with Guo forcing, on every grid. Every case runs at several resolutions in each \
         configuration: a layout\n\n\
         - **uniform coarse**: the coarse grid alone;\n\
         - **uniform fine (n = 2)**: one grid at twice the resolution over the whole domain, with the patch's \
         parameters (acoustic scaling: tau_f = 2 (tau_c - 1/2) + 1/2, two steps per coarse step, force F/2), \
         so it is what the patch would be if it covered everything;\n\
         - **coarse + patch, paper**: the coarse grid and one patch of ratio 2, interface values by trilinear \
         interpolation of raw populations, linear in time, rescaled (eq. 1, 2, 4; one-way coupling);\n\
         - **coarse + patch, moments**: the same patch, interpolating rho, u and f_neq instead \
         (Palabos/OpenLB), tri-quadratically in space; one-way coupling;\n\
         - **coarse + patch, two-way**: the same patch box, moments interpolated as above, and two-way coupled: \
         after every coarse step the coarse nodes inside the patch (one coarse cell in from its interface) take \
         their state from the fine solution (moments interpolated from the fine grid, the non-equilibrium part \
         rescaled by n tau_c / tau_f, collided once on the coarse grid; no filter), so the coarse grid around \
         the patch sees the fine solution instead of its own;\n\
         - **coarse + two levels, two-way**: that two-way patch with a second two-way patch of ratio 2 nested in \
         it (ratio 4 to the coarse grid: tau 4 (tau_c - 1/2) + 1/2, four steps per coarse step), over the box \
         each case names below; its h is 1/(4 res). No uniform grid at ratio 4 runs beside it: that costs 16 \
         times the uniform fine run (8 times the cells, twice the steps), about 1000 s for the sphere at D = 7 \
         on this machine, more than all the other runs together; so the two-level curve is compared with the \
         others at its own h, and on the sphere with the reference (a ratio-2 grid, coarser than its finest \
         level);\n\n\
         on a device: CPU f32, CPU f64, GPU f32 (the GPU backend has f32 only). \"Resolution\" is the number of \
         coarse cells across the case's reference length; h is the finest spacing (1/res, 1/(2 res) with a \
         ratio-2 grid, 1/(4 res) with two levels) in reference lengths. The convergence order is the least-squares slope of log(error) on \
         log(h) over a curve's points; \"last pair\" is the slope between its two finest points.\n",
        operator(o.variant.collision)
    );
    let _ = writeln!(w, "## Convergence orders\n");
    let _ = writeln!(w, "| case | layout | CPU f32 | CPU f64 | GPU f32 |");
    let _ = writeln!(w, "|---|---|---|---|---|");
    for &case in &o.cases {
        for layout in Layout::ALL {
            let cell = |d: Device| fmt_order(find(fits, case, Config { layout, device: d }));
            let _ = writeln!(
                w,
                "| {} | {} | {} | {} | {} |",
                case.name(),
                layout.name(),
                cell(Device::CpuF32),
                cell(Device::CpuF64),
                cell(Device::GpuF32)
            );
        }
    }
    let _ = writeln!(w);
    if o.cases.contains(&Case::Sphere) {
        let drag = drag_fits(&o.rows);
        let _ = writeln!(
            w,
            "The sphere's drag, fitted the same way: the error is `|C_d - C_d,ref| / C_d,ref` against the \
             reference run's C_d at the end of the run.\n"
        );
        let _ = writeln!(w, "| case | layout | CPU f32 | CPU f64 | GPU f32 |");
        let _ = writeln!(w, "|---|---|---|---|---|");
        for layout in Layout::ALL {
            let cell = |d: Device| fmt_order(find(&drag, Case::Sphere, Config { layout, device: d }));
            let _ = writeln!(
                w,
                "| C_d, {} | {} | {} | {} | {} |",
                Case::Sphere.name(),
                layout.name(),
                cell(Device::CpuF32),
                cell(Device::CpuF64),
                cell(Device::GpuF32)
            );
        }
        let _ = writeln!(w);
        if let Some(top) = o.rows.iter().filter(|r| r.case == Case::Sphere && r.reference).map(|r| r.h).next() {
            let _ = writeln!(
                w,
                "Both fits above compare each run with the reference, which has an error of its own, at h = {top:.4}: \
                 if every run's error is C h^p with the same shape, the difference from the reference is \
                 C |h^p - h_ref^p|, which falls faster than h^p as h nears h_ref, and the plain fit reads the order \
                 too high. The order of that model, fitted to the same points (CPU f32; a scan over p from 0.2 to \
                 6), for the uniform grids, where the model's assumption holds: they are one scheme at spacing h (with \
                 acoustic scaling a uniform fine grid at D is the uniform coarse grid at 2 D, the inlet and outlet on \
                 the same node rows), so the third row fits them as one curve. (A patch's error is not one field at \
                 its spacing: its far field is the coarse grid's.)\n"
            );
            let _ = writeln!(
                w,
                "| uniform grids | points | velocity error: plain fit | modelled | C_d: plain fit | modelled |"
            );
            let _ = writeln!(w, "|---|---|---|---|---|---|");
            let uniform = |ls: &[Layout]| -> Vec<&Row> {
                let mut v: Vec<&Row> = ls
                    .iter()
                    .flat_map(|&layout| curve(&o.rows, Case::Sphere, Config { layout, device: Device::CpuF32 }))
                    .collect();
                v.sort_by(|a, b| b.h.total_cmp(&a.h));
                v
            };
            let show = |v: Option<f64>| match v {
                Some(p) if p <= 0.2 + 1e-9 => "<= 0.2".to_string(),
                Some(p) => format!("{p:.2}"),
                None => "-".to_string(),
            };
            for (name, ls) in [
                ("coarse", &[Layout::Coarse][..]),
                ("fine (n = 2)", &[Layout::Fine][..]),
                ("coarse and fine, one curve", &[Layout::Coarse, Layout::Fine][..]),
            ] {
                let rows = uniform(ls);
                let pts = |e: &dyn Fn(&Row) -> Option<f64>| -> Vec<(f64, f64)> {
                    rows.iter().filter_map(|r| e(r).map(|x| (r.h, x))).collect()
                };
                let plain = |p: Vec<(f64, f64)>| {
                    slope(&p.iter().filter(|q| q.1 > 0.0).map(|q| (q.0.ln(), q.1.ln())).collect::<Vec<_>>())
                };
                let (vel, cd) = (pts(&|r| Some(r.error)), pts(&|r| r.drag_error));
                let _ = writeln!(
                    w,
                    "| {name} | {} | {} | {} | {} | {} |",
                    rows.len(),
                    show(plain(vel.clone())),
                    show(reference_corrected_order(&vel, top)),
                    show(plain(cd.clone())),
                    show(reference_corrected_order(&cd, top))
                );
            }
            let _ = writeln!(w);
        }
    }
    goal_check(w, o, fits);
    reading(w, o);
    for &case in &o.cases {
        case_section(w, o, case);
    }
    if !o.skipped.is_empty() {
        let _ = writeln!(w, "## Runs left out\n");
        let gpu_res: Vec<String> = o
            .cases
            .iter()
            .filter_map(|&c| {
                let mut r: Vec<usize> =
                    o.rows.iter().filter(|r| r.case == c && r.config.device == Device::GpuF32).map(|r| r.res).collect();
                r.sort();
                r.dedup();
                (!r.is_empty()).then(|| {
                    format!(
                        "{} {} = {}",
                        c.name(),
                        c.res_symbol(),
                        r.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(", ")
                    )
                })
            })
            .collect();
        let _ = writeln!(
            w,
            "So that the command finishes in minutes: the GPU runs only the {} smallest resolutions of a case ({}), \
             and no run over {} cell updates (lavapipe does 0.2-2 MLUPS here and 1-2 ms per dispatch); CPU f64 \
             runs over {} cell updates are left out. Left out by those budgets:\n",
            GPU_RESOLUTIONS,
            if gpu_res.is_empty() { "none ran".to_string() } else { gpu_res.join("; ") },
            cap_text(Device::GpuF32, o.quick),
            cap_text(Device::CpuF64, o.quick)
        );
        for k in o.skipped.iter().filter(|k| k.over_budget) {
            let _ =
                writeln!(w, "- {}, {}, {} = {}: {}", k.case.name(), k.config.name(), k.case.res_symbol(), k.res, k.why);
        }
        let _ = writeln!(w);
    }
    times_section(w, o, draw_s);
    s
}

fn cap_text(d: Device, quick: bool) -> String {
    format!("{:.0} M", update_cap(d, quick) as f64 / 1e6)
}

/// Seconds with three significant digits or so.
pub(super) fn secs(v: f64) -> String {
    if v < 0.1 {
        format!("{v:.4}")
    } else if v < 10.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.1}")
    }
}

fn case_section(w: &mut String, o: &Outcome, case: Case) {
    let rows: Vec<&Row> = o.rows.iter().filter(|r| r.case == case).collect();
    if rows.is_empty() {
        return;
    }
    let mut res: Vec<usize> = rows.iter().map(|r| r.res).collect();
    res.sort();
    res.dedup();
    let _ = writeln!(w, "## {}\n", capitalise(case.name()));
    let _ = writeln!(w, "{}\n", cases::describe(case, &res, o.quick));
    let sphere = case == Case::Sphere;
    if sphere {
        let sn = cases::schiller_naumann(SP_RE);
        let _ = writeln!(
            w,
            "The sphere's wall rule: {}. The inflow: {}. The reference is the CPU f32 uniform fine run at the largest D (its own error is 0 by definition \
             and it is not a point of any fit). Schiller-Naumann, C_d = 24/Re (1 + 0.15 Re^0.687) = {sn:.3} at \
             Re = {SP_RE}, is for an unbounded sphere in uniform flow; this sphere is confined (D / width = 1/4) \
             and meets the flow between no-slip walls, which raises the drag: the C_d / C_d,SN column is that \
             deviation, reported as measured, not corrected. (For scale only: the creeping-flow wall factor of \
             a sphere on the axis of a circular tube of the same diameter ratio is about 2, Haberman and Sayre \
             1958; a square duct at Re = {SP_RE} is neither.) \"C_d change\" is C_d at the end against C_d at 90 % \
             of the run: how far from steady the drag still is. It is not steady: the fluid starts with \
             the inlet's velocity everywhere, and the layers on the channel walls grow on their diffusion time W^2 / nu = {wall:.0} D \
             coarse steps (W = 4 D), {ratio:.0} times the run; the comparisons are at the same physical time in \
             every run, which the velocity error and C_d against the reference need, and the correlation does \
             not.\n",
            match o.variant.walls {
                lbm_core::geometry::Walls::Staircase => "half-way bounce-back on its voxels (staircase)",
                lbm_core::geometry::Walls::Interpolated =>
                    "Bouzidi's interpolated bounce-back, each link's wall distance from the exact sphere",
            },
            if o.variant.parabolic {
                "the duct's parabolic profile, 16 y z (W - y)(W - z) / W^4 U with y, z from the side walls (zero on \
                 them, U on the axis, 4/9 U on average), which the fluid also starts with; Re and C_d are taken \
                 with the axis speed U (`--sphere-inlet parabolic`)"
            } else {
                "uniform, U over the whole face, meeting the no-slip side walls at the inlet's edges"
            },
            wall = 16.0 * SP_RE / cases::SP_U,
            ratio = 16.0 * SP_RE / cases::SP_U / steps_per_d(o.quick) as f64,
        );
    }
    let _ = write!(
        w,
        "| configuration | {} | cells | coarse steps | cell updates | wall s | step s | MLUPS | error |",
        case.res_symbol()
    );
    if sphere {
        let _ = write!(w, " C_d | C_d error | C_d / C_d,SN | C_d change, last 10 % |");
    } else {
        let _ = write!(w, " error outside the patch box |");
    }
    let _ = writeln!(w);
    let _ = writeln!(w, "|---|---|---|---|---|---|---|---|---|{}", if sphere { "---|---|---|---|" } else { "---|" });
    let mut sorted = rows.clone();
    sorted.sort_by_key(|r| (r.config.device, r.config.layout, r.res));
    for r in sorted {
        let _ = write!(
            w,
            "| {} | {} | {} | {} | {} | {} | {} | {:.1} | {} |",
            r.config.name(),
            r.res,
            r.cells,
            r.steps,
            r.updates,
            secs(r.wall_s()),
            secs(r.step_s),
            r.updates as f64 / r.step_s / 1e6,
            if r.reference {
                "reference".into()
            } else if r.same_grid_as_reference {
                format!("{} (the reference's grid: {} against CPU f32)", sci(r.error), r.config.device.name())
            } else {
                sci(r.error)
            }
        );
        if let Some(d) = r.drag {
            let sn = cases::schiller_naumann(SP_RE);
            let err = r.drag_error.map_or("reference".to_string(), sci);
            let _ = write!(w, " {:.3} | {err} | {:.2} | {:+.2e} |", d[1], d[1] / sn, d[1] / d[0] - 1.0);
        }
        if let Some(e) = r.error_outside {
            let _ = write!(w, " {} |", sci(e));
        }
        let _ = writeln!(w);
    }
    let _ = writeln!(w);
}

fn times_section(w: &mut String, o: &Outcome, draw_s: f64) {
    let (by, dev, all) = groups(&o.rows);
    let _ = writeln!(w, "## Where the time went\n");
    let _ = writeln!(
        w,
        "Wall seconds per group of runs, summed over resolutions, split by the refinement driver's stage timers \
         (`Refined::stage_times`): set-up (grids, initial state), coarse stream-collide, spatial interpolation \
         onto the face buffers, temporal interpolation + rescaling, fine stream-collide, patch start (filling \
         it from the coarse grid at step 0), the fine-to-coarse restriction of the two-way layouts, the rest \
         of stepping (instability checks every 50 steps, final sync), and evaluation (download of the fields, the error). On the GPU the stage timers measure \
         submission; the queue drains at the checks and at the end, which lands in \"sync + checks\". A uniform \
         fine run counts its steps as \"coarse step\" (it is the driver's only grid); \"fine steps\" of the \
         two-level layout is both levels together.\n"
    );
    let _ = write!(w, "| group | runs |");
    for n in PART_NAMES {
        let _ = write!(w, " {n} |");
    }
    let _ = writeln!(w);
    let _ = writeln!(w, "|---|---|{}", "---|".repeat(PART_NAMES.len()));
    let mut line = |name: String, p: &Parts| {
        let _ = write!(w, "| {name} | {} |", p.runs);
        for v in p.cells() {
            let _ = write!(w, " {v:.2} |");
        }
        let _ = writeln!(w);
    };
    for ((case, config), p) in &by {
        line(format!("{} / {}", case.name(), config.name()), p);
    }
    for (d, p) in &dev {
        line(format!("**all cases, {}**", d.name()), p);
    }
    line("**all runs**".into(), &all);
    let _ = writeln!(
        w,
        "\nOutside the runs: GPU warm-up (every case and layout for 2 steps, so that pipeline compilation is \
         not in the timed runs) {:.2} s; probe set-up and sampling of the sphere's reference {:.2} s; fits, CSV \
         and figure {:.2} s; the whole command {:.1} s.",
        o.warmup_s,
        o.other_s,
        draw_s,
        o.total_s + draw_s
    );
}

fn steps_per_d(quick: bool) -> u64 {
    if quick { cases::SP_STEPS_PER_D_QUICK } else { cases::SP_STEPS_PER_D }
}

/// `s` with its first letter in upper case.
pub(super) fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next().map_or(String::new(), |f| f.to_uppercase().chain(c).collect())
}

#[cfg(test)]
mod tests {
    use super::reference_corrected_order;

    #[test]
    fn the_modelled_order_undoes_the_references_own_error() {
        // Errors C |h^p - h_ref^p| of a curve against a reference at h_ref:
        // the model recovers p, where the plain slope reads it too high.
        let h_ref: f64 = 1.0 / 18.0;
        for p in [1.0, 1.5, 2.0] {
            let pts: Vec<(f64, f64)> =
                [5.0, 7.0, 9.0].iter().map(|d: &f64| (1.0 / d, 0.3 * ((1.0 / d).powf(p) - h_ref.powf(p)))).collect();
            let got = reference_corrected_order(&pts, h_ref).unwrap();
            let (a, b) = (pts[0], pts[2]);
            let plain = (a.1 / b.1).ln() / (a.0 / b.0).ln();
            assert!((got - p).abs() <= 0.005, "p = {p}: modelled {got}");
            assert!(plain > p + 0.2, "p = {p}: the plain slope {plain:.2} should read high");
        }
        // A point at the reference's own spacing is not one.
        assert_eq!(reference_corrected_order(&[(0.1, 1e-2), (h_ref, 1e-3)], h_ref), None);
    }
}
