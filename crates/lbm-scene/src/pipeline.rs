//! A checked [`Scene`] as a pipeline of only the stages it uses, written
//! once against [`FieldBackend`] so the CPU and GPU backends share it: the
//! caller (the `lbm` command) picks the backend and hands it over.
mod checkpoint;
mod report;
mod vtk;

pub use report::{DeviceReport, PatchReport, RunSummary, Stage, StageTimes};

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

use crate::fields::{Renderer, SmokeStage};
use crate::output::{CsvTable, GifAnimation, write_png};
use crate::{AnimationFormat, AnimationPlan, PngPlan, Scene};
use lbm_core::render::Image;
use vtk::VtkSeries;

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
    /// The GIF being written (`None` for numbered PNGs or no animation).
    gif: Option<GifAnimation>,
    forces: Option<CsvTable>,
    probes: Option<CsvTable>,
    vtk: Option<VtkSeries>,
    times: StageTimes,
    mass0: f64,
    max_mach: f64,
    cell_updates: u128,
    last_frame: Option<u64>,
    /// Step of the last animation frame.
    last_anim: Option<u64>,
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
        let params = RunParams { check_every: scene.check_every, inlet_ramp: scene.inlet_ramp, ..RunParams::default() };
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
            false => Some(SmokeStage::new(sim.backend(), &scene, &smoke_order)?),
        };
        let renderer = match scene.png.is_some() || scene.animation.is_some() {
            true => Some(Renderer::new(sim.backend())?),
            false => None,
        };
        let dir = &scene.out_dir;
        let gif = match &scene.animation {
            Some(a) if a.format == AnimationFormat::Gif => {
                let (w, h) = (a.frame.camera.width, a.frame.camera.height);
                let path = dir.join(AnimationPlan::GIF);
                Some(GifAnimation::new(path.clone(), w, h, a.fps).map_err(|e| Self::io(&path, "the animation", e))?)
            }
            _ => None,
        };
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
            gif,
            forces,
            probes,
            vtk,
            times: StageTimes::default(),
            mass0,
            max_mach: 0.0,
            cell_updates: 0,
            last_frame: None,
            last_anim: None,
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
        let (eps, gap) = (self.scene.vorticity, self.scene.vorticity_wall_gap);
        self.sim.for_each_grid_mut(|b, _id, spec: &GridSpec, grid| {
            b.vorticity_confinement(grid, eps, spec.spacing, crate::wall_gap_cells(gap, spec.spacing))
        })
    }

    /// One coarse step through every active stage, then the outputs due.
    pub fn step(&mut self) -> Result<()> {
        // On one of the pool's threads, as `Simulation::step`: the stages'
        // parallel loops then start without waking a worker each.
        self.sim.backend().host_pool().run(|| self.step_here())
    }

    /// [`Self::step`] on the calling thread.
    fn step_here(&mut self) -> Result<()> {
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
        if let Some(a) = &self.scene.animation
            && (now.is_multiple_of(a.frame.every) || last)
            && self.last_anim != Some(now)
        {
            self.animation_frame()?;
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

    /// The smoke and obstacles now, rendered as `plan` says.
    fn render_image(&mut self, plan: &PngPlan) -> Result<Image> {
        let now = self.sim.time();
        // The finest density of the active grids (patch ids are the scene's indices).
        let ratio = self
            .patch_ids
            .iter()
            .enumerate()
            .filter(|(_, id)| self.sim.is_active(**id))
            .map(|(i, _)| self.scene.density_ratio(Some(i)))
            .chain([self.scene.density_ratio(None)])
            .max()
            .unwrap_or(1);
        let shapes: Vec<Shape> = self.scene.obstacles.iter().map(|o| o.shape_at(now as f64)).collect();
        let renderer = self.renderer.as_mut().expect("a render stage");
        // The finest active spacing, capped so the volume stays within the budget.
        let spacing = crate::budget::render_spacing(self.scene.coarse.dims, ratio);
        let (img, bytes) =
            renderer.frame(self.sim.backend(), self.smoke.as_ref(), &self.scene, spacing, &shapes, plan)?;
        self.render_bytes = bytes as u128;
        Ok(img)
    }

    /// The frame `plan` (e.g. the scene's `png`) would show now, rendered
    /// without writing a file.
    pub fn render_now(&mut self, plan: &PngPlan) -> Result<Image> {
        if self.renderer.is_none() {
            self.renderer = Some(Renderer::new(self.sim.backend())?);
        }
        self.render_image(plan)
    }

    /// The blended smoke density resampled over the domain at `spacing`
    /// (as the renderer sees it), read back to the host; `None` without smoke.
    pub fn smoke_volume(&self, spacing: f64) -> Result<Option<ScalarGrid>>
    where
        B: FieldBackend<Volume = ScalarGrid>,
    {
        self.smoke.as_ref().map(|s| s.resample(self.sim.backend(), spacing)).transpose()
    }

    fn frame(&mut self) -> Result<()> {
        let png = self.scene.png.clone().expect("png stage");
        let t0 = Instant::now();
        let now = self.sim.time();
        let img = self.render_image(&png)?;
        let path = self.scene.out_dir.join(format!("frame_{now:06}.png"));
        write_png(&path, &img).map_err(|e| Self::io(&path, "a frame", e))?;
        self.files.push(path);
        self.times.render += t0.elapsed();
        self.times.frames += 1;
        self.last_frame = Some(now);
        self.sample_mach()?;
        Ok(())
    }

    /// One animation frame: appended to the GIF (rewritten whole, so the
    /// file is complete after every frame) or written as `anim_NNNNNN.png`.
    fn animation_frame(&mut self) -> Result<()> {
        let plan = self.scene.animation.clone().expect("animation stage");
        let t0 = Instant::now();
        let now = self.sim.time();
        let img = self.render_image(&plan.frame)?;
        let path = match self.gif.as_mut() {
            Some(gif) => {
                gif.push(&img).map_err(|e| Self::io(gif.path(), "the animation", e))?;
                gif.path().to_path_buf()
            }
            None => {
                let path = self.scene.out_dir.join(format!("anim_{now:06}.png"));
                write_png(&path, &img).map_err(|e| Self::io(&path, "an animation frame", e))?;
                path
            }
        };
        if !self.files.contains(&path) {
            self.files.push(path);
        }
        self.times.animation += t0.elapsed();
        self.times.animation_frames += 1;
        self.last_anim = Some(now);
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
        if stages.contains(&Stage::Animation) {
            let f = self.times.animation_frames.max(1) as f64;
            stage_ms.push(("animation_per_frame", self.times.animation.as_secs_f64() * 1e3 / f));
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
    /// Which grid an error names, for messages.
    pub fn grid_name(id: GridId) -> String {
        id.to_string()
    }
}
