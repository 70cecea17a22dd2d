//! Momentum exchange: in a periodic box driven by a uniform body force past
//! a fixed sphere, the steady drag on the sphere must balance the total force
//! put into the fluid (no other walls can take momentum).

use lbm::core::prelude::*;

#[test]
fn drag_balances_the_driving_force() {
    let n = 20usize;
    let fx = 2e-6;
    let spec = GridSpec::new(Dims::new(n, n, n), 0.8, Boundaries::periodic()).with_force([fx, 0.0, 0.0]);
    let sphere = Obstacle::fixed(Shape::Sphere { center: [9.3, 9.6, 9.5], radius: 3.6 });
    let mut s = Simulation::new(CpuBackend::<D3Q19, f64>::new(), spec, vec![sphere], RunParams::default()).unwrap();
    let fluid = s.geometry().fluid_cells() as f64;
    let mut drag = 0.0;
    for _ in 0..60 {
        s.run(200).unwrap();
        let d = s.obstacle_forces().unwrap()[0][0];
        let settled = (d - drag).abs() < 1e-5 * d.abs();
        drag = d;
        if settled {
            break;
        }
    }
    let input = fx * fluid;
    let rel = (drag / input - 1.0).abs();
    let lift = s.obstacle_forces().unwrap()[0];
    println!(
        "after {} steps: drag {drag:.6e}, body force x fluid cells {input:.6e}, rel diff {rel:.2e} (tolerance 1e-3); side forces {:.2e} {:.2e}",
        s.time(),
        lift[1],
        lift[2]
    );
    // Steady state to 1e-5 relative per 200 steps leaves well under 1e-3 imbalance.
    assert!(rel < 1e-3);
}
