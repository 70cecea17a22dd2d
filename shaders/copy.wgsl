// The bandwidth probe of the device benchmark: dst = src, 16 bytes per
// invocation, so a pass reads and writes every byte once. What it reaches is
// the measured memory bandwidth the lattice kernels are compared with
// (docs/performance.md).
//
// Bindings: group 1 `src` (read), `dst` (read_write), the vec4 count.

const WG_COPY: u32 = 256u;

struct CopyParams {
    count: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(1) @binding(0) var<storage, read> copy_src: array<vec4<f32>>;
@group(1) @binding(1) var<storage, read_write> copy_dst: array<vec4<f32>>;
@group(1) @binding(2) var<uniform> copy_params: CopyParams;

@compute @workgroup_size(256)
fn copy(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = launch_index(wid, nwg, lid, WG_COPY);
    if (i < copy_params.count) {
        copy_dst[i] = copy_src[i];
    }
}
