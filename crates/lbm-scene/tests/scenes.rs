//! Scene files: the shipped scenes check, bad input names its key and
//! value, every problem is reported, and a pipeline holds only its stages.

use lbm_core::cpu::CpuBackend;
use lbm_core::geometry::Shape;
use lbm_core::grid::Dims;
use lbm_core::lattice::D3Q19;
use lbm_core::refine::{Coupling, PatchId};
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
    assert!(
        n >= 10,
        "expected the three figures with and without patches, their two-way variants and fig5_two_level, found {n}"
    );
}

/// A patch around the sphere of `BASE` (x 4..9, y and z 3.5..8.5, spacing 1/2).
const OUTER: &str = "[[patches]]\ndims = [11, 11, 11]\norigin = [4.0, 3.5, 3.5]\n";
/// A patch nested in `OUTER` (spacing 1/4, x 5..8, y and z 4.5..7.5).
const INNER: &str = "[[patches]]\nparent = 0\ndims = [13, 13, 13]\norigin = [5.0, 4.5, 4.5]\n";

fn load_shipped(name: &str) -> Scene {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes").join(name);
    Scene::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn coupling_filter_and_parent_parse() {
    // Default two-way, no filter, on the coarse grid.
    let s = Scene::from_toml(&format!("{BASE}{OUTER}")).unwrap();
    let q = &s.patches[0];
    assert_eq!((q.spec.coupling, q.spec.filter, q.parent), (Coupling::TwoWay, false, None));
    let s = Scene::from_toml(&format!("{BASE}{OUTER}coupling = \"one-way\"\n")).unwrap();
    assert_eq!(s.patches[0].spec.coupling, Coupling::OneWay);
    let s = Scene::from_toml(&format!("{BASE}{OUTER}coupling = \"two-way\"\nfilter = true\n")).unwrap();
    assert_eq!((s.patches[0].spec.coupling, s.patches[0].spec.filter), (Coupling::TwoWay, true));
    // A nested patch: its ratio is relative to its parent, and it may lie
    // inside its parent's box (overlap is checked among siblings only).
    let s = Scene::from_toml(&format!("{BASE}{OUTER}{INNER}coupling = \"one-way\"\n")).unwrap();
    assert_eq!(s.patches[1].parent, Some(0));
    assert_eq!(s.patches[1].spec.coupling, Coupling::OneWay);
    assert_eq!((s.depth(0), s.depth(1), s.total_ratio(1)), (1, 2, 4));
}

#[test]
fn bad_coupling_filter_and_parent_are_named() {
    expect_one(&format!("{OUTER}coupling = \"both\"\n"), "patches[0].coupling", "both");
    expect_one(&format!("{OUTER}coupling = \"one-way\"\nfilter = true\n"), "patches[0].filter", "true");
    // Parent 5 with two patches; a patch as its own parent; a later patch as parent.
    expect_one(&format!("{OUTER}{}", INNER.replace("parent = 0", "parent = 5")), "patches[1].parent", "5");
    let own = problems(&format!("{BASE}{OUTER}{}", INNER.replace("parent = 0", "parent = 1")));
    assert!(own.len() == 1 && own[0].contains("patches[1].parent = 1") && own[0].contains("own parent"), "{own:?}");
    let later = format!("{BASE}{}{OUTER}", INNER.replace("parent = 0", "parent = 1"));
    let p = problems(&later);
    assert!(p.len() == 1 && p[0].contains("patches[0].parent = 1") && p[0].contains("earlier"), "{p:?}");
    // A child that starts before its parent, or outlives it.
    expect_one(&format!("{OUTER}start = 5\n{INNER}start = 2\n"), "patches[1].start", "2");
    expect_one(&format!("{OUTER}stop = 5\n{INNER}"), "patches[1].stop", "never");
    expect_one(&format!("{OUTER}stop = 5\n{INNER}stop = 8\n"), "patches[1].stop", "8");
    // A child reaching into its parent's interface layer (x up to 9 > 8.5).
    expect_one(&format!("{OUTER}{}", INNER.replace("[13, 13, 13]", "[17, 13, 13]")), "patches[1]", "inside patches[0]");
    // A child off its parent's lattice: 1/(2n) = 1/4 parent cells = 1/8 coarse.
    expect_one(&format!("{OUTER}{}", INNER.replace("[5.0, 4.5, 4.5]", "[5.1, 4.5, 4.5]")), "patches[1]", "5.1");
    // Siblings overlap; parent and child do not count.
    let twins = format!("{OUTER}{INNER}{}", INNER.replace("[5.0, 4.5, 4.5]", "[5.5, 4.5, 4.5]"));
    expect_one(&twins, "patches", "inside patches[0]");
}

#[test]
fn a_nested_follow_snaps_onto_its_parents_lattice() {
    // The parent half a fine cell off its own lattice (allowed), the child
    // at ratio 3 following the sphere: its origin is the parent's origin
    // plus whole child cells (1/6 coarse cells).
    let moving = BASE.replace("radius = 2.0", "radius = 2.0\nvelocity = [0.01, 0.0, 0.0]");
    let text = format!(
        "{moving}[[patches]]\ndims = [13, 11, 11]\norigin = [3.25, 3.25, 3.25]\n\
         [[patches]]\nparent = 0\nratio = 3\ndims = [13, 13, 13]\nfollow = 0\noffset = [0.1, 0.05, 0.0]\n"
    );
    let s = Scene::from_toml(&text).unwrap_or_else(|e| panic!("{e}"));
    let (po, co) = (s.patches[0].spec.origin, s.patches[1].spec.origin);
    for a in 0..3 {
        let k = (co[a] - po[a]) * 6.0;
        assert!((k - k.round()).abs() < 1e-9, "axis {a}: {co:?} is not on the child lattice from {po:?}");
        // Centred on the obstacle (plus offset) within half a child cell.
        let centre = co[a] + 12.0 / 6.0 / 2.0;
        let want = [7.1, 6.05, 6.0][a];
        assert!((centre - want).abs() <= 1.0 / 12.0 + 1e-9, "axis {a}: centre {centre}, want {want}");
    }
    assert_eq!(s.total_ratio(1), 6);
}

#[test]
fn shipped_paper_scenes_are_one_way_and_their_variants_two_way() {
    for name in ["fig5.toml", "fig6.toml", "fig7.toml"] {
        let s = load_shipped(name);
        assert!(!s.patches.is_empty(), "{name}");
        assert!(s.patches.iter().all(|q| q.spec.coupling == Coupling::OneWay), "{name}: the paper's scheme is one-way");
        let v = load_shipped(&name.replace(".toml", "_two_way.toml"));
        assert_eq!(v.patches.len(), s.patches.len());
        for (a, b) in s.patches.iter().zip(&v.patches) {
            assert_eq!(b.spec.coupling, Coupling::TwoWay, "{name} two-way variant");
            assert_eq!((a.spec.origin, a.spec.dims, a.spec.ratio), (b.spec.origin, b.spec.dims, b.spec.ratio));
            assert_eq!((a.follow, a.schedule), (b.follow, b.schedule));
        }
        assert_eq!((s.coarse.clone(), s.steps, &s.obstacles), (v.coarse.clone(), v.steps, &v.obstacles), "{name}");
    }
    // Built into the driver as written.
    let p = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), load_shipped("fig5.toml")).unwrap();
    assert_eq!(p.simulation().patch_setup(PatchId(0)).coupling, Coupling::OneWay);
    let p = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), load_shipped("fig5_two_way.toml")).unwrap();
    assert_eq!(p.simulation().patch_setup(PatchId(0)).coupling, Coupling::TwoWay);
}

#[test]
fn fig5_two_level_builds_two_nested_patches() {
    let s = load_shipped("fig5_two_level.toml");
    assert_eq!(s.patches.len(), 2);
    let p = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), s).unwrap();
    let sim = p.simulation();
    assert_eq!(sim.patch_count(), 2);
    assert_eq!((sim.depth(PatchId(0)), sim.parent(PatchId(0))), (1, None));
    assert_eq!((sim.depth(PatchId(1)), sim.parent(PatchId(1))), (2, Some(PatchId(0))));
    assert_eq!(sim.total_ratio(PatchId(1)), 4);
    for i in 0..2 {
        assert_eq!(sim.patch_setup(PatchId(i)).coupling, Coupling::TwoWay);
    }
    // The sphere (centre 20, radius 4) lies inside the inner patch.
    let inner = sim.patch_setup(PatchId(1));
    assert!(inner.contains([15.5, 15.5, 15.5]) && inner.contains([24.5, 24.5, 24.5]), "{inner:?}");
}

#[test]
fn a_nested_run_reports_levels_coupling_and_memory() {
    let mut s = Scene::from_toml(&format!("{BASE}{OUTER}coupling = \"one-way\"\n{INNER}filter = true\n")).unwrap();
    s.out_dir = std::env::temp_dir().join(format!("lbm-scene-nested-{}", std::process::id()));
    let mut p = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), s).unwrap();
    for _ in 0..3 {
        p.step().unwrap();
    }
    // Coarse cells + 2 x outer + 4 x inner per coarse step.
    assert_eq!(p.cells_per_step(), (16 * 12 * 12 + 2 * 11 * 11 * 11 + 4 * 13 * 13 * 13) as u128);
    let sum = p.finish(false).unwrap();
    let j = sum.to_json();
    println!("{j:#}");
    let ps = j["patches"].as_array().expect("patches");
    assert_eq!(ps.len(), 2);
    assert_eq!((ps[0]["depth"].as_u64(), ps[0]["coupling"].as_str()), (Some(1), Some("one-way")));
    assert!(ps[0]["parent"].is_null());
    assert_eq!((ps[1]["depth"].as_u64(), ps[1]["parent"].as_u64()), (Some(2), Some(0)));
    assert_eq!((ps[1]["coupling"].as_str(), ps[1]["filter"].as_bool()), (Some("two-way"), Some(true)));
    assert!(ps.iter().all(|q| q["bytes"].as_u64().unwrap() > 0 && q["active"] == true));
    let r = &j["refine_ms_per_step"];
    for k in ["coarse", "fine", "fine_level_1", "fine_level_2", "restrict"] {
        assert!(r[k].as_f64().is_some(), "{k} missing: {r}");
    }
    assert!(r["fine_level_3"].is_null(), "only the levels the scene has");
    // Only the inner patch is two-way: its restriction ran.
    assert!(r["restrict"].as_f64().unwrap() > 0.0);
    // The existing fields are still there.
    for k in ["steps", "mlups", "ms_per_step", "bytes", "obstacle_forces", "active_stages"] {
        assert!(!j[k].is_null(), "{k} missing");
    }
    assert!(sum.forces[0].iter().all(|v| v.is_finite()), "{:?}", sum.forces[0]);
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
fn an_inlet_ramp_reaches_the_run_and_bad_ramps_are_named() {
    let ramped = BASE
        .replace("x_max = { type = \"pressure_outlet\" }", "x_max = { type = \"pressure_outlet\" }\ninlet_ramp = 40.0");
    let scene = Scene::from_toml(&ramped).expect("a ramped scene checks");
    assert_eq!(scene.inlet_ramp, 40.0);
    let run = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), scene).expect("pipeline");
    assert_eq!(run.simulation().coarse().params().inlet_ramp, 40.0, "the ramp reaches the run parameters");
    for bad in ["-5.0", "0.0", "nan"] {
        let p = problems(&ramped.replace("inlet_ramp = 40.0", &format!("inlet_ramp = {bad}")));
        println!("inlet_ramp = {bad} -> {p:?}");
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(p[0].contains("boundaries.inlet_ramp") && p[0].contains("positive"), "{}", p[0]);
    }
    let no_inlet = ramped.replace("type = \"inlet\", velocity = [0.04, 0.0, 0.0]", "type = \"wall\"");
    let p = problems(&no_inlet);
    assert!(p.len() == 1 && p[0].contains("boundaries.inlet_ramp") && p[0].contains("no face is an inlet"), "{p:?}");
}

#[test]
fn an_auto_inlet_ramp_is_timed_by_the_channel_and_a_loud_start_is_warned_about() {
    let outlet = "x_max = { type = \"pressure_outlet\" }";
    let auto = BASE.replace(outlet, &format!("{outlet}\ninlet_ramp = \"auto\""));
    let s = Scene::from_toml(&auto).expect("an auto ramp checks");
    let c = s.acoustics.expect("the inlet faces a pressure outlet");
    // The quarter-wave period 4 L c_s / (c_s^2 - U^2), L = 16 nodes, U = 0.04.
    let cs = lbm_core::grid::CS;
    let period = 4.0 * 16.0 * cs / (cs * cs - 0.04 * 0.04);
    println!("period {:.3}, auto ramp {:.3}, warnings {:?}", c.period, s.inlet_ramp, s.warnings);
    assert!((c.period - period).abs() < 1e-9, "{}", c.period);
    assert!((s.inlet_ramp - 2.5 * period).abs() < 1e-9, "{}", s.inlet_ramp);
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);
    let run = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), s).expect("pipeline");
    assert!(
        (run.simulation().coarse().params().inlet_ramp - 2.5 * period).abs() < 1e-9,
        "the auto ramp reaches the run"
    );
    // A sudden start and a ramp of half a period (a TOML integer) ring: one
    // warning each, naming the key, what was given and the auto ramp.
    let half = BASE.replace(outlet, &format!("{outlet}\ninlet_ramp = 56"));
    for (text, given) in [(BASE.to_string(), "none"), (half, "= 56")] {
        let s = Scene::from_toml(&text).expect("a loud start still checks");
        let w: Vec<_> = s.warnings.iter().filter(|w| w.contains("boundaries.inlet_ramp")).collect();
        println!("{w:?}");
        assert_eq!(w.len(), 1, "{:?}", s.warnings);
        assert!(w[0].contains(given) && w[0].contains(&format!("{:.0} steps", 2.5 * period)), "{}", w[0]);
    }
    // Refused: another name, and "auto" where no inlet faces a pressure outlet.
    let p = problems(&auto.replace("\"auto\"", "\"slow\""));
    println!("{p:?}");
    assert!(p.len() == 1 && p[0].contains("boundaries.inlet_ramp = \"slow\"") && p[0].contains("\"auto\""), "{p:?}");
    let p = problems(&auto.replace(outlet, "x_max = { type = \"outflow\" }"));
    println!("{p:?}");
    assert!(p.len() == 1 && p[0].contains("boundaries.inlet_ramp") && p[0].contains("pressure_outlet"), "{p:?}");
}

#[test]
fn a_2d_size_is_refused_by_name() {
    let p = problems(&BASE.replace("size = [16, 12, 12]", "size = [16, 12]"));
    println!("{p:?}");
    // One problem: nothing else is checked against a domain that is not there.
    assert!(p.len() == 1 && p[0].contains("domain.size") && p[0].contains("[16, 12]") && p[0].contains("2-D"), "{p:?}");
    let p = problems(&BASE.replace("size = [16, 12, 12]", "size = [16, 12, 12, 4]"));
    assert!(p.len() == 1 && p[0].contains("domain.size") && p[0].contains("three"), "{p:?}");
}

/// The rules lbm-core owns (patch placement, outlet density, body force,
/// obstacle paths) are checked there once; the scene maps each refusal to
/// the key the user wrote and the value given there.
#[test]
fn core_refusals_name_the_scene_key() {
    expect_one("[[patches]]\ndims = [2, 9, 9]\norigin = [4.0, 4.0, 4.0]\n", "patches[0].dims", "[2, 9, 9]");
    expect_one("[[patches]]\ndims = [9, 9, 9]\norigin = [4.1, 4.0, 4.0]\n", "patches[0].origin", "4.1");
    let rho = BASE.replace("{ type = \"pressure_outlet\" }", "{ type = \"pressure_outlet\", rho = -1.0 }");
    let p = problems(&rho);
    assert!(p.len() == 1 && p[0].contains("boundaries.x_max.rho = -1"), "{p:?}");
    let force = BASE.replace("viscosity = 0.05", "viscosity = 0.05\nforce = [nan, 0.0, 0.0]");
    let p = problems(&force);
    assert!(p.len() == 1 && p[0].contains("fluid.force = [NaN, 0, 0]"), "one problem, under its key: {p:?}");
    let path = "[[obstacles]]\nshape = \"sphere\"\ncenter = [12.0, 6.0, 6.0]\nradius = 1.5\n";
    expect_one(
        &format!("{path}waypoints = [[0, 12.0, 6.0, 6.0], [20, 14.5, 6.0, 6.0]]\n"),
        "obstacles[1].waypoints[1]",
        "[20, 14.5, 6, 6]",
    );
}

#[test]
fn collision_and_interpolation_keys() {
    use lbm_core::grid::Collision;
    use lbm_core::refine::InterpMode;
    let with = |fluid: &str, patch: &str| {
        let text = BASE.replace("viscosity = 0.05", &format!("viscosity = 0.05\n{fluid}"))
            + &format!("[[patches]]\ndims = [9, 9, 9]\norigin = [4.0, 4.0, 4.0]\n{patch}");
        Scene::from_toml(&text)
    };
    let s = with("collision = \"trt\"\nmagic = 0.1875", "interpolation = \"populations\"").expect("valid");
    assert_eq!(s.coarse.collision, Collision::Trt { magic: 0.1875 });
    assert_eq!(s.patches[0].spec.mode, InterpMode::Populations, "two-way patch with the paper's interpolation");
    assert_eq!(with("collision = \"trt\"", "").unwrap().coarse.collision, Collision::Trt { magic: 0.25 });
    let s = with("collision = \"regularised\"", "coupling = \"one-way\"\ninterpolation = \"moments\"").unwrap();
    assert_eq!(s.coarse.collision, Collision::Regularized);
    assert_eq!(s.patches[0].spec.mode, InterpMode::Moments);
    // Defaults: BGK; moments for two-way, populations for one-way.
    let s = with("", "").unwrap();
    assert_eq!((s.coarse.collision, s.patches[0].spec.mode), (Collision::Bgk, InterpMode::Moments));
    assert_eq!(with("", "coupling = \"one-way\"").unwrap().patches[0].spec.mode, InterpMode::Populations);
    let patch = "[[patches]]\ndims = [9, 9, 9]\norigin = [4.0, 4.0, 4.0]\n";
    let fluid = |extra: &str| BASE.replace("viscosity = 0.05", &format!("viscosity = 0.05\n{extra}"));
    for (text, key, value) in [
        (fluid("collision = \"lbgk\""), "fluid.collision", "\"lbgk\""),
        (fluid("magic = 0.25"), "fluid.magic", "0.25"),
        (fluid("collision = \"trt\"\nmagic = -1.0"), "fluid.magic", "-1"),
        (format!("{BASE}{patch}interpolation = \"cubic\"\n"), "patches[0].interpolation", "\"cubic\""),
    ] {
        let p = problems(&text);
        println!("{key}: {p:?}");
        assert!(p.len() == 1 && p[0].contains(key) && p[0].contains(value), "{key} = {value}: {p:?}");
    }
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
    assert!(forces.contains(",composite,"), "the force is the composite over the grids: {forces}");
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

/// A write that fails mid-run (here forces.csv cannot be replaced: a
/// folder of that name took its place, as a full disk would fail it) is an
/// error naming the file, not `backend: writing csv: ...`, and leaves no
/// temporary behind (issue 14, defect 7).
#[test]
fn a_failed_output_write_names_the_file() {
    let dir = std::env::temp_dir().join(format!("lbm-scene-fail-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let text = format!("{BASE}[output]\nforces = {{ every = 1 }}\n");
    let mut s = Scene::from_toml(&text).unwrap();
    s.out_dir = dir.clone();
    s.prepare_output().unwrap();
    let mut p = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), s).unwrap();
    p.step().unwrap();
    std::fs::create_dir_all(dir.join("forces.csv")).unwrap();
    let e = p.flush().unwrap_err().to_string();
    println!("{e}");
    assert!(e.contains("cannot write") && e.contains("forces.csv"), "{e}");
    assert!(!e.starts_with("backend"), "{e}");
    assert!(!dir.join("forces.csv.tmp").exists(), "the temporary is removed");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `[output.animation]`: its size defaults to `[output.png]`'s and its
/// camera follows that table's; bad values are named by key; a run writes
/// one GIF holding a frame per interval plus the last step (or numbered
/// PNGs), and the GIF's frames are the PNG sequence's within the bound of
/// a 256-colour palette.
#[test]
fn an_animation_is_written_as_gif_or_png_sequence() {
    let png = "[output]\npng = { every = 100, width = 48, height = 40, camera = { fov = 30.0 } }\n";
    let s = Scene::from_toml(&format!("{BASE}{png}animation = {{ every = 2 }}\n")).unwrap();
    let a = s.animation.as_ref().expect("an animation plan");
    assert_eq!((a.frame.camera.width, a.frame.camera.height, a.fps), (48, 40, 15));
    assert_eq!(a.frame.camera.fov_deg, 30.0, "the png table's camera");
    assert_eq!(a.format, lbm_scene::AnimationFormat::Gif);
    assert_eq!(a.frames(6), 3);
    assert_eq!(a.frames(7), 4, "one more after a last step off the interval");
    assert!(s.stages().contains(&Stage::Animation) && s.stages().contains(&Stage::Render));
    let s = Scene::from_toml(&format!("{BASE}[output]\nanimation = {{ every = 2 }}\n")).unwrap();
    let a = s.animation.as_ref().unwrap();
    assert_eq!((a.frame.camera.width, a.frame.camera.height), (320, 320), "no png table: 320 x 320");
    assert!(!s.stages().contains(&Stage::Render));

    expect_one("[output]\nanimation = { every = 0 }\n", "output.animation.every", "0");
    expect_one("[output]\nanimation = { every = 2, fps = 60 }\n", "output.animation.fps", "60");
    expect_one("[output]\nanimation = { every = 2, fps = 0 }\n", "output.animation.fps", "0");
    expect_one("[output]\nanimation = { every = 2, width = 0 }\n", "output.animation.width/height", "0x320");
    let p = problems(&format!("{BASE}[output]\nanimation = {{ every = 2, format = \"mp4\" }}\n"));
    println!("{p:?}");
    assert!(p.len() == 1 && p[0].contains("mp4") && p[0].contains("png-seq"), "{p:?}");

    let run = |format: &str| {
        let dir = std::env::temp_dir().join(format!("lbm-scene-anim-{format}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let text = format!(
            "{}[smoke]\nsources = [{{ shape = \"box\", min = [0.0, 4.0, 4.0], max = [1.0, 8.0, 8.0] }}]\n\
             [output]\nanimation = {{ every = 3, format = \"{format}\", width = 40, height = 30, fps = 20 }}\n",
            BASE.replace("steps = 6", "steps = 7")
        );
        let mut s = Scene::from_toml(&text).unwrap();
        s.out_dir = dir.clone();
        s.prepare_output().unwrap();
        let mut p = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), s).unwrap();
        for _ in 0..7 {
            p.step().unwrap();
        }
        let sum = p.finish(false).unwrap();
        assert!(sum.stage_ms.iter().any(|(k, _)| *k == "animation_per_frame"), "{:?}", sum.stage_ms);
        let mut names: Vec<String> =
            std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        names.sort();
        println!("{format}: {names:?}");
        assert!(!names.iter().any(|n| n.ends_with(".tmp") || n.starts_with("frame_")), "{names:?}");
        (dir, names, sum.files)
    };
    let (gdir, gnames, gfiles) = run("gif");
    assert_eq!(gnames, vec!["animation.gif"]);
    assert_eq!(gfiles, vec![gdir.join("animation.gif")], "listed once for the manifest");
    let gif = lbm_scene::output::read_gif(&gdir.join("animation.gif")).unwrap();
    let (sdir, snames, _) = run("png-seq");
    let seq = ["anim_000003.png", "anim_000006.png", "anim_000007.png"];
    assert_eq!(snames, seq);
    assert_eq!(gif.len(), 3, "steps 3, 6 and the last, 7");
    for (f, name) in gif.iter().zip(seq) {
        assert_eq!((f.image.width, f.image.height, f.delay_cs), (40, 30, 5), "20 fps: 5 cs");
        let (w, h, rgb) = lbm_scene::output::read_png_rgb(&sdir.join(name)).unwrap();
        assert_eq!((w, h), (40, 30));
        // The same run on the CPU renders the same image; the GIF differs by
        // its palette: 256 entries leave at most 8 levels per channel on an
        // even lattice over two channels' range (see the output unit test).
        let err =
            rgb.iter().zip(&f.image.rgb).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>() / rgb.len() as f64;
        println!("{name}: GIF frame vs PNG, mean channel error {err:.3} levels (bound 8)");
        assert!(err <= 8.0, "{name}: {err}");
    }
    let _ = std::fs::remove_dir_all(&gdir);
    let _ = std::fs::remove_dir_all(&sdir);
}

/// `output.png.exposure` and `encoding` reach the render parameters (sRGB
/// by default); a non-positive exposure and an unknown encoding are named.
#[test]
fn exposure_and_encoding_keys() {
    use lbm_core::render::Encoding;
    let s = Scene::from_toml(&format!("{BASE}[output]\npng = {{ every = 2 }}\n")).unwrap();
    let p = s.png.unwrap().params;
    assert_eq!((p.exposure, p.encoding), (1.0, Encoding::Srgb));
    let s = Scene::from_toml(&format!(
        "{BASE}[output]\npng = {{ every = 2, exposure = 1.5, encoding = \"linear\" }}\nanimation = {{ every = 2 }}\n"
    ))
    .unwrap();
    let p = s.png.unwrap().params;
    assert_eq!((p.exposure, p.encoding), (1.5, Encoding::Linear));
    assert_eq!(s.animation.unwrap().frame.params, p, "the animation renders as the png table says");
    expect_one("[output]\npng = { every = 2, exposure = 0.0 }\n", "output.png.exposure", "0");
    let p = problems(&format!("{BASE}[output]\npng = {{ every = 2, encoding = \"gamma\" }}\n"));
    println!("{p:?}");
    assert!(p.len() == 1 && p[0].contains("gamma") && p[0].contains("srgb"), "{p:?}");
}

/// `output.png.outline`: absent is none, `{}` the defaults, the keys reach
/// the render parameters (colour as sRGB, stored linear), and bad values
/// are named.
#[test]
fn outline_keys() {
    use lbm_core::render::{Outline, srgb_to_linear};
    let s = Scene::from_toml(&format!(
        "{BASE}[output]
png = {{ every = 2 }}
"
    ))
    .unwrap();
    assert_eq!(s.png.unwrap().params.outline, None);
    let s = Scene::from_toml(&format!(
        "{BASE}[output]
png = {{ every = 2, outline = {{}} }}
"
    ))
    .unwrap();
    assert_eq!(s.png.unwrap().params.outline, Some(Outline::default()));
    let s = Scene::from_toml(&format!(
        "{BASE}[output]
png = {{ every = 2, outline = {{ color = [1.0, 0.5, 0.0], width = 3.0 }} }}
"
    ))
    .unwrap();
    let o = s.png.unwrap().params.outline.unwrap();
    assert_eq!(o.width, 3.0);
    assert_eq!(o.color, [1.0, srgb_to_linear(0.5), 0.0]);
    expect_one(
        "[output]
png = { every = 2, outline = { width = 0.0 } }
",
        "output.png.outline.width",
        "0",
    );
    expect_one(
        "[output]
png = { every = 2, outline = { color = [2.0, 0.0, 0.0] } }
",
        "output.png.outline.color",
        "2.0",
    );
}

/// `smoke.resolution` and a patch's `smoke_resolution` size the density
/// fields (the run's memory report and the budget say so), and bad values
/// are named.
#[test]
fn smoke_resolution_keys_size_the_density_fields() {
    let smoke =
        "[smoke]\nresolution = 2\n[[smoke.sources]]\nshape = \"sphere\"\ncenter = [3.0, 6.0, 6.0]\nradius = 1.5\n";
    let text = format!("{BASE}{smoke}{OUTER}smoke_resolution = 3\n");
    let mut s = Scene::from_toml(&text).unwrap();
    assert_eq!((s.smoke_resolution, s.patches[0].smoke_resolution), (2, 3));
    // Closed in y and z, open in x: (n - 1) s + 1 nodes per axis.
    let coarse_nodes = (15 * 2 + 1) * (11 * 2 + 1) * (11 * 2 + 1);
    let fine_nodes = (10 * 3 + 1usize).pow(3);
    let budget = lbm_scene::budget::estimate(&s);
    let item = budget.iter().find(|i| i.what.starts_with("smoke densities")).expect("a smoke item");
    println!("{item:?}");
    assert_eq!(item.bytes, 8 * (coarse_nodes + fine_nodes) as u128, "two f32 copies of every node");
    assert_eq!(item.key, "smoke.resolution", "a refusal for size names the key that made it large");
    s.out_dir = std::env::temp_dir().join(format!("lbm-scene-smoke-res-{}", std::process::id()));
    let mut p = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), s).unwrap();
    p.step().unwrap();
    let bytes = p.bytes();
    let get = |name: &str| bytes.iter().find(|(n, _)| n.starts_with(name)).map(|(_, b)| *b);
    println!("{bytes:?}");
    assert_eq!(get("smoke coarse density"), Some(4 * coarse_nodes as u128));
    assert_eq!(get("smoke fine density"), Some(4 * fine_nodes as u128));

    let source = "[[smoke.sources]]\nshape = \"sphere\"\ncenter = [3.0, 6.0, 6.0]\nradius = 1.5\n";
    expect_one(&format!("[smoke]\nresolution = 0\n{source}"), "smoke.resolution", "0");
    expect_one(&format!("[smoke]\nresolution = 9\n{source}"), "smoke.resolution", "9");
    expect_one(&format!("{OUTER}smoke_resolution = 2\n"), "patches[0].smoke_resolution", "no [smoke] section");
    expect_one(&format!("[smoke]\n{source}{OUTER}smoke_resolution = 12\n"), "patches[0].smoke_resolution", "12");
}

/// The budget counts the density and velocity a CPU grid keeps from its
/// first read after a step (16 bytes per cell of every grid) when a stage
/// reads them: vorticity confinement, smoke or VTK output; and not when none
/// does.
#[test]
fn the_kept_velocity_is_in_the_budget_when_read() {
    let cells = (16 * 12 * 12 + 11 * 11 * 11) as u128;
    let kept = |text: &str| {
        let s = Scene::from_toml(text).unwrap();
        lbm_scene::budget::estimate(&s).into_iter().find(|i| i.what.starts_with("density and velocity kept"))
    };
    let item = kept(&format!("{BASE}{OUTER}[vorticity]\nstrength = 0.01\n")).expect("vorticity reads the velocity");
    println!("{item:?}");
    assert_eq!(item.bytes, 16 * cells, "four f32 per cell of the coarse grid and the patch");
    assert_eq!(item.key, "vorticity.strength");
    let source = "[[smoke.sources]]\nshape = \"sphere\"\ncenter = [3.0, 6.0, 6.0]\nradius = 1.5\n";
    let item = kept(&format!("{BASE}[smoke]\n{source}{OUTER}")).expect("smoke reads the velocity");
    assert_eq!((item.bytes, item.key.as_str()), (16 * cells, "smoke.sources"));
    assert!(kept(&format!("{BASE}{OUTER}")).is_none(), "no stage reads the velocity: nothing is kept");
}

/// `smoke.cutoff` reaches the smoke stage (default 1e-6 of the largest
/// source density, 0 to keep every value) and a value outside `[0, 1)` is
/// refused naming the key and the value.
#[test]
fn smoke_cutoff_key_is_read_and_checked() {
    let source = "[[smoke.sources]]\nshape = \"sphere\"\ncenter = [3.0, 6.0, 6.0]\nradius = 1.5\n";
    let default = Scene::from_toml(&format!("{BASE}[smoke]\n{source}")).unwrap();
    let off = Scene::from_toml(&format!("{BASE}[smoke]\ncutoff = 0.0\n{source}")).unwrap();
    println!("default {}, off {}", default.smoke_cutoff, off.smoke_cutoff);
    assert_eq!((default.smoke_cutoff, off.smoke_cutoff), (1e-6, 0.0));
    expect_one(&format!("[smoke]\ncutoff = -1e-3\n{source}"), "smoke.cutoff", "-0.001");
    expect_one(&format!("[smoke]\ncutoff = 1.0\n{source}"), "smoke.cutoff", "1");
    expect_one(&format!("[smoke]\ncutoff = nan\n{source}"), "smoke.cutoff", "NaN");
}

/// `p` of a picture scene in its uniformly fine twin: spacing 1/2, both
/// domains' walls coinciding, so node `i` of the coarse grid is node
/// `2 i + 0.5` of the fine one.
fn to_fine(p: [f64; 3]) -> [f64; 3] {
    p.map(|c| 2.0 * c + 0.5)
}

/// The twins `lbm detail` compares (docs/scenes.md, "What the patch adds")
/// are edited by hand beside their picture scene; this holds them to it.
/// The uniform coarse twin is the scene less its patches. The fine twin is
/// the scene on a grid twice as fine: every point mapped by `to_fine`,
/// lengths doubled, steps doubled, the same lattice velocities, the
/// patch's tau (`nu` in lattice units doubles), half the confinement
/// strength (`F = eps h (N x omega)` at h = 1/2), the wall gap in its own
/// cells doubled and the extinction per unit length halved. Exact
/// comparisons: doubling is exact in f64, and the files' numbers are short
/// decimals whose `2 p + 0.5` rounds to the fine file's decimal; tau
/// (derived from Re through a division) is compared to 1e-12 and the
/// inlet ramp (from the acoustic period) to 1e-9 relative.
#[test]
fn the_picture_twins_are_their_scene_without_the_patch_and_twice_as_fine() {
    for fig in ["fig5", "fig6", "fig7"] {
        let s = load_shipped(&format!("{fig}_picture.toml"));
        let u = load_shipped(&format!("{fig}_picture_uniform.toml"));
        let f = load_shipped(&format!("{fig}_picture_fine.toml"));
        println!("{fig}: tau {} / fine {}, steps {} / {}", s.tau, f.tau, s.steps, f.steps);
        assert!(!s.patches.is_empty() && u.patches.is_empty() && f.patches.is_empty(), "{fig}");
        assert_eq!(s.patches[0].spec.ratio, 2, "{fig}: the fine twin is at the patch's spacing");

        // Uniform coarse: the same scene less its patches.
        assert_eq!(u.steps, s.steps, "{fig} uniform steps");
        // Dims, tau, boundaries (the inlet's velocity) and collision.
        assert_eq!(u.coarse, s.coarse, "{fig} uniform grid");
        assert_eq!(u.inlet_ramp, s.inlet_ramp, "{fig} uniform inlet ramp");
        assert_eq!(u.obstacles, s.obstacles, "{fig} uniform obstacles");
        assert_eq!(u.smoke, s.smoke, "{fig} uniform smoke");
        assert_eq!(u.smoke_resolution, s.smoke_resolution, "{fig} uniform smoke resolution");
        assert_eq!((u.vorticity, u.vorticity_wall_gap), (s.vorticity, s.vorticity_wall_gap), "{fig} uniform vorticity");
        assert_eq!(u.png, s.png, "{fig} uniform frames");
        assert_eq!(u.animation, s.animation, "{fig} uniform animation");
        let sp = s.png.as_ref().unwrap();

        // Uniform fine.
        assert_eq!(f.steps, 2 * s.steps, "{fig} fine steps");
        let d = s.coarse.dims;
        assert_eq!(f.coarse.dims, Dims::new(2 * d.nx, 2 * d.ny, 2 * d.nz), "{fig} fine dims");
        let tau_f = 0.5 + 2.0 * (s.tau - 0.5);
        assert!((f.tau - tau_f).abs() < 1e-12, "{fig}: fine tau {} against the patch's {tau_f}", f.tau);
        assert_eq!(f.coarse.collision, s.coarse.collision, "{fig} fine collision");
        // The same lattice velocities at the inlet, the same outlet density.
        assert_eq!(f.coarse.boundaries, s.coarse.boundaries, "{fig} fine boundaries");
        // The auto ramp is 2.5 periods of the channel's lowest acoustic
        // mode: twice the nodes at the same lattice sound speed, twice the
        // steps (to rounding in the period's computation).
        let ramp = 2.0 * s.inlet_ramp;
        assert!((f.inlet_ramp - ramp).abs() <= 1e-9 * ramp, "{fig}: fine inlet ramp {} against {ramp}", f.inlet_ramp);
        assert_eq!(f.obstacles.len(), s.obstacles.len(), "{fig} fine obstacles");
        for (a, b) in s.obstacles.iter().zip(&f.obstacles) {
            match (&a.shape, &b.shape) {
                (Shape::Sphere { center: c, radius: r }, Shape::Sphere { center: cf, radius: rf }) => {
                    assert_eq!((*cf, *rf), (to_fine(*c), 2.0 * r), "{fig} fine sphere")
                }
                other => panic!("{fig}: the twins' obstacles are spheres, found {other:?}"),
            }
            // Cells per step: the same lattice velocity on both grids.
            assert_eq!(a.motion, b.motion, "{fig} fine motion");
        }
        assert_eq!(f.smoke.len(), s.smoke.len(), "{fig} fine smoke sources");
        for (a, b) in s.smoke.iter().zip(&f.smoke) {
            match (&a.shape, &b.shape) {
                (Shape::Cuboid { min, max }, Shape::Cuboid { min: fmin, max: fmax }) => {
                    assert_eq!((*fmin, *fmax), (to_fine(*min), to_fine(*max)), "{fig} fine smoke box")
                }
                other => panic!("{fig}: the twins' smoke sources are boxes, found {other:?}"),
            }
            assert_eq!(a.density, b.density, "{fig} fine smoke density");
        }
        assert_eq!(f.vorticity, 0.5 * s.vorticity, "{fig} fine confinement strength");
        assert_eq!(f.vorticity_wall_gap, 2.0 * s.vorticity_wall_gap, "{fig} fine wall gap");
        let fp = f.png.as_ref().unwrap();
        assert_eq!(fp.every, 2 * sp.every, "{fig} fine frame interval");
        let (c, cf) = (&sp.camera, &fp.camera);
        assert_eq!(
            (cf.eye, cf.target, cf.up, cf.fov_deg, cf.width, cf.height),
            (to_fine(c.eye), to_fine(c.target), c.up, c.fov_deg, c.width, c.height),
            "{fig} fine camera"
        );
        assert_eq!(fp.params.extinction, 0.5 * sp.params.extinction, "{fig} fine extinction");
    }
}
