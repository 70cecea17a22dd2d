//! Conformance of the refinement stages: every test is written once, generic
//! over `B: RefineBackend<Lattice = D3Q19, Real = f32>`, and instantiated
//! for the CPU backend (`mod cpu`), the CPU backend with its generic kernel
//! only (`mod cpu_generic`) and the wgpu backend (`mod gpu`, feature
//! `gpu`). Each starts `B` and the oracle, the plain f64 reference backend
//! (`lbm_core::reference`), from the same host state (seeded random
//! near-equilibrium populations), applies the same operation on both and
//! compares what they return, printing the max abs and rel differences.
//! The Fig. 5 scene test is the exception: the reference has no field
//! stages, so the whole scene is compared with the CPU backend.
//!
//! Part 1: one application of each stage (`spatial_interp` in all three
//! modes at both time levels, `temporal_interp`, `rescale` with a force,
//! `stream_collide_patch`, `fill_patch`, `shift_patch`, the fine-to-coarse
//! `restrict` in both moment modes; the rescaling, the patch step, the fill
//! and the restriction also with TRT at Lambda 1/4 and 3/16 and with
//! regularised BGK) on an odd coarse grid
//! (17x12x9, inlet, pressure outlet, walls, a sphere) with patches of ratio
//! 2, 3 and 4 whose origins lie off the coarse nodes. Part 2: whole runs of
//! the driver (`Refined`), each in the default two-way scheme
//! (`PatchSpec::new`) and in the paper's one-way scheme (`PatchSpec::paper`):
//! a static patch (with each operator), a patch following a moving sphere,
//! patches started and stopped mid-run. Part 3: nested levels, two-way: a
//! static ratio-2 patch with a ratio-2 child, with a ratio-3 child, with
//! Lagrava's filter in both restrictions, and both levels following a moving
//! sphere with the child started after and stopped before its parent. The
//! whole runs compare every grid's populations and fields and the composite
//! obstacle forces (`Refined::obstacle_forces`).
//!
//! Without an adapter the GPU tests print why and pass, unless
//! `LBM_REQUIRE_GPU=1`, where they fail.

use crate::common;

use common::compare::{Rng, Tol, compare};

use lbm::core::fields::FieldBackend;
use lbm::core::geometry::Walls;
use lbm::core::prelude::*;
use lbm::core::reference::ReferenceBackend;
use lbm::core::refine::{
    Coupling, FaceLayout, InterpMode, PatchId, PatchSchedule, PatchSpec, RefineBackend, Refined, Rescale, TimeLevel,
    fine_spec, fluid_stencil, mode_stencil,
};

/// The backends under test (`Clone`: the driver owns its backend).
trait Rb: RefineBackend<Lattice = D3Q19, Real = f32> + Clone + 'static {}
impl<T: RefineBackend<Lattice = D3Q19, Real = f32> + Clone + 'static> Rb for T {}

/// The oracle: the plain f64 backend of `lbm_core::reference`, never the
/// backend under test.
type Ref = ReferenceBackend<D3Q19, f32>;

fn reference() -> Ref {
    Ref::new()
}

// ---------------------------------------------------------------- tolerances

/// One transform in f32 on values of size <= 1: at most a few dozen
/// roundings of about 6e-8 each (a stencil of up to 27 pulls times weights, or the
/// moments, f^eq and a BGK update of 19 values), and the GPU compiler may
/// contract a * b + c into an FMA, which rounds differently.
const TRANSFORM: Tol =
    Tol { abs: 1e-6, rel: 1e-6, why: "one f32 transform: a few dozen roundings of O(1) values (~1e-7 each), FMA" };

/// Pure data movement (shift): no arithmetic at all.
const EXACT: Tol = Tol { abs: 0.0, rel: 0.0, why: "copies only" };

/// `m` nodes of plain populations near equilibrium (SoA): rho = 1 +- 2 %,
/// |u_a| <= 0.03, plus a non-equilibrium part of 1 % of w_q.
fn random_state(m: usize, seed: u64) -> Vec<f32> {
    let mut r = Rng(seed);
    let mut f = vec![0.0f32; 19 * m];
    for c in 0..m {
        let rho = 1.0 + 0.02 * r.sym();
        let u = [0.03 * r.sym(), 0.03 * r.sym(), 0.03 * r.sym()];
        for q in 0..19 {
            let eq = feq::<D3Q19, f64>(q, rho, u);
            f[q * m + c] = (eq + 0.01 * D3Q19::W[q] * r.sym()) as f32;
        }
    }
    f
}

/// The coarse force of the transform tests.
const FORCE: [f64; 3] = [2e-5, -1e-5, 5e-6];

/// 17x12x9, velocity inlet at x_min, pressure outlet at x_max, walls on y
/// and z, a uniform force, and a sphere inside the patches.
/// The collision operator is `c` (the patches inherit it).
fn coarse_spec_with(c: Collision) -> GridSpec {
    GridSpec::new(
        Dims::new(17, 12, 9),
        0.7,
        Boundaries::closed()
            .with(Face::XMin, FaceBc::inlet([0.04, 0.005, 0.0]))
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
    )
    .with_force(FORCE)
    .with_collision(c)
}

/// TRT at the most stable magic parameter, at the one that puts walls
/// mid-link, and regularised BGK.
const OTHER_MODELS: [Collision; 3] =
    [Collision::Trt { magic: 0.25 }, Collision::Trt { magic: 3.0 / 16.0 }, Collision::Regularized];

fn coarse_obstacles() -> Vec<Obstacle> {
    vec![Obstacle::fixed(Shape::Sphere { center: [8.3, 5.6, 4.4], radius: 2.3 })]
}

/// The patches of the transform tests: ratio `n`, origin off the coarse
/// nodes; for n = 3 the patch meets the y_min wall (its first node half a
/// fine cell inside it), so the stencils there extrapolate.
fn patch_for(n: usize) -> PatchSpec {
    let f = n as f64;
    match n {
        3 => PatchSpec::new([4.0 + 1.0 / f, -0.5 + 0.5 / f, 1.0 + 2.0 / f], Dims::new(7 * n + 1, 6 * n + 2, 5 * n), n),
        _ => PatchSpec::new([4.0 + 1.0 / f, 2.0 + 1.0 / f, 1.0 + 1.0 / f], Dims::new(7 * n + 1, 6 * n, 5 * n + 1), n),
    }
}

/// Coarse and fine grids of one transform test on one backend.
struct Grids<B: Rb> {
    coarse_spec: GridSpec,
    coarse: B::Grid,
    fine_spec: GridSpec,
    fine_geom: Geometry,
    layout: FaceLayout,
}

/// The coarse grid holding random state `s0` in its previous buffer and the
/// pure streaming of `s0` (omega = 0, exact on every backend up to the
/// inlet and outlet nodes, which re-evaluate f^eq) in its current buffer, so
/// the two time levels differ. The fine spec, geometry and interface layout
/// of `patch` as the driver makes them.
fn grids<B: Rb>(b: &B, patch: &PatchSpec) -> Grids<B> {
    grids_with(b, patch, Collision::Bgk)
}

/// [`grids`] with collision operator `c` on both grids.
fn grids_with<B: Rb>(b: &B, patch: &PatchSpec, c: Collision) -> Grids<B> {
    let cs = coarse_spec_with(c);
    let cg = Geometry::voxelise(&cs, &coarse_obstacles(), 0.0);
    let mut coarse = b.create_grid(&cs, &cg).expect("coarse grid");
    b.upload_populations(&mut coarse, &random_state(cs.dims.cells(), 3)).expect("upload");
    b.stream_collide(&mut coarse, &StepParams::new(0.0, [0.0; 3])).expect("streaming");
    let fs = fine_spec(&cs, patch).expect("patch inside the domain");
    let layout = FaceLayout::interface(&fs);
    // As the driver: fine obstacles, and interface nodes without a fluid
    // coarse stencil made solid.
    let mut fine_geom = Geometry::voxelise(&fs, &coarse_obstacles(), 0.0);
    for (k, &c) in layout.cells.iter().enumerate() {
        if fluid_stencil(&cs, &cg, layout.positions[k]).is_none() {
            fine_geom.kind[c as usize] = CellKind::Wall as u8;
        }
    }
    Grids { coarse_spec: cs, coarse, fine_spec: fs, fine_geom, layout }
}

/// A face buffer on `b` holding `f`.
fn face_with<B: Rb>(b: &B, layout: &FaceLayout, f: &[f32]) -> B::FaceBuffer {
    let mut face = b.create_face_buffer(layout).expect("face buffer");
    b.upload_face(&mut face, f).expect("upload_face");
    face
}

/// A fine grid on `b` with random state (seed `seed`).
fn fine_grid<B: Rb>(b: &B, g: &Grids<B>, seed: u64) -> B::Grid {
    let mut fine = b.create_grid(&g.fine_spec, &g.fine_geom).expect("fine grid");
    b.upload_populations(&mut fine, &random_state(g.fine_spec.dims.cells(), seed)).expect("upload");
    fine
}

const RATIOS: [usize; 3] = [2, 3, 4];

// ---------------------------------------------------------------- one application

fn coarse_state_matches<B: Rb>(b: &B) {
    // The shared starting point of the transform tests: the two time levels.
    let cpu = reference();
    let p = patch_for(2);
    let (g, r) = (grids(b, &p), grids(&cpu, &p));
    let tol = TRANSFORM;
    compare(
        "coarse current buffer",
        &b.download_populations(&g.coarse).unwrap(),
        &cpu.download_populations(&r.coarse).unwrap(),
        tol,
    );
}

fn spatial_interp_matches<B: Rb>(b: &B) {
    let cpu = reference();
    for n in RATIOS {
        let p = patch_for(n);
        let (g, r) = (grids(b, &p), grids(&cpu, &p));
        assert!(!g.layout.is_empty());
        // The moment modes interpolate tri-quadratically (27 nodes) away
        // from the sphere and trilinearly (8) next to it: both occur here.
        let cg = Geometry::voxelise(&g.coarse_spec, &coarse_obstacles(), 0.0);
        let wide = |mode| {
            g.layout
                .positions
                .iter()
                .filter_map(|&x| mode_stencil(mode, &g.coarse_spec, &cg, x))
                .filter(|s| s.iter().filter(|e| e.1 != 0.0).count() > 8)
                .count()
        };
        let quad = wide(InterpMode::Moments);
        println!("n={n}: {quad} of {} nodes interpolate moments over more than 8 nodes", g.layout.len());
        assert!(quad > 0 && quad < g.layout.len(), "both stencil kinds must be exercised");
        assert_eq!(wide(InterpMode::Populations), 0, "raw populations stay trilinear");
        for mode in [InterpMode::Populations, InterpMode::Moments, InterpMode::FilteredMoments] {
            for level in [TimeLevel::Previous, TimeLevel::Current, TimeLevel::Stored] {
                let mut fg = b.create_face_buffer(&g.layout).unwrap();
                let mut fr = cpu.create_face_buffer(&r.layout).unwrap();
                b.spatial_interp(&g.coarse, level, mode, &mut fg).unwrap();
                cpu.spatial_interp(&r.coarse, level, mode, &mut fr).unwrap();
                let (got, want) = (b.download_face(&fg).unwrap(), cpu.download_face(&fr).unwrap());
                compare(
                    &format!("spatial n={n} {mode:?} {level:?} ({} nodes)", g.layout.len()),
                    &got,
                    &want,
                    TRANSFORM,
                );
                // A second call reuses the stencils: the same values again.
                b.spatial_interp(&g.coarse, level, mode, &mut fg).unwrap();
                compare(
                    &format!("spatial n={n} {mode:?} {level:?}, again"),
                    &b.download_face(&fg).unwrap(),
                    &got,
                    EXACT,
                );
            }
        }
        // Current and previous really differ (the test sees the level).
        let mut a = b.create_face_buffer(&g.layout).unwrap();
        let mut c = b.create_face_buffer(&g.layout).unwrap();
        b.spatial_interp(&g.coarse, TimeLevel::Previous, InterpMode::Populations, &mut a).unwrap();
        b.spatial_interp(&g.coarse, TimeLevel::Current, InterpMode::Populations, &mut c).unwrap();
        let (a, c) = (b.download_face(&a).unwrap(), b.download_face(&c).unwrap());
        let d = a.iter().zip(&c).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        println!("n={n}: previous vs current differ by up to {d:.3e}");
        assert!(d > 1e-4, "the two time levels must differ");
        // Stored reads the current buffer without pulling: not the same as Current.
        let mut st = b.create_face_buffer(&g.layout).unwrap();
        b.spatial_interp(&g.coarse, TimeLevel::Stored, InterpMode::Populations, &mut st).unwrap();
        let st = b.download_face(&st).unwrap();
        let d = st.iter().zip(&c).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        println!("n={n}: stored vs current differ by up to {d:.3e}");
        assert!(d > 1e-4, "stored and pulled values must differ");
        // The filter changes the random non-equilibrium part (the test sees
        // the mode), and one face buffer can switch between the modes: the
        // stencils depend on the mode (trilinear for raw populations,
        // tri-quadratic for the moment modes), so a buffer that held one
        // mode's stencils must not reuse them for another.
        let mut face = b.create_face_buffer(&g.layout).unwrap();
        let mut on = |mode| {
            b.spatial_interp(&g.coarse, TimeLevel::Current, mode, &mut face).unwrap();
            b.download_face(&face).unwrap()
        };
        let (plain, filtered, again) =
            (on(InterpMode::Moments), on(InterpMode::FilteredMoments), on(InterpMode::Moments));
        let (pops, moments_after_pops) = (on(InterpMode::Populations), on(InterpMode::Moments));
        let d = plain.iter().zip(&filtered).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        println!("n={n}: filtered vs plain moments differ by up to {d:.3e}");
        assert!(d > 1e-5, "the filter must change the non-equilibrium part");
        compare(&format!("spatial n={n} Moments after FilteredMoments, same buffer"), &again, &plain, EXACT);
        let mut fresh = b.create_face_buffer(&g.layout).unwrap();
        b.spatial_interp(&g.coarse, TimeLevel::Current, InterpMode::Populations, &mut fresh).unwrap();
        compare(
            &format!("spatial n={n} Populations after Moments, same buffer"),
            &pops,
            &b.download_face(&fresh).unwrap(),
            EXACT,
        );
        compare(&format!("spatial n={n} Moments after Populations, same buffer"), &moments_after_pops, &plain, EXACT);
    }
}

fn spatial_interp_after_geometry_change<B: Rb>(b: &B) {
    // Stencils cached per coarse geometry must follow set_geometry.
    let cpu = reference();
    let p = patch_for(2);
    let (mut g, mut r) = (grids(b, &p), grids(&cpu, &p));
    let mut fg = b.create_face_buffer(&g.layout).unwrap();
    let mut fr = cpu.create_face_buffer(&r.layout).unwrap();
    b.spatial_interp(&g.coarse, TimeLevel::Current, InterpMode::Populations, &mut fg).unwrap();
    let moved = vec![Obstacle::fixed(Shape::Sphere { center: [7.1, 4.9, 3.6], radius: 2.6 })];
    let geom = Geometry::voxelise(&g.coarse_spec, &moved, 0.0);
    b.set_geometry(&mut g.coarse, &geom).unwrap();
    cpu.set_geometry(&mut r.coarse, &geom).unwrap();
    b.spatial_interp(&g.coarse, TimeLevel::Current, InterpMode::Populations, &mut fg).unwrap();
    cpu.spatial_interp(&r.coarse, TimeLevel::Current, InterpMode::Populations, &mut fr).unwrap();
    compare("spatial after set_geometry", &b.download_face(&fg).unwrap(), &cpu.download_face(&fr).unwrap(), TRANSFORM);
}

fn face_round_trip<B: Rb>(b: &B) {
    let cpu = reference();
    let g = grids(b, &patch_for(3));
    let f = random_state(g.layout.len(), 5);
    let got = b.download_face(&face_with(b, &g.layout, &f)).unwrap();
    let want = cpu.download_face(&face_with(&cpu, &g.layout, &f)).unwrap();
    // The shift by w_q and back, in f32 on both.
    compare("face round trip", &got, &want, EXACT);
    let zero = b.download_face(&b.create_face_buffer(&g.layout).unwrap()).unwrap();
    let rest: Vec<f32> = (0..19).flat_map(|q| std::iter::repeat_n(D3Q19::W[q] as f32, g.layout.len())).collect();
    compare("new face buffer is at rest", &zero, &rest, EXACT);
    let mut face = b.create_face_buffer(&g.layout).unwrap();
    assert!(matches!(b.upload_face(&mut face, &[0.0; 7]), Err(LbmError::LengthMismatch { .. })));
}

/// `(1 - w) a + w b` on backend `b`, from host values to host values.
fn temporal_on<B: Rb>(b: &B, layout: &FaceLayout, a: &[f32], c: &[f32], w: f64) -> Vec<f32> {
    let mut out = b.create_face_buffer(layout).unwrap();
    b.temporal_interp(&face_with(b, layout, a), &face_with(b, layout, c), w, &mut out).unwrap();
    b.download_face(&out).unwrap()
}

fn temporal_interp_matches<B: Rb>(b: &B) {
    let cpu = reference();
    for n in RATIOS {
        let g = grids(b, &patch_for(n));
        let m = g.layout.len();
        let (fa, fb) = (random_state(m, 11), random_state(m, 12));
        for k in 1..=n {
            let w = k as f64 / n as f64;
            let got = temporal_on(b, &g.layout, &fa, &fb, w);
            let want = temporal_on(&cpu, &g.layout, &fa, &fb, w);
            compare(&format!("temporal n={n} w={k}/{n}"), &got, &want, TRANSFORM);
        }
    }
}

fn rescale_matches<B: Rb>(b: &B) {
    let cpu = reference();
    for n in RATIOS {
        let g = grids(b, &patch_for(n));
        let f = random_state(g.layout.len(), 13);
        for (what, r) in [
            ("with force", Rescale::new(0.7, n, FORCE)),
            ("no force", Rescale::new(0.7, n, [0.0; 3])),
            ("bare factor", Rescale::factor(0.9)),
        ] {
            let mut fg = face_with(b, &g.layout, &f);
            let mut fr = face_with(&cpu, &g.layout, &f);
            b.rescale(&mut fg, &r).unwrap();
            cpu.rescale(&mut fr, &r).unwrap();
            compare(
                &format!("rescale n={n} {what}"),
                &b.download_face(&fg).unwrap(),
                &cpu.download_face(&fr).unwrap(),
                TRANSFORM,
            );
        }
    }
}

fn rescale_other_models_match<B: Rb>(b: &B) {
    // The TRT / regularised forms (Rescale::trt, Rescale::regularize): the
    // CPU works in f64 node by node, the GPU in f32 on plain f, so the GPU's
    // error is its own f32 round-off (a few dozen roundings, TRANSFORM).
    let cpu = reference();
    for n in RATIOS {
        let g = grids(b, &patch_for(n));
        let f = random_state(g.layout.len(), 13);
        for c in OTHER_MODELS {
            for (what, force) in [("with force", FORCE), ("no force", [0.0; 3])] {
                let r = Rescale::for_collision(&c, 0.7, n, force);
                assert!(r.trt.is_some() || r.regularize, "{c:?} takes the general form");
                let mut fg = face_with(b, &g.layout, &f);
                let mut fr = face_with(&cpu, &g.layout, &f);
                b.rescale(&mut fg, &r).unwrap();
                cpu.rescale(&mut fr, &r).unwrap();
                let (got, want) = (b.download_face(&fg).unwrap(), cpu.download_face(&fr).unwrap());
                compare(&format!("rescale n={n} {c:?} {what}"), &got, &want, TRANSFORM);
                // And it is not the BGK form (the test sees the operator).
                let mut fb = face_with(&cpu, &g.layout, &f);
                cpu.rescale(&mut fb, &Rescale::new(0.7, n, force)).unwrap();
                let d =
                    cpu.download_face(&fb).unwrap().iter().zip(&want).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
                println!("rescale n={n} {c:?} {what}: differs from the BGK form by up to {d:.3e}");
                if matches!(c, Collision::Regularized) {
                    assert!(d > 1e-6, "the projection changes the random non-equilibrium part");
                }
            }
        }
    }
}

fn stream_collide_patch_matches<B: Rb>(b: &B) {
    stream_collide_patch_with(b, Collision::Bgk);
    // A layout of another grid is refused.
    let g = grids(b, &patch_for(2));
    let other = grids(b, &patch_for(3));
    let mut fine = fine_grid(b, &g, 1);
    let face = b.create_face_buffer(&other.layout).unwrap();
    assert!(b.stream_collide_patch(&mut fine, &face, &StepParams::from_spec(&g.fine_spec)).is_err());
}

fn stream_collide_patch_other_models<B: Rb>(b: &B) {
    for c in OTHER_MODELS {
        stream_collide_patch_with(b, c);
    }
}

fn stream_collide_patch_with<B: Rb>(b: &B, c: Collision) {
    let cpu = reference();
    for n in RATIOS {
        let p = patch_for(n);
        let (g, r) = (grids_with(b, &p, c), grids_with(&cpu, &p, c));
        assert_eq!(g.fine_spec.collision, c, "the patch inherits the operator");
        let f = random_state(g.layout.len(), 17);
        let (mut fine_g, mut fine_r) = (fine_grid(b, &g, 19), fine_grid(&cpu, &r, 19));
        let (fg, fr) = (face_with(b, &g.layout, &f), face_with(&cpu, &r.layout, &f));
        // The fine spec's force is F_c / n: the Guo term is on.
        let params = StepParams::from_spec(&g.fine_spec);
        b.stream_collide_patch(&mut fine_g, &fg, &params).unwrap();
        cpu.stream_collide_patch(&mut fine_r, &fr, &params).unwrap();
        let what = format!("stream_collide_patch {c:?} n={n} ({} interface nodes)", g.layout.len());
        compare(
            &what,
            &b.download_populations(&fine_g).unwrap(),
            &cpu.download_populations(&fine_r).unwrap(),
            TRANSFORM,
        );
        let (mg, mr) = (b.macroscopic(&fine_g).unwrap(), cpu.macroscopic(&fine_r).unwrap());
        compare(&format!("{what} rho"), &mg.rho, &mr.rho, TRANSFORM);
    }
}

/// What the previous (non-current) population buffer of `grid` holds, as
/// far as anything can see it: its pull at every cell, read through
/// `spatial_interp` at `TimeLevel::Previous` with a probe layout whose
/// positions are the grid's own nodes (stencil weight 1 on that node, up to
/// weights of about 1e-16 on a neighbour where the position's round trip
/// through the origin and spacing is inexact: below an f32 ulp). `spec` is
/// the grid's spec with its current origin (stencils map domain points
/// through it; `shift_patch` moves it).
fn previous_buffer<B: Rb>(b: &B, grid: &B::Grid, spec: &GridSpec) -> Vec<f32> {
    let probe = FaceLayout::from_cells(spec, |_| true);
    let mut face = b.create_face_buffer(&probe).unwrap();
    b.spatial_interp(grid, TimeLevel::Previous, InterpMode::Populations, &mut face).unwrap();
    b.download_face(&face).unwrap()
}

/// Compares both population buffers of a fine grid on `b` and on the reference.
fn compare_both_buffers<B: Rb>(what: &str, b: &B, g: &B::Grid, r: &<Ref as Backend>::Grid, spec: &GridSpec, tol: Tol) {
    let cpu = reference();
    compare(
        &format!("{what}, current buffer"),
        &b.download_populations(g).unwrap(),
        &cpu.download_populations(r).unwrap(),
        tol,
    );
    compare(
        &format!("{what}, previous buffer (pulled)"),
        &previous_buffer(b, g, spec),
        &previous_buffer(&cpu, r, spec),
        tol,
    );
}

fn fill_patch_matches<B: Rb>(b: &B) {
    fill_patch_with(b, Collision::Bgk);
}

fn fill_patch_other_models<B: Rb>(b: &B) {
    for c in OTHER_MODELS {
        fill_patch_with(b, c);
    }
}

fn fill_patch_with<B: Rb>(b: &B, c: Collision) {
    let cpu = reference();
    for n in RATIOS {
        let p = patch_for(n);
        let (g, r) = (grids_with(b, &p, c), grids_with(&cpu, &p, c));
        // A slab, as a moving patch uncovers, and the whole patch, as a start does.
        let nz = g.fine_spec.dims.nz;
        let slab = FaceLayout::from_cells(&g.fine_spec, |c| c[0] < 2 || c[2] >= nz - 1);
        let all = FaceLayout::from_cells(&g.fine_spec, |_| true);
        for (what, layout) in [("slab", slab), ("whole patch", all)] {
            let f = random_state(layout.len(), 23);
            let (mut fine_g, mut fine_r) = (fine_grid(b, &g, 29), fine_grid(&cpu, &r, 29));
            // With the fine force (Guo term on).
            let params = StepParams::from_spec(&g.fine_spec);
            b.fill_patch(&mut fine_g, &face_with(b, &layout, &f), &params).unwrap();
            cpu.fill_patch(&mut fine_r, &face_with(&cpu, &layout, &f), &params).unwrap();
            let what = format!("fill_patch {c:?} n={n} {what} ({} nodes)", layout.len());
            compare_both_buffers(&what, b, &fine_g, &fine_r, &g.fine_spec, TRANSFORM);
        }
    }
}

fn shift_patch_matches<B: Rb>(b: &B) {
    let cpu = reference();
    let p = patch_for(3);
    let (g, r) = (grids(b, &p), grids(&cpu, &p));
    // The uploaded state is the same on both: its shifts must agree exactly.
    let (mut fine_g, mut fine_r) = (fine_grid(b, &g, 37), fine_grid(&cpu, &r, 37));
    // The grids' origins move with them (as shift_patch does it).
    let mut spec = g.fine_spec.clone();
    let mut moved = |by: [i32; 3]| {
        for a in 0..3 {
            spec.origin[a] += by[a] as f64 * spec.spacing;
        }
        spec.clone()
    };
    b.shift_patch(&mut fine_g, [2, -1, 1]).unwrap();
    cpu.shift_patch(&mut fine_r, [2, -1, 1]).unwrap();
    let at = moved([2, -1, 1]);
    compare_both_buffers("shift_patch of an uploaded state", b, &fine_g, &fine_r, &at, EXACT);
    // After a step the buffers differ from each other (and between backends
    // by one update's round-off): shifts in several directions move both.
    let params = StepParams::from_spec(&g.fine_spec);
    b.stream_collide(&mut fine_g, &params).unwrap();
    cpu.stream_collide(&mut fine_r, &params).unwrap();
    for by in [[1, 0, 0], [-2, 1, 0], [0, -1, 3], [0, 0, 0]] {
        b.shift_patch(&mut fine_g, by).unwrap();
        cpu.shift_patch(&mut fine_r, by).unwrap();
        let at = moved(by);
        compare_both_buffers(&format!("shift_patch by {by:?}"), b, &fine_g, &fine_r, &at, TRANSFORM);
    }
}

/// The restriction: three chained f32 transforms (spatial interpolation from
/// the fine grid, the fine-to-coarse rescaling, one collision). The
/// rescaling multiplies the non-equilibrium part by n tau_c / tau_f (at most
/// 2.8 / 1.3 = 2.2 here, n = 4 and tau_c = 0.7), the collision by
/// |1 - omega| < 1, so the bound is a few transform bounds.
const RESTRICT: Tol = Tol {
    abs: 4e-6,
    rel: 4e-6,
    why: "spatial + rescale (factor n tau_c / tau_f <= 2.2) + collision: a few transform bounds",
};

/// The coarse nodes a restriction overwrites in these tests: those at least
/// one coarse cell inside the patch's box.
fn restrict_layout(coarse: &GridSpec, p: &PatchSpec) -> FaceLayout {
    let hi = p.max_corner();
    FaceLayout::from_cells(coarse, |c| (0..3).all(|a| c[a] as f64 >= p.origin[a] + 1.0 && c[a] as f64 <= hi[a] - 1.0))
}

/// One restriction on `b`: the coarse grid of [`grids_with`] (previous and
/// current buffers differ), a fine grid holding a random state in its
/// previous buffer and one step of it in its current one (so reading the
/// wrong level shows), restricted with `mode` and the fine-to-coarse
/// rescaling of operator `c`. When `by` is not zero, the fine grid is first
/// restricted once (so the target buffer holds stencils), then moved by `by`
/// and given its geometry again, as the driver does, and restricted from
/// where it is now. Checks on `b` that the coarse nodes outside the target
/// and the whole previous buffer are bit-equal to before and that the target
/// nodes changed; returns the coarse current buffer and the target's size.
fn restricted<B: Rb>(b: &B, patch: &PatchSpec, c: Collision, mode: InterpMode, by: [i32; 3]) -> (Vec<f32>, usize) {
    let mut g = grids_with(b, patch, c);
    let mut fine = fine_grid(b, &g, 41);
    b.stream_collide(&mut fine, &StepParams::from_spec(&g.fine_spec)).unwrap();
    let layout = restrict_layout(&g.coarse_spec, patch);
    assert!(!layout.is_empty());
    let mut target = b.create_face_buffer(&layout).unwrap();
    let cs = g.coarse_spec.clone();
    let r = Rescale::fine_to_coarse(&c, cs.tau, patch.ratio, cs.force);
    assert!(r.factor > 1.0, "fine to coarse scales the non-equilibrium part up");
    let params = StepParams::from_spec(&cs);
    if by != [0; 3] {
        b.restrict(&fine, mode, &r, &mut g.coarse, &mut target, &params).unwrap();
        b.shift_patch(&mut fine, by).unwrap();
        b.set_geometry(&mut fine, &g.fine_geom).unwrap();
    }
    let before = b.download_populations(&g.coarse).unwrap();
    let before_prev = previous_buffer(b, &g.coarse, &cs);
    b.restrict(&fine, mode, &r, &mut g.coarse, &mut target, &params).unwrap();
    let after = b.download_populations(&g.coarse).unwrap();
    let n = cs.dims.cells();
    let mut in_target = vec![false; n];
    for &k in &layout.cells {
        in_target[k as usize] = true;
    }
    let pick = |v: &[f32], inside: bool| -> Vec<f32> {
        (0..19 * n).filter(|i| in_target[i % n] == inside).map(|i| v[i]).collect()
    };
    let what = format!("restrict {c:?} {mode:?} n={} by {by:?}", patch.ratio);
    compare(
        &format!("{what}: coarse nodes outside the target untouched"),
        &pick(&after, false),
        &pick(&before, false),
        EXACT,
    );
    compare(
        &format!("{what}: coarse previous buffer untouched"),
        &previous_buffer(b, &g.coarse, &cs),
        &before_prev,
        EXACT,
    );
    let d = pick(&after, true).iter().zip(&pick(&before, true)).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(d > 1e-4, "{what}: the target nodes must take the fine state (changed by {d:e})");
    (after, layout.len())
}

fn restrict_matches<B: Rb>(b: &B) {
    restrict_with(b, Collision::Bgk);
    // A layout over other dims is refused; an empty layout changes nothing.
    let p = patch_for(2);
    let mut g = grids(b, &p);
    let fine = fine_grid(b, &g, 43);
    let r = Rescale::fine_to_coarse(&Collision::Bgk, 0.7, 2, FORCE);
    let params = StepParams::from_spec(&g.coarse_spec);
    let before = b.download_populations(&g.coarse).unwrap();
    let mut wrong = b.create_face_buffer(&FaceLayout::from_cells(&g.fine_spec, |c| c[0] == 3)).unwrap();
    let res = b.restrict(&fine, InterpMode::Moments, &r, &mut g.coarse, &mut wrong, &params);
    assert!(matches!(res, Err(LbmError::Backend(_))), "a layout over the fine grid is refused: {res:?}");
    let mut empty = b.create_face_buffer(&FaceLayout::from_cells(&g.coarse_spec, |_| false)).unwrap();
    b.restrict(&fine, InterpMode::Moments, &r, &mut g.coarse, &mut empty, &params).unwrap();
    compare("restrict with an empty layout", &b.download_populations(&g.coarse).unwrap(), &before, EXACT);
}

fn restrict_other_models<B: Rb>(b: &B) {
    for c in OTHER_MODELS {
        restrict_with(b, c);
    }
}

/// [`restricted`] on `b` and on the reference, for every ratio, both
/// moment modes, in place and after a move of the patch.
fn restrict_with<B: Rb>(b: &B, c: Collision) {
    let cpu = reference();
    for n in RATIOS {
        let p = patch_for(n);
        for mode in [InterpMode::Moments, InterpMode::FilteredMoments] {
            for by in [[0, 0, 0], [1, 0, -1]] {
                let ((got, m), (want, _)) = (restricted(b, &p, c, mode, by), restricted(&cpu, &p, c, mode, by));
                let what = format!("restrict {c:?} {mode:?} n={n} by {by:?} ({m} coarse nodes)");
                compare(&what, &got, &want, RESTRICT);
            }
        }
    }
}

// ---------------------------------------------------------------- whole runs

const U_IN: f64 = 0.05;

/// How a whole run builds its patches: [`PatchSpec::new`] (the project's
/// default: two-way coupled, moments interpolated tri-quadratically) or
/// [`PatchSpec::paper`] (the paper's scheme: one-way, trilinear raw
/// populations).
type Scheme = fn([f64; 3], Dims, usize) -> PatchSpec;
const TWO_WAY: Scheme = PatchSpec::new;
const ONE_WAY: Scheme = PatchSpec::paper;

/// A whole refined run of `steps` coarse steps whose levels have the ratios
/// `ratios` (`[n]`: patches of ratio n on the coarse grid; `[n1, n2]`: a
/// patch of ratio n2 nested in one of ratio n1), coupled `coupling`. Per
/// coarse step the coarse grid takes one update (the one-step bound); level
/// d takes `N_d = n1 ... nd` substeps, each applying temporal interpolation,
/// rescaling and an update at the interface after a spatial interpolation
/// per parent step (4 transform bounds); two-way, level d also restricts
/// into its parent after each of the parent's `N_(d-1)` steps (spatial,
/// rescale, collision: [`RESTRICT`], 4 transform bounds). Round-off is not
/// amplified in a stable low-Mach run (one-way: the linearised update has
/// spectral radius <= 1 and the rescaling factor tau_f / (n tau_c) is below
/// 1; two-way: the restriction's factor n tau_c / tau_f acts on the
/// non-equilibrium part only, which the parent's collision damps next), so
/// the difference grows at most linearly in the number of steps. (Measured:
/// a few f32 ulp of the populations, far inside this bound.)
fn run_tol(steps: u64, ratios: &[usize], coupling: Coupling) -> Tol {
    let (mut k, mut substeps) = (1u64, 1u64);
    for &n in ratios {
        if coupling == Coupling::TwoWay {
            k += 4 * substeps;
        }
        substeps *= n as u64;
        k += 4 * substeps;
    }
    let k = (steps * k) as f64;
    let why = match coupling {
        Coupling::OneWay => "steps x (1 + 4 N_d per level) transform bounds (no amplification)",
        Coupling::TwoWay => "steps x (1 + 4 N_d + 4 N_(d-1) per level, restriction included) transform bounds",
    };
    Tol { abs: 1e-6 * k, rel: 1e-6 * k, why }
}

/// A channel of `dims` with the Fig. 5 boundaries (inlet at x_min, pressure
/// outlet at x_max, walls elsewhere), started at the inlet's uniform flow.
fn channel_sim<B: Rb>(b: &B, dims: Dims, tau: f64, obstacles: Vec<Obstacle>) -> Simulation<B> {
    channel_sim_with(b, dims, tau, obstacles, Collision::Bgk)
}

/// [`channel_sim`] with collision operator `c`.
fn channel_sim_with<B: Rb>(b: &B, dims: Dims, tau: f64, obstacles: Vec<Obstacle>, c: Collision) -> Simulation<B> {
    let spec = GridSpec::new(
        dims,
        tau,
        Boundaries::closed()
            .with(Face::XMin, FaceBc::inlet([U_IN, 0.0, 0.0]))
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
    )
    .with_collision(c);
    let mut s = Simulation::new(b.clone(), spec, obstacles, RunParams::default()).expect("coarse simulation");
    s.set_equilibrium(|_| (1.0, [U_IN, 0.0, 0.0])).unwrap();
    s
}

/// Largest `|f_q - w_q|` over the moving directions (q >= 1) of SoA populations `f`.
fn max_deviation(f: &[f32]) -> f64 {
    let m = f.len() / 19;
    (1..19).flat_map(|q| f[q * m..(q + 1) * m].iter().map(move |&v| (v as f64 - D3Q19::W[q]).abs())).fold(0.0, f64::max)
}

/// What [`compare_runs`] measured over all grids.
struct RunDiff {
    /// Largest population difference between the backends.
    delta: f64,
    /// Largest `|f_q - w_q|`, q >= 1, of the reference.
    deviation: f64,
}

/// Largest `|x - y|`.
fn max_abs_diff(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(&x, &y)| (x as f64 - y as f64).abs()).fold(0.0, f64::max)
}

/// Compares the coarse grid and every patch of two drivers, nested ones
/// included (the same patches active, at the same placement, with the same
/// parents); returns the largest population difference and deviation from
/// rest over all grids.
fn compare_runs<B: Rb, W: Rb>(what: &str, got: &Refined<B>, want: &Refined<W>, tol: Tol) -> RunDiff {
    assert_eq!(got.time(), want.time());
    let (cg, cw) = (got.coarse().populations().unwrap(), want.coarse().populations().unwrap());
    compare(&format!("{what}: coarse populations"), &cg, &cw, tol);
    let mut d = RunDiff { delta: max_abs_diff(&cg, &cw), deviation: max_deviation(&cw) };
    let (mg, mw) = (got.coarse().fields().unwrap(), want.coarse().fields().unwrap());
    compare(&format!("{what}: coarse rho"), &mg.rho, &mw.rho, tol);
    let flat = |u: &[[f32; 3]]| u.iter().flatten().copied().collect::<Vec<f32>>();
    compare(&format!("{what}: coarse u"), &flat(&mg.u), &flat(&mw.u), tol);
    assert_eq!(got.patch_count(), want.patch_count());
    for i in 0..got.patch_count() {
        let id = PatchId(i);
        assert_eq!(got.parent(id), want.parent(id), "{what}: patch {i} parent");
        assert_eq!(got.is_active(id), want.is_active(id), "{what}: patch {i} active on one backend only");
        if !got.is_active(id) {
            continue;
        }
        assert_eq!(got.patch_spec(id), want.patch_spec(id), "{what}: patch {i} placement");
        let level = format!("patch {i} (depth {}, ratio {} to coarse)", want.depth(id), want.total_ratio(id));
        let fg = got.backend().download_populations(got.patch_grid(id).unwrap()).unwrap();
        let fw = want.backend().download_populations(want.patch_grid(id).unwrap()).unwrap();
        compare(&format!("{what}: {level} populations"), &fg, &fw, tol);
        d.delta = d.delta.max(max_abs_diff(&fg, &fw));
        d.deviation = d.deviation.max(max_deviation(&fw));
        let (pg, pw) = (got.patch_fields(id).unwrap().unwrap(), want.patch_fields(id).unwrap().unwrap());
        compare(&format!("{what}: {level} rho"), &pg.rho, &pw.rho, tol);
        compare(&format!("{what}: {level} u"), &flat(&pg.u), &flat(&pw.u), tol);
    }
    d
}

/// Bounce-back links of grid geometry `g` onto obstacle cells (from a
/// non-solid cell to a neighbour with a solid id).
fn obstacle_links(g: &Geometry) -> usize {
    let d = g.dims;
    let n = d.arr();
    let mut links = 0;
    for c in 0..d.cells() {
        if g.kind_at(c).is_solid() {
            continue;
        }
        let x = d.coords(c);
        for e in &D3Q19::E[1..] {
            let s: [i64; 3] = std::array::from_fn(|a| x[a] as i64 - e[a] as i64);
            if (0..3).all(|a| s[a] >= 0 && s[a] < n[a] as i64)
                && g.solid_id[d.idx(s[0] as usize, s[1] as usize, s[2] as usize)] > 0
            {
                links += 1;
            }
        }
    }
    links
}

/// Largest `|2 g + add|` of one link: `g = f_i - w_i` of a link direction
/// is at most the run's largest deviation from rest ([`RunDiff::deviation`],
/// measured on the reference's populations), and the moving-wall term
/// `6 w_i rho e.u_w` is below [`WALL_TERM`]: `2 deviation + WALL_TERM`.
fn link_max(run: &RunDiff) -> f64 {
    2.0 * run.deviation + WALL_TERM
}

/// `6 w_i rho |e.u_w|` at w_i <= 1/18, rho <= 1.02, |u_w| <= 0.06 along x.
const WALL_TERM: f64 = 0.021;

/// Roundings an f32 link term sees on the GPU: forming `2 g + add` (1),
/// its thread's sum over the links of its one cell (at most 18: grids up to
/// 256 x 1024 cells give each thread one cell), the workgroup's tree
/// reduction over 256 threads (8); the host adds the partials in f64 and the
/// CPU sums in f64 (its terms are exact in f64).
const SUM_DEPTH: f64 = 27.0;
const SUM_DEPTH_CELLS: usize = 256 * 1024;

/// The composite obstacle forces (`Refined::obstacle_forces`, coarse units)
/// of two drivers. Each grid of spacing `h` contributes `h^2` times a sum
/// over its `L` links of `e (2 g + add)`: between backends each term differs
/// by at most `2 delta` (`delta`: the largest population difference of the
/// run, [`RunDiff::delta`]; floored at one f32 ulp of 1/3 so the bound is
/// never zero), and the GPU sums the terms in f32, `SUM_DEPTH` roundings of
/// at most `eps/2` relative (`eps/2 * link_max` absolute) per term. So
/// `|dF| <= sum over grids of h^2 L (2 delta + SUM_DEPTH eps/2 link_max)`,
/// with `L` every obstacle link of the grid (an upper bound on those it owns).
fn compare_forces<B: Rb, W: Rb>(what: &str, got: &Refined<B>, want: &Refined<W>, run: &RunDiff) {
    let delta = run.delta;
    let (fg, fw) = (got.obstacle_forces().unwrap(), want.obstacle_forces().unwrap());
    assert_eq!(fg.len(), fw.len());
    let h2 = |s: &GridSpec| s.spacing * s.spacing;
    let mut grids = vec![(want.coarse().spec(), want.coarse().geometry())];
    for i in 0..want.patch_count() {
        if let (Some(s), Some(g)) = (want.patch_spec(PatchId(i)), want.patch_geometry(PatchId(i))) {
            grids.push((s, g));
        }
    }
    assert!(grids.iter().all(|(s, _)| s.dims.cells() <= SUM_DEPTH_CELLS), "SUM_DEPTH holds for one cell per thread");
    let weighted: f64 = grids.iter().map(|(s, g)| obstacle_links(g) as f64 * h2(s)).sum();
    let per_link = 2.0 * delta.max(f32::EPSILON as f64 / 3.0) + SUM_DEPTH * 0.5 * f32::EPSILON as f64 * link_max(run);
    let tol = weighted * per_link;
    let mut worst = 0.0f64;
    for (k, (g, w)) in fg.iter().zip(&fw).enumerate() {
        let d = (0..3).map(|a| (g[a] - w[a]).abs()).fold(0.0, f64::max);
        let v3 = |v: &[f64; 3]| format!("[{:.6e}, {:.6e}, {:.6e}]", v[0], v[1], v[2]);
        let (g3, w3) = (v3(g), v3(w));
        println!(
            "{what}: composite force on obstacle {k}: got {g3}, want {w3}, max diff {d:.3e}; \
             tolerance {tol:.2e} (sum h^2 L = {weighted:.0} weighted links x (2 x {delta:.2e} + f32 summation); \
             |f - w| <= {:.2e})",
            run.deviation
        );
        assert!(d <= tol, "{what}: obstacle {k}: force differs by {d:e}, tolerance {tol:e}");
        worst = worst.max(w.iter().map(|v| v.abs()).fold(0.0, f64::max));
    }
    assert!(fw.is_empty() || worst > 1e-3, "{what}: the forces must not vanish for the comparison to mean anything");
}

/// Compares the grids and the composite forces of two drivers.
fn compare_all<B: Rb, W: Rb>(what: &str, got: &Refined<B>, want: &Refined<W>, tol: Tol) {
    let run = compare_runs(what, got, want, tol);
    compare_forces(what, got, want, &run);
}

fn static_patch_30_steps<B: Rb>(b: &B) {
    static_patch_run(b, Collision::Bgk, TWO_WAY);
}

/// The paper's scheme (one-way, raw populations) on the same run.
fn static_patch_30_steps_one_way<B: Rb>(b: &B) {
    static_patch_run(b, Collision::Bgk, ONE_WAY);
}

/// The same run bound as BGK, both couplings: both operators are linearly
/// stable here (tau 0.6 coarse, 0.7 fine, Mach 0.09), so round-off is not
/// amplified.
fn static_patch_30_steps_other_models<B: Rb>(b: &B) {
    for c in OTHER_MODELS {
        for scheme in [TWO_WAY, ONE_WAY] {
            static_patch_run(b, c, scheme);
        }
    }
}

/// The sphere of the static runs, inside their n = 2 patch.
fn channel_sphere() -> Vec<Obstacle> {
    vec![Obstacle::fixed(Shape::Sphere { center: [10.0, 8.0, 7.0], radius: 2.5 })]
}

fn static_patch_run<B: Rb>(b: &B, c: Collision, scheme: Scheme) {
    // A small version of the paper's Fig. 5 set-up.
    let dims = Dims::new(25, 17, 15);
    let mut got = Refined::new(channel_sim_with(b, dims, 0.6, channel_sphere(), c));
    let mut want = Refined::new(channel_sim_with(&reference(), dims, 0.6, channel_sphere(), c));
    let spec = scheme([5.5, 3.5, 3.0], Dims::new(21, 19, 17), 2);
    for r in [&mut got as &mut dyn AddPatch, &mut want] {
        r.add(spec, None, PatchSchedule::ALWAYS);
    }
    got.run(30).unwrap();
    want.run(30).unwrap();
    let what = format!("static patch n=2 {} {c:?}, 30 coarse steps", spec.coupling.name());
    compare_all(&what, &got, &want, run_tol(30, &[2], spec.coupling));
}

/// Spinning bodies under a static two-way patch, against the oracle: a box
/// turning about z with interpolated walls (re-voxelised on both grids each
/// step) and a sphere spinning in place with half-way walls (its cells stay,
/// its wall moves with omega x r).
fn static_patch_with_spinning_bodies<B: Rb>(b: &B) {
    let bodies = || {
        vec![
            Obstacle::fixed(Shape::Cuboid { min: [8.0, 6.5, 5.0], max: [13.0, 9.0, 9.0] })
                .with_walls(Walls::Interpolated)
                .with_spin([0.0, 0.0, 0.01], [10.5, 7.75, 7.0]),
            Obstacle::fixed(Shape::Sphere { center: [17.0, 9.0, 8.0], radius: 1.8 })
                .with_spin([0.01, 0.0, -0.02], [17.0, 9.0, 8.0]),
        ]
    };
    let dims = Dims::new(25, 17, 15);
    let mut got = Refined::new(channel_sim_with(b, dims, 0.6, bodies(), Collision::Bgk));
    let mut want = Refined::new(channel_sim_with(&reference(), dims, 0.6, bodies(), Collision::Bgk));
    let spec = TWO_WAY([5.5, 3.5, 3.0], Dims::new(21, 19, 17), 2);
    for r in [&mut got as &mut dyn AddPatch, &mut want] {
        r.add(spec, None, PatchSchedule::ALWAYS);
    }
    got.run(20).unwrap();
    want.run(20).unwrap();
    compare_all(
        "static patch n=2 with spinning bodies, 20 coarse steps",
        &got,
        &want,
        run_tol(20, &[2], spec.coupling),
    );
}

/// A channel started from rest with its inlet ramped over 30 steps and a
/// two-way patch on the inlet face: 20 coarse steps against the reference,
/// and the inlet nodes of both grids (the coarse one outside the patch) at
/// the ramp's factor for t = 20 (the patch's last substep ends there).
fn ramped_inlet_into_a_patch<B: Rb>(b: &B) {
    let mut got = Refined::new(ramped_channel(b, 30.0));
    let mut want = Refined::new(ramped_channel(&reference(), 30.0));
    // n = 2: the node next to the inlet face sits at -1/2 + 1/4.
    let spec = TWO_WAY([-0.25, 3.5, 3.0], Dims::new(17, 15, 13), 2);
    for r in [&mut got as &mut dyn AddPatch, &mut want] {
        r.add(spec, None, PatchSchedule::ALWAYS);
    }
    got.run(20).unwrap();
    want.run(20).unwrap();
    compare_all("ramped inlet into a two-way patch, 20 coarse steps", &got, &want, run_tol(20, &[2], spec.coupling));
    let factor = got.coarse().params().inlet_factor(20.0);
    let expect = U_IN * factor;
    let coarse = got.coarse().fields().unwrap();
    let fine = got.patch_fields(lbm::core::refine::PatchId(0)).unwrap().expect("active");
    let fdims = got.patch_spec(lbm::core::refine::PatchId(0)).expect("active").dims;
    let cdims = got.coarse().spec().dims;
    let at = |m: &MacroFields<B::Real>, d: Dims, y: usize, z: usize| m.u[d.idx(0, y, z)][0].to_f64();
    // Coarse (0, 12, 6) lies beyond the patch (y <= 10.5); fine (0, 7, 6) is at y = 7, z = 6.
    let (uc, uf) = (at(&coarse, cdims, 12, 6), at(&fine, fdims, 7, 6));
    println!(
        "inlet u_x at t = 20 with a 30-step ramp: coarse {uc:.6}, fine {uf:.6}, ramp {expect:.6} (factor {factor:.4})"
    );
    // f32 rounding of the equilibrium's first moment (~1e-7 of U) is far
    // below the bar of 1e-5 U; a factor from the wrong time is off by
    // U (f(20) - f(19.5)) = 2.3e-2 U.
    for (name, v) in [("coarse", uc), ("fine", uf)] {
        assert!((v - expect).abs() < 1e-5 * U_IN, "{name} inlet node {v} against {expect}");
    }
}

/// [`channel_sim_with`]'s empty channel at rest, its inlet ramped over `ramp` steps.
fn ramped_channel<C: Rb>(b: &C, ramp: f64) -> Simulation<C> {
    let spec = channel_sim_with(b, Dims::new(21, 15, 13), 0.6, vec![], Collision::Bgk).spec().clone();
    let params = RunParams { inlet_ramp: ramp, ..RunParams::default() };
    let mut s = Simulation::new(b.clone(), spec, vec![], params).expect("coarse simulation");
    s.set_equilibrium(|_| (1.0, [0.0; 3])).unwrap();
    s
}

fn moving_patch_follows_sphere<B: Rb>(b: &B) {
    moving_patch_run(b, TWO_WAY);
}

/// The paper's moving patch (one-way, raw populations).
fn moving_patch_follows_sphere_one_way<B: Rb>(b: &B) {
    moving_patch_run(b, ONE_WAY);
}

fn moving_patch_run<B: Rb>(b: &B, scheme: Scheme) {
    // The sphere moves 0.04 coarse cells per step: the n = 3 patch following
    // it shifts by a fine cell about every 8 steps, and both grids re-voxelise.
    let sphere = || vec![Obstacle::moving(Shape::Sphere { center: [8.0, 8.0, 7.0], radius: 2.2 }, [0.04, 0.0, 0.0])];
    let mut got = Refined::new(channel_sim(b, Dims::new(27, 17, 15), 0.65, sphere()));
    let mut want = Refined::new(channel_sim(&reference(), Dims::new(27, 17, 15), 0.65, sphere()));
    let n = 3;
    let spec = scheme([4.0 + 1.0 / 3.0, 4.0, 3.0 + 2.0 / 3.0], Dims::new(25, 25, 20), n);
    for r in [&mut got as &mut dyn AddPatch, &mut want] {
        r.add(spec, Some(0), PatchSchedule::ALWAYS);
    }
    let steps = 25;
    got.run(steps).unwrap();
    want.run(steps).unwrap();
    let moved = got.patch_spec(PatchId(0)).unwrap().origin[0] - spec.origin[0];
    println!("the patch moved by {moved:.4} coarse cells");
    assert!(moved > 0.9, "the patch must have moved");
    let what = format!("patch following a moving sphere, n=3 {}", spec.coupling.name());
    compare_all(&what, &got, &want, run_tol(steps, &[n], spec.coupling));
}

fn patches_started_and_stopped<B: Rb>(b: &B) {
    started_stopped_run(b, TWO_WAY);
}

/// The paper's scheme for the first patch, one-way moments for the second.
fn patches_started_and_stopped_one_way<B: Rb>(b: &B) {
    started_stopped_run(b, ONE_WAY);
}

fn started_stopped_run<B: Rb>(b: &B, scheme: Scheme) {
    let sphere = || vec![Obstacle::fixed(Shape::Sphere { center: [9.0, 8.0, 7.0], radius: 2.0 })];
    let mut got = Refined::new(channel_sim(b, Dims::new(25, 17, 15), 0.7, sphere()));
    let mut want = Refined::new(channel_sim(&reference(), Dims::new(25, 17, 15), 0.7, sphere()));
    let a = scheme([5.5, 4.5, 3.5], Dims::new(15, 15, 15), 2);
    // The second patch interpolates moments in either scheme.
    let c = scheme([15.25, 3.0, 3.0], Dims::new(25, 29, 25), 4).with_mode(InterpMode::Moments);
    for r in [&mut got as &mut dyn AddPatch, &mut want] {
        r.add(a, None, PatchSchedule { start: 4, stop: Some(16) });
        r.add(c, None, PatchSchedule { start: 9, stop: None });
    }
    let cp = a.coupling.name();
    got.run(12).unwrap();
    want.run(12).unwrap();
    assert!(got.is_active(PatchId(0)) && got.is_active(PatchId(1)));
    compare_all(&format!("started patches {cp}, step 12"), &got, &want, run_tol(12, &[4], a.coupling));
    got.run(10).unwrap();
    want.run(10).unwrap();
    assert!(!got.is_active(PatchId(0)) && got.is_active(PatchId(1)));
    // The sphere's patch is gone: its links are counted on the coarse grid again.
    let what = format!("one patch stopped {cp}, step 22");
    compare_all(&what, &got, &want, run_tol(22, &[4], a.coupling));
}

// ---------------------------------------------------------------- nested levels

/// The sphere of the nested runs, radius 2 at `center`, fixed for a zero
/// `velocity`: inside the child patches, clear of their interfaces by at
/// least 0.75 coarse cells.
fn nested_sphere(center: [f64; 3], velocity: [f64; 3]) -> Vec<Obstacle> {
    let s = Shape::Sphere { center, radius: 2.0 };
    vec![if velocity == [0.0; 3] { Obstacle::fixed(s) } else { Obstacle::moving(s, velocity) }]
}

/// Two static two-way levels in the channel of [`static_patch_run`]: its
/// n = 2 patch (box [5.5, 15.5] x [3.5, 12.5] x [3, 11]) and, nested in it,
/// a patch of ratio `m` relative to it over [7 + 1/(4m), 13 + 1/(4m)] x
/// [5 + 1/(2m), 11 + 1/(2m)] x [4.25, 9.75]: in parent cells from a parent
/// node, x is half a child cell off, y on the child lattice one child cell
/// off, z half a parent cell off (on the child lattice for m = 2, half a
/// child cell off for m = 3). `filter`: both levels restrict with Lagrava's
/// filter. The fixed sphere ([8, 12] x [6, 10] x [5, 9]) lies inside the
/// child, so the composite force is the child's links alone.
fn two_level_static<B: Rb>(b: &B, m: usize, filter: bool) -> Refined<B> {
    let f = m as f64;
    let sphere = nested_sphere([10.0, 8.0, 7.0], [0.0; 3]);
    let mut r = Refined::new(channel_sim(b, Dims::new(25, 17, 15), 0.6, sphere));
    let outer = PatchSpec::new([5.5, 3.5, 3.0], Dims::new(21, 19, 17), 2).with_filter(filter);
    let origin = [7.0 + 0.25 / f, 5.0 + 0.5 / f, 4.25];
    let inner = PatchSpec::new(origin, Dims::new(12 * m + 1, 12 * m + 1, 11 * m + 1), m).with_filter(filter);
    let p = r.add_patch(outer, None, PatchSchedule::ALWAYS).expect("outer patch");
    let c = r.add_nested(Some(p), inner, None, PatchSchedule::ALWAYS).expect("nested patch");
    assert_eq!((r.depth(c), r.total_ratio(c)), (2, 2 * m));
    r
}

fn nested_static_run<B: Rb>(b: &B, m: usize, filter: bool) {
    let (mut got, mut want) = (two_level_static(b, m, filter), two_level_static(&reference(), m, filter));
    let steps = 20;
    got.run(steps).unwrap();
    want.run(steps).unwrap();
    let what = format!("static two-way n=2 patch with an m={m} child (filter {filter}), {steps} coarse steps");
    compare_all(&what, &got, &want, run_tol(steps, &[2, m], Coupling::TwoWay));
}

fn nested_two_level_static<B: Rb>(b: &B) {
    nested_static_run(b, 2, false);
}

fn nested_ratio_3_in_ratio_2<B: Rb>(b: &B) {
    nested_static_run(b, 3, false);
}

/// Lagrava's filter in the restriction of both levels.
fn nested_two_level_filtered<B: Rb>(b: &B) {
    nested_static_run(b, 2, true);
}

/// Both two-way levels following a sphere ([6, 10] x [6, 10] x [5, 9] at
/// time 0) moving at 0.06 coarse cells per step in a 27x17x15 channel: the
/// n = 2 parent ([4, 14] x [3.5, 12.5] x [3, 11] at time 0) shifts by a
/// parent cell at steps 5 and 13; its n = 2 child ([5.125, 11.625] x [5, 11]
/// x [4.25, 9.75] at time 0, half a child cell off the parent lattice in x)
/// lives from step 4 to 16 and shifts at 4 (its start), 7, 11 and 15, so it
/// also moves relative to its parent. The sphere stays well inside the
/// child while the child lives, and inside the parent always: a moving body
/// crossing a moving interface is not what this tests.
fn two_level_moving<B: Rb>(b: &B) -> Refined<B> {
    let sphere = nested_sphere([8.0, 8.0, 7.0], [0.06, 0.0, 0.0]);
    let mut r = Refined::new(channel_sim(b, Dims::new(27, 17, 15), 0.6, sphere));
    let outer = PatchSpec::new([4.0, 3.5, 3.0], Dims::new(21, 19, 17), 2);
    let inner = PatchSpec::new([5.125, 5.0, 4.25], Dims::new(27, 25, 23), 2);
    let p = r.add_patch(outer, Some(0), PatchSchedule::ALWAYS).expect("outer patch");
    r.add_nested(Some(p), inner, Some(0), PatchSchedule { start: 4, stop: Some(16) }).expect("nested patch");
    r
}

fn nested_levels_follow_moving_sphere<B: Rb>(b: &B) {
    let (mut got, mut want) = (two_level_moving(b), two_level_moving(&reference()));
    let (parent, child) = (PatchId(0), PatchId(1));
    let moved = |r: &Refined<B>, id: PatchId| r.patch_spec(id).unwrap().origin[0] - r.patch_setup(id).origin[0];
    got.run(12).unwrap();
    want.run(12).unwrap();
    assert!(got.is_active(child), "the child lives from step 4 to 16");
    let (mp, mc) = (moved(&got, parent), moved(&got, child));
    println!("step 12: the parent moved by {mp:.4}, the child by {mc:.4} coarse cells");
    assert!(mp > 0.4 && mc > 0.7 && mc != mp, "both levels must have moved, the child relative to its parent");
    let tol = |steps| run_tol(steps, &[2, 2], Coupling::TwoWay);
    compare_all("moving parent and child, step 12", &got, &want, tol(12));
    got.run(8).unwrap();
    want.run(8).unwrap();
    assert!(!got.is_active(child) && got.is_active(parent), "the child stopped at 16, the parent lives on");
    println!("step 20: the parent moved by {:.4} coarse cells", moved(&got, parent));
    // The child is gone: the sphere's links are counted on the parent again.
    compare_all("moving parent, child stopped, step 20", &got, &want, tol(20));
}

/// `add_patch` on a driver of either backend (so one loop sets up both).
trait AddPatch {
    fn add(&mut self, spec: PatchSpec, follow: Option<usize>, schedule: PatchSchedule);
}
impl<B: Rb> AddPatch for Refined<B> {
    fn add(&mut self, spec: PatchSpec, follow: Option<usize>, schedule: PatchSchedule) {
        self.add_patch(spec, follow, schedule).expect("patch");
    }
}

// ---------------------------------------------------------------- the Fig. 5 scene

/// The shipped Fig. 5 scene (41^3 channel past a sphere, a one-way ratio-2
/// patch, smoke, vorticity confinement, forces every 10 steps) through the
/// whole scene pipeline for 30 steps on `B` and on the CPU, frames every 15
/// steps: the grids and the composite forces as the other whole runs
/// ([`compare_all`]), and the frames within the renderers' bound
/// ([`scene_matches_cpu`]).
fn fig5_scene_30_steps<B: Rb + FieldBackend>(b: &B) {
    scene_matches_cpu(b, "scenes/fig5.toml", 30, 15, Coupling::OneWay);
}

/// The shipped mesh scene (scenes/wing.toml): a wing read from an STL file,
/// on a path, with a two-way patch following it, 20 steps, against the CPU
/// as [`fig5_scene_30_steps`]; the wing is re-voxelised on both grids as it
/// goes, and the patch moves by a fine cell in x at step 10 and in y at
/// step 19 (the wing moves 0.027 and 0.013 coarse cells a step).
fn wing_scene_20_steps<B: Rb + FieldBackend>(b: &B) {
    scene_matches_cpu(b, "scenes/wing.toml", 20, 10, Coupling::TwoWay);
}

/// The shipped spinning paddle (`scenes/mixer.toml`): a box turning about
/// z with interpolated walls under a static two-way patch, 8 steps, against
/// the CPU as [`fig5_scene_30_steps`]. The box is re-voxelised on both grids
/// every step, and every link's wall velocity is `omega x r` where it meets
/// the wall.
fn mixer_scene_8_steps<B: Rb + FieldBackend>(b: &B) {
    scene_matches_cpu(b, "scenes/mixer.toml", 8, 4, Coupling::TwoWay);
}

/// Runs the scene at `path` for `steps` coarse steps on `b` and on the CPU,
/// frames every `every` steps, and compares the grids, the forces and the
/// frames.
///
/// Tolerance: [`run_tol`] for one ratio-2 level with `coupling`, plus one
/// more transform bound per grid per step for the confinement force (its
/// difference between the backends is ~2e-9 per step in
/// tests/conformance_fields.rs, far below 1e-6, and enters the update once).
fn scene_matches_cpu<B: Rb + FieldBackend>(b: &B, path: &str, steps: u64, every: u64, coupling: Coupling) {
    let mut scene = lbm_scene::Scene::load(std::path::Path::new(path)).expect(path);
    assert!(scene.vorticity > 0.0 && !scene.smoke.is_empty() && scene.patches.len() == 1);
    // Frames at 160 x 160: the renderers' bound is per pixel, and the
    // shipped 512 x 512 took a fifth of these tests' time on lavapipe.
    let png = scene.png.as_mut().expect("the scene renders frames");
    png.every = every;
    (png.camera.width, png.camera.height) = (160, 160);
    let name = std::path::Path::new(path).file_stem().and_then(|s| s.to_str()).unwrap_or("scene").to_string();
    // One folder per call: the CPU and GPU instances run in one process.
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let run = |scene: &lbm_scene::Scene, tag: &str| {
        let mut s = scene.clone();
        s.out_dir = std::env::temp_dir().join(format!("lbm-{name}-conformance-{tag}-{}-{call}", std::process::id()));
        let _ = std::fs::remove_dir_all(&s.out_dir);
        s.prepare_output().unwrap();
        s
    };
    let (sg, sw) = (run(&scene, "got"), run(&scene, "want"));
    let mut got = lbm_scene::Pipeline::new(b.clone(), sg.clone()).unwrap();
    // The reference backend has no field stages: the whole scene is compared
    // with the CPU backend (the fields' own conformance is tests/conformance_fields.rs).
    let cpu = CpuBackend::<D3Q19, f32>::new();
    let deterministic = b.name() == cpu.name();
    let mut want = lbm_scene::Pipeline::new(cpu, sw.clone()).unwrap();
    for _ in 0..steps {
        got.step().unwrap();
        want.step().unwrap();
    }
    let mut tol = run_tol(steps, &[2], coupling);
    let extra = 1e-6 * steps as f64 * 2.0;
    tol.abs += extra;
    tol.rel += extra;
    tol.why = "steps x (1 + 4 N_1) transform bounds + one per grid and step for the confinement force";
    compare_all(&format!("{name} scene, {steps} steps"), got.simulation(), want.simulation(), tol);
    for k in 1..=steps / every {
        let frame = format!("frame_{:06}.png", k * every);
        let img = |dir: &std::path::Path| lbm_scene::output::read_png_rgb(&dir.join(&frame)).expect("frame written");
        let ((aw, ah, a), (ww, wh, w)) = (img(&sg.out_dir), img(&sw.out_dir));
        assert_eq!((aw, ah), (ww, wh));
        let d: Vec<u8> = a.iter().zip(&w).map(|(x, y)| x.abs_diff(*y)).collect();
        let mean = d.iter().map(|&v| v as f64).sum::<f64>() / d.len() as f64 / 255.0;
        let max = d.iter().copied().max().unwrap_or(0);
        // The renderers' bound (crates/lbm-cli/tests/cli.rs): under 1 % mean
        // absolute channel difference; exact against itself.
        println!("{name} scene {frame}: mean |diff| {:.4} %, max {max}/255", 100.0 * mean);
        if deterministic {
            assert_eq!(max, 0, "the CPU pipeline is deterministic");
        } else {
            assert!(mean < 0.01, "{frame}: mean difference {mean}");
        }
    }
    for s in [sg, sw] {
        let _ = std::fs::remove_dir_all(&s.out_dir);
    }
}

// ---------------------------------------------------------------- instantiation

/// Instantiates every test above for one backend expression of type
/// `Option<&impl Rb>` (`None`: skip, after printing why).
macro_rules! refine_suite {
    ($backend:expr) => {
        refine_suite!(@tests $backend;
            coarse_state_matches, spatial_interp_matches, spatial_interp_after_geometry_change,
            face_round_trip, temporal_interp_matches, rescale_matches, rescale_other_models_match,
            stream_collide_patch_matches, stream_collide_patch_other_models, fill_patch_matches,
            fill_patch_other_models, shift_patch_matches, restrict_matches, restrict_other_models,
            static_patch_30_steps, static_patch_30_steps_one_way, static_patch_30_steps_other_models,
            moving_patch_follows_sphere, moving_patch_follows_sphere_one_way, patches_started_and_stopped,
            patches_started_and_stopped_one_way, nested_two_level_static, nested_ratio_3_in_ratio_2,
            nested_two_level_filtered, nested_levels_follow_moving_sphere, fig5_scene_30_steps, wing_scene_20_steps,
            mixer_scene_8_steps, static_patch_with_spinning_bodies, ramped_inlet_into_a_patch,
        );
    };
    (@tests $backend:expr; $($name:ident),* $(,)?) => {
        $(
            #[test]
            fn $name() {
                if let Some(b) = $backend {
                    super::$name(b);
                }
            }
        )*
    };
}

mod cpu {
    refine_suite!(Some(&lbm::core::cpu::CpuBackend::<lbm::core::lattice::D3Q19, f32>::new()));
}

/// The CPU backend with its hand-specialised kernels off.
mod cpu_generic {
    refine_suite!(Some(&lbm::core::cpu::CpuBackend::<lbm::core::lattice::D3Q19, f32>::new().generic_kernels()));
}

#[cfg(feature = "gpu")]
mod gpu {
    refine_suite!(crate::common::gpu::plain());
}
