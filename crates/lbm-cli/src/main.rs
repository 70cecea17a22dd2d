//! The `lbm` command: `lbm run SCENE` and `lbm check SCENE`.
#![warn(missing_docs)]

mod accuracy;
#[cfg(feature = "gpu")]
mod device_bench;
mod plot;
mod stability;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use lbm_core::backend::Backend;
use lbm_core::cpu::CpuBackend;
use lbm_core::fields::FieldBackend;
use lbm_core::lattice::D3Q19;
use lbm_scene::{BackendChoice, Pipeline, RunSummary, Scene};

/// Locally-refined lattice Boltzmann scenes (Zhao et al. 2007).
#[derive(Parser)]
#[command(name = "lbm", version, about)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scene file and write its outputs.
    Run {
        /// Scene file (TOML).
        scene: PathBuf,
        /// Backend (default: the scene's, else auto).
        #[arg(long, value_enum)]
        backend: Option<BackendArg>,
        /// Output folder (default: the scene's output.dir, else `out`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Coarse steps (default: the scene's).
        #[arg(long)]
        steps: Option<u64>,
        /// Print a JSON summary on stdout at the end.
        #[arg(long)]
        json: bool,
    },
    /// Check a scene file and report every problem found.
    Check {
        /// Scene file (TOML).
        scene: PathBuf,
    },
    /// Error against run time on reference cases; writes docs/accuracy.md, a CSV and a PNG plot.
    Accuracy(accuracy::Args),
    /// Stability map over (tau, inlet velocity) for each collision model and refinement ratio.
    Stability(stability::Args),
    /// One markdown table of the wgpu backend on this adapter: copy bandwidth,
    /// uniform MLUPS, the Fig. 5 scene, CPU vs GPU (benches/device.sh runs it).
    #[cfg(feature = "gpu")]
    BenchDevice(device_bench::Args),
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendArg {
    Cpu,
    Gpu,
    Auto,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Check { scene } => match Scene::load(&scene) {
            Ok(s) => {
                println!("{}: ok", scene.display());
                print_plan(&s);
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("{}: {} problem(s)", scene.display(), e.problems.len());
                for p in &e.problems {
                    eprintln!("  error: {p}");
                }
                ExitCode::from(2)
            }
        },
        Cmd::Run { scene, backend, out, steps, json } => run(scene, backend, out, steps, json),
        Cmd::Accuracy(a) => accuracy::run(a),
        Cmd::Stability(a) => stability::run(a),
        #[cfg(feature = "gpu")]
        Cmd::BenchDevice(a) => device_bench::run(a),
    }
}

fn print_plan(s: &Scene) {
    let d = s.coarse.dims;
    eprintln!("  coarse grid {}x{}x{}, {}", d.nx, d.ny, d.nz, s.tau_note);
    for (i, p) in s.patches.iter().enumerate() {
        let f = p.spec.dims;
        eprintln!(
            "  patch {i}: {}x{}x{} fine nodes, ratio {}, origin {:?}, tau_f = {:.4}, {}{}{}{}{}",
            f.nx,
            f.ny,
            f.nz,
            p.spec.ratio,
            p.spec.origin,
            lbm_core::refine::tau_fine(s.tau, s.total_ratio(i)),
            p.spec.coupling.name(),
            if p.spec.filter { " (filtered)" } else { "" },
            match p.parent {
                None => String::new(),
                Some(k) => format!(", inside patch {k} (depth {}, spacing 1/{})", s.depth(i), s.total_ratio(i)),
            },
            p.follow.map_or(String::new(), |k| format!(", follows obstacle {k}")),
            match (p.schedule.start, p.schedule.stop) {
                (0, None) => String::new(),
                (a, None) => format!(", from step {a}"),
                (a, Some(b)) => format!(", steps {a}..{b}"),
            }
        );
    }
    let stages: Vec<&str> = s.stages().iter().map(|x| x.name()).collect();
    eprintln!("  stages: {}", stages.join(", "));
    for w in &s.warnings {
        eprintln!("  {w}");
    }
}

fn run(path: PathBuf, backend: Option<BackendArg>, out: Option<PathBuf>, steps: Option<u64>, json: bool) -> ExitCode {
    let mut scene = match Scene::load(&path) {
        Ok(s) => s,
        Err(e) => {
            for p in &e.problems {
                eprintln!("error: {p}");
            }
            return ExitCode::from(2);
        }
    };
    if let Some(o) = out {
        scene.out_dir = o;
    }
    if let Some(n) = steps {
        if n == 0 {
            eprintln!("error: --steps = 0: must be at least 1");
            return ExitCode::from(2);
        }
        scene.steps = n;
    }
    let choice = match backend {
        Some(BackendArg::Cpu) => BackendChoice::Cpu,
        Some(BackendArg::Gpu) => BackendChoice::Gpu,
        Some(BackendArg::Auto) => BackendChoice::Auto,
        None => scene.backend,
    };
    eprintln!("{}", path.display());
    print_plan(&scene);
    match choice {
        BackendChoice::Cpu => go(CpuBackend::<D3Q19, f32>::new(), scene, json),
        BackendChoice::Gpu => match open_gpu() {
            Ok(g) => go_gpu(g, scene, json),
            Err(e) => {
                eprintln!("error: backend = gpu: {e}");
                ExitCode::from(2)
            }
        },
        BackendChoice::Auto => match open_gpu() {
            Ok(g) if !is_software(&g) => go_gpu(g, scene, json),
            Ok(g) => {
                eprintln!(
                    "backend auto: the only adapter, {}, is a software rasteriser, slower than the CPU backend; \
                     using the CPU (--backend gpu forces it)",
                    g.name()
                );
                drop(g);
                go(CpuBackend::<D3Q19, f32>::new(), scene, json)
            }
            Err(e) => {
                eprintln!("backend auto: no GPU ({e}); using the CPU");
                go(CpuBackend::<D3Q19, f32>::new(), scene, json)
            }
        },
    }
}

#[cfg(feature = "gpu")]
type Gpu = lbm_gpu::GpuBackend;
#[cfg(not(feature = "gpu"))]
type Gpu = CpuBackend<D3Q19, f32>;

#[cfg(feature = "gpu")]
fn open_gpu() -> Result<Gpu, String> {
    lbm_gpu::GpuBackend::new().map_err(|e| e.to_string())
}
#[cfg(not(feature = "gpu"))]
fn open_gpu() -> Result<Gpu, String> {
    Err("this lbm was built without the `gpu` feature".into())
}

/// Software Vulkan/GL adapters (Mesa's llvmpipe/lavapipe, SwiftShader) run
/// the kernels on the CPU, several times slower than the rayon backend.
fn is_software(g: &Gpu) -> bool {
    let n = g.name().to_lowercase();
    ["llvmpipe", "lavapipe", "swiftshader", "softpipe"].iter().any(|s| n.contains(s))
}

fn go_gpu(g: Gpu, scene: Scene, json: bool) -> ExitCode {
    go(g, scene, json)
}

fn go<B: FieldBackend<Lattice = D3Q19, Real = f32>>(backend: B, scene: Scene, json: bool) -> ExitCode {
    let name = backend.name();
    let steps = scene.steps;
    let mut pipe = match Pipeline::new(backend, scene) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    // Only now, with every check passed, touch the output folder.
    if let Err(e) = pipe.scene().prepare_output() {
        for p in &e.problems {
            eprintln!("error: {p}");
        }
        return ExitCode::from(2);
    }
    eprintln!("  backend: {name}");
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // A second Ctrl-C while the first is being honoured is ignored; the step finishes.
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)) {
            eprintln!("warning: Ctrl-C handler not installed: {e}");
        }
    }
    let bar = ProgressBar::new(steps);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps  {per_sec}  {msg}  eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let t0 = Instant::now();
    let mut error = None;
    let mut interrupted = false;
    for _ in 0..steps {
        if stop.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        if let Err(e) = pipe.step() {
            error = Some(e);
            break;
        }
        bar.inc(1);
        let n = pipe.time();
        if n.is_multiple_of(10) {
            let el = t0.elapsed().as_secs_f64();
            let mlups = pipe.cells_per_step() as f64 * n as f64 / el / 1e6;
            bar.set_message(format!("{mlups:.1} MLUPS"));
        }
    }
    bar.finish_and_clear();
    if let Some(e @ lbm_core::error::LbmError::Unstable { .. }) = &error {
        match pipe.write_failure_snapshot(e) {
            Ok(paths) => {
                let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
                eprintln!("final diagnostic snapshot: {}", names.join(", "));
            }
            Err(w) => eprintln!("warning: the diagnostic snapshot could not be written: {w}"),
        }
    }
    if interrupted {
        eprintln!("stopped by Ctrl-C after step {}; keeping the outputs written so far", pipe.time());
    }
    let summary = pipe.finish(interrupted || error.is_some());
    if let Some(e) = error {
        eprintln!("error: {e}");
        eprintln!("outputs written before the failure are kept in {}", pipe.scene().out_dir.display());
        return ExitCode::from(1);
    }
    match summary {
        Ok(s) => {
            print_summary(&s);
            if json {
                println!("{}", serde_json::to_string_pretty(&s.to_json()).unwrap_or_default());
            }
            if interrupted { ExitCode::from(130) } else { ExitCode::SUCCESS }
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

fn print_summary(s: &RunSummary) {
    eprintln!("  {} steps in {:.2} s: {:.1} MLUPS on {}", s.steps, s.wall_s, s.mlups, s.backend);
    let ms: Vec<String> = s.stage_ms.iter().map(|(k, v)| format!("{k} {v:.2} ms")).collect();
    eprintln!("  per step: {}", ms.join(", "));
    eprintln!("  active stages: {}", s.stages.join(", "));
    for (k, b) in &s.bytes {
        eprintln!("  {k}: {b} bytes ({:.2} MiB)", *b as f64 / (1u64 << 20) as f64);
    }
    for p in &s.patches {
        eprintln!(
            "  patch {}: depth {}, parent {}, {}{}, ratio {} (1/{} of a coarse cell), {}, {:.2} MiB",
            p.index,
            p.depth,
            p.parent.map_or("coarse grid".to_string(), |k| format!("patch {k}")),
            p.coupling,
            if p.filter { " filtered" } else { "" },
            p.ratio,
            p.total_ratio,
            if p.active { "active at the end" } else { "inactive at the end" },
            p.bytes as f64 / (1u64 << 20) as f64
        );
    }
    if !s.patches.is_empty() {
        let ms: Vec<String> = s.refine_ms.iter().map(|(k, v)| format!("{k} {v:.2}")).collect();
        eprintln!("  refinement ms per step: {}", ms.join(", "));
    }
    if let Some(d) = &s.device {
        let c = &d.counters;
        let per = |v: u64| v as f64 / d.steps.max(1) as f64;
        let down: Vec<String> = c.downloads.iter().map(|(k, t)| format!("{k} {} B", t.bytes)).collect();
        eprintln!(
            "  device: {} submissions ({:.2} per step), {:.0} B up and {:.0} B down per step; read back over {} \
             frames and {} checks: {}",
            c.submissions,
            per(c.submissions),
            per(c.upload_bytes()),
            per(c.download_bytes()),
            d.frames,
            d.checks,
            if down.is_empty() { "nothing".to_string() } else { down.join(", ") }
        );
    }
    eprintln!("  mass drift {:.3e}, max Mach {:.3}", s.mass_drift, s.max_mach);
    for (i, f) in s.forces.iter().enumerate() {
        eprintln!("  obstacle {i} force [{:.4e}, {:.4e}, {:.4e}]", f[0], f[1], f[2]);
    }
    eprintln!("  {} files written", s.files.len());
}
