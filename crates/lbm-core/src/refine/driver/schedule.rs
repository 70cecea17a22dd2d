//! The set-up rules of a patch that need no grid: its schedule, its nesting
//! depth and the obstacle it follows. [`super::Refined::add_nested`] applies
//! them; a scene file checker calls them too, so each rule has one home.

use super::MAX_DEPTH;
use crate::error::{PatchField, Result, invalid_patch};
use crate::geometry::Obstacle;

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
    pub(super) fn active_at(&self, t: u64) -> bool {
        t >= self.start && self.stop.is_none_or(|s| t < s)
    }

    /// Rejects a stop at or before the start.
    pub fn check(&self) -> Result<()> {
        if let Some(stop) = self.stop
            && stop <= self.start
        {
            return Err(invalid_patch(PatchField::Stop, stop, format!("must come after start = {}", self.start)));
        }
        Ok(())
    }

    /// Rejects a nested patch that starts before its parent (patch `index`
    /// with schedule `parent`) does.
    pub fn starts_within(&self, parent: &PatchSchedule, index: usize) -> Result<()> {
        if parent.start > self.start {
            return Err(invalid_patch(
                PatchField::Start,
                self.start,
                format!("a nested patch cannot start before its parent (patch {index} starts at {})", parent.start),
            ));
        }
        Ok(())
    }

    /// Rejects a nested patch that outlives its parent (patch `index` with
    /// schedule `parent`).
    pub fn ends_within(&self, parent: &PatchSchedule, index: usize) -> Result<()> {
        if let Some(ps) = parent.stop
            && self.stop.is_none_or(|s| s > ps)
        {
            return Err(invalid_patch(
                PatchField::Stop,
                self.stop.map_or("never".to_string(), |s| s.to_string()),
                format!("a nested patch cannot outlive its parent (patch {index} stops at {ps})"),
            ));
        }
        Ok(())
    }
}

/// Rejects nesting deeper than [`MAX_DEPTH`] (`depth` 1: a patch on the coarse grid).
pub fn check_depth(depth: usize) -> Result<()> {
    if depth > MAX_DEPTH {
        return Err(invalid_patch(
            PatchField::Parent,
            depth,
            format!("patches nest at most {MAX_DEPTH} deep; this one would be at depth {depth}"),
        ));
    }
    Ok(())
}

/// Rejects following obstacle `k` of `obstacles` if there is none, or if it
/// outruns the patch: a patch stays on the fine lattice, so it moves by
/// whole fine cells per fine step at most, and the obstacle may move at most
/// one coarse cell per coarse step along each axis.
pub fn check_follow(obstacles: &[Obstacle], k: usize) -> Result<()> {
    let o = obstacles.get(k).ok_or_else(|| invalid_patch(PatchField::Follow, k, "no obstacle with this index"))?;
    let vmax = o.max_axis_speed();
    if vmax > 1.0 {
        return Err(invalid_patch(
            PatchField::Follow,
            k,
            format!(
                "obstacle {k} moves {vmax} cells per step along an axis; a followed obstacle may move at most one \
                 coarse cell per coarse step"
            ),
        ));
    }
    Ok(())
}
