//! Properties of the collision, the equilibrium and the streaming, over
//! random states (proptest). Tolerances are a few ulps of the sums involved.

use crate::common;

use common::{collide_once, moments};

use lbm::core::prelude::*;
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn collision_conserves_mass_and_momentum(
        f in prop::collection::vec(0.01f64..0.2, 19),
        omega in 0.1f64..1.99,
    ) {
        let g = collide_once::<D3Q19>(&f, 1.0 / omega, [0.0; 3], Collision::Bgk);
        let (m0, j0) = moments::<D3Q19>(&f);
        let (m1, j1) = moments::<D3Q19>(&g);
        let err = (m1 - m0).abs().max((0..3).map(|a| (j1[a] - j0[a]).abs()).fold(0.0, f64::max));
        println!("D3Q19 omega {omega:.3}: |d mass|, |d momentum| max = {err:.2e}");
        prop_assert!(err < 1e-14, "conservation error {err:e}");
    }

    #[test]
    fn guo_force_adds_exactly_f_momentum(
        f in prop::collection::vec(0.01f64..0.2, 9),
        omega in 0.1f64..1.99,
        fx in -1e-3f64..1e-3, fy in -1e-3f64..1e-3,
    ) {
        let g = collide_once::<D2Q9>(&f, 1.0 / omega, [fx, fy, 0.0], Collision::Bgk);
        let (m0, j0) = moments::<D2Q9>(&f);
        let (m1, j1) = moments::<D2Q9>(&g);
        // Post-collision momentum = pre-collision momentum + F (Guo scheme).
        let err = (m1 - m0).abs().max((j1[0] - j0[0] - fx).abs()).max((j1[1] - j0[1] - fy).abs());
        prop_assert!(err < 1e-14, "forced conservation error {err:e}");
    }

    #[test]
    fn equilibrium_has_its_moments(
        rho in 0.5f64..2.0,
        ux in -0.3f64..0.3, uy in -0.3f64..0.3, uz in -0.3f64..0.3,
    ) {
        let u = [ux, uy, uz];
        let f: Vec<f64> = (0..19).map(|q| feq::<D3Q19, f64>(q, rho, u)).collect();
        let (m, j) = moments::<D3Q19>(&f);
        let mut err = (m - rho).abs();
        for a in 0..3 {
            err = err.max((j[a] - rho * u[a]).abs());
            for b in 0..3 {
                let p: f64 = (0..19).map(|q| (D3Q19::E[q][a] * D3Q19::E[q][b]) as f64 * f[q]).sum();
                let want = rho * (u[a] * u[b] + if a == b { 1.0 / 3.0 } else { 0.0 });
                err = err.max((p - want).abs());
            }
        }
        prop_assert!(err < 1e-14, "moment error {err:e}");
    }

    #[test]
    fn streaming_then_reverse_streaming_is_identity(
        seed in any::<u64>(),
    ) {
        let spec = GridSpec::new(Dims::new(7, 5, 3), 1.0, Boundaries::periodic());
        let n = spec.dims.cells();
        let b = CpuBackend::<D3Q19, f64>::new();
        let mut g = b.create_grid(&spec, &Geometry::from_faces(&spec)).unwrap();
        let mut s = seed | 1;
        let f0: Vec<f64> = (0..19 * n).map(|_| { s ^= s << 13; s ^= s >> 7; s ^= s << 17; (s % 1000) as f64 / 1000.0 }).collect();
        let swap = |f: &[f64]| -> Vec<f64> {
            let mut o = vec![0.0; f.len()];
            for q in 0..19 { o[D3Q19::OPP[q] * n..][..n].copy_from_slice(&f[q * n..][..n]); }
            o
        };
        let pure = StepParams::new(0.0, [0.0; 3]);
        b.upload_populations(&mut g, &f0).unwrap();
        b.stream_collide(&mut g, &pure).unwrap();
        let moved = b.download_populations(&g).unwrap();
        prop_assert!(moved != f0, "streaming moved nothing");
        b.upload_populations(&mut g, &swap(&moved)).unwrap();
        b.stream_collide(&mut g, &pure).unwrap();
        let back = swap(&b.download_populations(&g).unwrap());
        // Exact permutation; the only round-off is the backend's shift by w_i on
        // each of the four transfers (a few ulps of 1).
        let err = back.iter().zip(&f0).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        prop_assert!(err <= 8.0 * f64::EPSILON, "round trip error {err:e}");
    }
}
