//! The GPU the studies (and `lbm run --backend gpu|auto`) open: the wgpu
//! backend with the `gpu` feature, and without it a stand-in type that never
//! opens, so that callers compile the same either way.

#[cfg(not(feature = "gpu"))]
use lbm_core::{cpu::CpuBackend, lattice::D3Q19};

/// The GPU backend type.
#[cfg(feature = "gpu")]
pub type Gpu = lbm_gpu::GpuBackend;
/// The GPU backend type: built without the `gpu` feature, a stand-in that
/// [`open_gpu`] never returns.
#[cfg(not(feature = "gpu"))]
pub type Gpu = CpuBackend<D3Q19, f32>;

/// Opens the GPU adapter the environment selects (`WGPU_BACKEND`,
/// `WGPU_ADAPTER_NAME`); the error in words where none opens.
#[cfg(feature = "gpu")]
pub fn open_gpu() -> Result<Gpu, String> {
    lbm_gpu::GpuBackend::new().map_err(|e| e.to_string())
}
/// Opens the GPU adapter: built without the `gpu` feature, always the error
/// that says so.
#[cfg(not(feature = "gpu"))]
pub fn open_gpu() -> Result<Gpu, String> {
    Err("this lbm was built without the `gpu` feature".into())
}
