// Spatial interpolation (paper eq. 2; twin of spatial_interp in lbm-core's
// cpu/refine.rs): the pre-collision coarse populations at a time level,
// trilinearly interpolated at every node of a face buffer.
//
// Bindings: group 0 the coarse grid, group 1 `src` (its previous or current
// buffer: their pulls are the pre-collision states of T and T + 1), group 3
// the face buffer (shared/refine.wgsl) with the stencils. One invocation
// per node.
//
// Each stencil cell's populations come from the same pull rule as the step
// (pull_source in shared/common.wgsl: wrap, clamp, bounce-back with Ladd's
// term). Mode 0 sums w f; mode 1 (moments) interpolates rho - 1, u =
// (sum f e + F/2) / rho with the coarse uniform force, and f - f^eq, then
// rebuilds f^eq(rho, u) + f_neq. A node with no fluid stencil cell has all
// weights 0 and gets the rest state (0, shifted).

// Pre-collision population q of the fluid coarse cell c at p.
fn pre_collision(q: u32, c: u32, p: vec3<u32>) -> f32 {
    let s = pull_source(q, p);
    if (s.y == 1u) {
        return src_load(OPP[q], c) + wall_add(s.x, q);
    }
    return src_load(q, s.x);
}

@compute @workgroup_size(64)
fn refine_spatial(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = launch_index(wid, nwg, lid, WG_FACE);
    let m = face_params.m;
    if (k >= m) {
        return;
    }
    let moments = face_params.mode == 1u;
    let force = params.spec_force.xyz;
    var out: array<f32, Q>;
    var rd = 0.0;
    var u = vec3<f32>(0.0);
    for (var s = 0u; s < 8u; s++) {
        let st = stencils[8u * k + s];
        if (st.w == 0.0) {
            continue;
        }
        let c = st.cell;
        let p = cell_coords(c);
        var f: array<f32, Q>;
        // @unroll
        for (var q = 0u; q < Q; q++) {
            f[q] = pre_collision(q, c, p);
        }
        if (moments) {
            var crd = 0.0;
            var j = vec3<f32>(0.0);
            // @unroll
            for (var q = 0u; q < Q; q++) {
                crd += f[q];
                j += vec3<f32>(E[q]) * f[q];
            }
            let cu = (j + 0.5 * force) / (1.0 + crd);
            rd += st.w * crd;
            u += st.w * cu;
            // @unroll
            for (var q = 0u; q < Q; q++) {
                out[q] += st.w * (f[q] - feq_shifted(q, crd, cu));
            }
        } else {
            // @unroll
            for (var q = 0u; q < Q; q++) {
                out[q] += st.w * f[q];
            }
        }
    }
    if (moments) {
        // @unroll
        for (var q = 0u; q < Q; q++) {
            out[q] = feq_shifted(q, rd, u) + out[q];
        }
    }
    // @unroll
    for (var q = 0u; q < Q; q++) {
        face[q * m + k] = out[q];
    }
}
