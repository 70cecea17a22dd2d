//! Every specialised copy of the equilibrium, Guo's source and the
//! collision in the CPU backend, tested directly against the references
//! (`backend::feq`, `backend::guo_source`, `reference::collide_cell`,
//! `reference::rescale_node`) on random `(rho, u, F)` and random
//! non-equilibrium parts, in f64 and f32, cell by cell.
//!
//! Tolerances: in f64 the copies differ from the reference only by the
//! order of about a hundred roundings of values <= 1 (2^-52 each), so
//! 1e-13; in f32 by the same count of 2^-24 roundings, the conformance
//! suite's one-step bound of 1e-6. The shifted equilibrium in f32 has ~10
//! roundings of values below w: 1e-6 w.

use super::d3q19::{self, Coeffs};
use super::kernel::{BGK, REG, TRT};
use super::stream_collide::collide_soa;
use crate::backend::{StepParams, feq, feq_shifted};
use crate::grid::Collision;
use crate::lattice::{D3Q19, Lattice};
use crate::real::Real;
use crate::reference::{collide_cell, rescale_node};
use crate::refine::{Rescale, rescale, shift_of};
use crate::test_rng::Rng;

/// One random cell: rho in 1 +- 5 %, |u_a| <= 0.1, |F_a| <= 1e-3 (or 0),
/// pre-collision populations f^eq + 2 % of w noise.
struct Case {
    f: Vec<f64>,
    force: [f64; 3],
}

fn cases(seed: u64, count: usize, with_force: bool) -> Vec<Case> {
    let mut r = Rng(seed);
    (0..count)
        .map(|_| {
            let rho = 1.0 + 0.05 * r.sym();
            let u = [0.1 * r.sym(), 0.1 * r.sym(), 0.1 * r.sym()];
            let force = if with_force { [1e-3 * r.sym(), 1e-3 * r.sym(), 1e-3 * r.sym()] } else { [0.0; 3] };
            let f = (0..19).map(|q| feq::<D3Q19, f64>(q, rho, u) + 0.02 * D3Q19::W[q] * r.sym()).collect();
            Case { f, force }
        })
        .collect()
}

const MODELS: [Collision; 4] =
    [Collision::Bgk, Collision::Trt { magic: 0.25 }, Collision::Trt { magic: 3.0 / 16.0 }, Collision::Regularized];

fn tol<R: Real>() -> f64 {
    if R::NAME == "f64" { 1e-13 } else { 1e-6 }
}

/// Largest |got - want| over everything compared, with a message.
fn check(what: &str, got: &[f64], want: &[f64], tol: f64) {
    let worst = got.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    println!("{what}: max |diff| {worst:.3e} over {} values, tolerance {tol:.0e}", got.len());
    assert!(worst <= tol, "{what}: {worst:e} > {tol:e}");
}

fn shifted_equilibrium<R: Real>() {
    let mut r = Rng(11);
    let mut worst = 0.0f64;
    for _ in 0..2000 {
        let rho = 1.0 + 0.05 * r.sym();
        let u = [0.1 * r.sym(), 0.1 * r.sym(), 0.1 * r.sym()];
        for q in 0..19 {
            let got = feq_shifted::<D3Q19, R>(q, R::from_f64(rho - 1.0), u.map(R::from_f64)).to_f64();
            // The inputs rounded to R, so both sides see the same (rho, u).
            let (rr, ur) = (1.0 + R::from_f64(rho - 1.0).to_f64(), u.map(|v| R::from_f64(v).to_f64()));
            let want = feq::<D3Q19, f64>(q, rr, ur) - D3Q19::W[q];
            worst = worst.max((got - want).abs() / D3Q19::W[q]);
        }
    }
    let t = if R::NAME == "f64" { 1e-14 } else { 1e-6 };
    println!("feq_shifted {}: max |diff| / w {worst:.3e}, tolerance {t:.0e}", R::NAME);
    assert!(worst <= t);
}

#[test]
fn shifted_equilibrium_matches_the_reference() {
    shifted_equilibrium::<f64>();
    shifted_equilibrium::<f32>();
}

/// The generic kernel (`collide_soa`, stored shifted) against `collide_cell`.
fn generic_kernel<R: Real>() {
    for c in MODELS {
        for with_force in [false, true] {
            let cs = cases(3, 37, with_force);
            for (omega, force) in [(1.0 / 0.55, cs[0].force), (1.2, cs[1].force), (0.6, cs[2].force)] {
                let m = cs.len();
                let mut data = vec![R::zero(); 19 * m];
                for (k, case) in cs.iter().enumerate() {
                    for q in 0..19 {
                        data[q * m + k] = R::from_f64(case.f[q] - D3Q19::W[q]);
                    }
                }
                let p = StepParams::new(R::from_f64(omega), force.map(R::from_f64));
                let mut got = vec![0.0; 19 * m];
                collide_soa::<D3Q19, R>(&c, &p, &data, m, 0..m, |k0, q, v| {
                    for (j, v) in v.iter().enumerate() {
                        got[(k0 + j) * 19 + q] = v.to_f64() + D3Q19::W[q];
                    }
                });
                let mut want = vec![];
                for k in 0..m {
                    // The reference sees the inputs rounded to R, as the kernel does.
                    let mut f: Vec<f64> = (0..19).map(|q| data[q * m + k].to_f64() + D3Q19::W[q]).collect();
                    collide_cell::<D3Q19>(&c, p.omega.to_f64(), p.force.map(R::to_f64), &mut f);
                    want.extend(f);
                }
                check(
                    &format!("generic kernel {} {c:?} omega {omega:.3} F {force:?}", R::NAME),
                    &got,
                    &want,
                    tol::<R>(),
                );
            }
        }
    }
}

#[test]
fn generic_kernel_matches_the_reference() {
    generic_kernel::<f64>();
    generic_kernel::<f32>();
}

/// The pair-folded D3Q19 fast path (BGK, TRT at two magic parameters, and
/// regularised BGK) against `collide_cell`.
fn fast_path<R: Real, const V: usize>() {
    for (c, with_force) in MODELS.into_iter().flat_map(|c| [(c, false), (c, true)]) {
        for (seed, omega) in [(5u64, 1.0 / 0.55), (6, 1.0), (7, 0.7)] {
            let cs = cases(seed, V, with_force);
            let f: [[R; V]; 19] =
                std::array::from_fn(|q| std::array::from_fn(|j| R::from_f64(cs[j].f[q] - D3Q19::W[q])));
            // A different force per lane: the kernel takes them lane by lane.
            let force: [[R; V]; 3] = std::array::from_fn(|a| std::array::from_fn(|j| R::from_f64(cs[j].force[a])));
            let om = R::from_f64(omega);
            let k = match c {
                Collision::Trt { .. } => Coeffs::trt(om, R::from_f64(c.omega_minus(om.to_f64()))),
                Collision::Regularized => Coeffs::regularized(om),
                Collision::Bgk => Coeffs::new(om),
            };
            let mut got = vec![0.0; 19 * V];
            let mut store = |q: usize, o: &[R; V]| {
                for j in 0..V {
                    got[j * 19 + q] = o[j].to_f64() + D3Q19::W[q];
                }
            };
            let (rho_dev, u) = match (with_force, c) {
                (true, Collision::Bgk) => d3q19::collide::<R, V, true, BGK>(&f, &force, &k, &mut store),
                (false, Collision::Bgk) => d3q19::collide::<R, V, false, BGK>(&f, &force, &k, &mut store),
                (true, Collision::Trt { .. }) => d3q19::collide::<R, V, true, TRT>(&f, &force, &k, &mut store),
                (false, Collision::Trt { .. }) => d3q19::collide::<R, V, false, TRT>(&f, &force, &k, &mut store),
                (true, Collision::Regularized) => d3q19::collide::<R, V, true, REG>(&f, &force, &k, &mut store),
                (false, Collision::Regularized) => d3q19::collide::<R, V, false, REG>(&f, &force, &k, &mut store),
            };
            // The moments it hands back (to the special operations): rho - 1
            // and Guo's u = (sum e f + F / 2) / rho.
            let (mut got_m, mut want_m) = (vec![], vec![]);
            for j in 0..V {
                let cell: Vec<f64> = (0..19).map(|q| f[q][j].to_f64() + D3Q19::W[q]).collect();
                let rho: f64 = cell.iter().sum();
                want_m.push(rho - 1.0);
                got_m.push(rho_dev[j].to_f64());
                for a in 0..3 {
                    let m: f64 = (0..19).map(|q| D3Q19::E[q][a] as f64 * cell[q]).sum();
                    want_m.push((m + 0.5 * force[a][j].to_f64()) / rho);
                    got_m.push(u[a][j].to_f64());
                }
            }
            check(
                &format!("fast path moments {} V={V} {c:?} force {with_force}", R::NAME),
                &got_m,
                &want_m,
                tol::<R>(),
            );
            let c_model = c;
            let mut want = vec![];
            for j in 0..V {
                let mut cell: Vec<f64> = (0..19).map(|q| f[q][j].to_f64() + D3Q19::W[q]).collect();
                let fj = [0, 1, 2].map(|a| force[a][j].to_f64());
                collide_cell::<D3Q19>(&c_model, om.to_f64(), fj, &mut cell);
                want.extend(cell);
            }
            let what = format!("fast path {} V={V} {c:?} omega {omega:.3} force {with_force}", R::NAME);
            check(&what, &got, &want, tol::<R>());
        }
    }
}

#[test]
fn fast_path_matches_the_reference() {
    fast_path::<f32, 16>();
    fast_path::<f64, 8>();
}

/// `refine::rescale` (the vectorised BGK form and the general TRT and
/// regularised form), on shifted and plain storage, against `rescale_node`.
fn rescaling<R: Real>() {
    for c in MODELS {
        for (n, tau_c) in [(2usize, 0.6), (4, 0.9)] {
            let cs = cases(9, 29, true);
            let m = cs.len();
            for (label, r) in [
                ("coarse to fine", Rescale::for_collision(&c, tau_c, n, cs[0].force)),
                ("fine to coarse", Rescale::fine_to_coarse(&c, tau_c, n, cs[1].force)),
            ] {
                for shifted in [false, true] {
                    let shift = shift_of::<D3Q19, R>(shifted);
                    let mut face = vec![R::zero(); 19 * m];
                    for (k, case) in cs.iter().enumerate() {
                        for q in 0..19 {
                            face[q * m + k] = R::from_f64(case.f[q]) - shift[q];
                        }
                    }
                    let want: Vec<f64> = (0..m)
                        .flat_map(|k| {
                            let mut f: Vec<f64> = (0..19).map(|q| (face[q * m + k] + shift[q]).to_f64()).collect();
                            rescale_node::<D3Q19>(&mut f, &r);
                            f
                        })
                        .collect();
                    rescale::<D3Q19, R>(&mut face, m, &r, &shift);
                    let got: Vec<f64> = (0..m)
                        .flat_map(|k| (0..19).map(move |q| (k, q)))
                        .map(|(k, q)| (face[q * m + k] + shift[q]).to_f64())
                        .collect();
                    let what = format!("rescale {} {c:?} n={n} {label} shifted={shifted}", R::NAME);
                    check(&what, &got, &want, tol::<R>());
                }
            }
        }
    }
}

#[test]
fn rescaling_matches_the_reference() {
    rescaling::<f64>();
    rescaling::<f32>();
}
