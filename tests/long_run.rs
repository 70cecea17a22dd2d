//! A long f32 run against f64: 1e5 steps of a periodic box holding a steady
//! Kolmogorov flow (force `F_x = F_0 sin(k y)`, so `u_x = F_0 / (nu k^2) sin(k y)`,
//! here 0.05 at its peak). Mass drift is reported for both; the f32 bound
//! (1e-4 relative, set before measuring) is the level at which a drifting
//! mean pressure would start to show in a long interactive run.

use lbm::core::prelude::*;
use std::f64::consts::PI;

fn spec_cells(n: usize) -> usize {
    n * n * n
}

fn drift<R: Real>(steps: u64) -> (f64, f64) {
    let n = 12usize;
    let spec = GridSpec::new(Dims::new(n, n, n), 0.6, Boundaries::periodic());
    let mut s = Simulation::new(
        CpuBackend::<D3Q19, R>::new(),
        spec,
        vec![],
        RunParams { check_every: 1000, ..Default::default() },
    )
    .unwrap();
    let k = 2.0 * PI / n as f64;
    let nu = GridSpec::viscosity_from_tau(0.6);
    let f0 = 0.05 * nu * k * k;
    let cells = spec_cells(n);
    let mut force = vec![R::zero(); 3 * cells];
    for i in 0..cells {
        let y = (i / n) % n;
        force[i] = R::from_f64(f0 * (k * y as f64).sin());
    }
    let (b, g, _) = s.parts_mut();
    b.set_force_field(g, Some(&force)).unwrap();
    let m0 = s.diagnostics().unwrap().mass;
    s.run(steps).unwrap();
    let d = s.diagnostics().unwrap();
    ((d.mass - m0) / m0, d.max_speed)
}

#[test]
fn long_f32_run_keeps_its_mass() {
    let steps = 100_000;
    let (d32, u32_) = drift::<f32>(steps);
    let (d64, u64_) = drift::<f64>(steps);
    println!(
        "{steps} steps, 12^3 periodic Kolmogorov flow: relative mass drift f32 {d32:+.3e}, f64 {d64:+.3e}; final max |u| {u32_:.5e} / {u64_:.5e}"
    );
    // f32 must still carry the same steady flow as f64 (round-off does not
    // accumulate in a steady state: 1e-4 relative), and that flow is the
    // Kolmogorov profile (peak 0.05, within 5 %: the lattice error of a sine
    // resolved by 12 nodes is a few per cent).
    assert!((u32_ / u64_ - 1.0).abs() < 1e-4, "f32 peak {u32_} vs f64 {u64_}");
    assert!((u64_ / 0.05 - 1.0).abs() < 0.05, "peak {u64_}");
    assert!(d32.abs() < 1e-4, "f32 drift {d32}");
    // f64 round-off: a few 1e-16 per step at most, coherently.
    assert!(d64.abs() < 1e-10, "f64 drift {d64}");
}
