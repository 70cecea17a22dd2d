//! [`FieldBackend`] for [`GpuBackend`]: vorticity confinement as two
//! kernels per grid (`shaders/vorticity.wgsl`) writing the grid's force
//! field on the device, smoke as [`GpuSmoke`], rendering as
//! [`GpuRenderer`] over a [`GpuVolume`]. Only the image comes back.

use lbm_core::error::Result;
use lbm_core::fields::FieldBackend;
use lbm_core::geometry::Shape;
use lbm_core::grid::GridSpec;
use lbm_core::render::{Camera, Image, Light, RenderParams};
use lbm_core::smoke::{ScalarGrid, SmokeParams, SmokeSource};

use crate::backend::GpuBackend;
use crate::context::kind;
use crate::grid::{GpuGrid, VortScratch};
use crate::kernels::Kernel;
use crate::render::{GpuRenderer, GpuVolume};
use crate::shader::{FORCE, FOUT, OMEGA};
use crate::smoke::GpuSmoke;
use crate::uniforms::VortParams;

fn refs(b: &[wgpu::Buffer]) -> Vec<&wgpu::Buffer> {
    b.iter().collect()
}

impl GpuBackend {
    /// The vorticity scratch of `grid` (its macroscopic output must exist).
    fn vort_scratch(&self, grid: &GpuGrid, slot: &mut Option<VortScratch>, macro_out: &[wgpu::Buffer]) {
        if slot.is_some() {
            return;
        }
        let (n, per) = (grid.cells(), grid.kernels.per);
        let l = &grid.kernels.layouts;
        let planes = |f: &crate::shader::SplitField, label: &str| -> Vec<wgpu::Buffer> {
            (0..f.buffers(per)).map(|g| self.ctx.storage(label, 4 * (f.planes_of(per, g).len() * n) as u64)).collect()
        };
        let omega = planes(&OMEGA, "vorticity");
        let fout = planes(&FOUT, "confinement force");
        let uniform = self.ctx.uniform("vorticity params", std::mem::size_of::<VortParams>() as u64);
        let vel_bg = self.ctx.bind_group("velocity (read)", &l.vel_read, 0, &refs(macro_out));
        let omega_bg = self.ctx.bind_group("vorticity", &l.omega, 0, &refs(&omega));
        let mut at: Vec<(u32, &wgpu::Buffer)> = fout.iter().enumerate().map(|(g, b)| (g as u32, b)).collect();
        at.push((3, &uniform));
        let fout_bg = self.ctx.bind_group_at("confinement force", &l.fout, &at);
        *slot = Some(VortScratch { omega, fout, uniform, vel_bg, omega_bg, fout_bg });
    }
}

impl FieldBackend for GpuBackend {
    type Smoke = GpuSmoke;
    type Volume = GpuVolume;
    type Renderer = GpuRenderer;

    fn vorticity_confinement(&self, grid: &mut GpuGrid, eps: f64, h: f64, wall_gap: usize) -> Result<()> {
        let curl = grid.kernels.get(&self.ctx, Kernel::VorticityCurl)?;
        let force = grid.kernels.get(&self.ctx, Kernel::VorticityForce)?;
        let launch = self.cell_launch(grid.cells())?;
        // The velocity with the field the grid holds now (zeros the first time).
        grid.ensure_force_field(&self.ctx);
        self.macroscopic_on_device(grid)?;
        let mut s = grid.scratch.lock().unwrap_or_else(|p| p.into_inner());
        let s = &mut *s;
        let (macro_out, _) = s.macro_out.as_ref().expect("allocated by macroscopic_on_device");
        self.vort_scratch(grid, &mut s.vort, macro_out);
        let v = s.vort.as_ref().expect("allocated above");
        // The shader takes it as an i32.
        let wall_gap = i32::try_from(wall_gap)
            .map_err(|_| lbm_core::error::invalid("vorticity wall gap (cells)", wall_gap, "must fit in 31 bits"))?
            as u32;
        let p = VortParams { eps_h: (eps * h) as f32, wall_gap, pad: [0; 2] };
        self.ctx.write(kind::PARAMS, &v.uniform, 0, bytemuck::bytes_of(&p));
        self.ctx.dispatch("vorticity_curl", &curl, &[Some(&grid.grid_bg), Some(&v.vel_bg), Some(&v.omega_bg)], launch);
        self.ctx.dispatch(
            "vorticity_force",
            &force,
            &[Some(&grid.grid_bg), None, Some(&v.omega_bg), Some(&v.fout_bg)],
            launch,
        );
        // The field is read-only in group 0 of every stage: the force lands
        // in `fout` and is copied over, buffer by buffer (same split).
        debug_assert_eq!(grid.force.len(), FORCE.buffers(grid.kernels.per) as usize);
        let copies: Vec<_> = v.fout.iter().zip(&grid.force).map(|(src, dst)| (src, 0, dst, 0, src.size())).collect();
        self.ctx.copy_ranges(&copies);
        Ok(())
    }

    fn create_smoke(&self, coarse: &GridSpec, sources: Vec<SmokeSource>, params: SmokeParams) -> Result<GpuSmoke> {
        GpuSmoke::new(self, coarse, sources, params)
    }

    fn smoke_apply_sources(&self, smoke: &mut GpuSmoke) -> Result<()> {
        smoke.apply_sources()
    }

    fn smoke_sync_patches(&self, smoke: &mut GpuSmoke, patches: &[Option<GridSpec>]) -> Result<()> {
        smoke.sync_patches(patches)
    }

    fn smoke_advect(
        &self,
        smoke: &mut GpuSmoke,
        coarse: &GpuGrid,
        patches: &[(&GridSpec, &GpuGrid)],
        dt: f64,
    ) -> Result<()> {
        smoke.advect(self, coarse, patches, dt)
    }

    fn smoke_bytes(&self, smoke: &GpuSmoke) -> Vec<usize> {
        smoke.bytes()
    }

    fn smoke_coarse(&self, smoke: &GpuSmoke) -> Result<ScalarGrid> {
        smoke.download_coarse()
    }

    fn smoke_fine(&self, smoke: &GpuSmoke, slot: usize) -> Result<Option<ScalarGrid>> {
        smoke.download_fine(slot)
    }

    fn smoke_set(&self, smoke: &mut GpuSmoke, slot: Option<usize>, data: &[f32]) -> Result<()> {
        match slot {
            None => smoke.upload_coarse(data),
            Some(i) => smoke.upload_fine(i, data),
        }
    }

    fn smoke_resample(&self, smoke: &GpuSmoke, spacing: f64) -> Result<GpuVolume> {
        smoke.resample(spacing)
    }

    fn upload_volume(&self, grid: &ScalarGrid) -> Result<GpuVolume> {
        GpuVolume::upload(self, grid)
    }

    fn volume_bytes(&self, volume: &GpuVolume) -> usize {
        volume.bytes()
    }

    fn create_renderer(&self) -> Result<GpuRenderer> {
        GpuRenderer::new(self)
    }

    fn render(
        &self,
        renderer: &mut GpuRenderer,
        volume: &GpuVolume,
        obstacles: &[Shape],
        camera: &Camera,
        light: &Light,
        params: &RenderParams,
    ) -> Result<Image> {
        renderer.render(volume, obstacles, camera, light, params)
    }
}
