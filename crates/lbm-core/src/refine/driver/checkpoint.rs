//! Checkpoints of the refinement driver: what it carries from one coarse
//! step to the next ([`RefinedState`]), saved and restored bit for bit.

use super::{Live, Refined, rescales};
use crate::error::{Result, invalid};
use crate::geometry::Geometry;
use crate::refine::{FaceLayout, PatchId, RefineBackend, fine_spec};
use crate::solver::CheckState;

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

impl<B: RefineBackend> Refined<B> {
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
}
