//! The CPU smoke stage: one semi-Lagrangian step (`Smoke::advect`) of a
//! field the size of the Fig. 5 picture scene (64x32x32 coarse nodes and a
//! 65x37x37 fine field over the sphere's box), with an analytic velocity
//! (a swirl plus a drift, 0.05 cells per step) so that only the smoke is
//! timed, without and with the velocity's bound (which lets the empty
//! runs of nodes be skipped); and `ScalarGrid::sample_cubic` alone at random points of a field
//! with smoke in a quarter of it. Nodes (samples) per second.
//!
//! `cargo bench --bench smoke`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use lbm::core::prelude::*;
use lbm::core::smoke::{ScalarGrid, Smoke, SmokeParams, SmokeSource};
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let coarse = GridSpec::new(Dims::new(64, 32, 32), 0.6, Boundaries::periodic());
    let sources = vec![SmokeSource { shape: Shape::Sphere { center: [1.0, 15.5, 15.5], radius: 3.0 }, density: 1.0 }];
    let mut smoke = Smoke::new(&coarse, sources, SmokeParams::default());
    let mut fine = GridSpec::new(Dims::new(65, 37, 37), 0.6, Boundaries::periodic());
    fine.origin = [8.0, 6.5, 6.5];
    fine.spacing = 0.5;
    smoke.sync_patches(&[Some(fine.clone())]);
    // Streaks of smoke along x in a quarter of the cross-section, empty elsewhere.
    let fill = |g: &mut ScalarGrid| {
        for i in 0..g.dims.cells() {
            let p = g.position(g.dims.coords(i));
            let r2 = (p[1] - 15.5).powi(2) + (p[2] - 15.5).powi(2);
            g.data[i] = if r2 < 64.0 { (0.5 + 0.5 * (0.7 * p[1]).sin() * (0.5 * p[2]).cos()) as f32 } else { 0.0 };
        }
    };
    fill(smoke.coarse_mut());
    fill(smoke.fine_mut(0).expect("the fine field"));
    let velocity = |p: [f64; 3]| [0.05 + 0.002 * (p[1] - 15.5), -0.002 * (p[0] - 32.0), 0.001 * (p[1] - 15.5)];
    let nodes = coarse.dims.cells() + fine.dims.cells();
    let mut g = c.benchmark_group("smoke_f32");
    g.sample_size(20).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    g.throughput(Throughput::Elements(nodes as u64));
    g.bench_function("advect", |b| b.iter(|| smoke.advect(velocity, 1.0)));
    // The same with the velocity's bound, |u| <= (0.083, 0.064, 0.0165) over
    // the domain, so runs that can only see empty smoke are skipped.
    let mut bounded = smoke.clone();
    g.bench_function("advect_within_bound", |b| {
        b.iter(|| bounded.advect_within(velocity, 1.0, [0.083, 0.064, 0.0165]))
    });
    let field = smoke.coarse().clone();
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    let pts: Vec<[f64; 3]> = (0..100_000)
        .map(|_| {
            std::array::from_fn(|a| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 53) as f64 * (field.dims.arr()[a] - 1) as f64
            })
        })
        .collect();
    g.throughput(Throughput::Elements(pts.len() as u64));
    g.bench_function("sample_cubic", |b| b.iter(|| pts.iter().map(|p| field.sample_cubic(*p)).sum::<f64>()));
    g.finish();
}

criterion_group!(smoke, bench);
criterion_main!(smoke);
