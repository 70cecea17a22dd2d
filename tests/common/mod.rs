//! Helpers shared by the test files: initial states, analytic fields and
//! error norms. Every test is written against `Backend`, so the GPU backend
//! instantiates the same functions.
#![allow(dead_code)]

use lbm::core::prelude::*;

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
