//! `lbm stability`: the quick map runs, flags what physics says must fail,
//! passes what must pass, keeps the one-way refined coarse grid identical to
//! the uniform one, and has its two-way, filtered and nested rows; bad flags
//! are named and leave nothing on disk.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn lbm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lbm"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lbm-stability-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Splits one CSV line, honouring double-quoted fields.
fn split_csv(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quoted, mut chars) = (Vec::new(), String::new(), false, line.chars().peekable());
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    out.push(cur);
    out
}

fn read_csv(path: &Path) -> Vec<HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head = split_csv(lines.next().unwrap());
    lines
        .map(|l| {
            let f = split_csv(l);
            assert_eq!(f.len(), head.len(), "row with {} fields, header {}: {l}", f.len(), head.len());
            head.iter().cloned().zip(f).collect()
        })
        .collect()
}

#[test]
fn quick_map_flags_the_known_cases() {
    let out = tmp("quick").join("docs");
    let t0 = std::time::Instant::now();
    let o = lbm().args(["stability", "--quick", "--out"]).arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    println!("{err}\n--quick took {:.1} s", t0.elapsed().as_secs_f64());
    assert!(o.status.success(), "lbm stability --quick failed");
    let rows = read_csv(&out.join("stability.csv"));
    // The whole-map grids: uniform, one-way n = 2 and 4, two-way n = 2 and 4;
    // the frontier grids run at some cells of the two-way n = 2 map.
    const FULL: [&str; 5] = ["uniform", "n2", "n4", "n2-two-way", "n4-two-way"];
    const FRONTIER: [&str; 2] = ["n2-two-way-filter", "n2x2-two-way"];
    let key = |r: &HashMap<String, String>| format!("{} {} {} {}", r["model"], r["grid"], r["tau"], r["u"]);
    let by: HashMap<String, &HashMap<String, String>> = rows.iter().map(|r| (key(r), r)).collect();
    assert_eq!(by.len(), rows.len(), "a (model, grid, tau, u) appears twice");
    for m in ["bgk", "trt", "regularized"] {
        for g in FULL {
            // 2 tau x 2 u each.
            let n = rows.iter().filter(|r| r["model"] == m && r["grid"] == g).count();
            assert_eq!(n, 4, "{m} {g}: {n} rows");
        }
        for g in FRONTIER {
            // One or two cells per u column, plus at most the largest-Re cell; each one a two-way n = 2 cell.
            let cells: Vec<_> = rows.iter().filter(|r| r["model"] == m && r["grid"] == g).collect();
            println!("{m} {g}: {} frontier cells", cells.len());
            assert!((2..=4).contains(&cells.len()), "{m} {g}: {} rows", cells.len());
        }
    }
    let known =
        |r: &&HashMap<String, String>| FULL.contains(&r["grid"].as_str()) || FRONTIER.contains(&r["grid"].as_str());
    assert_eq!(rows.iter().filter(known).count(), rows.len(), "a grid the test does not know");
    // Every row has its numbers: finite, and the layout columns say what the grid is.
    for r in &rows {
        let wall: f64 = r["wall_s"].parse().unwrap();
        let re: f64 = r["reynolds"].parse().unwrap();
        assert!(wall.is_finite() && wall >= 0.0 && re.is_finite() && re > 0.0, "{}: {r:?}", key(r));
        if r["stable"] == "true" {
            let mach: f64 = r["max_mach"].parse().unwrap();
            assert!(mach.is_finite() && mach > 0.0 && mach < 1.0, "{}: max Mach {mach}", key(r));
        } else {
            let v: f64 = r["value"].parse().unwrap();
            assert!(!v.is_nan() || r["check"] == "nan", "{}: value {v}", key(r));
        }
        let (coupling, levels) = match r["grid"].as_str() {
            "uniform" => ("", "0"),
            "n2" | "n4" => ("one-way", "1"),
            "n2x2-two-way" => ("two-way", "2"),
            _ => ("two-way", "1"),
        };
        assert_eq!((r["coupling"].as_str(), r["levels"].as_str()), (coupling, levels), "{}", key(r));
        assert_eq!(r["filter"] == "true", r["grid"] == "n2-two-way-filter", "{}", key(r));
        if r["grid"] == "n2x2-two-way" {
            assert_eq!(r["ratio"], "4");
        }
    }
    let get = |m: &str, g: &str, tau: &str, u: &str| by[&format!("{m} {g} {tau} {u}")];
    for m in ["bgk", "trt", "regularized"] {
        for g in FULL {
            // tau = 0.8 (tau_f 1.1 and 1.7), u = 0.05: Mach 0.09, Reynolds number
            // 0.05 * 6 / 0.1 = 3 on the sphere; every operator is stable there.
            let easy = get(m, g, "0.8", "0.05");
            println!("{m} {g} tau 0.8 u 0.05: stable {}, max Mach {}", easy["stable"], easy["max_mach"]);
            assert_eq!(easy["stable"], "true", "{m} {g}: the easy case failed: {easy:?}");
        }
        // Uniform runs have no patch to blame.
        assert_ne!(get(m, "uniform", "0.5001", "0.3")["failed_grid"], "patch0");
    }
    for g in FULL {
        // BGK at tau = 0.5001 (nu = 3.3e-5) and Mach 0.52 after an impulsive
        // start: grid Reynolds number 3 u / (tau - 1/2) = 9000. Far outside
        // BGK's range; the first check (step 50) must stop it.
        let hard = get("bgk", g, "0.5001", "0.3");
        println!(
            "bgk {g} tau 0.5001 u 0.3: stable {}, stopped at {} ({})",
            hard["stable"], hard["stop_step"], hard["check"]
        );
        assert_eq!(hard["stable"], "false");
        assert!(hard["stop_step"].parse::<u64>().unwrap() <= 50);
    }
    // One-way coupling: the coarse grid never reads a patch, so where a one-way
    // run was stopped by its coarse grid, it is the uniform run's stop, to the
    // bit. (Not so for the two-way rows: their coarse grid takes the patch's state.)
    let mut compared = 0;
    for r in rows.iter().filter(|r| r["coupling"] == "one-way" && r["failed_grid"] == "coarse") {
        let u = get(&r["model"], "uniform", &r["tau"], &r["u"]);
        for c in ["stop_step", "cell_x", "cell_y", "cell_z", "check", "value"] {
            assert_eq!(r[c], u[c], "{}: refined and uniform coarse grids differ in {c}", key(r));
        }
        compared += 1;
    }
    println!("{compared} one-way runs stopped by the coarse grid, all identical to the uniform run");
    assert!(compared >= 6, "the BGK/TRT/regularised tau 0.5001 u 0.3 cases alone give 6");
    let md = std::fs::read_to_string(out.join("stability.md")).unwrap();
    for m in ["BGK", "TRT", "regularised"] {
        for g in [
            "uniform",
            "patch n = 2",
            "patch n = 4",
            "two-way n = 2",
            "two-way n = 4",
            "two-way n = 2, filtered",
            "two-way nested n = 2 + 2",
        ] {
            assert!(md.contains(&format!("### {m}, {g} (")), "no table for {m}, {g}");
        }
    }
    for section in ["## Frontier rows", "**Lagrava's filter on vs off**", "- **two-way n = 2** (whole map)"] {
        assert!(md.contains(section), "no {section} in the md");
    }
    assert!(md.contains("lbm stability --quick"), "the md must name its command");
    let (w, h, _) = lbm_scene::output::read_png_rgb(&out.join("img/stability.png")).unwrap();
    println!("png {w}x{h}");
    assert!(w >= 900 && h >= 600);
    assert!(!out.join("stability.md.tmp").exists() && !out.join("img/stability.png.tmp").exists());
}

#[test]
fn bad_flags_are_named_and_write_nothing() {
    let d = tmp("bad");
    let out = d.join("docs");
    for (args, flag) in [
        (vec!["--steps", "0"], "--steps"),
        (vec!["--jobs", "0"], "--jobs"),
        (vec!["--steps", "many"], "--steps"),
        (vec!["--jobs", "two"], "--jobs"),
    ] {
        let o = lbm().arg("stability").args(&args).arg("--out").arg(&out).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        println!("{args:?}: {err}");
        assert!(!o.status.success(), "{args:?} was accepted");
        assert!(err.contains(flag) && err.contains(args[1]), "{args:?}: message must name {flag} and the value");
        assert!(!out.exists(), "{args:?} created the output folder");
    }
    let file = d.join("a_file");
    std::fs::write(&file, "x").unwrap();
    let o = lbm().args(["stability", "--quick", "--out"]).arg(&file).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    println!("--out a_file: {err}");
    assert!(!o.status.success() && err.contains("--out") && err.contains("not a folder"));
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
}
