//! The WGSL references of the equilibrium and Guo's source
//! (`shaders/shared/common.wgsl`: `feq`, `feq_shifted`, `guo_source`, which
//! every kernel calls) evaluated on the device and compared directly with
//! the Rust references of `lbm_core::backend` on random `(rho, u, F)`:
//! with the f32 functions (same operation order) and with `feq` in f64.
//!
//! Tolerance: each function is about ten f32 operations on values of at
//! most ~1.5 w_q; the GPU compiler may contract a * b + c into an FMA,
//! which rounds differently: 1e-6 w_q (~17 ulps of w_q) against either
//! reference. Without an adapter the test skips, unless `LBM_REQUIRE_GPU=1`.
#![cfg(feature = "gpu")]

use crate::common;

use common::unit_rng;
use lbm::core::backend::{feq, feq_shifted, guo_source};
use lbm::core::lattice::{D3Q19, Lattice};

#[test]
fn wgsl_equilibrium_and_source_match_the_rust_references() {
    let Some(b) = common::gpu::plain() else { return };
    let mut r = unit_rng(17);
    let mut s = || 2.0 * r() - 1.0;
    // rho in 1 +- 10 %, |u_a| <= 0.15, |F_a| <= 1e-3: past what a stable run holds.
    let cases: Vec<[f32; 7]> = (0..4096)
        .map(|_| {
            let c = [1.0 + 0.1 * s(), 0.15 * s(), 0.15 * s(), 0.15 * s(), 1e-3 * s(), 1e-3 * s(), 1e-3 * s()];
            c.map(|v| v as f32)
        })
        .collect();
    let got = b.equilibrium_probe(&cases).expect("probe runs");
    assert_eq!(got.len(), 3 * 19 * cases.len());
    let mut worst = [0.0f64; 5];
    for (i, c) in cases.iter().enumerate() {
        let (rho, u, force) = (c[0], [c[1], c[2], c[3]], [c[4], c[5], c[6]]);
        let (rho64, u64, f64_) = (rho as f64, u.map(f64::from), force.map(f64::from));
        let o = &got[3 * 19 * i..3 * 19 * (i + 1)];
        for q in 0..19 {
            let w = D3Q19::W[q];
            let d = |a: f32, b: f64| (a as f64 - b).abs() / w;
            worst[0] = worst[0].max(d(o[q], feq::<D3Q19, f32>(q, rho, u) as f64));
            worst[1] = worst[1].max(d(o[q], feq::<D3Q19, f64>(q, rho64, u64)));
            worst[2] = worst[2].max(d(o[19 + q], feq_shifted::<D3Q19, f32>(q, rho - 1.0, u) as f64));
            worst[3] = worst[3].max(d(o[19 + q], feq::<D3Q19, f64>(q, rho64, u64) - w));
            worst[4] = worst[4].max(d(o[38 + q], guo_source::<D3Q19, f64>(q, u64, f64_)));
        }
    }
    let names = [
        "feq vs Rust f32",
        "feq vs Rust f64",
        "feq_shifted vs Rust f32",
        "feq_shifted vs feq f64 - w",
        "guo_source vs Rust f64",
    ];
    for (n, w) in names.iter().zip(worst) {
        println!("WGSL {n}: max |diff| / w_q {w:.3e} (tolerance 1e-6)");
    }
    for (n, w) in names.iter().zip(worst) {
        assert!(w <= 1e-6, "WGSL {n}: {w:e} > 1e-6");
    }
}
