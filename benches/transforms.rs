//! The interface transforms of the CPU backend on one face buffer the size
//! of the Fig. 5 patch's interface (35x33x33, its outer layer: 6,532
//! nodes): the rescaling (eq. 4) with each operator, temporal
//! interpolation (eq. 1) and the spatial interpolation (eq. 2, trilinear,
//! and the moment mode). Nodes per second. Then the two-way restriction
//! (fine to coarse) of the Fig. 5 picture scene's patch (65x37x37, n = 2,
//! on a 64x32x32 coarse grid), with and without Lagrava's filter: restricted
//! coarse nodes per second.
//!
//! `cargo bench --bench transforms`

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use lbm::core::prelude::*;
use lbm::core::refine::{
    FaceLayout, InterpMode, PatchSpec, RefineBackend, Rescale, TimeLevel, fine_spec, restrict_layout,
};
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let b = CpuBackend::<D3Q19, f32>::new();
    let coarse = GridSpec::new(Dims::new(41, 41, 41), 0.6, Boundaries::periodic()).with_force([1e-5, 0.0, 0.0]);
    let patch = PatchSpec::new([3.0, 4.0, 4.0], Dims::new(35, 33, 33), 2);
    let fine = fine_spec(&coarse, &patch).unwrap();
    let layout = FaceLayout::interface(&fine);
    let m = layout.len();
    let mut g = c.benchmark_group("interface_transforms_f32");
    g.sample_size(20).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    g.throughput(Throughput::Elements(m as u64));
    // Near-equilibrium values with a non-equilibrium part, as a face holds.
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    let mut noise = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let values: Vec<f32> = (0..19 * m).map(|i| (D3Q19::W[i / m] * (1.0 + 0.02 * noise())) as f32).collect();
    for (name, collision) in
        [("bgk", Collision::Bgk), ("trt", Collision::Trt { magic: 0.25 }), ("regularized", Collision::Regularized)]
    {
        let r = Rescale::for_collision(&collision, coarse.tau, 2, coarse.force);
        let mut face = b.create_face_buffer(&layout).unwrap();
        b.upload_face(&mut face, &values).unwrap();
        g.bench_function(BenchmarkId::new("rescale", name), |bch| bch.iter(|| b.rescale(&mut face, &r).unwrap()));
    }
    let (mut a, mut z, mut out) = (
        b.create_face_buffer(&layout).unwrap(),
        b.create_face_buffer(&layout).unwrap(),
        b.create_face_buffer(&layout).unwrap(),
    );
    b.upload_face(&mut a, &values).unwrap();
    b.upload_face(&mut z, &values).unwrap();
    g.bench_function("temporal", |bch| bch.iter(|| b.temporal_interp(&a, &z, 0.5, &mut out).unwrap()));
    let grid = b.create_grid(&coarse, &Geometry::from_faces(&coarse)).unwrap();
    for (name, mode) in [("populations", InterpMode::Populations), ("moments", InterpMode::Moments)] {
        let mut face = b.create_face_buffer(&layout).unwrap();
        g.bench_function(BenchmarkId::new("spatial", name), |bch| {
            bch.iter(|| b.spatial_interp(&grid, TimeLevel::Current, mode, &mut face).unwrap())
        });
    }
    g.finish();
    restriction(c, &b, &mut noise);
}

fn restriction(c: &mut Criterion, b: &CpuBackend<D3Q19, f32>, noise: &mut impl FnMut() -> f64) {
    let coarse = GridSpec::new(Dims::new(64, 32, 32), 0.504, Boundaries::periodic()).with_force([1e-6, 0.0, 0.0]);
    let patch = PatchSpec::new([8.0, 6.5, 6.5], Dims::new(65, 37, 37), 2);
    let fine = fine_spec(&coarse, &patch).unwrap();
    let (cg, fg) = (Geometry::from_faces(&coarse), Geometry::from_faces(&fine));
    let layout = restrict_layout(&coarse, &cg, &fine, &fg);
    let mut coarse_grid = b.create_grid(&coarse, &cg).unwrap();
    let mut fine_grid = b.create_grid(&fine, &fg).unwrap();
    let n = fine.dims.cells();
    let f: Vec<f32> = (0..19 * n).map(|i| (D3Q19::W[i / n] * (1.0 + 0.02 * noise())) as f32).collect();
    // Both buffers hold a state with a non-equilibrium part: the restriction
    // reads the previous one.
    b.upload_populations(&mut fine_grid, &f).unwrap();
    b.stream_collide(&mut fine_grid, &StepParams::from_spec(&fine)).unwrap();
    let r = Rescale::fine_to_coarse(&coarse.collision, coarse.tau, 2, coarse.force);
    let p = StepParams::from_spec(&coarse);
    let mut g = c.benchmark_group("restriction_f32");
    g.sample_size(20).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    g.throughput(Throughput::Elements(layout.len() as u64));
    for (name, mode) in [("moments", InterpMode::Moments), ("filtered", InterpMode::FilteredMoments)] {
        let mut target = b.create_face_buffer(&layout).unwrap();
        g.bench_function(BenchmarkId::new("restrict_65x37x37_n2", name), |bch| {
            bch.iter(|| b.restrict(&fine_grid, mode, &r, &mut coarse_grid, &mut target, &p).unwrap())
        });
    }
    g.finish();
}

criterion_group!(transforms, bench);
criterion_main!(transforms);
