//! Scene files: the shipped scenes check, bad input names its key and
//! value, every problem is reported, and a pipeline holds only its stages.

use lbm_core::cpu::CpuBackend;
use lbm_core::lattice::D3Q19;
use lbm_scene::{Pipeline, Scene, Stage};
use std::path::Path;

const BASE: &str = r#"
steps = 6
[domain]
size = [16, 12, 12]
[fluid]
viscosity = 0.05
[boundaries]
x_min = { type = "inlet", velocity = [0.04, 0.0, 0.0] }
x_max = { type = "pressure_outlet" }
[[obstacles]]
shape = "sphere"
center = [7.0, 6.0, 6.0]
radius = 2.0
"#;

fn problems(text: &str) -> Vec<String> {
    match Scene::from_toml(text) {
        Ok(_) => vec![],
        Err(e) => e.problems.iter().map(|p| p.to_string()).collect(),
    }
}

fn expect_one(extra: &str, key: &str, value: &str) {
    let p = problems(&format!("{BASE}{extra}"));
    println!("{extra:?} -> {p:?}");
    assert_eq!(p.len(), 1, "{p:?}");
    assert!(p[0].contains(key), "message does not name {key}: {}", p[0]);
    assert!(p[0].contains(value), "message does not give {value}: {}", p[0]);
}

#[test]
fn shipped_scenes_check() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let s = Scene::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            println!("{}: {} ({} stages)", p.display(), s.tau_note, s.stages().len());
            n += 1;
        }
    }
    assert!(n >= 6, "expected the three figures with and without patches, found {n}");
}

#[test]
fn viscosity_and_reynolds_give_tau() {
    let s = Scene::from_toml(BASE).unwrap();
    assert!((s.tau - 0.65).abs() < 1e-12);
    let re = BASE.replace("viscosity = 0.05", "reynolds = 10.0\nlength = 4.0\nvelocity = 0.05");
    let s = Scene::from_toml(&re).unwrap();
    // nu = 0.05 * 4 / 10 = 0.02, tau = 0.56.
    assert!((s.tau - 0.56).abs() < 1e-12, "{}", s.tau_note);
}

#[test]
fn malformed_toml_and_unknown_keys_are_named() {
    let p = problems("steps = = 3");
    assert_eq!(p.len(), 1);
    assert!(p[0].contains("line 1"), "{}", p[0]);
    let p = problems(&format!("{BASE}\n[fluid2]\nx = 1\n"));
    println!("{p:?}");
    assert!(p[0].contains("fluid2"), "{}", p[0]);
    let p = problems(&BASE.replace("radius = 2.0", "radius = 2.0\nradius_typo = 3"));
    println!("{p:?}");
    assert!(p[0].contains("radius_typo"), "{}", p[0]);
}

#[test]
fn bad_values_name_key_and_value() {
    let low = BASE.replace("viscosity = 0.05", "viscosity = -0.01");
    let p = problems(&low);
    assert_eq!(p.len(), 1, "{p:?}");
    assert!(p[0].contains("fluid.viscosity") && p[0].contains("-0.01") && p[0].contains("tau"), "{}", p[0]);
    expect_one("[[patches]]\ndims = [9, 9, 9]\nratio = 1\norigin = [4.0, 4.0, 4.0]\n", "patches[0].ratio", "1");
    expect_one("[[patches]]\ndims = [9, 9, 9]\norigin = [12.0, 4.0, 4.0]\n", "patches[0]", "[12.0, 4.0, 4.0]");
    expect_one(
        "[[patches]]\ndims = [9, 9, 9]\norigin = [4.0, 4.0, 4.0]\nstart = 5\nstop = 3\n",
        "patches[0].stop",
        "3",
    );
    expect_one(
        "[[patches]]\ndims = [9, 9, 9]\norigin = [3.0, 3.0, 3.0]\n[[patches]]\ndims = [9, 9, 9]\norigin = [4.0, 4.0, 4.0]\n",
        "patches",
        "2 patches",
    );
    expect_one("[[obstacles]]\nshape = \"box\"\nmin = [1.0, 1.0, 1.0]\nmax = [30.0, 2.0, 2.0]\n", "obstacles[1]", "30");
}

#[test]
fn check_reports_every_problem() {
    let text = BASE.replace("viscosity = 0.05", "viscosity = 0.0")
        + "[[patches]]\ndims = [9, 9, 9]\nratio = 1\norigin = [4.0, 4.0, 4.0]\n"
        + "[[obstacles]]\nshape = \"sphere\"\ncenter = [40.0, 6.0, 6.0]\nradius = 1.0\n";
    let p = problems(&text);
    for m in &p {
        println!("{m}");
    }
    assert_eq!(p.len(), 3, "tau, ratio and obstacle: {p:?}");
}

#[test]
fn unwritable_output_folder_is_named() {
    let mut s = Scene::from_toml(BASE).unwrap();
    s.out_dir = "/proc/lbm-cannot-write-here".into();
    let e = s.prepare_output().unwrap_err();
    println!("{e}");
    assert!(e.problems[0].key == "output.dir" && e.problems[0].value.contains("/proc/lbm-cannot-write-here"));
}

#[test]
fn pipeline_holds_only_the_stages_it_needs() {
    let s = Scene::from_toml(BASE).unwrap();
    assert_eq!(s.stages(), vec![Stage::Lbm]);
    let p = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), s).unwrap();
    assert!(!p.has_smoke(), "no smoke source, yet a density field");
    let b = p.bytes();
    println!("{b:?}");
    assert_eq!(b.len(), 1, "only the coarse populations: {b:?}");
    assert!(!p.stages().contains(&Stage::MovingObstacles));

    let full = format!(
        "{}{}",
        BASE.replace("radius = 2.0", "radius = 2.0\nvelocity = [0.01, 0.0, 0.0]"),
        "[smoke]\nsources = [{ shape = \"box\", min = [0.0, 4.0, 4.0], max = [1.0, 8.0, 8.0] }]\n\
         [vorticity]\nstrength = 0.05\n\
         [[patches]]\ndims = [11, 11, 11]\nfollow = 0\n"
    );
    let s = Scene::from_toml(&full).unwrap();
    let st = s.stages();
    println!("{st:?}");
    for want in [Stage::Patches, Stage::MovingObstacles, Stage::Smoke, Stage::Vorticity] {
        assert!(st.contains(&want), "{want:?} missing");
    }
    let p = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), s).unwrap();
    assert!(p.has_smoke());
}

#[test]
fn a_small_run_writes_its_outputs_atomically() {
    let dir = std::env::temp_dir().join(format!("lbm-scene-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let text = format!(
        "{BASE}[smoke]\nsources = [{{ shape = \"box\", min = [0.0, 4.0, 4.0], max = [1.0, 8.0, 8.0] }}]\n\
         [[patches]]\ndims = [11, 11, 11]\norigin = [4.0, 3.5, 3.5]\n\
         [output]\npng = {{ every = 3, width = 64, height = 64 }}\nforces = {{ every = 2 }}\nvtk = {{ every = 3 }}\n\
         probes = {{ every = 2, points = [[10.0, 6.0, 6.0]] }}\n"
    );
    let mut s = Scene::from_toml(&text).unwrap();
    s.out_dir = dir.clone();
    s.prepare_output().unwrap();
    let mut p = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), s).unwrap();
    for _ in 0..6 {
        p.step().unwrap();
    }
    let sum = p.finish(false).unwrap();
    println!("{}", sum.to_json());
    let mut names: Vec<String> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    println!("{names:?}");
    for want in ["frame_000003.png", "frame_000006.png", "forces.csv", "probes.csv", "coarse_000006.vti", "coarse.pvd"]
    {
        assert!(names.iter().any(|n| n == want), "{want} missing");
    }
    assert!(!names.iter().any(|n| n.ends_with(".tmp")), "temporary file left");
    // The fine grid has its own .vti at its place and spacing, and grids.pvd
    // lists it beside the coarse grid as part 1 of each time step.
    let fine = std::fs::read_to_string(dir.join("patch0_000006.vti")).expect("patch0_000006.vti");
    assert!(fine.contains("Origin=\"4 3.5 3.5\"") && fine.contains("Spacing=\"0.5 0.5 0.5\""), "{}", &fine[..300]);
    let vel = fine.split("Name=\"velocity\"").nth(1).and_then(|t| t.split("</DataArray>").next()).unwrap();
    assert_eq!(vel.split_whitespace().count() - 2, 3 * 11 * 11 * 11, "one velocity per fine node");
    let pvd = std::fs::read_to_string(dir.join("grids.pvd")).unwrap();
    assert!(
        pvd.contains("part=\"1\" file=\"patch0_000006.vti\"") && pvd.contains("part=\"0\" file=\"coarse_000003.vti\"")
    );
    let forces = std::fs::read_to_string(dir.join("forces.csv")).unwrap();
    assert_eq!(forces.lines().count(), 1 + 3, "header + steps 2, 4, 6: {forces}");
    assert!(forces.contains("patch 0"), "the sphere lies in the patch: force from the fine grid");
    assert!(sum.stages.contains(&"smoke") && sum.steps == 6 && sum.mlups > 0.0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn waypoints_move_an_obstacle_and_bad_paths_are_named() {
    let path = "[[obstacles]]\nshape = \"sphere\"\ncenter = [12.0, 6.0, 6.0]\nradius = 1.5\n";
    let ok = format!("{BASE}{path}waypoints = [[0, 12.0, 6.0, 6.0], [40, 10.0, 6.0, 6.0], [80, 10.0, 7.0, 6.0]]\n");
    let s = Scene::from_toml(&ok).unwrap();
    let o = &s.obstacles[1];
    assert_eq!(o.shape_at(20.0).center(), [11.0, 6.0, 6.0]);
    assert_eq!(o.velocity_at(50.0), [0.0, 0.025, 0.0]);
    assert!(s.stages().contains(&Stage::MovingObstacles));
    let both = format!("{BASE}{path}velocity = [0.01, 0, 0]\nwaypoints = [[0, 12.0, 6.0, 6.0]]\n");
    let p = problems(&both);
    assert!(p.len() == 1 && p[0].contains("obstacles[1].waypoints"), "{p:?}");
    let back = format!("{BASE}{path}waypoints = [[10, 12.0, 6.0, 6.0], [5, 11.0, 6.0, 6.0]]\n");
    let p = problems(&back);
    assert!(p.len() == 1 && p[0].contains("obstacles[1]") && p[0].contains("increase"), "{p:?}");
    let fast = format!("{BASE}{path}waypoints = [[0, 12.0, 6.0, 6.0], [2, 10.0, 6.0, 6.0]]\n");
    let p = problems(&fast);
    assert!(p.len() == 1 && p[0].contains("obstacles[1]") && p[0].contains("Mach"), "{p:?}");
}
