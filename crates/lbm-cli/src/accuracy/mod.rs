//! `lbm accuracy`: error against wall time on a fixed set of reference cases
//! (shear wave, Taylor-Green vortex, force-driven channel, flow past a
//! sphere), each at several resolutions, in every configuration: uniform
//! coarse, uniform fine, coarse + patch (one-way: paper's and moment
//! interpolation; two-way), coarse + two nested two-way patches, on CPU f32,
//! CPU f64 and GPU f32. Fits the convergence order per case and
//! configuration, prints where the time went, and writes `accuracy.md`,
//! `accuracy.csv` and `img/accuracy.png` under `--out`, all at the end and
//! each through a temporary name.

mod cases;
mod figure;
mod report;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use lbm_core::cpu::CpuBackend;
use lbm_core::error::Result;
use lbm_core::lattice::D3Q19;
use lbm_core::refine::StageTimes;

pub use cases::{Case, Layout, Setup};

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
}

/// Where a run executes, and in which precision.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, clap::ValueEnum)]
pub enum Device {
    /// The rayon backend in f32.
    CpuF32,
    /// The rayon backend in f64.
    CpuF64,
    /// The wgpu backend (f32).
    GpuF32,
}

impl Device {
    /// Every device.
    pub const ALL: [Device; 3] = [Device::CpuF32, Device::CpuF64, Device::GpuF32];
    /// Name in text.
    pub fn name(self) -> &'static str {
        match self {
            Device::CpuF32 => "CPU f32",
            Device::CpuF64 => "CPU f64",
            Device::GpuF32 => "GPU f32",
        }
    }
    /// Name in the CSV.
    pub fn key(self) -> &'static str {
        match self {
            Device::CpuF32 => "cpu-f32",
            Device::CpuF64 => "cpu-f64",
            Device::GpuF32 => "gpu-f32",
        }
    }
}

/// Resolutions per case (coarse cells across the reference length).
fn resolutions(case: Case, quick: bool) -> &'static [usize] {
    match (case, quick) {
        (Case::ShearWave, false) => &[8, 16, 32, 64],
        (Case::TaylorGreen, false) => &[16, 32, 64],
        (Case::Channel, false) => &[8, 16, 32],
        (Case::Sphere, false) => &[3, 5, 7],
        (Case::ShearWave, true) => &[8, 16, 32],
        (Case::TaylorGreen, true) => &[8, 16],
        (Case::Channel, true) => &[4, 8],
        (Case::Sphere, true) => &[2, 3],
    }
}

/// Largest run (cell updates) per device; larger ones are left out, and the
/// document lists them. Lavapipe, the only adapter here, does 0.2-2 MLUPS
/// and about 1-2 ms per dispatch.
pub fn update_cap(device: Device, quick: bool) -> u64 {
    match (device, quick) {
        (Device::CpuF32, _) => u64::MAX,
        (Device::CpuF64, false) => 250_000_000,
        (Device::CpuF64, true) => 20_000_000,
        (Device::GpuF32, false) => 10_000_000,
        (Device::GpuF32, true) => 1_000_000,
    }
}

/// The GPU runs the smallest resolutions only (on lavapipe even those take seconds).
pub const GPU_RESOLUTIONS: usize = 2;

/// Why a run is left out, if it is: `index` is the resolution's place in the case's list.
fn left_out(device: Device, index: usize, updates: u64, quick: bool) -> Option<(bool, String)> {
    if device == Device::GpuF32 && index >= GPU_RESOLUTIONS {
        return Some((false, format!("the GPU runs the {GPU_RESOLUTIONS} smallest resolutions only")));
    }
    let cap = update_cap(device, quick);
    (updates > cap).then(|| {
        let why = format!(
            "{:.1} M cell updates, over the {} budget of {:.0} M",
            updates as f64 / 1e6,
            device.name(),
            cap as f64 / 1e6
        );
        (true, why)
    })
}

/// The configuration a curve belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Config {
    /// Which grids.
    pub layout: Layout,
    /// Which backend and precision.
    pub device: Device,
}

impl Config {
    /// Name in text.
    pub fn name(&self) -> String {
        format!("{}, {}", self.layout.name(), self.device.name())
    }
}

/// One run, measured.
#[derive(Clone, Debug)]
pub struct Row {
    /// The case.
    pub case: Case,
    /// The configuration.
    pub config: Config,
    /// Coarse cells across the reference length.
    pub res: usize,
    /// Finest spacing, in reference lengths.
    pub h: f64,
    /// Cells, all grids.
    pub cells: usize,
    /// Cell updates over the run, all grids.
    pub updates: u64,
    /// Coarse steps.
    pub steps: u64,
    /// Bytes of population storage.
    pub bytes: u128,
    /// Set-up wall seconds (grids, initial state, patch).
    pub setup_s: f64,
    /// Stepping wall seconds.
    pub step_s: f64,
    /// Evaluation wall seconds (download, sampling, error).
    pub eval_s: f64,
    /// The driver's per-stage times.
    pub stages: StageTimes,
    /// The error (see the case for its norm); 0 for the sphere's reference run.
    pub error: f64,
    /// Analytic cases: the error over the part of the domain outside the patch box.
    pub error_outside: Option<f64>,
    /// This run is the sphere's reference.
    pub reference: bool,
    /// The sphere's reference grid run on another device: its error is the
    /// precision or backend difference alone, not a point of a curve.
    pub same_grid_as_reference: bool,
    /// Sphere: C_d at 90 % of the run and at the end.
    pub drag: Option<[f64; 2]>,
}

impl Row {
    /// Wall seconds of the run: set-up + stepping + evaluation.
    pub fn wall_s(&self) -> f64 {
        self.setup_s + self.step_s + self.eval_s
    }
    /// Whether the run is a point of its configuration's curve (fit and figure).
    pub fn on_curve(&self) -> bool {
        !self.reference && !self.same_grid_as_reference && self.error > 0.0 && self.error.is_finite()
    }
}

/// A run left out.
#[derive(Clone, Debug)]
pub struct Skip {
    /// The case.
    pub case: Case,
    /// The configuration.
    pub config: Config,
    /// The resolution.
    pub res: usize,
    /// Over a device's cell-update budget (else: beyond the GPU's resolutions).
    pub over_budget: bool,
    /// Why, in words.
    pub why: String,
}

/// What the GPU configurations ran on, or why they did not run.
#[derive(Clone, Debug)]
pub enum GpuStatus {
    /// Ran on this adapter.
    Used(String),
    /// Not asked for (`--no-gpu`, or `--devices` without gpu-f32).
    Skipped,
    /// No adapter opened.
    Unavailable(String),
}

/// Everything the report needs.
pub struct Outcome {
    /// The command line.
    pub command: String,
    /// `--quick`.
    pub quick: bool,
    /// Cases run.
    pub cases: Vec<Case>,
    /// Every run.
    pub rows: Vec<Row>,
    /// Runs left out.
    pub skipped: Vec<Skip>,
    /// GPU status.
    pub gpu: GpuStatus,
    /// CPU threads.
    pub threads: usize,
    /// Wall seconds of the whole command up to the report.
    pub total_s: f64,
    /// Wall seconds outside the runs (probe set-up, reference sampling).
    pub other_s: f64,
    /// Wall seconds of the GPU warm-up (pipelines compiled on tiny untimed runs).
    pub warmup_s: f64,
    /// The CPU, from /proc/cpuinfo: model, logical processors, vector extensions.
    pub cpu: String,
    /// One-minute load average (/proc/loadavg) at the start and at the end of the runs.
    pub load: Option<[f64; 2]>,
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
    let mut devices: Vec<Device> = if args.devices.is_empty() { Device::ALL.to_vec() } else { args.devices.clone() };
    if args.no_gpu {
        devices.retain(|&d| d != Device::GpuF32);
    }
    devices.sort();
    devices.dedup();
    let require_gpu = std::env::var("LBM_REQUIRE_GPU").is_ok_and(|v| v == "1");
    let (gpu, gpu_status) = if !devices.contains(&Device::GpuF32) {
        (None, GpuStatus::Skipped)
    } else {
        match crate::open_gpu() {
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
            let mut s = Setup::new(case, resolutions(case, args.quick)[0], args.quick);
            s.steps = 2;
            for layout in Layout::ALL {
                if let Err(e) = cases::run(g.clone(), &s, layout) {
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
        if let Err(e) = run_case(case, args.quick, &devices, gpu.as_ref(), &mut rows, &mut skipped, &mut other) {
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
    };
    let t_report = Instant::now();
    let fits = report::fits(&outcome.rows);
    report::print_orders(&fits);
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
    match write_outputs(&args.out, &md, &csv, png) {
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

/// Runs every configuration of `case` at its resolutions.
fn run_case(
    case: Case,
    quick: bool,
    devices: &[Device],
    gpu: Option<&crate::Gpu>,
    rows: &mut Vec<Row>,
    skipped: &mut Vec<Skip>,
    other: &mut Duration,
) -> Result<()> {
    let res = resolutions(case, quick);
    eprintln!("{}: {} = {:?}", case.name(), case.res_name(), res);
    // The sphere's reference: the CPU f32 uniform fine run at the largest resolution.
    let top = *res.last().expect("at least one resolution");
    let reference = Config { layout: Layout::Fine, device: Device::CpuF32 };
    let mut probes = Vec::new();
    let mut ref_u = Vec::new();
    let mut order: Vec<(Config, usize)> = Vec::new();
    if case == Case::Sphere {
        // Needed by every other sphere run, whichever devices were asked for.
        order.push((reference, top));
    }
    for &device in devices {
        for layout in Layout::ALL {
            for &r in res {
                let c = Config { layout, device };
                if !(case == Case::Sphere && c == reference && r == top) {
                    order.push((c, r));
                }
            }
        }
    }
    for (config, r) in order {
        if config.device == Device::GpuF32 && gpu.is_none() {
            continue;
        }
        let setup = Setup::new(case, r, quick);
        let (cells, updates) = setup.size(config.layout);
        let is_ref = case == Case::Sphere && config == reference && r == top;
        let index = res.iter().position(|&x| x == r).expect("a listed resolution");
        if let Some((over_budget, why)) = left_out(config.device, index, updates, quick).filter(|_| !is_ref) {
            skipped.push(Skip { case, config, res: r, over_budget, why });
            continue;
        }
        let out = match config.device {
            Device::CpuF32 => cases::run(CpuBackend::<D3Q19, f32>::new(), &setup, config.layout)?,
            Device::CpuF64 => cases::run(CpuBackend::<D3Q19, f64>::new(), &setup, config.layout)?,
            Device::GpuF32 => cases::run(gpu.expect("checked").clone(), &setup, config.layout)?,
        };
        let t = Instant::now();
        let error_outside = (case != Case::Sphere).then(|| cases::analytic_error_outside(&setup, &out.grids));
        let error = if case == Case::Sphere {
            if is_ref {
                let t0 = Instant::now();
                probes = cases::sphere_probes();
                ref_u = cases::sample_probes(&setup, &out.grids, &probes);
                *other += t0.elapsed();
                0.0
            } else {
                let u = cases::sample_probes(&setup, &out.grids, &probes);
                cases::relative_l2(&u, &ref_u)
            }
        } else {
            cases::analytic_error(&setup, &out.grids)
        };
        let eval_s = if is_ref { out.download_s } else { out.download_s + t.elapsed().as_secs_f64() };
        let row = Row {
            case,
            config,
            res: r,
            h: setup.h(config.layout),
            cells,
            updates,
            steps: setup.steps,
            bytes: out.bytes,
            setup_s: out.setup_s,
            step_s: out.step_s,
            eval_s,
            stages: out.stages,
            error,
            error_outside,
            reference: is_ref,
            same_grid_as_reference: case == Case::Sphere && config.layout == Layout::Fine && r == top && !is_ref,
            drag: out.drag,
        };
        eprintln!(
            "  {:<48} {} = {:>3}: {:>9} cells, {:>6} steps, {:>8.2} s ({:>6.1} MLUPS), error {}{}",
            config.name(),
            case.res_symbol(),
            r,
            cells,
            setup.steps,
            row.wall_s(),
            updates as f64 / row.step_s / 1e6,
            if is_ref { "reference".to_string() } else { format!("{error:.3e}") },
            row.drag.map_or(String::new(), |d| format!(", C_d {:.3}", d[1])),
        );
        rows.push(row);
    }
    Ok(())
}

/// The one-minute load average (Linux): how busy the machine was besides this command.
fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg").ok()?.split_whitespace().next()?.parse().ok()
}

/// "AMD EPYC, 2 logical CPUs, AVX2 + FMA" from /proc/cpuinfo (Linux), or what is known.
pub(crate) fn cpu_description() -> String {
    let Ok(info) = std::fs::read_to_string("/proc/cpuinfo") else {
        return format!("{} logical CPUs", std::thread::available_parallelism().map_or(0, |n| n.get()));
    };
    let field = |name: &str| {
        info.lines().find(|l| l.starts_with(name)).and_then(|l| l.split(':').nth(1)).map(|v| v.trim().to_string())
    };
    let model = field("model name").unwrap_or_else(|| "unknown CPU".into());
    let count = info.lines().filter(|l| l.starts_with("processor")).count();
    let flags = field("flags").unwrap_or_default();
    let has = |f: &str| flags.split_whitespace().any(|x| x == f);
    let ext: Vec<&str> = [("avx512f", "AVX-512"), ("avx2", "AVX2"), ("fma", "FMA")]
        .iter()
        .filter(|(f, _)| has(f))
        .map(|(_, n)| *n)
        .collect();
    format!(
        "{model}, {count} logical CPUs{}",
        if ext.is_empty() { String::new() } else { format!(", {}", ext.join(" + ")) }
    )
}

/// Writes the three files, each through a temporary name, once everything is computed.
fn write_outputs(
    out: &Path,
    md: &str,
    csv: &str,
    png: (u32, u32, Vec<u8>),
) -> std::result::Result<Vec<PathBuf>, String> {
    let img = out.join("img");
    std::fs::create_dir_all(&img).map_err(|e| format!("{}: {e}", img.display()))?;
    let write = |path: &Path, text: &str| -> std::result::Result<(), String> {
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, text).map_err(|e| format!("{}: {e}", tmp.display()))?;
        std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
    };
    let (md_p, csv_p, png_p) = (out.join("accuracy.md"), out.join("accuracy.csv"), img.join("accuracy.png"));
    write(&csv_p, csv)?;
    crate::plot::save_png(&png_p, png.0, png.1, png.2)?;
    write(&md_p, md)?;
    Ok(vec![md_p, csv_p, png_p])
}
