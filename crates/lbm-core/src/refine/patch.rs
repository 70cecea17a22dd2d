//! Where a patch sits and how it couples to its parent: [`PatchSpec`], the
//! interpolation and coupling modes, `tau_f` (eq. 3), and the checks of a
//! patch against its parent grid ([`fine_spec`], [`check_overlap`]).

use super::to_lattice;
use crate::error::{PatchField, Result, invalid, invalid_patch};
use crate::grid::{Boundaries, Dims, FaceBc, GridSpec};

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
    /// state from the fine solution ([`RefineBackend::restrict`](super::RefineBackend::restrict)).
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
    /// (tri-quadratic, [`mode_stencil`](super::mode_stencil)), no filter.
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
        return Err(invalid_patch(PatchField::Ratio, n, "a refinement ratio must be at least 2"));
    }
    if coarse.dims.nz == 1 {
        return Err(invalid_patch(PatchField::Placement, "2-D coarse grid", "patches are for 3-D grids"));
    }
    let d = p.dims.arr();
    if d.iter().any(|&v| v < 3) {
        return Err(invalid_patch(
            PatchField::Dims,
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
        invalid_patch(
            PatchField::Placement,
            format!("origin {:?}, dims {d:?}, ratio {n}", p.origin),
            format!("axis {a}: {why}"),
        )
    };
    for a in 0..3 {
        let k = origin[a] * 2.0 * nf;
        if !p.origin[a].is_finite() || (k - k.round()).abs() > eps {
            return Err(invalid_patch(
                PatchField::Origin,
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
