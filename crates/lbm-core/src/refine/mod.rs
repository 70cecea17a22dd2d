//! Local refinement (paper sections 3-4): fine grids ("patches") superposed
//! on the coarse grid, one-way coupled coarse-to-fine.
//!
//! - [`PatchSpec`]: where a patch sits, its size and ratio `n`.
//! - [`FaceLayout`]: the patch's interface nodes packed into one buffer
//!   (the paper's boundary texture, Fig. 4).
//! - [`temporal_interp`], [`rescale`] and the backend's `spatial_interp`:
//!   the three transforms, each its own function (eq. 1, 2, 4).
//! - [`RefineBackend`]: the device operations the driver needs.
//! - [`Refined`]: the driver, written once against the trait.
//!
//! Conventions (see `docs/numerics.md`): stored populations are
//! post-collision; the pre-collision populations of time `T + 1` are the
//! pull of the stored state of `T`. Face buffers hold pre-collision values.

mod driver;
mod sampling;

pub use driver::{LiveState, MAX_DEPTH, PatchId, PatchSchedule, Refined, RefinedState, StageTimes, restrict_layout};
pub use sampling::FieldSampler;

use crate::backend::{Backend, StepParams, feq};
use crate::error::{Result, invalid};
use crate::geometry::Geometry;
use crate::grid::{Boundaries, Dims, Face, FaceBc, GridSpec};
use crate::lattice::Lattice;
use crate::real::Real;

/// How coarse values are interpolated onto fine nodes (eq. 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum InterpMode {
    /// The paper's scheme: trilinear interpolation of the raw populations.
    #[default]
    Populations,
    /// Palabos/OpenLB style: interpolate `rho`, `u` and the non-equilibrium
    /// part, then rebuild `f = f^eq(rho, u) + f^neq`. Reproduces linear
    /// velocity fields exactly (raw populations are quadratic in `u`).
    Moments,
    /// As [`InterpMode::Moments`], but the non-equilibrium part of each
    /// stencil cell is first replaced by its mean over the cell and its fluid
    /// lattice neighbours inside the source grid (the cell and up to `q - 1`
    /// others): the filter Lagrava et al. (2012) apply in the fine-to-coarse
    /// restriction to keep high Reynolds numbers stable.
    FilteredMoments,
}

impl InterpMode {
    /// Spatial shader code: 0 populations, 1 moments, 2 filtered moments.
    pub fn code(self) -> u32 {
        match self {
            InterpMode::Populations => 0,
            InterpMode::Moments => 1,
            InterpMode::FilteredMoments => 2,
        }
    }
}

/// Which way a patch and its parent grid exchange information.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Coupling {
    /// The paper's scheme: the parent drives the patch's interface and never
    /// reads the patch (the parent's solution is the same with or without it).
    OneWay,
    /// As one-way, and after each of the parent's steps the parent nodes
    /// inside the patch (one parent cell in from its interface) take their
    /// state from the fine solution ([`RefineBackend::restrict`]).
    #[default]
    TwoWay,
}

impl Coupling {
    /// The scene-file spelling (`"one-way"`, `"two-way"`).
    pub fn name(self) -> &'static str {
        match self {
            Coupling::OneWay => "one-way",
            Coupling::TwoWay => "two-way",
        }
    }
}

/// Which stored state of the coarse grid a transform reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimeLevel {
    /// The previous buffer: its pull gives the pre-collision state of time `T`.
    Previous,
    /// The current buffer: its pull gives the pre-collision state of `T + 1`.
    Current,
    /// The current buffer as it is, not pulled: the state of `T` where the
    /// previous buffer holds no earlier step (a grid at its initial state,
    /// or a patch just filled, whose two buffers are equal; their pull is
    /// already the state of `T + 1`).
    Stored,
}

/// A fine grid superposed on the coarse grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatchSpec {
    /// Position of fine node (0,0,0) in coarse-lattice units. Must be a
    /// multiple of `1/(2n)`: on the fine lattice (multiple of `1/n`), or half
    /// a fine cell off it, which is where a patch meeting a half-way wall
    /// puts its first node so that both grids see the wall at the same place
    /// (`-1/2 + 1/(2n)`).
    pub origin: [f64; 3],
    /// Fine nodes per axis.
    pub dims: Dims,
    /// Refinement ratio `n = dx_c / dx_f >= 2`.
    pub ratio: usize,
    /// Interpolation mode (default: moments; the paper's is [`InterpMode::Populations`]).
    pub mode: InterpMode,
    /// One-way (the paper) or two-way (default) coupling with the parent grid.
    pub coupling: Coupling,
    /// Two-way only: filter the non-equilibrium part before restricting it
    /// (Lagrava et al. 2012; [`InterpMode::FilteredMoments`]). Default off.
    pub filter: bool,
}

impl PatchSpec {
    /// A patch of `dims` fine nodes with node 0 at `origin`, ratio `n`, in
    /// the project's normal mode: two-way coupled, moments interpolated
    /// (tri-quadratic, [`mode_stencil`]), no filter.
    pub fn new(origin: [f64; 3], dims: Dims, ratio: usize) -> Self {
        Self { origin, dims, ratio, mode: InterpMode::Moments, coupling: Coupling::TwoWay, filter: false }
    }
    /// The paper's scheme: one-way coupled, trilinear interpolation of the
    /// raw populations (eq. 2).
    pub fn paper(origin: [f64; 3], dims: Dims, ratio: usize) -> Self {
        Self { mode: InterpMode::Populations, coupling: Coupling::OneWay, ..Self::new(origin, dims, ratio) }
    }
    /// Builder: interpolation mode.
    pub fn with_mode(mut self, mode: InterpMode) -> Self {
        self.mode = mode;
        self
    }
    /// Builder: coupling with the parent grid.
    pub fn with_coupling(mut self, coupling: Coupling) -> Self {
        self.coupling = coupling;
        self
    }
    /// Builder: Lagrava's filter in the restriction (two-way only).
    pub fn with_filter(mut self, filter: bool) -> Self {
        self.filter = filter;
        self
    }
    /// The interpolation mode of the fine-to-coarse restriction: moments
    /// (exact for linear fields), filtered if asked.
    pub fn restrict_mode(&self) -> InterpMode {
        if self.filter { InterpMode::FilteredMoments } else { InterpMode::Moments }
    }
    /// Upper corner (last fine node) in coarse units.
    pub fn max_corner(&self) -> [f64; 3] {
        let d = self.dims.arr();
        std::array::from_fn(|a| self.origin[a] + (d[a] as f64 - 1.0) / self.ratio as f64)
    }
    /// Whether domain point `p` lies inside the patch's box.
    pub fn contains(&self, p: [f64; 3]) -> bool {
        let hi = self.max_corner();
        (0..3).all(|a| p[a] >= self.origin[a] - 1e-12 && p[a] <= hi[a] + 1e-12)
    }
}

/// `tau_f = n (tau_c - 1/2) + 1/2` (eq. 3): the same viscosity on both grids.
pub fn tau_fine(tau_c: f64, n: usize) -> f64 {
    n as f64 * (tau_c - 0.5) + 0.5
}

/// The Filippova-Haenel factor on pre-collision populations, `tau_f / (n tau_c)` (eq. 4).
pub fn rescale_factor(tau_c: f64, n: usize) -> f64 {
    tau_fine(tau_c, n) / (n as f64 * tau_c)
}

/// Checks a patch against its parent grid (the coarse grid, or the patch it
/// is nested in); returns the fine grid's spec: spacing `h_parent / n`,
/// `tau_f` (eq. 3), force `F/n`, and per face either the parent's condition
/// (a face that meets a non-periodic domain face, with its first node half a
/// fine cell inside the wall; or a periodic axis the patch spans whole) or
/// [`FaceBc::Interface`]. Positions are checked in the parent's lattice
/// units (the domain's for the coarse grid). A patch nested in another must
/// keep one parent cell away from the parent's interface faces.
pub fn fine_spec(coarse: &GridSpec, p: &PatchSpec) -> Result<GridSpec> {
    let n = p.ratio;
    if n < 2 {
        return Err(invalid("patch.ratio", n, "a refinement ratio must be at least 2"));
    }
    if coarse.dims.nz == 1 {
        return Err(invalid("patch", "2-D coarse grid", "patches are for 3-D grids"));
    }
    let d = p.dims.arr();
    if d.iter().any(|&v| v < 3) {
        return Err(invalid(
            "patch.dims",
            format!("{d:?}"),
            "a patch needs at least 3 fine nodes per axis (interface, interior, interface)",
        ));
    }
    let nc = coarse.dims.arr();
    let nf = n as f64;
    // The patch in the parent's lattice units (identical numbers on the coarse grid).
    let origin = to_lattice(coarse, p.origin);
    let hi: [f64; 3] = std::array::from_fn(|a| origin[a] + (d[a] as f64 - 1.0) / nf);
    let wall = -0.5 + 0.5 / nf;
    let eps = 1e-9;
    // The coarse grid is the only one at origin 0 with spacing 1.
    let parent = if coarse.spacing == 1.0 && coarse.origin == [0.0; 3] { "coarse" } else { "parent" };
    let mut faces = [FaceBc::Interface; 6];
    let out_of = |a: usize, why: String| {
        invalid("patch", format!("origin {:?}, dims {d:?}, ratio {n}", p.origin), format!("axis {a}: {why}"))
    };
    for a in 0..3 {
        let k = origin[a] * 2.0 * nf;
        if !p.origin[a].is_finite() || (k - k.round()).abs() > eps {
            return Err(invalid(
                "patch.origin",
                format!("{:?}", p.origin),
                format!("axis {a}: must be a multiple of 1/(2n) = {} {parent} cells", 0.5 / nf),
            ));
        }
        let top = nc[a] as f64 - 1.0;
        if coarse.boundaries.periodic_axis(a) {
            if d[a] == n * nc[a] {
                faces[2 * a] = FaceBc::Periodic;
                faces[2 * a + 1] = FaceBc::Periodic;
            } else if origin[a] < -eps || hi[a] > top + 1.0 - 1.0 / nf + eps {
                return Err(out_of(
                    a,
                    format!("nodes span [{}, {}] outside the periodic domain [0, {}]", origin[a], hi[a], top + 1.0),
                ));
            }
            continue;
        }
        for (s, (pos, wall_pos, inside)) in
            [(origin[a], wall, origin[a] >= -eps), (hi[a], top - wall, hi[a] <= top + eps)].into_iter().enumerate()
        {
            let parent_face = coarse.boundaries.faces[2 * a + s];
            if parent_face == FaceBc::Interface {
                // Nested: the child's interface stencils must not lean on the
                // parent's own interface layer.
                let (lo_ok, hi_ok) = (origin[a] >= 1.0 - eps, hi[a] <= top - 1.0 + eps);
                if (s == 0 && !lo_ok) || (s == 1 && !hi_ok) {
                    return Err(out_of(
                        a,
                        format!(
                            "nodes span [{}, {}] in parent cells; a nested patch must stay at least one parent cell inside the parent's interface [1, {}]",
                            origin[a],
                            hi[a],
                            top - 1.0
                        ),
                    ));
                }
                continue;
            }
            if inside {
                continue;
            }
            if (pos - wall_pos).abs() > eps {
                return Err(out_of(
                    a,
                    format!(
                        "node at {pos} lies outside the {parent} nodes [0, {top}]; a patch meeting the domain face puts its node at {wall_pos}"
                    ),
                ));
            }
            faces[2 * a + s] = parent_face;
        }
    }
    Ok(GridSpec {
        dims: p.dims,
        origin: p.origin,
        spacing: coarse.spacing / nf,
        tau: tau_fine(coarse.tau, n),
        force: coarse.force.map(|f| f / nf),
        boundaries: Boundaries { faces },
        collision: coarse.collision,
    })
}

/// Rejects patches whose boxes overlap.
pub fn check_overlap(patches: &[PatchSpec]) -> Result<()> {
    for i in 0..patches.len() {
        for j in i + 1..patches.len() {
            let (a, b) = (&patches[i], &patches[j]);
            let (ah, bh) = (a.max_corner(), b.max_corner());
            if (0..3).all(|k| a.origin[k] <= bh[k] && b.origin[k] <= ah[k]) {
                return Err(invalid("patches", format!("{i} and {j}"), "patch boxes overlap"));
            }
        }
    }
    Ok(())
}

/// The interface nodes of a patch (its outermost layer, less the faces that
/// meet the domain boundary), packed into one buffer of `m` nodes: the
/// paper's boundary texture. Buffers over a layout are SoA: `q * m + k`.
#[derive(Clone, Debug, PartialEq)]
pub struct FaceLayout {
    /// Fine grid dimensions.
    pub dims: Dims,
    /// Fine cell index of each interface node, in increasing order.
    pub cells: Vec<u32>,
    /// Each node's position in coarse units.
    pub positions: Vec<[f64; 3]>,
    /// Per fine row (`y + ny z`), offsets into `cells` (`rows + 1`).
    pub row_start: Vec<u32>,
}

impl FaceLayout {
    /// The interface nodes of a fine grid with spec `fine` (from [`fine_spec`]).
    pub fn interface(fine: &GridSpec) -> Self {
        let d = fine.dims;
        let n = d.arr();
        let faces = fine.boundaries.faces;
        Self::from_cells(fine, |c| {
            (0..3).any(|a| {
                (c[a] == 0 && faces[2 * a] == FaceBc::Interface)
                    || (c[a] == n[a] - 1 && faces[2 * a + 1] == FaceBc::Interface)
            })
        })
    }

    /// All nodes of `fine` for which `pick` holds (used to fill a patch).
    pub fn from_cells(fine: &GridSpec, pick: impl Fn([usize; 3]) -> bool) -> Self {
        let d = fine.dims;
        let mut l = Self { dims: d, cells: vec![], positions: vec![], row_start: vec![0] };
        for z in 0..d.nz {
            for y in 0..d.ny {
                for x in 0..d.nx {
                    if pick([x, y, z]) {
                        l.cells.push(d.idx(x, y, z) as u32);
                        l.positions.push([
                            fine.origin[0] + fine.spacing * x as f64,
                            fine.origin[1] + fine.spacing * y as f64,
                            fine.origin[2] + fine.spacing * z as f64,
                        ]);
                    }
                }
                l.row_start.push(l.cells.len() as u32);
            }
        }
        l
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.cells.len()
    }
    /// True if there are none.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }
}

/// Trilinear stencil of a domain point on a grid (the coarse grid, or a
/// patch as the source of a nested patch or of a restriction): 8 cell indices
/// and weights (eq. 2). The point is mapped to the grid's lattice by its
/// origin and spacing (exactly the point itself on the coarse grid). Periodic
/// axes wrap; elsewhere a point outside the node range extrapolates linearly
/// from the two boundary nodes.
pub fn stencil(grid: &GridSpec, p: [f64; 3]) -> [(usize, f64); 8] {
    lattice_stencil(grid, to_lattice(grid, p))
}

/// Domain point `p` in the lattice coordinates of `grid` (node `i` at `i`).
pub fn to_lattice(grid: &GridSpec, p: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|a| (p[a] - grid.origin[a]) / grid.spacing)
}

fn lattice_stencil(grid: &GridSpec, p: [f64; 3]) -> [(usize, f64); 8] {
    let n = grid.dims.arr();
    let mut idx = [[0usize; 2]; 3];
    let mut t = [0.0f64; 3];
    for a in 0..3 {
        if n[a] == 1 {
            idx[a] = [0, 0];
            t[a] = 0.0;
            continue;
        }
        if grid.boundaries.periodic_axis(a) {
            let f = p[a].floor();
            let i0 = (f as i64).rem_euclid(n[a] as i64) as usize;
            idx[a] = [i0, (i0 + 1) % n[a]];
            t[a] = p[a] - f;
        } else {
            let i0 = (p[a].floor().max(0.0) as usize).min(n[a] - 2);
            idx[a] = [i0, i0 + 1];
            t[a] = p[a] - i0 as f64;
        }
    }
    std::array::from_fn(|k| {
        let (bx, by, bz) = (k & 1, (k >> 1) & 1, (k >> 2) & 1);
        let w = (if bx == 1 { t[0] } else { 1.0 - t[0] })
            * (if by == 1 { t[1] } else { 1.0 - t[1] })
            * (if bz == 1 { t[2] } else { 1.0 - t[2] });
        (grid.dims.idx(idx[0][bx], idx[1][by], idx[2][bz]), w)
    })
}

/// Drops solid stencil nodes and renormalises the remaining weights; where
/// a point extrapolates and a node is solid, falls back to clamped weights.
/// Returns `None` when no fluid node is left (the fine node is then solid).
pub fn fluid_stencil(grid: &GridSpec, geom: &Geometry, p: [f64; 3]) -> Option<[(usize, f64); 8]> {
    let x = to_lattice(grid, p);
    let mut s = lattice_stencil(grid, x);
    let solid = |c: usize| geom.kind_at(c).is_solid();
    if s.iter().all(|&(c, _)| !solid(c)) {
        return Some(s);
    }
    if s.iter().any(|&(_, w)| w < 0.0) {
        let n = grid.dims.arr();
        let q: [f64; 3] = std::array::from_fn(|a| x[a].clamp(0.0, n[a] as f64 - 1.0));
        s = lattice_stencil(grid, q);
    }
    let sum: f64 = s.iter().filter(|&&(c, _)| !solid(c)).map(|&(_, w)| w).sum();
    if sum <= 1e-12 {
        return None;
    }
    for e in s.iter_mut() {
        e.1 = if solid(e.0) { 0.0 } else { e.1 / sum };
    }
    Some(s)
}

/// Entries of a [`mode_stencil`]: 27 for tri-quadratic interpolation (a
/// trilinear stencil fills the first 8, the rest have weight 0).
pub const STENCIL_LEN: usize = 27;

/// Cell indices and weights of one interpolated point; weight 0 = unused.
pub type Stencil = [(usize, f64); STENCIL_LEN];

/// The stencil that `mode` interpolates with at domain point `p` of `grid`:
/// trilinear for the paper's [`InterpMode::Populations`] (eq. 2), and for
/// the moment modes tri-quadratic Lagrange interpolation over the 3x3x3
/// nodes around the nearest node (exact for quadratic fields: trilinear
/// interpolation of a parabolic profile falls short by `u'' h^2 / 8`, and
/// under two-way coupling that shortfall is fed back into the parent every
/// step). Where any of the 27 nodes is solid the moment modes fall back to
/// [`fluid_stencil`]. `None` when no fluid node is left.
pub fn mode_stencil(mode: InterpMode, grid: &GridSpec, geom: &Geometry, p: [f64; 3]) -> Option<Stencil> {
    let pad = |s: [(usize, f64); 8]| -> Stencil { std::array::from_fn(|k| if k < 8 { s[k] } else { (0, 0.0) }) };
    if mode == InterpMode::Populations {
        return fluid_stencil(grid, geom, p).map(pad);
    }
    let q = quadratic_stencil(grid, to_lattice(grid, p));
    if q.iter().all(|&(c, w)| w == 0.0 || !geom.kind_at(c).is_solid()) {
        Some(q)
    } else {
        fluid_stencil(grid, geom, p).map(pad)
    }
}

/// Tri-quadratic Lagrange weights at lattice point `x` over the nodes
/// `c - 1, c, c + 1` per axis, `c` the nearest node (moved inward at a
/// non-periodic edge, where the weights extrapolate); linear on an axis of 2
/// nodes and constant on an axis of 1 (the other axes stay quadratic).
fn quadratic_stencil(grid: &GridSpec, x: [f64; 3]) -> Stencil {
    let n = grid.dims.arr();
    let mut idx = [[0usize; 3]; 3];
    let mut w = [[0.0f64; 3]; 3];
    for a in 0..3 {
        if n[a] < 3 {
            // Too few nodes for three: linear on this axis alone (one node:
            // weight 1), quadratic on the others.
            let (i0, t) = if n[a] == 1 {
                (0, 0.0)
            } else if grid.boundaries.periodic_axis(a) {
                let f = x[a].floor();
                ((f as i64).rem_euclid(2) as usize, x[a] - f)
            } else {
                (0, x[a])
            };
            idx[a] = [i0, (i0 + 1) % n[a], i0];
            w[a] = [1.0 - t, t, 0.0];
            continue;
        }
        let c = x[a].round();
        let (centre, s) = if grid.boundaries.periodic_axis(a) {
            (c as i64, x[a] - c)
        } else {
            let cc = c.clamp(1.0, n[a] as f64 - 2.0);
            (cc as i64, x[a] - cc)
        };
        for (k, d) in [-1i64, 0, 1].into_iter().enumerate() {
            idx[a][k] = (centre + d).rem_euclid(n[a] as i64) as usize;
        }
        w[a] = [0.5 * s * (s - 1.0), 1.0 - s * s, 0.5 * s * (s + 1.0)];
    }
    std::array::from_fn(|k| {
        let (i, j, l) = (k % 3, (k / 3) % 3, k / 9);
        (grid.dims.idx(idx[0][i], idx[1][j], idx[2][l]), w[0][i] * w[1][j] * w[2][l])
    })
}

/// The cells whose non-equilibrium parts [`InterpMode::FilteredMoments`]
/// averages for stencil cell `c`: `c` itself, then each neighbour `c + e_q`
/// (`q = 1..Q`) that lies inside the grid (no wrapping) and is not solid.
pub fn filter_cells<L: Lattice>(grid: &GridSpec, geom: &Geometry, c: usize) -> Vec<usize> {
    let d = grid.dims;
    let p = d.coords(c);
    let n = d.arr();
    let mut out = vec![c];
    for q in 1..L::Q {
        let e = L::E[q];
        let s: [i64; 3] = std::array::from_fn(|a| p[a] as i64 + e[a] as i64);
        if (0..3).all(|a| s[a] >= 0 && s[a] < n[a] as i64) {
            let nc = d.idx(s[0] as usize, s[1] as usize, s[2] as usize);
            if !geom.kind_at(nc).is_solid() {
                out.push(nc);
            }
        }
    }
    out
}

/// Temporal interpolation (eq. 1): `out = (1 - w) a + w b`, with `w = k/n`
/// for fine substep `k` of `n`.
pub fn temporal_interp<R: Real>(a: &[R], b: &[R], w: R, out: &mut [R]) {
    let w0 = R::one() - w;
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        *o = w0 * x + w * y;
    }
}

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

/// TRT and regularised rescaling, node by node (see [`TrtRescale`] and
/// [`Rescale::regularize`]); the force parts are split off first and rebuilt
/// for the fine grid.
fn rescale_general<L: Lattice, R: Real>(face: &mut [R], m: usize, r: &Rescale, shift: &[R]) {
    let q_n = L::Q;
    let force = r.force;
    let (fm, cf, ff) = r.general_weights();
    for k in 0..m {
        let f: Vec<f64> = (0..q_n).map(|q| (face[q * m + k] + shift[q]).to_f64()).collect();
        let rho: f64 = f.iter().sum();
        let u: [f64; 3] =
            std::array::from_fn(|a| ((0..q_n).map(|q| L::E[q][a] as f64 * f[q]).sum::<f64>() + 0.5 * force[a]) / rho);
        let feq_q = |q: usize| feq::<L, f64>(q, rho, u);
        let src = |q: usize| {
            let e = L::E[q].map(|v| v as f64);
            let eu: f64 = (0..3).map(|a| e[a] * u[a]).sum();
            let ef: f64 = (0..3).map(|a| e[a] * force[a]).sum();
            let uf: f64 = (0..3).map(|a| u[a] * force[a]).sum();
            L::W[q] * (3.0 * (ef - uf) + 9.0 * eu * ef)
        };
        // Non-equilibrium part without its force parts (coarse weights).
        let mut neq: Vec<f64> = vec![0.0; q_n];
        let mut s_plus = vec![0.0; q_n];
        let mut s_minus = vec![0.0; q_n];
        for q in 0..q_n {
            let o = L::OPP[q];
            s_plus[q] = 0.5 * (src(q) + src(o));
            s_minus[q] = 0.5 * (src(q) - src(o));
            neq[q] = f[q] - feq_q(q) - cf[0] * s_plus[q] - cf[1] * s_minus[q];
        }
        if r.regularize {
            // Project on w_q [e_q . m / c_s^2 + Q_q : Pi / (2 c_s^4)], the first- and
            // second-order Hermite parts (m = sum e neq, Pi = sum e e neq).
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
            let v = feq_q(q) + r.factor * np + fm * nm + ff[0] * s_plus[q] + ff[1] * s_minus[q];
            face[q * m + k] = R::from_f64(v) - shift[q];
        }
    }
}

/// The device operations of the refinement driver, beside [`Backend`].
pub trait RefineBackend: Backend {
    /// A device buffer of pre-collision populations on a [`FaceLayout`].
    type FaceBuffer: Send;

    /// Allocates a face buffer over `layout`, zero-initialised.
    fn create_face_buffer(&self, layout: &FaceLayout) -> Result<Self::FaceBuffer>;
    /// Uploads plain populations (SoA over the layout's nodes).
    fn upload_face(&self, face: &mut Self::FaceBuffer, f: &[Self::Real]) -> Result<()>;
    /// Downloads plain populations.
    fn download_face(&self, face: &Self::FaceBuffer) -> Result<Vec<Self::Real>>;
    /// The face buffer's values exactly as the backend stores them (for
    /// checkpoints; [`RefineBackend::load_face`] restores them bit for bit).
    fn save_face(&self, face: &Self::FaceBuffer) -> Result<Vec<Self::Real>>;
    /// Restores what [`RefineBackend::save_face`] returned.
    fn load_face(&self, face: &mut Self::FaceBuffer, raw: &[Self::Real]) -> Result<()>;

    /// Spatial interpolation (eq. 2): pre-collision coarse populations at
    /// `level`, trilinearly interpolated at every node of `face`'s layout
    /// (solid coarse nodes left out, weights renormalised). `mode` picks raw
    /// populations or moments; `coarse_force` is the coarse uniform force
    /// (for `u` in moment mode).
    fn spatial_interp(
        &self,
        coarse: &Self::Grid,
        level: TimeLevel,
        mode: InterpMode,
        face: &mut Self::FaceBuffer,
    ) -> Result<()>;

    /// Temporal interpolation (eq. 1): `out = (1 - w) a + w b`.
    fn temporal_interp(
        &self,
        a: &Self::FaceBuffer,
        b: &Self::FaceBuffer,
        w: f64,
        out: &mut Self::FaceBuffer,
    ) -> Result<()>;

    /// Rescaling (eq. 4) in place, see [`rescale`].
    fn rescale(&self, face: &mut Self::FaceBuffer, r: &Rescale) -> Result<()>;

    /// One fine stream-collide step in which the interface nodes take their
    /// pre-collision populations from `iface` (a rescaled face buffer over
    /// the grid's interface layout).
    fn stream_collide_patch(
        &self,
        fine: &mut Self::Grid,
        iface: &Self::FaceBuffer,
        p: &StepParams<Self::Real>,
    ) -> Result<()>;

    /// Writes the nodes of `face`'s layout into the fine grid's stored state
    /// as the post-collision populations of their (pre-collision) values:
    /// one collision with `p` and the fine grid's operator. Used to start a patch and to fill the slab
    /// a moving patch uncovers, after `spatial_interp` and `rescale`.
    fn fill_patch(&self, fine: &mut Self::Grid, face: &Self::FaceBuffer, p: &StepParams<Self::Real>) -> Result<()>;

    /// Moves the fine grid's data by `by` cells: afterwards node `x` holds
    /// what node `x + by` held (the patch moved by `+by` fine cells), and the
    /// grid's origin has moved by `by` times its spacing (so stencils of a
    /// nested patch or a restriction that read this grid see it where it is).
    /// Nodes with no source keep stale values and must be filled.
    fn shift_patch(&self, fine: &mut Self::Grid, by: [i32; 3]) -> Result<()>;

    /// As [`RefineBackend::fill_patch`], into the grid's current buffer
    /// only (its previous buffer keeps the step before): the last stage of
    /// the restriction. An error if `face`'s layout is not over `grid`.
    fn fill_current(&self, grid: &mut Self::Grid, face: &Self::FaceBuffer, p: &StepParams<Self::Real>) -> Result<()>;

    /// Fine-to-coarse restriction (two-way coupling). `target`'s layout is
    /// over the coarse (parent) grid: its cells are the coarse nodes to
    /// overwrite, its positions their domain positions. For each node:
    /// the fine grid's pre-collision populations of its current time (the
    /// pull of its previous buffer, [`TimeLevel::Previous`]) interpolated at
    /// the node with `mode` (moments, or filtered moments: the spatial
    /// transform with the fine grid as source), rescaled with `r`
    /// ([`Rescale::fine_to_coarse`]), collided once with `p` and the coarse
    /// grid's operator, and written into the coarse grid's current buffer
    /// only ([`RefineBackend::fill_current`]).
    fn restrict(
        &self,
        fine: &Self::Grid,
        mode: InterpMode,
        r: &Rescale,
        coarse: &mut Self::Grid,
        target: &mut Self::FaceBuffer,
        p: &StepParams<Self::Real>,
    ) -> Result<()> {
        self.spatial_interp(fine, TimeLevel::Previous, mode, target)?;
        self.rescale(target, r)?;
        self.fill_current(coarse, target, p)
    }
}

/// Per-direction values to add to stored populations to get plain ones.
pub fn shift_of<L: Lattice, R: Real>(shifted: bool) -> Vec<R> {
    (0..L::Q).map(|q| if shifted { R::from_f64(L::W[q]) } else { R::zero() }).collect()
}

/// Faces of a patch that are interfaces, by name (for messages and summaries).
pub fn interface_faces(fine: &GridSpec) -> Vec<&'static str> {
    Face::ALL.iter().filter(|f| fine.boundaries.get(**f) == FaceBc::Interface).map(|f| f.name()).collect()
}
