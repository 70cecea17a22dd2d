//! [`GpuBackend`]: the wgpu implementation of [`Backend`] for D3Q19 / f32.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use lbm_core::backend::{Backend, CellBox, DeviceCounters, Diagnostics, HostPool, MacroFields, StepParams};
use lbm_core::error::{LbmError, Result, invalid};
use lbm_core::geometry::Geometry;
use lbm_core::grid::GridSpec;
use lbm_core::lattice::{D3Q19, Lattice};

use crate::context::{Context, GpuOptions, kind};
use crate::grid::{ForceScratch, GpuGrid, check_geom};
use crate::kernels::{FaceLayouts, Kernel, Kernels};
use crate::shader::{MACRO_OUT, SRC, W_DEN};
use crate::uniforms::{DiagPartial, ForceExclude, ForcePartial, RefillCell, RefillHeader};

/// Workgroup size of the per-cell kernels (`WG_STREAM`, `WG_MACRO`).
const WG_CELLS: u32 = 64;
/// Workgroup size of the reductions (`WG_DIAG`, `WG_FORCES`).
const WG_REDUCE: u32 = 256;
/// Most workgroups of a reduction: bounds the partials read back.
const MAX_REDUCE_GROUPS: u32 = 1024;

/// The wgpu backend: one device and queue, pipelines compiled on first use
/// and shared by all grids with the same binding split.
///
/// ```no_run
/// use lbm_core::prelude::*;
/// use lbm_gpu::GpuBackend;
/// let gpu = GpuBackend::new().expect("a GPU adapter (lavapipe will do)");
/// let spec = GridSpec::new(Dims::new(16, 8, 8), 0.8, Boundaries::periodic());
/// let mut sim = Simulation::new(gpu, spec, vec![], RunParams::default()).unwrap();
/// sim.run(10).unwrap();
/// ```
pub struct GpuBackend {
    pub(crate) ctx: Arc<Context>,
    opts: GpuOptions,
    /// Pipelines per population split, shared by clones.
    kernels: Arc<Mutex<HashMap<u32, Arc<Kernels>>>>,
    pub(crate) face_layouts: FaceLayouts,
}

/// A second handle on the same device and queue, sharing the compiled
/// pipelines (as `CpuBackend` clones share the rayon pool): grids made by
/// either work with both.
impl Clone for GpuBackend {
    fn clone(&self) -> Self {
        Self {
            ctx: self.ctx.clone(),
            opts: self.opts.clone(),
            kernels: self.kernels.clone(),
            face_layouts: self.face_layouts.clone(),
        }
    }
}

impl std::fmt::Debug for GpuBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuBackend({})", self.device_name())
    }
}

impl GpuBackend {
    /// Opens the adapter the environment selects (`WGPU_ADAPTER_NAME`,
    /// `WGPU_BACKEND`, `WGPU_POWER_PREF`). Fails with
    /// [`LbmError::Backend`] when there is none.
    pub fn new() -> Result<Self> {
        Self::with_options(GpuOptions::default())
    }

    /// Opens the adapter `opts` selects.
    pub fn with_options(opts: GpuOptions) -> Result<Self> {
        if opts.planes_per_binding == Some(0) {
            return Err(invalid("planes_per_binding", 0, "must be at least 1"));
        }
        let ctx = Arc::new(Context::new(&opts)?);
        if ctx.limits.max_bind_groups < 4 {
            return Err(LbmError::Backend(format!(
                "limit exceeded: {} has {} bind groups, the kernels need 4",
                ctx.info.name, ctx.limits.max_bind_groups
            )));
        }
        let face_layouts = FaceLayouts::new(&ctx);
        Ok(Self { ctx, opts, kernels: Arc::default(), face_layouts })
    }

    /// The adapter's name, e.g. `"llvmpipe (LLVM 15.0.6, 256 bits)"`.
    pub fn device_name(&self) -> &str {
        &self.ctx.info.name
    }

    /// The graphics API in use, e.g. `"Vulkan"`.
    pub fn api(&self) -> String {
        format!("{:?}", self.ctx.info.backend)
    }

    /// Whether the adapter has timestamp queries (then every pass is timed).
    pub fn has_timestamps(&self) -> bool {
        self.ctx.device.features().contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Device time of the last kernel dispatched on this backend (any
    /// grid), from timestamp queries; `None` without TIMESTAMP_QUERY or
    /// before the first dispatch. Waits for the queue.
    pub fn last_kernel_time(&self) -> Result<Option<Duration>> {
        self.ctx.last_pass_time()
    }

    /// The largest storage binding the device allows, in bytes.
    pub fn max_binding_bytes(&self) -> u64 {
        self.ctx.max_binding_bytes()
    }

    /// Population planes per storage binding for a grid of `cells` cells,
    /// or a [`LbmError::Backend`] "limit exceeded" error when one plane does
    /// not fit a binding or the split needs too many bindings.
    pub fn planes_per_binding(&self, cells: usize) -> Result<u32> {
        let plane = 4 * cells as u64;
        let max = self.ctx.max_binding_bytes();
        let fit = (max / plane.max(1)).min(SRC.planes as u64) as u32;
        if fit == 0 {
            return Err(LbmError::Backend(format!(
                "limit exceeded: one population plane of {cells} cells is {plane} bytes, \
                 the largest storage binding of {} is {max} bytes",
                self.ctx.info.name
            )));
        }
        Ok(self.opts.planes_per_binding.map_or(fit, |p| p.min(fit)))
    }

    pub(crate) fn kernels(&self, per: u32) -> Result<Arc<Kernels>> {
        let mut map = self.kernels.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(k) = map.get(&per) {
            return Ok(k.clone());
        }
        let k = Arc::new(Kernels::new(&self.ctx, per, &self.face_layouts));
        let limit = self.ctx.limits.max_storage_buffers_per_shader_stage;
        for kernel in Kernel::ALL {
            let need = k.storage_bindings(kernel);
            if need > limit {
                return Err(LbmError::Backend(format!(
                    "limit exceeded: {} with {per} planes per binding needs {need} storage \
                     buffers, {} allows {limit} per shader stage",
                    kernel.entry(),
                    self.ctx.info.name
                )));
            }
        }
        map.insert(per, k.clone());
        Ok(k)
    }

    /// Launch size of a per-cell kernel.
    pub(crate) fn cell_launch(&self, cells: usize) -> Result<[u32; 2]> {
        self.ctx.fold((cells as u64).div_ceil(WG_CELLS as u64) as u32)
    }

    /// Runs `macroscopic.wgsl` on `grid` into its scratch output planes
    /// (rho, ux, uy, uz, split as [`MACRO_OUT`]), allocated on first use,
    /// and reads nothing back: stages that stay on the device (smoke) copy
    /// from there.
    pub(crate) fn macroscopic_on_device(&self, grid: &GpuGrid) -> Result<()> {
        let pipeline = grid.kernels.get(&self.ctx, Kernel::Macroscopic)?;
        let launch = self.cell_launch(grid.cells())?;
        let n = grid.cells();
        let mut s = grid.scratch.lock().unwrap_or_else(|p| p.into_inner());
        let per = grid.kernels.per;
        let (_, bg) = s.macro_out.get_or_insert_with(|| {
            let bufs: Vec<wgpu::Buffer> = (0..MACRO_OUT.buffers(per))
                .map(|g| {
                    let planes = MACRO_OUT.planes_of(per, g).len();
                    self.ctx.storage("macroscopic out", 4 * (planes * n) as u64)
                })
                .collect();
            let refs: Vec<&wgpu::Buffer> = bufs.iter().collect();
            let bg = self.ctx.bind_group("macroscopic out", &grid.kernels.layouts.macro_out, 0, &refs);
            (bufs, bg)
        });
        self.ctx.dispatch(
            "macroscopic",
            &pipeline,
            &[Some(&grid.grid_bg), Some(&grid.read_bg[grid.cur]), Some(bg)],
            launch,
        );
        Ok(())
    }

    /// Reads the split `bufs` of `field` planes back into one SoA vector.
    fn read_planes(&self, what: &'static str, bufs: &[wgpu::Buffer], cells: usize) -> Result<Vec<f32>> {
        let mut out = Vec::new();
        for b in bufs {
            let raw = self.ctx.read(what, b, 0, b.size())?;
            let vals: &[f32] = bytemuck::cast_slice(&raw);
            out.extend_from_slice(&vals[..(b.size() as usize / 4 / cells) * cells]);
        }
        Ok(out)
    }

    /// Momentum exchange over the bounce-back links of obstacles `1..=n`
    /// whose fluid cell lies outside every box of `exclude`; with `gauge`,
    /// without the rest state's part `e 2 w` (the summed integers).
    fn link_forces(&self, grid: &GpuGrid, n: usize, exclude: &[CellBox], gauge: bool) -> Result<Vec<[f64; 3]>> {
        if n == 0 {
            return Ok(vec![]);
        }
        let max = self.ctx.limits.max_compute_workgroups_per_dimension as usize;
        if n > max {
            return Err(LbmError::Backend(format!(
                "limit exceeded: {n} obstacles, one workgroup row each, {max} allowed"
            )));
        }
        let pipeline = grid.kernels.get(&self.ctx, Kernel::ObstacleForces)?;
        let groups = reduce_groups(grid.cells());
        let part_bytes = std::mem::size_of::<ForcePartial>() as u64;
        let parts: Vec<ForcePartial> = self.ctx.checked("obstacle_forces", || {
            let mut s = grid.scratch.lock().unwrap_or_else(|p| p.into_inner());
            let need = groups as u64 * n as u64;
            let boxes = exclude.len().max(1);
            if s.forces.as_ref().is_none_or(|f| f.parts_cap < need || f.boxes_cap < boxes) {
                let cap = boxes.next_power_of_two();
                let partials = self.ctx.storage("force partials", part_bytes * need);
                let exclude = self.ctx.storage("force excluded boxes", 16 * (1 + 2 * cap) as u64);
                let bg = self.ctx.bind_group_at(
                    "obstacle forces",
                    &grid.kernels.layouts.forces,
                    &[(0, &partials), (2, &exclude)],
                );
                s.forces = Some(ForceScratch { partials, parts_cap: need, exclude, boxes_cap: cap, bg });
            }
            let f = s.forces.as_ref().expect("allocated above");
            let header = ForceExclude { count: exclude.len() as u32, pad: [0; 3] };
            self.ctx.write(kind::LISTS, &f.exclude, 0, bytemuck::bytes_of(&header));
            if !exclude.is_empty() {
                let boxes: Vec<[u32; 4]> = exclude
                    .iter()
                    .flat_map(|b| [[b.lo[0], b.lo[1], b.lo[2], 0], [b.hi[0], b.hi[1], b.hi[2], 0]])
                    .collect();
                self.ctx.write(kind::LISTS, &f.exclude, 16, bytemuck::cast_slice(&boxes));
            }
            let (buf, bg) = (&f.partials, &f.bg);
            // Momentum exchange uses the populations the last step read.
            self.ctx.dispatch(
                "obstacle_forces",
                &pipeline,
                &[Some(&grid.grid_bg), Some(&grid.read_bg[1 - grid.cur]), Some(bg)],
                [groups, n as u32],
            );
            let raw = self.ctx.read(kind::FORCES, buf, 0, part_bytes * need)?;
            Ok(bytemuck::pod_collect_to_vec(&raw))
        })?;
        Ok((0..n)
            .map(|k| {
                let mut dev = [0.0f64; 3];
                let mut rest = [0i64; 3];
                for p in &parts[k * groups as usize..(k + 1) * groups as usize] {
                    for a in 0..3 {
                        dev[a] += p.dev[a] as f64;
                        rest[a] += p.rest[a] as i64;
                    }
                }
                // dP = e (2 g + add) + e 2 w, with 2 w = 2 W_NUM / W_DEN; the
                // gauge form leaves the rest part out.
                std::array::from_fn(|a| if gauge { dev[a] } else { dev[a] + 2.0 * rest[a] as f64 / W_DEN as f64 })
            })
            .collect())
    }
}

/// Adds `sign * w_q` to planes `first..` of `f` (`n` cells each): -1 shifts
/// populations for storage, +1 restores them, in f32 as the CPU does.
pub(crate) fn shift(f: &mut [f32], first: usize, n: usize, sign: f32) {
    if n == 0 {
        return;
    }
    for (k, plane) in f.chunks_mut(n).enumerate() {
        let w = D3Q19::W[first + k] as f32;
        if sign > 0.0 {
            plane.iter_mut().for_each(|v| *v += w);
        } else {
            plane.iter_mut().for_each(|v| *v -= w);
        }
    }
}

fn reduce_groups(cells: usize) -> u32 {
    ((cells as u64).div_ceil(WG_REDUCE as u64) as u32).clamp(1, MAX_REDUCE_GROUPS)
}

impl Backend for GpuBackend {
    type Real = f32;
    type Lattice = D3Q19;
    type Grid = GpuGrid;

    fn name(&self) -> String {
        format!("wgpu ({}, {}, {} f32)", self.ctx.info.name, self.api(), D3Q19::NAME)
    }

    fn create_grid(&self, spec: &GridSpec, geom: &Geometry) -> Result<GpuGrid> {
        spec.validate(D3Q19::Q, 4, D3Q19::D)?;
        check_geom(spec, geom)?;
        let per = self.planes_per_binding(spec.dims.cells())?;
        let kernels = self.kernels(per)?;
        self.ctx.checked("creating a grid", || GpuGrid::new(&self.ctx, kernels, spec, geom))
    }

    fn set_geometry(&self, grid: &mut GpuGrid, geom: &Geometry) -> Result<()> {
        check_geom(&grid.spec, geom)?;
        // Recorded into the batch: a device error comes with its submission.
        grid.set_geometry(&self.ctx, geom);
        Ok(())
    }

    fn upload_populations(&self, grid: &mut GpuGrid, f: &[f32]) -> Result<()> {
        let n = grid.cells();
        let want = D3Q19::Q * n;
        if f.len() != want {
            return Err(LbmError::LengthMismatch { what: "populations", expected: want, got: f.len() });
        }
        let per = grid.kernels.per;
        self.ctx.checked("upload_populations", || {
            for g in 0..SRC.buffers(per) {
                let p = SRC.planes_of(per, g);
                let mut part = f[p.start as usize * n..p.end as usize * n].to_vec();
                shift(&mut part, p.start as usize, n, -1.0);
                for bufs in &grid.pops {
                    self.ctx.write(kind::POPULATIONS, &bufs[g as usize], 0, bytemuck::cast_slice(&part));
                }
            }
            Ok(())
        })
    }

    fn download_populations(&self, grid: &GpuGrid) -> Result<Vec<f32>> {
        let mut f = self.ctx.checked("download_populations", || {
            self.read_planes(kind::POPULATIONS, &grid.pops[grid.cur], grid.cells())
        })?;
        shift(&mut f, 0, grid.cells(), 1.0);
        Ok(f)
    }

    fn set_force_field(&self, grid: &mut GpuGrid, force: Option<&[f32]>) -> Result<()> {
        if let Some(f) = force {
            let want = 3 * grid.cells();
            if f.len() != want {
                return Err(LbmError::LengthMismatch { what: "force field", expected: want, got: f.len() });
            }
        }
        self.ctx.checked("set_force_field", || {
            grid.set_force_field(&self.ctx, force);
            Ok(())
        })
    }

    fn save_state(&self, grid: &GpuGrid) -> Result<lbm_core::backend::GridState<f32>> {
        let n = grid.cells();
        let buffers = self.ctx.checked("save_state", || {
            Ok([
                self.read_planes(kind::POPULATIONS, &grid.pops[0], n)?,
                self.read_planes(kind::POPULATIONS, &grid.pops[1], n)?,
            ])
        })?;
        Ok(lbm_core::backend::GridState { buffers, current: grid.cur, force: self.download_force_field(grid)? })
    }

    fn load_state(&self, grid: &mut GpuGrid, s: &lbm_core::backend::GridState<f32>) -> Result<()> {
        let n = grid.cells();
        let want = D3Q19::Q * n;
        for b in &s.buffers {
            if b.len() != want {
                return Err(LbmError::LengthMismatch { what: "saved populations", expected: want, got: b.len() });
            }
        }
        if s.current > 1 {
            return Err(invalid("saved current buffer", s.current, "must be 0 or 1"));
        }
        self.set_force_field(grid, s.force.as_deref())?;
        let per = grid.kernels.per;
        self.ctx.checked("load_state", || {
            for (k, bufs) in grid.pops.iter().enumerate() {
                for g in 0..SRC.buffers(per) {
                    let p = SRC.planes_of(per, g);
                    let part = &s.buffers[k][p.start as usize * n..p.end as usize * n];
                    self.ctx.write(kind::POPULATIONS, &bufs[g as usize], 0, bytemuck::cast_slice(part));
                }
            }
            Ok(())
        })?;
        grid.cur = s.current;
        Ok(())
    }

    fn download_force_field(&self, grid: &GpuGrid) -> Result<Option<Vec<f32>>> {
        if !grid.has_field {
            return Ok(None);
        }
        let f = self
            .ctx
            .checked("download_force_field", || self.read_planes(kind::FORCE_FIELD, &grid.force, grid.cells()))?;
        Ok(Some(f))
    }

    fn stream_collide(&self, grid: &mut GpuGrid, p: &StepParams<f32>) -> Result<()> {
        let pipeline = grid.kernels.get(&self.ctx, Kernel::StreamCollide)?;
        let launch = self.cell_launch(grid.cells())?;
        // Recorded, not submitted: no error scope (a device error comes
        // with the next submission).
        let prm = &mut grid.params;
        prm.omega = p.omega;
        // As the CPU's Relax::new: omega- from the step's omega, in f64.
        prm.omega_minus = grid.spec.collision.omega_minus(p.omega as f64) as f32;
        prm.step_force = [p.force[0], p.force[1], p.force[2], 0.0];
        prm.inlet = p.inlet;
        prm.has_force = (grid.has_field || p.force.iter().any(|&v| v != 0.0)) as u32;
        // Only when it changed: a steady run writes its uniform once.
        if grid.params_written != Some(*prm) {
            self.ctx.write(kind::PARAMS, &grid.params_buf, 0, bytemuck::bytes_of(prm));
            grid.params_written = Some(*prm);
        }
        let cur = grid.cur;
        self.ctx.dispatch(
            "stream_collide",
            &pipeline,
            &[Some(&grid.grid_bg), Some(&grid.read_bg[cur]), Some(&grid.rw_bg[1 - cur])],
            launch,
        );
        grid.cur = 1 - cur;
        Ok(())
    }

    fn macroscopic(&self, grid: &GpuGrid) -> Result<MacroFields<f32>> {
        let n = grid.cells();
        let planes = self.ctx.checked("macroscopic", || {
            self.macroscopic_on_device(grid)?;
            let s = grid.scratch.lock().unwrap_or_else(|p| p.into_inner());
            let (bufs, _) = s.macro_out.as_ref().expect("allocated by macroscopic_on_device");
            self.read_planes(kind::MACRO, bufs, n)
        })?;
        let rho = planes[..n].to_vec();
        let u = (0..n).map(|c| [planes[n + c], planes[2 * n + c], planes[3 * n + c]]).collect();
        Ok(MacroFields { rho, u })
    }

    fn diagnostics(&self, grid: &GpuGrid) -> Result<Diagnostics> {
        let pipeline = grid.kernels.get(&self.ctx, Kernel::Diagnostics)?;
        let parts: Vec<DiagPartial> = self.ctx.checked("diagnostics", || {
            let mut s = grid.scratch.lock().unwrap_or_else(|p| p.into_inner());
            let (buf, bg, groups) = s.diag.get_or_insert_with(|| {
                let groups = reduce_groups(grid.cells());
                let size = (groups as usize * std::mem::size_of::<DiagPartial>()) as u64;
                let buf = self.ctx.storage("diagnostics partials", size);
                let bg = self.ctx.bind_group("diagnostics", &grid.kernels.layouts.partials, 0, &[&buf]);
                (buf, bg, groups)
            });
            self.ctx.dispatch(
                "diagnostics",
                &pipeline,
                &[Some(&grid.grid_bg), Some(&grid.read_bg[grid.cur]), Some(bg)],
                [*groups, 1],
            );
            let size = *groups as u64 * std::mem::size_of::<DiagPartial>() as u64;
            let raw = self.ctx.read(kind::DIAGNOSTICS, buf, 0, size)?;
            Ok(bytemuck::pod_collect_to_vec(&raw))
        })?;
        let mut d = Diagnostics { min_population: f64::INFINITY, ..Default::default() };
        let (mut key, mut cell, mut bad, mut min_cell) = (0u32, 0u32, u32::MAX, u32::MAX);
        for p in &parts {
            d.mass += p.mass as f64;
            d.momentum[0] += p.mom_x as f64;
            d.momentum[1] += p.mom_y as f64;
            d.momentum[2] += p.mom_z as f64;
            // Partials come in cell order per workgroup but interleaved across
            // workgroups: ties go to the lowest cell explicitly.
            let v = p.min_population as f64;
            if p.min_cell != u32::MAX && (v < d.min_population || (v == d.min_population && p.min_cell < min_cell)) {
                d.min_population = v;
                min_cell = p.min_cell;
            }
            if p.max_key > key || (p.max_key == key && p.max_cell < cell) {
                key = p.max_key;
                cell = p.max_cell;
            }
            bad = bad.min(p.first_bad);
            d.fluid_cells += p.fluid as usize;
        }
        // Mass was summed as deviations rho - 1.
        d.mass += d.fluid_cells as f64;
        d.max_speed = match key {
            0 => 0.0,
            u32::MAX => f64::NAN,
            k => f32::from_bits(k) as f64,
        };
        d.max_speed_cell = if key == 0 { 0 } else { cell as usize };
        d.first_non_finite = (bad != u32::MAX).then_some(bad as usize);
        // As the CPU: cell 0 when no population was below +inf.
        d.min_population_cell = if min_cell == u32::MAX { 0 } else { min_cell as usize };
        Ok(d)
    }

    fn obstacle_forces(&self, grid: &GpuGrid, n: usize) -> Result<Vec<[f64; 3]>> {
        self.link_forces(grid, n, &[], false)
    }

    fn obstacle_forces_excluding(&self, grid: &GpuGrid, n: usize, exclude: &[CellBox]) -> Result<Vec<[f64; 3]>> {
        self.link_forces(grid, n, exclude, true)
    }

    fn refill(&self, grid: &mut GpuGrid, cells: &[(u32, [f64; 3])]) -> Result<()> {
        if cells.is_empty() {
            return Ok(());
        }
        let n = grid.cells();
        if let Some(&(c, _)) = cells.iter().find(|(c, _)| *c as usize >= n) {
            return Err(invalid("refill cell", c, format!("outside the grid of {n} cells")));
        }
        let pipeline = grid.kernels.get(&self.ctx, Kernel::Refill)?;
        // Recorded into the batch: a device error comes with its submission.
        let mut s = grid.scratch.lock().unwrap_or_else(|p| p.into_inner());
        if s.refill.as_ref().is_none_or(|r| r.2 < cells.len()) {
            let cap = cells.len().next_power_of_two();
            let bytes = (16 + 16 * cap) as u64;
            let buf = self.ctx.storage("refill list", bytes);
            let bg = self.ctx.bind_group("refill list", &grid.kernels.layouts.list, 1, &[&buf]);
            s.refill = Some((buf, bg, cap));
        }
        let (buf, bg, _) = s.refill.as_ref().expect("allocated above");
        let header = RefillHeader { count: cells.len() as u32, pad: [0; 3] };
        // Sorted by cell: the kernel looks listed neighbours up by bisection.
        let mut items: Vec<RefillCell> = cells
            .iter()
            .map(|&(cell, u)| RefillCell { cell, ux: u[0] as f32, uy: u[1] as f32, uz: u[2] as f32 })
            .collect();
        items.sort_by_key(|i| i.cell);
        self.ctx.write(kind::LISTS, buf, 0, bytemuck::bytes_of(&header));
        self.ctx.write(kind::LISTS, buf, 16, bytemuck::cast_slice(&items));
        // One invocation per listed cell (64 per workgroup, boundaries.wgsl).
        let launch = self.ctx.fold((cells.len() as u64).div_ceil(64) as u32)?;
        self.ctx.dispatch(
            "refill",
            &pipeline,
            &[Some(&grid.grid_bg), None, Some(bg), Some(&grid.rw_bg[grid.cur])],
            launch,
        );
        Ok(())
    }

    /// BGK, TRT and regularised BGK: every kernel that collides (the step,
    /// its patch variant, the fill) and the rescaling run all three.
    fn supports_collision(&self, _: &lbm_core::grid::Collision) -> bool {
        true
    }

    fn sync(&self) -> Result<()> {
        self.ctx.wait()
    }

    fn submit(&self) -> Result<()> {
        self.ctx.submit()
    }

    fn counters(&self) -> Option<DeviceCounters> {
        Some(self.ctx.counters())
    }

    /// The calling thread: the host side records and submits the device's
    /// work (and compiles its pipelines on first use), which a rayon worker
    /// would not run faster.
    fn host_pool(&self) -> HostPool {
        HostPool::here()
    }
}
