//! Two-way coupling on whole runs (issue 10): mass in a closed box, the
//! momentum balance of a body-force-driven flow past a sphere, and the
//! acoustic reflection of a density pulse at a patch interface; each one-way
//! against two-way, f64, printing what it measured.

use lbm::core::prelude::*;
use lbm::core::refine::{Coupling, PatchId, PatchSchedule, PatchSpec, Refined, fine_spec, restrict_layout};
use std::f64::consts::PI;

type B = CpuBackend<D3Q19, f64>;

/// Closed box, walls on every face, with a decaying vortex; a ratio-2 patch
/// in its middle. Returns (relative mass change, the derived bound on it).
fn closed_box_mass(coupling: Coupling, steps: u64) -> (f64, f64) {
    let l = 12usize;
    let spec = GridSpec::new(Dims::new(l, l, 6), 0.55, Boundaries::closed());
    let mut s = Simulation::new(B::new(), spec, vec![], RunParams::default()).unwrap();
    let a = 0.02;
    // Zero normal velocity on the walls at -1/2 and l - 1/2.
    s.set_equilibrium(|[x, y, _]| {
        let (xs, ys) = (PI * (x as f64 + 0.5) / l as f64, PI * (y as f64 + 0.5) / l as f64);
        (1.0, [a * xs.sin() * ys.cos(), -a * xs.cos() * ys.sin(), 0.0])
    })
    .unwrap();
    let mut r = Refined::new(s);
    let p = PatchSpec::new([3.0, 3.0, 1.0], Dims::new(13, 13, 9), 2).with_coupling(coupling);
    r.add_patch(p, None, PatchSchedule::ALWAYS).unwrap();
    let m0 = r.coarse().diagnostics().unwrap().mass;
    // The bound: the coarse stream-collide conserves mass in a closed box,
    // so the mass changes only where the restriction replaces a coarse
    // density by the fine one, by at most the spread of the density field
    // at that step (both lie in [min rho, max rho]), at each of the N_r
    // restricted nodes: |dm| <= N_r sum_t (max rho - min rho)(t). The spread
    // is sampled every `every` steps and taken as constant over the chunk
    // after the sample (it decays with the vortex; the chunk's first value
    // is its largest but for the wall layers' start-up, so the factor 2
    // below covers that).
    let every = 50;
    let fine = fine_spec(r.coarse().spec(), &p).unwrap();
    let restricted =
        restrict_layout(r.coarse().spec(), r.coarse().geometry(), &fine, &Geometry::from_faces(&fine)).len();
    let mut spread_sum = 0.0;
    for _ in 0..steps / every {
        let f = r.coarse().fields().unwrap();
        let (lo, hi) = f.rho.iter().fold((f64::MAX, f64::MIN), |(l, h), &v| (l.min(v), h.max(v)));
        spread_sum += (hi - lo) * every as f64;
        r.run(every).unwrap();
    }
    let dm = r.coarse().diagnostics().unwrap().mass - m0;
    let bound = 2.0 * restricted as f64 * spread_sum;
    (dm / m0, bound / m0)
}

#[test]
fn mass_in_a_closed_box_one_way_and_two_way() {
    let steps = 10_000;
    let (one, _) = closed_box_mass(Coupling::OneWay, steps);
    let (two, bound) = closed_box_mass(Coupling::TwoWay, steps);
    println!(
        "closed box, decaying vortex, {steps} coarse steps: relative mass change one-way {one:.2e} (f64 round-off: the coarse grid is the uniform run), two-way {two:.2e}, derived bound {bound:.2e} ({:.1}% of it used)",
        100.0 * two.abs() / bound
    );
    // One-way: the coarse grid conserves mass to round-off (1e-12 over 1e4 steps of 864 cells).
    assert!(one.abs() < 1e-12);
    assert!(two.abs() <= bound);
}

/// Periodic box driven by a uniform body force past a sphere inside a
/// ratio-2 patch. Returns (composite drag, body force on the composite
/// fluid volume, coarse steps run).
fn driven_sphere(coupling: Coupling) -> (f64, f64, u64) {
    let n = 20usize;
    let fx = 2e-6;
    let spec = GridSpec::new(Dims::new(n, n, n), 0.8, Boundaries::periodic()).with_force([fx, 0.0, 0.0]);
    let sphere = Obstacle::fixed(Shape::Sphere { center: [9.3, 9.6, 9.5], radius: 3.6 });
    let s = Simulation::new(B::new(), spec, vec![sphere], RunParams::default()).unwrap();
    let mut r = Refined::new(s);
    let p = PatchSpec::new([4.0, 4.0, 4.0], Dims::new(23, 23, 23), 2).with_coupling(coupling);
    r.add_patch(p, None, PatchSchedule::ALWAYS).unwrap();
    let mut drag = 0.0;
    for _ in 0..60 {
        r.run(200).unwrap();
        let d = r.obstacle_forces().unwrap()[0][0];
        let settled = (d - drag).abs() < 1e-5 * d.abs();
        drag = d;
        if settled {
            break;
        }
    }
    // The fluid the force acts on: the box less the sphere, the sphere as
    // the grid that owns it sees it (the patch: fine solid cells of volume
    // 1/8 each; the sphere lies inside the patch).
    let fg = r.patch_geometry(PatchId(0)).unwrap();
    let fine_solid = (0..fg.kind.len()).filter(|&c| fg.kind_at(c).is_solid()).count();
    let volume = (n * n * n) as f64 - fine_solid as f64 / 8.0;
    (drag, fx * volume, r.time())
}

#[test]
fn drag_balances_the_body_force_with_a_two_way_patch() {
    let (drag1, input1, t1) = driven_sphere(Coupling::OneWay);
    let (drag2, input2, t2) = driven_sphere(Coupling::TwoWay);
    let (rel1, rel2) = ((drag1 / input1 - 1.0).abs(), (drag2 / input2 - 1.0).abs());
    println!(
        "periodic box, body force past a sphere in a ratio-2 patch: one-way drag {drag1:.5e} vs body force {input1:.5e} (rel diff {rel1:.2e}, {t1} steps); two-way {drag2:.5e} vs {input2:.5e} (rel diff {rel2:.2e}, tolerance 1e-2, {t2} steps)"
    );
    // Two-way: the patch's momentum reaches the coarse grid and back, so the
    // steady state balances (1 %: the bound; the uniform grid
    // balances to 1e-3 in tests/obstacle_force.rs).
    assert!(rel2 < 1e-2);
}

/// A right-going Gaussian density pulse in a quasi-1-D periodic channel that
/// starts inside a ratio-2 patch spanning y and z and leaves it through the
/// interface at x = 140. Returns (incident amplitude, largest density
/// difference from the same run without a patch on the fine grid near that
/// interface once the pulse has gone, and on the coarse grid left of the
/// patch).
fn pulse(coupling: Option<Coupling>) -> (f64, f64, f64, Vec<f64>) {
    let (len, eps, sigma, x0) = (240usize, 1e-3, 4.0, 100.0);
    let cs = (1.0f64 / 3.0).sqrt();
    let spec = GridSpec::new(Dims::new(len, 3, 3), 0.55, Boundaries::periodic());
    let mut s = Simulation::new(B::new(), spec, vec![], RunParams::default()).unwrap();
    // Linear acoustics: a right-going wave has u = c_s (rho - 1) / rho_0.
    let g = |x: f64| eps * (-(x - x0).powi(2) / (2.0 * sigma * sigma)).exp();
    s.set_equilibrium(|[x, _, _]| (1.0 + g(x as f64), [cs * g(x as f64), 0.0, 0.0])).unwrap();
    let mut r = Refined::new(s);
    let id = coupling.map(|c| {
        let p = PatchSpec::new([60.0, 0.0, 0.0], Dims::new(161, 6, 6), 2).with_coupling(c);
        r.add_patch(p, None, PatchSchedule::ALWAYS).unwrap()
    });
    // The pulse reaches x = 140 after ~70 steps; by step 110 its back has
    // left x = 140 and a reflection has travelled ~20 cells back.
    r.run(110).unwrap();
    let cf = r.coarse().fields().unwrap();
    let d = r.coarse().spec().dims;
    // Density along x (y = z = 0; the flow is 1-D).
    let line: Vec<f64> = (0..len).map(|x| cf.rho[d.idx(x, 0, 0)]).collect();
    let Some(id) = id else { return (eps, 0.0, 0.0, line) };
    let (_, _, _, reference) = pulse(None);
    let at = |x: f64| {
        let i = x.floor() as usize;
        reference[i] + (x - i as f64) * (reference[i + 1] - reference[i])
    };
    let ff = r.patch_fields(id).unwrap().unwrap();
    let fs = r.patch_spec(id).unwrap().clone();
    let mut fine_left: f64 = 0.0;
    for (c, &rho) in ff.rho.iter().enumerate() {
        let x = fs.origin[0] + fs.spacing * fs.dims.coords(c)[0] as f64;
        if (105.0..=130.0).contains(&x) {
            fine_left = fine_left.max((rho - at(x)).abs());
        }
    }
    let coarse_left = (20..=55).map(|x| (line[x] - reference[x]).abs()).fold(0.0, f64::max);
    (eps, fine_left, coarse_left, line)
}

#[test]
fn acoustic_pulse_crossing_an_interface_reflects_little() {
    let (inc, fine1, coarse1, _) = pulse(Some(Coupling::OneWay));
    let (_, fine2, coarse2, _) = pulse(Some(Coupling::TwoWay));
    println!(
        "Gaussian pulse (amplitude {inc:.1e}, sigma 4 coarse cells) leaving a ratio-2 patch, density difference from the run without a patch: near the exit interface on the patch one-way {:.2}% of the incident, two-way {:.2}% (bound 2 %); on the coarse grid left of the patch one-way {:.2e}%, two-way {:.2}%",
        100.0 * fine1 / inc,
        100.0 * fine2 / inc,
        100.0 * coarse1 / inc,
        100.0 * coarse2 / inc
    );
    assert!(fine2 / inc <= 0.02);
    assert!(coarse2 / inc <= 0.02);
    // One-way: the coarse grid never sees the patch.
    assert!(coarse1 == 0.0);
}
