//! The refinement driver on whole runs: uniform flow, Couette and Poiseuille
//! crossing a patch, Taylor-Green decay inside a patch (eq. 3), one-way
//! coupling (coarse bit-identical), dynamic and moving patches.

use lbm::core::prelude::*;
use lbm::core::refine::{Coupling, InterpMode, PatchId, PatchSchedule, PatchSpec, Refined};
use std::f64::consts::PI;

type B = CpuBackend<D3Q19, f64>;

fn refined(spec: GridSpec, obstacles: Vec<Obstacle>) -> Refined<B> {
    Refined::new(coarse_sim(spec, obstacles))
}

fn coarse_sim(spec: GridSpec, obstacles: Vec<Obstacle>) -> Simulation<B> {
    // Start from the inlet's uniform flow, if any: an impulsive start sends a
    // pressure wave of relative size u / c_s through a closed channel.
    let u0 = match spec.boundaries.get(Face::XMin) {
        FaceBc::Inlet { velocity, .. } => velocity,
        _ => [0.0; 3],
    };
    let mut s = Simulation::new(B::new(), spec, obstacles, RunParams::default()).unwrap();
    s.set_equilibrium(|_| (1.0, u0)).unwrap();
    s
}

#[test]
fn uniform_flow_through_a_patch_stays_uniform() {
    let u0 = [0.04, -0.02, 0.03];
    let models = [Collision::Bgk, Collision::Trt { magic: 0.25 }, Collision::Regularized];
    for (n, c) in [(2usize, models[0]), (3, models[0]), (4, models[0]), (2, models[1]), (3, models[2])] {
        let spec = GridSpec::new(Dims::new(16, 12, 10), 0.6, Boundaries::periodic()).with_collision(c);
        let mut coarse = Simulation::new(B::new(), spec, vec![], RunParams::default()).unwrap();
        coarse.set_equilibrium(|_| (1.0, u0)).unwrap();
        let mut r = Refined::new(coarse);
        let id = r
            .add_patch(
                PatchSpec::new([3.0 + 1.0 / n as f64, 2.0, 2.0], Dims::new(4 * n + 1, 3 * n + 2, 2 * n + 3), n),
                None,
                PatchSchedule::ALWAYS,
            )
            .unwrap();
        r.run(20).unwrap();
        let m = r.patch_fields(id).unwrap().unwrap();
        let mut e: f64 = 0.0;
        for (i, u) in m.u.iter().enumerate() {
            e = e.max((m.rho[i] - 1.0).abs());
            for a in 0..3 {
                e = e.max((u[a] - u0[a]).abs());
            }
        }
        println!(
            "n = {n}, {}: max deviation on the patch after 20 coarse steps {e:.2e} (tolerance 1e-13: f64 round-off)",
            c.name()
        );
        assert!(e < 1e-13);
    }
}

/// Channel between walls at y = -1/2 and y = h - 1/2 (coarse units), periodic
/// in x and z; a patch meeting both walls covers the middle of x and all of z.
/// Returns (coarse rel L2, fine rel L2, max interface jump / umax).
fn channel(n: usize, mode: InterpMode, coupling: Coupling, lid: f64, force: f64, steps: u64) -> (f64, f64, f64) {
    channel_with(n, mode, coupling, Collision::Bgk, lid, force, steps)
}

fn channel_with(
    n: usize,
    mode: InterpMode,
    coupling: Coupling,
    collision: Collision,
    lid: f64,
    force: f64,
    steps: u64,
) -> (f64, f64, f64) {
    let h = 12usize;
    let tau = 0.8;
    let nu = GridSpec::viscosity_from_tau(tau);
    let spec = GridSpec::new(
        Dims::new(24, h, 4),
        tau,
        Boundaries::periodic()
            .with(Face::YMin, FaceBc::WALL)
            .with(Face::YMax, FaceBc::Wall { velocity: [lid, 0.0, 0.0] }),
    )
    .with_force([force, 0.0, 0.0])
    .with_collision(collision);
    let exact = |y: f64| lid * (y + 0.5) / h as f64 + force / (2.0 * nu) * (y + 0.5) * (h as f64 - 0.5 - y);
    let mut r = refined(spec, vec![]);
    let nf = n as f64;
    let origin = [8.0, -0.5 + 0.5 / nf, 0.0];
    let dims = Dims::new(8 * n + 1, h * n, 4 * n);
    let id = r
        .add_patch(PatchSpec::new(origin, dims, n).with_mode(mode).with_coupling(coupling), None, PatchSchedule::ALWAYS)
        .unwrap();
    r.run(steps).unwrap();
    let cf = r.coarse().fields().unwrap();
    let ff = r.patch_fields(id).unwrap().unwrap();
    let fs = r.patch_spec(id).unwrap().clone();
    // Both solutions against the parabola at the same points: the fine nodes
    // of the patch's middle cross-section (the coarse field interpolated there,
    // as the sampler hands it to smoke and rendering).
    let coarse_only = lbm::core::refine::FieldSampler::new(vec![(r.coarse().spec().clone(), cf.clone())]);
    let xm = dims.nx / 2;
    let (mut num_c, mut num_f, mut den) = (0.0, 0.0, 0.0);
    for y in 0..dims.ny {
        let p = [fs.origin[0] + xm as f64 / nf, fs.origin[1] + y as f64 / nf, 1.0];
        let ex = exact(p[1]);
        num_f += (ff.u[dims.idx(xm, y, 1)][0] - ex).powi(2);
        num_c += (coarse_only.sample(p).1[0] - ex).powi(2);
        den += ex * ex;
    }
    let (ce, fe) = ((num_c / den).sqrt(), (num_f / den).sqrt());
    // Jump across the interface: fine node next to the x-min interface vs the
    // coarse velocity interpolated at its position.
    let umax = (0..h).map(|y| exact(y as f64).abs()).fold(0.0, f64::max);
    let sampler = r.sampler().unwrap();
    let mut jump: f64 = 0.0;
    for y in 1..dims.ny - 1 {
        let p = [fs.origin[0] + 1.0 / nf, fs.origin[1] + y as f64 / nf, 1.0];
        let (_, uf) = sampler.sample(p);
        let (_, uc) = coarse_only.sample(p);
        jump = jump.max((uf[0] - uc[0]).abs() / umax);
    }
    (ce, fe, jump)
}

#[test]
fn couette_and_poiseuille_crossing_a_one_way_patch() {
    for n in [2usize, 3] {
        for mode in [InterpMode::Populations, InterpMode::Moments] {
            let (ce, fe, jump) = channel(n, mode, Coupling::OneWay, 0.02, 0.0, 2500);
            println!(
                "one-way Couette n = {n} {mode:?}: coarse L2 {ce:.2e}, fine L2 {fe:.2e}, interface jump {jump:.2e} of u_max"
            );
            // Half-way bounce-back is exact for a linear profile on both grids
            // (1e-6: what is left of the start-up after 2500 steps).
            assert!(ce < 1e-6 && fe < 1e-6);
            // A linear profile crosses the interface without a visible seam:
            // within 1e-4 of u_max in either mode. (The interpolation alone is
            // exact for linear fields, see refinement_transforms; what remains
            // in a whole run are terms the rescaling does not carry, of order
            // u^2 grad u.)
            assert!(jump < 1e-4, "jump {jump}");
            let (ce, fe, jump) = channel(n, mode, Coupling::OneWay, 0.0, 2e-5, 2500);
            println!(
                "one-way Poiseuille n = {n} {mode:?}: coarse L2 {ce:.2e}, fine L2 {fe:.2e}, interface jump {jump:.2e} of u_max"
            );
            // Against the parabola at the same points, the fine solution must do
            // at least as well as the coarse one; the interface jump stays below
            // 2 % of u_max (the coarse grid's own interpolation error is 1/h^2 = 0.7 %).
            assert!(fe <= ce, "fine error {fe} above coarse {ce}");
            assert!(jump < 0.02);
        }
    }
}

#[test]
fn couette_and_poiseuille_crossing_a_two_way_patch() {
    // Two-way patches interpolate moments (tri-quadratic): with the paper's
    // trilinear populations the interface falls short of a parabola by
    // u'' h^2 / 8 and two-way coupling feeds that back into the coarse grid
    // every step (docs/numerics.md, measured there).
    let mode = InterpMode::Moments;
    for n in [2usize, 3] {
        let (ce, fe, jump) = channel(n, mode, Coupling::TwoWay, 0.02, 0.0, 2500);
        println!(
            "two-way Couette n = {n} {mode:?}: coarse L2 {ce:.2e}, fine L2 {fe:.2e}, interface jump {jump:.2e} of u_max"
        );
        // The restriction is exact for a linear profile (tests/two_way.rs),
        // so what the coarse grid gets from the patch is the seam the
        // one-way test bounds: within 1e-4 of u_max everywhere.
        assert!(ce < 1e-4 && fe < 1e-4 && jump < 1e-4, "{ce} {fe} {jump}");
        let (ce1, fe1, _) = channel(n, mode, Coupling::OneWay, 0.0, 2e-5, 2500);
        let (ce, fe, jump) = channel(n, mode, Coupling::TwoWay, 0.0, 2e-5, 2500);
        println!(
            "two-way Poiseuille n = {n} {mode:?}: coarse L2 {ce:.2e}, fine L2 {fe:.2e}, interface jump {jump:.2e} of u_max (one-way: coarse {ce1:.2e}, fine {fe1:.2e})"
        );
        // The fine solution no longer inherits the coarse flow-rate deficit
        // (docs/numerics.md): it must beat the one-way patch.
        assert!(fe < fe1, "two-way fine error {fe} not below one-way {fe1}");
        // The goal on analytic cases: no worse than the uniform coarse
        // grid (the one-way coarse grid is the uniform run, bit for bit).
        assert!(ce <= ce1 && fe <= ce1, "two-way errors {ce}, {fe} above the uniform coarse {ce1}");
        assert!(jump < 0.02);
        if n == 2 {
            // Why two-way interpolates moments tri-quadratically: with the
            // paper's trilinear populations the fed-back shortfall makes both
            // grids worse than the one-way run.
            let (cep, fep, _) = channel(n, InterpMode::Populations, Coupling::TwoWay, 0.0, 2e-5, 2500);
            println!("two-way Poiseuille n = {n} with trilinear populations: coarse L2 {cep:.2e}, fine L2 {fep:.2e}");
            assert!(cep > ce1 && fep > fe1, "trilinear two-way {cep}, {fep} not worse than one-way {ce1}, {fe1}");
        }
    }
}

#[test]
fn poiseuille_crossing_a_patch_with_trt_and_regularised() {
    // Patches inherit the collision operator; the rescaling follows it
    // (docs/numerics.md). Same expectation as for BGK: against the parabola
    // at the same points the fine solution is no worse than the coarse one,
    // and two-way beats one-way on the patch.
    for c in [Collision::Trt { magic: 3.0 / 16.0 }, Collision::Regularized] {
        let (ce, fe, jump) = channel_with(2, InterpMode::Populations, Coupling::OneWay, c, 0.0, 2e-5, 2500);
        let (ce2, fe2, jump2) = channel_with(2, InterpMode::Moments, Coupling::TwoWay, c, 0.0, 2e-5, 2500);
        println!(
            "Poiseuille n = 2 {}: one-way coarse L2 {ce:.2e}, fine L2 {fe:.2e}, jump {jump:.2e}; two-way coarse {ce2:.2e}, fine {fe2:.2e}, jump {jump2:.2e} of u_max",
            c.name()
        );
        assert!(fe <= ce, "fine error {fe} above coarse {ce}");
        assert!(fe2 < fe, "two-way fine error {fe2} not below one-way {fe}");
        assert!(jump < 0.02 && jump2 < 0.02);
    }
}

#[test]
fn taylor_green_decay_inside_a_patch_matches_nu() {
    // Patch spanning z (periodic) over the middle of a periodic xy vortex.
    let (nc, tau, u0, n) = (32usize, 0.65, 0.01, 2usize);
    let nu = GridSpec::viscosity_from_tau(tau);
    let k = 2.0 * PI / nc as f64;
    let spec = GridSpec::new(Dims::new(nc, nc, 4), tau, Boundaries::periodic());
    let mode = move |x: f64, y: f64| [-u0 * (k * x).cos() * (k * y).sin(), u0 * (k * x).sin() * (k * y).cos(), 0.0];
    let mut c = Simulation::new(B::new(), spec, vec![], RunParams::default()).unwrap();
    c.set_equilibrium(|[x, y, _]| {
        let (x, y) = (x as f64, y as f64);
        (1.0 - 0.75 * u0 * u0 * ((2.0 * k * x).cos() + (2.0 * k * y).cos()), mode(x, y))
    })
    .unwrap();
    let mut r = Refined::new(c);
    let id = r
        .add_patch(
            PatchSpec::new([8.0, 8.0, 0.0], Dims::new(16 * n + 1, 16 * n + 1, 4 * n), n),
            None,
            PatchSchedule::ALWAYS,
        )
        .unwrap();
    let amp = |r: &Refined<B>| {
        let f = r.patch_fields(id).unwrap().unwrap();
        let s = r.patch_spec(id).unwrap();
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..s.dims.cells() {
            let c = s.dims.coords(i);
            let v = mode(s.origin[0] + c[0] as f64 * s.spacing, s.origin[1] + c[1] as f64 * s.spacing);
            num += f.u[i][0] * v[0] + f.u[i][1] * v[1];
            den += v[0] * v[0] + v[1] * v[1];
        }
        num / den
    };
    r.run(50).unwrap();
    let a1 = amp(&r);
    r.run(300).unwrap();
    let a2 = amp(&r);
    let rate = (a1 / a2).ln() / 300.0;
    let want = 2.0 * nu * k * k;
    let rel = (rate / want - 1.0).abs();
    println!(
        "Taylor-Green on a patch (tau_f = {}): rate {rate:.5e}, 2 nu k^2 = {want:.5e}, rel error {rel:.2e} (tolerance 1 %)",
        r.patch_spec(id).unwrap().tau
    );
    assert!(rel < 0.01);
}

fn sphere_channel() -> (GridSpec, Obstacle) {
    let spec = GridSpec::new(
        Dims::new(30, 16, 16),
        0.6,
        Boundaries::closed()
            .with(Face::XMin, FaceBc::inlet([0.05, 0.0, 0.0]))
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
    );
    (spec, Obstacle::fixed(Shape::Sphere { center: [10.0, 7.6, 7.4], radius: 3.0 }))
}

#[test]
fn coarse_is_bit_identical_with_and_without_patches() {
    let (spec, sph) = sphere_channel();
    let mut plain = coarse_sim(spec.clone(), vec![sph.clone()]);
    plain.run(40).unwrap();
    let mut r = refined(spec, vec![sph]);
    let a = r
        .add_patch(
            PatchSpec::new([5.0, 3.5, 3.0], Dims::new(21, 18, 19), 2).with_coupling(Coupling::OneWay),
            None,
            PatchSchedule { start: 5, stop: Some(15) },
        )
        .unwrap();
    let b = r
        .add_patch(
            PatchSpec::new([17.0, 4.0, 4.0], Dims::new(13, 13, 13), 3).with_coupling(Coupling::OneWay),
            None,
            PatchSchedule { start: 0, stop: None },
        )
        .unwrap();
    let mut seen = Vec::new();
    for _ in 0..40 {
        r.step().unwrap();
        seen.push(r.is_active(a));
    }
    let same = plain.populations().unwrap() == r.coarse().populations().unwrap();
    println!("patch a active for {} of 40 steps; coarse identical: {same}", seen.iter().filter(|&&v| v).count());
    assert!(same);
    // seen[t] is whether the patch was live during step t: start <= t < stop.
    assert!(!seen[4] && seen[5] && seen[14] && !seen[15] && !seen[39], "schedule {seen:?}");
    assert!(r.is_active(b));
}

/// Mean coarse density, interpolated at the patch's fluid nodes.
fn coarse_density_over_patch(r: &Refined<B>, id: PatchId) -> f64 {
    let s = r.patch_spec(id).unwrap();
    let g = r.patch_geometry(id).unwrap();
    let coarse = lbm::core::refine::FieldSampler::new(vec![(r.coarse().spec().clone(), r.coarse().fields().unwrap())]);
    let (mut sum, mut cnt) = (0.0, 0);
    for i in 0..s.dims.cells() {
        if g.kind_at(i).is_solid() {
            continue;
        }
        let c = s.dims.coords(i);
        sum += coarse.sample(std::array::from_fn(|a| s.origin[a] + s.spacing * c[a] as f64)).0;
        cnt += 1;
    }
    sum / cnt as f64
}

#[test]
fn a_patch_started_stopped_and_restarted_mid_run() {
    let (spec, sph) = sphere_channel();
    let mut r = refined(spec, vec![sph.clone()]);
    let p = PatchSpec::new([5.0, 3.5, 3.0], Dims::new(21, 18, 19), 2).with_mode(InterpMode::Moments);
    let first = r.add_patch(p, None, PatchSchedule { start: 10, stop: Some(30) }).unwrap();
    r.run(29).unwrap();
    let d1 = r.patch_diagnostics(first).unwrap().unwrap();
    let c1 = coarse_density_over_patch(&r, first);
    assert!(r.is_active(first));
    r.run(1).unwrap();
    assert!(r.is_active(first), "live during step 29 < stop");
    r.run(1).unwrap();
    assert!(!r.is_active(first), "dropped at step 30");
    // Restart: a new schedule for the same box once the first one has ended.
    let again = r.add_patch(PatchSpec { origin: [5.5, 3.5, 3.0], ..p }, None, PatchSchedule { start: 40, stop: None });
    assert!(again.is_err(), "overlapping boxes are rejected even if their schedules do not overlap");
    let mut r2 = refined(sphere_channel().0, vec![sph]);
    let id = r2.add_patch(p, None, PatchSchedule { start: 20, stop: Some(35) }).unwrap();
    r2.run(34).unwrap();
    let d2 = r2.patch_diagnostics(id).unwrap().unwrap();
    let c2 = coarse_density_over_patch(&r2, id);
    for (name, d, rc) in [("first", &d1, c1), ("second", &d2, c2)] {
        let rf = d.mass / d.fluid_cells as f64;
        println!(
            "{name}: patch mean density {rf:.5}, coarse over the same nodes {rc:.5}, max Mach {:.3}",
            d.max_mach()
        );
        assert!(d.first_non_finite.is_none());
        // One-way coupled: the patch's mass follows the coarse grid's (0.5 %).
        assert!((rf / rc - 1.0).abs() < 5e-3);
    }
    let _ = PatchId(0);
}

#[test]
fn a_moving_patch_follows_its_sphere() {
    // The paper's Fig. 6 set-up in small: the sphere moves towards the inlet.
    let spec = GridSpec::new(
        Dims::new(40, 16, 16),
        0.6,
        Boundaries::closed()
            .with(Face::XMin, FaceBc::inlet([0.03, 0.0, 0.0]))
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
    );
    let v = -0.05;
    let sph = Obstacle::moving(Shape::Sphere { center: [28.0, 7.5, 7.5], radius: 2.5 }, [v, 0.0, 0.0]);
    let mut r = refined(spec, vec![sph]);
    let n = 2usize;
    let p = PatchSpec::new([23.0, 3.0, 3.0], Dims::new(21, 19, 19), n);
    let id = r.add_patch(p, Some(0), PatchSchedule::ALWAYS).unwrap();
    let steps = 200u64;
    let mut worst_lag: f64 = 0.0;
    let mut masses = Vec::new();
    for _ in 0..steps {
        r.step().unwrap();
        let s = r.patch_spec(id).unwrap();
        let moved = s.origin[0] - p.origin[0];
        let obstacle_moved = v * r.time() as f64;
        worst_lag = worst_lag.max((moved - obstacle_moved).abs() * n as f64);
        let d = r.patch_diagnostics(id).unwrap().unwrap();
        assert!(d.first_non_finite.is_none(), "NaN at step {}", r.time());
        if r.time().is_multiple_of(20) {
            masses.push(d.mass / d.fluid_cells as f64 / coarse_density_over_patch(&r, id) - 1.0);
        }
    }
    let worst = masses.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    println!(
        "moving patch: {steps} steps, max lag {worst_lag:.2} fine cells (tolerance 1), patch mean density vs coarse: max rel diff {worst:.2e} (tolerance 0.5 %)"
    );
    assert!(worst_lag <= 1.0);
    // One-way coupled: the patch's mass follows the coarse grid's.
    assert!(worst < 5e-3);
}

#[test]
fn a_patch_follows_a_sphere_along_waypoints() {
    // A path with a turn and two rests: towards the inlet at 0.05, a rest,
    // sideways at 0.025, then at rest from step 160 on.
    let spec = GridSpec::new(
        Dims::new(40, 18, 18),
        0.6,
        Boundaries::closed()
            .with(Face::XMin, FaceBc::inlet([0.03, 0.0, 0.0]))
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
    );
    let shape = Shape::Sphere { center: [28.0, 7.5, 8.5], radius: 2.5 };
    let w = |t: f64, dx: f64, dy: f64| Waypoint::at(t, [dx, dy, 0.0]);
    let path = vec![w(0.0, 0.0, 0.0), w(60.0, -3.0, 0.0), w(100.0, -3.0, 0.0), w(160.0, -3.0, 1.5)];
    let sph = Obstacle::along(shape, path);
    assert_eq!(sph.velocity_at(30.0), [-0.05, 0.0, 0.0]);
    assert_eq!(sph.velocity_at(80.0), [0.0; 3]);
    assert_eq!(sph.offset_at(130.0), [-3.0, 0.75, 0.0]);
    let mut r = refined(spec.clone(), vec![sph.clone()]);
    let n = 2usize;
    let p = PatchSpec::new([23.0, 3.0, 4.0], Dims::new(21, 19, 19), n);
    let id = r.add_patch(p, Some(0), PatchSchedule::ALWAYS).unwrap();
    let mut worst_lag: f64 = 0.0;
    for _ in 0..200 {
        r.step().unwrap();
        let s = r.patch_spec(id).unwrap();
        let off = sph.offset_at(r.time() as f64);
        for a in 0..3 {
            worst_lag = worst_lag.max((s.origin[a] - p.origin[a] - off[a]).abs() * n as f64);
        }
        let d = r.patch_diagnostics(id).unwrap().unwrap();
        assert!(d.first_non_finite.is_none(), "NaN at step {}", r.time());
    }
    // Where the path ends, at rest: the coarse geometry is the sphere
    // voxelised there, its wall velocity zero (a stale velocity would keep
    // pushing fluid through the Ladd term).
    let at_end = Geometry::voxelise(&spec, std::slice::from_ref(&sph), 200.0);
    let g = r.coarse().geometry();
    let differ = g.kind.iter().zip(&at_end.kind).filter(|(a, b)| a != b).count();
    println!(
        "waypoint patch: max lag {worst_lag:.2} fine cells (tolerance 0.5: rounding to the fine lattice), {differ} coarse cells differ from the end position"
    );
    assert!(worst_lag <= 0.5 + 1e-9);
    assert_eq!(differ, 0);
    assert_eq!(g.velocity, vec![[0.0; 3]]);
}

#[test]
fn a_patch_follows_a_body_swung_about_an_off_centre_pivot() {
    // A sphere on an arm of 5 cells from the pivot, turned by -90 degrees
    // about z over 200 steps: its centre swings from (20, 16.5, 6) to
    // (25, 11.5, 6) while the path's offset stays zero. A patch following
    // the offset alone would stay put and lose the body (its margin is 2
    // coarse cells; the centre moves 7.1).
    let spec = GridSpec::new(Dims::new(40, 24, 12), 0.6, Boundaries::closed());
    let shape = Shape::Sphere { center: [20.0, 16.5, 6.0], radius: 2.0 };
    let quarter = Waypoint::at(200.0, [0.0; 3]).turned([0.0, 0.0, -PI / 2.0]);
    let body = Obstacle::along(shape.clone(), vec![Waypoint::at(0.0, [0.0; 3]), quarter])
        .with_spin([0.0; 3], [20.0, 11.5, 6.0]);
    let end = body.centre_offset_at(200.0);
    println!("centre offset at the end {end:?} (expected [5, -5, 0])");
    assert!((end[0] - 5.0).abs() < 1e-12 && (end[1] + 5.0).abs() < 1e-12 && end[2].abs() < 1e-12);
    let mut r = refined(spec, vec![body.clone()]);
    let n = 2usize;
    let p = PatchSpec::new([16.0, 12.5, 2.0], Dims::new(17, 17, 17), n);
    let id = r.add_patch(p, Some(0), PatchSchedule::ALWAYS).unwrap();
    let (mut worst_lag, mut worst_margin): (f64, f64) = (0.0, f64::INFINITY);
    for _ in 0..200 {
        // A step from t places the patch for the body at t, then the body
        // moves on during the step.
        let t = r.time() as f64;
        r.step().unwrap();
        let s = r.patch_spec(id).unwrap();
        // The centre as the turned shape has it, not as centre_offset_at says.
        let c = body.shape_at(t).center();
        let (lo, hi) = body.shape_at(t + 1.0).bounds();
        for a in 0..3 {
            let moved = c[a] - shape.center()[a];
            worst_lag = worst_lag.max((s.origin[a] - p.origin[a] - moved).abs() * n as f64);
            let top = s.origin[a] + (s.dims.arr()[a] - 1) as f64 * s.spacing;
            worst_margin = worst_margin.min(lo[a] - s.origin[a]).min(top - hi[a]);
        }
        let d = r.patch_diagnostics(id).unwrap().unwrap();
        assert!(d.first_non_finite.is_none(), "NaN at step {}", r.time());
    }
    println!(
        "swung body: max lag {worst_lag:.2} fine cells (tolerance 0.5: rounding to the fine lattice), \
         smallest margin body-to-patch edge after each step {worst_margin:.2} coarse cells (must stay >= 1.71)"
    );
    assert!(worst_lag <= 0.5 + 1e-9);
    // 2 cells at the start, less the half fine cell (0.25 coarse) of
    // rounding and the centre's travel in one step (5 pi / 400 = 0.039).
    assert!(worst_margin >= 2.0 - 0.25 - 0.04);
}
