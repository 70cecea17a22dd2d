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

fn benches(c: &mut Criterion) {
    bench_real::<f32>(c);
    bench_real::<f64>(c);
}

criterion_group!(stream_collide, benches);
criterion_main!(stream_collide);
