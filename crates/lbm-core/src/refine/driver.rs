//! The refinement driver: a coarse [`Simulation`] plus patches that start,
//! stop and follow obstacles, nested to any depth, one-way (the paper) or
//! two-way coupled, stepped by recursive sub-cycling. Written once against
//! [`RefineBackend`], so the CPU and GPU backends share it.

use super::{
    Coupling, FaceLayout, PatchSpec, RefineBackend, Rescale, TimeLevel, check_overlap, fine_spec, fluid_stencil,
};
use crate::backend::{Diagnostics, MacroFields, StepParams};
use crate::error::{GridId, Result, invalid};
use crate::geometry::{Geometry, Obstacle};
use crate::grid::{CellKind, FaceBc, GridSpec};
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

/// What a live patch carries from one coarse step to the next (see
/// [`Refined::save`]).
#[derive(Clone, Debug, PartialEq)]
pub struct LiveState<R> {
    /// Its geometry.
    pub geom: Geometry,
    /// Its grid as the backend stores it.
    pub grid: crate::backend::GridState<R>,
    /// The face buffers at `T` and `T + 1`, as stored.
    pub faces: [Vec<R>; 2],
    /// The face buffer at `T` must be recomputed (just started or moved).
    pub fresh: bool,
    /// Both population buffers hold the state of now.
    pub filled_now: bool,
    /// Fine time, coarse units.
    pub fine_time: f64,
    /// The instability check's memory.
    pub check: CheckState,
}

/// What a [`Refined`] driver carries from one coarse step to the next: the
/// coarse simulation's state and, per patch, its offset and (if live) its
/// [`LiveState`]. The set-up itself (specs, schedules, obstacles) is not
/// in it: [`Refined::restore`] needs a driver built the same way.
#[derive(Clone, Debug, PartialEq)]
pub struct RefinedState<R> {
    /// The coarse grid.
    pub coarse: crate::solver::SimState<R>,
    /// Per patch: fine cells moved from its spec's origin, and its state if live.
    pub patches: Vec<([i64; 3], Option<LiveState<R>>)>,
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
    /// while the parent does, and not overlap its siblings.
    pub fn add_nested(
        &mut self,
        parent: Option<PatchId>,
        spec: PatchSpec,
        follow: Option<usize>,
        schedule: PatchSchedule,
    ) -> Result<PatchId> {
        let depth = match parent {
            None => 1,
            Some(PatchId(p)) => {
                let pp = self.patches.get(p).ok_or_else(|| {
                    invalid("patch.parent", p, "no patch with this index (a parent comes before its children)")
                })?;
                if pp.schedule.start > schedule.start {
                    return Err(invalid(
                        "patch.start",
                        schedule.start,
                        format!(
                            "a nested patch cannot start before its parent (patch {p} starts at {})",
                            pp.schedule.start
                        ),
                    ));
                }
                if let Some(ps) = pp.schedule.stop
                    && schedule.stop.is_none_or(|s| s > ps)
                {
                    return Err(invalid(
                        "patch.stop",
                        schedule.stop.map_or("never".to_string(), |s| s.to_string()),
                        format!("a nested patch cannot outlive its parent (patch {p} stops at {ps})"),
                    ));
                }
                pp.depth + 1
            }
        };
        if depth > MAX_DEPTH {
            return Err(invalid("patch.parent", depth, format!("patches nest at most {MAX_DEPTH} deep")));
        }
        let parent_spec = self.initial_spec_of(parent.map(|p| p.0))?;
        fine_spec(&parent_spec, &spec).map_err(|e| match parent {
            Some(PatchId(p)) => {
                invalid("patch", format!("nested in patch {p}"), format!("does not fit its parent: {e}"))
            }
            None => e,
        })?;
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

    /// Where the patch sits at coarse time `t`, and its fine-cell offset.
    fn placement(&self, i: usize, t: u64) -> (PatchSpec, [i64; 3]) {
        let p = &self.patches[i];
        let Some(k) = p.follow else { return (p.spec, [0; 3]) };
        let o = &self.coarse.obstacles()[k];
        let n = self.total_ratio(PatchId(i)) as f64;
        let off: [i64; 3] = std::array::from_fn(|a| (o.offset_at(t as f64)[a] * n).round() as i64);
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
            invalid("patch", format!("{i} following obstacle"), format!("would leave {what} at step {t}: {e}"))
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
                substeps(coarse.backend(), coarse.obstacles(), moving, patches, times, i, &mut live, &pv, t as f64)?;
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

    /// Everything the next coarse step depends on, for a checkpoint: a
    /// driver built with the same set-up and given it by
    /// [`Refined::restore`] continues bit for bit. (The two-way restriction
    /// buffers and the interpolation stencils are rebuilt: they are
    /// overwritten or derived before they are read.)
    pub fn save(&self) -> Result<RefinedState<B::Real>> {
        let b = self.backend();
        let mut patches = Vec::with_capacity(self.patches.len());
        for p in &self.patches {
            let live = match &p.live {
                None => None,
                Some(l) => Some(LiveState {
                    geom: l.geom.clone(),
                    grid: b.save_state(&l.grid)?,
                    faces: [b.save_face(&l.face_prev)?, b.save_face(&l.face_next)?],
                    fresh: l.fresh,
                    filled_now: l.filled_now,
                    fine_time: l.fine_time,
                    check: l.check,
                }),
            };
            patches.push((p.offset, live));
        }
        Ok(RefinedState { coarse: self.coarse.save()?, patches })
    }

    /// Continues from `s`, saved by a driver built with the same coarse
    /// simulation and patches (added in the same order): the patches live
    /// there are rebuilt at their saved placement with their saved state.
    pub fn restore(&mut self, s: &RefinedState<B::Real>) -> Result<()> {
        if s.patches.len() != self.patches.len() {
            return Err(invalid(
                "checkpoint",
                format!("{} patches", s.patches.len()),
                format!("the scene has {}", self.patches.len()),
            ));
        }
        self.coarse.restore(&s.coarse)?;
        for (i, (offset, live)) in s.patches.iter().enumerate() {
            self.patches[i].offset = *offset;
            self.patches[i].live = None;
            let Some(ls) = live else { continue };
            if self.patches[i].parent.is_some_and(|p| self.patches[p].live.is_none()) {
                return Err(invalid("checkpoint", format!("patch {i}"), "live without its parent"));
            }
            // The placement the saved offset gives, as `placement` makes it.
            let mut spec = self.patches[i].spec;
            let n = self.total_ratio(PatchId(i)) as f64;
            for a in 0..3 {
                spec.origin[a] += offset[a] as f64 / n;
            }
            let pv = self.parent_view(i);
            let fine = fine_spec(pv.spec, &spec)?;
            let (down, up) = rescales(pv.spec, self.patches[i].spec.ratio);
            let layout = FaceLayout::interface(&fine);
            if ls.geom.dims != fine.dims {
                return Err(invalid("checkpoint", format!("patch {i} geometry"), "does not match the patch's grid"));
            }
            let b = self.backend();
            let mut grid = b.create_grid(&fine, &ls.geom)?;
            b.load_state(&mut grid, &ls.grid)?;
            let mut face_prev = b.create_face_buffer(&layout)?;
            let mut face_next = b.create_face_buffer(&layout)?;
            b.load_face(&mut face_prev, &ls.faces[0])?;
            b.load_face(&mut face_next, &ls.faces[1])?;
            let live = Live {
                grid,
                face_prev,
                face_next,
                face_tmp: b.create_face_buffer(&layout)?,
                fine,
                geom: ls.geom.clone(),
                layout,
                fresh: ls.fresh,
                filled_now: ls.filled_now,
                fine_time: ls.fine_time,
                check: ls.check,
                restrict: None,
                down,
                up,
            };
            self.patches[i].live = Some(live);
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
    /// own), and a grid of spacing `h` contributes `h^2` times its own
    /// momentum exchange (mass `h^3` per cell over a step of `h`).
    pub fn obstacle_forces(&self) -> Result<Vec<[f64; 3]>> {
        let n = self.coarse.obstacles().len();
        let b = self.backend();
        let mut total = vec![[0.0f64; 3]; n];
        let mut add = |f: Vec<[f64; 3]>, h: f64| {
            for (t, v) in total.iter_mut().zip(f) {
                for a in 0..3 {
                    t[a] += v[a] * h * h;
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
    pub fn sampler(&self) -> Result<super::FieldSampler> {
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

/// Where a parent grid keeps its state of now: the pull of its previous
/// buffer, unless that buffer holds no earlier step (`no_previous`: a grid at
/// step 0, or a patch filled in this step), then its stored state.
fn now_level(no_previous: bool) -> TimeLevel {
    if no_previous { TimeLevel::Stored } else { TimeLevel::Previous }
}

/// Coarse-to-fine (eq. 4) and fine-to-coarse rescalings of a patch of ratio
/// `n` on a parent grid `parent` (its tau, uniform force and operator).
fn rescales(parent: &GridSpec, n: usize) -> (Rescale, Rescale) {
    (
        Rescale::for_collision(&parent.collision, parent.tau, n, parent.force),
        Rescale::fine_to_coarse(&parent.collision, parent.tau, n, parent.force),
    )
}

/// The fine geometry at fine time `t` (coarse units): obstacles voxelised
/// at fine resolution, and interface nodes without a fluid parent
/// neighbour made solid.
fn fine_geometry(
    obstacles: &[Obstacle],
    parent: &ParentView<'_>,
    fine: &GridSpec,
    layout: &FaceLayout,
    t: f64,
) -> Geometry {
    let mut g = Geometry::voxelise(fine, obstacles, t);
    for (k, &c) in layout.cells.iter().enumerate() {
        if !g.kind_at(c as usize).is_solid() && fluid_stencil(parent.spec, parent.geom, layout.positions[k]).is_none() {
            g.kind[c as usize] = CellKind::Wall as u8;
        }
    }
    g
}

/// Spatial interpolation (eq. 2) onto a patch's face buffers from its
/// parent, before the parent's step: the buffer at `T` (reused from the last
/// step's `T + 1` unless the patch is new or moved) and at `T + 1`.
fn prepare_faces<B: RefineBackend>(
    b: &B,
    live: &mut Live<B>,
    parent: &B::Grid,
    now: TimeLevel,
    mode: super::InterpMode,
) -> Result<()> {
    if live.fresh {
        b.spatial_interp(parent, now, mode, &mut live.face_prev)?;
        live.fresh = false;
    } else {
        std::mem::swap(&mut live.face_prev, &mut live.face_next);
    }
    b.spatial_interp(parent, TimeLevel::Current, mode, &mut live.face_next)
}

/// The `n` substeps of patch `i` that follow one step of its parent (which
/// has already run, with this patch's face buffers prepared from its state
/// before that step). Each substep: re-voxelise if obstacles move, prepare
/// the children's faces, temporal interpolation and rescaling, the patch's
/// own step, then the children's substeps and their restrictions.
fn substeps<B: RefineBackend>(
    b: &B,
    obstacles: &[Obstacle],
    moving: bool,
    patches: &mut [Patch<B>],
    times: &mut StageTimes,
    i: usize,
    live: &mut Live<B>,
    parent: &ParentView<'_>,
    t0: f64,
) -> Result<()> {
    let n = patches[i].spec.ratio;
    let depth = patches[i].depth;
    let children: Vec<usize> = (0..patches.len()).filter(|&c| patches[c].parent == Some(i)).collect();
    let params = StepParams::from_spec(&live.fine);
    let span = step_span(patches, i);
    for k in 1..=n {
        let clock = Instant::now();
        if moving {
            let g = fine_geometry(obstacles, parent, &live.fine, &live.layout, live.fine_time);
            if g.kind != live.geom.kind || g.velocity != live.geom.velocity {
                b.set_geometry(&mut live.grid, &g)?;
                b.refill(&mut live.grid, &uncovered_cells(&live.geom, &g))?;
                live.geom = g;
            }
        }
        times.lifecycle += clock.elapsed();
        let s0 = Instant::now();
        for &c in &children {
            let mode = patches[c].spec.mode;
            let now = now_level(live.filled_now);
            if let Some(cl) = patches[c].live.as_mut() {
                prepare_faces(b, cl, &live.grid, now, mode)?;
            }
        }
        times.spatial += s0.elapsed();
        let c1 = Instant::now();
        // (2) temporal interpolation at T + k/n, (3) rescaling, then the fine step.
        b.temporal_interp(&live.face_prev, &live.face_next, k as f64 / n as f64, &mut live.face_tmp)?;
        b.rescale(&mut live.face_tmp, &live.down)?;
        let c2 = Instant::now();
        b.stream_collide_patch(&mut live.grid, &live.face_tmp, &params)?;
        live.filled_now = false;
        times.temporal_rescale += c2 - c1;
        let fine = c2.elapsed();
        times.fine += fine;
        times.fine_levels[depth - 1] += fine;
        let tk = t0 + (k - 1) as f64 * span / n as f64;
        live.fine_time = t0 + k as f64 * span / n as f64;
        for &c in &children {
            let Some(mut cl) = patches[c].live.take() else { continue };
            let res = (|| {
                let pv = ParentView { spec: &live.fine, geom: &live.geom };
                substeps(b, obstacles, moving, patches, times, c, &mut cl, &pv, tk)?;
                if patches[c].spec.coupling == Coupling::TwoWay {
                    let r0 = Instant::now();
                    restrict_into(b, &patches[c].spec, &mut cl, &pv, &mut live.grid, moving)?;
                    times.restrict += r0.elapsed();
                }
                Ok(())
            })();
            patches[c].live = Some(cl);
            res?;
        }
    }
    Ok(())
}

/// Duration of one step of patch `i`'s parent, in coarse steps.
fn step_span<B: RefineBackend>(patches: &[Patch<B>], i: usize) -> f64 {
    match patches[i].parent {
        None => 1.0,
        Some(p) => step_span(patches, p) / patches[p].spec.ratio as f64,
    }
}

/// Two-way coupling: the parent nodes inside the patch, one parent cell in
/// from each of its interface faces (all the way to a face the patch shares
/// with the domain), that are fluid on the parent and have a fluid fine
/// stencil, take their state from the fine solution
/// ([`RefineBackend::restrict`]). The node list is built once, and checked
/// again every step while obstacles move.
fn restrict_into<B: RefineBackend>(
    b: &B,
    setup: &PatchSpec,
    live: &mut Live<B>,
    parent: &ParentView<'_>,
    parent_grid: &mut B::Grid,
    moving: bool,
) -> Result<()> {
    if live.restrict.is_none() || moving {
        // While obstacles move the nodes may change; the buffer (and the
        // stencils it holds) is only remade when they did.
        let layout = restrict_layout(parent.spec, parent.geom, &live.fine, &live.geom);
        if live.restrict.as_ref().is_none_or(|(old, _)| *old != layout) {
            let buffer = b.create_face_buffer(&layout)?;
            live.restrict = Some((layout, buffer));
        }
    }
    let (_, target) = live.restrict.as_mut().expect("built above");
    let p = StepParams::from_spec(parent.spec);
    b.restrict(&live.grid, setup.restrict_mode(), &live.up, parent_grid, target, &p)
}

/// The parent nodes a patch restricts into under two-way coupling: inside
/// the patch's box, at least one parent cell in from each of its interface
/// faces (up to a face it shares with the domain), fluid on the parent, and
/// with a fluid fine stencil. A layout over the parent grid, for
/// [`RefineBackend::restrict`].
pub fn restrict_layout(parent: &GridSpec, parent_geom: &Geometry, fine: &GridSpec, fine_geom: &Geometry) -> FaceLayout {
    let lo = super::to_lattice(parent, fine.origin);
    let d = fine.dims.arr();
    let n = parent.spacing / fine.spacing;
    let eps = 1e-9;
    let nc = parent.dims.arr();
    // Per axis, the parent index range [first, last] of the restricted box.
    let range: [(i64, i64); 3] = std::array::from_fn(|a| {
        let hi = lo[a] + (d[a] as f64 - 1.0) / n;
        let margin = |f: usize| if fine.boundaries.faces[f] == FaceBc::Interface { 1.0 } else { 0.0 };
        let first = ((lo[a] + margin(2 * a) - eps).ceil() as i64).max(0);
        let last = ((hi - margin(2 * a + 1) + eps).floor() as i64).min(nc[a] as i64 - 1);
        (first, last)
    });
    FaceLayout::from_cells(parent, |c| {
        (0..3).all(|a| (c[a] as i64) >= range[a].0 && (c[a] as i64) <= range[a].1)
            && !parent_geom.kind_at(parent.dims.idx(c[0], c[1], c[2])).is_solid()
            && {
                let x: [f64; 3] = std::array::from_fn(|a| parent.origin[a] + parent.spacing * c[a] as f64);
                fluid_stencil(fine, fine_geom, x).is_some()
            }
    })
}

/// `g` with its cells moved as `shift_patch` moves the data: cell `x` takes
/// what cell `x + by` held; cells with no source are fluid.
fn shifted_geometry(g: &Geometry, by: [i64; 3]) -> Geometry {
    let d = g.dims;
    let n = d.arr();
    let mut out =
        Geometry { dims: d, kind: vec![0; d.cells()], solid_id: vec![0; d.cells()], velocity: g.velocity.clone() };
    for c in 0..d.cells() {
        let x = d.coords(c);
        let s: [i64; 3] = std::array::from_fn(|a| x[a] as i64 + by[a]);
        if (0..3).all(|a| s[a] >= 0 && s[a] < n[a] as i64) {
            let src = d.idx(s[0] as usize, s[1] as usize, s[2] as usize);
            out.kind[c] = g.kind[src];
            out.solid_id[c] = g.solid_id[src];
        }
    }
    out
}
