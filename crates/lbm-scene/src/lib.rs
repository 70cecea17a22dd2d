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

mod check;
pub mod detail;
mod fields;
mod file;
pub mod mesh;
pub mod output;
mod patches;
mod pipeline;

pub mod budget;
pub mod manifest;
pub use file::*;
pub use pipeline::{DeviceReport, PatchReport, Pipeline, RunSummary, Stage, StageTimes};

use lbm_core::geometry::Obstacle;
use lbm_core::grid::GridSpec;
use lbm_core::refine::{PatchSchedule, PatchSpec};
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
/// Largest `vorticity.wall_gap` a scene may ask for, in cells of its finest
/// grid (see the check's reason).
pub const MAX_WALL_GAP_CELLS: usize = 4;

/// `vorticity.wall_gap` (coarse cells) in whole cells of a grid of spacing
/// `h` (coarse units), rounded up: a gap of one coarse cell is one cell of
/// the coarse grid and two of a ratio-2 patch. The `1e-9` keeps a gap that
/// is a whole number of cells from rounding up past itself.
pub fn wall_gap_cells(gap: f64, h: f64) -> usize {
    if gap <= 0.0 { 0 } else { (gap / h - 1e-9).ceil().max(0.0) as usize }
}

/// `[x, y, z]` as the user writes it.
fn format_vec(v: [f64; 3]) -> String {
    format!("[{}, {}, {}]", v[0], v[1], v[2])
}

/// What a core error says is wrong, without its own field prefix (the
/// scene's problem names the key the user wrote instead).
fn reason_of(e: &lbm_core::error::LbmError) -> String {
    match e {
        lbm_core::error::LbmError::InvalidParameter { reason, .. }
        | lbm_core::error::LbmError::Patch { reason, .. } => reason.clone(),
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
    /// Smoke density nodes per lattice node of the patch per axis.
    pub smoke_resolution: usize,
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

/// Animation output, resolved.
#[derive(Clone, Debug, PartialEq)]
pub struct AnimationPlan {
    /// GIF or numbered PNGs.
    pub format: AnimationFormat,
    /// Playback frames per second.
    pub fps: u32,
    /// The frames: interval, camera (at the animation's size), light, optics.
    pub frame: PngPlan,
}

impl AnimationPlan {
    /// File name of the GIF.
    pub const GIF: &'static str = "animation.gif";
    /// Frames it will hold in a run of `steps` steps: one every `every`
    /// steps and one after the last step if that is not on the interval.
    pub fn frames(&self, steps: u64) -> u64 {
        steps / self.frame.every + u64::from(!steps.is_multiple_of(self.frame.every))
    }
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
    /// Smoke blend width across patch edges, the patch's lattice nodes.
    pub smoke_blend: f64,
    /// Smoke density nodes per coarse lattice node per axis.
    pub smoke_resolution: usize,
    /// Advected smoke below this fraction of the largest source density
    /// becomes 0 ([`lbm_core::smoke::SmokeParams::cutoff`]).
    pub smoke_cutoff: f64,
    /// Vorticity confinement strength `eps` (0: no stage).
    pub vorticity: f64,
    /// `vorticity.wall_gap`: coarse cells around the obstacles without the force.
    pub vorticity_wall_gap: f64,
    /// Instability check interval.
    pub check_every: u64,
    /// Coarse steps of the inlet ramp (0: none).
    pub inlet_ramp: f64,
    /// The lowest acoustic mode of the channel, when an inlet faces a
    /// pressure outlet (`GridSpec::channel_acoustics`).
    pub acoustics: Option<lbm_core::grid::ChannelAcoustics>,
    /// Output folder.
    pub out_dir: PathBuf,
    /// PNG frames.
    pub png: Option<PngPlan>,
    /// Animation.
    pub animation: Option<AnimationPlan>,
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
        let mut file: SceneFile = toml::from_str(&text).map_err(|e| SceneError { problems: vec![toml_problem(&e)] })?;
        file.base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        file.check()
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

    /// Render-volume nodes per coarse node per axis that the coarse grid
    /// (`None`) or patch `i` asks for: the grid's ratio to the coarse one,
    /// times its smoke resolution when the scene has smoke.
    pub fn density_ratio(&self, patch: Option<usize>) -> usize {
        let (ratio, s) = match patch {
            None => (1, self.smoke_resolution),
            Some(i) => (self.total_ratio(i), self.patches[i].smoke_resolution),
        };
        if self.smoke.is_empty() { ratio } else { ratio.saturating_mul(s) }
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
        if self.animation.is_some() {
            s.push(Stage::Animation);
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

#[cfg(test)]
mod wall_gap_tests {
    use super::wall_gap_cells;

    /// Whole coarse cells stay whole on every grid (no round-up past them
    /// from `gap / h` landing an ulp high), fractions round up, none is none.
    #[test]
    fn the_wall_gap_is_whole_cells_of_each_grid() {
        for (gap, h, want) in [
            (0.0, 1.0, 0),
            (1.0, 1.0, 1),
            (1.0, 0.5, 2),
            (2.0, 0.25, 8),
            (0.3, 1.0, 1),
            (0.3, 0.1, 3),
            (0.5, 1.0 / 3.0, 2),
            (1.5, 0.5, 3),
        ] {
            assert_eq!(wall_gap_cells(gap, h), want, "gap {gap} coarse cells on spacing {h}");
        }
    }
}
