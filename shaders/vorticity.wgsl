// Vorticity confinement (Fedkiw, Stam and Jensen 2001) as a per-cell body
// force, twin of lbm-core's vorticity.rs: F = eps h (N x omega),
// N = grad|omega| / |grad|omega||, differences as there (central, one-sided
// where one neighbour is missing or solid, zero where both are; periodic
// axes wrap). Arithmetic in f32 where the CPU uses f64.
//
// Two entry points, one dispatch each per grid:
// - `vorticity_curl`: omega and |omega| per cell from the velocity planes
//   of `macroscopic` (group 1 `vel`: rho, ux, uy, uz) into group 2 `omega`
//   (wx, wy, wz, |omega|).
// - `vorticity_force`: the force from `omega` into group 3 `fout` (3
//   planes), which the host then copies into the grid's force field (the
//   field is bound read-only in group 0 by every stage).

const WG_VORT: u32 = 64u;

struct VortParams {
    // eps h of the grid.
    eps_h: f32,
    // Cells around a solid (per axis, a box) that get no force; 0: solids only.
    wall_gap: u32,
    pad1: u32,
    pad2: u32,
}

@group(3) @binding(3) var<uniform> vort: VortParams;

fn axis_periodic(a: u32) -> bool {
    return params.faces[2u * a].kind == BC_PERIODIC;
}

// Neighbour cells of `c` along axis `a` (lo, hi); NONE outside a
// non-periodic edge or in a solid.
fn axis_neighbours(p: vec3<u32>, c: u32, a: u32) -> vec2<u32> {
    let n = vec3<u32>(params.nx, params.ny, params.nz);
    let stride = vec3<u32>(1u, params.nx, params.nx * params.ny);
    var lo = NONE;
    var hi = NONE;
    if (p[a] > 0u) {
        lo = c - stride[a];
    } else if (axis_periodic(a)) {
        lo = c + (n[a] - 1u) * stride[a];
    }
    if (p[a] + 1u < n[a]) {
        hi = c + stride[a];
    } else if (axis_periodic(a)) {
        hi = c - (n[a] - 1u) * stride[a];
    }
    if (lo != NONE && is_solid(cell_kind(lo))) {
        lo = NONE;
    }
    if (hi != NONE && is_solid(cell_kind(hi))) {
        hi = NONE;
    }
    return vec2<u32>(lo, hi);
}

// Coordinate v along axis a inside the grid: itself, wrapped on a periodic
// axis, or -1 past a closed edge (there is no cell there).
fn box_coord(v: i32, n: i32, a: u32) -> i32 {
    if (v >= 0 && v < n) {
        return v;
    }
    if (!axis_periodic(a)) {
        return -1;
    }
    return ((v % n) + n) % n;
}

// Whether a solid lies in the box |d| <= vort.wall_gap around cell p on
// every axis (vorticity.rs `wall_layer`): periodic axes wrap, past a closed
// edge there is none. A gap wider than a periodic axis sees all of it.
fn near_wall(p: vec3<u32>) -> bool {
    let k = i32(vort.wall_gap);
    if (k == 0) {
        return false;
    }
    let n = vec3<i32>(i32(params.nx), i32(params.ny), i32(params.nz));
    let q = vec3<i32>(p);
    for (var dz = -k; dz <= k; dz++) {
        let z = box_coord(q.z + dz, n.z, 2u);
        if (z < 0) {
            continue;
        }
        for (var dy = -k; dy <= k; dy++) {
            let y = box_coord(q.y + dy, n.y, 1u);
            if (y < 0) {
                continue;
            }
            let row = u32(n.x) * (u32(y) + u32(n.y) * u32(z));
            for (var dx = -k; dx <= k; dx++) {
                let x = box_coord(q.x + dx, n.x, 0u);
                if (x >= 0 && is_solid(cell_kind(u32(x) + row))) {
                    return true;
                }
            }
        }
    }
    return false;
}

// The difference rule of vorticity.rs on values (here, lo, hi).
fn diff_rule(nb: vec2<u32>, here: f32, lo: f32, hi: f32) -> f32 {
    if (nb.x != NONE && nb.y != NONE) {
        return 0.5 * (hi - lo);
    }
    if (nb.y != NONE) {
        return hi - here;
    }
    if (nb.x != NONE) {
        return here - lo;
    }
    return 0.0;
}

// Difference of velocity component `comp` (plane comp + 1) along `a`.
fn du(nb: vec2<u32>, c: u32, comp: u32) -> f32 {
    let here = vel_load(comp + 1u, c);
    var lo = here;
    var hi = here;
    if (nb.x != NONE) {
        lo = vel_load(comp + 1u, nb.x);
    }
    if (nb.y != NONE) {
        hi = vel_load(comp + 1u, nb.y);
    }
    return diff_rule(nb, here, lo, hi);
}

@compute @workgroup_size(64)
fn vorticity_curl(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let c = launch_index(wid, nwg, lid, WG_VORT);
    if (c >= params.cells) {
        return;
    }
    var w = vec3<f32>(0.0);
    if (!is_solid(cell_kind(c))) {
        let p = cell_coords(c);
        let nx = axis_neighbours(p, c, 0u);
        let ny = axis_neighbours(p, c, 1u);
        let nz = axis_neighbours(p, c, 2u);
        w = vec3<f32>(du(ny, c, 2u) - du(nz, c, 1u), du(nz, c, 0u) - du(nx, c, 2u), du(nx, c, 1u) - du(ny, c, 0u));
    }
    omega_store(0u, c, w.x);
    omega_store(1u, c, w.y);
    omega_store(2u, c, w.z);
    omega_store(3u, c, length(w));
}

// Difference of |omega| (plane 3) along `a`.
fn dmag(nb: vec2<u32>, c: u32) -> f32 {
    let here = omega_load(3u, c);
    var lo = here;
    var hi = here;
    if (nb.x != NONE) {
        lo = omega_load(3u, nb.x);
    }
    if (nb.y != NONE) {
        hi = omega_load(3u, nb.y);
    }
    return diff_rule(nb, here, lo, hi);
}

@compute @workgroup_size(64)
fn vorticity_force(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let c = launch_index(wid, nwg, lid, WG_VORT);
    if (c >= params.cells) {
        return;
    }
    var f = vec3<f32>(0.0);
    let p = cell_coords(c);
    if (!is_solid(cell_kind(c)) && !near_wall(p)) {
        let g = vec3<f32>(
            dmag(axis_neighbours(p, c, 0u), c),
            dmag(axis_neighbours(p, c, 1u), c),
            dmag(axis_neighbours(p, c, 2u), c),
        );
        let gl = length(g);
        // As the CPU: below this the direction N is round-off (flat |omega|).
        if (gl >= 1e-12) {
            let nn = g / gl;
            let w = vec3<f32>(omega_load(0u, c), omega_load(1u, c), omega_load(2u, c));
            f = vort.eps_h * cross(nn, w);
        }
    }
    fout_store(0u, c, f.x);
    fout_store(1u, c, f.y);
    fout_store(2u, c, f.z);
}
