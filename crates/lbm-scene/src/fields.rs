//! The smoke and rendering stages on the backend the lattice runs on: with
//! the rayon backend, `lbm_core::smoke` and `lbm_core::render`; with the
//! wgpu backend (feature `gpu`), `lbm_gpu::GpuSmoke` and
//! `lbm_gpu::GpuRenderer`, which take the velocity from the grids on the
//! device and read back only the finished image.

use std::any::Any;

use lbm_core::error::Result;
use lbm_core::geometry::Shape;
use lbm_core::grid::GridSpec;
use lbm_core::lattice::D3Q19;
use lbm_core::refine::{PatchId, RefineBackend, Refined};
use lbm_core::render::{Image, render};
use lbm_core::smoke::{ScalarGrid, Smoke, SmokeParams};

use crate::{PngPlan, Scene};

/// The wgpu backend behind `b`, if that is what it is.
#[cfg(feature = "gpu")]
fn gpu_of<B: Any>(b: &B) -> Option<&lbm_gpu::GpuBackend> {
    (b as &dyn Any).downcast_ref::<lbm_gpu::GpuBackend>()
}

#[cfg(feature = "gpu")]
fn gpu_grid<G: Any>(g: &G) -> &lbm_gpu::GpuGrid {
    (g as &dyn Any).downcast_ref::<lbm_gpu::GpuGrid>().expect("a wgpu backend holds wgpu grids")
}

/// Smoke densities where the lattice runs.
pub(crate) enum SmokeStage {
    /// Host densities, advected by rayon with the sampled velocity.
    Cpu(Smoke),
    /// Device densities, advected by a compute kernel.
    #[cfg(feature = "gpu")]
    Gpu(Box<lbm_gpu::GpuSmoke>),
}

impl SmokeStage {
    /// Zero density plus the sources, on the backend's side.
    pub(crate) fn new<B: Any>(backend: &B, scene: &Scene) -> Result<Self> {
        let params = SmokeParams { blend_width: scene.smoke_blend };
        #[cfg(feature = "gpu")]
        if let Some(g) = gpu_of(backend) {
            let mut s = lbm_gpu::GpuSmoke::new(g, &scene.coarse, scene.smoke.clone(), params)?;
            s.apply_sources()?;
            return Ok(Self::Gpu(Box::new(s)));
        }
        let _ = backend;
        let mut s = Smoke::new(&scene.coarse, scene.smoke.clone(), params);
        s.apply_sources();
        Ok(Self::Cpu(s))
    }

    /// One advection step with the velocity of the finest grid at each point.
    pub(crate) fn step<B>(&mut self, sim: &Refined<B>, patch_ids: &[PatchId]) -> Result<()>
    where
        B: RefineBackend<Lattice = D3Q19, Real = f32> + Any,
        B::Grid: Any,
    {
        let specs: Vec<Option<GridSpec>> = patch_ids.iter().map(|id| sim.patch_spec(*id).cloned()).collect();
        match self {
            Self::Cpu(s) => {
                let sampler = sim.sampler()?;
                s.sync_patches(&specs);
                s.advect(|p| sampler.sample(p).1, 1.0);
            }
            #[cfg(feature = "gpu")]
            Self::Gpu(s) => {
                let g = gpu_of(sim.backend()).expect("a GPU smoke stage runs on the wgpu backend");
                s.sync_patches(&specs)?;
                let patches: Vec<(&GridSpec, &lbm_gpu::GpuGrid)> = patch_ids
                    .iter()
                    .filter_map(|id| Some((sim.patch_spec(*id)?, gpu_grid(sim.patch_grid(*id)?))))
                    .collect();
                s.advect(g, gpu_grid(sim.coarse().grid()), &patches, 1.0)?;
                // So the stage timer holds the work, as on the CPU.
                lbm_core::backend::Backend::sync(g)?;
            }
        }
        Ok(())
    }

    /// Bytes of density: coarse field first, then each fine field.
    pub(crate) fn bytes(&self) -> Vec<usize> {
        match self {
            Self::Cpu(s) => s.bytes(),
            #[cfg(feature = "gpu")]
            Self::Gpu(s) => s.bytes(),
        }
    }

    /// The coarse density (read back from the device on the GPU).
    pub(crate) fn coarse(&self) -> Result<ScalarGrid> {
        match self {
            Self::Cpu(s) => Ok(s.coarse().clone()),
            #[cfg(feature = "gpu")]
            Self::Gpu(s) => s.download_coarse(),
        }
    }

    /// The fine density of patch `i`, if it is active.
    pub(crate) fn fine(&self, i: usize) -> Result<Option<ScalarGrid>> {
        match self {
            Self::Cpu(s) => Ok(s.fine(i).cloned()),
            #[cfg(feature = "gpu")]
            Self::Gpu(s) => s.download_fine(i),
        }
    }

    /// The host stage, if the smoke runs on the CPU.
    pub(crate) fn cpu(&self) -> Option<&Smoke> {
        match self {
            Self::Cpu(s) => Some(s),
            #[cfg(feature = "gpu")]
            Self::Gpu(_) => None,
        }
    }
}

/// The volume renderer where the lattice runs.
pub(crate) enum Renderer {
    /// `lbm_core::render` on rayon.
    Cpu,
    /// Compute kernels, reading the density on the device.
    #[cfg(feature = "gpu")]
    Gpu(Box<lbm_gpu::GpuRenderer>),
}

impl Renderer {
    /// The renderer for `backend` (kernels compiled now on the GPU).
    pub(crate) fn new<B: Any>(backend: &B) -> Result<Self> {
        #[cfg(feature = "gpu")]
        if let Some(g) = gpu_of(backend) {
            return Ok(Self::Gpu(Box::new(lbm_gpu::GpuRenderer::new(g)?)));
        }
        let _ = backend;
        Ok(Self::Cpu)
    }

    /// Renders the smoke (or an empty volume on the coarse grid without
    /// smoke) resampled at `spacing`; returns the image and the bytes the
    /// density and light volumes held.
    pub(crate) fn frame<B: Any>(
        &mut self,
        backend: &B,
        smoke: Option<&SmokeStage>,
        scene: &Scene,
        spacing: f64,
        shapes: &[Shape],
        png: &PngPlan,
    ) -> Result<(Image, usize)> {
        #[cfg(not(feature = "gpu"))]
        let _ = backend;
        match self {
            Self::Cpu => {
                let vol = match smoke {
                    Some(SmokeStage::Cpu(s)) => s.resample(spacing),
                    #[cfg(feature = "gpu")]
                    Some(SmokeStage::Gpu(s)) => s.resample(spacing)?.download()?,
                    None => ScalarGrid::on_grid(&scene.coarse, false),
                };
                Ok((render(&vol, shapes, &png.camera, &png.light, &png.params), 2 * vol.bytes()))
            }
            #[cfg(feature = "gpu")]
            Self::Gpu(r) => {
                let g = gpu_of(backend).expect("a GPU renderer runs on the wgpu backend");
                let vol = match smoke {
                    Some(SmokeStage::Gpu(s)) => s.resample(spacing)?,
                    Some(SmokeStage::Cpu(s)) => lbm_gpu::GpuVolume::upload(g, &s.resample(spacing))?,
                    None => lbm_gpu::GpuVolume::upload(g, &ScalarGrid::on_grid(&scene.coarse, false))?,
                };
                let img = r.render(&vol, shapes, &png.camera, &png.light, &png.params)?;
                Ok((img, 2 * vol.bytes()))
            }
        }
    }
}
