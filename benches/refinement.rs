//! The paper's headline (section 8): the Fig. 5 configuration, a 41^3 coarse
//! grid with a 35x33x33 patch (n = 2) around a sphere, two-way and as the
//! paper ran it (one-way), and with a second n = 2 level around the sphere,
//! against a uniform 82^3 grid over the same physical time (one coarse step
//! = two uniform steps). Prints the memory and per-stage times of the set-ups;
//! criterion times them.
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

fn breakdown<B: lbm::core::refine::RefineBackend>(what: &str, r: &mut lbm::core::refine::Refined<B>) {
    r.reset_stage_times();
    r.run(50).unwrap();
    let st = r.stage_times();
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3 / st.steps as f64;
    println!(
        "{what} step breakdown (ms per coarse step, 50 steps): coarse {:.2}, spatial interp {:.2}, temporal+rescale {:.2}, fine {:.2} (level 1 {:.2}, level 2 {:.2}), restrict {:.2}, lifecycle {:.2}",
        ms(st.coarse),
        ms(st.spatial),
        ms(st.temporal_rescale),
        ms(st.fine),
        ms(st.fine_levels[0]),
        ms(st.fine_levels[1]),
        ms(st.restrict),
        ms(st.lifecycle)
    );
}

fn bench(c: &mut Criterion) {
    let mut refined = common::fig5_refined(CpuBackend::<D3Q19, f32>::new());
    let mut paper = common::fig5_paper(CpuBackend::<D3Q19, f32>::new());
    let mut two_level = common::fig5_two_level(CpuBackend::<D3Q19, f32>::new());
    for r in [&mut refined, &mut paper, &mut two_level] {
        r.run(2).unwrap();
    }
    let mut uniform = uniform82();
    let rb: u128 = refined.grid_bytes().iter().map(|g| g.1).sum();
    let lb: u128 = two_level.grid_bytes().iter().map(|g| g.1).sum();
    let ub = uniform.spec().bytes(19, 4);
    let cells_refined = common::FIG5_CELL_UPDATES;
    let cells_uniform = 2 * 82u64.pow(3);
    println!(
        "fig5 memory: refined {rb} B ({:.1} MB), uniform 82^3 {ub} B ({:.1} MB), ratio {:.2}; two levels {lb} B ({:.1} MB); cell updates per coarse step {cells_refined} vs {cells_uniform} (ideal ratio {:.2})",
        rb as f64 / 1e6,
        ub as f64 / 1e6,
        ub as f64 / rb as f64,
        lb as f64 / 1e6,
        cells_uniform as f64 / cells_refined as f64
    );
    breakdown("fig5 two-way", &mut refined);
    breakdown("fig5 one-way (paper)", &mut paper);
    breakdown("fig5 two levels", &mut two_level);
    let mut g = c.benchmark_group("fig5");
    g.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(5));
    g.throughput(Throughput::Elements(cells_refined));
    g.bench_function("refined_41_patch_35x33x33_n2_two_way_coarse_step", |b| b.iter(|| refined.step().unwrap()));
    g.bench_function("refined_41_patch_35x33x33_n2_one_way_coarse_step", |b| b.iter(|| paper.step().unwrap()));
    g.throughput(Throughput::Elements(common::FIG5_TWO_LEVEL_CELL_UPDATES));
    g.bench_function("refined_41_two_levels_n2_in_n2_coarse_step", |b| b.iter(|| two_level.step().unwrap()));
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
