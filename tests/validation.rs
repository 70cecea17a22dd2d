//! Validation of the single-grid solver against exact invariants and
//! analytic or published solutions. Each test prints what it measured and
//! states its tolerance. The analytic solutions (Poiseuille, Taylor-Green,
//! shear wave) are lbm-studies' `cases`, the ones `lbm accuracy` measures.

use crate::common;

use common::rel_l2;
use lbm::core::prelude::*;
use lbm_studies::cases::{Poiseuille, ShearWave, TaylorGreen};

fn sim<L: Lattice, R: Real>(spec: GridSpec, obstacles: Vec<Obstacle>) -> Simulation<CpuBackend<L, R>> {
    Simulation::new(CpuBackend::new(), spec, obstacles, RunParams::default()).unwrap()
}

fn max_dev<R: Real>(m: &MacroFields<R>, u0: [f64; 3]) -> f64 {
    let mut e: f64 = 0.0;
    for (i, u) in m.u.iter().enumerate() {
        e = e.max((m.rho[i].to_f64() - 1.0).abs());
        for a in 0..3 {
            e = e.max((u[a].to_f64() - u0[a]).abs());
        }
    }
    e
}

#[test]
fn rest_stays_at_rest_in_a_closed_box_with_a_sphere() {
    let spec = GridSpec::new(Dims::new(20, 17, 13), 0.7, Boundaries::closed());
    let sph = Obstacle::fixed(Shape::Sphere { center: [9.0, 8.0, 6.0], radius: 4.0 });
    let mut s = sim::<D3Q19, f32>(spec, vec![sph]);
    s.run(200).unwrap();
    let e = max_dev(&s.fields().unwrap(), [0.0; 3]);
    println!("rest, f32, 200 steps: max |rho - 1|, |u| = {e:.3e} (tolerance 1e-6: f32 round-off)");
    assert!(e < 1e-6);
}

fn uniform_flow<R: Real>(tol: f64) {
    let u0 = [0.05, -0.03, 0.02];
    let spec = GridSpec::new(Dims::new(9, 7, 5), 0.6, Boundaries::periodic());
    let mut s = sim::<D3Q19, R>(spec, vec![]);
    s.set_equilibrium(|_| (1.0, u0)).unwrap();
    s.run(500).unwrap();
    let e = max_dev(&s.fields().unwrap(), u0);
    println!("uniform flow {}, 500 steps: max deviation {e:.3e} (tolerance {tol:e}: round-off)", R::NAME);
    assert!(e < tol);
}

#[test]
fn uniform_flow_stays_uniform() {
    uniform_flow::<f32>(1e-6);
    uniform_flow::<f64>(1e-14);
}

fn closed_box_mass<R: Real>(tol: f64) {
    // A density bump and a swirl in a closed box: walls only, so mass is exactly conserved.
    let spec = GridSpec::new(Dims::new(24, 20, 16), 0.65, Boundaries::closed());
    let mut s = sim::<D3Q19, R>(spec, vec![]);
    s.set_equilibrium(|[x, y, z]| {
        let r2 = (x as f64 - 12.0).powi(2) + (y as f64 - 10.0).powi(2) + (z as f64 - 8.0).powi(2);
        (1.0 + 0.05 * (-r2 / 20.0).exp(), [0.02 * (y as f64 / 3.0).sin(), 0.02 * (z as f64 / 4.0).cos(), 0.0])
    })
    .unwrap();
    let m0 = s.diagnostics().unwrap().mass;
    s.run(1000).unwrap();
    let m1 = s.diagnostics().unwrap().mass;
    let rel = ((m1 - m0) / m0).abs();
    println!("closed box {}, 1000 steps: relative mass drift {rel:.3e} (tolerance {tol:e})", R::NAME);
    assert!(rel < tol);
}

#[test]
fn mass_is_conserved_in_a_closed_box() {
    closed_box_mass::<f32>(1e-6);
    closed_box_mass::<f64>(1e-12);
}

/// Force-driven channel between half-way bounce-back walls at y = -1/2 and
/// y = h - 1/2; returns the relative L2 error against the parabola.
fn poiseuille(h: usize, tau: f64) -> f64 {
    let nu = GridSpec::viscosity_from_tau(tau);
    let umax = 0.02;
    let channel = Poiseuille::with_centreline(h as f64, nu, umax);
    let fx = channel.force;
    let spec = GridSpec::new(
        Dims::new(2, h, 1),
        tau,
        Boundaries::periodic().with(Face::YMin, FaceBc::WALL).with(Face::YMax, FaceBc::WALL),
    )
    .with_force([fx, 0.0, 0.0]);
    let mut s = sim::<D3Q19, f64>(spec, vec![]);
    let mut last = vec![0.0; h];
    for _ in 0..400 {
        s.run(250).unwrap();
        let u = common::component(&s.fields().unwrap(), 0);
        let prof: Vec<f64> = (0..h).map(|y| u[y * 2]).collect();
        let change = prof.iter().zip(&last).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        last = prof;
        if change < 1e-12 * umax {
            break;
        }
    }
    let exact: Vec<f64> = (0..h).map(|y| channel.velocity(y as f64)).collect();
    rel_l2(&last, &exact)
}

#[test]
fn poiseuille_profile_and_second_order_convergence() {
    let tau = 0.8;
    let e16 = poiseuille(16, tau);
    let e32 = poiseuille(32, tau);
    let e64 = poiseuille(64, tau);
    println!("Poiseuille tau {tau}: L2 rel error h=16 {e16:.3e}, h=32 {e32:.3e}, h=64 {e64:.3e}");
    println!("  ratios {:.3} {:.3} (second order: about 4)", e16 / e32, e32 / e64);
    assert!(e32 < 0.01, "h = 32 error {e32} over 1 %");
    for r in [e16 / e32, e32 / e64] {
        assert!((3.6..4.4).contains(&r), "convergence ratio {r} is not about 4 (+-10 %)");
    }
}

/// Fits the decay rate of the velocity amplitude (projection on the initial
/// mode) between two times after the start-up transient.
fn decay_rate<L: Lattice>(
    spec: GridSpec,
    mode: impl Fn([usize; 3]) -> [f64; 3] + Copy,
    rho: impl Fn([usize; 3]) -> f64,
) -> f64 {
    let d = spec.dims;
    let mut s = sim::<L, f64>(spec, vec![]);
    s.set_equilibrium(|c| (rho(c), mode(c))).unwrap();
    let amp = |s: &Simulation<CpuBackend<L, f64>>| {
        let m = s.fields().unwrap();
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..d.cells() {
            let v = mode(d.coords(i));
            for a in 0..3 {
                num += m.u[i][a] * v[a];
                den += v[a] * v[a];
            }
        }
        num / den
    };
    let (t1, t2) = (100u64, 600u64);
    s.run(t1).unwrap();
    let a1 = amp(&s);
    s.run(t2 - t1).unwrap();
    let a2 = amp(&s);
    (a1 / a2).ln() / (t2 - t1) as f64
}

#[test]
fn taylor_green_decay_d2q9_and_extruded_d3q19() {
    let (n, tau, u0) = (48usize, 0.8, 0.01);
    let nu = GridSpec::viscosity_from_tau(tau);
    let vortex = TaylorGreen::new(u0, n as f64, nu);
    let mode = move |[x, y, _]: [usize; 3]| vortex.velocity(x as f64, y as f64, 0.0);
    let rho = move |[x, y, _]: [usize; 3]| vortex.density(x as f64, y as f64, 0.0);
    let want = vortex.decay_rate();
    let r2 = decay_rate::<D2Q9>(GridSpec::new(Dims::new(n, n, 1), tau, Boundaries::periodic()), mode, rho);
    let r3 = decay_rate::<D3Q19>(GridSpec::new(Dims::new(n, n, 4), tau, Boundaries::periodic()), mode, rho);
    for (name, r) in [("D2Q9", r2), ("D3Q19 extruded", r3)] {
        let rel = (r / want - 1.0).abs();
        println!(
            "Taylor-Green {name}: decay rate {r:.6e}, analytic 2 nu k^2 = {want:.6e}, rel error {rel:.2e} (tolerance 1 %)"
        );
        assert!(rel < 0.01);
    }
}

#[test]
fn shear_wave_decays_at_nu_along_every_axis() {
    let (n, tau, u0) = (32usize, 0.7, 0.01);
    let nu = GridSpec::viscosity_from_tau(tau);
    let wave = ShearWave::new(u0, n as f64, nu);
    for axis in 0..3 {
        let mut dims = [4usize; 3];
        dims[axis] = n;
        let vel = (axis + 1) % 3;
        let mode = move |c: [usize; 3]| {
            let mut u = [0.0; 3];
            u[vel] = wave.velocity(c[axis] as f64, 0.0);
            u
        };
        let r = decay_rate::<D3Q19>(
            GridSpec::new(Dims::new(dims[0], dims[1], dims[2]), tau, Boundaries::periodic()),
            mode,
            |_| 1.0,
        );
        let want = wave.decay_rate();
        let rel = (r / want - 1.0).abs();
        println!(
            "shear wave, k along axis {axis}, u along {vel}: rate {r:.6e} vs nu k^2 {want:.6e}, rel {rel:.2e} (tolerance 1 %)"
        );
        assert!(rel < 0.01);
    }
}

/// Ghia, Ghia and Shin (1982), Re = 100: u on the vertical centreline and
/// v on the horizontal centreline.
const GHIA_U: [(f64, f64); 17] = [
    (1.0000, 1.00000),
    (0.9766, 0.84123),
    (0.9688, 0.78871),
    (0.9609, 0.73722),
    (0.9531, 0.68717),
    (0.8516, 0.23151),
    (0.7344, 0.00332),
    (0.6172, -0.13641),
    (0.5000, -0.20581),
    (0.4531, -0.21090),
    (0.2813, -0.15662),
    (0.1719, -0.10150),
    (0.1016, -0.06434),
    (0.0703, -0.04775),
    (0.0625, -0.04192),
    (0.0547, -0.03717),
    (0.0000, 0.00000),
];
const GHIA_V: [(f64, f64); 17] = [
    (1.0000, 0.00000),
    (0.9688, -0.05906),
    (0.9609, -0.07391),
    (0.9531, -0.08864),
    (0.9453, -0.10313),
    (0.9063, -0.16914),
    (0.8594, -0.22445),
    (0.8047, -0.24533),
    (0.5000, 0.05454),
    (0.2344, 0.17527),
    (0.2266, 0.17507),
    (0.1563, 0.16077),
    (0.0938, 0.12317),
    (0.0781, 0.10890),
    (0.0703, 0.10091),
    (0.0625, 0.09233),
    (0.0000, 0.00000),
];

/// Runs `s` in chunks of `chunk` steps, at most `chunks` of them, until no
/// node's `u_x` changes by `tol` or more over a chunk; returns the last `u_x`
/// field.
fn run_until_steady<L: Lattice>(
    s: &mut Simulation<CpuBackend<L, f64>>,
    chunk: u64,
    chunks: usize,
    tol: f64,
) -> Vec<f64> {
    let mut prev = vec![0.0; s.spec().dims.cells()];
    for _ in 0..chunks {
        s.run(chunk).unwrap();
        let u = common::component(&s.fields().unwrap(), 0);
        let change = u.iter().zip(&prev).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        prev = u;
        if change < tol {
            break;
        }
    }
    prev
}

#[test]
fn lid_driven_cavity_re100_matches_ghia() {
    let (n, ulid, re) = (128usize, 0.1, 100.0);
    let nu = ulid * n as f64 / re;
    let tau = GridSpec::tau_from_viscosity(nu);
    let spec = GridSpec::new(
        Dims::new(n, n, 1),
        tau,
        Boundaries::closed()
            .with(Face::ZMin, FaceBc::Periodic)
            .with(Face::ZMax, FaceBc::Periodic)
            .with(Face::YMax, FaceBc::Wall { velocity: [ulid, 0.0, 0.0] }),
    );
    let mut s = sim::<D2Q9, f64>(spec, vec![]);
    run_until_steady(&mut s, 1000, 100, 1e-7 * ulid);
    println!("cavity: tau {tau:.4}, {} steps", s.time());
    let m = s.fields().unwrap();
    let (ux, uy) = (common::component(&m, 0), common::component(&m, 1));
    // Node i sits at (i + 1/2)/n in cavity units (walls half a cell outside).
    let sample = |f: &[f64], x: f64, y: f64| {
        let (gx, gy) =
            ((x * n as f64 - 0.5).clamp(0.0, (n - 1) as f64), (y * n as f64 - 0.5).clamp(0.0, (n - 1) as f64));
        let (i, j) = ((gx as usize).min(n - 2), (gy as usize).min(n - 2));
        let (tx, ty) = (gx - i as f64, gy - j as f64);
        let at = |a: usize, b: usize| f[a + n * b];
        (1.0 - tx) * (1.0 - ty) * at(i, j)
            + tx * (1.0 - ty) * at(i + 1, j)
            + (1.0 - tx) * ty * at(i, j + 1)
            + tx * ty * at(i + 1, j + 1)
    };
    let mut worst: f64 = 0.0;
    // Interior points only: the table's end points sit on the walls, where the
    // half-way wall is not a node.
    for &(y, u) in &GHIA_U[1..16] {
        let e = (sample(&ux, 0.5, y) / ulid - u).abs();
        worst = worst.max(e);
    }
    for &(x, v) in &GHIA_V[1..16] {
        let e = (sample(&uy, x, 0.5) / ulid - v).abs();
        worst = worst.max(e);
    }
    println!("cavity Re 100, n = {n}: max |u - u_Ghia| / U_lid = {worst:.4} (tolerance 0.02)");
    assert!(worst < 0.02);
}

/// Force-driven channel between two plates (box obstacles) whose surfaces
/// lie off the lattice, at y_b = 1.37 and y_t = y_b + n + 0.21 (fractions
/// 0.37 and 0.58 of a cell past the last solid node: one link on each side
/// of half-way). Returns the relative L2 error of the steady profile against
/// the parabola between the true walls.
fn off_lattice_poiseuille(n: usize, walls: lbm::core::geometry::Walls) -> f64 {
    let tau = 0.8;
    let nu = GridSpec::viscosity_from_tau(tau);
    let (yb, yt) = (1.37, 1.37 + n as f64 + 0.21);
    let h = yt - yb;
    let umax = 0.02;
    let fx = 8.0 * nu * umax / (h * h);
    let ny = yt.ceil() as usize + 2;
    let spec = GridSpec::new(
        Dims::new(2, ny, 1),
        tau,
        Boundaries::periodic().with(Face::YMin, FaceBc::WALL).with(Face::YMax, FaceBc::WALL),
    )
    .with_force([fx, 0.0, 0.0]);
    let plate = |lo: f64, hi: f64| {
        Obstacle::fixed(Shape::Cuboid { min: [-0.5, lo, -0.5], max: [1.5, hi, 0.5] }).with_walls(walls)
    };
    let mut s = sim::<D3Q19, f64>(spec, vec![plate(-0.5, yb), plate(yt, ny as f64 - 0.5)]);
    let fluid: Vec<usize> = (0..ny).filter(|&y| (y as f64) > yb && (y as f64) < yt).collect();
    let mut last = vec![0.0; fluid.len()];
    for _ in 0..400 {
        s.run(250).unwrap();
        let u = common::component(&s.fields().unwrap(), 0);
        let prof: Vec<f64> = fluid.iter().map(|&y| u[y * 2]).collect();
        let change = prof.iter().zip(&last).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        last = prof;
        if change < 1e-12 * umax {
            break;
        }
    }
    let exact: Vec<f64> = fluid.iter().map(|&y| fx / (2.0 * nu) * (y as f64 - yb) * (yt - y as f64)).collect();
    rel_l2(&last, &exact)
}

#[test]
fn interpolated_walls_converge_at_second_order_off_the_lattice() {
    use lbm::core::geometry::Walls;
    let ns = [8, 16, 32];
    let err = |w| ns.map(|n| off_lattice_poiseuille(n, w));
    let (bfl, stair) = (err(Walls::Interpolated), err(Walls::Staircase));
    let order = |e: [f64; 3]| [(e[0] / e[1]).log2(), (e[1] / e[2]).log2()];
    let (ob, os) = (order(bfl), order(stair));
    println!("off-lattice Poiseuille, L2 rel error at n = {ns:?}:");
    println!("  interpolated {:.3e} {:.3e} {:.3e}, orders {:.2} {:.2}", bfl[0], bfl[1], bfl[2], ob[0], ob[1]);
    println!("  staircase    {:.3e} {:.3e} {:.3e}, orders {:.2} {:.2}", stair[0], stair[1], stair[2], os[0], os[1]);
    // The bar for curved walls, here on plates cut off the lattice.
    for o in ob {
        assert!(o >= 1.8, "interpolated walls converge at order {o} < 1.8");
    }
    // The staircase moves each wall to the half-way point, an O(1/n) shift.
    for o in os {
        assert!(o < 1.5, "staircase walls converge at order {o}: the test does not tell the two apart");
    }
    for k in 0..3 {
        assert!(bfl[k] < stair[k], "n = {}: interpolated {} not below staircase {}", ns[k], bfl[k], stair[k]);
    }
}

#[test]
fn circular_couette_flow_with_a_spinning_cylinder() {
    use lbm::core::geometry::Walls;
    use lbm_studies::couette;
    // The bar: within 1 % of the analytic azimuthal velocity at 32
    // cells across the gap with interpolated walls (max over every fluid
    // node, over the rim speed); and second order from 16 to 32.
    let (r16, r32) = (couette::run(16, Walls::Interpolated).unwrap(), couette::run(32, Walls::Interpolated).unwrap());
    let order = (r16.l2_error / r32.l2_error).log2();
    println!("Couette, interpolated walls: gap 16 {r16:?}");
    println!("Couette, interpolated walls: gap 32 {r32:?}; L2 order {order:.2}");
    assert!(r32.max_error < 0.01, "max error {:.3e} of the rim speed at gap 32", r32.max_error);
    assert!(order >= 1.8, "L2 order {order:.2} from gap 16 to 32");
    // Half-way bounce-back keeps the mass to rounding (its moving-wall
    // terms cancel around a body spinning in place), while its staircase
    // error is first order: at gap 16 it is above the interpolated one.
    let h16 = couette::run(16, Walls::Staircase).unwrap();
    println!("Couette, staircase walls: gap 16 {h16:?}");
    assert!(h16.mass_change.abs() < 1e-12, "half-way walls changed the mass by {:.1e}", h16.mass_change);
    assert!(h16.l2_error > 4.0 * r16.l2_error, "staircase {:.2e} vs interpolated {:.2e}", h16.l2_error, r16.l2_error);
}

#[test]
fn a_periodic_array_of_spheres_has_hasimotos_drag_with_interpolated_walls() {
    use lbm::core::geometry::Walls;
    use lbm_studies::sphere_array::{ArrayRun, BGK, OFFSETS, Scheme, TRT, rms, run};
    // Stokes flow through a simple cubic array (solid fraction 0.0335): K
    // against the series of Hasimoto, Sangani and Acrivos, the RMS over three
    // sub-cell placements of the sphere (docs/accuracy.md has D = 16 and the
    // tables this samples).
    let all = |d: usize, walls: Walls, scheme: Scheme| -> Vec<ArrayRun> {
        OFFSETS.iter().map(|&o| run(d, walls, scheme, o).unwrap()).collect()
    };
    let (t8, t12) = (all(8, Walls::Interpolated, TRT), all(12, Walls::Interpolated, TRT));
    let (e8, e12) = (rms(&t8, ArrayRun::velocity_error), rms(&t12, ArrayRun::velocity_error));
    let order = (e8 / e12).ln() / 1.5f64.ln();
    println!("array, TRT tau 1, interpolated: RMS K error D = 8 {e8:.3e}, D = 12 {e12:.3e}, order {order:.2}");
    for r in t8.iter().chain(&t12) {
        println!("  {r:?}");
    }
    // Issue 13's bar for curved walls: order >= 1.8 (measured 1.98 here and
    // 2.22 on to D = 16). The momentum-exchange drag must tell the same
    // story as the mean velocity: in the steady state it balances the force
    // put in, to the voxels' volume error (2e-4), far below these errors.
    assert!(order >= 1.8, "order {order:.2} from D = 8 to 12");
    let d12 = rms(&t12, ArrayRun::drag_error);
    assert!((d12 / e12 - 1.0).abs() < 0.05, "drag {d12:.3e} against velocity {e12:.3e}");
    // BGK at tau 0.8, D = 8: the interpolated walls within 1 % of K
    // (measured 0.42 %, and 0.27-0.35 % to D = 16, where it stalls: see
    // docs/accuracy.md), the staircase at least 3 times further (measured
    // 4.1 %, first order or worse).
    let (b, s) = (all(8, Walls::Interpolated, BGK), all(8, Walls::Staircase, BGK));
    let (eb, es) = (rms(&b, ArrayRun::velocity_error), rms(&s, ArrayRun::velocity_error));
    println!("array, BGK tau 0.8, D = 8: interpolated {eb:.3e}, staircase {es:.3e}");
    assert!(eb < 0.01, "interpolated {eb:.3e}");
    assert!(es > 3.0 * eb, "staircase {es:.3e} against interpolated {eb:.3e}");
}

#[test]
fn a_two_way_patch_around_an_arrayed_sphere_gives_the_fine_grids_drag() {
    use lbm::core::geometry::Walls;
    use lbm_studies::sphere_array::{ArrayLayout, OFFSETS, TRT, run_in};
    // The periodic array at D = 8 (TRT, interpolated walls), one placement
    // of the centre: the coarse grid alone, the uniform grid twice as fine,
    // and a ratio-2 patch around the sphere (D/4 of fluid beyond it), each
    // against the exact K. docs/accuracy.md has the RMS over three
    // placements and D = 12.
    let at = |layout| run_in(8, Walls::Interpolated, TRT, OFFSETS[0], layout).unwrap();
    let [coarse, fine, one_way, two_way] = ArrayLayout::ALL.map(at);
    for (l, r) in ArrayLayout::ALL.iter().zip([&coarse, &fine, &one_way, &two_way]) {
        println!(
            "array D = 8, {}: K (velocity) {:.5} (error {:+.3e}), K (drag) {:.5} (error {:+.3e}), {} steps, {:.1} s",
            l.name(),
            r.k_velocity,
            r.velocity_error(),
            r.k_drag,
            r.drag_error(),
            r.steps,
            r.seconds
        );
    }
    let e = |r: &lbm_studies::sphere_array::ArrayRun| r.velocity_error().abs();
    // Two-way coupling carries the patch's resolution into the permeability,
    // a property of the whole box: at least 80 % of the way from the coarse
    // grid's error to the fine grid's (the bar issue 16 sets for the patch's
    // gain), and within 1.5 times the fine grid's error (the bar of `lbm
    // accuracy`'s goal check). Measured over three placements: 96 % and 1.05x.
    let gain = (e(&coarse) - e(&two_way)) / (e(&coarse) - e(&fine));
    assert!(e(&fine) < 0.7 * e(&coarse), "the fine grid {:.3e} against the coarse {:.3e}", e(&fine), e(&coarse));
    assert!(gain >= 0.8, "two-way gains {:.0} % of the fine grid's improvement", 100.0 * gain);
    assert!(e(&two_way) <= 1.5 * e(&fine), "two-way {:.3e} against fine {:.3e}", e(&two_way), e(&fine));
    // Its drag balances the force put in, as on a single grid: the
    // momentum exchange and the mean velocity give the same K to the
    // voxels' volume error (2e-4), well inside 1e-3.
    assert!((two_way.k_drag / two_way.k_velocity - 1.0).abs() < 1e-3, "{two_way:?}");
    // One-way coupling cannot: the coarse grid never reads the patch, and in
    // a steady flow the flux through a plane outside the patch is the flux
    // through every plane, so the mean velocity stays the coarse grid's
    // (to 1e-3, the patch's mass drift and the interface's interpolation).
    assert!(
        (one_way.k_velocity / coarse.k_velocity - 1.0).abs() < 1e-3,
        "one-way K {:.5} against coarse {:.5}",
        one_way.k_velocity,
        coarse.k_velocity
    );
}

#[test]
fn schaefer_turek_2d1_drag_at_ten_cells_across() {
    use lbm::core::geometry::Walls;
    use lbm_studies::schaefer_turek::{CD_REF, CL_REF, U_MEAN, run};
    // Re 20 past a cylinder in a channel, 10 cells across it (the table in
    // docs/numerics.md has finer grids). The discretisation error at D = 10
    // is +4.5 % (interpolated) and +9.7 % (staircase) in C_d; the 6 % bar
    // on the interpolated run is there to catch a wrong force scale, inflow
    // profile or Reynolds number (each moves C_d by tens of percent), not to
    // grade the scheme, and curved walls must beat the staircase.
    let (i, s) = (run(10, Walls::Interpolated, U_MEAN).unwrap(), run(10, Walls::Staircase, U_MEAN).unwrap());
    for (name, r) in [("interpolated", i), ("staircase", s)] {
        println!(
            "Schaefer-Turek 2D-1, D = 10, {name}: C_d {:.4} ({:+.2} %), C_l {:.4} ({:+.0} %), {} steps, {:.1} s",
            r.cd,
            100.0 * (r.cd / CD_REF - 1.0),
            r.cl,
            100.0 * (r.cl / CL_REF - 1.0),
            r.steps,
            r.seconds
        );
    }
    assert!((i.cd / CD_REF - 1.0).abs() < 0.06, "C_d {:.4} against {CD_REF}", i.cd);
    assert!((i.cd - CD_REF).abs() < (s.cd - CD_REF).abs(), "interpolated {:.4} vs staircase {:.4}", i.cd, s.cd);
    assert!(i.cl > 0.0, "the cylinder sits below the channel's middle: lift {:.4} must be positive", i.cl);
}

/// The ducts of the inlet-ramp tests: `nx` x 3 x 3 at `tau`, periodic
/// across, an inlet of 0.05 at x = 0 and a fixed-density outlet at x = max.
fn duct(nx: usize, tau: f64) -> GridSpec {
    let b = Boundaries::periodic()
        .with(Face::XMin, FaceBc::inlet([0.05, 0.0, 0.0]))
        .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 });
    GridSpec::new(Dims::new(nx, 3, 3), tau, b)
}

/// A CPU f64 [`duct`], its inlet ramped over `ramp` steps.
fn ramped_duct(nx: usize, tau: f64, ramp: f64) -> Simulation<CpuBackend<D3Q19, f64>> {
    let spec = duct(nx, tau);
    let params = RunParams { inlet_ramp: ramp, ..RunParams::default() };
    Simulation::new(CpuBackend::<D3Q19, f64>::new(), spec, vec![], params).unwrap()
}

/// Largest `|rho - 1|` over the run, and `u_x` at an inlet node at its end,
/// of a periodic-across duct 48 cells long started from rest with an inlet
/// of 0.05 at x = 0 (ramped over `ramp` steps) and a fixed-density outlet.
fn start_up_pulse(ramp: f64, steps: u64) -> (f64, f64) {
    let mut s = ramped_duct(48, 0.8, ramp);
    let mut peak = 0.0f64;
    for _ in 0..steps {
        s.step().unwrap();
        let m = s.fields().unwrap();
        peak = m.rho.iter().fold(peak, |p, &r| p.max((r - 1.0).abs()));
    }
    (peak, s.fields().unwrap().u[0][0])
}

#[test]
fn an_inlet_ramp_removes_the_start_up_pressure_pulse() {
    // An inlet switched on at once sends a pressure wave of amplitude
    // rho U / c_s = 0.087 down the duct (linear acoustics), which rings
    // between the inlet and the outlet. A ramp T much longer than the
    // acoustic crossing (48 / c_s = 83 steps) accelerates the column
    // quasi-statically: the pressure difference is L du/dt, whose peak
    // U pi / (2 T) gives |rho - 1| = 3 L U pi / (2 T) = 0.019 at T = 600
    // (the column's own ringing, period 4 L / c_s = 333 steps, comes on top:
    // T is less than two periods).
    // Bars: the impulsive pulse at least 80 % of the acoustic value (its
    // ringing may add to it; the bar catches a start that is not
    // impulsive), the ramped one below twice the quasi-static value and
    // below a third of the impulsive one, and the inlet at its full
    // velocity once the ramp is over (to round-off).
    let (u, l, t) = (0.05, 48.0, 600.0);
    let (sudden, _) = start_up_pulse(0.0, 300);
    let (ramped, inlet) = start_up_pulse(t, 900);
    let acoustic = u / (1.0f64 / 3.0).sqrt();
    let quasi = 3.0 * l * u * std::f64::consts::PI / (2.0 * t);
    println!(
        "start-up pulse |rho - 1|: sudden {sudden:.4} (acoustic {acoustic:.4}), ramped over {t} steps {ramped:.4} (quasi-static {quasi:.4}); inlet u_x after the ramp {inlet:.6}"
    );
    assert!(sudden > 0.8 * acoustic, "sudden start {sudden:.4} against {acoustic:.4}");
    assert!(ramped < 2.0 * quasi && ramped < sudden / 3.0, "ramped {ramped:.4}");
    assert!((inlet - u).abs() < 1e-12, "inlet u_x {inlet} after the ramp");
}

/// Density at the inlet node (the pressure antinode of the channel's
/// quarter-wave mode) over the `window` steps after `T + settle` of a duct
/// 32 cells long, periodic across, tau 0.52, an inlet of 0.05 ramped over
/// `ramp` steps at x = 0 and a fixed-density outlet.
fn inlet_density_after_ramp(ramp: f64, settle: u64, window: u64) -> Vec<f64> {
    let mut s = ramped_duct(32, 0.52, ramp);
    for _ in 0..ramp.ceil() as u64 + settle {
        s.step().unwrap();
    }
    (0..window)
        .map(|_| {
            s.step().unwrap();
            s.fields().unwrap().rho[0]
        })
        .collect()
}

#[test]
fn the_channel_rings_at_its_quarter_wave_period_and_the_auto_ramp_leaves_it_quiet() {
    // The duct's lowest mode: 4 L c_s / (c_s^2 - U^2) = 223.4 steps; its bulk
    // viscous decay time 1 / (nu k^2) = 6.2e4 steps, so over these runs the
    // ringing a start leaves is undamped. `ramp_ringing` predicts how much
    // of a sudden start's a ramp leaves, in the lossless linear limit.
    let c = duct(32, 0.52).channel_acoustics().unwrap();
    let p = c.period;
    let window = (3.0 * p) as u64;
    let ringing = |ramp: f64| {
        let rho = inlet_density_after_ramp(ramp, (2.0 * p) as u64, window);
        let (lo, hi) = rho.iter().fold((f64::MAX, f64::MIN), |(l, h), &r| (l.min(r), h.max(r)));
        let mean = rho.iter().sum::<f64>() / rho.len() as f64;
        // Upward crossings of the mean: the period.
        let ups: Vec<usize> = (1..rho.len()).filter(|&i| rho[i - 1] < mean && rho[i] >= mean).collect();
        let period = (ups.len() > 1).then(|| (ups[ups.len() - 1] - ups[0]) as f64 / (ups.len() - 1) as f64);
        (0.5 * (hi - lo), period)
    };
    let (loud_t, mid_t, quiet_t) = (0.45 * p, 2.0 * p, QUIET_RAMP_PERIODS * p);
    let (loud, period) = ringing(loud_t);
    let (mid, _) = ringing(mid_t);
    let (quiet, _) = ringing(quiet_t);
    let period = period.expect("the loud start rings");
    let predicted = |t: f64| ramp_ringing(t, p) / ramp_ringing(loud_t, p);
    println!(
        "period {period:.1} steps (formula {p:.1}); inlet density amplitude: ramp {loud_t:.0} {loud:.3e}, ramp {mid_t:.0} {mid:.3e} ({:.4} of it, predicted {:.4}), ramp {quiet_t:.0} (auto) {quiet:.3e} ({:.5} of it, predicted {:.1e})",
        mid / loud,
        predicted(mid_t),
        quiet / loud,
        predicted(quiet_t)
    );
    // Bars: the period to 2 % (the formula's half-cell ends, counted in whole
    // steps over three periods); the sidelobe at T = 2 P to 20 % of its
    // prediction (the wave is linear to a few percent at this amplitude);
    // and the auto ramp below 5 % of the loud one, where the lossless
    // estimate says 0: lattice dispersion and the mean flow still growing
    // during the ramp leave a floor above it (0.2 % measured on a 64-cell
    // channel, docs/numerics.md).
    assert!((period / p - 1.0).abs() < 0.02, "period {period} against {p}");
    assert!((mid / loud / predicted(mid_t) - 1.0).abs() < 0.2, "T = 2 P: {}", mid / loud);
    assert!(quiet < 0.05 * loud, "auto ramp {quiet:e} against {loud:e}");
}

/// Shape error of each column `x` of a steady 2-D channel (walls on y,
/// periodic z, one cell thick) fed by the parabolic inlet: the relative L2
/// distance of `u_x(x, .)` from its least-squares multiple of the parabola
/// between the half-way walls. Returns the errors by column.
fn inlet_channel_shape_errors(collision: Collision, tau: f64) -> Vec<f64> {
    let (nx, h, umax) = (24usize, 16usize, 0.02);
    let faces = Boundaries::periodic().with(Face::YMin, FaceBc::WALL).with(Face::YMax, FaceBc::WALL);
    let dims = Dims::new(nx, h, 1);
    let profile = lbm::core::grid::InletProfile::parabolic(&faces.faces, Face::XMin, dims);
    let b = faces
        .with(Face::XMin, FaceBc::Inlet { velocity: [umax, 0.0, 0.0], profile })
        .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 });
    let spec = GridSpec::new(dims, tau, b).with_collision(collision);
    let shape: Vec<f64> = (0..h).map(|y| profile.factor([0.0, y as f64, 0.0])).collect();
    let mut s = sim::<D3Q19, f64>(spec, vec![]);
    s.set_equilibrium(|c| (1.0, [umax * shape[c[1]], 0.0, 0.0])).unwrap();
    let last = run_until_steady(&mut s, 200, 200, 1e-13 * umax);
    (0..nx)
        .map(|x| {
            let col: Vec<f64> = (0..h).map(|y| last[y * nx + x]).collect();
            let a = col.iter().zip(&shape).map(|(u, s)| u * s).sum::<f64>() / shape.iter().map(|s| s * s).sum::<f64>();
            let fit: Vec<f64> = shape.iter().map(|s| a * s).collect();
            rel_l2(&col, &fit)
        })
        .collect()
}

/// The velocity inlet keeps its collided non-equilibrium part
/// (docs/numerics.md, "The velocity inlet"), so a developed profile enters
/// with at most a small kink: in a steady channel fed by the parabola, the
/// three columns after the inlet row keep the parabola's shape to 2e-3.
/// Why 2e-3: the inlet that took the bare equilibrium (before session 18)
/// set its row's stress to zero and bent the profile there by 3.6e-3 to
/// 1.9e-2 in these three set-ups (columns 1-3; measured by switching the
/// rule back), while keeping the non-equilibrium part leaves 4.4e-4 to
/// 1.3e-3, the residual of the populations that still enter from the
/// inlet's own row (zero gradient). The bound sits between the two: it
/// says the stress is carried in, not that the inlet is exact. The middle
/// column's deviation is printed for scale (TRT at Lambda 3/16: weak
/// compressibility only, 4e-5; BGK: its walls' tau-dependent place, 1e-3).
#[test]
fn a_parabolic_inlet_brings_the_developed_profile_in_without_a_kink() {
    for (collision, tau) in [(Collision::Trt { magic: 3.0 / 16.0 }, 0.8), (Collision::Bgk, 0.8), (Collision::Bgk, 0.6)]
    {
        let e = inlet_channel_shape_errors(collision, tau);
        let mid = e[e.len() / 2];
        println!(
            "{} tau {tau}: profile shape error x = 1, 2, 3: {:.3e} {:.3e} {:.3e}; middle column {mid:.3e}",
            collision.name(),
            e[1],
            e[2],
            e[3]
        );
        for (x, &ex) in e.iter().enumerate().take(4).skip(1) {
            assert!(ex <= 2e-3, "{} tau {tau}: column {x} shape error {ex:.3e} over 2e-3", collision.name());
        }
    }
}
