// Filippova-Haenel rescaling (paper eq. 4; twin of lbm_core::refine::rescale)
// of a face buffer's pre-collision populations, in place:
//   f = f^eq + (f - f^eq) factor + force_coef S_q(F, u),
// f^eq from the node's own rho and u = (sum f e + F/2) / rho, Guo's source
// S_q = w_q [3 (e_q - u) + 9 (e_q . u) e_q] . F with the coarse force F.
// The CPU works on plain f (stored value + w_q) for the moments and f^eq,
// and so does this kernel, in the same operation order.
//
// With `model == 1` (TRT or regularised coarse grid) it runs rescale_general
// below instead.
//
// Bindings: group 3 the face buffer (shared/refine.wgsl). One invocation per node.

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
    if (face_params.model == 1u) {
        rescale_general(k, m);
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
        let fe = feq(q, rho, u) - W[q];
        var o = fe + (g[q] - fe) * factor;
        if (has_force) {
            o += coef * guo_source(q, u, force);
        }
        face[q * m + k] = o;
    }
}

// The TRT / regularised rescaling of node k (twin of lbm_core::refine's
// `rescale_general`, which works in f64; this in f32 on plain f, in the
// same operation order). The force parts S+ and S- (Guo's source with the
// coarse force, split over the pair (q, OPP[q])) are taken out of f - f^eq
// with the coarse weights, the rest optionally projected on its first- and
// second-order Hermite moments (w_q [e_q . m / c_s^2 + Q_q : Pi / (2 c_s^4)]),
// its symmetric part scaled by `factor`, its antisymmetric part by
// `factor_minus`, and the force parts put back with the fine weights.
fn rescale_general(k: u32, m: u32) {
    var f: array<f32, Q>;
    var rho = 0.0;
    var j = vec3<f32>(0.0);
    // @unroll
    for (var q = 0u; q < Q; q++) {
        f[q] = face[q * m + k] + W[q];
        rho += f[q];
        j += vec3<f32>(E[q]) * f[q];
    }
    let force = face_params.force.xyz;
    let u = (j + 0.5 * force) / rho;
    let w_in = face_params.split_force.xy;
    let w_out = face_params.split_force.zw;
    var s_plus: array<f32, Q>;
    var s_minus: array<f32, Q>;
    var neq: array<f32, Q>;
    // @unroll
    for (var q = 0u; q < Q; q++) {
        let sq = guo_source(q, u, force);
        let so = guo_source(OPP[q], u, force);
        s_plus[q] = 0.5 * (sq + so);
        s_minus[q] = 0.5 * (sq - so);
        neq[q] = f[q] - feq(q, rho, u) - w_in.x * s_plus[q] - w_in.y * s_minus[q];
    }
    if (face_params.regularize != 0u) {
        var mom = vec3<f32>(0.0);
        // xx yy zz xy xz yz
        var pi = array<f32, 6>();
        // @unroll
        for (var q = 0u; q < Q; q++) {
            let e = vec3<f32>(E[q]);
            mom += e * neq[q];
            pi[0] += e.x * e.x * neq[q];
            pi[1] += e.y * e.y * neq[q];
            pi[2] += e.z * e.z * neq[q];
            pi[3] += e.x * e.y * neq[q];
            pi[4] += e.x * e.z * neq[q];
            pi[5] += e.y * e.z * neq[q];
        }
        // @unroll
        for (var q = 0u; q < Q; q++) {
            let e = vec3<f32>(E[q]);
            let em = e.x * mom.x + e.y * mom.y + e.z * mom.z;
            let c = (e.x * e.x - CS2) * pi[0] + (e.y * e.y - CS2) * pi[1] + (e.z * e.z - CS2) * pi[2]
                + 2.0 * (e.x * e.y * pi[3] + e.x * e.z * pi[4] + e.y * e.z * pi[5]);
            neq[q] = W[q] * (em / CS2 + c / (2.0 * CS2 * CS2));
        }
    }
    let factor = face_params.factor;
    let factor_minus = face_params.factor_minus;
    // @unroll
    for (var q = 0u; q < Q; q++) {
        let o = OPP[q];
        let np = 0.5 * (neq[q] + neq[o]);
        let nm = 0.5 * (neq[q] - neq[o]);
        let v = feq(q, rho, u) + factor * np + factor_minus * nm + w_out.x * s_plus[q] + w_out.y * s_minus[q];
        face[q * m + k] = v - W[q];
    }
}
