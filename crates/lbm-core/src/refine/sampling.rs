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
    /// Whether every velocity of every grid is finite, found on first use.
    finite: std::sync::OnceLock<bool>,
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
        Self { grids, finite: std::sync::OnceLock::new() }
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
    /// (It also tells [`FieldSampler::velocity`] whether every value is
    /// finite, so that a caller of both scans the fields once.)
    pub fn speed_bound(&self) -> [f64; 3] {
        let m = self.scan_speed();
        let _ = self.finite.set(m.iter().all(|s| s.is_finite()));
        m
    }

    fn scan_speed(&self) -> [f64; 3] {
        // Without a branch per value: `max` passes NaN over, and a flag
        // per axis remembers any value that is not finite.
        let mut m = [0.0f64; 3];
        let mut bad = [false; 3];
        for g in &self.grids {
            for v in &g.fields.u {
                for a in 0..3 {
                    let x = v[a].to_f64().abs();
                    bad[a] |= !x.is_finite();
                    m[a] = m[a].max(x);
                }
            }
        }
        std::array::from_fn(|a| if bad[a] { f64::INFINITY } else { m[a] })
    }

    /// The grid used at `p` and the point's lattice coordinates on it.
    fn locate(&self, p: [f64; 3]) -> (&Sampled<'a, R>, [f64; 3]) {
        let g = &self.grids[self.grid_at(p)];
        (g, std::array::from_fn(|a| (p[a] - g.spec.origin[a]) / g.spec.spacing))
    }

    /// Density and velocity at `p` (domain units), trilinear on the finest grid there.
    pub fn sample(&self, p: [f64; 3]) -> (f64, [f64; 3]) {
        let (g, local) = self.locate(p);
        let st = super::stencil(&g.unit, local);
        let rho = &g.fields.rho;
        let mut r = 0.0;
        for &(c, w) in &st {
            r += w * rho[c].to_f64();
        }
        (r, weighted_velocity(&g.fields.u, &st))
    }

    /// The velocity of [`FieldSampler::sample`] at `p`, with its bits.
    ///
    /// At a node of the grid used (each node of a smoke field at its
    /// lattice's resolution, on every grid), the trilinear weights are
    /// exactly one 1 and seven 0s, so while every velocity is finite the
    /// sum is that node's value (`+ 0.0`, as the sum from `0.0` turns -0.0
    /// into +0.0): it is read without the stencil. Elsewhere, or with a
    /// value that is not finite (whose product with 0 is NaN), the sum is
    /// taken as `sample` takes it.
    pub fn velocity(&self, p: [f64; 3]) -> [f64; 3] {
        let (g, local) = self.locate(p);
        if let Some([x, y, z]) = node_at(&g.unit, local).filter(|_| self.all_finite()) {
            let u = g.fields.u[g.spec.dims.idx(x, y, z)];
            return std::array::from_fn(|a| u[a].to_f64() + 0.0);
        }
        weighted_velocity(&g.fields.u, &super::stencil(&g.unit, local))
    }

    /// Whether every velocity component of every grid is finite.
    fn all_finite(&self) -> bool {
        *self.finite.get_or_init(|| self.scan_speed().iter().all(|s| s.is_finite()))
    }
}

/// The node of `grid` at lattice point `l`, if `l` is one, where the
/// trilinear stencil has one weight 1 and seven 0s: an integer coordinate
/// within the grid (wrapped on a periodic axis); an axis of one node is
/// node 0 wherever `l` lies on it (both corners are node 0). Outside the
/// grid the stencil extrapolates: `None`.
fn node_at(grid: &GridSpec, l: [f64; 3]) -> Option<[usize; 3]> {
    let n = grid.dims.arr();
    let mut node = [0; 3];
    for a in 0..3 {
        node[a] = if n[a] == 1 {
            0
        } else if l[a].fract() != 0.0 {
            return None;
        } else if grid.boundaries.periodic_axis(a) {
            (l[a] as i64).rem_euclid(n[a] as i64) as usize
        } else if l[a] >= 0.0 && l[a] <= (n[a] - 1) as f64 {
            l[a] as usize
        } else {
            return None;
        };
    }
    Some(node)
}

/// The velocity summed over a stencil's nodes and weights, corner 0 first.
fn weighted_velocity<R: Real>(u: &[[R; 3]], st: &[(usize, f64); 8]) -> [f64; 3] {
    let mut v = [0.0; 3];
    for &(c, w) in st {
        for a in 0..3 {
            v[a] += w * u[c][a].to_f64();
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Boundaries, Dims};

    fn fields(dims: Dims, rng: &mut crate::test_rng::Rng) -> MacroFields<f32> {
        let cells = dims.cells();
        let mut u: Vec<[f32; 3]> = (0..cells).map(|_| std::array::from_fn(|_| (0.1 * rng.sym()) as f32)).collect();
        // Signed zeros, which the sum from 0.0 turns into +0.0.
        for c in (0..cells).step_by(7) {
            u[c] = [-0.0, 0.0, -0.0];
        }
        MacroFields { rho: (0..cells).map(|_| 1.0 + (0.01 * rng.sym()) as f32).collect(), u }
    }

    /// The velocity has the bits of the sample's at every node of a patch
    /// and of the coarse grid (ratio 2: the coarse nodes inside the patch
    /// are its odd nodes), at random points inside and outside the domain,
    /// on a periodic grid and a grid of one node across, and, with one
    /// velocity NaN (so no shortcut), everywhere again.
    #[test]
    fn the_velocity_has_the_bits_of_the_sample() {
        let mut rng = crate::test_rng::Rng(31);
        let coarse = GridSpec::new(Dims::new(12, 10, 9), 0.6, Boundaries::closed());
        let periodic = GridSpec::new(Dims::new(8, 7, 1), 0.6, Boundaries::periodic());
        let patch = GridSpec {
            origin: [2.5, 3.0, 2.0],
            spacing: 0.5,
            ..GridSpec::new(Dims::new(9, 7, 9), 0.6, Boundaries::closed())
        };
        for nan in [false, true] {
            let mut sets = vec![
                vec![(patch.clone(), fields(patch.dims, &mut rng)), (coarse.clone(), fields(coarse.dims, &mut rng))],
                vec![(periodic.clone(), fields(periodic.dims, &mut rng))],
            ];
            if nan {
                for set in &mut sets {
                    let last = set.len() - 1;
                    set[last].1.u[5][1] = f32::NAN;
                }
            }
            for set in sets {
                let specs: Vec<GridSpec> = set.iter().map(|(s, _)| s.clone()).collect();
                let sampler = FieldSampler::new(set);
                let mut points: Vec<[f64; 3]> = Vec::new();
                for spec in &specs {
                    let d = spec.dims;
                    points.extend((0..d.cells()).map(|c| {
                        let q = d.coords(c);
                        std::array::from_fn(|a| spec.origin[a] + spec.spacing * q[a] as f64)
                    }));
                }
                points.extend(
                    (0..3000)
                        .map(|_| std::array::from_fn(|a| [-3.0, -3.0, -3.0][a] + [18.0, 16.0, 15.0][a] * rng.unit())),
                );
                points.extend([[-2.0, 4.0, 3.0], [11.0, 9.0, 8.0], [12.0, 3.0, 3.0], [3.0, 25.0, 0.0]]);
                let mut differ = 0;
                for p in &points {
                    let (want, got) = (sampler.sample(*p).1, sampler.velocity(*p));
                    differ += usize::from((0..3).any(|a| got[a].to_bits() != want[a].to_bits()));
                }
                println!("NaN {nan}, {} grids: {} points, {differ} differ", specs.len(), points.len());
                assert_eq!(differ, 0);
                // The bound is the largest magnitude per axis, infinite
                // on the axis of the NaN.
                let mut want = [0.0f64; 3];
                for g in &sampler.grids {
                    for v in &g.fields.u {
                        for a in 0..3 {
                            want[a] = if v[a].is_nan() { f64::INFINITY } else { want[a].max(v[a].abs() as f64) };
                        }
                    }
                }
                let got = sampler.speed_bound();
                println!("speed bound {got:?}");
                assert_eq!(got, want);
                assert_eq!(got.iter().all(|s| s.is_finite()), !nan);
            }
        }
    }
}
