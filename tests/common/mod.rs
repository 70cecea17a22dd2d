//! Helpers shared by the test files: initial states, analytic fields and
//! error norms. Every test is written against `Backend`, so the GPU backend
//! instantiates the same functions.
#![allow(dead_code)]

pub mod compare;
#[cfg(feature = "gpu")]
pub mod gpu;

use lbm::core::prelude::*;

/// A seeded xorshift generator of uniform numbers in `[0, 1)`.
pub fn unit_rng(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed | 1;
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Relative L2 error of `a` against `b`.
pub fn rel_l2(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    let den: f64 = b.iter().map(|y| y * y).sum();
    (num / den).sqrt()
}

/// Velocity component `a` of all cells as f64.
pub fn component<R: Real>(m: &MacroFields<R>, a: usize) -> Vec<f64> {
    m.u.iter().map(|v| v[a].to_f64()).collect()
}

/// Mass and momentum of one cell's populations.
pub fn moments<L: Lattice>(f: &[f64]) -> (f64, [f64; 3]) {
    let mut j = [0.0; 3];
    for q in 0..L::Q {
        for a in 0..3 {
            j[a] += L::E[q][a] as f64 * f[q];
        }
    }
    (f.iter().sum(), j)
}

/// One collision of one cell's populations with relaxation time `tau`, force
/// and operator `c`: on a 1-cell periodic grid streaming is the identity, so
/// a step is the collision alone.
pub fn collide_once<L: Lattice>(f: &[f64], tau: f64, force: [f64; 3], c: Collision) -> Vec<f64> {
    let b = CpuBackend::<L, f64>::new();
    let spec = GridSpec::new(Dims::new(1, 1, 1), tau, Boundaries::periodic()).with_collision(c);
    let mut g = b.create_grid(&spec, &Geometry::from_faces(&spec)).unwrap();
    b.upload_populations(&mut g, f).unwrap();
    b.stream_collide(&mut g, &StepParams::new(1.0 / tau, force)).unwrap();
    b.download_populations(&g).unwrap()
}
