//! Vorticity confinement (Fedkiw, Stam and Jensen 2001) as a per-cell body
//! force: `F = eps h (N x omega)`, `N = grad|omega| / |grad|omega||`.
//!
//! Scaling per grid: `omega` is computed in the grid's own lattice units and
//! `h` is the grid's spacing in coarse units (1 on the coarse grid, `1/n` on
//! a patch). With `omega_f = omega_c / n` and `F_f = F_c / n` (acoustic
//! scaling), the coarse-unit force `eps (1/n) (N x omega_c)` becomes
//! `eps (1/n) (N x omega_f)` in fine lattice units: the same formula, so the
//! force is in each grid's lattice units and fades as the grid is refined,
//! as Fedkiw et al. intend.

use rayon::prelude::*;

use crate::grid::Dims;

/// Neighbours of a cell along each axis (`None`: outside a non-periodic
/// edge, or solid), found with strides rather than coordinates.
#[inline(always)]
fn neighbours(dims: Dims, solid: &[bool], periodic: [bool; 3], c: [usize; 3], i: usize) -> [[Option<usize>; 2]; 3] {
    let n = dims.arr();
    let stride = [1, n[0], n[0] * n[1]];
    std::array::from_fn(|a| {
        let lo = if c[a] > 0 {
            Some(i - stride[a])
        } else if periodic[a] {
            Some(i + (n[a] - 1) * stride[a])
        } else {
            None
        };
        let hi = if c[a] + 1 < n[a] {
            Some(i + stride[a])
        } else if periodic[a] {
            Some(i - (n[a] - 1) * stride[a])
        } else {
            None
        };
        [lo.filter(|&j| !solid[j]), hi.filter(|&j| !solid[j])]
    })
}

/// Central difference along one axis, in cells: one-sided where one
/// neighbour is missing, zero where both are.
#[inline(always)]
fn diff(nb: [Option<usize>; 2], here: usize, value: impl Fn(usize) -> f64) -> f64 {
    match (nb[0], nb[1]) {
        (Some(m), Some(p)) => 0.5 * (value(p) - value(m)),
        (None, Some(p)) => value(p) - value(here),
        (Some(m), None) => value(here) - value(m),
        (None, None) => 0.0,
    }
}

/// Vorticity `curl u` per cell in lattice units of the grid (zero in solids).
pub fn vorticity(dims: Dims, u: &[[f32; 3]], solid: &[bool], periodic: [bool; 3]) -> Vec<[f64; 3]> {
    (0..dims.cells())
        .into_par_iter()
        .map(|i| {
            if solid[i] {
                return [0.0; 3];
            }
            let nb = neighbours(dims, solid, periodic, dims.coords(i), i);
            let d = |a: usize, comp: usize| diff(nb[a], i, |j| u[j][comp] as f64);
            [d(1, 2) - d(2, 1), d(2, 0) - d(0, 2), d(0, 1) - d(1, 0)]
        })
        .collect()
}

/// `grad |omega|` per cell from `mag = |omega|`, with the differences of
/// [`vorticity`] (zero in solids).
pub fn magnitude_gradient(dims: Dims, mag: &[f64], solid: &[bool], periodic: [bool; 3]) -> Vec<[f64; 3]> {
    (0..dims.cells())
        .into_par_iter()
        .map(|i| {
            if solid[i] {
                return [0.0; 3];
            }
            let nb = neighbours(dims, solid, periodic, dims.coords(i), i);
            std::array::from_fn(|a| diff(nb[a], i, |j| mag[j]))
        })
        .collect()
}

/// Below this `|grad|omega||` the direction `N` is round-off (flat
/// `|omega|`) and the cell gets no force (the WGSL twin uses the same).
pub const FLAT_GRADIENT: f64 = 1e-12;

/// The confinement force `eps h (N x omega)` per cell, structure of arrays
/// `a * cells + i` as [`crate::backend::Backend::set_force_field`] takes it,
/// in the grid's lattice units (see the module docs for `h`). Solid cells and
/// cells where `|grad|omega||` is below [`FLAT_GRADIENT`] get no force.
pub fn confinement_force(
    dims: Dims,
    u: &[[f32; 3]],
    solid: &[bool],
    periodic: [bool; 3],
    eps: f64,
    h: f64,
) -> Vec<f32> {
    let n = dims.cells();
    let w = vorticity(dims, u, solid, periodic);
    let mag: Vec<f64> = w.iter().map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()).collect();
    let grad = magnitude_gradient(dims, &mag, solid, periodic);
    let per_cell: Vec<[f32; 3]> = (0..n)
        .into_par_iter()
        .map(|i| {
            let g = grad[i];
            let gl = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            if solid[i] || gl < FLAT_GRADIENT {
                return [0.0; 3];
            }
            let nn = g.map(|v| v / gl);
            let o = w[i];
            let cross = [nn[1] * o[2] - nn[2] * o[1], nn[2] * o[0] - nn[0] * o[2], nn[0] * o[1] - nn[1] * o[0]];
            cross.map(|v| (eps * h * v) as f32)
        })
        .collect();
    let mut out = vec![0.0f32; 3 * n];
    for (i, f) in per_cell.iter().enumerate() {
        for a in 0..3 {
            out[a * n + i] = f[a];
        }
    }
    out
}
