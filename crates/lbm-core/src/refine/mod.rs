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
mod patch;
mod rescale;
mod sampling;
mod stencil;

pub use driver::{
    LiveState, MAX_DEPTH, PatchId, PatchSchedule, Refined, RefinedState, StageTimes, check_depth, check_follow,
    force_to_coarse, restrict_layout,
};
pub use patch::{Coupling, InterpMode, PatchSpec, check_overlap, fine_spec, rescale_factor, tau_fine};
pub use rescale::{Rescale, TrtRescale, rescale};
pub use sampling::FieldSampler;
pub use stencil::{
    STENCIL_LEN, Stencil, filter_cells, filter_cells_into, fluid_stencil, mode_stencil, stencil, to_lattice,
};

use crate::backend::{Backend, StepParams};
use crate::error::Result;
use crate::grid::{Dims, Face, FaceBc, GridSpec};
use crate::lattice::Lattice;
use crate::real::Real;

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

/// Temporal interpolation (eq. 1): `out = (1 - w) a + w b`, with `w = k/n`
/// for fine substep `k` of `n`.
pub fn temporal_interp<R: Real>(a: &[R], b: &[R], w: R, out: &mut [R]) {
    let w0 = R::one() - w;
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        *o = w0 * x + w * y;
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
