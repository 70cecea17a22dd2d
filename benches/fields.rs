//! The CPU field stages on the Fig. 5 set-up (41^3 coarse, the sphere, the
//! paper's one-way 35x33x33 patch, as `scenes/fig5.toml`), after 150 coarse
//! steps from the inlet's uniform flow so the velocity has a wake to curl:
//!
//! - `vorticity_confinement`: the backend's stage on every grid (its
//!   velocity from the populations, `eps h (N x omega)`, the force field
//!   set), as the scene pipeline calls it before each step;
//! - `confinement_force`: the force alone from a velocity already at hand
//!   (the coarse grid);
//! - `smoke_advect`: the backend's smoke step on both grids (the velocity
//!   sampler built from the grids, then the semi-Lagrangian step), with the
//!   scene's box source after 400 steps of advection (the flow held at
//!   its step-150 state), so the smoke has reached the sphere (0.05 cells
//!   per step over the 18 cells from the source);
//! - `resample`: that smoke blended onto the render volume at spacing 1/2
//!   (81^3 voxels, what a Fig. 5 frame renders);
//! - `light_volume`: the light reaching every voxel of that volume through
//!   the smoke (`render::light_volume`, the first part of every frame);
//! - `render_512`: the frame itself, 512x512 from the scene pipeline's
//!   default camera, the light volume included (pixels per second).
//!
//! Cells (nodes) per second. `cargo bench --bench fields`

mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use lbm::core::fields::FieldBackend;
use lbm::core::prelude::*;
use lbm::core::refine::{PatchId, Refined};
use lbm::core::render::{Camera, Light, RenderParams, light_volume};
use lbm::core::smoke::{SmokeParams, SmokeSource};
use lbm::core::vorticity::confinement_force;
use std::time::Duration;

/// Confinement strength of `scenes/fig5.toml`.
const EPS: f64 = 0.005;

fn advance(sim: &mut Refined<CpuBackend<D3Q19, f32>>, steps: usize) {
    for _ in 0..steps {
        sim.for_each_grid_mut(|b, _, spec, g| b.vorticity_confinement(g, EPS, spec.spacing, 0)).unwrap();
        sim.step().unwrap();
    }
}

fn bench(c: &mut Criterion) {
    let mut sim = common::fig5_paper(CpuBackend::<D3Q19, f32>::new());
    advance(&mut sim, 150);
    let id = PatchId(0);
    let cells = (sim.coarse().spec().dims.cells() + sim.patch_spec(id).expect("the patch").dims.cells()) as u64;

    let mut g = c.benchmark_group("fields_f32");
    g.sample_size(20).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    g.throughput(Throughput::Elements(cells));
    g.bench_function("vorticity_confinement", |b| {
        b.iter(|| sim.for_each_grid_mut(|b, _, spec, g| b.vorticity_confinement(g, EPS, spec.spacing, 0)).unwrap())
    });

    let spec = sim.coarse().spec().clone();
    let m = sim.coarse().fields().unwrap();
    let solid = sim.coarse().geometry().solid_mask();
    g.throughput(Throughput::Elements(spec.dims.cells() as u64));
    g.bench_function("confinement_force", |b| {
        b.iter(|| confinement_force(spec.dims, &m.u, &solid, [false; 3], EPS, 1.0))
    });

    let backend = sim.backend();
    let source = SmokeSource { shape: Shape::Cuboid { min: [0.0, 15.0, 15.0], max: [2.0, 25.0, 25.0] }, density: 1.0 };
    let mut smoke = backend.create_smoke(&spec, vec![source], SmokeParams::default()).unwrap();
    backend.smoke_apply_sources(&mut smoke).unwrap();
    let fine = sim.patch_spec(id).cloned();
    backend.smoke_sync_patches(&mut smoke, &[fine]).unwrap();
    let patches = [(sim.patch_spec(id).unwrap(), sim.patch_grid(id).unwrap())];
    let coarse = sim.coarse().grid();
    for _ in 0..400 {
        backend.smoke_advect(&mut smoke, coarse, &patches, 1.0).unwrap();
    }
    g.throughput(Throughput::Elements(cells));
    g.bench_function("smoke_advect", |b| b.iter(|| backend.smoke_advect(&mut smoke, coarse, &patches, 1.0).unwrap()));

    let vol = backend.smoke_resample(&smoke, 0.5).unwrap();
    g.throughput(Throughput::Elements(vol.dims.cells() as u64));
    g.bench_function("resample", |b| b.iter(|| backend.smoke_resample(&smoke, 0.5).unwrap()));
    // The pipeline's default view of the domain box (`lbm_scene::check`).
    let hi = spec.dims.arr().map(|n| n as f64 - 0.5);
    let camera = Camera::framing([-0.5; 3], hi, [0.2, -0.6, -2.2], 40.0, 512, 512, 0.92);
    let sphere = [Shape::Sphere { center: [20.0; 3], radius: 4.0 }];
    // The CPU renderer keeps nothing between frames.
    let () = backend.create_renderer().unwrap();
    g.bench_function("light_volume", |b| {
        b.iter(|| light_volume(&vol, &sphere, &Light::default(), RenderParams::default().extinction))
    });
    g.throughput(Throughput::Elements(512 * 512));
    g.bench_function("render_512", |b| {
        b.iter(|| backend.render(&mut (), &vol, &sphere, &camera, &Light::default(), &RenderParams::default()).unwrap())
    });
    g.finish();
}

criterion_group!(fields, bench);
criterion_main!(fields);
