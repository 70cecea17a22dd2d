// Boundary stages outside the step (twin of lbm-core's cpu/boundaries.rs):
// obstacle forces by momentum exchange and the refill of uncovered cells.
//
// obstacle_forces: group 0 grid, group 1 `src` (read; the PREVIOUS
//   populations), group 2 binding 0 force partials. Launched as
//   (workgroups, obstacles): workgroup (g, k) sums obstacle k's links over a
//   strided share of the cells into partial (k * workgroups + g).
// refill: group 0 grid, group 2 binding 1 the cell list, group 3 `pop`
//   (read_write; the current populations).

@group(2) @binding(0) var<storage, read_write> force_partials: array<vec4<f32>>;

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
    let stride = nwg.x * WG_FORCES;
    for (var c = wid.x * WG_FORCES + lid; c < params.cells; c += stride) {
        if (is_solid(cell_kind(c))) {
            continue;
        }
        let p = cell_coords(c);
        for (var q = 1u; q < Q; q++) {
            let s = pull_source(q, p);
            if (s.y == 1u && s.x == FACE_SLOTS + id) {
                let i = OPP[q];
                let dp = 2.0 * src_load(i, c) + wall_add(s.x, q);
                acc += vec3<f32>(E[i]) * dp;
            }
        }
    }
    s_force[lid] = acc;
    workgroupBarrier();
    for (var h = WG_FORCES / 2u; h > 0u; h = h / 2u) {
        if (lid < h) {
            s_force[lid] += s_force[lid + h];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        force_partials[wid.y * nwg.x + wid.x] = vec4<f32>(s_force[0], 0.0);
    }
}

// Equilibrium at the mean density of the fluid neighbours (inside the grid,
// no wrap) and the given velocity. One invocation walks the list in order,
// so a cell sees the refilled values of the cells before it, as on the CPU.
@compute @workgroup_size(1)
fn refill() {
    let dims = vec3<i32>(i32(params.nx), i32(params.ny), i32(params.nz));
    for (var k = 0u; k < refill_list.count; k++) {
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
            if (is_solid(cell_kind(j))) {
                continue;
            }
            for (var r = 0u; r < Q; r++) {
                sum += pop_load(r, j);
            }
            count += 1u;
        }
        var rho = 1.0;
        if (count > 0u) {
            rho = sum / f32(count);
        }
        let u = vec3<f32>(item.ux, item.uy, item.uz);
        for (var q = 0u; q < Q; q++) {
            pop_store(q, c, feq(q, rho, u));
        }
    }
}
