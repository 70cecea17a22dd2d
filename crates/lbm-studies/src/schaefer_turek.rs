//! Schaefer and Turek's 2D-1 benchmark (1996): steady flow at Re = 20 past
//! a circular cylinder in a channel, with the parabolic inflow, on a D3Q19
//! slab one cell thick and periodic across (there are no 2-D scenes). The
//! channel is `4.1 D` high and `22 D` long, the cylinder's centre `2 D` from
//! the inlet and `2 D` above the lower wall (so slightly off the channel's
//! middle: the lift is small but not zero). Reference values: drag
//! coefficient 5.5795, lift coefficient 0.0106 (the benchmark's bounds are
//! 5.57-5.59 and 0.0104-0.0110).

use std::time::Instant;

use lbm_core::geometry::Walls;
use lbm_core::grid::InletProfile;
use lbm_core::prelude::*;

/// The benchmark's drag coefficient.
pub const CD_REF: f64 = 5.5795;
/// The benchmark's lift coefficient.
pub const CL_REF: f64 = 0.0106;
/// The default mean inflow velocity, lattice units (the parabola's peak is
/// 1.5 times it: Mach 0.13).
pub const U_MEAN: f64 = 0.05;

/// A measured run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BenchmarkRun {
    /// Cells across the cylinder's diameter.
    pub diameter: usize,
    /// Grid cells.
    pub cells: usize,
    /// Relaxation time.
    pub tau: f64,
    /// Mean inflow velocity, lattice units.
    pub u_mean: f64,
    /// Steps run.
    pub steps: u64,
    /// Drag coefficient `2 F_x / (U_mean^2 D)` per unit depth.
    pub cd: f64,
    /// Lift coefficient `2 F_y / (U_mean^2 D)` per unit depth.
    pub cl: f64,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// The benchmark with `d` cells across the cylinder on one uniform grid,
/// walls `walls` and mean inflow `u_mean` (lattice units; the viscosity
/// follows from Re = 20), run until the drag changes by less than `1e-6`
/// of itself over 1000 steps (at most `60 L / U` steps).
pub fn run(d: usize, walls: Walls, u_mean: f64) -> Result<BenchmarkRun> {
    let dd = d as f64;
    let (nx, ny) = ((22.0 * dd).round() as usize, (4.1 * dd).round() as usize);
    // Walls half a cell out: the channel is y in [-1/2, ny - 1/2], the
    // inlet nodes at x = 0.
    let h = ny as f64;
    let nu = u_mean * dd / 20.0;
    let tau = GridSpec::tau_from_viscosity(nu);
    let faces = Boundaries::periodic().with(Face::YMin, FaceBc::WALL).with(Face::YMax, FaceBc::WALL);
    let dims = Dims::new(nx, ny, 1);
    let profile = InletProfile::parabolic(&faces.faces, Face::XMin, dims);
    let boundaries = faces
        .with(Face::XMin, FaceBc::Inlet { velocity: [1.5 * u_mean, 0.0, 0.0], profile })
        .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 });
    let spec = GridSpec::new(dims, tau, boundaries);
    let (cx, cy) = (2.0 * dd, -0.5 + 2.0 * dd);
    let cylinder =
        Obstacle::fixed(Shape::Cylinder { a: [cx, cy, -0.5], b: [cx, cy, 0.5], radius: 0.5 * dd }).with_walls(walls);
    let mut s = Simulation::new(CpuBackend::<D3Q19, f64>::new(), spec, vec![cylinder], RunParams::default())?;
    // Start from the inflow profile everywhere (outside the cylinder).
    s.set_equilibrium(|p| {
        let y = p[1] as f64 + 0.5;
        (1.0, [6.0 * u_mean * y * (h - y) / (h * h), 0.0, 0.0])
    })?;
    let clock = Instant::now();
    let scale = 2.0 / (u_mean * u_mean * dd);
    let max_steps = (60.0 * nx as f64 / u_mean) as u64;
    let mut last = f64::NAN;
    let mut force = [0.0; 3];
    while s.time() < max_steps {
        s.run(1000)?;
        force = s.obstacle_forces()?[0];
        let cd = force[0] * scale;
        if (cd - last).abs() < 1e-6 * cd.abs() {
            break;
        }
        last = cd;
    }
    Ok(BenchmarkRun {
        diameter: d,
        cells: nx * ny,
        tau,
        u_mean,
        steps: s.time(),
        cd: force[0] * scale,
        cl: force[1] * scale,
        seconds: clock.elapsed().as_secs_f64(),
    })
}
