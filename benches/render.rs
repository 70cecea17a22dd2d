//! The CPU renderer on a volume the size of the Fig. 5 picture scene's
//! (the 64x32x32 domain resampled at spacing 1/2: 128x64x64 voxels), with
//! five streaks of smoke along x and a sphere, seen from the scene's
//! three-quarter camera at 640x400: the light volume, and the rays with the
//! light volume given. Voxels and pixels per second.
//!
//! `cargo bench --bench render`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use lbm::core::prelude::*;
use lbm::core::render::{Camera, Light, RenderParams, light_volume, render_with_light};
use lbm::core::smoke::ScalarGrid;
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let mut density = ScalarGrid::new(Dims::new(128, 64, 64), [0.0; 3], 0.5, [false; 3]);
    // Streaks of radius 1.2 that thicken downstream, as the scene's do.
    let streaks = [[13.5, 12.5], [13.5, 18.5], [17.5, 15.5], [15.5, 9.5], [15.5, 21.5]];
    for i in 0..density.dims.cells() {
        let p = density.position(density.dims.coords(i));
        let r = 1.2 + 0.05 * p[0];
        let d: f64 = streaks
            .iter()
            .map(|s| {
                let r2 = (p[1] - s[0]).powi(2) + (p[2] - s[1]).powi(2);
                (1.0 - r2 / (r * r)).max(0.0)
            })
            .sum();
        density.data[i] = d.min(1.0) as f32;
    }
    let obstacles = [Shape::Sphere { center: [16.0, 15.5, 15.5], radius: 4.0 }];
    let light = Light { direction: [0.3, -1.0, -0.4], intensity: 1.0 };
    let p = RenderParams::default();
    let mut cam = Camera::looking_at([6.0, 44.0, 58.0], [30.0, 14.0, 15.5]);
    (cam.width, cam.height) = (640, 400);
    let mut g = c.benchmark_group("render_f32");
    g.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(5));
    g.throughput(Throughput::Elements(density.dims.cells() as u64));
    g.bench_function("light_volume_128x64x64", |b| b.iter(|| light_volume(&density, &obstacles, &light, p.extinction)));
    let lv = light_volume(&density, &obstacles, &light, p.extinction);
    g.throughput(Throughput::Elements((cam.width * cam.height) as u64));
    g.bench_function("rays_640x400", |b| b.iter(|| render_with_light(&density, &lv, &obstacles, &cam, &light, &p)));
    g.finish();
}

criterion_group!(render, bench);
criterion_main!(render);
