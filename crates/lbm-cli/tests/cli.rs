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
fn check_prints_the_memory_of_every_grid_and_buffer() {
    let d = tmp("check-memory");
    let f = d.join("ok.toml");
    std::fs::write(
        &f,
        SCENE.replace("[output]", "[[patches]]\norigin = [3.0, 2.0, 2.0]\ndims = [11, 11, 11]\nratio = 2\n[output]"),
    )
    .unwrap();
    let o = lbm().arg("check").arg(&f).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    println!("{err}");
    assert!(o.status.success());
    // Two buffers of 19 f32 populations per cell, counted here from the
    // scene's sizes: 12 x 10 x 10 coarse cells and the 11^3 patch.
    let coarse = 12 * 10 * 10 * 2 * 19 * 4;
    let patch = 11 * 11 * 11 * 2 * 19 * 4;
    assert!(err.contains(&format!("coarse grid populations: {coarse} bytes")), "coarse populations listed");
    assert!(err.contains(&format!("patch 0 populations: {patch} bytes")), "patch populations listed");
    assert!(err.contains("patch 0 face and restriction buffers: "));
    assert!(err.contains("frame and its PNG: "));
    // The total is the sum of the listed lines.
    let listed: u128 = err
        .lines()
        .filter(|l| l.starts_with("    ") && l.contains(" bytes ("))
        .map(|l| l.split(": ").nth(1).unwrap().split(' ').next().unwrap().parse::<u128>().unwrap())
        .sum();
    assert!(err.contains(&format!("memory: {listed} bytes")), "the total {listed} is printed");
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
    // The final diagnostic snapshot: the error as data, each grid's
    // diagnostics, and a .vti of the state the check saw.
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("unstable.json")).expect("unstable.json written"))
            .expect("unstable.json is JSON");
    println!("{j:#}");
    let step = j["error"]["step"].as_u64().expect("error.step");
    assert!(step > 0 && step.is_multiple_of(5), "the check runs every 5 steps, fired at {step}");
    assert_eq!(j["error"]["grid"], "coarse grid");
    assert_eq!(j["grids"][0]["dims"], serde_json::json!([12, 10, 10]));
    // The force drives |u| past the limit, so the snapshot's max Mach shows it.
    assert!(j["grids"][0]["max_mach"].as_f64().unwrap() > 0.5, "{}", j["grids"][0]);
    let vti = out.join(format!("coarse_unstable_{step:06}.vti"));
    let text = std::fs::read_to_string(&vti).unwrap_or_else(|e| panic!("{}: {e}", vti.display()));
    assert!(text.contains("Name=\"velocity\"") && text.trim_end().ends_with("</VTKFile>"));
}

/// Mean absolute channel difference of two PNGs, as a fraction of 255.
fn png_diff(a: &std::path::Path, b: &std::path::Path) -> (f64, u8) {
    let read = |p: &std::path::Path| lbm_scene::output::read_png_rgb(p).unwrap_or_else(|e| panic!("{e}"));
    let ((aw, ah, a), (bw, bh, b)) = (read(a), read(b));
    assert_eq!((aw, ah), (bw, bh));
    let d: Vec<u8> = a.iter().zip(&b).map(|(x, y)| x.abs_diff(*y)).collect();
    (d.iter().map(|&v| v as f64).sum::<f64>() / d.len() as f64 / 255.0, d.iter().copied().max().unwrap_or(0))
}

#[test]
fn gpu_run_renders_the_same_frames_as_the_cpu() {
    // The whole pipeline on each backend: lattice, a two-way patch, smoke
    // and rendering on the GPU (no velocity read-back) against the CPU path.
    same_frames_on_both_backends("gpu-frames", "");
}

#[test]
fn gpu_run_with_nested_levels_renders_the_same_frames_as_the_cpu() {
    // Two nested two-way levels (spacing 1/2, then 1/4) around the sphere.
    let child = r#"
[[patches]]
parent = 0
dims = [29, 25, 25]
origin = [5.5, 3.5, 3.5]
"#;
    same_frames_on_both_backends("gpu-frames-nested", child);
}

fn same_frames_on_both_backends(name: &str, extra_patches: &str) {
    let d = tmp(name);
    let f = d.join("smoke.toml");
    let scene = format!(
        r#"
steps = 30
[domain]
size = [24, 14, 14]
[fluid]
viscosity = 0.03
[boundaries]
x_min = {{ type = "inlet", velocity = [0.06, 0.0, 0.0] }}
x_max = {{ type = "pressure_outlet" }}
[[obstacles]]
shape = "sphere"
center = [9.0, 6.5, 6.5]
radius = 2.5
[[patches]]
dims = [21, 17, 17]
origin = [4.0, 2.5, 2.5]
{extra_patches}
[smoke]
sources = [{{ shape = "box", min = [0.0, 4.0, 4.0], max = [1.0, 9.0, 9.0] }}]
[output]
png = {{ every = 15, width = 160, height = 128 }}
"#
    );
    std::fs::write(&f, scene).unwrap();
    let run = |backend: &str| {
        let out = d.join(backend);
        let o = lbm().arg("run").arg(&f).arg("--backend").arg(backend).arg("--out").arg(&out).output().unwrap();
        println!("--backend {backend}:\n{}", String::from_utf8_lossy(&o.stderr));
        (o.status.success(), out)
    };
    let (ok, gpu) = run("gpu");
    if !ok {
        assert!(
            std::env::var("LBM_REQUIRE_GPU").map_or(true, |v| v != "1"),
            "LBM_REQUIRE_GPU=1 but --backend gpu failed"
        );
        println!("skipping: no GPU adapter");
        return;
    }
    let (ok, cpu) = run("cpu");
    assert!(ok);
    for frame in ["frame_000015.png", "frame_000030.png"] {
        let (mean, max) = png_diff(&gpu.join(frame), &cpu.join(frame));
        // The issue's bound: under 1 % mean absolute pixel difference. The
        // backends differ by f32 rounding in every stage (3e-8 per lattice
        // step), which moves a channel by a level of 255 here and there.
        println!("{frame}: GPU vs CPU mean |diff| {:.4} %, max {max}/255", 100.0 * mean);
        assert!(mean < 0.01);
        // Not a trivial match of two empty frames: smoke and sphere cover part of it.
        let (w, h, rgb) = lbm_scene::output::read_png_rgb(&gpu.join(frame)).unwrap();
        let bg = [rgb[0], rgb[1], rgb[2]];
        let lit = rgb.chunks_exact(3).filter(|p| (0..3).any(|c| p[c].abs_diff(bg[c]) > 20)).count();
        println!("  {lit} of {} pixels differ from the background", w * h);
        assert!(lit * 50 > (w * h) as usize);
    }
}

/// `lbm detail` runs a refined scene, its uniform coarse and its uniform
/// fine twin, prints the table and writes the three frames side by side;
/// the uniform fine run's ratios to itself are 1.00. A patch not active at
/// the step, a fractional scale, and a "coarse" scene with a patch are
/// refused with exit 2, naming the problem.
#[test]
fn detail_compares_refined_coarse_and_fine() {
    let d = tmp("detail");
    let base = |size: &str, center: &str, radius: &str, source: &str, cam: &str, ext: &str| {
        format!(
            "steps = 4\nbackend = \"cpu\"\n[domain]\nsize = {size}\n[fluid]\nviscosity = 0.05\n\
             [boundaries]\nx_min = {{ type = \"inlet\", velocity = [0.04, 0.0, 0.0] }}\nx_max = {{ type = \"pressure_outlet\" }}\n\
             [[obstacles]]\nshape = \"sphere\"\ncenter = {center}\nradius = {radius}\n\
             [smoke]\nsources = [{{ shape = \"sphere\", center = {source}, radius = {radius} }}]\n\
             [output]\npng = {{ every = 100, width = 48, height = 32{ext}, camera = {{ eye = {cam}, target = [8.0, 5.5, 5.5] }} }}\n"
        )
    };
    let cam_c = "[8.0, 5.5, 40.0]";
    // The smoke source reaches into the patch's box (x from 5): there is smoke to measure at once.
    let coarse = base("[16, 12, 12]", "[8.0, 5.5, 5.5]", "2.0", "[4.0, 5.5, 5.5]", cam_c, "");
    let patch = "[[patches]]\ndims = [13, 13, 13]\norigin = [5.0, 2.5, 2.5]\n";
    let refined = format!("{coarse}{patch}");
    // Every point p at 2 p + 0.5; extinction halved (default 0.25).
    let fine = base(
        "[32, 24, 24]",
        "[16.5, 11.5, 11.5]",
        "4.0",
        "[8.5, 11.5, 11.5]",
        "[16.5, 11.5, 80.5]",
        ", extinction = 0.125",
    )
    .replace("target = [8.0, 5.5, 5.5]", "target = [16.5, 11.5, 11.5]")
    .replace("viscosity = 0.05", "viscosity = 0.1");
    for (n, t) in [("r.toml", &refined), ("c.toml", &coarse), ("f.toml", &fine)] {
        std::fs::write(d.join(n), t).unwrap();
    }
    let img = d.join("side.png");
    let args = |steps: &str, scale: &str, c: &str| {
        let mut v: Vec<String> = ["detail", "--refined", "r.toml", "--coarse", c, "--fine", "f.toml", "--steps", steps]
            .iter()
            .map(|s| s.to_string())
            .collect();
        v.extend(["--fine-scale".into(), scale.into(), "--image".into(), img.display().to_string()]);
        v
    };
    let o = lbm().current_dir(&d).args(args("3", "2", "c.toml")).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    println!("{out}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success());
    let fine_row = out.lines().find(|l| l.starts_with("| uniform fine | 6 |")).expect("the fine run, 6 steps");
    let cells: Vec<&str> = fine_row.split('|').map(str::trim).collect();
    assert_eq!((cells[6], cells[8]), ("1.00", "1.00"), "{fine_row}");
    assert!(out.contains("| refined | 3 |") && out.contains("| uniform coarse | 3 |"));
    let (w, h, _) = lbm_scene::output::read_png_rgb(&img).unwrap();
    assert_eq!((w, h), (3 * 48 + 8, 32), "three frames and two 4-pixel gaps");

    let refused = |a: Vec<String>, needle: &str| {
        let o = lbm().current_dir(&d).args(a).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        println!("{err}");
        assert_eq!(o.status.code(), Some(2));
        assert!(err.contains(needle), "{err}");
    };
    refused(args("3", "1.5", "c.toml"), "--fine-scale = 1.5");
    refused(args("3", "2", "r.toml"), "without patches");
    std::fs::write(d.join("r.toml"), format!("{coarse}{patch}start = 10\n")).unwrap();
    refused(args("3", "2", "c.toml"), "patch 0 is not active at step 3");
}
