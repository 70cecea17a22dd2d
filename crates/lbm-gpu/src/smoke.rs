//! [`GpuSmoke`]: the smoke density of `lbm_core::smoke::Smoke` resident on
//! the device, advected by `shaders/smoke_advect.wgsl` with the velocity of
//! the [`GpuBackend`]'s grids, so a GPU run reads back no velocity and no
//! density (the renderer takes [`GpuSmoke::resample`] as it is).
//!
//! Same fields as the CPU: the coarse density over the domain and one fine
//! density per active patch, packed one after the other in one buffer
//! (coarse first, then the patches in slot order); the kernel finds a
//! node's field from the offsets. Velocity: before each step
//! `macroscopic.wgsl` runs on every grid and its `u` planes are copied into
//! one packed buffer (patches first, coarse last, as
//! [`lbm_core::refine::FieldSampler`] orders them).
//!
//! Arithmetic is f32 (the CPU uses f64 and stores f32): back-traced points
//! and interpolated values differ from the CPU's by f32 round-off; the range
//! of the interpolant holds exactly (every cubic pass and every blend is
//! clamped to the values it came from, as on the CPU).

use std::sync::Arc;

use bytemuck::{Pod, Zeroable};
use lbm_core::error::{LbmError, Result};
use lbm_core::grid::{Dims, GridSpec};
use lbm_core::smoke::{ScalarGrid, SmokeParams, SmokeSource, resample_dims, smoke_dims};

use crate::backend::GpuBackend;
use crate::context::kind;
use crate::context::{Access, Context};
use crate::grid::GpuGrid;
use crate::render::{GpuShape, GpuVolume};
use crate::shader::{self, MACRO_OUT};

/// Workgroup size of `smoke_advect.wgsl` (`WG_SMOKE`).
const WG_SMOKE: u32 = 64;

/// A regular grid of nodes as the smoke kernel reads it (`SmokeField` in
/// `shaders/smoke_advect.wgsl`): node `(i, j, k)` at `origin + spacing * (i, j, k)`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SmokeField {
    /// Nodes per axis; `[3]`: offset of node 0 in its buffer, in floats.
    pub size: [u32; 4],
    /// Origin in domain units; `[3]`: spacing.
    pub place: [f32; 4],
    /// Per axis 1 where indices wrap (periodic); `[3]`: the density's
    /// resolution factor over its lattice grid (1 for a velocity grid).
    pub wrap: [u32; 4],
}

/// The uniform of `shaders/smoke_advect.wgsl` (`SmokeUniform`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SmokeUniform {
    /// `smoke_resample`: nodes per axis of the grid written; `[3]`: its offset.
    pub target_size: [u32; 4],
    /// `smoke_resample`: its origin; `[3]`: spacing.
    pub target_place: [f32; 4],
    /// Step length, coarse steps.
    pub dt: f32,
    /// Density fields (coarse first).
    pub field_count: u32,
    /// Velocity grids (coarse last).
    pub vel_count: u32,
    /// Smoke sources.
    pub source_count: u32,
    /// [`SmokeParams::blend_width`], lattice nodes (each field scales it by its factor).
    pub blend_width: f32,
    /// Nodes of all density fields.
    pub total: u32,
    /// [`SmokeParams::density_floor`]: an advected value below it in
    /// magnitude becomes 0.
    pub floor: f32,
    /// Padding to 16 bytes.
    pub pad: u32,
}

/// Where a density field's nodes sit (a [`ScalarGrid`] without its values).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Place {
    dims: Dims,
    origin: [f64; 3],
    spacing: f64,
    periodic: [bool; 3],
    /// Nodes per lattice node per axis.
    resolution: usize,
}

impl Place {
    /// The place of `ScalarGrid::on_grid_refined(spec, whole_domain, s)`, without its values.
    fn on_grid(spec: &GridSpec, whole_domain: bool, s: usize) -> Self {
        let s = s.max(1);
        let periodic = std::array::from_fn(|a| whole_domain && spec.boundaries.periodic_axis(a));
        let dims = smoke_dims(spec.dims, periodic, s);
        Self { dims, origin: spec.origin, spacing: spec.spacing / s as f64, periodic, resolution: s }
    }
    fn grid(&self) -> ScalarGrid {
        ScalarGrid::new(self.dims, self.origin, self.spacing, self.periodic)
    }
    fn field(&self, offset: usize) -> SmokeField {
        let d = self.dims.arr();
        let o = self.origin;
        SmokeField {
            size: [d[0] as u32, d[1] as u32, d[2] as u32, offset as u32],
            place: [o[0] as f32, o[1] as f32, o[2] as f32, self.spacing as f32],
            wrap: [self.periodic[0] as u32, self.periodic[1] as u32, self.periodic[2] as u32, self.resolution as u32],
        }
    }
}

/// The velocity grid of a lattice grid spec: wraps where the spec is
/// periodic (as `refine::stencil`), node `c` at `origin + spacing * c`.
fn velocity_field(spec: &GridSpec, offset: usize) -> SmokeField {
    Place::on_grid(spec, true, 1).field(offset)
}

/// The pipelines of `smoke_advect.wgsl` and their one bind group layout.
struct Kernels {
    layout: wgpu::BindGroupLayout,
    advect: wgpu::ComputePipeline,
    sources: wgpu::ComputePipeline,
    resample: wgpu::ComputePipeline,
}

impl Kernels {
    fn new(ctx: &Context) -> Result<Self> {
        use Access::{Read, ReadWrite, Uniform};
        let layout = ctx.layout("smoke", 0, &[Uniform, Read, Read, ReadWrite, Read, Read, Read]);
        let src = shader::source(&shader::SMOKE_ADVECT, 19);
        let make = |entry: &str| {
            ctx.pipeline(entry, &src, entry, &[None, Some(&layout)])
                .map_err(|e| LbmError::Backend(format!("{} ({entry}): {e}", shader::SMOKE_ADVECT.path)))
        };
        Ok(Self {
            advect: make("smoke_advect")?,
            sources: make("smoke_sources")?,
            resample: make("smoke_resample")?,
            layout,
        })
    }
}

/// The density fields on the device: their places, the field table and two
/// packed value buffers (the current one is `cur`).
struct Fields {
    /// Coarse, then the active fine fields in slot order, with offsets.
    table: Vec<SmokeField>,
    table_buf: wgpu::Buffer,
    values: [wgpu::Buffer; 2],
    cur: usize,
    total: usize,
}

/// The packed velocity of the grids of the last step.
struct Velocity {
    buf: wgpu::Buffer,
    table_buf: wgpu::Buffer,
    count: u32,
}

/// The smoke density on the device, advected with the velocity of the
/// [`GpuBackend`]'s grids: the GPU twin of [`lbm_core::smoke::Smoke`], call
/// for call.
///
/// ```no_run
/// use lbm_core::prelude::*;
/// use lbm_core::smoke::{SmokeParams, SmokeSource};
/// use lbm_gpu::{GpuBackend, GpuSmoke};
/// let gpu = GpuBackend::new().unwrap();
/// let spec = GridSpec::new(Dims::new(32, 16, 16), 0.8, Boundaries::periodic());
/// let mut sim = Simulation::new(gpu.clone(), spec.clone(), vec![], RunParams::default()).unwrap();
/// let source = SmokeSource { shape: Shape::Sphere { center: [4.0, 8.0, 8.0], radius: 2.0 }, density: 1.0 };
/// let mut smoke = GpuSmoke::new(&gpu, &spec, vec![source], SmokeParams::default()).unwrap();
/// smoke.apply_sources().unwrap();
/// for _ in 0..10 {
///     sim.step().unwrap();
///     smoke.advect(&gpu, sim.grid(), &[], 1.0).unwrap();
/// }
/// let volume = smoke.resample(0.5).unwrap(); // stays on the device, for GpuRenderer
/// # let _ = volume;
/// ```
pub struct GpuSmoke {
    ctx: Arc<Context>,
    kernels: Kernels,
    params: SmokeParams,
    coarse_spec: GridSpec,
    coarse: Place,
    /// Per patch slot, the place of its fine field (`None`: inactive).
    fine: Vec<Option<Place>>,
    fields: Fields,
    sources: wgpu::Buffer,
    source_count: u32,
    /// [`SmokeParams::density_floor`] of the sources.
    floor: f64,
    uniform: wgpu::Buffer,
    velocity: Option<Velocity>,
    /// Bound where an entry point does not read (velocity, sources).
    dummy: wgpu::Buffer,
}

impl std::fmt::Debug for GpuSmoke {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuSmoke({:?} coarse, {} fine fields)", self.coarse.dims, self.fields.table.len() - 1)
    }
}

impl GpuSmoke {
    /// Zero density on the coarse grid `coarse` (spacing 1, whole domain), as
    /// [`lbm_core::smoke::Smoke::new`]; compiles the three smoke kernels.
    pub fn new(
        backend: &GpuBackend,
        coarse: &GridSpec,
        sources: Vec<SmokeSource>,
        params: SmokeParams,
    ) -> Result<Self> {
        let ctx = backend.ctx.clone();
        ctx.checked("creating the smoke stage", || {
            let kernels = Kernels::new(&ctx)?;
            let place = Place::on_grid(coarse, true, params.resolution(None));
            let shapes = sources
                .iter()
                .map(|s| {
                    GpuShape::primitive(&s.shape, s.density).ok_or_else(|| {
                        lbm_core::error::invalid(
                            "smoke source shape",
                            s.shape.to_string(),
                            "the GPU smoke stage takes spheres, boxes, cylinders and capsules; a mesh can be an obstacle",
                        )
                    })
                })
                .collect::<Result<Vec<GpuShape>>>()?;
            let src_buf = ctx.storage("smoke sources", (std::mem::size_of::<GpuShape>() * shapes.len().max(1)) as u64);
            ctx.write(kind::SMOKE, &src_buf, 0, bytemuck::cast_slice(&shapes));
            let fields = Self::alloc_fields(&ctx, place, &[])?;
            let floor = params.density_floor(&sources);
            Ok(Self {
                uniform: ctx.uniform("smoke uniform", std::mem::size_of::<SmokeUniform>() as u64),
                dummy: ctx.storage("smoke: unused binding", 16),
                ctx: ctx.clone(),
                kernels,
                params,
                coarse_spec: coarse.clone(),
                coarse: place,
                fine: vec![],
                fields,
                sources: src_buf,
                source_count: shapes.len() as u32,
                floor,
                velocity: None,
            })
        })
    }

    /// Zeroed value buffers and the table of coarse + `fine` (active slots in order).
    fn alloc_fields(ctx: &Context, coarse: Place, fine: &[Option<Place>]) -> Result<Fields> {
        let mut table = Vec::new();
        let mut total = 0usize;
        for p in std::iter::once(&coarse).chain(fine.iter().flatten()) {
            table.push(p.field(total));
            total += p.dims.cells();
        }
        let bytes = 4 * total as u64;
        if bytes > ctx.max_binding_bytes() || total > u32::MAX as usize {
            return Err(LbmError::Backend(format!(
                "limit exceeded: the smoke fields hold {total} nodes ({bytes} bytes), the largest storage \
                 binding of {} is {} bytes",
                ctx.info.name,
                ctx.max_binding_bytes()
            )));
        }
        let table_buf = ctx.storage("smoke fields", (std::mem::size_of::<SmokeField>() * table.len()) as u64);
        ctx.write(kind::SMOKE, &table_buf, 0, bytemuck::cast_slice(&table));
        let values = [ctx.storage("smoke density A", bytes), ctx.storage("smoke density B", bytes)];
        Ok(Fields { table, table_buf, values, cur: 0, total })
    }

    /// The uniform with the fields' counts filled in.
    fn base_uniform(&self, dt: f64) -> SmokeUniform {
        SmokeUniform {
            dt: dt as f32,
            field_count: self.fields.table.len() as u32,
            vel_count: self.velocity.as_ref().map_or(0, |v| v.count),
            source_count: self.source_count,
            blend_width: self.params.blend_width as f32,
            total: self.fields.total as u32,
            floor: self.floor as f32,
            ..Default::default()
        }
    }

    /// The bind group reading `fields`' current values and writing `out`.
    fn bind(&self, fields: &Fields, input: &wgpu::Buffer, out: &wgpu::Buffer) -> wgpu::BindGroup {
        let (vel_table, vel) = match &self.velocity {
            Some(v) => (&v.table_buf, &v.buf),
            None => (&self.dummy, &self.dummy),
        };
        self.ctx.bind_group(
            "smoke",
            &self.kernels.layout,
            0,
            &[&self.uniform, &fields.table_buf, input, out, vel_table, vel, &self.sources],
        )
    }

    /// Runs `smoke_resample` from the current fields onto `place`, written at
    /// `offset` of `out`.
    fn resample_into(&self, place: &Place, out: &wgpu::Buffer, offset: usize) -> Result<()> {
        let f = place.field(offset);
        let u = SmokeUniform { target_size: f.size, target_place: f.place, ..self.base_uniform(0.0) };
        self.ctx.write(kind::PARAMS, &self.uniform, 0, bytemuck::bytes_of(&u));
        let cur = &self.fields.values[self.fields.cur];
        let bg = self.bind(&self.fields, cur, out);
        let groups = (place.dims.cells() as u64).div_ceil(WG_SMOKE as u64) as u32;
        self.ctx.dispatch("smoke_resample", &self.kernels.resample, &[None, Some(&bg)], self.ctx.fold(groups)?);
        Ok(())
    }

    /// Replaces the fine fields by `fine`: fields kept in place are copied,
    /// slot `fill` (if it has a field in `fine`) is sampled from the current
    /// blended density.
    fn relayout(&mut self, fine: Vec<Option<Place>>, fill: Option<usize>) -> Result<()> {
        let new = Self::alloc_fields(&self.ctx, self.coarse, &fine)?;
        let cur = &self.fields.values[self.fields.cur];
        let mut copies = vec![(cur, 0u64, &new.values[0], 0u64, 4 * self.coarse.dims.cells() as u64)];
        let mut k = 1;
        let mut filled = None;
        for (s, p) in fine.iter().enumerate() {
            let Some(p) = p else { continue };
            let at = 4 * new.table[k].size[3] as u64;
            if Some(s) == fill {
                filled = Some((*p, new.table[k].size[3] as usize));
            } else {
                let o = self.table_index(s).expect("a kept field is in the old layout");
                let from = 4 * self.fields.table[o].size[3] as u64;
                copies.push((cur, from, &new.values[0], at, 4 * p.dims.cells() as u64));
            }
            k += 1;
        }
        self.ctx.copy_ranges(&copies);
        if let Some((p, offset)) = filled {
            self.resample_into(&p, &new.values[0], offset)?;
        }
        self.fields = new;
        self.fine = fine;
        Ok(())
    }

    /// As [`lbm_core::smoke::Smoke::sync_patches`]: slot `i` gets the fine
    /// field of `patches[i]` (`None`: inactive); a new or moved patch is
    /// filled by sampling the current blended density at its nodes (slot by
    /// slot, so a later slot sees the earlier ones filled, as on the CPU); a
    /// stopped one is dropped.
    pub fn sync_patches(&mut self, patches: &[Option<GridSpec>]) -> Result<()> {
        // Recorded into the batch: a device error comes with its submission.
        if self.fine.len() != patches.len() {
            let mut fine = self.fine.clone();
            fine.resize(patches.len(), None);
            self.relayout(fine, None)?;
        }
        for (i, p) in patches.iter().enumerate() {
            let want = p.as_ref().map(|s| Place::on_grid(s, false, self.params.resolution(Some(i))));
            let same = match (&self.fine[i], &want) {
                (None, None) => true,
                (Some(g), Some(w)) => g.origin == w.origin && g.dims == w.dims,
                _ => false,
            };
            if !same {
                let mut fine = self.fine.clone();
                fine[i] = want;
                self.relayout(fine, Some(i))?;
            }
        }
        Ok(())
    }

    /// As [`lbm_core::smoke::Smoke::apply_sources`]: raises the nodes inside
    /// each source to its density, on every field.
    pub fn apply_sources(&mut self) -> Result<()> {
        if self.source_count == 0 {
            return Ok(());
        }
        // Recorded into the batch: a device error comes with its submission.
        self.ctx.write(kind::PARAMS, &self.uniform, 0, bytemuck::bytes_of(&self.base_uniform(0.0)));
        let f = &self.fields;
        // In place on the current buffer; the other one is bound as the (unread) input.
        let bg = self.bind(f, &f.values[1 - f.cur], &f.values[f.cur]);
        let groups = (f.total as u64).div_ceil(WG_SMOKE as u64) as u32;
        self.ctx.dispatch("smoke_sources", &self.kernels.sources, &[None, Some(&bg)], self.ctx.fold(groups)?);
        Ok(())
    }

    /// Packs the velocity of `coarse` and `patches` (finest first) on the device.
    fn gather_velocity(
        &mut self,
        backend: &GpuBackend,
        coarse: &GpuGrid,
        patches: &[(&GridSpec, &GpuGrid)],
    ) -> Result<()> {
        if coarse.dims() != self.coarse_spec.dims {
            return Err(LbmError::Backend(format!(
                "smoke advect: coarse grid {:?} is not the smoke's {:?}",
                coarse.dims(),
                self.coarse_spec.dims
            )));
        }
        let mut grids: Vec<(&GridSpec, &GpuGrid)> = patches.to_vec();
        grids.push((&self.coarse_spec, coarse));
        let mut table = Vec::with_capacity(grids.len());
        let mut total = 0usize;
        for (spec, g) in &grids {
            if spec.dims != g.dims() {
                return Err(LbmError::Backend(format!(
                    "smoke advect: patch spec {:?} does not match its grid {:?}",
                    spec.dims,
                    g.dims()
                )));
            }
            table.push(velocity_field(spec, total));
            total += 3 * g.cells();
        }
        let bytes = 4 * total as u64;
        if bytes > self.ctx.max_binding_bytes() {
            return Err(LbmError::Backend(format!(
                "limit exceeded: the velocity of the grids is {bytes} bytes, the largest storage binding is {}",
                self.ctx.max_binding_bytes()
            )));
        }
        let table_bytes = (std::mem::size_of::<SmokeField>() * table.len()) as u64;
        let fits = self.velocity.as_ref().is_some_and(|v| v.buf.size() >= bytes && v.table_buf.size() >= table_bytes);
        if !fits {
            self.velocity = Some(Velocity {
                buf: self.ctx.storage("smoke velocity", bytes),
                table_buf: self.ctx.storage("smoke velocity grids", table_bytes),
                count: 0,
            });
        }
        let v = self.velocity.as_mut().expect("allocated above");
        v.count = table.len() as u32;
        self.ctx.write(kind::PARAMS, &v.table_buf, 0, bytemuck::cast_slice(&table));
        for ((_, g), f) in grids.iter().zip(&table) {
            backend.macroscopic_on_device(g)?;
            let n = g.cells() as u64;
            let per = g.kernels.per.clamp(1, MACRO_OUT.planes);
            let s = g.scratch.lock().unwrap_or_else(|p| p.into_inner());
            let (bufs, _) = s.macro_out.as_ref().expect("allocated by macroscopic_on_device");
            // Planes 1..4 of the macroscopic output are ux, uy, uz.
            let copies: Vec<_> = (1..4u32)
                .map(|plane| {
                    let b = &bufs[(plane / per) as usize];
                    let within = (plane % per) as u64;
                    (b, 4 * within * n, &v.buf, 4 * (f.size[3] as u64 + (plane as u64 - 1) * n), 4 * n)
                })
                .collect();
            self.ctx.copy_ranges(&copies);
        }
        Ok(())
    }

    /// One semi-Lagrangian step of length `dt` (coarse steps), then the
    /// sources, as [`lbm_core::smoke::Smoke::advect`] with the sampler of
    /// [`lbm_core::refine::Refined::sampler`]: every node of every field
    /// takes the blended density at `x - dt u(x)`, `u` trilinear on the
    /// first of `patches` whose box holds `x`, else on `coarse`.
    ///
    /// `coarse` is the coarse grid (same dims as the spec given to
    /// [`GpuSmoke::new`]); `patches` are the active patches' current specs
    /// and grids in patch order (`Refined::patch_spec` / `patch_grid`). The
    /// velocity is that of their current populations, computed on the
    /// device. Call [`GpuSmoke::sync_patches`] first, as on the CPU.
    pub fn advect(
        &mut self,
        backend: &GpuBackend,
        coarse: &GpuGrid,
        patches: &[(&GridSpec, &GpuGrid)],
        dt: f64,
    ) -> Result<()> {
        // Recorded into the batch: a device error comes with its submission.
        self.gather_velocity(backend, coarse, patches)?;
        self.ctx.write(kind::PARAMS, &self.uniform, 0, bytemuck::bytes_of(&self.base_uniform(dt)));
        let f = &self.fields;
        let bg = self.bind(f, &f.values[f.cur], &f.values[1 - f.cur]);
        let groups = (f.total as u64).div_ceil(WG_SMOKE as u64) as u32;
        self.ctx.dispatch("smoke_advect", &self.kernels.advect, &[None, Some(&bg)], self.ctx.fold(groups)?);
        self.fields.cur = 1 - self.fields.cur;
        Ok(())
    }

    /// As [`lbm_core::smoke::Smoke::resample`]: the blended density on a
    /// regular grid over the coarse domain at `spacing`, left on the device
    /// for [`crate::GpuRenderer::render`].
    pub fn resample(&self, spacing: f64) -> Result<GpuVolume> {
        // The lattice's nodes, not the density's (finer with a resolution factor).
        let place = Place {
            dims: resample_dims(self.coarse_spec.dims, spacing),
            origin: self.coarse.origin,
            spacing,
            periodic: [false; 3],
            resolution: 1,
        };
        self.ctx.checked("smoke resample", || {
            let vol = GpuVolume::alloc(&self.ctx, place.dims, place.origin, spacing)?;
            self.resample_into(&place, vol.buffer(), 0)?;
            Ok(vol)
        })
    }

    /// Sets the coarse density (e.g. an initial state), `dims.idx` order.
    pub fn upload_coarse(&mut self, data: &[f32]) -> Result<()> {
        self.upload_field(0, data)
    }

    /// Sets the fine density of active patch slot `slot`.
    pub fn upload_fine(&mut self, slot: usize, data: &[f32]) -> Result<()> {
        let k =
            self.table_index(slot).ok_or_else(|| LbmError::Backend(format!("smoke: patch slot {slot} is inactive")))?;
        self.upload_field(k, data)
    }

    fn upload_field(&mut self, k: usize, data: &[f32]) -> Result<()> {
        let f = self.fields.table[k];
        let n = (f.size[0] * f.size[1] * f.size[2]) as usize;
        if data.len() != n {
            return Err(LbmError::LengthMismatch { what: "smoke density", expected: n, got: data.len() });
        }
        self.ctx.checked("smoke upload", || {
            self.ctx.write(
                kind::SMOKE,
                &self.fields.values[self.fields.cur],
                4 * f.size[3] as u64,
                bytemuck::cast_slice(data),
            );
            Ok(())
        })
    }

    /// Index in the field table of patch slot `slot`'s field.
    fn table_index(&self, slot: usize) -> Option<usize> {
        self.fine.get(slot)?.as_ref()?;
        Some(1 + self.fine[..slot].iter().flatten().count())
    }

    fn download_field(&self, k: usize, place: &Place) -> Result<ScalarGrid> {
        let f = self.fields.table[k];
        let n = place.dims.cells();
        let raw = self.ctx.checked("smoke download", || {
            self.ctx.read(kind::SMOKE, &self.fields.values[self.fields.cur], 4 * f.size[3] as u64, 4 * n as u64)
        })?;
        let mut g = place.grid();
        g.data = bytemuck::pod_collect_to_vec(&raw);
        Ok(g)
    }

    /// Reads the coarse density back (tests, VTK output).
    pub fn download_coarse(&self) -> Result<ScalarGrid> {
        self.download_field(0, &self.coarse)
    }

    /// Reads the fine density of patch slot `slot` back, if that patch is active.
    pub fn download_fine(&self, slot: usize) -> Result<Option<ScalarGrid>> {
        match (self.table_index(slot), self.fine.get(slot).copied().flatten()) {
            (Some(k), Some(p)) => self.download_field(k, &p).map(Some),
            _ => Ok(None),
        }
    }

    /// Bytes of the density values, as [`lbm_core::smoke::Smoke::bytes`]:
    /// coarse field first, then each fine field (the device holds two copies).
    pub fn bytes(&self) -> Vec<usize> {
        std::iter::once(&self.coarse).chain(self.fine.iter().flatten()).map(|p| 4 * p.dims.cells()).collect()
    }

    /// Bytes of device memory held now: both density buffers, the tables,
    /// the sources and the packed velocity.
    pub fn device_bytes(&self) -> u64 {
        let f = &self.fields;
        let mut b = f.values.iter().map(wgpu::Buffer::size).sum::<u64>() + f.table_buf.size();
        b += self.sources.size() + self.uniform.size() + self.dummy.size();
        if let Some(v) = &self.velocity {
            b += v.buf.size() + v.table_buf.size();
        }
        b
    }
}
