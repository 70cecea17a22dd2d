//! Convergence orders, the CSV, the printed time breakdown and the document.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Duration;

use super::cases::{self, Case, Layout, SP_RE};
use super::{Config, Device, GpuStatus, Outcome, Row};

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
    let mut keys: Vec<(Case, Config)> = rows.iter().map(|r| (r.case, r.config)).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .map(|(case, config)| {
            let pts = curve(rows, case, config);
            let xy: Vec<(f64, f64)> = pts.iter().map(|r| (r.h.ln(), r.error.ln())).collect();
            let last_order = (xy.len() >= 2).then(|| {
                let (a, b) = (xy[xy.len() - 2], xy[xy.len() - 1]);
                (a.1 - b.1) / (a.0 - b.0)
            });
            Fit { case, config, order: slope(&xy), points: xy.len(), last_order }
        })
        .collect()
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

fn find(fits: &[Fit], case: Case, config: Config) -> Option<&Fit> {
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
pub fn print_orders(fits: &[Fit]) {
    eprintln!("convergence orders (least squares of log error on log h):");
    for f in fits {
        eprintln!("  {:<22} {:<48} {}", f.case.name(), f.config.name(), fmt_order(Some(f)));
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
         error,error_norm,error_outside_patch,reference,cd_at_90pct,cd,cd_schiller_naumann\n",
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
            "{},{},{},{},{:.6e},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.6e},{},{},{},{cd90},{cd},{sn}",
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

fn sci(v: f64) -> String {
    if v == 0.0 { "0".into() } else { format!("{v:.3e}") }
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
        "All cases are D3Q19 BGK with Guo forcing. Every case runs at several resolutions in each \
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
         log(h) over a curve's points; \"last pair\" is the slope between its two finest points.\n"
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
            super::GPU_RESOLUTIONS,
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
    format!("{:.0} M", super::update_cap(d, quick) as f64 / 1e6)
}

/// Numbers that compare configurations, from this run.
fn reading(w: &mut String, o: &Outcome) {
    let _ = writeln!(w, "## Reading\n");
    let get = |case: Case, layout: Layout, device: Device, res: usize| {
        o.rows.iter().find(|r| r.case == case && r.config == Config { layout, device } && r.res == res)
    };
    for &case in &o.cases {
        // The finest resolution at which the coarse and the one-level patch layouts ran on CPU f64 (else CPU f32).
        let need = [Layout::Coarse, Layout::PatchPopulations, Layout::PatchMoments, Layout::PatchTwoWay];
        let pick = |device: Device| {
            let mut res: Vec<usize> = o.rows.iter().filter(|r| r.case == case).map(|r| r.res).collect();
            res.sort();
            res.dedup();
            res.into_iter().rev().find(|&r| need.iter().all(|&l| get(case, l, device, r).is_some_and(|x| x.on_curve())))
        };
        let (device, res) = match (pick(Device::CpuF64), pick(Device::CpuF32)) {
            (Some(r), _) => (Device::CpuF64, r),
            (None, Some(r)) => (Device::CpuF32, r),
            _ => continue,
        };
        let coarse = get(case, Layout::Coarse, device, res).expect("picked");
        let parts: Vec<String> = Layout::ALL[1..]
            .iter()
            .map(|&l| match get(case, l, device, res) {
                Some(r) if r.on_curve() => format!(
                    "{} {:.2}x the error in {:.1}x the time",
                    l.short(),
                    r.error / coarse.error,
                    r.wall_s() / coarse.wall_s()
                ),
                Some(_) => format!("{} is the reference's grid here", l.short()),
                None => format!("{} not run", l.short()),
            })
            .collect();
        let _ = writeln!(
            w,
            "- {}, {} = {res}, {}: against uniform coarse (error {}, {} s): {}.",
            case.name(),
            case.res_symbol(),
            device.name(),
            sci(coarse.error),
            secs(coarse.wall_s()),
            parts.join("; ")
        );
    }
    for (a, b) in [(Device::CpuF32, Device::CpuF64), (Device::GpuF32, Device::CpuF32)] {
        let mut pairs: Vec<(f64, &Row)> = Vec::new();
        for r in o.rows.iter().filter(|r| r.config.device == a && r.on_curve()) {
            if let Some(q) = get(r.case, r.config.layout, b, r.res).filter(|q| q.on_curve()) {
                pairs.push((r.error / q.error - 1.0, r));
            }
        }
        let Some(&(worst, at)) = pairs.iter().max_by(|x, y| x.0.abs().total_cmp(&y.0.abs())) else { continue };
        let big: Vec<String> = pairs
            .iter()
            .filter(|(d, _)| d.abs() > 0.01)
            .map(|(d, r)| {
                format!(
                    "{} {} {} = {} ({:+.0} %)",
                    r.case.name(),
                    r.config.layout.short(),
                    r.case.res_symbol(),
                    r.res,
                    100.0 * d
                )
            })
            .collect();
        let _ = writeln!(
            w,
            "- {} against {}, the same runs ({} pairs): the errors differ by at most {:.2e} (relative, {} minus {} \
             over {}), at {}, {}, {} = {}{}.",
            a.name(),
            b.name(),
            pairs.len(),
            worst.abs(),
            a.name(),
            b.name(),
            b.name(),
            at.case.name(),
            at.config.layout.name(),
            at.case.res_symbol(),
            at.res,
            if big.is_empty() {
                "; no pair differs by more than 1 %".to_string()
            } else {
                format!("; by more than 1 %: {}", big.join(", "))
            }
        );
        if a == Device::CpuF32 && !pairs.iter().all(|(d, _)| d.abs() <= 0.01) {
            let _ = writeln!(
                w,
                "  These are f32 round-off, not discretisation: they grow with the number of steps and as the error \
                 itself gets small (a steady or slowly changing state rounds the same way every step, so the \
                 round-off adds up instead of averaging out). Where they reach tens of percent the f32 points leave \
                 the f64 line, and the f32 fitted order of that curve is not the scheme's."
            );
        }
    }
    let _ = writeln!(
        w,
        "- One-way coupling (paper, moments): the coarse grid never reads the patch, so the patch receives the \
         coarse solution's error through its interface every substep and cannot remove it (docs/numerics.md). \
         In the analytic cases the error is spread over the whole domain and arrives through the interface, so \
         the patch error follows the coarse error, plus what the interpolation adds at the interface (patch \
         nodes between coarse nodes), rather than the uniform fine one; near the sphere part of the error is \
         made at the obstacle, inside the patch, and that part the patch resolves."
    );
    // Two-way: inside and outside the patch box against the coarse grid alone.
    let mut parts = Vec::new();
    for &case in o.cases.iter().filter(|&&c| c != Case::Sphere) {
        for d in [Device::CpuF64, Device::CpuF32] {
            let top = o
                .rows
                .iter()
                .filter(|r| r.case == case && r.config.device == d)
                .map(|r| r.res)
                .filter(|&r| {
                    get(case, Layout::PatchTwoWay, d, r).is_some() && get(case, Layout::Coarse, d, r).is_some()
                })
                .max();
            let Some(res) = top else { continue };
            let (t, c) = (
                get(case, Layout::PatchTwoWay, d, res).expect("found"),
                get(case, Layout::Coarse, d, res).expect("found"),
            );
            let (to, co) = (t.error_outside.unwrap_or(f64::NAN), c.error_outside.unwrap_or(f64::NAN));
            parts.push(format!(
                "{} ({} = {res}, {}) {:.2}x inside, {:.2}x outside",
                case.name(),
                case.res_symbol(),
                d.name(),
                t.error / c.error,
                to / co
            ));
            break;
        }
    }
    let _ = writeln!(
        w,
        "- Two-way coupling writes the fine solution back onto the coarse nodes under the patch after every coarse \
         step, so the coarse grid outside carries the patch's solution away instead of its own, and the patch is \
         driven by that. Its error against the uniform coarse run's, inside the patch box and outside it (where \
         no patch covers the domain): {}.\n",
        if parts.is_empty() { "no analytic case ran".to_string() } else { parts.join("; ") }
    );
}

/// Whether `value` meets `goal` (at most), and by how much it misses, in words.
fn verdict(value: f64, goal: f64, what: &str) -> String {
    if value <= goal { "**met**".to_string() } else { format!("**missed**, {what} {:.2}x the goal", value / goal) }
}

/// The accuracy goal of the two-way patch, checked on this run's numbers.
fn goal_check(w: &mut String, o: &Outcome, fits: &[Fit]) {
    let get = |case: Case, layout: Layout, device: Device, res: usize| {
        o.rows.iter().find(|r| r.case == case && r.config == Config { layout, device } && r.res == res)
    };
    let resolutions = |case: Case| {
        let mut v: Vec<usize> = o.rows.iter().filter(|r| r.case == case).map(|r| r.res).collect();
        v.sort();
        v.dedup();
        v
    };
    let _ = writeln!(w, "## Goal check\n");
    let _ = writeln!(
        w,
        "The goal of the two-way patch: on flow past a sphere, its velocity error near the sphere at most 1.5 \
         times and its C_d within 1 % of the uniform fine grid at the same fine spacing, in at most 1/3 of its \
         wall time; on the analytic cases, its error no larger than the uniform coarse error. Measured on this \
         run, at the finest resolution where both runs of a comparison are points of their curves (CPU f64 \
         where it has one, else CPU f32).\n"
    );
    let pick = |case: Case, a: Layout, b: Layout| {
        let ok = |l: Layout, d: Device, r: usize| get(case, l, d, r).is_some_and(|x| x.on_curve());
        let mut best: Option<(Device, usize)> = None;
        for d in [Device::CpuF64, Device::CpuF32] {
            if let Some(r) = resolutions(case).into_iter().rev().find(|&r| ok(a, d, r) && ok(b, d, r))
                && best.is_none_or(|(_, br)| r > br)
            {
                best = Some((d, r));
            }
        }
        best
    };
    if o.cases.contains(&Case::Sphere) {
        let case = Case::Sphere;
        match pick(case, Layout::PatchTwoWay, Layout::Fine) {
            Some((d, res)) => {
                let tw = get(case, Layout::PatchTwoWay, d, res).expect("picked");
                let fine = get(case, Layout::Fine, d, res).expect("picked");
                let ratio = tw.error / fine.error;
                let (cd_t, cd_f) = (tw.drag.map_or(f64::NAN, |x| x[1]), fine.drag.map_or(f64::NAN, |x| x[1]));
                let dcd = (cd_t / cd_f - 1.0).abs();
                let time = tw.wall_s() / fine.wall_s();
                let _ = writeln!(w, "Flow past a sphere, D = {res}, {}:\n", d.name());
                let _ =
                    writeln!(w, "| quantity | two-way patch | uniform fine | ratio or difference | goal | verdict |");
                let _ = writeln!(w, "|---|---|---|---|---|---|");
                let _ = writeln!(
                    w,
                    "| velocity error near the sphere | {} | {} | {ratio:.2}x | <= 1.5x | {} |",
                    sci(tw.error),
                    sci(fine.error),
                    verdict(ratio, 1.5, "the error ratio is")
                );
                let _ = writeln!(
                    w,
                    "| C_d | {cd_t:.4} | {cd_f:.4} | {:.2} % | <= 1 % | {} |",
                    100.0 * dcd,
                    verdict(dcd, 0.01, "the C_d difference is")
                );
                let _ = writeln!(
                    w,
                    "| wall time | {} s | {} s | {time:.2}x | <= 0.33x | {} |",
                    secs(tw.wall_s()),
                    secs(fine.wall_s()),
                    verdict(time, 1.0 / 3.0, "the time ratio is")
                );
                let _ = writeln!(w);
                sphere_why(w, o, d, res, (ratio, dcd, time));
                // The reference's own resolution: no error to compare, but C_d and time.
                let top = *resolutions(case).last().expect("rows");
                let r = o.rows.iter().find(|r| r.case == case && r.reference);
                if let (Some(r), Some(t)) = (r, get(case, Layout::PatchTwoWay, Device::CpuF32, top))
                    && top != res
                {
                    let (a, b) = (t.drag.map_or(f64::NAN, |x| x[1]), r.drag.map_or(f64::NAN, |x| x[1]));
                    let _ = writeln!(
                        w,
                        "At D = {top} the uniform fine run is the reference itself (its error is 0 by definition), \
                         so only C_d and time compare there: two-way patch C_d {a:.4} against {b:.4} ({:.2} %, goal \
                         1 %), {} s against {} s ({:.2}x, goal 0.33x), CPU f32; its velocity error against the \
                         reference is {}.\n",
                        100.0 * (a / b - 1.0).abs(),
                        secs(t.wall_s()),
                        secs(r.wall_s()),
                        t.wall_s() / r.wall_s(),
                        sci(t.error)
                    );
                }
            }
            None => {
                let _ = writeln!(
                    w,
                    "Flow past a sphere: no resolution where both the two-way patch and the uniform fine grid are points.\n"
                );
            }
        }
    }
    let analytic: Vec<Case> = o.cases.iter().copied().filter(|&c| c != Case::Sphere).collect();
    if !analytic.is_empty() {
        let _ = writeln!(
            w,
            "Analytic cases, two-way patch error over uniform coarse error (goal <= 1), at the finest resolution \
             and the largest ratio over all the resolutions run on that device:\n"
        );
        let _ =
            writeln!(w, "| case | device | finest | two-way | uniform coarse | ratio | largest ratio (at) | verdict |");
        let _ = writeln!(w, "|---|---|---|---|---|---|---|---|");
        let mut missed = Vec::new();
        for case in analytic {
            let Some((d, res)) = pick(case, Layout::PatchTwoWay, Layout::Coarse) else { continue };
            let ratio_at = |r: usize| {
                let a = get(case, Layout::PatchTwoWay, d, r).filter(|x| x.on_curve())?;
                let b = get(case, Layout::Coarse, d, r).filter(|x| x.on_curve())?;
                Some(a.error / b.error)
            };
            let tw = get(case, Layout::PatchTwoWay, d, res).expect("picked");
            let co = get(case, Layout::Coarse, d, res).expect("picked");
            let (worst, at) = resolutions(case)
                .into_iter()
                .filter_map(|r| ratio_at(r).map(|x| (x, r)))
                .fold((0.0f64, res), |acc, x| if x.0 > acc.0 { x } else { acc });
            let _ = writeln!(
                w,
                "| {} | {} | {} = {res} | {} | {} | {:.2} | {worst:.2} ({} = {at}) | {} |",
                case.name(),
                d.name(),
                case.res_symbol(),
                sci(tw.error),
                sci(co.error),
                tw.error / co.error,
                case.res_symbol(),
                verdict(worst, 1.0, "the largest ratio is")
            );
            if worst > 1.0 {
                missed.push((case, d, res));
            }
        }
        let _ = writeln!(w);
        analytic_why(w, o, fits, &missed);
    }
}

/// Why the sphere's goals were missed, from the run's own numbers.
fn sphere_why(w: &mut String, o: &Outcome, d: Device, res: usize, (ratio, dcd, time): (f64, f64, f64)) {
    let get = |layout: Layout| {
        o.rows.iter().find(|r| r.case == Case::Sphere && r.config == Config { layout, device: d } && r.res == res)
    };
    let cd = |l: Layout| get(l).and_then(|r| r.drag).map_or(f64::NAN, |x| x[1]);
    let (Some(tw), Some(fine)) = (get(Layout::PatchTwoWay), get(Layout::Fine)) else { return };
    if ratio > 1.5 {
        let _ = writeln!(
            w,
            "- Velocity error: missed by {:.2}x; see the C_d item for where the two-way flow differs.",
            ratio / 1.5
        );
    }
    if dcd > 0.01 {
        let (t, f, c) = (cd(Layout::PatchTwoWay), cd(Layout::Fine), cd(Layout::Coarse));
        let share = (t - f) / (c - f);
        let one_way: Vec<String> = [Layout::PatchPopulations, Layout::PatchMoments]
            .iter()
            .filter(|&&l| cd(l).is_finite())
            .map(|&l| format!("{} {:.4} ({:+.2} %)", l.short(), cd(l), 100.0 * (cd(l) / f - 1.0)))
            .collect();
        // The same gap at every D that both ran (the reference included: it has a C_d).
        let at_d = |layout: Layout, r: usize| {
            o.rows
                .iter()
                .find(|x| x.case == Case::Sphere && x.config == Config { layout, device: d } && x.res == r)
                .and_then(|x| x.drag)
                .map(|x| x[1])
        };
        let mut ds: Vec<usize> = o.rows.iter().filter(|x| x.case == Case::Sphere).map(|x| x.res).collect();
        ds.sort();
        ds.dedup();
        let gaps: Vec<String> = ds
            .iter()
            .filter_map(|&r| {
                let (a, b) = (at_d(Layout::PatchTwoWay, r)?, at_d(Layout::Fine, r)?);
                Some(format!("D = {r}: {:+.2} %", 100.0 * (a / b - 1.0)))
            })
            .collect();
        let analytic = match analytic_met(o) {
            Some(true) => {
                "The analytic cases, which have no obstacle, meet their goal, and there two-way coupling leaves the \
                 coarse grid's error outside the patch no larger than alone (see Reading); so the candidate is the coupling next to \
                 the obstacle rather than the coupling as such: the coarse nodes under the patch take the fine \
                 state right beside the coarse grid's own, coarser staircase of the sphere, and what the coarse \
                 grid makes of that reaches the patch through its interface, D/2 from the sphere upstream and to \
                 the sides. These runs do not settle it; a patch with more room around the sphere, or a \
                 restriction that leaves out the coarse nodes next to the coarse obstacle, would."
            }
            _ => {
                "The analytic cases miss their goal too (below): the coupling makes the coarse solution worse, \
                 and that reaches the patch through its interface, D/2 from the sphere upstream and to the sides."
            }
        };
        let _ = writeln!(
            w,
            "- C_d: missed by {:.1}x. The two-way C_d {t:.4} lies {} the uniform fine grid's {f:.4} and the uniform \
             coarse grid's {c:.4} ({:.0} % of the way to the coarse one), while the one-way patches on the same box \
             have {}; two-way against uniform fine on {}: {}; the two-level layout, with two couplings, has \
             C_d {:.4} at this D. The sphere lies wholly inside the patch, so in every patch layout its force is \
             the patch's own momentum exchange; what two-way changes is the coarse grid the patch sits in. {analytic}",
            dcd / 0.01,
            if (t - f) * (t - c) < 0.0 { "between" } else { "outside the range of" },
            100.0 * share,
            one_way.join(" and "),
            d.name(),
            gaps.join(", "),
            cd(Layout::TwoLevel),
        );
    }
    if time > 1.0 / 3.0 {
        let st = &tw.stages;
        let secs_of = |x: std::time::Duration| x.as_secs_f64();
        let coupling = secs_of(st.spatial) + secs_of(st.temporal_rescale) + secs_of(st.restrict);
        let _ = writeln!(
            w,
            "- Wall time: missed by {:.2}x. The two-way run does {:.2} of the uniform fine run's cell updates, so \
             a patch costing only its cells would take about that share of the time; it took {time:.2}x. Of its \
             {} s of stepping, {} s went to the coarse step, {} s to the fine steps and {} s to the coupling \
             ({} s spatial interpolation: 27 coarse nodes per interface node for the tri-quadratic moments, and \
             the interface is {:.0} % of the patch's nodes at this D; {} s temporal interpolation and rescaling; \
             {} s restriction), {:.0} % of the stepping. The uniform fine grid runs at {:.1} MLUPS, the two-way \
             run at {:.1}: the small fine grid and the per-node coupling work do not vectorise as the one big \
             grid does. The ratio falls with D (the interface grows as D^2, the patch as D^3): see the line \
             below for the largest D.",
            time * 3.0,
            tw.updates as f64 / fine.updates as f64,
            secs(tw.step_s),
            secs(secs_of(st.coarse)),
            secs(secs_of(st.fine)),
            secs(coupling),
            secs(secs_of(st.spatial)),
            100.0 * interface_share(res),
            secs(secs_of(st.temporal_rescale)),
            secs(secs_of(st.restrict)),
            100.0 * coupling / tw.step_s,
            fine.updates as f64 / fine.step_s / 1e6,
            tw.updates as f64 / tw.step_s / 1e6,
        );
    }
    let _ = writeln!(w);
}

/// Whether the two-way patch meets the analytic goal (error at most the
/// uniform coarse one) at the finest resolution of every analytic case run.
fn analytic_met(o: &Outcome) -> Option<bool> {
    let mut all = None;
    for &case in o.cases.iter().filter(|&&c| c != Case::Sphere) {
        for d in [Device::CpuF64, Device::CpuF32] {
            let find_at = |l: Layout, r: usize| {
                o.rows.iter().find(|x| x.case == case && x.config == Config { layout: l, device: d } && x.res == r)
            };
            let top = o
                .rows
                .iter()
                .filter(|x| x.case == case && x.config.device == d)
                .map(|x| x.res)
                .filter(|&r| find_at(Layout::PatchTwoWay, r).is_some() && find_at(Layout::Coarse, r).is_some())
                .max();
            if let Some(r) = top {
                let ok = find_at(Layout::PatchTwoWay, r).expect("found").error
                    <= find_at(Layout::Coarse, r).expect("found").error;
                all = Some(all.unwrap_or(true) && ok);
                break;
            }
        }
    }
    all
}

/// The share of the sphere patch's nodes on its interface at resolution `res`.
fn interface_share(res: usize) -> f64 {
    let p = cases::Setup::new(Case::Sphere, res, false).patch;
    let d = p.dims.arr();
    let all = (d[0] * d[1] * d[2]) as f64;
    let inner = ((d[0] - 2) * (d[1] - 2) * (d[2] - 2)) as f64;
    (all - inner) / all
}

/// Why the analytic cases missed, from the run's own numbers.
fn analytic_why(w: &mut String, o: &Outcome, fits: &[Fit], missed: &[(Case, Device, usize)]) {
    if missed.is_empty() {
        return;
    }
    let get = |case: Case, layout: Layout, device: Device, res: usize| {
        o.rows.iter().find(|r| r.case == case && r.config == Config { layout, device } && r.res == res)
    };
    for &(case, d, res) in missed {
        let (Some(tw), Some(co)) = (get(case, Layout::PatchTwoWay, d, res), get(case, Layout::Coarse, d, res)) else {
            continue;
        };
        let order = |l: Layout| find(fits, case, Config { layout: l, device: d }).and_then(|f| f.order);
        let one = get(case, Layout::PatchMoments, d, res).map_or(f64::NAN, |r| r.error / co.error);
        let (ot, oc) = (tw.error_outside.unwrap_or(f64::NAN), co.error_outside.unwrap_or(f64::NAN));
        let kind = match order(Layout::PatchTwoWay) {
            Some(p) if p >= 1.5 => format!(
                "its fitted order is {p:.2} (uniform coarse {:.2}), so the coupling adds a larger second-order error \
                 constant, not a loss of order",
                order(Layout::Coarse).unwrap_or(f64::NAN)
            ),
            Some(p) if p < 0.5 => format!(
                "its fitted order is {p:.2}: the error does not fall with h, a defect rather than a discretisation \
                 error"
            ),
            Some(p) => format!("its fitted order is {p:.2}"),
            None => "no order (one point)".to_string(),
        };
        let _ = writeln!(
            w,
            "- {}, {} = {res}: missed by {:.2}x at this resolution. Outside the patch box, where no patch covers \
             the domain, the two-way run's error is {} against the uniform coarse run's {} ({:.2}x){}; the \
             one-way moment patch on the same box has {:.2}x the coarse error. {}.",
            case.name(),
            case.res_symbol(),
            tw.error / co.error,
            sci(ot),
            sci(oc),
            ot / oc,
            if ot > oc {
                ": two-way coupling makes the coarse grid's own solution worse, and the patch, driven by it through \
                 its interface, follows"
            } else {
                ": the coarse grid outside is no worse than alone, so the excess is made inside the patch box"
            },
            one,
            capitalise(&kind)
        );
    }
    let _ = writeln!(
        w,
        "\nWhy the restriction adds error is not settled by these runs. It is exact for uniform states and for the \
         equilibrium of a linear field, and coarse -> fine -> coarse returns a state to round-off (tests/two_way.rs), \
         so what it adds comes from states that vary across the patch: the fine non-equilibrium part, rescaled by \
         n tau_c / tau_f and written next to coarse nodes that computed their own, and the band between the \
         interface and the restricted nodes, where coarse values of the coarse grid's own making meet restricted \
         ones (docs/numerics.md). In the analytic cases the patch box is a quarter (Taylor-Green) or half (shear \
         wave, channel) of the domain, so the error the coarse grid makes outside it reaches the patch from every side; the goal is \
         lbm-core's to meet, and these rows are its measurement.\n"
    );
}

/// Seconds with three significant digits or so.
fn secs(v: f64) -> String {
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
            "The reference is the CPU f32 uniform fine run at the largest D (its own error is 0 by definition \
             and it is not a point of any fit). Schiller-Naumann, C_d = 24/Re (1 + 0.15 Re^0.687) = {sn:.3} at \
             Re = {SP_RE}, is for an unbounded sphere in uniform flow; this sphere is confined (D / width = 1/4) \
             and meets the flow between no-slip walls, which raises the drag: the C_d / C_d,SN column is that \
             deviation, reported as measured, not corrected. (For scale only: the creeping-flow wall factor of \
             a sphere on the axis of a circular tube of the same diameter ratio is about 2, Haberman and Sayre \
             1958; a square duct at Re = {SP_RE} is neither.) \"C_d change\" is C_d at the end against C_d at 90 % \
             of the run: how far from steady the drag still is. It is not steady: the fluid starts at U \
             everywhere, and the layers on the channel walls grow on their diffusion time W^2 / nu = {wall:.0} D \
             coarse steps (W = 4 D), {ratio:.0} times the run; the comparisons are at the same physical time in \
             every run, which the velocity error and C_d against the reference need, and the correlation does \
             not.\n",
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
        let _ = write!(w, " C_d | C_d / C_d,SN | C_d change, last 10 % |");
    } else {
        let _ = write!(w, " error outside the patch box |");
    }
    let _ = writeln!(w);
    let _ = writeln!(w, "|---|---|---|---|---|---|---|---|---|{}", if sphere { "---|---|---|" } else { "---|" });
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
            let _ = write!(w, " {:.3} | {:.2} | {:+.2e} |", d[1], d[1] / sn, d[1] / d[0] - 1.0);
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

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next().map_or(String::new(), |f| f.to_uppercase().chain(c).collect())
}
