//! Shapes against each other: meshes against the analytic shapes they
//! approximate, rays against inside tests, and the checks on bad meshes.

use std::sync::Arc;

use super::vec3::{Rotation, at, dot, sub};
use super::*;
use crate::grid::{Boundaries, Dims};

/// Solid nodes of `shape` on a closed `n^3` grid with unit spacing.
fn solid(n: usize, origin: [f64; 3], shape: &Shape) -> Vec<bool> {
    let spec = GridSpec { origin, ..GridSpec::new(Dims::new(n, n, n), 0.8, Boundaries::closed()) };
    let g = Geometry::voxelise(&spec, &[Obstacle::fixed(shape.clone())], 0.0);
    g.kind.iter().map(|&k| CellKind::from_u8(k) == CellKind::Obstacle).collect()
}

fn node(n: usize, origin: [f64; 3], i: usize) -> [f64; 3] {
    [origin[0] + (i % n) as f64, origin[1] + (i / n % n) as f64, origin[2] + (i / (n * n)) as f64]
}

/// A small deterministic generator (SplitMix64) for the random rays.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn unit(&mut self) -> [f64; 3] {
        loop {
            let v = [2.0 * self.next() - 1.0, 2.0 * self.next() - 1.0, 2.0 * self.next() - 1.0];
            let l = dot(v, v);
            if l > 0.01 && l <= 1.0 {
                return v.map(|c| c / l.sqrt());
            }
        }
    }
}

#[test]
fn a_mesh_sphere_voxelises_as_the_sphere_except_within_a_cell_of_the_surface() {
    let (n, c, r) = (32, [15.3, 16.1, 15.7], 9.4);
    // 4 levels: 5120 triangles, flat faces within ~0.8 r / 256 = 0.03 cells of the sphere.
    let mesh = Shape::Mesh(Arc::new(TriMesh::icosphere(c, r, 4).unwrap()));
    let exact = Shape::Sphere { center: c, radius: r };
    let (a, b) = (solid(n, [0.0; 3], &mesh), solid(n, [0.0; 3], &exact));
    let solids = b.iter().filter(|&&s| s).count();
    let mut differ = 0;
    let mut worst: f64 = 0.0;
    for i in 0..a.len() {
        if a[i] != b[i] {
            differ += 1;
            let p = node(n, [0.0; 3], i);
            worst = worst.max((dot(sub(p, c), sub(p, c)).sqrt() - r).abs());
        }
    }
    println!("mesh sphere: {differ} of {solids} solid nodes differ, the farthest {worst:.4} cells from the surface");
    // The bound: differences only on the surface, within one cell.
    assert!(worst <= 1.0, "a node {worst} cells from the surface differs");
    // And the mesh is a sphere at all: its solid count within 1 % of the sphere's.
    let mesh_solids = a.iter().filter(|&&s| s).count();
    assert!((mesh_solids as f64 - solids as f64).abs() < 0.01 * solids as f64, "{mesh_solids} vs {solids}");
    // A mesh's winding is +1 inside and 0 outside, also far from its bins' edges.
    if let Shape::Mesh(m) = &mesh {
        assert_eq!(m.winding(c), 1);
        assert_eq!(m.winding([c[0] + 1.2 * r, c[1], c[2]]), 0);
        let v = m.volume();
        let exact_v = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        assert!(v < exact_v && v > 0.99 * exact_v, "volume {v} vs {exact_v}");
    }
}

#[test]
fn rays_through_shared_edges_and_vertices_count_once() {
    // Node rows (y, z) on the grid's integers run exactly along the diagonals
    // the x faces are split by, and along their corners: a ray counted twice
    // or not at all would make whole rows differ from the box.
    for (lo, hi) in
        [([2.5, 2.5, 2.5], [9.5, 9.5, 9.5]), ([2.5, 3.0, 3.0], [9.5, 9.0, 9.0]), ([2.5, 3.0, 2.0], [7.5, 8.0, 9.0])]
    {
        // The x_max face split along its other diagonal, so that the two x
        // faces' diagonals cross different rows (with the same split they
        // could hide a double count on both).
        let m = TriMesh::cuboid(lo, hi).unwrap();
        let mut tris = m.triangles().to_vec();
        assert_eq!((tris[2], tris[3]), ([1, 3, 7], [1, 7, 5]), "cuboid's face order");
        (tris[2], tris[3]) = ([1, 3, 5], [3, 7, 5]);
        let mesh = Shape::Mesh(Arc::new(TriMesh::new(m.vertices().to_vec(), tris).unwrap()));
        let (a, b) = (solid(12, [0.0; 3], &mesh), solid(12, [0.0; 3], &Shape::Cuboid { min: lo, max: hi }));
        // Nodes on the y and z faces count as inside the box (<=); the
        // mesh's rule gives them to one side. Only those may differ.
        for i in 0..a.len() {
            let p = node(12, [0.0; 3], i);
            let on_face =
                (1..3).any(|k| p[k] == lo[k] || p[k] == hi[k]) && (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]);
            assert!(a[i] == b[i] || on_face, "box {lo:?}..{hi:?}: node {p:?} mesh {} box {}", a[i], b[i]);
        }
    }
}

#[test]
fn a_concave_mesh_counts_each_crossing_once() {
    // An L-shaped prism along z whose notch (x < 6.5, y > 4.5) has the right
    // arm to its +x side: a ray from the notch enters at x = 6.5, through the
    // diagonals of that face's triangles on rows z = y - 2 (or y + z = 12).
    // Counted twice there, the notch would fill; missed, the arm would empty.
    let outline = [[9.5, 2.5], [9.5, 9.5], [6.5, 9.5], [6.5, 4.5], [2.5, 4.5], [2.5, 2.5]];
    let mesh = Shape::Mesh(Arc::new(TriMesh::prism(&outline, 2, 2.5, 7.5).unwrap()));
    let arms = [
        Shape::Cuboid { min: [2.5, 2.5, 2.5], max: [9.5, 4.5, 7.5] },
        Shape::Cuboid { min: [6.5, 2.5, 2.5], max: [9.5, 9.5, 7.5] },
    ];
    let a = solid(12, [0.0; 3], &mesh);
    let mut count = 0;
    for i in 0..a.len() {
        let p = node(12, [0.0; 3], i);
        let want = arms.iter().any(|s| s.contains(p));
        count += want as usize;
        // No node lies on a face (faces at half cells): no tie to allow.
        assert_eq!(a[i], want, "L prism: node {p:?}");
    }
    assert_eq!(count, 5 * (7 * 2 + 3 * 5), "nodes of the L");
}

#[test]
fn a_turned_box_mesh_is_the_turned_box() {
    let (lo, hi) = ([4.3, 6.1, 5.2], [15.8, 12.7, 17.4]);
    let c: [f64; 3] = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
    for deg in [[30.0, 0.0, 0.0], [17.0, -41.0, 63.0], [90.0, 90.0, 0.0]] {
        let r = Rotation::from_degrees_xyz(deg);
        let analytic = Shape::Cuboid { min: lo, max: hi }.rotated(&r, c);
        assert!(matches!(analytic, Shape::OrientedBox { .. }));
        let mesh = Shape::Mesh(Arc::new(TriMesh::cuboid(lo, hi).unwrap().mapped(|p| r.about(c, p)).unwrap()));
        let origin = [0.013, 0.027, 0.041];
        let (a, b) = (solid(22, origin, &mesh), solid(22, origin, &analytic));
        let differ: Vec<usize> = (0..a.len()).filter(|&i| a[i] != b[i]).collect();
        // Only nodes that are on the surface up to round-off may differ.
        for &i in &differ {
            let l = r.apply_inverse(sub(node(22, origin, i), c));
            let gap = (0..3).map(|k| (l[k].abs() - 0.5 * (hi[k] - lo[k])).abs()).fold(f64::INFINITY, f64::min);
            assert!(gap < 1e-9, "{deg:?}: node {i} is {gap} from the surface yet differs");
        }
        println!("turned box {deg:?}: {} solid nodes, {} differ", b.iter().filter(|&&s| s).count(), differ.len());
        // The turned box's bounds hold all its corners and are tight to them.
        let (blo, bhi) = analytic.bounds();
        let (mlo, mhi) = mesh.bounds();
        for k in 0..3 {
            assert!((blo[k] - mlo[k]).abs() < 1e-9 && (bhi[k] - mhi[k]).abs() < 1e-9, "{deg:?} bounds");
        }
    }
}

#[test]
fn an_open_or_inconsistent_mesh_is_refused_naming_the_edge() {
    let m = TriMesh::cuboid([0.0; 3], [1.0; 3]).unwrap();
    let mut tris = m.triangles().to_vec();
    let gone = tris.remove(5);
    let e = TriMesh::new(m.vertices().to_vec(), tris).unwrap_err().to_string();
    println!("{e}");
    assert!(e.contains("mesh") && e.contains("edge from vertex") && e.contains("open"), "{e}");
    // The named edge is one of the removed triangle's.
    let named = (0..3).any(|i| e.contains(&format!("vertex {} ", gone[i])));
    assert!(named, "{e} does not name a vertex of {gone:?}");
    // One triangle flipped: two triangles run an edge the same way.
    let mut tris = m.triangles().to_vec();
    tris[3].swap(1, 2);
    let e = TriMesh::new(m.vertices().to_vec(), tris).unwrap_err().to_string();
    assert!(e.contains("same way") && e.contains("inconsistent"), "{e}");
    // Duplicate corner, missing vertex.
    assert!(TriMesh::new(vec![[0.0; 3]; 3], vec![[0, 0, 1]]).unwrap_err().to_string().contains("twice"));
    assert!(TriMesh::new(vec![[0.0; 3]; 3], vec![[0, 1, 7]]).unwrap_err().to_string().contains("does not exist"));
    // Inside out is turned outward, not refused.
    let flipped: Vec<[u32; 3]> = m.triangles().iter().map(|t| [t[0], t[2], t[1]]).collect();
    let out = TriMesh::new(m.vertices().to_vec(), flipped).unwrap();
    assert!((out.volume() - 1.0).abs() < 1e-12 && out.contains([0.5; 3]));
}

/// Every shape kind, placed in a 30^3 box.
fn all_shapes() -> Vec<Shape> {
    let r = Rotation::from_degrees_xyz([20.0, -35.0, 50.0]);
    let wing: Vec<[f64; 2]> = (0..40)
        .map(|k| std::f64::consts::TAU * k as f64 / 40.0)
        .map(|a| [15.0 + 9.0 * a.cos(), 15.0 + 2.5 * a.sin() * (1.0 + 0.3 * a.cos())])
        .collect();
    vec![
        Shape::Sphere { center: [15.2, 14.7, 15.1], radius: 6.3 },
        Shape::Cuboid { min: [8.0, 9.5, 7.0], max: [20.0, 18.0, 22.5] },
        Shape::Cuboid { min: [8.0, 9.5, 7.0], max: [20.0, 18.0, 22.5] }.rotated(&r, [14.0, 13.75, 14.75]),
        Shape::Cylinder { a: [6.0, 8.0, 9.0], b: [23.0, 20.0, 19.0], radius: 4.2 },
        Shape::Capsule { a: [6.0, 8.0, 9.0], b: [23.0, 20.0, 19.0], radius: 4.2 },
        Shape::Tube { a: [6.0, 8.0, 9.0], b: [23.0, 20.0, 19.0], inner: 3.1, outer: 6.2 },
        Shape::Mesh(Arc::new(TriMesh::icosphere([15.0, 15.5, 14.5], 7.0, 3).unwrap())),
        Shape::Mesh(Arc::new(TriMesh::prism(&wing, 2, 6.0, 24.0).unwrap().mapped(|p| r.about([15.0; 3], p)).unwrap())),
    ]
}

#[test]
fn every_ray_hit_is_on_the_surface_with_the_outward_normal() {
    let mut rng = Rng(7);
    for s in all_shapes() {
        let (lo, hi) = s.bounds();
        let c: [f64; 3] = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
        let (mut hits, mut worst) = (0, 0.0f64);
        for _ in 0..400 {
            // From 25 cells out towards a point near the centre.
            let o = at(c, rng.unit(), 25.0);
            let target = at(c, rng.unit(), 3.0 * rng.next());
            let d = super::vec3::normalize(sub(target, o));
            let Some((t, n)) = s.ray_hit(o, d) else { continue };
            hits += 1;
            let p = at(o, d, t);
            // Just outside along the normal is outside, just inside is inside;
            // the ray before the hit is outside.
            for (eps, want) in [(1e-6, false), (-1e-6, true)] {
                assert_eq!(s.contains(at(p, n, eps)), want, "{s}: hit {p:?} normal {n:?}, step {eps}");
            }
            assert!(!s.contains(at(o, d, 0.999 * t)) || t < 1e-3, "{s}: inside before the first hit");
            assert!(dot(n, d) < 0.0, "{s}: the normal faces away from the ray");
            worst = worst.max((dot(n, n) - 1.0).abs());
            // And every hit is within the bounds.
            assert!((0..3).all(|k| p[k] >= lo[k] - 1e-9 && p[k] <= hi[k] + 1e-9), "{s}: hit outside the bounds");
        }
        println!("{s}: {hits} of 400 rays hit; worst |n| - 1 = {worst:.1e}");
        assert!(hits > 200, "{s}: only {hits} of 400 rays aimed at the centre hit");
    }
}

#[test]
fn bounds_hold_every_solid_node() {
    for s in all_shapes() {
        let (lo, hi) = s.bounds();
        let a = solid(30, [0.0; 3], &s);
        let mut any = 0;
        // Voxelise without the bounding box shortcut: every node tested.
        for i in 0..a.len() {
            let p = node(30, [0.0; 3], i);
            if s.contains(p) {
                any += 1;
                assert!((0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]), "{s}: {p:?} outside {lo:?}..{hi:?}");
                assert!(a[i], "{s}: node {p:?} contained but not painted");
            }
        }
        assert!(any > 100, "{s}: {any} solid nodes");
    }
}

#[test]
fn wall_links_wrap_across_a_periodic_face_from_either_side() {
    // A plate at y in [-0.2, 2.2] of a grid periodic in y: the fluid row
    // y = ny - 1 reaches it across the y faces, where the wall is 0.8 of
    // the link away (from y = ny - 1 to its image of node 0 at y = ny).
    let (nx, ny, nz) = (4, 10, 3);
    let spec = GridSpec::new(Dims::new(nx, ny, nz), 0.8, Boundaries::periodic());
    let plate =
        Obstacle::fixed(Shape::Cuboid { min: [-0.5, -0.2, -0.5], max: [nx as f64 - 0.5, 2.2, nz as f64 - 0.5] })
            .with_walls(Walls::Interpolated);
    let g = Geometry::voxelise(&spec, &[plate], 0.0);
    let top = spec.dims.idx(1, ny - 1, 1);
    let d = g.wall_delta(top, [0, -1, 0]).expect("a link across the y face");
    assert!((d - 0.8).abs() < 1e-12, "delta {d}");
    // And the near side: y = 3 to the plate top at 2.2.
    let d = g.wall_delta(spec.dims.idx(1, 3, 1), [0, 1, 0]).expect("a link to the plate top");
    assert!((d - 0.8).abs() < 1e-12, "delta {d}");
}

#[test]
fn a_tube_across_a_periodic_axis_has_the_same_distances_at_the_faces_as_inside() {
    // A tube along z spanning a grid periodic in z, its ends on the z faces:
    // the shape is the same at every z, so the links that cross a z face
    // must cut its wall where the same links one layer inside do. A ray
    // from the fluid node's image alone would meet the tube's end there.
    let (n, nz) = (20, 3);
    let spec = GridSpec::new(Dims::new(n, n, nz), 0.8, Boundaries::periodic());
    let c = [9.3, 9.6, 0.0];
    let tube = Shape::Tube { a: [c[0], c[1], -0.5], b: [c[0], c[1], nz as f64 - 0.5], inner: 6.3, outer: 9.0 };
    let g = Geometry::voxelise(&spec, &[Obstacle::fixed(tube).with_walls(Walls::Interpolated)], 0.0);
    let (mut across, mut worst) = (0, 0.0f64);
    for l in &g.links {
        let p = spec.dims.coords(l.cell as usize);
        if l.e[2] == 0 || (p[2] != 0 && p[2] != nz - 1) {
            continue;
        }
        let crosses = (p[2] == 0 && l.e[2] == 1) || (p[2] == nz - 1 && l.e[2] == -1);
        if !crosses {
            continue;
        }
        across += 1;
        let inside = spec.dims.idx(p[0], p[1], 1);
        let e = [l.e[0] as i32, l.e[1] as i32, l.e[2] as i32];
        let d = g.wall_delta(inside, e).expect("the same link one layer inside");
        worst = worst.max((d - l.delta).abs());
    }
    println!("{across} links across the z faces; worst distance difference {worst:.1e}");
    assert!(across > 50, "{across} links across the z faces");
    assert!(worst < 1e-9, "distance across a face differs from inside by {worst}");
}

#[test]
fn spin_invariance_is_recognised_only_about_the_symmetry_axis() {
    let cyl = Shape::Cylinder { a: [1.0, 2.0, 3.0], b: [1.0, 2.0, 9.0], radius: 2.0 };
    assert!(cyl.turns_into_itself([0.0, 0.0, -1.0], [1.0, 2.0, 40.0]));
    assert!(!cyl.turns_into_itself([0.0, 0.0, 1.0], [1.0, 2.5, 4.0]), "pivot off the axis");
    assert!(!cyl.turns_into_itself([0.0, 0.1, 1.0], [1.0, 2.0, 4.0]), "tilted axis");
    let ball = Shape::Sphere { center: [4.0, 4.0, 4.0], radius: 1.0 };
    assert!(ball.turns_into_itself([0.3, -0.2, 0.9], [4.0, 4.0, 4.0]));
    assert!(!ball.turns_into_itself([0.0, 0.0, 1.0], [4.0, 4.5, 4.0]));
    // The rim's distance from the axis: the radius about the own axis.
    assert!((cyl.reach_from_line([0.0, 0.0, 1.0], [1.0, 2.0, 0.0]) - 2.0).abs() < 1e-12);
    assert!((ball.reach_from_line([0.0, 1.0, 0.0], [4.0, 0.0, 5.0]) - 2.0).abs() < 1e-12);
    let boxed = Shape::Cuboid { min: [0.0; 3], max: [2.0; 3] };
    assert!((boxed.reach_from_line([0.0, 0.0, 1.0], [1.0, 1.0, 0.0]) - 2f64.sqrt()).abs() < 1e-12);
    assert!(!boxed.turns_into_itself([0.0, 0.0, 1.0], [1.0; 3]), "a box is not turned into itself by every angle");
}

#[test]
fn a_moving_interpolated_wall_updates_its_distances_every_step() {
    use crate::cpu::CpuBackend;
    use crate::lattice::D3Q19;
    use crate::solver::{RunParams, Simulation};
    // 0.01 cells per step: the voxels stay the same for many steps, the
    // distances must not.
    let spec = GridSpec::new(Dims::new(16, 12, 12), 0.8, Boundaries::closed());
    let ball = Obstacle::moving(Shape::Sphere { center: [7.3, 6.1, 5.9], radius: 3.1 }, [0.01, 0.0, 0.0])
        .with_walls(Walls::Interpolated);
    let mut s = Simulation::new(CpuBackend::<D3Q19, f64>::new(), spec, vec![ball], RunParams::default()).unwrap();
    let before = s.geometry().clone();
    s.run(2).unwrap();
    let after = s.geometry();
    assert_eq!(before.kind, after.kind, "no cell changed in two steps of 0.01");
    assert_ne!(before.links, after.links, "the distances must follow the wall");
}
