//! Runs the periodic D3Q19 kernel for profiling and quick A/B timings:
//! `cargo bench --bench kernel_profile -- [n=128] [steps=50] [f32|f64] [repeats=3]`
//! (the binary under target/release/deps/ can be run under a profiler with
//! the same arguments). A bench target rather than an example: `cargo test`
//! builds every example, and this one alone took 96 s of CI's build on a
//! 2-core machine, for a loop no test runs.
//!
//! One untimed step first (page faults, caches), then `repeats` timed runs
//! of `steps` steps; prints each and the best, which is the figure least
//! disturbed by other load on a shared machine. Threads: `RAYON_NUM_THREADS`.
use lbm::core::prelude::*;

fn run<R: Real>(n: usize, steps: usize, repeats: usize) {
    let spec = GridSpec::new(Dims::new(n, n, n), 0.6, Boundaries::periodic());
    let b = CpuBackend::<D3Q19, R>::new();
    let mut g = b.create_grid(&spec, &Geometry::from_faces(&spec)).unwrap();
    let p = StepParams::<R>::from_spec(&spec);
    b.stream_collide(&mut g, &p).unwrap();
    let mut best = 0.0f64;
    for _ in 0..repeats {
        let t = std::time::Instant::now();
        for _ in 0..steps {
            b.stream_collide(&mut g, &p).unwrap();
        }
        let mlups = (n * n * n * steps) as f64 / t.elapsed().as_secs_f64() / 1e6;
        print!("{mlups:.1} ");
        best = best.max(mlups);
    }
    println!("-> {n}^3: best {best:.1} MLUPS on {}", b.name());
}

fn main() {
    // `cargo bench` passes `--bench`: only the positional arguments count.
    let mut a = std::env::args().skip(1).filter(|v| !v.starts_with("--"));
    let n: usize = a.next().and_then(|v| v.parse().ok()).unwrap_or(128);
    let steps: usize = a.next().and_then(|v| v.parse().ok()).unwrap_or(50);
    let real = a.next().unwrap_or_else(|| "f32".into());
    let repeats: usize = a.next().and_then(|v| v.parse().ok()).unwrap_or(3);
    match real.as_str() {
        "f64" => run::<f64>(n, steps, repeats),
        _ => run::<f32>(n, steps, repeats),
    }
}
