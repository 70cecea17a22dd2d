//! TRT and regularised BGK beside BGK: the invariants, the viscosity, TRT's
//! exact Poiseuille walls at Lambda = 3/16, and a stiff case where BGK fails
//! and the regularised operator stays bounded. CPU backend (the GPU backend
//! is held to it by `tests/conformance.rs`).

use crate::common;

use common::{collide_once, moments};
use lbm::core::prelude::*;
use proptest::prelude::*;
use std::f64::consts::PI;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn trt_and_regularised_conserve_mass_and_add_f_momentum(
        f in prop::collection::vec(0.01f64..0.2, 19),
        tau in 0.51f64..2.0, magic in 0.01f64..1.0,
        fx in -1e-3f64..1e-3, fz in -1e-3f64..1e-3,
    ) {
        for c in [Collision::Trt { magic }, Collision::Regularized] {
            let g = collide_once::<D3Q19>(&f, tau, [fx, 0.0, fz], c);
            let (m0, j0) = moments::<D3Q19>(&f);
            let (m1, j1) = moments::<D3Q19>(&g);
            let err = (m1 - m0).abs().max((j1[0] - j0[0] - fx).abs()).max((j1[1] - j0[1]).abs()).max((j1[2] - j0[2] - fz).abs());
            prop_assert!(err < 1e-14, "{}: conservation error {err:e}", c.name());
        }
    }

    #[test]
    fn trt_with_lambda_of_bgk_is_bgk(f in prop::collection::vec(0.01f64..0.2, 19), tau in 0.51f64..2.0) {
        // omega- = omega+ exactly when Lambda = (tau - 1/2)^2.
        let a = collide_once::<D3Q19>(&f, tau, [2e-4, -1e-4, 0.0], Collision::Bgk);
        let b = collide_once::<D3Q19>(&f, tau, [2e-4, -1e-4, 0.0], Collision::Trt { magic: (tau - 0.5) * (tau - 0.5) });
        let err = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        prop_assert!(err < 1e-14, "TRT(Lambda_BGK) vs BGK {err:e}");
    }
}

#[test]
fn shear_wave_decays_at_nu_for_every_operator() {
    let (n, tau, u0) = (32usize, 0.7, 0.01);
    let nu = GridSpec::viscosity_from_tau(tau);
    let k = 2.0 * PI / n as f64;
    for c in
        [Collision::Bgk, Collision::Trt { magic: 0.25 }, Collision::Trt { magic: 3.0 / 16.0 }, Collision::Regularized]
    {
        let spec = GridSpec::new(Dims::new(4, n, 4), tau, Boundaries::periodic()).with_collision(c);
        let mut s = Simulation::new(CpuBackend::<D3Q19, f64>::new(), spec, vec![], RunParams::default()).unwrap();
        s.set_equilibrium(|[_, y, _]| (1.0, [u0 * (k * y as f64).sin(), 0.0, 0.0])).unwrap();
        let amp = |s: &Simulation<CpuBackend<D3Q19, f64>>| {
            let m = s.fields().unwrap();
            (0..n).map(|y| m.u[4 * y][0] * (k * y as f64).sin()).sum::<f64>()
        };
        s.run(100).unwrap();
        let a1 = amp(&s);
        s.run(500).unwrap();
        let a2 = amp(&s);
        let rate = (a1 / a2).ln() / 500.0;
        let rel = (rate / (nu * k * k) - 1.0).abs();
        println!("{:?}: decay rate {rate:.6e} vs nu k^2 {:.6e}, rel {rel:.2e} (tolerance 1 %)", c, nu * k * k);
        assert!(rel < 0.01);
    }
}

fn poiseuille_error(c: Collision, tau: f64) -> f64 {
    let h = 16usize;
    let nu = GridSpec::viscosity_from_tau(tau);
    let fx = 8.0 * nu * 0.02 / (h * h) as f64;
    let spec = GridSpec::new(
        Dims::new(2, h, 1),
        tau,
        Boundaries::periodic().with(Face::YMin, FaceBc::WALL).with(Face::YMax, FaceBc::WALL),
    )
    .with_force([fx, 0.0, 0.0])
    .with_collision(c);
    let mut s = Simulation::new(CpuBackend::<D3Q19, f64>::new(), spec, vec![], RunParams::default()).unwrap();
    s.run(30000).unwrap();
    let m = s.fields().unwrap();
    (0..h)
        .map(|y| {
            let exact = fx / (2.0 * nu) * (y as f64 + 0.5) * (h as f64 - 0.5 - y as f64);
            (m.u[2 * y][0] - exact).abs() / exact
        })
        .fold(0.0, f64::max)
}

#[test]
fn trt_magic_three_sixteenths_puts_walls_mid_link() {
    // For any tau, TRT with Lambda = 3/16 reproduces the parabola exactly at
    // the nodes (Ginzburg); BGK does only at tau = 1/2 + sqrt(3/16).
    for tau in [0.6, 1.2] {
        let trt = poiseuille_error(Collision::Trt { magic: 3.0 / 16.0 }, tau);
        let bgk = poiseuille_error(Collision::Bgk, tau);
        println!("Poiseuille h = 16, tau {tau}: max rel error TRT(3/16) {trt:.2e}, BGK {bgk:.2e}");
        assert!(trt < 1e-8, "TRT(3/16) not exact: {trt}");
        assert!(bgk > 1e-4);
    }
}

#[test]
fn stiff_double_shear_layer_bgk_fails_regularised_stays_bounded() {
    // Doubly periodic shear layers (kappa = 80) at tau = 1/2 + 1e-4, i.e.
    // nu = 3.3e-5 on 64^2 cells: BGK blows up and the check catches it;
    // the regularised operator, with its ghost modes removed, stays bounded
    // for the same 5000 steps.
    let n = 64usize;
    let u0 = 0.05;
    let run = |c: Collision| {
        let spec = GridSpec::new(Dims::new(n, n, 1), 0.5001, Boundaries::periodic()).with_collision(c);
        let mut s = Simulation::new(
            CpuBackend::<D2Q9, f64>::new(),
            spec,
            vec![],
            RunParams { check_every: 50, ..Default::default() },
        )
        .unwrap();
        s.set_equilibrium(|[x, y, _]| {
            let (x, y) = (x as f64 / n as f64, y as f64 / n as f64);
            let ux = if y <= 0.5 { u0 * (80.0 * (y - 0.25)).tanh() } else { u0 * (80.0 * (0.75 - y)).tanh() };
            (1.0, [ux, 0.05 * u0 * (2.0 * PI * (x + 0.25)).sin(), 0.0])
        })
        .unwrap();
        s.run(5000).map(|_| s.diagnostics().unwrap())
    };
    let bgk = run(Collision::Bgk);
    let reg = run(Collision::Regularized);
    println!("BGK: {:?}", bgk.as_ref().map(|d| d.max_mach()).map_err(|e| e.to_string()));
    println!("regularised: {:?}", reg.as_ref().map(|d| d.max_mach()).map_err(|e| e.to_string()));
    assert!(matches!(bgk, Err(LbmError::Unstable { .. })));
    let d = reg.expect("regularised stays bounded");
    assert!(d.first_non_finite.is_none() && d.max_speed < lbm::core::grid::CS);
}

#[test]
fn stiff_cavity_bgk_fails_trt_stays_bounded() {
    // Lid-driven cavity, 64^2, lid 0.1 (Mach 0.17), tau = 0.51 (Re = 1920 on
    // this grid): BGK blows up within a few hundred steps; TRT with the most
    // stable magic parameter, Lambda = 1/4, damps the antisymmetric ghost
    // modes and stays bounded for the 3000 steps run here.
    let n = 64usize;
    let run = |c: Collision| {
        let spec = GridSpec::new(
            Dims::new(n, n, 1),
            0.51,
            Boundaries::closed()
                .with(Face::ZMin, FaceBc::Periodic)
                .with(Face::ZMax, FaceBc::Periodic)
                .with(Face::YMax, FaceBc::Wall { velocity: [0.1, 0.0, 0.0] }),
        )
        .with_collision(c);
        let mut s = Simulation::new(
            CpuBackend::<D2Q9, f64>::new(),
            spec,
            vec![],
            RunParams { check_every: 50, ..Default::default() },
        )
        .unwrap();
        s.run(3000).map(|_| s.diagnostics().unwrap())
    };
    let bgk = run(Collision::Bgk);
    let trt = run(Collision::Trt { magic: 0.25 });
    println!("BGK: {:?}", bgk.as_ref().map(|d| d.max_mach()).map_err(|e| e.to_string()));
    println!("TRT(1/4): {:?}", trt.as_ref().map(|d| d.max_mach()).map_err(|e| e.to_string()));
    assert!(matches!(bgk, Err(LbmError::Unstable { .. })));
    let d = trt.expect("TRT stays bounded");
    assert!(d.first_non_finite.is_none() && d.max_speed < lbm::core::grid::CS);
}
