// Shapes of obstacles and smoke sources (twin of lbm-core's
// geometry/shape.rs `Shape`), shared by smoke_advect.wgsl and the render
// stages. Mirrors `GpuShape` in lbm-gpu/src/render.rs. Meshes need the mesh
// buffers of shared/mesh.wgsl, which only the render stages bind.

const SHAPE_SPHERE: u32 = 0u;
const SHAPE_CUBOID: u32 = 1u;
const SHAPE_ORIENTED_BOX: u32 = 2u;
const SHAPE_CYLINDER: u32 = 3u;
const SHAPE_CAPSULE: u32 = 4u;
const SHAPE_MESH: u32 = 5u;
const SHAPE_TUBE: u32 = 6u;

// Per kind:
//   sphere       a.xyz centre, a.w radius
//   cuboid       a.xyz lower corner, b.xyz upper corner
//   oriented box a.xyz centre, b.xyz half sizes, r0..r2 rows of the rotation
//   cylinder     a.xyz one end, b.xyz the other, a.w radius (capsule alike)
//   tube         a.xyz one end, b.xyz the other, a.w outer radius, b.w inner
//   mesh         a.xyz, b.xyz bounding box; r0 = (y0, z0, 1/dy, 1/dz) of its
//                (y, z) bins; info = (first triangle, first bin word, bins
//                along y, bins along z), `count` its triangles
// `value` is a smoke source's density.
struct GpuShape {
    kind: u32,
    value: f32,
    count: u32,
    pad: u32,
    info: vec4<u32>,
    a: vec4<f32>,
    b: vec4<f32>,
    r0: vec4<f32>,
    r1: vec4<f32>,
    r2: vec4<f32>,
}

// R^T v for the rotation with rows r0, r1, r2.
fn shape_to_local(s: GpuShape, v: vec3<f32>) -> vec3<f32> {
    return v.x * s.r0.xyz + v.y * s.r1.xyz + v.z * s.r2.xyz;
}

// R v.
fn shape_to_world(s: GpuShape, v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(s.r0.xyz, v), dot(s.r1.xyz, v), dot(s.r2.xyz, v));
}

// Where p projects on the axis a -> b: (parameter, squared distance to the line).
fn shape_axis_coords(p: vec3<f32>, a: vec3<f32>, b: vec3<f32>) -> vec2<f32> {
    let w = b - a;
    let ww = dot(w, w);
    let ap = p - a;
    let s = select(0.0, dot(ap, w) / ww, ww > 0.0);
    let r = ap - s * w;
    return vec2<f32>(s, dot(r, r));
}

// Shape::contains for every kind but the mesh (false for a mesh).
fn shape_contains(s: GpuShape, p: vec3<f32>) -> bool {
    if (s.kind == SHAPE_SPHERE) {
        let d = p - s.a.xyz;
        return dot(d, d) <= s.a.w * s.a.w;
    }
    if (s.kind == SHAPE_CUBOID) {
        return all(p >= s.a.xyz) && all(p <= s.b.xyz);
    }
    if (s.kind == SHAPE_ORIENTED_BOX) {
        return all(abs(shape_to_local(s, p - s.a.xyz)) <= s.b.xyz);
    }
    if (s.kind == SHAPE_CYLINDER) {
        let c = shape_axis_coords(p, s.a.xyz, s.b.xyz);
        return c.x >= 0.0 && c.x <= 1.0 && c.y <= s.a.w * s.a.w;
    }
    if (s.kind == SHAPE_TUBE) {
        let c = shape_axis_coords(p, s.a.xyz, s.b.xyz);
        return c.x >= 0.0 && c.x <= 1.0 && c.y <= s.a.w * s.a.w && c.y >= s.b.w * s.b.w;
    }
    if (s.kind == SHAPE_CAPSULE) {
        let c = shape_axis_coords(p, s.a.xyz, s.b.xyz);
        let d = p - (s.a.xyz + clamp(c.x, 0.0, 1.0) * (s.b.xyz - s.a.xyz));
        return dot(d, d) <= s.a.w * s.a.w;
    }
    return false;
}
