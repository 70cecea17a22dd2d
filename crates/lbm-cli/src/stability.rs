//! `lbm stability`: where flow past a sphere stays stable, over (tau, inlet
//! velocity), for BGK, TRT and regularised BGK, on a uniform grid and with a
//! patch of ratio 2 or 4 around the sphere. Each case runs a fixed number of
//! coarse steps under the solver's own instability checks (default
//! [`RunParams`]); the first check that fires is what the map records.
//! Writes `stability.md`, `stability.csv` and `img/stability.png` under
//! `--out`, all at the end and each through a temporary name.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use lbm_core::prelude::*;
use lbm_core::refine::{PatchId, PatchSchedule, PatchSpec, Refined, tau_fine};
use lbm_core::solver::{CheckState, check_diagnostics};

use crate::plot;

type B = CpuBackend<D3Q19, f32>;

/// Arguments of `lbm stability`.
#[derive(clap::Args)]
pub struct Args {
    /// Output folder: writes stability.md, stability.csv and img/stability.png there.
    #[arg(long, default_value = "docs")]
    out: PathBuf,
    /// Coarse steps a case must survive to count as stable [default: 1000, or 50 with --quick].
    #[arg(long)]
    steps: Option<u64>,
    /// Cases run at once, each on one thread; 1 runs them one after another,
    /// each step on every rayon thread [default: the hardware threads].
    #[arg(long)]
    jobs: Option<usize>,
    /// A 2 x 2 map per configuration with few steps (seconds; for tests).
    #[arg(long)]
    quick: bool,
}

/// Channel, coarse cells (x along the flow).
const DIMS: [usize; 3] = [32, 16, 16];
/// Sphere centre (coarse units): a third of the way down the channel, on its axis.
const CENTER: [f64; 3] = [10.0, 7.5, 7.5];
/// Sphere radius, coarse cells.
const RADIUS: f64 = 3.0;
/// Lower corner of the patch (coarse units): a multiple of 1/4, so on the fine lattice for n = 2 and 4.
const PATCH_LO: [f64; 3] = [6.0, 3.5, 3.5];
/// Coarse cells the patch spans per axis: [6, 14] x [3.5, 11.5]^2 holds the
/// sphere ([7, 13] x [4.5, 10.5]^2) with a coarse cell to spare on every side.
const PATCH_SPAN: [usize; 3] = [8, 8, 8];
/// TRT's magic parameter: 1/4, the usual stability choice.
const TRT_MAGIC: f64 = 0.25;

/// tau values of the full map: tau - 1/2 from 1e-4 to 0.3, about three per decade.
const TAUS: [f64; 8] = [0.5001, 0.5003, 0.501, 0.503, 0.51, 0.53, 0.6, 0.8];
/// Inlet velocities of the full map (lattice units; c_s = 0.577).
const US: [f64; 6] = [0.02, 0.05, 0.1, 0.15, 0.2, 0.3];
/// The `--quick` map: the extremes of both axes.
const QUICK_TAUS: [f64; 2] = [0.5001, 0.8];
const QUICK_US: [f64; 2] = [0.05, 0.3];

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Model {
    Bgk,
    Trt,
    Regularized,
}

impl Model {
    const ALL: [Model; 3] = [Model::Bgk, Model::Trt, Model::Regularized];
    fn collision(self) -> Collision {
        match self {
            Model::Bgk => Collision::Bgk,
            Model::Trt => Collision::Trt { magic: TRT_MAGIC },
            Model::Regularized => Collision::Regularized,
        }
    }
    fn name(self) -> &'static str {
        match self {
            Model::Bgk => "BGK",
            Model::Trt => "TRT",
            Model::Regularized => "regularised",
        }
    }
    fn csv(self) -> &'static str {
        match self {
            Model::Bgk => "bgk",
            Model::Trt => "trt",
            Model::Regularized => "regularized",
        }
    }
}

/// Uniform: the coarse grid alone; otherwise the same grid with a patch of this ratio.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
struct Config {
    ratio: Option<usize>,
}

impl Config {
    const ALL: [Config; 3] = [Config { ratio: None }, Config { ratio: Some(2) }, Config { ratio: Some(4) }];
    fn name(self) -> String {
        match self.ratio {
            None => "uniform".into(),
            Some(n) => format!("patch n = {n}"),
        }
    }
    fn csv(self) -> String {
        match self.ratio {
            None => "uniform".into(),
            Some(n) => format!("n{n}"),
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Case {
    model: Model,
    config: Config,
    tau: f64,
    u: f64,
}

/// Which check stopped a run, from the solver's `quantity` text.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Kind {
    /// A NaN or Inf population.
    NonFinite,
    /// max |u| above `max_speed` (c_s).
    Speed,
    /// Early warning: a population below `min_population`.
    Negative,
    /// Early warning: max |u| grew too fast between checks.
    Growth,
    /// A check this command does not know by name.
    Other,
}

impl Kind {
    fn of(quantity: &str) -> Kind {
        if quantity.contains("NaN") {
            Kind::NonFinite
        } else if quantity.starts_with("|u|") {
            Kind::Speed
        } else if quantity.starts_with("population") {
            Kind::Negative
        } else if quantity.starts_with("growth") {
            Kind::Growth
        } else {
            Kind::Other
        }
    }
    /// One-letter code used in the tables.
    fn code(self) -> &'static str {
        match self {
            Kind::NonFinite => "n",
            Kind::Speed => "u",
            Kind::Negative => "p",
            Kind::Growth => "g",
            Kind::Other => "?",
        }
    }
    fn csv(self) -> &'static str {
        match self {
            Kind::NonFinite => "nan",
            Kind::Speed => "speed",
            Kind::Negative => "negative_population",
            Kind::Growth => "growth",
            Kind::Other => "other",
        }
    }
    fn describe(self) -> &'static str {
        match self {
            Kind::NonFinite => "NaN or Inf population",
            Kind::Speed => "max |u| above c_s",
            Kind::Negative => "early warning: a population below -0.05",
            Kind::Growth => "early warning: max |u| grew more than 4x between checks",
            Kind::Other => "another check",
        }
    }
    fn rgb(self) -> (u8, u8, u8) {
        match self {
            Kind::NonFinite => (64, 0, 75),
            Kind::Speed => (140, 20, 30),
            Kind::Negative => (215, 48, 39),
            Kind::Growth => (253, 174, 97),
            Kind::Other => (150, 150, 150),
        }
    }
}

#[derive(Clone, Debug)]
enum Outcome {
    Stable {
        /// Largest Mach number over all grids after the last step.
        max_mach: f64,
    },
    Unstable {
        step: u64,
        grid: GridId,
        cell: [usize; 3],
        kind: Kind,
        quantity: String,
        value: f64,
    },
}

#[derive(Clone, Debug)]
struct CaseResult {
    case: Case,
    outcome: Outcome,
    /// The solver's set-up warnings (Mach above 0.3).
    warned: bool,
    wall_s: f64,
}

impl CaseResult {
    fn stable(&self) -> bool {
        matches!(self.outcome, Outcome::Stable { .. })
    }
    /// The table symbol: `ok`, or the stop step, the check's code and `*` when a patch failed.
    fn symbol(&self) -> String {
        match &self.outcome {
            Outcome::Stable { .. } => "ok".into(),
            Outcome::Unstable { step, grid, kind, .. } => {
                format!("{step} {}{}", kind.code(), if matches!(grid, GridId::Patch(_)) { "*" } else { "" })
            }
        }
    }
}

struct Plan {
    taus: Vec<f64>,
    us: Vec<f64>,
    steps: u64,
}

/// Runs `lbm stability`.
pub fn run(args: Args) -> ExitCode {
    let steps = args.steps.unwrap_or(if args.quick { 50 } else { 1000 });
    if steps == 0 {
        eprintln!("error: --steps = 0: must be at least 1");
        return ExitCode::from(2);
    }
    let jobs = args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        eprintln!("error: --jobs = 0: must be at least 1");
        return ExitCode::from(2);
    }
    if let Err(e) = crate::plot::check_out_dir(&args.out) {
        eprintln!("error: --out = {}: {e}", args.out.display());
        return ExitCode::from(2);
    }
    let plan = if args.quick {
        Plan { taus: QUICK_TAUS.to_vec(), us: QUICK_US.to_vec(), steps }
    } else {
        Plan { taus: TAUS.to_vec(), us: US.to_vec(), steps }
    };
    let command = std::iter::once("lbm".to_string()).chain(std::env::args().skip(1)).collect::<Vec<_>>().join(" ");
    let cases: Vec<Case> = Model::ALL
        .iter()
        .flat_map(|&model| {
            let plan = &plan;
            Config::ALL.iter().flat_map(move |&config| {
                plan.taus.iter().flat_map(move |&tau| plan.us.iter().map(move |&u| Case { model, config, tau, u }))
            })
        })
        .collect();
    let how = if jobs == 1 {
        format!("one at a time, each step on {} threads", rayon::current_num_threads())
    } else {
        format!("{jobs} at a time, one thread each")
    };
    eprintln!(
        "lbm stability: {} cases ({} tau x {} u x 3 models x 3 grids), {} coarse steps each, {how}",
        cases.len(),
        plan.taus.len(),
        plan.us.len(),
        plan.steps,
    );
    let t0 = Instant::now();
    let results = match run_all(&cases, plan.steps, jobs) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let total_s = t0.elapsed().as_secs_f64();
    let run = Run { total_s, how };
    eprintln!("all cases in {total_s:.1} s");
    let csv = csv_text(&results, plan.steps);
    let md = markdown(&plan, &results, &command, &run);
    let png = match draw_png(&plan, &results) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: drawing the map: {e}");
            return ExitCode::from(1);
        }
    };
    match write_outputs(&args.out, &md, &csv, png) {
        Ok(paths) => {
            for p in paths {
                eprintln!("wrote {}", p.display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

/// Wall time and how the cases were spread over threads.
struct Run {
    total_s: f64,
    how: String,
}

/// Runs every case, `jobs` at a time, in the order given; progress on stderr.
fn run_all(cases: &[Case], steps: u64, jobs: usize) -> Result<Vec<CaseResult>, String> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let done = AtomicUsize::new(0);
    let one = |c: &Case| -> Result<CaseResult, String> {
        // Several cases at once: one thread each (no pool sharing, no per-step
        // synchronisation). The results are bit-identical for any thread count.
        let backend = if jobs == 1 { Ok(B::new()) } else { B::with_threads(1) };
        let r = backend
            .and_then(|b| run_case(b, c, steps))
            .map_err(|e| format!("{} {} tau = {} u = {}: {e}", c.model.name(), c.config.name(), c.tau, c.u))?;
        let k = done.fetch_add(1, Ordering::Relaxed) + 1;
        eprintln!(
            "  [{k:>3}/{}] {:<11} {:<11} tau {:<6} u {:<4}: {:<8} {:.2} s",
            cases.len(),
            c.model.name(),
            c.config.name(),
            c.tau,
            c.u,
            r.symbol(),
            r.wall_s
        );
        Ok(r)
    };
    if jobs == 1 {
        return cases.iter().map(one).collect();
    }
    // Plain threads taking the next case from a shared counter, the costly
    // refined cases first so that no thread is left alone with one at the end.
    // (Not a rayon pool over the cases: a worker blocked in a case's own pool
    // would steal the next case onto its stack, and so on, until it overflows.)
    let mut order: Vec<usize> = (0..cases.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(cases[i].config.ratio.unwrap_or(1)));
    let next = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<Result<CaseResult, String>>>> = cases.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|sc| {
        for _ in 0..jobs.min(cases.len()) {
            sc.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&i) = order.get(k) else { break };
                    let r = one(&cases[i]);
                    let failed = r.is_err();
                    *slots[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
                    if failed {
                        // Let the other threads run out of cases.
                        next.store(order.len(), Ordering::Relaxed);
                    }
                }
            });
        }
    });
    let mut out = Vec::with_capacity(cases.len());
    for s in slots {
        match s.into_inner().unwrap_or_else(|p| p.into_inner()) {
            Some(Ok(r)) => out.push(r),
            Some(Err(e)) => return Err(e),
            None => return Err("a case was not run (another one failed first)".into()),
        }
    }
    Ok(out)
}

fn patch_spec(n: usize) -> PatchSpec {
    // The map's patch rows are the paper's one-way scheme (the coarse grid
    // is the uniform run's, which the stability test relies on).
    PatchSpec::paper(PATCH_LO, Dims::new(PATCH_SPAN[0] * n + 1, PATCH_SPAN[1] * n + 1, PATCH_SPAN[2] * n + 1), n)
}

/// The channel: velocity inlet at x = 0, pressure outlet at x = max,
/// periodic across the flow, a fixed sphere; the fluid at the inlet velocity
/// everywhere at step 0 (an impulsive start).
fn channel(backend: B, c: &Case) -> Result<(Simulation<B>, bool), LbmError> {
    let spec = GridSpec::new(
        Dims::new(DIMS[0], DIMS[1], DIMS[2]),
        c.tau,
        Boundaries::periodic()
            .with(Face::XMin, FaceBc::Inlet { velocity: [c.u, 0.0, 0.0] })
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
    )
    .with_collision(c.model.collision());
    let sphere = Obstacle::fixed(Shape::Sphere { center: CENTER, radius: RADIUS });
    let mut s = Simulation::new(backend, spec, vec![sphere], RunParams::default())?;
    let warned = !s.warnings().is_empty();
    s.set_equilibrium(|_| (1.0, [c.u, 0.0, 0.0]))?;
    Ok((s, warned))
}

fn run_case(backend: B, c: &Case, steps: u64) -> Result<CaseResult, LbmError> {
    let (sim, warned) = channel(backend, c)?;
    let mut r = Refined::new(sim);
    let patch = match c.config.ratio {
        Some(n) => Some(r.add_patch(patch_spec(n), None, PatchSchedule::ALWAYS)?),
        None => None,
    };
    let t0 = Instant::now();
    let mut outcome = None;
    for _ in 0..steps {
        match r.step() {
            Ok(()) => {}
            Err(LbmError::Unstable { step, grid, cell, quantity, value }) => {
                outcome = Some(Outcome::Unstable { step, grid, cell, kind: Kind::of(&quantity), quantity, value });
                break;
            }
            Err(e) => return Err(e),
        }
    }
    let outcome = match outcome {
        Some(o) => o,
        None => last_check(&r, patch)?,
    };
    Ok(CaseResult { case: *c, outcome, warned, wall_s: t0.elapsed().as_secs_f64() })
}

/// The checks once more after the last step (a run whose length is not a
/// multiple of `check_every` would otherwise end unchecked); fresh growth
/// state, so only NaN, speed and negative populations can fire here.
fn last_check(r: &Refined<B>, patch: Option<PatchId>) -> Result<Outcome, LbmError> {
    let params = RunParams::default();
    let step = r.time();
    let mut grids = vec![(GridId::Coarse, r.coarse().spec().clone(), r.coarse().diagnostics()?)];
    if let Some(id) = patch
        && let (Some(spec), Some(d)) = (r.patch_spec(id), r.patch_diagnostics(id)?)
    {
        grids.push((GridId::Patch(id.0), spec.clone(), d));
    }
    let mut max_mach: f64 = 0.0;
    for (g, spec, d) in &grids {
        if let Err(LbmError::Unstable { step, grid, cell, quantity, value }) =
            check_diagnostics(d, spec, step, *g, &params, &mut CheckState::default())
        {
            return Ok(Outcome::Unstable { step, grid, cell, kind: Kind::of(&quantity), quantity, value });
        }
        max_mach = max_mach.max(d.max_mach());
    }
    Ok(Outcome::Stable { max_mach })
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
}

fn csv_text(results: &[CaseResult], steps: u64) -> String {
    let mut s = String::from(
        "model,grid,ratio,tau,tau_fine,u,mach,steps_run,stable,stop_step,failed_grid,cell_x,cell_y,cell_z,\
         check,quantity,value,max_mach,mach_warning,wall_s\n",
    );
    for r in results {
        let c = &r.case;
        let mut f: Vec<String> = vec![
            c.model.csv().into(),
            c.config.csv(),
            c.config.ratio.unwrap_or(1).to_string(),
            c.tau.to_string(),
            c.config.ratio.map_or(String::new(), |n| round_sig(tau_fine(c.tau, n), 6).to_string()),
            c.u.to_string(),
            format!("{:.4}", c.u / lbm_core::grid::CS),
        ];
        match &r.outcome {
            Outcome::Stable { max_mach } => {
                f.extend([steps.to_string(), "true".into()]);
                f.extend(std::iter::repeat_n(String::new(), 8));
                f.push(format!("{max_mach:.4}"));
            }
            Outcome::Unstable { step, grid, cell, kind, quantity, value } => {
                let g = match grid {
                    GridId::Coarse => "coarse".to_string(),
                    GridId::Patch(i) => format!("patch{i}"),
                };
                f.extend([step.to_string(), "false".into(), step.to_string(), g]);
                f.extend(cell.iter().map(|x| x.to_string()));
                f.extend([kind.csv().into(), csv_field(quantity), format!("{value:.4e}"), String::new()]);
            }
        }
        f.extend([r.warned.to_string(), format!("{:.3}", r.wall_s)]);
        let _ = writeln!(s, "{}", f.join(","));
    }
    s
}

/// `x` rounded to `digits` significant digits (tau_f = 0.5004 rather than 0.5003999999999999).
fn round_sig(x: f64, digits: i32) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let p = 10f64.powi(digits - 1 - x.abs().log10().floor() as i32);
    (x * p).round() / p
}

fn find(results: &[CaseResult], m: Model, cfg: Config, tau: f64, u: f64) -> Option<&CaseResult> {
    results.iter().find(|r| r.case.model == m && r.case.config == cfg && r.case.tau == tau && r.case.u == u)
}

/// The smallest tau of the map from which every larger tau is stable at this u, if any.
fn boundary(results: &[CaseResult], taus: &[f64], m: Model, cfg: Config, u: f64) -> Option<f64> {
    let mut best = None;
    for &tau in taus.iter().rev() {
        match find(results, m, cfg, tau, u) {
            Some(r) if r.stable() => best = Some(tau),
            _ => break,
        }
    }
    best
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{cpu}, {threads} hardware threads, {} rayon threads", rayon::current_num_threads())
}

/// Today's date (UTC), from the system clock.
fn today() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    // Days since 1970-01-01 to a civil date (the proleptic Gregorian calendar).
    let z = (secs / 86_400) as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

fn fmt_tau(t: Option<f64>) -> String {
    t.map_or("none".into(), |t| format!("{t}"))
}

fn markdown(plan: &Plan, results: &[CaseResult], command: &str, run: &Run) -> String {
    let mut s = String::new();
    let w = &mut s;
    let ncell = plan.taus.len() * plan.us.len();
    let _ = writeln!(w, "# Stability map: flow past a sphere\n");
    let _ = writeln!(
        w,
        "Produced by `{command}` (from the workspace root: `cargo run --release -p lbm-cli -- stability{}`), {} on {}. \
         All {} cases took {:.0} s of wall time, {} (the per-table times below are the sums of the cases' own \
         times). Tables, CSV (`stability.csv`) and figure (`img/stability.png`) all come from that one run.\n",
        command.strip_prefix("lbm stability").unwrap_or(""),
        today(),
        machine(),
        results.len(),
        run.total_s,
        run.how
    );
    let _ = writeln!(w, "## Set-up\n");
    let _ = writeln!(
        w,
        "- Channel of {}x{}x{} coarse cells; velocity inlet at x = 0 (`u = (u_in, 0, 0)`), pressure outlet \
         (`rho = 1`) at x = {}, periodic in y and z (a sphere in a square array, no side walls); a fixed sphere \
         of radius {RADIUS} at ({}, {}, {}), half-way bounce-back. The fluid starts at the inlet velocity \
         everywhere (an impulsive start). Side walls were left out on purpose: with them (the boundaries of \
         `scenes/fig5.toml`), the core of the duct speeds up towards twice the mean as the wall layers grow, and \
         at u_in = 0.3, tau = 0.8 every model and grid passed c_s by step 100, so the walls, not the sphere, \
         would have set the map's right edge.",
        DIMS[0],
        DIMS[1],
        DIMS[2],
        DIMS[0] - 1,
        CENTER[0],
        CENTER[1],
        CENTER[2]
    );
    let _ = writeln!(
        w,
        "- Refined: the same coarse grid with one patch, ratio n = 2 or 4, over [{}, {}] x [{}, {}] x [{}, {}] \
         (coarse units), which holds the sphere with a coarse cell to spare on every side \
         ({} and {} fine nodes). n fine substeps per coarse step. **tau is the coarse tau**; the patch runs at \
         `tau_f = n (tau - 1/2) + 1/2` (eq. 3), the same viscosity.",
        PATCH_LO[0],
        PATCH_LO[0] + PATCH_SPAN[0] as f64,
        PATCH_LO[1],
        PATCH_LO[1] + PATCH_SPAN[1] as f64,
        PATCH_LO[2],
        PATCH_LO[2] + PATCH_SPAN[2] as f64,
        patch_spec(2).dims.cells(),
        patch_spec(4).dims.cells()
    );
    let _ = writeln!(
        w,
        "- Collision: BGK; TRT with Lambda = 1/4; regularised BGK (see `docs/numerics.md`). A patch uses the \
         coarse grid's operator. CPU backend, f32, D3Q19, the paper's interpolation (populations)."
    );
    let _ = writeln!(
        w,
        "- Each case runs {} coarse steps under the solver's default checks (`RunParams::default()`, what `lbm run` \
         uses): every 50 steps on every grid, NaN/Inf, then max |u| > c_s, then a population below -0.05, then \
         max |u| growing more than 4x between checks once above 0.1; once more after the last step. A case is \
         *stable* if none fires. Stop steps are therefore multiples of 50.",
        plan.steps
    );
    let warned: Vec<String> = plan
        .us
        .iter()
        .filter(|&&u| results.iter().any(|r| r.case.u == u && r.warned))
        .map(|u| format!("{u}"))
        .collect();
    let _ = writeln!(
        w,
        "- tau = {}; u_in = {} (Mach {:.3} to {:.3}). The solver warns at set-up above Mach 0.3 (u > 0.173){}.\n",
        plan.taus.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(", "),
        plan.us.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(", "),
        plan.us[0] / lbm_core::grid::CS,
        plan.us[plan.us.len() - 1] / lbm_core::grid::CS,
        if warned.is_empty() {
            String::new()
        } else {
            format!(": u = {} here, marked † in the tables", warned.join(", "))
        }
    );

    // Reading.
    let _ = writeln!(w, "## Reading\n");
    reading(w, plan, results);

    // Boundary summary.
    let _ = writeln!(w, "## Smallest stable tau\n");
    let _ = writeln!(
        w,
        "The smallest tau of the map from which every larger tau in the map is stable for {} steps, per inlet \
         velocity (`none`: not even tau = {}).\n",
        plan.steps,
        plan.taus[plan.taus.len() - 1]
    );
    let _ = write!(w, "| model | grid |");
    for u in &plan.us {
        let _ = write!(w, " u = {u} |");
    }
    let _ = write!(w, "\n|---|---|");
    for _ in &plan.us {
        let _ = write!(w, "---|");
    }
    let _ = writeln!(w);
    for m in Model::ALL {
        for cfg in Config::ALL {
            let _ = write!(w, "| {} | {} |", m.name(), cfg.name());
            for &u in &plan.us {
                let _ = write!(w, " {} |", fmt_tau(boundary(results, &plan.taus, m, cfg, u)));
            }
            let _ = writeln!(w);
        }
    }
    let _ = writeln!(w);

    // Per-configuration tables.
    let _ = writeln!(w, "## Maps\n");
    let _ = writeln!(
        w,
        "One table per model and grid; rows tau (coarse), columns u_in. `ok`: stable for {} steps. Otherwise the \
         step at which a check stopped the run and which check: `p` {}; `g` {}; `u` {}; `n` {}. A `*` means it \
         fired on the patch, none means on the coarse grid. Cases stable/total: counted over the {ncell} cells \
         of each table.\n",
        plan.steps,
        Kind::Negative.describe(),
        Kind::Growth.describe(),
        Kind::Speed.describe(),
        Kind::NonFinite.describe()
    );
    for m in Model::ALL {
        for cfg in Config::ALL {
            let n_ok = results.iter().filter(|r| r.case.model == m && r.case.config == cfg && r.stable()).count();
            let secs: f64 =
                results.iter().filter(|r| r.case.model == m && r.case.config == cfg).map(|r| r.wall_s).sum();
            let _ = writeln!(w, "### {}, {} ({n_ok}/{ncell} stable, {secs:.0} s)\n", m.name(), cfg.name());
            let _ = write!(w, "| tau \\ u |");
            for &u in &plan.us {
                let dagger = if warned.contains(&format!("{u}")) { " †" } else { "" };
                let _ = write!(w, " {u}{dagger} |");
            }
            let _ = write!(w, "\n|---|");
            for _ in &plan.us {
                let _ = write!(w, "---|");
            }
            let _ = writeln!(w);
            for &tau in &plan.taus {
                match cfg.ratio {
                    Some(n) => {
                        let _ = write!(w, "| {tau} (tau_f {}) |", round_sig(tau_fine(tau, n), 4));
                    }
                    None => {
                        let _ = write!(w, "| {tau} |");
                    }
                }
                for &u in &plan.us {
                    let sym = find(results, m, cfg, tau, u).map_or("-".into(), CaseResult::symbol);
                    let _ = write!(w, " {sym} |");
                }
                let _ = writeln!(w);
            }
            let _ = writeln!(w);
        }
    }
    s
}

/// Where a failed run's check fired: position in coarse units, distance
/// from the sphere's surface (coarse cells) and, on a patch, fine cells from
/// its interface layer (0: on it).
fn failure_site(r: &CaseResult) -> Option<([f64; 3], f64, Option<usize>)> {
    let Outcome::Unstable { grid, cell, .. } = &r.outcome else { return None };
    let (pos, edge) = match (grid, r.case.config.ratio) {
        (GridId::Patch(_), Some(n)) => {
            let d = patch_spec(n).dims.arr();
            let pos = std::array::from_fn(|a| PATCH_LO[a] + cell[a] as f64 / n as f64);
            (pos, (0..3).map(|a| cell[a].min(d[a] - 1 - cell[a])).min())
        }
        _ => (cell.map(|c| c as f64), None),
    };
    let dist = (0..3).map(|a| (pos[a] - CENTER[a]).powi(2)).sum::<f64>().sqrt() - RADIUS;
    Some((pos, dist, edge))
}

fn kind_of(r: &CaseResult) -> Option<Kind> {
    match r.outcome {
        Outcome::Unstable { kind, .. } => Some(kind),
        Outcome::Stable { .. } => None,
    }
}

fn step_of(r: &CaseResult) -> Option<u64> {
    match r.outcome {
        Outcome::Unstable { step, .. } => Some(step),
        Outcome::Stable { .. } => None,
    }
}

/// The short reading above the tables, from the numbers of this run.
fn reading(w: &mut String, plan: &Plan, results: &[CaseResult]) {
    let uni = Config { ratio: None };
    let of = |m: Model, cfg: Config| results.iter().filter(move |r| r.case.model == m && r.case.config == cfg);
    let count = |m: Model, cfg: Config| of(m, cfg).filter(|r| r.stable()).count();
    let ncell = plan.taus.len() * plan.us.len();
    let _ = writeln!(
        w,
        "- **Stable cases** out of {ncell}, uniform / n = 2 / n = 4: {}.",
        Model::ALL
            .iter()
            .map(|&m| format!(
                "{} {} / {} / {}",
                m.name(),
                count(m, uni),
                count(m, Config::ALL[1]),
                count(m, Config::ALL[2])
            ))
            .collect::<Vec<_>>()
            .join("; ")
    );
    let per_u = |m: Model, cfg: Config| {
        plan.us.iter().map(|&u| fmt_tau(boundary(results, &plan.taus, m, cfg, u))).collect::<Vec<_>>().join(", ")
    };
    let us = plan.us.iter().map(|u| u.to_string()).collect::<Vec<_>>().join(", ");
    let _ = writeln!(w, "- **Smallest stable tau on the uniform grid**, at u = {us}:");
    for m in Model::ALL {
        let _ = writeln!(w, "  {}: {};", m.name(), per_u(m, uni));
    }
    let monotone = Model::ALL.iter().all(|&m| {
        let b: Vec<f64> =
            plan.us.iter().map(|&u| boundary(results, &plan.taus, m, uni, u).unwrap_or(f64::INFINITY)).collect();
        b.windows(2).all(|p| p[0] <= p[1])
    });
    if monotone {
        let _ = writeln!(
            w,
            "  for every model the boundary moves to larger tau (or stays) as u grows: a smaller viscosity and a \
             larger speed both raise the grid Reynolds number `u dx / nu = 3 u / (tau - 1/2)`."
        );
    }
    // Where the coarse grid failed: only the population warning's cell is
    // where it starts; a NaN is reported at the lowest-index cell holding one,
    // and |u| far past c_s has already spread.
    let early: Vec<&CaseResult> =
        results.iter().filter(|r| r.case.config == uni && kind_of(r) == Some(Kind::Negative)).collect();
    if !early.is_empty() {
        let near = early.iter().filter_map(|r| failure_site(r)).filter(|s| s.1 <= 1.0).count();
        let front = early.iter().filter_map(|r| failure_site(r)).filter(|s| s.1 <= 1.0 && s.0[0] <= CENTER[0]).count();
        let speed = |m: Model| of(m, uni).filter(|r| kind_of(r) == Some(Kind::Speed)).count();
        let fails = |m: Model| of(m, uni).filter(|r| !r.stable()).count();
        let _ = write!(
            w,
            "- **Where** (uniform): the population early warning stopped {} runs, and in {near} of them its cell \
             lies within one coarse cell of the sphere's surface ({front} on the upstream half){}. The other checks \
             say less about the place: a NaN is reported at the lowest-index cell holding one, and |u| far above \
             c_s means the blow-up has spread between two checks",
            early.len(),
            if 2 * near > early.len() { ": that is where the runs go first" } else { "" }
        );
        if 2 * speed(Model::Trt) > fails(Model::Trt) {
            let _ = write!(
                w,
                "; the latter is how most TRT runs end ({} of its {} failures, against {} of BGK's {} and {} of \
                 regularised's {})",
                speed(Model::Trt),
                fails(Model::Trt),
                speed(Model::Bgk),
                fails(Model::Bgk),
                speed(Model::Regularized),
                fails(Model::Regularized)
            );
        }
        let _ = writeln!(w, ".");
    }
    let below: usize = Model::ALL
        .iter()
        .flat_map(|&m| Config::ALL.iter().map(move |&c| (m, c)))
        .map(|(m, cfg)| {
            plan.us
                .iter()
                .map(|&u| {
                    let b = boundary(results, &plan.taus, m, cfg, u).unwrap_or(f64::INFINITY);
                    of(m, cfg).filter(|r| r.case.u == u && r.case.tau < b && r.stable()).count()
                })
                .sum::<usize>()
        })
        .sum();
    let _ = writeln!(
        w,
        "- Stable cells below a column's smallest stable tau (an island of stability under a failing cell), \
         over all nine maps: {below}."
    );
    // BGK against the other two.
    let rescued = |m: Model| {
        of(Model::Bgk, uni)
            .filter(|r| !r.stable())
            .filter(|r| find(results, m, uni, r.case.tau, r.case.u).is_some_and(CaseResult::stable))
            .count()
    };
    let bgk_fail = of(Model::Bgk, uni).filter(|r| !r.stable()).count();
    let _ = writeln!(
        w,
        "- **BGK against TRT and regularised** (uniform): of the {bgk_fail} cases where BGK fails, TRT survives \
         {} and regularised BGK {}; where BGK survives, TRT fails in {} and regularised BGK in {}.",
        rescued(Model::Trt),
        rescued(Model::Regularized),
        worse(results, Model::Trt, uni),
        worse(results, Model::Regularized, uni),
    );
    if count(Model::Trt, uni) < count(Model::Bgk, uni) {
        let tm = |tau: f64| 0.5 + TRT_MAGIC / (tau - 0.5);
        let _ = writeln!(
            w,
            "  TRT with a fixed Lambda = 1/4 does worse than BGK here. Its antisymmetric relaxation time is \
             `tau- = 1/2 + Lambda / (tau - 1/2)`: {:.1} at tau = {}, {:.1} at tau = {}, so near 1/2 the odd \
             non-conserved moments are hardly relaxed at all, and the staircase sphere and the impulsive start \
             feed them. That is a likely reason, not a measured one; the cavity in `tests/collision_models.rs` \
             shows the opposite ranking, so the ranking depends on the flow.",
            tm(plan.taus[0]),
            plan.taus[0],
            tm(plan.taus[plan.taus.len() - 1]),
            plan.taus[plan.taus.len() - 1]
        );
    }
    // Refinement against uniform.
    let mut same_coarse = 0usize;
    let mut coarse_fail = 0usize;
    let mut patch_first = Vec::new();
    let mut refined_gain = 0usize;
    for r in results.iter().filter(|r| r.case.config.ratio.is_some()) {
        let Some(u) = find(results, r.case.model, uni, r.case.tau, r.case.u) else { continue };
        if r.stable() && !u.stable() {
            refined_gain += 1;
        }
        match (&r.outcome, &u.outcome) {
            (Outcome::Unstable { grid: GridId::Coarse, step: a, .. }, uo) => {
                coarse_fail += 1;
                if matches!(uo, Outcome::Unstable { step: b, .. } if b == a) {
                    same_coarse += 1;
                }
            }
            (Outcome::Unstable { grid: GridId::Patch(_), .. }, uo) => patch_first.push((r, uo.clone())),
            _ => {}
        }
    }
    let _ = writeln!(
        w,
        "- **Refinement cannot widen the stable region** (one-way coupling): the coarse grid never reads the patch, \
         so it runs exactly as in the uniform case. Of the {coarse_fail} refined runs that the coarse grid \
         stopped, {same_coarse} stopped at the uniform run's step; refined runs stable where the uniform one is \
         not: {refined_gain}. A patch can only narrow the region, by failing first."
    );
    if patch_first.is_empty() {
        let _ = writeln!(
            w,
            "- No patch ever fired first: refinement leaves the boundary where the coarse grid puts it, for both \
             n = 2 and n = 4. The patch is the safer grid: its tau_f - 1/2 = n (tau - 1/2) is n times farther \
             from 1/2, and its grid Reynolds number `u dx_f / nu_f` (fine lattice units) is n times smaller, at \
             the same Mach number."
        );
    } else {
        let stable_uni = patch_first.iter().filter(|(_, o)| matches!(o, Outcome::Stable { .. })).count();
        let mut later: Vec<u64> = patch_first
            .iter()
            .filter_map(|(r, o)| match o {
                Outcome::Unstable { step, .. } => step_of(r).map(|s| step.saturating_sub(s)),
                Outcome::Stable { .. } => None,
            })
            .collect();
        later.sort_unstable();
        let mut by_cfg = Vec::new();
        for m in Model::ALL {
            for n in [2usize, 4] {
                let mut taus: Vec<f64> = patch_first
                    .iter()
                    .filter(|(r, _)| r.case.model == m && r.case.config.ratio == Some(n))
                    .map(|(r, _)| r.case.tau)
                    .collect();
                let k = taus.len();
                taus.dedup();
                if k > 0 {
                    let t = taus.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(", ");
                    by_cfg.push(format!("{} n = {n}: {k} (tau = {t})", m.name()));
                }
            }
        }
        let _ = write!(
            w,
            "- **The patch fired first** in {} refined runs: {}. In {stable_uni} of them the uniform run is \
             stable, so there refinement moved the boundary to larger tau",
            patch_first.len(),
            by_cfg.join("; ")
        );
        if later.is_empty() {
            let _ = writeln!(w, ".");
        } else {
            let _ = writeln!(
                w,
                "; in the other {} the uniform run fails too, {} coarse steps later (median; {} to {}).",
                later.len(),
                later[later.len() / 2],
                later[0],
                later[later.len() - 1]
            );
        }
        // Sites, NaN left out (its cell is the lowest index, not the origin).
        let sites: Vec<(f64, usize)> = patch_first
            .iter()
            .filter(|(r, _)| kind_of(r) != Some(Kind::NonFinite))
            .filter_map(|(r, _)| failure_site(r))
            .map(|(_, d, e)| (d, e.unwrap_or(0)))
            .collect();
        if !sites.is_empty() {
            let dmax = sites.iter().map(|s| s.0).fold(0.0, f64::max);
            let (emin, emax) = sites.iter().fold((usize::MAX, 0), |(a, b), s| (a.min(s.1), b.max(s.1)));
            let _ = writeln!(
                w,
                "  Leaving NaN aside, the {} cells where the patch check fired lie at most {dmax:.1} coarse cells \
                 from the sphere's surface and {emin} to {emax} fine cells inside the interface layer{}. The patch leaves one coarse cell between \
                 the sphere and its interface, so this map cannot tell which of the two sets it off; a patch with a \
                 wider margin would.",
                sites.len(),
                if emin > 0 { " (which takes its values from the coarse grid; no check fired on it)" } else { "" }
            );
        }
        let mut n4_first = (0usize, 0usize, 0usize);
        for (r, _) in patch_first.iter().filter(|(r, _)| r.case.config.ratio == Some(2)) {
            let four = find(results, r.case.model, Config::ALL[2], r.case.tau, r.case.u);
            if let (Some(a), Some(b)) = (step_of(r), four.and_then(step_of)) {
                match b.cmp(&a) {
                    std::cmp::Ordering::Less => n4_first.0 += 1,
                    std::cmp::Ordering::Equal => n4_first.1 += 1,
                    std::cmp::Ordering::Greater => n4_first.2 += 1,
                }
            }
        }
        let _ = writeln!(
            w,
            "  Why a finer grid, at a tau_f farther from 1/2, fails first is not settled by this map. As a grid of \
             its own the patch should be the safer one: tau_f - 1/2 = n (tau - 1/2), and its grid Reynolds number \
             `u dx_f / nu_f` (fine lattice units) is n times smaller at the same Mach number. What it adds is its \
             interface, where coarse populations interpolated in space (eq. 2) and time (eq. 1) and rescaled \
             (eq. 4) enter every fine substep, and n substeps per coarse step, so a disturbance that grows by a \
             factor g per fine step grows by g^n per coarse step. Where the n = 2 patch fired first, the \
             n = 4 run stopped earlier in {}, at the same check in {} and later in {}.",
            n4_first.0, n4_first.1, n4_first.2
        );
    }
    // Boundary shifts.
    let mut shifts = Vec::new();
    for m in Model::ALL {
        for cfg in &Config::ALL[1..] {
            for &u in &plan.us {
                let (a, b) = (boundary(results, &plan.taus, m, uni, u), boundary(results, &plan.taus, m, *cfg, u));
                if a != b {
                    shifts.push(format!("{} {} at u = {u}: {} -> {}", m.name(), cfg.name(), fmt_tau(a), fmt_tau(b)));
                }
            }
        }
    }
    if shifts.is_empty() {
        let _ = writeln!(w, "- The smallest stable tau is the same with and without a patch at every u.");
    } else {
        let _ = writeln!(w, "- **Smallest stable tau, uniform -> refined**, where it differs: {}.", shifts.join("; "));
    }
    let _ = writeln!(w);
}

/// Uniform cases where BGK is stable and model `m` is not.
fn worse(results: &[CaseResult], m: Model, cfg: Config) -> usize {
    results
        .iter()
        .filter(|r| r.case.model == Model::Bgk && r.case.config == cfg && r.stable())
        .filter(|r| find(results, m, cfg, r.case.tau, r.case.u).is_some_and(|x| !x.stable()))
        .count()
}

// ---- figure ----

const CELL_W: i32 = 66;
const CELL_H: i32 = 34;
const PANEL_LEFT: i32 = 80;
const PANEL_TOP: i32 = 62;
const PANEL_BOTTOM: i32 = 52;
const PANEL_MIN_W: i32 = 480;
const TITLE_H: i32 = 70;
const STABLE_RGB: (u8, u8, u8) = (120, 198, 121);

/// One panel per model (rows) and grid (columns), a cell per (tau, u):
/// green if stable, else coloured by the check that fired, with its step.
fn draw_png(plan: &Plan, results: &[CaseResult]) -> Result<(u32, u32, Vec<u8>), String> {
    use plotters::prelude::*;
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    plot::register_fonts();
    let (nu, nt) = (plan.us.len() as i32, plan.taus.len() as i32);
    let pw = (PANEL_LEFT + nu * CELL_W + 20).max(PANEL_MIN_W);
    let ph = PANEL_TOP + nt * CELL_H + PANEL_BOTTOM;
    let legend_h = 100;
    let (w, h) = (3 * pw, TITLE_H + 3 * ph + legend_h);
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
                let name = match cfg.ratio {
                    None => format!("{}, uniform", m.name()),
                    Some(n) => format!("{}, patch n = {n}", m.name()),
                };
                root.draw_text(&name, &head, (xc, y0 - 42)).map_err(e)?;
                let note = match cfg.ratio {
                    None => "the coarse grid alone".to_string(),
                    Some(n) => format!("patch tau_f = {n} (tau - 1/2) + 1/2"),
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
                        let Some(r) = find(results, *m, *cfg, tau, u) else { continue };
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
                            let text = format!("{step}{}", if on_patch { "*" } else { "" });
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
        let items: [((u8, u8, u8), &str); 5] = [
            (STABLE_RGB, "stable"),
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
                    * with a black frame: the check fired on the patch, not on the coarse grid.";
        root.draw_text(note, &left, (30, ly + 50)).map_err(e)?;
        root.present().map_err(e)?;
    }
    Ok((w as u32, h as u32, buf))
}

/// Writes the three files, each through a temporary name, once everything is computed.
fn write_outputs(out: &Path, md: &str, csv: &str, png: (u32, u32, Vec<u8>)) -> Result<Vec<PathBuf>, String> {
    let img = out.join("img");
    std::fs::create_dir_all(&img).map_err(|e| format!("{}: {e}", img.display()))?;
    let write = |path: &Path, text: &str| -> Result<(), String> {
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, text).map_err(|e| format!("{}: {e}", tmp.display()))?;
        std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
    };
    let (md_p, csv_p, png_p) = (out.join("stability.md"), out.join("stability.csv"), img.join("stability.png"));
    write(&csv_p, csv)?;
    plot::save_png(&png_p, png.0, png.1, png.2)?;
    write(&md_p, md)?;
    Ok(vec![md_p, csv_p, png_p])
}
