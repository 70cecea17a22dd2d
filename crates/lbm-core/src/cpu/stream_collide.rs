//! Fused pull stream-collide with Guo forcing (twin of `shaders/stream_collide.wgsl`).
//!
//! Row by row (x fastest): the 19 source rows are gathered into a scratch
//! block (periodic wrap and zero-gradient clamp at the ends), bounce-back
//! links overwrite their entries, patch interface nodes take their
//! pre-collision values from the face buffer, then moments and the BGK
//! update run with x innermost so they vectorise. Rows are independent, so
//! the result does not depend on the number of threads.

use rayon::prelude::*;

use super::CpuGrid;
use super::boundaries::SpecialOp;
use crate::backend::{StepParams, feq_shifted};
use crate::lattice::Lattice;
use crate::real::Real;

/// Interface nodes of a patch, by row: node `(x, row)` reads its
/// pre-collision populations from `face[q * m + slot]`.
pub(crate) struct InterfaceIn<'a, R> {
    /// Per-row offsets into `entries` (`rows + 1`).
    pub row_start: &'a [u32],
    /// `(x, slot)` per interface node, sorted by row.
    pub entries: &'a [(u32, u32)],
    /// Packed face buffer, SoA over the `m` interface nodes.
    pub face: &'a [R],
    /// Number of interface nodes.
    pub m: usize,
}

#[derive(Clone, Copy)]
struct OutPtr<R>(*mut R);
// SAFETY: every row writes a disjoint set of indices of the output buffer.
unsafe impl<R> Send for OutPtr<R> {}
unsafe impl<R> Sync for OutPtr<R> {}
impl<R> OutPtr<R> {
    #[inline(always)]
    fn at(&self, i: usize) -> *mut R {
        // SAFETY: callers stay inside the buffer; see `run`.
        unsafe { self.0.add(i) }
    }
}

struct Scratch<R> {
    f: Vec<R>,
    rho: Vec<R>,
    u: [Vec<R>; 3],
    force: [Vec<R>; 3],
}

/// One step: reads `f[cur]`, writes `f[1 - cur]`, then flips `cur`.
pub(crate) fn run<L: Lattice, R: Real>(grid: &mut CpuGrid<R>, p: &StepParams<R>, iface: Option<&InterfaceIn<'_, R>>) {
    let d = grid.spec.dims;
    let (nx, ny, nz) = (d.nx, d.ny, d.nz);
    let n = d.cells();
    let (a, b) = grid.f.split_at_mut(1);
    let (src, dst) = if grid.cur == 0 { (&a[0][..], &mut b[0][..]) } else { (&b[0][..], &mut a[0][..]) };
    let out = OutPtr(dst.as_mut_ptr());
    let faces = grid.spec.boundaries.faces;
    let per = [0, 1, 2].map(|ax| matches!(faces[2 * ax], crate::grid::FaceBc::Periodic));
    let bc = &grid.bc;
    let field = grid.force_field.as_deref();
    let has_force = field.is_some() || p.force.iter().any(|&v| v != R::zero());
    let new_scratch = || Scratch {
        f: vec![R::zero(); L::Q * nx],
        rho: vec![R::zero(); nx],
        u: std::array::from_fn(|_| vec![R::zero(); nx]),
        force: std::array::from_fn(|_| vec![R::zero(); nx]),
    };
    (0..ny * nz).into_par_iter().with_min_len(2).for_each_init(new_scratch, |s, row| {
        let (y, z) = (row % ny, row / ny);
        let base = row * nx;
        // 1. gather: f_q(x) = f*_q(x - e_q)
        for q in 0..L::Q {
            let e = L::E[q];
            let sy = wrap(y as i64 - e[1] as i64, ny, per[1]);
            let sz = wrap(z as i64 - e[2] as i64, nz, per[2]);
            let srow = &src[q * n + (sy + ny * sz) * nx..][..nx];
            let t = &mut s.f[q * nx..(q + 1) * nx];
            match e[0] {
                0 => t.copy_from_slice(srow),
                1 => {
                    t[1..].copy_from_slice(&srow[..nx - 1]);
                    t[0] = srow[wrap(-1, nx, per[0])];
                }
                _ => {
                    t[..nx - 1].copy_from_slice(&srow[1..]);
                    t[nx - 1] = srow[wrap(nx as i64, nx, per[0])];
                }
            }
        }
        // 2. bounce-back links (eq. of Ladd for moving walls)
        for l in &bc.links[bc.row_links[row] as usize..bc.row_links[row + 1] as usize] {
            let (q, x) = (l.q as usize, l.x as usize);
            s.f[q * nx + x] = src[L::OPP[q] * n + base + x] + l.add;
        }
        // 3. patch interface nodes: pre-collision values from the coarse grid
        if let Some(i) = iface {
            for &(x, slot) in &i.entries[i.row_start[row] as usize..i.row_start[row + 1] as usize] {
                for q in 0..L::Q {
                    s.f[q * nx + x as usize] = i.face[q * i.m + slot as usize];
                }
            }
        }
        // 4. moments (`rho` holds rho - 1: populations are stored shifted)
        let Scratch { f, rho, u, force } = s;
        rho.copy_from_slice(&f[..nx]);
        for c in u.iter_mut() {
            c.fill(R::zero());
        }
        for q in 1..L::Q {
            let t = &f[q * nx..(q + 1) * nx];
            for x in 0..nx {
                rho[x] += t[x];
            }
            for ax in 0..L::D {
                let c = &mut u[ax];
                match L::E[q][ax] {
                    1 => (0..nx).for_each(|x| c[x] += t[x]),
                    -1 => (0..nx).for_each(|x| c[x] -= t[x]),
                    _ => {}
                }
            }
        }
        let half = R::from_f64(0.5);
        if has_force {
            for ax in 0..3 {
                match field {
                    Some(ff) => {
                        let fr = &ff[ax * n + base..][..nx];
                        (0..nx).for_each(|x| force[ax][x] = fr[x] + p.force[ax]);
                    }
                    None => force[ax].fill(p.force[ax]),
                }
            }
            for ax in 0..3 {
                (0..nx).for_each(|x| u[ax][x] = (u[ax][x] + half * force[ax][x]) / (R::one() + rho[x]));
            }
        } else {
            for ax in 0..L::D {
                (0..nx).for_each(|x| u[ax][x] = u[ax][x] / (R::one() + rho[x]));
            }
        }
        // 5. BGK collision with Guo's forcing, written to the output rows
        let c = R::from_f64;
        let om = p.omega;
        let one_m_half_om = R::one() - half * om;
        for q in 0..L::Q {
            let e = L::E[q];
            let (ex, ey, ez) = (c(e[0] as f64), c(e[1] as f64), c(e[2] as f64));
            let w = c(L::W[q]);
            let t = &f[q * nx..(q + 1) * nx];
            // SAFETY: row `row` owns indices q*n + base .. + nx of the output.
            let o = unsafe { std::slice::from_raw_parts_mut(out.at(q * n + base), nx) };
            for x in 0..nx {
                let (ux, uy, uz) = (u[0][x], u[1][x], u[2][x]);
                let eu = ex * ux + ey * uy + ez * uz;
                let usq = ux * ux + uy * uy + uz * uz;
                let rd = rho[x];
                let fe = w * (rd + (R::one() + rd) * (c(3.0) * eu + c(4.5) * eu * eu - c(1.5) * usq));
                o[x] = t[x] + om * (fe - t[x]);
            }
            if has_force {
                for x in 0..nx {
                    let (ux, uy, uz) = (u[0][x], u[1][x], u[2][x]);
                    let (fx, fy, fz) = (force[0][x], force[1][x], force[2][x]);
                    let eu = ex * ux + ey * uy + ez * uz;
                    let ef = ex * fx + ey * fy + ez * fz;
                    let uf = ux * fx + uy * fy + uz * fz;
                    // Guo: w [3 (e - u) + 9 (e.u) e] . F, times (1 - omega/2)
                    o[x] += one_m_half_om * w * (c(3.0) * (ef - uf) + c(9.0) * eu * ef);
                }
            }
        }
        // 6. special cells
        for sp in &bc.specials[bc.row_specials[row] as usize..bc.row_specials[row + 1] as usize] {
            let x = sp.x as usize;
            let ux = [u[0][x], u[1][x], u[2][x]];
            for q in 0..L::Q {
                // SAFETY: as above, inside this row.
                let o = unsafe { &mut *out.at(q * n + base + x) };
                *o = match sp.op {
                    SpecialOp::Solid => R::zero(),
                    SpecialOp::Inlet(uin) => feq_shifted::<L, R>(q, rho[x], uin),
                    SpecialOp::Pressure(r0) => {
                        *o - feq_shifted::<L, R>(q, rho[x], ux) + feq_shifted::<L, R>(q, r0 - R::one(), ux)
                    }
                };
            }
        }
    });
    grid.cur = 1 - grid.cur;
}

#[inline(always)]
fn wrap(v: i64, n: usize, periodic: bool) -> usize {
    if periodic { v.rem_euclid(n as i64) as usize } else { v.clamp(0, n as i64 - 1) as usize }
}
