//! The rescaling of the non-equilibrium part between grids (eq. 4,
//! Filippova-Haenel in the Dupuis-Chopard form): its parameters for coarse
//! to fine and fine to coarse, and the CPU transform itself.

use super::{rescale_factor, tau_fine};
use crate::backend::feq;
use crate::lattice::{Lattice, MAX_Q};
use crate::real::Real;

/// Parameters of the Filippova-Haenel rescaling (eq. 4) from coarse to fine.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rescale {
    /// `tau_f / (n tau_c)`: the factor on the non-equilibrium part.
    pub factor: f64,
    /// Coarse uniform body force (lattice units of the coarse grid).
    pub force: [f64; 3],
    /// `(1 - factor) (tau_c - 1/2)`: with Guo forcing the pre-collision
    /// non-equilibrium part holds `(tau - 1/2) S_i(F)` besides the strain part
    /// (Chapman-Enskog), and that part is the same on both grids
    /// (`(tau_f - 1/2) F_f = (tau_c - 1/2) F_c`), so it must not be scaled.
    pub force_coef: f64,
    /// TRT: the antisymmetric part scales with its own relaxation time.
    pub trt: Option<TrtRescale>,
    /// Regularised BGK: the non-equilibrium part is projected on its
    /// second-order Hermite moments before scaling (Latt and Chopard 2006;
    /// the form Lagrava et al. 2012 use at grid interfaces).
    pub regularize: bool,
}

/// The TRT form of the rescaling: the Chapman-Enskog argument of Dupuis and
/// Chopard (2003) applied to each TRT eigenspace. The symmetric part of
/// `f - f^eq` is `-tau+ (strain) + (tau+ - 1/2) S+`, the antisymmetric part
/// `-tau- (gradients) + (tau- - 1/2) S-`; each gradient part scales by
/// `tau_f/(n tau_c)` of its own relaxation time (the magic parameter is the
/// same on both grids), each force part is rebuilt for the fine force.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrtRescale {
    /// `tau-_f / (n tau-_c)`.
    pub factor_minus: f64,
    /// `tau+_c - 1/2` and `tau-_c - 1/2`: the coarse force parts' weights.
    pub coarse_force: [f64; 2],
    /// `tau+_f - 1/2` and `tau-_f - 1/2`, divided by `n` (the fine force is `F/n`).
    pub fine_force: [f64; 2],
}

impl Rescale {
    /// Coarse to fine (BGK) for coarse `tau_c`, ratio `n` and coarse uniform force.
    pub fn new(tau_c: f64, n: usize, force: [f64; 3]) -> Self {
        let factor = rescale_factor(tau_c, n);
        Self { factor, force, force_coef: (1.0 - factor) * (tau_c - 0.5), trt: None, regularize: false }
    }
    /// Coarse to fine for the coarse grid's collision operator.
    pub fn for_collision(c: &crate::grid::Collision, tau_c: f64, n: usize, force: [f64; 3]) -> Self {
        Self::between(c, tau_c, tau_fine(tau_c, n), (n as f64, 1.0), force)
    }
    /// The weights of the TRT / regularised rescaling: the antisymmetric
    /// factor, and the weights of the force parts `S+`, `S-` on the coarse
    /// (removed) and fine (rebuilt) side. Without TRT both parts share
    /// `factor`, and both weights are `tau_c - 1/2` (`(tau_f - 1/2)/n = tau_c - 1/2`),
    /// recovered from `force_coef = (1 - factor)(tau_c - 1/2)` (`factor < 1` for `n >= 2`).
    pub fn general_weights(&self) -> (f64, [f64; 2], [f64; 2]) {
        match self.trt {
            Some(t) => (t.factor_minus, t.coarse_force, t.fine_force),
            None => {
                // factor = 1 (no change) leaves the force weight irrelevant.
                let d = 1.0 - self.factor;
                let a = if d.abs() > 1e-300 { self.force_coef / d } else { 0.0 };
                (self.factor, [a; 2], [a; 2])
            }
        }
    }

    /// Fine to coarse (the restriction of two-way coupling): the inverse of
    /// [`Rescale::for_collision`] for a patch of ratio `n` on a parent with
    /// `tau_c`, operator `c` and uniform force `force_c`. It acts on the
    /// fine grid's pre-collision populations, so its force is the fine one,
    /// `F_f = F_c / n` (the `F/2` in `u` and the Guo parts use it); the
    /// non-equilibrium factor is `n tau_c / tau_f`; the Guo part
    /// `(tau_f - 1/2) S_i(F_f) = (tau_c - 1/2) S_i(F_c)` is kept unscaled
    /// (docs/numerics.md, "Two-way coupling").
    pub fn fine_to_coarse(c: &crate::grid::Collision, tau_c: f64, n: usize, force_c: [f64; 3]) -> Self {
        let nf = n as f64;
        Self::between(c, tau_fine(tau_c, n), tau_c, (1.0, nf), force_c.map(|v| v / nf))
    }

    /// From a grid with `tau_s` and uniform force `force_s` (the grid whose
    /// populations are rescaled) to one with `tau_t`, the source's time step
    /// being `num / den` times the target's (`n / 1` coarse to fine, `1 / n`
    /// fine to coarse): the strain parts scale by `tau_t den / (num tau_s)`
    /// (each TRT eigenspace by its own relaxation time), the force parts
    /// `(tau_s - 1/2) S(F_s)` are taken out with the source's weights and put
    /// back with the target's, `(tau_t - 1/2) den / num`, in units of `S(F_s)`.
    fn between(c: &crate::grid::Collision, tau_s: f64, tau_t: f64, (num, den): (f64, f64), force_s: [f64; 3]) -> Self {
        use crate::grid::Collision;
        let factor = tau_t * den / (num * tau_s);
        let mut r =
            Self { factor, force: force_s, force_coef: (1.0 - factor) * (tau_s - 0.5), trt: None, regularize: false };
        match *c {
            Collision::Bgk => {}
            Collision::Regularized => r.regularize = true,
            Collision::Trt { .. } => {
                let minus = |tau: f64| 1.0 / c.omega_minus(1.0 / tau);
                let (ms, mt) = (minus(tau_s), minus(tau_t));
                r.trt = Some(TrtRescale {
                    factor_minus: mt * den / (num * ms),
                    coarse_force: [tau_s - 0.5, ms - 0.5],
                    fine_force: [(tau_t - 0.5) * den / num, (mt - 0.5) * den / num],
                });
            }
        }
        r
    }

    /// A bare factor, no force (tests, inverse transforms).
    pub fn factor(factor: f64) -> Self {
        Self { factor, force: [0.0; 3], force_coef: 0.0, trt: None, regularize: false }
    }
}

/// Filippova-Haenel rescaling (eq. 4) of `m` pre-collision nodes (SoA, `q * m + k`),
/// in place: `f = f^eq + (f - f^eq) factor + force_coef S_i(F, u)`, with
/// `f^eq` from the node's own `rho` and `u = (sum f e + F/2) / rho`, and Guo's
/// source `S_i = w_i [3 (e_i - u) + 9 (e_i . u) e_i] . F`. `shift` holds the
/// value to add to a stored population to get `f` (zeros for plain
/// populations, `w_q` for the CPU backend's shifted storage).
pub fn rescale<L: Lattice, R: Real>(face: &mut [R], m: usize, r: &Rescale, shift: &[R]) {
    if r.trt.is_some() || r.regularize {
        return rescale_general::<L, R>(face, m, r, shift);
    }
    let c = R::from_f64;
    let (factor, coef) = (c(r.factor), c(r.force_coef));
    let force = r.force.map(c);
    let has_force = r.force.iter().any(|&v| v != 0.0) && r.force_coef != 0.0;
    // Direction-outer, node-inner loops over the SoA rows, so they vectorise.
    let mut rho = vec![R::zero(); m];
    let mut u = [vec![R::zero(); m], vec![R::zero(); m], vec![R::zero(); m]];
    for q in 0..L::Q {
        let row = &face[q * m..(q + 1) * m];
        let e = L::E[q];
        for k in 0..m {
            let v = row[k] + shift[q];
            rho[k] += v;
            for a in 0..3 {
                u[a][k] += c(e[a] as f64) * v;
            }
        }
    }
    for k in 0..m {
        for a in 0..3 {
            u[a][k] = (u[a][k] + c(0.5) * force[a]) / rho[k];
        }
    }
    for q in 0..L::Q {
        let e = L::E[q].map(|x| c(x as f64));
        let (w, s) = (c(L::W[q]), shift[q]);
        let ef = e[0] * force[0] + e[1] * force[1] + e[2] * force[2];
        let row = &mut face[q * m..(q + 1) * m];
        for k in 0..m {
            let uk = [u[0][k], u[1][k], u[2][k]];
            let eu = e[0] * uk[0] + e[1] * uk[1] + e[2] * uk[2];
            let usq = uk[0] * uk[0] + uk[1] * uk[1] + uk[2] * uk[2];
            let fe = w * rho[k] * (R::one() + c(3.0) * eu + c(4.5) * eu * eu - c(1.5) * usq) - s;
            let v = &mut row[k];
            *v = fe + (*v - fe) * factor;
            if has_force {
                let uf = uk[0] * force[0] + uk[1] * force[1] + uk[2] * force[2];
                *v += coef * w * (c(3.0) * (ef - uf) + c(9.0) * eu * ef);
            }
        }
    }
}

/// Nodes per block of [`rescale_general`]: each per-node value is an array
/// over the block's nodes, so the loops over them vectorise.
const LANES: usize = 8;

/// TRT and regularised rescaling (see [`TrtRescale`] and
/// [`Rescale::regularize`]); the force parts are split off first and rebuilt
/// for the fine grid. [`LANES`] nodes at a time, each node's arithmetic
/// the per-node form's, operation for operation (the sums folded from the
/// same start as `Iterator::sum`, in the same order), so the result has
/// its bits (`lanes_have_the_per_node_bits`).
fn rescale_general<L: Lattice, R: Real>(face: &mut [R], m: usize, r: &Rescale, shift: &[R]) {
    let q_n = L::Q;
    let force = r.force;
    let (fm, cf, ff) = r.general_weights();
    // The start `Iterator::sum` folds from (so each sum below is its sum).
    let z: f64 = std::iter::empty::<f64>().sum();
    // `e_q . F` per direction, as the per-node form sums it.
    let ef: [f64; MAX_Q] = std::array::from_fn(|q| {
        if q >= q_n {
            return 0.0;
        }
        let e = L::E[q].map(|v| v as f64);
        (0..3).map(|a| e[a] * force[a]).sum()
    });
    type Lanes = [[f64; LANES]; MAX_Q];
    let mut f: Lanes = [[0.0; LANES]; MAX_Q];
    let mut fe: Lanes = [[0.0; LANES]; MAX_Q];
    let mut src: Lanes = [[0.0; LANES]; MAX_Q];
    let mut sp: Lanes = [[0.0; LANES]; MAX_Q];
    let mut sm: Lanes = [[0.0; LANES]; MAX_Q];
    let mut neq: Lanes = [[0.0; LANES]; MAX_Q];
    for k0 in (0..m).step_by(LANES) {
        let len = LANES.min(m - k0);
        // Lanes past the end repeat the block's first node (and are dropped).
        for q in 0..q_n {
            for l in 0..LANES {
                let k = k0 + if l < len { l } else { 0 };
                f[q][l] = (face[q * m + k] + shift[q]).to_f64();
            }
        }
        let mut rho = [z; LANES];
        for q in 0..q_n {
            for l in 0..LANES {
                rho[l] += f[q][l];
            }
        }
        let mut u = [[z; LANES]; 3];
        for a in 0..3 {
            for q in 0..q_n {
                add_unit(&mut u[a], L::E[q][a], &f[q]);
            }
            for l in 0..LANES {
                u[a][l] = (u[a][l] + 0.5 * force[a]) / rho[l];
            }
        }
        // f^eq and Guo's source per direction; the source's symmetric and
        // antisymmetric parts, and the non-equilibrium part without them
        // (coarse weights).
        for q in 0..q_n {
            let e = L::E[q].map(|v| v as f64);
            for l in 0..LANES {
                let ul = [u[0][l], u[1][l], u[2][l]];
                fe[q][l] = feq::<L, f64>(q, rho[l], ul);
                let eu = z + e[0] * ul[0] + e[1] * ul[1] + e[2] * ul[2];
                let uf = z + ul[0] * force[0] + ul[1] * force[1] + ul[2] * force[2];
                src[q][l] = L::W[q] * (3.0 * (ef[q] - uf) + 9.0 * eu * ef[q]);
            }
        }
        for q in 0..q_n {
            let o = L::OPP[q];
            for l in 0..LANES {
                sp[q][l] = 0.5 * (src[q][l] + src[o][l]);
                sm[q][l] = 0.5 * (src[q][l] - src[o][l]);
                neq[q][l] = f[q][l] - fe[q][l] - cf[0] * sp[q][l] - cf[1] * sm[q][l];
            }
        }
        if r.regularize {
            // Project on w_q [e_q . m / c_s^2 + Q_q : Pi / (2 c_s^4)], the first- and
            // second-order Hermite parts (m = sum e neq, Pi = sum e e neq).
            // The weights e_a, e_a e_b and (off the diagonal) Q_ab are 0 or
            // +-1: their products are added or subtracted, their zeros skipped.
            // Pi is symmetric term for term (e_a e_b = e_b e_a), so its lower
            // half is a copy.
            let mut pi = [[[0.0f64; LANES]; 3]; 3];
            let mut mom = [[0.0f64; LANES]; 3];
            for q in 0..q_n {
                let e = L::E[q];
                for a in 0..3 {
                    add_unit(&mut mom[a], e[a], &neq[q]);
                    for b in a..3 {
                        add_unit(&mut pi[a][b], e[a] * e[b], &neq[q]);
                    }
                }
            }
            for a in 0..3 {
                for b in 0..a {
                    pi[a][b] = pi[b][a];
                }
            }
            for q in 0..q_n {
                let e = L::E[q];
                let mut em = [z; LANES];
                for a in 0..3 {
                    add_unit(&mut em, e[a], &mom[a]);
                }
                let mut c = [0.0f64; LANES];
                for a in 0..3 {
                    for b in 0..3 {
                        if a == b {
                            let qab = (e[a] * e[b]) as f64 - L::CS2;
                            for l in 0..LANES {
                                c[l] += qab * pi[a][b][l];
                            }
                        } else {
                            add_unit(&mut c, e[a] * e[b], &pi[a][b]);
                        }
                    }
                }
                for l in 0..LANES {
                    neq[q][l] = L::W[q] * (em[l] / L::CS2 + c[l] / (2.0 * L::CS2 * L::CS2));
                }
            }
        }
        for q in 0..q_n {
            let o = L::OPP[q];
            for l in 0..len {
                let (np, nm) = (0.5 * (neq[q][l] + neq[o][l]), 0.5 * (neq[q][l] - neq[o][l]));
                let v = fe[q][l] + r.factor * np + fm * nm + ff[0] * sp[q][l] + ff[1] * sm[q][l];
                face[q * m + k0 + l] = R::from_f64(v) - shift[q];
            }
        }
    }
}

/// `acc += w x` lane by lane for a weight `w` of -1, 0 or 1: `x` added or
/// subtracted (the product's exact value), nothing for 0. Skipping the zero
/// products keeps the sum's bits wherever the sum has a nonzero term or
/// starts at `+0` (only an all-zero sum folded from `-0` could differ in
/// the sign of zero).
#[inline(always)]
fn add_unit(acc: &mut [f64; LANES], w: i32, x: &[f64; LANES]) {
    match w {
        1 => (0..LANES).for_each(|l| acc[l] += x[l]),
        -1 => (0..LANES).for_each(|l| acc[l] -= x[l]),
        0 => {}
        _ => (0..LANES).for_each(|l| acc[l] += w as f64 * x[l]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Collision;
    use crate::lattice::{D2Q9, D3Q19};

    /// The node-by-node form [`rescale_general`] replaced, kept to hold it
    /// to its bits.
    fn per_node<L: Lattice, R: Real>(face: &mut [R], m: usize, r: &Rescale, shift: &[R]) {
        let q_n = L::Q;
        let force = r.force;
        let (fm, cf, ff) = r.general_weights();
        let mut f = [0.0f64; MAX_Q];
        let mut fe = [0.0f64; MAX_Q];
        let mut src = [0.0f64; MAX_Q];
        let mut neq = [0.0f64; MAX_Q];
        let mut s_plus = [0.0f64; MAX_Q];
        let mut s_minus = [0.0f64; MAX_Q];
        for k in 0..m {
            for q in 0..q_n {
                f[q] = (face[q * m + k] + shift[q]).to_f64();
            }
            let rho: f64 = f[..q_n].iter().sum();
            let u: [f64; 3] = std::array::from_fn(|a| {
                ((0..q_n).map(|q| L::E[q][a] as f64 * f[q]).sum::<f64>() + 0.5 * force[a]) / rho
            });
            for q in 0..q_n {
                fe[q] = feq::<L, f64>(q, rho, u);
                let e = L::E[q].map(|v| v as f64);
                let eu: f64 = (0..3).map(|a| e[a] * u[a]).sum();
                let ef: f64 = (0..3).map(|a| e[a] * force[a]).sum();
                let uf: f64 = (0..3).map(|a| u[a] * force[a]).sum();
                src[q] = L::W[q] * (3.0 * (ef - uf) + 9.0 * eu * ef);
            }
            for q in 0..q_n {
                let o = L::OPP[q];
                s_plus[q] = 0.5 * (src[q] + src[o]);
                s_minus[q] = 0.5 * (src[q] - src[o]);
                neq[q] = f[q] - fe[q] - cf[0] * s_plus[q] - cf[1] * s_minus[q];
            }
            if r.regularize {
                let mut pi = [[0.0f64; 3]; 3];
                let mut mom = [0.0f64; 3];
                for q in 0..q_n {
                    for a in 0..3 {
                        mom[a] += L::E[q][a] as f64 * neq[q];
                        for b in 0..3 {
                            pi[a][b] += (L::E[q][a] * L::E[q][b]) as f64 * neq[q];
                        }
                    }
                }
                for q in 0..q_n {
                    let em: f64 = (0..3).map(|a| L::E[q][a] as f64 * mom[a]).sum();
                    let mut c = 0.0;
                    for a in 0..3 {
                        for b in 0..3 {
                            let qab = (L::E[q][a] * L::E[q][b]) as f64 - if a == b { L::CS2 } else { 0.0 };
                            c += qab * pi[a][b];
                        }
                    }
                    neq[q] = L::W[q] * (em / L::CS2 + c / (2.0 * L::CS2 * L::CS2));
                }
            }
            for q in 0..q_n {
                let o = L::OPP[q];
                let (np, nm) = (0.5 * (neq[q] + neq[o]), 0.5 * (neq[q] - neq[o]));
                let v = fe[q] + r.factor * np + fm * nm + ff[0] * s_plus[q] + ff[1] * s_minus[q];
                face[q * m + k] = R::from_f64(v) - shift[q];
            }
        }
    }

    fn same_bits<L: Lattice, R: Real>(seed: u64) -> usize {
        let mut rng = crate::test_rng::Rng(seed);
        let mut cases = 0;
        let trt = Collision::Trt { magic: 3.0 / 16.0 };
        for (c, force) in [
            (Collision::Regularized, [0.0; 3]),
            (Collision::Regularized, [1e-5, -2e-5, 3e-6]),
            (trt, [0.0; 3]),
            (trt, [-4e-6, 1e-5, 2e-5]),
        ] {
            for (r, shifted) in [
                (Rescale::for_collision(&c, 0.52, 2, force), true),
                (Rescale::fine_to_coarse(&c, 0.503, 4, force), false),
            ] {
                // Block ends inside and at a lane boundary.
                for m in [1, 7, 8, 29] {
                    let shift = crate::refine::shift_of::<L, R>(shifted);
                    let face: Vec<R> = (0..L::Q * m)
                        .map(|i| {
                            let q = i / m;
                            let w = L::W[q] * (1.0 + 0.1 * rng.sym());
                            R::from_f64(if shifted { w - L::W[q] } else { w })
                        })
                        .collect();
                    let (mut got, mut want) = (face.clone(), face);
                    rescale_general::<L, R>(&mut got, m, &r, &shift);
                    per_node::<L, R>(&mut want, m, &r, &shift);
                    for (i, (a, b)) in got.iter().zip(&want).enumerate() {
                        assert_eq!(
                            a.to_f64().to_bits(),
                            b.to_f64().to_bits(),
                            "{} {}: {c:?}, m {m}, entry {i}: {a} vs {b}",
                            L::NAME,
                            R::NAME
                        );
                    }
                    assert!(got.iter().all(|v| v.is_finite()));
                    cases += 1;
                }
            }
        }
        cases
    }

    /// The lane form of the TRT and regularised rescaling gives the
    /// per-node form's bits, with and without a force, coarse to fine and
    /// fine to coarse, on stored (shifted) and plain populations, for block
    /// lengths that end inside a lane block and on its boundary.
    #[test]
    fn lanes_have_the_per_node_bits() {
        let n = same_bits::<D3Q19, f32>(1) + same_bits::<D3Q19, f64>(2) + same_bits::<D2Q9, f32>(3);
        println!("{n} cases, bit for bit");
        assert_eq!(n, 3 * 4 * 2 * 4);
    }
}
