//! `stability.md`: the set-up in words, the smallest stable tau per
//! column, the frontier rows and one table per model and grid, around the
//! reading (`reading`).

use std::fmt::Write as _;

use lbm_core::refine::tau_fine;

use super::cases::{
    CENTER, Config, DIMS, FRONTIER_BASE, Model, NESTED_LO, NESTED_SPAN, PATCH_LO, PATCH_SPAN, RADIUS, patch_spec,
    reynolds,
};
use super::csv::round_sig;
use super::reading::reading;
use super::runner::{CaseResult, Kind, boundary, find};
use super::{Plan, Run};
use crate::machine::{cpu_and_threads, today};

/// A tau of the map, or `none`.
pub(super) fn fmt_tau(t: Option<f64>) -> String {
    t.map_or("none".into(), |t| format!("{t}"))
}

/// The document: the set-up, the reading, the smallest stable tau, the frontier rows and the maps.
pub(super) fn markdown(plan: &Plan, results: &[CaseResult], command: &str, run: &Run) -> String {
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
        cpu_and_threads(),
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
