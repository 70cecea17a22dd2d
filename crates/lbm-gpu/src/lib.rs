//! # lbm-gpu
//!
//! The wgpu backend of the locally-refined lattice Boltzmann solver: the same
//! [`lbm_core::backend::Backend`] trait as the CPU reference, for D3Q19 with
//! f32 populations, with WGSL kernels from the repository's `shaders/`
//! folder (one file per CPU stage module, same names).
//!
//! - [`GpuBackend`]: device, queue, pipelines (compiled on first use).
//! - [`GpuGrid`]: populations A/B stored as structure of arrays
//!   (`q * cells + i`), split over several storage buffers when one would
//!   pass the adapter's binding limit (128 MiB on lavapipe).
//! - [`shader`]: the WGSL sources, the lattice constants generated from
//!   [`lbm_core::lattice::D3Q19`], naga validation.
//! - [`uniforms`]: `#[repr(C)]` twins of the shader structs.
//! - [`GpuFace`]: a face buffer of a patch; `GpuBackend` implements
//!   [`lbm_core::refine::RefineBackend`] with one WGSL file per stage.
//! - [`GpuSmoke`]: the smoke density advected on the device with the grids'
//!   velocity (`shaders/smoke_advect.wgsl`), twin of `lbm_core::smoke::Smoke`.
//! - Vorticity confinement: `shaders/vorticity.wgsl`, curl and force per
//!   grid, written into the grid's force field on the device; with the
//!   smoke and the renderer it makes `GpuBackend` a
//!   [`lbm_core::fields::FieldBackend`].
//! - [`GpuRenderer`]: the volume renderer of `lbm_core::render` on the device
//!   (`shaders/render_light.wgsl`, `shaders/render_rays.wgsl`), reading a
//!   [`GpuVolume`] (uploaded, or resampled from a `GpuSmoke`).
//!
//! The collision operator is the grid's ([`lbm_core::grid::Collision`]:
//! BGK, TRT, regularised BGK), a code in its uniform: one pipeline runs all
//! three, branching uniformly per dispatch; the rescaling of face buffers
//! takes the TRT / regularised form when the coarse grid's operator asks.
//!
//! Everything stays on the device during a run. Dispatches and copies are
//! recorded into one command encoder and submitted together (at
//! [`lbm_core::backend::Backend::submit`], once per coarse step in the
//! scene pipeline, or before a readback); parameter writes keep their place
//! among the recorded commands. Only `download_populations`, `macroscopic`,
//! `diagnostics` and `obstacle_forces` read back (and, of the smoke and
//! render stages, the image and explicit downloads);
//! [`lbm_core::backend::Backend::counters`] counts submissions and bytes
//! each way by kind.
//!
//! The adapter comes from the environment (`WGPU_ADAPTER_NAME`,
//! `WGPU_BACKEND`); with none, [`GpuBackend::new`] returns
//! [`lbm_core::error::LbmError::Backend`].
//!
//! Profiling: with `LBM_GPU_TRACE=1` ([`TRACE_ENV`]) every compute pass is
//! run on its own and its wall time printed to stderr, which names the hot
//! kernel on adapters without timestamps and shows compilation that a
//! driver defers to a pipeline's first dispatch.
#![warn(missing_docs)]

mod backend;
mod context;
mod fields;
mod grid;
pub mod kernels;
mod probe;
mod refine;
mod render;
pub mod shader;
mod smoke;
pub mod testing;
pub mod uniforms;

pub use backend::GpuBackend;
pub use context::{GpuOptions, TRACE_ENV};
pub use grid::GpuGrid;
/// naga, as used to validate the shaders (same version as wgpu's).
pub use naga;
pub use probe::{AdapterReport, CopyBandwidth};
pub use refine::GpuFace;
pub use render::{GpuRenderer, GpuShape, GpuVolume, LightSlice, PackedShapes, RenderUniform};
pub use smoke::{GpuSmoke, SmokeField, SmokeUniform};
