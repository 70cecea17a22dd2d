//! Velocity and density at any domain point from the finest grid covering
//! it (smoke advection and rendering query this).

use crate::backend::MacroFields;
use crate::grid::GridSpec;
use crate::real::Real;

/// Fields of several grids, finest first; the last is the coarse grid.
#[derive(Clone, Debug)]
pub struct FieldSampler {
    grids: Vec<(GridSpec, Vec<f64>, Vec<[f64; 3]>)>,
}

impl FieldSampler {
    /// From `(spec, fields)` pairs, finest first, coarse grid last.
    pub fn new<R: Real>(grids: Vec<(GridSpec, MacroFields<R>)>) -> Self {
        let grids = grids
            .into_iter()
            .map(|(s, m)| {
                let rho = m.rho.iter().map(|v| v.to_f64()).collect();
                let u = m.u.iter().map(|v| v.map(R::to_f64)).collect();
                (s, rho, u)
            })
            .collect();
        Self { grids }
    }

    /// Index of the grid used at `p`: the first whose box holds it.
    pub fn grid_at(&self, p: [f64; 3]) -> usize {
        let last = self.grids.len() - 1;
        self.grids[..last]
            .iter()
            .position(|(s, _, _)| {
                let d = s.dims.arr();
                (0..3).all(|a| p[a] >= s.origin[a] && p[a] <= s.origin[a] + s.spacing * (d[a] - 1) as f64)
            })
            .unwrap_or(last)
    }

    /// Per axis, the largest `|u_a|` of any node of any grid; infinite
    /// where a value is not finite. Inside a grid the trilinear weights of
    /// [`FieldSampler::sample`] are non-negative and sum to one, so its
    /// velocity at a point of the domain is bounded by this (to rounding).
    pub fn speed_bound(&self) -> [f64; 3] {
        let mut m = [0.0f64; 3];
        for (_, _, u) in &self.grids {
            for v in u {
                for a in 0..3 {
                    m[a] = if v[a].is_finite() { m[a].max(v[a].abs()) } else { f64::INFINITY };
                }
            }
        }
        m
    }

    /// Density and velocity at `p` (domain units), trilinear on the finest grid there.
    pub fn sample(&self, p: [f64; 3]) -> (f64, [f64; 3]) {
        let (s, rho, u) = &self.grids[self.grid_at(p)];
        // Local lattice coordinates of the point on that grid.
        let local: [f64; 3] = std::array::from_fn(|a| (p[a] - s.origin[a]) / s.spacing);
        let unit = GridSpec { origin: [0.0; 3], spacing: 1.0, ..s.clone() };
        let st = super::stencil(&unit, local);
        let mut r = 0.0;
        let mut v = [0.0; 3];
        for (c, w) in st {
            r += w * rho[c];
            for a in 0..3 {
                v[a] += w * u[c][a];
            }
        }
        (r, v)
    }
}
