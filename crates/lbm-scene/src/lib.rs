//! # lbm-scene
//!
//! Scene files for the locally-refined LBM: a TOML file (unknown keys
//! rejected) is parsed into [`SceneFile`], checked into a [`Scene`] (every
//! problem reported, each naming its key and value), and turned into a
//! [`Pipeline`] holding only the stages the scene uses.
//!
//! ```
//! let text = r#"
//! steps = 10
//! [domain]
//! size = [12, 10, 10]
//! [fluid]
//! viscosity = 0.05
//! "#;
//! let scene = lbm_scene::Scene::from_toml(text).unwrap();
//! assert!((scene.tau - 0.65).abs() < 1e-12);
//! ```
#![warn(missing_docs)]

mod fields;
mod file;
pub mod output;
mod pipeline;

pub mod budget;
pub mod manifest;
pub use file::*;
pub use pipeline::{DeviceReport, PatchReport, Pipeline, RunSummary, Stage, StageTimes};

use lbm_core::geometry::{Obstacle, Shape, Waypoint, validate_obstacles};
use lbm_core::grid::{Boundaries, Dims, Face, FaceBc, GridSpec};
use lbm_core::refine::{Coupling, MAX_DEPTH, PatchSchedule, PatchSpec, check_overlap, fine_spec};
use lbm_core::render::{Camera, Light, RenderParams};
use lbm_core::smoke::SmokeSource;
use std::fmt;
use std::path::{Path, PathBuf};

/// One thing wrong with a scene: the key, the value given, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    /// Dotted key as written in the file, e.g. `patches[0].ratio`.
    pub key: String,
    /// The offending value, formatted.
    pub value: String,
    /// Why it is rejected.
    pub reason: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} = {}: {}", self.key, self.value, self.reason)
    }
}

/// Every problem found in a scene (never empty).
#[derive(Clone, Debug, PartialEq)]
pub struct SceneError {
    /// The problems, in file order.
    pub problems: Vec<Problem>,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, p) in self.problems.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{p}")?;
        }
        Ok(())
    }
}

impl std::error::Error for SceneError {}

fn problem(key: impl Into<String>, value: impl fmt::Display, reason: impl Into<String>) -> Problem {
    Problem { key: key.into(), value: value.to_string(), reason: reason.into() }
}

/// Largest refinement ratio of one patch to its parent.
pub const MAX_RATIO: usize = 64;

/// Largest `vorticity.strength` a scene may ask for (see the check's reason).
pub const MAX_VORTICITY: f64 = 0.5;

/// `[x, y, z]` as the user writes it.
fn format_vec(v: [f64; 3]) -> String {
    format!("[{}, {}, {}]", v[0], v[1], v[2])
}

/// What a core error says is wrong, without its own field prefix (the
/// scene's problem names the key the user wrote instead).
fn reason_of(e: &lbm_core::error::LbmError) -> String {
    match e {
        lbm_core::error::LbmError::InvalidParameter { reason, .. } => reason.clone(),
        lbm_core::error::LbmError::GridSize { bytes, gib, reason, .. } => {
            format!("needs {bytes} bytes ({gib:.2} GiB): {reason}")
        }
        other => other.to_string(),
    }
}

/// A patch as the driver takes it.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchPlan {
    /// Placement and ratio (with the followed obstacle at its time-0 position).
    pub spec: PatchSpec,
    /// Obstacle it follows.
    pub follow: Option<usize>,
    /// When it exists.
    pub schedule: PatchSchedule,
    /// The patch it is nested in (an earlier index; `None`: the coarse
    /// grid). Its `spec.ratio` is relative to that patch.
    pub parent: Option<usize>,
}

/// PNG frame output, resolved.
#[derive(Clone, Debug, PartialEq)]
pub struct PngPlan {
    /// Write a frame every this many steps (and after the last step).
    pub every: u64,
    /// Camera.
    pub camera: Camera,
    /// Light.
    pub light: Light,
    /// Optics and colours.
    pub params: RenderParams,
}

/// A checked scene: everything in lattice units, ready to build a [`Pipeline`].
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Steps to run (coarse steps).
    pub steps: u64,
    /// Backend asked for.
    pub backend: BackendChoice,
    /// The coarse grid.
    pub coarse: GridSpec,
    /// Coarse relaxation time, from the viscosity or the Reynolds number.
    pub tau: f64,
    /// How `tau` was obtained, for the run summary.
    pub tau_note: String,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Patches.
    pub patches: Vec<PatchPlan>,
    /// Smoke sources (empty: no smoke stage).
    pub smoke: Vec<SmokeSource>,
    /// Smoke blend width across patch edges, fine nodes.
    pub smoke_blend: f64,
    /// Vorticity confinement strength `eps` (0: no stage).
    pub vorticity: f64,
    /// Instability check interval.
    pub check_every: u64,
    /// Output folder.
    pub out_dir: PathBuf,
    /// PNG frames.
    pub png: Option<PngPlan>,
    /// VTK ImageData snapshots every this many steps.
    pub vtk_every: Option<u64>,
    /// Obstacle force CSV every this many steps.
    pub forces_every: Option<u64>,
    /// Probe points and their CSV interval.
    pub probes: Option<(u64, Vec<[f64; 3]>)>,
    /// Mach warnings raised by the set-up.
    pub warnings: Vec<String>,
}

impl Scene {
    /// Parses and checks TOML text; the output folder defaults to `out`.
    pub fn from_toml(text: &str) -> Result<Scene, SceneError> {
        let file: SceneFile = toml::from_str(text).map_err(|e| SceneError { problems: vec![toml_problem(&e)] })?;
        file.check()
    }

    /// Reads, parses and checks a scene file.
    pub fn load(path: &Path) -> Result<Scene, SceneError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SceneError { problems: vec![problem("scene", path.display(), e.to_string())] })?;
        Self::from_toml(&text)
    }

    /// Nesting depth of patch `i`: 1 on the coarse grid, 2 inside such a patch, ...
    pub fn depth(&self, i: usize) -> usize {
        match self.patches[i].parent {
            None => 1,
            Some(k) => 1 + self.depth(k),
        }
    }

    /// Ratio of the coarse spacing to patch `i`'s (the product of the ratios up its parents).
    pub fn total_ratio(&self, i: usize) -> usize {
        let q = &self.patches[i];
        q.spec.ratio.saturating_mul(q.parent.map_or(1, |k| self.total_ratio(k)))
    }

    /// The names of the stages this scene needs, in pipeline order.
    pub fn stages(&self) -> Vec<Stage> {
        let mut s = vec![Stage::Lbm];
        if !self.patches.is_empty() {
            s.push(Stage::Patches);
        }
        if self.obstacles.iter().any(Obstacle::is_moving) {
            s.push(Stage::MovingObstacles);
        }
        if self.vorticity > 0.0 {
            s.push(Stage::Vorticity);
        }
        if !self.smoke.is_empty() {
            s.push(Stage::Smoke);
        }
        if self.png.is_some() {
            s.push(Stage::Render);
        }
        if self.forces_every.is_some() {
            s.push(Stage::Forces);
        }
        if self.probes.is_some() {
            s.push(Stage::Probes);
        }
        if self.vtk_every.is_some() {
            s.push(Stage::Vtk);
        }
        s
    }

    /// Makes the output folder ready and checks it can be written: creates
    /// it if missing (parents included), removes the files of the run before
    /// (those its `lbm-run.json` lists; returned), refuses a folder holding
    /// run outputs no manifest lists, and writes and removes a probe file.
    /// Call it only once every other check passed, so a bad scene leaves
    /// nothing behind.
    pub fn prepare_output(&self) -> Result<Vec<PathBuf>, SceneError> {
        let fail =
            |reason: String| SceneError { problems: vec![problem("output.dir", self.out_dir.display(), reason)] };
        let cleared = manifest::prepare_folder(&self.out_dir).map_err(fail)?;
        let probe = self.out_dir.join(".lbm-write-test");
        let io = |e: std::io::Error| fail(format!("cannot write there: {e}"));
        std::fs::write(&probe, b"").map_err(io)?;
        std::fs::remove_file(&probe).map_err(io)?;
        Ok(cleared)
    }

    /// Hash of the checked scene, for the run manifest: FNV-1a 64 of its
    /// canonical form, output folder left out.
    pub fn hash(&self) -> String {
        let canon = Scene { out_dir: PathBuf::new(), ..self.clone() };
        format!("{:016x}", lbm_core::checkpoint::fnv1a64(format!("{canon:?}").as_bytes()))
    }
}

/// A parse error (malformed TOML, unknown key, wrong type): toml's message
/// names the key, the line and the column.
fn toml_problem(e: &toml::de::Error) -> Problem {
    let key = e.span().map_or_else(|| "scene".to_string(), |s| format!("scene bytes {}..{}", s.start, s.end));
    problem(key, "(see the marked line)", e.to_string().trim_end().to_string())
}

impl SceneFile {
    /// Checks every field, collecting every problem; returns the scene in lattice units.
    pub fn check(&self) -> Result<Scene, SceneError> {
        let mut p: Vec<Problem> = Vec::new();
        let size = self.domain.size;
        if size.iter().any(|&v| v < 3) {
            p.push(problem("domain.size", format!("{size:?}"), "every axis needs at least 3 cells"));
        }
        let dims = Dims::new(size[0].max(3), size[1].max(3), size[2].max(3));

        // Relaxation time. Each problem names the key that produced it.
        let f = &self.fluid;
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let mut tau_key = "fluid.viscosity";
        let (tau, tau_note) = match (f.viscosity, f.reynolds) {
            (Some(nu), None) => (3.0 * nu + 0.5, format!("tau = {:.4} from viscosity {nu}", 3.0 * nu + 0.5)),
            (None, Some(re)) => {
                tau_key = "fluid.reynolds";
                let mut ok = true;
                if !positive(re) {
                    p.push(problem("fluid.reynolds", re, "must be positive and finite"));
                    ok = false;
                }
                if let Some(u) = f.velocity {
                    if !positive(u) {
                        p.push(problem("fluid.velocity", u, "a speed in lattice units: must be positive and finite"));
                        ok = false;
                    } else if u >= lbm_core::grid::CS {
                        p.push(problem(
                            "fluid.velocity",
                            u,
                            format!(
                                "Mach {:.2}: at or above the lattice speed of sound (0.577); keep it below 0.1 (Mach 0.17)",
                                u / lbm_core::grid::CS
                            ),
                        ));
                        ok = false;
                    }
                }
                if let Some(l) = f.length
                    && !positive(l)
                {
                    p.push(problem("fluid.length", l, "must be positive and finite (coarse cells)"));
                    ok = false;
                }
                match (f.length, f.velocity) {
                    (Some(l), Some(u)) if ok => {
                        let nu = u * l / re;
                        (
                            3.0 * nu + 0.5,
                            format!("tau = {:.4} from Re = {re} (U = {u}, L = {l}: nu = {nu:.5})", 3.0 * nu + 0.5),
                        )
                    }
                    (Some(_), Some(_)) => (1.0, String::new()),
                    _ => {
                        p.push(problem(
                            "fluid.reynolds",
                            re,
                            "needs fluid.length and fluid.velocity (lattice units) to give a viscosity",
                        ));
                        (1.0, String::new())
                    }
                }
            }
            (Some(nu), Some(re)) => {
                p.push(problem("fluid", format!("viscosity = {nu}, reynolds = {re}"), "give one of the two"));
                (1.0, String::new())
            }
            (None, None) => {
                p.push(problem("fluid", "(none)", "needs viscosity or reynolds"));
                (1.0, String::new())
            }
        };
        if !(tau.is_finite() && tau > 0.5) {
            let value = match tau_key {
                "fluid.reynolds" => {
                    format!("{} (viscosity {}, tau = {tau})", f.reynolds.unwrap_or(f64::NAN), (tau - 0.5) / 3.0)
                }
                _ => format!("{} (tau = {tau})", f.viscosity.unwrap_or(f64::NAN)),
            };
            p.push(problem(tau_key, value, "tau must be > 0.5: BGK needs a positive viscosity"));
        } else if (tau as f32) <= 0.5 || 1.0 / (tau as f32) >= 2.0 {
            // The kernels run in f32: a tau this close to 1/2 is 1/2 there.
            let given = match tau_key {
                "fluid.reynolds" => f.reynolds.unwrap_or(f64::NAN),
                _ => f.viscosity.unwrap_or(f64::NAN),
            };
            p.push(problem(
                tau_key,
                format!("{given} (tau = {tau})"),
                "tau rounds to 0.5 in f32 (omega = 2): no viscosity is left; lower the Reynolds number or raise the viscosity",
            ));
        }

        // Faces.
        let mut faces = [FaceBc::WALL; 6];
        let b = &self.boundaries;
        for (face, def) in Face::ALL.iter().zip([&b.x_min, &b.x_max, &b.y_min, &b.y_max, &b.z_min, &b.z_max]) {
            let Some(def) = def else { continue };
            let key = format!("boundaries.{}", face.name());
            match def.to_bc() {
                Ok(bc) => {
                    if let FaceBc::Wall { velocity } | FaceBc::Inlet { velocity } = bc
                        && let Err(e) = lbm_core::grid::check_velocity("velocity", velocity)
                    {
                        p.push(problem(format!("{key}.velocity"), format_vec(velocity), reason_of(&e)));
                        continue;
                    }
                    if let FaceBc::PressureOutlet { rho } = bc
                        && !positive(rho)
                    {
                        p.push(problem(format!("{key}.rho"), rho, "outlet density must be positive and finite"));
                        continue;
                    }
                    faces[*face as usize] = bc;
                }
                Err(reason) => p.push(problem(key, def.to_string(), reason)),
            }
        }
        let boundaries = Boundaries { faces };
        let mut coarse = GridSpec::new(dims, tau.max(0.500001), boundaries);
        coarse.force = self.fluid.force.unwrap_or([0.0; 3]);
        if let Some(force) = self.fluid.force
            && !force.iter().all(|v| v.is_finite())
        {
            p.push(problem("fluid.force", format_vec(force), "must be finite"));
        }
        if let Err(e) = coarse.validate(19, 4, 3) {
            // tau was reported above; velocities and densities per face.
            match &e {
                lbm_core::error::LbmError::InvalidParameter { field: "tau", .. } => {}
                lbm_core::error::LbmError::GridSize { .. } => {
                    p.push(problem("domain.size", format!("{size:?}"), reason_of(&e)))
                }
                _ => p.push(problem("boundaries", "", reason_of(&e))),
            }
        }
        let mut warnings = Vec::new();
        for f in Face::ALL {
            if let FaceBc::Wall { velocity } | FaceBc::Inlet { velocity } = boundaries.get(f) {
                warnings.extend(lbm_core::grid::mach_warning(f.name(), velocity));
            }
        }

        // Obstacles.
        let mut obstacles = Vec::new();
        for (i, o) in self.obstacles.iter().enumerate() {
            let key = format!("obstacles[{i}]");
            match o.shape_def().to_shape(&key) {
                Ok(shape) => {
                    let ob = match (&o.waypoints, o.velocity) {
                        (Some(_), Some(_)) => {
                            p.push(problem(
                                format!("{key}.waypoints"),
                                "given with velocity",
                                "give either velocity or waypoints, not both",
                            ));
                            Obstacle::fixed(shape)
                        }
                        (Some(w), None) => {
                            let c = shape.center();
                            let path = w
                                .iter()
                                .map(|q| Waypoint { t: q[0], offset: std::array::from_fn(|a| q[a + 1] - c[a]) });
                            Obstacle::along(shape, path.collect())
                        }
                        (None, v) => Obstacle::moving(shape, v.unwrap_or([0.0; 3])),
                    };
                    if let Some(pr) = self.obstacle_leaves_domain(&coarse, &key, o, &ob) {
                        p.push(pr);
                    } else if let Err(e) = validate_obstacles(&coarse, std::slice::from_ref(&ob)) {
                        let e = reason_of(&e).replacen("obstacle 0", &format!("obstacle {i}"), 1);
                        p.push(problem(key.clone(), shape.to_string(), e));
                    }
                    for v in ob.segment_velocities() {
                        warnings.extend(lbm_core::grid::mach_warning(&format!("{key}.velocity"), v));
                    }
                    obstacles.push(ob);
                }
                Err(e) => {
                    p.push(e);
                    obstacles.push(Obstacle::fixed(Shape::Sphere { center: [0.0; 3], radius: 1.0 }));
                }
            }
        }

        // Patches: each checked against its parent grid, then siblings for overlap.
        let patches = self.check_patches(&coarse, &obstacles, &mut p);

        // Smoke.
        let mut smoke = Vec::new();
        if let Some(s) = &self.smoke {
            if s.sources.is_empty() {
                p.push(problem("smoke.sources", "[]", "a smoke section needs at least one source"));
            }
            for (i, src) in s.sources.iter().enumerate() {
                let key = format!("smoke.sources[{i}]");
                match src.shape_def().to_shape(&key) {
                    Ok(shape) => {
                        if !(src.density.is_finite() && src.density > 0.0) {
                            p.push(problem(format!("{key}.density"), src.density, "must be positive"));
                        }
                        let (lo, hi) = shape.bounds();
                        if (0..3).any(|a| hi[a] < -0.5 || lo[a] > size[a] as f64 - 0.5) {
                            p.push(problem(
                                key.clone(),
                                shape.to_string(),
                                format!(
                                    "lies entirely outside the domain (cells 0..{} x 0..{} x 0..{})",
                                    size[0] - 1,
                                    size[1] - 1,
                                    size[2] - 1
                                ),
                            ));
                        }
                        smoke.push(SmokeSource { shape, density: src.density as f32 });
                    }
                    Err(e) => p.push(e),
                }
            }
        }
        let vorticity = self.vorticity.as_ref().map_or(0.0, |v| v.strength);
        if !(vorticity.is_finite() && vorticity >= 0.0) {
            p.push(problem("vorticity.strength", vorticity, "must be zero or positive"));
        } else if vorticity > MAX_VORTICITY {
            p.push(problem(
                "vorticity.strength",
                vorticity,
                format!(
                    "above {MAX_VORTICITY}: the confinement force eps h |omega| (|omega| up to about 0.2 per step) \
                     would add more than 0.1 lattice units of speed per step; 0.2 blew up a 24x14x14 channel past a sphere \
                     within 150 steps; the shipped scenes use 0.005"
                ),
            ));
        }

        // Outputs.
        let out = self.output.clone().unwrap_or_default();
        let every_ok = |p: &mut Vec<Problem>, key: &str, v: u64| {
            if v == 0 {
                p.push(problem(key, 0, "must be at least 1"));
            }
        };
        let domain_center = [(size[0] as f64 - 1.0) / 2.0, (size[1] as f64 - 1.0) / 2.0, (size[2] as f64 - 1.0) / 2.0];
        let png = out.png.as_ref().map(|g| {
            every_ok(&mut p, "output.png.every", g.every);
            let cam = g.camera.clone().unwrap_or_default();
            let (w, h) = (g.width.unwrap_or(512), g.height.unwrap_or(512));
            if w == 0 || h == 0 || w > 8192 || h > 8192 {
                p.push(problem("output.png.width/height", format!("{w}x{h}"), "must be 1..=8192"));
            }
            let fov = cam.fov.unwrap_or(40.0);
            if !(fov > 1.0 && fov < 170.0) {
                p.push(problem("output.png.camera.fov", fov, "degrees, between 1 and 170"));
            }
            let (w, h) = (w.clamp(1, 8192), h.clamp(1, 8192));
            let mut camera = match cam.eye {
                Some(eye) => Camera::looking_at(eye, cam.target.unwrap_or(domain_center)),
                None => {
                    // From the front, above and a little upstream, as close as
                    // the whole domain box (walls at -1/2 and n - 1/2) allows.
                    let lo = [-0.5; 3];
                    let hi = size.map(|n| n as f64 - 0.5);
                    let mut c = Camera::framing(lo, hi, [0.2, -0.6, -2.2], fov.clamp(1.0, 170.0), w, h, 0.92);
                    if let Some(t) = cam.target {
                        c.eye = std::array::from_fn(|a| c.eye[a] + t[a] - c.target[a]);
                        c.target = t;
                    }
                    c
                }
            };
            camera.width = w;
            camera.height = h;
            camera.fov_deg = fov.clamp(1.0, 170.0);
            if let Some(up) = cam.up {
                camera.up = up;
            }
            let lt = g.light.clone().unwrap_or_default();
            let mut light = Light::default();
            if let Some(d) = lt.direction {
                if d.iter().all(|&c| c == 0.0) {
                    p.push(problem("output.png.light.direction", format!("{d:?}"), "must not be zero"));
                }
                light.direction = d;
            }
            if let Some(i) = lt.intensity {
                light.intensity = i;
            }
            let mut params = RenderParams::default();
            if let Some(e) = g.extinction {
                if e.is_nan() || e <= 0.0 {
                    p.push(problem("output.png.extinction", e, "must be positive"));
                }
                params.extinction = e;
            }
            PngPlan { every: g.every.max(1), camera, light, params }
        });
        if let Some(v) = out.vtk.as_ref() {
            every_ok(&mut p, "output.vtk.every", v.every);
        }
        if let Some(v) = out.forces.as_ref() {
            every_ok(&mut p, "output.forces.every", v.every);
            if self.obstacles.is_empty() {
                p.push(problem("output.forces", "set", "the scene has no obstacles"));
            }
        }
        let probes = out.probes.as_ref().map(|pr| {
            every_ok(&mut p, "output.probes.every", pr.every);
            for (i, pt) in pr.points.iter().enumerate() {
                if (0..3).any(|a| !(pt[a] >= 0.0 && pt[a] <= size[a] as f64 - 1.0)) {
                    p.push(problem(format!("output.probes.points[{i}]"), format!("{pt:?}"), "outside the domain"));
                }
            }
            (pr.every.max(1), pr.points.clone())
        });
        if self.steps == 0 {
            p.push(problem("steps", 0, "must be at least 1"));
        }
        if self.fluid.check_every == Some(0) {
            p.push(problem("fluid.check_every", 0, "must be at least 1"));
        }

        if !p.is_empty() {
            return Err(SceneError { problems: p });
        }
        coarse.tau = tau;
        let scene = Scene {
            steps: self.steps,
            backend: self.backend,
            coarse,
            tau,
            tau_note,
            obstacles,
            patches,
            smoke,
            smoke_blend: self.smoke.as_ref().and_then(|s| s.blend_width).unwrap_or(3.0),
            vorticity,
            check_every: self.fluid.check_every.unwrap_or(50),
            out_dir: out.dir.clone().unwrap_or_else(|| PathBuf::from("out")),
            png,
            vtk_every: out.vtk.map(|v| v.every),
            forces_every: out.forces.map(|v| v.every),
            probes,
            warnings,
        };
        // One budget for every allocation the scene implies, before any is made.
        if let Some((limit, source)) = budget::available() {
            let items = budget::estimate(&scene);
            let total: u128 = items.iter().map(|i| i.bytes).sum();
            if total > limit {
                let top: Vec<String> =
                    items.iter().take(3).map(|i| format!("{} {:.2} GiB", i.what, budget::gib(i.bytes))).collect();
                return Err(SceneError {
                    problems: vec![problem(
                        items[0].key.clone(),
                        format!("{:.2} GiB in all", budget::gib(total)),
                        format!(
                            "the scene needs more memory than it may use ({:.2} GiB: {source}); largest: {}",
                            budget::gib(limit),
                            top.join(", ")
                        ),
                    )],
                });
            }
        }
        Ok(scene)
    }
}

impl SceneFile {
    /// Whether obstacle `o` (key `key`, built as `ob`) leaves the domain:
    /// at a waypoint (naming it), or, moving at a constant velocity, before
    /// the last step (naming the step). `None` when it stays inside.
    fn obstacle_leaves_domain(&self, coarse: &GridSpec, key: &str, o: &ObstacleDef, ob: &Obstacle) -> Option<Problem> {
        let d = coarse.dims.arr();
        let inside = |sh: &Shape| {
            let (lo, hi) = sh.bounds();
            (0..3).all(|a| lo[a] >= -0.5 && hi[a] <= d[a] as f64 - 0.5)
        };
        let domain =
            format!("the domain (cells 0..{} x 0..{} x 0..{}, walls half a cell out)", d[0] - 1, d[1] - 1, d[2] - 1);
        if let Some(w) = &o.waypoints {
            for (j, q) in w.iter().enumerate() {
                let c = ob.shape.center();
                let at = ob.shape.translated(std::array::from_fn(|a| q[a + 1] - c[a]));
                if q.iter().all(|v| v.is_finite()) && !inside(&at) {
                    return Some(problem(
                        format!("{key}.waypoints[{j}]"),
                        format!("[{}, {}, {}, {}]", q[0], q[1], q[2], q[3]),
                        format!("puts the obstacle ({at}) outside {domain}"),
                    ));
                }
            }
            return None;
        }
        let v = o.velocity.unwrap_or([0.0; 3]);
        if !inside(&ob.shape) {
            return Some(problem(key, ob.shape.to_string(), format!("lies outside {domain}")));
        }
        if v.iter().all(|c| c.is_finite()) && v.iter().any(|&c| c != 0.0) {
            let last = ob.shape.translated(v.map(|c| c * self.steps as f64));
            if !inside(&last) {
                // The first whole step at which it is out.
                let (lo, hi) = ob.shape.bounds();
                let mut t_out = f64::INFINITY;
                for a in 0..3 {
                    if v[a] > 0.0 {
                        t_out = t_out.min((d[a] as f64 - 0.5 - hi[a]) / v[a]);
                    } else if v[a] < 0.0 {
                        t_out = t_out.min((-0.5 - lo[a]) / v[a]);
                    }
                }
                return Some(problem(
                    format!("{key}.velocity"),
                    format_vec(v),
                    format!(
                        "moves the obstacle out of {domain} after step {} of the run's {} steps",
                        t_out.floor().max(0.0) as u64,
                        self.steps
                    ),
                ));
            }
        }
        None
    }
}

/// A patch that passed its own checks: its plan and its fine grid at the
/// initial placement (the parent grid of its children).
type CheckedPatch = (PatchPlan, GridSpec);

impl SceneFile {
    /// The `[[patches]]`: every patch checked against its parent grid (the
    /// coarse grid, or the fine grid of the patch named by `parent`), its
    /// schedule against its parent's, and siblings (same parent) against
    /// overlap. Problems go to `p`; the plans come back in file order (all
    /// of them when `p` stays empty).
    fn check_patches(&self, coarse: &GridSpec, obstacles: &[Obstacle], p: &mut Vec<Problem>) -> Vec<PatchPlan> {
        let mut done: Vec<Option<CheckedPatch>> = Vec::with_capacity(self.patches.len());
        for (i, pd) in self.patches.iter().enumerate() {
            let checked = self.check_patch(i, pd, coarse, obstacles, &done, p);
            done.push(checked);
        }
        // Overlap among siblings only: a nested patch lies inside its parent by design.
        let mut groups: Vec<Option<usize>> = done.iter().flatten().map(|(q, _)| q.parent).collect();
        groups.sort();
        groups.dedup();
        for g in groups {
            let members: Vec<(usize, PatchSpec)> = done
                .iter()
                .enumerate()
                .filter_map(|(i, d)| d.as_ref().filter(|(q, _)| q.parent == g).map(|(q, _)| (i, q.spec)))
                .collect();
            let within = match g {
                None => "on the coarse grid".to_string(),
                Some(k) => format!("inside patches[{k}]"),
            };
            for a in 0..members.len() {
                for b in a + 1..members.len() {
                    if check_overlap(&[members[a].1, members[b].1]).is_err() {
                        p.push(problem(
                            "patches",
                            format!("{} patches {within}", members.len()),
                            format!(
                                "the boxes of patches[{}] and patches[{}] overlap (patches with the same parent must not)",
                                members[a].0, members[b].0
                            ),
                        ));
                    }
                }
            }
        }
        done.into_iter().flatten().map(|(q, _)| q).collect()
    }

    /// One patch: placement, parent, coupling, schedule. `done` holds the
    /// earlier patches (`None` for one with a problem, already reported).
    fn check_patch(
        &self,
        i: usize,
        pd: &PatchDef,
        coarse: &GridSpec,
        obstacles: &[Obstacle],
        done: &[Option<CheckedPatch>],
        p: &mut Vec<Problem>,
    ) -> Option<CheckedPatch> {
        let key = format!("patches[{i}]");
        // Problems that leave the placement usable are collected in `p` and
        // the check goes on; `bad` says whether any was found.
        let mut bad = false;
        let coupling = match pd.coupling() {
            Ok(c) => c,
            Err(reason) => {
                p.push(problem(
                    format!("{key}.coupling"),
                    format!("{:?}", pd.coupling.as_deref().unwrap_or("")),
                    reason,
                ));
                bad = true;
                Coupling::TwoWay
            }
        };
        if pd.filter && coupling == Coupling::OneWay {
            p.push(problem(
                format!("{key}.filter"),
                true,
                "the filter acts on the fine-to-coarse restriction, which only a two-way patch has (coupling = \"two-way\")",
            ));
            bad = true;
        }
        if pd.ratio < 2 {
            p.push(problem(format!("{key}.ratio"), pd.ratio, "a refinement ratio must be at least 2"));
            return None;
        }
        if pd.ratio > MAX_RATIO {
            p.push(problem(
                format!("{key}.ratio"),
                pd.ratio,
                format!(
                    "above {MAX_RATIO}: the patch takes `ratio` substeps per step of its parent and its tau is \
                     ratio (tau - 1/2) + 1/2; nest patches for finer spacings"
                ),
            ));
            return None;
        }
        // The parent grid: the coarse grid, or an earlier patch's fine grid.
        let (parent_grid, parent_plan) = match pd.parent {
            None => (coarse.clone(), None),
            Some(k) if k == i => {
                p.push(problem(format!("{key}.parent"), k, "a patch cannot be its own parent"));
                return None;
            }
            Some(k) if k >= self.patches.len() => {
                p.push(problem(
                    format!("{key}.parent"),
                    k,
                    format!("no patch with this index (the scene has {} patches)", self.patches.len()),
                ));
                return None;
            }
            Some(k) if k > i => {
                p.push(problem(
                    format!("{key}.parent"),
                    k,
                    format!("must name an earlier patch (an index below {i}): a parent comes before its children"),
                ));
                return None;
            }
            // The parent has a problem of its own, reported there.
            Some(k) => match &done[k] {
                Some((plan, grid)) => (grid.clone(), Some((k, plan))),
                None => return None,
            },
        };
        let depth = 1 + parent_plan.map_or(0, |(k, _)| depth_of(done, k));
        if depth > MAX_DEPTH {
            p.push(problem(
                format!("{key}.parent"),
                pd.parent.unwrap_or_default(),
                format!("patches nest at most {MAX_DEPTH} deep; this one would be at depth {depth}"),
            ));
            return None;
        }
        let n = pd.ratio as f64;
        let origin = match (&pd.origin, pd.follow, pd.offset) {
            (Some(o), None, None) => *o,
            (None, Some(k), off) => match obstacles.get(k) {
                Some(ob) => {
                    // Centre the box on the obstacle (plus offset), snapped to
                    // the patch's lattice: the parent's origin plus a multiple
                    // of the fine spacing (parent spacing / n).
                    let c = ob.shape.center();
                    let off = off.unwrap_or([0.0; 3]);
                    let (po, h) = (parent_grid.origin, parent_grid.spacing);
                    std::array::from_fn(|a| {
                        let half = (pd.dims[a] as f64 - 1.0) / (2.0 * n);
                        // In parent cells from the parent's node 0.
                        let rel = (c[a] + off[a] - po[a]) / h - half;
                        po[a] + (rel * n).round() / n * h
                    })
                }
                None => {
                    p.push(problem(format!("{key}.follow"), k, "no obstacle with this index"));
                    return None;
                }
            },
            (Some(_), Some(_), _) => {
                p.push(problem(key, "origin and follow", "give an explicit origin or follow an obstacle, not both"));
                return None;
            }
            (Some(_), None, Some(_)) => {
                p.push(problem(format!("{key}.offset"), "set", "offset applies to a patch that follows an obstacle"));
                return None;
            }
            (None, None, _) => {
                p.push(problem(key, "(no placement)", "needs origin = [x, y, z] or follow = <obstacle index>"));
                return None;
            }
        };
        // One-way is the paper's scheme (trilinear populations); two-way
        // interpolates moments tri-quadratically (docs/numerics.md).
        let dims = Dims::new(pd.dims[0], pd.dims[1], pd.dims[2]);
        let spec = match coupling {
            Coupling::OneWay => PatchSpec::paper(origin, dims, pd.ratio),
            Coupling::TwoWay => PatchSpec::new(origin, dims, pd.ratio).with_filter(pd.filter),
        };
        let grid = match fine_spec(&parent_grid, &spec) {
            Ok(g) => g,
            Err(e) => {
                let inside = parent_plan.map_or(String::new(), |(k, _)| format!(" inside patches[{k}]"));
                p.push(problem(key, format!("origin {origin:?}, dims {:?}{inside}", pd.dims), e.to_string()));
                return None;
            }
        };
        if let Some(stop) = pd.stop
            && stop <= pd.start
        {
            p.push(problem(format!("{key}.stop"), stop, format!("must come after start = {}", pd.start)));
            return None;
        }
        if let Some((k, pp)) = parent_plan {
            if pd.start < pp.schedule.start {
                p.push(problem(
                    format!("{key}.start"),
                    pd.start,
                    format!(
                        "a nested patch cannot start before its parent (patches[{k}] starts at {})",
                        pp.schedule.start
                    ),
                ));
                bad = true;
            }
            if let Some(ps) = pp.schedule.stop
                && pd.stop.is_none_or(|s| s > ps)
            {
                p.push(problem(
                    format!("{key}.stop"),
                    pd.stop.map_or("(never)".to_string(), |s| s.to_string()),
                    format!("a nested patch cannot outlive its parent (patches[{k}] stops at {ps})"),
                ));
                bad = true;
            }
        }
        if let Some(k) = pd.follow
            && obstacles[k].max_axis_speed() > 1.0
        {
            p.push(problem(format!("{key}.follow"), k, "the followed obstacle moves faster than one cell per step"));
            bad = true;
        }
        let plan = PatchPlan {
            spec,
            follow: pd.follow,
            schedule: PatchSchedule { start: pd.start, stop: pd.stop },
            parent: pd.parent,
        };
        (!bad).then_some((plan, grid))
    }
}

/// Nesting depth of checked patch `k` (1 on the coarse grid).
fn depth_of(done: &[Option<CheckedPatch>], k: usize) -> usize {
    match done[k].as_ref().and_then(|(q, _)| q.parent) {
        None => 1,
        Some(j) => 1 + depth_of(done, j),
    }
}
