// Shared by the refinement stages (refine_*.wgsl, stream_collide_patch.wgsl):
// the face buffer being written or read, bound as group 3.
//
// A face buffer holds pre-collision populations of the m nodes of a
// FaceLayout, SoA `q * m + k`, shifted by w_q like the grids. Beside it:
// the fine cell of each node and, for spatial interpolation, 27 source
// stencil cells with their weights per node (computed on the host with
// lbm_core::refine::mode_stencil for the interpolation mode: trilinear in
// the first 8 entries for raw populations, tri-quadratic over 3x3x3 nodes
// for the moment modes; weight 0 = left out).

// Mirrors `RefineParams` in lbm-gpu/src/uniforms.rs. One uniform per face
// buffer; each stage reads the fields it needs.
struct RefineParams {
    // Nodes in the layout.
    m: u32,
    // Spatial: 0 raw populations, 1 moments, 2 filtered moments
    // (lbm_core::refine::InterpMode::code). Not read by the shaders: each
    // mode has its own entry point (refine_spatial.wgsl).
    mode: u32,
    // Temporal: weight w of the second buffer.
    weight: f32,
    // Rescale: tau_f / (n tau_c).
    factor: f32,
    // Rescale: coefficient of the unscaled Guo part.
    force_coef: f32,
    // Rescale: 1 when the Guo part is added. Fill: 1 when the Guo term is on.
    has_force: u32,
    // Fill: relaxation rate of the collision.
    omega: f32,
    // Fill: the fine grid's collision operator (COLL_*). Rescale: 0 the BGK
    // form, 1 the TRT / regularised form.
    model: u32,
    // Rescale: coarse force. Fill: the step's uniform force. w unused.
    force: vec4<f32>,
    // Rescale (TRT / regularised form): factor on the antisymmetric part.
    factor_minus: f32,
    // Fill: TRT's omega-.
    omega_minus: f32,
    // Rescale (TRT / regularised form): 1 to project on the Hermite moments.
    regularize: u32,
    // Spatial: 1 reads the source cells as stored (TimeLevel::Stored), not pulled.
    stored: u32,
    // Rescale (TRT / regularised form): weights of the symmetric and
    // antisymmetric force parts, coarse (x, y) and fine (z, w).
    split_force: vec4<f32>,
}

// Mirrors `StencilEntry` in lbm-gpu/src/uniforms.rs.
struct StencilEntry {
    cell: u32,
    w: f32,
}

const WG_FACE: u32 = 64u;

// Stencil entries per node (lbm_core::refine::STENCIL_LEN).
const STENCIL_LEN: u32 = 27u;

// Entries a trilinear (mode 0) stencil fills: mode_stencil pads
// lbm_core::refine::fluid_stencil's 8 with weight-0 entries.
const TRILINEAR_LEN: u32 = 8u;

@group(3) @binding(0) var<uniform> face_params: RefineParams;
@group(3) @binding(1) var<storage, read_write> face: array<f32>;
@group(3) @binding(2) var<storage, read> face_cells: array<u32>;
@group(3) @binding(3) var<storage, read> stencils: array<StencilEntry>;
