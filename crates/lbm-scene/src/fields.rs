//! The smoke and rendering stages on the backend the lattice runs on,
//! through [`FieldBackend`]: the rayon reference (`lbm_core::smoke`,
//! `lbm_core::render`) or a device backend that keeps the densities next to
//! its grids and reads back only the finished image.

use lbm_core::error::Result;
use lbm_core::fields::FieldBackend;
use lbm_core::geometry::Shape;
use lbm_core::grid::GridSpec;
use lbm_core::refine::{PatchId, Refined};
use lbm_core::render::Image;
use lbm_core::smoke::{ScalarGrid, SmokeParams};

use crate::{PngPlan, Scene};

/// Smoke densities where the lattice runs.
pub(crate) struct SmokeStage<B: FieldBackend> {
    smoke: B::Smoke,
}

impl<B: FieldBackend> SmokeStage<B> {
    /// Zero density plus the sources, on the backend (`order`: the scene's
    /// patch index of each smoke slot).
    pub(crate) fn new(backend: &B, scene: &Scene, order: &[usize]) -> Result<Self> {
        let params = SmokeParams {
            blend_width: scene.smoke_blend,
            cutoff: scene.smoke_cutoff,
            coarse_resolution: scene.smoke_resolution,
            fine_resolution: order.iter().map(|&i| scene.patches[i].smoke_resolution).collect(),
        };
        let mut smoke = backend.create_smoke(&scene.coarse, scene.smoke.clone(), params)?;
        backend.smoke_apply_sources(&mut smoke)?;
        Ok(Self { smoke })
    }

    /// One advection step with the velocity of the finest grid at each point
    /// (`patch_ids` in slot order, deepest first).
    pub(crate) fn step(&mut self, sim: &Refined<B>, patch_ids: &[PatchId]) -> Result<()> {
        let b = sim.backend();
        let specs: Vec<Option<GridSpec>> = patch_ids.iter().map(|id| sim.patch_spec(*id).cloned()).collect();
        b.smoke_sync_patches(&mut self.smoke, &specs)?;
        let patches: Vec<(&GridSpec, &B::Grid)> =
            patch_ids.iter().filter_map(|id| Some((sim.patch_spec(*id)?, sim.patch_grid(*id)?))).collect();
        b.smoke_advect(&mut self.smoke, sim.coarse().grid(), &patches, 1.0)
    }

    /// Bytes of density: coarse field first, then each fine field.
    pub(crate) fn bytes(&self, backend: &B) -> Vec<usize> {
        backend.smoke_bytes(&self.smoke)
    }

    /// The coarse density (read back from a device).
    pub(crate) fn coarse(&self, backend: &B) -> Result<ScalarGrid> {
        backend.smoke_coarse(&self.smoke)
    }

    /// The fine density of slot `i`, if that patch is active.
    pub(crate) fn fine(&self, backend: &B, i: usize) -> Result<Option<ScalarGrid>> {
        backend.smoke_fine(&self.smoke, i)
    }

    /// Matches the fine fields to `specs` (slot order) without advecting.
    pub(crate) fn sync(&mut self, backend: &B, specs: &[Option<GridSpec>]) -> Result<()> {
        backend.smoke_sync_patches(&mut self.smoke, specs)
    }

    /// The blended density resampled at `spacing`, where the backend keeps it.
    pub(crate) fn resample(&self, backend: &B, spacing: f64) -> Result<B::Volume> {
        backend.smoke_resample(&self.smoke, spacing)
    }

    /// Sets the coarse (`None`) or a slot's fine density exactly.
    pub(crate) fn set(&mut self, backend: &B, slot: Option<usize>, data: &[f32]) -> Result<()> {
        backend.smoke_set(&mut self.smoke, slot, data)
    }
}

/// The volume renderer where the lattice runs.
pub(crate) struct Renderer<B: FieldBackend> {
    state: B::Renderer,
}

impl<B: FieldBackend> Renderer<B> {
    /// The renderer for `backend` (kernels compiled now on a device).
    pub(crate) fn new(backend: &B) -> Result<Self> {
        Ok(Self { state: backend.create_renderer()? })
    }

    /// Renders the smoke (or an empty volume on the coarse grid without
    /// smoke) resampled at `spacing`; returns the image and the bytes the
    /// density and light volumes held.
    pub(crate) fn frame(
        &mut self,
        backend: &B,
        smoke: Option<&SmokeStage<B>>,
        scene: &Scene,
        spacing: f64,
        shapes: &[Shape],
        png: &PngPlan,
    ) -> Result<(Image, usize)> {
        let vol = match smoke {
            Some(s) => backend.smoke_resample(&s.smoke, spacing)?,
            None => backend.upload_volume(&ScalarGrid::on_grid(&scene.coarse, false))?,
        };
        let img = backend.render(&mut self.state, &vol, shapes, &png.camera, &png.light, &png.params)?;
        Ok((img, 2 * backend.volume_bytes(&vol)))
    }
}
