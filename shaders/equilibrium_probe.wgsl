// The device check of the WGSL references (shared/common.wgsl): for each
// case (rho, u, F) it writes feq, feq_shifted and guo_source of every
// direction, so a test compares them with lbm_core::backend's functions.
// Not a lattice stage.
//
// Bindings: group 1 `probe_in` (7 floats per case: rho, u, F), `probe_out`
// (3 Q floats per case: feq, then feq_shifted, then guo_source), the count.

const WG_PROBE: u32 = 64u;

struct ProbeParams {
    count: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(1) @binding(0) var<storage, read> probe_in: array<f32>;
@group(1) @binding(1) var<storage, read_write> probe_out: array<f32>;
@group(1) @binding(2) var<uniform> probe_params: ProbeParams;

@compute @workgroup_size(64)
fn equilibrium_probe(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = launch_index(wid, nwg, lid, WG_PROBE);
    if (i >= probe_params.count) {
        return;
    }
    let b = 7u * i;
    let rho = probe_in[b];
    let u = vec3<f32>(probe_in[b + 1u], probe_in[b + 2u], probe_in[b + 3u]);
    let force = vec3<f32>(probe_in[b + 4u], probe_in[b + 5u], probe_in[b + 6u]);
    let o = 3u * Q * i;
    for (var q = 0u; q < Q; q++) {
        probe_out[o + q] = feq(q, rho, u);
        probe_out[o + Q + q] = feq_shifted(q, rho - 1.0, u);
        probe_out[o + 2u * Q + q] = guo_source(q, u, force);
    }
}
