// Whole-grid reductions (twin of lbm-core's cpu/diagnostics.rs): mass,
// momentum, max |u| and its cell, min population and its cell, first non-finite cell,
// fluid cell count. Each workgroup reduces a strided share of the cells to
// one DiagPartial; the host adds the partials in f64, in workgroup order.
// Mass is summed as deviations rho - 1 (populations are stored shifted by
// w_q); the host adds the fluid cell count.
//
// Bindings: group 0 grid, group 1 `src` (read), group 2 binding 0 partials.

// Mirrors `DiagPartial` in lbm-gpu/src/uniforms.rs.
struct DiagPartial {
    // Sum of rho - 1.
    mass: f32,
    mom_x: f32,
    mom_y: f32,
    mom_z: f32,
    min_population: f32,
    // Cell of min_population, lowest among equal values; NONE if none below +inf.
    min_cell: u32,
    // Speed as an ordered key: 0 for |u| <= 0, the f32 bits for positive
    // speeds (+inf included), NONE for NaN (NaN wins, as on the CPU).
    max_key: u32,
    max_cell: u32,
    first_bad: u32,
    fluid: u32,
}

@group(2) @binding(0) var<storage, read_write> partials: array<DiagPartial>;

const WG_DIAG: u32 = 256u;
const INF_BITS: u32 = 0x7f800000u;

var<workgroup> s_mass: array<f32, WG_DIAG>;
var<workgroup> s_mx: array<f32, WG_DIAG>;
var<workgroup> s_my: array<f32, WG_DIAG>;
var<workgroup> s_mz: array<f32, WG_DIAG>;
var<workgroup> s_min: array<f32, WG_DIAG>;
var<workgroup> s_min_cell: array<u32, WG_DIAG>;
var<workgroup> s_key: array<u32, WG_DIAG>;
var<workgroup> s_cell: array<u32, WG_DIAG>;
var<workgroup> s_bad: array<u32, WG_DIAG>;
var<workgroup> s_fluid: array<u32, WG_DIAG>;

fn speed_key(s: f32) -> u32 {
    if (is_nan_f32(s)) {
        return NONE;
    }
    if (s > 0.0) {
        return bitcast<u32>(s);
    }
    return 0u;
}

@compute @workgroup_size(256)
fn diagnostics(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    var mass = 0.0;
    var mom = vec3<f32>(0.0);
    var min_pop = bitcast<f32>(INF_BITS);
    var min_cell = NONE;
    var key = 0u;
    var cell = 0u;
    var bad = NONE;
    var fluid = 0u;
    let stride = nwg.x * WG_DIAG;
    for (var c = wid.x * WG_DIAG + lid; c < params.cells; c += stride) {
        if (is_solid(cell_kind(c))) {
            continue;
        }
        var rd = 0.0;
        var j = vec3<f32>(0.0);
        var finite = true;
        // @unroll
        for (var q = 0u; q < Q; q++) {
            let g = src_load(q, c);
            rd += g;
            j = accumulate(j, E[q], g);
            finite = finite && is_finite_f32(g);
            let v = g + W[q];
            // Strict <: the first cell (and direction) with the value stays, as on the CPU.
            if (!is_nan_f32(v) && v < min_pop) {
                min_pop = v;
                min_cell = c;
            }
        }
        let m = j - 0.5 * spec_force_at(c);
        if ((!finite || !is_finite_f32(rd)) && bad == NONE) {
            bad = c;
        }
        mass += rd;
        mom += m;
        // Cells come in increasing order per invocation: strict > keeps the first.
        let k = speed_key(sqrt(m.x * m.x + m.y * m.y + m.z * m.z) / (1.0 + rd));
        if (k > key) {
            key = k;
            cell = c;
        }
        fluid += 1u;
    }
    s_mass[lid] = mass;
    s_mx[lid] = mom.x;
    s_my[lid] = mom.y;
    s_mz[lid] = mom.z;
    s_min[lid] = min_pop;
    s_min_cell[lid] = min_cell;
    s_key[lid] = key;
    s_cell[lid] = cell;
    s_bad[lid] = bad;
    s_fluid[lid] = fluid;
    workgroupBarrier();
    for (var h = WG_DIAG / 2u; h > 0u; h = h / 2u) {
        if (lid < h) {
            let o = lid + h;
            s_mass[lid] += s_mass[o];
            s_mx[lid] += s_mx[o];
            s_my[lid] += s_my[o];
            s_mz[lid] += s_mz[o];
            // Smallest value, lowest cell among equal values.
            if (s_min[o] < s_min[lid] || (s_min[o] == s_min[lid] && s_min_cell[o] < s_min_cell[lid])) {
                s_min[lid] = s_min[o];
                s_min_cell[lid] = s_min_cell[o];
            }
            // Largest key, lowest cell among equal keys.
            if (s_key[o] > s_key[lid] || (s_key[o] == s_key[lid] && s_cell[o] < s_cell[lid])) {
                s_key[lid] = s_key[o];
                s_cell[lid] = s_cell[o];
            }
            s_bad[lid] = min(s_bad[lid], s_bad[o]);
            s_fluid[lid] += s_fluid[o];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        partials[wid.x] = DiagPartial(
            s_mass[0], s_mx[0], s_my[0], s_mz[0], s_min[0], s_min_cell[0], s_key[0], s_cell[0], s_bad[0],
            s_fluid[0],
        );
    }
}
