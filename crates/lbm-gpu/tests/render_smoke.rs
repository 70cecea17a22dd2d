//! The GPU smoke and render stages against their CPU twins
//! (`lbm_core::smoke`, `lbm_core::render`) on the same inputs:
//!
//! - render: the same density field, sphere and box on both; the images'
//!   mean absolute pixel difference must be under 1 % (the bound),
//!   and the light volumes agree to f32 round-off;
//! - smoke: a coarse grid and a patch whose velocity is a known linear field
//!   (rigid rotation plus a uniform drift, set as equilibrium populations),
//!   advected a few steps, the patch moved and stopped on the way; the GPU
//!   fields must match the CPU's within a stated f32 tolerance and never
//!   leave the range of the initial field and the sources;
//! - the whole device path: GPU smoke resampled and rendered on the device
//!   against CPU resample + render;
//! - the `#[repr(C)]` twins of the new shader structs against naga's layout.
//!
//! Without an adapter the GPU tests print why and pass, unless
//! `LBM_REQUIRE_GPU=1` (CI on lavapipe), where they fail. Image size: see
//! [`image_size`].

use std::time::Instant;

use lbm_core::prelude::*;
use lbm_core::refine::{FieldSampler, PatchSpec, fine_spec};
use lbm_core::render::{Camera, Image, Light, RenderParams, light_volume, render};
use lbm_core::smoke::{ScalarGrid, Smoke, SmokeParams, SmokeSource};
use lbm_gpu::{GpuBackend, GpuOptions, GpuRenderer, GpuSmoke, GpuVolume, naga, shader};

use crate::common;
use common::gpu;

/// Image size of the render comparisons: 192x160 by default, `LBM_RENDER_PX=WxH`
/// to change it. The per-pixel work is the same at any size (one ray, the
/// same step along it, the same light volume), so the mean difference is an
/// average over pixels of the same scene: 30 720 pixels sample every kind
/// (clear and dense smoke, lit and shadowed sphere and box, silhouettes,
/// background) thousands of times, and 512x512 only samples them more
/// densely. Non-square, so a swapped aspect ratio would show.
fn image_size() -> (usize, usize) {
    std::env::var("LBM_RENDER_PX")
        .ok()
        .and_then(|s| s.split_once('x').and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?))))
        .unwrap_or((192, 160))
}

/// Largest difference of one channel, and how many channels differ by more than 2/255.
fn pixel_stats(a: &Image, b: &Image) -> (u8, usize) {
    let d = a.rgb.iter().zip(&b.rgb).map(|(x, y)| x.abs_diff(*y));
    d.fold((0, 0), |(m, n), v| (m.max(v), n + (v > 2) as usize))
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// A density with smooth blobs, a sharp-edged slab and a thin sheet: clear
/// and dense regions, soft and hard edges.
fn test_density(dims: Dims, spacing: f64) -> ScalarGrid {
    let mut g = ScalarGrid::new(dims, [0.0; 3], spacing, [false; 3]);
    for i in 0..dims.cells() {
        let p = g.position(dims.coords(i));
        let blob = |c: [f64; 3], r: f64, a: f64| {
            let r2: f64 = (0..3).map(|k| (p[k] - c[k]).powi(2)).sum();
            a * (-r2 / (r * r)).exp()
        };
        let mut v = blob([12.0, 14.0, 10.0], 6.0, 2.5) + blob([28.0, 20.0, 16.0], 4.0, 4.0);
        if (20.0..26.0).contains(&p[0]) && (4.0..10.0).contains(&p[1]) && (6.0..22.0).contains(&p[2]) {
            v += 1.5;
        }
        if (p[1] - 24.0).abs() < 0.8 {
            v += 0.6 * (0.3 * p[0]).sin().abs();
        }
        g.data[i] = v as f32;
    }
    g
}

fn scene_obstacles() -> Vec<Shape> {
    vec![
        Shape::Sphere { center: [18.0, 13.0, 15.0], radius: 5.5 },
        Shape::Cuboid { min: [3.0, 0.0, 2.0], max: [36.0, 2.5, 26.0] },
    ]
}

/// One obstacle of every other kind: cylinder, capsule, tube, turned box,
/// a sphere mesh and a turned prism mesh (a wing-like outline).
fn more_obstacles() -> Vec<Shape> {
    use lbm_core::geometry::{Rotation, TriMesh};
    use std::sync::Arc;
    let r = Rotation::from_degrees_xyz([20.0, -35.0, 50.0]);
    let outline: Vec<[f64; 2]> = (0..48)
        .map(|k| std::f64::consts::TAU * k as f64 / 48.0)
        .map(|a| [8.0 + 6.0 * a.cos(), 22.0 + 1.8 * a.sin() * (1.0 + 0.4 * a.cos())])
        .collect();
    let wing = TriMesh::prism(&outline, 2, 4.0, 20.0).unwrap().mapped(|p| r.about([8.0, 22.0, 12.0], p)).unwrap();
    vec![
        Shape::Cylinder { a: [24.0, 20.0, 4.0], b: [34.0, 26.0, 14.0], radius: 3.0 },
        Shape::Capsule { a: [4.0, 6.0, 20.0], b: [14.0, 4.0, 24.0], radius: 2.5 },
        Shape::Tube { a: [29.0, 25.0, 19.0], b: [35.0, 28.0, 24.0], inner: 1.6, outer: 3.2 },
        Shape::Cuboid { min: [28.0, 4.0, 18.0], max: [35.0, 9.0, 24.0] }.rotated(&r, [31.5, 6.5, 21.0]),
        Shape::Mesh(Arc::new(TriMesh::icosphere([18.0, 13.0, 15.0], 5.5, 3).unwrap())),
        Shape::Mesh(Arc::new(wing)),
    ]
}

#[test]
fn every_shape_kind_shadows_and_renders_as_on_the_cpu() {
    let Some(b) = gpu() else { return };
    let density = test_density(Dims::new(40, 32, 28), 1.0);
    let obstacles = more_obstacles();
    let vol = GpuVolume::upload(b, &density).unwrap();
    let mut r = GpuRenderer::new(b).unwrap();
    let light = Light { direction: [0.4, -1.0, -0.3], intensity: 1.3 };
    let cpu = light_volume(&density, &obstacles, &light, 0.25);
    let gpu_light = r.light_volume(&vol, &obstacles, &light, 0.25).unwrap();
    let err = max_abs_diff(&cpu.data, &gpu_light.data);
    println!("light volume with every shape kind: max |GPU - CPU| = {err:.3e}");
    // As light_volume_matches_the_cpu: f32 slices against f64. A node the
    // two inside tests disagreed on would differ by the full intensity.
    assert!(err <= 2e-5 * light.intensity as f32, "light volume differs by {err}");
    let p = RenderParams::default();
    for (name, cam) in [
        ("front", scene_camera([20.0, 18.0, 75.0], [20.0, 12.0, 14.0])),
        ("corner, from above", scene_camera([-6.0, 30.0, 34.0], [22.0, 10.0, 12.0])),
    ] {
        let cpu = render(&density, &obstacles, &cam, &light, &p);
        let gpu = r.render_grid(b, &density, &obstacles, &cam, &light, &p).unwrap();
        let mean = gpu.mean_abs_diff(&cpu);
        let (max, over2) = pixel_stats(&gpu, &cpu);
        println!(
            "every shape kind, {name}: mean |GPU - CPU| = {:.3e} % of 255, max {max}/255, {over2} of {} channels off by more than 2",
            100.0 * mean,
            cpu.rgb.len()
        );
        // The bound of render_matches_the_cpu_within_one_percent.
        assert!(mean < 0.01, "{name}: mean pixel difference {:.3} % >= 1 %", 100.0 * mean);
        // The obstacles show: fewer background pixels than without them.
        let bare = render(&density, &[], &cam, &light, &p);
        let changed = (0..cpu.rgb.len()).filter(|&i| cpu.rgb[i] != bare.rgb[i]).count();
        assert!(changed > cpu.rgb.len() / 20, "{name}: the obstacles change only {changed} channels");
    }
}

fn scene_camera(eye: [f64; 3], target: [f64; 3]) -> Camera {
    let (width, height) = image_size();
    Camera { width, height, ..Camera::looking_at(eye, target) }
}

#[test]
fn light_volume_matches_the_cpu() {
    let Some(b) = gpu() else { return };
    let density = test_density(Dims::new(40, 32, 28), 1.0);
    let obstacles = scene_obstacles();
    let vol = GpuVolume::upload(b, &density).unwrap();
    let mut r = GpuRenderer::new(b).unwrap();
    // Dominant axis y travelling down (slices in reverse), x travelling up, z with a tie broken as max_by.
    for dir in [[0.4, -1.0, -0.3], [0.9, 0.35, -0.5], [0.5, -0.2, 0.5]] {
        let light = Light { direction: dir, intensity: 1.3 };
        let cpu = light_volume(&density, &obstacles, &light, 0.25);
        let t = Instant::now();
        let gpu = r.light_volume(&vol, &obstacles, &light, 0.25).unwrap();
        println!("light volume on the GPU: {:.2?}", t.elapsed());
        let err = max_abs_diff(&cpu.data, &gpu.data);
        let max = cpu.data.iter().cloned().fold(0.0, f32::max);
        println!("light {dir:?}: max |GPU - CPU| = {err:.3e} (values up to {max})");
        // Each slice is one exp and a bilinear blend of the previous one in
        // f32 (relative round-off ~1e-7 each) instead of f64: the error grows
        // about linearly with the ~40 slices, ~4e-6 of the intensity;
        // 2e-5 leaves a 5x margin.
        assert!(err <= 2e-5 * light.intensity as f32, "light volume differs by {err}");
    }
}

#[test]
fn render_matches_the_cpu_within_one_percent() {
    let Some(b) = gpu() else { return };
    let density = test_density(Dims::new(40, 32, 28), 1.0);
    let obstacles = scene_obstacles();
    let light = Light::default();
    let p = RenderParams::default();
    let mut r = GpuRenderer::new(b).unwrap();
    // A tiny first frame, so the timings below leave out the driver's first-dispatch compile.
    let tiny = Camera { width: 8, height: 8, ..scene_camera([20.0, 18.0, 75.0], [20.0, 12.0, 14.0]) };
    r.render_grid(b, &density, &obstacles, &tiny, &light, &p).unwrap();
    let mut wrapped = density.clone();
    wrapped.periodic = [true, false, true];
    for (name, density, cam) in [
        ("front", &density, scene_camera([20.0, 18.0, 75.0], [20.0, 12.0, 14.0])),
        ("corner, from above", &density, scene_camera([-6.0, 30.0, 34.0], [22.0, 10.0, 12.0])),
        // Samples in the last cell of x and z read across the wrap.
        ("periodic in x and z", &wrapped, scene_camera([52.0, 20.0, 45.0], [20.0, 12.0, 14.0])),
    ] {
        let t = Instant::now();
        let cpu = render(density, &obstacles, &cam, &light, &p);
        let t_cpu = t.elapsed();
        let t = Instant::now();
        let gpu = r.render_grid(b, density, &obstacles, &cam, &light, &p).unwrap();
        let t_gpu = t.elapsed();
        let mean = gpu.mean_abs_diff(&cpu);
        let (max, over2) = pixel_stats(&gpu, &cpu);
        println!(
            "{name} ({}x{}): mean |GPU - CPU| = {:.3e} % of 255, max {max}/255, {over2} of {} channels off by more than 2; \
             CPU {t_cpu:.2?}, GPU {t_gpu:.2?} ({})",
            cam.width,
            cam.height,
            100.0 * mean,
            cpu.rgb.len(),
            b.device_name()
        );
        // The bound.
        assert!(mean < 0.01, "{name}: mean pixel difference {:.3} % >= 1 %", 100.0 * mean);
        // Not a blank frame that would agree trivially: smoke, obstacles and background all show.
        let distinct: std::collections::HashSet<[u8; 3]> =
            (0..cpu.height).flat_map(|y| (0..cpu.width).map(move |x| (x, y))).map(|(x, y)| cpu.pixel(x, y)).collect();
        assert!(distinct.len() > 500, "{name}: only {} distinct colours", distinct.len());
    }
    // The encoding and exposure reach the shader: linear output at twice
    // the exposure agrees as well, and differs from the default frame.
    let cam = scene_camera([20.0, 18.0, 75.0], [20.0, 12.0, 14.0]);
    let q = RenderParams { encoding: lbm_core::render::Encoding::Linear, exposure: 2.0, ..p };
    let cpu = render(&density, &obstacles, &cam, &light, &q);
    let gpu = r.render_grid(b, &density, &obstacles, &cam, &light, &q).unwrap();
    let mean = gpu.mean_abs_diff(&cpu);
    let other = cpu.mean_abs_diff(&render(&density, &obstacles, &cam, &light, &p));
    println!(
        "linear, exposure 2: mean |GPU - CPU| = {:.3e} % of 255; {:.2} % from the sRGB frame",
        100.0 * mean,
        100.0 * other
    );
    assert!(mean < 0.01, "linear, exposure 2: mean pixel difference {:.3} % >= 1 %", 100.0 * mean);
    assert!(other > 0.01, "the encoding and exposure change the frame: {:.3} %", 100.0 * other);
    // The domain box's outline, from the corner view (edges in front of and
    // behind the smoke, and behind obstacles): the same bound.
    let cam = scene_camera([-6.0, 30.0, 34.0], [22.0, 10.0, 12.0]);
    let q = RenderParams { outline: Some(lbm_core::render::Outline { width: 2.0, ..Default::default() }), ..p };
    let cpu = render(&density, &obstacles, &cam, &light, &q);
    let gpu = r.render_grid(b, &density, &obstacles, &cam, &light, &q).unwrap();
    let mean = gpu.mean_abs_diff(&cpu);
    let (max, over2) = pixel_stats(&gpu, &cpu);
    let bare = render(&density, &obstacles, &cam, &light, &p);
    let lined =
        (0..cpu.width * cpu.height).filter(|&i| cpu.rgb[3 * i..3 * i + 3] != bare.rgb[3 * i..3 * i + 3]).count();
    println!(
        "outline: mean |GPU - CPU| = {:.3e} % of 255, max {max}/255, {over2} channels off by more than 2; \
         {lined} of {} pixels changed by the lines",
        100.0 * mean,
        cpu.width * cpu.height
    );
    assert!(mean < 0.01, "outline: mean pixel difference {:.3} % >= 1 %", 100.0 * mean);
    // Twelve edges of a box filling much of the frame, 2 px wide: at least
    // one frame height of line pixels.
    assert!(lined > cpu.height, "the outline changed only {lined} pixels");
}

/// Coarse grid of the smoke tests: periodic in x (wrapped stencils), walls elsewhere.
fn smoke_coarse() -> GridSpec {
    let bc = Boundaries {
        faces: [FaceBc::Periodic, FaceBc::Periodic, FaceBc::WALL, FaceBc::WALL, FaceBc::WALL, FaceBc::WALL],
    };
    GridSpec::new(Dims::new(24, 20, 16), 0.8, bc)
}

/// Rigid rotation about the axis x = 11.5, y = 9.5 (parallel to z) plus a
/// drift: linear, so trilinear interpolation reproduces it on every grid,
/// and |u| <= 0.15 cells per step.
fn flow(p: [f64; 3]) -> [f64; 3] {
    let w = 0.009;
    [-w * (p[1] - 9.5) + 0.02, w * (p[0] - 11.5) - 0.01, 0.035]
}

/// A grid whose stored state is the equilibrium of [`flow`] at its nodes.
fn flow_grid(b: &GpuBackend, spec: &GridSpec) -> lbm_gpu::GpuGrid {
    let mut g = b.create_grid(spec, &Geometry::from_faces(spec)).unwrap();
    let d = spec.dims;
    let u: Vec<[f32; 3]> = (0..d.cells())
        .map(|c| {
            let x = d.coords(c);
            let p: [f64; 3] = std::array::from_fn(|a| spec.origin[a] + spec.spacing * x[a] as f64);
            flow(p).map(|v| v as f32)
        })
        .collect();
    let f = equilibrium_populations::<D3Q19, f32>(&vec![1.0; d.cells()], &u);
    b.upload_populations(&mut g, &f).unwrap();
    g
}

/// Two blobs and a box with a hard edge (a non-monotone cubic would overshoot it).
fn initial_smoke(spec: &GridSpec) -> Vec<f32> {
    initial_smoke_on(&ScalarGrid::on_grid(spec, true))
}

/// [`initial_smoke`] at the nodes of `g` (which may be finer than the lattice).
fn initial_smoke_on(g: &ScalarGrid) -> Vec<f32> {
    let d = g.dims;
    (0..d.cells())
        .map(|c| {
            let p = g.position(d.coords(c));
            let r2 = |q: [f64; 3]| (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>();
            let mut v = 0.9 * (-r2([9.0, 8.0, 7.0]) / 9.0).exp() + 0.5 * (-r2([17.0, 12.0, 9.0]) / 4.0).exp();
            if (3.0..=6.0).contains(&p[0]) && (12.0..=15.0).contains(&p[1]) && (4.0..=11.0).contains(&p[2]) {
                v = 1.0;
            }
            v as f32
        })
        .collect()
}

fn smoke_sources() -> Vec<SmokeSource> {
    vec![
        SmokeSource { shape: Shape::Sphere { center: [20.3, 5.2, 6.6], radius: 1.7 }, density: 1.25 },
        SmokeSource { shape: Shape::Cuboid { min: [10.2, 9.1, 1.6], max: [11.9, 10.8, 3.3] }, density: 0.7 },
        // The other kinds a source may have (not a mesh: the GPU smoke stage has no triangles).
        SmokeSource { shape: Shape::Capsule { a: [4.2, 14.1, 8.3], b: [7.9, 16.6, 10.2], radius: 1.1 }, density: 0.9 },
        SmokeSource {
            shape: Shape::Cylinder { a: [15.1, 3.3, 11.2], b: [16.4, 3.9, 13.7], radius: 0.9 },
            density: 1.1,
        },
        SmokeSource {
            shape: Shape::Cuboid { min: [3.1, 3.2, 3.3], max: [5.4, 4.9, 5.2] }
                .rotated(&lbm_core::geometry::Rotation::from_degrees_xyz([25.0, 10.0, -40.0]), [4.25, 4.05, 4.25]),
            density: 0.8,
        },
    ]
}

/// The CPU smoke and the GPU smoke on the same state, and the grids both take their velocity from.
struct SmokePair {
    cpu: Smoke,
    gpu: GpuSmoke,
    coarse: lbm_gpu::GpuGrid,
    spec: GridSpec,
    patch: Option<(GridSpec, lbm_gpu::GpuGrid)>,
    /// Times of GpuSmoke::advect (queue drained), for the printout.
    gpu_times: Vec<std::time::Duration>,
}

impl SmokePair {
    fn new(b: &GpuBackend) -> Self {
        Self::with_params(b, SmokeParams::default(), smoke_sources())
    }

    fn with_params(b: &GpuBackend, params: SmokeParams, sources: Vec<SmokeSource>) -> Self {
        let spec = smoke_coarse();
        let mut cpu = Smoke::new(&spec, sources.clone(), params.clone());
        let mut gpu = GpuSmoke::new(b, &spec, sources, params).unwrap();
        let init = initial_smoke_on(cpu.coarse());
        cpu.coarse_mut().data = init.clone();
        gpu.upload_coarse(&init).unwrap();
        // As lbm-scene's pipeline: the sources once at the start.
        cpu.apply_sources();
        gpu.apply_sources().unwrap();
        Self { cpu, gpu, coarse: flow_grid(b, &spec), spec, patch: None, gpu_times: vec![] }
    }

    /// Starts, moves or stops the patch (fine fields synced on both).
    fn set_patch(&mut self, b: &GpuBackend, origin: Option<[f64; 3]>) {
        self.patch = origin.map(|o| {
            let fine = fine_spec(&self.spec, &PatchSpec::new(o, Dims::new(17, 15, 13), 2)).unwrap();
            let g = flow_grid(b, &fine);
            (fine, g)
        });
        let specs = [self.patch.as_ref().map(|(s, _)| s.clone())];
        self.cpu.sync_patches(&specs);
        self.gpu.sync_patches(&specs).unwrap();
    }

    fn step(&mut self, b: &GpuBackend) {
        // The CPU's velocity: the sampler of Refined::sampler, over the same device fields.
        let mut grids = vec![];
        if let Some((s, g)) = &self.patch {
            grids.push((s.clone(), b.macroscopic(g).unwrap()));
        }
        grids.push((self.spec.clone(), b.macroscopic(&self.coarse).unwrap()));
        let sampler = FieldSampler::new(grids);
        self.cpu.advect(|p| sampler.sample(p).1, 1.0);
        let patches: Vec<(&GridSpec, &lbm_gpu::GpuGrid)> = self.patch.iter().map(|(s, g)| (s, g)).collect();
        let t = Instant::now();
        self.gpu.advect(b, &self.coarse, &patches, 1.0).unwrap();
        b.sync().unwrap();
        self.gpu_times.push(t.elapsed());
    }

    /// Max |GPU - CPU| over the coarse and the fine field, printed.
    fn compare(&self, when: &str) -> f32 {
        let gc = self.gpu.download_coarse().unwrap();
        let mut err = max_abs_diff(&gc.data, &self.cpu.coarse().data);
        let fine = self.gpu.download_fine(0).unwrap();
        assert_eq!(fine.is_some(), self.cpu.fine(0).is_some(), "{when}: patch field present on one side only");
        let mut fine_err = 0.0;
        if let (Some(g), Some(c)) = (fine, self.cpu.fine(0)) {
            assert_eq!((g.dims, g.origin), (c.dims, c.origin));
            fine_err = max_abs_diff(&g.data, &c.data);
            err = err.max(fine_err);
        }
        println!(
            "{when}: max |GPU - CPU| coarse {:.3e}, fine {fine_err:.3e}",
            max_abs_diff(&gc.data, &self.cpu.coarse().data)
        );
        err
    }

    /// Every GPU value within [lo, hi].
    fn check_range(&self, lo: f32, hi: f32, when: &str) {
        let mut vals = self.gpu.download_coarse().unwrap().data;
        if let Some(f) = self.gpu.download_fine(0).unwrap() {
            vals.extend(f.data);
        }
        let (mn, mx) = vals.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        println!("{when}: GPU range [{mn}, {mx}] within [{lo}, {hi}]");
        assert!(mn >= lo && mx <= hi, "{when}: GPU density [{mn}, {mx}] leaves [{lo}, {hi}]");
    }
}

/// f32 tolerance of the smoke comparison. A back-traced point is
/// `x - u` with |x| <= 24: f32 rounds it by ~2e-6 cells (the CPU's f64 by
/// nothing that counts); the densities change by at most ~1 per cell (the
/// box edge), so a sample moves by ~2e-6, plus ~1e-6 of round-off in the 21
/// cubic evaluations. The scheme does not amplify an error (each value is
/// bounded by the values it reads), so per step the errors add: 12 steps
/// and two patch fills give ~5e-5; 2e-4 is a 4x margin.
const SMOKE_TOL: f32 = 2e-4;

#[test]
fn smoke_advection_matches_the_cpu_and_stays_in_range() {
    let Some(b) = gpu() else { return };
    let t0 = Instant::now();
    let mut s = SmokePair::new(b);
    let init = initial_smoke(&s.spec);
    // The bound: the initial field (sources only raise values) and the
    // sources' densities; below, 0, where the cutoff sets a value that fell
    // under its floor (SmokeParams::cutoff, on by default).
    let lo = init.iter().cloned().fold(f32::INFINITY, f32::min).min(0.0);
    let hi = smoke_sources().iter().map(|s| s.density).fold(init.iter().cloned().fold(0.0, f32::max), f32::max);
    assert!(s.compare("after the sources") == 0.0, "the sources are exact on both");
    s.set_patch(b, Some([6.0, 5.0, 4.0]));
    assert!(s.compare("patch started (filled from the coarse field)") <= SMOKE_TOL);
    let mut worst = 0.0f32;
    for k in 1..=12 {
        s.step(b);
        if k == 5 {
            // Moved by one fine cell in x and y: refilled from the blended density.
            s.set_patch(b, Some([6.5, 5.5, 4.0]));
            worst = worst.max(s.compare("patch moved"));
        }
        if k == 10 {
            s.set_patch(b, None);
        }
        if k % 4 == 0 || k == 12 {
            worst = worst.max(s.compare(&format!("step {k}")));
            s.check_range(lo, hi, &format!("step {k}"));
        }
    }
    let mut times = s.gpu_times.clone();
    times.sort();
    println!(
        "smoke: worst max |GPU - CPU| = {worst:.3e} (tolerance {SMOKE_TOL:e}); GPU advect (velocity gather \
         included) first step {:.2?}, median {:.2?}; {:.2?} in all",
        s.gpu_times[0],
        times[times.len() / 2],
        t0.elapsed()
    );
    assert!(worst <= SMOKE_TOL, "smoke differs by {worst}");
    // The smoke moved: the comparison is not of two unchanged fields.
    let moved = max_abs_diff(&s.cpu.coarse().data, &init);
    assert!(moved > 0.1, "the flow moved the smoke by only {moved}");
    // The cutoff on the device: the initial field's tail (down to 2e-18)
    // was advected twelve times, and no value is left between 0 and the floor.
    let floor = SmokeParams::default().density_floor(&smoke_sources()) as f32;
    let gpu_coarse = s.gpu.download_coarse().unwrap().data;
    let below = gpu_coarse.iter().filter(|&&v| v > 0.0 && v < floor).count();
    let zero = gpu_coarse.iter().filter(|&&v| v == 0.0).count();
    println!("GPU coarse field: {zero} nodes at 0, {below} between 0 and the floor {floor:e}");
    assert!(zero > 0, "the initial field's tail was cut to 0");
    assert_eq!(below, 0, "the GPU left values under the cutoff's floor");
}

/// Smoke finer than the flow (coarse density at 2 nodes per lattice node,
/// the patch's at 3): the same fields on both backends, within the same
/// tolerance as at the lattice's resolution (the argument of [`SMOKE_TOL`]
/// holds per node whatever the spacing: densities change by at most ~1 per
/// node and back-traced points round as before).
///
/// The sources are [`smoke_sources`] moved by a few hundredths of a cell:
/// at half-cell spacing a node lies exactly on the first sphere (offsets
/// 0.8, 1.2, 0.9 from its centre, radius 1.7), where f32 and f64 may decide
/// "inside" differently and the node differs by the whole source density.
#[test]
fn finer_smoke_matches_the_cpu() {
    let Some(b) = gpu() else { return };
    let params = SmokeParams { coarse_resolution: 2, fine_resolution: vec![3], ..SmokeParams::default() };
    let sources: Vec<SmokeSource> = smoke_sources()
        .into_iter()
        .map(|s| SmokeSource { shape: s.shape.translated([0.0137, 0.0213, 0.0171]), ..s })
        .collect();
    let mut s = SmokePair::with_params(b, params, sources);
    assert!(s.compare("fine smoke, after the sources") == 0.0, "off the nodes, the sources are exact on both");
    let d = s.spec.dims;
    let want = Dims::new(2 * d.nx, 2 * d.ny - 1, 2 * d.nz - 1);
    assert_eq!(s.cpu.coarse().dims, want, "x wraps (2 n nodes), y and z clamp (2 (n - 1) + 1)");
    assert_eq!(s.gpu.download_coarse().unwrap().dims, want);
    s.set_patch(b, Some([6.0, 5.0, 4.0]));
    let f = s.cpu.fine(0).unwrap();
    assert_eq!((f.dims, f.spacing), (Dims::new(49, 43, 37), 0.5 / 3.0), "17 x 15 x 13 fine nodes, 3 per node");
    let mut worst = s.compare("fine smoke, patch started");
    for k in 1..=6 {
        s.step(b);
        if k == 3 {
            s.set_patch(b, Some([6.5, 5.5, 4.0]));
            worst = worst.max(s.compare("fine smoke, patch moved"));
        }
        if k % 2 == 0 {
            worst = worst.max(s.compare(&format!("fine smoke, step {k}")));
        }
    }
    println!("finer smoke: worst max |GPU - CPU| = {worst:.3e} (tolerance {SMOKE_TOL:e})");
    assert!(worst <= SMOKE_TOL, "finer smoke differs by {worst}");
    // The render volume spans the lattice's domain on both, at the spacing asked.
    let cpu = s.cpu.resample(0.5);
    let gpu = s.gpu.resample(0.5).unwrap().download().unwrap();
    assert_eq!((cpu.dims, gpu.dims), (Dims::new(47, 39, 31), Dims::new(47, 39, 31)));
    let err = max_abs_diff(&cpu.data, &gpu.data);
    println!("finer smoke resampled at 1/2: max |GPU - CPU| = {err:.3e}");
    assert!(err <= SMOKE_TOL, "resampled finer smoke differs by {err}");
}

/// The hardest case for the range: noise in [-1, 2] (every node a local
/// extremum, where an unlimited cubic overshoots most), with a patch.
#[test]
fn noisy_smoke_never_leaves_its_range() {
    let Some(b) = gpu() else { return };
    let mut s = SmokePair::new(b);
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let noise: Vec<f32> = (0..s.spec.dims.cells())
        .map(|_| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            -1.0 + 3.0 * (seed >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect();
    s.cpu.coarse_mut().data = noise.clone();
    s.gpu.upload_coarse(&noise).unwrap();
    let lo = noise.iter().cloned().fold(f32::INFINITY, f32::min);
    let hi = noise.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
    s.set_patch(b, Some([6.0, 5.0, 4.0]));
    let mut worst = s.compare("noise, patch started");
    for k in 1..=3 {
        s.step(b);
        worst = worst.max(s.compare(&format!("noise, step {k}")));
        // Sources (0.7, 1.25) lie inside [lo, hi], so the bound is the noise's own.
        s.check_range(lo, hi, &format!("noise, step {k}"));
    }
    // Gradients up to 3 per cell: three times the smooth case's per-step error, fewer steps.
    assert!(worst <= SMOKE_TOL, "noisy smoke differs by {worst}");
}

/// The velocity is copied out of the macroscopic planes wherever the
/// population split puts them: with 3 planes per binding, ux and uy sit in
/// the first output buffer and uz in the second. Same smoke, bit for bit.
#[test]
fn split_bindings_gather_the_same_velocity() {
    let Some(b) = gpu() else { return };
    let split = GpuBackend::with_options(GpuOptions { planes_per_binding: Some(3), ..Default::default() }).unwrap();
    let spec = smoke_coarse();
    if let Err(e) = split.create_grid(&spec, &Geometry::from_faces(&spec)) {
        println!("3 planes per binding do not fit this adapter's bindings, nothing to compare: {e}");
        return;
    }
    let run = |b: &GpuBackend| {
        let mut s = SmokePair::new(b);
        s.set_patch(b, Some([6.0, 5.0, 4.0]));
        s.step(b);
        s.step(b);
        s
    };
    let (plain, other) = (run(b), run(&split));
    assert_eq!(other.coarse.planes_per_binding(), 3);
    assert_eq!(plain.gpu.download_coarse().unwrap(), other.gpu.download_coarse().unwrap(), "coarse field");
    assert_eq!(plain.gpu.download_fine(0).unwrap(), other.gpu.download_fine(0).unwrap(), "fine field");
    println!("3 planes per binding: same smoke as {} per binding", plain.coarse.planes_per_binding());
}

#[test]
fn device_smoke_renders_like_the_cpu() {
    let Some(b) = gpu() else { return };
    let mut s = SmokePair::new(b);
    s.set_patch(b, Some([6.0, 5.0, 4.0]));
    for _ in 0..4 {
        s.step(b);
    }
    // Resampled at the patch's resolution on both sides; the GPU one stays on the device.
    let t = Instant::now();
    let vol = s.gpu.resample(0.5).unwrap();
    let cpu_vol = s.cpu.resample(0.5);
    let gpu_vol = vol.download().unwrap();
    assert_eq!((gpu_vol.dims, gpu_vol.spacing), (cpu_vol.dims, cpu_vol.spacing));
    let err = max_abs_diff(&gpu_vol.data, &cpu_vol.data);
    println!("resample(0.5) {:?}: max |GPU - CPU| = {err:.3e}", cpu_vol.dims);
    assert!(err <= SMOKE_TOL, "resampled density differs by {err}");
    let obstacles = [Shape::Sphere { center: [15.0, 10.0, 8.0], radius: 3.0 }];
    let (width, height) = image_size();
    let cam = Camera { width, height, ..Camera::looking_at([11.5, 12.0, 45.0], [11.5, 9.5, 7.5]) };
    let light = Light::default();
    let p = RenderParams { extinction: 1.5, ..RenderParams::default() };
    let cpu = render(&cpu_vol, &obstacles, &cam, &light, &p);
    let mut r = GpuRenderer::new(b).unwrap();
    let gpu = r.render(&vol, &obstacles, &cam, &light, &p).unwrap();
    let mean = gpu.mean_abs_diff(&cpu);
    let (max, over2) = pixel_stats(&gpu, &cpu);
    println!(
        "device smoke -> device render ({width}x{height}): mean {:.3e} % of 255, max {max}/255, {over2} channels off by \
         more than 2; {:.2?} with the CPU side",
        100.0 * mean,
        t.elapsed()
    );
    assert!(mean < 0.01, "mean pixel difference {:.3} % >= 1 %", 100.0 * mean);
}

#[test]
fn shader_structs_match_their_rust_twins() {
    let size = |file: &shader::ShaderFile, name: &str| -> usize {
        let src = shader::source(file, 19);
        let (m, _) = shader::validate(&src, file.path).unwrap();
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(m.to_ctx()).unwrap();
        let (h, _) = m.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).unwrap();
        layouter[h].size as usize
    };
    let checks = [
        (&shader::SMOKE_ADVECT, "SmokeField", size_of::<lbm_gpu::SmokeField>()),
        (&shader::SMOKE_ADVECT, "SmokeUniform", size_of::<lbm_gpu::SmokeUniform>()),
        (&shader::SMOKE_ADVECT, "GpuShape", size_of::<lbm_gpu::GpuShape>()),
        (&shader::RENDER_RAYS, "RenderUniform", size_of::<lbm_gpu::RenderUniform>()),
        (&shader::RENDER_LIGHT, "LightSlice", size_of::<lbm_gpu::LightSlice>()),
    ];
    for (file, name, host) in checks {
        let wgsl = size(file, name);
        println!("{name}: WGSL {wgsl} bytes, Rust {host} bytes");
        assert_eq!(wgsl, host, "{name} in {} and its Rust twin differ", file.path);
    }
}
