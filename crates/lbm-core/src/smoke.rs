//! Smoke (paper section 6): a scalar density carried by the flow.
//!
//! - [`ScalarGrid`]: a density on a regular grid (the coarse grid, or a patch
//!   at its fine resolution), sampled by [`mono_cubic`] interpolation.
//! - [`Smoke`]: the coarse density plus one fine density per active patch,
//!   advected by semi-Lagrangian back-tracing (Stam 1999) with velocity from
//!   the finest grid covering each point, and blended across each patch edge.
//! - Smoke finer than the flow ([`SmokeParams::coarse_resolution`],
//!   [`SmokeParams::fine_resolution`]): a grid's density may sit on `s`
//!   times its lattice's nodes per axis, the usual graphics trick. The
//!   advection only ever asks the velocity at a point (trilinear within the
//!   finest lattice grid there), so a finer density needs nothing else: it
//!   keeps the fine structure the flow folds into it instead of averaging it
//!   away onto the lattice's nodes.
//!
//! Units: positions in domain (coarse-lattice) units, velocities in lattice
//! units, which are domain units per coarse step on every grid (acoustic
//! scaling), so one smoke step of `dt = 1` is one coarse step.

use rayon::prelude::*;

use crate::geometry::Shape;
use crate::grid::{Dims, GridSpec};

/// Monotone cubic Hermite interpolation between `f[1]` (at `t = 0`) and
/// `f[2]` (at `t = 1`), `f[0]` and `f[3]` being the outer neighbours
/// (Fedkiw, Stam and Jensen 2001). Slopes are central differences, set to
/// zero where they disagree in sign with `f[2] - f[1]` and limited to three
/// times it (Fritsch-Carlson), which makes the cubic monotone on the
/// interval: the result never leaves `[min(f1, f2), max(f1, f2)]`. NaN in
/// (or infinite data that makes the cubic NaN) gives NaN out, never a panic.
#[inline]
pub fn mono_cubic(f: [f64; 4], t: f64) -> f64 {
    let delta = f[2] - f[1];
    let limit = |d: f64| {
        if d * delta <= 0.0 {
            0.0
        } else if d.abs() > 3.0 * delta.abs() {
            3.0 * delta
        } else {
            d
        }
    };
    let d1 = limit(0.5 * (f[2] - f[0]));
    let d2 = limit(0.5 * (f[3] - f[1]));
    let a3 = d1 + d2 - 2.0 * delta;
    let a2 = 3.0 * delta - 2.0 * d1 - d2;
    let v = f[1] + t * (d1 + t * (a2 + t * a3));
    // Exact arithmetic stays in range; clamp only the last-bit round-off.
    // A non-finite input (a blown-up run) gives NaN, for the instability
    // check to report, instead of a clamp with NaN bounds.
    let (lo, hi) = if f[1] <= f[2] { (f[1], f[2]) } else { (f[2], f[1]) };
    if lo.is_nan() || hi.is_nan() || v.is_nan() {
        return f64::NAN;
    }
    v.clamp(lo, hi)
}

/// [`mono_cubic`] on four interpolation problems at once, lane `l` on
/// `f[0][l] .. f[3][l]`, with selects instead of branches so the lanes
/// become one vector. The same operations in the same order as
/// [`mono_cubic`], so each lane's result has its bits (unit test
/// `mono_cubic_lanes_has_the_scalar_bits`).
#[inline(always)]
fn mono_cubic_lanes(f: [[f64; 4]; 4], t: f64) -> [f64; 4] {
    let mut out = [0.0; 4];
    for l in 0..4 {
        let (f0, f1, f2, f3) = (f[0][l], f[1][l], f[2][l], f[3][l]);
        let delta = f2 - f1;
        let limit = |d: f64| {
            let cap = 3.0 * delta;
            let capped = if d.abs() > cap.abs() { cap } else { d };
            if d * delta <= 0.0 { 0.0 } else { capped }
        };
        let d1 = limit(0.5 * (f2 - f0));
        let d2 = limit(0.5 * (f3 - f1));
        let a3 = d1 + d2 - 2.0 * delta;
        let a2 = 3.0 * delta - 2.0 * d1 - d2;
        let v = f1 + t * (d1 + t * (a2 + t * a3));
        let (lo, hi) = if f1 <= f2 { (f1, f2) } else { (f2, f1) };
        let c = if v < lo {
            lo
        } else if v > hi {
            hi
        } else {
            v
        };
        out[l] = if lo.is_nan() || hi.is_nan() || v.is_nan() { f64::NAN } else { c };
    }
    out
}

/// The block of nodes a [`ScalarGrid::sample_cubic`] reads (`[z][y][x]`),
/// whether they all have one value (bit for bit), and whether they are all
/// [`plain_value`]s (where that was asked for).
struct Nodes {
    v: [[[f32; 4]; 4]; 4],
    same: bool,
    plain: bool,
}

impl Nodes {
    #[inline(always)]
    fn of<const PLAIN: bool>(v: [[[f32; 4]; 4]; 4]) -> Self {
        let flat = v.as_flattened().as_flattened();
        let b0 = flat[0].to_bits();
        let same = flat.iter().all(|x| x.to_bits() == b0);
        let plain = PLAIN && flat.iter().all(|x| plain_value(*x));
        Self { v, same, plain }
    }
}

/// Whether `x` is finite and not -0.0: on such values every pass of
/// [`ScalarGrid::sample_cubic`] gives a finite result that is not -0.0
/// either (it is clamped between two of its inputs, or is `f1 + t s` with
/// `f1` not -0.0, which round to nearest never makes -0.0), and a pass at
/// `t = 0` gives `f1 + 0 s = f1` exactly.
#[inline(always)]
fn plain_value(x: f32) -> bool {
    x.is_finite() && x.to_bits() != (-0.0f32).to_bits()
}

/// The 21 cubics of [`ScalarGrid::sample_cubic`] on the nodes `v`
/// (`[z][y][x]`) at `t`: along x, the four rows of each z plane as four
/// lanes; then along y, the four planes as lanes; then along z. An axis
/// `on[a]` is one where `t[a] = 0` and every value is [`plain_value`]: a
/// pass along it gives its `f1` exactly, so it is not computed, and only
/// the rows and planes a later pass reads are. Each cubic that is computed
/// is the one the full evaluation computes (a lane of
/// [`mono_cubic_lanes`] has the bits of [`mono_cubic`]), so the result has
/// the full evaluation's bits; with no axis `on` it is that evaluation.
#[inline(always)]
fn tricubic(v: &[[[f32; 4]; 4]; 4], t: [f64; 3], on: [bool; 3]) -> f64 {
    let row = |kz: usize, ky: usize| v[kz][ky].map(|x| x as f64);
    // ys[ky][kz]: along x on row (ky, kz); only ky = 1 is read where the
    // y pass is at t = 0, only kz = 1 where the z pass is.
    let mut ys = [[0.0; 4]; 4];
    match (on[0], on[1], on[2]) {
        (true, _, _) => {
            for kz in 0..4 {
                for (ky, y) in ys.iter_mut().enumerate() {
                    y[kz] = v[kz][ky][1] as f64;
                }
            }
        }
        (false, false, _) => {
            let planes: &[usize] = if on[2] { &[1] } else { &[0, 1, 2, 3] };
            for &kz in planes {
                let rows: [[f64; 4]; 4] = std::array::from_fn(|kx| std::array::from_fn(|ky| v[kz][ky][kx] as f64));
                let along_x = mono_cubic_lanes(rows, t[0]);
                for ky in 0..4 {
                    ys[ky][kz] = along_x[ky];
                }
            }
        }
        (false, true, false) => {
            let rows: [[f64; 4]; 4] = std::array::from_fn(|kx| std::array::from_fn(|kz| v[kz][1][kx] as f64));
            ys[1] = mono_cubic_lanes(rows, t[0]);
        }
        (false, true, true) => ys[1][1] = mono_cubic(row(1, 1), t[0]),
    }
    let zs = match (on[1], on[2]) {
        (true, _) => ys[1],
        (false, true) => [0.0, mono_cubic(std::array::from_fn(|ky| ys[ky][1]), t[1]), 0.0, 0.0],
        (false, false) => mono_cubic_lanes(ys, t[1]),
    };
    if on[2] { zs[1] } else { mono_cubic(zs, t[2]) }
}

/// [`tricubic`] with no axis on a node, written out: the same cubics in
/// the same order (the same bits), but the advection's samples, which are
/// almost never on a node, ran 1.3-1.6 ms per Fig. 5 step slower through
/// `tricubic` with its flags cleared, even with them a constant
/// (docs/performance.md, "The smoke's full tricubic written out again").
#[inline(always)]
fn full_tricubic(v: &[[[f32; 4]; 4]; 4], t: [f64; 3]) -> f64 {
    let mut ys = [[0.0; 4]; 4];
    for kz in 0..4 {
        let rows: [[f64; 4]; 4] = std::array::from_fn(|kx| std::array::from_fn(|ky| v[kz][ky][kx] as f64));
        let along_x = mono_cubic_lanes(rows, t[0]);
        for ky in 0..4 {
            ys[ky][kz] = along_x[ky];
        }
    }
    let zs = mono_cubic_lanes(ys, t[1]);
    mono_cubic(zs, t[2])
}

/// A scalar field on a regular grid: node `(i, j, k)` sits at
/// `origin + spacing * (i, j, k)` in domain units; x fastest.
#[derive(Clone, Debug, PartialEq)]
pub struct ScalarGrid {
    /// Nodes per axis.
    pub dims: Dims,
    /// Position of node (0,0,0), domain units.
    pub origin: [f64; 3],
    /// Node spacing, domain units.
    pub spacing: f64,
    /// Per axis, whether indices wrap (periodic domain) or clamp.
    pub periodic: [bool; 3],
    /// Values, `dims.idx(i, j, k)`.
    pub data: Vec<f32>,
}

/// Trilinear interpolation weights at a point ([`ScalarGrid::linear_stencil`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearStencil {
    /// The corners' indices into the values.
    pub idx: [usize; 8],
    /// The corners' weights.
    pub w: [f64; 8],
}

impl ScalarGrid {
    /// A zero field.
    pub fn new(dims: Dims, origin: [f64; 3], spacing: f64, periodic: [bool; 3]) -> Self {
        Self { dims, origin, spacing, periodic, data: vec![0.0; dims.cells()] }
    }

    /// A zero field on the nodes of a lattice grid; a periodic axis wraps
    /// only if the grid spans it whole (the coarse grid).
    pub fn on_grid(spec: &GridSpec, whole_domain: bool) -> Self {
        Self::on_grid_refined(spec, whole_domain, 1)
    }

    /// A zero field `s` times finer than a lattice grid per axis
    /// ([`smoke_dims`]): its node `s * c` is the lattice's node `c`, spacing
    /// `spacing / s`. `s = 1` is [`ScalarGrid::on_grid`].
    pub fn on_grid_refined(spec: &GridSpec, whole_domain: bool, s: usize) -> Self {
        let periodic = std::array::from_fn(|a| whole_domain && spec.boundaries.periodic_axis(a));
        Self::new(smoke_dims(spec.dims, periodic, s), spec.origin, spec.spacing / s.max(1) as f64, periodic)
    }

    /// Bytes of the values.
    pub fn bytes(&self) -> usize {
        self.data.len() * std::mem::size_of::<f32>()
    }

    /// Position of node `c`.
    #[inline]
    pub fn position(&self, c: [usize; 3]) -> [f64; 3] {
        std::array::from_fn(|a| self.origin[a] + self.spacing * c[a] as f64)
    }

    /// Local (node-index) coordinates of domain point `p`.
    #[inline]
    pub fn local(&self, p: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|a| (p[a] - self.origin[a]) / self.spacing)
    }

    #[inline(always)]
    fn index(&self, a: usize, i: i64) -> usize {
        let n = self.dims.arr()[a] as i64;
        if !self.periodic[a] {
            return i.clamp(0, n - 1) as usize;
        }
        // A stencil reaches at most two nodes past either end: one add or
        // subtract instead of a division (the same index as rem_euclid).
        if (0..n).contains(&i) {
            i as usize
        } else if (-n..0).contains(&i) {
            (i + n) as usize
        } else if (n..2 * n).contains(&i) {
            (i - n) as usize
        } else {
            i.rem_euclid(n) as usize
        }
    }

    /// Monotone tricubic value at `p`: [`mono_cubic`] along x on 16 rows,
    /// along y on 4, along z once. Each pass stays within the range of its
    /// inputs, so the result lies within the range of the 64 nodes used.
    ///
    /// Where the 64 nodes hold one value (bit for bit), that value is the
    /// result without the 21 cubics: [`mono_cubic`] of four equal values is
    /// that value exactly (zero slopes, `f1 + t * 0`, clamped to `[f1, f1]`),
    /// so this is the same number, not an approximation. Most of a smoke
    /// scene is empty, and there it saves most of the work.
    ///
    /// Where `p` lies on a node along some axis (`t = 0` exactly there) and
    /// the nodes are finite and none is -0.0, the passes along those axes
    /// are their middle values exactly and are skipped (`tricubic`):
    /// the render volume's voxels lie on the nodes of a patch's density,
    /// and on every other node of the coarse density along each axis.
    pub fn sample_cubic(&self, p: [f64; 3]) -> f64 {
        let l = self.local(p);
        let f = l.map(f64::floor);
        let t: [f64; 3] = std::array::from_fn(|a| l[a] - f[a]);
        let on = t.map(|x| x == 0.0);
        let on_any = on.iter().any(|&b| b);
        // Whether the values are plain matters only on a node.
        let Nodes { v, same, plain } = if on_any { self.cubic_nodes::<true>(f) } else { self.cubic_nodes::<false>(f) };
        let v0 = v[0][0][0];
        if same && v0.is_finite() && t.iter().all(|x| x.is_finite()) {
            // `+ 0.0` as the cubics' `f1 + t * 0` does: -0.0 comes out as +0.0.
            return v0 as f64 + 0.0;
        }
        if plain && on_any {
            // The passes at t = 0 are skipped only on plain values.
            return tricubic(&v, t, on);
        }
        full_tricubic(&v, t)
    }

    /// The 4 x 4 x 4 values [`ScalarGrid::sample_cubic`] interpolates at
    /// lattice point `floor = f`, `[z][y][x]`: nodes `f - 1 .. f + 2` per
    /// axis, clamped or wrapped, and what its shortcuts ask of them. Where
    /// that block lies inside the grid, its rows are read as four
    /// consecutive values and checked as they are read (one bounds check
    /// for the block; the checks over the block once stored cost as much as
    /// the load again, read back from the stack).
    /// `PLAIN`: whether to find if the values are plain (else `plain` is
    /// false).
    #[inline(always)]
    fn cubic_nodes<const PLAIN: bool>(&self, f: [f64; 3]) -> Nodes {
        let n = self.dims.arr();
        if (0..3).all(|a| f[a] >= 1.0 && f[a] + 3.0 <= n[a] as f64) {
            self.cubic_nodes_inside::<PLAIN>(f)
        } else {
            Nodes::of::<PLAIN>(self.cubic_nodes_indexed(f))
        }
    }

    /// [`ScalarGrid::cubic_nodes`] for a block inside the grid.
    #[inline(always)]
    fn cubic_nodes_inside<const PLAIN: bool>(&self, f: [f64; 3]) -> Nodes {
        let (sy, sz) = (self.dims.nx, self.dims.nx * self.dims.ny);
        let base = self.dims.idx(f[0] as usize - 1, f[1] as usize - 1, f[2] as usize - 1);
        let block = &self.data[base..base + 3 * sz + 3 * sy + 4];
        let b0 = block[0].to_bits();
        let mut v = [[[0f32; 4]; 4]; 4];
        let (mut same, mut plain) = (true, PLAIN);
        for (kz, plane) in v.iter_mut().enumerate() {
            for (ky, row) in plane.iter_mut().enumerate() {
                let r = ky * sy + kz * sz;
                let vals: [f32; 4] = block[r..r + 4].try_into().expect("four values");
                for x in vals {
                    same &= x.to_bits() == b0;
                    if PLAIN {
                        plain &= plain_value(x);
                    }
                }
                *row = vals;
            }
        }
        Nodes { v, same, plain }
    }

    /// [`ScalarGrid::cubic_nodes`] through the clamped or wrapped index of
    /// every node (any `f`; an axis of one node reads node 0).
    #[inline(always)]
    fn cubic_nodes_indexed(&self, f: [f64; 3]) -> [[[f32; 4]; 4]; 4] {
        let n = self.dims.arr();
        let mut ix = [[0usize; 4]; 3];
        for a in 0..3 {
            for k in 0..4 {
                ix[a][k] = if n[a] == 1 { 0 } else { self.index(a, node_i64(f[a]) - 1 + k as i64) };
            }
        }
        let mut v = [[[0f32; 4]; 4]; 4];
        for kz in 0..4 {
            for ky in 0..4 {
                let row = self.dims.idx(0, ix[1][ky], ix[2][kz]);
                v[kz][ky] = ix[0].map(|i| self.data[row + i]);
            }
        }
        v
    }

    /// The nodes within one node of the box `[lo, hi]` (domain units), per
    /// axis, or `None` when the box lies more than a node outside the
    /// grid; a bound that is not finite spans the axis. What a shape's
    /// bounding box holds of the grid, with a node of margin for the box's
    /// rounding.
    pub fn nodes_near(&self, lo: [f64; 3], hi: [f64; 3]) -> Option<[std::ops::RangeInclusive<usize>; 3]> {
        let n = self.dims.arr();
        let range: [(i64, i64); 3] = std::array::from_fn(|a| {
            let (l, u) = ((lo[a] - self.origin[a]) / self.spacing, (hi[a] - self.origin[a]) / self.spacing);
            if l.is_finite() && u.is_finite() {
                // Clamped in f64 first: `as i64` saturates, and the `+ 1`
                // on a saturated bound would wrap.
                let top = n[a] as f64 - 1.0;
                ((l.floor() - 1.0).clamp(0.0, top + 1.0) as i64, (u.ceil() + 1.0).clamp(-1.0, top) as i64)
            } else {
                (0, n[a] as i64 - 1)
            }
        });
        if range.iter().any(|r| r.0 > r.1) {
            return None;
        }
        Some(range.map(|(a, b)| a as usize..=b as usize))
    }

    /// Trilinear value at `p` (indices clamped or wrapped like [`ScalarGrid::sample_cubic`]).
    pub fn sample_linear(&self, p: [f64; 3]) -> f64 {
        self.apply_linear(&self.linear_stencil(p))
    }

    /// The eight nodes and weights of [`ScalarGrid::sample_linear`] at `p`,
    /// corner `k` at `(k & 1, k >> 1 & 1, k >> 2)` from the lower one, for
    /// [`ScalarGrid::apply_linear`] on this grid or on another of the same
    /// layout (dims, origin, spacing, wrapping). Where the cell lies inside
    /// the grid the indices are the lower corner's plus fixed strides (what
    /// the clamp or wrap gives there).
    #[inline(always)]
    pub fn linear_stencil(&self, p: [f64; 3]) -> LinearStencil {
        self.linear_stencil_local(self.local(p))
    }

    /// [`ScalarGrid::linear_stencil`] at the lattice point `l =
    /// self.local(p)`.
    #[inline(always)]
    pub fn linear_stencil_local(&self, l: [f64; 3]) -> LinearStencil {
        let f = l.map(f64::floor);
        let t: [f64; 3] = std::array::from_fn(|a| l[a] - f[a]);
        let n = self.dims.arr();
        let (sy, sz) = (n[0], n[0] * n[1]);
        let idx: [usize; 8] = if (0..3).all(|a| f[a] >= 0.0 && f[a] + 2.0 <= n[a] as f64) {
            let base = self.dims.idx(f[0] as usize, f[1] as usize, f[2] as usize);
            std::array::from_fn(|k| base + (k & 1) + ((k >> 1) & 1) * sy + ((k >> 2) & 1) * sz)
        } else {
            let i0: [usize; 3] = std::array::from_fn(|a| self.index(a, node_i64(f[a])));
            let i1: [usize; 3] = std::array::from_fn(|a| self.index(a, node_i64(f[a]) + 1));
            std::array::from_fn(|k| {
                let c: [usize; 3] = std::array::from_fn(|a| if (k >> a) & 1 == 1 { i1[a] } else { i0[a] });
                self.dims.idx(c[0], c[1], c[2])
            })
        };
        let w = std::array::from_fn(|k| {
            let mut w = 1.0;
            for a in 0..3 {
                w *= if (k >> a) & 1 == 1 { t[a] } else { 1.0 - t[a] };
            }
            w
        });
        LinearStencil { idx, w }
    }

    /// The weighted sum of a [`ScalarGrid::linear_stencil`] over this
    /// grid's values, corner 0 first; a corner of weight 0 is left out (so
    /// a NaN or infinite value there does not reach the sum).
    #[inline(always)]
    pub fn apply_linear(&self, st: &LinearStencil) -> f64 {
        let mut v = 0.0;
        for k in 0..8 {
            if st.w[k] != 0.0 {
                v += st.w[k] * self.data[st.idx[k]] as f64;
            }
        }
        v
    }

    /// Whether `other` has this grid's dims, origin, spacing and wrapping,
    /// so that a [`ScalarGrid::linear_stencil`] of one applies to the other.
    pub fn same_layout(&self, other: &ScalarGrid) -> bool {
        self.dims == other.dims
            && self.origin == other.origin
            && self.spacing == other.spacing
            && self.periodic == other.periodic
            && self.data.len() == other.data.len()
    }

    /// Weight of this grid where it is superposed on a coarser one: 0 within
    /// one node of its edge (where the cubic stencil would leave the grid),
    /// rising linearly to 1 over `width` nodes further in.
    pub fn edge_weight(&self, p: [f64; 3], width: f64) -> f64 {
        let l = self.local(p);
        let n = self.dims.arr();
        let mut m = f64::INFINITY;
        for a in 0..3 {
            m = m.min(l[a]).min(n[a] as f64 - 1.0 - l[a]);
        }
        ((m - 1.0) / width.max(1e-9)).clamp(0.0, 1.0)
    }

    /// Sum of values times the cell volume: the smoke mass. The volume is
    /// `spacing` along each axis with more than one node and 1 (the one
    /// lattice cell of a 2-D slab) along an axis of one node, so that
    /// fields of one slab at different spacings weigh alike.
    pub fn mass(&self) -> f64 {
        let volume: f64 = self.dims.arr().iter().map(|&n| if n > 1 { self.spacing } else { 1.0 }).product();
        self.data.iter().map(|&v| v as f64).sum::<f64>() * volume
    }
}

/// Side of the blocks of nodes [`Occupancy`] flags.
const BRICK: usize = 4;

/// Which blocks of [`BRICK`]^3 nodes of a field hold a value other than
/// +0.0 (bit for bit: -0.0 and NaN count as smoke). Where every node a
/// sample can read is +0.0, [`ScalarGrid::sample_cubic`] returns +0.0 (its
/// constant-stencil case), so whole runs of nodes whose back-traced points
/// can only read such nodes take +0.0 without being traced.
#[derive(Clone, Debug)]
struct Occupancy {
    bricks: [usize; 3],
    full: Vec<bool>,
}

impl Occupancy {
    fn of(g: &ScalarGrid) -> Self {
        let n = g.dims.arr();
        let bricks: [usize; 3] = std::array::from_fn(|a| n[a].div_ceil(BRICK));
        let slab = bricks[0] * bricks[1];
        let mut full = vec![false; slab * bricks[2]];
        // One z layer of bricks per task.
        full.par_chunks_mut(slab).enumerate().for_each(|(bz, flags)| {
            for z in bz * BRICK..n[2].min((bz + 1) * BRICK) {
                for y in 0..n[1] {
                    let row = g.dims.idx(0, y, z);
                    for (x, v) in g.data[row..row + n[0]].iter().enumerate() {
                        if v.to_bits() != 0 {
                            flags[(y / BRICK) * bricks[0] + x / BRICK] = true;
                        }
                    }
                }
            }
        });
        Self { bricks, full }
    }

    /// Whether every node that [`ScalarGrid::sample_cubic`] (and
    /// [`ScalarGrid::sample_linear`]) can read for a point in the box
    /// `[lo, hi]` (domain units) holds +0.0: nodes `floor(l) - 1 ..=
    /// floor(l) + 2` per axis, with `l` widened by 1e-6 nodes for the
    /// rounding of a back-traced point (about 1e-13 nodes).
    fn empty(&self, g: &ScalarGrid, lo: [f64; 3], hi: [f64; 3]) -> bool {
        let n = g.dims.arr();
        // Per axis, up to two runs of brick indices.
        let mut runs = [[(0usize, 0usize); 2]; 3];
        let mut count = [1usize; 3];
        for a in 0..3 {
            let nb = self.bricks[a];
            let (l, h) = ((lo[a] - g.origin[a]) / g.spacing, (hi[a] - g.origin[a]) / g.spacing);
            if n[a] == 1 {
                runs[a][0] = (0, 0);
                continue;
            }
            let len = n[a] as i64;
            // A blown-up velocity back-traces points ~1e30 nodes away, whose
            // saturated `as i64` would wrap on the `+ 2` below (and so give a
            // run that ends before it starts): anything beyond a period of
            // the grid checks every brick, as a non-finite point does.
            let far = 2.0 * len as f64;
            if !(l.is_finite() && h.is_finite()) || l < -far || h > far {
                runs[a][0] = (0, nb - 1);
                continue;
            }
            let (i0, i1) = ((l - 1e-6).floor() as i64 - 1, (h + 1e-6).floor() as i64 + 2);
            if !g.periodic[a] {
                let c = |i: i64| i.clamp(0, len - 1) as usize / BRICK;
                runs[a][0] = (c(i0), c(i1));
            } else if i1 - i0 + 1 >= len {
                runs[a][0] = (0, nb - 1);
            } else {
                let (w0, w1) = (i0.rem_euclid(len) as usize, i1.rem_euclid(len) as usize);
                if w0 <= w1 {
                    runs[a][0] = (w0 / BRICK, w1 / BRICK);
                } else {
                    runs[a] = [(w0 / BRICK, nb - 1), (0, w1 / BRICK)];
                    count[a] = 2;
                }
            }
        }
        for &(z0, z1) in &runs[2][..count[2]] {
            for bz in z0..=z1 {
                for &(y0, y1) in &runs[1][..count[1]] {
                    for by in y0..=y1 {
                        let row = (bz * self.bricks[1] + by) * self.bricks[0];
                        for &(x0, x1) in &runs[0][..count[0]] {
                            if self.full[row + x0..=row + x1].iter().any(|&f| f) {
                                return false;
                            }
                        }
                    }
                }
            }
        }
        true
    }
}

/// A node coordinate as an integer that a stencil may add a few to: `as
/// i64` saturates (a blown-up velocity back-traces points ~1e30 nodes
/// away), and the `+ 2` of a stencil on a saturated value would wrap; past
/// 2^50 nodes the index means nothing anyway (NaN gives 0).
#[inline(always)]
fn node_i64(v: f64) -> i64 {
    const FAR: f64 = (1u64 << 50) as f64;
    v.clamp(-FAR, FAR) as i64
}

/// Nodes per axis of a density `s` times finer than a lattice grid of
/// `dims`: `(n - 1) s + 1` on a clamped axis (the same end nodes), `n s` on
/// a wrapped one (the same period), and 1 on an axis of one node (2-D).
pub fn smoke_dims(dims: Dims, periodic: [bool; 3], s: usize) -> Dims {
    let s = s.max(1);
    let n = dims.arr();
    let m: [usize; 3] = std::array::from_fn(|a| match (n[a], periodic[a]) {
        (1, _) => 1,
        (k, true) => k * s,
        (k, false) => (k - 1) * s + 1,
    });
    Dims::new(m[0], m[1], m[2])
}

/// Nodes per axis of a regular grid at `spacing` over a coarse lattice of
/// `domain` nodes (spacing 1), from node 0 to node `n - 1`: what
/// [`Smoke::resample`] (and the GPU's twin) fills for rendering.
pub fn resample_dims(domain: Dims, spacing: f64) -> Dims {
    let n = domain.arr();
    let m: [usize; 3] =
        std::array::from_fn(|a| if n[a] == 1 { 1 } else { (((n[a] - 1) as f64 / spacing).round() as usize) + 1 });
    Dims::new(m[0], m[1], m[2])
}

/// Largest smoke resolution factor a scene may ask for: 8 is 512 times the
/// grid's nodes, past any use a frame has.
pub const MAX_SMOKE_RESOLUTION: usize = 8;

/// A region that emits smoke: nodes inside `shape` are raised to `density`
/// after every advection step.
#[derive(Clone, Debug, PartialEq)]
pub struct SmokeSource {
    /// Where, domain units.
    pub shape: Shape,
    /// Density the nodes inside are kept at (at least).
    pub density: f32,
}

/// Smoke parameters, with documented defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct SmokeParams {
    /// Width of the blend across a patch edge, in the patch's lattice nodes
    /// (so the same width in space whatever its smoke resolution), beyond
    /// the one density node of margin the cubic stencil needs (default 3).
    pub blend_width: f64,
    /// Density nodes per coarse lattice node per axis (default 1).
    pub coarse_resolution: usize,
    /// The same per patch slot (the order of `sync_patches`); a slot past
    /// the end takes 1.
    pub fine_resolution: Vec<usize>,
    /// An advected value smaller in magnitude than `cutoff` times the
    /// largest source density becomes 0 (default 1e-6; 0 keeps every
    /// value). The semi-Lagrangian step spreads a hair of density into
    /// every node whose back-traced point lies a hair off a node next to
    /// smoke, so without it a halo of values far below anything visible
    /// (most under 1e-12) grows over the domain until they underflow, and
    /// every node and ray sample in it costs a full interpolation.
    pub cutoff: f64,
}

impl Default for SmokeParams {
    fn default() -> Self {
        Self { blend_width: 3.0, coarse_resolution: 1, fine_resolution: vec![], cutoff: 1e-6 }
    }
}

impl SmokeParams {
    /// The density below which [`SmokeParams::cutoff`] sets an advected
    /// value to 0: `cutoff` times the largest source density (0 without
    /// sources or with `cutoff = 0`).
    pub fn density_floor(&self, sources: &[SmokeSource]) -> f64 {
        let top = sources.iter().map(|s| s.density as f64).fold(0.0, f64::max);
        self.cutoff * top
    }

    /// The resolution factor of the coarse field (`None`) or of slot `i`'s.
    pub fn resolution(&self, slot: Option<usize>) -> usize {
        match slot {
            None => self.coarse_resolution.max(1),
            Some(i) => self.fine_resolution.get(i).copied().unwrap_or(1).max(1),
        }
    }
}

/// The smoke density: a coarse field over the domain and a fine field per
/// active patch, each advected with the finest velocity available.
#[derive(Clone, Debug)]
pub struct Smoke {
    /// The coarse lattice's nodes per axis (the density's may be finer).
    domain: Dims,
    coarse: ScalarGrid,
    fine: Vec<Option<ScalarGrid>>,
    sources: Vec<SmokeSource>,
    params: SmokeParams,
    scratch: Vec<f32>,
}

impl Smoke {
    /// Zero density on the coarse grid `coarse` (whole domain) at
    /// `params.coarse_resolution` nodes per lattice node.
    pub fn new(coarse: &GridSpec, sources: Vec<SmokeSource>, params: SmokeParams) -> Self {
        let domain = coarse.dims;
        let coarse = ScalarGrid::on_grid_refined(coarse, true, params.resolution(None));
        Self { domain, coarse, fine: vec![], sources, params, scratch: vec![] }
    }

    /// The coarse density.
    pub fn coarse(&self) -> &ScalarGrid {
        &self.coarse
    }
    /// The coarse density, mutably (to set an initial state).
    pub fn coarse_mut(&mut self) -> &mut ScalarGrid {
        &mut self.coarse
    }
    /// The fine density of patch slot `i`, if that patch is active.
    pub fn fine(&self, i: usize) -> Option<&ScalarGrid> {
        self.fine.get(i).and_then(|f| f.as_ref())
    }
    /// The fine density of patch slot `i`, mutably, if that patch is active.
    pub fn fine_mut(&mut self, i: usize) -> Option<&mut ScalarGrid> {
        self.fine.get_mut(i).and_then(|f| f.as_mut())
    }
    /// Bytes held: coarse field first, then each fine field.
    pub fn bytes(&self) -> Vec<usize> {
        self.fields().flatten().map(ScalarGrid::bytes).collect()
    }

    /// Matches the fine fields to the patches: slot `i` gets the grid of
    /// `patches[i]` (`None`: inactive) at the slot's resolution factor. A new or moved patch is filled by
    /// sampling the current (blended) density at its nodes; a stopped one
    /// is dropped, its detail lost as in the paper's Fig. 7.
    pub fn sync_patches(&mut self, patches: &[Option<GridSpec>]) {
        self.fine.resize(patches.len(), None);
        for (i, p) in patches.iter().enumerate() {
            let Some(s) = p else {
                self.fine[i] = None;
                continue;
            };
            let res = self.params.resolution(Some(i));
            let want = smoke_dims(s.dims, [false; 3], res);
            let same = self.fine[i].as_ref().is_some_and(|g| g.origin == s.origin && g.dims == want);
            if !same {
                {
                    let mut g = ScalarGrid::on_grid_refined(s, false, res);
                    let d = g.dims;
                    let vals: Vec<f32> = (0..d.cells())
                        .into_par_iter()
                        .map(|c| self.density_at(g.position(d.coords(c))) as f32)
                        .collect();
                    g.data = vals;
                    self.fine[i] = Some(g);
                }
            }
        }
    }

    /// Density at domain point `p`: the fine fields blended over the coarse
    /// one by their [`ScalarGrid::edge_weight`], first fine field first.
    pub fn density_at(&self, p: [f64; 3]) -> f64 {
        for (i, g) in self.fine.iter().enumerate() {
            let Some(g) = g else { continue };
            let w = g.edge_weight(p, self.params.blend_width * self.params.resolution(Some(i)) as f64);
            if w >= 1.0 {
                return g.sample_cubic(p);
            }
            if w > 0.0 {
                return w * g.sample_cubic(p) + (1.0 - w) * self.coarse.sample_cubic(p);
            }
        }
        self.coarse.sample_cubic(p)
    }

    /// One semi-Lagrangian step of length `dt` (coarse steps): every node of
    /// every field takes the density at its back-traced position `x - dt u(x)`
    /// (`velocity` should come from the finest grid covering a point), a
    /// value below [`SmokeParams::density_floor`] in magnitude becomes 0,
    /// then the sources are applied.
    pub fn advect(&mut self, velocity: impl Fn([f64; 3]) -> [f64; 3] + Sync, dt: f64) {
        self.advect_within(velocity, dt, [f64::INFINITY; 3]);
    }

    /// [`Smoke::advect`] where `speed[a]` bounds `|u_a|` at every node
    /// position the velocity is asked at (a trilinear sample of lattice
    /// velocities is bounded by their largest magnitude). A run of nodes
    /// whose back-traced points, wherever within that bound, could only
    /// read +0.0 from every field takes +0.0 without being traced: the
    /// same bits as tracing it. An infinite bound skips nothing unless
    /// every field is empty.
    pub fn advect_within(&mut self, velocity: impl Fn([f64; 3]) -> [f64; 3] + Sync, dt: f64, speed: [f64; 3]) {
        // One Euler step back: scene speeds are below 0.1 cells per step, so
        // the midpoint correction, O(dt^2 |u| |grad u|), is ~1e-4 cells.
        let trace = |x: [f64; 3]| {
            let u = velocity(x);
            std::array::from_fn::<f64, 3, _>(|a| x[a] - dt * u[a])
        };
        let reach: [f64; 3] = std::array::from_fn(|a| dt.abs() * speed[a]);
        let occupancy = self.occupancy();
        // Below the floor, 0 (NaN stays NaN for the instability check).
        let floor = self.params.density_floor(&self.sources);
        let mut new_coarse = std::mem::take(&mut self.scratch);
        new_coarse.resize(self.coarse.data.len(), 0.0);
        let advected = |x: [f64; 3]| {
            let v = self.density_at(trace(x));
            if v.abs() < floor { 0.0 } else { v }
        };
        self.fill_nodes(&self.coarse, &mut new_coarse, &occupancy, reach, advected);
        let mut new_fine: Vec<Option<Vec<f32>>> = Vec::with_capacity(self.fine.len());
        for g in &self.fine {
            new_fine.push(g.as_ref().map(|g| {
                let mut v = vec![0.0; g.data.len()];
                self.fill_nodes(g, &mut v, &occupancy, reach, advected);
                v
            }));
        }
        self.scratch = std::mem::replace(&mut self.coarse.data, new_coarse);
        for (g, v) in self.fine.iter_mut().zip(new_fine) {
            if let (Some(g), Some(v)) = (g.as_mut(), v) {
                g.data = v;
            }
        }
        self.apply_sources();
    }

    /// The coarse field, then each fine slot's field (`None`: inactive).
    fn fields(&self) -> impl Iterator<Item = Option<&ScalarGrid>> {
        std::iter::once(Some(&self.coarse)).chain(self.fine.iter().map(Option::as_ref))
    }

    /// Each field's [`Occupancy`], in the order of [`Smoke::fields`].
    fn occupancy(&self) -> Vec<Option<Occupancy>> {
        self.fields().map(|g| g.map(Occupancy::of)).collect()
    }

    /// Whether [`Smoke::density_at`] is +0.0 everywhere in the box
    /// `[lo, hi]`: the fields it can consult there read only +0.0. A fine
    /// field is consulted only where its edge weight is positive, more
    /// than one node in from its edge.
    fn empty_in(&self, occupancy: &[Option<Occupancy>], lo: [f64; 3], hi: [f64; 3]) -> bool {
        self.fields().zip(occupancy).enumerate().all(|(i, (g, o))| {
            let (Some(g), Some(o)) = (g, o) else { return true };
            let n = g.dims.arr();
            let consulted = i == 0
                || (0..3).all(|a| {
                    let (l, h) = ((lo[a] - g.origin[a]) / g.spacing, (hi[a] - g.origin[a]) / g.spacing);
                    h > 1.0 && l < n[a] as f64 - 2.0
                });
            !consulted || o.empty(g, lo, hi)
        })
    }

    /// `out[c] = value(position of node c of g)` for every node of `g`, by
    /// rows, then in runs of up to [`BRICK`] * 2 nodes along x: a row or
    /// run whose points, each moved by up to `reach` per axis, can only see
    /// empty smoke ([`Smoke::empty_in`]) is set to +0.0 without calling
    /// `value`.
    fn fill_nodes(
        &self,
        g: &ScalarGrid,
        out: &mut [f32],
        occupancy: &[Option<Occupancy>],
        reach: [f64; 3],
        value: impl Fn([f64; 3]) -> f64 + Sync,
    ) {
        const RUN: usize = 2 * BRICK;
        let d = g.dims;
        let boxed = |a: [f64; 3], b: [f64; 3]| -> ([f64; 3], [f64; 3]) {
            (std::array::from_fn(|k| a[k] - reach[k]), std::array::from_fn(|k| b[k] + reach[k]))
        };
        out.par_chunks_mut(d.nx).enumerate().for_each(|(row, line)| {
            let (y, z) = (row % d.ny, row / d.ny);
            // The whole row first: most rows of a scene see no smoke at all.
            let (lo, hi) = boxed(g.position([0, y, z]), g.position([d.nx - 1, y, z]));
            if self.empty_in(occupancy, lo, hi) {
                line.fill(0.0);
                return;
            }
            for (r, run) in line.chunks_mut(RUN).enumerate() {
                let x0 = r * RUN;
                let (lo, hi) = boxed(g.position([x0, y, z]), g.position([x0 + run.len() - 1, y, z]));
                if self.empty_in(occupancy, lo, hi) {
                    run.fill(0.0);
                    continue;
                }
                for (i, v) in run.iter_mut().enumerate() {
                    *v = value(g.position([x0 + i, y, z])) as f32;
                }
            }
        });
    }

    /// Raises the nodes inside each source to its density, on every field.
    pub fn apply_sources(&mut self) {
        let sources = &self.sources;
        if sources.is_empty() {
            return;
        }
        // Source by source over the nodes of its bounding box, one node
        // wider: a node ends at the largest density of the sources holding
        // it (or its own, if larger), whatever the order.
        let paint = |g: &mut ScalarGrid| {
            let (d, o, h) = (g.dims, g.origin, g.spacing);
            for s in sources {
                let (lo, hi) = s.shape.bounds();
                let Some([xs, ys, zs]) = g.nodes_near(lo, hi) else { continue };
                g.data.par_chunks_mut(d.nx * d.ny).enumerate().filter(|(z, _)| zs.contains(z)).for_each(
                    |(z, plane)| {
                        for y in ys.clone() {
                            for x in xs.clone() {
                                let v = &mut plane[y * d.nx + x];
                                let p = [o[0] + h * x as f64, o[1] + h * y as f64, o[2] + h * z as f64];
                                if s.shape.contains(p) && *v < s.density {
                                    *v = s.density;
                                }
                            }
                        }
                    },
                );
            }
        };
        paint(&mut self.coarse);
        for g in self.fine.iter_mut().flatten() {
            paint(g);
        }
    }

    /// The blended density resampled on a regular grid over the coarse
    /// domain at `spacing` (e.g. `1/n` of the finest patch), for rendering
    /// and output. Trilinear within fine fields would show their nodes; the
    /// blended cubic sampler is used everywhere.
    pub fn resample(&self, spacing: f64) -> ScalarGrid {
        // The lattice's nodes, not the density's (finer with a resolution factor).
        let dims = resample_dims(self.domain, spacing);
        let mut g = ScalarGrid::new(dims, self.coarse.origin, spacing, [false; 3]);
        let mut vals = vec![0.0; dims.cells()];
        self.fill_nodes(&g, &mut vals, &self.occupancy(), [0.0; 3], |x| self.density_at(x));
        g.data = vals;
        g
    }
}

#[cfg(test)]
mod nan_tests {
    use super::*;

    /// A density `s` times finer than its lattice grid: node `s c` sits on
    /// lattice node `c`, the clamped ends are the lattice's end nodes, and a
    /// wrapped axis keeps the lattice's period (`n s` nodes of `h / s`).
    #[test]
    fn a_finer_density_shares_the_lattice_nodes_and_period() {
        use crate::grid::{Boundaries, FaceBc};
        let bc = Boundaries {
            faces: [FaceBc::Periodic, FaceBc::Periodic, FaceBc::WALL, FaceBc::WALL, FaceBc::WALL, FaceBc::WALL],
        };
        let mut spec = GridSpec::new(Dims::new(6, 5, 1), 0.8, bc);
        spec.origin = [1.5, -2.0, 0.25];
        spec.spacing = 0.5;
        for s in [1usize, 2, 3] {
            let lattice = ScalarGrid::on_grid(&spec, true);
            let g = ScalarGrid::on_grid_refined(&spec, true, s);
            assert_eq!(g.dims, Dims::new(6 * s, 4 * s + 1, 1), "s = {s}");
            assert_eq!(g.periodic, [true, false, false]);
            assert_eq!(g.dims.nx as f64 * g.spacing, 6.0 * spec.spacing, "the period");
            for c in 0..lattice.dims.cells() {
                let [x, y, z] = lattice.dims.coords(c);
                let (a, b) = (lattice.position([x, y, z]), g.position([s * x, s * y, z]));
                for k in 0..3 {
                    assert!((a[k] - b[k]).abs() < 1e-12, "s = {s}, node {:?}: {a:?} vs {b:?}", [x, y, z]);
                }
            }
            // A patch (not the whole domain) clamps every axis.
            assert_eq!(ScalarGrid::on_grid_refined(&spec, false, s).dims, Dims::new(5 * s + 1, 4 * s + 1, 1));
        }
        assert_eq!(SmokeParams::default().resolution(Some(4)), 1, "a slot past the list takes 1");
        // The render volume spans the domain whatever the density's resolution.
        let mut coarse = spec.clone();
        coarse.origin = [0.0; 3];
        coarse.spacing = 1.0;
        let at = |s: usize| {
            let params = SmokeParams { coarse_resolution: s, ..SmokeParams::default() };
            let v = Smoke::new(&coarse, vec![], params).resample(0.25);
            (v.dims, v.origin, v.spacing)
        };
        assert_eq!(at(3), at(1));
        assert_eq!(at(1).0, Dims::new(21, 17, 1), "(n - 1) / spacing + 1 nodes over the lattice's n");
    }

    /// The contiguous gather of a stencil inside the grid reads the nodes
    /// the clamped or wrapped indices name, at every lattice point whose
    /// block fits (both ends of each axis included), on a clamped and a
    /// partly periodic grid; and `cubic_nodes` takes it exactly there. The
    /// flags the inner gather computes as it reads (one value, all plain)
    /// are those of the block read: checked on random values with -0.0,
    /// NaN and infinities among them, and on constant fields with and
    /// without a -0.0 or another value in a corner.
    #[test]
    fn the_inner_gather_reads_the_indexed_nodes() {
        let mut rng = crate::test_rng::Rng(5);
        let (mut same, mut not_plain) = (0, 0);
        for periodic in [[false; 3], [true, false, true]] {
            for fill in 0..4 {
                let mut g = ScalarGrid::new(Dims::new(7, 6, 5), [0.5, -1.0, 2.0], 0.5, periodic);
                for v in &mut g.data {
                    let u = rng.unit();
                    *v = match fill {
                        0 if u < 0.02 => -0.0,
                        0 if u < 0.03 => f32::NAN,
                        0 if u < 0.04 => f32::NEG_INFINITY,
                        0 => rng.sym() as f32,
                        _ => 0.25,
                    };
                }
                match fill {
                    2 => g.data[3] = -0.0,
                    3 => g.data[40] = 0.5,
                    _ => {}
                }
                let n = g.dims.arr();
                let mut inside = 0;
                for z in -2..n[2] as i64 + 1 {
                    for y in -2..n[1] as i64 + 1 {
                        for x in -2..n[0] as i64 + 1 {
                            let f = [x as f64, y as f64, z as f64];
                            let fits = (0..3).all(|a| f[a] >= 1.0 && f[a] + 2.0 < n[a] as f64);
                            let got = g.cubic_nodes::<true>(f);
                            let want = Nodes::of::<true>(g.cubic_nodes_indexed(f));
                            let unasked = g.cubic_nodes::<false>(f);
                            let bits = |v: &[[[f32; 4]; 4]; 4]| -> Vec<u32> {
                                v.as_flattened().as_flattened().iter().map(|x| x.to_bits()).collect()
                            };
                            assert_eq!(bits(&got.v), bits(&want.v), "at {f:?}");
                            assert_eq!((got.same, got.plain), (want.same, want.plain), "at {f:?}");
                            assert_eq!(bits(&unasked.v), bits(&want.v), "at {f:?}");
                            assert_eq!((unasked.same, unasked.plain), (want.same, false), "at {f:?}");
                            same += usize::from(got.same);
                            not_plain += usize::from(!got.plain);
                            if fits {
                                inside += 1;
                                let direct = g.cubic_nodes_inside::<true>(f);
                                assert_eq!(bits(&direct.v), bits(&want.v), "at {f:?}");
                                assert_eq!((direct.same, direct.plain), (want.same, want.plain), "at {f:?}");
                            }
                        }
                    }
                }
                println!("{periodic:?}, fill {fill}: {inside} blocks inside");
                assert_eq!(inside, (n[0] - 3) * (n[1] - 3) * (n[2] - 3));
            }
        }
        println!("{same} blocks of one value, {not_plain} not plain");
        assert!(same > 100 && not_plain > 100, "both flags were exercised both ways");
    }

    /// `sample_linear` through its stencil has the bits of the per-corner
    /// definition (clamped or wrapped index of each corner, weight the
    /// product of the axes' factors in axis order, corners of weight 0 left
    /// out), inside the grid, on its faces and outside it, with a NaN
    /// voxel; and the stencil applied to a second grid of the same layout
    /// samples that grid.
    #[test]
    fn the_linear_stencil_has_the_bits_of_each_corner() {
        let corner_sum = |g: &ScalarGrid, p: [f64; 3]| {
            let l = g.local(p);
            let f = l.map(f64::floor);
            let mut v = 0.0;
            for k in 0..8 {
                let mut w = 1.0;
                let mut c = [0usize; 3];
                for a in 0..3 {
                    let up = (k >> a) & 1 == 1;
                    w *= if up { l[a] - f[a] } else { 1.0 - (l[a] - f[a]) };
                    c[a] = g.index(a, f[a] as i64 + i64::from(up));
                }
                if w != 0.0 {
                    v += w * g.data[g.dims.idx(c[0], c[1], c[2])] as f64;
                }
            }
            v
        };
        let mut rng = crate::test_rng::Rng(9);
        for periodic in [[false; 3], [true, false, true]] {
            let mut g = ScalarGrid::new(Dims::new(6, 5, 4), [0.5, -1.0, 2.0], 0.5, periodic);
            for v in &mut g.data {
                *v = rng.sym() as f32;
            }
            g.data[37] = f32::NAN;
            let mut other = g.clone();
            for v in &mut other.data {
                *v = 2.0 * *v + 1.0;
            }
            let mut nan = 0;
            for i in 0..20_000 {
                // Points from half a grid outside to half a grid past the end,
                // every 16th on a node plane (weights 0 and 1).
                let mut p: [f64; 3] = std::array::from_fn(|a| {
                    let len = g.spacing * (g.dims.arr()[a] - 1) as f64;
                    g.origin[a] + len * (2.0 * rng.unit() - 0.5)
                });
                if i % 16 == 0 {
                    p[i / 16 % 3] = g.origin[i / 16 % 3] + g.spacing * (i / 48 % 4) as f64;
                }
                let (got, want) = (g.sample_linear(p), corner_sum(&g, p));
                nan += usize::from(want.is_nan());
                assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()), "{p:?}: {got} vs {want}");
                let st = g.linear_stencil(p);
                let (a, b) = (other.apply_linear(&st), corner_sum(&other, p));
                assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "{p:?} on the second grid");
            }
            println!("{periodic:?}: {nan} of 20000 samples read the NaN voxel");
            assert!(nan > 0 && nan < 2000, "the NaN voxel is read by some samples and not others");
            assert!(g.same_layout(&other) && !g.same_layout(&ScalarGrid::new(g.dims, g.origin, 0.25, periodic)));
        }
    }

    /// A drift with a hair of sideways velocity spreads a halo of tiny
    /// densities away from the smoke (each step takes a hair of the
    /// neighbour's value into every node beside it). With the default
    /// cutoff no node holds a value in `(0, floor)`, and the visible smoke
    /// is what it is without it.
    #[test]
    fn the_cutoff_removes_the_halo_and_nothing_visible() {
        let spec = GridSpec::new(Dims::new(32, 16, 16), 0.6, crate::grid::Boundaries::periodic());
        let sources = vec![SmokeSource { shape: Shape::Sphere { center: [6.0, 7.5, 7.5], radius: 2.5 }, density: 1.0 }];
        let velocity = |_: [f64; 3]| [0.05, 1e-7, -3e-8];
        let run = |cutoff: f64| {
            let mut smoke = Smoke::new(&spec, sources.clone(), SmokeParams { cutoff, ..SmokeParams::default() });
            smoke.apply_sources();
            for _ in 0..60 {
                smoke.advect(velocity, 1.0);
            }
            smoke
        };
        let (kept, cut) = (run(0.0), run(SmokeParams::default().cutoff));
        let floor = SmokeParams::default().density_floor(&sources);
        let tiny = |s: &Smoke| s.coarse().data.iter().filter(|&&v| v > 0.0 && (v as f64) < floor).count();
        let max_diff =
            kept.coarse().data.iter().zip(&cut.coarse().data).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        println!(
            "floor {floor:e}: {} nodes below it without the cutoff, {} with; largest difference {max_diff:e}",
            tiny(&kept),
            tiny(&cut)
        );
        assert!(tiny(&kept) > 500, "the halo forms without the cutoff");
        assert_eq!(tiny(&cut), 0, "no value is left between 0 and the floor");
        // Each step drops at most `floor` at a node and the interpolation
        // carries that on with weights of order 1: over 60 steps the
        // visible smoke moves by well under 1e-4.
        assert!(max_diff < 1e-4, "the cutoff changed visible smoke by {max_diff:e}");
    }

    /// A blown-up run's NaN and infinite densities pass through the smoke
    /// stage as NaN (for the instability check to report) instead of
    /// panicking in a clamp with NaN bounds (issue 14, defect 1).
    #[test]
    fn mono_cubic_passes_nan_through() {
        for f in [
            [f64::NAN, 0.0, 1.0, 2.0],
            [0.0, f64::NAN, 1.0, 2.0],
            [0.0, 1.0, f64::NAN, 2.0],
            [0.0, f64::INFINITY, f64::NEG_INFINITY, 2.0],
        ] {
            let v = mono_cubic(f, 0.5);
            println!("{f:?} -> {v}");
            assert!(v.is_nan() || v.is_finite(), "{f:?}");
        }
        assert!(mono_cubic([0.0, 1.0, f64::NAN, 2.0], 0.5).is_nan());
        assert!(mono_cubic([0.0, 1.0, 2.0, 3.0], f64::NAN).is_nan());
        // Finite data is untouched by the guard.
        assert_eq!(mono_cubic([0.0, 1.0, 2.0, 3.0], 0.5), 1.5);
    }

    /// Each lane of `mono_cubic_lanes` has the bits of `mono_cubic` on the
    /// same four values: random values, equal pairs (zero slopes), steep
    /// slopes (the limiter), signed zeros, infinities and NaN.
    #[test]
    fn mono_cubic_lanes_has_the_scalar_bits() {
        let mut rng = crate::test_rng::Rng(11);
        let special = [0.0, -0.0, 1.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 1e-300, 3.0];
        let pick = |rng: &mut crate::test_rng::Rng| match (rng.unit() * 10.0) as usize {
            0 => special[(rng.unit() * special.len() as f64) as usize % special.len()],
            1 => 1.0,
            2 => 100.0 * rng.sym(),
            _ => rng.sym(),
        };
        for _ in 0..50_000 {
            let f: [[f64; 4]; 4] = std::array::from_fn(|_| std::array::from_fn(|_| pick(&mut rng)));
            let t = if rng.unit() < 0.02 { f64::NAN } else { rng.unit() };
            let lanes = mono_cubic_lanes(f, t);
            for l in 0..4 {
                let s = mono_cubic([f[0][l], f[1][l], f[2][l], f[3][l]], t);
                assert!(
                    lanes[l].to_bits() == s.to_bits() || (lanes[l].is_nan() && s.is_nan()),
                    "{:?} at {t}: {} vs {s}",
                    [f[0][l], f[1][l], f[2][l], f[3][l]],
                    lanes[l]
                );
            }
        }
    }

    /// The tricubic of `sample_cubic` as its definition reads: 16 cubics
    /// along x, 4 along y, one along z, each by the scalar [`mono_cubic`],
    /// through the clamped or wrapped index of every node.
    fn plain(g: &ScalarGrid, p: [f64; 3]) -> f64 {
        let l = g.local(p);
        let f = l.map(f64::floor);
        let t: [f64; 3] = std::array::from_fn(|a| l[a] - f[a]);
        let at = |a: usize, k: usize| g.index(a, node_i64(f[a]) - 1 + k as i64);
        let mut zs = [0.0; 4];
        for (kz, z) in zs.iter_mut().enumerate() {
            let mut ys = [0.0; 4];
            for (ky, y) in ys.iter_mut().enumerate() {
                let xs = std::array::from_fn(|kx| g.data[g.dims.idx(at(0, kx), at(1, ky), at(2, kz))] as f64);
                *y = mono_cubic(xs, t[0]);
            }
            *z = mono_cubic(ys, t[1]);
        }
        mono_cubic(zs, t[2])
    }

    /// The shortcut at points on a node along some axes (`t = 0` there)
    /// has the bits of the 21 cubics: every one of the seven patterns of
    /// axes on a node and points on none, on random values with -0.0,
    /// infinities and NaN among them (a block holding one takes the full
    /// evaluation), inside the grid and across its clamped and wrapped
    /// edges; and a NaN or infinite coordinate, the others on a node or
    /// not.
    #[test]
    fn samples_on_a_node_along_an_axis_give_the_cubics_bits() {
        let mut rng = crate::test_rng::Rng(29);
        let d = Dims::new(22, 19, 17);
        let mut g = ScalarGrid::new(d, [0.5, -1.0, 2.0], 0.5, [false, true, false]);
        for v in &mut g.data {
            let u = rng.unit();
            *v = if u < 0.004 {
                -0.0
            } else if u < 0.006 {
                f32::INFINITY
            } else if u < 0.007 {
                f32::NAN
            } else if u < 0.2 {
                0.0
            } else {
                (4.0 * rng.sym()) as f32
            };
        }
        let mut counts = [0usize; 8];
        let mut special = 0;
        for k in 0..60_000 {
            let on = [k & 1 == 1, k & 2 == 2, k & 4 == 4];
            // A node index from -2 to n + 1, plus a fraction off the node
            // on the other axes.
            let l: [f64; 3] = std::array::from_fn(|a| {
                let i = (rng.unit() * (d.arr()[a] + 4) as f64).floor() - 2.0;
                if on[a] { i } else { i + rng.unit() }
            });
            let p: [f64; 3] = std::array::from_fn(|a| g.origin[a] + g.spacing * l[a]);
            let back = g.local(p);
            if (0..3).any(|a| on[a] != (back[a] == back[a].floor())) {
                continue;
            }
            let (a, b) = (g.sample_cubic(p), plain(&g, p));
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "{p:?} (on {on:?}): {a} vs {b}");
            counts[k & 7] += 1;
            special += usize::from(!a.is_finite() || a.to_bits() == (-0.0f64).to_bits());
        }
        // A NaN or infinite coordinate over plain values (a blown-up
        // velocity back-traces to one): NaN, as the 21 cubics give.
        let mut calm = g.clone();
        for v in &mut calm.data {
            *v = if plain_value(*v) { *v } else { 0.5 };
        }
        for (bad, rest) in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY]
            .into_iter()
            .flat_map(|b| [(b, [3.1, 1.7, 4.3]), (b, [3.0, 1.5, 4.25])])
        {
            for a in 0..3 {
                let mut p = rest;
                p[a] = bad;
                let (got, want) = (calm.sample_cubic(p), plain(&calm, p));
                println!("at {p:?}: {got} (the cubics: {want})");
                assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()), "{p:?}: {got} vs {want}");
            }
        }
        println!("points per pattern of axes on a node (none first): {counts:?}; {special} non-finite or -0.0");
        assert!(counts.iter().all(|&c| c > 3000), "every pattern checked");
        assert!(special > 100, "the fallback was exercised");
    }

    /// The constant-stencil shortcut of `sample_cubic` returns the same bits
    /// as the 21 cubics: checked against the plain evaluation on a field of
    /// constant blocks (0, -0, 1, 0.25), random values, an infinite and a
    /// NaN node, at points inside blocks, across their edges, and NaN.
    #[test]
    fn constant_stencils_give_the_cubics_bits() {
        let mut rng = crate::test_rng::Rng(7);
        let d = Dims::new(24, 20, 18);
        let mut g = ScalarGrid::new(d, [0.5, -1.0, 2.0], 0.5, [true, false, false]);
        for c in 0..d.cells() {
            let [x, y, z] = d.coords(c);
            g.data[c] = match (x / 6 + y / 5 + z / 6) % 5 {
                0 => 0.0,
                1 => -0.0,
                2 => 1.0,
                3 => 0.25,
                _ => rng.unit() as f32,
            };
        }
        g.data[d.idx(20, 3, 3)] = f32::INFINITY;
        g.data[d.idx(3, 16, 14)] = f32::NAN;
        let (mut same, mut n) = (0, 0);
        for _ in 0..20_000 {
            let p: [f64; 3] = std::array::from_fn(|a| g.origin[a] + (rng.unit() * 1.2 - 0.1) * g.spacing * 20.0);
            let (a, b) = (g.sample_cubic(p), plain(&g, p));
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "{p:?}: {a} vs {b}");
            n += 1;
            let l = g.local(p).map(f64::floor);
            same += usize::from(l[0] >= 0.0 && l[1] >= 0.0 && a == 0.0);
        }
        assert!(g.sample_cubic([f64::NAN, 3.0, 4.0]).is_nan() && plain(&g, [f64::NAN, 3.0, 4.0]).is_nan());
        println!("{n} points agree bit for bit ({same} of them zero)");
        assert!(same > 100, "the shortcut was taken: {same} zero samples");
    }

    /// The occupancy query: one node of smoke in a periodic-x field is seen
    /// from every box whose cubic stencils can reach it, across the wrap
    /// too, and from no box whose stencils stay off its brick.
    #[test]
    fn the_occupancy_sees_a_node_from_every_stencil_that_reads_it() {
        let mut g = ScalarGrid::new(Dims::new(24, 13, 9), [0.5, -1.0, 2.0], 0.5, [true, false, false]);
        // The last node of its brick along x and y, so that a stencil one
        // node short on the low side would miss it.
        let node = [3usize, 7, 4];
        g.data[g.dims.idx(node[0], node[1], node[2])] = 1e-30;
        let o = Occupancy::of(&g);
        let at = |c: [f64; 3]| std::array::from_fn::<f64, 3, _>(|a| g.origin[a] + g.spacing * c[a]);
        // A point reads nodes floor(l) - 1 ..= floor(l) + 2 per axis.
        for x in -30..60 {
            for y in -4..18 {
                let l = [x as f64 * 0.5 + 0.25, y as f64 * 0.5 + 0.25, 4.25];
                let p = at(l);
                let wrap = |i: i64| i.rem_euclid(24) as usize;
                let reads_x = (-1..=2).any(|k| wrap(l[0].floor() as i64 + k) == node[0]);
                let reads_y = (-1..=2).any(|k| (l[1].floor() as i64 + k).clamp(0, 12) as usize == node[1]);
                let empty = o.empty(&g, p, p);
                if reads_x && reads_y {
                    assert!(!empty, "a stencil at local {l:?} reads the node but the box is called empty");
                }
                // The node's brick spans y = 4..=7: a box whose stencils stay
                // outside those rows is empty.
                let far_y = l[1].floor() as i64 - 1 > 7 || l[1].floor() as i64 + 2 < 4;
                if far_y {
                    assert!(empty, "local {l:?}: no stencil there reaches brick row 1, yet not empty");
                }
            }
        }
        // An unbounded box sees everything; a field of +0.0 (but -0.0 counts).
        assert!(!o.empty(&g, [f64::NEG_INFINITY; 3], [f64::INFINITY; 3]));
        // So does a huge finite one (what a blown-up velocity back-traces):
        // `1e30 as i64` saturates, and the stencil's `+ 2` used to wrap it
        // into a run that ended before it began (a slice-index panic).
        assert!(!o.empty(&g, [-1e30; 3], [1e30; 3]));
        assert!(!o.empty(&g, [0.0; 3], [1e30; 3]));
        let mut zero = ScalarGrid::new(Dims::new(8, 8, 8), [0.0; 3], 1.0, [false; 3]);
        assert!(Occupancy::of(&zero).empty(&zero, [f64::NEG_INFINITY; 3], [f64::INFINITY; 3]));
        zero.data[100] = -0.0;
        assert!(!Occupancy::of(&zero).empty(&zero, [f64::NEG_INFINITY; 3], [f64::INFINITY; 3]));
    }

    /// With the speed bound, advection skips the empty runs and gives the
    /// bits of tracing every node (`advect`, which with smoke present skips
    /// nothing): a patch, periodic y, the velocity at the bound's magnitude
    /// in places so back-traced points reach the edge of the bound. The
    /// speeds (several nodes per step) are far above a flow's so that the
    /// bound, not the rounding of the query to whole blocks, is what keeps
    /// the bits.
    #[test]
    fn bounded_advection_has_the_bits_of_tracing_every_node() {
        use crate::grid::{Boundaries, FaceBc};
        let bc = Boundaries {
            faces: [FaceBc::WALL, FaceBc::WALL, FaceBc::Periodic, FaceBc::Periodic, FaceBc::WALL, FaceBc::WALL],
        };
        let coarse = GridSpec::new(Dims::new(40, 20, 16), 0.6, bc);
        let sources =
            vec![SmokeSource { shape: Shape::Sphere { center: [3.0, 18.5, 8.0], radius: 1.5 }, density: 1.0 }];
        for res in [1usize, 2] {
            let params = SmokeParams { coarse_resolution: res, fine_resolution: vec![res], ..SmokeParams::default() };
            let mut a = Smoke::new(&coarse, sources.clone(), params);
            let mut fine = GridSpec::new(Dims::new(21, 17, 13), 0.6, Boundaries::closed());
            fine.origin = [10.0, 2.0, 1.5];
            fine.spacing = 0.5;
            a.apply_sources();
            a.sync_patches(&[Some(fine.clone())]);
            let speed = [5.0, 3.5, 2.5];
            let velocity = |p: [f64; 3]| {
                let s = (0.3 * p[0]).sin() * (0.2 * p[2]).cos();
                [speed[0] * s.signum() * s.abs().sqrt(), -speed[1] * (0.4 * p[1]).cos(), speed[2] * s]
            };
            let mut b = a.clone();
            for step in 0..12 {
                a.advect(velocity, 1.0);
                b.advect_within(velocity, 1.0, speed);
                let same = |x: &ScalarGrid, y: &ScalarGrid| {
                    x.data.iter().zip(&y.data).all(|(p, q)| p.to_bits() == q.to_bits())
                };
                assert!(same(a.coarse(), b.coarse()), "coarse field, s = {res}, step {step}");
                assert!(same(a.fine(0).unwrap(), b.fine(0).unwrap()), "fine field, s = {res}, step {step}");
            }
            let filled = a.coarse().data.iter().filter(|v| v.to_bits() != 0).count();
            println!("s = {res}: {filled} of {} coarse nodes hold smoke after 12 steps", a.coarse().data.len());
            assert!(filled > 0 && filled < a.coarse().data.len() / 2, "the test needs both smoke and empty space");
            // The resampled volume skips too, with the bits of sampling every voxel.
            let r = a.resample(0.5);
            for c in 0..r.dims.cells() {
                let want = a.density_at(r.position(r.dims.coords(c))) as f32;
                assert_eq!(r.data[c].to_bits(), want.to_bits(), "resampled voxel {c}");
            }
        }
    }

    /// Sources painted over their bounding boxes raise exactly the nodes a
    /// test of every node against every source raises, to the same values:
    /// a sphere, a turned box, a slanted cylinder (whose boxes are not
    /// tight), a source partly outside the field, and one wholly outside.
    #[test]
    fn sources_paint_the_nodes_inside_them_and_no_others() {
        use crate::geometry::Rotation;
        let sources = vec![
            SmokeSource { shape: Shape::Sphere { center: [3.0, 4.2, 2.9], radius: 2.1 }, density: 0.7 },
            SmokeSource {
                shape: Shape::OrientedBox {
                    center: [9.0, 5.0, 4.0],
                    half: [2.0, 0.8, 1.1],
                    rotation: Rotation::about_axis([0.3, 0.2, 1.0], 0.6),
                },
                density: 1.0,
            },
            SmokeSource {
                shape: Shape::Cylinder { a: [1.0, 1.0, 1.0], b: [12.0, 8.0, 6.5], radius: 0.9 },
                density: 0.4,
            },
            SmokeSource { shape: Shape::Cuboid { min: [-3.0, -1.0, 5.5], max: [1.2, 2.5, 20.0] }, density: 0.9 },
            SmokeSource { shape: Shape::Sphere { center: [40.0, 4.0, 4.0], radius: 1.0 }, density: 5.0 },
        ];
        let coarse = GridSpec::new(Dims::new(14, 10, 8), 0.6, crate::grid::Boundaries::closed());
        let params = SmokeParams { coarse_resolution: 3, ..SmokeParams::default() };
        let mut smoke = Smoke::new(&coarse, sources.clone(), params);
        // Some nodes already above or below the sources' densities.
        for (i, v) in smoke.coarse_mut().data.iter_mut().enumerate() {
            *v = [0.0, 0.5, 0.95][i % 3];
        }
        let mut want = smoke.coarse().clone();
        for c in 0..want.dims.cells() {
            let p = want.position(want.dims.coords(c));
            for s in &sources {
                if s.shape.contains(p) && want.data[c] < s.density {
                    want.data[c] = s.density;
                }
            }
        }
        smoke.apply_sources();
        let raised =
            want.data.iter().zip(&smoke.coarse().data).filter(|(w, _)| [0.4f32, 0.7, 0.9, 1.0].contains(w)).count();
        println!("{raised} of {} nodes raised", want.data.len());
        assert!(raised > 100, "the sources cover nodes");
        for (c, (w, g)) in want.data.iter().zip(&smoke.coarse().data).enumerate() {
            assert_eq!(w.to_bits(), g.to_bits(), "node {:?}", want.dims.coords(c));
        }
    }
}
