//! Results must be bit-identical for any rayon pool size: rows are
//! independent in the kernel and reductions combine per-row partials in row
//! order. A channel with a moving sphere, an inlet and an outlet touches
//! every kernel path (links, specials, refill).

use lbm::core::prelude::*;

fn run(threads: usize) -> (Vec<f32>, Diagnostics, Vec<[f64; 3]>) {
    let spec = GridSpec::new(
        Dims::new(33, 17, 15),
        0.62,
        Boundaries::closed().with(Face::XMin, FaceBc::inlet([0.05, 0.0, 0.0])).with(Face::XMax, FaceBc::Outflow),
    )
    .with_force([1e-6, 0.0, 0.0]);
    let sphere = Obstacle::moving(Shape::Sphere { center: [12.0, 8.0, 7.0], radius: 3.5 }, [0.02, 0.0, 0.0]);
    let b = CpuBackend::<D3Q19, f32>::with_threads(threads).unwrap();
    let mut s = Simulation::new(b, spec, vec![sphere], RunParams::default()).unwrap();
    s.run(150).unwrap();
    (s.populations().unwrap(), s.diagnostics().unwrap(), s.obstacle_forces().unwrap())
}

#[test]
fn one_and_two_threads_are_bit_identical() {
    let (f1, d1, o1) = run(1);
    let (f2, d2, o2) = run(2);
    let differing = f1.iter().zip(&f2).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    println!("populations differing in any bit: {differing} of {}; mass {} vs {}", f1.len(), d1.mass, d2.mass);
    assert_eq!(differing, 0);
    assert_eq!(d1, d2);
    assert_eq!(o1, o2);
}
