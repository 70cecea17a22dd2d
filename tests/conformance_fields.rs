//! Conformance of the field stages that run beside the lattice
//! ([`FieldBackend`]): vorticity confinement computed on the device against
//! the CPU reference (`lbm_core::vorticity`), on plain grids (walls,
//! periodic axes, an obstacle, an earlier force field), on the
//! split-binding backend, and on every grid of a refined run (a patch and a
//! nested patch, whose `h` is their spacing).
//!
//! The GPU computes in f32 from its own macroscopic velocity, the CPU in
//! f64 from its own; the tolerance is derived per cell in [`force_bound`]
//! from the measured velocity difference and f32 rounding.
#![cfg(feature = "gpu")]

use crate::common;

use lbm::core::fields::FieldBackend;
use lbm::core::prelude::*;
use lbm::core::refine::{PatchId, PatchSchedule, PatchSpec, Refined};
use lbm::core::vorticity::{FLAT_GRADIENT, magnitude_gradient, vorticity};

type Cpu = CpuBackend<D3Q19, f32>;

/// f32 unit roundoff.
const EPS32: f64 = f32::EPSILON as f64 / 2.0;

/// Populations at equilibrium with a smooth three-component vortex field
/// (`|u_a| <= 0.04`) plus 0.2 % noise, and `rho = 1 +- 1 %`: enough
/// structure that `grad |omega|` is well away from zero in most cells.
fn vortex_state(dims: Dims, seed: u64) -> Vec<f32> {
    let mut r = common::unit_rng(seed);
    let n = dims.cells();
    let [nx, ny, nz] = dims.arr().map(|v| v as f64);
    let tau = std::f64::consts::TAU;
    let mut f = vec![0.0f32; 19 * n];
    for c in 0..n {
        let [x, y, z] = dims.coords(c).map(|v| v as f64);
        let u = [
            0.04 * (tau * y / ny).sin() + 0.002 * (r() - 0.5),
            0.03 * (tau * z / nz).sin() + 0.002 * (r() - 0.5),
            0.035 * (tau * x / nx).cos() + 0.002 * (r() - 0.5),
        ];
        let rho = 1.0 + 0.02 * (r() - 0.5);
        for q in 0..19 {
            f[q * n + c] = feq::<D3Q19, f64>(q, rho, u) as f32;
        }
    }
    f
}

/// A small force field (what the previous step's confinement left).
fn prior_field(n: usize, seed: u64) -> Vec<f32> {
    let mut r = common::unit_rng(seed);
    (0..3 * n).map(|_| (2e-5 * (r() - 0.5)) as f32).collect()
}

/// The largest difference the GPU's confinement force may have from the
/// CPU's at each cell, from the reference's own quantities at that cell
/// (`omega`, `grad |omega|` in f64 from the CPU velocity) and `du`, the
/// largest difference between the two backends' velocities (measured):
///
/// - each component of `omega` is a difference of two one-sided or central
///   differences, each off by at most `2 du`, plus the f32 rounding of the
///   GPU's subtractions (a few `eps |u|max`): `d_omega <= 4 du + 8 eps U`;
/// - `|omega|` then moves by `sqrt(3) d_omega + 2 eps |omega|max`, each
///   component of its gradient by twice that (one-sided), so
///   `|d g| <= sqrt(3) * 2 (sqrt(3) d_omega + 2 eps W)`;
/// - the direction `N = g / |g|` moves by at most `2 |d g| / |g|`, and by at
///   most 2 however flat `|omega|` is (where `|g|` is near
///   [`FLAT_GRADIENT`], one backend may give a force and the other none);
/// - `F = eps h N x omega`: `|d F| <= eps h (|omega| d_N + sqrt(3) d_omega + 4 eps |omega|)`.
///
/// Per component of `F` the same bound holds (a component is at most the norm).
fn force_bound(omega: [f64; 3], grad: [f64; 3], du: f64, u_max: f64, w_max: f64, eps_h: f64) -> f64 {
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let d_omega = 4.0 * du + 8.0 * EPS32 * u_max;
    let dg = 3f64.sqrt() * 2.0 * (3f64.sqrt() * d_omega + 2.0 * EPS32 * w_max);
    let g = norm(grad);
    let dn = if g > FLAT_GRADIENT { (2.0 * dg / g).min(2.0) } else { 2.0 };
    let w = norm(omega);
    eps_h * (w * dn + 3f64.sqrt() * d_omega + 4.0 * EPS32 * w)
}

/// What one comparison measured.
struct Measured {
    /// Cells where the bound is below 1 % of the CPU force (the test has teeth there).
    tight: usize,
    /// Cells with a non-zero CPU force.
    forced: usize,
    /// The wall gap's cells (`wall_layer`, solids included).
    near: Vec<bool>,
    /// How many of them are fluid.
    near_fluid: usize,
    /// The CPU's force (structure of arrays).
    force: Vec<f32>,
}

/// Compares the confinement force of grid `gg` (on `gpu`) with that of
/// `cg` (on the CPU), both holding the same state, computed now with
/// `eps h`. Returns how many cells the bound was tight on.
fn compare_confinement(
    what: &str,
    gpu: &lbm::gpu::GpuBackend,
    gg: &mut <lbm::gpu::GpuBackend as Backend>::Grid,
    cpu: &Cpu,
    cg: &mut <Cpu as Backend>::Grid,
    eps: f64,
    h: f64,
    gap: usize,
) -> Measured {
    let spec = cg.spec().clone();
    let dims = spec.dims;
    let n = dims.cells();
    // The velocities the two stages start from (each with its grid's field).
    let (uc, ug) = (cpu.macroscopic(cg).unwrap().u, gpu.macroscopic(gg).unwrap().u);
    let du = uc.iter().zip(&ug).flat_map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs() as f64)).fold(0.0, f64::max);
    let u_max = uc.iter().flat_map(|v| v.iter().map(|x| x.abs() as f64)).fold(0.0, f64::max);
    let solid = cg.geometry().solid_mask();
    let periodic = std::array::from_fn(|a| spec.boundaries.periodic_axis(a));
    let omega = vorticity(dims, &uc, &solid, periodic);
    let mag: Vec<f64> = omega.iter().map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()).collect();
    let grad = magnitude_gradient(dims, &mag, &solid, periodic);
    let w_max = mag.iter().copied().fold(0.0, f64::max);

    cpu.vorticity_confinement(cg, eps, h, gap).unwrap();
    gpu.vorticity_confinement(gg, eps, h, gap).unwrap();
    let near = lbm::core::vorticity::wall_layer(dims, &solid, periodic, gap);
    let fc = cpu.download_force_field(cg).unwrap().expect("the CPU grid has a field now");
    let fg = gpu.download_force_field(gg).unwrap().expect("the GPU grid has a field now");
    assert_eq!(fc.len(), 3 * n);
    assert_eq!(fg.len(), 3 * n);

    let (mut worst_ratio, mut worst_diff, mut f_max) = (0.0f64, 0.0f64, 0.0f64);
    let (mut tight, mut forced) = (0, 0);
    for c in 0..n {
        let bound = force_bound(omega[c], grad[c], du, u_max, w_max, eps * h);
        let f_norm = (0..3).map(|a| (fc[a * n + c] as f64).powi(2)).sum::<f64>().sqrt();
        f_max = f_max.max(f_norm);
        if f_norm > 0.0 {
            forced += 1;
            if bound < 0.01 * f_norm {
                tight += 1;
            }
        }
        for a in 0..3 {
            let d = (fg[a * n + c] as f64 - fc[a * n + c] as f64).abs();
            worst_diff = worst_diff.max(d);
            if bound > 0.0 {
                worst_ratio = worst_ratio.max(d / bound);
            }
            assert!(
                d <= bound,
                "{what}: cell {:?} component {a}: GPU {:e}, CPU {:e}, diff {d:e} > bound {bound:e} \
                 (du {du:e}, |omega| {:e}, |grad| {:e})",
                dims.coords(c),
                fg[a * n + c],
                fc[a * n + c],
                mag[c],
                (0..3).map(|k| grad[c][k].powi(2)).sum::<f64>().sqrt()
            );
        }
        if solid[c] {
            assert!((0..3).all(|a| fg[a * n + c] == 0.0), "{what}: a solid cell got a force");
        }
        if near[c] {
            let none = (0..3).all(|a| fg[a * n + c] == 0.0 && fc[a * n + c] == 0.0);
            assert!(none, "{what}: cell {:?} lies within {gap} cells of a solid but got a force", dims.coords(c));
        }
    }
    println!(
        "{what}: {dims:?}, eps h = {:.3e}: max |F| {f_max:.3e}, max |dF| {worst_diff:.3e}, largest diff / bound \
         {worst_ratio:.3}; velocities differ by {du:.2e}; bound below 1 % of |F| on {tight} of {forced} forced cells",
        eps * h
    );
    assert!(f_max > 1e-6, "{what}: the force must not vanish for the comparison to mean anything");
    let near_fluid = near.iter().zip(&solid).filter(|(w, s)| **w && !**s).count();
    Measured { tight, forced, near, near_fluid, force: fc }
}

/// Plain grids: periodic in x, walls in y, an inlet/outlet pair in z; a
/// sphere; a field already set (the velocity must include it, as on the CPU).
fn plain_case(what: &str, gpu: &lbm::gpu::GpuBackend) {
    let cpu = Cpu::new();
    let dims = Dims::new(20, 14, 12);
    let spec = GridSpec::new(
        dims,
        0.6,
        Boundaries::closed()
            .with(Face::XMin, FaceBc::Periodic)
            .with(Face::XMax, FaceBc::Periodic)
            .with(Face::ZMin, FaceBc::inlet([0.0, 0.0, 0.03]))
            .with(Face::ZMax, FaceBc::PressureOutlet { rho: 1.0 }),
    );
    let obstacles = [Obstacle::fixed(Shape::Sphere { center: [9.5, 7.0, 6.0], radius: 2.5 })];
    let geom = Geometry::voxelise(&spec, &obstacles, 0.0);
    let f0 = vortex_state(dims, 7);
    let field = prior_field(dims.cells(), 11);
    let mut cg = cpu.create_grid(&spec, &geom).unwrap();
    let mut gg = gpu.create_grid(&spec, &geom).unwrap();
    cpu.upload_populations(&mut cg, &f0).unwrap();
    gpu.upload_populations(&mut gg, &f0).unwrap();
    // First without a field (the GPU allocates one of zeros), then again
    // with the field the first call left, then with a field set from the host.
    let m = compare_confinement(&format!("{what}, no field before"), gpu, &mut gg, &cpu, &mut cg, 0.02, 1.0, 0);
    assert!(m.tight * 2 > m.forced, "{what}: the bound is loose on most cells ({} of {})", m.tight, m.forced);
    compare_confinement(&format!("{what}, its own field before"), gpu, &mut gg, &cpu, &mut cg, 0.02, 1.0, 0);
    cpu.set_force_field(&mut cg, Some(&field)).unwrap();
    gpu.set_force_field(&mut gg, Some(&field)).unwrap();
    compare_confinement(&format!("{what}, a host field before"), gpu, &mut gg, &cpu, &mut cg, 0.05, 0.5, 0);
    // A wall gap of 2 cells: the same state as the first call with no gap,
    // so the gap's cells are known to have had a force. A block by the
    // periodic x_min edge and the closed y_min wall joins the sphere: the
    // gap wraps to x = 18, 19 and must not wrap to y = 12, 13.
    let block = Obstacle::fixed(Shape::Cuboid { min: [0.0, 0.0, 4.0], max: [1.0, 1.0, 7.0] });
    let geom = Geometry::voxelise(&spec, &[obstacles[0].clone(), block], 0.0);
    cpu.set_geometry(&mut cg, &geom).unwrap();
    gpu.set_geometry(&mut gg, &geom).unwrap();
    // Both grids back to `f0` with no field, so the two calls below start alike.
    let reset = |cg: &mut <Cpu as Backend>::Grid, gg: &mut <lbm::gpu::GpuBackend as Backend>::Grid| {
        cpu.upload_populations(cg, &f0).unwrap();
        gpu.upload_populations(gg, &f0).unwrap();
        cpu.set_force_field(cg, None).unwrap();
        gpu.set_force_field(gg, None).unwrap();
    };
    reset(&mut cg, &mut gg);
    let open = compare_confinement(&format!("{what}, no gap"), gpu, &mut gg, &cpu, &mut cg, 0.02, 1.0, 0);
    reset(&mut cg, &mut gg);
    let gapped = compare_confinement(&format!("{what}, wall gap 2"), gpu, &mut gg, &cpu, &mut cg, 0.02, 1.0, 2);
    let n = dims.cells();
    let forced = |f: &[f32], c: usize| (0..3).any(|a| f[a * n + c] != 0.0);
    let lost = (0..n).filter(|&c| forced(&open.force, c) && !forced(&gapped.force, c)).count();
    let near_fluid = gapped.near_fluid;
    println!("{what}: {near_fluid} fluid cells within the gap, {lost} of them forced without it");
    assert!(near_fluid > 50 && lost > near_fluid / 2, "{what}: the gap's cells had no force to take away");
    // Outside the gap the force is the one without it, bit for bit (CPU).
    let near = &gapped.near;
    let same = (0..3 * n).filter(|&i| !near[i % n]).all(|i| open.force[i].to_bits() == gapped.force[i].to_bits());
    assert!(same, "{what}: the gap changed the force outside it");
    let wrapped = (0..n).filter(|&c| near[c] && dims.coords(c)[0] >= 18).count();
    let far_side = (0..n).filter(|&c| near[c] && dims.coords(c)[1] >= 12).count();
    println!("{what}: {wrapped} gap cells across the periodic x edge, {far_side} across the closed y edge");
    assert!(wrapped > 0 && far_side == 0, "{what}: the gap must wrap on x and not on y");
}

#[test]
fn vorticity_confinement_matches_the_cpu() {
    let Some(gpu) = common::gpu::plain() else { return };
    plain_case("plain", gpu);
}

#[test]
fn vorticity_confinement_matches_the_cpu_with_split_bindings() {
    let Some(gpu) = common::gpu::split() else { return };
    plain_case("split bindings", gpu);
}

/// A refined run (two-way patch with a one-way child) driven a few steps on
/// each backend, then the confinement of every grid, each with its spacing
/// as `h`: the force lands in each grid's own field on the device.
#[test]
fn vorticity_confinement_matches_the_cpu_on_patches() {
    let Some(gpu) = common::gpu::plain() else { return };
    let spec = GridSpec::new(
        Dims::new(20, 12, 12),
        0.62,
        Boundaries::closed()
            .with(Face::XMin, FaceBc::inlet([0.05, 0.0, 0.0]))
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
    );
    let obstacles = vec![Obstacle::fixed(Shape::Sphere { center: [8.0, 6.0, 6.0], radius: 2.0 })];
    fn build<B: lbm::core::refine::RefineBackend<Lattice = D3Q19, Real = f32>>(
        b: B,
        spec: &GridSpec,
        obstacles: &[Obstacle],
    ) -> Refined<B> {
        let sim = Simulation::new(b, spec.clone(), obstacles.to_vec(), RunParams::default()).unwrap();
        let mut r = Refined::new(sim);
        let p = r
            .add_nested(None, PatchSpec::new([3.0, 2.0, 2.0], Dims::new(23, 17, 17), 2), None, PatchSchedule::ALWAYS)
            .unwrap();
        r.add_nested(Some(p), PatchSpec::paper([5.5, 3.5, 3.5], Dims::new(17, 13, 13), 2), None, PatchSchedule::ALWAYS)
            .unwrap();
        for _ in 0..6 {
            r.step().unwrap();
        }
        r
    }
    let cpu = Cpu::new();
    let mut rc = build(cpu.clone(), &spec, &obstacles);
    let mut rg = build(gpu.clone(), &spec, &obstacles);
    // Every grid (its spec, interface faces and geometry as the driver made
    // them) gets one vortex state on both backends, so the child too has
    // structure to confine.
    let mut cgrids = Vec::new();
    rc.for_each_grid_mut(|b, id, s, g| {
        b.upload_populations(g, &vortex_state(s.dims, 21 + cgrids.len() as u64))?;
        cgrids.push((id, s.spacing, g.clone()));
        Ok(())
    })
    .unwrap();
    assert_eq!(cgrids.len(), 3, "coarse grid, patch and child are all live");
    let mut k = 0;
    rg.for_each_grid_mut(|b, id, s, g| {
        let (cid, h, cg) = &mut cgrids[k];
        assert_eq!(*cid, id);
        assert_eq!(*h, s.spacing);
        b.upload_populations(g, &vortex_state(s.dims, 21 + k as u64))?;
        let m = compare_confinement(&format!("{id} (h = {h})"), b, g, &cpu, cg, 0.03, *h, 0);
        assert!(m.tight * 2 > m.forced, "{id}: the bound is loose on most cells ({} of {})", m.tight, m.forced);
        k += 1;
        Ok(())
    })
    .unwrap();
    assert_eq!(k, 3);
    let _ = rg.patch_spec(PatchId(1)).expect("the child is live");
}
