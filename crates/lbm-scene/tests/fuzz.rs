//! A property-based fuzzer of scene files: a scene that uses every section
//! (and the three shipped Fig. scenes) mutated at random, several edits per
//! case: a value replaced by one of another type or an extreme one (0,
//! negative, huge, NaN, infinities, empty strings and arrays, wrong-length
//! arrays, tables), a key deleted, an unknown key added. Each case must
//! either be refused with problems that each name a key (the CLI's exit 2),
//! or check, fit the memory budget, and run a few steps on the CPU ending
//! in `Ok` or an `Err` (exit 1): never a panic. A panic inside anything is
//! a failed case, and proptest shrinks it to a smallest scene.
//!
//! `PROPTEST_CASES` sets the number of cases (CI: the default below, 2,000;
//! docs/scenes.md records a 100,000-case run).

use lbm_core::cpu::CpuBackend;
use lbm_core::lattice::D3Q19;
use lbm_scene::{Pipeline, Scene, budget};
use std::sync::atomic::{AtomicUsize, Ordering};

use proptest::prelude::*;
use toml::Value;

/// Every section, small enough to run in milliseconds.
const FULL: &str = r#"
steps = 4
backend = "cpu"
[domain]
size = [16, 10, 10]
[fluid]
viscosity = 0.05
check_every = 2
force = [0.0, 0.0, 0.0]
[boundaries]
x_min = { type = "inlet", velocity = [0.04, 0.0, 0.0] }
x_max = { type = "pressure_outlet", rho = 1.0 }
y_min = { type = "wall" }
y_max = { type = "wall", velocity = [0.01, 0.0, 0.0] }
z_min = { type = "periodic" }
z_max = { type = "periodic" }
[[obstacles]]
shape = "sphere"
center = [6.0, 5.0, 5.0]
radius = 1.5
velocity = [0.01, 0.0, 0.0]
[[obstacles]]
shape = "box"
min = [11.0, 2.0, 2.0]
max = [12.0, 4.0, 4.0]
[[patches]]
dims = [13, 11, 11]
ratio = 2
follow = 0
offset = [0.0, 0.0, 0.0]
coupling = "two-way"
filter = true
start = 1
stop = 4
[smoke]
sources = [{ shape = "box", min = [0.0, 3.0, 3.0], max = [1.0, 7.0, 7.0], density = 1.0 }]
blend_width = 2.0
[vorticity]
strength = 0.01
[output]
png = { every = 2, width = 16, height = 12, extinction = 1.0, camera = { fov = 40.0 }, light = { intensity = 1.0 } }
forces = { every = 1 }
probes = { every = 2, points = [[3.0, 5.0, 5.0]] }
"#;

/// Replacement values: other types and the extremes.
fn value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Integer(0)),
        Just(Value::Integer(1)),
        Just(Value::Integer(-1)),
        Just(Value::Integer(3)),
        Just(Value::Integer(100)),
        Just(Value::Integer(1 << 40)),
        Just(Value::Integer(i64::MAX)),
        Just(Value::Integer(i64::MIN)),
        Just(Value::Float(0.0)),
        Just(Value::Float(-0.0)),
        Just(Value::Float(0.5)),
        Just(Value::Float(0.05)),
        Just(Value::Float(-0.05)),
        Just(Value::Float(0.7)),
        Just(Value::Float(1e-300)),
        Just(Value::Float(1e300)),
        Just(Value::Float(f64::NAN)),
        Just(Value::Float(f64::INFINITY)),
        Just(Value::Float(f64::NEG_INFINITY)),
        (-50.0f64..50.0).prop_map(Value::Float),
        (0i64..64).prop_map(Value::Integer),
        Just(Value::String(String::new())),
        Just(Value::String("gpu".into())),
        Just(Value::String("one-way".into())),
        Just(Value::String("sphere".into())),
        Just(Value::String("inlet".into())),
        Just(Value::Boolean(true)),
    ];
    leaf.prop_recursive(2, 8, 4, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..5).prop_map(Value::Array),
            prop::collection::vec(("[a-z_]{1,8}", inner), 0..3).prop_map(|kv| Value::Table(kv.into_iter().collect())),
        ]
    })
}

/// One edit: the `k`-th value in document order replaced, deleted, or given
/// an unknown sibling key.
#[derive(Clone, Debug)]
enum Edit {
    Replace(usize, Value),
    Delete(usize),
    Unknown(usize, String),
    /// A number scaled (type kept): in range, at the edge, or past it.
    Scale(usize, f64),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        6 => (any::<usize>(), value()).prop_map(|(k, v)| Edit::Replace(k, v)),
        2 => any::<usize>().prop_map(Edit::Delete),
        1 => (any::<usize>(), "[a-z]{1,6}").prop_map(|(k, s)| Edit::Unknown(k, s)),
        6 => (any::<usize>(), prop::sample::select(vec![0.0, 0.5, 0.9, 1.1, 2.0, 10.0, -1.0]))
            .prop_map(|(k, f)| Edit::Scale(k, f)),
    ]
}

/// Counts the values of `v` (depth-first) and applies `f` to the `k`-th
/// (modulo the count) with its parent container.
fn nth_slot(v: &mut Value, k: &mut usize, e: &Edit) -> bool {
    match v {
        Value::Table(t) => {
            let keys: Vec<String> = t.keys().cloned().collect();
            for key in keys {
                if *k == 0 {
                    match e {
                        Edit::Replace(_, new) => {
                            t.insert(key, new.clone());
                        }
                        Edit::Delete(_) => {
                            t.remove(&key);
                        }
                        Edit::Unknown(_, name) => {
                            t.insert(format!("{name}_unknown"), Value::Integer(1));
                        }
                        Edit::Scale(_, f) => scale(t.get_mut(&key).expect("a key of the table"), *f),
                    }
                    return true;
                }
                *k -= 1;
                if nth_slot(t.get_mut(&key).expect("a key of the table"), k, e) {
                    return true;
                }
            }
            false
        }
        Value::Array(a) => {
            for i in 0..a.len() {
                if *k == 0 {
                    match e {
                        Edit::Replace(_, new) => a[i] = new.clone(),
                        Edit::Delete(_) => {
                            a.remove(i);
                        }
                        Edit::Unknown(..) => a.push(Value::Integer(7)),
                        Edit::Scale(_, f) => scale(&mut a[i], *f),
                    }
                    return true;
                }
                *k -= 1;
                if nth_slot(&mut a[i], k, e) {
                    return true;
                }
            }
            false
        }
        _ => false,
    }
}

/// Multiplies a number (or every number of an array) by `f`, keeping its type.
fn scale(v: &mut Value, f: f64) {
    match v {
        Value::Integer(i) => *i = (*i as f64 * f).round() as i64,
        Value::Float(x) => *x *= f,
        Value::Array(a) => a.iter_mut().for_each(|x| scale(x, f)),
        _ => {}
    }
}

fn count(v: &Value) -> usize {
    match v {
        Value::Table(t) => t.values().map(|x| 1 + count(x)).sum(),
        Value::Array(a) => a.iter().map(|x| 1 + count(x)).sum(),
        _ => 0,
    }
}

fn apply(base: &str, edits: &[Edit]) -> String {
    let mut v: Value = toml::from_str(base).expect("the base scenes parse");
    for e in edits {
        let n = count(&v).max(1);
        let mut k = match e {
            Edit::Replace(k, _) | Edit::Delete(k) | Edit::Unknown(k, _) | Edit::Scale(k, _) => k % n,
        };
        nth_slot(&mut v, &mut k, e);
    }
    toml::to_string(&v).unwrap_or_default()
}

/// Cases refused, checked but not run (too large), run to the end, run into an error.
static OUTCOMES: [AtomicUsize; 4] = [const { AtomicUsize::new(0) }; 4];

fn tally(k: usize) {
    OUTCOMES[k].fetch_add(1, Ordering::Relaxed);
    let n: usize = OUTCOMES.iter().map(|c| c.load(Ordering::Relaxed)).sum();
    if n.is_multiple_of(1000) {
        let c: Vec<usize> = OUTCOMES.iter().map(|c| c.load(Ordering::Relaxed)).collect();
        println!(
            "{n} cases: {} refused, {} checked but too large to run, {} ran, {} ran into an error",
            c[0], c[1], c[2], c[3]
        );
    }
}

/// Checks the scene; if it checks and its budget is small, runs it on the
/// CPU for at most 4 steps. `Err` is fine at either stage; a panic is not.
fn exercise(text: &str) -> Result<(), TestCaseError> {
    // A check that takes seconds is a defect too (the fuzzer found one that
    // took hours: a 2^40 ratio's render spacing searched one step at a time).
    let t = std::time::Instant::now();
    let checked = Scene::from_toml(text);
    prop_assert!(t.elapsed().as_secs_f64() < 2.0, "the check took {:?}", t.elapsed());
    let scene = match checked {
        Ok(s) => s,
        Err(e) => {
            tally(0);
            prop_assert!(!e.problems.is_empty(), "a refusal lists its problems");
            for p in &e.problems {
                prop_assert!(!p.key.is_empty(), "a problem without a key: {p}");
                prop_assert!(p.to_string().contains(&p.key), "the message names its key: {p}");
                for debug in ["Sphere {", "Cuboid {", "FaceDef {", "Some("] {
                    prop_assert!(!p.to_string().contains(debug), "Rust debug text in {p}");
                }
            }
            return Ok(());
        }
    };
    let bytes: u128 = budget::estimate(&scene).iter().map(|i| i.bytes).sum();
    if bytes > 64 << 20 || scene.coarse.dims.cells() > 40_000 {
        tally(1);
        return Ok(());
    }
    let mut s = scene;
    s.steps = s.steps.min(4);
    // Frames as small as the renderer allows: the stages all run, in a
    // fraction of the time of a 512x512 frame.
    if let Some(p) = s.png.as_mut() {
        p.camera.width = p.camera.width.min(24);
        p.camera.height = p.camera.height.min(16);
    }
    s.out_dir = std::env::temp_dir().join(format!("lbm-fuzz-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&s.out_dir);
    if s.prepare_output().is_err() {
        tally(3);
        return Ok(());
    }
    let mut failed = true;
    if let Ok(mut p) = Pipeline::new(CpuBackend::<D3Q19, f32>::with_threads(1).expect("a pool"), s.clone()) {
        failed = false;
        for _ in 0..s.steps {
            if p.step().is_err() {
                failed = true;
                break;
            }
        }
        if !failed {
            failed = p.check_final().is_err();
        }
        failed |= p.finish(failed).is_err();
    }
    prop_assert!(t.elapsed().as_secs_f64() < 60.0, "a 4-step run took {:?}", t.elapsed());
    tally(if failed { 3 } else { 2 });
    let _ = std::fs::remove_dir_all(&s.out_dir);
    Ok(())
}

fn bases() -> Vec<String> {
    let mut v = vec![FULL.to_string()];
    for f in ["fig5.toml", "fig6.toml", "fig7.toml"] {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes").join(f);
        let text = std::fs::read_to_string(&p).expect("a shipped scene");
        // Small enough to run: the shipped grids shrunk, their structure kept.
        v.push(
            text.replace("steps = 1000", "steps = 3")
                .replace("steps = 800", "steps = 3")
                .replace("steps = 700", "steps = 3"),
        );
    }
    v
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 2000,
        failure_persistence: None,
        .. ProptestConfig::default()
    })]

    #[test]
    fn mutated_scenes_never_panic(base in 0usize..4, edits in prop::collection::vec(edit(), 1..4)) {
        let text = apply(&bases()[base], &edits);
        exercise(&text)?;
    }
}

/// The unmutated bases check (so the mutations start from valid scenes).
#[test]
fn the_bases_check() {
    for (i, b) in bases().iter().enumerate() {
        if let Err(e) = Scene::from_toml(b) {
            panic!("base {i} does not check: {e}");
        }
    }
}
