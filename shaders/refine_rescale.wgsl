// Filippova-Haenel rescaling (paper eq. 4; twin of lbm_core::refine::rescale)
// of a face buffer's pre-collision populations, in place:
//   f = f^eq + (f - f^eq) factor + force_coef S_q(F, u),
// f^eq from the node's own rho and u = (sum f e + F/2) / rho, Guo's source
// S_q = w_q [3 (e_q - u) + 9 (e_q . u) e_q] . F with the coarse force F.
// The CPU works on plain f (stored value + w_q) for the moments and f^eq,
// and so does this kernel, in the same operation order.
//
// Bindings: group 3 the face buffer (shared/refine.wgsl). One invocation per node.

// Plain equilibrium (backend.rs `feq`), same operation order.
fn feq_plain(q: u32, rho: f32, u: vec3<f32>) -> f32 {
    let e = vec3<f32>(E[q]);
    let eu = e.x * u.x + e.y * u.y + e.z * u.z;
    let usq = u.x * u.x + u.y * u.y + u.z * u.z;
    return W[q] * rho * (1.0 + 3.0 * eu + 4.5 * eu * eu - 1.5 * usq);
}

@compute @workgroup_size(64)
fn refine_rescale(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = launch_index(wid, nwg, lid, WG_FACE);
    let m = face_params.m;
    if (k >= m) {
        return;
    }
    var g: array<f32, Q>;
    var rho = 0.0;
    var j = vec3<f32>(0.0);
    // @unroll
    for (var q = 0u; q < Q; q++) {
        g[q] = face[q * m + k];
        let v = g[q] + W[q];
        rho += v;
        j += vec3<f32>(E[q]) * v;
    }
    let force = face_params.force.xyz;
    let u = (j + 0.5 * force) / rho;
    let factor = face_params.factor;
    let coef = face_params.force_coef;
    let has_force = face_params.has_force != 0u;
    // @unroll
    for (var q = 0u; q < Q; q++) {
        let fe = feq_plain(q, rho, u) - W[q];
        var o = fe + (g[q] - fe) * factor;
        if (has_force) {
            let e = vec3<f32>(E[q]);
            let eu = e.x * u.x + e.y * u.y + e.z * u.z;
            let ef = e.x * force.x + e.y * force.y + e.z * force.z;
            let uf = u.x * force.x + u.y * force.y + u.z * force.z;
            o += coef * W[q] * (3.0 * (ef - uf) + 9.0 * eu * ef);
        }
        face[q * m + k] = o;
    }
}
