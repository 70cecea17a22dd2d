//! The reference backend: the oracle the conformance suite compares every
//! other backend with.
//!
//! Deliberately plain: populations in f64, one cell at a time, array of
//! structures (`f[c * Q + q]`), every source looked up through
//! [`pull_source`] at the step that needs it, the collision written from the
//! formulas of docs/numerics.md with no folding, no pair tricks and no
//! weight shift. It shares with the fast backends only what defines the
//! scheme rather than computes it: the lattice tables, the geometry and its
//! pull rule, the reference equilibrium [`feq`], the refinement stencils
//! ([`crate::refine::mode_stencil`], [`crate::refine::filter_cells`]) and
//! the coefficients of a [`crate::refine::Rescale`]. It never calls into
//! [`crate::cpu`].
//!
//! `R` is the scalar type of its interface (uploads, downloads, step
//! parameters), so it stands in wherever a `Backend<Real = f32>` is
//! expected; the arithmetic is f64 throughout. A checkpoint
//! ([`Backend::save_state`]) rounds to `R`.

mod refine;

use std::marker::PhantomData;

use rayon::prelude::*;

pub use refine::{RefFace, rescale_node};

use crate::backend::{Backend, CellBox, Diagnostics, GridState, MacroFields, StepParams, feq};
use crate::error::{LbmError, Result, invalid};
use crate::geometry::{Geometry, Source, Wall, pull_source};
use crate::grid::{CellKind, Collision, Face, FaceBc, GridSpec};
use crate::lattice::Lattice;
use crate::real::Real;

/// The reference backend for lattice `L`, with interface scalar `R`.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReferenceBackend<L, R> {
    _m: PhantomData<(L, R)>,
}

impl<L, R> ReferenceBackend<L, R> {
    /// A reference backend (it holds no state: grids own their data).
    pub fn new() -> Self {
        Self { _m: PhantomData }
    }
}

/// A grid of the reference backend: two buffers of plain f64 populations,
/// cell-major (`c * Q + q`).
#[derive(Clone, Debug)]
pub struct RefGrid {
    spec: GridSpec,
    geom: Geometry,
    f: [Vec<f64>; 2],
    cur: usize,
    field: Option<Vec<f64>>,
}

impl RefGrid {
    /// The grid's description (its origin follows [`crate::refine::RefineBackend::shift_patch`]).
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }
    /// The post-collision populations of cell `c` (plain, f64).
    pub fn cell(&self, q_count: usize, c: usize) -> &[f64] {
        &self.f[self.cur][c * q_count..(c + 1) * q_count]
    }
}

/// The body force at cell `c`: the step's uniform force plus the field's value.
fn force_at(uniform: [f64; 3], field: Option<&[f64]>, n: usize, c: usize) -> [f64; 3] {
    std::array::from_fn(|a| uniform[a] + field.map_or(0.0, |f| f[a * n + c]))
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn e_of<L: Lattice>(q: usize) -> [f64; 3] {
    L::E[q].map(f64::from)
}

/// Guo's forcing term `S_q` in f64 (the reference [`crate::backend::guo_source`]).
pub fn guo_source<L: Lattice>(q: usize, u: [f64; 3], force: [f64; 3]) -> f64 {
    crate::backend::guo_source::<L, f64>(q, u, force)
}

/// Density and Guo's velocity `u = (sum_q f_q e_q + F/2) / rho` of one cell's
/// pre-collision populations.
pub fn moments<L: Lattice>(f: &[f64], force: [f64; 3]) -> (f64, [f64; 3]) {
    let rho: f64 = f[..L::Q].iter().sum();
    let mut j = [0.0; 3];
    for q in 0..L::Q {
        let e = e_of::<L>(q);
        for a in 0..3 {
            j[a] += e[a] * f[q];
        }
    }
    (rho, std::array::from_fn(|a| (j[a] + 0.5 * force[a]) / rho))
}

/// One collision of one cell's pre-collision populations `f` (plain, length
/// `Q`), in place, with relaxation rate `omega`, operator `c` and body force
/// `force` (Guo's scheme). Returns the density and velocity it used.
///
/// - BGK: `f + omega (f^eq - f) + (1 - omega/2) S`.
/// - TRT: the pair `(q, opp q)` split into its symmetric part, relaxed with
///   `omega`, and its antisymmetric part, relaxed with `omega-`; the source
///   split the same way with `(1 - omega/2)` and `(1 - omega-/2)`.
/// - Regularised: `f^eq + (1 - omega) w_q Q_q : Pi_neq / (2 c_s^4)` with
///   `Pi_neq = sum e e (f - f^eq)`, plus `(1 - omega/2) S` and less
///   `(1 - omega) w_q (e_q . F) / (2 c_s^2)`, the first-order part of
///   `f - f^eq` that BGK keeps.
pub fn collide_cell<L: Lattice>(c: &Collision, omega: f64, force: [f64; 3], f: &mut [f64]) -> (f64, [f64; 3]) {
    let (rho, u) = moments::<L>(f, force);
    let fe: Vec<f64> = (0..L::Q).map(|q| feq::<L, f64>(q, rho, u)).collect();
    let s: Vec<f64> = (0..L::Q).map(|q| guo_source::<L>(q, u, force)).collect();
    match c {
        Collision::Bgk => {
            for q in 0..L::Q {
                f[q] += omega * (fe[q] - f[q]) + (1.0 - 0.5 * omega) * s[q];
            }
        }
        Collision::Trt { .. } => {
            let om = c.omega_minus(omega);
            let pre = f[..L::Q].to_vec();
            for q in 0..L::Q {
                let o = L::OPP[q];
                let sym = 0.5 * ((pre[q] - fe[q]) + (pre[o] - fe[o]));
                let asym = 0.5 * ((pre[q] - fe[q]) - (pre[o] - fe[o]));
                let (s_sym, s_asym) = (0.5 * (s[q] + s[o]), 0.5 * (s[q] - s[o]));
                f[q] = pre[q] - omega * sym - om * asym + (1.0 - 0.5 * omega) * s_sym + (1.0 - 0.5 * om) * s_asym;
            }
        }
        Collision::Regularized => {
            let mut pi = [[0.0f64; 3]; 3];
            for q in 0..L::Q {
                let e = e_of::<L>(q);
                for a in 0..3 {
                    for b in 0..3 {
                        pi[a][b] += e[a] * e[b] * (f[q] - fe[q]);
                    }
                }
            }
            for q in 0..L::Q {
                let e = e_of::<L>(q);
                let mut qpi = 0.0;
                for a in 0..3 {
                    for b in 0..3 {
                        let qab = e[a] * e[b] - if a == b { L::CS2 } else { 0.0 };
                        qpi += qab * pi[a][b];
                    }
                }
                let first_order = L::W[q] * dot(e, force) / (2.0 * L::CS2);
                f[q] = fe[q] + (1.0 - omega) * L::W[q] * qpi / (2.0 * L::CS2 * L::CS2) + (1.0 - 0.5 * omega) * s[q]
                    - (1.0 - omega) * first_order;
            }
        }
    }
    (rho, u)
}

/// The face boundary condition of the faces cell `c` lies on, first in face order.
fn face_bc(spec: &GridSpec, c: [usize; 3]) -> impl Iterator<Item = FaceBc> + '_ {
    let n = spec.dims.arr();
    Face::ALL
        .into_iter()
        .filter(move |f| c[f.axis()] == if f.is_max() { n[f.axis()] - 1 } else { 0 })
        .map(|f| spec.boundaries.get(f))
}

/// What replaces a cell's collided populations: solids carry the rest
/// state; an inlet cell has its equilibrium part moved to the inlet
/// velocity (at its own density); a pressure-outlet cell has its
/// equilibrium part moved to the outlet density. Both keep the collided
/// non-equilibrium part.
fn after_collision<L: Lattice>(
    spec: &GridSpec,
    geom: &Geometry,
    c: usize,
    rho: f64,
    u: [f64; 3],
    inlet: f64,
    f: &mut [f64],
) {
    let p = spec.dims.coords(c);
    match geom.kind_at(c) {
        k if k.is_solid() => f[..L::Q].copy_from_slice(&L::W[..L::Q]),
        CellKind::Inlet => {
            // The profile at the node's position: u_in times its factor there.
            let x: [f64; 3] = std::array::from_fn(|a| spec.origin[a] + spec.spacing * p[a] as f64);
            if let Some(uin) = face_bc(spec, p).find_map(|b| match b {
                FaceBc::Inlet { velocity, profile } => {
                    let k = profile.factor(x) * inlet;
                    Some(velocity.map(|v| v * k))
                }
                _ => None,
            }) {
                for q in 0..L::Q {
                    f[q] += feq::<L, f64>(q, rho, uin) - feq::<L, f64>(q, rho, u);
                }
            }
        }
        CellKind::Outlet => {
            if let Some(r0) = face_bc(spec, p).find_map(|b| match b {
                FaceBc::PressureOutlet { rho } => Some(rho),
                _ => None,
            }) {
                for q in 0..L::Q {
                    f[q] += feq::<L, f64>(q, r0, u) - feq::<L, f64>(q, rho, u);
                }
            }
        }
        _ => {}
    }
}

/// The pre-collision value of direction `q` at cell `c` pulled from `src`:
/// from the neighbour `c - e_q`, or bounced back from a wall or obstacle
/// with Ladd's moving-wall term `2 w_q (e_q . u_w) / c_s^2`: half-way, or
/// for a wall at `delta` of the link Bouzidi, Firdaouss and Lallemand's
/// linear interpolation (2001, their eqs. 5-6 with the moving-wall term):
/// `2 d f*_i(c) + (1 - 2 d) f*_i(c + e_q) + add` for `d < 1/2` (no cell
/// beyond: `f*_i(c) + add`), `(f*_i(c) + (2 d - 1) f*_q(c) + add) / (2 d)`
/// for `d >= 1/2`, with `i = opp q`.
fn pull<L: Lattice>(spec: &GridSpec, geom: &Geometry, src: &[f64], c: usize, q: usize) -> f64 {
    match pull_source(geom, &spec.boundaries.faces, spec.dims.coords(c), L::E[q]) {
        Source::Cell(s) => src[s * L::Q + q],
        Source::BounceBack { velocity, wall, .. } => {
            let i = L::OPP[q];
            let add = 2.0 * L::W[q] * dot(e_of::<L>(q), velocity) / L::CS2;
            match wall {
                Wall::HalfWay => src[c * L::Q + i] + add,
                Wall::At { delta: d, beyond } if d < 0.5 => match beyond {
                    Some(b) => 2.0 * d * src[c * L::Q + i] + (1.0 - 2.0 * d) * src[b * L::Q + i] + add,
                    None => src[c * L::Q + i] + add,
                },
                Wall::At { delta: d, .. } => {
                    (src[c * L::Q + i] + (2.0 * d - 1.0) * src[c * L::Q + q] + add) / (2.0 * d)
                }
            }
        }
    }
}

/// One step of `grid`: pull, collide, boundary operations; nodes listed in
/// `iface` (sorted cells and their pre-collision populations, node-major)
/// take theirs from it instead of the pull.
fn step<L: Lattice>(grid: &mut RefGrid, p: StepF64, iface: Option<(&[u32], &[f64])>) {
    let StepF64 { omega, force, inlet } = p;
    let n = grid.spec.dims.cells();
    let (a, b) = grid.f.split_at_mut(1);
    let (src, dst) = if grid.cur == 0 { (&a[0], &mut b[0]) } else { (&b[0], &mut a[0]) };
    let (spec, geom, field) = (&grid.spec, &grid.geom, grid.field.as_deref());
    let collision = spec.collision;
    dst.par_chunks_mut(L::Q).enumerate().for_each(|(c, out)| {
        let slot = iface.and_then(|(cells, _)| cells.binary_search(&(c as u32)).ok());
        for q in 0..L::Q {
            out[q] = match (slot, iface) {
                (Some(k), Some((_, data))) => data[k * L::Q + q],
                _ => pull::<L>(spec, geom, src, c, q),
            };
        }
        let (rho, u) = collide_cell::<L>(&collision, omega, force_at(force, field, n, c), out);
        after_collision::<L>(spec, geom, c, rho, u, inlet, out);
    });
    grid.cur = 1 - grid.cur;
}

/// A step's parameters in f64.
#[derive(Clone, Copy)]
pub(crate) struct StepF64 {
    omega: f64,
    force: [f64; 3],
    inlet: f64,
}

impl StepF64 {
    pub(crate) fn of<R: Real>(p: &StepParams<R>) -> Self {
        Self { omega: p.omega.to_f64(), force: p.force.map(R::to_f64), inlet: p.inlet.to_f64() }
    }
}

/// Cell-major f64 from a SoA slice of `R` (`q * n + c`).
fn from_soa<L: Lattice, R: Real>(f: &[R], n: usize) -> Vec<f64> {
    let mut out = vec![0.0; L::Q * n];
    for c in 0..n {
        for q in 0..L::Q {
            out[c * L::Q + q] = f[q * n + c].to_f64();
        }
    }
    out
}

/// SoA `R` (`q * n + c`) from cell-major f64.
fn to_soa<L: Lattice, R: Real>(f: &[f64], n: usize) -> Vec<R> {
    let mut out = vec![R::zero(); L::Q * n];
    for c in 0..n {
        for q in 0..L::Q {
            out[q * n + c] = R::from_f64(f[c * L::Q + q]);
        }
    }
    out
}

/// The rest state (`f_q = w_q`) of `n` cells, cell-major.
fn rest<L: Lattice>(n: usize) -> Vec<f64> {
    (0..L::Q * n).map(|i| L::W[i % L::Q]).collect()
}

fn check_geom(spec: &GridSpec, geom: &Geometry) -> Result<()> {
    let n = spec.dims.cells();
    if geom.dims != spec.dims || geom.kind.len() != n || geom.solid_id.len() != n {
        return Err(LbmError::LengthMismatch { what: "geometry", expected: n, got: geom.kind.len() });
    }
    Ok(())
}

impl<L: Lattice, R: Real> Backend for ReferenceBackend<L, R> {
    type Real = R;
    type Lattice = L;
    type Grid = RefGrid;

    fn name(&self) -> String {
        format!("reference (plain f64, {}, {} interface)", L::NAME, R::NAME)
    }

    fn create_grid(&self, spec: &GridSpec, geom: &Geometry) -> Result<RefGrid> {
        spec.validate(L::Q, std::mem::size_of::<f64>(), L::D)?;
        check_geom(spec, geom)?;
        let f0 = rest::<L>(spec.dims.cells());
        Ok(RefGrid { spec: spec.clone(), geom: geom.clone(), f: [f0.clone(), f0], cur: 0, field: None })
    }

    fn set_geometry(&self, grid: &mut RefGrid, geom: &Geometry) -> Result<()> {
        check_geom(&grid.spec, geom)?;
        grid.geom = geom.clone();
        Ok(())
    }

    fn upload_populations(&self, grid: &mut RefGrid, f: &[R]) -> Result<()> {
        let n = grid.spec.dims.cells();
        if f.len() != L::Q * n {
            return Err(LbmError::LengthMismatch { what: "populations", expected: L::Q * n, got: f.len() });
        }
        let v = from_soa::<L, R>(f, n);
        grid.f = [v.clone(), v];
        Ok(())
    }

    fn download_populations(&self, grid: &RefGrid) -> Result<Vec<R>> {
        Ok(to_soa::<L, R>(&grid.f[grid.cur], grid.spec.dims.cells()))
    }

    fn set_force_field(&self, grid: &mut RefGrid, force: Option<&[R]>) -> Result<()> {
        if let Some(f) = force {
            let want = 3 * grid.spec.dims.cells();
            if f.len() != want {
                return Err(LbmError::LengthMismatch { what: "force field", expected: want, got: f.len() });
            }
        }
        grid.field = force.map(|f| f.iter().map(|v| v.to_f64()).collect());
        Ok(())
    }

    fn save_state(&self, grid: &RefGrid) -> Result<GridState<R>> {
        let n = grid.spec.dims.cells();
        Ok(GridState {
            buffers: [to_soa::<L, R>(&grid.f[0], n), to_soa::<L, R>(&grid.f[1], n)],
            current: grid.cur,
            force: self.download_force_field(grid)?,
        })
    }

    fn load_state(&self, grid: &mut RefGrid, s: &GridState<R>) -> Result<()> {
        let n = grid.spec.dims.cells();
        for b in &s.buffers {
            if b.len() != L::Q * n {
                return Err(LbmError::LengthMismatch { what: "saved populations", expected: L::Q * n, got: b.len() });
            }
        }
        if s.current > 1 {
            return Err(invalid("saved current buffer", s.current, "must be 0 or 1"));
        }
        self.set_force_field(grid, s.force.as_deref())?;
        grid.f = [from_soa::<L, R>(&s.buffers[0], n), from_soa::<L, R>(&s.buffers[1], n)];
        grid.cur = s.current;
        Ok(())
    }

    fn download_force_field(&self, grid: &RefGrid) -> Result<Option<Vec<R>>> {
        Ok(grid.field.as_ref().map(|f| f.iter().map(|&v| R::from_f64(v)).collect()))
    }

    fn stream_collide(&self, grid: &mut RefGrid, p: &StepParams<R>) -> Result<()> {
        step::<L>(grid, StepF64::of(p), None);
        Ok(())
    }

    fn macroscopic(&self, grid: &RefGrid) -> Result<MacroFields<R>> {
        let n = grid.spec.dims.cells();
        let (rho, u) = (0..n)
            .map(|c| {
                if grid.geom.kind_at(c).is_solid() {
                    return (R::one(), grid.geom.solid_velocity(c).map(R::from_f64));
                }
                // The stored populations are post-collision: their first moment is rho u + F/2.
                let force = force_at(grid.spec.force, grid.field.as_deref(), n, c);
                let (rho, u) = moments::<L>(grid.cell(L::Q, c), force.map(|v| -v));
                (R::from_f64(rho), u.map(R::from_f64))
            })
            .unzip();
        Ok(MacroFields { rho, u })
    }

    fn diagnostics(&self, grid: &RefGrid) -> Result<Diagnostics> {
        let n = grid.spec.dims.cells();
        let mut d = Diagnostics { min_population: f64::INFINITY, ..Default::default() };
        for c in 0..n {
            if grid.geom.kind_at(c).is_solid() {
                continue;
            }
            let f = grid.cell(L::Q, c);
            let force = force_at(grid.spec.force, grid.field.as_deref(), n, c);
            let (rho, u) = moments::<L>(f, force.map(|v| -v));
            let j = u.map(|v| v * rho);
            if (f.iter().any(|v| !v.is_finite()) || !rho.is_finite()) && d.first_non_finite.is_none() {
                d.first_non_finite = Some(c);
            }
            for &v in f {
                if v < d.min_population {
                    d.min_population = v;
                    d.min_population_cell = c;
                }
            }
            d.mass += rho;
            for a in 0..3 {
                d.momentum[a] += j[a];
            }
            let speed = dot(u, u).sqrt();
            if speed > d.max_speed || (speed.is_nan() && !d.max_speed.is_nan()) {
                d.max_speed = speed;
                d.max_speed_cell = c;
            }
            d.fluid_cells += 1;
        }
        Ok(d)
    }

    fn obstacle_forces(&self, grid: &RefGrid, n: usize) -> Result<Vec<[f64; 3]>> {
        Ok(link_forces::<L>(grid, n, &[], true))
    }

    fn obstacle_forces_excluding(&self, grid: &RefGrid, n: usize, exclude: &[CellBox]) -> Result<Vec<[f64; 3]>> {
        Ok(link_forces::<L>(grid, n, exclude, false))
    }

    fn supports_collision(&self, _: &Collision) -> bool {
        true
    }

    fn refill(&self, grid: &mut RefGrid, cells: &[(u32, [f64; 3])]) -> Result<()> {
        let d = grid.spec.dims;
        let f = &mut grid.f[grid.cur];
        // Every listed cell holds the solid's rest state until it is
        // refilled: none is averaged in (so the order does not matter).
        let listed: std::collections::HashSet<usize> = cells.iter().map(|w| w.0 as usize).collect();
        for &(c, u) in cells {
            let p = d.coords(c as usize);
            let (mut sum, mut count) = (0.0, 0usize);
            for e in &L::E[1..L::Q] {
                let s: [i64; 3] = std::array::from_fn(|a| p[a] as i64 + e[a] as i64);
                if (0..3).any(|a| s[a] < 0 || s[a] >= d.arr()[a] as i64) {
                    continue;
                }
                let j = d.idx(s[0] as usize, s[1] as usize, s[2] as usize);
                // Solid neighbours and those being refilled hold no fluid.
                if grid.geom.kind_at(j).is_solid() || listed.contains(&j) {
                    continue;
                }
                sum += f[j * L::Q..(j + 1) * L::Q].iter().sum::<f64>();
                count += 1;
            }
            let rho = if count > 0 { sum / count as f64 } else { 1.0 };
            for q in 0..L::Q {
                f[c as usize * L::Q + q] = feq::<L, f64>(q, rho, u);
            }
        }
        Ok(())
    }
}

/// Momentum exchange on the bounce-back links of the last step: a link from
/// fluid cell `c` in direction `q` into obstacle `k` sent `f*_i(c)`
/// (`i = opp q`, read in the buffer the step read) and got back what the
/// pull gave (`f*_i(c) + add` half-way, the interpolation otherwise), so
/// the obstacle took `e_i (f*_i + got)`. Without
/// `with_rest` the rest state's part `2 w_i e_i` is left out (gauge form),
/// and links whose fluid cell lies in an `exclude` box are skipped.
fn link_forces<L: Lattice>(grid: &RefGrid, n: usize, exclude: &[CellBox], with_rest: bool) -> Vec<[f64; 3]> {
    let prev = &grid.f[1 - grid.cur];
    let mut out = vec![[0.0; 3]; n];
    let d = grid.spec.dims;
    for c in 0..d.cells() {
        let p = d.coords(c);
        if grid.geom.kind_at(c).is_solid() || exclude.iter().any(|b| b.contains(p)) {
            continue;
        }
        for q in 1..L::Q {
            let Source::BounceBack { obstacle, .. } = pull_source(&grid.geom, &grid.spec.boundaries.faces, p, L::E[q])
            else {
                continue;
            };
            if obstacle == 0 || obstacle as usize > n {
                continue;
            }
            // Sent f*_i(c), got back what the pull gives (half-way or interpolated).
            let i = L::OPP[q];
            let rest = if with_rest { 0.0 } else { L::W[i] };
            let got = pull::<L>(&grid.spec, &grid.geom, prev, c, q);
            let dp = (prev[c * L::Q + i] - rest) + (got - rest);
            let e = e_of::<L>(i);
            for a in 0..3 {
                out[obstacle as usize - 1][a] += e[a] * dp;
            }
        }
    }
    out
}
