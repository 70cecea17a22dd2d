//! Compute pipelines, one per kernel (entry point), compiled on first use and
//! shared by every grid with the same split of population planes.
//!
//! Adding a kernel: a WGSL file (or entry point) in `shaders/`, a
//! [`ShaderFile`] in `shader.rs` if new, a [`Kernel`] variant with its entry
//! point and bind group layouts here, and a method on `GpuBackend` that
//! binds its buffers and calls [`Context::dispatch`].

use std::sync::Mutex;

use lbm_core::error::{LbmError, Result};

use crate::context::{Access, Context};
use crate::shader::{self, FORCE, MACRO_OUT, SRC, ShaderFile};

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
}

impl Kernel {
    /// All kernels.
    pub const ALL: [Kernel; 5] =
        [Kernel::StreamCollide, Kernel::Macroscopic, Kernel::Diagnostics, Kernel::ObstacleForces, Kernel::Refill];
    /// The file it is in.
    pub fn file(self) -> ShaderFile {
        match self {
            Kernel::StreamCollide => shader::STREAM_COLLIDE,
            Kernel::Macroscopic => shader::MACROSCOPIC,
            Kernel::Diagnostics => shader::DIAGNOSTICS,
            Kernel::ObstacleForces | Kernel::Refill => shader::BOUNDARIES,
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
    /// One read-only buffer at binding 1 (refill list).
    pub list: wgpu::BindGroupLayout,
}

/// The pipelines for one population split (`per` planes per binding).
pub(crate) struct Kernels {
    /// Planes per binding.
    pub per: u32,
    /// Layouts of the bind groups.
    pub layouts: Layouts,
    pipelines: [Mutex<Option<wgpu::ComputePipeline>>; 5],
}

impl Kernels {
    /// Layouts for `per` planes per binding; pipelines come later.
    pub(crate) fn new(ctx: &Context, per: u32) -> Self {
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
            list: ctx.layout("refill list", 1, &[Access::Read]),
        };
        Self { per, layouts, pipelines: Default::default() }
    }

    /// Storage bindings kernel `k` uses in one stage.
    pub(crate) fn storage_bindings(&self, k: Kernel) -> u32 {
        let grid = 2 + FORCE.buffers(self.per);
        let pops = SRC.buffers(self.per);
        grid + match k {
            Kernel::StreamCollide => 2 * pops,
            Kernel::Macroscopic => pops + MACRO_OUT.buffers(self.per),
            Kernel::Diagnostics | Kernel::ObstacleForces | Kernel::Refill => pops + 1,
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
            Kernel::Diagnostics | Kernel::ObstacleForces => {
                vec![Some(&l.grid), Some(&l.pop_read), Some(&l.partials)]
            }
            Kernel::Refill => vec![Some(&l.grid), None, Some(&l.list), Some(&l.pop_rw)],
        };
        let file = k.file();
        let src = shader::source(&file, self.per);
        let made = ctx
            .pipeline(k.entry(), &src, k.entry(), &groups)
            .map_err(|e| LbmError::Backend(format!("{} ({}): {e}", file.path, k.entry())))?;
        *p = Some(made.clone());
        Ok(made)
    }
}
