//! The paper's headline (section 8): the Fig. 5 configuration, a 41^3 coarse
//! grid with a 35x33x33 patch (n = 2) around a sphere, against a uniform
//! 82^3 grid over the same physical time (one coarse step = two uniform
//! steps). Prints the memory of both set-ups; criterion times them.
//!
//! `cargo bench --bench refinement`

mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use lbm::core::prelude::*;
use std::time::Duration;

fn uniform82() -> Simulation<CpuBackend<D3Q19, f32>> {
    // Same physical set-up at twice the resolution: tau_f = 2 (tau_c - 1/2) + 1/2.
    common::channel_sim(CpuBackend::new(), 82, 0.7, 40.5, 8.0)
}

fn bench(c: &mut Criterion) {
    let mut refined = common::fig5_refined(CpuBackend::<D3Q19, f32>::new());
    refined.run(2).unwrap();
    let mut uniform = uniform82();
    let rb: u128 = refined.grid_bytes().iter().map(|g| g.1).sum();
    let ub = uniform.spec().bytes(19, 4);
    let cells_refined = common::FIG5_CELL_UPDATES;
    let cells_uniform = 2 * 82u64.pow(3);
    println!(
        "fig5 memory: refined {rb} B ({:.1} MB), uniform 82^3 {ub} B ({:.1} MB), ratio {:.2}; cell updates per coarse step {cells_refined} vs {cells_uniform} (ideal ratio {:.2})",
        rb as f64 / 1e6,
        ub as f64 / 1e6,
        ub as f64 / rb as f64,
        cells_uniform as f64 / cells_refined as f64
    );
    refined.reset_stage_times();
    refined.run(50).unwrap();
    let st = refined.stage_times();
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3 / st.steps as f64;
    println!(
        "fig5 refined step breakdown (ms per coarse step, 50 steps): coarse {:.2}, spatial interp {:.2}, temporal+rescale {:.2}, fine (2 substeps) {:.2}, lifecycle {:.2}",
        ms(st.coarse),
        ms(st.spatial),
        ms(st.temporal_rescale),
        ms(st.fine),
        ms(st.lifecycle)
    );
    let mut g = c.benchmark_group("fig5");
    g.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(5));
    g.throughput(Throughput::Elements(cells_refined));
    g.bench_function("refined_41_patch_35x33x33_n2_coarse_step", |b| b.iter(|| refined.step().unwrap()));
    g.throughput(Throughput::Elements(cells_uniform));
    g.bench_function("uniform_82_two_steps", |b| {
        b.iter(|| {
            uniform.run(2).unwrap();
        })
    });
    g.finish();
}

criterion_group!(refinement, bench);
criterion_main!(refinement);
