// Moving a patch (twin of shift_patch in lbm-core's cpu/refine.rs): node x
// takes what node x + by held; nodes whose source lies outside keep their
// values (the driver fills them from the coarse grid next).
//
// Bindings: group 0 the fine grid, group 1 `src` (a copy of the buffer
// before the move), group 2 `dst` (the buffer itself), group 3 binding 0
// the offset. One invocation per cell; the host runs it once per buffer.

// Mirrors `ShiftParams` in lbm-gpu/src/uniforms.rs.
struct ShiftParams {
    // Offset in cells; w unused.
    by: vec4<i32>,
}

@group(3) @binding(0) var<uniform> shift: ShiftParams;

const WG_SHIFT: u32 = 64u;

@compute @workgroup_size(64)
fn refine_shift(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let c = launch_index(wid, nwg, lid, WG_SHIFT);
    if (c >= params.cells) {
        return;
    }
    let s = vec3<i32>(cell_coords(c)) + shift.by.xyz;
    let n = vec3<i32>(i32(params.nx), i32(params.ny), i32(params.nz));
    if (any(s < vec3<i32>(0)) || any(s >= n)) {
        return;
    }
    let from_cell = cell_at(vec3<u32>(s));
    // @unroll
    for (var q = 0u; q < Q; q++) {
        dst_store(q, c, src_load(q, from_cell));
    }
}
