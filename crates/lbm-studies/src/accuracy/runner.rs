//! What runs in `lbm accuracy` and what it measures: the devices and
//! configurations, the resolutions and budgets per device, one run of a
//! set-up in a layout on any backend, and the loop over a case's
//! configurations and resolutions that turns runs into rows.

use std::f64::consts::PI;
use std::time::{Duration, Instant};

use lbm_core::grid::Collision;
use lbm_core::prelude::*;
use lbm_core::refine::{Coupling, InterpMode, PatchSchedule, RefineBackend, Refined, StageTimes};

use super::cases::{self, Case, Layout, SP_U, Setup};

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
pub(super) fn resolutions(case: Case, quick: bool) -> &'static [usize] {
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
pub(super) fn left_out(device: Device, index: usize, updates: u64, quick: bool) -> Option<(bool, String)> {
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
    /// Sphere: `|C_d - C_d,ref| / C_d,ref` against the reference run's final
    /// C_d (`None` for the reference and for the other cases).
    pub drag_error: Option<f64>,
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
    /// The sphere's wall rule and inflow, and every case's operator.
    pub variant: Variant,
}

/// What `--walls`, `--sphere-inlet` and `--collision` change in the set-ups.
#[derive(Clone, Copy, Debug)]
pub struct Variant {
    /// The sphere's wall rule.
    pub walls: lbm_core::geometry::Walls,
    /// The duct's parabolic inflow instead of a uniform one.
    pub parabolic: bool,
    /// The collision operator of every case and grid.
    pub collision: Collision,
}

impl Variant {
    /// `s` with this wall rule, inflow and operator.
    pub fn apply(self, s: Setup) -> Setup {
        let s = s.with_walls(self.walls).with_collision(self.collision);
        if self.parabolic { s.with_parabolic_inlet() } else { s }
    }
}

/// Runs every configuration of `case` at its resolutions.
pub(super) fn run_case(
    case: Case,
    res: &[usize],
    quick: bool,
    variant: Variant,
    devices: &[Device],
    gpu: Option<&crate::gpu::Gpu>,
    rows: &mut Vec<Row>,
    skipped: &mut Vec<Skip>,
    other: &mut Duration,
) -> Result<()> {
    eprintln!("{}: {} = {:?}", case.name(), case.res_name(), res);
    // The sphere's reference: the CPU f32 uniform fine run at the largest resolution.
    let top = *res.last().expect("at least one resolution");
    let reference = Config { layout: Layout::Fine, device: Device::CpuF32 };
    let mut probes = Vec::new();
    let mut ref_u = Vec::new();
    let mut ref_cd = f64::NAN;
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
        let setup = variant.apply(Setup::new(case, r, quick));
        let (cells, updates) = setup.size(config.layout);
        let is_ref = case == Case::Sphere && config == reference && r == top;
        let index = res.iter().position(|&x| x == r).expect("a listed resolution");
        if let Some((over_budget, why)) = left_out(config.device, index, updates, quick).filter(|_| !is_ref) {
            skipped.push(Skip { case, config, res: r, over_budget, why });
            continue;
        }
        let out = match config.device {
            Device::CpuF32 => run(CpuBackend::<D3Q19, f32>::new(), &setup, config.layout)?,
            Device::CpuF64 => run(CpuBackend::<D3Q19, f64>::new(), &setup, config.layout)?,
            Device::GpuF32 => run(gpu.expect("checked").clone(), &setup, config.layout)?,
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
        let drag_error = match out.drag {
            Some(d) if is_ref => {
                ref_cd = d[1];
                None
            }
            Some(d) => Some((d[1] - ref_cd).abs() / ref_cd),
            None => None,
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
            drag_error,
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

/// What one run hands back.
pub struct RunOut {
    /// Density and velocity per grid, finest first (as the field sampler wants them).
    pub grids: Vec<(GridSpec, MacroFields<f64>)>,
    /// Sphere: drag coefficient at 90 % of the run and at its end.
    pub drag: Option<[f64; 2]>,
    /// Bytes of population storage, all grids.
    pub bytes: u128,
    /// Wall seconds creating the grids and the initial state.
    pub setup_s: f64,
    /// Wall seconds stepping (including a final sync).
    pub step_s: f64,
    /// Wall seconds downloading the fields.
    pub download_s: f64,
    /// The driver's per-stage times.
    pub stages: StageTimes,
}

/// Runs `s` in `layout` on `backend`.
pub fn run<B: RefineBackend<Lattice = D3Q19>>(backend: B, s: &Setup, layout: Layout) -> Result<RunOut> {
    let t0 = Instant::now();
    let spec = s.grid(layout);
    let mut sim = Simulation::new(backend, spec.clone(), s.obstacles.clone(), RunParams::default())?;
    sim.set_equilibrium(|c| s.initial(std::array::from_fn(|a| spec.origin[a] + spec.spacing * c[a] as f64)))?;
    let mut r = Refined::new(sim);
    let mut patches = Vec::new();
    if let Some(p) = layout.patch(s) {
        let outer = r.add_patch(p, None, PatchSchedule::ALWAYS)?;
        if layout == Layout::TwoLevel {
            let child = s.child.with_mode(InterpMode::Moments).with_coupling(Coupling::TwoWay).with_filter(false);
            patches.push(r.add_nested(Some(outer), child, None, PatchSchedule::ALWAYS)?);
        }
        patches.push(outer);
    }
    r.backend().sync()?;
    let setup_s = t0.elapsed().as_secs_f64();

    let t1 = Instant::now();
    let steps = s.grid_steps(layout);
    let drag = if s.case == Case::Sphere {
        let first = steps * 9 / 10;
        r.run(first)?;
        let a = drag_coefficient(&r, s)?;
        r.run(steps - first)?;
        Some([a, drag_coefficient(&r, s)?])
    } else {
        r.run(steps)?;
        None
    };
    r.backend().sync()?;
    let step_s = t1.elapsed().as_secs_f64();
    let stages = r.stage_times();

    let t2 = Instant::now();
    // Finest first (the nested patch, then its parent), as the sampler wants.
    let mut grids = Vec::new();
    for &id in &patches {
        let f = r.patch_fields(id)?.expect("the patches are active for the whole run");
        grids.push((r.patch_spec(id).expect("active").clone(), to_f64(f)));
    }
    grids.push((r.coarse().spec().clone(), to_f64(r.coarse().fields()?)));
    let download_s = t2.elapsed().as_secs_f64();
    let bytes = r.grid_bytes().iter().map(|g| g.1).sum();
    Ok(RunOut { grids, drag, bytes, setup_s, step_s, download_s, stages })
}

/// C_d = 2 F_x / (rho U^2 pi r^2) from the driver's composite momentum
/// exchange (`Refined::obstacle_forces`): each bounce-back link counted on the
/// finest grid that owns its fluid node, already in coarse units (a grid of
/// spacing h contributes h^2 times its own force). The same call for every
/// layout; a uniform fine run is a driver whose only grid has h = 1/2.
fn drag_coefficient<B: RefineBackend>(r: &Refined<B>, s: &Setup) -> Result<f64> {
    let fx = r.obstacle_forces()?[0][0];
    let radius = s.res as f64 / 2.0;
    Ok(2.0 * fx / (SP_U * SP_U * PI * radius * radius))
}

fn to_f64<R: Real>(m: MacroFields<R>) -> MacroFields<f64> {
    MacroFields { rho: m.rho.iter().map(|v| v.to_f64()).collect(), u: m.u.iter().map(|v| v.map(R::to_f64)).collect() }
}
