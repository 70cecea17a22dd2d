//! facade
pub use lbm_core as core;
/// The wgpu backend (feature `gpu`).
#[cfg(feature = "gpu")]
pub use lbm_gpu as gpu;
