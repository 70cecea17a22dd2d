//! The `[[patches]]` of a scene file: each patch checked against its parent
//! grid with lbm-core's refinement rules (`fine_spec`, the schedule, depth
//! and follow checks), their refusals mapped to the keys the user wrote;
//! siblings checked for overlap.

use lbm_core::error::{LbmError, PatchField};
use lbm_core::geometry::Obstacle;
use lbm_core::grid::{Dims, GridSpec};
use lbm_core::refine::{Coupling, PatchSchedule, PatchSpec, check_depth, check_follow, check_overlap, fine_spec};

use crate::{MAX_RATIO, PatchDef, PatchPlan, Problem, SceneFile, problem, reason_of};

/// A patch that passed its own checks: its plan and its fine grid at the
/// initial placement (the parent grid of its children).
type CheckedPatch = (PatchPlan, GridSpec);

impl SceneFile {
    /// The `[[patches]]`: every patch checked against its parent grid (the
    /// coarse grid, or the fine grid of the patch named by `parent`), its
    /// schedule against its parent's, and siblings (same parent) against
    /// overlap. Problems go to `p`; the plans come back in file order (all
    /// of them when `p` stays empty).
    pub(crate) fn check_patches(
        &self,
        coarse: &GridSpec,
        obstacles: &[Obstacle],
        p: &mut Vec<Problem>,
    ) -> Vec<PatchPlan> {
        let mut done: Vec<Option<CheckedPatch>> = Vec::with_capacity(self.patches.len());
        for (i, pd) in self.patches.iter().enumerate() {
            let checked = self.check_patch(i, pd, coarse, obstacles, &done, p);
            done.push(checked);
        }
        // Overlap among siblings only: a nested patch lies inside its parent by design.
        let mut groups: Vec<Option<usize>> = done.iter().flatten().map(|(q, _)| q.parent).collect();
        groups.sort();
        groups.dedup();
        for g in groups {
            let members: Vec<(usize, PatchSpec)> = done
                .iter()
                .enumerate()
                .filter_map(|(i, d)| d.as_ref().filter(|(q, _)| q.parent == g).map(|(q, _)| (i, q.spec)))
                .collect();
            let within = match g {
                None => "on the coarse grid".to_string(),
                Some(k) => format!("inside patches[{k}]"),
            };
            for a in 0..members.len() {
                for b in a + 1..members.len() {
                    if check_overlap(&[members[a].1, members[b].1]).is_err() {
                        p.push(problem(
                            "patches",
                            format!("{} patches {within}", members.len()),
                            format!(
                                "the boxes of patches[{}] and patches[{}] overlap (patches with the same parent must not)",
                                members[a].0, members[b].0
                            ),
                        ));
                    }
                }
            }
        }
        done.into_iter().flatten().map(|(q, _)| q).collect()
    }

    /// One patch: placement, parent, coupling, schedule. `done` holds the
    /// earlier patches (`None` for one with a problem, already reported).
    /// The refinement rules are lbm-core's; a refusal is mapped to the key
    /// and value of this patch ([`patch_problem`]).
    fn check_patch(
        &self,
        i: usize,
        pd: &PatchDef,
        coarse: &GridSpec,
        obstacles: &[Obstacle],
        done: &[Option<CheckedPatch>],
        p: &mut Vec<Problem>,
    ) -> Option<CheckedPatch> {
        let key = format!("patches[{i}]");
        // Problems that leave the placement usable are collected in `p` and
        // the check goes on; `bad` says whether any was found.
        let mut bad = false;
        let coupling = match pd.coupling() {
            Ok(c) => c,
            Err(reason) => {
                p.push(problem(
                    format!("{key}.coupling"),
                    format!("{:?}", pd.coupling.as_deref().unwrap_or("")),
                    reason,
                ));
                bad = true;
                Coupling::TwoWay
            }
        };
        if pd.filter && coupling == Coupling::OneWay {
            p.push(problem(
                format!("{key}.filter"),
                true,
                "the filter acts on the fine-to-coarse restriction, which only a two-way patch has (coupling = \"two-way\")",
            ));
            bad = true;
        }
        // A scene-level bound (lbm-core takes any ratio >= 2, checked below):
        // it keeps the substeps, the render spacing and `ratio * size` sane.
        if pd.ratio > MAX_RATIO {
            p.push(problem(
                format!("{key}.ratio"),
                pd.ratio,
                format!(
                    "above {MAX_RATIO}: the patch takes `ratio` substeps per step of its parent and its tau is \
                     ratio (tau - 1/2) + 1/2; nest patches for finer spacings"
                ),
            ));
            return None;
        }
        // The parent grid: the coarse grid, or an earlier patch's fine grid.
        // The order of the file is the scene's: lbm-core only sees the patches
        // added before this one, so these three are checked here.
        let (parent_grid, parent_plan) = match pd.parent {
            None => (coarse.clone(), None),
            Some(k) if k == i => {
                p.push(problem(format!("{key}.parent"), k, "a patch cannot be its own parent"));
                return None;
            }
            Some(k) if k >= self.patches.len() => {
                p.push(problem(
                    format!("{key}.parent"),
                    k,
                    format!("no patch with this index (the scene has {} patches)", self.patches.len()),
                ));
                return None;
            }
            Some(k) if k > i => {
                p.push(problem(
                    format!("{key}.parent"),
                    k,
                    format!("must name an earlier patch (an index below {i}): a parent comes before its children"),
                ));
                return None;
            }
            // The parent has a problem of its own, reported there.
            Some(k) => match &done[k] {
                Some((plan, grid)) => (grid.clone(), Some((k, plan))),
                None => return None,
            },
        };
        let depth = 1 + parent_plan.map_or(0, |(k, _)| depth_of(done, k));
        let inside = parent_plan.map_or(String::new(), |(k, _)| format!(" inside patches[{k}]"));
        // What the user wrote, for the messages of lbm-core's refusals.
        let written = |origin: Option<[f64; 3]>| Written { pd, origin, inside: &inside };
        if let Err(e) = check_depth(depth) {
            p.push(patch_problem(&key, &written(None), &e));
            return None;
        }
        let n = pd.ratio as f64;
        let origin = match (&pd.origin, pd.follow, pd.offset) {
            (Some(o), None, None) => *o,
            (None, Some(k), off) => {
                // No such obstacle, or one too fast for a patch to follow.
                if let Err(e) = check_follow(obstacles, k) {
                    p.push(patch_problem(&key, &written(None), &e));
                    bad = true;
                }
                let ob = obstacles.get(k)?;
                // Centre the box on the obstacle (plus offset), snapped to
                // the patch's lattice: the parent's origin plus a multiple
                // of the fine spacing (parent spacing / n).
                let c = ob.shape.center();
                let off = off.unwrap_or([0.0; 3]);
                let (po, h) = (parent_grid.origin, parent_grid.spacing);
                std::array::from_fn(|a| {
                    let half = (pd.dims[a] as f64 - 1.0) / (2.0 * n);
                    // In parent cells from the parent's node 0.
                    let rel = (c[a] + off[a] - po[a]) / h - half;
                    po[a] + (rel * n).round() / n * h
                })
            }
            (Some(_), Some(_), _) => {
                p.push(problem(key, "origin and follow", "give an explicit origin or follow an obstacle, not both"));
                return None;
            }
            (Some(_), None, Some(_)) => {
                p.push(problem(format!("{key}.offset"), "set", "offset applies to a patch that follows an obstacle"));
                return None;
            }
            (None, None, _) => {
                p.push(problem(key, "(no placement)", "needs origin = [x, y, z] or follow = <obstacle index>"));
                return None;
            }
        };
        // One-way is the paper's scheme (trilinear populations); two-way
        // interpolates moments tri-quadratically (docs/numerics.md).
        let dims = Dims::new(pd.dims[0], pd.dims[1], pd.dims[2]);
        let mut spec = match coupling {
            Coupling::OneWay => PatchSpec::paper(origin, dims, pd.ratio),
            Coupling::TwoWay => PatchSpec::new(origin, dims, pd.ratio).with_filter(pd.filter),
        };
        match pd.interpolation() {
            Ok(Some(mode)) => spec = spec.with_mode(mode),
            Ok(None) => {}
            Err(reason) => {
                p.push(problem(
                    format!("{key}.interpolation"),
                    format!("{:?}", pd.interpolation.as_deref().unwrap_or("")),
                    reason,
                ));
                return None;
            }
        }
        let grid = match fine_spec(&parent_grid, &spec) {
            Ok(g) => g,
            Err(e) => {
                p.push(patch_problem(&key, &written(Some(origin)), &e));
                return None;
            }
        };
        let schedule = PatchSchedule { start: pd.start, stop: pd.stop };
        if let Err(e) = schedule.check() {
            p.push(patch_problem(&key, &written(Some(origin)), &e));
            return None;
        }
        if let Some((k, pp)) = parent_plan {
            for r in [schedule.starts_within(&pp.schedule, k), schedule.ends_within(&pp.schedule, k)] {
                if let Err(e) = r {
                    p.push(patch_problem(&key, &written(Some(origin)), &e));
                    bad = true;
                }
            }
        }
        let smoke_resolution = pd.smoke_resolution.unwrap_or(1);
        if let Some(s) = pd.smoke_resolution
            && let Err(reason) = check_smoke_resolution(s, self.smoke.is_some())
        {
            p.push(problem(format!("{key}.smoke_resolution"), s, reason));
            bad = true;
        }
        let plan = PatchPlan { spec, follow: pd.follow, schedule, parent: pd.parent, smoke_resolution };
        (!bad).then_some((plan, grid))
    }
}

/// Why a smoke resolution factor `s` is refused, if it is (`smoke`: the
/// scene has a smoke section).
pub(crate) fn check_smoke_resolution(s: usize, smoke: bool) -> Result<(), String> {
    let max = lbm_core::smoke::MAX_SMOKE_RESOLUTION;
    if !(1..=max).contains(&s) {
        return Err(format!("must be a whole number from 1 to {max} (density nodes per lattice node per axis)"));
    }
    if !smoke {
        return Err("sets the smoke's resolution, but the scene has no [smoke] section".into());
    }
    Ok(())
}

/// Nesting depth of checked patch `k` (1 on the coarse grid).
fn depth_of(done: &[Option<CheckedPatch>], k: usize) -> usize {
    match done[k].as_ref().and_then(|(q, _)| q.parent) {
        None => 1,
        Some(j) => 1 + depth_of(done, j),
    }
}

/// A patch as the user wrote it, for the value of a problem: its entry, the
/// origin it resolves to (given, or from the followed obstacle; `None`
/// before it is known) and ` inside patches[k]` for a nested patch.
struct Written<'a> {
    pd: &'a PatchDef,
    origin: Option<[f64; 3]>,
    inside: &'a str,
}

/// A refusal by lbm-core's refinement rules ([`LbmError::Patch`], naming the
/// parameter) as a problem with the key the user wrote under `key`
/// (`patches[i].ratio`, ...) and the value written there. The reason is
/// lbm-core's; it counts patches by index, as the file does.
fn patch_problem(key: &str, w: &Written<'_>, e: &LbmError) -> Problem {
    let LbmError::Patch { field, reason, .. } = e else {
        return problem(key, "", reason_of(e));
    };
    let pd = w.pd;
    let origin = w.origin.map_or_else(|| "(unknown)".to_string(), |o| format!("{o:?}"));
    let value = match field {
        PatchField::Ratio => pd.ratio.to_string(),
        PatchField::Origin => format!("{origin}{}", w.inside),
        PatchField::Dims => format!("{:?}", pd.dims),
        PatchField::Placement => format!("origin {origin}, dims {:?}{}", pd.dims, w.inside),
        PatchField::Parent => pd.parent.map_or_else(|| "(none)".to_string(), |k| k.to_string()),
        PatchField::Start => pd.start.to_string(),
        PatchField::Stop => pd.stop.map_or_else(|| "(never)".to_string(), |s| s.to_string()),
        PatchField::Follow => pd.follow.map_or_else(|| "(none)".to_string(), |k| k.to_string()),
    };
    let key = match field {
        PatchField::Placement => key.to_string(),
        other => format!("{key}.{}", other.name()),
    };
    problem(key, value, reason.clone())
}
