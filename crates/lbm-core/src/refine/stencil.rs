//! Interpolation stencils (eq. 2): trilinear and tri-quadratic weights of a
//! domain point on a grid, solid nodes left out, and the neighbours the
//! filtered moments average over.

use super::InterpMode;
use crate::geometry::Geometry;
use crate::grid::GridSpec;
use crate::lattice::Lattice;

/// Trilinear stencil of a domain point on a grid (the coarse grid, or a
/// patch as the source of a nested patch or of a restriction): 8 cell indices
/// and weights (eq. 2). The point is mapped to the grid's lattice by its
/// origin and spacing (exactly the point itself on the coarse grid). Periodic
/// axes wrap; elsewhere a point outside the node range extrapolates linearly
/// from the two boundary nodes.
#[inline]
pub fn stencil(grid: &GridSpec, p: [f64; 3]) -> [(usize, f64); 8] {
    lattice_stencil(grid, to_lattice(grid, p))
}

/// Domain point `p` in the lattice coordinates of `grid` (node `i` at `i`).
#[inline]
pub fn to_lattice(grid: &GridSpec, p: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|a| (p[a] - grid.origin[a]) / grid.spacing)
}

#[inline]
fn lattice_stencil(grid: &GridSpec, p: [f64; 3]) -> [(usize, f64); 8] {
    let n = grid.dims.arr();
    let mut idx = [[0usize; 2]; 3];
    let mut t = [0.0f64; 3];
    for a in 0..3 {
        if n[a] == 1 {
            idx[a] = [0, 0];
            t[a] = 0.0;
            continue;
        }
        if grid.boundaries.periodic_axis(a) {
            let f = p[a].floor();
            let i0 = (f as i64).rem_euclid(n[a] as i64) as usize;
            idx[a] = [i0, (i0 + 1) % n[a]];
            t[a] = p[a] - f;
        } else {
            let i0 = (p[a].floor().max(0.0) as usize).min(n[a] - 2);
            idx[a] = [i0, i0 + 1];
            t[a] = p[a] - i0 as f64;
        }
    }
    std::array::from_fn(|k| {
        let (bx, by, bz) = (k & 1, (k >> 1) & 1, (k >> 2) & 1);
        let w = (if bx == 1 { t[0] } else { 1.0 - t[0] })
            * (if by == 1 { t[1] } else { 1.0 - t[1] })
            * (if bz == 1 { t[2] } else { 1.0 - t[2] });
        (grid.dims.idx(idx[0][bx], idx[1][by], idx[2][bz]), w)
    })
}

/// Drops solid stencil nodes and renormalises the remaining weights; where
/// a point extrapolates and a node is solid, falls back to clamped weights.
/// Returns `None` when no fluid node is left (the fine node is then solid).
pub fn fluid_stencil(grid: &GridSpec, geom: &Geometry, p: [f64; 3]) -> Option<[(usize, f64); 8]> {
    let x = to_lattice(grid, p);
    let mut s = lattice_stencil(grid, x);
    let solid = |c: usize| geom.kind_at(c).is_solid();
    if s.iter().all(|&(c, _)| !solid(c)) {
        return Some(s);
    }
    if s.iter().any(|&(_, w)| w < 0.0) {
        let n = grid.dims.arr();
        let q: [f64; 3] = std::array::from_fn(|a| x[a].clamp(0.0, n[a] as f64 - 1.0));
        s = lattice_stencil(grid, q);
    }
    let sum: f64 = s.iter().filter(|&&(c, _)| !solid(c)).map(|&(_, w)| w).sum();
    if sum <= 1e-12 {
        return None;
    }
    for e in s.iter_mut() {
        e.1 = if solid(e.0) { 0.0 } else { e.1 / sum };
    }
    Some(s)
}

/// Entries of a [`mode_stencil`]: 27 for tri-quadratic interpolation (a
/// trilinear stencil fills the first 8, the rest have weight 0).
pub const STENCIL_LEN: usize = 27;

/// Cell indices and weights of one interpolated point; weight 0 = unused.
pub type Stencil = [(usize, f64); STENCIL_LEN];

/// The stencil that `mode` interpolates with at domain point `p` of `grid`:
/// trilinear for the paper's [`InterpMode::Populations`] (eq. 2), and for
/// the moment modes tri-quadratic Lagrange interpolation over the 3x3x3
/// nodes around the nearest node (exact for quadratic fields: trilinear
/// interpolation of a parabolic profile falls short by `u'' h^2 / 8`, and
/// under two-way coupling that shortfall is fed back into the parent every
/// step). Where any of the 27 nodes is solid the moment modes fall back to
/// [`fluid_stencil`]. `None` when no fluid node is left.
pub fn mode_stencil(mode: InterpMode, grid: &GridSpec, geom: &Geometry, p: [f64; 3]) -> Option<Stencil> {
    let pad = |s: [(usize, f64); 8]| -> Stencil { std::array::from_fn(|k| if k < 8 { s[k] } else { (0, 0.0) }) };
    if mode == InterpMode::Populations {
        return fluid_stencil(grid, geom, p).map(pad);
    }
    let q = quadratic_stencil(grid, to_lattice(grid, p));
    if q.iter().all(|&(c, w)| w == 0.0 || !geom.kind_at(c).is_solid()) {
        Some(q)
    } else {
        fluid_stencil(grid, geom, p).map(pad)
    }
}

/// Tri-quadratic Lagrange weights at lattice point `x` over the nodes
/// `c - 1, c, c + 1` per axis, `c` the nearest node (moved inward at a
/// non-periodic edge, where the weights extrapolate); linear on an axis of 2
/// nodes and constant on an axis of 1 (the other axes stay quadratic).
fn quadratic_stencil(grid: &GridSpec, x: [f64; 3]) -> Stencil {
    let n = grid.dims.arr();
    let mut idx = [[0usize; 3]; 3];
    let mut w = [[0.0f64; 3]; 3];
    for a in 0..3 {
        if n[a] < 3 {
            // Too few nodes for three: linear on this axis alone (one node:
            // weight 1), quadratic on the others.
            let (i0, t) = if n[a] == 1 {
                (0, 0.0)
            } else if grid.boundaries.periodic_axis(a) {
                let f = x[a].floor();
                ((f as i64).rem_euclid(2) as usize, x[a] - f)
            } else {
                (0, x[a])
            };
            idx[a] = [i0, (i0 + 1) % n[a], i0];
            w[a] = [1.0 - t, t, 0.0];
            continue;
        }
        let c = x[a].round();
        let (centre, s) = if grid.boundaries.periodic_axis(a) {
            (c as i64, x[a] - c)
        } else {
            let cc = c.clamp(1.0, n[a] as f64 - 2.0);
            (cc as i64, x[a] - cc)
        };
        for (k, d) in [-1i64, 0, 1].into_iter().enumerate() {
            idx[a][k] = (centre + d).rem_euclid(n[a] as i64) as usize;
        }
        w[a] = [0.5 * s * (s - 1.0), 1.0 - s * s, 0.5 * s * (s + 1.0)];
    }
    std::array::from_fn(|k| {
        let (i, j, l) = (k % 3, (k / 3) % 3, k / 9);
        (grid.dims.idx(idx[0][i], idx[1][j], idx[2][l]), w[0][i] * w[1][j] * w[2][l])
    })
}

/// The cells whose non-equilibrium parts [`InterpMode::FilteredMoments`]
/// averages for stencil cell `c`: `c` itself, then each neighbour `c + e_q`
/// (`q = 1..Q`) that lies inside the grid (no wrapping) and is not solid.
pub fn filter_cells<L: Lattice>(grid: &GridSpec, geom: &Geometry, c: usize) -> Vec<usize> {
    let mut out = Vec::with_capacity(L::Q);
    filter_cells_into::<L>(grid, geom, c, &mut out);
    out
}

/// [`filter_cells`] appended to `out` (no allocation where `out` has room).
pub fn filter_cells_into<L: Lattice>(grid: &GridSpec, geom: &Geometry, c: usize, out: &mut Vec<usize>) {
    let d = grid.dims;
    let p = d.coords(c);
    let n = d.arr();
    out.push(c);
    for q in 1..L::Q {
        let e = L::E[q];
        let s: [i64; 3] = std::array::from_fn(|a| p[a] as i64 + e[a] as i64);
        if (0..3).all(|a| s[a] >= 0 && s[a] < n[a] as i64) {
            let nc = d.idx(s[0] as usize, s[1] as usize, s[2] as usize);
            if !geom.kind_at(nc).is_solid() {
                out.push(nc);
            }
        }
    }
}
