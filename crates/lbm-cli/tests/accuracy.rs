//! `lbm accuracy --quick`: the three outputs, the CSV's rows, and fitted
//! convergence orders that a correct solver must produce. GPU rows are
//! checked when an adapter opened (with `LBM_REQUIRE_GPU=1`, as in CI, the
//! command itself fails without one).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn lbm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lbm"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lbm-accuracy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The `--quick` resolutions (`resolutions` in lbm-studies' `src/accuracy/runner.rs`).
const QUICK: [(&str, &[usize]); 4] =
    [("shear-wave", &[8, 16, 32]), ("taylor-green", &[8, 16]), ("channel", &[4, 8]), ("sphere", &[2, 3])];
const LAYOUTS: [&str; 6] =
    ["coarse", "fine", "patch-populations", "patch-moments", "patch-two-way", "two-level-two-way"];

struct Row {
    case: String,
    layout: String,
    device: String,
    res: usize,
    h: f64,
    error: f64,
    reference: bool,
    cd: Option<f64>,
    error_outside: Option<f64>,
}

fn read_csv(path: &Path) -> Vec<Row> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    let (c, l, d, r, h, e, rf, cd, eo) = (
        col("case"),
        col("layout"),
        col("device"),
        col("resolution"),
        col("h"),
        col("error"),
        col("reference"),
        col("cd"),
        col("error_outside_patch"),
    );
    lines
        .map(|line| {
            let v: Vec<&str> = line.split(',').collect();
            assert_eq!(v.len(), head.len(), "ragged line {line}");
            Row {
                case: v[c].into(),
                layout: v[l].into(),
                device: v[d].into(),
                res: v[r].parse().unwrap(),
                h: v[h].parse().unwrap(),
                error: v[e].parse().unwrap(),
                reference: v[rf] == "true",
                cd: v[cd].parse().ok(),
                error_outside: v[eo].parse().ok(),
            }
        })
        .collect()
}

/// Fitted orders from the document's table: (case, layout) -> [CPU f32, CPU f64, GPU f32].
fn orders(md: &str) -> BTreeMap<(String, String), [Option<f64>; 3]> {
    let sec = md.split("## Convergence orders").nth(1).expect("a convergence-order section");
    let mut m = BTreeMap::new();
    for line in sec.lines().skip_while(|l| !l.starts_with("|---")).skip(1).take_while(|l| l.starts_with('|')) {
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        let num = |s: &str| s.split_whitespace().next().and_then(|x| x.parse::<f64>().ok());
        m.insert((cells[0].to_string(), cells[1].to_string()), [num(cells[2]), num(cells[3]), num(cells[4])]);
    }
    m
}

/// Least-squares slope of log(error) on log(h).
fn slope(pts: &[(f64, f64)]) -> f64 {
    let n = pts.len() as f64;
    let (mx, my) = (pts.iter().map(|p| p.0.ln()).sum::<f64>() / n, pts.iter().map(|p| p.1.ln()).sum::<f64>() / n);
    let sxy: f64 = pts.iter().map(|p| (p.0.ln() - mx) * (p.1.ln() - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0.ln() - mx).powi(2)).sum();
    sxy / sxx
}

#[test]
fn quick_run_writes_outputs_with_second_order_convergence() {
    let d = tmp("quick");
    let out = d.join("docs");
    let t = std::time::Instant::now();
    let o = lbm().args(["accuracy", "--quick", "--out"]).arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    println!("{err}");
    println!("lbm accuracy --quick took {:.1} s", t.elapsed().as_secs_f64());
    assert!(o.status.success(), "lbm accuracy --quick failed");
    assert!(err.contains("where the time went"), "no time breakdown printed");

    let (md_p, csv_p, png_p) = (out.join("accuracy.md"), out.join("accuracy.csv"), out.join("img/accuracy.png"));
    for p in [&md_p, &csv_p, &png_p] {
        assert!(p.is_file(), "{} not written", p.display());
    }
    let (width, height, rgb) = lbm_scene::output::read_png_rgb(&png_p).expect("a readable PNG");
    let dark = rgb.chunks_exact(3).filter(|p| p.iter().all(|&c| c < 128)).count();
    println!("figure {width}x{height}, {dark} dark pixels");
    assert!(width >= 800 && height >= 600);
    // Axes, labels and legend are drawn: far more than a few dark pixels.
    assert!(dark > 5000, "the figure looks empty ({dark} dark pixels)");
    let leftovers: Vec<_> = walk(&out).into_iter().filter(|p| p.to_string_lossy().ends_with(".tmp")).collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");

    // Rows: every case, layout and CPU precision at each quick resolution.
    let rows = read_csv(&csv_p);
    for (case, res) in QUICK {
        for layout in LAYOUTS {
            for device in ["cpu-f32", "cpu-f64"] {
                let mut got: Vec<usize> = rows
                    .iter()
                    .filter(|r| r.case == case && r.layout == layout && r.device == device)
                    .map(|r| r.res)
                    .collect();
                got.sort();
                assert_eq!(got, res, "{case} {layout} {device}: resolutions");
            }
        }
    }
    let refs: Vec<&Row> = rows.iter().filter(|r| r.reference).collect();
    assert_eq!(refs.len(), 1, "one reference run");
    assert!(refs[0].case == "sphere" && refs[0].layout == "fine" && refs[0].device == "cpu-f32" && refs[0].res == 3);
    for r in &rows {
        assert!(r.error.is_finite() && r.error >= 0.0, "{} {} {}: error {}", r.case, r.layout, r.res, r.error);
        assert!(r.reference || r.error > 0.0, "{} {} {}: zero error off the reference", r.case, r.layout, r.res);
        // The sphere has a drag coefficient, nothing else has; the analytic
        // cases have an error outside the patch box, the sphere has not.
        assert_eq!(r.cd.is_some(), r.case == "sphere");
        assert_eq!(r.error_outside.is_some(), r.case != "sphere");
        if let Some(e) = r.error_outside {
            assert!(e.is_finite() && e > 0.0, "{} {} {}: error outside the patch {e}", r.case, r.layout, r.res);
        }
        // h is the finest spacing: 1/res, 1/(2 res) with a ratio-2 grid, 1/(4 res) with two levels.
        let ratio = match r.layout.as_str() {
            "coarse" => 1.0,
            "two-level-two-way" => 4.0,
            _ => 2.0,
        };
        assert!((r.h * ratio * r.res as f64 - 1.0).abs() < 1e-6, "{} {} {}: h {}", r.case, r.layout, r.res, r.h);
        if let Some(cd) = r.cd {
            // Order of magnitude only: --quick sphere runs are 2-3 cells across and far from steady.
            assert!(cd > 0.5 && cd < 50.0, "sphere C_d {cd}");
        }
    }

    // Orders. BGK on smooth solutions with half-way bounce-back is second
    // order in space (diffusive scaling). The window [1.5, 2.5] allows for
    // the quick resolutions being pre-asymptotic (k h up to 0.8 for N = 8,
    // h = 4 cells across the channel) and for fits over two or three points;
    // a first-order error (wrong rescaling, a half-cell wall shift, a time
    // level off by one) gives about 1.
    let md = std::fs::read_to_string(&md_p).unwrap();
    let fit = orders(&md);
    let window = 1.5..=2.5;
    let checks: Vec<(&str, &str, &str, &str)> = vec![
        ("shear wave", "uniform coarse", "shear-wave", "coarse"),
        ("shear wave", "uniform fine (n = 2)", "shear-wave", "fine"),
        ("shear wave", "coarse + patch, paper (populations)", "shear-wave", "patch-populations"),
        ("shear wave", "coarse + patch, moments", "shear-wave", "patch-moments"),
        ("force-driven channel", "uniform coarse", "channel", "coarse"),
        ("force-driven channel", "uniform fine (n = 2)", "channel", "fine"),
    ];
    for (case, layout, key, lkey) in checks {
        let [o32, o64, _] = fit.get(&(case.to_string(), layout.to_string())).copied().unwrap_or_else(|| {
            panic!("no order for {case} / {layout} in the document");
        });
        let o64 = o64.expect("a CPU f64 order");
        let o32 = o32.map_or("-".to_string(), |v| format!("{v:.2}"));
        println!("{case}, {layout}: order CPU f64 {o64:.2}, CPU f32 {o32} (window [1.5, 2.5])");
        assert!(window.contains(&o64), "{case} {layout}: order {o64} outside [1.5, 2.5]");
        // The document's fit is the fit of the CSV's points (to its 2 printed decimals).
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.case == key && r.layout == lkey && r.device == "cpu-f64")
            .map(|r| (r.h, r.error))
            .collect();
        let mine = slope(&pts);
        assert!((mine - o64).abs() < 0.006, "{case} {layout}: document says {o64}, the CSV's points give {mine}");
    }
    // Refinement on the shear wave: the patch's interface planes x = N/4 and
    // 3N/4 lie on coarse nodes and the wave does not vary in y or z, so the
    // trilinear interpolation adds no error there; the patch gets the coarse
    // solution at its faces and resolves the inside twice finer, so it must
    // do no worse than the coarse grid, and the uniform fine grid better.
    for &n in QUICK[0].1 {
        let e = |layout: &str| {
            rows.iter()
                .find(|r| r.case == "shear-wave" && r.layout == layout && r.device == "cpu-f64" && r.res == n)
                .unwrap()
                .error
        };
        println!(
            "shear wave N = {n}: coarse {:.4e}, patch {:.4e}, fine {:.4e}",
            e("coarse"),
            e("patch-populations"),
            e("fine")
        );
        assert!(e("patch-populations") <= e("coarse") && e("fine") < e("coarse"));
    }

    // The two-way rows: the goal check is in the document, each of its
    // comparisons with a verdict, and every two-way and two-level error and
    // drag finite (checked above); the uniform flow a two-way patch must not
    // disturb is not these cases, so no bound on their size here.
    let goal = md.split("## Goal check").nth(1).expect("a goal-check section");
    let goal = goal.split("\n## ").next().unwrap();
    for what in ["velocity error near the sphere", "| C_d |", "| wall time |", "shear wave", "force-driven channel"] {
        assert!(goal.contains(what), "goal check lacks {what}:\n{goal}");
    }
    let verdicts = goal.matches("**met**").count() + goal.matches("**missed**").count();
    assert!(verdicts >= 6, "goal check: {verdicts} verdicts:\n{goal}");
    for layout in ["coarse + patch, two-way", "coarse + two levels, two-way"] {
        assert!(fit.keys().any(|(_, l)| l == layout), "no order for {layout}");
    }

    // GPU rows, when the GPU ran: the same errors as the CPU in f32. At these
    // sizes the discretisation error is 5e-3 or more and f32 round-off over
    // a few hundred steps below 1e-5 of the amplitude, so 1e-3 (relative)
    // leaves room for a different order of summation, not for a different scheme.
    let gpu: Vec<&Row> = rows.iter().filter(|r| r.device == "gpu-f32").collect();
    let required = std::env::var("LBM_REQUIRE_GPU").is_ok_and(|v| v == "1");
    if gpu.is_empty() {
        assert!(!required, "LBM_REQUIRE_GPU=1 but no GPU rows");
        println!("no GPU rows: {}", md.lines().find(|l| l.contains("GPU:")).unwrap_or(""));
        return;
    }
    let mut n = 0;
    for g in gpu.iter().filter(|g| g.case == "shear-wave") {
        let c = rows
            .iter()
            .find(|r| r.case == g.case && r.layout == g.layout && r.res == g.res && r.device == "cpu-f32")
            .unwrap();
        let rel = (g.error / c.error - 1.0).abs();
        println!(
            "shear wave {} N = {}: GPU {:.6e}, CPU f32 {:.6e}, rel {rel:.2e} (tolerance 1e-3)",
            g.layout, g.res, g.error, c.error
        );
        assert!(rel < 1e-3);
        n += 1;
    }
    assert!(n >= 4, "GPU shear-wave rows: {n}");
}

fn walk(d: &Path) -> Vec<PathBuf> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(d).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            v.extend(walk(&p));
        } else {
            v.push(p);
        }
    }
    v
}

#[test]
fn bad_flags_name_the_flag_and_write_nothing() {
    let d = tmp("flags");
    let out = d.join("docs");
    let o =
        lbm().args(["accuracy", "--quick", "--cases", "shear-wave,vortex-street", "--out"]).arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    println!("{err}");
    assert!(!o.status.success());
    assert!(err.contains("--cases") && err.contains("vortex-street"), "{err}");
    assert!(!out.exists(), "a rejected command created its output folder");

    // --resolutions: one case only, and each resolution one the case can run.
    for (cases, res, words) in [
        ("sphere,channel", "5,7", "exactly one case"),
        ("shear-wave", "8,12", "N = 12 for the shear wave: must be a multiple of 8"),
        ("sphere", "1,3", "D = 1 for the flow past a sphere: must be at least 2"),
    ] {
        let o = lbm()
            .args(["accuracy", "--quick", "--no-gpu", "--cases", cases, "--resolutions", res, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        println!("{err}");
        assert_eq!(o.status.code(), Some(2), "{cases} / {res}");
        assert!(err.contains("--resolutions") && err.contains(res) && err.contains(words), "{err}");
        assert!(!out.exists(), "a rejected command created its output folder");
    }

    // --magic: positive and finite, and only with TRT.
    for (args, words) in [
        (&["--collision", "trt", "--magic=-1"][..], "--magic = -1: the TRT magic parameter must be positive"),
        (&["--collision", "trt", "--magic", "inf"][..], "--magic = inf: the TRT magic parameter must be positive"),
        (&["--magic", "0.25"][..], "--magic = 0.25: only with --collision trt, not bgk"),
        (&["--collision", "regularized", "--magic", "0.25"][..], "only with --collision trt, not regularized"),
    ] {
        let o = lbm()
            .args(["accuracy", "--quick", "--no-gpu", "--cases", "shear-wave"])
            .args(args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        println!("{err}");
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(err.contains(words), "{args:?}: {err}");
        assert!(!out.exists(), "a rejected command created its output folder");
    }

    let file = d.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let o = lbm().args(["accuracy", "--quick", "--no-gpu", "--out"]).arg(&file).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    println!("{err}");
    assert_eq!(o.status.code(), Some(2));
    assert!(err.contains("--out") && err.contains("not a folder"), "{err}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
}

/// `--collision trt` reaches every grid: the shear wave's errors move off
/// BGK's (the same tau, another operator: TRT's antisymmetric rate changes
/// the wave's truncation error, not its viscosity), every configuration
/// still converges at least at second order, and the document names the
/// operator and its Lambda. Bounds: an error that moved by less than 1e-6
/// relative would be rounding, i.e. the flag changed nothing; 1.5 is the
/// lower end of the window the quick BGK run is held to above (a
/// first-order defect gives about 1). There is no upper end: at Lambda 1/4
/// this wave's TRT error falls faster than h^2 over the quick resolutions
/// (measured: order 5.8 on the uniform grid), so a window fitted to BGK
/// would not say anything about TRT.
#[test]
fn the_collision_flag_reaches_every_grid() {
    let d = tmp("collision");
    let run = |extra: &[&str], name: &str| {
        let out = d.join(name);
        let o = lbm()
            .args(["accuracy", "--quick", "--no-gpu", "--cases", "shear-wave", "--devices", "cpu-f64"])
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
        (read_csv(&out.join("accuracy.csv")), std::fs::read_to_string(out.join("accuracy.md")).unwrap())
    };
    let (bgk, bgk_md) = run(&[], "bgk");
    let (trt, trt_md) = run(&["--collision", "trt", "--magic", "0.25"], "trt");
    assert!(bgk_md.contains("All cases are D3Q19 BGK with Guo forcing"), "{bgk_md}");
    assert!(
        trt_md.contains("All cases are D3Q19 TRT") && trt_md.contains("Lambda = (tau+ - 1/2)(tau- - 1/2) = 0.250000")
    );
    assert_eq!(bgk.len(), trt.len());
    for layout in LAYOUTS {
        let pick = |rows: &[Row]| -> Vec<(f64, f64)> {
            rows.iter().filter(|r| r.layout == layout).map(|r| (r.h, r.error)).collect()
        };
        let (b, t) = (pick(&bgk), pick(&trt));
        assert_eq!(b.len(), 3, "{layout}");
        for (x, y) in b.iter().zip(&t) {
            let moved = (y.1 - x.1).abs() / x.1;
            println!("{layout} h = {:.4}: BGK {:.4e}, TRT {:.4e} ({moved:.2e} relative)", x.0, x.1, y.1);
            assert!(moved > 1e-6, "{layout} h = {}: TRT gave BGK's error {:.6e}", x.0, x.1);
        }
        let p = slope(&t);
        println!("{layout}: TRT order {p:.2} (at least 1.5)");
        assert!(p >= 1.5, "{layout}: TRT order {p:.2} below 1.5");
    }
}
