// Smoke (paper section 6; twin of lbm-core's smoke.rs): semi-Lagrangian
// advection of the density with monotone tricubic interpolation, velocity
// from the finest grid covering each node, and the fine fields of patches
// blended over the coarse one across their edges.
//
// Put in front by lbm-gpu (src/shader.rs): the generated constants,
// shared/common.wgsl (for `launch_index`) and shared/shapes.wgsl.
//
// Bindings, all in group 1 (group 0 of common.wgsl stays unused):
//   0 `smoke`      uniform SmokeUniform
//   1 `fields`     the density fields: coarse first, then the fine field of
//                  each active patch in slot order (`Smoke::density_at` order)
//   2 `density_in` their values, packed at each field's offset
//   3 `density_out` where the entry point writes
//   4 `vel_grids`  the velocity grids, finest first, coarse last (FieldSampler order)
//   5 `velocity`   their velocity, three planes (ux, uy, uz) per grid from its offset
//   6 `sources`    smoke sources (GpuShape, `value` = density)
//
// Arithmetic is f32 where the CPU uses f64; smoke.rs's comments hold for
// every function here.

const WG_SMOKE: u32 = 64u;

// A regular grid of nodes: node (i, j, k) at place.xyz + place.w * (i, j, k).
// Mirrors `SmokeField` in lbm-gpu/src/smoke.rs.
struct SmokeField {
    // Nodes per axis; w: offset of node 0 in its buffer, in floats.
    size: vec4<u32>,
    // Origin (domain units); w: spacing.
    place: vec4<f32>,
    // Per axis 1 where indices wrap (periodic), 0 where they clamp; w: the
    // density's resolution factor over its lattice grid (1 for velocity).
    wrap: vec4<u32>,
}

// Mirrors `SmokeUniform` in lbm-gpu/src/smoke.rs.
struct SmokeUniform {
    // smoke_resample: the grid written (w: offset in `density_out`).
    target_size: vec4<u32>,
    target_place: vec4<f32>,
    // Length of the step, coarse steps.
    dt: f32,
    field_count: u32,
    vel_count: u32,
    source_count: u32,
    // SmokeParams::blend_width, lattice nodes of the patch (times a field's
    // wrap.w in its own nodes).
    blend_width: f32,
    // Nodes of all fields (smoke_advect, smoke_sources).
    total: u32,
    // SmokeParams::density_floor: an advected value below it in magnitude
    // becomes 0.
    floor: f32,
    pad1: u32,
}

@group(1) @binding(0) var<uniform> smoke: SmokeUniform;
@group(1) @binding(1) var<storage, read> fields: array<SmokeField>;
@group(1) @binding(2) var<storage, read> density_in: array<f32>;
@group(1) @binding(3) var<storage, read_write> density_out: array<f32>;
@group(1) @binding(4) var<storage, read> vel_grids: array<SmokeField>;
@group(1) @binding(5) var<storage, read> velocity: array<f32>;
@group(1) @binding(6) var<storage, read> sources: array<GpuShape>;

fn field_coords(f: SmokeField, c: u32) -> vec3<u32> {
    return vec3<u32>(c % f.size.x, (c / f.size.x) % f.size.y, c / (f.size.x * f.size.y));
}

fn field_position(f: SmokeField, c: u32) -> vec3<f32> {
    return f.place.xyz + f.place.w * vec3<f32>(field_coords(f, c));
}

// Local (node-index) coordinates, kept within a few nodes of a clamped axis
// (every stencil beyond reads the edge node only, so the value is the same)
// and within +-1e6 on a wrapped one, so that i32 conversions stay in range.
fn field_local(f: SmokeField, p: vec3<f32>) -> vec3<f32> {
    let l = (p - f.place.xyz) / f.place.w;
    let n = vec3<f32>(f.size.xyz);
    let lo = select(vec3<f32>(-3.0), vec3<f32>(-1e6), f.wrap.xyz != vec3<u32>(0u));
    let hi = select(n + 2.0, vec3<f32>(1e6), f.wrap.xyz != vec3<u32>(0u));
    return clamp(l, lo, hi);
}

// ScalarGrid::index of the four stencil nodes i - 1 ..= i + 2 on an axis
// of n nodes: wrapped (periodic) or clamped; all 0 on an axis of one node.
fn stencil4(n: u32, wrap: u32, i: i32) -> vec4<u32> {
    let k = vec4<i32>(i - 1, i, i + 1, i + 2);
    let m = i32(n);
    let idx = select(clamp(k, vec4<i32>(0), vec4<i32>(m - 1)), ((k % m) + m) % m, wrap != 0u);
    return select(vec4<u32>(idx), vec4<u32>(0u), n == 1u);
}

// smoke.rs `mono_cubic`: slope limited so the cubic is monotone on [f1, f2].
// The CPU's `d * delta <= 0` (f64, never underflows) as a sign test: the
// f32 product of two small differences can be subnormal, which GPUs may
// flush to zero, taking the other branch.
fn limit_slope(d: f32, delta: f32) -> f32 {
    if ((d <= 0.0 && delta >= 0.0) || (d >= 0.0 && delta <= 0.0)) {
        return 0.0;
    }
    if (abs(d) > 3.0 * abs(delta)) {
        return 3.0 * delta;
    }
    return d;
}

// Monotone cubic Hermite between f.y (t = 0) and f.z (t = 1) (Fedkiw, Stam
// and Jensen 2001); the clamp takes off the last-bit round-off, so the
// result never leaves [min(f.y, f.z), max(f.y, f.z)].
fn mono_cubic(f: vec4<f32>, t: f32) -> f32 {
    let delta = f.z - f.y;
    let d1 = limit_slope(0.5 * (f.z - f.x), delta);
    let d2 = limit_slope(0.5 * (f.w - f.y), delta);
    let a3 = d1 + d2 - 2.0 * delta;
    let a2 = 3.0 * delta - 2.0 * d1 - d2;
    let v = f.y + t * (d1 + t * (a2 + t * a3));
    return clamp(v, min(f.y, f.z), max(f.y, f.z));
}

// mono_cubic along x of the row starting at `row`.
fn row_cubic(row: u32, ix: vec4<u32>, t: f32) -> f32 {
    let v = vec4<f32>(density_in[row + ix.x], density_in[row + ix.y], density_in[row + ix.z], density_in[row + ix.w]);
    return mono_cubic(v, t);
}

// mono_cubic along y of four rows along x (the plane starting at `plane`).
fn plane_cubic(plane: u32, nx: u32, ix: vec4<u32>, iy: vec4<u32>, t: vec2<f32>) -> f32 {
    let v = vec4<f32>(
        row_cubic(plane + nx * iy.x, ix, t.x),
        row_cubic(plane + nx * iy.y, ix, t.x),
        row_cubic(plane + nx * iy.z, ix, t.x),
        row_cubic(plane + nx * iy.w, ix, t.x),
    );
    return mono_cubic(v, t.y);
}

// ScalarGrid::sample_cubic: mono_cubic along x on 16 rows, along y on 4,
// along z once (written out, so no array is indexed at run time).
fn sample_cubic(f: SmokeField, p: vec3<f32>) -> f32 {
    let l = field_local(f, p);
    let fl = floor(l);
    let t = l - fl;
    let i = vec3<i32>(fl);
    let ix = stencil4(f.size.x, f.wrap.x, i.x);
    let iy = stencil4(f.size.y, f.wrap.y, i.y);
    let iz = stencil4(f.size.z, f.wrap.z, i.z);
    let nx = f.size.x;
    let nxy = f.size.x * f.size.y;
    let v = vec4<f32>(
        plane_cubic(f.size.w + nxy * iz.x, nx, ix, iy, t.xy),
        plane_cubic(f.size.w + nxy * iz.y, nx, ix, iy, t.xy),
        plane_cubic(f.size.w + nxy * iz.z, nx, ix, iy, t.xy),
        plane_cubic(f.size.w + nxy * iz.w, nx, ix, iy, t.xy),
    );
    return mono_cubic(v, t.z);
}

// ScalarGrid::edge_weight: 0 within one node of the edge, rising to 1 over
// `width` nodes further in.
fn edge_weight(f: SmokeField, p: vec3<f32>, width: f32) -> f32 {
    let l = (p - f.place.xyz) / f.place.w;
    let n = vec3<f32>(f.size.xyz);
    let far = n - 1.0 - l;
    let m = min(min(min(l.x, l.y), l.z), min(min(far.x, far.y), far.z));
    return clamp((m - 1.0) / max(width, 1e-9), 0.0, 1.0);
}

// Smoke::density_at: the first fine field whose blend weight is positive,
// over the coarse one. The clamp keeps the f32 blend within its two values
// (f64 on the CPU rounds back into them).
fn density_at(p: vec3<f32>) -> f32 {
    for (var k = 1u; k < smoke.field_count; k++) {
        let f = fields[k];
        let w = edge_weight(f, p, smoke.blend_width * f32(f.wrap.w));
        if (w >= 1.0) {
            return sample_cubic(f, p);
        }
        if (w > 0.0) {
            let a = sample_cubic(f, p);
            let b = sample_cubic(fields[0], p);
            return clamp(w * a + (1.0 - w) * b, min(a, b), max(a, b));
        }
    }
    return sample_cubic(fields[0], p);
}

// FieldSampler::sample: trilinear velocity on the first grid whose box
// holds p (refine::stencil: wrap on periodic axes, else clamp the cell and
// extrapolate).
fn velocity_at(p: vec3<f32>) -> vec3<f32> {
    var g = smoke.vel_count - 1u;
    for (var k = 0u; k + 1u < smoke.vel_count; k++) {
        let s = vel_grids[k];
        let hi = s.place.xyz + s.place.w * vec3<f32>(s.size.xyz - vec3<u32>(1u));
        if (all(p >= s.place.xyz) && all(p <= hi)) {
            g = k;
            break;
        }
    }
    let s = vel_grids[g];
    let l = (p - s.place.xyz) / s.place.w;
    let n = s.size.xyz;
    let fl = floor(l);
    // Periodic axis: the cell of floor(l), wrapped.
    let m = vec3<i32>(n);
    let w0 = vec3<u32>(((vec3<i32>(clamp(fl, vec3<f32>(-1e6), vec3<f32>(1e6))) % m) + m) % m);
    // Other axes: the cell clamped to 0 ..= n - 2, extrapolating beyond.
    let c0 = min(vec3<u32>(clamp(fl, vec3<f32>(0.0), vec3<f32>(n))), max(n, vec3<u32>(2u)) - 2u);
    let wrap = s.wrap.xyz != vec3<u32>(0u);
    // An axis of one node: node 0, weight 1.
    let one = n == vec3<u32>(1u);
    let i0 = select(select(c0, w0, wrap), vec3<u32>(0u), one);
    let i1 = select(select(c0 + 1u, (w0 + 1u) % n, wrap), vec3<u32>(0u), one);
    let t = select(select(l - vec3<f32>(c0), l - fl, wrap), vec3<f32>(0.0), one);
    let cells = s.size.x * s.size.y * s.size.z;
    var u = vec3<f32>(0.0);
    for (var k = 0u; k < 8u; k++) {
        let b = vec3<u32>(k & 1u, (k >> 1u) & 1u, (k >> 2u) & 1u);
        let w = select(1.0 - t.x, t.x, b.x == 1u) * select(1.0 - t.y, t.y, b.y == 1u)
            * select(1.0 - t.z, t.z, b.z == 1u);
        let c = select(i0, i1, b == vec3<u32>(1u));
        let i = s.size.w + c.x + s.size.x * (c.y + s.size.y * c.z);
        u += w * vec3<f32>(velocity[i], velocity[i + cells], velocity[i + 2u * cells]);
    }
    return u;
}

// Smoke::apply_sources at one node: raised to each source's density it lies in.
fn raise_by_sources(v: f32, x: vec3<f32>) -> f32 {
    var r = v;
    for (var k = 0u; k < smoke.source_count; k++) {
        let s = sources[k];
        if (shape_contains(s, x) && r < s.value) {
            r = s.value;
        }
    }
    return r;
}

// The field that packed node i belongs to: the last whose offset is at most i.
fn field_of(i: u32) -> u32 {
    var k = 0u;
    for (var j = 1u; j < smoke.field_count; j++) {
        if (i >= fields[j].size.w) {
            k = j;
        }
    }
    return k;
}

// Smoke::advect (then apply_sources) for every node of every field: the
// density at the back-traced point x - dt u(x), one Euler step.
@compute @workgroup_size(64)
fn smoke_advect(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = launch_index(wid, nwg, lid, WG_SMOKE);
    if (i >= smoke.total) {
        return;
    }
    let f = fields[field_of(i)];
    let x = field_position(f, i - f.size.w);
    let p = x - smoke.dt * velocity_at(x);
    let v = density_at(p);
    density_out[i] = raise_by_sources(select(v, 0.0, abs(v) < smoke.floor), x);
}

// Smoke::apply_sources in place on `density_out`.
@compute @workgroup_size(64)
fn smoke_sources(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = launch_index(wid, nwg, lid, WG_SMOKE);
    if (i >= smoke.total) {
        return;
    }
    let f = fields[field_of(i)];
    density_out[i] = raise_by_sources(density_out[i], field_position(f, i - f.size.w));
}

// The blended density at the nodes of the target grid (Smoke::resample,
// and the fill of a new or moved patch in Smoke::sync_patches).
@compute @workgroup_size(64)
fn smoke_resample(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = launch_index(wid, nwg, lid, WG_SMOKE);
    let n = smoke.target_size;
    if (i >= n.x * n.y * n.z) {
        return;
    }
    let g = SmokeField(n, smoke.target_place, vec4<u32>(0u));
    density_out[n.w + i] = density_at(field_position(g, i));
}
