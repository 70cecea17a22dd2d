//! `lbm bench-device`: one markdown table of what the wgpu backend does on
//! the adapter at hand, for a person with a GPU to run once
//! (`benches/device.sh`, documented in docs/performance.md):
//!
//! - the adapter, its driver and limits;
//! - the copy bandwidth of a WGSL copy kernel (the roofline);
//! - uniform D3Q19 f32 MLUPS at 128^3, 256^3 and the largest cube that
//!   fits, with the fraction of the copy bandwidth they reach at 152 and
//!   228 bytes per cell (in-place and two-buffer streaming);
//! - the paper's Fig. 5 scene: the refined lattice step alone, the whole
//!   pipeline (smoke, vorticity confinement), a 512x512 frame;
//! - the same on the CPU backend of this machine (the speedup), and the
//!   paper's Table 1 row beside it, with the goals of issue 11.
//!
//! `--tiny` shrinks every size so the whole table takes seconds on
//! lavapipe (CI runs it). Wall-clock timings after warm-up steps, each
//! ending in `sync`.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use lbm_core::backend::{Backend, StepParams};
use lbm_core::cpu::CpuBackend;
use lbm_core::error::{LbmError, Result};
use lbm_core::fields::FieldBackend;
use lbm_core::geometry::Geometry;
use lbm_core::grid::{Boundaries, Dims, GridSpec};
use lbm_core::lattice::D3Q19;
use lbm_gpu::GpuBackend;
use lbm_scene::{Pipeline, Scene};
use lbm_studies::machine::{cpu_description, today};

/// Arguments of `lbm bench-device`.
#[derive(clap::Args)]
pub struct Args {
    /// Tiny sizes: seconds on a software adapter (the CI smoke test).
    #[arg(long)]
    tiny: bool,
    /// Also write the table to this file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// The Fig. 5 scene file.
    #[arg(long, default_value = "scenes/fig5.toml")]
    scene: PathBuf,
    /// Leave out the CPU backend's rows (and the speedups).
    #[arg(long)]
    no_cpu: bool,
}

/// Bytes per cell of one step: 19 f32 read and written (152), plus the
/// write-allocate read of the second buffer (228) without in-place streaming.
const BYTES_IN_PLACE: f64 = 152.0;
const BYTES_TWO_BUFFER: f64 = 228.0;

/// The paper's Table 1, Fig. 5 row (Quadro FX 4500 and a 3.0 GHz Xeon, 2007).
const PAPER_FIG5: &str = "LBM 584 : 21 ms (CPU : GPU), 47.6 steps/s on the GPU; smoke 2435 : 41 ms; \
                          rendering 52 ms (512x512); 8.8 frames/s in all";

/// The sizes of one run of the table.
struct Plan {
    copy_bytes: u64,
    copy_passes: u32,
    cubes: Vec<usize>,
    largest: Vec<usize>,
    fig5_steps: u64,
    cpu_fig5_steps: u64,
    frames: u64,
    cpu_cube: usize,
}

impl Plan {
    fn new(tiny: bool) -> Self {
        if tiny {
            Plan {
                copy_bytes: 4 << 20,
                copy_passes: 4,
                cubes: vec![16, 24],
                largest: vec![32, 40],
                fig5_steps: 3,
                cpu_fig5_steps: 2,
                frames: 1,
                cpu_cube: 16,
            }
        } else {
            Plan {
                copy_bytes: 1 << 30,
                copy_passes: 20,
                cubes: vec![128, 256],
                largest: vec![384, 448, 512, 576, 640, 704, 768],
                fig5_steps: 400,
                cpu_fig5_steps: 20,
                frames: 10,
                cpu_cube: 128,
            }
        }
    }
}

/// Runs the benchmark; exit 0 with the table on stdout, 1 without an adapter.
pub fn run(a: Args) -> ExitCode {
    match table(&a) {
        Ok(t) => {
            println!("{t}");
            if let Some(p) = &a.out
                && let Err(e) = std::fs::write(p, &t)
            {
                eprintln!("error: writing {}: {e}", p.display());
                return ExitCode::from(1);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

/// Seconds per step of `steps` stream-collide steps of a periodic `n^3`
/// grid after two warm-up steps.
fn uniform_step_s<B: Backend<Lattice = D3Q19, Real = f32>>(b: &B, n: usize, min_s: f64) -> Result<f64> {
    let spec = GridSpec::new(Dims::new(n, n, n), 0.6, Boundaries::periodic());
    let mut g = b.create_grid(&spec, &Geometry::from_faces(&spec))?;
    let p = StepParams::from_spec(&spec);
    for _ in 0..2 {
        b.stream_collide(&mut g, &p)?;
    }
    b.sync()?;
    let t = Instant::now();
    b.stream_collide(&mut g, &p)?;
    b.sync()?;
    let one = t.elapsed().as_secs_f64().max(1e-6);
    let steps = ((min_s / one).ceil() as usize).clamp(3, 500);
    let t = Instant::now();
    for _ in 0..steps {
        b.stream_collide(&mut g, &p)?;
    }
    b.sync()?;
    Ok(t.elapsed().as_secs_f64() / steps as f64)
}

/// The Fig. 5 scene for one measurement: `lbm` alone, or with smoke and
/// vorticity (`fields`), frames every `frame_every` steps, no files but frames.
fn fig5_variant(base: &Scene, fields: bool, frame_every: Option<u64>, tag: &str) -> Scene {
    let mut s = base.clone();
    if !fields {
        s.vorticity = 0.0;
        s.smoke.clear();
    }
    match (frame_every, s.png.as_mut()) {
        (Some(k), Some(p)) => p.every = k,
        _ => s.png = None,
    }
    s.forces_every = None;
    s.probes = None;
    s.vtk_every = None;
    s.out_dir = std::env::temp_dir().join(format!("lbm-bench-device-{tag}-{}", std::process::id()));
    s
}

/// Seconds per coarse step of `steps` pipeline steps after two warm-up
/// steps (the patch starts, the kernels compile), ending in `sync`.
fn pipeline_step_s<B: FieldBackend<Lattice = D3Q19, Real = f32>>(b: B, scene: &Scene, steps: u64) -> Result<f64> {
    scene.prepare_output().map_err(|e| LbmError::Backend(e.to_string()))?;
    let mut p = Pipeline::new(b, scene.clone())?;
    for _ in 0..2 {
        p.step()?;
    }
    p.simulation().backend().sync()?;
    let t = Instant::now();
    for _ in 0..steps {
        p.step()?;
    }
    p.simulation().backend().sync()?;
    let s = t.elapsed().as_secs_f64() / steps as f64;
    let _ = std::fs::remove_dir_all(&scene.out_dir);
    Ok(s)
}

/// Host seconds per pipeline step with the device idle: each step after a
/// `sync`, so what is timed is recording the step and submitting it (the
/// device's work runs after the timer stops, until the next `sync`).
fn host_step_s<B: FieldBackend<Lattice = D3Q19, Real = f32>>(b: B, scene: &Scene, steps: u64) -> Result<f64> {
    scene.prepare_output().map_err(|e| LbmError::Backend(e.to_string()))?;
    let mut p = Pipeline::new(b, scene.clone())?;
    for _ in 0..2 {
        p.step()?;
    }
    let mut total = 0.0;
    for _ in 0..steps {
        p.simulation().backend().sync()?;
        let t = Instant::now();
        p.step()?;
        total += t.elapsed().as_secs_f64();
    }
    p.simulation().backend().sync()?;
    let _ = std::fs::remove_dir_all(&scene.out_dir);
    Ok(total / steps as f64)
}

/// The whole-pipeline step with and without frames: (step s, frame s).
fn pipeline_and_frame_s<B: FieldBackend<Lattice = D3Q19, Real = f32> + Clone>(
    b: &B,
    base: &Scene,
    steps: u64,
    frames: u64,
    tag: &str,
) -> Result<(f64, f64)> {
    let step = pipeline_step_s(b.clone(), &fig5_variant(base, true, None, &format!("{tag}-fields")), steps)?;
    // `frames` frames, one per step: the difference to the plain step is the frame.
    let framed = pipeline_step_s(b.clone(), &fig5_variant(base, true, Some(1), &format!("{tag}-frames")), frames)?;
    Ok((step, (framed - step).max(0.0)))
}

fn goal(ok: bool) -> &'static str {
    if ok { "met" } else { "missed" }
}

/// Builds the markdown table.
fn table(a: &Args) -> Result<String> {
    let plan = Plan::new(a.tiny);
    let gpu = GpuBackend::new()?;
    let r = gpu.adapter_report();
    let base = Scene::load(&a.scene).map_err(|e| LbmError::Backend(format!("{}: {e}", a.scene.display())))?;
    let mut t = String::new();
    let _ = writeln!(t, "### Device benchmark: {}{}", r.name, if a.tiny { " (--tiny sizes)" } else { "" });
    let _ = writeln!(t);
    let _ = writeln!(
        t,
        "`lbm bench-device{}` (lbm {}), {}; adapter {} ({}, {}), driver {} {}; timestamps {}; \
         largest storage binding {} MiB; host {} with {} threads.",
        if a.tiny { " --tiny" } else { "" },
        env!("CARGO_PKG_VERSION"),
        today(),
        r.name,
        r.device_type,
        r.api,
        r.driver,
        r.driver_info,
        if r.timestamps { "yes" } else { "no" },
        r.max_binding_bytes >> 20,
        cpu_description(),
        rayon::current_num_threads()
    );
    let _ = writeln!(t);
    let _ = writeln!(t, "| Measurement | Value | Goal / note |");
    let _ = writeln!(t, "|---|---|---|");

    let bw = gpu.copy_bandwidth(plan.copy_bytes, plan.copy_passes)?;
    let best = bw.best();
    let _ = writeln!(
        t,
        "| Copy bandwidth (WGSL copy, {} MiB, read + write) | {:.1} GB/s{} | the roofline below |",
        bw.bytes >> 20,
        best / 1e9,
        match bw.kernel_bytes_per_s {
            Some(k) => format!(" (kernel {:.1}, wall {:.1})", k / 1e9, bw.wall_bytes_per_s / 1e9),
            None => " (wall clock, no timestamps)".into(),
        }
    );
    let mlups_row = |t: &mut String, label: String, s: f64, cells: usize, check_goal: bool| {
        let mlups = cells as f64 / s / 1e6;
        let frac = |b: f64| 100.0 * mlups * 1e6 * b / best;
        let note = if check_goal {
            format!(
                "goal: >= 80 % of the copy bandwidth at 228 B/cell (two buffers, no in-place streaming yet): {}",
                goal(frac(BYTES_TWO_BUFFER) >= 80.0)
            )
        } else {
            String::new()
        };
        let _ = writeln!(
            t,
            "| {label} | {mlups:.0} MLUPS; {:.0} % of the copy bandwidth at 152 B/cell, {:.0} % at 228 B/cell | {note} |",
            frac(BYTES_IN_PLACE),
            frac(BYTES_TWO_BUFFER)
        );
        mlups
    };
    let min_s = if a.tiny { 0.02 } else { 0.3 };
    for &n in &plan.cubes {
        let s = uniform_step_s(&gpu, n, min_s)?;
        mlups_row(&mut t, format!("Uniform D3Q19 f32, periodic {n}^3, GPU"), s, n * n * n, true);
    }
    let mut largest = None;
    for &n in &plan.largest {
        match uniform_step_s(&gpu, n, min_s) {
            Ok(s) => largest = Some((n, s)),
            Err(e) => {
                eprintln!("bench-device: {n}^3 does not fit ({e}); the largest cube is the one before");
                break;
            }
        }
    }
    match largest {
        Some((n, s)) => {
            mlups_row(&mut t, format!("Uniform D3Q19 f32, largest cube tried that fits, {n}^3"), s, n * n * n, true);
        }
        None => {
            let _ = writeln!(t, "| Uniform D3Q19 f32, largest cube | none of {:?} fits | |", plan.largest);
        }
    }

    let lbm = pipeline_step_s(gpu.clone(), &fig5_variant(&base, false, None, "gpu-lbm"), plan.fig5_steps)?;
    let (whole, frame) = pipeline_and_frame_s(&gpu, &base, plan.fig5_steps, plan.frames, "gpu")?;
    let _ = writeln!(
        t,
        "| Fig. 5 refined step, lattice only (41^3 + 35x33x33, n = 2, one-way), GPU | {:.3} ms, {:.0} coarse steps/s | goal >= 2,000 steps/s: {} |",
        lbm * 1e3,
        1.0 / lbm,
        goal(1.0 / lbm >= 2000.0)
    );
    let _ = writeln!(
        t,
        "| Fig. 5 whole pipeline (lattice + smoke + vorticity confinement), GPU | {:.3} ms, {:.0} steps/s | goal >= 500 steps/s: {} |",
        whole * 1e3,
        1.0 / whole,
        goal(1.0 / whole >= 500.0)
    );
    let host = host_step_s(gpu.clone(), &fig5_variant(&base, true, None, "gpu-host"), plan.fig5_steps.min(50))?;
    let _ = writeln!(
        t,
        "| Fig. 5 whole pipeline, host time to record and submit one step (device idle) | {:.3} ms | above 2 ms the host alone keeps the pipeline below 500 steps/s |",
        host * 1e3
    );
    let _ = writeln!(
        t,
        "| Fig. 5 frame (512x512, light volume + rays, image read back), GPU | {:.2} ms | with a frame per step: {:.1} frames/s |",
        frame * 1e3,
        1.0 / (whole + frame)
    );
    if !a.no_cpu {
        let cpu = CpuBackend::<D3Q19, f32>::new();
        let n = plan.cpu_cube;
        let s_cpu = uniform_step_s(&cpu, n, min_s)?;
        let s_gpu = uniform_step_s(&gpu, n, min_s)?;
        let _ = writeln!(
            t,
            "| Uniform {n}^3, CPU backend ({} threads) : GPU | {:.0} : {:.0} MLUPS | speedup {:.2}x |",
            cpu.threads(),
            (n * n * n) as f64 / s_cpu / 1e6,
            (n * n * n) as f64 / s_gpu / 1e6,
            s_cpu / s_gpu
        );
        let lbm_cpu = pipeline_step_s(cpu.clone(), &fig5_variant(&base, false, None, "cpu-lbm"), plan.cpu_fig5_steps)?;
        let whole_cpu =
            pipeline_step_s(cpu.clone(), &fig5_variant(&base, true, None, "cpu-fields"), plan.cpu_fig5_steps)?;
        let _ = writeln!(
            t,
            "| Fig. 5 lattice only, CPU : GPU | {:.2} : {:.3} ms | speedup {:.2}x |",
            lbm_cpu * 1e3,
            lbm * 1e3,
            lbm_cpu / lbm
        );
        let _ = writeln!(
            t,
            "| Fig. 5 whole pipeline, CPU : GPU | {:.2} : {:.3} ms | speedup {:.2}x |",
            whole_cpu * 1e3,
            whole * 1e3,
            whole_cpu / whole
        );
    }
    let _ = writeln!(t, "| Paper, Table 1, Fig. 5 (2007) | {PAPER_FIG5} | |");
    Ok(t)
}
