//! Stream-collide throughput (MLUPS) of the CPU backend on a periodic
//! D3Q19 box: the kernel alone, as lbmpy's "kernel only" figure.
//!
//! `cargo bench --bench stream_collide`; sizes via `LBM_BENCH_SIZES=64,128`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use lbm::core::prelude::*;
use std::time::Duration;

fn sizes() -> Vec<usize> {
    std::env::var("LBM_BENCH_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|v| v.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![64, 128, 256])
}

fn bench_real<R: Real>(c: &mut Criterion) {
    let mut g = c.benchmark_group(format!("stream_collide_d3q19_{}", R::NAME));
    g.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    for n in sizes() {
        let spec = GridSpec::new(Dims::new(n, n, n), 0.6, Boundaries::periodic());
        let b = CpuBackend::<D3Q19, R>::new();
        let mut grid = b.create_grid(&spec, &Geometry::from_faces(&spec)).unwrap();
        let p = StepParams::<R>::from_spec(&spec);
        g.throughput(Throughput::Elements(spec.dims.cells() as u64));
        g.bench_function(BenchmarkId::new("periodic", format!("{n}^3")), |bch| {
            bch.iter(|| {
                b.stream_collide(&mut grid, &p).unwrap();
                b.sync().unwrap();
            })
        });
    }
    g.finish();
}

/// Each collision operator on the same state, and BGK with the fast path
/// and TRT with the fast path off (`CpuBackend::generic_kernels`), at one size (`LBM_BENCH_OPERATOR_SIZE`,
/// default 128): the fast path's gain and what TRT and regularised BGK cost.
fn bench_operators(c: &mut Criterion) {
    let n = std::env::var("LBM_BENCH_OPERATOR_SIZE").ok().and_then(|v| v.parse().ok()).unwrap_or(128);
    let mut g = c.benchmark_group("stream_collide_d3q19_f32_operators");
    g.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    let base = GridSpec::new(Dims::new(n, n, n), 0.6, Boundaries::periodic());
    let cases = [
        ("bgk_fast", Collision::Bgk, CpuBackend::<D3Q19, f32>::new()),
        ("bgk_generic", Collision::Bgk, CpuBackend::new().generic_kernels()),
        ("trt_fast", Collision::Trt { magic: 0.25 }, CpuBackend::new()),
        ("trt_generic", Collision::Trt { magic: 0.25 }, CpuBackend::new().generic_kernels()),
        ("regularized_fast", Collision::Regularized, CpuBackend::new()),
        ("regularized_generic", Collision::Regularized, CpuBackend::new().generic_kernels()),
    ];
    for (name, collision, b) in cases {
        let spec = base.clone().with_collision(collision);
        let mut grid = b.create_grid(&spec, &Geometry::from_faces(&spec)).unwrap();
        let p = StepParams::<f32>::from_spec(&spec);
        g.throughput(Throughput::Elements(spec.dims.cells() as u64));
        g.bench_function(BenchmarkId::new(name, format!("{n}^3")), |bch| {
            bch.iter(|| {
                b.stream_collide(&mut grid, &p).unwrap();
                b.sync().unwrap();
            })
        });
    }
    g.finish();
}

fn benches(c: &mut Criterion) {
    bench_real::<f32>(c);
    bench_real::<f64>(c);
    bench_operators(c);
}

criterion_group!(stream_collide, benches);
criterion_main!(stream_collide);
