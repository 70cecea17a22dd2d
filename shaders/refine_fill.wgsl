// Filling a patch, and the last stage of the fine-to-coarse restriction
// (twin of write_collided in lbm-core's cpu/refine.rs): the pre-collision
// values of a face buffer collided once (the target grid's operator with
// Guo's forcing, uniform force, no special cells: collide in
// stream_collide.wgsl) and written at the layout's cells of the target
// grid. For fill_patch the host runs it once per population buffer, so both
// hold the filled values; for restrict once, into the current buffer.
//
// Bindings: group 0 the target grid, group 2 `dst` (one population buffer),
// group 3 the face buffer with omega, operator, omega- and force in its uniform
// (shared/refine.wgsl). One invocation per node.

@compute @workgroup_size(64)
fn refine_fill(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = launch_index(wid, nwg, lid, WG_FACE);
    let m = face_params.m;
    if (k >= m) {
        return;
    }
    var f: array<f32, Q>;
    // @unroll
    for (var q = 0u; q < Q; q++) {
        f[q] = face[q * m + k];
    }
    let has_force = face_params.has_force != 0u;
    collide(&f, face_params.force.xyz, has_force, face_params.omega, face_params.model, face_params.omega_minus);
    let c = face_cells[k];
    // @unroll
    for (var q = 0u; q < Q; q++) {
        dst_store(q, c, f[q]);
    }
}
