//! The GPU backend shared by the test files: `lbm_gpu::testing`, the one
//! opener every test uses (skip without an adapter, fail under
//! `LBM_REQUIRE_GPU=1`).

#[allow(unused_imports)]
pub use lbm::gpu::testing::{plain, split};
