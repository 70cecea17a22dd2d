//! `lbm stability`: where flow past a sphere stays stable, over (tau, inlet
//! velocity), for BGK, TRT and regularised BGK, on a uniform grid and with a
//! patch of ratio 2 or 4 around the sphere: one-way (the paper's) and two-way
//! on the whole map; two-way with Lagrava's filter and two nested two-way
//! patches at the frontier of the two-way n = 2 map. Each case runs a fixed number of
//! coarse steps under the solver's own instability checks (default
//! [`RunParams`](lbm_core::solver::RunParams)); the first check that fires
//! is what the map records. Writes `stability.md`, `stability.csv` and
//! `img/stability.png` under `--out`, all at the end and each through a
//! temporary name.
//!
//! The parts: `cases` (the channel, the maps, the models and grids),
//! `runner` (the job runner and the solver runner), `csv`, `report` (the
//! document's set-up and tables), `reading` (its prose reading, from the
//! run's numbers) and `figure` (the PNG).

mod cases;
mod csv;
mod figure;
mod reading;
mod report;
mod runner;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use cases::{Case, Config, FRONTIER_BASE, Model, QUICK_TAUS, QUICK_US, TAUS, US, reynolds};
use runner::{CaseResult, boundary, run_all};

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

/// The map of one run: its tau rows, its u columns and the steps a case must survive.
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
    let csv = csv::csv_text(&results, plan.steps);
    let md = report::markdown(&plan, &results, &command, &run);
    let png = match figure::draw_png(&plan, &results) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: drawing the map: {e}");
            return ExitCode::from(1);
        }
    };
    match crate::plot::write_outputs(&args.out, "stability", &md, &csv, png) {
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
