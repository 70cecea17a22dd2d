//! What a run reports: its stages, their times, the run summary and the
//! device counters, each with its JSON form.

use std::path::PathBuf;
use std::time::Duration;

use lbm_core::backend::DeviceCounters;

/// A stage of the pipeline.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The coarse lattice Boltzmann step (always there).
    Lbm,
    /// Fine grids and their coupling.
    Patches,
    /// Moving obstacles: per-step voxelisation and refill.
    MovingObstacles,
    /// Vorticity confinement force fields.
    Vorticity,
    /// Smoke advection.
    Smoke,
    /// Volume rendering to PNG.
    Render,
    /// Volume rendering to an animation (GIF or numbered PNGs).
    Animation,
    /// Obstacle force CSV.
    Forces,
    /// Point probe CSV.
    Probes,
    /// VTK ImageData snapshots.
    Vtk,
}

impl Stage {
    /// Name in summaries.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Lbm => "lbm",
            Stage::Patches => "patches",
            Stage::MovingObstacles => "moving obstacles",
            Stage::Vorticity => "vorticity confinement",
            Stage::Smoke => "smoke",
            Stage::Render => "render",
            Stage::Animation => "animation",
            Stage::Forces => "forces csv",
            Stage::Probes => "probes csv",
            Stage::Vtk => "vtk",
        }
    }
}

/// Time spent per stage, summed over the run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Coarse and fine lattice Boltzmann steps (on a device backend that
    /// records commands, the recording; the device's share is in `device`).
    pub lbm: Duration,
    /// Vorticity confinement force fields (as `lbm`).
    pub vorticity: Duration,
    /// Smoke advection (as `lbm`).
    pub smoke: Duration,
    /// Handing the step to the device and waiting for the step before
    /// ([`lbm_core::backend::Backend::submit`]; zero on the CPU).
    pub device: Duration,
    /// Rendering: resample, light volume, rays, PNG encoding.
    pub render: Duration,
    /// CSV and VTK output.
    pub output: Duration,
    /// Frames rendered.
    pub frames: u64,
    /// Animation frames: resample, light volume, rays, quantisation,
    /// encoding and the file's rewrite.
    pub animation: Duration,
    /// Animation frames written.
    pub animation_frames: u64,
}

/// What a run did, for the console and `--json`.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// Coarse steps done.
    pub steps: u64,
    /// Wall-clock seconds of the stepping loop.
    pub wall_s: f64,
    /// Million lattice-cell updates per second (fine substeps counted).
    pub mlups: f64,
    /// Milliseconds per step of each active stage; render is per frame.
    pub stage_ms: Vec<(&'static str, f64)>,
    /// Relative change of the coarse-grid mass from step 0.
    pub mass_drift: f64,
    /// Largest Mach number seen (sampled at frames and at the end), any grid.
    pub max_mach: f64,
    /// Force on each obstacle at the end, coarse lattice units, composite
    /// over the grids (each link on the finest grid owning it).
    pub forces: Vec<[f64; 3]>,
    /// Bytes per grid and buffer.
    pub bytes: Vec<(String, u128)>,
    /// Each patch: nesting, coupling, bytes.
    pub patches: Vec<PatchReport>,
    /// The refinement driver's stage times, ms per coarse step (see [`Pipeline::refine_ms`](super::Pipeline::refine_ms)).
    pub refine_ms: Vec<(String, f64)>,
    /// Active stages.
    pub stages: Vec<&'static str>,
    /// Backend and device.
    pub backend: String,
    /// Files written.
    pub files: Vec<PathBuf>,
    /// Whether the run was stopped early (Ctrl-C or error).
    pub interrupted: bool,
    /// What a device backend counted over the steps (`None` on the CPU).
    pub device: Option<DeviceReport>,
}

/// Submissions and transfers of a device backend over a run's steps
/// (set-up excluded), with the outputs that explain the read-backs.
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceReport {
    /// Counted from the end of set-up to the end of the run.
    pub counters: DeviceCounters,
    /// Coarse steps over which they were counted.
    pub steps: u64,
    /// Frames rendered in that time.
    pub frames: u64,
    /// Instability checks in that time (every grid's reduction per check).
    pub checks: u64,
}

impl DeviceReport {
    /// As a JSON value: totals and per coarse step.
    pub fn to_json(&self) -> serde_json::Value {
        let per = |v: u64| if self.steps == 0 { 0.0 } else { v as f64 / self.steps as f64 };
        let kinds = |m: &std::collections::BTreeMap<String, lbm_core::backend::Transfer>| {
            let o: serde_json::Map<String, serde_json::Value> = m
                .iter()
                .map(|(k, t)| {
                    (
                        k.clone(),
                        serde_json::json!({
                            "count": t.count,
                            "bytes": t.bytes,
                            "bytes_per_step": per(t.bytes),
                        }),
                    )
                })
                .collect();
            serde_json::Value::Object(o)
        };
        let c = &self.counters;
        serde_json::json!({
            "steps": self.steps,
            "frames": self.frames,
            "checks": self.checks,
            "submissions": c.submissions,
            "submissions_per_step": per(c.submissions),
            "upload_bytes_per_step": per(c.upload_bytes()),
            "download_bytes_per_step": per(c.download_bytes()),
            "uploads": kinds(&c.uploads),
            "downloads": kinds(&c.downloads),
        })
    }
}

impl RunSummary {
    /// As a JSON value.
    pub fn to_json(&self) -> serde_json::Value {
        let stage_ms: serde_json::Map<String, serde_json::Value> =
            self.stage_ms.iter().map(|(k, v)| (k.to_string(), serde_json::json!(v))).collect();
        let bytes: serde_json::Map<String, serde_json::Value> =
            self.bytes.iter().map(|(k, v)| (k.clone(), serde_json::json!(*v as u64))).collect();
        let refine_ms: serde_json::Map<String, serde_json::Value> =
            self.refine_ms.iter().map(|(k, v)| (k.clone(), serde_json::json!(v))).collect();
        let patches: Vec<serde_json::Value> = self.patches.iter().map(PatchReport::to_json).collect();
        serde_json::json!({
            "steps": self.steps,
            "wall_seconds": self.wall_s,
            "mlups": self.mlups,
            "ms_per_step": stage_ms,
            "mass_drift": self.mass_drift,
            "max_mach": self.max_mach,
            "obstacle_forces": self.forces,
            "bytes": bytes,
            "patches": patches,
            "refine_ms_per_step": refine_ms,
            "active_stages": self.stages,
            "backend": self.backend,
            "files": self.files.len(),
            "interrupted": self.interrupted,
            "device": self.device.as_ref().map(DeviceReport::to_json),
        })
    }
}

/// One patch in the run summary.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchReport {
    /// Index in the scene's `patches`.
    pub index: usize,
    /// 1 on the coarse grid, 2 inside such a patch, ...
    pub depth: usize,
    /// The patch it is nested in (`None`: the coarse grid).
    pub parent: Option<usize>,
    /// `"one-way"` or `"two-way"`.
    pub coupling: &'static str,
    /// Lagrava's filtered restriction (two-way only).
    pub filter: bool,
    /// Ratio to its parent.
    pub ratio: usize,
    /// Ratio to the coarse grid.
    pub total_ratio: usize,
    /// Fine nodes per axis.
    pub dims: [usize; 3],
    /// Whether it held a fine grid at the end.
    pub active: bool,
    /// Bytes of its populations, face buffers and restriction buffer (0 if inactive).
    pub bytes: u128,
}

impl PatchReport {
    /// As a JSON value.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "index": self.index,
            "depth": self.depth,
            "parent": self.parent,
            "coupling": self.coupling,
            "filter": self.filter,
            "ratio": self.ratio,
            "total_ratio": self.total_ratio,
            "dims": self.dims,
            "active": self.active,
            "bytes": self.bytes as u64,
        })
    }
}
