//! A checked [`Scene`] as a pipeline of only the stages it uses, written
//! once against [`FieldBackend`] so the CPU and GPU backends share it: the
//! caller (the `lbm` command) picks the backend and hands it over.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use lbm_core::backend::DeviceCounters;
use lbm_core::error::{GridId, LbmError, Result};
use lbm_core::fields::FieldBackend;
use lbm_core::geometry::Shape;
use lbm_core::grid::GridSpec;
use lbm_core::lattice::D3Q19;
use lbm_core::refine::{PatchId, Refined};
use lbm_core::smoke::ScalarGrid;
use lbm_core::solver::{RunParams, Simulation};

use crate::Scene;
use crate::fields::{Renderer, SmokeStage};
use crate::output::{CsvTable, VtkArray, pvd, vti, write_atomic, write_png};

/// A stage of the pipeline.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The coarse lattice Boltzmann step (always there).
    Lbm,
    /// Fine grids and their coupling.
    Patches,
    /// Moving obstacles: per-step voxelisation and refill.
    MovingObstacles,
    /// Vorticity confinement force fields.
    Vorticity,
    /// Smoke advection.
    Smoke,
    /// Volume rendering to PNG.
    Render,
    /// Obstacle force CSV.
    Forces,
    /// Point probe CSV.
    Probes,
    /// VTK ImageData snapshots.
    Vtk,
}

impl Stage {
    /// Name in summaries.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Lbm => "lbm",
            Stage::Patches => "patches",
            Stage::MovingObstacles => "moving obstacles",
            Stage::Vorticity => "vorticity confinement",
            Stage::Smoke => "smoke",
            Stage::Render => "render",
            Stage::Forces => "forces csv",
            Stage::Probes => "probes csv",
            Stage::Vtk => "vtk",
        }
    }
}

/// Time spent per stage, summed over the run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Coarse and fine lattice Boltzmann steps (on a device backend that
    /// records commands, the recording; the device's share is in `device`).
    pub lbm: Duration,
    /// Vorticity confinement force fields (as `lbm`).
    pub vorticity: Duration,
    /// Smoke advection (as `lbm`).
    pub smoke: Duration,
    /// Handing the step to the device and waiting for the step before
    /// ([`lbm_core::backend::Backend::submit`]; zero on the CPU).
    pub device: Duration,
    /// Rendering: resample, light volume, rays, PNG encoding.
    pub render: Duration,
    /// CSV and VTK output.
    pub output: Duration,
    /// Frames rendered.
    pub frames: u64,
}

/// What a run did, for the console and `--json`.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// Coarse steps done.
    pub steps: u64,
    /// Wall-clock seconds of the stepping loop.
    pub wall_s: f64,
    /// Million lattice-cell updates per second (fine substeps counted).
    pub mlups: f64,
    /// Milliseconds per step of each active stage; render is per frame.
    pub stage_ms: Vec<(&'static str, f64)>,
    /// Relative change of the coarse-grid mass from step 0.
    pub mass_drift: f64,
    /// Largest Mach number seen (sampled at frames and at the end), any grid.
    pub max_mach: f64,
    /// Force on each obstacle at the end, coarse lattice units, composite
    /// over the grids (each link on the finest grid owning it).
    pub forces: Vec<[f64; 3]>,
    /// Bytes per grid and buffer.
    pub bytes: Vec<(String, u128)>,
    /// Each patch: nesting, coupling, bytes.
    pub patches: Vec<PatchReport>,
    /// The refinement driver's stage times, ms per coarse step (see [`Pipeline::refine_ms`]).
    pub refine_ms: Vec<(String, f64)>,
    /// Active stages.
    pub stages: Vec<&'static str>,
    /// Backend and device.
    pub backend: String,
    /// Files written.
    pub files: Vec<PathBuf>,
    /// Whether the run was stopped early (Ctrl-C or error).
    pub interrupted: bool,
    /// What a device backend counted over the steps (`None` on the CPU).
    pub device: Option<DeviceReport>,
}

/// Submissions and transfers of a device backend over a run's steps
/// (set-up excluded), with the outputs that explain the read-backs.
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceReport {
    /// Counted from the end of set-up to the end of the run.
    pub counters: DeviceCounters,
    /// Coarse steps over which they were counted.
    pub steps: u64,
    /// Frames rendered in that time.
    pub frames: u64,
    /// Instability checks in that time (every grid's reduction per check).
    pub checks: u64,
}

impl DeviceReport {
    /// As a JSON value: totals and per coarse step.
    pub fn to_json(&self) -> serde_json::Value {
        let per = |v: u64| if self.steps == 0 { 0.0 } else { v as f64 / self.steps as f64 };
        let kinds = |m: &std::collections::BTreeMap<String, lbm_core::backend::Transfer>| {
            let o: serde_json::Map<String, serde_json::Value> = m
                .iter()
                .map(|(k, t)| {
                    (
                        k.clone(),
                        serde_json::json!({
                            "count": t.count,
                            "bytes": t.bytes,
                            "bytes_per_step": per(t.bytes),
                        }),
                    )
                })
                .collect();
            serde_json::Value::Object(o)
        };
        let c = &self.counters;
        serde_json::json!({
            "steps": self.steps,
            "frames": self.frames,
            "checks": self.checks,
            "submissions": c.submissions,
            "submissions_per_step": per(c.submissions),
            "upload_bytes_per_step": per(c.upload_bytes()),
            "download_bytes_per_step": per(c.download_bytes()),
            "uploads": kinds(&c.uploads),
            "downloads": kinds(&c.downloads),
        })
    }
}

impl RunSummary {
    /// As a JSON value.
    pub fn to_json(&self) -> serde_json::Value {
        let stage_ms: serde_json::Map<String, serde_json::Value> =
            self.stage_ms.iter().map(|(k, v)| (k.to_string(), serde_json::json!(v))).collect();
        let bytes: serde_json::Map<String, serde_json::Value> =
            self.bytes.iter().map(|(k, v)| (k.clone(), serde_json::json!(*v as u64))).collect();
        let refine_ms: serde_json::Map<String, serde_json::Value> =
            self.refine_ms.iter().map(|(k, v)| (k.clone(), serde_json::json!(v))).collect();
        let patches: Vec<serde_json::Value> = self.patches.iter().map(PatchReport::to_json).collect();
        serde_json::json!({
            "steps": self.steps,
            "wall_seconds": self.wall_s,
            "mlups": self.mlups,
            "ms_per_step": stage_ms,
            "mass_drift": self.mass_drift,
            "max_mach": self.max_mach,
            "obstacle_forces": self.forces,
            "bytes": bytes,
            "patches": patches,
            "refine_ms_per_step": refine_ms,
            "active_stages": self.stages,
            "backend": self.backend,
            "files": self.files.len(),
            "interrupted": self.interrupted,
            "device": self.device.as_ref().map(DeviceReport::to_json),
        })
    }
}

/// One patch in the run summary.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchReport {
    /// Index in the scene's `patches`.
    pub index: usize,
    /// 1 on the coarse grid, 2 inside such a patch, ...
    pub depth: usize,
    /// The patch it is nested in (`None`: the coarse grid).
    pub parent: Option<usize>,
    /// `"one-way"` or `"two-way"`.
    pub coupling: &'static str,
    /// Lagrava's filtered restriction (two-way only).
    pub filter: bool,
    /// Ratio to its parent.
    pub ratio: usize,
    /// Ratio to the coarse grid.
    pub total_ratio: usize,
    /// Fine nodes per axis.
    pub dims: [usize; 3],
    /// Whether it held a fine grid at the end.
    pub active: bool,
    /// Bytes of its populations, face buffers and restriction buffer (0 if inactive).
    pub bytes: u128,
}

impl PatchReport {
    /// As a JSON value.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "index": self.index,
            "depth": self.depth,
            "parent": self.parent,
            "coupling": self.coupling,
            "filter": self.filter,
            "ratio": self.ratio,
            "total_ratio": self.total_ratio,
            "dims": self.dims,
            "active": self.active,
            "bytes": self.bytes as u64,
        })
    }
}

struct VtkSeries {
    /// `(step, part, file name)`.
    entries: Vec<(u64, usize, String)>,
}

/// The scene's stages on backend `B`. Stages the scene does not use hold
/// nothing: no smoke field without sources, no force field without
/// vorticity confinement, no CSV buffer without that output.
pub struct Pipeline<B: FieldBackend<Lattice = D3Q19, Real = f32>> {
    scene: Scene,
    sim: Refined<B>,
    patch_ids: Vec<PatchId>,
    /// Patch index of each smoke slot: deepest patches first.
    smoke_order: Vec<usize>,
    smoke: Option<SmokeStage<B>>,
    renderer: Option<Renderer<B>>,
    forces: Option<CsvTable>,
    probes: Option<CsvTable>,
    vtk: Option<VtkSeries>,
    times: StageTimes,
    mass0: f64,
    max_mach: f64,
    cell_updates: u128,
    last_frame: Option<u64>,
    /// Step of the last forces, probes and VTK output, so the final
    /// outputs do not repeat a row written at the same step.
    last_rows: [Option<u64>; 3],
    render_bytes: u128,
    files: Vec<PathBuf>,
    wall: Duration,
    /// The device counters at the end of set-up, and the checks since.
    counters0: Option<DeviceCounters>,
    checks: u64,
}

impl<B: FieldBackend<Lattice = D3Q19, Real = f32>> Pipeline<B> {
    /// Builds the grids and stages on `backend`. Writes no file.
    pub fn new(backend: B, scene: Scene) -> Result<Self> {
        let params = RunParams { check_every: scene.check_every, ..RunParams::default() };
        let coarse = Simulation::new(backend, scene.coarse.clone(), scene.obstacles.clone(), params)?;
        let mass0 = coarse.diagnostics()?.mass;
        let mut sim = Refined::new(coarse);
        let mut patch_ids = Vec::new();
        // Parents come before their children, so the ids are the file indices.
        for p in &scene.patches {
            patch_ids.push(sim.add_nested(p.parent.map(PatchId), p.spec, p.follow, p.schedule)?);
        }
        // Smoke slots deepest first: both smoke stages take a point's
        // velocity and density from the first field whose box holds it.
        let mut smoke_order: Vec<usize> = (0..scene.patches.len()).collect();
        smoke_order.sort_by_key(|&i| std::cmp::Reverse(scene.depth(i)));
        // Smoke and rendering run where the lattice runs (no per-step
        // velocity read-back on the GPU).
        let smoke = match scene.smoke.is_empty() {
            true => None,
            false => Some(SmokeStage::new(sim.backend(), &scene)?),
        };
        let renderer = match scene.png {
            Some(_) => Some(Renderer::new(sim.backend())?),
            None => None,
        };
        let dir = &scene.out_dir;
        let forces = scene.forces_every.map(|_| CsvTable::new(dir.join("forces.csv"), "step,obstacle,grid,fx,fy,fz"));
        let probes =
            scene.probes.as_ref().map(|_| CsvTable::new(dir.join("probes.csv"), "step,probe,x,y,z,rho,ux,uy,uz"));
        let vtk = scene.vtk_every.map(|_| VtkSeries { entries: vec![] });
        // Set-up (grids, stencils, kernels) goes to the device now; the
        // counters then hold only what the steps do.
        sim.backend().submit()?;
        let counters0 = sim.backend().counters();
        Ok(Self {
            scene,
            sim,
            patch_ids,
            smoke_order,
            smoke,
            renderer,
            forces,
            probes,
            vtk,
            times: StageTimes::default(),
            mass0,
            max_mach: 0.0,
            cell_updates: 0,
            last_frame: None,
            last_rows: [None; 3],
            render_bytes: 0,
            files: vec![],
            wall: Duration::ZERO,
            counters0,
            checks: 0,
        })
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }
    /// The refinement driver.
    pub fn simulation(&self) -> &Refined<B> {
        &self.sim
    }
    /// Whether the scene has a smoke stage (on either backend).
    pub fn has_smoke(&self) -> bool {
        self.smoke.is_some()
    }
    /// The coarse smoke density (downloaded from a device), if the scene has smoke.
    pub fn smoke_coarse(&self) -> Result<Option<ScalarGrid>> {
        self.smoke.as_ref().map(|s| s.coarse(self.sim.backend())).transpose()
    }
    /// The files written so far.
    pub fn files(&self) -> Vec<PathBuf> {
        self.files.clone()
    }
    /// Stage times so far.
    pub fn times(&self) -> &StageTimes {
        &self.times
    }
    /// Coarse steps done.
    pub fn time(&self) -> u64 {
        self.sim.time()
    }
    /// Active stages.
    pub fn stages(&self) -> Vec<Stage> {
        self.scene.stages()
    }
    /// Cell updates of the last step: coarse cells plus each active patch's
    /// cells times its substeps per coarse step (its total ratio).
    pub fn cells_per_step(&self) -> u128 {
        let mut c = self.scene.coarse.dims.cells() as u128;
        for id in &self.patch_ids {
            if let Some(s) = self.sim.patch_spec(*id) {
                c += s.dims.cells() as u128 * self.sim.total_ratio(*id) as u128;
            }
        }
        c
    }

    /// The smoke slot of patch `i`.
    fn smoke_slot(&self, i: usize) -> usize {
        self.smoke_order.iter().position(|&k| k == i).expect("every patch has a slot")
    }

    /// Each patch's nesting, coupling and bytes, in patch order.
    pub fn patch_reports(&self) -> Vec<PatchReport> {
        let bytes = self.sim.grid_bytes();
        self.patch_ids
            .iter()
            .enumerate()
            .map(|(i, id)| {
                let s = self.sim.patch_setup(*id);
                PatchReport {
                    index: i,
                    depth: self.sim.depth(*id),
                    parent: self.sim.parent(*id).map(|p| p.0),
                    coupling: s.coupling.name(),
                    filter: s.filter,
                    ratio: s.ratio,
                    total_ratio: self.sim.total_ratio(*id),
                    dims: s.dims.arr(),
                    active: self.sim.is_active(*id),
                    bytes: bytes.iter().find(|(g, _)| *g == GridId::Patch(i)).map_or(0, |b| b.1),
                }
            })
            .collect()
    }

    /// The refinement driver's stage times, ms per coarse step: coarse,
    /// spatial, temporal + rescale, fine (all levels), fine per nesting
    /// level (`fine_level_1` for patches on the coarse grid, ...),
    /// restriction (two-way), lifecycle.
    pub fn refine_ms(&self) -> Vec<(String, f64)> {
        let t = self.sim.stage_times();
        let per = |d: Duration| if t.steps == 0 { 0.0 } else { d.as_secs_f64() * 1e3 / t.steps as f64 };
        let mut v = vec![
            ("coarse".to_string(), per(t.coarse)),
            ("spatial".to_string(), per(t.spatial)),
            ("temporal_rescale".to_string(), per(t.temporal_rescale)),
            ("fine".to_string(), per(t.fine)),
        ];
        let levels = (0..self.scene.patches.len()).map(|i| self.scene.depth(i)).max().unwrap_or(0);
        for (l, d) in t.fine_levels.iter().enumerate().take(levels) {
            v.push((format!("fine_level_{}", l + 1), per(*d)));
        }
        v.push(("restrict".to_string(), per(t.restrict)));
        v.push(("lifecycle".to_string(), per(t.lifecycle)));
        v
    }

    /// Bytes held per grid and buffer.
    pub fn bytes(&self) -> Vec<(String, u128)> {
        let mut v: Vec<(String, u128)> = Vec::new();
        let force_field = |cells: usize| 3 * 4 * cells as u128;
        for (id, b) in self.sim.grid_bytes() {
            v.push((format!("{id} populations"), b));
        }
        if self.scene.vorticity > 0.0 {
            v.push(("coarse grid force field".into(), force_field(self.scene.coarse.dims.cells())));
            for (i, id) in self.patch_ids.iter().enumerate() {
                if let Some(s) = self.sim.patch_spec(*id) {
                    v.push((format!("patch {i} force field"), force_field(s.dims.cells())));
                }
            }
        }
        if let Some(s) = &self.smoke {
            // Coarse first, then the active fine fields in slot order.
            let active: Vec<usize> =
                self.smoke_order.iter().copied().filter(|&i| self.sim.is_active(self.patch_ids[i])).collect();
            let b = s.bytes(self.sim.backend());
            let by_patch = b.len() == active.len() + 1;
            for (k, b) in b.into_iter().enumerate() {
                let name = match k {
                    0 => "smoke coarse density".to_string(),
                    k if by_patch => format!("smoke fine density, patch {}", active[k - 1]),
                    k => format!("smoke fine density {}", k - 1),
                };
                v.push((name, b as u128));
            }
        }
        if self.render_bytes > 0 {
            v.push(("render volume + light volume".into(), self.render_bytes));
        }
        v
    }

    /// Each grid's confinement force from its current velocity, computed
    /// where the grid lives (`h`: the grid's spacing in coarse units).
    fn apply_vorticity(&mut self) -> Result<()> {
        let eps = self.scene.vorticity;
        self.sim.for_each_grid_mut(|b, _id, spec: &GridSpec, grid| b.vorticity_confinement(grid, eps, spec.spacing))
    }

    /// One coarse step through every active stage, then the outputs due.
    pub fn step(&mut self) -> Result<()> {
        let start = Instant::now();
        if self.scene.vorticity > 0.0 {
            let t = Instant::now();
            self.apply_vorticity()?;
            self.times.vorticity += t.elapsed();
        }
        let t = Instant::now();
        let before = self.sim.time();
        self.sim.step()?;
        self.times.lbm += t.elapsed();
        if self.scene.check_every > 0 && before / self.scene.check_every != self.sim.time() / self.scene.check_every {
            self.checks += 1;
        }
        self.cell_updates += self.cells_per_step();
        if let Some(smoke) = self.smoke.as_mut() {
            let t = Instant::now();
            let ids: Vec<PatchId> = self.smoke_order.iter().map(|&i| self.patch_ids[i]).collect();
            smoke.step(&self.sim, &ids)?;
            self.times.smoke += t.elapsed();
        }
        // One submission per coarse step (the outputs below read back and
        // submit what they record themselves).
        let t = Instant::now();
        self.sim.backend().submit()?;
        self.times.device += t.elapsed();
        self.outputs(false)?;
        self.wall += start.elapsed();
        Ok(())
    }

    /// A failed write of `path` (`what` it held) as [`LbmError::Output`].
    fn io(path: &std::path::Path, what: &str, e: std::io::Error) -> LbmError {
        LbmError::Output { path: path.display().to_string(), reason: format!("{e} (writing {what})") }
    }

    fn outputs(&mut self, last: bool) -> Result<()> {
        let now = self.sim.time();
        let rows = self.last_rows;
        let due = |every: Option<u64>, k: usize| {
            rows[k] != Some(now) && (last || every.is_some_and(|e| now.is_multiple_of(e)))
        };
        if let Some(png) = &self.scene.png
            && (now.is_multiple_of(png.every) || last)
            && self.last_frame != Some(now)
        {
            self.frame()?;
        }
        let t = Instant::now();
        let n_obs = self.scene.obstacles.len();
        if self.forces.is_some() && due(self.scene.forces_every, 0) {
            self.last_rows[0] = Some(now);
            let f = self.obstacle_forces()?;
            let Some(table) = self.forces.as_mut() else { unreachable!("checked above") };
            for (k, (grid, v)) in f.iter().enumerate().take(n_obs) {
                table.row(format!("{now},{k},{grid},{:e},{:e},{:e}", v[0], v[1], v[2]));
            }
        }
        if let (Some(table), Some((every, points))) = (self.probes.as_mut(), self.scene.probes.as_ref())
            && rows[1] != Some(now)
            && (last || now.is_multiple_of(*every))
        {
            self.last_rows[1] = Some(now);
            let s = self.sim.sampler()?;
            for (k, p) in points.iter().enumerate() {
                let (rho, u) = s.sample(*p);
                table.row(format!("{now},{k},{},{},{},{rho:.7},{:e},{:e},{:e}", p[0], p[1], p[2], u[0], u[1], u[2]));
            }
        }
        if self.vtk.is_some() && due(self.scene.vtk_every, 2) {
            self.last_rows[2] = Some(now);
            self.write_vtk(now)?;
        }
        if last || self.last_frame == Some(now) {
            self.flush()?;
        }
        self.times.output += t.elapsed();
        Ok(())
    }

    /// Flushes the CSV tables (atomic rewrite).
    pub fn flush(&mut self) -> Result<()> {
        for t in [self.forces.as_mut(), self.probes.as_mut()].into_iter().flatten() {
            t.flush().map_err(|e| Self::io(t.path(), "a CSV table", e))?;
        }
        for name in ["forces.csv", "probes.csv"] {
            let p = self.scene.out_dir.join(name);
            if p.exists() && !self.files.contains(&p) {
                self.files.push(p);
            }
        }
        Ok(())
    }

    /// Force on each obstacle, composite over the grids in coarse lattice
    /// units (the driver counts each bounce-back link on the finest active
    /// grid owning it, see [`Refined::obstacle_forces`]), labelled
    /// `composite` for the CSV's grid column.
    pub fn obstacle_forces(&self) -> Result<Vec<(String, [f64; 3])>> {
        Ok(self.sim.obstacle_forces()?.into_iter().map(|f| ("composite".to_string(), f)).collect())
    }

    fn frame(&mut self) -> Result<()> {
        let png = self.scene.png.clone().expect("png stage");
        let t0 = Instant::now();
        let now = self.sim.time();
        let ratio = self
            .patch_ids
            .iter()
            .enumerate()
            .filter(|(_, id)| self.sim.is_active(**id))
            .map(|(_, id)| self.sim.total_ratio(*id))
            .max()
            .unwrap_or(1);
        let shapes: Vec<Shape> = self.scene.obstacles.iter().map(|o| o.shape_at(now as f64)).collect();
        let renderer = self.renderer.as_mut().expect("png stage");
        // The finest active spacing, capped so the volume stays within the budget.
        let spacing = crate::budget::render_spacing(self.scene.coarse.dims, ratio);
        let (img, bytes) =
            renderer.frame(self.sim.backend(), self.smoke.as_ref(), &self.scene, spacing, &shapes, &png)?;
        self.render_bytes = bytes as u128;
        let path = self.scene.out_dir.join(format!("frame_{now:06}.png"));
        write_png(&path, &img).map_err(|e| Self::io(&path, "a frame", e))?;
        self.files.push(path);
        self.times.render += t0.elapsed();
        self.times.frames += 1;
        self.last_frame = Some(now);
        self.sample_mach()?;
        Ok(())
    }

    fn sample_mach(&mut self) -> Result<()> {
        let mut m = self.sim.coarse().diagnostics()?.max_mach();
        for id in &self.patch_ids {
            if let Some(d) = self.sim.patch_diagnostics(*id)? {
                m = m.max(d.max_mach());
            }
        }
        self.max_mach = self.max_mach.max(m);
        Ok(())
    }

    /// One `.vti` per grid (coarse, then each active patch at its current
    /// placement and spacing, so ParaView overlays them in domain units):
    /// density, velocity, a solid mask and the smoke density where there is
    /// smoke. Returns `(part, grid, file name)`; part 0 is the coarse grid.
    fn grid_vtis(&self, stem: &str) -> Result<Vec<(usize, GridId, String)>> {
        /// One grid's dump: id, spec, fields, solid mask, smoke density.
        type Dump = (GridId, GridSpec, lbm_core::backend::MacroFields<f32>, Vec<f32>, Option<ScalarGrid>);
        let mut grids: Vec<Dump> = Vec::new();
        let mask = |g: &lbm_core::geometry::Geometry| -> Vec<f32> {
            (0..g.kind.len()).map(|i| if g.kind_at(i).is_solid() { 1.0 } else { 0.0 }).collect()
        };
        let coarse = self.sim.coarse();
        grids.push((GridId::Coarse, self.scene.coarse.clone(), coarse.fields()?, mask(coarse.geometry()), None));
        if let Some(sm) = &self.smoke {
            grids[0].4 = Some(sm.coarse(self.sim.backend())?);
        }
        for (i, id) in self.patch_ids.iter().enumerate() {
            let (Some(spec), Some(grid), Some(geom)) =
                (self.sim.patch_spec(*id), self.sim.patch_grid(*id), self.sim.patch_geometry(*id))
            else {
                continue;
            };
            let smoke = match &self.smoke {
                Some(s) => s.fine(self.sim.backend(), self.smoke_slot(i))?.filter(|g| g.dims == spec.dims),
                None => None,
            };
            grids.push((GridId::Patch(i), spec.clone(), self.sim.backend().macroscopic(grid)?, mask(geom), smoke));
        }
        let mut out = Vec::new();
        for (part, (id, spec, f, solid, smoke)) in grids.into_iter().enumerate() {
            let mut arrays = vec![
                VtkArray::Scalar("rho", &f.rho),
                VtkArray::Vector("velocity", &f.u),
                VtkArray::Scalar("solid", &solid),
            ];
            if let Some(g) = &smoke {
                arrays.push(VtkArray::Scalar("smoke", &g.data));
            }
            let text = vti(spec.dims.arr(), spec.origin, spec.spacing, &arrays);
            let grid = match id {
                GridId::Coarse => "coarse".to_string(),
                GridId::Patch(i) => format!("patch{i}"),
            };
            let name = format!("{grid}_{stem}.vti");
            let path = self.scene.out_dir.join(&name);
            write_atomic(&path, text.as_bytes()).map_err(|e| Self::io(&path, "a VTK snapshot", e))?;
            out.push((part, id, name));
        }
        Ok(out)
    }

    fn write_vtk(&mut self, now: u64) -> Result<()> {
        let written = self.grid_vtis(&format!("{now:06}"))?;
        let series = self.vtk.as_mut().expect("vtk stage");
        for (part, _, name) in &written {
            series.entries.push((now, *part, name.clone()));
        }
        for (_, _, name) in &written {
            self.files.push(self.scene.out_dir.join(name));
        }
        // coarse.pvd: the coarse grid's series; grids.pvd: every grid, one
        // part each, which ParaView opens as a multiblock data set.
        let coarse: Vec<(u64, usize, String)> = series.entries.iter().filter(|e| e.1 == 0).cloned().collect();
        let all = series.entries.clone();
        for (file, list) in [("coarse.pvd", coarse), ("grids.pvd", all)] {
            let p = self.scene.out_dir.join(file);
            write_atomic(&p, pvd(&list).as_bytes()).map_err(|e| Self::io(&p, "a ParaView series", e))?;
            if !self.files.contains(&p) {
                self.files.push(p);
            }
        }
        Ok(())
    }

    /// After an instability: a snapshot of every grid as it was when the
    /// check fired (`<grid>_unstable_<step>.vti`: density, velocity, solid
    /// mask) and `unstable.json` with the error and each grid's diagnostics.
    /// Written whatever the scene's outputs are; earlier outputs stay.
    pub fn write_failure_snapshot(&mut self, err: &LbmError) -> Result<Vec<PathBuf>> {
        let now = self.sim.time();
        let written = self.grid_vtis(&format!("unstable_{now:06}"))?;
        let mut grids = Vec::new();
        let coarse = self.sim.coarse();
        let mut diags = vec![(GridId::Coarse, self.scene.coarse.dims, coarse.diagnostics()?)];
        for (i, id) in self.patch_ids.iter().enumerate() {
            if let (Some(d), Some(spec)) = (self.sim.patch_diagnostics(*id)?, self.sim.patch_spec(*id)) {
                diags.push((GridId::Patch(i), spec.dims, d));
            }
        }
        for (id, dims, d) in diags {
            let at = |c: usize| dims.coords(c);
            grids.push(serde_json::json!({
                "grid": id.to_string(),
                "dims": dims.arr(),
                "mass": d.mass,
                "momentum": d.momentum,
                "max_speed": d.max_speed,
                "max_mach": d.max_mach(),
                "max_speed_cell": at(d.max_speed_cell),
                "min_population": d.min_population,
                "min_population_cell": at(d.min_population_cell),
                "first_non_finite_cell": d.first_non_finite.map(at),
                "fluid_cells": d.fluid_cells,
            }));
        }
        let error = match err {
            LbmError::Unstable { step, grid, cell, quantity, value } => serde_json::json!({
                "step": step, "grid": grid.to_string(), "cell": cell, "quantity": quantity, "value": value,
            }),
            other => serde_json::json!({ "message": other.to_string() }),
        };
        let doc = serde_json::json!({
            "message": err.to_string(),
            "error": error,
            "step": now,
            "grids": grids,
            "snapshots": written.iter().map(|w| w.2.clone()).collect::<Vec<_>>(),
        });
        let p = self.scene.out_dir.join("unstable.json");
        let text = serde_json::to_string_pretty(&doc).unwrap_or_default();
        write_atomic(&p, text.as_bytes()).map_err(|e| Self::io(&p, "the failure report", e))?;
        let mut paths: Vec<PathBuf> = written.iter().map(|w| self.scene.out_dir.join(&w.2)).collect();
        paths.push(p);
        self.files.extend(paths.iter().cloned());
        Ok(paths)
    }

    /// Writes the outputs of the final state (a last frame if it is not
    /// there yet, the CSV tables) and returns the summary. Call it after the
    /// last step, after Ctrl-C, or after an error (to keep what was written).
    pub fn finish(&mut self, interrupted: bool) -> Result<RunSummary> {
        if self.sim.time() > 0 && !interrupted {
            self.outputs(true)?;
        } else {
            self.flush()?;
        }
        self.sample_mach()?;
        let steps = self.sim.time();
        let per = |d: Duration| if steps == 0 { 0.0 } else { d.as_secs_f64() * 1e3 / steps as f64 };
        let stages = self.stages();
        let mut stage_ms = vec![("lbm", per(self.times.lbm))];
        if stages.contains(&Stage::Vorticity) {
            stage_ms.push(("vorticity", per(self.times.vorticity)));
        }
        if stages.contains(&Stage::Smoke) {
            stage_ms.push(("smoke", per(self.times.smoke)));
        }
        if stages.contains(&Stage::Render) {
            let f = self.times.frames.max(1) as f64;
            stage_ms.push(("render_per_frame", self.times.render.as_secs_f64() * 1e3 / f));
        }
        if self.counters0.is_some() {
            stage_ms.push(("device", per(self.times.device)));
        }
        stage_ms.push(("output", per(self.times.output)));
        let mass = self.sim.coarse().diagnostics()?.mass;
        let wall = self.wall.as_secs_f64();
        Ok(RunSummary {
            steps,
            wall_s: wall,
            mlups: if wall > 0.0 { self.cell_updates as f64 / wall / 1e6 } else { 0.0 },
            stage_ms,
            mass_drift: (mass - self.mass0) / self.mass0,
            max_mach: self.max_mach,
            forces: self.obstacle_forces()?.into_iter().map(|(_, f)| f).collect(),
            bytes: self.bytes(),
            patches: self.patch_reports(),
            refine_ms: self.refine_ms(),
            stages: stages.iter().map(|s| s.name()).collect(),
            backend: self.sim.backend().name(),
            files: self.files.clone(),
            interrupted,
            device: self.device_report(),
        })
    }

    /// The device counters since set-up, with the steps, frames and checks
    /// that explain them (`None` on a backend that does not count).
    pub fn device_report(&self) -> Option<DeviceReport> {
        let now = self.sim.backend().counters()?;
        let counters = now.since(self.counters0.as_ref()?);
        Some(DeviceReport { counters, steps: self.sim.time(), frames: self.times.frames, checks: self.checks })
    }

    /// The instability check on every grid at the current step: a run that
    /// ends blown up must fail like one that blows up at a check.
    pub fn check_final(&mut self) -> Result<()> {
        self.sim.check_all()
    }

    /// The whole run state as a checkpoint file's bytes: the driver
    /// ([`Refined::save`]), the smoke fields, and the pipeline's own (CSV
    /// rows so far, files written, frame and row bookkeeping, the run's
    /// mass and Mach records), tagged with the scene's hash.
    pub fn checkpoint(&self) -> Result<Vec<u8>> {
        use lbm_core::checkpoint::{Checkpoint, Writer};
        let b = self.sim.backend();
        let mut extra = Vec::new();
        let mut w = Writer::default();
        w.u64(self.cell_updates as u64);
        w.u64((self.cell_updates >> 64) as u64);
        w.f64(self.mass0);
        w.f64(self.max_mach);
        let opt = |w: &mut Writer, v: Option<u64>| {
            w.u8(v.is_some() as u8);
            w.u64(v.unwrap_or(0));
        };
        opt(&mut w, self.last_frame);
        for r in self.last_rows {
            opt(&mut w, r);
        }
        w.u64(self.render_bytes as u64);
        w.u64(self.checks);
        w.u64(self.times.frames);
        w.u64(self.files.len() as u64);
        for f in &self.files {
            w.str(&f.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default());
        }
        let vtk = self.vtk.as_ref().map_or(&[][..], |v| &v.entries[..]);
        w.u64(vtk.len() as u64);
        for (step, part, name) in vtk {
            w.u64(*step);
            w.u64(*part as u64);
            w.str(name);
        }
        for t in [&self.forces, &self.probes] {
            w.str(t.as_ref().map_or("", |t| t.text()));
        }
        extra.push(("pipeline".to_string(), w.bytes));
        if let Some(sm) = &self.smoke {
            let mut w = Writer::default();
            w.pod(&sm.coarse(b)?.data);
            w.u64(self.smoke_order.len() as u64);
            for slot in 0..self.smoke_order.len() {
                match sm.fine(b, slot)? {
                    None => w.u8(0),
                    Some(g) => {
                        w.u8(1);
                        w.pod(&g.data);
                    }
                }
            }
            extra.push(("smoke".to_string(), w.bytes));
        }
        let c = Checkpoint { scene_hash: self.scene.hash(), state: self.sim.save()?, extra };
        Ok(lbm_core::checkpoint::encode(&c))
    }

    /// Continues from a checkpoint written by [`Pipeline::checkpoint`] for
    /// this scene (a pipeline just built, at step 0): refuses one from
    /// another scene, version or precision, or a damaged file.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<()> {
        use lbm_core::checkpoint::Reader;
        let c = lbm_core::checkpoint::decode::<f32>(bytes)?;
        let bad = |reason: String| LbmError::InvalidParameter { field: "checkpoint", value: "file".into(), reason };
        if c.scene_hash != self.scene.hash() {
            return Err(bad(format!(
                "written for another scene (hash {}, this scene's is {}): the scene file or its overrides changed",
                c.scene_hash,
                self.scene.hash()
            )));
        }
        self.sim.restore(&c.state)?;
        let section = |name: &str| c.extra.iter().find(|(n, _)| n == name).map(|(_, d)| d.as_slice());
        let p = section("pipeline").ok_or_else(|| bad("no pipeline section".into()))?;
        let mut r = Reader::new(p);
        self.cell_updates = r.u64()? as u128 | ((r.u64()? as u128) << 64);
        self.mass0 = r.f64()?;
        self.max_mach = r.f64()?;
        let opt = |r: &mut Reader<'_>| -> Result<Option<u64>> {
            let some = r.u8()? != 0;
            let v = r.u64()?;
            Ok(some.then_some(v))
        };
        self.last_frame = opt(&mut r)?;
        for k in 0..3 {
            self.last_rows[k] = opt(&mut r)?;
        }
        self.render_bytes = r.u64()? as u128;
        self.checks = r.u64()?;
        self.times.frames = r.u64()?;
        let nf = r.u64()? as usize;
        self.files = (0..nf).map(|_| r.str().map(|n| self.scene.out_dir.join(n))).collect::<Result<_>>()?;
        let nv = r.u64()? as usize;
        let mut entries = Vec::with_capacity(nv.min(1 << 20));
        for _ in 0..nv {
            entries.push((r.u64()?, r.u64()? as usize, r.str()?));
        }
        if let Some(v) = self.vtk.as_mut() {
            v.entries = entries;
        }
        for t in [&mut self.forces, &mut self.probes] {
            let text = r.str()?;
            if let Some(t) = t.as_mut() {
                t.set_text(text);
            }
        }
        if let Some(sm) = self.smoke.as_mut() {
            let d = section("smoke").ok_or_else(|| bad("no smoke section".into()))?;
            let mut r = Reader::new(d);
            let b = self.sim.backend();
            let specs: Vec<Option<GridSpec>> =
                self.smoke_order.iter().map(|&i| self.sim.patch_spec(self.patch_ids[i]).cloned()).collect();
            sm.sync(b, &specs)?;
            sm.set(b, None, &r.pod::<f32>()?)?;
            let slots = r.u64()? as usize;
            if slots != self.smoke_order.len() {
                return Err(bad(format!("{slots} smoke slots, the scene has {}", self.smoke_order.len())));
            }
            for slot in 0..slots {
                if r.u8()? != 0 {
                    sm.set(b, Some(slot), &r.pod::<f32>()?)?;
                }
            }
        }
        Ok(())
    }

    /// Which grid an error names, for messages.
    pub fn grid_name(id: GridId) -> String {
        id.to_string()
    }
}
