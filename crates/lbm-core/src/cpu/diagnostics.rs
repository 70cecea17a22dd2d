//! Whole-grid reductions (twin of `shaders/diagnostics.wgsl`): mass,
//! momentum, max |u|, min population, first non-finite cell. Partial results
//! per row are combined in row order, so the sums do not depend on the
//! number of threads.

use rayon::prelude::*;

use super::CpuGrid;
use super::macroscopic::cell_moments;
use crate::backend::Diagnostics;
use crate::lattice::Lattice;
use crate::real::Real;

pub(crate) fn run<L: Lattice, R: Real>(grid: &CpuGrid<R>) -> Diagnostics {
    let d = grid.spec.dims;
    let (n, stride) = (d.cells(), grid.stride());
    let f = &grid.f[grid.cur];
    let uniform = grid.spec.force;
    let field = grid.force_field.as_deref();
    let rows: Vec<Diagnostics> = (0..d.ny * d.nz)
        .into_par_iter()
        .map(|r| {
            let mut p = Diagnostics { min_population: f64::INFINITY, ..Default::default() };
            for x in 0..d.nx {
                let c = r * d.nx + x;
                if grid.geom.kind_at(c).is_solid() {
                    continue;
                }
                let (rd, j) = cell_moments::<L, R>(f, stride, c);
                let (rd, mut j) = (rd.to_f64(), j.map(R::to_f64));
                let rho = 1.0 + rd;
                for a in 0..3 {
                    j[a] -= 0.5 * (uniform[a] + field.map_or(0.0, |ff| ff[a * n + c].to_f64()));
                }
                let mut bad = !rho.is_finite();
                for q in 0..L::Q {
                    let v = f[q * stride + c].to_f64() + L::W[q];
                    bad |= !v.is_finite();
                    if v < p.min_population {
                        p.min_population = v;
                        p.min_population_cell = c;
                    }
                }
                if bad && p.first_non_finite.is_none() {
                    p.first_non_finite = Some(c);
                }
                // Mass is accumulated as deviations; the cell count is added at the end.
                p.mass += rd;
                for a in 0..3 {
                    p.momentum[a] += j[a];
                }
                let s = (j[0] * j[0] + j[1] * j[1] + j[2] * j[2]).sqrt() / rho;
                if s > p.max_speed || (s.is_nan() && !p.max_speed.is_nan()) {
                    p.max_speed = s;
                    p.max_speed_cell = c;
                }
                p.fluid_cells += 1;
            }
            p
        })
        .collect();
    let mut t = Diagnostics { min_population: f64::INFINITY, ..Default::default() };
    for p in rows {
        t.mass += p.mass;
        for a in 0..3 {
            t.momentum[a] += p.momentum[a];
        }
        if p.max_speed > t.max_speed || (p.max_speed.is_nan() && !t.max_speed.is_nan()) {
            t.max_speed = p.max_speed;
            t.max_speed_cell = p.max_speed_cell;
        }
        if p.min_population < t.min_population {
            t.min_population = p.min_population;
            t.min_population_cell = p.min_population_cell;
        }
        t.first_non_finite = t.first_non_finite.or(p.first_non_finite);
        t.fluid_cells += p.fluid_cells;
    }
    t.mass += t.fluid_cells as f64;
    t
}
