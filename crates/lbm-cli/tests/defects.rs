//! One test per defect found by trying bad input with the release `lbm`
//! binary (issue 14): each failed on the main before the fix. What a user
//! must get: a clear error naming the key and the value, exit code 2 for
//! bad input and 1 for a failed run (never a panic, 101, or an abort, 134),
//! no partial output, and every result written so far kept complete.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn lbm() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_lbm"));
    // A headless run must not print the Wayland probe's noise either.
    c.env_remove("XDG_RUNTIME_DIR");
    c
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lbm-defects-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small refined smoke scene (24x14x14 channel, sphere, two-way patch,
/// smoke, vorticity, frames, forces): `edit` replaces text in it.
fn scene(edits: &[(&str, &str)]) -> String {
    let mut s = String::from(
        r#"steps = 20
backend = "cpu"
[domain]
size = [24, 14, 14]
[fluid]
viscosity = 0.03
[boundaries]
x_min = { type = "inlet", velocity = [0.06, 0.0, 0.0] }
x_max = { type = "pressure_outlet" }
[[obstacles]]
shape = "sphere"
center = [9.0, 6.5, 6.5]
radius = 2.5
[[patches]]
dims = [21, 17, 17]
origin = [4.0, 2.5, 2.5]
[smoke]
sources = [{ shape = "box", min = [0.0, 4.0, 4.0], max = [1.0, 9.0, 9.0] }]
[vorticity]
strength = 0.01
[output]
png = { every = 10, width = 48, height = 32 }
forces = { every = 5 }
"#,
    );
    for (from, to) in edits {
        assert!(s.contains(from), "the base scene has no {from:?}");
        s = s.replacen(from, to, 1);
    }
    s
}

/// Runs `lbm ARGS SCENE_FILE [more]` on `text` written to `dir/scene.toml`.
fn run_in(dir: &Path, text: &str, cmd: &str, more: &[&str]) -> Output {
    let f = dir.join("scene.toml");
    std::fs::write(&f, text).unwrap();
    let o = lbm().arg(cmd).arg(&f).args(more).output().unwrap();
    println!("lbm {cmd} {more:?}: exit {:?}\nstderr:\n{}", o.status.code(), String::from_utf8_lossy(&o.stderr));
    o
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// `lbm check` refuses `text` with exit 2 and a message holding every one of `needles`.
fn refused(name: &str, text: &str, needles: &[&str]) {
    let d = tmp(name);
    for cmd in ["check", "run"] {
        let out = d.join("out");
        let args: &[&str] = if cmd == "run" { &["--out", out.to_str().unwrap()] } else { &[] };
        let o = run_in(&d, text, cmd, args);
        assert_eq!(o.status.code(), Some(2), "{name}: lbm {cmd} must refuse the scene");
        let e = stderr(&o);
        for n in needles {
            assert!(e.contains(n), "{name}: lbm {cmd}'s message lacks {n:?}");
        }
        for debug in ["Sphere {", "Cuboid {", "FaceDef {", "Some(", "Inlet {"] {
            assert!(!e.contains(debug), "{name}: Rust debug text {debug:?} in the message");
        }
        assert!(!out.exists(), "{name}: a refused scene must leave no output folder");
    }
}

// ------------------------------------------------ 1. panics, 4. blow-ups

#[test]
fn vorticity_strength_100_is_refused_naming_the_key() {
    refused("vort100", &scene(&[("strength = 0.01", "strength = 100")]), &["vorticity.strength = 100", "above 0.5"]);
}

#[test]
fn a_negative_or_wide_wall_gap_is_refused_naming_the_key() {
    let gap = |v: &str| scene(&[("strength = 0.01", &format!("strength = 0.01\nwall_gap = {v}"))]);
    refused("gapneg", &gap("-1.0"), &["vorticity.wall_gap = -1", "zero or positive"]);
    refused("gapinf", &gap("inf"), &["vorticity.wall_gap = inf", "must be finite"]);
    // 2.5 coarse cells fit the coarse grid but are 5 of the ratio-2 patch.
    refused("gapwide", &gap("2.5"), &["vorticity.wall_gap = 2.5", "5 cells of the finest grid", "at most 4"]);
}

/// Strength 0.45 is allowed but blows this scene up; with checks every
/// 1000 steps none falls in the run. Before: a panic in the smoke stage
/// (exit 101) or, with no smoke, exit 0 with a NaN state. Now the NaN
/// passes through the smoke stage and the final-state check fails the run.
#[test]
fn a_blow_up_between_checks_fails_the_run_cleanly() {
    let d = tmp("blowup");
    let text = scene(&[
        ("strength = 0.01", "strength = 0.45"),
        ("viscosity = 0.03", "viscosity = 0.03\ncheck_every = 1000"),
        ("steps = 20", "steps = 200"),
    ]);
    let out = d.join("out");
    let o = run_in(&d, &text, "run", &["--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "a blown-up run exits 1");
    let e = stderr(&o);
    assert!(e.contains("unstable at step 200"), "the final check names the step");
    assert!(out.join("unstable.json").exists(), "the failure report is written");
    assert!(out.join("forces.csv").exists(), "earlier results are kept");
}

// ------------------------------------------------ 2., 3. memory

/// `ratio = 100`: the final render resampled the whole domain at spacing
/// 1/100 (a 55 GB allocation, abort, no forces.csv). Now a ratio above 64
/// is refused (a patch takes `ratio` substeps per parent step), and at 64
/// the render volume is capped (`budget::MAX_RENDER_CELLS`): the run
/// completes.
#[test]
fn ratio_100_is_refused_and_ratio_64_renders_within_the_budget() {
    refused(
        "ratio100",
        &scene(&[(
            "dims = [21, 17, 17]\norigin = [4.0, 2.5, 2.5]",
            "dims = [9, 9, 9]\norigin = [5.0, 3.0, 3.0]\nratio = 100",
        )]),
        &["patches[0].ratio = 100", "above 64"],
    );
    let d = tmp("ratio64");
    let text = scene(&[
        ("dims = [21, 17, 17]\norigin = [4.0, 2.5, 2.5]", "dims = [9, 9, 9]\norigin = [5.0, 3.0, 3.0]\nratio = 64"),
        ("steps = 20", "steps = 2"),
        ("every = 10, width", "every = 100, width"),
    ]);
    let out = d.join("out");
    let o = run_in(&d, &text, "run", &["--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0));
    assert!(out.join("frame_000002.png").exists(), "the final frame");
    assert!(out.join("forces.csv").exists(), "the force table");
    let e = stderr(&o);
    assert!(e.contains("memory:"), "run reports the budget");
}

/// A 761^3 patch passed `check`; `run` allocated the coarse grid first.
/// Two grids of 9.8 GB each passed both on a 24 GiB machine. Now one
/// budget over every allocation is checked by `check` and `run` alike
/// (`LBM_MEMORY_LIMIT` pins the machine's memory to 24 GiB for the test).
#[test]
fn one_memory_budget_refuses_what_does_not_fit() {
    let big = |patch: &str| {
        scene(&[
            ("size = [24, 14, 14]", "size = [400, 400, 400]"),
            ("dims = [21, 17, 17]\norigin = [4.0, 2.5, 2.5]", patch),
            ("center = [9.0, 6.5, 6.5]", "center = [100.0, 100.0, 100.0]"),
        ])
    };
    for (what, text) in [
        ("a 761^3 patch", big("dims = [761, 761, 761]\norigin = [10.0, 10.0, 10.0]")),
        ("two grids of 9.8 GB", big("dims = [400, 400, 400]\norigin = [10.0, 10.0, 10.0]")),
    ] {
        let d = tmp("budget");
        for cmd in ["check", "run"] {
            let out = d.join("out");
            let f = d.join("scene.toml");
            std::fs::write(&f, &text).unwrap();
            let mut c = lbm();
            c.env("LBM_MEMORY_LIMIT", "24G").arg(cmd).arg(&f);
            if cmd == "run" {
                c.args(["--out", out.to_str().unwrap()]);
            }
            let o = c.output().unwrap();
            let e = stderr(&o);
            println!("{what}, lbm {cmd}: {:?}\n{e}", o.status.code());
            assert_eq!(o.status.code(), Some(2));
            assert!(e.contains("patches[0].dims") || e.contains("domain.size"), "the largest item's key is named");
            assert!(e.contains("GiB") && e.contains("LBM_MEMORY_LIMIT = 24G"), "sizes and the limit");
            assert!(!out.exists(), "nothing written, nothing allocated");
        }
    }
}

// ------------------------------------------------ 6. invalid input, 7. messages

#[test]
fn mach_above_one_is_refused_naming_fluid_velocity() {
    refused(
        "mach",
        &scene(&[("viscosity = 0.03", "reynolds = 100.0\nvelocity = 0.7\nlength = 8.0")]),
        &["fluid.velocity = 0.7", "Mach"],
    );
}

#[test]
fn a_tau_that_is_one_half_in_f32_is_refused_naming_fluid_reynolds() {
    refused(
        "re1e9",
        &scene(&[("viscosity = 0.03", "reynolds = 1e9\nvelocity = 0.05\nlength = 8.0")]),
        &["fluid.reynolds", "rounds to 0.5 in f32"],
    );
}

#[test]
fn infinite_reynolds_and_negative_velocity_name_their_own_keys() {
    refused(
        "re-inf",
        &scene(&[("viscosity = 0.03", "reynolds = inf\nvelocity = 0.05\nlength = 8.0")]),
        &["fluid.reynolds = inf"],
    );
    refused(
        "u-neg",
        &scene(&[("viscosity = 0.03", "reynolds = 100.0\nvelocity = -0.05\nlength = 8.0")]),
        &["fluid.velocity = -0.05", "positive"],
    );
}

#[test]
fn an_invalid_inlet_velocity_names_the_face() {
    refused(
        "inlet",
        &scene(&[("velocity = [0.06, 0.0, 0.0]", "velocity = [0.9, 0.0, 0.0]")]),
        &["boundaries.x_min.velocity = [0.9, 0, 0]"],
    );
}

#[test]
fn a_smoke_source_outside_the_domain_is_refused() {
    refused(
        "smoke-out",
        &scene(&[("min = [0.0, 4.0, 4.0], max = [1.0, 9.0, 9.0]", "min = [40.0, 4.0, 4.0], max = [41.0, 9.0, 9.0]")]),
        &["smoke.sources[0]", "outside the domain"],
    );
}

#[test]
fn an_obstacle_that_leaves_the_domain_during_the_run_is_refused() {
    refused(
        "leaves",
        &scene(&[
            ("radius = 2.5\n", "radius = 2.5\nvelocity = [0.1, 0.0, 0.0]\n"),
            ("[[patches]]\ndims = [21, 17, 17]\norigin = [4.0, 2.5, 2.5]\n", ""),
            ("steps = 20", "steps = 200"),
        ]),
        &["obstacles[0].velocity = [0.1, 0, 0]", "after step 120"],
    );
}

#[test]
fn a_waypoint_outside_the_domain_is_named_by_its_index() {
    refused(
        "waypoint",
        &scene(&[
            ("radius = 2.5\n", "radius = 2.5\nwaypoints = [[0.0, 9.0, 6.5, 6.5], [10.0, 30.0, 6.5, 6.5]]\n"),
            ("[[patches]]\ndims = [21, 17, 17]\norigin = [4.0, 2.5, 2.5]\n", ""),
        ]),
        &["obstacles[0].waypoints[1] = [10, 30, 6.5, 6.5]", "outside the domain"],
    );
}

#[test]
fn out_at_an_existing_file_says_so() {
    let d = tmp("out-file");
    let file = d.join("not-a-folder");
    std::fs::write(&file, "x").unwrap();
    let o = run_in(&d, &scene(&[("steps = 20", "steps = 2")]), "run", &["--out", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("exists and is not a folder"));
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "x", "the file is left as it was");
}

#[test]
fn json_reports_a_failure_too() {
    let d = tmp("json-fail");
    let out = d.join("out");
    let text = scene(&[
        ("strength = 0.01", "strength = 0.45"),
        ("viscosity = 0.03", "viscosity = 0.03\ncheck_every = 1000"),
        ("steps = 20", "steps = 200"),
    ]);
    let o = run_in(&d, &text, "run", &["--out", out.to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("a JSON object on stdout");
    assert_eq!(v["ok"], false);
    assert_eq!(v["exit_code"], 1);
    assert!(v["error"].as_str().unwrap().contains("unstable"));
}

#[test]
fn gpu_runs_print_no_display_probe_noise() {
    let d = tmp("xdg");
    let out = d.join("out");
    let o = run_in(
        &d,
        &scene(&[("steps = 20", "steps = 1")]),
        "run",
        &["--backend", "gpu", "--out", out.to_str().unwrap()],
    );
    if o.status.code() != Some(0) {
        assert!(
            std::env::var("LBM_REQUIRE_GPU").map_or(true, |v| v != "1"),
            "LBM_REQUIRE_GPU=1 but --backend gpu failed"
        );
        return;
    }
    assert!(!stderr(&o).contains("XDG_RUNTIME_DIR"), "nothing failed, so nothing may say error");
}

// ------------------------------------------------ 5. signals, 8. leftovers

/// No `.tmp` file anywhere under `dir`, every PNG decodes, and every CSV row
/// has as many fields as its header.
fn complete_files(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        assert!(!name.ends_with(".tmp"), "{name} left behind");
        if name.ends_with(".png") {
            lbm_scene::output::read_png_rgb(&e.path()).unwrap_or_else(|err| panic!("{name} does not decode: {err}"));
        }
        if name.ends_with(".gif") {
            let f =
                lbm_scene::output::read_gif(&e.path()).unwrap_or_else(|err| panic!("{name} does not decode: {err}"));
            assert!(!f.is_empty(), "{name} holds no frame");
        }
        if name.ends_with(".csv") {
            let text = std::fs::read_to_string(e.path()).unwrap();
            let mut lines = text.lines();
            let fields = lines.next().expect("a header").split(',').count();
            for l in lines {
                assert_eq!(l.split(',').count(), fields, "{name}: a short row {l:?}");
            }
            assert!(text.ends_with('\n'), "{name} ends mid-row");
        }
    }
}

/// SIGTERM lost every force row since the last flush (after 30 steps, no
/// forces.csv at all). Now it is handled as SIGINT: the step finishes, the
/// outputs are completed, exit 130.
#[test]
fn sigterm_keeps_complete_outputs() {
    let d = tmp("sigterm");
    let out = d.join("out");
    let text = scene(&[
        ("steps = 20", "steps = 100000"),
        ("every = 10, width", "every = 50, width"),
        ("forces = { every = 5 }", "forces = { every = 5 }\nanimation = { every = 25, width = 40, height = 24 }"),
    ]);
    let f = d.join("scene.toml");
    std::fs::write(&f, text).unwrap();
    let mut child = lbm().arg("run").arg(&f).args(["--out", out.to_str().unwrap()]).spawn().unwrap();
    // Until the first frame and some force rows exist (the run is going).
    let t0 = std::time::Instant::now();
    while !out.join("frame_000050.png").exists() && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let st = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(st.success());
    let status = child.wait().unwrap();
    println!("exit after SIGTERM: {status:?}");
    assert_eq!(status.code(), Some(130));
    let csv = std::fs::read_to_string(out.join("forces.csv")).expect("forces.csv written on SIGTERM");
    assert!(csv.lines().count() > 10, "force rows up to the signal (every 5 steps, at least 50 steps)");
    complete_files(&out);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("lbm-run.json")).unwrap()).unwrap();
    assert_eq!(m["state"], "interrupted");
    let gif = lbm_scene::output::read_gif(&out.join("animation.gif")).expect("the animation is complete");
    println!("animation.gif after SIGTERM: {} frames", gif.len());
    assert!(gif.len() >= 2, "frames at steps 25 and 50 at least");
}

/// A shorter rerun into the same folder left the older frames beside the
/// new CSV. Now the run manifest lists what a run wrote: a rerun clears
/// exactly those files, and a folder with run outputs that no manifest
/// lists is refused.
#[test]
fn a_rerun_never_mixes_two_runs_files() {
    let d = tmp("rerun");
    let out = d.join("out");
    let o = run_in(&d, &scene(&[("steps = 20", "steps = 30")]), "run", &["--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0));
    assert!(out.join("frame_000030.png").exists());
    let o = run_in(&d, &scene(&[("steps = 20", "steps = 10")]), "run", &["--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0));
    assert!(stderr(&o).contains("cleared"), "the rerun says it cleared the run before");
    let mut names: Vec<String> =
        std::fs::read_dir(&out).unwrap().flatten().map(|e| e.file_name().to_string_lossy().to_string()).collect();
    names.sort();
    println!("after the rerun: {names:?}");
    assert!(!out.join("frame_000030.png").exists(), "the older run's frames are gone");
    assert_eq!(names, ["forces.csv", "frame_000010.png", "lbm-run.json"]);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("lbm-run.json")).unwrap()).unwrap();
    assert_eq!(m["state"], "complete");
    assert_eq!(m["steps"], 10);
    let mut listed: Vec<String> =
        m["files"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect();
    listed.sort();
    assert_eq!(listed, ["forces.csv", "frame_000010.png"]);
    complete_files(&out);

    // Someone else's frames, no manifest: refused, untouched.
    let other = d.join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("frame_000001.png"), b"not ours").unwrap();
    let o = run_in(&d, &scene(&[("steps = 20", "steps = 2")]), "run", &["--out", other.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no lbm-run.json there lists"));
    assert_eq!(std::fs::read(other.join("frame_000001.png")).unwrap(), b"not ours");
}

// ------------------------------------------------ checkpoint and restart

/// Every output file of `dir` but the manifest and the checkpoint, with its bytes.
fn outputs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| (e.file_name().to_string_lossy().to_string(), e.path()))
        .filter(|(n, _)| n != "lbm-run.json" && n != "checkpoint.lbmck")
        .map(|(n, p)| (n, std::fs::read(p).unwrap()))
        .collect();
    v.sort();
    v
}

/// A run with frames, an animated GIF, forces and VTK output stopped by `signal` once its
/// frame at step `after` exists and resumed with `lbm resume` from its last
/// checkpoint (every `every` steps) writes the same files, byte for byte,
/// as the run that never stopped, on `backend`.
fn resume_reproduces(backend: &str, signal: &str, after: u64, every: u64) {
    let d = tmp(&format!("resume-{backend}-{signal}-{after}"));
    let text = scene(&[
        ("steps = 20", "steps = 40"),
        (
            "forces = { every = 5 }",
            "forces = { every = 5 }\nvtk = { every = 15 }\nanimation = { every = 5, width = 40, height = 24 }",
        ),
    ]);
    std::fs::write(d.join("scene.toml"), &text).unwrap();
    let straight = d.join("straight");
    let o = lbm()
        .arg("run")
        .arg(d.join("scene.toml"))
        .args(["--backend", backend, "--out", straight.to_str().unwrap()])
        .output()
        .unwrap();
    if backend == "gpu" && !o.status.success() {
        assert!(
            std::env::var("LBM_REQUIRE_GPU").map_or(true, |v| v != "1"),
            "LBM_REQUIRE_GPU=1 but --backend gpu failed"
        );
        return;
    }
    assert!(o.status.success(), "{}", stderr(&o));

    let cut = d.join("cut");
    let mut child = lbm()
        .arg("run")
        .arg(d.join("scene.toml"))
        .args(["--backend", backend, "--out", cut.to_str().unwrap(), "--checkpoint-every", &every.to_string()])
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while !cut.join(format!("frame_{after:06}.png")).exists() && t0.elapsed().as_secs() < 300 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let _ = Command::new("kill").args([&format!("-{signal}"), &child.id().to_string()]).status();
    let status = child.wait().unwrap();
    println!("{backend}: the cut run exited {status:?}");
    complete_files(&cut);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cut.join("lbm-run.json")).unwrap()).unwrap();
    println!("{backend}: manifest after the cut: state {}, steps {}", m["state"], m["steps"]);

    let o = lbm().arg("resume").arg(&cut).output().unwrap();
    println!("{backend}: lbm resume: {:?}\n{}", o.status.code(), stderr(&o));
    assert!(o.status.success());
    let (a, b) = (outputs(&straight), outputs(&cut));
    let names = |v: &[(String, Vec<u8>)]| v.iter().map(|x| x.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b), "{backend}: the same files");
    for ((n, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{backend}: {n} differs between the straight and the resumed run");
    }
    println!("{backend}: {} files identical byte for byte", a.len());
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cut.join("lbm-run.json")).unwrap()).unwrap();
    assert_eq!(m["state"], "complete");
    assert_eq!(m["steps"], 40);
}

#[test]
fn a_killed_run_resumes_to_the_same_files_on_the_cpu() {
    resume_reproduces("cpu", "TERM", 20, 20);
    resume_reproduces("cpu", "INT", 10, 10);
    resume_reproduces("cpu", "TERM", 30, 10);
}

#[test]
fn a_killed_run_resumes_to_the_same_files_on_the_gpu() {
    resume_reproduces("gpu", "TERM", 20, 20);
}

/// A checkpoint is refused when the scene changed, and when the file is
/// damaged (a flipped byte, a truncation): exit 2, the reason named.
#[test]
fn resume_refuses_another_scene_and_a_damaged_checkpoint() {
    let d = tmp("resume-bad");
    let f = d.join("scene.toml");
    std::fs::write(&f, scene(&[])).unwrap();
    let out = d.join("out");
    let o =
        lbm().arg("run").arg(&f).args(["--out", out.to_str().unwrap(), "--checkpoint-every", "10"]).output().unwrap();
    assert!(o.status.success());
    let ck = out.join("checkpoint.lbmck");
    let good = std::fs::read(&ck).unwrap();

    std::fs::write(&f, scene(&[("viscosity = 0.03", "viscosity = 0.031")])).unwrap();
    let o = lbm().arg("resume").arg(&out).output().unwrap();
    println!("changed scene: {:?} {}", o.status.code(), stderr(&o));
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("another scene"));
    std::fs::write(&f, scene(&[])).unwrap();

    let mut flipped = good.clone();
    let at = flipped.len() / 2;
    flipped[at] ^= 1;
    std::fs::write(&ck, &flipped).unwrap();
    let o = lbm().arg("resume").arg(&out).output().unwrap();
    println!("flipped byte: {:?} {}", o.status.code(), stderr(&o));
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("checksum"));

    std::fs::write(&ck, &good[..good.len() - 100]).unwrap();
    let o = lbm().arg("resume").arg(&out).output().unwrap();
    println!("truncated: {:?} {}", o.status.code(), stderr(&o));
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("checksum") || stderr(&o).contains("truncated"));

    let o = lbm().arg("resume").arg(&d).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "a folder without a manifest");
}
