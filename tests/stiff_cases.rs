//! Stiff and extreme cases on both backends (issue 6, "Show"): the CPU and
//! the GPU flag the same instability at the same check, and inlet Mach
//! numbers 0.3, 0.4 and 0.5 are warned about or not as DESIGN.md says
//! (reject |u| >= c_s, warn above Mach 0.3) and then run.
//!
//! Every case runs on the CPU backend and, with the `gpu` feature, on the
//! wgpu backend (lavapipe in CI; with `LBM_REQUIRE_GPU=1` a missing adapter
//! fails the test instead of skipping it).

use lbm::core::grid::CS;
use lbm::core::prelude::*;
use lbm::core::refine::{PatchSchedule, PatchSpec, RefineBackend, Refined};
use std::f64::consts::PI;

type Cpu = CpuBackend<D3Q19, f32>;

/// Doubly periodic thin shear layers, extruded over 4 cells in z, BGK at
/// tau = 1/2 + 1e-4: nearly inviscid, so the layers roll up and BGK blows
/// up within a few hundred steps.
fn shear_layers<B: Backend<Lattice = D3Q19, Real = f32>>(b: B, n: usize) -> Simulation<B> {
    let spec = GridSpec::new(Dims::new(n, n, 4), 0.5001, Boundaries::periodic());
    let params = RunParams { check_every: 10, ..Default::default() };
    let mut s = Simulation::new(b, spec, vec![], params).unwrap();
    let u0 = 0.08;
    s.set_equilibrium(|[x, y, _]| {
        let (x, y) = (x as f64 / n as f64, y as f64 / n as f64);
        let ux = if y <= 0.5 { u0 * (80.0 * (y - 0.25)).tanh() } else { u0 * (80.0 * (0.75 - y)).tanh() };
        (1.0, [ux, 0.05 * u0 * (2.0 * PI * (x + 0.25)).sin(), 0.0])
    })
    .unwrap();
    s
}

/// The instability report of a run that must fail: (step, grid, cell, quantity).
fn unstable(e: LbmError) -> (u64, GridId, [usize; 3], String) {
    match e {
        LbmError::Unstable { step, grid, cell, quantity, .. } => (step, grid, cell, quantity),
        other => panic!("expected an instability, got: {other}"),
    }
}

fn same_instability_uniform<B: Backend<Lattice = D3Q19, Real = f32>>(b: B) {
    let name = b.name();
    let got = unstable(shear_layers(b, 48).run(4000).expect_err("BGK at tau = 0.5001 goes unstable"));
    let want = unstable(shear_layers(Cpu::new(), 48).run(4000).expect_err("BGK at tau = 0.5001 goes unstable"));
    println!("{name}: {got:?}\nCPU reference: {want:?}");
    // The check runs every 10 steps; the two backends round differently
    // (f32, other summation order) but the growth is fast enough that both
    // cross a threshold in the same interval and for the same reason. The
    // cell may differ (the layers are symmetric: several cells are equally
    // bad to rounding), so it is printed, not compared.
    assert_eq!((got.0, got.1, &got.3), (want.0, want.1, &want.3));
}

/// A patch over one shear layer, spanning the periodic z axis: the fine grid (tau_f = 2 (tau_c - 1/2) + 1/2
/// = 0.5002) is stiffer still and goes first, on both backends.
fn shear_with_patch<B: RefineBackend<Lattice = D3Q19, Real = f32>>(b: B) -> Refined<B> {
    let mut r = Refined::new(shear_layers(b, 32));
    r.add_patch(PatchSpec::new([4.0, 4.0, 0.0], Dims::new(49, 17, 8), 2), None, PatchSchedule::ALWAYS).unwrap();
    r
}

fn same_instability_refined<B: RefineBackend<Lattice = D3Q19, Real = f32>>(b: B) {
    let name = b.name();
    let got = unstable(shear_with_patch(b).run(4000).expect_err("goes unstable"));
    let want = unstable(shear_with_patch(Cpu::new()).run(4000).expect_err("goes unstable"));
    println!("{name}: {got:?}\nCPU reference: {want:?}");
    assert_eq!((got.0, got.1, &got.3), (want.0, want.1, &want.3));
}

/// Flow past a sphere with the inlet at `mach` c_s, tau = 0.6, 300 steps,
/// the fluid at rest at the start or already moving at the inlet velocity.
/// Returns the set-up warnings and the outcome (peak Mach at the end).
fn inlet_at_mach<B: Backend<Lattice = D3Q19, Real = f32>>(b: B, mach: f64, moving: bool) -> (Vec<String>, Result<f64>) {
    let u = mach * CS;
    let spec = GridSpec::new(
        Dims::new(32, 16, 16),
        0.6,
        Boundaries::closed()
            .with(Face::XMin, FaceBc::inlet([u, 0.0, 0.0]))
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
    );
    let sphere = Obstacle::fixed(Shape::Sphere { center: [10.0, 7.5, 7.5], radius: 3.0 });
    let params = RunParams { check_every: 10, ..Default::default() };
    let mut s = Simulation::new(b, spec, vec![sphere], params).unwrap();
    if moving {
        s.set_equilibrium(|_| (1.0, [u, 0.0, 0.0])).unwrap();
    }
    let warnings = s.warnings().to_vec();
    let out = s.run(300).and_then(|_| s.check()).map(|d| d.max_mach());
    (warnings, out)
}

fn mach_cases<B: Backend<Lattice = D3Q19, Real = f32> + Clone>(b: B) {
    for mach in [0.3, 0.4, 0.5] {
        for moving in [false, true] {
            let (w, out) = inlet_at_mach(b.clone(), mach, moving);
            let start = if moving { "moving" } else { "at rest" };
            println!("{}: inlet Mach {mach}, fluid {start} at t = 0: warnings {w:?}, outcome {out:?}", b.name());
            // DESIGN.md: a warning strictly above Mach 0.3, naming the face and the Mach number.
            if mach > 0.3 {
                assert_eq!(w.len(), 1, "{w:?}");
                assert!(w[0].contains("x_min") && w[0].contains(&format!("Mach {mach:.3}")), "{}", w[0]);
            } else {
                assert!(w.is_empty(), "{w:?}");
            }
            // The plug inflow develops into duct flow whose centreline speed
            // is about twice the mean (2.1 for a square duct), and the sphere
            // speeds it up further. So Mach 0.5 must pass c_s and be stopped
            // by the |u| check; Mach 0.3 peaks near 0.6 and runs; Mach 0.4 may
            // do either. Never a NaN: an instability is a clean stop.
            match &out {
                Ok(peak) => {
                    assert!(mach < 0.5, "inlet Mach {mach} ran with peak Mach {peak}");
                    assert!(*peak > mach && *peak < 1.0, "peak Mach {peak}");
                }
                Err(LbmError::Unstable { step, grid, quantity, .. }) => {
                    assert!(mach > 0.3, "inlet Mach 0.3 must run: {out:?}");
                    assert!(step % 10 == 0 && *grid == GridId::Coarse && quantity.starts_with("|u|"), "{out:?}");
                }
                Err(e) => panic!("inlet Mach {mach}: {e}"),
            }
            // The two backends reach the same outcome, stopped by the same
            // check quantity within one check interval: here |u| creeps over
            // c_s (unlike the fast blow-ups above, asserted to the step), so
            // the f32 rounding difference between the backends (3e-8 per
            // step, tests/conformance.rs) can put the crossing on either side
            // of a check.
            let (_, want) = inlet_at_mach(Cpu::new(), mach, moving);
            let at = |r: &Result<f64>| match r {
                Ok(_) => None,
                Err(LbmError::Unstable { step, quantity, .. }) => Some((*step, quantity.clone())),
                Err(e) => panic!("{e}"),
            };
            match (at(&out), at(&want)) {
                (None, None) => {}
                (Some((s1, q1)), Some((s2, q2))) => {
                    println!("  stopped at step {s1}, CPU reference at {s2}");
                    assert!(q1 == q2 && s1.abs_diff(s2) <= 10, "CPU reference: {want:?}");
                }
                _ => panic!("outcomes differ: {out:?}, CPU reference {want:?}"),
            }
        }
    }
    // And |u| >= c_s is refused at set-up, naming the face and the value.
    let spec =
        GridSpec::new(Dims::new(8, 8, 8), 0.6, Boundaries::closed().with(Face::XMin, FaceBc::inlet([CS, 0.0, 0.0])));
    let e = Simulation::new(b, spec, vec![], RunParams::default()).err().expect("Mach 1 inlet rejected").to_string();
    println!("Mach 1: {e}");
    assert!(e.contains("speed of sound"), "{e}");
}

#[test]
fn cpu_flags_the_same_instability_as_itself() {
    // The reference against itself: bit-identical runs, same step and cell.
    same_instability_uniform(Cpu::new());
}

#[test]
fn inlet_mach_cases_cpu() {
    mach_cases(Cpu::new());
}

#[cfg(feature = "gpu")]
mod gpu {
    #[test]
    fn gpu_flags_the_same_instability_at_the_same_check() {
        if let Some(b) = crate::common::gpu::plain() {
            super::same_instability_uniform(b.clone());
        }
    }

    #[test]
    fn gpu_flags_the_same_patch_instability_at_the_same_check() {
        if let Some(b) = crate::common::gpu::plain() {
            super::same_instability_refined(b.clone());
        }
    }

    #[test]
    fn inlet_mach_cases_gpu() {
        if let Some(b) = crate::common::gpu::plain() {
            super::mach_cases(b.clone());
        }
    }
}

#[test]
fn cpu_flags_the_same_patch_instability_as_itself() {
    same_instability_refined(Cpu::new());
}
