//! The one way every test opens the GPU backend: once per test binary and
//! per option set. Without an adapter the caller gets `None` and skips,
//! printing why, unless `LBM_REQUIRE_GPU=1` (CI on lavapipe), where a
//! missing adapter fails the test instead of letting it pass silently.

use std::sync::OnceLock;

use lbm_core::backend::Backend;

use crate::{GpuBackend, GpuOptions};

/// The backend for `opts` held in `cell`, or `None` (skip) when no adapter opens.
pub fn shared(cell: &'static OnceLock<Result<GpuBackend, String>>, opts: GpuOptions) -> Option<&'static GpuBackend> {
    match cell.get_or_init(|| GpuBackend::with_options(opts).map_err(|e| e.to_string())) {
        Ok(b) => {
            println!("GPU: {}", b.name());
            Some(b)
        }
        Err(e) if required() => panic!("LBM_REQUIRE_GPU=1 but the GPU backend is unavailable: {e}"),
        Err(e) => {
            println!("skipping GPU test: {e}");
            None
        }
    }
}

/// Whether `LBM_REQUIRE_GPU=1`: a missing adapter is then a failure.
pub fn required() -> bool {
    std::env::var("LBM_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

/// The default wgpu backend.
pub fn plain() -> Option<&'static GpuBackend> {
    static B: OnceLock<Result<GpuBackend, String>> = OnceLock::new();
    shared(&B, GpuOptions::default())
}

/// The wgpu backend with 3 population planes per storage binding, so every
/// grid takes the split-binding path (7 bindings per buffer).
pub fn split() -> Option<&'static GpuBackend> {
    static B: OnceLock<Result<GpuBackend, String>> = OnceLock::new();
    shared(&B, GpuOptions { planes_per_binding: Some(3), ..Default::default() })
}
