// Spatial interpolation (paper eq. 2; twin of spatial_interp in lbm-core's
// cpu/refine.rs): the pre-collision populations of a source grid at a time
// level, interpolated at every node of a face buffer. The
// source is the coarse grid (filling a patch's interface), or a patch (a
// nested patch, or the fine-to-coarse restriction).
//
// Bindings: group 0 the source grid, group 1 `src` (its previous or current
// buffer: their pulls are the pre-collision states of T and T + 1), group 3
// the face buffer (shared/refine.wgsl) with the stencils: 27 entries per
// node from lbm_core::refine::mode_stencil (mode 0 trilinear, eq. 2, in the
// first 8 entries; modes 1 and 2 tri-quadratic, or trilinear near solids),
// summed in stencil order with weight-0 entries skipped, as the CPU does.
// One invocation per node.
//
// Each stencil cell's populations come from the same pull rule as the step
// (pull_source in shared/common.wgsl: wrap, clamp, bounce-back with Ladd's
// term). Mode 0 sums w f; mode 1 (moments) interpolates rho - 1, u =
// (sum f e + F/2) / rho with the source grid's uniform force, and f - f^eq,
// then rebuilds f^eq(rho, u) + f_neq. Mode 2 (filtered moments) is mode 1
// with each stencil cell's f - f^eq replaced by its mean over the cell and
// every neighbour c + e_q (q = 1..Q-1) inside the grid (no wrap) that is not
// solid (lbm_core::refine::filter_cells), summed in that order and scaled
// by 1 / count, as the CPU does. A node with no fluid stencil cell has all
// weights 0 and gets the rest state (0, shifted).

// Pre-collision population q of the fluid source cell c at p.
fn pre_collision(q: u32, c: u32, p: vec3<u32>) -> f32 {
    // TimeLevel::Stored: the buffer as it is (a grid whose two buffers are equal).
    if (face_params.stored != 0u) {
        return src_load(q, c);
    }
    let s = pull_source(q, p);
    if (s.y == 1u) {
        return bounce_back(q, c, p, s.x);
    }
    return src_load(q, s.x);
}

// The pre-collision populations of cell c at p, their density deviation
// (returned in w) and velocity (xyz, with the force's F/2), and their
// non-equilibrium part f - f^eq in `neq`. Same operation order as the
// CPU's `moments` and cell moments.
fn cell_moments(c: u32, p: vec3<u32>, force: vec3<f32>, neq: ptr<function, array<f32, Q>>) -> vec4<f32> {
    var f: array<f32, Q>;
    var crd = 0.0;
    var j = vec3<f32>(0.0);
    // @unroll
    for (var q = 0u; q < Q; q++) {
        f[q] = pre_collision(q, c, p);
        crd += f[q];
        j += vec3<f32>(E[q]) * f[q];
    }
    let cu = (j + 0.5 * force) / (1.0 + crd);
    // @unroll
    for (var q = 0u; q < Q; q++) {
        (*neq)[q] = f[q] - feq_shifted(q, crd, cu);
    }
    return vec4<f32>(cu, crd);
}

// Mode 2: the mean of f - f^eq over cell c (whose own part is `own`) and
// its in-grid, non-solid lattice neighbours, into `own`.
fn filter_neq(p: vec3<u32>, force: vec3<f32>, own: ptr<function, array<f32, Q>>) {
    let n = vec3<i32>(i32(params.nx), i32(params.ny), i32(params.nz));
    var count = 1u;
    for (var d = 1u; d < Q; d++) {
        let s = vec3<i32>(p) + E[d];
        if (any(s < vec3<i32>(0)) || any(s >= n)) {
            continue;
        }
        let sp = vec3<u32>(s);
        let sc = cell_at(sp);
        if (is_solid(cell_kind(sc))) {
            continue;
        }
        var neq: array<f32, Q>;
        _ = cell_moments(sc, sp, force, &neq);
        // @unroll
        for (var q = 0u; q < Q; q++) {
            (*own)[q] += neq[q];
        }
        count += 1u;
    }
    let inv = 1.0 / f32(count);
    // @unroll
    for (var q = 0u; q < Q; q++) {
        (*own)[q] *= inv;
    }
}

// One entry point per mode, each calling `spatial_node` with the mode as a
// literal: the compiler inlines it and drops the other modes' code. A
// uniform branch would cost nothing on a GPU's SIMT hardware, but a CPU
// Vulkan (lavapipe) runs every side of every branch under a lane mask, so
// one kernel for all modes paid the filter's 18 neighbour pulls per stencil
// cell in every mode (docs/performance.md). Mode 0 reads only the first 8
// stencil entries, where mode_stencil puts the trilinear weights.

@compute @workgroup_size(64)
fn refine_spatial(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    spatial_node(launch_index(wid, nwg, lid, WG_FACE), 0u);
}

@compute @workgroup_size(64)
fn refine_spatial_moments(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    spatial_node(launch_index(wid, nwg, lid, WG_FACE), 1u);
}

@compute @workgroup_size(64)
fn refine_spatial_filtered(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    spatial_node(launch_index(wid, nwg, lid, WG_FACE), 2u);
}

// Node k of the face buffer in interpolation mode `mode` (a literal at
// every call).
fn spatial_node(k: u32, mode: u32) {
    let m = face_params.m;
    if (k >= m) {
        return;
    }
    let moments = mode != 0u;
    let filtered = mode == 2u;
    let len = select(TRILINEAR_LEN, STENCIL_LEN, moments);
    let force = params.spec_force.xyz;
    var out: array<f32, Q>;
    var rd = 0.0;
    var u = vec3<f32>(0.0);
    for (var s = 0u; s < len; s++) {
        let st = stencils[STENCIL_LEN * k + s];
        if (st.w == 0.0) {
            continue;
        }
        let c = st.cell;
        let p = cell_coords(c);
        if (moments) {
            var neq: array<f32, Q>;
            let cm = cell_moments(c, p, force, &neq);
            if (filtered) {
                filter_neq(p, force, &neq);
            }
            rd += st.w * cm.w;
            u += st.w * cm.xyz;
            // @unroll
            for (var q = 0u; q < Q; q++) {
                out[q] += st.w * neq[q];
            }
        } else {
            // @unroll
            for (var q = 0u; q < Q; q++) {
                out[q] += st.w * pre_collision(q, c, p);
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
