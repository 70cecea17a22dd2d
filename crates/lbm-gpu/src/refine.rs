//! [`RefineBackend`] for [`GpuBackend`]: face buffers on the device and the
//! refinement stages (twins of lbm-core's `cpu/refine.rs`, one WGSL file each:
//! `refine_spatial`, `refine_temporal`, `refine_rescale`, `refine_fill`,
//! `refine_shift`, and `stream_collide_patch`); the fine-to-coarse
//! restriction chains the spatial (fine grid as source), rescale and fill
//! kernels.
//!
//! Stencils are computed on the host with [`lbm_core::refine::mode_stencil`],
//! the same function the CPU uses ([`STENCIL_LEN`] entries per node:
//! trilinear, eq. 2, padded with weight-0 entries for raw populations,
//! tri-quadratic for the moment modes), and uploaded once per face buffer,
//! source geometry and mode; the kernels do the pulls and weighted sums.
//! The neighbours of filtered moments are found in the kernel from the
//! source grid's cell flags.

use lbm_core::backend::{Backend, StepParams};
use lbm_core::error::{LbmError, Result};
use lbm_core::lattice::{D3Q19, Lattice};
use lbm_core::refine::{FaceLayout, InterpMode, RefineBackend, Rescale, STENCIL_LEN, TimeLevel, mode_stencil};

use crate::backend::{GpuBackend, shift};
use crate::context::kind;
use crate::grid::{GpuGrid, ShiftScratch};
use crate::kernels::Kernel;
use crate::shader::SRC;
use crate::uniforms::{RefineParams, ShiftParams, StencilEntry, collision_code};

/// Workgroup size of the per-node kernels (`WG_FACE` in `shared/refine.wgsl`).
const WG_FACE: u32 = 64;

/// A face buffer on the device: pre-collision populations over a
/// [`FaceLayout`], SoA `q * m + k`, stored shifted by `w_q` like the grids,
/// with the fine cell of every node and (after the first spatial
/// interpolation) the [`STENCIL_LEN`] stencil cells and weights of every
/// node for the mode it was last interpolated with.
pub struct GpuFace {
    layout: FaceLayout,
    params: wgpu::Buffer,
    data: wgpu::Buffer,
    cells: wgpu::Buffer,
    stencils: wgpu::Buffer,
    /// `(grid id, geometry generation, mode code)` of the source grid and
    /// the [`InterpMode`] the stencils were made for.
    stencils_for: Option<(u64, u64, u32)>,
    /// Group 3 of the stages: uniform, values, cells, stencils.
    rw_bg: wgpu::BindGroup,
    /// The values alone, read-only (temporal inputs).
    read_bg: wgpu::BindGroup,
}

impl std::fmt::Debug for GpuFace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuFace({} nodes)", self.layout.len())
    }
}

impl GpuFace {
    /// The layout it covers.
    pub fn layout(&self) -> &FaceLayout {
        &self.layout
    }
    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.layout.len()
    }
    /// True if the layout has no nodes.
    pub fn is_empty(&self) -> bool {
        self.layout.is_empty()
    }
    /// Bytes of device memory it holds (values, cells, stencils, uniform).
    pub fn device_bytes(&self) -> u64 {
        self.data.size() + self.cells.size() + self.stencils.size() + self.params.size()
    }
    fn values(&self) -> usize {
        D3Q19::Q * self.layout.len()
    }
}

impl GpuBackend {
    /// Group 3 bind group of a face buffer.
    fn face_bind_group(&self, f: &GpuFace) -> wgpu::BindGroup {
        self.ctx.bind_group("face buffer", &self.face_layouts.rw, 0, &[&f.params, &f.data, &f.cells, &f.stencils])
    }

    /// Writes a face buffer's uniform: `m` plus whatever the stage sets.
    fn write_face_params(&self, f: &GpuFace, p: RefineParams) {
        let p = RefineParams { m: f.layout.len() as u32, ..p };
        self.ctx.write(kind::PARAMS, &f.params, 0, bytemuck::bytes_of(&p));
    }

    /// Launch of `count` invocations of a per-node kernel.
    fn node_launch(&self, count: usize) -> Result<[u32; 2]> {
        self.ctx.fold((count as u64).div_ceil(WG_FACE as u64) as u32)
    }

    /// The pipelines of the stages that bind no grid (any split will do).
    fn face_kernel(&self, k: Kernel) -> Result<wgpu::ComputePipeline> {
        self.kernels(SRC.planes)?.get(&self.ctx, k)
    }

    /// Computes and uploads the stencils of `face` on `coarse` for `mode`,
    /// unless they are already there for this grid, geometry and mode.
    fn ensure_stencils(&self, coarse: &GpuGrid, mode: InterpMode, face: &mut GpuFace) {
        let key = (coarse.id, coarse.geom_gen, mode.code());
        if face.stencils_for == Some(key) {
            return;
        }
        let m = face.layout.len();
        let entries: Vec<StencilEntry> = face
            .layout
            .positions
            .iter()
            .flat_map(|&p| {
                // No fluid coarse neighbour: all weights 0, the rest state.
                let st = mode_stencil(mode, &coarse.spec, &coarse.geom, p);
                let st = st.unwrap_or([(0, 0.0); STENCIL_LEN]);
                st.map(|(c, w)| StencilEntry { cell: c as u32, w: w as f32 })
            })
            .collect();
        let bytes = (STENCIL_LEN * m * std::mem::size_of::<StencilEntry>()) as u64;
        if face.stencils.size() < bytes {
            face.stencils = self.ctx.storage("face stencils", bytes);
            face.rw_bg = self.face_bind_group(face);
        }
        self.ctx.write(kind::STENCILS, &face.stencils, 0, bytemuck::cast_slice(&entries));
        face.stencils_for = Some(key);
    }

    /// The nodes of `face`'s layout collided once (`p`, the grid's operator
    /// and omega-) and written at its cells of `grid`: into the current
    /// population buffer, and into the previous one too when `both`.
    fn write_collided(
        &self,
        what: &str,
        grid: &GpuGrid,
        face: &GpuFace,
        p: &StepParams<f32>,
        both: bool,
    ) -> Result<()> {
        let m = face.layout.len();
        if m == 0 {
            return Ok(());
        }
        let pipeline = grid.kernels.get(&self.ctx, Kernel::RefineFill)?;
        let launch = self.node_launch(m)?;
        // Recorded into the batch: a device error comes with its submission.
        self.write_face_params(
            face,
            RefineParams {
                omega: p.omega,
                model: collision_code(&grid.spec.collision),
                omega_minus: grid.spec.collision.omega_minus(p.omega as f64) as f32,
                has_force: p.force.iter().any(|&v| v != 0.0) as u32,
                force: [p.force[0], p.force[1], p.force[2], 0.0],
                ..Default::default()
            },
        );
        let bufs: &[usize] = if both { &[0, 1] } else { std::slice::from_ref(&grid.cur) };
        for &b in bufs {
            self.ctx.dispatch(
                what,
                &pipeline,
                &[Some(&grid.grid_bg), None, Some(&grid.rw_bg[b]), Some(&face.rw_bg)],
                launch,
            );
        }
        Ok(())
    }

    /// The shift scratch of `grid`, allocated on first use.
    fn shift_scratch<'a>(&self, grid: &GpuGrid, s: &'a mut Option<ShiftScratch>) -> &'a ShiftScratch {
        s.get_or_insert_with(|| {
            let copy: Vec<wgpu::Buffer> =
                grid.pops[0].iter().map(|b| self.ctx.storage("shift copy", b.size())).collect();
            let refs: Vec<&wgpu::Buffer> = copy.iter().collect();
            let copy_bg = self.ctx.bind_group("shift copy", &grid.kernels.layouts.pop_read, 0, &refs);
            let params = self.ctx.uniform("shift offset", std::mem::size_of::<ShiftParams>() as u64);
            let params_bg = self.ctx.bind_group("shift offset", &self.face_layouts.shift, 0, &[&params]);
            ShiftScratch { copy, copy_bg, params, params_bg }
        })
    }
}

/// The layout of `face` must be over `grid`'s cells.
fn check_layout(face: &GpuFace, grid: &GpuGrid, what: &str) -> Result<()> {
    if face.layout.dims != grid.spec.dims {
        return Err(LbmError::Backend(format!("{what}: the face layout does not match the patch grid")));
    }
    Ok(())
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected != got {
        return Err(LbmError::LengthMismatch { what, expected, got });
    }
    Ok(())
}

impl RefineBackend for GpuBackend {
    type FaceBuffer = GpuFace;

    fn create_face_buffer(&self, layout: &FaceLayout) -> Result<GpuFace> {
        let m = layout.len();
        self.ctx.checked("create_face_buffer", || {
            let params = self.ctx.uniform("face params", std::mem::size_of::<RefineParams>() as u64);
            // Zero-initialised: the rest state in shifted storage.
            let data = self.ctx.storage("face values", 4 * (D3Q19::Q * m) as u64);
            let cells = self.ctx.storage("face cells", 4 * m as u64);
            self.ctx.write(kind::STENCILS, &cells, 0, bytemuck::cast_slice(&layout.cells));
            // Stencils come with the first spatial interpolation.
            let stencils = self.ctx.storage("face stencils (none yet)", 4);
            let read_bg = self.ctx.bind_group("face values (read)", &self.face_layouts.read, 0, &[&data]);
            let rw_bg =
                self.ctx.bind_group("face buffer", &self.face_layouts.rw, 0, &[&params, &data, &cells, &stencils]);
            let face =
                GpuFace { layout: layout.clone(), params, data, cells, stencils, stencils_for: None, rw_bg, read_bg };
            self.write_face_params(&face, RefineParams::default());
            Ok(face)
        })
    }

    fn upload_face(&self, face: &mut GpuFace, f: &[f32]) -> Result<()> {
        check_len("face buffer", face.values(), f.len())?;
        let mut v = f.to_vec();
        shift(&mut v, 0, face.layout.len(), -1.0);
        self.ctx.checked("upload_face", || {
            self.ctx.write(kind::FACE, &face.data, 0, bytemuck::cast_slice(&v));
            Ok(())
        })
    }

    fn download_face(&self, face: &GpuFace) -> Result<Vec<f32>> {
        let n = face.values();
        if n == 0 {
            return Ok(vec![]);
        }
        let raw = self.ctx.checked("download_face", || self.ctx.read(kind::FACE, &face.data, 0, 4 * n as u64))?;
        let mut v: Vec<f32> = bytemuck::pod_collect_to_vec(&raw);
        shift(&mut v, 0, face.layout.len(), 1.0);
        Ok(v)
    }

    fn save_face(&self, face: &GpuFace) -> Result<Vec<f32>> {
        let n = face.values();
        if n == 0 {
            return Ok(vec![]);
        }
        let raw = self.ctx.checked("save_face", || self.ctx.read(kind::FACE, &face.data, 0, 4 * n as u64))?;
        Ok(bytemuck::pod_collect_to_vec(&raw))
    }

    fn load_face(&self, face: &mut GpuFace, raw: &[f32]) -> Result<()> {
        check_len("saved face buffer", face.values(), raw.len())?;
        self.ctx.checked("load_face", || {
            self.ctx.write(kind::FACE, &face.data, 0, bytemuck::cast_slice(raw));
            Ok(())
        })
    }

    fn spatial_interp(&self, coarse: &GpuGrid, level: TimeLevel, mode: InterpMode, face: &mut GpuFace) -> Result<()> {
        let m = face.layout.len();
        if m == 0 {
            return Ok(());
        }
        // One entry point per mode (shaders/refine_spatial.wgsl says why).
        let kernel = match mode {
            InterpMode::Populations => Kernel::RefineSpatial,
            InterpMode::Moments => Kernel::RefineSpatialMoments,
            InterpMode::FilteredMoments => Kernel::RefineSpatialFiltered,
        };
        let pipeline = coarse.kernels.get(&self.ctx, kernel)?;
        let launch = self.node_launch(m)?;
        // Recorded into the batch: a device error comes with its submission.
        // The stencils depend on the mode (trilinear or tri-quadratic);
        // the filter's neighbour cells are found in the kernel (the
        // source grid's flags).
        self.ensure_stencils(coarse, mode, face);
        let stored = (level == TimeLevel::Stored) as u32;
        self.write_face_params(face, RefineParams { mode: mode.code(), stored, ..Default::default() });
        let buf = match level {
            TimeLevel::Current | TimeLevel::Stored => coarse.cur,
            TimeLevel::Previous => 1 - coarse.cur,
        };
        self.ctx.dispatch(
            "refine_spatial",
            &pipeline,
            &[Some(&coarse.grid_bg), Some(&coarse.read_bg[buf]), None, Some(&face.rw_bg)],
            launch,
        );
        Ok(())
    }

    fn temporal_interp(&self, a: &GpuFace, b: &GpuFace, w: f64, out: &mut GpuFace) -> Result<()> {
        check_len("face buffers", a.values(), b.values())?;
        check_len("face buffers", a.values(), out.values())?;
        if out.values() == 0 {
            return Ok(());
        }
        let pipeline = self.face_kernel(Kernel::RefineTemporal)?;
        let launch = self.node_launch(out.values())?;
        // Recorded into the batch: a device error comes with its submission.
        self.write_face_params(out, RefineParams { weight: w as f32, ..Default::default() });
        self.ctx.dispatch(
            "refine_temporal",
            &pipeline,
            &[None, Some(&a.read_bg), Some(&b.read_bg), Some(&out.rw_bg)],
            launch,
        );
        Ok(())
    }

    fn rescale(&self, face: &mut GpuFace, r: &Rescale) -> Result<()> {
        let m = face.layout.len();
        if m == 0 {
            return Ok(());
        }
        let pipeline = self.face_kernel(Kernel::RefineRescale)?;
        let launch = self.node_launch(m)?;
        // As lbm_core::refine::rescale: the Guo part only with a force and a coefficient.
        let has_force = r.force.iter().any(|&v| v != 0.0) && r.force_coef != 0.0;
        let general = r.trt.is_some() || r.regularize;
        // The weights of rescale_general, from the same function (in f64).
        let (factor_minus, w_in, w_out) = r.general_weights();
        // Recorded into the batch: a device error comes with its submission.
        self.write_face_params(
            face,
            RefineParams {
                factor: r.factor as f32,
                force_coef: r.force_coef as f32,
                has_force: has_force as u32,
                force: [r.force[0] as f32, r.force[1] as f32, r.force[2] as f32, 0.0],
                model: general as u32,
                factor_minus: factor_minus as f32,
                regularize: r.regularize as u32,
                split_force: [w_in[0] as f32, w_in[1] as f32, w_out[0] as f32, w_out[1] as f32],
                ..Default::default()
            },
        );
        self.ctx.dispatch("refine_rescale", &pipeline, &[None, None, None, Some(&face.rw_bg)], launch);
        Ok(())
    }

    fn stream_collide_patch(&self, fine: &mut GpuGrid, iface: &GpuFace, p: &StepParams<f32>) -> Result<()> {
        check_layout(iface, fine, "stream_collide_patch")?;
        // The plain step for every cell, then the interface nodes redone from
        // the face buffer into the buffer the step just wrote.
        self.stream_collide(fine, p)?;
        let m = iface.layout.len();
        if m == 0 {
            return Ok(());
        }
        let pipeline = fine.kernels.get(&self.ctx, Kernel::StreamCollidePatch)?;
        let launch = self.node_launch(m)?;
        // Recorded into the batch: a device error comes with its submission.
        self.ctx.dispatch(
            "stream_collide_patch",
            &pipeline,
            &[Some(&fine.grid_bg), None, Some(&fine.rw_bg[fine.cur]), Some(&iface.rw_bg)],
            launch,
        );
        Ok(())
    }

    fn fill_patch(&self, fine: &mut GpuGrid, face: &GpuFace, p: &StepParams<f32>) -> Result<()> {
        check_layout(face, fine, "fill_patch")?;
        // Both population buffers hold the filled values, as on the CPU.
        self.write_collided("fill_patch", fine, face, p, true)
    }

    fn fill_current(&self, grid: &mut GpuGrid, face: &GpuFace, p: &StepParams<f32>) -> Result<()> {
        check_layout(face, grid, "fill_current")?;
        // The previous buffer keeps the step before (the restriction's target).
        self.write_collided("fill_current", grid, face, p, false)
    }

    fn shift_patch(&self, fine: &mut GpuGrid, by: [i32; 3]) -> Result<()> {
        if by == [0; 3] {
            return Ok(());
        }
        // The grid sits where it moved to: stencils that read it (a nested
        // patch, the restriction) map domain points through this origin.
        // Face buffers key their stencils on (id, geom_gen, mode), and the origin
        // can move without a new geometry: a new generation makes them
        // recompute.
        for a in 0..3 {
            fine.spec.origin[a] += by[a] as f64 * fine.spec.spacing;
        }
        fine.geom_gen += 1;
        // Node positions moved: the inlet profiles read them from `place`
        // (written in order with the batch).
        fine.params.place = [
            fine.spec.origin[0] as f32,
            fine.spec.origin[1] as f32,
            fine.spec.origin[2] as f32,
            fine.spec.spacing as f32,
        ];
        self.ctx.write(kind::PARAMS, &fine.params_buf, 0, bytemuck::bytes_of(&fine.params));
        fine.params_written = Some(fine.params);
        let pipeline = fine.kernels.get(&self.ctx, Kernel::RefineShift)?;
        let launch = self.cell_launch(fine.cells())?;
        // Recorded into the batch: a device error comes with its submission.
        let mut s = fine.scratch.lock().unwrap_or_else(|p| p.into_inner());
        let sh = self.shift_scratch(fine, &mut s.shift);
        self.ctx.write(kind::PARAMS, &sh.params, 0, bytemuck::bytes_of(&ShiftParams { by: [by[0], by[1], by[2], 0] }));
        for b in 0..2 {
            // The kernel reads a copy, so no node sees an already moved value.
            for (src, dst) in fine.pops[b].iter().zip(&sh.copy) {
                self.ctx.copy(src, dst, src.size());
            }
            self.ctx.dispatch(
                "refine_shift",
                &pipeline,
                &[Some(&fine.grid_bg), Some(&sh.copy_bg), Some(&fine.rw_bg[b]), Some(&sh.params_bg)],
                launch,
            );
        }
        Ok(())
    }
}
