// Shared by render_light.wgsl and render_rays.wgsl (twins of lbm-core's
// render.rs): the view uniform, the density volume and the obstacles, node
// indexing and the trilinear stencil of `ScalarGrid::sample_linear`.
//
// Bindings (group 1): 0 `view`, 1 `density`, 3 `obstacles`; binding 2 (the
// light volume) and 4 (the image) are declared by the stage that uses them.

const WG_RENDER: u32 = 64u;

// Mirrors `RenderUniform` in lbm-gpu/src/render.rs. Directions and camera
// axes are computed on the host in f64 (as the CPU does) and rounded.
struct RenderUniform {
    // Density nodes per axis; w: bit a set where axis a wraps (periodic).
    size: vec4<u32>,
    // Origin of node 0 (domain units); w: spacing.
    place: vec4<f32>,
    // Normalised direction the light travels in; w: intensity.
    light: vec4<f32>,
    // Light volume: slice axis, the two in-slice axes, number of slices.
    light_axes: vec4<u32>,
    // Per-axis move from one slice to the next (direction / |direction[axis]|);
    // w: path length between slices.
    light_step: vec4<f32>,
    // Camera eye; w: tan(fov / 2).
    eye: vec4<f32>,
    // Camera forward axis; w: aspect ratio (width / height).
    forward: vec4<f32>,
    // Camera right axis.
    right: vec4<f32>,
    // Camera up axis (orthogonal to forward and right).
    up: vec4<f32>,
    // Image width, height, number of obstacles; w: output encoding
    // (ENCODING_SRGB or ENCODING_LINEAR).
    image: vec4<u32>,
    // Extinction, albedo, ambient, ray step in voxels.
    optics: vec4<f32>,
    // Smoke colour; w: transmittance below which a ray stops.
    smoke_color: vec4<f32>,
    // Obstacle colour; w: exposure (factor on the linear colour).
    obstacle_color: vec4<f32>,
    // Background colour; w: a pixel's width per unit of distance (Camera::pixel).
    background: vec4<f32>,
    // Outline colour; w: its width in pixels (0: no outline).
    outline: vec4<f32>,
}

// lbm_core::render::Encoding, as `image.w`.
const ENCODING_SRGB: u32 = 0u;
const ENCODING_LINEAR: u32 = 1u;

@group(1) @binding(0) var<uniform> view: RenderUniform;
@group(1) @binding(1) var<storage, read> density: array<f32>;
@group(1) @binding(3) var<storage, read> obstacles: array<GpuShape>;

fn volume_node(c: vec3<u32>) -> u32 {
    return c.x + view.size.x * (c.y + view.size.y * c.z);
}

fn volume_position(c: vec3<u32>) -> vec3<f32> {
    return view.place.xyz + view.place.w * vec3<f32>(c);
}

fn inside_obstacle(p: vec3<f32>) -> bool {
    for (var k = 0u; k < view.image.z; k++) {
        if (obstacle_contains(obstacles[k], p)) {
            return true;
        }
    }
    return false;
}

// ScalarGrid::index on every axis: wrap (periodic) or clamp.
fn volume_index(i: vec3<i32>) -> vec3<u32> {
    let n = vec3<i32>(view.size.xyz);
    let wrap = ((vec3<u32>(view.size.w) >> vec3<u32>(0u, 1u, 2u)) & vec3<u32>(1u)) != vec3<u32>(0u);
    return vec3<u32>(select(clamp(i, vec3<i32>(0), n - 1), ((i % n) + n) % n, wrap));
}

// The cell of ScalarGrid::sample_linear at p: the low and high node per
// axis (wrapped or clamped) and the fractions. Local coordinates are kept
// within +-1e6 so the i32 conversion stays in range (beyond a clamped edge
// every node is the edge node either way).
struct Trilinear {
    i0: vec3<u32>,
    i1: vec3<u32>,
    t: vec3<f32>,
}

fn trilinear(p: vec3<f32>) -> Trilinear {
    let l = clamp((p - view.place.xyz) / view.place.w, vec3<f32>(-1e6), vec3<f32>(1e6));
    let f = floor(l);
    let i = vec3<i32>(f);
    return Trilinear(volume_index(i), volume_index(i + 1), l - f);
}

// Corner k (bit a: high node on axis a) of the cell: its node and weight,
// in the CPU's order and with its product order.
fn corner_node(s: Trilinear, k: u32) -> u32 {
    let on = vec3<u32>(k & 1u, (k >> 1u) & 1u, (k >> 2u) & 1u) == vec3<u32>(1u);
    return volume_node(select(s.i0, s.i1, on));
}

fn corner_weight(s: Trilinear, k: u32) -> f32 {
    let on = vec3<u32>(k & 1u, (k >> 1u) & 1u, (k >> 2u) & 1u) == vec3<u32>(1u);
    let w = select(1.0 - s.t, s.t, on);
    return w.x * w.y * w.z;
}

// ScalarGrid::sample_linear of the density (zero weights skipped, as there).
fn sample_density(s: Trilinear) -> f32 {
    var v = 0.0;
    for (var k = 0u; k < 8u; k++) {
        let w = corner_weight(s, k);
        if (w != 0.0) {
            v += w * density[corner_node(s, k)];
        }
    }
    return v;
}
