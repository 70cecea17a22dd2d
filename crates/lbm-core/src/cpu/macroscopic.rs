//! Density and velocity from the stored post-collision populations (twin of
//! `shaders/macroscopic.wgsl`). With Guo forcing the post-collision first
//! moment is `rho u + F/2`, so `u = (sum f* e - F/2) / rho`.

use rayon::prelude::*;

use super::CpuGrid;
use crate::backend::MacroFields;
use crate::lattice::Lattice;
use crate::real::Real;

/// Density deviation `rho - 1` and first moment of cell `c` from shifted SoA populations `f` of `n` cells.
#[inline(always)]
pub(crate) fn cell_moments<L: Lattice, R: Real>(f: &[R], n: usize, c: usize) -> (R, [R; 3]) {
    let mut rho = R::zero();
    let mut j = [R::zero(); 3];
    for q in 0..L::Q {
        let v = f[q * n + c];
        rho += v;
        for a in 0..3 {
            match L::E[q][a] {
                1 => j[a] += v,
                -1 => j[a] -= v,
                _ => {}
            }
        }
    }
    (rho, j)
}

pub(crate) fn run<L: Lattice, R: Real>(grid: &CpuGrid<R>) -> MacroFields<R> {
    let n = grid.spec.dims.cells();
    let f = &grid.f[grid.cur];
    let half = R::from_f64(0.5);
    let uniform = grid.spec.force.map(R::from_f64);
    let field = grid.force_field.as_deref();
    let (rho, u): (Vec<R>, Vec<[R; 3]>) = (0..n)
        .into_par_iter()
        .map(|c| {
            if grid.geom.kind_at(c).is_solid() {
                return (R::one(), grid.geom.solid_velocity(c).map(R::from_f64));
            }
            let (rd, j) = cell_moments::<L, R>(f, n, c);
            let rho = R::one() + rd;
            let mut u = [R::zero(); 3];
            for a in 0..3 {
                let fa = uniform[a] + field.map_or(R::zero(), |ff| ff[a * n + c]);
                u[a] = (j[a] - half * fa) / rho;
            }
            (rho, u)
        })
        .unzip();
    MacroFields { rho, u }
}
