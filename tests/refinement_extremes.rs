//! Refinement at its edges: ratios up to 8 (tau_f = n (tau_c - 1/2) + 1/2
//! reaches 1.3 from 0.6 and 3.7 from 0.9),
//! a patch whose face cuts through an obstacle, a patch in a domain corner,
//! and the smallest allowed patch. Each must stay finite, and uniform flow
//! must stay uniform where nothing disturbs it.

use lbm::core::prelude::*;
use lbm::core::refine::{PatchSchedule, PatchSpec, Refined};

type B = CpuBackend<D3Q19, f64>;

fn max_dev(m: &MacroFields<f64>, u0: [f64; 3]) -> f64 {
    let mut e: f64 = 0.0;
    for (i, u) in m.u.iter().enumerate() {
        e = e.max((m.rho[i] - 1.0).abs());
        for a in 0..3 {
            e = e.max((u[a] - u0[a]).abs());
        }
    }
    e
}

#[test]
fn ratios_two_to_eight_keep_uniform_flow_uniform() {
    let u0 = [0.03, 0.01, -0.02];
    for (n, tau_c) in (2usize..=8).map(|n| (n, 0.6)).chain([(8, 0.9)]) {
        let spec = GridSpec::new(Dims::new(12, 10, 10), tau_c, Boundaries::periodic());
        let mut s = Simulation::new(B::new(), spec, vec![], RunParams::default()).unwrap();
        s.set_equilibrium(|_| (1.0, u0)).unwrap();
        let mut r = Refined::new(s);
        let id = r
            .add_patch(
                PatchSpec::new([3.0, 3.0, 3.0], Dims::new(2 * n + 1, 2 * n + 1, 2 * n + 1), n),
                None,
                PatchSchedule::ALWAYS,
            )
            .unwrap();
        r.run(10).unwrap();
        let tau_f = r.patch_spec(id).unwrap().tau;
        let e = max_dev(&r.patch_fields(id).unwrap().unwrap(), u0);
        println!(
            "n = {n}: tau_f = {tau_f:.2}, max deviation after 10 coarse steps {e:.2e} (tolerance 1e-13: f64 round-off)"
        );
        assert!(e < 1e-13);
    }
}

fn channel_with_sphere() -> Refined<B> {
    let spec = GridSpec::new(
        Dims::new(24, 14, 14),
        0.6,
        Boundaries::closed()
            .with(Face::XMin, FaceBc::inlet([0.04, 0.0, 0.0]))
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
    );
    let sphere = Obstacle::fixed(Shape::Sphere { center: [10.0, 6.5, 6.5], radius: 3.0 });
    let mut s =
        Simulation::new(B::new(), spec, vec![sphere], RunParams { check_every: 10, ..Default::default() }).unwrap();
    s.set_equilibrium(|_| (1.0, [0.04, 0.0, 0.0])).unwrap();
    Refined::new(s)
}

fn run_finite(mut r: Refined<B>, spec: PatchSpec, what: &str) {
    let id = r.add_patch(spec, None, PatchSchedule::ALWAYS).unwrap();
    // The early warning runs on the patch every 10 steps: it would stop the run.
    r.run(200).unwrap();
    let d = r.patch_diagnostics(id).unwrap().unwrap();
    let solid = r.patch_geometry(id).unwrap().kind.iter().filter(|&&k| CellKind::from_u8(k).is_solid()).count();
    println!(
        "{what}: {} fluid nodes, {solid} solid, max Mach {:.3}, min population {:.4}",
        d.fluid_cells,
        d.max_mach(),
        d.min_population
    );
    assert!(d.first_non_finite.is_none() && d.max_mach() < 0.3);
}

#[test]
fn a_patch_face_cutting_through_the_sphere() {
    // The patch's x_max face runs through the sphere's centre plane.
    run_finite(
        channel_with_sphere(),
        PatchSpec::new([4.0, 2.0, 2.0], Dims::new(13, 20, 20), 2),
        "face through the sphere",
    );
}

#[test]
fn a_patch_in_a_domain_corner() {
    // Meets the y_min and z_min walls (first node half a fine cell inside them) and the inlet side.
    let n = 2usize;
    let off = -0.5 + 0.5 / n as f64;
    run_finite(channel_with_sphere(), PatchSpec::new([2.0, off, off], Dims::new(9, 9, 9), n), "corner patch");
}

#[test]
fn the_smallest_patch() {
    // Three nodes per axis: one interior node between two interface layers.
    run_finite(channel_with_sphere(), PatchSpec::new([16.0, 6.0, 6.0], Dims::new(3, 3, 3), 2), "3x3x3 patch");
}

#[test]
fn a_ratio_eight_patch_on_the_sphere_stays_finite() {
    // 25^3 fine nodes at n = 8 over [6, 9] x [5, 8]^2, holding part of the sphere.
    run_finite(
        channel_with_sphere(),
        PatchSpec::new([6.0, 5.0, 5.0], Dims::new(25, 25, 25), 8),
        "n = 8 patch on the sphere",
    );
}
