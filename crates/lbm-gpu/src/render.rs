//! [`GpuRenderer`]: the single-scattering volume renderer of
//! `lbm_core::render` on the device, step for step (`shaders/render_light.wgsl`,
//! `shaders/render_rays.wgsl`).
//!
//! 1. The light volume: one dispatch per slice normal to the light's
//!    dominant axis, all in one pass in the order the light crosses them;
//!    each slice is the previous one (bilinear, one slice back along the
//!    light) attenuated by the trapezoid-rule density between them.
//! 2. One invocation per pixel: the ray through the pixel centre, marched
//!    front to back at `step` voxels, ended at the first obstacle, whose
//!    surface is shaded with the light volume one voxel out.
//!
//! The density is a [`GpuVolume`]: uploaded from a host [`ScalarGrid`] or
//! made on the device by [`crate::GpuSmoke::resample`]; the image is the
//! only readback. Directions, camera axes and the light march's steps are
//! computed on the host in f64 as the CPU does, then rounded to f32; the
//! per-sample arithmetic is f32.

use std::sync::Arc;

use bytemuck::{Pod, Zeroable};
use lbm_core::error::{LbmError, Result};
use lbm_core::geometry::Shape;
use lbm_core::grid::Dims;
use lbm_core::render::{Camera, Encoding, Image, Light, RenderParams, cross, dot, normalize, sub};
use lbm_core::smoke::ScalarGrid;

use crate::backend::GpuBackend;
use crate::context::kind;
use crate::context::{Access, Context, Dispatch};
use crate::shader;

/// Workgroup size of the render stages (`WG_RENDER`).
const WG_RENDER: u32 = 64;

/// A shape as the shaders read it (`GpuShape` in `shaders/shared/shapes.wgsl`,
/// which gives each kind's fields).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuShape {
    /// `SHAPE_*` in shapes.wgsl: 0 sphere, 1 box, 2 turned box, 3 cylinder, 4 capsule, 5 mesh.
    pub kind: u32,
    /// A smoke source's density (unused for obstacles).
    pub value: f32,
    /// Mesh: number of triangles.
    pub count: u32,
    /// Padding.
    pub pad: u32,
    /// Mesh: first triangle (vec4 index), first bin word, bins along y and z.
    pub info: [u32; 4],
    /// First point (and radius).
    pub a: [f32; 4],
    /// Second point or half sizes.
    pub b: [f32; 4],
    /// Rotation row 0, or a mesh's bin origin and densities.
    pub r0: [f32; 4],
    /// Rotation row 1.
    pub r1: [f32; 4],
    /// Rotation row 2.
    pub r2: [f32; 4],
}

/// Shapes with the triangles and bins of their meshes, as the render stages
/// bind them (`obstacles`, `mesh_tris`, `mesh_bins`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PackedShapes {
    /// One entry per shape.
    pub shapes: Vec<GpuShape>,
    /// Three corners per triangle, every mesh's after the previous one's.
    pub tris: Vec<[f32; 4]>,
    /// Per mesh: its bins' CSR starts, then their triangle numbers.
    pub bins: Vec<u32>,
}

impl GpuShape {
    /// `shape` rounded to f32, with `value`; `None` for a mesh, which needs
    /// its triangles (see [`PackedShapes::new`]).
    pub fn primitive(shape: &Shape, value: f32) -> Option<Self> {
        let v = |p: [f64; 3], w: f64| [p[0] as f32, p[1] as f32, p[2] as f32, w as f32];
        let mut g = Self { value, ..Self::default() };
        match shape {
            Shape::Sphere { center, radius } => {
                g.a = v(*center, *radius);
            }
            Shape::Cuboid { min, max } => {
                (g.kind, g.a, g.b) = (1, v(*min, 0.0), v(*max, 0.0));
            }
            Shape::OrientedBox { center, half, rotation } => {
                (g.kind, g.a, g.b) = (2, v(*center, 0.0), v(*half, 0.0));
                let m = &rotation.m;
                (g.r0, g.r1, g.r2) = (v(m[0], 0.0), v(m[1], 0.0), v(m[2], 0.0));
            }
            Shape::Cylinder { a, b, radius } => {
                (g.kind, g.a, g.b) = (3, v(*a, *radius), v(*b, 0.0));
            }
            Shape::Capsule { a, b, radius } => {
                (g.kind, g.a, g.b) = (4, v(*a, *radius), v(*b, 0.0));
            }
            Shape::Tube { a, b, inner, outer } => {
                (g.kind, g.a, g.b) = (6, v(*a, *outer), v(*b, *inner));
            }
            Shape::Mesh(_) => return None,
        }
        Some(g)
    }
}

impl PackedShapes {
    /// Every shape, meshes with their triangles and bins.
    pub fn new(shapes: &[Shape]) -> Self {
        let mut out = Self::default();
        for s in shapes {
            let g = match s {
                Shape::Mesh(m) => {
                    let f = |p: [f64; 3]| [p[0] as f32, p[1] as f32, p[2] as f32, 0.0];
                    let (lo, hi) = m.bounds();
                    let bins = m.bins();
                    let info = [out.tris.len() as u32, out.bins.len() as u32, bins.n[0] as u32, bins.n[1] as u32];
                    for t in 0..m.triangles().len() {
                        out.tris.extend(m.corners(t).map(f));
                    }
                    out.bins.extend_from_slice(bins.start);
                    out.bins.extend_from_slice(bins.items);
                    let r0 = [bins.lo[0] as f32, bins.lo[1] as f32, bins.inv[0] as f32, bins.inv[1] as f32];
                    GpuShape {
                        kind: 5,
                        count: m.triangles().len() as u32,
                        info,
                        a: f(lo),
                        b: f(hi),
                        r0,
                        ..GpuShape::default()
                    }
                }
                other => GpuShape::primitive(other, 0.0).expect("not a mesh"),
            };
            out.shapes.push(g);
        }
        out
    }
}

/// The view uniform of the render stages (`RenderUniform` in `shaders/shared/render.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RenderUniform {
    /// Density nodes per axis; `[3]`: bit `a` set where axis `a` wraps.
    pub size: [u32; 4],
    /// Origin of node 0; `[3]`: spacing.
    pub place: [f32; 4],
    /// Normalised light direction (travel); `[3]`: intensity.
    pub light: [f32; 4],
    /// Light volume: slice axis, the two in-slice axes, number of slices.
    pub light_axes: [u32; 4],
    /// Move per slice along each axis; `[3]`: path length per slice.
    pub light_step: [f32; 4],
    /// Eye; `[3]`: `tan(fov / 2)`.
    pub eye: [f32; 4],
    /// Forward axis; `[3]`: aspect ratio.
    pub forward: [f32; 4],
    /// Right axis.
    pub right: [f32; 4],
    /// Up axis.
    pub up: [f32; 4],
    /// Width, height, number of obstacles, output encoding (0 sRGB, 1 linear).
    pub image: [u32; 4],
    /// Extinction, albedo, ambient, ray step in voxels.
    pub optics: [f32; 4],
    /// Smoke colour; `[3]`: minimum transmittance.
    pub smoke_color: [f32; 4],
    /// Obstacle colour; `[3]`: exposure.
    pub obstacle_color: [f32; 4],
    /// Background colour; `[3]`: a pixel's width per unit of distance ([`Camera::pixel`]).
    pub background: [f32; 4],
    /// Outline colour; `[3]`: its width in pixels (0: no outline).
    pub outline: [f32; 4],
}

/// One slice of the light march (`LightSlice` in `shaders/render_light.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct LightSlice {
    /// Index of the slice along the slice axis.
    pub slice: u32,
    /// Its rank in the march (0: where the light enters).
    pub k: u32,
    /// Index of the slice before it.
    pub prev: u32,
    /// Padding.
    pub pad: u32,
}

/// A scalar volume on the device (a [`ScalarGrid`] whose values live in a
/// storage buffer): the renderer's density input.
pub struct GpuVolume {
    ctx: Arc<Context>,
    dims: Dims,
    origin: [f64; 3],
    spacing: f64,
    periodic: [bool; 3],
    buf: wgpu::Buffer,
}

impl std::fmt::Debug for GpuVolume {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuVolume({:?}, spacing {})", self.dims, self.spacing)
    }
}

impl GpuVolume {
    /// Uploads `grid` (its place and values).
    pub fn upload(backend: &GpuBackend, grid: &ScalarGrid) -> Result<Self> {
        if grid.data.len() != grid.dims.cells() {
            return Err(LbmError::LengthMismatch {
                what: "volume values",
                expected: grid.dims.cells(),
                got: grid.data.len(),
            });
        }
        backend.ctx.checked("uploading a volume", || {
            let mut v = Self::alloc(&backend.ctx, grid.dims, grid.origin, grid.spacing)?;
            v.periodic = grid.periodic;
            v.ctx.write(kind::VOLUME, &v.buf, 0, bytemuck::cast_slice(&grid.data));
            Ok(v)
        })
    }

    /// A zero volume of `dims` nodes from `origin` at `spacing`, clamped on every axis.
    pub(crate) fn alloc(ctx: &Arc<Context>, dims: Dims, origin: [f64; 3], spacing: f64) -> Result<Self> {
        let bytes = 4 * dims.cells() as u64;
        if bytes > ctx.max_binding_bytes() {
            return Err(LbmError::Backend(format!(
                "limit exceeded: a volume of {dims:?} nodes is {bytes} bytes, the largest storage binding of {} is {} bytes",
                ctx.info.name,
                ctx.max_binding_bytes()
            )));
        }
        Ok(Self { ctx: ctx.clone(), dims, origin, spacing, periodic: [false; 3], buf: ctx.storage("volume", bytes) })
    }

    /// Nodes per axis.
    pub fn dims(&self) -> Dims {
        self.dims
    }
    /// Node spacing, domain units.
    pub fn spacing(&self) -> f64 {
        self.spacing
    }
    /// Position of node (0,0,0), domain units.
    pub fn origin(&self) -> [f64; 3] {
        self.origin
    }
    /// Bytes of the values.
    pub fn bytes(&self) -> usize {
        4 * self.dims.cells()
    }
    pub(crate) fn buffer(&self) -> &wgpu::Buffer {
        &self.buf
    }

    /// Reads the values back into a [`ScalarGrid`].
    pub fn download(&self) -> Result<ScalarGrid> {
        let raw = self
            .ctx
            .checked("downloading a volume", || self.ctx.read(kind::VOLUME, &self.buf, 0, self.bytes() as u64))?;
        let mut g = ScalarGrid::new(self.dims, self.origin, self.spacing, self.periodic);
        g.data = bytemuck::pod_collect_to_vec(&raw);
        Ok(g)
    }
}

fn v4(a: [f64; 3], w: f64) -> [f32; 4] {
    [a[0] as f32, a[1] as f32, a[2] as f32, w as f32]
}

/// The light march of `render::light_volume`: slice axis, in-slice axes,
/// per-slice move and path, and the slices in the order the light crosses them.
struct March {
    axes: [usize; 3],
    step: [f64; 3],
    path: f64,
    slices: Vec<u32>,
}

impl March {
    fn new(dims: Dims, spacing: f64, light: &Light) -> Self {
        let dir = normalize(light.direction);
        // max_by: the last of equal maxima, as the CPU.
        let ax = (0..3).max_by(|&a, &b| dir[a].abs().total_cmp(&dir[b].abs())).unwrap_or(0);
        let step = dir.map(|c| c / dir[ax].abs());
        let n = dims.arr()[ax] as u32;
        let slices = if dir[ax] >= 0.0 { (0..n).collect() } else { (0..n).rev().collect() };
        Self { axes: [ax, (ax + 1) % 3, (ax + 2) % 3], step, path: spacing * dot(step, step).sqrt(), slices }
    }
}

/// The renderer's pipelines and the buffers it reuses from frame to frame.
pub struct GpuRenderer {
    ctx: Arc<Context>,
    light_layout: wgpu::BindGroupLayout,
    slice_layout: wgpu::BindGroupLayout,
    rays_layout: wgpu::BindGroupLayout,
    light_pipe: wgpu::ComputePipeline,
    rays_pipe: wgpu::ComputePipeline,
    uniform: wgpu::Buffer,
    light: Option<wgpu::Buffer>,
    /// Per-slice uniforms (one aligned entry each) and their bind groups.
    slices: Option<(wgpu::Buffer, Vec<wgpu::BindGroup>)>,
    pixels: Option<wgpu::Buffer>,
}

impl std::fmt::Debug for GpuRenderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuRenderer({})", self.ctx.info.name)
    }
}

impl GpuRenderer {
    /// Compiles the two render stages on `backend`'s device.
    pub fn new(backend: &GpuBackend) -> Result<Self> {
        use Access::{Read, ReadWrite, Uniform};
        let ctx = backend.ctx.clone();
        ctx.checked("creating the renderer", || {
            // Binding 4 (the rays' pixels) is unused by the light pass.
            let light_layout = ctx.layout("render light", 0, &[Uniform, Read, ReadWrite, Read, Read, Read, Read]);
            let slice_layout = ctx.layout("light slice", 0, &[Uniform]);
            let rays_layout = ctx.layout("render rays", 0, &[Uniform, Read, Read, Read, ReadWrite, Read, Read]);
            let make = |file: &shader::ShaderFile, entry: &str, groups: &[Option<&wgpu::BindGroupLayout>]| {
                let src = shader::source(file, 19);
                ctx.pipeline(entry, &src, entry, groups)
                    .map_err(|e| LbmError::Backend(format!("{} ({entry}): {e}", file.path)))
            };
            let light_pipe =
                make(&shader::RENDER_LIGHT, "render_light", &[None, Some(&light_layout), Some(&slice_layout)])?;
            let rays_pipe = make(&shader::RENDER_RAYS, "render_rays", &[None, Some(&rays_layout)])?;
            Ok(Self {
                uniform: ctx.uniform("render uniform", std::mem::size_of::<RenderUniform>() as u64),
                ctx: ctx.clone(),
                light_layout,
                slice_layout,
                rays_layout,
                light_pipe,
                rays_pipe,
                light: None,
                slices: None,
                pixels: None,
            })
        })
    }

    /// The view uniform of one frame.
    fn view(
        vol: &GpuVolume,
        march: &March,
        n_obstacles: usize,
        cam: &Camera,
        light: &Light,
        p: &RenderParams,
    ) -> RenderUniform {
        let d = vol.dims.arr();
        let wrap = (0..3).fold(0u32, |m, a| m | ((vol.periodic[a] as u32) << a));
        let fwd = normalize(sub(cam.target, cam.eye));
        let right = normalize(cross(fwd, cam.up));
        let up = cross(right, fwd);
        let t = (cam.fov_deg.to_radians() / 2.0).tan();
        let aspect = cam.width as f64 / cam.height as f64;
        let [ax, u, v] = march.axes;
        let encoding = match p.encoding {
            Encoding::Srgb => 0,
            Encoding::Linear => 1,
        };
        RenderUniform {
            size: [d[0] as u32, d[1] as u32, d[2] as u32, wrap],
            place: v4(vol.origin, vol.spacing),
            light: v4(normalize(light.direction), light.intensity),
            light_axes: [ax as u32, u as u32, v as u32, march.slices.len() as u32],
            light_step: v4(march.step, march.path),
            eye: v4(cam.eye, t),
            forward: v4(fwd, aspect),
            right: v4(right, 0.0),
            up: v4(up, 0.0),
            image: [cam.width as u32, cam.height as u32, n_obstacles as u32, encoding],
            optics: [p.extinction as f32, p.albedo as f32, p.ambient as f32, p.step as f32],
            smoke_color: v4(p.smoke_color, p.min_transmittance),
            obstacle_color: v4(p.obstacle_color, p.exposure),
            background: v4(p.background, cam.pixel()),
            outline: p.outline.map_or([0.0; 4], |o| v4(o.color, o.width)),
        }
    }

    /// A storage buffer of at least `bytes` in `slot`, reused when big enough.
    fn ensure(ctx: &Context, slot: &mut Option<wgpu::Buffer>, label: &str, bytes: u64) -> wgpu::Buffer {
        if slot.as_ref().is_none_or(|b| b.size() < bytes) {
            *slot = Some(ctx.storage(label, bytes));
        }
        slot.clone().expect("allocated above")
    }

    /// Records the light march (and, with `rays`, the ray pass) for one frame.
    fn run(
        &mut self,
        vol: &GpuVolume,
        obstacles: &[Shape],
        cam: &Camera,
        light: &Light,
        p: &RenderParams,
        rays: bool,
    ) -> Result<wgpu::Buffer> {
        let march = March::new(vol.dims, vol.spacing, light);
        let view = Self::view(vol, &march, obstacles.len(), cam, light, p);
        self.ctx.write(kind::PARAMS, &self.uniform, 0, bytemuck::bytes_of(&view));
        let packed = PackedShapes::new(obstacles);
        let obs =
            self.ctx.storage("render obstacles", (std::mem::size_of::<GpuShape>() * packed.shapes.len().max(1)) as u64);
        self.ctx.write(kind::SHAPES, &obs, 0, bytemuck::cast_slice(&packed.shapes));
        let tris = self.ctx.storage("mesh triangles", (16 * packed.tris.len().max(1)) as u64);
        self.ctx.write(kind::SHAPES, &tris, 0, bytemuck::cast_slice(&packed.tris));
        let bins = self.ctx.storage("mesh bins", (4 * packed.bins.len().max(4)) as u64);
        self.ctx.write(kind::SHAPES, &bins, 0, bytemuck::cast_slice(&packed.bins));
        let light_buf = Self::ensure(&self.ctx, &mut self.light, "light volume", vol.bytes() as u64);
        // One aligned uniform entry per slice, rewritten each frame (the order depends on the light).
        let stride = self.ctx.uniform_alignment();
        let count = march.slices.len();
        if self.slices.as_ref().is_none_or(|(_, g)| g.len() != count) {
            let buf = self.ctx.uniform("light slices", stride * count as u64);
            let groups = (0..count)
                .map(|k| {
                    let at = [(&buf, k as u64 * stride, std::mem::size_of::<LightSlice>() as u64)];
                    self.ctx.bind_group_ranges("light slice", &self.slice_layout, 0, &at)
                })
                .collect();
            self.slices = Some((buf, groups));
        }
        let (slice_buf, slice_groups) = self.slices.as_ref().expect("allocated above");
        let mut entries = vec![0u8; stride as usize * count];
        for (k, &s) in march.slices.iter().enumerate() {
            let prev = if k == 0 { s } else { march.slices[k - 1] };
            let e = LightSlice { slice: s, k: k as u32, prev, pad: 0 };
            let at = k * stride as usize;
            entries[at..at + std::mem::size_of::<LightSlice>()].copy_from_slice(bytemuck::bytes_of(&e));
        }
        self.ctx.write(kind::PARAMS, slice_buf, 0, &entries);
        let light_bg = self.ctx.bind_group(
            "render light",
            &self.light_layout,
            0,
            &[&self.uniform, vol.buffer(), &light_buf, &obs, &tris, &tris, &bins],
        );
        let d = vol.dims.arr();
        let [_, u, v] = march.axes;
        let slice_launch = self.ctx.fold(((d[u] * d[v]) as u64).div_ceil(WG_RENDER as u64) as u32)?;
        let mut steps: Vec<Dispatch> = slice_groups
            .iter()
            .map(|g| Dispatch {
                pipeline: &self.light_pipe,
                groups: vec![None, Some(&light_bg), Some(g)],
                workgroups: slice_launch,
            })
            .collect();
        let rays_bg;
        let pixels;
        if rays {
            let n = cam.width * cam.height;
            pixels = Self::ensure(&self.ctx, &mut self.pixels, "pixels", 4 * n as u64);
            rays_bg = self.ctx.bind_group(
                "render rays",
                &self.rays_layout,
                0,
                &[&self.uniform, vol.buffer(), &light_buf, &obs, &pixels, &tris, &bins],
            );
            steps.push(Dispatch {
                pipeline: &self.rays_pipe,
                groups: vec![None, Some(&rays_bg)],
                workgroups: self.ctx.fold((n as u64).div_ceil(WG_RENDER as u64) as u32)?,
            });
        }
        self.ctx.dispatch_pass("render", &steps);
        Ok(if rays { self.pixels.clone().expect("allocated above") } else { light_buf })
    }

    /// As [`lbm_core::render::render`]: builds the light volume of `density`,
    /// then casts one ray per pixel; reads back only the image.
    pub fn render(
        &mut self,
        density: &GpuVolume,
        obstacles: &[Shape],
        cam: &Camera,
        light: &Light,
        p: &RenderParams,
    ) -> Result<Image> {
        if cam.width == 0 || cam.height == 0 {
            return Ok(Image { width: cam.width, height: cam.height, rgb: vec![] });
        }
        let ctx = self.ctx.clone();
        let packed = ctx.checked("render", || {
            let px = self.run(density, obstacles, cam, light, p, true)?;
            ctx.read(kind::IMAGE, &px, 0, 4 * (cam.width * cam.height) as u64)
        })?;
        let words: Vec<u32> = bytemuck::pod_collect_to_vec(&packed);
        let rgb = words.iter().flat_map(|w| [*w as u8, (*w >> 8) as u8, (*w >> 16) as u8]).collect();
        Ok(Image { width: cam.width, height: cam.height, rgb })
    }

    /// [`GpuRenderer::render`] of a host density (uploaded first).
    pub fn render_grid(
        &mut self,
        backend: &GpuBackend,
        density: &ScalarGrid,
        obstacles: &[Shape],
        cam: &Camera,
        light: &Light,
        p: &RenderParams,
    ) -> Result<Image> {
        let vol = GpuVolume::upload(backend, density)?;
        self.render(&vol, obstacles, cam, light, p)
    }

    /// As [`lbm_core::render::light_volume`], read back (for tests and output).
    pub fn light_volume(
        &mut self,
        density: &GpuVolume,
        obstacles: &[Shape],
        light: &Light,
        extinction: f64,
    ) -> Result<ScalarGrid> {
        let p = RenderParams { extinction, ..RenderParams::default() };
        let cam = Camera::looking_at([0.0; 3], [0.0, 0.0, -1.0]);
        let ctx = self.ctx.clone();
        let raw = ctx.checked("light volume", || {
            let buf = self.run(density, obstacles, &cam, light, &p, false)?;
            ctx.read(kind::VOLUME, &buf, 0, density.bytes() as u64)
        })?;
        let mut g = ScalarGrid::new(density.dims, density.origin, density.spacing, density.periodic);
        g.data = bytemuck::pod_collect_to_vec(&raw);
        Ok(g)
    }

    /// Bytes of device memory the renderer holds now (light volume, slice
    /// uniforms, image).
    pub fn device_bytes(&self) -> u64 {
        let mut b = self.uniform.size();
        b += self.light.as_ref().map_or(0, wgpu::Buffer::size);
        b += self.slices.as_ref().map_or(0, |(s, _)| s.size());
        b += self.pixels.as_ref().map_or(0, wgpu::Buffer::size);
        b
    }
}
