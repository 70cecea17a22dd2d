//! Fused pull stream-collide with Guo forcing (twin of `shaders/stream_collide.wgsl`).
//!
//! Row by row (x fastest). A plain row reads its 19 shifted source rows in
//! place and runs moments and the BGK update with x innermost, so the loops
//! vectorise; the two end cells (periodic wrap or zero-gradient clamp) and
//! the few cells with bounce-back links, patch-interface values or special
//! operations are then redone one by one from a small gathered block. A row
//! with many such cells (a wall plane, a patch face) is gathered whole
//! instead. Rows are independent, so the result does not depend on the
//! number of threads. D3Q19 rows of at least 10 cells (one fast-path chunk,
//! and not the short rows gathered lane by lane; BGK, TRT and regularised
//! BGK) run the hand-specialised kernel of [`super::d3q19`]
//! instead, in one pass: ends, links, interface values and specials
//! included, in place or, for a row with many such cells, gathered whole.

use rayon::prelude::*;

use super::CpuGrid;
use super::d3q19;
use super::kernel::{BGK, Ctx, InterfaceIn, OutPtr, REG, Relax, RowTables, TRT, apply_special, wrap};
use crate::backend::StepParams;
use crate::lattice::{Lattice, MAX_Q};
use crate::real::Real;

/// Runs `$body` once per direction with `$q` a compile-time constant, so that
/// lattice tables indexed by it fold into the code (no loop over a runtime
/// table). Directions past `L::Q` compile to nothing.
macro_rules! unroll_q {
    ($l:ty, $q:ident, $body:block) => {
        unroll_q!(@each $l, $q, $body, 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18)
    };
    (@each $l:ty, $q:ident, $body:block, $($i:literal)*) => {
        $( if $i < <$l as Lattice>::Q {
            #[allow(non_upper_case_globals)]
            const $q: usize = $i;
            $body
        } )*
    };
}

/// Cells per chunk: the kernel works on fixed-width lanes so every loop
/// has a compile-time trip count and vectorises without scalar tails.
const W: usize = 8;

/// One step: reads `f[cur]`, writes `f[1 - cur]`, then flips `cur`. With
/// `fast_paths` off every row runs the generic kernel.
pub(crate) fn run<L: Lattice, R: Real>(
    grid: &mut CpuGrid<R>,
    p: &StepParams<R>,
    iface: Option<&InterfaceIn<'_, R>>,
    fast_paths: bool,
) {
    grid.changed();
    let d = grid.spec.dims;
    let (nx, ny, nz) = (d.nx, d.ny, d.nz);
    let (n, stride) = (d.cells(), grid.stride());
    let (a, b) = grid.f.split_at_mut(1);
    let (src, dst) = if grid.cur == 0 { (&a[0][..], &mut b[0][..]) } else { (&b[0][..], &mut a[0][..]) };
    let faces = grid.spec.boundaries.faces;
    let per = [0, 1, 2].map(|ax| matches!(faces[2 * ax], crate::grid::FaceBc::Periodic));
    let bc = &grid.bc;
    let field = grid.force_field.as_deref();
    let ctx = Ctx {
        n,
        stride,
        nx,
        src,
        out: OutPtr(dst.as_mut_ptr()),
        field,
        relax: Relax::new(&grid.spec.collision, p, field.is_some()),
        p,
        per_x: per[0],
        iface,
    };
    // D3Q19 rows of at least one chunk take the specialised kernel (BGK, TRT
    // and regularised).
    let fast = fast_paths
        && std::any::TypeId::of::<L>() == std::any::TypeId::of::<crate::lattice::D3Q19>()
        && nx >= d3q19::LANES;
    let scratch = || (Vec::<u32>::new(), vec![R::zero(); L::Q * nx]);
    (0..ny * nz).into_par_iter().with_min_len(2).for_each_init(scratch, |(rest, rows), row| {
        let (y, z) = (row % ny, row / ny);
        // Start of the source row of each direction: f_q(x) = f*_q(x - e_q).
        let mut srow = [0usize; MAX_Q];
        for q in 0..L::Q {
            let e = L::E[q];
            let sy = wrap(y as i64 - e[1] as i64, ny, per[1]);
            let sz = wrap(z as i64 - e[2] as i64, nz, per[2]);
            srow[q] = q * stride + (sy + ny * sz) * nx;
        }
        let t = RowTables {
            base: row * nx,
            srow,
            links: &bc.links[bc.row_links[row] as usize..bc.row_links[row + 1] as usize],
            specials: &bc.specials[bc.row_specials[row] as usize..bc.row_specials[row + 1] as usize],
            ifc: iface.map_or(&[][..], |i| &i.entries[i.row_start[row] as usize..i.row_start[row + 1] as usize]),
        };
        rest.clear();
        if nx < W + 2 {
            // Short rows: every cell gathered lane by lane.
            rest.extend(0..nx as u32);
        } else if gathered_whole(t.links.len(), t.specials.len(), t.ifc.len(), nx) {
            // Many boundary cells (a wall plane, a patch face): gather the whole row.
            gathered_row::<L, R>(&ctx, &t, rows, fast);
            return;
        } else if fast {
            // Chunks of 8 cells per direction, read in place: the ends
            // from their wrapped or clamped source, the cells with links or
            // interface values with those written over their pulls, and the
            // row's specials applied.
            d3q19::row(&ctx, &t, None);
            return;
        } else {
            // Interior chunks read the source rows in place (x - e_x stays inside
            // the row); the row ends and the few cells with links, interface
            // values or special ops are then gathered lane by lane and redone.
            direct_row::<L, R>(&ctx, &t);
            rest.extend([0, nx as u32 - 1]);
            rest.extend(t.specials.iter().map(|sp| sp.x));
            rest.extend(t.links.iter().map(|l| l.x));
            rest.extend(t.ifc.iter().map(|e| e.0));
            rest.sort_unstable();
            rest.dedup();
        }
        for xs in rest.chunks(W) {
            gathered_chunk::<L, R>(&ctx, &t, xs);
        }
    });
    grid.cur = 1 - grid.cur;
}

/// Whether a row of `nx` cells with `links` bounce-back links, `specials`
/// special cells and `ifc` interface nodes is gathered whole rather than
/// read in place (links count a quarter: a cell beside a wall has about five).
fn gathered_whole(links: usize, specials: usize, ifc: usize, nx: usize) -> bool {
    links / 4 + specials + ifc > nx / 8
}

/// The row's interior `1..nx-1` in chunks of `W` cells read in place (the
/// last chunk overlaps its neighbour: recomputing a cell gives the same
/// values). Needs `nx >= W + 2`.
#[inline(always)]
fn direct_row<L: Lattice, R: Real>(ctx: &Ctx<'_, R>, t: &RowTables<'_, R>) {
    let nx = ctx.nx;
    // Source and destination of each direction for x = 0 of this row.
    let src0: [isize; MAX_Q] = std::array::from_fn(|q| {
        let q = q.min(L::Q - 1);
        t.srow[q] as isize - L::E[q][0] as isize
    });
    let dst0: [usize; MAX_Q] = std::array::from_fn(|q| q * ctx.stride + t.base);
    let last = nx - 1 - W;
    let mut x0 = 1;
    loop {
        let x = x0.min(last);
        let ins: [&[R; W]; MAX_Q] = std::array::from_fn(|q| {
            // In range: 1 <= x, x + W < nx, and |e_x| <= 1 keep the run inside the source row.
            let start = (src0[q] + x as isize) as usize;
            ctx.src[start..].first_chunk::<W>().expect("source run inside the row")
        });
        let force = chunk_force(ctx, |j| t.base + x + j);
        collide_chunk::<L, R>(ctx.p, &ins, &force, &ctx.relax, |q, o| {
            // SAFETY: this thread owns the row; x + W < nx.
            unsafe { ctx.out.run_mut(dst0[q] + x, W) }.copy_from_slice(o);
        });
        if x == last {
            break;
        }
        x0 += W;
    }
}

/// A whole row gathered into `rows` (`q * nx + x`): shifted source rows
/// copied with wrap/clamp at the ends, bounce-back links and interface
/// values written over them, then collided in chunks (`nx >= W`), by the
/// D3Q19 fast path when `fast`.
fn gathered_row<L: Lattice, R: Real>(ctx: &Ctx<'_, R>, t: &RowTables<'_, R>, rows: &mut [R], fast: bool) {
    let nx = ctx.nx;
    for q in 0..L::Q {
        let srow = &ctx.src[t.srow[q]..t.srow[q] + nx];
        let r = &mut rows[q * nx..(q + 1) * nx];
        match L::E[q][0] {
            0 => r.copy_from_slice(srow),
            1 => {
                r[1..].copy_from_slice(&srow[..nx - 1]);
                r[0] = srow[wrap(-1, nx, ctx.per_x)];
            }
            _ => {
                r[..nx - 1].copy_from_slice(&srow[1..]);
                r[nx - 1] = srow[wrap(nx as i64, nx, ctx.per_x)];
            }
        }
    }
    // Bounce-back (Ladd's moving-wall form): f_q(x) = f*_opp(q)(x) + add,
    // or the interpolated wall's blend.
    for l in t.links {
        let (q, x) = (l.q as usize, l.x as usize);
        rows[q * nx + x] = l.bounce.value(ctx.src[L::OPP[q] * ctx.stride + t.base + x], ctx.src);
    }
    // Patch interface nodes: pre-collision populations from the face buffer.
    if let Some(i) = ctx.iface {
        for &(x, slot) in t.ifc {
            for q in 0..L::Q {
                rows[q * nx + x as usize] = i.face[q * i.m + slot as usize];
            }
        }
    }
    if fast {
        // D3Q19: the fast path's collision on the gathered rows, specials included.
        d3q19::row(ctx, t, Some(rows));
        return;
    }
    let mut sp = 0;
    let mut x0 = 0;
    loop {
        let x = x0.min(nx - W);
        let ins: [&[R; W]; MAX_Q] =
            std::array::from_fn(|q| rows[q.min(L::Q - 1) * nx + x..].first_chunk::<W>().expect("inside the row"));
        let force = chunk_force(ctx, |j| t.base + x + j);
        let (rho, u) = collide_chunk::<L, R>(ctx.p, &ins, &force, &ctx.relax, |q, o| {
            // SAFETY: this thread owns the row; x + W <= nx.
            unsafe { ctx.out.run_mut(q * ctx.stride + t.base + x, W) }.copy_from_slice(o);
        });
        // Specials of this chunk, after its collision (a cell the overlapping
        // last chunk recomputes gets its special op again).
        while sp > 0 && t.specials[sp - 1].x as usize >= x {
            sp -= 1;
        }
        while sp < t.specials.len() && (t.specials[sp].x as usize) < x + W {
            let s = &t.specials[sp];
            let j = s.x as usize - x;
            apply_special::<L, R>(ctx, s, t.base + s.x as usize, rho[j], [u[0][j], u[1][j], u[2][j]]);
            sp += 1;
        }
        if x == nx - W {
            break;
        }
        x0 += W;
    }
}

/// Up to `W` cells `xs` of the row (sorted), gathered with their wrap/clamp
/// sources, bounce-back links and interface values, then scattered back.
fn gathered_chunk<L: Lattice, R: Real>(ctx: &Ctx<'_, R>, t: &RowTables<'_, R>, xs: &[u32]) {
    let mut f = [[R::zero(); W]; MAX_Q];
    for (j, &x) in xs.iter().enumerate() {
        let x = x as usize;
        for q in 0..L::Q {
            let sx = wrap(x as i64 - L::E[q][0] as i64, ctx.nx, ctx.per_x);
            f[q][j] = ctx.src[t.srow[q] + sx];
        }
        // Bounce-back (Ladd's moving-wall form): f_q(x) = f*_opp(q)(x) + add,
        // or the interpolated wall's blend.
        let lo = t.links.partition_point(|l| (l.x as usize) < x);
        for l in t.links[lo..].iter().take_while(|l| l.x as usize == x) {
            let q = l.q as usize;
            f[q][j] = l.bounce.value(ctx.src[L::OPP[q] * ctx.stride + t.base + x], ctx.src);
        }
        // Patch interface node: pre-collision populations from the face buffer.
        if let Some(i) = ctx.iface {
            let k = t.ifc.partition_point(|e| (e.0 as usize) < x);
            if let Some(&(_, slot)) = t.ifc.get(k).filter(|e| e.0 as usize == x) {
                for q in 0..L::Q {
                    f[q][j] = i.face[q * i.m + slot as usize];
                }
            }
        }
    }
    let ins: [&[R; W]; MAX_Q] = std::array::from_fn(|q| &f[q]);
    let force = chunk_force(ctx, |j| t.base + xs.get(j).map_or(0, |&x| x as usize));
    let (rho, u) = collide_chunk::<L, R>(ctx.p, &ins, &force, &ctx.relax, |q, o| {
        for (j, &x) in xs.iter().enumerate() {
            // SAFETY: cell `x` lies in the row this thread owns.
            let cell = unsafe { ctx.out.run_mut(q * ctx.stride + t.base + x as usize, 1) };
            cell[0] = o[j];
        }
    });
    for (j, &x) in xs.iter().enumerate() {
        let k = t.specials.partition_point(|sp| sp.x < x);
        if let Some(sp) = t.specials.get(k).filter(|sp| sp.x == x) {
            apply_special::<L, R>(ctx, sp, t.base + x as usize, rho[j], [u[0][j], u[1][j], u[2][j]]);
        }
    }
}

/// The collision (the grid's operator, Guo's forcing) of nodes `range` of
/// `m` nodes of pre-collision (shifted) populations held SoA in `data`
/// (`q * m + k`), uniform force only; `write(k0, q, values)` receives
/// direction `q` after the collision of nodes `k0..k0 + values.len()`.
/// Used to fill patches. Each node's arithmetic is the same whatever the
/// range.
pub(crate) fn collide_soa<L: Lattice, R: Real>(
    collision: &crate::grid::Collision,
    p: &StepParams<R>,
    data: &[R],
    m: usize,
    range: std::ops::Range<usize>,
    mut write: impl FnMut(usize, usize, &[R]),
) {
    let relax = Relax::new(collision, p, false);
    let force = [[p.force[0]; W], [p.force[1]; W], [p.force[2]; W]];
    for k0 in range.clone().step_by(W) {
        let lanes = W.min(range.end - k0);
        let mut f = [[R::zero(); W]; MAX_Q];
        for q in 0..L::Q {
            f[q][..lanes].copy_from_slice(&data[q * m + k0..q * m + k0 + lanes]);
        }
        let ins: [&[R; W]; MAX_Q] = std::array::from_fn(|q| &f[q]);
        collide_chunk::<L, R>(p, &ins, &force, &relax, |q, o| write(k0, q, &o[..lanes]));
    }
}

/// Per-lane body force: the uniform force plus the field, if any.
#[inline(always)]
fn chunk_force<R: Real>(ctx: &Ctx<'_, R>, cell: impl Fn(usize) -> usize) -> [[R; W]; 3] {
    let mut f = [[R::zero(); W]; 3];
    if ctx.relax.force {
        for a in 0..3 {
            for j in 0..W {
                f[a][j] = ctx.p.force[a] + ctx.field.map_or(R::zero(), |ff| ff[a * ctx.n + cell(j)]);
            }
        }
    }
    f
}

/// Moments, then the collision (BGK, TRT or regularised, with Guo's forcing)
/// for `W` lanes of pre-collision populations `ins[q]` (stored shifted by
/// `w_q`). Hands each direction's post-collision lanes to `store`; returns
/// the density deviation and velocity.
#[inline(always)]
fn collide_chunk<L: Lattice, R: Real>(
    p: &StepParams<R>,
    ins: &[&[R; W]; MAX_Q],
    force: &[[R; W]; 3],
    relax: &Relax<R>,
    store: impl FnMut(usize, &[R; W]),
) -> ([R; W], [[R; W]; 3]) {
    // One instance per operator and forcing, so each carries only its own work.
    let om = relax.omega_minus;
    match (relax.model, relax.force) {
        (BGK, true) => collide_chunk_impl::<L, R, true, BGK>(p, om, ins, force, store),
        (BGK, false) => collide_chunk_impl::<L, R, false, BGK>(p, om, ins, force, store),
        (TRT, true) => collide_chunk_impl::<L, R, true, TRT>(p, om, ins, force, store),
        (TRT, false) => collide_chunk_impl::<L, R, false, TRT>(p, om, ins, force, store),
        (_, true) => collide_chunk_impl::<L, R, true, REG>(p, om, ins, force, store),
        (_, false) => collide_chunk_impl::<L, R, false, REG>(p, om, ins, force, store),
    }
}

#[inline(always)]
fn collide_chunk_impl<L: Lattice, R: Real, const FORCE: bool, const MODEL: u8>(
    p: &StepParams<R>,
    omega_minus: R,
    ins: &[&[R; W]; MAX_Q],
    force: &[[R; W]; 3],
    mut store: impl FnMut(usize, &[R; W]),
) -> ([R; W], [[R; W]; 3]) {
    let c = R::from_f64;
    let mut rho = *ins[0];
    let mut u = [[R::zero(); W]; 3];
    unroll_q!(L, q, {
        // The rest direction (q = 0) seeded `rho` above and carries no momentum.
        #[allow(clippy::absurd_extreme_comparisons)]
        if q > 0 {
            let t = ins[q];
            for j in 0..W {
                rho[j] += t[j];
            }
            for ax in 0..L::D {
                match L::E[q][ax] {
                    1 => (0..W).for_each(|j| u[ax][j] += t[j]),
                    -1 => (0..W).for_each(|j| u[ax][j] -= t[j]),
                    _ => {}
                }
            }
        }
    });
    let half = c(0.5);
    let mut usq = [R::zero(); W];
    for j in 0..W {
        let inv = R::one() / (R::one() + rho[j]);
        for ax in 0..3 {
            u[ax][j] = if FORCE { (u[ax][j] + half * force[ax][j]) * inv } else { u[ax][j] * inv };
        }
        usq[j] = u[0][j] * u[0][j] + u[1][j] * u[1][j] + u[2][j] * u[2][j];
    }
    let om = p.omega;
    let guo = R::one() - half * om;
    let (c3, c45, c15, c9) = (c(3.0), c(4.5), c(1.5), c(9.0));
    // Shifted equilibrium: f^eq - w = w (rho_dev + rho (3 e.u + 4.5 (e.u)^2 - 1.5 u.u)).
    let feq = |q: usize, j: usize, eu: R| {
        let w = c(L::W[q]);
        w * (rho[j] + (R::one() + rho[j]) * (c3 * eu + c45 * eu * eu - c15 * usq[j]))
    };
    // Guo's source S_q = w [3 (e - u) + 9 (e.u) e] . F.
    let source = |q: usize, j: usize, eu: R| {
        let e = L::E[q];
        let (fx, fy, fz) = (force[0][j], force[1][j], force[2][j]);
        let ef = edot(e, [fx, fy, fz]);
        let uf = u[0][j] * fx + u[1][j] * fy + u[2][j] * fz;
        c(L::W[q]) * (c3 * (ef - uf) + c9 * eu * ef)
    };
    let mut o = [R::zero(); W];
    if MODEL == BGK {
        unroll_q!(L, q, {
            let e = L::E[q];
            let t = ins[q];
            for j in 0..W {
                let eu = edot(e, [u[0][j], u[1][j], u[2][j]]);
                let fe = feq(q, j, eu);
                o[j] = t[j] + om * (fe - t[j]);
                if FORCE {
                    o[j] += guo * source(q, j, eu);
                }
            }
            store(q, &o);
        });
    } else if MODEL == TRT {
        // Pairs (q, opp q): symmetric part relaxed with omega+, antisymmetric with omega-.
        let guo_minus = R::one() - half * omega_minus;
        let mut o2 = [R::zero(); W];
        unroll_q!(L, q, {
            let b = L::OPP[q];
            #[allow(clippy::absurd_extreme_comparisons)]
            if q == 0 || b > q {
                let (ta, tb) = (ins[q], ins[b]);
                for j in 0..W {
                    let ea = edot(L::E[q], [u[0][j], u[1][j], u[2][j]]);
                    let (na, nb) = (ta[j] - feq(q, j, ea), tb[j] - feq(b, j, -ea));
                    let (sym, asym) = (half * (na + nb), half * (na - nb));
                    o[j] = ta[j] - om * sym - omega_minus * asym;
                    o2[j] = tb[j] - om * sym + omega_minus * asym;
                    if FORCE {
                        let (sa, sb) = (source(q, j, ea), source(b, j, -ea));
                        let (sp, sm) = (half * (sa + sb), half * (sa - sb));
                        o[j] += guo * sp + guo_minus * sm;
                        o2[j] += guo * sp - guo_minus * sm;
                    }
                }
                store(q, &o);
                if b != q {
                    store(b, &o2);
                }
            }
        });
    } else {
        // Regularised: f_neq -> w_q / (2 c_s^4) Q_q : Pi_neq, Q = e e - c_s^2 I,
        // with Pi_neq = sum e e (f - f^eq) (components xx yy zz xy xz yz),
        // plus the first-order Hermite part when a force makes it non-zero.
        let mut fe_all = [[R::zero(); W]; MAX_Q];
        let mut pi = [[R::zero(); W]; 6];
        unroll_q!(L, q, {
            let e = L::E[q];
            let t = ins[q];
            for j in 0..W {
                let fe = feq(q, j, edot(e, [u[0][j], u[1][j], u[2][j]]));
                fe_all[q][j] = fe;
                let nq = t[j] - fe;
                let prod = [e[0] * e[0], e[1] * e[1], e[2] * e[2], e[0] * e[1], e[0] * e[2], e[1] * e[2]];
                for k in 0..6 {
                    match prod[k] {
                        1 => pi[k][j] += nq,
                        -1 => pi[k][j] -= nq,
                        _ => {}
                    }
                }
            }
        });
        let cs2 = c(L::CS2);
        unroll_q!(L, q, {
            let e = L::E[q];
            let w45 = c(L::W[q] * 4.5);
            let qd = [c((e[0] * e[0]) as f64) - cs2, c((e[1] * e[1]) as f64) - cs2, c((e[2] * e[2]) as f64) - cs2];
            let qo = [c((2 * e[0] * e[1]) as f64), c((2 * e[0] * e[2]) as f64), c((2 * e[1] * e[2]) as f64)];
            for j in 0..W {
                let contr = qd[0] * pi[0][j]
                    + qd[1] * pi[1][j]
                    + qd[2] * pi[2][j]
                    + qo[0] * pi[3][j]
                    + qo[1] * pi[4][j]
                    + qo[2] * pi[5][j];
                o[j] = fe_all[q][j] + (R::one() - om) * w45 * contr;
                if FORCE {
                    // The first-order part of f_neq, whose momentum is -F/2 with Guo's
                    // u, is kept as BGK keeps it: w 3 e.(-F/2), times (1 - omega).
                    let ef = edot(e, [force[0][j], force[1][j], force[2][j]]);
                    o[j] += guo * source(q, j, edot(e, [u[0][j], u[1][j], u[2][j]]))
                        - (R::one() - om) * c(1.5 * L::W[q]) * ef;
                }
            }
            store(q, &o);
        });
    }
    (rho, u)
}

/// `e . v` for a lattice velocity `e` with components in {-1, 0, 1}: adds
/// and subtracts only, so with `e` known at compile time (inside
/// [`unroll_q!`]) the zero components cost nothing. Exact: the result equals
/// `e[0] v[0] + e[1] v[1] + e[2] v[2]` bit for bit.
#[inline(always)]
fn edot<R: Real>(e: [i32; 3], v: [R; 3]) -> R {
    let mut s = R::zero();
    for a in 0..3 {
        match e[a] {
            1 => s += v[a],
            -1 => s -= v[a],
            _ => {}
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::{InterfaceIn, gathered_whole, run};
    use crate::backend::{Backend, StepParams, feq_shifted};
    use crate::cpu::CpuBackend;
    use crate::geometry::{Geometry, Obstacle, Shape, Walls};
    use crate::grid::Collision;
    use crate::lattice::{D3Q19, Lattice};
    use crate::real::Real;
    use crate::test_rng::Rng;

    /// Near-equilibrium populations (|u| <= 0.05, rho 1 +- 0.01) with 1e-3 noise.
    fn state<R: Real>(m: usize, rng: &mut Rng) -> Vec<R> {
        let mut f = vec![R::zero(); D3Q19::Q * m];
        for c in 0..m {
            let rho = R::from_f64(0.01 * rng.sym());
            let u = [0; 3].map(|_| R::from_f64(0.05 * rng.sym()));
            for q in 0..D3Q19::Q {
                let noise = R::from_f64(1e-3 * rng.sym());
                f[q * m + c] = R::from_f64(D3Q19::W[q]) + feq_shifted::<D3Q19, R>(q, rho, u) + noise;
            }
        }
        f
    }

    /// One step of the fast path and of the generic kernel from the same
    /// state on a grid with every kind of cell a row can hold: an inlet and
    /// an outlet cell in every row, wall planes (one moving), a sphere and a
    /// box (half-way or interpolated walls) that put a few links into
    /// otherwise plain rows, and patch-interface nodes at both row ends, at
    /// x = 7 and on a whole row; the rows with a few links and those with a
    /// few interface nodes are counted, so that both are known to run in
    /// place. Since the fast path does every cell of a row in one pass,
    /// reading the links and interface values into its chunk, the two
    /// kernels may differ only by the rounding of their different summation
    /// orders.
    ///
    /// Tolerance: both evaluate the same polynomial of about 40 terms in the
    /// populations (|f| < 0.4, moments |rho| < 1.1) in another order, so the
    /// difference is a few ulp of 1: 64 eps covers it (7.6e-6 in f32,
    /// 1.4e-14 in f64). A cell that pulled where it should have read its
    /// link or interface value differs by the state's spread, about 1e-3.
    fn fast_matches_generic<R: Real>(tol: f64, nx: usize) {
        // Every face kind, 40 cells in x: a row with its inlet and outlet
        // cells and up to three interface nodes (or about a dozen links)
        // stays under the kernel's threshold for gathering it whole. Rows
        // of 37 and 11 cells end in a chunk that overlaps the one before
        // (40 is a whole number of 8-cell chunks).
        assert!(nx >= super::super::d3q19::LANES.max(super::W + 2), "rows of {nx} cells take the fast path");
        let mut spec = super::super::boundaries::every_face_kind();
        spec.dims = crate::grid::Dims::new(nx, 12, 10);
        let d = spec.dims;
        let (nx, rows, n) = (d.nx, d.ny * d.nz, d.cells());
        let sphere = Obstacle::fixed(Shape::Sphere { center: [8.0, 6.5, 5.0], radius: 2.2 });
        let block = Obstacle::fixed(Shape::Cuboid { min: [14.0, 2.0, 0.0], max: [16.5, 4.5, 3.0] });
        let mut rng = Rng(0x5eed_fa57);
        // Interface nodes: the row ends of every third row, x = 7 too in
        // every sixth, and the whole of row 40.
        let mut row_start = vec![0u32];
        let mut entries = Vec::new();
        for row in 0..rows {
            let xs: Vec<usize> = if row == 40 {
                (0..nx).collect()
            } else if row % 6 == 0 {
                vec![0, 7, nx - 1]
            } else if row % 3 == 0 {
                vec![0, nx - 1]
            } else {
                vec![]
            };
            for x in xs {
                entries.push((x as u32, entries.len() as u32));
            }
            row_start.push(entries.len() as u32);
        }
        let m = entries.len();
        // The face holds shifted values, as the grid does.
        let face: Vec<R> =
            state::<R>(m, &mut rng).iter().enumerate().map(|(i, &v)| v - R::from_f64(D3Q19::W[i / m])).collect();
        let iface = InterfaceIn { row_start: &row_start, entries: &entries, face: &face, m };
        let operators = [Collision::Bgk, Collision::Trt { magic: 0.25 }, Collision::Regularized];
        let walls = [Walls::Staircase, Walls::Interpolated];
        for (collision, walls, force) in
            operators.iter().flat_map(|c| walls.iter().flat_map(move |w| [(c, w, false), (c, w, true)]))
        {
            let spec =
                spec.clone().with_collision(*collision).with_force(if force { [1e-5, -2e-5, 3e-6] } else { [0.0; 3] });
            let obstacles = [sphere.clone().with_walls(*walls), block.clone()];
            let geom = Geometry::voxelise(&spec, &obstacles, 0.0);
            let be = CpuBackend::<D3Q19, R>::new();
            let mut fast = be.create_grid(&spec, &geom).expect("grid");
            be.upload_populations(&mut fast, &state::<R>(n, &mut rng)).expect("upload");
            let mut generic = fast.clone();
            // The rows the fast path takes in place (the kernel's own test
            // for gathering a row whole) with links, and with interface nodes.
            let (mut with_links, mut with_ifc) = (0, 0);
            for r in 0..rows {
                let links = (fast.bc.row_links[r + 1] - fast.bc.row_links[r]) as usize;
                let specials = (fast.bc.row_specials[r + 1] - fast.bc.row_specials[r]) as usize;
                let ifc = (row_start[r + 1] - row_start[r]) as usize;
                if !gathered_whole(links, specials, ifc, nx) {
                    with_links += usize::from(links > 0);
                    with_ifc += usize::from(ifc > 0);
                }
            }
            // (Rows of 11 cells with their inlet and outlet cells are all
            // gathered whole, which the fast path runs too.)
            assert!(
                nx < 37 || (with_links > 5 && with_ifc > 5),
                "rows in place: {with_links} with links, {with_ifc} with interface nodes"
            );
            let few = format!("{with_links} rows in place with links, {with_ifc} with interface nodes");
            let p = StepParams::<R>::from_spec(&spec);
            run::<D3Q19, R>(&mut fast, &p, Some(&iface), true);
            run::<D3Q19, R>(&mut generic, &p, Some(&iface), false);
            let (a, b, s) = (&fast.f[fast.cur], &generic.f[generic.cur], fast.stride());
            let mut worst = (0.0, 0, 0);
            for q in 0..D3Q19::Q {
                for c in 0..n {
                    let e = (a[q * s + c] - b[q * s + c]).to_f64().abs();
                    if e > worst.0 || e.is_nan() {
                        worst = (e, q, c);
                    }
                }
            }
            let (e, q, c) = worst;
            println!(
                "{} nx {nx} {collision:?} {walls:?} force {force}: max |fast - generic| {e:.2e} (q {q}, cell {:?}); {few}",
                R::NAME,
                d.coords(c)
            );
            assert!(e <= tol, "{} {collision:?} {walls:?}: q {q} cell {:?} differs by {e:e}", R::NAME, d.coords(c));
        }
    }

    #[test]
    fn the_fast_path_does_links_interface_nodes_and_specials_in_place() {
        for nx in [40, 37, 11] {
            fast_matches_generic::<f32>(64.0 * f32::EPSILON as f64, nx);
            fast_matches_generic::<f64>(64.0 * f64::EPSILON, nx);
        }
    }
}
