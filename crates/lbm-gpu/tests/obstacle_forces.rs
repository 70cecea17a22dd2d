//! `obstacle_forces_excluding` of the wgpu backend against the CPU backend
//! (f32): links whose fluid cell lies in an excluded box are left out, and
//! the gauge form drops the rest state's part. Without an adapter these
//! tests print why and pass, unless `LBM_REQUIRE_GPU=1`, where they fail.

use lbm_core::backend::CellBox;
use lbm_core::prelude::*;

use crate::common;
use common::gpu;

/// SplitMix64 in [-1, 1): the same seeded state on both backends.
fn random_state(n: usize, mut seed: u64) -> Vec<f32> {
    let mut next = || {
        seed = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = seed;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    };
    let mut f = vec![0.0f32; 19 * n];
    for c in 0..n {
        let rho = 1.0 + 0.02 * next();
        let u = [0.03 * next(), 0.03 * next(), 0.03 * next()];
        for q in 0..19 {
            f[q * n + c] = (feq::<D3Q19, f64>(q, rho, u) + 0.01 * D3Q19::W[q] * next()) as f32;
        }
    }
    f
}

#[test]
fn excluding_boxes_and_gauge_match_the_cpu() {
    let Some(b) = gpu() else { return };
    let cpu = CpuBackend::<D3Q19, f32>::new();
    let spec = GridSpec::new(Dims::new(18, 12, 10), 0.7, Boundaries::closed());
    let obstacles = vec![
        Obstacle::fixed(Shape::Sphere { center: [5.0, 6.0, 4.5], radius: 2.4 }),
        Obstacle::moving(Shape::Sphere { center: [12.5, 5.5, 5.0], radius: 2.0 }, [0.02, 0.01, -0.01]),
    ];
    let geom = Geometry::voxelise(&spec, &obstacles, 0.0);
    let f0 = random_state(spec.dims.cells(), 7);
    let (mut g, mut r) = (b.create_grid(&spec, &geom).unwrap(), cpu.create_grid(&spec, &geom).unwrap());
    b.upload_populations(&mut g, &f0).unwrap();
    cpu.upload_populations(&mut r, &f0).unwrap();
    let p = StepParams::from_spec(&spec);
    b.stream_collide(&mut g, &p).unwrap();
    cpu.stream_collide(&mut r, &p).unwrap();
    // No box; a box over half of the first sphere; two boxes, one of them
    // over the whole second sphere and one past the grid's end.
    let cases: [&[CellBox]; 3] = [
        &[],
        &[CellBox { lo: [0, 0, 0], hi: [5, 12, 10] }],
        &[CellBox { lo: [3, 3, 2], hi: [7, 9, 6] }, CellBox { lo: [9, 2, 2], hi: [40, 40, 40] }],
    ];
    for ex in cases {
        let got = b.obstacle_forces_excluding(&g, 2, ex).unwrap();
        let want = cpu.obstacle_forces_excluding(&r, 2, ex).unwrap();
        for k in 0..2 {
            for a in 0..3 {
                // The deviations are summed in f32 on both (different orders)
                // over at most a few hundred links of |dP| < 0.2.
                let d = (got[k][a] - want[k][a]).abs();
                println!(
                    "{} boxes, obstacle {k} [{a}]: gpu {:.6e} cpu {:.6e} diff {d:.2e} (tolerance 1e-6)",
                    ex.len(),
                    got[k][a],
                    want[k][a]
                );
                assert!(d <= 1e-6, "{ex:?}: obstacle {k} component {a}");
            }
        }
    }
    // The second box set leaves out every link of obstacle 2.
    assert_eq!(b.obstacle_forces_excluding(&g, 2, cases[2]).unwrap()[1], [0.0; 3]);
    // Over a closed surface the gauge form is the plain force up to round-off.
    let (plain, gauge) = (b.obstacle_forces(&g, 2).unwrap(), b.obstacle_forces_excluding(&g, 2, &[]).unwrap());
    for k in 0..2 {
        for a in 0..3 {
            assert!((plain[k][a] - gauge[k][a]).abs() <= 1e-6, "obstacle {k} [{a}]: {plain:?} vs {gauge:?}");
        }
    }
    assert!(b.obstacle_forces_excluding(&g, 0, cases[1]).unwrap().is_empty());
}
