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

/// Central difference of `value` along axis `a` at cell `c`, in cells:
/// one-sided where one neighbour is solid or outside (and the axis is not
/// periodic), zero where both are.
#[inline]
fn diff(dims: Dims, solid: &[bool], periodic: [bool; 3], c: [usize; 3], a: usize, value: impl Fn(usize) -> f64) -> f64 {
    let n = dims.arr();
    let neighbour = |s: i64| -> Option<usize> {
        let mut q = c.map(|v| v as i64);
        q[a] += s;
        if q[a] < 0 || q[a] >= n[a] as i64 {
            if !periodic[a] {
                return None;
            }
            q[a] = q[a].rem_euclid(n[a] as i64);
        }
        let i = dims.idx(q[0] as usize, q[1] as usize, q[2] as usize);
        (!solid[i]).then_some(i)
    };
    let here = dims.idx(c[0], c[1], c[2]);
    match (neighbour(-1), neighbour(1)) {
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
            let c = dims.coords(i);
            let d = |a: usize, comp: usize| diff(dims, solid, periodic, c, a, |j| u[j][comp] as f64);
            [d(1, 2) - d(2, 1), d(2, 0) - d(0, 2), d(0, 1) - d(1, 0)]
        })
        .collect()
}

/// The confinement force `eps h (N x omega)` per cell, structure of arrays
/// `a * cells + i` as [`crate::backend::Backend::set_force_field`] takes it,
/// in the grid's lattice units (see the module docs for `h`). Solid cells and
/// cells where `|grad|omega||` vanishes get no force.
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
    let per_cell: Vec<[f32; 3]> = (0..n)
        .into_par_iter()
        .map(|i| {
            if solid[i] {
                return [0.0; 3];
            }
            let c = dims.coords(i);
            let g: [f64; 3] = std::array::from_fn(|a| diff(dims, solid, periodic, c, a, |j| mag[j]));
            let gl = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            // Below this the direction N is round-off (flat |omega|).
            if gl < 1e-12 {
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
