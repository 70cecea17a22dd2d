//! The refinement driver: a coarse [`Simulation`] plus patches that start,
//! stop and follow obstacles, nested to any depth, one-way (the paper) or
//! two-way coupled, stepped by recursive sub-cycling. Written once against
//! [`RefineBackend`], so the CPU and GPU backends share it.
//!
//! - `schedule`: the set-up rules that need no grid ([`PatchSchedule`],
//!   [`check_depth`], [`check_follow`]);
//! - `substep`: a patch's substeps, face buffers and restriction;
//! - `checkpoint`: [`Refined::save`] and [`Refined::restore`].

mod checkpoint;
mod schedule;
mod substep;

pub use checkpoint::{LiveState, RefinedState};
pub use schedule::{PatchSchedule, check_depth, check_follow};
pub use substep::restrict_layout;

use super::{Coupling, FaceLayout, PatchSpec, RefineBackend, Rescale, TimeLevel, check_overlap, fine_spec};
use crate::backend::{Diagnostics, MacroFields, StepParams};
use crate::error::{GridId, LbmError, PatchField, Result, invalid_patch};
use crate::geometry::{Geometry, Obstacle};
use crate::grid::GridSpec;
use crate::lattice::Lattice;
use crate::solver::{CheckState, Simulation, check_diagnostics, uncovered_cells};
use std::time::{Duration, Instant};
use substep::{World, fine_geometry, now_level, prepare_faces, rescales, restrict_into, shifted_geometry, substeps};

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
    /// Fine-to-coarse restriction (two-way patches), layouts included.
    pub restrict: Duration,
    /// Fine stream-collide time per nesting level (`[0]`: patches on the
    /// coarse grid, `[1]`: patches inside those, ...).
    pub fine_levels: [Duration; MAX_DEPTH],
    /// Coarse steps counted.
    pub steps: u64,
}

/// Deepest nesting the driver accepts (a patch on the coarse grid is depth 1).
pub const MAX_DEPTH: usize = 6;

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
    /// Just filled: both population buffers hold the state of now, so a
    /// child reads it as stored ([`TimeLevel::Stored`]) until the first substep.
    filled_now: bool,
    fine_time: f64,
    check: CheckState,
    /// Two-way: the parent nodes this patch overwrites, and a face buffer
    /// over them (rebuilt when they change).
    restrict: Option<(FaceLayout, B::FaceBuffer)>,
    /// Coarse to fine (eq. 4) and fine to coarse rescalings for the parent's operator.
    down: Rescale,
    up: Rescale,
}

struct Patch<B: RefineBackend> {
    /// Placement with the followed obstacle at its time-0 position.
    spec: PatchSpec,
    /// The patch it is nested in (`None`: the coarse grid).
    parent: Option<usize>,
    /// 1 on the coarse grid, 2 inside such a patch, ...
    depth: usize,
    follow: Option<usize>,
    schedule: PatchSchedule,
    /// Fine cells the patch has moved from `spec.origin`.
    offset: [i64; 3],
    live: Option<Live<B>>,
}

/// A coarse grid with superposed fine grids (patches, nested to any depth),
/// each coupled to its parent one way or both ways.
pub struct Refined<B: RefineBackend> {
    coarse: Simulation<B>,
    patches: Vec<Patch<B>>,
    times: StageTimes,
}

/// The grid a patch is driven by, as the transforms need it.
struct ParentView<'a> {
    spec: &'a GridSpec,
    geom: &'a Geometry,
}

impl<B: RefineBackend> Refined<B> {
    /// Wraps a coarse simulation (its grid, obstacles and run parameters).
    pub fn new(coarse: Simulation<B>) -> Self {
        Self { coarse, patches: vec![], times: StageTimes::default() }
    }

    /// Adds a patch on the coarse grid. `follow` makes it move with that
    /// obstacle, by whole fine cells; `spec.origin` is its placement while
    /// the obstacle is at its time-0 position. Rejected if outside the
    /// domain or overlapping another patch on the coarse grid.
    pub fn add_patch(&mut self, spec: PatchSpec, follow: Option<usize>, schedule: PatchSchedule) -> Result<PatchId> {
        self.add_nested(None, spec, follow, schedule)
    }

    /// Adds a patch inside `parent` (or on the coarse grid for `None`), its
    /// ratio relative to the parent. A nested patch must lie inside its
    /// parent (one parent cell clear of the parent's interface), exist only
    /// while the parent does, and not overlap its siblings. A refusal is a
    /// [`LbmError::Patch`] naming the new patch's index and the parameter.
    pub fn add_nested(
        &mut self,
        parent: Option<PatchId>,
        spec: PatchSpec,
        follow: Option<usize>,
        schedule: PatchSchedule,
    ) -> Result<PatchId> {
        let index = self.patches.len();
        let tag = |e: LbmError| e.for_patch(index);
        let depth = match parent {
            None => 1,
            Some(PatchId(p)) => {
                let pp = self.patches.get(p).ok_or_else(|| {
                    tag(invalid_patch(
                        PatchField::Parent,
                        p,
                        "no patch with this index (a parent comes before its children)",
                    ))
                })?;
                schedule.starts_within(&pp.schedule, p).map_err(tag)?;
                schedule.ends_within(&pp.schedule, p).map_err(tag)?;
                pp.depth + 1
            }
        };
        check_depth(depth).map_err(tag)?;
        let parent_spec = self.initial_spec_of(parent.map(|p| p.0))?;
        fine_spec(&parent_spec, &spec).map_err(|e| match parent {
            Some(PatchId(p)) => tag(in_parent(e, p)),
            None => tag(e),
        })?;
        if let Some(k) = follow {
            check_follow(self.coarse.obstacles(), k).map_err(tag)?;
        }
        schedule.check().map_err(tag)?;
        let parent = parent.map(|p| p.0);
        let mut siblings: Vec<PatchSpec> = self.patches.iter().filter(|p| p.parent == parent).map(|p| p.spec).collect();
        siblings.push(spec);
        check_overlap(&siblings)?;
        self.patches.push(Patch { spec, parent, depth, follow, schedule, offset: [0; 3], live: None });
        Ok(PatchId(self.patches.len() - 1))
    }

    /// The grid spec of patch `i` at its initial placement (the coarse spec for `None`).
    fn initial_spec_of(&self, i: Option<usize>) -> Result<GridSpec> {
        match i {
            None => Ok(self.coarse.spec().clone()),
            Some(i) => fine_spec(&self.initial_spec_of(self.patches[i].parent)?, &self.patches[i].spec),
        }
    }

    /// The parent of a patch (`None`: the coarse grid).
    pub fn parent(&self, id: PatchId) -> Option<PatchId> {
        self.patches[id.0].parent.map(PatchId)
    }
    /// Nesting depth: 1 for a patch on the coarse grid.
    pub fn depth(&self, id: PatchId) -> usize {
        self.patches[id.0].depth
    }
    /// The patch's placement and options as added.
    pub fn patch_setup(&self, id: PatchId) -> &PatchSpec {
        &self.patches[id.0].spec
    }
    /// Ratio of the coarse spacing to this patch's spacing (product over its ancestors).
    pub fn total_ratio(&self, id: PatchId) -> usize {
        let p = &self.patches[id.0];
        p.spec.ratio * p.parent.map_or(1, |q| self.total_ratio(PatchId(q)))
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

    /// Bytes of population storage per grid: coarse first, then each active
    /// patch (its populations, face buffers and restriction buffer).
    pub fn grid_bytes(&self) -> Vec<(GridId, u128)> {
        let q = <B::Lattice as Lattice>::Q;
        let r = std::mem::size_of::<B::Real>();
        let mut v = vec![(GridId::Coarse, self.coarse.spec().bytes(q, r))];
        for (i, p) in self.patches.iter().enumerate() {
            if let Some(l) = &p.live {
                let faces = 3 * q * l.layout.len() * r;
                let restrict = l.restrict.as_ref().map_or(0, |(t, _)| t.len()) * q * r;
                v.push((GridId::Patch(i), l.fine.bytes(q, r) + (faces + restrict) as u128));
            }
        }
        v
    }

    /// The spec and geometry of patch `i`'s parent (it must be live).
    fn parent_view(&self, i: usize) -> ParentView<'_> {
        parent_view(&self.coarse, &self.patches, self.patches[i].parent)
    }

    /// Where the patch sits at coarse time `t`, and its fine-cell offset: a
    /// following patch moves with the obstacle's centre (which a turn about
    /// an off-centre pivot swings round), snapped to its fine lattice.
    fn placement(&self, i: usize, t: u64) -> (PatchSpec, [i64; 3]) {
        let p = &self.patches[i];
        let Some(k) = p.follow else { return (p.spec, [0; 3]) };
        let o = &self.coarse.obstacles()[k];
        let n = self.total_ratio(PatchId(i)) as f64;
        let moved = o.centre_offset_at(t as f64);
        let off: [i64; 3] = std::array::from_fn(|a| (moved[a] * n).round() as i64);
        let mut s = p.spec;
        for a in 0..3 {
            s.origin[a] += off[a] as f64 / n;
        }
        (s, off)
    }

    /// Where the parent of patch `i` keeps its state of now for the
    /// transforms: the pull of its previous buffer, or, where that buffer
    /// holds no earlier step (the coarse grid at step 0, a parent filled in
    /// this step), its stored state.
    fn parent_level(&self, i: usize) -> TimeLevel {
        now_level(match self.patches[i].parent {
            None => self.coarse.time() == 0,
            Some(p) => self.patches[p].live.as_ref().is_some_and(|l| l.filled_now),
        })
    }

    /// Fills the given fine nodes from the parent's state of time `T`
    /// (interpolate, rescale, collide once with the fine parameters).
    fn fill(&self, i: usize, live: &mut Live<B>, pick: impl Fn([usize; 3]) -> bool) -> Result<()> {
        let layout = FaceLayout::from_cells(&live.fine, pick);
        if layout.is_empty() {
            return Ok(());
        }
        let b = self.backend();
        let mut face = b.create_face_buffer(&layout)?;
        let parent = match self.patches[i].parent {
            None => self.coarse.grid(),
            Some(p) => &self.patches[p].live.as_ref().expect("a live patch has a live parent").grid,
        };
        b.spatial_interp(parent, self.parent_level(i), self.patches[i].spec.mode, &mut face)?;
        b.rescale(&mut face, &live.down)?;
        b.fill_patch(&mut live.grid, &face, &StepParams::from_spec(&live.fine))
    }

    fn start(&mut self, i: usize, t: u64) -> Result<()> {
        let (spec, off) = self.placement(i, t);
        let pv = self.parent_view(i);
        let fine = fine_spec(pv.spec, &spec)?;
        let layout = FaceLayout::interface(&fine);
        let geom = fine_geometry(self.coarse.obstacles(), &pv, &fine, &layout, t as f64);
        let (down, up) = rescales(pv.spec, spec.ratio);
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
            filled_now: true,
            fine_time: t as f64,
            check: CheckState::default(),
            restrict: None,
            down,
            up,
        };
        self.fill(i, &mut live, |_| true)?;
        let p = &mut self.patches[i];
        p.offset = off;
        p.live = Some(live);
        Ok(())
    }

    /// Moves a following patch to its placement at `t`: shift the data, fill
    /// the uncovered slab from the parent, rebuild layout and geometry.
    fn follow(&mut self, i: usize, t: u64) -> Result<()> {
        let (spec, off) = self.placement(i, t);
        let p = &self.patches[i];
        let by: [i64; 3] = std::array::from_fn(|a| off[a] - p.offset[a]);
        if by == [0; 3] {
            return Ok(());
        }
        let pv = self.parent_view(i);
        let fine = fine_spec(pv.spec, &spec).map_err(|e| {
            let what = match self.patches[i].parent {
                None => "the domain".to_string(),
                Some(q) => format!("its parent patch {q}"),
            };
            let k = self.patches[i].follow.expect("a moving patch follows an obstacle");
            invalid_patch(PatchField::Follow, k, format!("following the obstacle, would leave {what} at step {t}: {e}"))
                .for_patch(i)
        })?;
        let layout = FaceLayout::interface(&fine);
        let geom = fine_geometry(self.coarse.obstacles(), &pv, &fine, &layout, t as f64);
        let mut live = self.patches[i].live.take().expect("following patch is live");
        let b = self.backend();
        b.shift_patch(&mut live.grid, by.map(|v| v as i32))?;
        live.layout = layout;
        live.fine = fine;
        // Cells the obstacle left since the last substep's geometry (seen at
        // their shifted place) are refilled as in a substep; the uncovered
        // slab is filled from the parent below.
        let before = shifted_geometry(&live.geom, by);
        b.set_geometry(&mut live.grid, &geom)?;
        b.refill(&mut live.grid, &uncovered_cells(&before, &geom))?;
        live.geom = geom;
        for f in [&mut live.face_prev, &mut live.face_next, &mut live.face_tmp] {
            *f = b.create_face_buffer(&live.layout)?;
        }
        live.restrict = None;
        let dims = live.fine.dims.arr();
        // Node x now holds old node x + by: nodes whose source fell outside are new.
        let uncovered =
            move |c: [usize; 3]| (0..3).any(|a| c[a] as i64 + by[a] < 0 || c[a] as i64 + by[a] >= dims[a] as i64);
        self.fill(i, &mut live, uncovered)?;
        live.fresh = true;
        let p = &mut self.patches[i];
        p.offset = off;
        p.live = Some(live);
        Ok(())
    }

    /// One coarse step and, recursively, `n` substeps of every active patch
    /// per step of its parent: each parent step is followed by its
    /// children's substeps, driven through the three transforms from the
    /// parent, and (two-way) each child's restriction into the parent
    /// (see the module docs of [`crate::refine`]).
    pub fn step(&mut self) -> Result<()> {
        // On one of the pool's threads, as `Simulation::step`.
        self.coarse.backend().host_pool().run(|| self.step_here())
    }

    /// [`Self::step`] on the calling thread.
    fn step_here(&mut self) -> Result<()> {
        let t = self.coarse.time();
        let clock = Instant::now();
        self.coarse.prepare()?;
        // Parents come before their children, so a child starts, stops and
        // moves after its parent has.
        for i in 0..self.patches.len() {
            let active = self.patches[i].schedule.active_at(t);
            match (active, self.patches[i].live.is_some()) {
                (false, true) => self.patches[i].live = None,
                (true, false) => self.start(i, t)?,
                (true, true) if self.patches[i].follow.is_some() => self.follow(i, t)?,
                _ => {}
            }
        }
        self.times.lifecycle += clock.elapsed();
        let moving = self.coarse.obstacles().iter().any(Obstacle::is_moving);
        let Self { coarse, patches, times } = self;
        let top: Vec<usize> = (0..patches.len()).filter(|&i| patches[i].parent.is_none()).collect();
        let s0 = Instant::now();
        for &i in &top {
            let mode = patches[i].spec.mode;
            let level = now_level(t == 0);
            if let Some(live) = patches[i].live.as_mut() {
                prepare_faces(coarse.backend(), live, coarse.grid(), level, mode)?;
            }
        }
        times.spatial += s0.elapsed();
        let clock = Instant::now();
        coarse.advance()?;
        times.coarse += clock.elapsed();
        for &i in &top {
            let Some(mut live) = patches[i].live.take() else { continue };
            let res = (|| {
                let pv = ParentView { spec: coarse.spec(), geom: coarse.geometry() };
                let world = World { obstacles: coarse.obstacles(), moving, run: coarse.params() };
                substeps(coarse.backend(), &world, patches, times, i, &mut live, &pv, t as f64)?;
                if patches[i].spec.coupling == Coupling::TwoWay {
                    let c0 = Instant::now();
                    let (b, grid, spec, geom) = coarse.grid_parts_mut();
                    restrict_into(b, &patches[i].spec, &mut live, &ParentView { spec, geom }, grid, moving)?;
                    times.restrict += c0.elapsed();
                }
                Ok(())
            })();
            patches[i].live = Some(live);
            res?;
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

    /// The instability check on every grid now, the coarse grid first (a
    /// run's final state, whatever `check_every` is).
    pub fn check_all(&mut self) -> Result<()> {
        self.coarse.check()?;
        self.check_patches()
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

    /// Force on each obstacle from the last step, composite over the grids
    /// in coarse lattice units: every bounce-back link is counted on the
    /// finest active grid that owns its fluid node (a patch owns the cells of
    /// its nodes, `[origin - h/2, max_corner + h/2)`, less what its children
    /// own), and each grid's own momentum exchange is converted by
    /// [`force_to_coarse`].
    pub fn obstacle_forces(&self) -> Result<Vec<[f64; 3]>> {
        let n = self.coarse.obstacles().len();
        let b = self.backend();
        let mut total = vec![[0.0f64; 3]; n];
        let mut add = |f: Vec<[f64; 3]>, h: f64| {
            for (t, v) in total.iter_mut().zip(f) {
                let c = force_to_coarse(v, h);
                for a in 0..3 {
                    t[a] += c[a];
                }
            }
        };
        let cs = self.coarse.spec();
        add(b.obstacle_forces_excluding(self.coarse.grid(), n, &self.owned_boxes(None, cs))?, cs.spacing);
        for (i, p) in self.patches.iter().enumerate() {
            if let Some(l) = &p.live {
                add(b.obstacle_forces_excluding(&l.grid, n, &self.owned_boxes(Some(i), &l.fine))?, l.fine.spacing);
            }
        }
        Ok(total)
    }

    /// The boxes of `grid`'s cells owned by its active children.
    fn owned_boxes(&self, parent: Option<usize>, grid: &GridSpec) -> Vec<crate::backend::CellBox> {
        let d = grid.dims.arr();
        self.patches
            .iter()
            .filter(|p| p.parent == parent)
            .filter_map(|p| p.live.as_ref())
            .map(|l| {
                let lo_pos: [f64; 3] = std::array::from_fn(|a| l.fine.origin[a] - 0.5 * l.fine.spacing);
                let hi_pos: [f64; 3] =
                    std::array::from_fn(|a| l.fine.origin[a] + (l.fine.dims.arr()[a] as f64 - 0.5) * l.fine.spacing);
                let (lo, hi) = (super::to_lattice(grid, lo_pos), super::to_lattice(grid, hi_pos));
                let cell = |x: f64, a: usize| ((x - 1e-9).ceil().max(0.0) as u32).min(d[a] as u32);
                crate::backend::CellBox {
                    lo: std::array::from_fn(|a| cell(lo[a], a)),
                    hi: std::array::from_fn(|a| cell(hi[a], a)),
                }
            })
            .collect()
    }

    /// A sampler over the current fields, finest grid first.
    pub fn sampler(&self) -> Result<super::FieldSampler<'static, B::Real>> {
        let mut grids = Vec::new();
        let mut order: Vec<usize> = (0..self.patches.len()).collect();
        // Deepest first: the finest grid covering a point answers for it.
        order.sort_by_key(|&i| std::cmp::Reverse(self.patches[i].depth));
        for i in order {
            if let Some(l) = &self.patches[i].live {
                grids.push((l.fine.clone(), self.backend().macroscopic(&l.grid)?));
            }
        }
        grids.push((self.coarse.spec().clone(), self.coarse.fields()?));
        Ok(super::FieldSampler::new(grids))
    }
}

fn parent_view<'a, B: RefineBackend>(
    coarse: &'a Simulation<B>,
    patches: &'a [Patch<B>],
    parent: Option<usize>,
) -> ParentView<'a> {
    match parent {
        None => ParentView { spec: coarse.spec(), geom: coarse.geometry() },
        Some(p) => {
            let l = patches[p].live.as_ref().expect("a live patch has a live parent");
            ParentView { spec: &l.fine, geom: &l.geom }
        }
    }
}

/// A momentum-exchange force measured on a grid of spacing `h` (coarse
/// units: `1/n` for a patch of total ratio `n`, 1 for the coarse grid), in
/// coarse lattice units: `h^2 F` (mass `h^3` per cell over a step of `h`),
/// so `F_c = F_f / n^2`. The one conversion from fine to coarse force units:
/// [`Refined::obstacle_forces`] uses it for every grid, and a caller that
/// weighs a single grid's [`crate::backend::Backend::obstacle_forces`] should too.
pub fn force_to_coarse(force: [f64; 3], h: f64) -> [f64; 3] {
    force.map(|v| v * h * h)
}

/// A patch error from checking a patch against its parent patch `p`, saying so.
fn in_parent(e: LbmError, p: usize) -> LbmError {
    match e {
        LbmError::Patch { patch, field, value, reason } => {
            LbmError::Patch { patch, field, value, reason: format!("does not fit its parent patch {p}: {reason}") }
        }
        other => other,
    }
}
