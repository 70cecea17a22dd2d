// One ray per pixel (twin of lbm-core's render.rs `trace` and
// `render_with_light`): marched front to back through the density volume,
// gathering in-scattered light and opacity, ended at the first obstacle
// surface, which is shaded (Lambert, shadowed by the light volume).
//
// Put in front by lbm-gpu: the generated constants, shared/common.wgsl
// (`launch_index`), shared/shapes.wgsl, shared/render.wgsl.
//
// Bindings: group 1 as shared/render.wgsl, plus 2 `light_vol` (read) and
// 4 `pixels` (read_write, one RGB8 pixel per u32: r | g << 8 | b << 16).

// No WGSL literal for infinity: every distance here is far below this.
const FAR: f32 = 3.0e38;

@group(1) @binding(2) var<storage, read> light_vol: array<f32>;
@group(1) @binding(4) var<storage, read_write> pixels: array<u32>;

// ScalarGrid::sample_linear of the light volume.
fn sample_light(s: Trilinear) -> f32 {
    var v = 0.0;
    for (var k = 0u; k < 8u; k++) {
        let w = corner_weight(s, k);
        if (w != 0.0) {
            v += w * light_vol[corner_node(s, k)];
        }
    }
    return v;
}

// Camera::ray: the unit direction through the centre of pixel (px, py).
fn camera_ray(px: f32, py: f32) -> vec3<f32> {
    let t = view.eye.w;
    let aspect = view.forward.w;
    let sx = (2.0 * (px + 0.5) / f32(view.image.x) - 1.0) * t * aspect;
    let sy = (1.0 - 2.0 * (py + 0.5) / f32(view.image.y)) * t;
    return normalize(view.forward.xyz + sx * view.right.xyz + sy * view.up.xyz);
}

// Entry and exit distances through a box; z = 1 when the ray hits it.
fn ray_box(o: vec3<f32>, d: vec3<f32>, lo: vec3<f32>, hi: vec3<f32>) -> vec3<f32> {
    var t0 = 0.0;
    var t1 = FAR;
    for (var a = 0u; a < 3u; a++) {
        if (abs(d[a]) < 1e-30) {
            if (o[a] < lo[a] || o[a] > hi[a]) {
                return vec3<f32>(0.0, 0.0, 0.0);
            }
            continue;
        }
        var ta = (lo[a] - o[a]) / d[a];
        var tb = (hi[a] - o[a]) / d[a];
        if (ta > tb) {
            let s = ta;
            ta = tb;
            tb = s;
        }
        t0 = max(t0, ta);
        t1 = min(t1, tb);
    }
    return vec3<f32>(t0, t1, select(0.0, 1.0, t0 <= t1));
}

struct Hit {
    t: f32,
    normal: vec3<f32>,
    ok: bool,
}

// Shape::ray_hit on a box given by its corners.
fn ray_box_hit(o: vec3<f32>, d: vec3<f32>, lo: vec3<f32>, hi: vec3<f32>) -> Hit {
    let bx = ray_box(o, d, lo, hi);
    if (bx.z == 0.0) {
        return Hit(0.0, vec3<f32>(0.0), false);
    }
    let p = o + bx.x * d;
    var nrm = vec3<f32>(0.0);
    var best = FAR;
    for (var a = 0u; a < 3u; a++) {
        let e_lo = abs(p[a] - lo[a]);
        if (e_lo < best) {
            best = e_lo;
            nrm = vec3<f32>(0.0);
            nrm[a] = -1.0;
        }
        let e_hi = abs(p[a] - hi[a]);
        if (e_hi < best) {
            best = e_hi;
            nrm = vec3<f32>(0.0);
            nrm[a] = 1.0;
        }
    }
    return Hit(bx.x, nrm, true);
}

// Keeps the nearer of two hits at t > 0.
fn nearer(h: Hit, t: f32, n: vec3<f32>) -> Hit {
    if (t > 0.0 && (!h.ok || t < h.t)) {
        return Hit(t, n, true);
    }
    return h;
}

// shape.rs `AxisRay`: a ray in the frame of the axis a -> b.
struct AxisRay {
    len: f32,
    w: vec3<f32>,
    os: f32,
    ds: f32,
    op: vec3<f32>,
    dp: vec3<f32>,
}

fn axis_ray(o: vec3<f32>, d: vec3<f32>, a: vec3<f32>, b: vec3<f32>) -> AxisRay {
    let axis = b - a;
    let len = length(axis);
    // A capsule with both ends at one point is a sphere (the CPU's normalize gives 0).
    let w = select(vec3<f32>(0.0), axis / len, len > 0.0);
    let oa = o - a;
    let os = dot(oa, w);
    let ds = dot(d, w);
    return AxisRay(len, w, os, ds, oa - os * w, d - ds * w);
}

// `AxisRay::side`: the crossings of the side of radius r (r > 0) within
// the axis' length, the radial normal times `sign`.
fn axis_side(h0: Hit, ray: AxisRay, r: f32, sign: f32) -> Hit {
    var h = h0;
    let qa = dot(ray.dp, ray.dp);
    if (qa <= 1e-30 || r <= 0.0) {
        return h;
    }
    let qb = dot(ray.op, ray.dp);
    let qc = dot(ray.op, ray.op) - r * r;
    let disc = qb * qb - qa * qc;
    if (disc >= 0.0) {
        let sq = sqrt(disc);
        for (var k = 0u; k < 2u; k++) {
            let t = (-qb + select(-sq, sq, k == 1u)) / qa;
            let s = ray.os + t * ray.ds;
            if (s >= 0.0 && s <= ray.len) {
                h = nearer(h, t, sign * normalize(ray.op + t * ray.dp));
            }
        }
    }
    return h;
}

// shape.rs `ray_capsule`: the side and the hemispheres at both ends.
fn ray_capsule(o: vec3<f32>, d: vec3<f32>, a: vec3<f32>, b: vec3<f32>, r: f32) -> Hit {
    let ray = axis_ray(o, d, a, b);
    var h = axis_side(Hit(0.0, vec3<f32>(0.0), false), ray, r, 1.0);
    for (var e = 0u; e < 2u; e++) {
        let c = select(a, b, e == 1u);
        let oc = o - c;
        let bb = dot(oc, d);
        let q = oc - bb * d;
        let disc = r * r - dot(q, q);
        if (disc >= 0.0) {
            for (var k = 0u; k < 2u; k++) {
                let t = -bb + select(-sqrt(disc), sqrt(disc), k == 1u);
                let s = ray.os + t * ray.ds;
                if ((e == 0u && s <= 0.0) || (e == 1u && s >= ray.len)) {
                    h = nearer(h, t, normalize(o + t * d - c));
                }
            }
        }
    }
    return h;
}

// shape.rs `ray_tube` (a flat-ended cylinder when inner = 0): the outer
// side, the hole's side (normal towards the axis) and the two annular
// ends; the nearest crossing is the entry.
fn ray_tube(o: vec3<f32>, d: vec3<f32>, a: vec3<f32>, b: vec3<f32>, inner: f32, outer: f32) -> Hit {
    let ray = axis_ray(o, d, a, b);
    var h = axis_side(Hit(0.0, vec3<f32>(0.0), false), ray, outer, 1.0);
    h = axis_side(h, ray, inner, -1.0);
    if (abs(ray.ds) > 1e-30) {
        for (var e = 0u; e < 2u; e++) {
            let cap = select(0.0, ray.len, e == 1u);
            let t = (cap - ray.os) / ray.ds;
            let q = ray.op + t * ray.dp;
            let r2 = dot(q, q);
            if (r2 <= outer * outer && r2 >= inner * inner) {
                h = nearer(h, t, select(-ray.w, ray.w, e == 1u));
            }
        }
    }
    return h;
}

// Shape::ray_hit: first hit and outward normal.
fn ray_shape(o: vec3<f32>, d: vec3<f32>, s: GpuShape) -> Hit {
    var h = Hit(0.0, vec3<f32>(0.0), false);
    if (s.kind == SHAPE_SPHERE) {
        let oc = o - s.a.xyz;
        let r = s.a.w;
        let b = dot(oc, d);
        // b^2 - (|oc|^2 - r^2) of the CPU, as r^2 - |oc - b d|^2 (equal for
        // |d| = 1): no cancellation of two large squares in f32.
        let q = oc - b * d;
        let disc = r * r - dot(q, q);
        if (disc < 0.0) {
            return h;
        }
        let sq = sqrt(disc);
        let t = select(-b + sq, -b - sq, -b - sq > 0.0);
        if (t > 0.0) {
            h = Hit(t, normalize(o + t * d - s.a.xyz), true);
        }
        return h;
    }
    if (s.kind == SHAPE_CUBOID) {
        return ray_box_hit(o, d, s.a.xyz, s.b.xyz);
    }
    if (s.kind == SHAPE_ORIENTED_BOX) {
        let l = ray_box_hit(shape_to_local(s, o - s.a.xyz), shape_to_local(s, d), -s.b.xyz, s.b.xyz);
        return Hit(l.t, shape_to_world(s, l.normal), l.ok);
    }
    if (s.kind == SHAPE_CYLINDER) {
        return ray_tube(o, d, s.a.xyz, s.b.xyz, 0.0, s.a.w);
    }
    if (s.kind == SHAPE_CAPSULE) {
        return ray_capsule(o, d, s.a.xyz, s.b.xyz, s.a.w);
    }
    if (s.kind == SHAPE_TUBE) {
        return ray_tube(o, d, s.a.xyz, s.b.xyz, s.b.w, s.a.w);
    }
    if (ray_box(o, d, s.a.xyz, s.b.xyz).z == 0.0) {
        return h;
    }
    let m = mesh_ray(s, o, d);
    return Hit(m.x, m.yzw, m.x > 0.0);
}

// render.rs `outline_cover`: the products of (1 - coverage) over the box
// edges in front of `mid` (x) and behind it (y).
fn outline_cover(o: vec3<f32>, d: vec3<f32>, lo: vec3<f32>, hi: vec3<f32>, t_end: f32, mid: f32) -> vec2<f32> {
    var front = 1.0;
    var back = 1.0;
    let width = view.outline.w;
    let pixel = view.background.w;
    for (var k = 0u; k < 3u; k++) {
        let i = (k + 1u) % 3u;
        let j = (k + 2u) % 3u;
        let dd = d[i] * d[i] + d[j] * d[j];
        if (dd < 1e-24) {
            continue;
        }
        for (var corner = 0u; corner < 4u; corner++) {
            let ci = select(lo[i], hi[i], (corner & 1u) == 1u);
            let cj = select(lo[j], hi[j], (corner & 2u) == 2u);
            let t = ((ci - o[i]) * d[i] + (cj - o[j]) * d[j]) / dd;
            if (!(t > 0.0 && t < t_end)) {
                continue;
            }
            let ri = o[i] + t * d[i] - ci;
            let rj = o[j] + t * d[j] - cj;
            let r = sqrt(ri * ri + rj * rj);
            let px = pixel * t;
            let half = 0.5 * width * px;
            let along = o[k] + t * d[k];
            if (along < lo[k] - half || along > hi[k] + half) {
                continue;
            }
            let cover = clamp((half - r) / px + 0.5, 0.0, 1.0);
            if (cover > 0.0) {
                if (t < mid) {
                    front *= 1.0 - cover;
                } else {
                    back *= 1.0 - cover;
                }
            }
        }
    }
    return vec2<f32>(front, back);
}

// render.rs `trace`: colour of one ray, linear RGB.
fn trace(o: vec3<f32>, d: vec3<f32>) -> vec3<f32> {
    let n = vec3<f32>(view.size.xyz);
    let h = view.place.w;
    let lo = view.place.xyz;
    let hi = lo + h * (n - 1.0);
    // Nearest obstacle; the first of equal distances, as min_by.
    var hit = Hit(0.0, vec3<f32>(0.0), false);
    for (var k = 0u; k < view.image.z; k++) {
        let c = ray_shape(o, d, obstacles[k]);
        if (c.ok && (!hit.ok || c.t < hit.t)) {
            hit = c;
        }
    }
    let t_end = select(FAR, hit.t, hit.ok);
    let ext = view.optics.x;
    let albedo = view.optics.y;
    let ambient = view.optics.z;
    var color = vec3<f32>(0.0);
    var tr = 1.0;
    let bx = ray_box(o, d, lo, hi);
    if (bx.z != 0.0) {
        let ds = view.optics.w * h;
        let stop = min(bx.y, t_end);
        // t = t0 + (k + 1/2) ds from k, not by summing ds (f32 would drift).
        for (var k = 0u; k < 16777216u; k++) {
            let t = bx.x + (f32(k) + 0.5) * ds;
            if (!(t < stop && tr > view.smoke_color.w)) {
                break;
            }
            // One cell lookup for both volumes (same nodes).
            let cell = trilinear(o + t * d);
            let rho = max(sample_density(cell), 0.0);
            if (rho > 0.0) {
                let alpha = 1.0 - exp(-ext * rho * ds);
                let l = sample_light(cell) * albedo + ambient;
                color += tr * alpha * l * view.smoke_color.xyz;
                tr *= 1.0 - alpha;
            }
        }
    }
    var behind = view.background.xyz;
    if (hit.ok) {
        let q = o + hit.t * d;
        let lambert = max(-dot(hit.normal, view.light.xyz), 0.0);
        // Light at the surface, one voxel out (inside the body it is zero).
        let lit = sample_light(trilinear(q + hit.normal * h)) / max(view.light.w, 1e-12);
        let s = ambient + (1.0 - ambient) * lambert * lit;
        behind = view.obstacle_color.xyz * s;
    }
    if (view.outline.w > 0.0) {
        let mid = select(FAR, 0.5 * (bx.x + bx.y), bx.z != 0.0);
        let keep = outline_cover(o, d, lo, hi, t_end, mid);
        behind = view.outline.xyz * (1.0 - keep.y) + keep.y * behind;
        return view.outline.xyz * (1.0 - keep.x) + keep.x * (color + tr * behind);
    }
    return color + tr * behind;
}

@compute @workgroup_size(64)
fn render_rays(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = launch_index(wid, nwg, lid, WG_RENDER);
    let w = view.image.x;
    if (i >= w * view.image.y) {
        return;
    }
    let c = trace(view.eye.xyz, camera_ray(f32(i % w), f32(i / w)));
    // As lbm_core::render::encode_channel: exposure, clamp, the sRGB curve
    // (IEC 61966-2-1) unless linear, then round half away from zero.
    let v = clamp(c * view.obstacle_color.w, vec3<f32>(0.0), vec3<f32>(1.0));
    var e = v;
    if (view.image.w == ENCODING_SRGB) {
        e = select(1.055 * pow(v, vec3<f32>(1.0 / 2.4)) - 0.055, 12.92 * v, v <= vec3<f32>(0.0031308));
    }
    let b = vec3<u32>(floor(e * 255.0 + 0.5));
    pixels[i] = b.x | (b.y << 8u) | (b.z << 16u);
}
