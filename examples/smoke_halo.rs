//! How much of the smoke is a halo of tiny values: the Fig. 5 set-up of
//! `benches/fields.rs` (41^3, the sphere, the one-way patch, the scene's
//! box source and confinement), flow and smoke stepped together, with
//! `smoke.cutoff` off (`cutoff` 0) and at its default; a count of the
//! coarse, fine and 81^3 render-volume densities by size every 200 steps.
//!
//! `cargo run --release --example smoke_halo` (docs/performance.md,
//! "Smoke: the halo cut off").
#[path = "../benches/common/mod.rs"]
mod common;
use lbm::core::fields::FieldBackend;
use lbm::core::prelude::*;
use lbm::core::refine::PatchId;
use lbm::core::smoke::{ScalarGrid, SmokeParams, SmokeSource};

/// Nodes of `g` by the size of their value.
fn hist(name: &str, g: &ScalarGrid) {
    let mut c = [0usize; 6];
    for &v in &g.data {
        let k = if v == 0.0 {
            0
        } else if v < 1e-12 {
            1
        } else if v < 1e-6 {
            2
        } else if v < 1e-3 {
            3
        } else if v < 0.1 {
            4
        } else {
            5
        };
        c[k] += 1;
    }
    println!(
        "{name}: {} nodes: zero {}, <1e-12 {}, <1e-6 {}, <1e-3 {}, <0.1 {}, >=0.1 {}",
        g.data.len(),
        c[0],
        c[1],
        c[2],
        c[3],
        c[4],
        c[5]
    );
}

fn main() {
    for cutoff in [0.0, SmokeParams::default().cutoff] {
        println!("cutoff {cutoff:e}");
        run(cutoff);
    }
}

fn run(cutoff: f64) {
    let mut sim = common::fig5_paper(CpuBackend::<D3Q19, f32>::new());
    let spec = sim.coarse().spec().clone();
    let backend = sim.backend().clone();
    let source = SmokeSource { shape: Shape::Cuboid { min: [0.0, 15.0, 15.0], max: [2.0, 25.0, 25.0] }, density: 1.0 };
    let mut smoke =
        backend.create_smoke(&spec, vec![source], SmokeParams { cutoff, ..SmokeParams::default() }).unwrap();
    backend.smoke_apply_sources(&mut smoke).unwrap();
    let id = PatchId(0);
    for step in 1..=600 {
        sim.for_each_grid_mut(|b, _, s, g| b.vorticity_confinement(g, 0.005, s.spacing, 0)).unwrap();
        sim.step().unwrap();
        let fine = sim.patch_spec(id).cloned();
        backend.smoke_sync_patches(&mut smoke, &[fine]).unwrap();
        let patches = [(sim.patch_spec(id).unwrap(), sim.patch_grid(id).unwrap())];
        backend.smoke_advect(&mut smoke, sim.coarse().grid(), &patches, 1.0).unwrap();
        if step % 200 == 0 {
            println!("step {step}");
            hist("coarse", &backend.smoke_coarse(&smoke).unwrap());
            hist("fine", &backend.smoke_fine(&smoke, 0).unwrap().unwrap());
            hist("volume", &backend.smoke_resample(&smoke, 0.5).unwrap());
        }
    }
}
