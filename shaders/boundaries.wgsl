// Boundary stages outside the step (twin of lbm-core's cpu/boundaries.rs):
// obstacle forces by momentum exchange and the refill of uncovered cells.
//
// obstacle_forces: group 0 grid, group 1 `src` (read; the PREVIOUS
//   populations), group 2 binding 0 force partials, binding 2 the boxes of
//   cells whose links are left out. Launched as
//   (workgroups, obstacles): workgroup (g, k) sums obstacle k's links over a
//   strided share of the cells into partial (k * workgroups + g).
//   Populations are stored shifted, f = g + w, so dP = e (2 g + add) + e 2 w:
//   the first part is summed in f32, the second exactly as integers
//   (36 w = W_NUM), and the host adds both in f64 (or only the first: the
//   gauge form of obstacle_forces_excluding).
// refill: group 0 grid, group 2 binding 1 the cell list, group 3 `pop`
//   (read_write; the current populations).

// Mirrors `ForcePartial` in lbm-gpu/src/uniforms.rs.
struct ForcePartial {
    // Sum of e (2 g + add); w unused.
    dev: vec4<f32>,
    // Sum of e 36 w (exact); w unused.
    rest: vec4<i32>,
}

@group(2) @binding(0) var<storage, read_write> force_partials: array<ForcePartial>;

// Mirrors `ForceExclude` in lbm-gpu/src/uniforms.rs, then `count` boxes as
// (lo, hi) pairs: a box holds the cells with lo <= p < hi on every axis.
struct ForceExclude {
    count: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
    boxes: array<vec4<u32>>,
}

@group(2) @binding(2) var<storage, read> force_exclude: ForceExclude;

fn force_excluded(p: vec3<u32>) -> bool {
    for (var b = 0u; b < force_exclude.count; b++) {
        let lo = force_exclude.boxes[2u * b].xyz;
        let hi = force_exclude.boxes[2u * b + 1u].xyz;
        if (all(p >= lo) && all(p < hi)) {
            return true;
        }
    }
    return false;
}

// Mirrors `RefillCell` in lbm-gpu/src/uniforms.rs.
struct RefillCell {
    cell: u32,
    ux: f32,
    uy: f32,
    uz: f32,
}

struct RefillList {
    count: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
    items: array<RefillCell>,
}

@group(2) @binding(1) var<storage, read> refill_list: RefillList;

const WG_FORCES: u32 = 256u;

var<workgroup> s_force: array<vec3<f32>, WG_FORCES>;
var<workgroup> s_rest: array<vec3<i32>, WG_FORCES>;

// Over every bounce-back link (cell, q) whose source is a solid cell of
// obstacle k: both the population f*_i sent into the wall and the one that
// returns carry momentum, dP = e_i (2 f*_i + add) with i = opp(q).
@compute @workgroup_size(256)
fn obstacle_forces(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let id = wid.y + 1u;
    var acc = vec3<f32>(0.0);
    var rest = vec3<i32>(0);
    let stride = nwg.x * WG_FORCES;
    for (var c = wid.x * WG_FORCES + lid; c < params.cells; c += stride) {
        if (is_solid(cell_kind(c))) {
            continue;
        }
        let p = cell_coords(c);
        if (force_excluded(p)) {
            continue;
        }
        // @unroll
        for (var q = 1u; q < Q; q++) {
            let s = pull_source(q, p);
            if (s.y == 1u && s.x == FACE_SLOTS + id) {
                // Sent f*_i(c), got back the link's bounce-back.
                let i = OPP[q];
                let dp = src_load(i, c) + bounce_back(q, c, p, s.x);
                acc += vec3<f32>(E[i]) * dp;
                rest += E[i] * W_NUM[i];
            }
        }
    }
    s_force[lid] = acc;
    s_rest[lid] = rest;
    workgroupBarrier();
    for (var h = WG_FORCES / 2u; h > 0u; h = h / 2u) {
        if (lid < h) {
            s_force[lid] += s_force[lid + h];
            s_rest[lid] += s_rest[lid + h];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        force_partials[wid.y * nwg.x + wid.x] = ForcePartial(vec4<f32>(s_force[0], 0.0), vec4<i32>(s_rest[0], 0));
    }
}

// Whether cell j is in the refill list (sorted by cell): it holds the
// solid's rest state, not fluid.
fn refill_listed(j: u32) -> bool {
    var lo = 0u;
    var hi = refill_list.count;
    while (lo < hi) {
        let mid = (lo + hi) / 2u;
        let m = refill_list.items[mid].cell;
        if (m == j) {
            return true;
        }
        if (m < j) {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    return false;
}

// Equilibrium at the mean density of the fluid neighbours (inside the grid,
// no wrap) that are not in the list themselves, and the given velocity.
// Sums of shifted populations are density deviations, so the mean is
// rho - 1 directly. No cell reads another's refilled value: one invocation
// per listed cell, as the CPU's order-free refill.
@compute @workgroup_size(64)
fn refill(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = launch_index(wid, nwg, lid, 64u);
    let dims = vec3<i32>(i32(params.nx), i32(params.ny), i32(params.nz));
    if (k < refill_list.count) {
        let item = refill_list.items[k];
        let c = item.cell;
        let p = vec3<i32>(cell_coords(c));
        var sum = 0.0;
        var count = 0u;
        for (var q = 1u; q < Q; q++) {
            let s = p + E[q];
            if (any(s < vec3<i32>(0)) || any(s >= dims)) {
                continue;
            }
            let j = cell_at(vec3<u32>(s));
            if (is_solid(cell_kind(j)) || refill_listed(j)) {
                continue;
            }
            // @unroll
            for (var r = 0u; r < Q; r++) {
                sum += pop_load(r, j);
            }
            count += 1u;
        }
        var rd = 0.0;
        if (count > 0u) {
            rd = sum / f32(count);
        }
        let u = vec3<f32>(item.ux, item.uy, item.uz);
        // @unroll
        for (var q = 0u; q < Q; q++) {
            pop_store(q, c, feq_shifted(q, rd, u));
        }
    }
}
