// Shapes of obstacles and smoke sources (twin of lbm-core's geometry.rs
// `Shape`), shared by smoke_advect.wgsl and the render stages. Mirrors
// `GpuShape` in lbm-gpu/src/render.rs.

const SHAPE_SPHERE: u32 = 0u;
const SHAPE_CUBOID: u32 = 1u;

// A sphere (a.xyz centre, a.w radius) or an axis-aligned box (a.xyz lower
// corner, b.xyz upper corner); `value` is a smoke source's density.
struct GpuShape {
    kind: u32,
    value: f32,
    pad0: u32,
    pad1: u32,
    a: vec4<f32>,
    b: vec4<f32>,
}

// Shape::contains: distance to the centre at most the radius, or
// min <= p <= max on every axis.
fn shape_contains(s: GpuShape, p: vec3<f32>) -> bool {
    if (s.kind == SHAPE_SPHERE) {
        let d = p - s.a.xyz;
        return dot(d, d) <= s.a.w * s.a.w;
    }
    return all(p >= s.a.xyz) && all(p <= s.b.xyz);
}
