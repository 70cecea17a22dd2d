// Fused pull stream-collide with Guo forcing (twin of lbm-core's
// cpu/stream_collide.rs). One invocation per cell: gather the Q pulled
// populations (pull rule in shared/common.wgsl, bounce-back with Ladd's
// term), moments, the grid's collision operator (BGK, TRT or regularised,
// params.collision) with Guo's forcing, then the special cells.
//
// Bindings: group 0 grid (common), group 1 `src` (read), group 2 `dst`
// (read_write), both split over several bindings by the generated accessors.
// Populations are shifted by w_q (see shared/common.wgsl).
//
// `collide` and `finish_cell` are also used by stream_collide_patch.wgsl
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
            f[q] = bounce_back(q, c, p, s.x);
        } else {
            f[q] = src_load(q, s.x);
        }
    }
    finish_cell(c, kind, p, &f);
}

// Steps 4-6 for the fluid cell c at p with pre-collision populations f:
// moments, the collision with Guo's forcing (uniform step force plus the field),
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
    let m = collide(f, force, has_force, params.omega, params.collision, params.omega_minus);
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
    var uin = vec3<f32>(0.0);
    if (inlet != NONE) {
        uin = inlet_velocity(inlet, p) * params.inlet;
    }
    // @unroll
    for (var q = 0u; q < Q; q++) {
        var o = (*f)[q];
        if (inlet != NONE) {
            // The equilibrium part moved to the inlet velocity, the collided
            // non-equilibrium part kept (as at the outlet).
            o = o - feq_shifted(q, rd, u) + feq_shifted(q, rd, uin);
        } else if (outlet != NONE) {
            o = o - feq_shifted(q, rd, u) + feq_shifted(q, params.faces[outlet].rho - 1.0, u);
        }
        dst_store(q, c, o);
    }
}

// 4-5. Moments (same summation order as the CPU rows; rd = rho - 1), then
// the collision `model` (COLL_BGK, COLL_TRT, COLL_REG) with Guo's forcing
// at relaxation rate om (TRT: om for the symmetric part, om_minus for the
// antisymmetric one), in place: f holds the pre-collision populations on
// entry and the post-collision ones on return. Returns (rd, u) with
// u = (sum f e + F/2) / rho. `model` is uniform over a dispatch, so the
// branch costs no divergence.
fn collide(
    f: ptr<function, array<f32, Q>>,
    force: vec3<f32>,
    has_force: bool,
    om: f32,
    model: u32,
    om_minus: f32,
) -> vec4<f32> {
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
    if (model == COLL_TRT) {
        trt_guo(f, rd, u, force, has_force, om, om_minus);
    } else if (model == COLL_REG) {
        regularized_guo(f, rd, u, force, has_force, om);
    } else {
        bgk_guo(f, rd, u, force, has_force, om);
    }
    return vec4<f32>(rd, u);
}

// BGK with Guo's forcing: f + om (f^eq - f) + (1 - om/2) S.
fn bgk_guo(f: ptr<function, array<f32, Q>>, rd: f32, u: vec3<f32>, force: vec3<f32>, has_force: bool, om: f32) {
    let one_m_half_om = 1.0 - 0.5 * om;
    // @unroll
    for (var q = 0u; q < Q; q++) {
        var o = (*f)[q] + om * (feq_shifted(q, rd, u) - (*f)[q]);
        if (has_force) {
            o += one_m_half_om * guo_source(q, u, force);
        }
        (*f)[q] = o;
    }
}

// TRT with Guo's forcing, pair by pair (q, OPP[q]): the symmetric part of
// f - f^eq relaxes with om, the antisymmetric part with om_minus; the
// source splits the same way, S+ times (1 - om/2), S- times (1 - om_minus/2).
// Same operation order as the CPU's TRT branch.
fn trt_guo(
    f: ptr<function, array<f32, Q>>,
    rd: f32,
    u: vec3<f32>,
    force: vec3<f32>,
    has_force: bool,
    om: f32,
    om_minus: f32,
) {
    let guo_plus = 1.0 - 0.5 * om;
    let guo_minus = 1.0 - 0.5 * om_minus;
    // @unroll
    for (var q = 0u; q < Q; q++) {
        let b = OPP[q];
        // Each pair once, from its lower index (the rest direction pairs with itself).
        if (q == 0u || b > q) {
            let ta = (*f)[q];
            let tb = (*f)[b];
            let na = ta - feq_shifted(q, rd, u);
            let nb = tb - feq_shifted(b, rd, u);
            let sym = 0.5 * (na + nb);
            let asym = 0.5 * (na - nb);
            var oa = ta - om * sym - om_minus * asym;
            var ob = tb - om * sym + om_minus * asym;
            if (has_force) {
                let sa = guo_source(q, u, force);
                let sb = guo_source(b, u, force);
                let sp = 0.5 * (sa + sb);
                let sm = 0.5 * (sa - sb);
                oa += guo_plus * sp + guo_minus * sm;
                ob += guo_plus * sp - guo_minus * sm;
            }
            (*f)[q] = oa;
            if (b != q) {
                (*f)[b] = ob;
            }
        }
    }
}

// Regularised BGK with Guo's forcing: f - f^eq replaced by its second-order
// Hermite projection w_q / (2 c_s^4) Q_q : Pi_neq (Q = e e - c_s^2 I,
// Pi_neq = sum e e (f - f^eq), components xx yy zz xy xz yz), relaxed by
// (1 - om); with a force, the first-order part -F/2 of f_neq is kept as BGK
// keeps it, -(1 - om) 1.5 w (e . F), and (1 - om/2) S added. Same operation
// order as the CPU's regularised branch.
fn regularized_guo(
    f: ptr<function, array<f32, Q>>,
    rd: f32,
    u: vec3<f32>,
    force: vec3<f32>,
    has_force: bool,
    om: f32,
) {
    var fe: array<f32, Q>;
    var pi = array<f32, 6>();
    // @unroll
    for (var q = 0u; q < Q; q++) {
        let e = E[q];
        fe[q] = feq_shifted(q, rd, u);
        let nq = (*f)[q] - fe[q];
        pi[0] = add_signed(pi[0], e.x * e.x, nq);
        pi[1] = add_signed(pi[1], e.y * e.y, nq);
        pi[2] = add_signed(pi[2], e.z * e.z, nq);
        pi[3] = add_signed(pi[3], e.x * e.y, nq);
        pi[4] = add_signed(pi[4], e.x * e.z, nq);
        pi[5] = add_signed(pi[5], e.y * e.z, nq);
    }
    let one_m_om = 1.0 - om;
    let guo = 1.0 - 0.5 * om;
    // @unroll
    for (var q = 0u; q < Q; q++) {
        let e = vec3<f32>(E[q]);
        let contr = (e.x * e.x - CS2) * pi[0] + (e.y * e.y - CS2) * pi[1] + (e.z * e.z - CS2) * pi[2]
            + 2.0 * e.x * e.y * pi[3] + 2.0 * e.x * e.z * pi[4] + 2.0 * e.y * e.z * pi[5];
        var o = fe[q] + one_m_om * W_45[q] * contr;
        if (has_force) {
            let ef = e.x * force.x + e.y * force.y + e.z * force.z;
            o += guo * guo_source(q, u, force) - one_m_om * W_15[q] * ef;
        }
        (*f)[q] = o;
    }
}
