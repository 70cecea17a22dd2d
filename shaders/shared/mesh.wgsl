// Triangle meshes for the render stages (twin of lbm-core's
// geometry/mesh.rs `TriMesh`): the inside test by the winding number along
// +x with exactly antisymmetric edge functions and the same tie rule, and
// the first ray hit. Put after shared/shapes.wgsl.
//
// Bindings (group 1): 5 `mesh_tris` (three vec4 corners per triangle, all
// meshes one after the other), 6 `mesh_bins` (per mesh: the CSR starts of
// its (y, z) bins, then the triangle numbers, local to the mesh).

@group(1) @binding(5) var<storage, read> mesh_tris: array<vec4<f32>>;
@group(1) @binding(6) var<storage, read> mesh_bins: array<u32>;

// mesh.rs `edge`: twice the signed area of (a, b, p), the same for (b, a)
// with the opposite sign.
fn mesh_edge(a: vec2<f32>, b: vec2<f32>, p: vec2<f32>) -> f32 {
    if (a.x < b.x || (a.x == b.x && a.y <= b.y)) {
        return (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x);
    }
    return -((a.x - b.x) * (p.y - b.y) - (a.y - b.y) * (p.x - b.x));
}

// mesh.rs `owns`: which direction of an edge holds the points on it.
fn mesh_owns(a: vec2<f32>, b: vec2<f32>) -> bool {
    let d = b - a;
    return d.y < 0.0 || (d.y == 0.0 && d.x > 0.0);
}

fn mesh_bin(v: f32, lo: f32, inv: f32, n: u32) -> u32 {
    return min(u32(max(floor((v - lo) * inv), 0.0)), n - 1u);
}

// TriMesh::winding: signed crossings of the ray from p towards +x.
fn mesh_winding(s: GpuShape, p: vec3<f32>) -> i32 {
    if (any(p < s.a.xyz) || any(p > s.b.xyz)) {
        return 0;
    }
    let ny = s.info.z;
    let nz = s.info.w;
    let k = mesh_bin(p.z, s.r0.y, s.r0.w, nz) * ny + mesh_bin(p.y, s.r0.x, s.r0.z, ny);
    let base = s.info.y;
    let items = base + ny * nz + 1u;
    let q = p.yz;
    var w = 0;
    for (var j = mesh_bins[base + k]; j < mesh_bins[base + k + 1u]; j++) {
        let t = s.info.x + 3u * mesh_bins[items + j];
        let c0 = mesh_tris[t].xyz;
        let c1 = mesh_tris[t + 1u].xyz;
        let c2 = mesh_tris[t + 2u].xyz;
        let q0 = c0.yz;
        let q1 = c1.yz;
        let q2 = c2.yz;
        let o = mesh_edge(q0, q1, q2);
        if (o == 0.0) {
            continue;
        }
        let w0 = mesh_edge(q1, q2, q);
        let w1 = mesh_edge(q2, q0, q);
        let w2 = mesh_edge(q0, q1, q);
        let up = o > 0.0;
        let in0 = select((w0 > 0.0) == up, select(mesh_owns(q2, q1), mesh_owns(q1, q2), up), w0 == 0.0);
        let in1 = select((w1 > 0.0) == up, select(mesh_owns(q0, q2), mesh_owns(q2, q0), up), w1 == 0.0);
        let in2 = select((w2 > 0.0) == up, select(mesh_owns(q1, q0), mesh_owns(q0, q1), up), w2 == 0.0);
        if (in0 && in1 && in2) {
            let sum = w0 + w1 + w2;
            let x = select(c0.x, (w0 * c0.x + w1 * c1.x + w2 * c2.x) / sum, sum != 0.0);
            if (x > p.x) {
                w += select(-1, 1, up);
            }
        }
    }
    return w;
}

// Shape::contains for every kind.
fn obstacle_contains(s: GpuShape, p: vec3<f32>) -> bool {
    if (s.kind == SHAPE_MESH) {
        return mesh_winding(s, p) != 0;
    }
    return shape_contains(s, p);
}

// TriMesh::ray_hit: (t, outward normal) of the first triangle the ray meets
// at t > 0; t < 0 when it meets none.
fn mesh_ray(s: GpuShape, o: vec3<f32>, d: vec3<f32>) -> vec4<f32> {
    var best = vec4<f32>(-1.0, 0.0, 0.0, 0.0);
    for (var i = 0u; i < s.count; i++) {
        let t = s.info.x + 3u * i;
        let a = mesh_tris[t].xyz;
        let e1 = mesh_tris[t + 1u].xyz - a;
        let e2 = mesh_tris[t + 2u].xyz - a;
        let pv = cross(d, e2);
        let det = dot(e1, pv);
        if (abs(det) < 1e-30) {
            continue;
        }
        let inv = 1.0 / det;
        let sv = o - a;
        let u = dot(sv, pv) * inv;
        if (u < 0.0 || u > 1.0) {
            continue;
        }
        let qv = cross(sv, e1);
        let v = dot(d, qv) * inv;
        if (v < 0.0 || u + v > 1.0) {
            continue;
        }
        let h = dot(e2, qv) * inv;
        if (h > 0.0 && (best.x < 0.0 || h < best.x)) {
            best = vec4<f32>(h, normalize(cross(e1, e2)));
        }
    }
    return best;
}
