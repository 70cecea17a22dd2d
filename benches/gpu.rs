//! The wgpu backend's speed: one step of a uniform periodic grid (64^3,
//! 128^3) and one coarse step of the paper's Fig. 5 refined configuration
//! (41^3 coarse channel, 35x33x33 patch with n = 2 around a sphere), both
//! with `sync()` inside the timed closure so the queue is drained each time.
//! Criterion's throughput is cell updates per second (x 1e-6 = MLUPS);
//! where the adapter has timestamp queries, the device time of the last
//! stream-collide dispatch is printed too (kernel only, no submit or wait).
//!
//! `cargo bench --features gpu --bench gpu` (any adapter, lavapipe included;
//! none: prints why and exits, unless `LBM_REQUIRE_GPU=1`).

mod common;

use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use lbm::core::prelude::*;
use lbm::gpu::GpuBackend;

fn gpu() -> Option<GpuBackend> {
    match GpuBackend::new() {
        Ok(b) => {
            println!("GPU: {}", b.name());
            Some(b)
        }
        Err(e) if std::env::var("LBM_REQUIRE_GPU").is_ok_and(|v| v == "1") => {
            panic!("LBM_REQUIRE_GPU=1 but the GPU backend is unavailable: {e}")
        }
        Err(e) => {
            println!("skipping the GPU bench: {e}");
            None
        }
    }
}

/// Device time of one stream-collide dispatch, median of `k`, if timestamps work.
fn kernel_time(
    b: &GpuBackend,
    grid: &mut <GpuBackend as Backend>::Grid,
    p: &StepParams<f32>,
    k: usize,
) -> Option<Duration> {
    let mut t: Vec<Duration> = (0..k)
        .filter_map(|_| {
            b.stream_collide(grid, p).ok()?;
            b.last_kernel_time().ok().flatten()
        })
        .collect();
    t.sort();
    t.get(t.len() / 2).copied()
}

fn uniform(c: &mut Criterion, b: &GpuBackend) {
    let mut g = c.benchmark_group("gpu_uniform_periodic");
    g.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    for n in [64usize, 128] {
        let spec = GridSpec::new(Dims::new(n, n, n), 0.6, Boundaries::periodic());
        let mut grid = b.create_grid(&spec, &Geometry::from_faces(&spec)).unwrap();
        let p = StepParams::from_spec(&spec);
        // First dispatch compiles the pipeline: keep it out of the timing.
        b.stream_collide(&mut grid, &p).unwrap();
        b.sync().unwrap();
        let cells = spec.dims.cells() as u64;
        if let Some(t) = kernel_time(b, &mut grid, &p, 5) {
            println!(
                "{n}^3 stream-collide kernel (timestamps): {:.2} ms, {:.1} MLUPS",
                t.as_secs_f64() * 1e3,
                cells as f64 / t.as_secs_f64() / 1e6
            );
        }
        g.throughput(Throughput::Elements(cells));
        g.bench_function(format!("{n}^3_step"), |bch| {
            bch.iter(|| {
                b.stream_collide(&mut grid, &p).unwrap();
                b.sync().unwrap();
            })
        });
    }
    g.finish();
}

fn refined(c: &mut Criterion, b: &GpuBackend) {
    let mut two_way = common::fig5_refined(b.clone());
    let mut paper = common::fig5_paper(b.clone());
    let mut two_level = common::fig5_two_level(b.clone());
    // Compiles every pipeline and fills the face buffers' stencils.
    for r in [&mut two_way, &mut paper, &mut two_level] {
        r.run(2).unwrap();
    }
    b.sync().unwrap();
    let mut g = c.benchmark_group("gpu_fig5");
    g.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(5));
    g.throughput(Throughput::Elements(common::FIG5_CELL_UPDATES));
    for (name, r) in [
        ("refined_41_patch_35x33x33_n2_two_way_coarse_step", &mut two_way),
        ("refined_41_patch_35x33x33_n2_one_way_coarse_step", &mut paper),
    ] {
        g.bench_function(name, |bch| {
            bch.iter(|| {
                r.step().unwrap();
                b.sync().unwrap();
            })
        });
    }
    g.throughput(Throughput::Elements(common::FIG5_TWO_LEVEL_CELL_UPDATES));
    g.bench_function("refined_41_two_levels_n2_in_n2_coarse_step", |bch| {
        bch.iter(|| {
            two_level.step().unwrap();
            b.sync().unwrap();
        })
    });
    g.finish();
}

fn bench(c: &mut Criterion) {
    let Some(b) = gpu() else { return };
    uniform(c, &b);
    refined(c, &b);
}

criterion_group!(gpu_benches, bench);
criterion_main!(gpu_benches);
