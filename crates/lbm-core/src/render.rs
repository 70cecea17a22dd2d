//! Volume rendering of the smoke (paper section 6): single scattering.
//!
//! 1. [`light_volume`]: light intensity per voxel, built slice by slice away
//!    from the light; each slice is the previous one attenuated by the
//!    density between them (and blocked by obstacles).
//! 2. [`render`]: one ray per pixel, marched front to back through the
//!    volume's box, accumulating in-scattered light and opacity, and ended
//!    at the first obstacle surface, which is shaded (Lambert, shadowed by
//!    the light volume) and seen through the smoke in front of it.
//!
//! Positions are in domain (coarse-lattice) units; the density volume is a
//! [`ScalarGrid`] (e.g. [`crate::smoke::Smoke::resample`]).

use rayon::prelude::*;

use crate::geometry::Shape;
use crate::grid::Dims;
use crate::smoke::ScalarGrid;

/// A pinhole camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Eye position, domain units.
    pub eye: [f64; 3],
    /// Point looked at.
    pub target: [f64; 3],
    /// Up direction (need not be orthogonal to the view).
    pub up: [f64; 3],
    /// Vertical field of view, degrees (default 40).
    pub fov_deg: f64,
    /// Image width in pixels (default 512).
    pub width: usize,
    /// Image height in pixels (default 512).
    pub height: usize,
}

impl Camera {
    /// A 512x512 camera with a 40 degree field of view, looking from `eye` at `target`, y up.
    pub fn looking_at(eye: [f64; 3], target: [f64; 3]) -> Self {
        Self { eye, target, up: [0.0, 1.0, 0.0], fov_deg: 40.0, width: 512, height: 512 }
    }

    /// A camera looking along `view` at the centre of the box `[lo, hi]`,
    /// y up, from the nearest distance at which all eight corners of the box
    /// lie inside the frame, `margin` (e.g. 0.9) of the half-width and
    /// half-height from the centre.
    pub fn framing(
        lo: [f64; 3],
        hi: [f64; 3],
        view: [f64; 3],
        fov_deg: f64,
        width: usize,
        height: usize,
        margin: f64,
    ) -> Self {
        let target: [f64; 3] = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
        let fwd = normalize(view);
        let mut cam = Self { eye: sub(target, fwd), target, up: [0.0, 1.0, 0.0], fov_deg, width, height };
        if cross(fwd, cam.up).iter().all(|c| c.abs() < 1e-9) {
            cam.up = [0.0, 0.0, -1.0];
        }
        let right = normalize(cross(fwd, cam.up));
        let up = cross(right, fwd);
        let ty = (fov_deg.to_radians() / 2.0).tan() * margin;
        let tx = ty * width as f64 / height as f64;
        // A corner at (x, y, z) in view axes projects to x / (z + d): inside
        // the frame when d >= |x| / tx - z (and likewise for y).
        let mut d: f64 = 0.0;
        for k in 0..8 {
            let c: [f64; 3] = std::array::from_fn(|a| if k >> a & 1 == 1 { hi[a] } else { lo[a] });
            let r = sub(c, target);
            let (x, y, z) = (dot(r, right), dot(r, up), dot(r, fwd));
            d = d.max(x.abs() / tx - z).max(y.abs() / ty - z);
        }
        cam.eye = std::array::from_fn(|a| target[a] - d * fwd[a]);
        cam
    }

    /// A pixel's height (and width) per unit of distance along the view axis.
    pub fn pixel(&self) -> f64 {
        2.0 * (self.fov_deg.to_radians() / 2.0).tan() / self.height as f64
    }

    /// Direction of the ray through pixel `(px, py)` (row 0 at the top), normalised.
    pub fn ray(&self, px: f64, py: f64) -> [f64; 3] {
        self.rays().ray(px, py)
    }

    /// What every ray of this camera shares, for a frame's many
    /// [`Camera::ray`] calls (the view axes and the tangent of half the
    /// field of view, once).
    fn rays(&self) -> Rays {
        let fwd = normalize(sub(self.target, self.eye));
        let right = normalize(cross(fwd, self.up));
        let up = cross(right, fwd);
        let t = (self.fov_deg.to_radians() / 2.0).tan();
        let aspect = self.width as f64 / self.height as f64;
        Rays { fwd, right, up, t, aspect, width: self.width as f64, height: self.height as f64 }
    }
}

/// [`Camera::rays`]: a camera's view axes and field of view, computed once.
struct Rays {
    fwd: [f64; 3],
    right: [f64; 3],
    up: [f64; 3],
    t: f64,
    aspect: f64,
    width: f64,
    height: f64,
}

impl Rays {
    /// [`Camera::ray`]: the same expressions, so the same bits.
    #[inline]
    fn ray(&self, px: f64, py: f64) -> [f64; 3] {
        let (fwd, right, up, t) = (self.fwd, self.right, self.up, self.t);
        let sx = (2.0 * (px + 0.5) / self.width - 1.0) * t * self.aspect;
        let sy = (1.0 - 2.0 * (py + 0.5) / self.height) * t;
        normalize(std::array::from_fn(|a| fwd[a] + sx * right[a] + sy * up[a]))
    }
}

/// A directional light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// Direction the light travels in (from the light into the scene).
    pub direction: [f64; 3],
    /// Intensity entering the volume (default 1).
    pub intensity: f64,
}

impl Default for Light {
    fn default() -> Self {
        Self { direction: [0.4, -1.0, -0.3], intensity: 1.0 }
    }
}

/// How a pixel's linear colour becomes its 8-bit value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// The sRGB transfer curve (IEC 61966-2-1), what a PNG or GIF viewer
    /// assumes: light is added and attenuated in linear units, then encoded,
    /// so half the light shows as half the brightness. The default.
    Srgb,
    /// The linear value written as it is (the renderer before it encoded;
    /// dark tones crushed on a display).
    Linear,
}

/// The sRGB transfer curve: linear light in [0, 1] to its encoded value.
pub fn linear_to_srgb(c: f64) -> f64 {
    if c <= 0.003_130_8 { 12.92 * c } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 }
}

/// The inverse of [`linear_to_srgb`]: an sRGB colour value (as a colour
/// picker gives it) to linear light.
pub fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.040_45 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
}

/// A pixel channel's 8-bit value: linear `c` times `exposure`, clamped to
/// [0, 1], encoded, then rounded (half away from zero).
///
/// The value is looked up, not computed: a table (`Steps`) holds, per
/// encoding, the smallest clamped value that reaches each code, so the
/// result is the code the curve and the rounding give (unit test
/// `the_steps_give_the_codes_of_the_curve`), without a `powf` per channel
/// (three per pixel were a tenth of an early Fig. 5 frame).
pub fn encode_channel(c: f64, exposure: f64, encoding: Encoding) -> u8 {
    let v = (c * exposure).clamp(0.0, 1.0);
    Steps::of(encoding).code(v)
}

/// [`encode_channel`] computed: the clamped value encoded, then rounded.
fn encode_clamped(v: f64, encoding: Encoding) -> u8 {
    let e = match encoding {
        Encoding::Srgb => linear_to_srgb(v),
        Encoding::Linear => v,
    };
    (e * 255.0).round() as u8
}

/// Buckets of [`Steps`] over [0, 1]: the curve's steepest part (12.92 x 255
/// codes per unit, at 0) puts at most one step in a bucket.
const BUCKETS: usize = 4096;

/// Where an encoding's 8-bit code steps up. `first[k]` is the smallest
/// value in [0, 1] whose code ([`encode_clamped`]) is above `k`, found by
/// bisection over the bits (non-negative floats order as their bits); the
/// code of `v` is then the number of those at or below it, as the curve is
/// monotone. `start[b]` counts the steps in the buckets below `v`'s
/// (`b = (v * BUCKETS) as usize`, monotone in `v`), all below `v`, so a
/// lookup begins there and walks at most a step or two.
struct Steps {
    first: [f64; 255],
    start: Vec<u8>,
}

impl Steps {
    fn build(encoding: Encoding) -> Self {
        let mut first = [0.0; 255];
        for (k, f) in first.iter_mut().enumerate() {
            // The smallest bits in (lo, hi] whose code is above k.
            let (mut lo, mut hi) = (0u64, 1f64.to_bits());
            if encode_clamped(0.0, encoding) as usize > k {
                hi = 0;
            }
            while hi > lo + 1 {
                let mid = lo + (hi - lo) / 2;
                if encode_clamped(f64::from_bits(mid), encoding) as usize > k {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            *f = f64::from_bits(hi);
        }
        let bucket = |v: f64| ((v * BUCKETS as f64) as usize).min(BUCKETS);
        let start = (0..=BUCKETS).map(|b| first.iter().filter(|&&f| bucket(f) < b).count() as u8).collect();
        Self { first, start }
    }

    /// The table of `encoding`, built on first use.
    fn of(encoding: Encoding) -> &'static Self {
        static SRGB: std::sync::OnceLock<Steps> = std::sync::OnceLock::new();
        static LINEAR: std::sync::OnceLock<Steps> = std::sync::OnceLock::new();
        match encoding {
            Encoding::Srgb => SRGB.get_or_init(|| Self::build(Encoding::Srgb)),
            Encoding::Linear => LINEAR.get_or_init(|| Self::build(Encoding::Linear)),
        }
    }

    /// The code of a value in [0, 1] (NaN: 0, as the rounding's cast gives).
    #[inline]
    fn code(&self, v: f64) -> u8 {
        let mut k = self.start[((v * BUCKETS as f64) as usize).min(BUCKETS)] as usize;
        while k < 255 && self.first[k] <= v {
            k += 1;
        }
        k as u8
    }
}

/// Optical and colour parameters, with documented defaults. Colours are
/// linear RGB in [0, 1]; the defaults are named by their sRGB values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderParams {
    /// Extinction per unit density per domain unit of path (default 0.25).
    pub extinction: f64,
    /// Fraction of extinguished light scattered towards the eye (default 0.9).
    pub albedo: f64,
    /// Light reaching every point regardless of shadows, linear (default
    /// 0.05, encoded 0.25: shadows stay dark but not black).
    pub ambient: f64,
    /// Smoke colour (default near white, sRGB 0.95, 0.95, 0.92).
    pub smoke_color: [f64; 3],
    /// Obstacle colour (default a muted red, sRGB 0.75, 0.25, 0.2).
    pub obstacle_color: [f64; 3],
    /// Background colour (default dark blue-grey, sRGB 0.08, 0.09, 0.12).
    pub background: [f64; 3],
    /// Factor on the linear colour before it is encoded (default 1).
    pub exposure: f64,
    /// Output encoding (default sRGB).
    pub encoding: Encoding,
    /// Ray step in voxels of the density volume (default 0.5).
    pub step: f64,
    /// Stop a ray once its transmittance falls below this (default 0.005).
    pub min_transmittance: f64,
    /// Lines along the twelve edges of the density volume's box (default
    /// none), to show where the domain is.
    pub outline: Option<Outline>,
}

/// The domain box's outline ([`RenderParams::outline`]): lines of `width`
/// pixels along its edges, anti-aliased, in front of the smoke where the
/// edge is nearer than the volume's middle and behind it elsewhere, hidden
/// by obstacles in front of them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outline {
    /// Line colour, linear RGB (default sRGB 0.55 grey).
    pub color: [f64; 3],
    /// Line width, pixels (default 1.5).
    pub width: f64,
}

impl Default for Outline {
    fn default() -> Self {
        Self { color: [srgb_to_linear(0.55); 3], width: 1.5 }
    }
}

/// The outline's coverage of one ray: the product over the box edges in
/// front of the volume's middle of `1 - coverage` (`front`), and the same
/// for those behind it (`back`). Lines of one colour composite in any
/// order as `L (1 - keep) + keep * behind`, so no sorting is needed.
///
/// For the edge along axis `k` through `(c_i, c_j)`, the ray's nearest
/// approach to its line is found in the plane across `k`: at `t* = ((c - o)
/// . d) / |d|^2` over the two other axes, at distance `r`. A pixel there is
/// `pixel * t*` across; the line covers `clamp((w/2 - r) / (pixel t*) +
/// 1/2, 0, 1)` of it, where the nearest point lies within the edge (ends
/// extended by the half-width) and nearer than `t_end` (an obstacle).
/// `mid`: the depth dividing front from back.
pub fn outline_cover(
    o: [f64; 3],
    d: [f64; 3],
    lo: [f64; 3],
    hi: [f64; 3],
    width: f64,
    pixel: f64,
    t_end: f64,
    mid: f64,
) -> (f64, f64) {
    let (mut front, mut back) = (1.0, 1.0);
    for k in 0..3 {
        let (i, j) = ((k + 1) % 3, (k + 2) % 3);
        let dd = d[i] * d[i] + d[j] * d[j];
        if dd < 1e-24 {
            // Looking along the edge: it is a point on screen.
            continue;
        }
        for corner in 0..4 {
            let ci = if corner & 1 == 1 { hi[i] } else { lo[i] };
            let cj = if corner & 2 == 2 { hi[j] } else { lo[j] };
            let t = ((ci - o[i]) * d[i] + (cj - o[j]) * d[j]) / dd;
            if !(t > 0.0 && t < t_end) {
                continue;
            }
            let (ri, rj) = (o[i] + t * d[i] - ci, o[j] + t * d[j] - cj);
            let r = (ri * ri + rj * rj).sqrt();
            let px = pixel * t;
            let half = 0.5 * width * px;
            let along = o[k] + t * d[k];
            if along < lo[k] - half || along > hi[k] + half {
                continue;
            }
            let cover = ((half - r) / px + 0.5).clamp(0.0, 1.0);
            if cover > 0.0 {
                if t < mid { front *= 1.0 - cover } else { back *= 1.0 - cover }
            }
        }
    }
    (front, back)
}

impl Default for RenderParams {
    fn default() -> Self {
        Self {
            extinction: 0.25,
            albedo: 0.9,
            ambient: 0.05,
            smoke_color: [0.95, 0.95, 0.92].map(srgb_to_linear),
            obstacle_color: [0.75, 0.25, 0.2].map(srgb_to_linear),
            background: [0.08, 0.09, 0.12].map(srgb_to_linear),
            exposure: 1.0,
            encoding: Encoding::Srgb,
            step: 0.5,
            min_transmittance: 0.005,
            outline: None,
        }
    }
}

/// An RGB8 image, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `3 * (x + width * y)` + channel.
    pub rgb: Vec<u8>,
}

impl Image {
    /// The pixel at `(x, y)`.
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (x + self.width * y);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
    /// Mean absolute difference per channel to `other`, as a fraction of 255.
    pub fn mean_abs_diff(&self, other: &Image) -> f64 {
        let s: u64 = self.rgb.iter().zip(&other.rgb).map(|(a, b)| (*a as i32 - *b as i32).unsigned_abs() as u64).sum();
        s as f64 / (self.rgb.len().max(1) as f64 * 255.0)
    }
}

use crate::geometry::ray_box;
use crate::geometry::vec3::at;
pub use crate::geometry::vec3::{cross, dot, normalize, sub};

/// The light volume: same nodes as `density`; value = light intensity
/// arriving at the node. Slices are normal to the light's dominant axis and
/// built in the order the light crosses them: the first holds the light's
/// intensity, each next one the previous one (bilinear, at the point one
/// slice back along the light) times `exp(-extinction * density * path)`.
/// Light entering through a side face arrives unattenuated; nodes inside an
/// obstacle get none.
pub fn light_volume(density: &ScalarGrid, obstacles: &[Shape], light: &Light, extinction: f64) -> ScalarGrid {
    let dir = normalize(light.direction);
    let ax = (0..3).max_by(|&a, &b| dir[a].abs().total_cmp(&dir[b].abs())).unwrap_or(0);
    let (u, v) = ((ax + 1) % 3, (ax + 2) % 3);
    let n = density.dims.arr();
    let h = density.spacing;
    // Moving one slice along the light moves `step` in the other two axes.
    let step: [f64; 3] = dir.map(|c| c / dir[ax].abs());
    let path = h * dot(step, step).sqrt();
    let slices: Vec<usize> = if dir[ax] >= 0.0 { (0..n[ax]).collect() } else { (0..n[ax]).rev().collect() };
    let (nu, nv) = (n[u], n[v]);
    // The nodes inside an obstacle (they get no light), once for the
    // volume: only those within a node of an obstacle's bounding box can
    // be (the margin covers the box's rounding).
    let mut blocked = vec![false; density.dims.cells()];
    for shape in obstacles {
        let (lo, hi) = shape.bounds();
        let Some([xs, ys, zs]) = density.nodes_near(lo, hi) else { continue };
        blocked.par_chunks_mut(n[0] * n[1]).enumerate().filter(|(z, _)| zs.contains(z)).for_each(|(z, flags)| {
            for y in ys.clone() {
                for x in xs.clone() {
                    let i = y * n[0] + x;
                    flags[i] = flags[i] || shape.contains(density.position([x, y, z]));
                }
            }
        });
    }
    // Where a node's light comes from on the previous slice, per axis (the
    // same on every slice): the linear interpolation's two nodes and the
    // weight of the second, or `None` when the point lies outside.
    let source = |i: usize, st: f64, len: usize| {
        let s = i as f64 - st;
        (s >= 0.0 && s <= (len - 1) as f64).then(|| {
            let f = s.floor() as usize;
            (f, (f + 1).min(len - 1), s - f as f64)
        })
    };
    let from_u: Vec<_> = (0..nu).map(|i| source(i, step[u], nu)).collect();
    let from_v: Vec<_> = (0..nv).map(|i| source(i, step[v], nv)).collect();
    let mut prev_density = vec![0.0f32; nu * nv];
    let mut next_density = prev_density.clone();
    // Every slice's light in the order computed, each slice read by the
    // next, then laid out into the volume in one parallel pass (slice k of
    // `lit` is slice `slices[k]` of the volume, its node (iu, iv) at
    // `iu + nu iv`).
    let m = nu * nv;
    let mut lit = vec![0.0f32; density.dims.cells()];
    // Node (iu, iv) of slice s is s st[ax] + iu st[u] + iv st[v]. Plain
    // arithmetic and functions, not closures: whether nested closures in
    // this loop were inlined changed with unrelated edits elsewhere in the
    // crate (the frame took 1.4x as long when they were not).
    let st = [1, n[0], n[0] * n[1]];
    for (k, &s) in slices.iter().enumerate() {
        let base = s * st[ax];
        // The previous slice (none for the first, which reads none).
        let (done, rest) = lit.split_at_mut(k * m);
        let prev = &done[done.len().saturating_sub(m)..];
        rest[..m].par_chunks_mut(nu).zip(next_density.par_chunks_mut(nu)).enumerate().for_each(|(iv, (row, drow))| {
            let line = base + iv * st[v];
            for iu in 0..nu {
                let i = line + iu * st[u];
                let d = density.data[i];
                drow[iu] = d;
                row[iu] = if blocked[i] {
                    0.0
                } else if k == 0 {
                    light.intensity as f32
                } else if let (Some(su), Some(sv)) = (from_u[iu], from_v[iv]) {
                    let (l0, d0) = (bilinear(prev, nu, su, sv), bilinear(&prev_density, nu, su, sv));
                    // Trapezoid rule for the density along the segment.
                    (l0 * (-extinction * 0.5 * (d0 + d as f64) * path).exp()) as f32
                } else {
                    // Entering through a side face: half a segment of this node's density.
                    (light.intensity * (-extinction * d as f64 * 0.5 * path).exp()) as f32
                };
            }
        });
        std::mem::swap(&mut prev_density, &mut next_density);
    }
    // The slice index k of each position along the light's axis.
    let mut order = vec![0usize; n[ax]];
    for (k, &s) in slices.iter().enumerate() {
        order[s] = k;
    }
    let mut out = ScalarGrid::new(density.dims, density.origin, density.spacing, density.periodic);
    out.data.par_chunks_mut(n[0]).enumerate().for_each(|(row, line)| {
        let c = [0, row % n[1], row / n[1]];
        for (x, o) in line.iter_mut().enumerate() {
            let at = [x, c[1], c[2]];
            *o = lit[order[at[ax]] * m + at[u] + nu * at[v]];
        }
    });
    out
}

/// The bilinear interpolation of a slice `f` (rows of `nu`) between its
/// nodes `(fu, fv)`, `(gu, fv)`, `(fu, gv)` and `(gu, gv)` with weights
/// `tu` and `tv` of the second ones.
#[inline(always)]
fn bilinear(f: &[f32], nu: usize, (fu, gu, tu): (usize, usize, f64), (fv, gv, tv): (usize, usize, f64)) -> f64 {
    let (a, b, c, d) = (f[fu + nu * fv] as f64, f[gu + nu * fv] as f64, f[fu + nu * gv] as f64, f[gu + nu * gv] as f64);
    (1.0 - tv) * ((1.0 - tu) * a + tu * b) + tv * ((1.0 - tu) * c + tu * d)
}

/// What one ray gathered: colour in linear [0, 1] and the transmittance
/// left when it ended (1 = clear view of what lies behind).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RaySample {
    /// Colour, linear RGB.
    pub color: [f64; 3],
    /// Transmittance of the smoke along the ray.
    pub transmittance: f64,
    /// Whether the ray ended on an obstacle.
    pub hit_obstacle: bool,
}

/// Side of the blocks of voxels [`Lit`] flags.
const BLOCK: usize = 4;

/// Which blocks of [`BLOCK`]^3 voxels of a density could give a positive
/// trilinear sample: a block is flagged if a voxel in it, or one past its
/// upper end on any axis (the sample's second node), is above zero. A
/// sample whose first node lies in an unflagged block reads only values
/// that are not above zero (or NaN), so its `max(0)` is 0 and the ray
/// marcher adds nothing for it: such steps need no sample at all.
struct Lit {
    blocks: Dims,
    flags: Vec<bool>,
    /// Groups of [`SUPER`]^3 blocks: flagged if any of their blocks is.
    supers: Dims,
    super_flags: Vec<bool>,
    /// Per axis, the voxels of the flagged blocks lie in `lo ..= hi`
    /// (`None`: no block is flagged).
    bounds: Option<[(usize, usize); 3]>,
}

/// Samples a ray computes side by side ([`trace_with`]; 1 is the plain
/// march, sample by sample).
const BATCH: usize = 4;

/// Blocks per axis of a [`Lit`] super-block.
const SUPER: usize = 4;

impl Lit {
    fn of(g: &ScalarGrid) -> Self {
        let n = g.dims.arr();
        let blocks = Dims::new(n[0].div_ceil(BLOCK), n[1].div_ceil(BLOCK), n[2].div_ceil(BLOCK));
        let mut flags = vec![false; blocks.cells()];
        // The blocks a voxel index belongs to: its own, and the one before
        // if it is that block's upper neighbour.
        let owners = |i: usize| [Some(i / BLOCK), (i.is_multiple_of(BLOCK) && i > 0).then(|| i / BLOCK - 1)];
        for (c, v) in g.data.iter().enumerate() {
            if *v > 0.0 {
                let [x, y, z] = g.dims.coords(c);
                for bz in owners(z).into_iter().flatten() {
                    for by in owners(y).into_iter().flatten() {
                        for bx in owners(x).into_iter().flatten() {
                            flags[blocks.idx(bx, by, bz)] = true;
                        }
                    }
                }
            }
        }
        let supers = Dims::new(blocks.nx.div_ceil(SUPER), blocks.ny.div_ceil(SUPER), blocks.nz.div_ceil(SUPER));
        // Each flagged block flags its super-block and widens the bounds.
        let mut super_flags = vec![false; supers.cells()];
        let mut bounds: Option<[(usize, usize); 3]> = None;
        for (i, _) in flags.iter().enumerate().filter(|(_, f)| **f) {
            let b = blocks.coords(i);
            super_flags[supers.idx(b[0] / SUPER, b[1] / SUPER, b[2] / SUPER)] = true;
            let r: [(usize, usize); 3] =
                std::array::from_fn(|a| (b[a] * BLOCK, (b[a] * BLOCK + BLOCK - 1).min(n[a] - 1)));
            bounds = Some(match bounds {
                None => r,
                Some(o) => std::array::from_fn(|a| (o[a].0.min(r[a].0), o[a].1.max(r[a].1))),
            });
        }
        Self { blocks, flags, supers, super_flags, bounds }
    }

    /// The first node of a trilinear sample at lattice point `l`, clamped,
    /// as `sample_linear` takes it (NaN: 0).
    #[inline(always)]
    fn voxel(g: &ScalarGrid, l: [f64; 3]) -> [usize; 3] {
        let n = g.dims.arr();
        std::array::from_fn(|a| (l[a].floor().max(0.0) as usize).min(n[a] - 1))
    }

    /// Whether a trilinear sample whose first node is `v` could be positive.
    #[inline(always)]
    fn maybe(&self, v: [usize; 3]) -> bool {
        let [bx, by, bz] = v.map(|c| c / BLOCK);
        self.flags[self.blocks.idx(bx, by, bz)]
    }

    /// For a ray's sample `i` whose first node `v` lies in an unflagged
    /// block: the index of a later sample such that every sample from `i`
    /// up to the one before it has its first node in that block, or in its
    /// super-block if that is unflagged too; `None` when that is less than
    /// three samples away. `end` bounds the index (the samples the ray
    /// takes at most).
    ///
    /// Each axis of a sample's lattice point ([`March::at`]), and so its
    /// clamped node index, is monotone in the sample's index (rounding
    /// included), so if the samples at `i` and at the one before the
    /// returned index have their nodes in one box of blocks, every sample
    /// between them has too: the estimate of the distance is checked at its
    /// end, not trusted.
    #[inline]
    fn skip(&self, g: &ScalarGrid, march: &March, v: [usize; 3], l: [f64; 3], i: usize, end: usize) -> Option<usize> {
        let [sx, sy, sz] = v.map(|c| c / (BLOCK * SUPER));
        let size = if self.super_flags[self.supers.idx(sx, sy, sz)] { BLOCK } else { BLOCK * SUPER };
        let region = v.map(|c| c / size);
        let n = g.dims.arr();
        // Samples left to the ray, then the fewest on any axis to the box's side.
        let mut k = end.saturating_sub(i) as f64;
        for a in 0..3 {
            let (lo, hi) = (region[a] * size, (region[a] + 1) * size);
            // A box at the grid's end holds every clamped point beyond it.
            let room = if march.dl[a] > 0.0 && hi < n[a] {
                hi as f64 - l[a]
            } else if march.dl[a] < 0.0 && lo > 0 {
                l[a] - lo as f64
            } else {
                continue;
            };
            k = k.min(room * march.per[a]);
        }
        // Samples `i + 1 ..= i + s` lie within the estimate's distance.
        let s = k.ceil() - 1.0;
        if s.is_nan() || s < 2.0 {
            return None;
        }
        let last = i + s as usize;
        let vk = Self::voxel(g, march.at(last));
        (0..3).all(|a| vk[a] / size == region[a]).then_some(last + 1)
    }
}

/// Where a ray's samples lie: sample `i` at lattice point `l0 + i dl` of
/// the density's nodes (the point `o + (t0 + i ds) d`, to rounding: not
/// the bits of stepping `t` by `ds`, as the marcher did before), so each
/// axis is monotone in `i` and any sample is found without stepping to it.
struct March {
    l0: [f64; 3],
    dl: [f64; 3],
    /// Samples per lattice unit along each axis, `1 / |dl|`.
    per: [f64; 3],
}

impl March {
    fn new(g: &ScalarGrid, o: [f64; 3], d: [f64; 3], t0: f64, ds: f64) -> Self {
        let l0 = g.local(at(o, d, t0));
        let dl: [f64; 3] = std::array::from_fn(|a| ds * d[a] / g.spacing);
        Self { l0, dl, per: dl.map(|x| 1.0 / x.abs()) }
    }

    /// Sample `i`'s lattice point.
    #[inline(always)]
    fn at(&self, i: usize) -> [f64; 3] {
        let k = i as f64;
        std::array::from_fn(|a| self.l0[a] + k * self.dl[a])
    }

    /// The samples among `0..end` whose first node ([`Lit::voxel`]) lies
    /// in `lit`'s bounds on every axis, as `first..last` (empty unless
    /// `first < last`): any other sample's node lies in an unflagged block,
    /// so the march need not visit it.
    ///
    /// A node index is monotone in the sample's index on each axis, so the
    /// samples within an axis's bounds are one run of indices; its ends are
    /// estimated from the distances and then walked to exactly (a step or
    /// two), not trusted.
    fn within(&self, g: &ScalarGrid, lit: &Lit, end: usize) -> (usize, usize) {
        let Some(bounds) = lit.bounds else { return (0, 0) };
        let n = g.dims.arr();
        let (mut first, mut last) = (0, end);
        for (a, &(lo, hi)) in bounds.iter().enumerate() {
            let node = |i: usize| Lit::voxel(g, self.at(i))[a];
            // Where the node passes lo and hi (in samples from sample 0);
            // a bound at the grid's end holds every clamped node beyond it.
            let (to_lo, to_hi) = ((lo as f64 - self.l0[a]) * self.per[a], ((hi + 1) as f64 - self.l0[a]) * self.per[a]);
            let (lo_open, hi_open) = (lo == 0, hi == n[a] - 1);
            let (f, l) = if self.dl[a] > 0.0 {
                (
                    if lo_open { 0 } else { first_true(to_lo, end, |i| node(i) >= lo) },
                    if hi_open { end } else { first_true(to_hi, end, |i| node(i) > hi) },
                )
            } else if self.dl[a] < 0.0 {
                (
                    if hi_open { 0 } else { first_true(-to_hi, end, |i| node(i) <= hi) },
                    if lo_open { end } else { first_true(-to_lo, end, |i| node(i) < lo) },
                )
            } else if (lo..=hi).contains(&node(0)) {
                (0, end)
            } else {
                (0, 0)
            };
            (first, last) = (first.max(f), last.min(l));
        }
        (first, last)
    }
}

/// The smallest `i` in `0..=end` with `pred(i)` (`end` if none below it),
/// for a `pred` that is false up to some index and true from there on,
/// walked to from the estimate `est`.
fn first_true(est: f64, end: usize, pred: impl Fn(usize) -> bool) -> usize {
    let mut i = if est >= 0.0 { est.min(end as f64) as usize } else { 0 };
    while i < end && !pred(i) {
        i += 1;
    }
    while i > 0 && pred(i - 1) {
        i -= 1;
    }
    i
}

/// Marches one ray from `o` along the unit vector `d`, front to back
/// (`pixel`: a pixel's width per unit of distance, for the outline).
#[allow(clippy::too_many_arguments)]
pub fn trace(
    density: &ScalarGrid,
    light_vol: &ScalarGrid,
    obstacles: &[Shape],
    light: &Light,
    p: &RenderParams,
    o: [f64; 3],
    d: [f64; 3],
    pixel: f64,
) -> RaySample {
    trace_with::<BATCH>(density, light_vol, None, obstacles, light, p, o, d, pixel)
}

/// The density (clamped at 0, as the march takes it) and the light of
/// `B` samples at lattice points `l` side by side, each interpolation a
/// lane: the operations of [`ScalarGrid::linear_stencil_local`] and
/// [`ScalarGrid::apply_linear`] in their order, lane by lane, so that each
/// lane has their bits; `None` unless every sample's cell lies inside the
/// grid (`light` has `density`'s layout).
///
/// The corner of weight 0 that `apply_linear` leaves out adds `+0.0`
/// here: a sum that starts at `+0.0` never becomes `-0.0` (round to
/// nearest gives `+0.0` for an exact cancellation), so adding `+0.0`
/// leaves it as it is, and a NaN or infinite value at that corner still
/// does not reach it.
#[inline(always)]
fn lanes_inside<const B: usize>(
    density: &ScalarGrid,
    light: &ScalarGrid,
    l: &[[f64; 3]; B],
) -> Option<([f64; B], [f64; B])> {
    let n = density.dims.arr();
    let (sy, sz) = (n[0], n[0] * n[1]);
    let mut t = [[0.0; B]; 3];
    let mut base = [0usize; B];
    for j in 0..B {
        let f = l[j].map(f64::floor);
        if !(0..3).all(|a| f[a] >= 0.0 && f[a] + 2.0 <= n[a] as f64) {
            return None;
        }
        for a in 0..3 {
            t[a][j] = l[j][a] - f[a];
        }
        base[j] = density.dims.idx(f[0] as usize, f[1] as usize, f[2] as usize);
    }
    let (mut rho, mut lit) = ([0.0; B], [0.0; B]);
    for k in 0..8 {
        let off = (k & 1) + ((k >> 1) & 1) * sy + ((k >> 2) & 1) * sz;
        let mut w = [1.0; B];
        for a in 0..3 {
            for j in 0..B {
                w[j] *= if (k >> a) & 1 == 1 { t[a][j] } else { 1.0 - t[a][j] };
            }
        }
        for j in 0..B {
            let c = base[j] + off;
            let (dv, lv) = (w[j] * density.data[c] as f64, w[j] * light.data[c] as f64);
            rho[j] += if w[j] != 0.0 { dv } else { 0.0 };
            lit[j] += if w[j] != 0.0 { lv } else { 0.0 };
        }
    }
    Some((rho.map(|r| r.max(0.0)), lit))
}

/// [`trace`], skipping the samples `lit` says cannot be positive (the same
/// result: the marcher adds nothing for those).
#[allow(clippy::too_many_arguments)]
fn trace_with<const B: usize>(
    density: &ScalarGrid,
    light_vol: &ScalarGrid,
    lit: Option<&Lit>,
    obstacles: &[Shape],
    light: &Light,
    p: &RenderParams,
    o: [f64; 3],
    d: [f64; 3],
    pixel: f64,
) -> RaySample {
    let n = density.dims.arr();
    let lo = density.origin;
    let hi: [f64; 3] = std::array::from_fn(|a| lo[a] + density.spacing * (n[a] as f64 - 1.0));
    let hit = obstacles.iter().filter_map(|s| s.ray_hit(o, d)).min_by(|a, b| a.0.total_cmp(&b.0));
    let mut color = [0.0; 3];
    let mut tr = 1.0;
    let t_end = hit.map_or(f64::INFINITY, |h| h.0);
    let entry = ray_box(o, d, lo, hi);
    if let Some((t0, t1)) = entry {
        let ds = p.step * density.spacing;
        let stop = t1.min(t_end);
        // Sample i at t = first + i ds, while t < stop: at most `end` of them.
        let first = t0 + 0.5 * ds;
        let march = March::new(density, o, d, first, ds);
        let end = ((stop - first) / ds).clamp(0.0, 1e15) as usize + 2;
        // The light volume is laid out as the density (`light_volume`):
        // one stencil serves both samples.
        let shared = density.same_layout(light_vol);
        // Only the samples within the flagged blocks' bounds can add anything.
        let (mut i, last) = lit.map_or((0, end), |lit| march.within(density, lit, end));
        while i < last && first + i as f64 * ds < stop && tr > p.min_transmittance {
            let l = march.at(i);
            if let Some(lit) = lit {
                let v = Lit::voxel(density, l);
                if !lit.maybe(v) {
                    // Nothing to add here, nor (if it says so) up to the
                    // sample it returns.
                    i = lit.skip(density, &march, v, l, i, end).unwrap_or(i + 1);
                    continue;
                }
            }
            // The next B samples side by side (independent chains the
            // CPU overlaps), then composited one by one in order, each as
            // the loop's condition admits it. A sample past the ray's end
            // is computed and dropped; one in an unflagged block adds
            // nothing, as if skipped.
            // (A plain loop: `array::from_fn` over the stencils was left
            // as a call per stencil, each copied through the stack.)
            let mut rho = [0.0; B];
            let mut alpha = [0.0; B];
            let mut light_here = [0.0; B];
            let mut ls = [[0.0; 3]; B];
            for (j, l) in ls.iter_mut().enumerate() {
                *l = march.at(i + j);
            }
            // (The light is read only where the density is positive.)
            if let Some((r, lt)) = shared.then(|| lanes_inside(density, light_vol, &ls)).flatten() {
                (rho, light_here) = (r, lt);
            } else {
                for j in 0..B {
                    let st = density.linear_stencil_local(ls[j]);
                    rho[j] = density.apply_linear(&st).max(0.0);
                    if rho[j] > 0.0 {
                        light_here[j] = if shared {
                            light_vol.apply_linear(&st)
                        } else {
                            light_vol.sample_linear(at(o, d, first + (i + j) as f64 * ds))
                        };
                    }
                }
            }
            for j in 0..B {
                if rho[j] > 0.0 {
                    alpha[j] = 1.0 - (-p.extinction * rho[j] * ds).exp();
                }
            }
            let start = i;
            for j in 0..B {
                i = start + j;
                if j > 0 && !(i < last && first + i as f64 * ds < stop && tr > p.min_transmittance) {
                    break;
                }
                if rho[j] > 0.0 {
                    let l = light_here[j] * p.albedo + p.ambient;
                    for c in 0..3 {
                        color[c] += tr * alpha[j] * l * p.smoke_color[c];
                    }
                    tr *= 1.0 - alpha[j];
                }
                i += 1;
            }
        }
    }
    let behind = match hit {
        Some((t, nrm)) => {
            let q = at(o, d, t);
            let ldir = normalize(light.direction);
            let lambert = (-dot(nrm, ldir)).max(0.0);
            // Light at the surface, one voxel out (inside the body it is zero).
            let lit = light_vol.sample_linear(at(q, nrm, density.spacing)) / light.intensity.max(1e-12);
            let s = p.ambient + (1.0 - p.ambient) * lambert * lit;
            p.obstacle_color.map(|c| c * s)
        }
        None => p.background,
    };
    let (front, back) = match p.outline {
        Some(ol) => {
            let mid = entry.map_or(f64::INFINITY, |(t0, t1)| 0.5 * (t0 + t1));
            let (f, b) = outline_cover(o, d, lo, hi, ol.width, pixel, t_end, mid);
            (Some((ol.color, f)), Some((ol.color, b)))
        }
        None => (None, None),
    };
    let mut behind = behind;
    if let Some((l, keep)) = back {
        behind = std::array::from_fn(|c| l[c] * (1.0 - keep) + keep * behind[c]);
    }
    for c in 0..3 {
        color[c] += tr * behind[c];
    }
    if let Some((l, keep)) = front {
        color = std::array::from_fn(|c| l[c] * (1.0 - keep) + keep * color[c]);
    }
    RaySample { color, transmittance: tr, hit_obstacle: hit.is_some() }
}

/// Renders the density volume with obstacles: builds the light volume, then
/// casts one ray per pixel (rayon over rows). Returns an RGB8 image.
pub fn render(density: &ScalarGrid, obstacles: &[Shape], cam: &Camera, light: &Light, p: &RenderParams) -> Image {
    let lv = light_volume(density, obstacles, light, p.extinction);
    render_with_light(density, &lv, obstacles, cam, light, p)
}

/// [`render`] with a light volume computed beforehand.
pub fn render_with_light(
    density: &ScalarGrid,
    light_vol: &ScalarGrid,
    obstacles: &[Shape],
    cam: &Camera,
    light: &Light,
    p: &RenderParams,
) -> Image {
    let (w, h) = (cam.width, cam.height);
    let pixel = cam.pixel();
    let rays = cam.rays();
    let mut rgb = vec![0u8; 3 * w * h];
    // The blocks' test takes clamped indices; a periodic volume renders without it.
    let lit = (!density.periodic.iter().any(|&p| p)).then(|| Lit::of(density));
    rgb.par_chunks_mut(3 * w).enumerate().for_each(|(y, row)| {
        for x in 0..w {
            let ray = rays.ray(x as f64, y as f64);
            let s = trace_with::<BATCH>(density, light_vol, lit.as_ref(), obstacles, light, p, cam.eye, ray, pixel);
            for c in 0..3 {
                row[3 * x + c] = encode_channel(s.color[c], p.exposure, p.encoding);
            }
        }
    });
    Image { width: w, height: h, rgb }
}

#[cfg(test)]
mod framing_tests {
    use super::*;

    /// Rendering skips the samples the blocks rule out and gives, pixel for
    /// pixel, the colour of marching every sample ([`trace`]): thin
    /// streaks (so most samples are empty, and a streak's edge lies at
    /// every offset to the blocks), negative and NaN voxels, a sphere, and
    /// the volume's far corner seen from outside.
    #[test]
    fn skipping_empty_blocks_keeps_every_pixel() {
        let mut density = ScalarGrid::new(crate::grid::Dims::new(37, 22, 19), [0.5, -1.0, 0.25], 0.5, [false; 3]);
        for i in 0..density.dims.cells() {
            let p = density.position(density.dims.coords(i));
            let r2 = (p[1] - 4.3).powi(2) + (p[2] - 4.1).powi(2);
            let r3 = (p[0] - 12.0).powi(2) + (p[1] - 7.0).powi(2);
            density.data[i] = (1.0 - r2 / 1.3).max(0.0).max(0.8 - r3 / 2.0) as f32;
        }
        density.data[100] = -0.5;
        density.data[2000] = f32::NAN;
        let last = density.data.len() - 1;
        density.data[last] = 0.7;
        let obstacles = [Shape::Sphere { center: [9.0, 5.0, 4.5], radius: 1.5 }];
        let light = Light { direction: [0.3, -1.0, -0.4], intensity: 1.0 };
        let p = RenderParams::default();
        let lv = light_volume(&density, &obstacles, &light, p.extinction);
        for eye in [[-6.0, 14.0, 20.0], [30.0, 15.0, 18.0]] {
            let mut cam = Camera::looking_at(eye, [9.0, 4.0, 4.5]);
            (cam.width, cam.height) = (96, 64);
            let img = render_with_light(&density, &lv, &obstacles, &cam, &light, &p);
            let mut smoky = 0;
            for y in 0..cam.height {
                for x in 0..cam.width {
                    let s =
                        trace(&density, &lv, &obstacles, &light, &p, cam.eye, cam.ray(x as f64, y as f64), cam.pixel());
                    let want: [u8; 3] = std::array::from_fn(|c| encode_channel(s.color[c], p.exposure, p.encoding));
                    assert_eq!(img.pixel(x, y), want, "pixel ({x}, {y}) from {eye:?}");
                    smoky += usize::from(s.transmittance < 0.99);
                }
            }
            println!("from {eye:?}: {smoky} of {} pixels see smoke", cam.width * cam.height);
            assert!(smoky > 200 && smoky < cam.width * cam.height / 2, "the view holds smoke and empty space");
        }
    }

    /// The batch's lanes have the bits of the stencil and sum sample by
    /// sample (`linear_stencil_local`, `apply_linear`, clamped at 0): at
    /// random points, at points on a node along some axes (corners of
    /// weight 0, left out by the sum and adding +0.0 in the lanes), over
    /// values with -0.0, infinities and NaN among them (in the density:
    /// a NaN sum is clamped to 0, as the march takes it); and a batch with
    /// a sample whose cell leaves the grid, or at a NaN or infinite point,
    /// gives `None`.
    #[test]
    fn the_lanes_have_the_bits_of_the_stencil_sample_by_sample() {
        let mut rng = crate::test_rng::Rng(41);
        let d = Dims::new(13, 11, 9);
        let mut density = ScalarGrid::new(d, [0.5, -1.0, 2.0], 0.5, [false; 3]);
        let mut light = density.clone();
        for (a, b) in density.data.iter_mut().zip(light.data.iter_mut()) {
            let u = rng.unit();
            *a = match u {
                u if u < 0.01 => f32::NAN,
                u if u < 0.02 => f32::INFINITY,
                u if u < 0.05 => -0.0,
                u if u < 0.3 => 0.0,
                _ => rng.sym() as f32,
            };
            *b = if u > 0.99 {
                f32::NAN
            } else if u > 0.97 {
                f32::NEG_INFINITY
            } else {
                rng.unit() as f32
            };
        }
        let n = d.arr();
        let (mut batches, mut outside, mut zero_weights, mut nan) = (0, 0, 0, 0);
        for _ in 0..20_000 {
            let ls: [[f64; 3]; 4] = std::array::from_fn(|_| {
                std::array::from_fn(|a| {
                    let x = rng.unit() * (n[a] as f64 + 0.4) - 0.2;
                    if rng.unit() < 0.3 { x.floor() } else { x }
                })
            });
            let got = lanes_inside(&density, &light, &ls);
            let inside = ls.iter().all(|l| (0..3).all(|a| l[a] >= 0.0 && l[a].floor() + 2.0 <= n[a] as f64));
            let Some((rho, lit)) = got else {
                assert!(!inside, "{ls:?}: every cell is inside");
                outside += 1;
                continue;
            };
            assert!(inside, "{ls:?}: a cell is outside");
            batches += 1;
            for j in 0..4 {
                let st = density.linear_stencil_local(ls[j]);
                zero_weights += usize::from(st.w.contains(&0.0));
                let want = (density.apply_linear(&st).max(0.0), light.apply_linear(&st));
                nan += usize::from(!want.1.is_finite());
                let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
                assert!(
                    same(rho[j], want.0) && same(lit[j], want.1),
                    "{:?}: {:?} vs {want:?}",
                    ls[j],
                    (rho[j], lit[j])
                );
            }
        }
        // A NaN or infinite point (a ray through a blown-up volume's
        // bounds) is outside: the stencil's own path takes it.
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for a in 0..3 {
                let mut ls = [[2.5, 3.25, 4.5]; 4];
                ls[2][a] = bad;
                assert!(lanes_inside(&density, &light, &ls).is_none(), "{ls:?}");
            }
        }
        println!(
            "{batches} batches agree bit for bit, {outside} outside; {zero_weights} samples with a corner of weight 0, {nan} with a light not finite"
        );
        assert!(batches > 1000 && outside > 1000 && zero_weights > 1000 && nan > 100, "every case checked");
    }

    /// Samples taken [`BATCH`] at a time and composited in order give the
    /// bits of the march sample by sample (`trace_with::<1>`), with and
    /// without the block flags: on rays that end early on opacity (a
    /// `min_transmittance` the smoke crosses), at an obstacle and at the
    /// volume's side, so that a ray's end falls inside a batch.
    #[test]
    fn batched_samples_have_the_bits_of_one_by_one() {
        let mut density = ScalarGrid::new(crate::grid::Dims::new(37, 22, 19), [0.5, -1.0, 0.25], 0.5, [false; 3]);
        for i in 0..density.dims.cells() {
            let p = density.position(density.dims.coords(i));
            let r2 = (p[1] - 4.3).powi(2) + (p[2] - 4.1).powi(2);
            density.data[i] = (3.0 * (1.0 - r2 / 4.0)).max(0.0) as f32;
        }
        density.data[500] = f32::NAN;
        let obstacles = [Shape::Sphere { center: [9.0, 5.0, 4.5], radius: 1.5 }];
        let light = Light::default();
        let lv = light_volume(&density, &obstacles, &light, 0.25);
        let lit = Lit::of(&density);
        let mut rng = crate::test_rng::Rng(41);
        let (mut ended_early, mut hit) = (0, 0);
        for (k, min_t) in [0.005, 0.3, 0.6, 0.9].into_iter().enumerate() {
            let p = RenderParams { min_transmittance: min_t, extinction: 0.8, ..RenderParams::default() };
            for _ in 0..1500 {
                let o: [f64; 3] = std::array::from_fn(|a| [-4.0, -6.0, -5.0][a] + [26.0, 20.0, 18.0][a] * rng.unit());
                let d = normalize(std::array::from_fn(|a| [9.0, 4.0, 4.5][a] + 3.0 * rng.sym() - o[a]));
                for flags in [None, Some(&lit)] {
                    let one = trace_with::<1>(&density, &lv, flags, &obstacles, &light, &p, o, d, 1e-3);
                    let many = trace_with::<BATCH>(&density, &lv, flags, &obstacles, &light, &p, o, d, 1e-3);
                    let bits = |s: &RaySample| (s.color.map(f64::to_bits), s.transmittance.to_bits(), s.hit_obstacle);
                    assert_eq!(bits(&one), bits(&many), "ray {o:?} {d:?}, min transmittance {min_t}");
                    ended_early += usize::from(k > 0 && one.transmittance <= min_t && flags.is_none());
                    hit += usize::from(one.hit_obstacle && flags.is_none());
                }
            }
        }
        println!("{ended_early} rays ended on opacity, {hit} at the obstacle");
        assert!(ended_early > 500 && hit > 200, "rays end in every way");
    }

    /// Every sample a skip passes over reads an unflagged block: from
    /// random points inside and outside a volume with two smoke blobs,
    /// along random directions (axis-aligned ones included), the samples
    /// from the skip's to the one it returns, one by one, meet no flagged
    /// block (and lie where `o + t d` is, to 1e-9 nodes), no skip leaves
    /// the ray's samples, and the skips cover both super-blocks (long
    /// skips) and blocks.
    #[test]
    fn a_skip_passes_only_empty_samples() {
        let mut density = ScalarGrid::new(crate::grid::Dims::new(70, 41, 37), [0.5, -1.0, 0.25], 0.5, [false; 3]);
        for i in 0..density.dims.cells() {
            let p = density.position(density.dims.coords(i));
            let r2 = (p[0] - 10.0).powi(2) + (p[1] - 6.0).powi(2) + (p[2] - 5.0).powi(2);
            let r3 = (p[0] - 28.0).powi(2) + (p[2] - 14.0).powi(2);
            density.data[i] = if r2 < 4.0 || r3 < 1.0 { 1.0 } else { 0.0 };
        }
        let lit = Lit::of(&density);
        let mut rng = crate::test_rng::Rng(21);
        let ds = 0.25;
        let (mut skips, mut long, mut passed) = (0, 0, 0);
        for i in 0..4000 {
            let o: [f64; 3] = std::array::from_fn(|a| [-5.0, -6.0, -5.0][a] + [45.0, 32.0, 30.0][a] * rng.unit());
            let mut d: [f64; 3] = std::array::from_fn(|_| rng.sym());
            if i % 10 == 0 {
                d = [0.0; 3];
                d[i / 10 % 3] = if i % 20 == 0 { 1.0 } else { -1.0 };
            }
            let d = normalize(d);
            let march = March::new(&density, o, d, 0.5 * ds, ds);
            // 40 units of path; the last skips end at `end`.
            let end = 160;
            let mut k = 0;
            while k < end {
                let l = march.at(k);
                let v = Lit::voxel(&density, l);
                if lit.maybe(v) {
                    k += 1;
                    continue;
                }
                let Some(next) = lit.skip(&density, &march, v, l, k, end) else {
                    k += 1;
                    continue;
                };
                assert!(next > k + 2 && next <= end, "ray {o:?} {d:?}: a skip from {k} to {next}");
                skips += 1;
                let mut steps = 0;
                while k < next {
                    // The sample's node is in no flagged block, and the
                    // sample lies where `o + t d` puts it (to 1e-9 nodes).
                    let w = Lit::voxel(&density, march.at(k));
                    assert!(!lit.maybe(w), "ray {o:?} {d:?}: the skip to {next} passes a flagged block at {k}");
                    let q = density.local(at(o, d, 0.5 * ds + k as f64 * ds));
                    assert!((0..3).all(|a| (q[a] - march.at(k)[a]).abs() < 1e-9), "{q:?} {:?}", march.at(k));
                    k += 1;
                    steps += 1;
                }
                passed += steps;
                // A path through one block (2 units of a diagonal at most
                // 3.5) holds at most 14 steps: more is a super-block's skip.
                long += usize::from(steps > 16);
            }
        }
        println!("{skips} skips over {passed} samples, {long} longer than any path through one block");
        assert!(skips > 1000 && long > 100, "both kinds of skip happen");
    }

    /// The light volume, slice by slice (its nodes and weights per axis
    /// computed once, each slice reading the previous one's light from the
    /// kept slices, laid into the volume at the end), has the bits of the
    /// formula evaluated node by node on the volume itself: lights along
    /// each axis both ways, with obstacles of four shapes (the nodes inside
    /// them found within their bounding boxes by the light volume, over
    /// every node here), empty space and smoke.
    #[test]
    fn the_light_volume_has_the_bits_of_the_node_by_node_formula() {
        let mut density = ScalarGrid::new(crate::grid::Dims::new(13, 11, 9), [0.5, -1.0, 0.25], 0.5, [false; 3]);
        for i in 0..density.dims.cells() {
            let p = density.position(density.dims.coords(i));
            let r2 = (p[0] - 3.5).powi(2) + (p[1] - 1.5).powi(2) + (p[2] - 2.0).powi(2);
            density.data[i] = (1.0 - r2 / 3.0).max(0.0) as f32;
        }
        // A sphere; a box whose faces lie on nodes (the node on a face is
        // inside); a turned box and a cylinder; a sphere reaching out of
        // the volume.
        let obstacles = [
            Shape::Sphere { center: [5.0, 3.0, 3.0], radius: 0.8 },
            Shape::Cuboid { min: [1.5, 0.0, 0.75], max: [2.5, 1.0, 1.75] },
            Shape::OrientedBox {
                center: [3.2, 2.1, 2.6],
                half: [0.9, 0.3, 0.5],
                rotation: crate::geometry::Rotation::about_axis([0.3, 1.0, 0.2], 0.7),
            },
            Shape::Cylinder { a: [0.6, 3.5, 0.5], b: [2.0, 4.0, 1.5], radius: 0.45 },
            Shape::Sphere { center: [6.6, -1.2, 4.4], radius: 1.1 },
        ];
        let inside: Vec<usize> = obstacles
            .iter()
            .map(|s| {
                (0..density.dims.cells()).filter(|&i| s.contains(density.position(density.dims.coords(i)))).count()
            })
            .collect();
        println!("nodes inside each obstacle: {inside:?}");
        assert!(inside.iter().all(|&c| c > 0), "each obstacle holds nodes");
        let ext = 0.7;
        let n = density.dims.arr();
        let lights = [
            [0.3, -1.0, -0.4],
            [-1.0, 0.2, 0.3],
            [0.1, 0.3, 1.0],
            [1.0, 0.5, -0.2],
            [0.2, 1.0, 0.1],
            [0.4, -0.2, -1.0],
        ];
        for dir in lights {
            let light = Light { direction: dir, intensity: 0.9 };
            let got = light_volume(&density, &obstacles, &light, ext);
            let d = normalize(dir);
            let ax = (0..3).max_by(|&a, &b| d[a].abs().total_cmp(&d[b].abs())).unwrap();
            let (u, v) = ((ax + 1) % 3, (ax + 2) % 3);
            let step: [f64; 3] = d.map(|c| c / d[ax].abs());
            let path = density.spacing * dot(step, step).sqrt();
            let mut want = density.clone();
            let order: Vec<usize> = if d[ax] >= 0.0 { (0..n[ax]).collect() } else { (0..n[ax]).rev().collect() };
            let source = |i: usize, st: f64, len: usize| {
                let s = i as f64 - st;
                (s >= 0.0 && s <= (len - 1) as f64)
                    .then(|| (s.floor() as usize, (s.floor() as usize + 1).min(len - 1), s - s.floor()))
            };
            for (k, &sl) in order.iter().enumerate() {
                for iv in 0..n[v] {
                    for iu in 0..n[u] {
                        let mut c = [0; 3];
                        (c[ax], c[u], c[v]) = (sl, iu, iv);
                        let i = density.dims.idx(c[0], c[1], c[2]);
                        let dn = density.data[i];
                        want.data[i] = if obstacles.iter().any(|s| s.contains(density.position(c))) {
                            0.0
                        } else if k == 0 {
                            light.intensity as f32
                        } else if let (Some((fu, gu, tu)), Some((fv, gv, tv))) =
                            (source(iu, step[u], n[u]), source(iv, step[v], n[v]))
                        {
                            let at = |f: &[f32], a: usize, b: usize| {
                                let mut q = [0; 3];
                                (q[ax], q[u], q[v]) = (order[k - 1], a, b);
                                f[density.dims.idx(q[0], q[1], q[2])] as f64
                            };
                            let bil = |f: &[f32]| {
                                (1.0 - tv) * ((1.0 - tu) * at(f, fu, fv) + tu * at(f, gu, fv))
                                    + tv * ((1.0 - tu) * at(f, fu, gv) + tu * at(f, gu, gv))
                            };
                            let (l0, d0) = (bil(&want.data), bil(&density.data));
                            (l0 * (-ext * 0.5 * (d0 + dn as f64) * path).exp()) as f32
                        } else {
                            (light.intensity * (-ext * dn as f64 * 0.5 * path).exp()) as f32
                        };
                    }
                }
            }
            let same = got.data.iter().zip(&want.data).filter(|(a, b)| a.to_bits() == b.to_bits()).count();
            let lit = want.data.iter().filter(|&&x| x > 0.0 && x < light.intensity as f32).count();
            println!("light {dir:?} (axis {ax}): {same} of {} nodes the same bits, {lit} in shadow", got.data.len());
            assert_eq!(same, got.data.len(), "light {dir:?}");
            assert!(lit > 50, "the smoke shades some nodes");
        }
    }

    /// The march's bounds miss no sample that reads a flagged block: along
    /// random rays (axis-aligned ones included) through a volume with two
    /// smoke blobs, every sample outside [`March::within`]'s run lies in an
    /// unflagged block, the run's first and last samples lie within the
    /// bounds, and many rays are cut short or skipped whole. An empty
    /// volume has no run at all.
    #[test]
    fn the_bounds_keep_every_sample_of_a_flagged_block() {
        let mut density = ScalarGrid::new(crate::grid::Dims::new(70, 41, 37), [0.5, -1.0, 0.25], 0.5, [false; 3]);
        for i in 0..density.dims.cells() {
            let p = density.position(density.dims.coords(i));
            let r2 = (p[0] - 10.0).powi(2) + (p[1] - 6.0).powi(2) + (p[2] - 5.0).powi(2);
            let r3 = (p[0] - 28.0).powi(2) + (p[2] - 14.0).powi(2);
            density.data[i] = if r2 < 4.0 || (r3 < 1.0 && p[1] > 3.0) { 1.0 } else { 0.0 };
        }
        let lit = Lit::of(&density);
        let bounds = lit.bounds.expect("smoke");
        println!("bounds {bounds:?} of a grid of {:?}", density.dims.arr());
        let inside = |v: [usize; 3]| (0..3).all(|a| (bounds[a].0..=bounds[a].1).contains(&v[a]));
        let mut rng = crate::test_rng::Rng(23);
        let (ds, end) = (0.25, 160);
        let (mut missed, mut cut, mut flagged) = (0, 0, 0);
        for r in 0..4000 {
            let o: [f64; 3] = std::array::from_fn(|a| [-5.0, -6.0, -5.0][a] + [45.0, 32.0, 30.0][a] * rng.unit());
            let mut d: [f64; 3] = std::array::from_fn(|_| rng.sym());
            if r % 10 == 0 {
                d = [0.0; 3];
                d[r / 10 % 3] = if r % 20 == 0 { 1.0 } else { -1.0 };
            }
            let march = March::new(&density, o, normalize(d), 0.5 * ds, ds);
            let (first, last) = march.within(&density, &lit, end);
            for k in 0..end {
                let v = Lit::voxel(&density, march.at(k));
                if !(first..last).contains(&k) {
                    assert!(!lit.maybe(v), "ray {o:?} {d:?}: sample {k} of a flagged block outside {first}..{last}");
                } else {
                    flagged += usize::from(lit.maybe(v));
                }
            }
            if first < last {
                let ends = [first, last - 1].map(|k| Lit::voxel(&density, march.at(k)));
                assert!(
                    ends.iter().all(|&v| inside(v)),
                    "ray {o:?} {d:?}: the run {first}..{last} ends outside the bounds"
                );
                cut += usize::from(last - first < end);
            } else {
                missed += 1;
            }
        }
        println!("{missed} rays skipped whole, {cut} cut short; {flagged} samples in flagged blocks kept");
        assert!(missed > 400 && cut > 400 && flagged > 1000, "rays of every kind");
        let empty = ScalarGrid::new(crate::grid::Dims::new(9, 8, 7), [0.0; 3], 1.0, [false; 3]);
        let march = March::new(&empty, [-1.0, 2.0, 3.0], normalize([1.0, 0.1, 0.2]), 0.5, 0.5);
        assert_eq!(march.within(&empty, &Lit::of(&empty), 40), (0, 0));
    }

    /// The outline's coverage: a ray through an edge is covered, one a
    /// half-width from it half covered, one far from every edge not at all;
    /// an edge nearer than the middle is in front, farther behind; an
    /// obstacle in front hides it, and an edge seen end-on is skipped.
    #[test]
    fn outline_covers_the_edges_and_nothing_else() {
        let (lo, hi) = ([0.0; 3], [10.0, 8.0, 6.0]);
        let pixel = 1e-3;
        // From +z looking down -z at the edge along x through (y, z) = (0, 6).
        let o = [5.0, 0.0, 50.0];
        let d = [0.0, 0.0, -1.0];
        // The edges along z (through (0, 0), (10, 0), ...) are seen end-on;
        // the ray lies in the plane y = 0 and meets the edges along x at
        // z = 6 (t = 44) and z = 0 (t = 50): the nearer in front of mid 47.
        let (f, b) = outline_cover(o, d, lo, hi, 2.0, pixel, f64::INFINITY, 47.0);
        println!("through the edges: front keep {f}, back keep {b}");
        assert_eq!((f, b), (0.0, 0.0));
        // A half-width (1 px at t = 44 is 0.044) off the front edge, in y: half covered.
        let off = [5.0, 0.044, 50.0];
        let (f, _) = outline_cover(off, d, lo, hi, 2.0, pixel, f64::INFINITY, 47.0);
        println!("a half-width off: front keep {f}");
        assert!((f - 0.5).abs() < 1e-9, "{f}");
        // Far from every edge.
        assert_eq!(outline_cover([5.0, 4.0, 50.0], d, lo, hi, 2.0, pixel, f64::INFINITY, 47.0), (1.0, 1.0));
        // An obstacle at t = 45 hides the back edge but not the front one.
        assert_eq!(outline_cover(o, d, lo, hi, 2.0, pixel, 45.0, 47.0), (0.0, 1.0));
        // Past the end of an edge (x = 12 > 10 + half-width): not covered.
        assert_eq!(outline_cover([12.0, 0.0, 50.0], d, lo, hi, 2.0, pixel, f64::INFINITY, 47.0), (1.0, 1.0));
    }

    /// The sRGB curve against its defining values: continuous at the
    /// breakpoint (both pieces give 0.0404 there, to 1e-6), 18 % grey encodes
    /// to 0.4614 (the standard's middle grey, 118/255), the ends are fixed,
    /// and the inverse undoes it to 1e-12; exposure scales before the clamp.
    #[test]
    fn srgb_encoding_matches_the_standard() {
        let lo = 12.92 * 0.003_130_8;
        let hi = 1.055 * 0.003_130_8f64.powf(1.0 / 2.4) - 0.055;
        println!("breakpoint: linear piece {lo:.7}, power piece {hi:.7}");
        assert!((lo - hi).abs() < 1e-6);
        assert!((linear_to_srgb(0.18) - 0.4614).abs() < 1e-4, "{}", linear_to_srgb(0.18));
        // 1.055 - 0.055 is one ulp under 1 in f64.
        assert!(linear_to_srgb(0.0) == 0.0 && (linear_to_srgb(1.0) - 1.0).abs() < 1e-15);
        for k in 0..=100 {
            let c = k as f64 / 100.0;
            assert!((srgb_to_linear(linear_to_srgb(c)) - c).abs() < 1e-12, "{c}");
        }
        assert_eq!(encode_channel(0.18, 1.0, Encoding::Srgb), 118);
        assert_eq!(encode_channel(0.18, 1.0, Encoding::Linear), 46);
        assert_eq!(encode_channel(0.09, 2.0, Encoding::Srgb), 118);
        assert_eq!(encode_channel(0.9, 2.0, Encoding::Srgb), 255);
        assert_eq!(encode_channel(-0.1, 1.0, Encoding::Srgb), 0);
    }

    /// The looked-up codes are those of the curve and the rounding:
    /// around every step (2000 floats either side of it, where a lookup
    /// could go wrong), at 200,000 random values in [0, 1] and at the ends,
    /// NaN and values outside [0, 1] included (clamped first).
    #[test]
    fn the_steps_give_the_codes_of_the_curve() {
        let mut rng = crate::test_rng::Rng(17);
        for enc in [Encoding::Srgb, Encoding::Linear] {
            let steps = Steps::of(enc);
            let mut checked = 0usize;
            let mut check = |v: f64| {
                let want = encode_clamped(v.clamp(0.0, 1.0), enc);
                assert_eq!(encode_channel(v, 1.0, enc), want, "{enc:?} at {v:e} ({:#x})", v.to_bits());
                checked += 1;
            };
            for (k, f) in steps.first.iter().enumerate() {
                assert_eq!(encode_clamped(*f, enc) as usize, k + 1, "{enc:?}: step {k} at {f:e}");
                let b = f.to_bits();
                for bits in b.saturating_sub(2000)..=(b + 2000).min(1f64.to_bits()) {
                    check(f64::from_bits(bits));
                }
            }
            // Uniform in value, and uniform in bits (small values as often
            // as large ones).
            for _ in 0..100_000 {
                check(rng.unit());
                rng.unit();
                check(f64::from_bits(rng.0 % (1f64.to_bits() + 1)));
            }
            for v in [0.0, -0.0, 1.0, -1e-300, 1e-300, 2.0, -3.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                check(v);
            }
            println!("{enc:?}: {checked} values, every code as computed");
        }
    }

    #[test]
    fn framing_puts_every_corner_inside_and_one_on_the_margin() {
        let (lo, hi) = ([0.0, 0.0, 0.0], [49.0, 24.0, 24.0]);
        for view in [[0.2, -0.6, -2.2], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [-0.3, -0.4, 1.0]] {
            let cam = Camera::framing(lo, hi, view, 40.0, 512, 384, 0.9);
            let fwd = normalize(sub(cam.target, cam.eye));
            let right = normalize(cross(fwd, cam.up));
            let up = cross(right, fwd);
            let t = (40f64.to_radians() / 2.0).tan();
            let mut worst: f64 = 0.0;
            for k in 0..8 {
                let c: [f64; 3] = std::array::from_fn(|a| if k >> a & 1 == 1 { hi[a] } else { lo[a] });
                let r = sub(c, cam.eye);
                let z = dot(r, fwd);
                assert!(z > 0.0, "corner behind the eye");
                let sx = dot(r, right) / z / (t * 512.0 / 384.0);
                let sy = dot(r, up) / z / t;
                worst = worst.max(sx.abs()).max(sy.abs());
            }
            println!("view {view:?}: largest corner at {worst:.6} of the half-frame (margin 0.9)");
            // Tight: the farthest-out corner sits on the margin, to rounding.
            assert!((worst - 0.9).abs() < 1e-9, "{worst}");
        }
    }
}
