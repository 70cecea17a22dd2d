//! The `lbm` command: `lbm run SCENE` and `lbm check SCENE`; the studies
//! `lbm accuracy` and `lbm stability` are the lbm-studies crate's.
#![warn(missing_docs)]

mod detail;
#[cfg(feature = "gpu")]
mod device_bench;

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
use lbm_studies::gpu::{Gpu, open_gpu};
use lbm_studies::{accuracy, stability};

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
        /// Write a checkpoint (`checkpoint.lbmck` in the output folder,
        /// atomically) every N coarse steps, for `lbm resume`.
        #[arg(long, value_name = "N")]
        checkpoint_every: Option<u64>,
    },
    /// Continue the run in DIR from its last checkpoint (same scene, steps
    /// and backend as the run that wrote it; outputs as if it never stopped).
    Resume {
        /// The run's output folder.
        dir: PathBuf,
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
    /// What a patch adds to a picture: a refined scene against the same
    /// scene without patches and uniformly finer, detail inside the patch's box.
    Detail(detail::Args),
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

/// Mesa's Vulkan driver probes for a Wayland display when it loads, and
/// libwayland prints `error: XDG_RUNTIME_DIR is invalid or not set` twice
/// on every GPU or auto run of a headless machine although nothing failed.
/// `lbm` opens no window: where the variable is unset or not a folder, it
/// points it at a private folder in the temporary directory (returned, and
/// removed when the command ends).
fn quiet_display_probe() -> Option<PathBuf> {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_dir()) {
        return None;
    }
    let dir = std::env::temp_dir().join(format!("lbm-runtime-{}", std::process::id()));
    let made = {
        use std::os::unix::fs::DirBuilderExt;
        std::fs::DirBuilder::new().mode(0o700).recursive(true).create(&dir)
    };
    if made.is_ok() {
        // SAFETY: called first thing in main, before any thread exists, so
        // no other thread reads or writes the environment concurrently.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
        return Some(dir);
    }
    None
}

fn main() -> ExitCode {
    let runtime = quiet_display_probe();
    let code = command(Cli::parse());
    if let Some(d) = runtime {
        let _ = std::fs::remove_dir_all(d);
    }
    code
}

fn command(cli: Cli) -> ExitCode {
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
        Cmd::Run { scene, backend, out, steps, json, checkpoint_every } => {
            if checkpoint_every == Some(0) {
                eprintln!("error: --checkpoint-every = 0: must be at least 1");
                return ExitCode::from(2);
            }
            let opts = RunOpts { json, path: scene.clone(), checkpoint_every, resume: false };
            run(scene, backend, out, steps, opts)
        }
        Cmd::Resume { dir, json } => match lbm_scene::manifest::read_manifest(&dir) {
            Ok(m) => {
                let backend = if m.backend == "gpu" { BackendArg::Gpu } else { BackendArg::Cpu };
                let opts =
                    RunOpts { json, path: m.scene.clone(), checkpoint_every: Some(m.checkpoint_every), resume: true };
                run(m.scene, Some(backend), Some(dir), Some(m.steps_total), opts)
            }
            Err(e) => failed(json, 2, &e, 0, 0),
        },
        Cmd::Accuracy(a) => accuracy::run(a),
        Cmd::Stability(a) => stability::run(a),
        Cmd::Detail(a) => detail::run(a),
        #[cfg(feature = "gpu")]
        Cmd::BenchDevice(a) => device_bench::run(a),
    }
}

fn print_plan(s: &Scene) {
    let d = s.coarse.dims;
    let collision = match s.coarse.collision {
        lbm_core::grid::Collision::Trt { magic } => format!("TRT (magic {magic})"),
        c => c.name().to_string(),
    };
    eprintln!("  coarse grid {}x{}x{}, {}, {collision} on every grid", d.nx, d.ny, d.nz, s.tau_note);
    if s.inlet_ramp > 0.0 {
        eprintln!("  inlets ramped from rest over {:.1} coarse steps ((1 - cos(pi t / T)) / 2)", s.inlet_ramp);
    }
    if let Some(c) = s.acoustics {
        eprintln!(
            "  channel {} -> {}: lowest acoustic mode {:.1} coarse steps (viscous decay {:.2e} steps); the start leaves {:.2} % of a sudden start's ringing",
            c.inlet.name(),
            c.outlet.name(),
            c.period,
            c.decay,
            100.0 * lbm_core::grid::ramp_ringing(s.inlet_ramp, c.period)
        );
    }
    for (i, o) in s.obstacles.iter().enumerate() {
        let walls = match o.walls {
            lbm_core::geometry::Walls::Staircase => "staircase (half-way) walls",
            lbm_core::geometry::Walls::Interpolated => "interpolated (Bouzidi) walls",
        };
        let motion = if o.translates() { ", moving" } else { "" };
        let spin = match o.spin {
            _ if o.path_turns() && o.turns_shape() => format!(
                ", turned by its waypoints about {:?} (rim speed up to {:.4}, turning its cells)",
                o.pivot(),
                o.rim_speed()
            ),
            Some(sp) if o.rim_speed() > 0.0 => format!(
                ", spinning at {:?} rad/step about {:?} (rim speed {:.4}{})",
                sp.omega,
                sp.pivot,
                o.rim_speed(),
                if o.turns_shape() { ", turning its cells" } else { ", about its own axis: cells stay" }
            ),
            _ => String::new(),
        };
        eprintln!("  obstacle {i}: {}, {walls}{motion}{spin}", o.shape);
    }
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
    if let Some(a) = &s.animation {
        let (w, h) = (a.frame.camera.width, a.frame.camera.height);
        let file = match a.format {
            lbm_scene::AnimationFormat::Gif => lbm_scene::AnimationPlan::GIF.to_string(),
            lbm_scene::AnimationFormat::PngSeq => "anim_NNNNNN.png".to_string(),
        };
        eprintln!(
            "  animation: {} frames of {w}x{h} (every {} steps) to {file}, {} fps",
            a.frames(s.steps),
            a.frame.every,
            a.fps
        );
    }
    let items = lbm_scene::budget::estimate(s);
    let total: u128 = items.iter().map(|i| i.bytes).sum();
    let limit = lbm_scene::budget::available().map_or("no limit known".to_string(), |(b, src)| {
        format!("{:.2} GiB allowed, {src}", lbm_scene::budget::gib(b))
    });
    let mib = |b: u128| b as f64 / (1u64 << 20) as f64;
    eprintln!("  memory: {total} bytes ({:.1} MiB) estimated in all ({limit}), largest first:", mib(total));
    for i in &items {
        eprintln!("    {}: {} bytes ({:.2} MiB), sized by {}", i.what, i.bytes, mib(i.bytes), i.key);
    }
    for w in &s.warnings {
        eprintln!("  {w}");
    }
}

/// How `go` runs a scene.
struct RunOpts {
    json: bool,
    /// The scene file (for the manifest).
    path: PathBuf,
    checkpoint_every: Option<u64>,
    /// Continue from the output folder's checkpoint instead of starting.
    resume: bool,
}

fn run(
    path: PathBuf,
    backend: Option<BackendArg>,
    out: Option<PathBuf>,
    steps: Option<u64>,
    opts: RunOpts,
) -> ExitCode {
    let json = opts.json;
    let mut scene = match Scene::load(&path) {
        Ok(s) => s,
        Err(e) => {
            let msg: Vec<String> = e.problems.iter().map(|p| p.to_string()).collect();
            return failed(json, 2, &msg.join("\nerror: "), 0, 0);
        }
    };
    if let Some(o) = out {
        scene.out_dir = o;
    }
    if let Some(n) = steps {
        if n == 0 {
            return failed(json, 2, "--steps = 0: must be at least 1", 0, 0);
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
        BackendChoice::Cpu => go(CpuBackend::<D3Q19, f32>::new(), scene, &opts),
        BackendChoice::Gpu => match open_gpu() {
            Ok(g) => go_gpu(g, scene, &opts),
            Err(e) => failed(json, 2, &format!("backend = gpu: {e}"), 0, 0),
        },
        BackendChoice::Auto => match open_gpu() {
            Ok(g) if !is_software(&g) => go_gpu(g, scene, &opts),
            Ok(g) => {
                eprintln!(
                    "backend auto: the only adapter, {}, is a software rasteriser, slower than the CPU backend; \
                     using the CPU (--backend gpu forces it)",
                    g.name()
                );
                drop(g);
                go(CpuBackend::<D3Q19, f32>::new(), scene, &opts)
            }
            Err(e) => {
                eprintln!("backend auto: no GPU ({e}); using the CPU");
                go(CpuBackend::<D3Q19, f32>::new(), scene, &opts)
            }
        },
    }
}

/// Software Vulkan/GL adapters (Mesa's llvmpipe/lavapipe, SwiftShader) run
/// the kernels on the CPU, several times slower than the rayon backend.
fn is_software(g: &Gpu) -> bool {
    let n = g.name().to_lowercase();
    ["llvmpipe", "lavapipe", "swiftshader", "softpipe"].iter().any(|s| n.contains(s))
}

fn go_gpu(g: Gpu, scene: Scene, opts: &RunOpts) -> ExitCode {
    go(g, scene, opts)
}

/// A failed run's exit: the message on stderr and, with `--json`, a JSON
/// object on stdout (so a script reading stdout always gets one).
fn failed(json: bool, code: u8, message: &str, steps: u64, files: usize) -> ExitCode {
    eprintln!("error: {message}");
    if json {
        let v = serde_json::json!({ "ok": false, "exit_code": code, "error": message, "steps": steps, "files": files });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    }
    ExitCode::from(code)
}

fn go<B: FieldBackend<Lattice = D3Q19, Real = f32>>(backend: B, scene: Scene, opts: &RunOpts) -> ExitCode {
    let (json, path) = (opts.json, opts.path.as_path());
    let name = backend.name();
    let backend_kind = if backend.counters().is_some() { "gpu" } else { "cpu" };
    let steps = scene.steps;
    let mut pipe = match Pipeline::new(backend, scene) {
        Ok(p) => p,
        Err(e) => return failed(json, 2, &e.to_string(), 0, 0),
    };
    let dir = pipe.scene().out_dir.clone();
    let ck_path = dir.join(lbm_scene::manifest::CHECKPOINT);
    if opts.resume {
        // The folder is the run's: keep its files, continue from its checkpoint.
        let bytes = match std::fs::read(&ck_path) {
            Ok(b) => b,
            Err(e) => return failed(json, 2, &format!("{}: {e}", ck_path.display()), 0, 0),
        };
        if let Err(e) = pipe.restore(&bytes) {
            return failed(json, 2, &format!("{}: {e}", ck_path.display()), 0, 0);
        }
        eprintln!("  resuming at step {} of {steps} from {}", pipe.time(), ck_path.display());
    }
    // Only now, with every check passed, touch the output folder.
    match if opts.resume { Ok(vec![]) } else { pipe.scene().prepare_output() } {
        Ok(cleared) if !cleared.is_empty() => {
            eprintln!(
                "  cleared {} file(s) of the run before (listed in its {})",
                cleared.len(),
                lbm_scene::manifest::MANIFEST
            )
        }
        Ok(_) => {}
        Err(e) => {
            let msg: Vec<String> = e.problems.iter().map(|p| p.to_string()).collect();
            return failed(json, 2, &msg.join("; "), 0, 0);
        }
    }
    let command: Vec<String> = std::env::args().collect();
    // Absolute, so `lbm resume` finds the scene from any folder.
    let scene_file = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    let path = scene_file.as_path();
    let hash = pipe.scene().hash();
    let manifest = |pipe: &Pipeline<B>, state: &str, files: &[PathBuf]| {
        let m = lbm_scene::manifest::Manifest {
            scene_hash: hash.clone(),
            scene: path,
            command: command.clone(),
            steps: pipe.time(),
            steps_total: steps,
            backend: backend_kind,
            checkpoint_every: opts.checkpoint_every,
            state,
            files,
        };
        if let Err(e) = lbm_scene::manifest::write_manifest(&dir, &m) {
            eprintln!("warning: cannot write {}: {e}", dir.join(lbm_scene::manifest::MANIFEST).display());
        }
    };
    manifest(&pipe, "running", &pipe.files());
    eprintln!("  backend: {name}");
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // SIGINT, SIGTERM and SIGHUP: the current step finishes, the outputs
        // are completed; a second signal while the first is honoured is ignored.
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)) {
            eprintln!("warning: signal handler not installed: {e}");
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
    bar.set_position(pipe.time());
    for _ in pipe.time()..steps {
        if stop.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        if let Err(e) = pipe.step() {
            error = Some(e);
            break;
        }
        if let Some(k) = opts.checkpoint_every
            && pipe.time().is_multiple_of(k)
        {
            let written = pipe.checkpoint().and_then(|b| {
                lbm_scene::output::write_atomic(&ck_path, &b).map_err(|e| lbm_core::error::LbmError::Output {
                    path: ck_path.display().to_string(),
                    reason: e.to_string(),
                })
            });
            if let Err(e) = written {
                error = Some(e);
                break;
            }
            // The CSV rows so far on disk too, and the manifest naming the checkpoint.
            if let Err(e) = pipe.flush() {
                error = Some(e);
                break;
            }
            manifest(&pipe, "running", &pipe.files());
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
    // The final state is checked whatever check_every is.
    if error.is_none()
        && !interrupted
        && let Err(e) = pipe.check_final()
    {
        error = Some(e);
    }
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
        eprintln!(
            "stopped by a signal (Ctrl-C, SIGTERM or SIGHUP) after step {}; keeping the outputs written so far",
            pipe.time()
        );
    }
    let summary = pipe.finish(interrupted || error.is_some());
    let files = match &summary {
        Ok(s) => s.files.clone(),
        Err(_) => vec![],
    };
    if let Some(e) = error {
        manifest(&pipe, "failed", &files);
        eprintln!("outputs written before the failure are kept in {}", pipe.scene().out_dir.display());
        return failed(json, 1, &e.to_string(), pipe.time(), files.len());
    }
    match summary {
        Ok(s) => {
            manifest(&pipe, if interrupted { "interrupted" } else { "complete" }, &s.files);
            print_summary(&s);
            if json {
                println!("{}", serde_json::to_string_pretty(&s.to_json()).unwrap_or_default());
            }
            if interrupted { ExitCode::from(130) } else { ExitCode::SUCCESS }
        }
        Err(e) => {
            manifest(&pipe, "failed", &files);
            failed(json, 1, &e.to_string(), pipe.time(), 0)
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
