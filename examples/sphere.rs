//! Flow past a sphere in a channel: the main job until the scene CLI exists.
//! Prints drag and lift coefficients, mass drift and speed (MLUPS).
//!
//! `cargo run --release --example sphere -- [steps]`

use lbm::core::prelude::*;
use std::time::Instant;

fn main() -> Result<()> {
    let steps: u64 =
        std::env::args().nth(1).map_or(Ok(2000), |s| s.parse()).map_err(|e| LbmError::InvalidParameter {
            field: "steps",
            value: std::env::args().nth(1).unwrap_or_default(),
            reason: format!("{e}"),
        })?;
    let (nx, ny, nz) = (96, 48, 48);
    let u_in = 0.05;
    let radius = 6.0;
    let re = 60.0;
    let nu = u_in * 2.0 * radius / re;
    let tau = GridSpec::tau_from_viscosity(nu);
    let spec = GridSpec::new(
        Dims::new(nx, ny, nz),
        tau,
        Boundaries::closed().with(Face::XMin, FaceBc::inlet([u_in, 0.0, 0.0])).with(Face::XMax, FaceBc::Outflow),
    );
    let sphere = Obstacle::fixed(Shape::Sphere { center: [24.0, 23.5, 23.5], radius });
    let backend = CpuBackend::<D3Q19, f32>::new();
    println!("{}", backend.name());
    println!("channel {nx}x{ny}x{nz}, sphere r = {radius}, Re = {re}, u_in = {u_in}, tau = {tau:.4}, {steps} steps");
    let mut sim = Simulation::new(backend, spec, vec![sphere], RunParams::default())?;
    for w in sim.warnings() {
        println!("{w}");
    }
    sim.set_equilibrium(|_| (1.0, [u_in, 0.0, 0.0]))?;
    let m0 = sim.diagnostics()?.mass;
    let t0 = Instant::now();
    let report = (steps / 10).max(1);
    while sim.time() < steps {
        sim.run(report.min(steps - sim.time()))?;
        let f = sim.obstacle_forces()?[0];
        let area = std::f64::consts::PI * radius * radius;
        let cd = 2.0 * f[0] / (u_in * u_in * area);
        let cl = 2.0 * f[1].hypot(f[2]) / (u_in * u_in * area);
        println!("step {:6}  Cd {cd:8.4}  Cl {cl:8.2e}", sim.time());
    }
    let secs = t0.elapsed().as_secs_f64();
    let d = sim.diagnostics()?;
    println!(
        "mass drift {:+.3e} (open channel: inflow minus outflow), max Mach {:.3}",
        (d.mass - m0) / m0,
        d.max_mach()
    );
    println!("{:.1} MLUPS ({:.2} s)", (nx * ny * nz) as f64 * steps as f64 / secs / 1e6, secs);
    Ok(())
}
