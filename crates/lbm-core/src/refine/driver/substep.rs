//! One coarse step's work below the coarse grid: the face buffers a patch
//! reads from its parent, its substeps (recursing into its children), and
//! the two-way restriction into the parent.

use super::{Live, ParentView, Patch, StageTimes};
use crate::backend::StepParams;
use crate::error::Result;
use crate::geometry::{Geometry, Obstacle};
use crate::grid::{CellKind, FaceBc, GridSpec};
use crate::refine::{Coupling, FaceLayout, InterpMode, PatchSpec, RefineBackend, Rescale, TimeLevel, fluid_stencil};
use crate::solver::{RunParams, uncovered_cells};
use std::time::Instant;

/// Where a parent grid keeps its state of now: the pull of its previous
/// buffer, unless that buffer holds no earlier step (`no_previous`: a grid at
/// step 0, or a patch filled in this step), then its stored state.
pub(super) fn now_level(no_previous: bool) -> TimeLevel {
    if no_previous { TimeLevel::Stored } else { TimeLevel::Previous }
}

/// Coarse-to-fine (eq. 4) and fine-to-coarse rescalings of a patch of ratio
/// `n` on a parent grid `parent` (its tau, uniform force and operator).
pub(super) fn rescales(parent: &GridSpec, n: usize) -> (Rescale, Rescale) {
    (
        Rescale::for_collision(&parent.collision, parent.tau, n, parent.force),
        Rescale::fine_to_coarse(&parent.collision, parent.tau, n, parent.force),
    )
}

/// The fine geometry at fine time `t` (coarse units): obstacles voxelised
/// at fine resolution, and interface nodes without a fluid parent
/// neighbour made solid.
pub(super) fn fine_geometry(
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
    // Links of cells just made solid are never read; drop them.
    let Geometry { kind, links, .. } = &mut g;
    links.retain(|l| !CellKind::from_u8(kind[l.cell as usize]).is_solid());
    g
}

/// Spatial interpolation (eq. 2) onto a patch's face buffers from its
/// parent, before the parent's step: the buffer at `T` (reused from the last
/// step's `T + 1` unless the patch is new or moved) and at `T + 1`.
pub(super) fn prepare_faces<B: RefineBackend>(
    b: &B,
    live: &mut Live<B>,
    parent: &B::Grid,
    now: TimeLevel,
    mode: InterpMode,
) -> Result<()> {
    if live.fresh {
        b.spatial_interp(parent, now, mode, &mut live.face_prev)?;
        live.fresh = false;
    } else {
        std::mem::swap(&mut live.face_prev, &mut live.face_next);
    }
    b.spatial_interp(parent, TimeLevel::Current, mode, &mut live.face_next)
}

/// What every grid's step reads besides its own state: the obstacles,
/// whether any moves, and the run parameters (the inlet ramp).
#[derive(Clone, Copy)]
pub(super) struct World<'a> {
    pub obstacles: &'a [Obstacle],
    pub moving: bool,
    pub run: &'a RunParams,
}

/// The `n` substeps of patch `i` that follow one step of its parent (which
/// has already run, with this patch's face buffers prepared from its state
/// before that step). Each substep: re-voxelise if obstacles move, prepare
/// the children's faces, temporal interpolation and rescaling, the patch's
/// own step, then the children's substeps and their restrictions.
pub(super) fn substeps<B: RefineBackend>(
    b: &B,
    world: &World<'_>,
    patches: &mut [Patch<B>],
    times: &mut StageTimes,
    i: usize,
    live: &mut Live<B>,
    parent: &ParentView<'_>,
    t0: f64,
) -> Result<()> {
    let World { obstacles, moving, run } = *world;
    let n = patches[i].spec.ratio;
    let depth = patches[i].depth;
    let children: Vec<usize> = (0..patches.len()).filter(|&c| patches[c].parent == Some(i)).collect();
    let span = step_span(patches, i);
    for k in 1..=n {
        let clock = Instant::now();
        if moving {
            let g = fine_geometry(obstacles, parent, &live.fine, &live.layout, live.fine_time);
            // Cells, a path's velocity at a waypoint, or interpolated walls'
            // distances (which move every step) changed.
            if g != live.geom {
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
        // The inlets (where the patch meets one) at the ramp's factor for
        // the substep's end, as the coarse grid's step.
        let params = StepParams::from_spec(&live.fine).with_inlet(run.inlet_factor(t0 + k as f64 * span / n as f64));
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
                substeps(b, world, patches, times, c, &mut cl, &pv, tk)?;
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
pub(super) fn restrict_into<B: RefineBackend>(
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
/// faces (up to a face it shares with the domain), plain fluid on the parent
/// (not solid, and not an inlet or outlet node, which keep their own
/// condition), and with a fluid fine stencil. A layout over the parent grid, for
/// [`RefineBackend::restrict`].
pub fn restrict_layout(parent: &GridSpec, parent_geom: &Geometry, fine: &GridSpec, fine_geom: &Geometry) -> FaceLayout {
    let lo = crate::refine::to_lattice(parent, fine.origin);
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
            && parent_geom.kind_at(parent.dims.idx(c[0], c[1], c[2])) == CellKind::Fluid
            && {
                let x: [f64; 3] = std::array::from_fn(|a| parent.origin[a] + parent.spacing * c[a] as f64);
                fluid_stencil(fine, fine_geom, x).is_some()
            }
    })
}

/// `g` with its cells moved as `shift_patch` moves the data: cell `x` takes
/// what cell `x + by` held; cells with no source are fluid.
pub(super) fn shifted_geometry(g: &Geometry, by: [i64; 3]) -> Geometry {
    let d = g.dims;
    let n = d.arr();
    let mut out = Geometry {
        dims: d,
        kind: vec![0; d.cells()],
        solid_id: vec![0; d.cells()],
        velocity: g.velocity.clone(),
        // The spin's axis moves with the cells.
        spin: g
            .spin
            .iter()
            .map(|s| crate::geometry::GridSpin { pivot: std::array::from_fn(|a| s.pivot[a] - by[a] as f64), ..*s })
            .collect(),
        links: vec![],
    };
    // Links move with their cells (a uniform shift keeps them sorted).
    out.links = g
        .links
        .iter()
        .filter_map(|l| {
            let x = d.coords(l.cell as usize);
            let t: [i64; 3] = std::array::from_fn(|a| x[a] as i64 - by[a]);
            (0..3).all(|a| t[a] >= 0 && t[a] < n[a] as i64).then(|| crate::geometry::WallLink {
                cell: d.idx(t[0] as usize, t[1] as usize, t[2] as usize) as u32,
                ..*l
            })
        })
        .collect();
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
