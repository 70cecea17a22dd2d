//! The three coupling transforms, each alone (paper eq. 1, 2, 4), and the
//! commutation of space and time interpolation, over random states, ratios
//! 2-4 and patch positions (proptest). Written against `RefineBackend`.

use crate::common;

use lbm::core::prelude::*;
use lbm::core::refine::{
    FaceLayout, InterpMode, PatchSpec, RefineBackend, Rescale, TimeLevel, fine_spec, rescale, rescale_factor, tau_fine,
};
use proptest::prelude::*;

type B = CpuBackend<D3Q19, f64>;

fn coarse_spec() -> GridSpec {
    GridSpec::new(
        Dims::new(13, 11, 9),
        0.7,
        Boundaries::closed().with(Face::XMin, FaceBc::Outflow).with(Face::XMax, FaceBc::Outflow),
    )
}

/// A patch of `k` fine cells per axis with origin `o` (in fine cells) and its interface layout.
fn patch(n: usize, o: [i64; 3], k: usize) -> (PatchSpec, GridSpec, FaceLayout) {
    let p = PatchSpec::new(o.map(|v| v as f64 / n as f64), Dims::new(k, k, k), n);
    let fine = fine_spec(&coarse_spec(), &p).unwrap();
    let layout = FaceLayout::interface(&fine);
    (p, fine, layout)
}

use common::unit_rng as rng;

fn coarse_with(f: &[f64]) -> (B, <B as Backend>::Grid) {
    let b = B::new();
    let spec = coarse_spec();
    let mut g = b.create_grid(&spec, &Geometry::from_faces(&spec)).unwrap();
    b.upload_populations(&mut g, f).unwrap();
    (b, g)
}

fn max_abs(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn temporal_interpolation_is_exact_for_linear_in_time(seed in any::<u64>(), n in 2usize..=4) {
        let (_, _, layout) = patch(n, [2 * n as i64, 2 * n as i64, 2 * n as i64], 2 * n + 1);
        let m = layout.len() * 19;
        let mut r = rng(seed);
        let a: Vec<f64> = (0..m).map(|_| r()).collect();
        let slope: Vec<f64> = (0..m).map(|_| r() - 0.5).collect();
        let b_: Vec<f64> = a.iter().zip(&slope).map(|(x, s)| x + s).collect();
        let be = B::new();
        let (mut fa, mut fb, mut fo) = (be.create_face_buffer(&layout).unwrap(), be.create_face_buffer(&layout).unwrap(), be.create_face_buffer(&layout).unwrap());
        be.upload_face(&mut fa, &a).unwrap();
        be.upload_face(&mut fb, &b_).unwrap();
        let mut worst: f64 = 0.0;
        for k in 0..=n {
            let w = k as f64 / n as f64;
            be.temporal_interp(&fa, &fb, w, &mut fo).unwrap();
            let want: Vec<f64> = a.iter().zip(&slope).map(|(x, s)| x + w * s).collect();
            worst = worst.max(max_abs(&be.download_face(&fo).unwrap(), &want));
        }
        println!("temporal, n = {n}: max error {worst:.2e} (tolerance 1e-14: f64 round-off)");
        prop_assert!(worst < 1e-14);
    }

    #[test]
    fn spatial_interpolation_is_exact_for_linear_fields_and_coincident_nodes(
        seed in any::<u64>(), n in 2usize..=4, ox in 1i64..4, oy in 1i64..3, oz in 1i64..3,
    ) {
        // Origin at (ox, oy, oz) coarse cells plus a random fine offset, inside by a cell.
        let mut r = rng(seed);
        let o = [ox * n as i64 + (r() * n as f64) as i64, oy * n as i64, oz * n as i64];
        let (_, fine, layout) = patch(n, o, 2 * n + 1);
        let spec = coarse_spec();
        let nc = spec.dims.cells();
        let a: Vec<f64> = (0..19).map(|_| 0.02 + 0.05 * r()).collect();
        let g: Vec<[f64; 3]> = (0..19).map(|_| [1e-3 * (r() - 0.5), 1e-3 * (r() - 0.5), 1e-3 * (r() - 0.5)]).collect();
        let lin = |q: usize, p: [f64; 3]| a[q] + (0..3).map(|d| g[q][d] * p[d]).sum::<f64>();
        // Stored (post-collision) state linear in x; its pull is linear too: f_q(x - e_q).
        let mut f = vec![0.0; 19 * nc];
        for c in 0..nc {
            let x = spec.dims.coords(c).map(|v| v as f64);
            for q in 0..19 { f[q * nc + c] = lin(q, x); }
        }
        let (b, grid) = coarse_with(&f);
        for mode in [InterpMode::Populations] {
            let mut face = b.create_face_buffer(&layout).unwrap();
            b.spatial_interp(&grid, TimeLevel::Current, mode, &mut face).unwrap();
            let got = b.download_face(&face).unwrap();
            let m = layout.len();
            let mut worst: f64 = 0.0;
            for (k, p) in layout.positions.iter().enumerate() {
                for q in 0..19 {
                    let e = D3Q19::E[q];
                    let want = lin(q, [p[0] - e[0] as f64, p[1] - e[1] as f64, p[2] - e[2] as f64]);
                    worst = worst.max((got[q * m + k] - want).abs());
                }
            }
            println!("spatial linear field, n = {n}, origin {o:?}: max error {worst:.2e} (tolerance 1e-14)");
            prop_assert!(worst < 1e-14);
        }
        // Random (non-linear) state: fine nodes on coarse nodes reproduce them exactly.
        let f: Vec<f64> = (0..19 * nc).map(|_| 0.01 + 0.1 * r()).collect();
        let (b, grid) = coarse_with(&f);
        let mut face = b.create_face_buffer(&layout).unwrap();
        b.spatial_interp(&grid, TimeLevel::Current, InterpMode::Populations, &mut face).unwrap();
        let got = b.download_face(&face).unwrap();
        let m = layout.len();
        let mut worst: f64 = 0.0;
        let mut hits = 0;
        for (k, p) in layout.positions.iter().enumerate() {
            if p.iter().all(|v| (v - v.round()).abs() < 1e-12) {
                hits += 1;
                let c = p.map(|v| v.round() as i64);
                for q in 0..19 {
                    let e = D3Q19::E[q];
                    let s = spec.dims.idx((c[0] - e[0] as i64) as usize, (c[1] - e[1] as i64) as usize, (c[2] - e[2] as i64) as usize);
                    worst = worst.max((got[q * m + k] - f[q * nc + s]).abs());
                }
            }
        }
        println!("coincident nodes: {hits}, max error {worst:.2e} (tolerance 1e-15: a weight of exactly 1)");
        prop_assert!(hits > 0 && worst < 1e-15);
        let _ = fine;
    }

    #[test]
    fn rescaling_keeps_equilibrium_and_scales_non_equilibrium(
        seed in any::<u64>(), n in 2usize..=4, tau_c in 0.51f64..2.0,
    ) {
        let mut r = rng(seed);
        let m = 7;
        let zero = vec![0.0; 19];
        let factor = rescale_factor(tau_c, n);
        prop_assert!((factor - tau_fine(tau_c, n) / (n as f64 * tau_c)).abs() < 1e-15);
        // Equilibrium populations at random rho, u.
        let mut eq = vec![0.0; 19 * m];
        let mut neq = vec![0.0; 19 * m];
        for k in 0..m {
            let rho = 0.9 + 0.2 * r();
            let u = [0.1 * (r() - 0.5), 0.1 * (r() - 0.5), 0.1 * (r() - 0.5)];
            // A non-equilibrium part with no mass or momentum: project a random vector.
            let mut d: Vec<f64> = (0..19).map(|_| 1e-3 * (r() - 0.5)).collect();
            for _ in 0..2 {
                let s: f64 = d.iter().sum::<f64>() / 19.0;
                d.iter_mut().for_each(|v| *v -= s);
                for a in 0..3 {
                    let num: f64 = (0..19).map(|q| D3Q19::E[q][a] as f64 * d[q]).sum();
                    let den: f64 = (0..19).map(|q| (D3Q19::E[q][a] * D3Q19::E[q][a]) as f64).sum();
                    for q in 0..19 { d[q] -= num / den * D3Q19::E[q][a] as f64; }
                }
            }
            for q in 0..19 {
                eq[q * m + k] = feq::<D3Q19, f64>(q, rho, u);
                neq[q * m + k] = d[q];
            }
        }
        let mut e = eq.clone();
        rescale::<D3Q19, f64>(&mut e, m, &Rescale::factor(factor), &zero);
        let e_err = max_abs(&e, &eq);
        let mut f: Vec<f64> = eq.iter().zip(&neq).map(|(a, b)| a + b).collect();
        rescale::<D3Q19, f64>(&mut f, m, &Rescale::factor(factor), &zero);
        let want: Vec<f64> = eq.iter().zip(&neq).map(|(a, b)| a + factor * b).collect();
        let s_err = max_abs(&f, &want);
        rescale::<D3Q19, f64>(&mut f, m, &Rescale::factor(1.0 / factor), &zero);
        let back: Vec<f64> = eq.iter().zip(&neq).map(|(a, b)| a + b).collect();
        let r_err = max_abs(&f, &back);
        // The same through the backend (shifted storage).
        let layout = patch(n, [2 * n as i64; 3], 3).2;
        let lm = layout.len();
        let be = B::new();
        let mut face = be.create_face_buffer(&layout).unwrap();
        let mut host = vec![0.0; 19 * lm];
        for q in 0..19 { for k in 0..lm { host[q * lm + k] = eq[q * m + k % m] + neq[q * m + k % m]; } }
        be.upload_face(&mut face, &host).unwrap();
        be.rescale(&mut face, &Rescale::factor(factor)).unwrap();
        let dev = be.download_face(&face).unwrap();
        let mut b_err: f64 = 0.0;
        for q in 0..19 { for k in 0..lm { b_err = b_err.max((dev[q * lm + k] - want[q * m + k % m]).abs()); } }
        println!("rescale n = {n}, tau_c = {tau_c:.3}, factor {factor:.4}: equilibrium {e_err:.1e}, scaling {s_err:.1e}, round trip {r_err:.1e}, backend {b_err:.1e} (tolerance 1e-15)");
        prop_assert!(e_err < 1e-15 && s_err < 1e-15 && r_err < 1e-15 && b_err < 1e-15);
    }

    #[test]
    fn space_then_time_equals_time_then_space(seed in any::<u64>(), n in 2usize..=4, k in 1usize..4) {
        let spec = coarse_spec();
        let nc = spec.dims.cells();
        let mut r = rng(seed);
        let p: Vec<f64> = (0..19 * nc).map(|_| 0.01 + 0.1 * r()).collect();
        let q: Vec<f64> = (0..19 * nc).map(|_| 0.01 + 0.1 * r()).collect();
        let w = (k.min(n)) as f64 / n as f64;
        let mix: Vec<f64> = p.iter().zip(&q).map(|(a, b)| (1.0 - w) * a + w * b).collect();
        let layout = patch(n, [n as i64 + 1, n as i64, n as i64], 3 * n).2;
        let mut faces = Vec::new();
        for f in [&p, &q, &mix] {
            let (b, g) = coarse_with(f);
            let mut face = b.create_face_buffer(&layout).unwrap();
            b.spatial_interp(&g, TimeLevel::Current, InterpMode::Populations, &mut face).unwrap();
            faces.push(face);
        }
        let b = B::new();
        let mut st = b.create_face_buffer(&layout).unwrap();
        b.temporal_interp(&faces[0], &faces[1], w, &mut st).unwrap();
        let err = max_abs(&b.download_face(&st).unwrap(), &b.download_face(&faces[2]).unwrap());
        println!("space-then-time vs time-then-space, n = {n}, w = {w:.3}: max diff {err:.2e} (tolerance 1e-15)");
        prop_assert!(err < 1e-15);
    }
}

#[test]
fn moment_interpolation_reproduces_a_linear_velocity_field_exactly() {
    // Stored state chosen so that its pull (the pre-collision state) is the
    // equilibrium of a linear shear u_x = s y: f*_q(x) = f^eq_q(u(x + e_q)).
    // Raw equilibrium populations are quadratic in u, so the paper's mode
    // interpolates them with an O(s^2 h^2) error; the moment mode rebuilds
    // f^eq(rho, u) from exactly interpolated rho, u and a zero f_neq.
    let spec = GridSpec::new(
        Dims::new(12, 12, 8),
        0.7,
        Boundaries::periodic().with(Face::YMin, FaceBc::Outflow).with(Face::YMax, FaceBc::Outflow),
    );
    let b = B::new();
    let mut g = b.create_grid(&spec, &Geometry::from_faces(&spec)).unwrap();
    let s = 0.02;
    let nc = spec.dims.cells();
    let ux = |y: f64| [s * (y - 6.0), 0.0, 0.0];
    let mut f = vec![0.0; 19 * nc];
    for c in 0..nc {
        let y = spec.dims.coords(c)[1] as f64;
        for q in 0..19 {
            f[q * nc + c] = feq::<D3Q19, f64>(q, 1.0, ux(y + D3Q19::E[q][1] as f64));
        }
    }
    b.upload_populations(&mut g, &f).unwrap();
    let p = PatchSpec::new([3.25, 3.25, 2.0], Dims::new(9, 9, 9), 4);
    let fine = fine_spec(&spec, &p).unwrap();
    let layout = FaceLayout::interface(&fine);
    let mut errs = Vec::new();
    for mode in [InterpMode::Populations, InterpMode::Moments] {
        let mut face = b.create_face_buffer(&layout).unwrap();
        b.spatial_interp(&g, TimeLevel::Current, mode, &mut face).unwrap();
        let got = b.download_face(&face).unwrap();
        let m = layout.len();
        let mut worst: f64 = 0.0;
        for (k, pos) in layout.positions.iter().enumerate() {
            for q in 0..19 {
                worst = worst.max((got[q * m + k] - feq::<D3Q19, f64>(q, 1.0, ux(pos[1]))).abs());
            }
        }
        println!("{mode:?}: max |f - f^eq(u exact)| on the interface = {worst:.3e}");
        errs.push(worst);
    }
    // Populations: linear interpolation of A y^2 between nodes one apart errs
    // by A/4 at the midpoint. The largest curvature is the rest direction's,
    // -1.5 w_0 s^2 y^2 with w_0 = 1/3, so A = s^2/2 and the error is s^2/8,
    // reached at the fine nodes half-way between coarse nodes.
    let want = s * s / 8.0;
    assert!((errs[0] / want - 1.0).abs() < 1e-6, "paper mode error {} vs s^2/8 = {want}", errs[0]);
    assert!(errs[1] < 1e-15, "moment mode not exact: {}", errs[1]);
}

#[test]
fn rescaling_for_trt_and_regularised() {
    // Equilibrium populations pass unchanged through every operator's
    // rescaling, and all keep mass and momentum (with a force, the fine
    // momentum is the Guo value rho u - F_f / 2, F_f = F/n). (TRT at the
    // coarse grid's Lambda_BGK is not BGK on the patch: Lambda is kept, so
    // tau-_f = 1/2 + (tau_c - 1/2)/n differs from tau+_f.)
    let mut r = rng(7);
    let m = 5;
    let zero = vec![0.0; 19];
    let (tau, n, force) = (0.8, 2usize, [2e-4, -1e-4, 5e-5]);
    let mut state = vec![0.0; 19 * m];
    let mut eq = vec![0.0; 19 * m];
    for k in 0..m {
        let u = [0.05 * (r() - 0.5), 0.05 * (r() - 0.5), 0.05 * (r() - 0.5)];
        for q in 0..19 {
            eq[q * m + k] = feq::<D3Q19, f64>(q, 1.0, u);
            state[q * m + k] = eq[q * m + k] + 1e-4 * (r() - 0.5);
        }
    }
    let moments = |f: &[f64], k: usize| {
        let rho: f64 = (0..19).map(|q| f[q * m + k]).sum();
        let j: [f64; 3] = std::array::from_fn(|a| (0..19).map(|q| D3Q19::E[q][a] as f64 * f[q * m + k]).sum());
        (rho, j)
    };
    let models = [
        Collision::Bgk,
        Collision::Trt { magic: 0.25 },
        Collision::Trt { magic: (tau - 0.5) * (tau - 0.5) },
        Collision::Regularized,
    ];
    for c in models {
        let mut e = eq.clone();
        rescale::<D3Q19, f64>(&mut e, m, &Rescale::for_collision(&c, tau, n, [0.0; 3]), &zero);
        let e_err = max_abs(&e, &eq);
        let mut f = state.clone();
        rescale::<D3Q19, f64>(&mut f, m, &Rescale::for_collision(&c, tau, n, force), &zero);
        let mut c_err: f64 = 0.0;
        for k in 0..m {
            let (r0, j0) = moments(&state, k);
            let (r1, j1) = moments(&f, k);
            c_err = c_err.max((r1 - r0).abs());
            for a in 0..3 {
                // j0 = rho u - F/2 on the coarse grid; the fine grid needs rho u - F/(2n).
                c_err = c_err.max((j1[a] - (j0[a] + 0.5 * force[a] - 0.5 * force[a] / n as f64)).abs());
            }
        }
        println!("{c:?}: equilibrium changed by {e_err:.1e}, mass/momentum error {c_err:.1e} (tolerance 1e-15)");
        assert!(e_err < 1e-15 && c_err < 1e-15);
    }
}
