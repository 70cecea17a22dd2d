// The patch variant of the step (twin of the interface path of lbm-core's
// cpu/stream_collide.rs): after the plain stream_collide of a fine grid, its
// interface nodes are redone with their pre-collision populations taken
// from the face buffer instead of pulled, then collided and finished as any
// cell (finish_cell in stream_collide.wgsl: Guo forcing, special cells).
//
// Bindings: group 0 fine grid, group 2 `dst` (the buffer the plain pass
// just wrote), group 3 the rescaled face buffer (shared/refine.wgsl).
// One invocation per interface node.

@compute @workgroup_size(64)
fn stream_collide_patch(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = launch_index(wid, nwg, lid, WG_FACE);
    let m = face_params.m;
    if (k >= m) {
        return;
    }
    let c = face_cells[k];
    let kind = cell_kind(c);
    if (is_solid(kind)) {
        // The plain pass stored the rest state, as the CPU does.
        return;
    }
    var f: array<f32, Q>;
    // @unroll
    for (var q = 0u; q < Q; q++) {
        f[q] = face[q * m + k];
    }
    finish_cell(c, kind, cell_coords(c), &f);
}
