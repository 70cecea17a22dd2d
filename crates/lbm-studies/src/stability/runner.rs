//! Running the cases of `lbm stability`: the job runner (cases several at
//! a time, one thread each), the solver runner (one case under the solver's
//! checks, and the checks once more after its last step), what stopped a
//! run, and the queries on the results that the report and figure share.

use std::time::Instant;

use lbm_core::prelude::*;
use lbm_core::refine::{PatchId, PatchSchedule, Refined};
use lbm_core::solver::{CheckState, check_diagnostics};

use super::cases::{CENTER, Case, Config, DIMS, Model, RADIUS};

/// The backend every case runs on.
pub(super) type B = CpuBackend<D3Q19, f32>;

/// Which check stopped a run, from the solver's `quantity` text.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Kind {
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
    pub(super) fn of(quantity: &str) -> Kind {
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
    pub(super) fn code(self) -> &'static str {
        match self {
            Kind::NonFinite => "n",
            Kind::Speed => "u",
            Kind::Negative => "p",
            Kind::Growth => "g",
            Kind::Other => "?",
        }
    }
    pub(super) fn csv(self) -> &'static str {
        match self {
            Kind::NonFinite => "nan",
            Kind::Speed => "speed",
            Kind::Negative => "negative_population",
            Kind::Growth => "growth",
            Kind::Other => "other",
        }
    }
    pub(super) fn describe(self) -> &'static str {
        match self {
            Kind::NonFinite => "NaN or Inf population",
            Kind::Speed => "max |u| above c_s",
            Kind::Negative => "early warning: a population below -0.05",
            Kind::Growth => "early warning: max |u| grew more than 4x between checks",
            Kind::Other => "another check",
        }
    }
    pub(super) fn rgb(self) -> (u8, u8, u8) {
        match self {
            Kind::NonFinite => (64, 0, 75),
            Kind::Speed => (140, 20, 30),
            Kind::Negative => (215, 48, 39),
            Kind::Growth => (253, 174, 97),
            Kind::Other => (150, 150, 150),
        }
    }
}

/// How a case ended.
#[derive(Clone, Debug)]
pub(super) enum Outcome {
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

/// A case and how it ended.
#[derive(Clone, Debug)]
pub(super) struct CaseResult {
    /// The case.
    pub(super) case: Case,
    /// How it ended.
    pub(super) outcome: Outcome,
    /// The solver's set-up warnings (Mach above 0.3).
    pub(super) warned: bool,
    /// Wall seconds of its steps and checks.
    pub(super) wall_s: f64,
}

impl CaseResult {
    pub(super) fn stable(&self) -> bool {
        matches!(self.outcome, Outcome::Stable { .. })
    }
    /// The table symbol: `ok`, or the stop step, the check's code and `*` when a patch failed.
    pub(super) fn symbol(&self) -> String {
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

/// Runs every case, `jobs` at a time, in the order given; progress on stderr.
pub(super) fn run_all(cases: &[Case], steps: u64, jobs: usize) -> Result<Vec<CaseResult>, String> {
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

/// The channel: velocity inlet at x = 0, pressure outlet at x = max,
/// periodic across the flow, a fixed sphere; the fluid at the inlet velocity
/// everywhere at step 0 (an impulsive start).
fn channel(backend: B, c: &Case) -> Result<(Simulation<B>, bool), LbmError> {
    let spec = GridSpec::new(
        Dims::new(DIMS[0], DIMS[1], DIMS[2]),
        c.tau,
        Boundaries::periodic()
            .with(Face::XMin, FaceBc::inlet([c.u, 0.0, 0.0]))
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

/// The result of one cell of one map, if it ran.
pub(super) fn find(results: &[CaseResult], m: Model, cfg: Config, tau: f64, u: f64) -> Option<&CaseResult> {
    results.iter().find(|r| r.case.model == m && r.case.config == cfg && r.case.tau == tau && r.case.u == u)
}

/// The smallest tau of the map from which every larger tau is stable at this u, if any.
pub(super) fn boundary(results: &[CaseResult], taus: &[f64], m: Model, cfg: Config, u: f64) -> Option<f64> {
    let mut best = None;
    for &tau in taus.iter().rev() {
        match find(results, m, cfg, tau, u) {
            Some(r) if r.stable() => best = Some(tau),
            _ => break,
        }
    }
    best
}
