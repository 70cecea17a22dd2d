//! The D3Q19 BGK, TRT and regularised fast path of [`super::stream_collide`]:
//! a row collided in one pass per chunk with the lattice folded into the
//! code, then its special cells (solid, inlet, outlet) set from the moments
//! of that pass. A row with a few cells that do not pull (bounce-back
//! links, patch-interface values) is read in place: a chunk's pulls are
//! loaded and those cells' values written over them before the collision
//! ([`own_reads`]), so a row through a body or with interface nodes at its
//! ends takes one pass like any other. A row with many (beside a wall, in
//! a patch face) comes gathered, its links and interface values already
//! written in.
//!
//! Each direction pairs with its opposite: the moments take the pair's sum
//! and difference, and the equilibrium and Guo's source split into a part
//! even in `e` (shared by the pair) and one odd in `e` (added to one,
//! subtracted from the other), so a pair costs about what one direction of
//! the generic kernel does. The chunk is 8 cells (one AVX2 register per
//! direction in f32, one cache line in f64) and covers the whole row, the two end cells reading their wrapped or
//! clamped source in place of the one outside the row. Chunks this narrow
//! need the grid's buffer layout ([`super::plane_stride`],
//! [`super::planes::Planes`]): without it a power-of-two grid runs slower
//! than with chunks of a whole line.
//!
//! TRT is the same pass: the pair's symmetric part relaxes with `omega+`
//! and its antisymmetric part with `omega-`, so only the kept part
//! (`f - omega+ s/2 -+ omega- d/2` for the pair sum `s` and difference `d`)
//! and the odd coefficients (`3 omega- w rho`, `(1 - omega-/2) 3 w e.F`)
//! change.
//!
//! Regularised BGK is the same pass too: `f` is not kept, the equilibrium
//! enters whole (`omega = 1` in its coefficients), and each pair adds
//! `(1 - omega) 4.5 w Q : Pi_neq`, even in `e`. `Pi_neq` comes from the pair
//! sums (`e e` is even, so `Pi = sum_p e_p e_p s_p`) less the equilibrium's
//! exact second moment `rho_dev c_s^2 I + rho u u` (shifted storage). With a
//! force the odd part of Guo's source and of the kept first-order term
//! `-(1 - omega) 1.5 w e.F` sum to `1.5 w e.F` for any `omega`.

use super::kernel::{Ctx, REG, RowTables, TRT, apply_special, wrap};
use crate::lattice::{D3Q19, Lattice};
use crate::real::Real;

/// Cells per chunk, f32 and f64: 8, one AVX2 register of f32 (and one
/// 64-byte line of f64) per direction. Not wider with AVX-512: LLVM keeps
/// to 256-bit vectors on most AVX-512 targets, and a chunk of two
/// registers per value spills them (16-cell f32 chunks ran at 65.6 MLUPS
/// on one core against 86.9 for 8, docs/performance.md, "Chunks of one
/// register"); with AVX2, four f64 cells per chunk were no faster (60-63
/// against 64 MLUPS at 128^3).
pub(super) const LANES: usize = 8;

/// [`direct_row`] for the row's reads and the step's force and operator.
/// Rows with cells that do not pull (`OWN`) take a separate instance, so
/// that a plain row's code is not touched by them.
pub(super) fn row<R: Real>(ctx: &Ctx<'_, R>, t: &RowTables<'_, R>, gathered: Option<&[R]>) {
    if gathered.is_none() && (!t.links.is_empty() || !t.ifc.is_empty()) {
        by_model::<R, true>(ctx, t, None);
    } else {
        by_model::<R, false>(ctx, t, gathered);
    }
}

/// [`direct_row`] for the step's force and operator.
fn by_model<R: Real, const OWN: bool>(ctx: &Ctx<'_, R>, t: &RowTables<'_, R>, g: Option<&[R]>) {
    use super::kernel::BGK;
    match (ctx.relax.force, ctx.relax.model) {
        (false, BGK) => direct_row::<R, LANES, false, BGK, OWN>(ctx, t, g),
        (true, BGK) => direct_row::<R, LANES, true, BGK, OWN>(ctx, t, g),
        (false, TRT) => direct_row::<R, LANES, false, TRT, OWN>(ctx, t, g),
        (true, TRT) => direct_row::<R, LANES, true, TRT, OWN>(ctx, t, g),
        (false, _) => direct_row::<R, LANES, false, REG, OWN>(ctx, t, g),
        (true, _) => direct_row::<R, LANES, true, REG, OWN>(ctx, t, g),
    }
}

/// Runs the row `t` of `ctx` (`nx >= V`), BGK, TRT or regularised BGK
/// (`MODEL`, [`super::kernel::BGK`] ..), with or without a force, then the
/// row's special operations (solid, inlet, outlet cells) on what it wrote.
/// The pre-collision values come from the source rows shifted by `e_x`, with
/// the row's bounce-back links and interface values written over them when
/// `OWN` ([`own_reads`]), or from `gathered` (`q * nx + x`, already shifted,
/// links and interface values written in) when given.
#[inline(never)]
pub(super) fn direct_row<R: Real, const V: usize, const FORCE: bool, const MODEL: u8, const OWN: bool>(
    ctx: &Ctx<'_, R>,
    t: &RowTables<'_, R>,
    gathered: Option<&[R]>,
) {
    let nx = ctx.nx;
    // The source row of each direction, exact length: f_q(x) = rows[q][x - e_x]
    // (or rows[q][x] gathered).
    let mut rows: [&[R]; 19] = [&[]; 19];
    for q in 0..19 {
        rows[q] = match gathered {
            Some(g) => &g[q * nx..(q + 1) * nx],
            None => &ctx.src[t.srow[q]..t.srow[q] + nx],
        };
    }
    // The two sources outside the row, wrapped (periodic) or clamped.
    let lo = wrap(-1, nx, ctx.per_x);
    let hi = wrap(nx as i64, nx, ctx.per_x);
    let k = match MODEL {
        TRT => Coeffs::trt(ctx.p.omega, ctx.relax.omega_minus),
        REG => Coeffs::regularized(ctx.p.omega),
        _ => Coeffs::new(ctx.p.omega),
    };
    let mut x0 = 0;
    loop {
        let x = x0.min(nx - V);
        let f: [[R; V]; 19] = if gathered.is_some() {
            std::array::from_fn(|q| *rows[q][x..].first_chunk::<V>().expect("inside the row"))
        } else {
            [
                run::<R, V, 0>(rows[0], x, lo, hi),
                run::<R, V, 1>(rows[1], x, lo, hi),
                run::<R, V, -1>(rows[2], x, lo, hi),
                run::<R, V, 0>(rows[3], x, lo, hi),
                run::<R, V, 0>(rows[4], x, lo, hi),
                run::<R, V, 0>(rows[5], x, lo, hi),
                run::<R, V, 0>(rows[6], x, lo, hi),
                run::<R, V, 1>(rows[7], x, lo, hi),
                run::<R, V, -1>(rows[8], x, lo, hi),
                run::<R, V, 1>(rows[9], x, lo, hi),
                run::<R, V, -1>(rows[10], x, lo, hi),
                run::<R, V, 1>(rows[11], x, lo, hi),
                run::<R, V, -1>(rows[12], x, lo, hi),
                run::<R, V, 1>(rows[13], x, lo, hi),
                run::<R, V, -1>(rows[14], x, lo, hi),
                run::<R, V, 0>(rows[15], x, lo, hi),
                run::<R, V, 0>(rows[16], x, lo, hi),
                run::<R, V, 0>(rows[17], x, lo, hi),
                run::<R, V, 0>(rows[18], x, lo, hi),
            ]
        };
        let f = if OWN {
            let mut f = f;
            own_reads(ctx, t, x, &mut f);
            f
        } else {
            f
        };
        let mut force = [[R::zero(); V]; 3];
        if FORCE {
            for a in 0..3 {
                for j in 0..V {
                    force[a][j] = ctx.p.force[a] + ctx.field.map_or(R::zero(), |ff| ff[a * ctx.n + t.base + x + j]);
                }
            }
        }
        let (rho, u) = collide::<R, V, FORCE, MODEL>(&f, &force, &k, |q, o| {
            // SAFETY: this thread owns the row; x + V <= nx.
            unsafe { ctx.out.run_mut(q * ctx.stride + t.base + x, V) }.copy_from_slice(o);
        });
        // The chunk's specials (sorted by x), after its collision (a cell the
        // overlapping last chunk recomputes gets its special op again).
        let lo_sp = t.specials.partition_point(|sp| (sp.x as usize) < x);
        let hi_sp = t.specials.partition_point(|sp| (sp.x as usize) < x + V);
        for sp in &t.specials[lo_sp..hi_sp] {
            let j = sp.x as usize - x;
            apply_special::<D3Q19, R>(ctx, sp, t.base + sp.x as usize, rho[j], [u[0][j], u[1][j], u[2][j]]);
        }
        if x + V == nx {
            break;
        }
        x0 += V;
    }
}

/// Writes, over the pulls `f` of the chunk from `x`, the values of its cells
/// that do not pull: a bounce-back link's (Ladd's moving-wall form, or the
/// interpolated wall's blend), then a patch-interface node's 19 values from
/// the face buffer, in the order the generic kernel's gathered paths write
/// them.
#[inline(never)]
fn own_reads<R: Real, const V: usize>(ctx: &Ctx<'_, R>, t: &RowTables<'_, R>, x: usize, f: &mut [[R; V]; 19]) {
    let lo = t.links.partition_point(|l| (l.x as usize) < x);
    for l in t.links[lo..].iter().take_while(|l| (l.x as usize) < x + V) {
        let (q, c) = (l.q as usize, l.x as usize);
        f[q][c - x] = l.bounce.value(ctx.src[D3Q19::OPP[q] * ctx.stride + t.base + c], ctx.src);
    }
    if let Some(i) = ctx.iface {
        let lo = t.ifc.partition_point(|e| (e.0 as usize) < x);
        for &(c, slot) in t.ifc[lo..].iter().take_while(|e| (e.0 as usize) < x + V) {
            for (q, fq) in f.iter_mut().enumerate() {
                fq[c as usize - x] = i.face[q * i.m + slot as usize];
            }
        }
    }
}

/// The `V` pre-collision values from `x` of a direction with `x` component
/// `EX`, read from its source row `r` (`f(x) = r[x - EX]`); `lo` and `hi` are
/// the sources of the cells whose `x - EX` falls outside the row.
#[inline(always)]
fn run<R: Real, const V: usize, const EX: i32>(r: &[R], x: usize, lo: usize, hi: usize) -> [R; V] {
    let nx = r.len();
    if EX == 1 && x == 0 {
        let mut o = [r[lo]; V];
        o[1..].copy_from_slice(&r[..V - 1]);
        o
    } else if EX == -1 && x + V == nx {
        let mut o = [r[hi]; V];
        o[..V - 1].copy_from_slice(&r[nx - V + 1..]);
        o
    } else {
        let start = (x as isize - EX as isize) as usize;
        *r[start..].first_chunk::<V>().expect("inside the row")
    }
}

/// Per-step constants of the BGK, TRT or regularised update, by weight
/// class (axis `w = 1/18`, edge `w = 1/36`, rest `w = 1/3`). For BGK the odd
/// coefficients equal the even ones.
pub(super) struct Coeffs<R> {
    /// `1 - omega`: what is kept of each population (BGK, and TRT's rest direction).
    keep: R,
    /// TRT: `omega+ / 2` and `omega- / 2`, the kept part's weights on the pair sum and difference.
    half: [R; 2],
    /// `3 omega- w` for rest, axis, edge (`omega- = omega` for BGK).
    ow3_odd: [R; 3],
    /// Guo's odd prefactor `1 - omega- / 2` times `w`.
    gw_odd: [R; 3],
    /// `omega w` for rest, axis, edge.
    ow: [R; 3],
    /// Guo's prefactor `1 - omega / 2` times `w` for rest, axis, edge.
    gw: [R; 3],
    /// `4.5 omega w` for rest, axis, edge.
    ow45: [R; 3],
    /// Regularised: `(1 - omega) 4.5 w` for rest, axis, edge, the weight of
    /// `Q : Pi_neq` (0 otherwise).
    neq: [R; 3],
}

impl<R: Real> Coeffs<R> {
    /// BGK with relaxation rate `omega`.
    pub(super) fn new(omega: R) -> Self {
        Self::trt(omega, omega)
    }
    /// TRT with `omega+ = omega` and `omega- = omega_minus` (BGK where they are equal).
    pub(super) fn trt(omega: R, omega_minus: R) -> Self {
        let c = R::from_f64;
        let w = [c(1.0 / 3.0), c(1.0 / 18.0), c(1.0 / 36.0)];
        let guo = R::one() - c(0.5) * omega;
        let guo_minus = R::one() - c(0.5) * omega_minus;
        let ow = w.map(|w| omega * w);
        let ow_minus = w.map(|w| omega_minus * w);
        Self {
            keep: R::one() - omega,
            half: [c(0.5) * omega, c(0.5) * omega_minus],
            ow3_odd: ow_minus.map(|v| c(3.0) * v),
            gw_odd: w.map(|w| guo_minus * w),
            ow,
            gw: w.map(|w| guo * w),
            ow45: ow.map(|v| c(4.5) * v),
            neq: [R::zero(); 3],
        }
    }
    /// Regularised BGK with relaxation rate `omega`: the equilibrium's
    /// coefficients at `omega = 1`, Guo's even prefactor at `omega`, the odd
    /// force coefficient `1.5 w` (`gw_odd = w / 2`), and the weight of the
    /// regularised non-equilibrium part.
    pub(super) fn regularized(omega: R) -> Self {
        let c = R::from_f64;
        let w = [c(1.0 / 3.0), c(1.0 / 18.0), c(1.0 / 36.0)];
        let guo = R::one() - c(0.5) * omega;
        Self {
            keep: R::zero(),
            half: [R::zero(); 2],
            ow3_odd: w.map(|w| c(3.0) * w),
            gw_odd: w.map(|w| c(0.5) * w),
            ow: w,
            gw: w.map(|w| guo * w),
            ow45: w.map(|w| c(4.5) * w),
            neq: w.map(|w| (R::one() - omega) * c(4.5) * w),
        }
    }
}

/// `[op(0), ..., op(V - 1)]`, as a loop the compiler vectorises.
#[inline(always)]
fn lane<R: Real, const V: usize>(op: impl Fn(usize) -> R) -> [R; V] {
    let mut o = [R::zero(); V];
    for j in 0..V {
        o[j] = op(j);
    }
    o
}

/// `e_p . v` for the pair `p` (its first direction, `2 p + 1`): 0 x, 1 y, 2 z,
/// 3 (1,1,0), 4 (1,-1,0), 5 (1,0,1), 6 (1,0,-1), 7 (0,1,1), 8 (0,1,-1).
#[inline(always)]
fn proj<R: Real, const P: usize>(v: [R; 3]) -> R {
    match P {
        0 => v[0],
        1 => v[1],
        2 => v[2],
        3 => v[0] + v[1],
        4 => v[0] - v[1],
        5 => v[0] + v[2],
        6 => v[0] - v[2],
        7 => v[1] + v[2],
        _ => v[1] - v[2],
    }
}

/// `Q_p : Pi_neq` for the pair `P` (`Q = e e - c_s^2 I`), from the
/// non-equilibrium stress `pi` (xx yy zz xy xz yz) and `t3 = tr / 3`.
#[inline(always)]
fn contract<R: Real, const P: usize>(pi: [R; 6], t3: R) -> R {
    let two = R::from_f64(2.0);
    let [xx, yy, zz, xy, xz, yz] = pi;
    (match P {
        0 => xx,
        1 => yy,
        2 => zz,
        3 => xx + yy + two * xy,
        4 => xx + yy - two * xy,
        5 => xx + zz + two * xz,
        6 => xx + zz - two * xz,
        7 => yy + zz + two * yz,
        _ => yy + zz - two * yz,
    }) - t3
}

/// Per-lane quantities every pair of one chunk uses.
struct Cell<R, const V: usize> {
    u: [[R; V]; 3],
    /// Even part of the equilibrium (and source) without `(e.u)^2`, per class (axis, edge).
    even: [[R; V]; 2],
    /// `omega w 3 rho`, per class: the odd part is `odd (e.u)`.
    odd: [[R; V]; 2],
    /// `omega w 4.5 rho`, per class.
    quad: [[R; V]; 2],
    /// Regularised: the non-equilibrium stress (xx yy zz xy xz yz) and a
    /// third of its trace; zero and unused otherwise.
    pi: [[R; V]; 6],
    t3: [R; V],
}

/// The pair `P` (directions `2 P + 1` and `2 P + 2`, class `C`) of a chunk.
#[inline(always)]
fn pair<R: Real, const V: usize, const FORCE: bool, const MODEL: u8, const P: usize, const C: usize>(
    f: &[[R; V]; 19],
    force: &[[R; V]; 3],
    k: &Coeffs<R>,
    cell: &Cell<R, V>,
    (sum, diff): (&[R; V], &[R; V]),
    store: &mut impl FnMut(usize, &[R; V]),
) {
    let (qa, qb) = (2 * P + 1, 2 * P + 2);
    let (g9, g3) = (R::from_f64(9.0) * k.gw[C + 1], R::from_f64(3.0) * k.gw_odd[C + 1]);
    let mut oa = [R::zero(); V];
    let mut ob = [R::zero(); V];
    for j in 0..V {
        let eu = proj::<R, P>([cell.u[0][j], cell.u[1][j], cell.u[2][j]]);
        let mut sym = cell.even[C][j] + cell.quad[C][j] * eu * eu;
        let mut asym = cell.odd[C][j] * eu;
        if FORCE {
            let ef = proj::<R, P>([force[0][j], force[1][j], force[2][j]]);
            sym += g9 * eu * ef;
            asym += g3 * ef;
        }
        if MODEL == TRT {
            // The pair's sum and difference, as the moments took them.
            let (ks, kd) = (k.half[0] * sum[j], k.half[1] * diff[j]);
            oa[j] = (f[qa][j] - ks - kd) + (sym + asym);
            ob[j] = (f[qb][j] - ks + kd) + (sym - asym);
        } else if MODEL == REG {
            let pi = [cell.pi[0][j], cell.pi[1][j], cell.pi[2][j], cell.pi[3][j], cell.pi[4][j], cell.pi[5][j]];
            let sym = sym + k.neq[C + 1] * contract::<R, P>(pi, cell.t3[j]);
            oa[j] = sym + asym;
            ob[j] = sym - asym;
        } else {
            oa[j] = k.keep * f[qa][j] + (sym + asym);
            ob[j] = k.keep * f[qb][j] + (sym - asym);
        }
    }
    store(qa, &oa);
    store(qb, &ob);
}

/// Moments and the BGK, TRT or regularised (+ Guo) update of `V` cells of
/// shifted populations `f`; hands each direction's post-collision values to
/// `store`.
///
/// With `A = rho_dev - 1.5 rho u.u`, the shifted equilibrium of direction
/// `e` is `w (A + 4.5 rho (e.u)^2) + w 3 rho (e.u)`: even part, odd part.
/// Guo's source `w [3 (e - u) + 9 (e.u) e] . F` splits the same way into
/// `w (9 (e.u)(e.F) - 3 u.F)` and `w 3 e.F`.
#[inline(always)]
pub(super) fn collide<R: Real, const V: usize, const FORCE: bool, const MODEL: u8>(
    f: &[[R; V]; 19],
    force: &[[R; V]; 3],
    k: &Coeffs<R>,
    mut store: impl FnMut(usize, &[R; V]),
) -> ([R; V], [[R; V]; 3]) {
    let c = R::from_f64;
    // Pair sums and differences, pair p = directions (2 p + 1, 2 p + 2).
    let mut s = [[R::zero(); V]; 9];
    let mut d = [[R::zero(); V]; 9];
    for p in 0..9 {
        for j in 0..V {
            s[p][j] = f[2 * p + 1][j] + f[2 * p + 2][j];
            d[p][j] = f[2 * p + 1][j] - f[2 * p + 2][j];
        }
    }
    let rho_dev: [R; V] = lane(|j| {
        f[0][j]
            + (((s[0][j] + s[1][j]) + (s[2][j] + s[3][j])) + ((s[4][j] + s[5][j]) + ((s[6][j] + s[7][j]) + s[8][j])))
    });
    let jx: [R; V] = lane(|j| (d[0][j] + d[3][j]) + (d[4][j] + (d[5][j] + d[6][j])));
    let jy: [R; V] = lane(|j| (d[1][j] + d[3][j]) - (d[4][j] - (d[7][j] + d[8][j])));
    let jz: [R; V] = lane(|j| (d[2][j] + d[5][j]) - (d[6][j] - (d[7][j] - d[8][j])));
    let half = c(0.5);
    let rho: [R; V] = lane(|j| R::one() + rho_dev[j]);
    let inv: [R; V] = lane(|j| R::one() / rho[j]);
    let u = if FORCE {
        [
            lane(|j| (jx[j] + half * force[0][j]) * inv[j]),
            lane(|j| (jy[j] + half * force[1][j]) * inv[j]),
            lane(|j| (jz[j] + half * force[2][j]) * inv[j]),
        ]
    } else {
        [lane(|j| jx[j] * inv[j]), lane(|j| jy[j] * inv[j]), lane(|j| jz[j] * inv[j])]
    };
    let usq: [R; V] = lane(|j| u[0][j] * u[0][j] + u[1][j] * u[1][j] + u[2][j] * u[2][j]);
    let a: [R; V] = lane(|j| rho_dev[j] - c(1.5) * rho[j] * usq[j]);
    let uf: [R; V] =
        lane(|j| if FORCE { u[0][j] * force[0][j] + u[1][j] * force[1][j] + u[2][j] * force[2][j] } else { R::zero() });
    // Even part without (e.u)^2 (the source's -3 w u.F included), odd and quadratic coefficients.
    let even = |w: usize| lane(|j| if FORCE { k.ow[w] * a[j] - c(3.0) * k.gw[w] * uf[j] } else { k.ow[w] * a[j] });
    // Regularised: Pi_neq = sum_p e_p e_p s_p - rho_dev c_s^2 I - rho u u.
    let mut pi = [[R::zero(); V]; 6];
    let mut t3 = [R::zero(); V];
    if MODEL == REG {
        let third = c(1.0 / 3.0);
        let iso: [R; V] = lane(|j| third * rho_dev[j]);
        pi = [
            lane(|j| ((s[0][j] + s[3][j]) + (s[4][j] + (s[5][j] + s[6][j]))) - (iso[j] + rho[j] * u[0][j] * u[0][j])),
            lane(|j| ((s[1][j] + s[3][j]) + (s[4][j] + (s[7][j] + s[8][j]))) - (iso[j] + rho[j] * u[1][j] * u[1][j])),
            lane(|j| ((s[2][j] + s[5][j]) + (s[6][j] + (s[7][j] + s[8][j]))) - (iso[j] + rho[j] * u[2][j] * u[2][j])),
            lane(|j| (s[3][j] - s[4][j]) - rho[j] * u[0][j] * u[1][j]),
            lane(|j| (s[5][j] - s[6][j]) - rho[j] * u[0][j] * u[2][j]),
            lane(|j| (s[7][j] - s[8][j]) - rho[j] * u[1][j] * u[2][j]),
        ];
        t3 = lane(|j| third * (pi[0][j] + pi[1][j] + pi[2][j]));
    }
    let e0 = even(0);
    if MODEL == REG {
        store(0, &lane(|j| e0[j] - k.neq[0] * t3[j]));
    } else {
        store(0, &lane(|j| k.keep * f[0][j] + e0[j]));
    }
    let cell = Cell {
        u,
        even: [even(1), even(2)],
        odd: [lane(|j| k.ow3_odd[1] * rho[j]), lane(|j| k.ow3_odd[2] * rho[j])],
        quad: [lane(|j| k.ow45[1] * rho[j]), lane(|j| k.ow45[2] * rho[j])],
        pi,
        t3,
    };
    let st = &mut store;
    pair::<R, V, FORCE, MODEL, 0, 0>(f, force, k, &cell, (&s[0], &d[0]), st);
    pair::<R, V, FORCE, MODEL, 1, 0>(f, force, k, &cell, (&s[1], &d[1]), st);
    pair::<R, V, FORCE, MODEL, 2, 0>(f, force, k, &cell, (&s[2], &d[2]), st);
    pair::<R, V, FORCE, MODEL, 3, 1>(f, force, k, &cell, (&s[3], &d[3]), st);
    pair::<R, V, FORCE, MODEL, 4, 1>(f, force, k, &cell, (&s[4], &d[4]), st);
    pair::<R, V, FORCE, MODEL, 5, 1>(f, force, k, &cell, (&s[5], &d[5]), st);
    pair::<R, V, FORCE, MODEL, 6, 1>(f, force, k, &cell, (&s[6], &d[6]), st);
    pair::<R, V, FORCE, MODEL, 7, 1>(f, force, k, &cell, (&s[7], &d[7]), st);
    pair::<R, V, FORCE, MODEL, 8, 1>(f, force, k, &cell, (&s[8], &d[8]), st);
    (rho_dev, cell.u)
}
