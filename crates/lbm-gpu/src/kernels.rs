//! Compute pipelines, one per kernel (entry point), compiled on first use and
//! shared by every grid with the same split of population planes.
//!
//! Adding a kernel: a WGSL file (or entry point) in `shaders/`, a
//! [`ShaderFile`] in `shader.rs` if new, a [`Kernel`] variant with its entry
//! point and bind group layouts here, and a method on `GpuBackend` that
//! binds its buffers and calls `Context::dispatch` (crate-private).

use std::sync::Mutex;

use lbm_core::error::{LbmError, Result};

use crate::context::{Access, Context};
use crate::shader::{self, FORCE, FOUT, MACRO_OUT, OMEGA, SRC, ShaderFile, VEL};

/// Every kernel the backend runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// `stream_collide.wgsl`: one fused step.
    StreamCollide,
    /// `macroscopic.wgsl`: rho and u per cell.
    Macroscopic,
    /// `diagnostics.wgsl`: per-workgroup reductions.
    Diagnostics,
    /// `boundaries.wgsl`, `obstacle_forces`: momentum exchange per obstacle.
    ObstacleForces,
    /// `boundaries.wgsl`, `refill`: uncovered cells.
    Refill,
    /// `stream_collide_patch.wgsl`: a patch's interface nodes from the face buffer.
    StreamCollidePatch,
    /// `refine_spatial.wgsl`: spatial interpolation onto a face buffer (eq. 2),
    /// raw populations (the paper's mode).
    RefineSpatial,
    /// `refine_spatial.wgsl`, `refine_spatial_moments`: the moment mode.
    RefineSpatialMoments,
    /// `refine_spatial.wgsl`, `refine_spatial_filtered`: the filtered moment mode.
    RefineSpatialFiltered,
    /// `refine_temporal.wgsl`: temporal interpolation of face buffers (eq. 1).
    RefineTemporal,
    /// `refine_rescale.wgsl`: rescaling of a face buffer (eq. 4).
    RefineRescale,
    /// `refine_fill.wgsl`: face values collided into a patch.
    RefineFill,
    /// `refine_shift.wgsl`: a patch's data moved by whole cells.
    RefineShift,
    /// `vorticity.wgsl`, `vorticity_curl`: omega and |omega| per cell.
    VorticityCurl,
    /// `vorticity.wgsl`, `vorticity_force`: the confinement force.
    VorticityForce,
}

impl Kernel {
    /// All kernels.
    pub const ALL: [Kernel; 15] = [
        Kernel::StreamCollide,
        Kernel::Macroscopic,
        Kernel::Diagnostics,
        Kernel::ObstacleForces,
        Kernel::Refill,
        Kernel::StreamCollidePatch,
        Kernel::RefineSpatial,
        Kernel::RefineSpatialMoments,
        Kernel::RefineSpatialFiltered,
        Kernel::RefineTemporal,
        Kernel::RefineRescale,
        Kernel::RefineFill,
        Kernel::RefineShift,
        Kernel::VorticityCurl,
        Kernel::VorticityForce,
    ];
    /// The file it is in.
    pub fn file(self) -> ShaderFile {
        match self {
            Kernel::StreamCollide => shader::STREAM_COLLIDE,
            Kernel::Macroscopic => shader::MACROSCOPIC,
            Kernel::Diagnostics => shader::DIAGNOSTICS,
            Kernel::ObstacleForces | Kernel::Refill => shader::BOUNDARIES,
            Kernel::StreamCollidePatch => shader::STREAM_COLLIDE_PATCH,
            Kernel::RefineSpatial | Kernel::RefineSpatialMoments | Kernel::RefineSpatialFiltered => {
                shader::REFINE_SPATIAL
            }
            Kernel::RefineTemporal => shader::REFINE_TEMPORAL,
            Kernel::RefineRescale => shader::REFINE_RESCALE,
            Kernel::RefineFill => shader::REFINE_FILL,
            Kernel::RefineShift => shader::REFINE_SHIFT,
            Kernel::VorticityCurl | Kernel::VorticityForce => shader::VORTICITY,
        }
    }
    /// Its entry point.
    pub fn entry(self) -> &'static str {
        match self {
            Kernel::StreamCollide => "stream_collide",
            Kernel::Macroscopic => "macroscopic",
            Kernel::Diagnostics => "diagnostics",
            Kernel::ObstacleForces => "obstacle_forces",
            Kernel::Refill => "refill",
            Kernel::StreamCollidePatch => "stream_collide_patch",
            Kernel::RefineSpatial => "refine_spatial",
            Kernel::RefineSpatialMoments => "refine_spatial_moments",
            Kernel::RefineSpatialFiltered => "refine_spatial_filtered",
            Kernel::RefineTemporal => "refine_temporal",
            Kernel::RefineRescale => "refine_rescale",
            Kernel::RefineFill => "refine_fill",
            Kernel::RefineShift => "refine_shift",
            Kernel::VorticityCurl => "vorticity_curl",
            Kernel::VorticityForce => "vorticity_force",
        }
    }
}

/// Bind group layouts shared by the kernels.
pub(crate) struct Layouts {
    /// Group 0: params, cells, walls, force field planes.
    pub grid: wgpu::BindGroupLayout,
    /// Populations, read-only.
    pub pop_read: wgpu::BindGroupLayout,
    /// Populations, read-write.
    pub pop_rw: wgpu::BindGroupLayout,
    /// Macroscopic output planes.
    pub macro_out: wgpu::BindGroupLayout,
    /// One read-write buffer at binding 0 (reduction partials).
    pub partials: wgpu::BindGroupLayout,
    /// Obstacle forces: the partials at binding 0, the excluded boxes
    /// (read-only) at binding 2.
    pub forces: wgpu::BindGroupLayout,
    /// One read-only buffer at binding 1 (refill list).
    pub list: wgpu::BindGroupLayout,
    /// The macroscopic output planes, read-only (vorticity's `vel`).
    pub vel_read: wgpu::BindGroupLayout,
    /// Vorticity planes, read-write (`omega`).
    pub omega: wgpu::BindGroupLayout,
    /// The confinement force planes (`fout`, read-write) and the vorticity
    /// uniform at binding 3.
    pub fout: wgpu::BindGroupLayout,
    /// Face buffers (shared by every split).
    pub face: FaceLayouts,
}

/// Bind group layouts of face buffers. Made once per backend and shared by
/// the kernels of every split, since a face buffer is not tied to a grid.
#[derive(Clone)]
pub(crate) struct FaceLayouts {
    /// Group 3 of the refinement stages: uniform, values (read-write),
    /// node cells, stencils (`shaders/shared/refine.wgsl`).
    pub rw: wgpu::BindGroupLayout,
    /// One read-only buffer at binding 0: a face buffer's values (temporal inputs).
    pub read: wgpu::BindGroupLayout,
    /// One uniform at binding 0: the offset of `refine_shift`.
    pub shift: wgpu::BindGroupLayout,
}

impl FaceLayouts {
    /// The layouts on `ctx`'s device.
    pub(crate) fn new(ctx: &Context) -> Self {
        Self {
            rw: ctx.layout("face buffer", 0, &[Access::Uniform, Access::ReadWrite, Access::Read, Access::Read]),
            read: ctx.layout("face buffer (read)", 0, &[Access::Read]),
            shift: ctx.layout("shift offset", 0, &[Access::Uniform]),
        }
    }
}

/// The pipelines for one population split (`per` planes per binding).
pub(crate) struct Kernels {
    /// Planes per binding.
    pub per: u32,
    /// Layouts of the bind groups.
    pub layouts: Layouts,
    pipelines: [Mutex<Option<wgpu::ComputePipeline>>; Kernel::ALL.len()],
}

impl Kernels {
    /// Layouts for `per` planes per binding (face layouts shared); pipelines come later.
    pub(crate) fn new(ctx: &Context, per: u32, face: &FaceLayouts) -> Self {
        let rep = |a: Access, n: u32| vec![a; n as usize];
        let mut grid = vec![Access::Uniform, Access::Read, Access::Read];
        grid.extend(rep(Access::Read, FORCE.buffers(per)));
        let pops = SRC.buffers(per);
        let layouts = Layouts {
            grid: ctx.layout("grid", 0, &grid),
            pop_read: ctx.layout("populations (read)", 0, &rep(Access::Read, pops)),
            pop_rw: ctx.layout("populations (read-write)", 0, &rep(Access::ReadWrite, pops)),
            macro_out: ctx.layout("macroscopic out", 0, &rep(Access::ReadWrite, MACRO_OUT.buffers(per))),
            partials: ctx.layout("partials", 0, &[Access::ReadWrite]),
            forces: ctx.layout_at("obstacle forces", &[(0, Access::ReadWrite), (2, Access::Read)]),
            list: ctx.layout("refill list", 1, &[Access::Read]),
            vel_read: ctx.layout("velocity (read)", 0, &rep(Access::Read, VEL.buffers(per))),
            omega: ctx.layout("vorticity", 0, &rep(Access::ReadWrite, OMEGA.buffers(per))),
            fout: {
                let mut at: Vec<(u32, Access)> = (0..FOUT.buffers(per)).map(|g| (g, Access::ReadWrite)).collect();
                at.push((3, Access::Uniform));
                ctx.layout_at("confinement force", &at)
            },
            face: face.clone(),
        };
        Self { per, layouts, pipelines: Default::default() }
    }

    /// Storage bindings kernel `k` uses in one stage.
    pub(crate) fn storage_bindings(&self, k: Kernel) -> u32 {
        let grid = 2 + FORCE.buffers(self.per);
        let pops = SRC.buffers(self.per);
        // Values, node cells and stencils of a face buffer.
        let face = 3;
        match k {
            Kernel::StreamCollide | Kernel::RefineShift => grid + 2 * pops,
            Kernel::Macroscopic => grid + pops + MACRO_OUT.buffers(self.per),
            Kernel::Diagnostics | Kernel::Refill => grid + pops + 1,
            Kernel::ObstacleForces => grid + pops + 2,
            Kernel::StreamCollidePatch
            | Kernel::RefineSpatial
            | Kernel::RefineSpatialMoments
            | Kernel::RefineSpatialFiltered
            | Kernel::RefineFill => grid + pops + face,
            Kernel::RefineTemporal => 2 + face,
            Kernel::RefineRescale => face,
            Kernel::VorticityCurl => grid + VEL.buffers(self.per) + OMEGA.buffers(self.per),
            Kernel::VorticityForce => grid + OMEGA.buffers(self.per) + FOUT.buffers(self.per),
        }
    }

    /// The pipeline of `k`, compiled on first use.
    pub(crate) fn get(&self, ctx: &Context, k: Kernel) -> Result<wgpu::ComputePipeline> {
        let slot = &self.pipelines[k as usize];
        let mut p = slot.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(p) = p.as_ref() {
            return Ok(p.clone());
        }
        let l = &self.layouts;
        let groups: Vec<Option<&wgpu::BindGroupLayout>> = match k {
            Kernel::StreamCollide => vec![Some(&l.grid), Some(&l.pop_read), Some(&l.pop_rw)],
            Kernel::Macroscopic => vec![Some(&l.grid), Some(&l.pop_read), Some(&l.macro_out)],
            Kernel::Diagnostics => vec![Some(&l.grid), Some(&l.pop_read), Some(&l.partials)],
            Kernel::ObstacleForces => vec![Some(&l.grid), Some(&l.pop_read), Some(&l.forces)],
            Kernel::Refill => vec![Some(&l.grid), None, Some(&l.list), Some(&l.pop_rw)],
            Kernel::StreamCollidePatch | Kernel::RefineFill => {
                vec![Some(&l.grid), None, Some(&l.pop_rw), Some(&l.face.rw)]
            }
            Kernel::RefineSpatial | Kernel::RefineSpatialMoments | Kernel::RefineSpatialFiltered => {
                vec![Some(&l.grid), Some(&l.pop_read), None, Some(&l.face.rw)]
            }
            Kernel::RefineTemporal => vec![None, Some(&l.face.read), Some(&l.face.read), Some(&l.face.rw)],
            Kernel::RefineRescale => vec![None, None, None, Some(&l.face.rw)],
            Kernel::RefineShift => vec![Some(&l.grid), Some(&l.pop_read), Some(&l.pop_rw), Some(&l.face.shift)],
            Kernel::VorticityCurl => vec![Some(&l.grid), Some(&l.vel_read), Some(&l.omega)],
            Kernel::VorticityForce => vec![Some(&l.grid), None, Some(&l.omega), Some(&l.fout)],
        };
        let file = k.file();
        let src = shader::source(&file, self.per);
        let t0 = std::time::Instant::now();
        let made = ctx
            .pipeline(k.entry(), &src, k.entry(), &groups)
            .map_err(|e| LbmError::Backend(format!("{} ({}): {e}", file.path, k.entry())))?;
        ctx.trace_since(&format!("pipeline {}", k.entry()), t0);
        *p = Some(made.clone());
        Ok(made)
    }
}
