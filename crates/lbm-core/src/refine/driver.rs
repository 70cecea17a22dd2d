//! The refinement driver: a coarse [`Simulation`] plus patches that start,
//! stop and follow obstacles, stepped in the paper's order. Written once
//! against [`RefineBackend`], so the CPU and GPU backends share it.

use super::{FaceLayout, PatchSpec, RefineBackend, Rescale, TimeLevel, check_overlap, fine_spec, fluid_stencil};
use crate::backend::{Diagnostics, MacroFields, StepParams};
use crate::error::{GridId, Result, invalid};
use crate::geometry::{Geometry, Obstacle};
use crate::grid::{CellKind, GridSpec};
use crate::lattice::Lattice;
use crate::solver::{CheckState, Simulation, check_diagnostics, uncovered_cells};
use std::time::{Duration, Instant};

/// When a patch exists, in coarse steps: from `start` (inclusive) to `stop` (exclusive).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct PatchSchedule {
    /// Coarse step at which the patch starts (its interior filled from the coarse grid).
    pub start: u64,
    /// Coarse step at which it is dropped; `None` = never.
    pub stop: Option<u64>,
}

impl PatchSchedule {
    /// Active for the whole run.
    pub const ALWAYS: PatchSchedule = PatchSchedule { start: 0, stop: None };
    fn active_at(&self, t: u64) -> bool {
        t >= self.start && self.stop.is_none_or(|s| t < s)
    }
}

/// Wall time spent in each stage of [`Refined::step`] since the start (or the
/// last [`Refined::reset_stage_times`]). On a device backend the work is
/// queued asynchronously, so these measure submission unless the backend
/// syncs; the CPU backend runs each stage to completion.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Coarse stream-collide (and its check).
    pub coarse: Duration,
    /// Spatial interpolation onto the face buffers.
    pub spatial: Duration,
    /// Temporal interpolation and rescaling.
    pub temporal_rescale: Duration,
    /// Fine stream-collide steps.
    pub fine: Duration,
    /// Starting, moving and re-voxelising patches.
    pub lifecycle: Duration,
    /// Coarse steps counted.
    pub steps: u64,
}

/// Handle of a patch in a [`Refined`] driver.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PatchId(pub usize);

struct Live<B: RefineBackend> {
    fine: GridSpec,
    grid: B::Grid,
    geom: Geometry,
    layout: FaceLayout,
    face_prev: B::FaceBuffer,
    face_next: B::FaceBuffer,
    face_tmp: B::FaceBuffer,
    /// `face_prev` must be recomputed (just started or moved).
    fresh: bool,
    fine_time: f64,
    check: CheckState,
}

struct Patch<B: RefineBackend> {
    /// Placement with the followed obstacle at its time-0 position.
    spec: PatchSpec,
    follow: Option<usize>,
    schedule: PatchSchedule,
    /// Fine cells the patch has moved from `spec.origin`.
    offset: [i64; 3],
    live: Option<Live<B>>,
}

/// A coarse grid with superposed fine grids, one-way coupled.
pub struct Refined<B: RefineBackend> {
    coarse: Simulation<B>,
    patches: Vec<Patch<B>>,
    times: StageTimes,
}

impl<B: RefineBackend> Refined<B> {
    /// Wraps a coarse simulation (its grid, obstacles and run parameters).
    pub fn new(coarse: Simulation<B>) -> Self {
        Self { coarse, patches: vec![], times: StageTimes::default() }
    }

    /// Adds a patch. `follow` makes it move with that obstacle, by whole fine
    /// cells; `spec.origin` is its placement while the obstacle is at its
    /// time-0 position. Rejected if outside the domain or overlapping another patch.
    pub fn add_patch(&mut self, spec: PatchSpec, follow: Option<usize>, schedule: PatchSchedule) -> Result<PatchId> {
        fine_spec(self.coarse.spec(), &spec)?;
        if let Some(k) = follow {
            let o = self
                .coarse
                .obstacles()
                .get(k)
                .ok_or_else(|| invalid("patch.follow", k, "no obstacle with this index"))?;
            // The patch stays on the fine lattice, so it can move by whole fine
            // cells per fine step at most: the obstacle must not outrun it.
            let vmax = o.max_axis_speed();
            if vmax > 1.0 {
                return Err(invalid(
                    "obstacle velocity",
                    vmax,
                    "a followed obstacle may move at most one coarse cell per coarse step",
                ));
            }
        }
        if let Some(stop) = schedule.stop
            && stop <= schedule.start
        {
            return Err(invalid("patch.stop", stop, format!("must come after start = {}", schedule.start)));
        }
        let mut all: Vec<PatchSpec> = self.patches.iter().map(|p| p.spec).collect();
        all.push(spec);
        check_overlap(&all)?;
        self.patches.push(Patch { spec, follow, schedule, offset: [0; 3], live: None });
        Ok(PatchId(self.patches.len() - 1))
    }

    /// Time spent per stage so far.
    pub fn stage_times(&self) -> StageTimes {
        self.times
    }
    /// Zeroes the stage timers.
    pub fn reset_stage_times(&mut self) {
        self.times = StageTimes::default();
    }

    /// The coarse simulation.
    pub fn coarse(&self) -> &Simulation<B> {
        &self.coarse
    }
    /// Coarse steps done.
    pub fn time(&self) -> u64 {
        self.coarse.time()
    }
    /// The backend.
    pub fn backend(&self) -> &B {
        self.coarse.backend()
    }
    /// Number of patches (active or not).
    pub fn patch_count(&self) -> usize {
        self.patches.len()
    }
    /// Whether the patch holds a live fine grid now.
    pub fn is_active(&self, id: PatchId) -> bool {
        self.patches[id.0].live.is_some()
    }
    /// The fine grid spec (current placement) of an active patch.
    pub fn patch_spec(&self, id: PatchId) -> Option<&GridSpec> {
        self.patches[id.0].live.as_ref().map(|l| &l.fine)
    }
    /// The device grid of an active patch.
    pub fn patch_grid(&self, id: PatchId) -> Option<&B::Grid> {
        self.patches[id.0].live.as_ref().map(|l| &l.grid)
    }
    /// The fine geometry of an active patch.
    pub fn patch_geometry(&self, id: PatchId) -> Option<&Geometry> {
        self.patches[id.0].live.as_ref().map(|l| &l.geom)
    }
    /// Density and velocity on an active patch.
    pub fn patch_fields(&self, id: PatchId) -> Result<Option<MacroFields<B::Real>>> {
        self.patches[id.0].live.as_ref().map(|l| self.backend().macroscopic(&l.grid)).transpose()
    }
    /// Diagnostics of an active patch.
    pub fn patch_diagnostics(&self, id: PatchId) -> Result<Option<Diagnostics>> {
        self.patches[id.0].live.as_ref().map(|l| self.backend().diagnostics(&l.grid)).transpose()
    }
    /// Calls `f` with the backend and each grid, coarse first, then every
    /// active patch: the hook for stages that act on all grids between
    /// steps (e.g. vorticity confinement setting a force field).
    pub fn for_each_grid_mut(
        &mut self,
        mut f: impl FnMut(&B, GridId, &GridSpec, &mut B::Grid) -> Result<()>,
    ) -> Result<()> {
        let (backend, grid, spec) = self.coarse.parts_mut();
        f(backend, GridId::Coarse, spec, grid)?;
        for (i, p) in self.patches.iter_mut().enumerate() {
            if let Some(l) = p.live.as_mut() {
                f(backend, GridId::Patch(i), &l.fine, &mut l.grid)?;
            }
        }
        Ok(())
    }

    /// Bytes of population storage per grid: coarse first, then each active patch.
    pub fn grid_bytes(&self) -> Vec<(GridId, u128)> {
        let q = <B::Lattice as Lattice>::Q;
        let r = std::mem::size_of::<B::Real>();
        let mut v = vec![(GridId::Coarse, self.coarse.spec().bytes(q, r))];
        for (i, p) in self.patches.iter().enumerate() {
            if let Some(l) = &p.live {
                let faces = 3 * q * l.layout.len() * r;
                v.push((GridId::Patch(i), l.fine.bytes(q, r) + faces as u128));
            }
        }
        v
    }

    /// Where the patch sits at coarse time `t`, and its fine-cell offset.
    fn placement(&self, i: usize, t: u64) -> (PatchSpec, [i64; 3]) {
        let p = &self.patches[i];
        let Some(k) = p.follow else { return (p.spec, [0; 3]) };
        let o = &self.coarse.obstacles()[k];
        let n = p.spec.ratio as f64;
        let off: [i64; 3] = std::array::from_fn(|a| (o.offset_at(t as f64)[a] * n).round() as i64);
        let mut s = p.spec;
        for a in 0..3 {
            s.origin[a] += off[a] as f64 / n;
        }
        (s, off)
    }

    /// The fine geometry at fine time `t` (coarse units): obstacles voxelised
    /// at fine resolution, and interface nodes without a fluid coarse
    /// neighbour made solid.
    fn fine_geometry(&self, fine: &GridSpec, layout: &FaceLayout, t: f64) -> Geometry {
        let mut g = Geometry::voxelise(fine, self.coarse.obstacles(), t);
        let (cs, cg) = (self.coarse.spec(), self.coarse.geometry());
        for (k, &c) in layout.cells.iter().enumerate() {
            if !g.kind_at(c as usize).is_solid() && fluid_stencil(cs, cg, layout.positions[k]).is_none() {
                g.kind[c as usize] = CellKind::Wall as u8;
            }
        }
        g
    }

    /// Fills the given fine nodes from the coarse state of time `T`
    /// (interpolate, rescale, collide once with the fine parameters).
    fn fill(
        &self,
        live: &mut Live<B>,
        pick: impl Fn([usize; 3]) -> bool,
        mode: super::InterpMode,
        n: usize,
    ) -> Result<()> {
        let layout = FaceLayout::from_cells(&live.fine, pick);
        if layout.is_empty() {
            return Ok(());
        }
        let b = self.backend();
        let mut face = b.create_face_buffer(&layout)?;
        b.spatial_interp(self.coarse.grid(), TimeLevel::Previous, mode, &mut face)?;
        let c = self.coarse.spec();
        b.rescale(&mut face, &Rescale::for_collision(&c.collision, c.tau, n, c.force))?;
        b.fill_patch(&mut live.grid, &face, &StepParams::from_spec(&live.fine))
    }

    fn start(&mut self, i: usize, t: u64) -> Result<()> {
        let (spec, off) = self.placement(i, t);
        let fine = fine_spec(self.coarse.spec(), &spec)?;
        let layout = FaceLayout::interface(&fine);
        let geom = self.fine_geometry(&fine, &layout, t as f64);
        let b = self.backend();
        let mut live = Live {
            grid: b.create_grid(&fine, &geom)?,
            face_prev: b.create_face_buffer(&layout)?,
            face_next: b.create_face_buffer(&layout)?,
            face_tmp: b.create_face_buffer(&layout)?,
            fine,
            geom,
            layout,
            fresh: true,
            fine_time: t as f64,
            check: CheckState::default(),
        };
        self.fill(&mut live, |_| true, spec.mode, spec.ratio)?;
        let p = &mut self.patches[i];
        p.offset = off;
        p.live = Some(live);
        Ok(())
    }

    /// Moves a following patch to its placement at `t`: shift the data, fill
    /// the uncovered slab from the coarse grid, rebuild layout and geometry.
    fn follow(&mut self, i: usize, t: u64) -> Result<()> {
        let (spec, off) = self.placement(i, t);
        let p = &self.patches[i];
        let by: [i64; 3] = std::array::from_fn(|a| off[a] - p.offset[a]);
        if by == [0; 3] {
            return Ok(());
        }
        let fine = fine_spec(self.coarse.spec(), &spec).map_err(|e| {
            invalid("patch", format!("{i} following obstacle"), format!("would leave the domain at step {t}: {e}"))
        })?;
        let mut live = self.patches[i].live.take().expect("following patch is live");
        let b = self.backend();
        b.shift_patch(&mut live.grid, by.map(|v| v as i32))?;
        live.layout = FaceLayout::interface(&fine);
        live.fine = fine;
        let geom = self.fine_geometry(&live.fine, &live.layout, t as f64);
        b.set_geometry(&mut live.grid, &geom)?;
        live.geom = geom;
        for f in [&mut live.face_prev, &mut live.face_next, &mut live.face_tmp] {
            *f = b.create_face_buffer(&live.layout)?;
        }
        let dims = live.fine.dims.arr();
        // Node x now holds old node x + by: nodes whose source fell outside are new.
        let uncovered =
            move |c: [usize; 3]| (0..3).any(|a| c[a] as i64 + by[a] < 0 || c[a] as i64 + by[a] >= dims[a] as i64);
        self.fill(&mut live, uncovered, spec.mode, spec.ratio)?;
        live.fresh = true;
        let p = &mut self.patches[i];
        p.offset = off;
        p.live = Some(live);
        Ok(())
    }

    /// One coarse step and `n` fine substeps on every active patch, in the
    /// paper's order (see the module docs of [`crate::refine`]).
    pub fn step(&mut self) -> Result<()> {
        let t = self.coarse.time();
        let clock = Instant::now();
        self.coarse.prepare()?;
        let mut spatial = Duration::ZERO;
        for i in 0..self.patches.len() {
            let active = self.patches[i].schedule.active_at(t);
            match (active, self.patches[i].live.is_some()) {
                (false, true) => self.patches[i].live = None,
                (true, false) => self.start(i, t)?,
                (true, true) if self.patches[i].follow.is_some() => self.follow(i, t)?,
                _ => {}
            }
            let s0 = Instant::now();
            let mode = self.patches[i].spec.mode;
            let Some(mut live) = self.patches[i].live.take() else { continue };
            let b = self.coarse.backend();
            // (1) spatial interpolation onto the face buffers at T and T+1.
            if live.fresh {
                b.spatial_interp(self.coarse.grid(), TimeLevel::Previous, mode, &mut live.face_prev)?;
                live.fresh = false;
            } else {
                std::mem::swap(&mut live.face_prev, &mut live.face_next);
            }
            b.spatial_interp(self.coarse.grid(), TimeLevel::Current, mode, &mut live.face_next)?;
            self.patches[i].live = Some(live);
            spatial += s0.elapsed();
        }
        self.times.spatial += spatial;
        self.times.lifecycle += clock.elapsed() - spatial;
        let clock = Instant::now();
        self.coarse.advance()?;
        self.times.coarse += clock.elapsed();
        let moving = self.coarse.obstacles().iter().any(Obstacle::is_moving);
        let (tau_c, force_c, collision) =
            (self.coarse.spec().tau, self.coarse.spec().force, self.coarse.spec().collision);
        for i in 0..self.patches.len() {
            let Some(mut live) = self.patches[i].live.take() else { continue };
            let n = self.patches[i].spec.ratio;
            let params = StepParams::from_spec(&live.fine);
            for k in 1..=n {
                let clock = Instant::now();
                if moving {
                    let g = self.fine_geometry(&live.fine, &live.layout, live.fine_time);
                    if g.kind != live.geom.kind || g.velocity != live.geom.velocity {
                        let b = self.backend();
                        b.set_geometry(&mut live.grid, &g)?;
                        b.refill(&mut live.grid, &uncovered_cells(&live.geom, &g))?;
                        live.geom = g;
                    }
                }
                let b = self.backend();
                let c1 = Instant::now();
                // (2) temporal interpolation at T + k/n, (3) rescaling, then the fine step.
                b.temporal_interp(&live.face_prev, &live.face_next, k as f64 / n as f64, &mut live.face_tmp)?;
                b.rescale(&mut live.face_tmp, &Rescale::for_collision(&collision, tau_c, n, force_c))?;
                let c2 = Instant::now();
                b.stream_collide_patch(&mut live.grid, &live.face_tmp, &params)?;
                self.times.lifecycle += c1 - clock;
                self.times.temporal_rescale += c2 - c1;
                self.times.fine += c2.elapsed();
                live.fine_time = t as f64 + k as f64 / n as f64;
            }
            self.patches[i].live = Some(live);
        }
        self.times.steps += 1;
        let every = self.coarse.params().check_every;
        if every > 0 && self.time().is_multiple_of(every) {
            self.check_patches()?;
        }
        Ok(())
    }

    /// Runs `n` coarse steps.
    pub fn run(&mut self, n: u64) -> Result<()> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    /// The instability check on every active patch (the coarse grid checks itself).
    pub fn check_patches(&mut self) -> Result<()> {
        let params = *self.coarse.params();
        let t = self.time();
        let backend = self.coarse.backend();
        for (i, p) in self.patches.iter_mut().enumerate() {
            if let Some(l) = p.live.as_mut() {
                let d = backend.diagnostics(&l.grid)?;
                check_diagnostics(&d, &l.fine, t, GridId::Patch(i), &params, &mut l.check)?;
            }
        }
        Ok(())
    }

    /// A sampler over the current fields, finest grid first.
    pub fn sampler(&self) -> Result<super::FieldSampler> {
        let mut grids = Vec::new();
        for p in &self.patches {
            if let Some(l) = &p.live {
                grids.push((l.fine.clone(), self.backend().macroscopic(&l.grid)?));
            }
        }
        grids.push((self.coarse.spec().clone(), self.coarse.fields()?));
        Ok(super::FieldSampler::new(grids))
    }
}
