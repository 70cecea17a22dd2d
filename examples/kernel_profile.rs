//! Runs the periodic D3Q19 f32 kernel for profiling: `cargo run --release --example kernel_profile -- 128 50`.
use lbm::core::prelude::*;
fn main() {
    let mut a = std::env::args().skip(1);
    let n: usize = a.next().and_then(|v| v.parse().ok()).unwrap_or(128);
    let steps: usize = a.next().and_then(|v| v.parse().ok()).unwrap_or(50);
    let spec = GridSpec::new(Dims::new(n, n, n), 0.6, Boundaries::periodic());
    let b = CpuBackend::<D3Q19, f32>::new();
    let mut g = b.create_grid(&spec, &Geometry::from_faces(&spec)).unwrap();
    let p = StepParams::<f32>::from_spec(&spec);
    let t = std::time::Instant::now();
    for _ in 0..steps {
        b.stream_collide(&mut g, &p).unwrap();
    }
    let s = t.elapsed().as_secs_f64();
    println!("{n}^3: {:.1} MLUPS on {}", (n * n * n * steps) as f64 / s / 1e6, b.name());
}
