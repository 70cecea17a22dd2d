//! Density and velocity from the stored post-collision populations (twin of
//! `shaders/macroscopic.wgsl`). With Guo forcing the post-collision first
//! moment is `rho u + F/2`, so `u = (sum f* e - F/2) / rho`.

use rayon::prelude::*;

use super::CpuGrid;
use crate::backend::MacroFields;
use crate::lattice::Lattice;
use crate::real::Real;

/// Density deviation `rho - 1` and first moment of cell `c` from shifted SoA
/// populations `f`, planes `stride` cells apart.
#[inline(always)]
pub(crate) fn cell_moments<L: Lattice, R: Real>(f: &[R], stride: usize, c: usize) -> (R, [R; 3]) {
    let mut rho = R::zero();
    let mut j = [R::zero(); 3];
    for q in 0..L::Q {
        let v = f[q * stride + c];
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

/// Cells per block of [`run`]: the 19 plane slices of a block and its
/// sums stay in L1 (4 B x 256 x (19 + 4) = 23 KiB in f32).
const BLOCK: usize = 256;

/// Density and velocity of every cell. Blocks of [`BLOCK`] cells in
/// parallel; within a block the sums run plane by plane over contiguous
/// cells (vectorised), in the order of [`cell_moments`] for each cell, so
/// the result is that of a per-cell loop to the bit (a test holds it to
/// that). Solid cells get density 1 and their wall's velocity.
pub(crate) fn run<L: Lattice, R: Real>(grid: &CpuGrid<R>) -> MacroFields<R> {
    let (n, stride) = (grid.spec.dims.cells(), grid.stride());
    let f = &grid.f[grid.cur];
    let half = R::from_f64(0.5);
    let uniform = grid.spec.force.map(R::from_f64);
    let field = grid.force_field.as_deref();
    let mut rho = vec![R::zero(); n];
    let mut u = vec![[R::zero(); 3]; n];
    rho.par_chunks_mut(BLOCK).zip(u.par_chunks_mut(BLOCK)).enumerate().for_each(|(b, (rb, ub))| {
        let c0 = b * BLOCK;
        let len = rb.len();
        let mut j = [[R::zero(); BLOCK]; 3];
        for q in 0..L::Q {
            let plane = &f[q * stride + c0..q * stride + c0 + len];
            for (r, &v) in rb.iter_mut().zip(plane) {
                *r += v;
            }
            for a in 0..3 {
                let ja = &mut j[a][..len];
                match L::E[q][a] {
                    1 => ja.iter_mut().zip(plane).for_each(|(x, &v)| *x += v),
                    -1 => ja.iter_mut().zip(plane).for_each(|(x, &v)| *x -= v),
                    _ => {}
                }
            }
        }
        // u = (j - F/2) / rho lane by lane (the loops vectorise), then
        // interleaved; the solid cells after.
        let mut r = [R::zero(); BLOCK];
        for (r, &d) in r[..len].iter_mut().zip(rb.iter()) {
            *r = R::one() + d;
        }
        for a in 0..3 {
            let ja = &mut j[a][..len];
            match field {
                Some(ff) => {
                    let fa = &ff[a * n + c0..a * n + c0 + len];
                    for ((v, &f), &r) in ja.iter_mut().zip(fa).zip(&r[..len]) {
                        *v = (*v - half * (uniform[a] + f)) / r;
                    }
                }
                None => {
                    for (v, &r) in ja.iter_mut().zip(&r[..len]) {
                        *v = (*v - half * (uniform[a] + R::zero())) / r;
                    }
                }
            }
        }
        for k in 0..len {
            rb[k] = r[k];
            ub[k] = [j[0][k], j[1][k], j[2][k]];
        }
        for (k, &kind) in grid.geom.kind[c0..c0 + len].iter().enumerate() {
            if crate::grid::CellKind::from_u8(kind).is_solid() {
                rb[k] = R::one();
                ub[k] = grid.geom.solid_velocity(c0 + k).map(R::from_f64);
            }
        }
    });
    MacroFields { rho, u }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Backend;
    use crate::cpu::CpuBackend;
    use crate::geometry::{Geometry, Obstacle, Shape};
    use crate::grid::{Boundaries, Dims, GridSpec};
    use crate::lattice::D3Q19;
    use crate::test_rng::Rng;

    /// The blocked pass equals the per-cell loop it replaced, bit for bit,
    /// on random populations with a uniform force, a force field, solid
    /// cells and a last block shorter than [`BLOCK`].
    fn blocked_equals_per_cell<R: Real>() {
        let spec = GridSpec::new(Dims::new(23, 17, 5), 0.7, Boundaries::closed()).with_force([1e-5, -2e-5, 3e-6]);
        let obstacles = vec![Obstacle::fixed(Shape::Sphere { center: [11.0, 8.0, 2.0], radius: 3.0 })];
        let geom = Geometry::voxelise(&spec, &obstacles, 0.0);
        let be = CpuBackend::<D3Q19, R>::new();
        let mut g = be.create_grid(&spec, &geom).unwrap();
        let n = spec.dims.cells();
        assert!(!n.is_multiple_of(BLOCK));
        let mut rng = Rng(0x2545_f491_4f6c_dd1d);
        let mut next = || rng.unit();
        let pops: Vec<R> = (0..19 * n).map(|k| R::from_f64(D3Q19::W[k / n] * (1.0 + 0.2 * (next() - 0.5)))).collect();
        be.upload_populations(&mut g, &pops).unwrap();
        let field: Vec<R> = (0..3 * n).map(|_| R::from_f64(1e-4 * (next() - 0.5))).collect();
        // Without a force field (the uniform force only), then with one.
        let got = run::<D3Q19, R>(&g);
        let (f, half) = (&g.f[g.cur], R::from_f64(0.5));
        for c in (0..n).filter(|&c| !g.geom.kind_at(c).is_solid()) {
            let (rd, j) = cell_moments::<D3Q19, R>(f, g.stride(), c);
            let rho = R::one() + rd;
            for a in 0..3 {
                let want = (j[a] - half * (R::from_f64(spec.force[a]) + R::zero())) / rho;
                assert!(got.u[c][a].to_f64().to_bits() == want.to_f64().to_bits(), "u[{a}] at {c}, no field");
            }
        }
        be.set_force_field(&mut g, Some(&field)).unwrap();
        let got = run::<D3Q19, R>(&g);
        let (f, half) = (&g.f[g.cur], R::from_f64(0.5));
        let uniform = spec.force.map(R::from_f64);
        let mut solids = 0;
        for c in 0..n {
            let (want_rho, want_u) = if g.geom.kind_at(c).is_solid() {
                solids += 1;
                (R::one(), g.geom.solid_velocity(c).map(R::from_f64))
            } else {
                let (rd, j) = cell_moments::<D3Q19, R>(f, g.stride(), c);
                let rho = R::one() + rd;
                (rho, std::array::from_fn(|a| (j[a] - half * (uniform[a] + field[a * n + c])) / rho))
            };
            assert!(got.rho[c].to_f64().to_bits() == want_rho.to_f64().to_bits(), "rho at {c}");
            for a in 0..3 {
                assert!(got.u[c][a].to_f64().to_bits() == want_u[a].to_f64().to_bits(), "u[{a}] at {c}");
            }
        }
        println!("{n} cells ({solids} solid) in blocks of {BLOCK}: identical");
        assert!(solids > 0);
    }

    #[test]
    fn blocked_macroscopic_equals_the_per_cell_loop() {
        blocked_equals_per_cell::<f32>();
        blocked_equals_per_cell::<f64>();
    }
}
