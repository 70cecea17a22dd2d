//! Circular Couette flow: an inner cylinder spinning in fluid inside a fixed
//! outer cylinder (a tube), both axes along z, in a slab one cell thick and
//! periodic in z. It validates the spinning wall (the wall velocity
//! `omega x r` taken at each link where it meets the wall) and curved walls
//! on the CPU: the steady azimuthal velocity against [`Couette`]. Run by
//! `tests/validation.rs` and the `couette` example, which writes the table
//! of docs/accuracy.md.

use std::f64::consts::PI;
use std::time::Instant;

use lbm_core::geometry::Walls;
use lbm_core::prelude::*;

use crate::cases::Couette;

/// Relaxation time (nu = 1/10).
pub const TAU: f64 = 0.8;
/// Speed of the inner cylinder's wall, lattice units.
pub const RIM_SPEED: f64 = 0.01;

/// A measured Couette run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CouetteRun {
    /// Cells across the gap, `r2 - r1`.
    pub gap: usize,
    /// Grid cells.
    pub cells: usize,
    /// Steps to the steady state.
    pub steps: u64,
    /// Largest `|u_theta - u(r)|` over the fluid nodes, over the rim speed.
    pub max_error: f64,
    /// `sqrt(sum (u_theta - u)^2 / sum u^2)` over the fluid nodes.
    pub l2_error: f64,
    /// Largest radial velocity, over the rim speed (0 for the exact flow).
    pub max_radial: f64,
    /// Wall-clock seconds of the run.
    pub seconds: f64,
    /// Relative change of the fluid's mass over the run (interpolated
    /// walls do not conserve mass; half-way bounce-back does).
    pub mass_change: f64,
}

/// The flow with `gap` cells between the cylinders (`r1 = gap / 2`,
/// `r2 = 3 gap / 2`), the axis off the lattice at `(c + 0.31, c + 0.17)`,
/// run from rest for 25 e-folds of the gap's slowest viscous mode.
pub fn run(gap: usize, walls: Walls) -> Result<CouetteRun> {
    let (r1, r2) = (0.5 * gap as f64, 1.5 * gap as f64);
    let rim = 2.5;
    let n = (2.0 * (r2 + rim)).ceil() as usize + 3;
    let c = [0.5 * (n as f64 - 1.0) + 0.31, 0.5 * (n as f64 - 1.0) + 0.17];
    let flow = Couette { r1, r2, omega: RIM_SPEED / r1 };
    let spec = GridSpec::new(Dims::new(n, n, 1), TAU, Boundaries::periodic());
    let (a, b) = ([c[0], c[1], -0.5], [c[0], c[1], 0.5]);
    let inner = Obstacle::fixed(Shape::Cylinder { a, b, radius: r1 })
        .with_walls(walls)
        .with_spin([0.0, 0.0, flow.omega], [c[0], c[1], 0.0]);
    let outer = Obstacle::fixed(Shape::Tube { a, b, inner: r2, outer: r2 + rim }).with_walls(walls);
    let mut s = Simulation::new(CpuBackend::<D3Q19, f64>::new(), spec, vec![inner, outer], RunParams::default())?;
    let nodes: Vec<(usize, [f64; 2], f64)> = (0..n * n)
        .filter_map(|i| {
            let d = [(i % n) as f64 - c[0], (i / n) as f64 - c[1]];
            let r = d[0].hypot(d[1]);
            (r > r1 && r < r2 && !s.geometry().kind_at(i).is_solid()).then_some((i, d, r))
        })
        .collect();
    let clock = Instant::now();
    // Long enough for the slowest mode of the gap, exp(-nu (pi / gap)^2 t),
    // to decay 25 times e-fold: what is left is the lattice's own error.
    let nu = GridSpec::viscosity_from_tau(TAU);
    let steps = (25.0 * (gap * gap) as f64 / (PI * PI * nu) / 500.0).ceil() as u64 * 500;
    let fluid: Vec<usize> = (0..n * n).filter(|&i| !s.geometry().kind_at(i).is_solid()).collect();
    let mass = |f: &MacroFields<f64>| -> f64 { fluid.iter().map(|&i| f.rho[i]).sum() };
    let mass0 = mass(&s.fields()?);
    s.run(steps)?;
    let f = s.fields()?;
    let mass1 = mass(&f);
    let mut last: Vec<f64> = vec![0.0; nodes.len()];
    let mut radial = vec![0.0; nodes.len()];
    for (k, &(i, d, r)) in nodes.iter().enumerate() {
        let u = f.u[i];
        last[k] = (-d[1] * u[0] + d[0] * u[1]) / r;
        radial[k] = (d[0] * u[0] + d[1] * u[1]) / r;
    }
    let (mut worst, mut num, mut den) = (0.0f64, 0.0, 0.0);
    for (k, &(_, _, r)) in nodes.iter().enumerate() {
        let e = last[k] - flow.velocity(r);
        worst = worst.max(e.abs());
        num += e * e;
        den += flow.velocity(r).powi(2);
    }
    Ok(CouetteRun {
        gap,
        cells: n * n,
        steps: s.time(),
        max_error: worst / RIM_SPEED,
        l2_error: (num / den).sqrt(),
        max_radial: radial.iter().fold(0.0f64, |m, v| m.max(v.abs())) / RIM_SPEED,
        seconds: clock.elapsed().as_secs_f64(),
        mass_change: mass1 / mass0 - 1.0,
    })
}
