//! Two-way coupling and nested levels (issue 10): the restriction alone
//! (exact for equilibria of linear fields, coarse -> fine -> coarse to
//! round-off), uniform flow through two-way and nested patches that start,
//! stop and move, and the composite obstacle force.

use crate::common;

use lbm::core::prelude::*;
use lbm::core::refine::{
    FaceLayout, InterpMode, PatchSchedule, PatchSpec, RefineBackend, Refined, Rescale, fine_spec, force_to_coarse,
    rescale, restrict_layout,
};

type B = CpuBackend<D3Q19, f64>;

use common::unit_rng as rng;

/// Linear density and velocity fields of a domain point.
fn linear(p: [f64; 3]) -> (f64, [f64; 3]) {
    let rho = 1.0 + 0.004 * p[0] - 0.003 * p[1] + 0.002 * p[2];
    let u = [0.03 + 0.002 * p[1] - 0.001 * p[2], -0.02 + 0.0015 * p[0], 0.01 - 0.001 * p[0] + 0.0012 * p[1]];
    (rho, u)
}

/// A fine grid whose pre-collision state (the pull of its stored state) is
/// the equilibrium of `linear` at every node away from its faces: each
/// stored population holds the equilibrium of the node it streams to.
fn fine_with_linear_equilibrium(b: &B, fine: &GridSpec) -> <B as Backend>::Grid {
    let d = fine.dims;
    let n = d.cells();
    let mut f = vec![0.0; 19 * n];
    for c in 0..n {
        let x = d.coords(c);
        for q in 0..19 {
            let e = D3Q19::E[q];
            let p: [f64; 3] = std::array::from_fn(|a| fine.origin[a] + fine.spacing * (x[a] as f64 + e[a] as f64));
            let (rho, u) = linear(p);
            f[q * n + c] = feq::<D3Q19, f64>(q, rho, u);
        }
    }
    let mut g = b.create_grid(fine, &Geometry::from_faces(fine)).unwrap();
    b.upload_populations(&mut g, &f).unwrap();
    g
}

#[test]
fn restriction_is_exact_for_an_equilibrium_of_a_linear_field() {
    let coarse = GridSpec::new(Dims::new(13, 11, 10), 0.7, Boundaries::closed());
    // Coincident nodes (integer origin, n = 2) and nodes between fine nodes
    // (origin off the coarse lattice, n = 3: coarse nodes fall a third of a
    // fine cell from the nearest fine node).
    for (origin, n) in [([2.0, 2.0, 2.0], 2usize), ([2.0 + 1.0 / 3.0, 1.0 + 2.0 / 3.0, 2.0], 3)] {
        let p = PatchSpec::new(origin, Dims::new(6 * n + 1, 5 * n + 1, 5 * n + 1), n);
        let fine = fine_spec(&coarse, &p).unwrap();
        let b = B::new();
        let fg = fine_with_linear_equilibrium(&b, &fine);
        let cgeom = Geometry::from_faces(&coarse);
        let layout = restrict_layout(&coarse, &cgeom, &fine, &Geometry::from_faces(&fine));
        assert!(layout.len() > 20, "{} restricted nodes", layout.len());
        for mode in [InterpMode::Moments, InterpMode::FilteredMoments] {
            let mut cg = b.create_grid(&coarse, &cgeom).unwrap();
            let mut r = rng(7);
            let seed: Vec<f64> = (0..19 * coarse.dims.cells()).map(|_| 0.02 + 0.01 * r()).collect();
            b.upload_populations(&mut cg, &seed).unwrap();
            let before = b.download_populations(&cg).unwrap();
            let mut target = b.create_face_buffer(&layout).unwrap();
            let up = Rescale::fine_to_coarse(&Collision::Bgk, coarse.tau, n, [0.0; 3]);
            b.restrict(&fg, mode, &up, &mut cg, &mut target, &StepParams::from_spec(&coarse)).unwrap();
            let after = b.download_populations(&cg).unwrap();
            let cells = coarse.dims.cells();
            let mut err: f64 = 0.0;
            for (k, &c) in layout.cells.iter().enumerate() {
                let (rho, u) = linear(layout.positions[k]);
                for q in 0..19 {
                    err = err.max((after[q * cells + c as usize] - feq::<D3Q19, f64>(q, rho, u)).abs());
                }
            }
            let mut untouched = true;
            for c in 0..cells {
                if layout.cells.binary_search(&(c as u32)).is_err() {
                    untouched &= (0..19).all(|q| after[q * cells + c] == before[q * cells + c]);
                }
            }
            println!(
                "n = {n}, origin {origin:?}, {mode:?}: {} nodes, max |f - f^eq(linear)| {err:.2e} (tolerance 1e-14: f64 round-off on values ~0.3); others untouched: {untouched}",
                layout.len()
            );
            assert!(err < 1e-14);
            assert!(untouched);
        }
    }
}

#[test]
fn restriction_undoes_interpolation_and_rescaling() {
    // A uniform coarse state with a random non-equilibrium part: its pull is
    // itself, so the fine pre-collision state is the rescaled coarse one
    // everywhere; restricting it must give the coarse grid's own next state
    // (the same populations collided once) at every restricted node.
    let models = [Collision::Bgk, Collision::Trt { magic: 0.25 }, Collision::Regularized];
    for (c, n, force) in [
        (models[0], 2usize, [0.0; 3]),
        (models[0], 3, [2e-5, -1e-5, 3e-5]),
        (models[1], 2, [1e-5, 0.0, 0.0]),
        (models[2], 4, [0.0, 2e-5, 0.0]),
    ] {
        let coarse =
            GridSpec::new(Dims::new(10, 9, 8), 0.62, Boundaries::periodic()).with_collision(c).with_force(force);
        let p = PatchSpec::new([2.0, 2.0, 1.0], Dims::new(5 * n + 1, 4 * n + 1, 5 * n + 1), n);
        let fine = fine_spec(&coarse, &p).unwrap();
        let mut r = rng(11 + n as u64);
        let (rho, u) = (1.01, [0.03, -0.02, 0.01]);
        let node: Vec<f64> = (0..19).map(|q| feq::<D3Q19, f64>(q, rho, u) * (1.0 + 0.05 * (r() - 0.5))).collect();
        let cells = coarse.dims.cells();
        let uniform = |f: &[f64], n: usize| -> Vec<f64> { (0..19 * n).map(|i| f[i / n]).collect() };
        let b = B::new();
        let cgeom = Geometry::from_faces(&coarse);
        let mut cg = b.create_grid(&coarse, &cgeom).unwrap();
        b.upload_populations(&mut cg, &uniform(&node, cells)).unwrap();
        // Coarse to fine: eq. 4 on the (uniform) interpolated values.
        let mut fine_node = node.clone();
        rescale::<D3Q19, f64>(&mut fine_node, 1, &Rescale::for_collision(&c, coarse.tau, n, force), &[0.0; 19]);
        let mut fg = b.create_grid(&fine, &Geometry::from_faces(&fine)).unwrap();
        b.upload_populations(&mut fg, &uniform(&fine_node, fine.dims.cells())).unwrap();
        // The reference: the coarse grid's own step from the same state.
        let mut reference = b.create_grid(&coarse, &cgeom).unwrap();
        b.upload_populations(&mut reference, &uniform(&node, cells)).unwrap();
        b.stream_collide(&mut reference, &StepParams::from_spec(&coarse)).unwrap();
        let want = b.download_populations(&reference).unwrap();
        let layout = restrict_layout(&coarse, &cgeom, &fine, &Geometry::from_faces(&fine));
        let mut target = b.create_face_buffer(&layout).unwrap();
        let up = Rescale::fine_to_coarse(&c, coarse.tau, n, force);
        b.restrict(&fg, InterpMode::Moments, &up, &mut cg, &mut target, &StepParams::from_spec(&coarse)).unwrap();
        let got = b.download_populations(&cg).unwrap();
        let mut err: f64 = 0.0;
        for &k in &layout.cells {
            for q in 0..19 {
                let i = q * cells + k as usize;
                err = err.max((got[i] - want[i]).abs());
            }
        }
        println!(
            "{}, n = {n}, force {force:?}: {} nodes, max |restricted - coarse step| {err:.2e} (tolerance 1e-14: f64 round-off)",
            c.name(),
            layout.len()
        );
        assert!(err < 1e-14);
    }
}

/// Largest deviation of density and velocity from `(1, u0)` on every grid.
fn max_deviation<Bk: RefineBackend>(r: &Refined<Bk>, u0: [f64; 3]) -> f64 {
    let mut e: f64 = 0.0;
    let mut visit = |m: MacroFields<Bk::Real>, g: &Geometry| {
        for (i, u) in m.u.iter().enumerate() {
            if g.kind_at(i).is_solid() {
                continue;
            }
            e = e.max((m.rho[i].to_f64() - 1.0).abs());
            for a in 0..3 {
                e = e.max((u[a].to_f64() - u0[a]).abs());
            }
        }
    };
    visit(r.coarse().fields().unwrap(), r.coarse().geometry());
    for i in 0..r.patch_count() {
        let id = lbm::core::refine::PatchId(i);
        if let Some(m) = r.patch_fields(id).unwrap() {
            visit(m, r.patch_geometry(id).unwrap());
        }
    }
    e
}

/// Uniform flow at `u0` with a small sphere carried by the flow (moving
/// bounce-back at the fluid's own velocity leaves the flow uniform), two
/// two-way patches nested around it (ratio 2, and 2 or 3 inside it), both
/// following it, the inner one stopped mid-run, and a second static patch
/// started mid-run, all at origins off the coarse lattice. The sphere stays
/// inside the inner patch (a moving body cut by a moving interface is a
/// different matter: the interface nodes it uncovers are refilled, not
/// interpolated).
fn uniform_nested_run<Bk: RefineBackend>(b: Bk, inner_ratio: usize) -> (f64, usize) {
    let u0 = [0.05, 0.0, 0.0];
    let spec = GridSpec::new(Dims::new(28, 14, 14), 0.6, Boundaries::periodic());
    let sphere = Obstacle::moving(Shape::Sphere { center: [9.2, 6.6, 6.9], radius: 0.9 }, u0);
    let mut coarse = Simulation::new(b, spec, vec![sphere], RunParams::default()).unwrap();
    coarse.set_equilibrium(|_| (1.0, u0)).unwrap();
    let mut r = Refined::new(coarse);
    let outer =
        r.add_patch(PatchSpec::new([5.5, 2.5, 3.0], Dims::new(17, 17, 15), 2), Some(0), PatchSchedule::ALWAYS).unwrap();
    let m = inner_ratio;
    // 3 coarse cells wide, half a parent cell plus 1/(2m) parent cells off the parent's lattice in x.
    let o = [7.75 + 0.5 / m as f64, 5.0, 5.5];
    let inner = r
        .add_nested(
            Some(outer),
            PatchSpec::new(o, Dims::new(6 * m + 1, 6 * m + 1, 6 * m + 1), m),
            Some(0),
            PatchSchedule { start: 0, stop: Some(12) },
        )
        .unwrap();
    let late = r
        .add_patch(
            PatchSpec::new([19.5, 3.0, 3.5], Dims::new(9, 11, 11), 2),
            None,
            PatchSchedule { start: 6, stop: None },
        )
        .unwrap();
    assert_eq!(r.depth(inner), 2);
    let mut seen = 0;
    for _ in 0..20 {
        r.step().unwrap();
        seen += r.is_active(inner) as usize + r.is_active(late) as usize;
    }
    (max_deviation(&r, u0), seen)
}

#[test]
fn uniform_flow_stays_uniform_through_two_way_and_nested_patches() {
    for m in [2usize, 3] {
        let (e, seen) = uniform_nested_run(CpuBackend::<D3Q19, f64>::new(), m);
        println!(
            "f64, nested ratio {m} in 2: max deviation from (1, u0) on all grids after 20 coarse steps {e:.2e} (tolerance 1e-12: f64 round-off); patch-steps active {seen}"
        );
        assert!(e < 1e-12);
        let (e32, _) = uniform_nested_run(CpuBackend::<D3Q19, f32>::new(), m);
        println!("f32, nested ratio {m} in 2: max deviation {e32:.2e} (tolerance 1e-6: f32 round-off over 20 steps)");
        assert!(e32 < 1e-6);
    }
}

#[test]
fn nested_patches_must_fit_and_live_within_their_parent() {
    let spec = GridSpec::new(Dims::new(20, 14, 14), 0.6, Boundaries::periodic());
    let mut r = Refined::new(Simulation::new(B::new(), spec, vec![], RunParams::default()).unwrap());
    let outer = r
        .add_patch(
            PatchSpec::new([4.0, 3.0, 3.0], Dims::new(17, 17, 17), 2),
            None,
            PatchSchedule { start: 5, stop: Some(30) },
        )
        .unwrap();
    let inner = PatchSpec::new([7.0, 6.0, 6.0], Dims::new(9, 9, 9), 2);
    let cases: [(PatchSpec, PatchSchedule, &str); 4] = [
        (inner, PatchSchedule { start: 2, stop: Some(20) }, "start"),
        (inner, PatchSchedule { start: 6, stop: None }, "outlive"),
        (PatchSpec { origin: [4.0, 6.0, 6.0], ..inner }, PatchSchedule { start: 6, stop: Some(20) }, "parent cell"),
        (PatchSpec { origin: [7.1, 6.0, 6.0], ..inner }, PatchSchedule { start: 6, stop: Some(20) }, "1/(2n)"),
    ];
    for (p, s, why) in cases {
        let e = r.add_nested(Some(outer), p, None, s).unwrap_err().to_string();
        println!("{why}: {e}");
        assert!(e.contains(why), "{e}");
    }
    assert!(r.add_nested(Some(outer), inner, None, PatchSchedule { start: 6, stop: Some(20) }).is_ok());
}

#[test]
fn composite_force_counts_each_link_once_on_a_sphere_cut_by_a_patch() {
    // Fluid at rest: the force is zero. A grid counting only part of the
    // surface (the old finest-grid-only force) sees the rest pressure on an
    // open surface; the composite force, in gauge form, sees none.
    let spec = GridSpec::new(Dims::new(20, 16, 16), 0.7, Boundaries::periodic());
    let sphere = Obstacle::fixed(Shape::Sphere { center: [9.6, 7.6, 7.4], radius: 3.3 });
    let mut coarse = Simulation::new(B::new(), spec, vec![sphere], RunParams::default()).unwrap();
    coarse.set_equilibrium(|_| (1.0, [0.0; 3])).unwrap();
    let mut r = Refined::new(coarse);
    // The patch's x-range [9, 15] cuts the sphere [6.3, 12.9] in two.
    let id =
        r.add_patch(PatchSpec::new([9.0, 2.0, 2.0], Dims::new(13, 23, 23), 2), None, PatchSchedule::ALWAYS).unwrap();
    r.run(2).unwrap();
    let total = r.obstacle_forces().unwrap()[0];
    let part = r.backend().obstacle_forces(r.patch_grid(id).unwrap(), 1).unwrap()[0];
    let mag = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    println!(
        "fluid at rest, sphere cut by the patch edge: composite |F| {:.2e} (tolerance 1e-12); the patch's own links alone give fx {:.3} (x 1/4 in coarse units: {:.3})",
        mag(total),
        part[0],
        force_to_coarse(part, 0.5)[0]
    );
    assert!(mag(total) < 1e-12);
    assert!(part[0].abs() > 0.1, "the cut must matter for the test to mean anything");
}

#[test]
fn restriction_layout_keeps_one_coarse_cell_from_the_interface() {
    let coarse = GridSpec::new(Dims::new(16, 12, 12), 0.7, Boundaries::periodic());
    let p = PatchSpec::new([3.5, 2.0, 2.0], Dims::new(15, 13, 13), 2);
    let fine = fine_spec(&coarse, &p).unwrap();
    let layout: FaceLayout =
        restrict_layout(&coarse, &Geometry::from_faces(&coarse), &fine, &Geometry::from_faces(&fine));
    // Box [3.5, 10.5] x [2, 8] x [2, 8]: restricted nodes x in [5, 9], y, z in [3, 7].
    let xs: Vec<usize> = layout.cells.iter().map(|&c| coarse.dims.coords(c as usize)[0]).collect();
    let ys: Vec<usize> = layout.cells.iter().map(|&c| coarse.dims.coords(c as usize)[1]).collect();
    let range = |v: &[usize]| (*v.iter().min().unwrap(), *v.iter().max().unwrap());
    println!("restricted x {:?}, y {:?}, {} nodes", range(&xs), range(&ys), layout.len());
    assert_eq!(range(&xs), (5, 9));
    assert_eq!(range(&ys), (3, 7));
    assert_eq!(layout.len(), 5 * 5 * 5);
}

#[test]
fn moment_stencils_are_exact_for_quadratic_fields_even_on_thin_axes() {
    // Tri-quadratic where an axis has 3 nodes or more, linear on a 2-node
    // axis: exact for fields quadratic in x and y and linear in z. A thin
    // periodic axis used to drop the whole stencil to trilinear.
    for (dims, b) in [
        (Dims::new(9, 7, 2), Boundaries::periodic()),
        (Dims::new(9, 7, 5), Boundaries::closed()),
        (Dims::new(9, 7, 1), Boundaries::periodic()),
    ] {
        let spec = GridSpec::new(dims, 0.7, b);
        let geom = Geometry::from_faces(&spec);
        let field = |p: [f64; 3]| {
            let z = if dims.nz == 2 { 0.0 } else { p[2] };
            0.3 + 0.1 * p[0] - 0.05 * p[1] + 0.02 * p[0] * p[0] - 0.01 * p[1] * p[1]
                + 0.015 * p[0] * p[1]
                + 0.04 * z
                + if dims.nz > 2 { 0.01 * z * z } else { 0.0 }
        };
        let mut r = rng(3);
        let mut err: f64 = 0.0;
        for _ in 0..200 {
            let p = [1.0 + 6.0 * r(), 1.0 + 4.0 * r(), if dims.nz > 2 { 1.0 + 2.0 * r() } else { 0.0 }];
            let st = lbm::core::refine::mode_stencil(InterpMode::Moments, &spec, &geom, p).unwrap();
            let v: f64 = st
                .iter()
                .map(|&(c, w)| {
                    let x = dims.coords(c);
                    w * field([x[0] as f64, x[1] as f64, x[2] as f64])
                })
                .sum();
            err = err.max((v - field(p)).abs());
        }
        println!("dims {:?}: max |interpolated - exact| {err:.2e} (tolerance 1e-13)", dims.arr());
        assert!(err < 1e-13);
    }
}
