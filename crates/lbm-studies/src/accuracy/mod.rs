//! `lbm accuracy`: error against wall time on a fixed set of reference cases
//! (shear wave, Taylor-Green vortex, force-driven channel, flow past a
//! sphere), each at several resolutions, in every configuration: uniform
//! coarse, uniform fine, coarse + patch (one-way: paper's and moment
//! interpolation; two-way), coarse + two nested two-way patches, on CPU f32,
//! CPU f64 and GPU f32. Fits the convergence order per case and
//! configuration, prints where the time went, and writes `accuracy.md`,
//! `accuracy.csv` and `img/accuracy.png` under `--out`, all at the end and
//! each through a temporary name.
//!
//! The parts: `cases` (the set-ups and error measures), `runner` (the
//! devices, one run, the loop over a case), `report` (fits, CSV, printed
//! times, the document), `reading` (the document's reading and goal check,
//! from the run's numbers) and `figure` (the PNG).

mod cases;
mod figure;
mod reading;
mod report;
mod runner;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use crate::machine::{cpu_description, load_average};
pub use cases::{Case, Layout, Setup};
use runner::{Device, GpuStatus, Outcome, Variant, resolutions, run_case};

/// Arguments of `lbm accuracy`.
#[derive(clap::Args)]
pub struct Args {
    /// Output folder: writes accuracy.md, accuracy.csv and img/accuracy.png there.
    #[arg(long, default_value = "docs")]
    out: PathBuf,
    /// Small resolutions and short runs (seconds; for tests). The numbers are not converged.
    #[arg(long)]
    quick: bool,
    /// Skip the GPU configurations (the same as leaving gpu-f32 out of --devices).
    #[arg(long)]
    no_gpu: bool,
    /// Only these cases (comma-separated) [default: all].
    #[arg(long, value_enum, value_delimiter = ',')]
    cases: Vec<Case>,
    /// Only these devices (comma-separated) [default: all].
    #[arg(long, value_enum, value_delimiter = ',')]
    devices: Vec<Device>,
    /// Wall rule of the sphere: half-way bounce-back or Bouzidi's
    /// interpolated bounce-back (the other cases have no obstacle).
    #[arg(long, value_enum, default_value = "staircase")]
    walls: WallsArg,
    /// Resolutions to run instead of the case's own list (comma-separated,
    /// with exactly one case in --cases); the sphere's reference is the
    /// uniform fine run at the largest.
    #[arg(long, value_delimiter = ',')]
    resolutions: Vec<usize>,
    /// The sphere's inflow: uniform, or the duct's parabolic profile (zero
    /// on the side walls, U on the axis).
    #[arg(long, value_enum, default_value = "uniform")]
    sphere_inlet: InletArg,
    /// Collision operator of every case and grid: BGK (the paper's), TRT
    /// with the magic parameter of --magic, or regularised BGK.
    #[arg(long, value_enum, default_value = "bgk")]
    collision: CollisionArg,
    /// TRT's magic parameter Lambda = (tau+ - 1/2)(tau- - 1/2), with
    /// --collision trt only [default: 3/16, which puts half-way bounce-back
    /// walls mid-link for Poiseuille flow at every tau].
    #[arg(long)]
    magic: Option<f64>,
}

/// `--collision`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CollisionArg {
    /// Single relaxation time.
    Bgk,
    /// Two relaxation times (Ginzburg), Lambda from --magic.
    Trt,
    /// Regularised BGK (Latt and Chopard).
    Regularized,
}

/// TRT's magic parameter without `--magic`.
pub const DEFAULT_MAGIC: f64 = 3.0 / 16.0;

/// The operator `--collision` and `--magic` ask for, or why they cannot
/// be run: a magic parameter that is not positive and finite, or one given
/// without TRT.
fn chosen_collision(args: &Args) -> Result<lbm_core::grid::Collision, String> {
    use lbm_core::grid::Collision;
    match (args.collision, args.magic) {
        (CollisionArg::Trt, m) => {
            let magic = m.unwrap_or(DEFAULT_MAGIC);
            if !(magic.is_finite() && magic > 0.0) {
                return Err(format!("--magic = {magic}: the TRT magic parameter must be positive and finite"));
            }
            Ok(Collision::Trt { magic })
        }
        (c, Some(m)) => {
            // As typed on the command line (clap's name of the value).
            let name = clap::ValueEnum::to_possible_value(&c).map(|v| v.get_name().to_string()).unwrap_or_default();
            Err(format!("--magic = {m}: only with --collision trt, not {name}"))
        }
        (CollisionArg::Bgk, None) => Ok(Collision::Bgk),
        (CollisionArg::Regularized, None) => Ok(Collision::Regularized),
    }
}

/// `--sphere-inlet`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum InletArg {
    /// U across the whole inlet face.
    Uniform,
    /// The product of parabolas across the duct, U on its axis.
    Parabolic,
}

/// `--walls`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum WallsArg {
    /// Half-way bounce-back.
    Staircase,
    /// Bouzidi, Firdaouss and Lallemand's interpolated bounce-back.
    Interpolated,
}

impl WallsArg {
    fn walls(self) -> lbm_core::geometry::Walls {
        match self {
            WallsArg::Staircase => lbm_core::geometry::Walls::Staircase,
            WallsArg::Interpolated => lbm_core::geometry::Walls::Interpolated,
        }
    }
}

fn list(v: &[usize]) -> String {
    v.iter().map(|r| r.to_string()).collect::<Vec<_>>().join(",")
}

/// `--resolutions`, checked, sorted and without repeats, for the one case
/// given; `None` when it is not given (every case runs its own list).
fn chosen_resolutions(args: &Args, cases: &[Case]) -> Result<Option<Vec<usize>>, String> {
    if args.resolutions.is_empty() {
        return Ok(None);
    }
    let [case] = cases else {
        return Err(format!("needs exactly one case in --cases, not {}", cases.len()));
    };
    for &r in &args.resolutions {
        case.check_res(r)?;
    }
    let mut v = args.resolutions.clone();
    v.sort();
    v.dedup();
    Ok(Some(v))
}

/// Runs `lbm accuracy`.
pub fn run(args: Args) -> ExitCode {
    let t_start = Instant::now();
    let load_start = load_average();
    if let Err(e) = crate::plot::check_out_dir(&args.out) {
        eprintln!("error: --out = {}: {e}", args.out.display());
        return ExitCode::from(2);
    }
    let mut cases: Vec<Case> = if args.cases.is_empty() { Case::ALL.to_vec() } else { args.cases.clone() };
    cases.sort();
    cases.dedup();
    let chosen = match chosen_resolutions(&args, &cases) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("error: --resolutions = {}: {e}", list(&args.resolutions));
            return ExitCode::from(2);
        }
    };
    let res_of = |case: Case| chosen.clone().unwrap_or_else(|| resolutions(case, args.quick).to_vec());
    let mut devices: Vec<Device> = if args.devices.is_empty() { Device::ALL.to_vec() } else { args.devices.clone() };
    if args.no_gpu {
        devices.retain(|&d| d != Device::GpuF32);
    }
    devices.sort();
    devices.dedup();
    let collision = match chosen_collision(&args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let variant = Variant { walls: args.walls.walls(), parabolic: args.sphere_inlet == InletArg::Parabolic, collision };
    let require_gpu = std::env::var("LBM_REQUIRE_GPU").is_ok_and(|v| v == "1");
    let (gpu, gpu_status) = if !devices.contains(&Device::GpuF32) {
        (None, GpuStatus::Skipped)
    } else {
        match crate::gpu::open_gpu() {
            Ok(g) => {
                let name = lbm_core::backend::Backend::name(&g);
                eprintln!("GPU: {name}");
                (Some(g), GpuStatus::Used(name))
            }
            Err(e) if require_gpu => {
                eprintln!("error: LBM_REQUIRE_GPU=1 but no GPU adapter opened: {e}");
                return ExitCode::from(2);
            }
            Err(e) => {
                eprintln!("GPU configurations skipped: no GPU adapter opened ({e})");
                (None, GpuStatus::Unavailable(e))
            }
        }
    };
    let command = std::iter::once("lbm".to_string()).chain(std::env::args().skip(1)).collect::<Vec<_>>().join(" ");
    let threads = rayon::current_num_threads();
    eprintln!(
        "lbm accuracy{}: cases {}; CPU {threads} threads",
        if args.quick { " --quick" } else { "" },
        cases.iter().map(|c| c.key()).collect::<Vec<_>>().join(", ")
    );

    // The GPU compiles a pipeline on its first use (20-40 ms each on lavapipe):
    // do that on tiny runs of every case and layout first, so the timed runs
    // measure the kernels, not the compiler.
    let mut warmup_s = 0.0;
    if let Some(g) = &gpu {
        let t = Instant::now();
        for &case in &cases {
            let mut s = variant.apply(Setup::new(case, res_of(case)[0], args.quick));
            s.steps = 2;
            for layout in Layout::ALL {
                if let Err(e) = runner::run(g.clone(), &s, layout) {
                    eprintln!("error: GPU warm-up, {}, {}: {e}", case.name(), layout.name());
                    return ExitCode::from(1);
                }
            }
        }
        warmup_s = t.elapsed().as_secs_f64();
        eprintln!("GPU warm-up (pipeline compilation on 2-step runs): {warmup_s:.2} s");
    }

    let mut rows = Vec::new();
    let mut skipped = Vec::new();
    let mut other = Duration::ZERO;
    for &case in &cases {
        if let Err(e) = run_case(
            case,
            &res_of(case),
            args.quick,
            variant,
            &devices,
            gpu.as_ref(),
            &mut rows,
            &mut skipped,
            &mut other,
        ) {
            eprintln!("error: {} failed: {e}", case.name());
            return ExitCode::from(1);
        }
    }
    let outcome = Outcome {
        command,
        quick: args.quick,
        cases,
        rows,
        skipped,
        gpu: gpu_status,
        threads,
        total_s: t_start.elapsed().as_secs_f64(),
        other_s: other.as_secs_f64(),
        warmup_s,
        cpu: cpu_description(),
        load: load_start.zip(load_average()).map(|(a, b)| [a, b]),
        variant,
    };
    let t_report = Instant::now();
    let fits = report::fits(&outcome.rows);
    report::print_orders(&fits, &report::drag_fits(&outcome.rows));
    let csv = report::csv(&outcome.rows);
    let png = match figure::draw(&outcome, &fits) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: drawing the figure: {e}");
            return ExitCode::from(1);
        }
    };
    let draw_s = t_report.elapsed().as_secs_f64();
    report::print_times(&outcome, draw_s);
    let md = report::markdown(&outcome, &fits, draw_s);
    match crate::plot::write_outputs(&args.out, "accuracy", &md, &csv, png) {
        Ok(paths) => {
            for p in paths {
                eprintln!("wrote {}", p.display());
            }
            eprintln!("total {:.1} s", t_start.elapsed().as_secs_f64());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}
