//! What crosses the bus during a run on the wgpu backend, counted by the
//! backend itself ([`Backend::counters`]): a Fig. 5-like scene (smoke,
//! vorticity confinement, a two-way patch around a sphere, frames, the
//! instability check) stepped 20 times through the scene pipeline. Nothing
//! but the frames and the instability-check reductions may come back, and
//! the steps take at most one submission each, plus one per read-back.
#![cfg(feature = "gpu")]

use std::sync::OnceLock;

use lbm::core::backend::Backend;
use lbm::gpu::{GpuBackend, GpuOptions};

const SCENE: &str = r#"
[domain]
size = [24, 14, 14]
[fluid]
viscosity = 0.03
check_every = 5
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
png = { every = 10, width = 64, height = 48 }
"#;

#[test]
fn a_refined_smoke_run_reads_back_only_frames_and_checks() {
    // A device of its own: the counters are per device, and the other tests
    // of this binary run at the same time on the shared one.
    static OWN: OnceLock<Result<GpuBackend, String>> = OnceLock::new();
    let Some(gpu) = lbm::gpu::testing::shared(&OWN, GpuOptions::default()) else { return };
    let mut scene = lbm_scene::Scene::from_toml(SCENE).expect("the scene checks");
    scene.out_dir = std::env::temp_dir().join(format!("lbm-device-counters-{}", std::process::id()));
    scene.prepare_output().unwrap();
    let mut pipe = lbm_scene::Pipeline::new(gpu.clone(), scene.clone()).unwrap();
    // Step 1 starts the patch (grid, stencils, smoke field: set-up uploads).
    pipe.step().unwrap();
    let before = gpu.counters().expect("the wgpu backend counts");
    let steps = 20u64;
    for _ in 0..steps {
        pipe.step().unwrap();
    }
    let d = gpu.counters().unwrap().since(&before);
    let _ = std::fs::remove_dir_all(&scene.out_dir);
    println!("over {steps} steps: {d:#?}");

    // Steps 2..=21: frames at 10 and 20, checks at 5, 10, 15, 20.
    let (frames, checks, grids) = (2u64, 4u64, 2u64);
    let allowed = ["image", "diagnostics"];
    for k in d.downloads.keys() {
        assert!(allowed.contains(&k.as_str()), "{k} came back from the device during the steps");
    }
    let got = |k: &str| d.downloads.get(k).map_or(0, |t| t.count);
    assert_eq!(got("image"), frames, "one image per frame");
    // Each check reduces every grid; each frame samples every grid's Mach number.
    assert_eq!(got("diagnostics"), (checks + frames) * grids);
    let readbacks = got("image") + got("diagnostics");
    println!(
        "submissions {} for {steps} steps and {readbacks} read-backs; {} B up, {} B down",
        d.submissions,
        d.upload_bytes(),
        d.download_bytes()
    );
    assert!(
        d.submissions <= steps + readbacks,
        "{} submissions: more than one per step plus one per read-back ({})",
        d.submissions,
        steps + readbacks
    );
    // The vorticity force is made on the device: no force field, population
    // or geometry upload in a static scene; only parameters and small lists.
    for k in ["force field", "populations", "geometry", "volume"] {
        assert!(!d.uploads.contains_key(k), "{k} was uploaded during the steps");
    }
    // The diagnostics partials are small: at most 1024 workgroups of 48 B per grid.
    assert!(d.downloads["diagnostics"].bytes <= got("diagnostics") * 1024 * 48);
}
