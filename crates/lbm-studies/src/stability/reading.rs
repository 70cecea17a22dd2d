//! The reading of `stability.md`: what this run's map says (stable counts,
//! where runs fail, the models against each other, what one-way and
//! two-way patches, the filter and nesting change), in prose from its numbers.

use std::fmt::Write as _;

use lbm_core::error::GridId;

use super::Plan;
use super::cases::{CENTER, Config, FRONTIER_BASE, Model, RADIUS, TRT_MAGIC, reynolds};
use super::report::fmt_tau;
use super::runner::{CaseResult, Kind, Outcome, boundary, find};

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
pub(super) fn reading(w: &mut String, plan: &Plan, results: &[CaseResult]) {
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
