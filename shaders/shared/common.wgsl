// Shared by every stage (twin of lbm-core's backend.rs `feq_shifted` and geometry.rs
// `pull_source`): the grid uniform, cell flags, wall table, equilibrium and
// the pull rule.
//
// Put in front of this file by lbm-gpu (src/shader.rs): the lattice
// constants Q, E, W, OPP, W_NUM (36 w_q as integers) generated from
// lbm_core::lattice::D3Q19, and the split field bindings with their
// `<name>_load` / `<name>_store` accessors.
//
// Populations are stored shifted by their weights, g_q = f_q - w_q, as the
// CPU backend stores them ("DDF shifting"): round-off stays relative to the
// deviations from rest instead of to w_q. Sums of g give rho - 1.

// One face of the domain. `kind` is a BC_* code; `vel` is the wall or inlet
// velocity, `rho` the outlet density.
struct FaceBc {
    vel: vec4<f32>,
    kind: u32,
    rho: f32,
    pad0: u32,
    pad1: u32,
    // Inlet profile (lbm_core::grid::InletProfile): per axis with lo < hi
    // the factor 4 (x - lo)(hi - x) / (hi - lo)^2; elsewhere 1.
    lo: vec4<f32>,
    hi: vec4<f32>,
}

// Per-grid uniform, rewritten (in order with the recorded passes) when
// omega, the step force or the inlet factor change. Mirrors `GridParams` in lbm-gpu/src/uniforms.rs.
struct Params {
    nx: u32,
    ny: u32,
    nz: u32,
    cells: u32,
    omega: f32,
    // 1 when a uniform step force or a force field acts (Guo term on).
    has_force: u32,
    // 1 when a per-cell force field is bound.
    has_field: u32,
    // Collision operator of the grid (COLL_*).
    collision: u32,
    // Force of this step (StepParams::force); w unused.
    step_force: vec4<f32>,
    // Force of the grid spec, used by macroscopic and diagnostics.
    spec_force: vec4<f32>,
    // Node 0's position (domain units) and, in w, the spacing.
    place: vec4<f32>,
    // TRT's omega- for this step's omega (rounded from f64 on the host).
    omega_minus: f32,
    // Where the rows of wall distances start in `walls` (see below).
    link_base: u32,
    // Factor on every inlet face's velocity this step (an inlet ramp).
    inlet: f32,
    pad3: u32,
    faces: array<FaceBc, 6>,
}

// Collision operators (lbm_core::grid::Collision; lbm-gpu uniforms.rs COLL_*).
const COLL_BGK: u32 = 0u;
const COLL_TRT: u32 = 1u;
const COLL_REG: u32 = 2u;

const KIND_FLUID: u32 = 0u;
const KIND_WALL: u32 = 1u;
const KIND_OBSTACLE: u32 = 2u;
const KIND_INLET: u32 = 3u;
const KIND_OUTLET: u32 = 4u;

const BC_PERIODIC: u32 = 0u;
const BC_WALL: u32 = 1u;
const BC_INLET: u32 = 2u;
const BC_OUTFLOW: u32 = 3u;
const BC_PRESSURE: u32 = 4u;
const BC_INTERFACE: u32 = 5u;

// Wall table: one slot per face (0..6), then one per solid id (6 + id, id 0
// for static wall cells). A slot holds Q Ladd terms and the velocity. From
// params.link_base on: one row of Q wall distances per fluid cell with
// links into an obstacle with interpolated walls (-1: no such link), the
// row number + 1 in bits 8..32 of the fluid cell's word (0: no row).
// A spinning obstacle's slot also holds a flag (1: spinning), its angular
// velocity and axis point in cell coordinates (lbm-core's GridSpin): its
// wall moves with velocity + omega x (x - pivot).
const SLOT_STRIDE: u32 = 32u;
const SLOT_VELOCITY: u32 = 19u;
const SLOT_SPIN: u32 = 22u;
const SLOT_OMEGA: u32 = 24u;
const SLOT_PIVOT: u32 = 28u;
const FACE_SLOTS: u32 = 6u;

const NONE: u32 = 0xffffffffu;

@group(0) @binding(0) var<uniform> params: Params;
// Per cell: kind in bits 0..8; solid id in bits 16..32 of a solid cell,
// wall-distance row + 1 in bits 8..32 of a fluid cell.
@group(0) @binding(1) var<storage, read> cells: array<u32>;
@group(0) @binding(2) var<storage, read> walls: array<f32>;

fn cell_kind(c: u32) -> u32 {
    return cells[c] & 0xffu;
}

fn is_solid(kind: u32) -> bool {
    return kind == KIND_WALL || kind == KIND_OBSTACLE;
}

// Linear cell of an invocation in a 1-D launch folded into x and y
// (x is capped at the workgroup-count limit).
fn launch_index(wid: vec3<u32>, nwg: vec3<u32>, lid: u32, size: u32) -> u32 {
    return (wid.y * nwg.x + wid.x) * size + lid;
}

fn cell_coords(c: u32) -> vec3<u32> {
    return vec3<u32>(c % params.nx, (c / params.nx) % params.ny, c / (params.nx * params.ny));
}

fn cell_at(p: vec3<u32>) -> u32 {
    return p.x + params.nx * (p.y + params.ny * p.z);
}

// Ladd's moving-wall term 2 w_q (e_q . u_w) / c_s^2 of a wall slot, computed
// on the host in f64 exactly as the CPU tables.
fn wall_add(slot: u32, q: u32) -> f32 {
    return walls[slot * SLOT_STRIDE + q];
}

fn slot_velocity(slot: u32) -> vec3<f32> {
    let b = slot * SLOT_STRIDE + SLOT_VELOCITY;
    return vec3<f32>(walls[b], walls[b + 1u], walls[b + 2u]);
}

fn slot_spins(slot: u32) -> bool {
    return walls[slot * SLOT_STRIDE + SLOT_SPIN] != 0.0;
}

// The wall velocity of a slot at the point x (cell coordinates):
// geometry's `wall_velocity`.
fn slot_velocity_at(slot: u32, x: vec3<f32>) -> vec3<f32> {
    let u = slot_velocity(slot);
    if (!slot_spins(slot)) {
        return u;
    }
    let b = slot * SLOT_STRIDE;
    let w = vec3<f32>(walls[b + SLOT_OMEGA], walls[b + SLOT_OMEGA + 1u], walls[b + SLOT_OMEGA + 2u]);
    let o = vec3<f32>(walls[b + SLOT_PIVOT], walls[b + SLOT_PIVOT + 1u], walls[b + SLOT_PIVOT + 2u]);
    return u + cross(w, x - o);
}

// Ladd's term of link q at the wall point x: from the table, or for a
// spinning obstacle 2 w_q (e_q . u_w(x)) / c_s^2 with u_w at x.
fn wall_add_at(slot: u32, q: u32, x: vec3<f32>) -> f32 {
    if (!slot_spins(slot)) {
        return wall_add(slot, q);
    }
    let u = slot_velocity_at(slot, x);
    let e = vec3<f32>(E[q]);
    return 6.0 * W[q] * (e.x * u.x + e.y * u.y + e.z * u.z);
}

// The WGSL references of the equilibrium and Guo's source: every kernel
// calls these three (no stage inlines its own copy), and the device test
// tests/equilibrium_gpu.rs compares them with lbm_core::backend's `feq`,
// `feq_shifted` and `guo_source` on random (rho, u, F).

// Equilibrium (eq. 8): w_q rho (1 + 3 e.u + 4.5 (e.u)^2 - 1.5 u.u), same
// operation order as backend.rs `feq`.
fn feq(q: u32, rho: f32, u: vec3<f32>) -> f32 {
    let e = vec3<f32>(E[q]);
    let eu = e.x * u.x + e.y * u.y + e.z * u.z;
    let usq = u.x * u.x + u.y * u.y + u.z * u.z;
    return W[q] * rho * (1.0 + 3.0 * eu + 4.5 * eu * eu - 1.5 * usq);
}

// Shifted equilibrium f^eq_q - w_q (eq. 8) from rho_dev = rho - 1, same
// operation order as backend.rs `feq_shifted`.
fn feq_shifted(q: u32, rho_dev: f32, u: vec3<f32>) -> f32 {
    let e = vec3<f32>(E[q]);
    let eu = e.x * u.x + e.y * u.y + e.z * u.z;
    let usq = u.x * u.x + u.y * u.y + u.z * u.z;
    return W[q] * (rho_dev + (1.0 + rho_dev) * (3.0 * eu + 4.5 * eu * eu - 1.5 * usq));
}

// Guo's source S_q = w_q [3 (e_q - u) + 9 (e_q . u) e_q] . F (same
// operation order as the CPU's `source`).
fn guo_source(q: u32, u: vec3<f32>, force: vec3<f32>) -> f32 {
    let e = vec3<f32>(E[q]);
    let eu = e.x * u.x + e.y * u.y + e.z * u.z;
    let ef = e.x * force.x + e.y * force.y + e.z * force.z;
    let uf = u.x * force.x + u.y * force.y + u.z * force.z;
    return W[q] * (3.0 * (ef - uf) + 9.0 * eu * ef);
}

// a + s v for a sign s in {-1, 0, 1}, without multiplying (as the CPU's
// moment loops: an infinite v does not turn into NaN where s = 0).
fn add_signed(a: f32, s: i32, v: f32) -> f32 {
    if (s == 1) {
        return a + v;
    }
    if (s == -1) {
        return a - v;
    }
    return a;
}

// Adds +v, -v or nothing per axis, as the CPU moment loops do (no 0 * v, so
// an infinite v does not turn into NaN on an axis it does not touch).
fn accumulate(j: vec3<f32>, e: vec3<i32>, v: f32) -> vec3<f32> {
    var r = j;
    if (e.x == 1) { r.x += v; } else if (e.x == -1) { r.x -= v; }
    if (e.y == 1) { r.y += v; } else if (e.y == -1) { r.y -= v; }
    if (e.z == 1) { r.z += v; } else if (e.z == -1) { r.z -= v; }
    return r;
}

// The pull rule (geometry.rs `pull_source`): where population q of the fluid
// cell at p comes from. Returns (cell, 0) for a streamed source, (slot, 1)
// for a bounce-back: out of the domain through a wall face (the first wall
// axis in x, y, z order), or a solid source cell. Periodic faces wrap, all
// other faces clamp to the boundary row (zero gradient).
fn pull_source(q: u32, p: vec3<u32>) -> vec2<u32> {
    let x = pull_axis(i32(p.x) - E[q].x, i32(p.x), i32(params.nx), 0u);
    let y = pull_axis(i32(p.y) - E[q].y, i32(p.y), i32(params.ny), 2u);
    let z = pull_axis(i32(p.z) - E[q].z, i32(p.z), i32(params.nz), 4u);
    // The first wall axis in x, y, z order gives the wall velocity.
    let wall = select(select(z.y, y.y, y.y != NONE), x.y, x.y != NONE);
    if (wall != NONE) {
        return vec2<u32>(wall, 1u);
    }
    let i = u32(x.x) + params.nx * (u32(y.x) + params.ny * u32(z.x));
    let info = cells[i];
    if (is_solid(info & 0xffu)) {
        return vec2<u32>(FACE_SLOTS + (info >> 16u), 1u);
    }
    return vec2<u32>(i, 0u);
}

// One axis of the pull rule: source coordinate v of a cell at own on an
// axis of n cells whose low face is lo. Returns (coordinate, wall face or
// NONE): periodic faces wrap, wall faces report themselves, others clamp.
fn pull_axis(v: i32, own: i32, n: i32, lo: u32) -> vec2<u32> {
    if (v >= 0 && v < n) {
        return vec2<u32>(u32(v), NONE);
    }
    let face = select(lo, lo + 1u, v >= n);
    let bc = params.faces[face].kind;
    if (bc == BC_PERIODIC) {
        return vec2<u32>(u32(select(v - n, v + n, v < 0)), NONE);
    }
    return vec2<u32>(u32(own), select(NONE, face, bc == BC_WALL));
}

fn on_face(p: vec3<u32>, face: u32) -> bool {
    let a = face / 2u;
    let n = vec3<u32>(params.nx, params.ny, params.nz);
    let layer = select(0u, n[a] - 1u, face % 2u == 1u);
    return p[a] == layer;
}

// First face (in Face order) that p lies on with boundary code bc, or NONE.
fn first_face_with(p: vec3<u32>, bc: u32) -> u32 {
    for (var f = 0u; f < 6u; f++) {
        if (on_face(p, f) && params.faces[f].kind == bc) {
            return f;
        }
    }
    return NONE;
}

// Body force of the grid spec plus the force field, for the moments of
// stored populations (u = (sum f e - F/2) / rho).
fn spec_force_at(c: u32) -> vec3<f32> {
    var f = params.spec_force.xyz;
    if (params.has_field != 0u) {
        f = vec3<f32>(f.x + force_load(0u, c), f.y + force_load(1u, c), f.z + force_load(2u, c));
    }
    return f;
}

// Bit tests: WGSL lets implementations assume finite floats, so NaN and
// infinity are detected on the bit pattern.
fn is_finite_f32(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7f800000u) != 0x7f800000u;
}

fn is_nan_f32(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7fffffffu) > 0x7f800000u;
}

// FaceBc::inlet_velocity_at: the inlet velocity of face `face` at the node p,
// its velocity times the profile's factor at the node's position.
fn inlet_velocity(face: u32, p: vec3<u32>) -> vec3<f32> {
    let fb = params.faces[face];
    let x = params.place.xyz + params.place.w * vec3<f32>(p);
    var k = 1.0;
    for (var a = 0u; a < 3u; a++) {
        let lo = fb.lo[a];
        let hi = fb.hi[a];
        if (hi > lo) {
            k = k * (4.0 * (x[a] - lo) * (hi - x[a]) / ((hi - lo) * (hi - lo)));
        }
    }
    return fb.vel.xyz * k;
}
