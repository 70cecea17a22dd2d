//! Scene keys for shapes: cylinders (finite or spanning the domain),
//! capsules, turned boxes, and meshes read from STL and OBJ files, with the
//! errors a user meets (open mesh, wrong keys, a mesh as a smoke source).

use std::path::{Path, PathBuf};

use lbm_core::geometry::{Rotation, Shape, TriMesh};
use lbm_scene::Scene;

const HEAD: &str = r#"
steps = 4
[domain]
size = [32, 24, 20]
[fluid]
viscosity = 0.05
"#;

fn scene(obstacles: &str) -> Result<Scene, Vec<String>> {
    Scene::from_toml(&format!("{HEAD}{obstacles}")).map_err(|e| e.problems.iter().map(|p| p.to_string()).collect())
}

/// A fresh folder under the target directory for this test's files.
fn folder(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    (0..3).all(|k| (a[k] - b[k]).abs() <= tol)
}

#[test]
fn cylinders_capsules_and_turned_boxes_from_keys() {
    let s = scene(
        r#"
[[obstacles]]
shape = "cylinder"
from = [4.0, 6.0, 5.0]
to = [12.0, 6.0, 9.0]
radius = 2.5
[[obstacles]]
shape = "cylinder"
axis = "z"
center = [20.0, 12.0, 0.0]
radius = 3.0
[[obstacles]]
shape = "capsule"
from = [24.0, 4.0, 6.0]
to = [28.0, 8.0, 6.0]
radius = 1.5
[[obstacles]]
shape = "box"
min = [4.0, 14.0, 8.0]
max = [10.0, 18.0, 12.0]
rotation = [0.0, 0.0, 30.0]
"#,
    )
    .unwrap();
    let o: Vec<&Shape> = s.obstacles.iter().map(|o| &o.shape).collect();
    assert_eq!(*o[0], Shape::Cylinder { a: [4.0, 6.0, 5.0], b: [12.0, 6.0, 9.0], radius: 2.5 });
    // Spanning z: the ends are on the faces, half a cell past the end nodes.
    assert_eq!(*o[1], Shape::Cylinder { a: [20.0, 12.0, -0.5], b: [20.0, 12.0, 19.5], radius: 3.0 });
    assert_eq!(*o[2], Shape::Capsule { a: [24.0, 4.0, 6.0], b: [28.0, 8.0, 6.0], radius: 1.5 });
    let Shape::OrientedBox { center, half, rotation } = o[3] else { panic!("{:?}", o[3]) };
    assert_eq!((*center, *half), ([7.0, 16.0, 10.0], [3.0, 2.0, 2.0]));
    let x = rotation.apply([1.0, 0.0, 0.0]);
    let c30 = 30f64.to_radians().cos();
    assert!(close(x, [c30, 0.5, 0.0], 1e-12), "30 degrees about z turns x to {x:?}");
    // The spanning cylinder is solid through every z layer.
    let spec = lbm_core::grid::GridSpec::new(
        lbm_core::grid::Dims::new(32, 24, 20),
        s.tau,
        lbm_core::grid::Boundaries::closed(),
    );
    let g = lbm_core::geometry::Geometry::voxelise(&spec, &s.obstacles[1..2], 0.0);
    for z in 0..20 {
        assert_eq!(g.solid_id[spec.dims.idx(20, 12, z)], 1, "layer {z}");
    }
}

#[test]
fn wrong_shape_keys_are_named() {
    let one = |text: &str, key: &str, what: &str| {
        let p = scene(text).unwrap_err();
        println!("{p:?}");
        assert!(p.len() == 1 && p[0].contains(key) && p[0].contains(what), "{key}: {p:?}");
    };
    one(
        "[[obstacles]]\nshape = \"box\"\nmin = [1.0, 1.0, 1.0]\nmax = [3.0, 3.0, 3.0]\nradius = 2.0\n",
        "obstacles[0].radius",
        "box",
    );
    one(
        "[[obstacles]]\nshape = \"cylinder\"\naxis = \"w\"\ncenter = [5.0, 5.0, 5.0]\nradius = 2.0\n",
        "obstacles[0].axis",
        "\"x\"",
    );
    one(
        "[[obstacles]]\nshape = \"cylinder\"\naxis = \"x\"\nfrom = [1.0, 5.0, 5.0]\ncenter = [5.0, 5.0, 5.0]\nradius = 2.0\n",
        "obstacles[0].axis",
        "not both",
    );
    one("[[obstacles]]\nshape = \"capsule\"\nfrom = [4.0, 5.0, 5.0]\nradius = 2.0\n", "obstacles[0].to", "missing");
    one(
        "[[obstacles]]\nshape = \"cylinder\"\nfrom = [4.0, 5.0, 5.0]\nto = [4.0, 5.0, 5.0]\nradius = 1.0\n",
        "obstacles[0].to",
        "distinct",
    );
    one("[[obstacles]]\nshape = \"mesh\"\nfile = \"no-such-file.stl\"\n", "obstacles[0].file", "cannot open");
    one("[[obstacles]]\nshape = \"mesh\"\nfile = \"shape.ply\"\n", "obstacles[0].file", ".stl or .obj");
    one(
        "[[obstacles]]\nshape = \"box\"\nmin = [1.0, 1.0, 1.0]\nmax = [3.0, 3.0, 3.0]\n\
         [smoke]\nsources = [{ shape = \"mesh\", file = \"a.stl\" }]\n",
        "smoke.sources[0].shape",
        "obstacle",
    );
}

/// Writes an ASCII STL of `mesh`'s triangles.
fn write_ascii_stl(path: &Path, mesh: &TriMesh) {
    let mut s = String::from("solid test\n");
    for t in 0..mesh.triangles().len() {
        s.push_str("facet normal 0 0 0\nouter loop\n");
        for v in mesh.corners(t) {
            s.push_str(&format!("vertex {} {} {}\n", v[0], v[1], v[2]));
        }
        s.push_str("endloop\nendfacet\n");
    }
    s.push_str("endsolid test\n");
    std::fs::write(path, s).unwrap();
}

/// Writes an OBJ of `mesh`, one face per triangle.
fn write_obj(path: &Path, mesh: &TriMesh) {
    let mut s = String::from("o body\n");
    for v in mesh.vertices() {
        s.push_str(&format!("v {} {} {}\n", v[0], v[1], v[2]));
    }
    for t in mesh.triangles() {
        s.push_str(&format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1));
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn meshes_load_from_stl_and_obj_scaled_turned_and_placed() {
    let dir = folder("shape_keys_meshes");
    // A unit-radius sphere at the origin, in file units.
    let unit = TriMesh::icosphere([0.0; 3], 1.0, 2).unwrap();
    lbm_scene::mesh::write_stl(&dir.join("ball.stl"), &unit).unwrap();
    write_ascii_stl(&dir.join("ball_ascii.stl"), &unit);
    write_obj(&dir.join("ball.obj"), &unit);
    // A 2 x 1 x 1 box, to see the scale and the rotation.
    lbm_scene::mesh::write_stl(&dir.join("brick.stl"), &TriMesh::cuboid([0.0; 3], [2.0, 1.0, 1.0]).unwrap()).unwrap();
    for file in ["ball.stl", "ball_ascii.stl", "ball.obj"] {
        let text = format!(
            "{HEAD}[[obstacles]]\nshape = \"mesh\"\nfile = \"{file}\"\nscale = 4.0\ncenter = [12.0, 10.0, 9.0]\n"
        );
        std::fs::write(dir.join("scene.toml"), text).unwrap();
        let s = Scene::load(&dir.join("scene.toml")).unwrap_or_else(|e| panic!("{file}: {e}"));
        let Shape::Mesh(m) = &s.obstacles[0].shape else { panic!("{file}: not a mesh") };
        let (lo, hi) = m.bounds();
        println!("{file}: {} triangles, bounds {lo:?} to {hi:?}", m.triangles().len());
        assert_eq!(m.triangles().len(), 320, "{file}");
        // f32 in the file: coordinates to ~1e-7 of 4 cells.
        assert!(close(lo, [8.0, 6.0, 5.0], 1e-5) && close(hi, [16.0, 14.0, 13.0], 1e-5), "{file}: {lo:?} {hi:?}");
        assert!(m.contains([12.0, 10.0, 9.0]) && !m.contains([15.9, 13.9, 12.9]), "{file}");
    }
    let text = format!(
        "{HEAD}[[obstacles]]\nshape = \"mesh\"\nfile = \"brick.stl\"\nscale = [3.0, 2.0, 2.0]\n\
         rotation = [0.0, 0.0, 90.0]\ncenter = [10.0, 10.0, 10.0]\n"
    );
    std::fs::write(dir.join("brick.toml"), text).unwrap();
    let s = Scene::load(&dir.join("brick.toml")).unwrap();
    // 6 x 2 x 2 after scaling, turned 90 degrees about z: 2 x 6 x 2 about the centre.
    let (lo, hi) = s.obstacles[0].shape.bounds();
    assert!(close(lo, [9.0, 7.0, 9.0], 1e-9) && close(hi, [11.0, 13.0, 11.0], 1e-9), "{lo:?} {hi:?}");
    // The same brick as a turned analytic box has the same solid cells.
    let r = Rotation::from_degrees_xyz([0.0, 0.0, 90.0]);
    let analytic = Shape::Cuboid { min: [7.0, 9.0, 9.0], max: [13.0, 11.0, 11.0] }.rotated(&r, [10.0; 3]);
    let spec = lbm_core::grid::GridSpec {
        origin: [0.01, 0.02, 0.03],
        ..lbm_core::grid::GridSpec::new(
            lbm_core::grid::Dims::new(24, 24, 24),
            0.8,
            lbm_core::grid::Boundaries::closed(),
        )
    };
    let fixed =
        |sh: Shape| lbm_core::geometry::Geometry::voxelise(&spec, &[lbm_core::geometry::Obstacle::fixed(sh)], 0.0);
    assert_eq!(fixed(s.obstacles[0].shape.clone()).kind, fixed(analytic).kind);
}

#[test]
fn an_open_mesh_file_is_refused_naming_the_edge() {
    let dir = folder("shape_keys_open_mesh");
    let m = TriMesh::cuboid([0.0; 3], [4.0; 3]).unwrap();
    // Every triangle but the last, as an ASCII STL.
    let tris: Vec<[[f64; 3]; 3]> = (0..m.triangles().len() - 1).map(|t| m.corners(t)).collect();
    let mut s = String::from("solid open\n");
    for t in &tris {
        s.push_str("facet normal 0 0 0\nouter loop\n");
        for v in t {
            s.push_str(&format!("vertex {} {} {}\n", v[0], v[1], v[2]));
        }
        s.push_str("endloop\nendfacet\n");
    }
    s.push_str("endsolid open\n");
    std::fs::write(dir.join("open.stl"), s).unwrap();
    std::fs::write(
        dir.join("scene.toml"),
        format!("{HEAD}[[obstacles]]\nshape = \"mesh\"\nfile = \"open.stl\"\ncenter = [10.0, 10.0, 10.0]\n"),
    )
    .unwrap();
    let e = Scene::load(&dir.join("scene.toml")).unwrap_err();
    let p: Vec<String> = e.problems.iter().map(|p| p.to_string()).collect();
    println!("{p:?}");
    assert!(p.len() == 1 && p[0].contains("obstacles[0].file") && p[0].contains("open.stl"), "{p:?}");
    assert!(p[0].contains("edge from vertex") && p[0].contains("watertight"), "{p:?}");
}

#[test]
fn the_shipped_wing_is_what_its_generator_makes() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let file = root.join("scenes/meshes/naca0015.stl");
    let shipped = lbm_scene::mesh::load(&file).unwrap();
    let made = lbm_scene::mesh::naca0015_wing();
    let bytes = std::fs::metadata(&file).unwrap().len();
    println!("{}: {} triangles, {bytes} bytes", file.display(), shipped.triangles().len());
    assert!(bytes < 200_000, "the issue's size bound");
    assert_eq!(shipped.triangles().len(), made.triangles().len(), "rerun the make_meshes example");
    // Same corners triangle by triangle, to the f32 the file stores.
    for t in 0..made.triangles().len() {
        let (a, b) = (shipped.corners(t), made.corners(t));
        assert!((0..3).all(|k| close(a[k], b[k], 1e-7)), "triangle {t}: {a:?} vs {b:?}; rerun the make_meshes example");
    }
    // A NACA 0015 section: 15 % thick at 30 % chord, closed, volume = span x area.
    let (lo, hi) = made.bounds();
    assert!(close(lo, [-0.5, -0.075, -0.5], 2e-4) && close(hi, [0.5, 0.075, 0.5], 2e-4), "{lo:?} {hi:?}");
    // Section area of NACA 00t, c = 1: 10 t times the integral over [0, 1] of
    // the thickness polynomial. The 128-gon inscribed in it is a little
    // smaller (4e-4 of it, measured; the chords cut the curved surface most
    // near the nose): 1e-3 allows for that, not for a wrong section.
    let integral = 0.2969 * 2.0 / 3.0 - 0.1260 / 2.0 - 0.3516 / 3.0 + 0.2843 / 4.0 - 0.1036 / 5.0;
    let area = 10.0 * 0.15 * integral;
    let v = made.volume();
    println!("volume {v:.6} against the section's area {area:.6}: {:.2e} relative", (v - area).abs() / area);
    assert!(v < area && area - v < 1e-3 * area, "volume {v} vs {area}");
}

#[test]
fn walls_and_inlet_profile_keys() {
    use lbm_core::geometry::Walls;
    use lbm_core::grid::{Face, FaceBc, InletProfile};
    let s = scene(
        r#"
[boundaries]
x_min = { type = "inlet", velocity = [0.04, 0.0, 0.0], profile = "parabolic" }
x_max = { type = "pressure_outlet" }
z_min = { type = "periodic" }
z_max = { type = "periodic" }
[[obstacles]]
shape = "cylinder"
axis = "z"
center = [10.0, 11.7, 0.0]
radius = 3.2
walls = "interpolated"
[[obstacles]]
shape = "sphere"
center = [24.0, 12.0, 10.0]
radius = 2.0
"#,
    )
    .unwrap();
    assert_eq!(s.obstacles[0].walls, Walls::Interpolated);
    assert_eq!(s.obstacles[1].walls, Walls::Staircase);
    // Walls on y only: the channel profile across y, uniform along the periodic z.
    let FaceBc::Inlet { velocity, profile } = s.coarse.boundaries.get(Face::XMin) else { panic!("not an inlet") };
    assert_eq!(velocity, [0.04, 0.0, 0.0]);
    assert_eq!(profile, InletProfile::Parabolic { lo: [0.0, -0.5, 0.0], hi: [0.0, 23.5, 0.0] });
    assert_eq!(profile.factor([0.0, 11.5, 3.0]), 1.0);
    assert_eq!(profile.factor([0.0, -0.5, 3.0]), 0.0);
    // The interpolated cylinder has its links on the coarse grid.
    let g = lbm_core::geometry::Geometry::voxelise(&s.coarse, &s.obstacles, 0.0);
    assert!(!g.links.is_empty() && g.links.iter().all(|l| (0.0..=1.0).contains(&l.delta)));
    for (text, key, what) in [
        (
            "[[obstacles]]\nshape = \"sphere\"\ncenter = [9.0, 9.0, 9.0]\nradius = 2.0\nwalls = \"smooth\"\n",
            "obstacles[0].walls",
            "interpolated",
        ),
        (
            "[boundaries]\nx_min = { type = \"inlet\", velocity = [0.04, 0.0, 0.0], profile = \"plug\" }\n",
            "boundaries.x_min",
            "parabolic",
        ),
        ("[boundaries]\nx_min = { type = \"wall\", profile = \"parabolic\" }\n", "boundaries.x_min", "profile"),
        (
            "[boundaries]\nx_min = { type = \"inlet\", velocity = [0.04, 0.0, 0.0], profile = \"parabolic\" }\n\
             y_min = { type = \"periodic\" }\ny_max = { type = \"periodic\" }\nz_min = { type = \"periodic\" }\nz_max = { type = \"periodic\" }\n",
            "boundaries.x_min.profile",
            "no other axis",
        ),
    ] {
        let p = scene(text).unwrap_err();
        println!("{p:?}");
        assert!(p.len() == 1 && p[0].contains(key) && p[0].contains(what), "{key}: {p:?}");
    }
}

#[test]
fn tubes_and_spinning_obstacles_from_keys() {
    let s = scene(
        r#"
[[obstacles]]
shape = "tube"
axis = "z"
center = [16.0, 12.0, 0.0]
radius = 11.0
inner_radius = 9.0
[[obstacles]]
shape = "cylinder"
axis = "z"
center = [16.0, 12.0, 0.0]
radius = 4.0
walls = "interpolated"
angular_velocity = [0.0, 0.0, 0.005]
[[obstacles]]
shape = "box"
min = [2.0, 2.0, 2.0]
max = [4.0, 5.0, 4.0]
angular_velocity = [0.01, 0.0, 0.0]
pivot = [3.0, 3.0, 3.0]
waypoints = [[0.0, 3.0, 3.5, 3.0], [10.0, 4.0, 3.5, 3.0]]
"#,
    )
    .unwrap();
    let o = &s.obstacles;
    assert_eq!(o[0].shape, Shape::Tube { a: [16.0, 12.0, -0.5], b: [16.0, 12.0, 19.5], inner: 9.0, outer: 11.0 });
    // The pivot defaults to the shape's centre; a cylinder spun about its
    // axis keeps its cells.
    let spin = o[1].spin.expect("a spin");
    assert_eq!((spin.omega, spin.pivot), ([0.0, 0.0, 0.005], [16.0, 12.0, 9.5]));
    assert!(!o[1].is_moving() && !o[1].turns_shape());
    // The box turns, and its pivot moves with it to where its path starts
    // (the box's centre [3, 3.5, 3] is the path's first point: no move).
    assert!(o[2].turns_shape() && o[2].is_moving());
    assert_eq!(o[2].spin.unwrap().pivot, [3.0, 3.0, 3.0]);
    let g = lbm_core::geometry::Geometry::voxelise(
        &lbm_core::grid::GridSpec::new(
            lbm_core::grid::Dims::new(32, 24, 20),
            s.tau,
            lbm_core::grid::Boundaries::closed(),
        ),
        &o[..2],
        0.0,
    );
    // Fluid in the tube's hole and outside it, solid in its wall.
    let spec_dims = lbm_core::grid::Dims::new(32, 24, 20);
    let id = |x: usize, y: usize| g.solid_id[spec_dims.idx(x, y, 7)];
    assert_eq!((id(16 + 10, 12), id(16 + 6, 12), id(16, 12), id(1, 1)), (1, 0, 2, 0));
}

#[test]
fn wrong_tube_and_spin_keys_are_named() {
    let one = |text: &str, key: &str, what: &str| {
        let p = scene(text).unwrap_err();
        println!("{p:?}");
        assert!(p.len() == 1 && p[0].contains(key) && p[0].contains(what), "{key}: {p:?}");
    };
    let tube = "[[obstacles]]\nshape = \"tube\"\nfrom = [8.0, 8.0, 2.0]\nto = [8.0, 8.0, 12.0]\nradius = 4.0\n";
    one(tube, "obstacles[0].inner_radius", "missing");
    one(&format!("{tube}inner_radius = 4.0\n"), "obstacles[0].inner_radius", "below radius");
    one(
        "[[obstacles]]\nshape = \"sphere\"\ncenter = [8.0, 8.0, 8.0]\nradius = 2.0\ninner_radius = 1.0\n",
        "obstacles[0].inner_radius",
        "does not apply",
    );
    let ball = "[[obstacles]]\nshape = \"sphere\"\ncenter = [8.0, 8.0, 8.0]\nradius = 2.0\n";
    one(&format!("{ball}pivot = [8.0, 8.0, 8.0]\n"), "obstacles[0].pivot", "angular_velocity");
    // A rim 2 cells from the axis at 0.5 rad per step moves at 1.0: past c_s.
    one(&format!("{ball}angular_velocity = [0.0, 0.0, 0.5]\n"), "obstacles[0].angular_velocity", "speed of sound");
    one(&format!("{ball}angular_velocity = [0.0, 0.0, 0.05]\npivot = [8.0, 2.0, 8.0]\n"), "obstacles[0]", "outside");
}

#[test]
fn waypoints_with_turns_turn_the_body_and_bad_turns_are_named() {
    use lbm_core::geometry::{Geometry, Obstacle, Waypoint};
    use lbm_core::grid::{Boundaries, Dims, GridSpec};
    // A flap (a box 8 x 2 x 6) hinged at its left end, turned by its
    // waypoints to 0.5 rad about z by step 50 and back to 0.2 by step 80;
    // its centre stays where it starts.
    let s = scene(
        r#"
[[obstacles]]
shape = "box"
min = [10.0, 11.0, 7.0]
max = [18.0, 13.0, 13.0]
pivot = [10.0, 12.0, 10.0]
waypoints = [[0, 14.0, 12.0, 10.0, 0, 0, 0], [50, 14.0, 12.0, 10.0, 0, 0, 0.5], [80, 14.0, 12.0, 10.0, 0, 0, 0.2]]
"#,
    )
    .unwrap();
    let o = &s.obstacles[0];
    assert!(o.path_turns() && o.turns_shape() && o.is_moving() && o.spins());
    assert_eq!(o.pivot(), [10.0, 12.0, 10.0]);
    let z = [0.0, 0.0, 1.0];
    assert_eq!(o.angular_velocity_at(20.0), [0.0, 0.0, 0.01]);
    assert!((o.angular_velocity_at(60.0)[2] + 0.01).abs() < 1e-15);
    assert_eq!(o.angular_velocity_at(80.0), [0.0; 3], "at rest from the last waypoint on");
    // One axis: the turns are the orientation (0.3 rad at t = 30, 0.4 at 60).
    for (t, angle) in [(0.0, 0.0), (30.0, 0.3), (50.0, 0.5), (60.0, 0.4), (100.0, 0.2)] {
        let want = Rotation::about_axis(z, angle);
        let got = o.rotation_at(t);
        let err = (0..3).flat_map(|i| (0..3).map(move |j| (i, j))).map(|(i, j)| (got.m[i][j] - want.m[i][j]).abs());
        let err = err.fold(0.0, f64::max);
        assert!(err < 1e-14, "t = {t}: rotation off by {err}");
    }
    // The rim moves at |omega| times the reach from the hinge: sqrt(8^2 + 1^2) * 0.01.
    assert!((o.rim_speed() - 0.01 * 65f64.sqrt()).abs() < 1e-12, "rim {}", o.rim_speed());

    // A path turning about z at 0.01 rad/step with the body in place is the
    // spin of 0.01 rad/step: the same cells, wall distances and wall
    // velocities at every time inside the segment.
    let spec = GridSpec::new(Dims::new(32, 24, 20), s.tau, Boundaries::closed());
    let flap = Shape::Cuboid { min: [10.0, 11.0, 7.0], max: [18.0, 13.0, 13.0] };
    let hinge = [10.0, 12.0, 10.0];
    let path = Obstacle::along(
        flap.clone(),
        vec![Waypoint::at(0.0, [0.0; 3]), Waypoint::at(100.0, [0.0; 3]).turned([0.0, 0.0, 1.0])],
    )
    .with_spin([0.0; 3], hinge)
    .with_walls(lbm_core::geometry::Walls::Interpolated);
    let spin =
        Obstacle::fixed(flap).with_spin([0.0, 0.0, 0.01], hinge).with_walls(lbm_core::geometry::Walls::Interpolated);
    for t in [0.0, 17.5, 43.0, 99.0] {
        let (a, b) = (
            Geometry::voxelise(&spec, std::slice::from_ref(&path), t),
            Geometry::voxelise(&spec, std::slice::from_ref(&spin), t),
        );
        assert!(a == b, "t = {t}: the turning path and the spin give different geometries");
    }

    // Refusals: a turn of the wrong length, turns with an angular velocity,
    // a rim past the speed of sound, and a flap that sweeps out of the domain.
    let bad = |extra: &str, key: &str, what: &str| {
        let e = scene(extra).expect_err("refused");
        println!("{e:?}");
        assert!(e.len() == 1 && e[0].contains(key) && e[0].contains(what), "{e:?}");
    };
    let flap = "[[obstacles]]\nshape = \"box\"\nmin = [10.0, 11.0, 7.0]\nmax = [18.0, 13.0, 13.0]\npivot = [10.0, 12.0, 10.0]\n";
    bad(&format!("{flap}waypoints = [[0, 14.0, 12.0, 10.0, 0, 0]]\n"), "obstacles[0].waypoints[0]", "rx, ry, rz");
    bad(
        &format!(
            "{flap}angular_velocity = [0, 0, 0.01]\nwaypoints = [[0, 14.0, 12.0, 10.0], [10, 14.0, 12.0, 10.0, 0, 0, 1]]\n"
        ),
        "obstacles[0].angular_velocity",
        "not both",
    );
    bad(
        &format!("{flap}waypoints = [[0, 14.0, 12.0, 10.0], [1, 14.0, 12.0, 10.0, 0, 0, 1]]\n"),
        "obstacles[0].waypoints",
        "speed of sound",
    );
    // A flap 16 long hinged at x = 4, y = 12: turned about z by 1.6 rad its
    // tip reaches y = 12 + 16 > 23.5 (past the wall) on the way; by 0.4 rad
    // it stays inside (tip at y = 19.2).
    let long =
        "[[obstacles]]\nshape = \"box\"\nmin = [4.0, 11.0, 7.0]\nmax = [20.0, 13.0, 13.0]\npivot = [4.0, 12.0, 10.0]\n";
    bad(
        &format!("{long}waypoints = [[0, 12.0, 12.0, 10.0], [400, 12.0, 12.0, 10.0, 0, 0, 1.6]]\n"),
        "obstacles[0].waypoints[1]",
        "turning on its way there",
    );
    assert!(scene(&format!("{long}waypoints = [[0, 12.0, 12.0, 10.0], [400, 12.0, 12.0, 10.0, 0, 0, 0.4]]\n")).is_ok());
}
