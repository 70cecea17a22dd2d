//! Host twins of the structs the shaders read and write. Each is
//! `#[repr(C)]` + `Pod` with the WGSL layout; `tests/shaders.rs` checks the
//! sizes against naga's layouter so the two cannot drift.

use bytemuck::{Pod, Zeroable};
use lbm_core::grid::{Boundaries, Collision, FaceBc, InletProfile};

/// One face of the domain (`FaceBc` in `shaders/shared/common.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct FaceParams {
    /// Wall or inlet velocity (w unused).
    pub vel: [f32; 4],
    /// Boundary code: 0 periodic, 1 wall, 2 inlet, 3 outflow, 4 pressure outlet, 5 interface.
    pub kind: u32,
    /// Outlet density (pressure outlet only).
    pub rho: f32,
    /// Padding to 32 bytes.
    pub pad: [u32; 2],
    /// Inlet profile: lower wall per axis (`InletProfile::Parabolic`'s `lo`; w unused).
    pub lo: [f32; 4],
    /// Inlet profile: upper wall per axis (equal to `lo`: unbounded; w unused).
    pub hi: [f32; 4],
}

impl FaceParams {
    /// The face's condition in shader form (f64 values rounded to f32).
    pub fn from_bc(bc: FaceBc) -> Self {
        let v3 = |v: [f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32, 0.0];
        let (kind, vel, rho) = match bc {
            FaceBc::Periodic => (0, [0.0; 4], 0.0),
            FaceBc::Wall { velocity } => (1, v3(velocity), 0.0),
            FaceBc::Inlet { velocity, .. } => (2, v3(velocity), 0.0),
            FaceBc::Outflow => (3, [0.0; 4], 0.0),
            FaceBc::PressureOutlet { rho } => (4, [0.0; 4], rho as f32),
            FaceBc::Interface => (5, [0.0; 4], 0.0),
        };
        let (lo, hi) = match bc {
            FaceBc::Inlet { profile: InletProfile::Parabolic { lo, hi }, .. } => (v3(lo), v3(hi)),
            _ => ([0.0; 4], [0.0; 4]),
        };
        Self { vel, kind, rho, pad: [0; 2], lo, hi }
    }
}

/// The per-grid uniform (`Params` in `shaders/shared/common.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GridParams {
    /// Cells along x.
    pub nx: u32,
    /// Cells along y.
    pub ny: u32,
    /// Cells along z.
    pub nz: u32,
    /// `nx * ny * nz`.
    pub cells: u32,
    /// Relaxation rate of the step, `1 / tau`.
    pub omega: f32,
    /// 1 when the Guo term is on (step force or force field).
    pub has_force: u32,
    /// 1 when a force field is bound.
    pub has_field: u32,
    /// Collision operator of the grid, a [`collision_code`].
    pub collision: u32,
    /// Uniform force of the step (w unused).
    pub step_force: [f32; 4],
    /// Uniform force of the grid spec, for macroscopic and diagnostics (w unused).
    pub spec_force: [f32; 4],
    /// Position of node 0 (domain units) and the spacing in w: where a node
    /// is, for the inlet profiles.
    pub place: [f32; 4],
    /// TRT's `omega-` for the step's `omega` ([`Collision::omega_minus`],
    /// in f64 and rounded, as the CPU does); unused by the other operators.
    pub omega_minus: f32,
    /// Where the rows of interpolated-wall distances start in the wall
    /// table (floats), `LINK_BASE` in common.wgsl's terms.
    pub link_base: u32,
    /// Factor on every inlet face's velocity this step (`StepParams::inlet`).
    pub inlet: f32,
    /// Padding to 16 bytes.
    pub pad1: u32,
    /// Faces in `Face` order.
    pub faces: [FaceParams; 6],
}

/// `COLL_BGK` in `shaders/shared/common.wgsl`.
pub const COLL_BGK: u32 = 0;
/// `COLL_TRT` in `shaders/shared/common.wgsl`.
pub const COLL_TRT: u32 = 1;
/// `COLL_REG` (regularised BGK) in `shaders/shared/common.wgsl`.
pub const COLL_REG: u32 = 2;

/// The shader code of a collision operator.
pub fn collision_code(c: &Collision) -> u32 {
    match c {
        Collision::Bgk => COLL_BGK,
        Collision::Trt { .. } => COLL_TRT,
        Collision::Regularized => COLL_REG,
    }
}

impl GridParams {
    /// Parameters of a grid of `dims` with `boundaries` and spec force `force`
    /// (BGK; set `collision` and `omega_minus` for the others).
    pub fn new(dims: [usize; 3], boundaries: &Boundaries, force: [f64; 3]) -> Self {
        Self {
            nx: dims[0] as u32,
            ny: dims[1] as u32,
            nz: dims[2] as u32,
            cells: (dims[0] * dims[1] * dims[2]) as u32,
            spec_force: [force[0] as f32, force[1] as f32, force[2] as f32, 0.0],
            faces: boundaries.faces.map(FaceParams::from_bc),
            inlet: 1.0,
            ..Default::default()
        }
    }
}

/// One workgroup's share of the diagnostics (`DiagPartial` in `shaders/diagnostics.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct DiagPartial {
    /// Sum of `rho - 1`.
    pub mass: f32,
    /// Sum of `rho u`, x.
    pub mom_x: f32,
    /// Sum of `rho u`, y.
    pub mom_y: f32,
    /// Sum of `rho u`, z.
    pub mom_z: f32,
    /// Smallest population (NaN left out).
    pub min_population: f32,
    /// Cell of the smallest population (lowest index among equal values;
    /// `u32::MAX` when no value was below +inf).
    pub min_cell: u32,
    /// Largest speed as an ordered key (0: none positive, `u32::MAX`: NaN, else f32 bits).
    pub max_key: u32,
    /// Cell of the largest speed (lowest index among equal keys).
    pub max_cell: u32,
    /// Lowest non-finite cell, `u32::MAX` if none.
    pub first_bad: u32,
    /// Non-solid cells counted.
    pub fluid: u32,
}

/// One entry of the refill list (`RefillCell` in `shaders/boundaries.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RefillCell {
    /// Cell index.
    pub cell: u32,
    /// Wall velocity, x.
    pub ux: f32,
    /// Wall velocity, y.
    pub uy: f32,
    /// Wall velocity, z.
    pub uz: f32,
}

/// Header of the refill list (`RefillList` in `shaders/boundaries.wgsl`), followed by the cells.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RefillHeader {
    /// Number of cells that follow.
    pub count: u32,
    /// Padding to 16 bytes.
    pub pad: [u32; 3],
}

/// One workgroup's share of an obstacle force (`ForcePartial` in `shaders/boundaries.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ForcePartial {
    /// Sum of `e (2 g + add)` over the links, shifted populations `g` (w unused).
    pub dev: [f32; 4],
    /// Sum of `e 36 w` over the links, exact (w unused).
    pub rest: [i32; 4],
}

/// Header of the cell boxes `obstacle_forces` leaves out (`ForceExclude`
/// in `shaders/boundaries.wgsl`); `count` (lo, hi) pairs of `[u32; 4]` follow.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ForceExclude {
    /// Number of boxes.
    pub count: u32,
    /// Padding.
    pub pad: [u32; 3],
}

/// The uniform of a face buffer (`RefineParams` in `shaders/shared/refine.wgsl`);
/// each refinement stage reads the fields it needs.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RefineParams {
    /// Nodes in the layout.
    pub m: u32,
    /// Spatial interpolation: 0 raw populations, 1 moments, 2 filtered
    /// moments (`InterpMode::code`).
    pub mode: u32,
    /// Temporal interpolation: weight of the second buffer.
    pub weight: f32,
    /// Rescaling: `tau_f / (n tau_c)`.
    pub factor: f32,
    /// Rescaling: coefficient of the unscaled Guo part.
    pub force_coef: f32,
    /// Rescaling: 1 when the Guo part is added; fill: 1 when the Guo term is on.
    pub has_force: u32,
    /// Fill: relaxation rate.
    pub omega: f32,
    /// Fill: the fine grid's collision operator ([`collision_code`]).
    /// Rescaling: 0 for the BGK form (eq. 4), 1 for the TRT / regularised
    /// form (`lbm_core::refine::Rescale::trt` or `regularize` set).
    pub model: u32,
    /// Rescaling: coarse force; fill: the step's uniform force (w unused).
    pub force: [f32; 4],
    /// Rescaling (TRT / regularised form): factor on the antisymmetric part.
    pub factor_minus: f32,
    /// Fill: TRT's `omega-` for `omega`.
    pub omega_minus: f32,
    /// Rescaling (TRT / regularised form): 1 to project on the Hermite moments first.
    pub regularize: u32,
    /// Spatial interpolation: 1 to read the source cells as stored
    /// (`TimeLevel::Stored`) instead of pulling them.
    pub stored: u32,
    /// Rescaling (TRT / regularised form): weights of the symmetric and
    /// antisymmetric force parts taken out (coarse, x y) and put back
    /// (fine, z w).
    pub split_force: [f32; 4],
}

/// One of the `STENCIL_LEN` (27) stencil entries of a face node
/// (`lbm_core::refine::mode_stencil`: trilinear padded with weight-0
/// entries, or tri-quadratic; `StencilEntry` in `shaders/shared/refine.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct StencilEntry {
    /// Coarse cell index.
    pub cell: u32,
    /// Weight (0: left out).
    pub w: f32,
}

/// Offset of a patch shift (`ShiftParams` in `shaders/refine_shift.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ShiftParams {
    /// Node `x` takes node `x + by` (w unused).
    pub by: [i32; 4],
}

/// The uniform of `vorticity_force` (`VortParams` in `shaders/vorticity.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct VortParams {
    /// `eps h` of the grid.
    pub eps_h: f32,
    /// Cells of this grid around a solid that get no force (0: solids only).
    pub wall_gap: u32,
    /// Padding to 16 bytes.
    pub pad: [u32; 2],
}
