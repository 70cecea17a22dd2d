//! The paper's Fig. 5 set-up, shared by the CPU and GPU benches: a 41^3
//! channel (velocity inlet 0.05 at x_min, fixed-density outlet at x_max,
//! walls elsewhere), a sphere of radius 4 in the middle, and one 35x33x33
//! patch at ratio 2 around it (two-way, or the paper's one-way), optionally
//! with a second level inside it.
#![allow(dead_code)]

use lbm::core::prelude::*;
use lbm::core::refine::{PatchSchedule, PatchSpec, RefineBackend, Refined};

/// Inlet velocity, lattice units.
pub const U_IN: f64 = 0.05;

/// Cell updates of one refined coarse step: the coarse grid once, the patch twice.
pub const FIG5_CELL_UPDATES: u64 = 41u64.pow(3) + 2 * 35 * 33 * 33;

/// A cubic channel of `n` cells with relaxation time `tau`.
pub fn channel(n: usize, tau: f64) -> GridSpec {
    GridSpec::new(
        Dims::new(n, n, n),
        tau,
        Boundaries::closed()
            .with(Face::XMin, FaceBc::inlet([U_IN, 0.0, 0.0]))
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
    )
}

/// The channel at `n` cells with a sphere of `radius` at its centre
/// `center`, started from the inlet's uniform flow.
pub fn channel_sim<B: Backend>(b: B, n: usize, tau: f64, center: f64, radius: f64) -> Simulation<B> {
    let sphere = Obstacle::fixed(Shape::Sphere { center: [center; 3], radius });
    let mut s = Simulation::new(b, channel(n, tau), vec![sphere], RunParams::default()).unwrap();
    s.set_equilibrium(|_| (1.0, [U_IN, 0.0, 0.0])).unwrap();
    s
}

/// Fig. 5: 41^3 coarse, tau 0.6, the patch at [11.5, 12, 12], two-way
/// coupled (the project's normal mode).
pub fn fig5_refined<B: RefineBackend>(b: B) -> Refined<B> {
    fig5_with(b, PatchSpec::new(FIG5_ORIGIN, FIG5_DIMS, 2))
}

/// Fig. 5 as the paper ran it: one-way, trilinear populations.
pub fn fig5_paper<B: RefineBackend>(b: B) -> Refined<B> {
    fig5_with(b, PatchSpec::paper(FIG5_ORIGIN, FIG5_DIMS, 2))
}

/// Fig. 5 with a second level: inside the patch, a 45x41x41 ratio-2 patch
/// over x 15..26, y and z 15..25 around the sphere (spacing 1/4), both two-way.
pub fn fig5_two_level<B: RefineBackend>(b: B) -> Refined<B> {
    let mut r = fig5_refined(b);
    let outer = lbm::core::refine::PatchId(0);
    r.add_nested(Some(outer), PatchSpec::new([15.0; 3], Dims::new(45, 41, 41), 2), None, PatchSchedule::ALWAYS)
        .unwrap();
    r
}

/// Cell updates of one coarse step of [`fig5_two_level`].
pub const FIG5_TWO_LEVEL_CELL_UPDATES: u64 = FIG5_CELL_UPDATES + 4 * 45 * 41 * 41;

const FIG5_ORIGIN: [f64; 3] = [11.5, 12.0, 12.0];
const FIG5_DIMS: Dims = Dims::new(35, 33, 33);

fn fig5_with<B: RefineBackend>(b: B, p: PatchSpec) -> Refined<B> {
    let mut r = Refined::new(channel_sim(b, 41, 0.6, 20.0, 4.0));
    r.add_patch(p, None, PatchSchedule::ALWAYS).unwrap();
    r
}
