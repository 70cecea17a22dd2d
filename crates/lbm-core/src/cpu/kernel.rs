//! What the stream-collide kernels share: the per-step context, the
//! boundary-table rows, the output pointer, the resolved collision operator
//! and the source index rule at the row ends. [`super::stream_collide`]
//! (generic) and [`super::d3q19`] (the D3Q19 fast path) both build on
//! it, and neither imports the other's internals.

use super::boundaries::{Link, Special, SpecialOp};
use crate::backend::StepParams;
use crate::backend::feq_shifted;
use crate::lattice::Lattice;
use crate::lattice::MAX_Q;
use crate::real::Real;

#[derive(Clone, Copy)]
pub(super) struct OutPtr<R>(pub(super) *mut R);
// SAFETY: every row writes a disjoint set of indices of the output buffer.
unsafe impl<R> Send for OutPtr<R> {}
unsafe impl<R> Sync for OutPtr<R> {}
impl<R> OutPtr<R> {
    /// The output run of `m` values from `i`.
    ///
    /// # Safety
    /// `i + m` is inside the buffer and no other thread writes that run.
    #[inline(always)]
    pub(super) unsafe fn run_mut<'a>(&self, i: usize, m: usize) -> &'a mut [R] {
        // SAFETY: guaranteed by the caller.
        unsafe { std::slice::from_raw_parts_mut(self.0.add(i), m) }
    }
}

/// Interface nodes of a patch, by row: node `(x, row)` reads its
/// pre-collision populations from `face[q * m + slot]`.
pub(crate) struct InterfaceIn<'a, R> {
    /// Per-row offsets into `entries` (`rows + 1`).
    pub row_start: &'a [u32],
    /// `(x, slot)` per interface node, sorted by row, then x.
    pub entries: &'a [(u32, u32)],
    /// Packed face buffer, SoA over the `m` interface nodes.
    pub face: &'a [R],
    /// Number of interface nodes.
    pub m: usize,
}

/// What every chunk of a step shares.
pub(super) struct Ctx<'a, R> {
    /// Cells of the grid (the force field's plane length).
    pub n: usize,
    /// Distance between two population planes ([`super::plane_stride`]).
    pub stride: usize,
    pub nx: usize,
    pub src: &'a [R],
    pub out: OutPtr<R>,
    pub field: Option<&'a [R]>,
    pub relax: Relax<R>,
    pub p: &'a StepParams<R>,
    pub per_x: bool,
    /// A patch's interface nodes, which read the face buffer instead of pulling.
    pub iface: Option<&'a InterfaceIn<'a, R>>,
}

/// The rows of one boundary-table row.
pub(super) struct RowTables<'a, R> {
    pub base: usize,
    pub srow: [usize; MAX_Q],
    pub links: &'a [Link<R>],
    pub specials: &'a [Special<R>],
    pub ifc: &'a [(u32, u32)],
}

/// The collision operator of a step, resolved once: which kernel instance
/// runs, and TRT's `omega-`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Relax<R> {
    /// Any body force (uniform or field).
    pub force: bool,
    pub model: u8,
    pub omega_minus: R,
}

/// [`Relax::model`] of BGK.
pub(super) const BGK: u8 = 0;
/// [`Relax::model`] of TRT.
pub(super) const TRT: u8 = 1;
/// [`Relax::model`] of regularised BGK.
pub(super) const REG: u8 = 2;

impl<R: Real> Relax<R> {
    pub(super) fn new(c: &crate::grid::Collision, p: &StepParams<R>, field: bool) -> Self {
        use crate::grid::Collision;
        let model = match c {
            Collision::Bgk => BGK,
            Collision::Trt { .. } => TRT,
            Collision::Regularized => REG,
        };
        Self {
            force: field || p.force.iter().any(|&v| v != R::zero()),
            model,
            omega_minus: R::from_f64(c.omega_minus(p.omega.to_f64())),
        }
    }
}

/// The source index `v` of a row or column of `n` cells, at most one cell
/// outside: wrapped on a periodic axis, clamped (zero gradient) otherwise.
#[inline(always)]
pub(super) fn wrap(v: i64, n: usize, periodic: bool) -> usize {
    // Sources are at most one cell outside: no division needed.
    let n = n as i64;
    (if v < 0 {
        if periodic { v + n } else { 0 }
    } else if v >= n {
        if periodic { v - n } else { n - 1 }
    } else {
        v
    }) as usize
}

/// After collision: solid, inlet and fixed-density outlet cells.
#[inline(always)]
pub(super) fn apply_special<L: Lattice, R: Real>(
    ctx: &Ctx<'_, R>,
    sp: &Special<R>,
    cell: usize,
    rho_dev: R,
    u: [R; 3],
) {
    for q in 0..L::Q {
        // SAFETY: `cell` lies in the row this thread owns.
        let o = unsafe { &mut ctx.out.run_mut(q * ctx.stride + cell, 1)[0] };
        *o = match sp.op {
            SpecialOp::Solid => R::zero(),
            // The equilibrium part moved to the inlet velocity; the collided
            // non-equilibrium part kept (docs/numerics.md, "The velocity inlet").
            SpecialOp::Inlet(uin) => {
                *o - feq_shifted::<L, R>(q, rho_dev, u) + feq_shifted::<L, R>(q, rho_dev, uin.map(|v| v * ctx.p.inlet))
            }
            SpecialOp::Pressure(r0) => {
                *o - feq_shifted::<L, R>(q, rho_dev, u) + feq_shifted::<L, R>(q, r0 - R::one(), u)
            }
        };
    }
}
