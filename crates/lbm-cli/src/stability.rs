//! `lbm stability`: where flow past a sphere stays stable, over (tau, inlet
//! velocity), for BGK, TRT and regularised BGK, on a uniform grid and with a
//! patch of ratio 2 or 4 around the sphere: one-way (the paper's) and two-way
//! on the whole map; two-way with Lagrava's filter and two nested two-way
//! patches at the frontier of the two-way n = 2 map. Each case runs a fixed number of
//! coarse steps under the solver's own instability checks (default
//! [`RunParams`]); the first check that fires is what the map records.
//! Writes `stability.md`, `stability.csv` and `img/stability.png` under
//! `--out`, all at the end and each through a temporary name.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use lbm_core::prelude::*;
use lbm_core::refine::{Coupling, InterpMode, PatchId, PatchSchedule, PatchSpec, Refined, tau_fine};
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
/// The nested configuration's inner patch: [6.5, 13.5] x [4, 11]^2 (coarse
/// units), half a coarse cell (one cell of the outer patch, the least the
/// nesting allows) inside the outer patch's interface and half a coarse cell
/// around the sphere.
const NESTED_LO: [f64; 3] = [6.5, 4.0, 4.0];
const NESTED_SPAN: [usize; 3] = [7, 7, 7];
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
    /// Relative cost per cell update (the regularised rescaling is per node
    /// and several times the BGK one), for the order of the runs.
    fn cost(self) -> usize {
        match self {
            Model::Bgk => 1,
            Model::Trt => 2,
            Model::Regularized => 4,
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

/// The grids of a case: the coarse grid alone, or with patches around the sphere.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Config {
    /// The coarse grid alone.
    Uniform,
    /// The paper's patch of ratio n: one-way, populations interpolated.
    OneWay(usize),
    /// The project's normal patch of ratio n: two-way, moments interpolated
    /// (tri-quadratic), no filter.
    TwoWay(usize),
    /// The two-way patch of ratio n with Lagrava's filter in the restriction.
    Filtered(usize),
    /// A two-way patch of ratio 2 with a two-way patch of ratio 2 nested in it
    /// around the sphere (ratio 4 to the coarse grid there).
    Nested,
}

impl Config {
    /// Every configuration, in the order of the tables and the figure's columns.
    const ALL: [Config; 7] = [
        Config::Uniform,
        Config::OneWay(2),
        Config::OneWay(4),
        Config::TwoWay(2),
        Config::TwoWay(4),
        Config::Filtered(2),
        Config::Nested,
    ];
    /// The configurations run on the whole map; the others run only at the
    /// frontier of [`FRONTIER_BASE`] (see [`frontier`]), to keep the
    /// command's time within 1.5x of the map without them.
    fn full_map(self) -> bool {
        matches!(self, Config::Uniform | Config::OneWay(_) | Config::TwoWay(_))
    }
    fn name(self) -> String {
        match self {
            Config::Uniform => "uniform".into(),
            Config::OneWay(n) => format!("patch n = {n}"),
            Config::TwoWay(n) => format!("two-way n = {n}"),
            Config::Filtered(n) => format!("two-way n = {n}, filtered"),
            Config::Nested => "two-way nested n = 2 + 2".into(),
        }
    }
    fn csv(self) -> String {
        match self {
            Config::Uniform => "uniform".into(),
            Config::OneWay(n) => format!("n{n}"),
            Config::TwoWay(n) => format!("n{n}-two-way"),
            Config::Filtered(n) => format!("n{n}-two-way-filter"),
            Config::Nested => "n2x2-two-way".into(),
        }
    }
    /// Ratio of the finest grid to the coarse grid (`None`: uniform).
    fn ratio(self) -> Option<usize> {
        match self {
            Config::Uniform => None,
            Config::OneWay(n) | Config::TwoWay(n) | Config::Filtered(n) => Some(n),
            Config::Nested => Some(4),
        }
    }
    /// One-way: the coarse grid never reads a patch, so it runs as in the uniform case.
    fn one_way(self) -> bool {
        matches!(self, Config::OneWay(_))
    }
    /// The patches, parents first: (index of the parent in this list, spec,
    /// ratio of this patch to the coarse grid).
    fn patches(self) -> Vec<(Option<usize>, PatchSpec, usize)> {
        let cube = |n: usize| Dims::new(PATCH_SPAN[0] * n + 1, PATCH_SPAN[1] * n + 1, PATCH_SPAN[2] * n + 1);
        match self {
            Config::Uniform => vec![],
            Config::OneWay(n) => vec![(None, patch_spec(n), n)],
            Config::TwoWay(n) => vec![(None, two_way_spec(n), n)],
            Config::Filtered(n) => vec![(None, two_way_spec(n).with_filter(true), n)],
            Config::Nested => {
                let inner = Dims::new(NESTED_SPAN[0] * 4 + 1, NESTED_SPAN[1] * 4 + 1, NESTED_SPAN[2] * 4 + 1);
                vec![(None, PatchSpec::new(PATCH_LO, cube(2), 2), 2), (Some(0), PatchSpec::new(NESTED_LO, inner, 2), 4)]
            }
        }
    }
    /// A rough cost per coarse step, for running the costly cases first.
    fn cost(self) -> usize {
        let coarse = DIMS.iter().product::<usize>();
        coarse + self.patches().iter().map(|(_, p, n)| p.dims.cells() * n).sum::<usize>()
    }
}

/// The configuration whose frontier the frontier rows run at.
const FRONTIER_BASE: Config = Config::TwoWay(2);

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
                let star = match grid {
                    GridId::Coarse => "",
                    GridId::Patch(0) => "*",
                    GridId::Patch(_) => "**",
                };
                format!("{step} {}{star}", kind.code())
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
    // Phase 1: the whole map for the full-map configurations.
    let cases: Vec<Case> = Model::ALL
        .iter()
        .flat_map(|&model| {
            let plan = &plan;
            Config::ALL.iter().filter(|c| c.full_map()).flat_map(move |&config| {
                plan.taus.iter().flat_map(move |&tau| plan.us.iter().map(move |&u| Case { model, config, tau, u }))
            })
        })
        .collect();
    let how = if jobs == 1 {
        format!("one at a time, each step on {} threads", rayon::current_num_threads())
    } else {
        format!("{jobs} at a time, one thread each")
    };
    let full: Vec<String> = Config::ALL.iter().filter(|c| c.full_map()).map(|c| c.name()).collect();
    eprintln!(
        "lbm stability: {} cases ({} tau x {} u x 3 models x {} grids: {}), {} coarse steps each, {how}; then the \
         frontier rows",
        cases.len(),
        plan.taus.len(),
        plan.us.len(),
        full.len(),
        full.join(", "),
        plan.steps,
    );
    let t0 = Instant::now();
    let mut results = match run_all(&cases, plan.steps, jobs) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let phase1_s = t0.elapsed().as_secs_f64();
    // Phase 2: the frontier configurations, at the frontier of the base row.
    let cells = frontier(&plan, &results);
    let second: Vec<Case> = Model::ALL
        .iter()
        .flat_map(|&model| {
            let cells = &cells;
            Config::ALL.iter().filter(|c| !c.full_map()).flat_map(move |&config| {
                cells.iter().filter(move |c| c.0 == model).map(move |&(_, tau, u)| Case { model, config, tau, u })
            })
        })
        .collect();
    eprintln!(
        "frontier rows: {} cases ({} cells of {} x 3 models x {} grids), after {phase1_s:.1} s",
        second.len(),
        cells.len(),
        FRONTIER_BASE.name(),
        Config::ALL.iter().filter(|c| !c.full_map()).count()
    );
    match run_all(&second, plan.steps, jobs) {
        Ok(r) => results.extend(r),
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    }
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
    order.sort_by_key(|&i| std::cmp::Reverse(cases[i].config.cost() * cases[i].model.cost()));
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
    // The one-way rows are the paper's scheme (the coarse grid is the
    // uniform run's, which the stability test relies on).
    PatchSpec::paper(PATCH_LO, Dims::new(PATCH_SPAN[0] * n + 1, PATCH_SPAN[1] * n + 1, PATCH_SPAN[2] * n + 1), n)
}

/// The same box as the project's normal patch: two-way, moments, no filter.
fn two_way_spec(n: usize) -> PatchSpec {
    PatchSpec::new(PATCH_LO, Dims::new(PATCH_SPAN[0] * n + 1, PATCH_SPAN[1] * n + 1, PATCH_SPAN[2] * n + 1), n)
        .with_mode(InterpMode::Moments)
        .with_coupling(Coupling::TwoWay)
        .with_filter(false)
}

/// Reynolds number of the sphere, `u D / nu` with `nu = (tau - 1/2) / 3`.
fn reynolds(tau: f64, u: f64) -> f64 {
    u * 2.0 * RADIUS * 3.0 / (tau - 0.5)
}

/// The cells where the frontier rows run, per model: in every u column the
/// base row's smallest stable tau (the largest Reynolds number it reaches
/// there) and the next smaller tau of the map (the first it does not), or
/// the largest tau where no tau is stable; and the base row's stable cell
/// of largest Reynolds number, if not among them.
fn frontier(plan: &Plan, results: &[CaseResult]) -> Vec<(Model, f64, f64)> {
    let mut cells = Vec::new();
    for m in Model::ALL {
        let mut mine: Vec<(Model, f64, f64)> = Vec::new();
        for &u in &plan.us {
            match boundary(results, &plan.taus, m, FRONTIER_BASE, u) {
                Some(b) => {
                    let k = plan.taus.iter().position(|&t| t == b).expect("a map tau");
                    mine.push((m, b, u));
                    if k > 0 {
                        mine.push((m, plan.taus[k - 1], u));
                    }
                }
                None => mine.push((m, plan.taus[plan.taus.len() - 1], u)),
            }
        }
        let top = results
            .iter()
            .filter(|r| r.case.model == m && r.case.config == FRONTIER_BASE && r.stable())
            .max_by(|a, b| reynolds(a.case.tau, a.case.u).total_cmp(&reynolds(b.case.tau, b.case.u)));
        if let Some(t) = top
            && !mine.iter().any(|c| c.1 == t.case.tau && c.2 == t.case.u)
        {
            mine.push((m, t.case.tau, t.case.u));
        }
        cells.extend(mine);
    }
    cells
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
    let mut ids: Vec<PatchId> = Vec::new();
    for (parent, spec, _) in c.config.patches() {
        ids.push(r.add_nested(parent.map(|k| ids[k]), spec, None, PatchSchedule::ALWAYS)?);
    }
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
        None => last_check(&r, &ids)?,
    };
    Ok(CaseResult { case: *c, outcome, warned, wall_s: t0.elapsed().as_secs_f64() })
}

/// The checks once more after the last step (a run whose length is not a
/// multiple of `check_every` would otherwise end unchecked); fresh growth
/// state, so only NaN, speed and negative populations can fire here.
fn last_check(r: &Refined<B>, patches: &[PatchId]) -> Result<Outcome, LbmError> {
    let params = RunParams::default();
    let step = r.time();
    let mut grids = vec![(GridId::Coarse, r.coarse().spec().clone(), r.coarse().diagnostics()?)];
    for &id in patches {
        if let (Some(spec), Some(d)) = (r.patch_spec(id), r.patch_diagnostics(id)?) {
            grids.push((GridId::Patch(id.0), spec.clone(), d));
        }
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
        "model,grid,coupling,filter,levels,ratio,tau,tau_fine,u,mach,reynolds,steps_run,stable,stop_step,\
         failed_grid,cell_x,cell_y,cell_z,check,quantity,value,max_mach,mach_warning,wall_s\n",
    );
    for r in results {
        let c = &r.case;
        let mut f: Vec<String> = vec![
            c.model.csv().into(),
            c.config.csv(),
            match c.config {
                Config::Uniform => String::new(),
                Config::OneWay(_) => "one-way".into(),
                _ => "two-way".into(),
            },
            matches!(c.config, Config::Filtered(_)).to_string(),
            c.config.patches().len().to_string(),
            c.config.ratio().unwrap_or(1).to_string(),
            c.tau.to_string(),
            c.config.ratio().map_or(String::new(), |n| round_sig(tau_fine(c.tau, n), 6).to_string()),
            c.u.to_string(),
            format!("{:.4}", c.u / lbm_core::grid::CS),
            format!("{:.0}", reynolds(c.tau, c.u)),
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
pub(crate) fn today() -> String {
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
         `tau_f = n (tau - 1/2) + 1/2` (eq. 3), the same viscosity. The patch comes in these configurations:",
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
        "  - **patch n = 2, 4**: the paper's scheme, one-way coupled, trilinear interpolation of the populations \
         (`PatchSpec::paper`);\n\
         \x20 - **two-way n = 2, 4**: the project's normal patch (`PatchSpec::new`): moments interpolated \
         tri-quadratically, and two-way coupled: after every coarse step the coarse nodes inside the patch, \
         one coarse cell in from its interface, take their state from the fine solution (the restriction); no \
         filter;\n\
         \x20 - **two-way n = 2, filtered**: the same with Lagrava et al.'s filter in the restriction (each \
         fine stencil cell's non-equilibrium part averaged over itself and its fluid lattice neighbours before \
         it is interpolated and rescaled);\n\
         \x20 - **two-way nested n = 2 + 2**: the two-way n = 2 patch with a second two-way patch of ratio 2 \
         nested in it over [{}, {}] x [{}, {}] x [{}, {}] ({} nodes; ratio 4 to the coarse grid, tau_f = \
         4 (tau - 1/2) + 1/2, four substeps per coarse step), one cell of the outer patch inside its interface \
         and half a coarse cell around the sphere.",
        NESTED_LO[0],
        NESTED_LO[0] + NESTED_SPAN[0] as f64,
        NESTED_LO[1],
        NESTED_LO[1] + NESTED_SPAN[1] as f64,
        NESTED_LO[2],
        NESTED_LO[2] + NESTED_SPAN[2] as f64,
        Config::Nested.patches()[1].1.dims.cells()
    );
    let full: Vec<String> = Config::ALL.iter().filter(|c| c.full_map()).map(|c| c.name()).collect();
    let part: Vec<String> = Config::ALL.iter().filter(|c| !c.full_map()).map(|c| c.name()).collect();
    let _ = writeln!(
        w,
        "- Where they run: {} on the whole map; {} (the *frontier rows*) only at the frontier of the {} map, \
         {} cells per model here: in each u column its smallest stable tau (the largest Reynolds number \
         `Re = u D / nu` it reaches there) and the next smaller tau of the map (the first it does not reach), \
         or the largest tau where none is stable, and its stable cell of largest Re overall. The command is to \
         stay within about 1.5x of the map without the two-way rows (1435 s); the whole map for the nested \
         patch (ratio 4 near the sphere, about the cost of the ratio-4 rows) and the filter would go past \
         that, and the frontier is where a configuration that moves the boundary shows it: Lagrava's filter \
         on against off is compared exactly at the largest Re that the two-way patch reaches in each column, \
         and at the first it does not.",
        full.join(", "),
        part.join(", "),
        FRONTIER_BASE.name(),
        frontier_counts(results)
    );
    let _ = writeln!(
        w,
        "- Collision: BGK; TRT with Lambda = 1/4; regularised BGK (see `docs/numerics.md`). A patch uses the \
         coarse grid's operator, and the rescalings (eq. 4 and its inverse in the restriction) are the \
         operator's own (TRT: per eigenspace; regularised: on the Hermite projection). CPU backend, f32, D3Q19."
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
        for cfg in Config::ALL.into_iter().filter(|c| c.full_map()) {
            let _ = write!(w, "| {} | {} |", m.name(), cfg.name());
            for &u in &plan.us {
                let _ = write!(w, " {} |", fmt_tau(boundary(results, &plan.taus, m, cfg, u)));
            }
            let _ = writeln!(w);
        }
    }
    let _ = writeln!(w);
    frontier_table(w, plan, results);

    // Per-configuration tables.
    let _ = writeln!(w, "## Maps\n");
    let _ = writeln!(
        w,
        "One table per model and grid; rows tau (coarse), columns u_in. `ok`: stable for {} steps. Otherwise the \
         step at which a check stopped the run and which check: `p` {}; `g` {}; `u` {}; `n` {}. A `*` means it \
         fired on the patch (`**`: on the nested inner patch), none means on the coarse grid; `·`: not run (a \
         frontier row). Cases stable/run: counted over the cells of each table that ran ({ncell} on the whole \
         map). tau_f is the finest grid's.\n",
        plan.steps,
        Kind::Negative.describe(),
        Kind::Growth.describe(),
        Kind::Speed.describe(),
        Kind::NonFinite.describe()
    );
    for m in Model::ALL {
        for cfg in Config::ALL {
            let n_ok = results.iter().filter(|r| r.case.model == m && r.case.config == cfg && r.stable()).count();
            let n_run = results.iter().filter(|r| r.case.model == m && r.case.config == cfg).count();
            let secs: f64 =
                results.iter().filter(|r| r.case.model == m && r.case.config == cfg).map(|r| r.wall_s).sum();
            let _ = writeln!(w, "### {}, {} ({n_ok}/{n_run} stable, {secs:.0} s)\n", m.name(), cfg.name());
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
                match cfg.ratio() {
                    Some(n) => {
                        let _ = write!(w, "| {tau} (tau_f {}) |", round_sig(tau_fine(tau, n), 4));
                    }
                    None => {
                        let _ = write!(w, "| {tau} |");
                    }
                }
                for &u in &plan.us {
                    let sym = find(results, m, cfg, tau, u).map_or("·".into(), CaseResult::symbol);
                    let _ = write!(w, " {sym} |");
                }
                let _ = writeln!(w);
            }
            let _ = writeln!(w);
        }
    }
    s
}

/// Cells run per model in the frontier rows, as text ("12 / 13 / 12").
fn frontier_counts(results: &[CaseResult]) -> String {
    let cfg = Config::ALL.into_iter().find(|c| !c.full_map()).expect("a frontier configuration");
    Model::ALL
        .iter()
        .map(|&m| results.iter().filter(|r| r.case.model == m && r.case.config == cfg).count().to_string())
        .collect::<Vec<_>>()
        .join(" / ")
}

/// The frontier rows against their base row, cell by cell.
fn frontier_table(w: &mut String, plan: &Plan, results: &[CaseResult]) {
    let _ = writeln!(w, "## Frontier rows\n");
    let _ = writeln!(
        w,
        "Per model and u column, the cells of the frontier of the {} map (its smallest stable tau, then the next \
         smaller tau; see the set-up), each with its Reynolds number and the outcome of every configuration \
         there, as in the maps below (`ok`, or stop step, check and `*`).\n",
        FRONTIER_BASE.name()
    );
    let cfgs: Vec<Config> = std::iter::once(Config::Uniform)
        .chain(Config::ALL.into_iter().filter(|c| c.one_way() || *c == FRONTIER_BASE || !c.full_map()))
        .collect();
    let _ = write!(w, "| model | u | tau | Re |");
    for c in &cfgs {
        let _ = write!(w, " {} |", c.name());
    }
    let _ = writeln!(w, "\n|---|---|---|---|{}", "---|".repeat(cfgs.len()));
    let part = Config::ALL.into_iter().find(|c| !c.full_map()).expect("a frontier configuration");
    for m in Model::ALL {
        for &u in &plan.us {
            for &tau in plan.taus.iter().rev() {
                if find(results, m, part, tau, u).is_none() {
                    continue;
                }
                let _ = write!(w, "| {} | {u} | {tau} | {:.0} |", m.name(), reynolds(tau, u));
                for &c in &cfgs {
                    let sym = find(results, m, c, tau, u).map_or("·".into(), CaseResult::symbol);
                    let _ = write!(w, " {sym} |");
                }
                let _ = writeln!(w);
            }
        }
    }
    let _ = writeln!(w);
}

/// Where a failed run's check fired: position in coarse units, distance
/// from the sphere's surface (coarse cells) and, on a patch, fine cells from
/// its interface layer (0: on it).
fn failure_site(r: &CaseResult) -> Option<([f64; 3], f64, Option<usize>)> {
    let Outcome::Unstable { grid, cell, .. } = &r.outcome else { return None };
    let patches = r.case.config.patches();
    let (pos, edge) = match grid {
        GridId::Patch(i) if *i < patches.len() => {
            let (_, spec, n) = &patches[*i];
            let d = spec.dims.arr();
            let pos = std::array::from_fn(|a| spec.origin[a] + cell[a] as f64 / *n as f64);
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
    let uni = Config::Uniform;
    let of = |m: Model, cfg: Config| results.iter().filter(move |r| r.case.model == m && r.case.config == cfg);
    let count = |m: Model, cfg: Config| of(m, cfg).filter(|r| r.stable()).count();
    let ncell = plan.taus.len() * plan.us.len();
    let full: Vec<Config> = Config::ALL.into_iter().filter(|c| c.full_map()).collect();
    let _ = writeln!(
        w,
        "- **Stable cases** out of {ncell}, {}: {}.",
        full.iter().map(|c| c.name()).collect::<Vec<_>>().join(" / "),
        Model::ALL
            .iter()
            .map(|&m| format!(
                "{} {}",
                m.name(),
                full.iter().map(|&c| count(m, c).to_string()).collect::<Vec<_>>().join(" / ")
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
        .flat_map(|&m| Config::ALL.iter().filter(|c| c.full_map()).map(move |&c| (m, c)))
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
         over all {} whole maps: {below}.",
        3 * full.len()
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
    // One-way refinement against uniform.
    let mut same_coarse = 0usize;
    let mut coarse_fail = 0usize;
    let mut patch_first = Vec::new();
    let mut refined_gain = 0usize;
    for r in results.iter().filter(|r| r.case.config.one_way()) {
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
                    .filter(|(r, _)| r.case.model == m && r.case.config == Config::OneWay(n))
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
        for (r, _) in patch_first.iter().filter(|(r, _)| r.case.config == Config::OneWay(2)) {
            let four = find(results, r.case.model, Config::OneWay(4), r.case.tau, r.case.u);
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
        for cfg in Config::ALL.into_iter().filter(|c| c.one_way()) {
            for &u in &plan.us {
                let (a, b) = (boundary(results, &plan.taus, m, uni, u), boundary(results, &plan.taus, m, cfg, u));
                if a != b {
                    shifts.push(format!("{} {} at u = {u}: {} -> {}", m.name(), cfg.name(), fmt_tau(a), fmt_tau(b)));
                }
            }
        }
    }
    if shifts.is_empty() {
        let _ = writeln!(w, "- The smallest stable tau is the same with and without a one-way patch at every u.");
    } else {
        let _ = writeln!(
            w,
            "- **Smallest stable tau, uniform -> one-way patch**, where it differs: {}.",
            shifts.join("; ")
        );
    }
    two_way_reading(w, plan, results);
    let _ = writeln!(w);
}

/// The reading of the two-way rows: the whole-map two-way patch against the
/// uniform and one-way runs, then the frontier rows against their base.
fn two_way_reading(w: &mut String, plan: &Plan, results: &[CaseResult]) {
    let base = FRONTIER_BASE;
    let uni = Config::Uniform;
    let of = |m: Model, cfg: Config| results.iter().filter(move |r| r.case.model == m && r.case.config == cfg);
    for cfg in Config::ALL.into_iter().filter(|c| c.full_map() && matches!(c, Config::TwoWay(_))) {
        let one_way = Config::OneWay(cfg.ratio().expect("a patch"));
        let mut per_model = Vec::new();
        let (mut on_patch, mut on_coarse, mut same_step) = (0usize, 0usize, 0usize);
        for m in Model::ALL {
            let (mut gain, mut loss) = (0usize, 0usize);
            for r in of(m, cfg) {
                let Some(u) = find(results, m, uni, r.case.tau, r.case.u) else { continue };
                match (r.stable(), u.stable()) {
                    (true, false) => gain += 1,
                    (false, true) => loss += 1,
                    _ => {}
                }
                match (&r.outcome, &u.outcome) {
                    (Outcome::Unstable { grid: GridId::Patch(_), .. }, _) => on_patch += 1,
                    (Outcome::Unstable { grid: GridId::Coarse, step: a, .. }, uo) => {
                        on_coarse += 1;
                        if matches!(uo, Outcome::Unstable { step: b, .. } if b == a) {
                            same_step += 1;
                        }
                    }
                    _ => {}
                }
            }
            per_model.push(format!(
                "{} {} stable (uniform {}, {} {}; stable where the uniform run is not: {gain}, unstable where it is \
                 stable: {loss})",
                m.name(),
                of(m, cfg).filter(|r| r.stable()).count(),
                of(m, uni).filter(|r| r.stable()).count(),
                one_way.name(),
                of(m, one_way).filter(|r| r.stable()).count()
            ));
        }
        let _ = writeln!(
            w,
            "- **{}** (whole map): {}. Its failures fired on the patch in {on_patch} runs and on the coarse grid in \
             {on_coarse}, {same_step} of those at the uniform run's step. Unlike the one-way rows, its coarse grid \
             reads the patch (the restriction), so it can end earlier or later than the uniform run, or not at all.",
            cfg.name(),
            per_model.join("; ")
        );
        let mut shifts = Vec::new();
        for m in Model::ALL {
            for &u in &plan.us {
                let (a, b) = (boundary(results, &plan.taus, m, uni, u), boundary(results, &plan.taus, m, cfg, u));
                if a != b {
                    shifts.push(format!("{} at u = {u}: {} -> {}", m.name(), fmt_tau(a), fmt_tau(b)));
                }
            }
        }
        if shifts.is_empty() {
            let _ = writeln!(w, "  Its smallest stable tau is the uniform run's at every u and for every model.");
        } else {
            let _ = writeln!(
                w,
                "  Smallest stable tau, uniform -> {}, where it differs: {}.",
                cfg.name(),
                shifts.join("; ")
            );
        }
    }
    // The frontier rows: at the base's stable frontier cells and just below them.
    for cfg in Config::ALL.into_iter().filter(|c| !c.full_map()) {
        let mut parts = Vec::new();
        for m in Model::ALL {
            let (mut kept, mut at, mut rescued, mut below) = (0usize, 0usize, 0usize, 0usize);
            for r in of(m, cfg) {
                let Some(b) = find(results, m, base, r.case.tau, r.case.u) else { continue };
                if b.stable() {
                    at += 1;
                    kept += usize::from(r.stable());
                } else {
                    below += 1;
                    rescued += usize::from(r.stable());
                }
            }
            parts.push(format!("{} {kept}/{at} and {rescued}/{below}", m.name()));
        }
        let _ = writeln!(
            w,
            "- **{}** (frontier rows): stable where {} is stable / stable where it is not: {}.",
            cfg.name(),
            base.name(),
            parts.join("; ")
        );
    }
    // Lagrava's filter at the largest Re the base row reaches.
    let filt = Config::Filtered(2);
    let mut tops = Vec::new();
    for m in Model::ALL {
        let top = of(m, base)
            .filter(|r| r.stable())
            .max_by(|a, b| reynolds(a.case.tau, a.case.u).total_cmp(&reynolds(b.case.tau, b.case.u)));
        let Some(t) = top else { continue };
        let f = find(results, m, filt, t.case.tau, t.case.u).map_or("not run".into(), CaseResult::symbol);
        tops.push(format!(
            "{} Re = {:.0} (tau = {}, u = {}): filter off ok, on {f}",
            m.name(),
            reynolds(t.case.tau, t.case.u),
            t.case.tau,
            t.case.u
        ));
    }
    if !tops.is_empty() {
        let _ = writeln!(
            w,
            "- **Lagrava's filter on vs off** at the largest Reynolds number that {} reaches: {}.",
            base.name(),
            tops.join("; ")
        );
    }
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
const NOT_RUN_RGB: (u8, u8, u8) = (235, 235, 235);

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
