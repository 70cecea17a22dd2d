//! The `lbm` binary: exit codes, messages, and what it leaves on disk.

use std::path::PathBuf;
use std::process::Command;

fn lbm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lbm"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lbm-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const SCENE: &str = r#"
steps = 4
backend = "cpu"
[domain]
size = [12, 10, 10]
[fluid]
viscosity = 0.05
[[obstacles]]
shape = "sphere"
center = [6.0, 5.0, 5.0]
radius = 2.0
[output]
png = { every = 2, width = 32, height = 32 }
"#;

#[test]
fn check_lists_every_problem_and_fails() {
    let d = tmp("check");
    let f = d.join("bad.toml");
    std::fs::write(&f, SCENE.replace("viscosity = 0.05", "viscosity = -1.0").replace("radius = 2.0", "radius = 20.0"))
        .unwrap();
    let o = lbm().arg("check").arg(&f).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    println!("{err}");
    assert!(!o.status.success());
    assert!(err.contains("2 problem(s)") && err.contains("fluid.viscosity") && err.contains("obstacles[0]"));
}

#[test]
fn bad_scene_writes_nothing() {
    let d = tmp("bad");
    let f = d.join("bad.toml");
    std::fs::write(&f, SCENE.replace("[domain]", "[domain]\nsizee = 3")).unwrap();
    let out = d.join("out");
    let o = lbm().arg("run").arg(&f).arg("--out").arg(&out).output().unwrap();
    println!("{}", String::from_utf8_lossy(&o.stderr));
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("sizee"));
    assert!(!out.exists(), "a rejected scene created its output folder");
}

#[test]
fn run_writes_frames_and_json() {
    let d = tmp("run");
    let f = d.join("ok.toml");
    std::fs::write(&f, SCENE).unwrap();
    let out = d.join("out");
    let o = lbm().arg("run").arg(&f).arg("--out").arg(&out).arg("--json").output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    println!("{}\n{stdout}", String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("--json prints JSON");
    assert_eq!(v["steps"], 4);
    assert!(v["mlups"].as_f64().unwrap() > 0.0);
    assert!(v["ms_per_step"]["lbm"].as_f64().is_some());
    assert!(out.join("frame_000002.png").exists() && out.join("frame_000004.png").exists());
}

#[test]
fn instability_stops_with_step_grid_and_cell_keeping_files() {
    let d = tmp("unstable");
    let f = d.join("blowup.toml");
    // A body force of 0.05 per step in a periodic box: |u| passes c_s near step 12.
    let text = SCENE
        .replace("steps = 4", "steps = 200")
        .replace("viscosity = 0.05", "viscosity = 0.05\nforce = [0.05, 0.0, 0.0]\ncheck_every = 5")
        + "[boundaries]\nx_min = { type = \"periodic\" }\nx_max = { type = \"periodic\" }\n";
    std::fs::write(&f, text).unwrap();
    let out = d.join("out");
    let o = lbm().arg("run").arg(&f).arg("--out").arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    println!("{err}");
    assert_eq!(o.status.code(), Some(1));
    assert!(err.contains("unstable at step") && err.contains("coarse grid") && err.contains("cell"), "{err}");
    assert!(out.join("frame_000002.png").exists(), "frames before the failure are kept");
}
