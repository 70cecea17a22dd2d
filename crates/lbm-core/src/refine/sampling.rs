//! Velocity and density at any domain point from the finest grid covering
//! it (smoke advection and rendering query this).

use std::borrow::Cow;

use crate::backend::MacroFields;
use crate::grid::GridSpec;
use crate::real::Real;

/// Fields of several grids, finest first; the last is the coarse grid.
/// The fields are kept in the backend's precision and widened to f64 as
/// they are read (exactly, so a sample has the bits it would have from
/// fields converted up front). They are owned ([`FieldSampler::new`]) or
/// borrowed from where they are kept ([`FieldSampler::borrowed`]: the CPU
/// backend's smoke step samples the velocity its grids hold, without a
/// copy per step).
#[derive(Clone, Debug)]
pub struct FieldSampler<'a, R: Real = f64> {
    grids: Vec<Sampled<'a, R>>,
}

/// One grid of a [`FieldSampler`].
#[derive(Clone, Debug)]
struct Sampled<'a, R: Real> {
    spec: GridSpec,
    /// `spec` with origin 0 and spacing 1: its lattice coordinates are the
    /// domain coordinates the stencil takes.
    unit: GridSpec,
    /// The highest lattice coordinate per axis, `dims - 1`.
    top: [f64; 3],
    fields: Cow<'a, MacroFields<R>>,
}

impl<R: Real> FieldSampler<'static, R> {
    /// From `(spec, fields)` pairs, finest first, coarse grid last.
    pub fn new(grids: Vec<(GridSpec, MacroFields<R>)>) -> Self {
        Self::of(grids.into_iter().map(|(spec, fields)| (spec, Cow::Owned(fields))))
    }
}

impl<'a, R: Real> FieldSampler<'a, R> {
    /// [`FieldSampler::new`] on fields kept elsewhere.
    pub fn borrowed(grids: Vec<(GridSpec, &'a MacroFields<R>)>) -> Self {
        Self::of(grids.into_iter().map(|(spec, fields)| (spec, Cow::Borrowed(fields))))
    }

    fn of(grids: impl Iterator<Item = (GridSpec, Cow<'a, MacroFields<R>>)>) -> Self {
        let grids = grids
            .map(|(spec, fields)| {
                let unit = GridSpec { origin: [0.0; 3], spacing: 1.0, ..spec.clone() };
                let d = spec.dims.arr();
                let top = std::array::from_fn(|a| spec.spacing * (d[a] - 1) as f64);
                Sampled { spec, unit, top, fields }
            })
            .collect();
        Self { grids }
    }

    /// Index of the grid used at `p`: the first whose box holds it.
    pub fn grid_at(&self, p: [f64; 3]) -> usize {
        let last = self.grids.len() - 1;
        self.grids[..last]
            .iter()
            .position(|g| (0..3).all(|a| p[a] >= g.spec.origin[a] && p[a] <= g.spec.origin[a] + g.top[a]))
            .unwrap_or(last)
    }

    /// Per axis, the largest `|u_a|` of any node of any grid; infinite
    /// where a value is not finite. Inside a grid the trilinear weights of
    /// [`FieldSampler::sample`] are non-negative and sum to one, so its
    /// velocity at a point of the domain is bounded by this (to rounding).
    pub fn speed_bound(&self) -> [f64; 3] {
        let mut m = [0.0f64; 3];
        for g in &self.grids {
            for v in &g.fields.u {
                for a in 0..3 {
                    let x = v[a].to_f64();
                    m[a] = if x.is_finite() { m[a].max(x.abs()) } else { f64::INFINITY };
                }
            }
        }
        m
    }

    /// Density and velocity at `p` (domain units), trilinear on the finest grid there.
    pub fn sample(&self, p: [f64; 3]) -> (f64, [f64; 3]) {
        let g = &self.grids[self.grid_at(p)];
        // Local lattice coordinates of the point on that grid.
        let local: [f64; 3] = std::array::from_fn(|a| (p[a] - g.spec.origin[a]) / g.spec.spacing);
        let st = super::stencil(&g.unit, local);
        let (rho, u) = (&g.fields.rho, &g.fields.u);
        let mut r = 0.0;
        let mut v = [0.0; 3];
        for (c, w) in st {
            r += w * rho[c].to_f64();
            for a in 0..3 {
                v[a] += w * u[c][a].to_f64();
            }
        }
        (r, v)
    }
}
