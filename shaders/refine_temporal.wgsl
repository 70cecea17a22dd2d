// Temporal interpolation (paper eq. 1; twin of lbm_core::refine::temporal_interp):
// out = (1 - w) a + w b over whole face buffers, w = k/n for fine substep k.
//
// Bindings: group 1 buffer a, group 2 buffer b (read), group 3 the output
// face buffer and its uniform (shared/refine.wgsl). One invocation per value.

@group(1) @binding(0) var<storage, read> face_a: array<f32>;
@group(2) @binding(0) var<storage, read> face_b: array<f32>;

@compute @workgroup_size(64)
fn refine_temporal(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = launch_index(wid, nwg, lid, WG_FACE);
    if (i >= Q * face_params.m) {
        return;
    }
    let w = face_params.weight;
    let w0 = 1.0 - w;
    face[i] = w0 * face_a[i] + w * face_b[i];
}
