//! The GPU backend shared by this crate's test files: opened once per test
//! binary. Without an adapter a test gets `None` and skips, printing why,
//! unless `LBM_REQUIRE_GPU=1`, where a missing adapter fails it.

use std::sync::OnceLock;

use lbm_gpu::GpuBackend;

/// The shared backend, or `None` (skip) when no adapter opens.
pub fn gpu() -> Option<&'static GpuBackend> {
    static B: OnceLock<Result<GpuBackend, String>> = OnceLock::new();
    match B.get_or_init(|| GpuBackend::new().map_err(|e| e.to_string())) {
        Ok(b) => Some(b),
        Err(e) if std::env::var("LBM_REQUIRE_GPU").is_ok_and(|v| v == "1") => {
            panic!("LBM_REQUIRE_GPU=1 but the GPU backend is unavailable: {e}")
        }
        Err(e) => {
            println!("skipping GPU test: {e}");
            None
        }
    }
}
