// The light volume (twin of lbm-core's render.rs `light_volume`): light
// arriving at each density node, built slice by slice away from the light.
// One dispatch per slice, all in one pass in the order the light crosses
// them; each reads the slice before it.
//
// Put in front by lbm-gpu: the generated constants, shared/common.wgsl
// (`launch_index`), shared/shapes.wgsl, shared/render.wgsl.
//
// Bindings: group 1 as shared/render.wgsl, plus 2 `light_out` (read_write);
// group 2 binding 0 `slice` (one bind group per slice).

// Mirrors `LightSlice` in lbm-gpu/src/render.rs.
struct LightSlice {
    // Index of the slice along the slice axis.
    slice: u32,
    // Its rank in the march (0: the first slice the light enters).
    k: u32,
    // Index of the slice before it (unused when k = 0).
    prev: u32,
    pad: u32,
}

@group(1) @binding(2) var<storage, read_write> light_out: array<f32>;
@group(2) @binding(0) var<uniform> slice: LightSlice;

@compute @workgroup_size(64)
fn render_light(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let j = launch_index(wid, nwg, lid, WG_RENDER);
    let ax = view.light_axes.x;
    let ua = view.light_axes.y;
    let va = view.light_axes.z;
    let nu = view.size[ua];
    let nv = view.size[va];
    if (j >= nu * nv) {
        return;
    }
    let iu = j % nu;
    let iv = j / nu;
    var c = vec3<u32>(0u);
    c[ax] = slice.slice;
    c[ua] = iu;
    c[va] = iv;
    let i = volume_node(c);
    let d = density[i];
    let intensity = view.light.w;
    if (inside_obstacle(volume_position(c))) {
        light_out[i] = 0.0;
        return;
    }
    if (slice.k == 0u) {
        light_out[i] = intensity;
        return;
    }
    let ext = view.optics.x;
    let path = view.light_step.w;
    // Source point on the previous slice, in its (u, v) node coordinates.
    let su = f32(iu) - view.light_step[ua];
    let sv = f32(iv) - view.light_step[va];
    if (su < 0.0 || sv < 0.0 || su > f32(nu - 1u) || sv > f32(nv - 1u)) {
        // Entered through a side face: unattenuated up to half a segment.
        light_out[i] = intensity * exp(-ext * d * 0.5 * path);
        return;
    }
    let fu = u32(floor(su));
    let fv = u32(floor(sv));
    let tu = su - f32(fu);
    let tv = sv - f32(fv);
    let gu = min(fu + 1u, nu - 1u);
    let gv = min(fv + 1u, nv - 1u);
    var n00 = c;
    n00[ax] = slice.prev;
    n00[ua] = fu;
    n00[va] = fv;
    var n10 = n00;
    n10[ua] = gu;
    var n01 = n00;
    n01[va] = gv;
    var n11 = n10;
    n11[va] = gv;
    let i00 = volume_node(n00);
    let i10 = volume_node(n10);
    let i01 = volume_node(n01);
    let i11 = volume_node(n11);
    let l0 = (1.0 - tv) * ((1.0 - tu) * light_out[i00] + tu * light_out[i10])
        + tv * ((1.0 - tu) * light_out[i01] + tu * light_out[i11]);
    let d0 = (1.0 - tv) * ((1.0 - tu) * density[i00] + tu * density[i10])
        + tv * ((1.0 - tu) * density[i01] + tu * density[i11]);
    // Trapezoid rule for the density along the segment.
    light_out[i] = l0 * exp(-ext * 0.5 * (d0 + d) * path);
}
