//! The early warning (negative populations, fast growth of max |u|) stops a
//! run that is going unstable before the NaN / Mach-1 check would, and names
//! the step, grid, cell and quantity. Stiff case: BGK at tau = 1/2 + 1e-4 on
//! thin doubly periodic shear layers; and the same on a patch.

use lbm::core::prelude::*;
use lbm::core::refine::{PatchSchedule, PatchSpec, Refined};
use std::f64::consts::PI;

fn shear_layers(n: usize, params: RunParams) -> Simulation<CpuBackend<D2Q9, f64>> {
    let spec = GridSpec::new(Dims::new(n, n, 1), 0.5001, Boundaries::periodic());
    let mut s = Simulation::new(CpuBackend::new(), spec, vec![], params).unwrap();
    let u0 = 0.05;
    s.set_equilibrium(|[x, y, _]| {
        let (x, y) = (x as f64 / n as f64, y as f64 / n as f64);
        let ux = if y <= 0.5 { u0 * (80.0 * (y - 0.25)).tanh() } else { u0 * (80.0 * (0.75 - y)).tanh() };
        (1.0, [ux, 0.05 * u0 * (2.0 * PI * (x + 0.25)).sin(), 0.0])
    })
    .unwrap();
    s
}

fn stop_step(e: &LbmError) -> u64 {
    match e {
        LbmError::Unstable { step, .. } => *step,
        other => panic!("not an instability: {other}"),
    }
}

#[test]
fn early_warning_fires_before_the_blow_up() {
    let params = RunParams { check_every: 10, ..Default::default() };
    let late = RunParams { min_population: f64::NEG_INFINITY, max_growth: f64::INFINITY, ..params };
    let early = shear_layers(64, params).run(5000).expect_err("BGK at tau = 0.5001 goes unstable");
    let plain = shear_layers(64, late).run(5000).expect_err("BGK at tau = 0.5001 goes unstable");
    println!("with the early warning: {early}");
    println!("NaN / Mach 1 check only: {plain}");
    match &early {
        LbmError::Unstable { grid, cell, quantity, .. } => {
            assert_eq!(*grid, GridId::Coarse);
            assert!(cell[0] < 64 && cell[1] < 64);
            assert!(quantity.contains("early warning"), "{quantity}");
        }
        e => panic!("{e}"),
    }
    assert!(stop_step(&early) < stop_step(&plain), "the warning must come first");
}

#[test]
fn a_failing_patch_is_named_with_its_cell() {
    // Push the rest population of one patch node below zero: the check must
    // stop with that patch, that node and the quantity.
    let spec = GridSpec::new(Dims::new(16, 12, 12), 0.8, Boundaries::periodic());
    let s = Simulation::new(
        CpuBackend::<D3Q19, f64>::new(),
        spec,
        vec![],
        RunParams { check_every: 5, ..Default::default() },
    )
    .unwrap();
    let mut r = Refined::new(s);
    r.add_patch(PatchSpec::new([2.0, 2.0, 2.0], Dims::new(9, 9, 9), 2), None, PatchSchedule::ALWAYS).unwrap();
    let id =
        r.add_patch(PatchSpec::new([8.0, 2.0, 2.0], Dims::new(11, 13, 9), 2), None, PatchSchedule::ALWAYS).unwrap();
    r.run(4).unwrap();
    let cell = [5usize, 6, 4];
    r.for_each_grid_mut(|b, g, spec, grid| {
        if g == GridId::Patch(id.0) {
            let mut f = b.download_populations(grid)?;
            f[spec.dims.idx(cell[0], cell[1], cell[2])] = -2.0;
            b.upload_populations(grid, &f)?;
        }
        Ok(())
    })
    .unwrap();
    let e = r.check_patches().expect_err("check must fire");
    println!("stopped: {e}");
    match e {
        LbmError::Unstable { step, grid, cell: at, quantity, .. } => {
            assert_eq!(step, 4);
            assert_eq!(grid, GridId::Patch(1));
            assert_eq!(at, cell);
            assert!(quantity.contains("population"), "{quantity}");
        }
        other => panic!("{other}"),
    }
}
