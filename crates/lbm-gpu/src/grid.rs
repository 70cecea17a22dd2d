//! A grid resident on the device: split population buffers A/B, cell flags,
//! wall table, optional force field, the bind groups over them, and scratch
//! buffers that stages allocate on first use.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use lbm_core::error::{LbmError, Result};
use lbm_core::geometry::Geometry;
use lbm_core::grid::{Dims, FaceBc, GridSpec};
use lbm_core::lattice::{D3Q19, Lattice};

use crate::context::{Context, kind};
use crate::kernels::Kernels;
use crate::shader::{FORCE, SRC};
use crate::uniforms::{GridParams, collision_code};

/// Floats per slot of the wall table (`SLOT_STRIDE` in common.wgsl).
const SLOT_STRIDE: usize = 32;
/// Where a slot's spin flag, angular velocity and axis point start
/// (`SLOT_SPIN`, `SLOT_OMEGA`, `SLOT_PIVOT` in common.wgsl).
const SLOT_SPIN: usize = 22;
const SLOT_OMEGA: usize = 24;
const SLOT_PIVOT: usize = 28;
/// Face slots before the solid-id slots (`FACE_SLOTS` in common.wgsl).
const FACE_SLOTS: usize = 6;

/// Buffers a stage allocates the first time it runs on a grid.
#[derive(Default)]
pub(crate) struct Scratch {
    /// Macroscopic output planes and their bind group.
    pub macro_out: Option<(Vec<wgpu::Buffer>, wgpu::BindGroup)>,
    /// Diagnostics partials, bind group, number of workgroups.
    pub diag: Option<(wgpu::Buffer, wgpu::BindGroup, u32)>,
    /// Obstacle forces: partials and excluded boxes.
    pub forces: Option<ForceScratch>,
    /// Refill list, bind group, capacity in cells.
    pub refill: Option<(wgpu::Buffer, wgpu::BindGroup, usize)>,
    /// Patch shifts: a copy of one population buffer with its read bind
    /// group, the offset uniform and its bind group.
    pub shift: Option<ShiftScratch>,
    /// Vorticity confinement's planes and bind groups.
    pub vort: Option<VortScratch>,
}

/// What vorticity confinement needs beside the grid.
pub(crate) struct VortScratch {
    /// omega and |omega|, split as [`crate::shader::OMEGA`].
    pub omega: Vec<wgpu::Buffer>,
    /// The force before the copy, split as the force field.
    pub fout: Vec<wgpu::Buffer>,
    /// `VortParams` (eps h, the wall gap).
    pub uniform: wgpu::Buffer,
    /// The macroscopic output as group 1 (`vel`).
    pub vel_bg: wgpu::BindGroup,
    /// `omega` as group 2.
    pub omega_bg: wgpu::BindGroup,
    /// `fout` and the uniform as group 3.
    pub fout_bg: wgpu::BindGroup,
}

/// What `obstacle_forces` needs beside the grid.
pub(crate) struct ForceScratch {
    /// Per obstacle and workgroup, its share of the force.
    pub partials: wgpu::Buffer,
    /// Capacity of `partials`, in partials.
    pub parts_cap: u64,
    /// The cell boxes whose links are left out (header, then lo/hi pairs).
    pub exclude: wgpu::Buffer,
    /// Capacity of `exclude`, in boxes.
    pub boxes_cap: usize,
    /// Both as group 2.
    pub bg: wgpu::BindGroup,
}

/// What `shift_patch` needs beside the grid: the data before the move.
pub(crate) struct ShiftScratch {
    /// Copy of one population buffer, split as the grid's.
    pub copy: Vec<wgpu::Buffer>,
    /// `copy` as group 1 (`src`).
    pub copy_bg: wgpu::BindGroup,
    /// The offset (`ShiftParams`).
    pub params: wgpu::Buffer,
    /// `params` as group 3.
    pub params_bg: wgpu::BindGroup,
}

/// Source of grid ids (face buffers remember which grid's stencils they hold).
static NEXT_ID: AtomicU64 = AtomicU64::new(0);

/// A D3Q19 f32 grid on a wgpu device. Made by
/// [`GpuBackend::create_grid`](lbm_core::backend::Backend::create_grid); use it
/// only with the backend that made it.
pub struct GpuGrid {
    pub(crate) spec: GridSpec,
    /// Host copy of the geometry (refinement stencils leave solid cells out).
    pub(crate) geom: Geometry,
    /// Unique per grid of this process.
    pub(crate) id: u64,
    /// Bumped by every `set_geometry`.
    pub(crate) geom_gen: u64,
    pub(crate) kernels: Arc<Kernels>,
    pub(crate) params: GridParams,
    pub(crate) params_buf: wgpu::Buffer,
    /// What `params_buf` holds, when the step last wrote it (other writes
    /// of the uniform clear it).
    pub(crate) params_written: Option<GridParams>,
    pub(crate) cells_buf: wgpu::Buffer,
    pub(crate) walls_buf: wgpu::Buffer,
    /// Floats the wall buffer holds (its slots and wall-distance rows).
    pub(crate) wall_slots: usize,
    pub(crate) force: Vec<wgpu::Buffer>,
    pub(crate) has_field: bool,
    /// Population buffers A and B, each split into groups of planes.
    pub(crate) pops: [Vec<wgpu::Buffer>; 2],
    pub(crate) grid_bg: wgpu::BindGroup,
    pub(crate) read_bg: [wgpu::BindGroup; 2],
    pub(crate) rw_bg: [wgpu::BindGroup; 2],
    /// Which of `pops` holds the current post-collision state.
    pub(crate) cur: usize,
    pub(crate) scratch: Mutex<Scratch>,
}

impl std::fmt::Debug for GpuGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuGrid({:?}, {} planes per binding)", self.spec.dims, self.kernels.per)
    }
}

impl GpuGrid {
    /// The grid's description.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }
    /// Dimensions.
    pub fn dims(&self) -> Dims {
        self.spec.dims
    }
    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.spec.dims.cells()
    }
    /// Population planes per storage buffer (19 means one buffer per A/B).
    pub fn planes_per_binding(&self) -> u32 {
        self.kernels.per
    }
    /// Bytes of device memory this grid holds now (populations, flags,
    /// wall table, force field, scratch buffers).
    pub fn device_bytes(&self) -> u64 {
        let mut b: u64 = self.pops.iter().flatten().map(wgpu::Buffer::size).sum();
        b += self.params_buf.size() + self.cells_buf.size() + self.walls_buf.size();
        b += self.force.iter().map(wgpu::Buffer::size).sum::<u64>();
        let s = self.scratch.lock().unwrap_or_else(|p| p.into_inner());
        if let Some((v, _)) = &s.macro_out {
            b += v.iter().map(wgpu::Buffer::size).sum::<u64>();
        }
        b += s.diag.as_ref().map_or(0, |d| d.0.size());
        b += s.forces.as_ref().map_or(0, |d| d.partials.size() + d.exclude.size());
        b += s.refill.as_ref().map_or(0, |d| d.0.size());
        if let Some(sh) = &s.shift {
            b += sh.copy.iter().map(wgpu::Buffer::size).sum::<u64>() + sh.params.size();
        }
        if let Some(v) = &s.vort {
            b += v.omega.iter().chain(&v.fout).map(wgpu::Buffer::size).sum::<u64>() + v.uniform.size();
        }
        b
    }

    /// Allocates the buffers of `spec` / `geom` at the rest equilibrium.
    pub(crate) fn new(ctx: &Context, kernels: Arc<Kernels>, spec: &GridSpec, geom: &Geometry) -> Result<Self> {
        let n = spec.dims.cells();
        let per = kernels.per;
        let mut params = GridParams::new(spec.dims.arr(), &spec.boundaries, spec.force);
        params.place = [spec.origin[0] as f32, spec.origin[1] as f32, spec.origin[2] as f32, spec.spacing as f32];
        params.omega = (1.0 / spec.tau) as f32;
        params.collision = collision_code(&spec.collision);
        params.omega_minus = spec.collision.omega_minus(1.0 / spec.tau) as f32;
        let params_buf = ctx.uniform("grid params", std::mem::size_of::<GridParams>() as u64);
        ctx.write(kind::PARAMS, &params_buf, 0, bytemuck::bytes_of(&params));
        let cells_buf = ctx.storage("cells", 4 * n as u64);
        let (flags, walls, link_base) = geometry_tables(spec, geom);
        let wall_slots = walls.len();
        params.link_base = link_base;
        ctx.write(kind::PARAMS, &params_buf, 0, bytemuck::bytes_of(&params));
        let walls_buf = ctx.storage("walls", 4 * walls.len() as u64);
        ctx.write(kind::GEOMETRY, &cells_buf, 0, bytemuck::cast_slice(&flags));
        ctx.write(kind::GEOMETRY, &walls_buf, 0, bytemuck::cast_slice(&walls));
        let force = dummy_force(ctx, per);
        let make = |name: &str| -> Vec<wgpu::Buffer> {
            (0..SRC.buffers(per))
                .map(|g| {
                    // Stored shifted by the weights: the rest state is all zeros,
                    // which is what a new buffer holds.
                    ctx.storage(name, 4 * (SRC.planes_of(per, g).len() * n) as u64)
                })
                .collect()
        };
        let pops = [make("populations A"), make("populations B")];
        let l = &kernels.layouts;
        let bind = |label: &str, layout: &wgpu::BindGroupLayout, bufs: &[wgpu::Buffer]| {
            let refs: Vec<&wgpu::Buffer> = bufs.iter().collect();
            ctx.bind_group(label, layout, 0, &refs)
        };
        let read_bg = [bind("A (read)", &l.pop_read, &pops[0]), bind("B (read)", &l.pop_read, &pops[1])];
        let rw_bg = [bind("A (read-write)", &l.pop_rw, &pops[0]), bind("B (read-write)", &l.pop_rw, &pops[1])];
        let grid_bg = grid_bind_group(ctx, &kernels, &params_buf, &cells_buf, &walls_buf, &force);
        Ok(Self {
            spec: spec.clone(),
            geom: geom.clone(),
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
            geom_gen: 0,
            kernels,
            params,
            params_buf,
            params_written: Some(params),
            cells_buf,
            walls_buf,
            wall_slots,
            force,
            has_field: false,
            pops,
            grid_bg,
            read_bg,
            rw_bg,
            cur: 0,
            scratch: Mutex::default(),
        })
    }

    /// Rebuilds the group-0 bind group after a buffer in it changed.
    pub(crate) fn rebind_grid(&mut self, ctx: &Context) {
        self.grid_bg =
            grid_bind_group(ctx, &self.kernels, &self.params_buf, &self.cells_buf, &self.walls_buf, &self.force);
    }

    /// Uploads a new geometry (flags and wall table).
    pub(crate) fn set_geometry(&mut self, ctx: &Context, geom: &Geometry) {
        let (flags, walls, link_base) = geometry_tables(&self.spec, geom);
        ctx.write(kind::GEOMETRY, &self.cells_buf, 0, bytemuck::cast_slice(&flags));
        if walls.len() > self.wall_slots {
            self.walls_buf = ctx.storage("walls", 4 * walls.len() as u64);
            self.wall_slots = walls.len();
            self.rebind_grid(ctx);
        }
        ctx.write(kind::GEOMETRY, &self.walls_buf, 0, bytemuck::cast_slice(&walls));
        if self.params.link_base != link_base {
            self.params.link_base = link_base;
            ctx.write(kind::PARAMS, &self.params_buf, 0, bytemuck::bytes_of(&self.params));
            self.params_written = Some(self.params);
        }
        self.geom = geom.clone();
        self.geom_gen += 1;
    }

    /// A force field of zeros if the grid has none (the stages that write
    /// it on the device need one to write into).
    pub(crate) fn ensure_force_field(&mut self, ctx: &Context) {
        if self.has_field {
            return;
        }
        let (n, per) = (self.cells(), self.kernels.per);
        // New buffers are zero-initialised.
        self.force = (0..FORCE.buffers(per))
            .map(|g| ctx.storage("force field", 4 * (FORCE.planes_of(per, g).len() * n) as u64))
            .collect();
        self.has_field = true;
        self.params.has_field = 1;
        ctx.write(kind::PARAMS, &self.params_buf, 0, bytemuck::bytes_of(&self.params));
        self.params_written = Some(self.params);
        self.rebind_grid(ctx);
    }

    /// Sets or clears the force field.
    pub(crate) fn set_force_field(&mut self, ctx: &Context, force: Option<&[f32]>) {
        let n = self.cells();
        let per = self.kernels.per;
        match force {
            Some(f) => {
                if !self.has_field {
                    self.force = (0..FORCE.buffers(per))
                        .map(|g| ctx.storage("force field", 4 * (FORCE.planes_of(per, g).len() * n) as u64))
                        .collect();
                }
                for (g, buf) in self.force.iter().enumerate() {
                    let p = FORCE.planes_of(per, g as u32);
                    let part = &f[p.start as usize * n..p.end as usize * n];
                    ctx.write(kind::FORCE_FIELD, buf, 0, bytemuck::cast_slice(part));
                }
                self.has_field = true;
            }
            None => {
                self.force = dummy_force(ctx, per);
                self.has_field = false;
            }
        }
        self.params.has_field = self.has_field as u32;
        ctx.write(kind::PARAMS, &self.params_buf, 0, bytemuck::bytes_of(&self.params));
        self.params_written = Some(self.params);
        self.rebind_grid(ctx);
    }
}

fn grid_bind_group(
    ctx: &Context,
    kernels: &Kernels,
    params: &wgpu::Buffer,
    cells: &wgpu::Buffer,
    walls: &wgpu::Buffer,
    force: &[wgpu::Buffer],
) -> wgpu::BindGroup {
    let mut b = vec![params, cells, walls];
    b.extend(force.iter());
    ctx.bind_group("grid", &kernels.layouts.grid, 0, &b)
}

/// Stand-ins bound while no force field is set (never read: `has_field = 0`).
fn dummy_force(ctx: &Context, per: u32) -> Vec<wgpu::Buffer> {
    (0..FORCE.buffers(per)).map(|_| ctx.storage("no force field", 4)).collect()
}

/// The cell words, the wall table with its rows of wall distances, and
/// where the rows start: per cell the kind in bits 0..8, a solid cell's id
/// in bits 16..32, a fluid cell's row + 1 in bits 8..32 (0: no row). A row
/// holds the wall distance of each direction `q` whose link `-e_q` meets
/// an obstacle with interpolated walls, -1 for the others.
fn geometry_tables(spec: &GridSpec, geom: &Geometry) -> (Vec<u32>, Vec<f32>, u32) {
    let mut flags: Vec<u32> =
        geom.kind.iter().zip(&geom.solid_id).map(|(&k, &s)| k as u32 | (s as u32) << 16).collect();
    let (mut walls, _) = wall_table(spec, geom);
    let base = walls.len() as u32;
    let mut row = 0u32;
    let mut k = 0;
    while k < geom.links.len() {
        let c = geom.links[k].cell as usize;
        let start = walls.len();
        walls.extend((0..D3Q19::Q).map(|q| geom.wall_delta(c, D3Q19::E[q]).map_or(-1.0, |d| d as f32)));
        while k < geom.links.len() && geom.links[k].cell as usize == c {
            k += 1;
        }
        if walls[start..].iter().all(|&d| d < 0.0) {
            // Only links D3Q19 does not have (cube corners).
            walls.truncate(start);
            continue;
        }
        row += 1;
        assert!(row < 1 << 24, "more than 2^24 cells next to interpolated walls");
        flags[c] |= row << 8;
    }
    (flags, walls, base)
}

/// The wall table: per slot the Ladd terms `2 w_q (e_q . u_w) / c_s^2`
/// (computed in f64 and rounded, as the CPU link tables) and the velocity;
/// for a spinning obstacle also a flag, its angular velocity and axis point
/// in cell coordinates ([`lbm_core::geometry::GridSpin`]), from which the
/// shaders compute the Ladd term of each link at the point where it meets
/// the wall. Slots 0..6 are the faces, then one per solid id (0: static
/// wall cells).
fn wall_table(spec: &GridSpec, geom: &Geometry) -> (Vec<f32>, usize) {
    let ids = geom.solid_id.iter().copied().max().unwrap_or(0).max(geom.velocity.len() as u16) as usize;
    let slots = FACE_SLOTS + 1 + ids;
    let mut t = vec![0.0f32; slots * SLOT_STRIDE];
    for s in 0..slots {
        let v = if s < FACE_SLOTS {
            match spec.boundaries.faces[s] {
                FaceBc::Wall { velocity } => velocity,
                _ => [0.0; 3],
            }
        } else {
            match s - FACE_SLOTS {
                0 => [0.0; 3],
                k => geom.velocity.get(k - 1).copied().unwrap_or([0.0; 3]),
            }
        };
        let slot = &mut t[s * SLOT_STRIDE..(s + 1) * SLOT_STRIDE];
        for q in 0..D3Q19::Q {
            let e = D3Q19::E[q];
            let eu: f64 = (0..3).map(|a| e[a] as f64 * v[a]).sum();
            slot[q] = (2.0 * D3Q19::W[q] * eu / D3Q19::CS2) as f32;
        }
        for a in 0..3 {
            slot[D3Q19::Q + a] = v[a] as f32;
        }
        let spin = if s > FACE_SLOTS { geom.spin.get(s - FACE_SLOTS - 1) } else { None };
        if let Some(sp) = spin.filter(|sp| sp.omega != [0.0; 3]) {
            slot[SLOT_SPIN] = 1.0;
            for a in 0..3 {
                slot[SLOT_OMEGA + a] = sp.omega[a] as f32;
                slot[SLOT_PIVOT + a] = sp.pivot[a] as f32;
            }
        }
    }
    (t, slots)
}

/// Checks that `geom` belongs to `spec` (as the CPU backend does).
pub(crate) fn check_geom(spec: &GridSpec, geom: &Geometry) -> Result<()> {
    let n = spec.dims.cells();
    if geom.dims != spec.dims || geom.kind.len() != n || geom.solid_id.len() != n {
        return Err(LbmError::LengthMismatch { what: "geometry", expected: n, got: geom.kind.len() });
    }
    Ok(())
}
