//! The fine-to-coarse restriction of the wgpu backend reads a patch where it
//! is now: `shift_patch` moves the grid's origin with its data, and face
//! buffers that hold stencils on the patch recompute them even when no
//! `set_geometry` follows
//! (the CPU-vs-GPU agreement itself is in the workspace's
//! tests/conformance_refine.rs). Without an adapter these tests print why
//! and pass, unless `LBM_REQUIRE_GPU=1`, where they fail.

use lbm_core::backend::equilibrium_populations;
use lbm_core::prelude::*;
use lbm_core::refine::{FaceLayout, InterpMode, PatchSpec, RefineBackend, Rescale, fine_spec};
use lbm_gpu::{GpuBackend, GpuGrid};

use crate::common;
use common::gpu;

const TAU: f64 = 0.7;

fn coarse_spec() -> GridSpec {
    GridSpec::new(Dims::new(12, 10, 8), TAU, Boundaries::closed())
}

fn patch() -> PatchSpec {
    PatchSpec::new([2.5, 2.5, 2.0], Dims::new(13, 11, 9), 2)
}

/// A coarse grid at rest.
fn coarse(b: &GpuBackend) -> GpuGrid {
    let cs = coarse_spec();
    b.create_grid(&cs, &Geometry::from_faces(&cs)).unwrap()
}

/// The patch grid holding an equilibrium whose velocity varies along x, so
/// that moving the patch changes what a restriction reads.
fn fine(b: &GpuBackend) -> (GridSpec, GpuGrid) {
    let fs = fine_spec(&coarse_spec(), &patch()).unwrap();
    let d = fs.dims;
    let mut rho = vec![0.0f32; d.cells()];
    let mut u = vec![[0.0f32; 3]; d.cells()];
    for z in 0..d.nz {
        for y in 0..d.ny {
            for x in 0..d.nx {
                let c = d.idx(x, y, z);
                rho[c] = 1.0 + 0.001 * x as f32;
                u[c] = [0.002 * x as f32, 0.001 * (y as f32 - 5.0), 0.0005 * z as f32];
            }
        }
    }
    let mut g = b.create_grid(&fs, &Geometry::from_faces(&fs)).unwrap();
    b.upload_populations(&mut g, &equilibrium_populations::<D3Q19, f32>(&rho, &u)).unwrap();
    (fs, g)
}

#[test]
fn restriction_follows_a_moved_patch_without_a_new_geometry() {
    let Some(b) = gpu() else { return };
    let cs = coarse_spec();
    let p = patch();
    let hi = p.max_corner();
    let layout =
        FaceLayout::from_cells(&cs, |c| (0..3).all(|a| c[a] as f64 >= p.origin[a] + 1.0 && c[a] as f64 <= hi[a] - 1.0));
    assert!(!layout.is_empty());
    let r = Rescale::fine_to_coarse(&cs.collision, TAU, p.ratio, cs.force);
    let params = StepParams::from_spec(&cs);
    let (fs, mut f) = fine(b);
    for mode in [InterpMode::Moments, InterpMode::FilteredMoments] {
        // `kept` holds the stencils of the patch before the move.
        let mut kept = b.create_face_buffer(&layout).unwrap();
        let mut c0 = coarse(b);
        b.restrict(&f, mode, &r, &mut c0, &mut kept, &params).unwrap();
        let before_move = b.download_populations(&c0).unwrap();

        let origin = f.spec().origin;
        b.shift_patch(&mut f, [1, 0, 0]).unwrap();
        assert_eq!(f.spec().origin, [origin[0] + fs.spacing, origin[1], origin[2]], "the origin moves with the data");

        let mut c1 = coarse(b);
        b.restrict(&f, mode, &r, &mut c1, &mut kept, &params).unwrap();
        let mut fresh = b.create_face_buffer(&layout).unwrap();
        let mut c2 = coarse(b);
        b.restrict(&f, mode, &r, &mut c2, &mut fresh, &params).unwrap();
        let (got, want) = (b.download_populations(&c1).unwrap(), b.download_populations(&c2).unwrap());
        assert!(got == want, "{mode:?}: a face buffer made before the move must not keep its old stencils");
        // Data and origin moved together: the state sits where it did in the
        // domain, and the target's stencils stay clear of the uncovered
        // (stale) layer, so the restriction is the one before the move up
        // to the weights' round-off. Stale stencils would read the data one
        // fine cell off, where the velocity differs by 2e-3.
        let d = got.iter().zip(&before_move).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        println!("{mode:?}: restricted after the move vs before: max abs diff {d:.3e} (tolerance 1e-6)");
        assert!(d <= 1e-6, "{mode:?}: the restriction must read the patch where it is");
        // Back to where it was for the next mode.
        b.shift_patch(&mut f, [-1, 0, 0]).unwrap();
        b.upload_populations(&mut f, &b.download_populations(&fine(b).1).unwrap()).unwrap();
    }
}
