//! The GPU backend shared by this crate's test files: `lbm_gpu::testing`,
//! the one opener every test uses (skip without an adapter, fail under
//! `LBM_REQUIRE_GPU=1`).

use lbm_gpu::GpuBackend;

/// The shared default backend, or `None` (skip) when no adapter opens.
pub fn gpu() -> Option<&'static GpuBackend> {
    lbm_gpu::testing::plain()
}
