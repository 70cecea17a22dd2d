// Fused pull stream-collide with Guo forcing (twin of lbm-core's
// cpu/stream_collide.rs). One invocation per cell: gather the Q pulled
// populations (pull rule in shared/common.wgsl, bounce-back with Ladd's
// term), moments, BGK with Guo's forcing, then the special cells.
//
// Bindings: group 0 grid (common), group 1 `src` (read), group 2 `dst`
// (read_write), both split over several bindings by the generated accessors.
// Populations are shifted by w_q (see shared/common.wgsl).
//
// `bgk_guo` and `finish_cell` are also used by stream_collide_patch.wgsl
// (interface nodes of a patch) and refine_fill.wgsl.

const WG_STREAM: u32 = 64u;

@compute @workgroup_size(64)
fn stream_collide(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let c = launch_index(wid, nwg, lid, WG_STREAM);
    if (c >= params.cells) {
        return;
    }
    let kind = cell_kind(c);
    if (is_solid(kind)) {
        // Solid: the rest equilibrium (0 when shifted), never read by fluid cells.
        // @unroll
        for (var q = 0u; q < Q; q++) {
            dst_store(q, c, 0.0);
        }
        return;
    }
    let p = cell_coords(c);

    // 1-2. gather f_q(x) = f*_q(x - e_q), bounce-back f*_opp(q)(x) + add
    var f: array<f32, Q>;
    // @unroll
    for (var q = 0u; q < Q; q++) {
        let s = pull_source(q, p);
        if (s.y == 1u) {
            f[q] = src_load(OPP[q], c) + wall_add(s.x, q);
        } else {
            f[q] = src_load(q, s.x);
        }
    }
    finish_cell(c, kind, p, &f);
}

// Steps 4-6 for the fluid cell c at p with pre-collision populations f:
// moments, BGK with Guo's forcing (uniform step force plus the field),
// special cells, store into dst.
fn finish_cell(c: u32, kind: u32, p: vec3<u32>, f: ptr<function, array<f32, Q>>) {
    let has_force = params.has_force != 0u;
    var force = vec3<f32>(0.0);
    if (has_force) {
        force = params.step_force.xyz;
        if (params.has_field != 0u) {
            force = vec3<f32>(force_load(0u, c) + force.x, force_load(1u, c) + force.y, force_load(2u, c) + force.z);
        }
    }
    let m = bgk_guo(f, force, has_force, params.omega);
    let rd = m.x;
    let u = m.yzw;

    // 6. special cells: velocity inlet, fixed-density outlet
    var inlet = NONE;
    var outlet = NONE;
    if (kind == KIND_INLET) {
        inlet = first_face_with(p, BC_INLET);
    } else if (kind == KIND_OUTLET) {
        outlet = first_face_with(p, BC_PRESSURE);
    }
    // @unroll
    for (var q = 0u; q < Q; q++) {
        var o = (*f)[q];
        if (inlet != NONE) {
            o = feq_shifted(q, rd, params.faces[inlet].vel.xyz);
        } else if (outlet != NONE) {
            o = o - feq_shifted(q, rd, u) + feq_shifted(q, params.faces[outlet].rho - 1.0, u);
        }
        dst_store(q, c, o);
    }
}

// 4-5. Moments (same summation order as the CPU rows; rd = rho - 1), then
// BGK with Guo's forcing at relaxation rate om, in place: f holds the
// pre-collision populations on entry and the post-collision ones on return.
// Returns (rd, u) with u = (sum f e + F/2) / rho.
fn bgk_guo(f: ptr<function, array<f32, Q>>, force: vec3<f32>, has_force: bool, om: f32) -> vec4<f32> {
    var rd = (*f)[0];
    var j = vec3<f32>(0.0);
    // @unroll
    for (var q = 1u; q < Q; q++) {
        rd += (*f)[q];
        j = accumulate(j, E[q], (*f)[q]);
    }
    var u: vec3<f32>;
    if (has_force) {
        u = (j + 0.5 * force) / (1.0 + rd);
    } else {
        u = j / (1.0 + rd);
    }
    let one_m_half_om = 1.0 - 0.5 * om;
    let usq = u.x * u.x + u.y * u.y + u.z * u.z;
    // @unroll
    for (var q = 0u; q < Q; q++) {
        let e = vec3<f32>(E[q]);
        let w = W[q];
        let eu = e.x * u.x + e.y * u.y + e.z * u.z;
        let fe = w * (rd + (1.0 + rd) * (3.0 * eu + 4.5 * eu * eu - 1.5 * usq));
        var o = (*f)[q] + om * (fe - (*f)[q]);
        if (has_force) {
            let ef = e.x * force.x + e.y * force.y + e.z * force.z;
            let uf = u.x * force.x + u.y * force.y + u.z * force.z;
            // Guo: w [3 (e - u) + 9 (e.u) e] . F, times (1 - omega/2)
            o += one_m_half_om * w * (3.0 * (ef - uf) + 9.0 * eu * ef);
        }
        (*f)[q] = o;
    }
    return vec4<f32>(rd, u);
}
