//! The run manifest: `lbm-run.json` in the output folder names the scene
//! (its hash), the command, the version and every file the run wrote, so a
//! rerun into the same folder clears exactly the files of the run before
//! and refuses a folder holding output-like files that no manifest claims.
//! Two runs' files are never mixed.

use std::path::{Path, PathBuf};

use crate::output::write_atomic;

/// File name of the manifest.
pub const MANIFEST: &str = "lbm-run.json";
/// File name of the run's checkpoint (`lbm run --checkpoint-every N`).
pub const CHECKPOINT: &str = "checkpoint.lbmck";

/// Whether `name` is one a run writes: frames, CSV tables, VTK files and
/// series, the animation, the failure report, the manifest, or a temporary of one of them.
pub fn is_run_output(name: &str) -> bool {
    let name = name.strip_suffix(".tmp").unwrap_or(name);
    ((name.starts_with("frame_") || name.starts_with("anim_")) && name.ends_with(".png"))
        || matches!(
            name,
            "forces.csv"
                | "probes.csv"
                | crate::AnimationPlan::GIF
                | "unstable.json"
                | "coarse.pvd"
                | "grids.pvd"
                | MANIFEST
                | CHECKPOINT
        )
        || name.ends_with(".vti")
}

/// The files a manifest in `dir` lists (empty if it lists none), or why it
/// cannot be read.
fn listed(dir: &Path) -> Result<Option<Vec<String>>, String> {
    let p = dir.join(MANIFEST);
    let text = match std::fs::read_to_string(&p) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{}: {e}", p.display())),
    };
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{} is not a manifest lbm wrote: {e}", p.display()))?;
    let files = v["files"]
        .as_array()
        .ok_or_else(|| format!("{} has no file list", p.display()))?
        .iter()
        .filter_map(|f| f.as_str().map(str::to_string))
        .collect();
    Ok(Some(files))
}

/// Makes `dir` ready for a run: creates it, removes the files of the run
/// before (those its manifest lists, and their temporaries), and refuses a
/// folder with run outputs no manifest lists. Returns the files removed.
pub fn prepare_folder(dir: &Path) -> Result<Vec<PathBuf>, String> {
    if dir.exists() && !dir.is_dir() {
        return Err(format!("{} exists and is not a folder", dir.display()));
    }
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let listed = listed(dir)?;
    let entries = std::fs::read_dir(dir).map_err(|e| format!("cannot read {}: {e}", dir.display()))?;
    let mut ours = Vec::new();
    let mut foreign = Vec::new();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if !is_run_output(&name) {
            continue;
        }
        let base = name.strip_suffix(".tmp").unwrap_or(&name);
        let claimed =
            base == MANIFEST || name.ends_with(".tmp") || listed.as_ref().is_some_and(|l| l.iter().any(|f| f == base));
        if claimed && listed.is_some() {
            ours.push(dir.join(&name));
        } else {
            foreign.push(name);
        }
    }
    if !foreign.is_empty() {
        foreign.sort();
        let shown: Vec<&str> = foreign.iter().take(3).map(String::as_str).collect();
        return Err(format!(
            "{} holds {} output file(s) that no lbm-run.json there lists ({}{}): another run's or someone else's; \
             choose an empty folder or remove them",
            dir.display(),
            foreign.len(),
            shown.join(", "),
            if foreign.len() > 3 { ", ..." } else { "" }
        ));
    }
    for p in &ours {
        std::fs::remove_file(p).map_err(|e| format!("cannot remove {} of the run before: {e}", p.display()))?;
    }
    Ok(ours)
}

/// What [`read_manifest`] gives back for `lbm resume`.
#[derive(Clone, Debug, PartialEq)]
pub struct Resumable {
    /// The scene file.
    pub scene: PathBuf,
    /// Coarse steps the run was asked for.
    pub steps_total: u64,
    /// `"cpu"` or `"gpu"`.
    pub backend: String,
    /// The checkpoint interval.
    pub checkpoint_every: u64,
}

/// Reads the manifest of the run in `dir` for a resume.
pub fn read_manifest(dir: &Path) -> Result<Resumable, String> {
    let p = dir.join(MANIFEST);
    let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e} (not a run folder?)", p.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{} is not a manifest lbm wrote: {e}", p.display()))?;
    let field = |k: &str| v.get(k).ok_or_else(|| format!("{} has no {k:?}", p.display()));
    let scene = PathBuf::from(field("scene")?.as_str().ok_or_else(|| format!("{}: scene is not a path", p.display()))?);
    let steps_total =
        field("steps_total")?.as_u64().ok_or_else(|| format!("{}: steps_total is not a count", p.display()))?;
    let backend = field("backend")?.as_str().unwrap_or("cpu").to_string();
    let checkpoint_every = field("checkpoint_every")?.as_u64().ok_or_else(|| {
        format!("{}: the run was not started with --checkpoint-every, so there is nothing to resume", p.display())
    })?;
    Ok(Resumable { scene, steps_total, backend, checkpoint_every })
}

/// What the manifest records.
pub struct Manifest<'a> {
    /// Hash of the checked scene (FNV-1a 64 of its canonical form).
    pub scene_hash: String,
    /// The scene file.
    pub scene: &'a Path,
    /// The command line.
    pub command: Vec<String>,
    /// Coarse steps done.
    pub steps: u64,
    /// Coarse steps the run was asked for (the scene's, or `--steps`).
    pub steps_total: u64,
    /// The backend it ran on: `"cpu"` or `"gpu"`.
    pub backend: &'a str,
    /// `--checkpoint-every`, if given.
    pub checkpoint_every: Option<u64>,
    /// `"running"`, `"complete"`, `"interrupted"` or `"failed"`.
    pub state: &'a str,
    /// Files written so far.
    pub files: &'a [PathBuf],
}

/// Writes `m` into `dir` (atomically).
pub fn write_manifest(dir: &Path, m: &Manifest<'_>) -> std::io::Result<()> {
    let names: Vec<String> = m
        .files
        .iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().to_string()))
        .filter(|n| n != MANIFEST)
        .chain(m.checkpoint_every.map(|_| CHECKPOINT.to_string()))
        .collect();
    let doc = serde_json::json!({
        "lbm_version": env!("CARGO_PKG_VERSION"),
        "scene": m.scene.display().to_string(),
        "scene_hash": m.scene_hash,
        "command": m.command,
        "steps": m.steps,
        "steps_total": m.steps_total,
        "backend": m.backend,
        "checkpoint_every": m.checkpoint_every,
        "state": m.state,
        "files": names,
    });
    write_atomic(&dir.join(MANIFEST), serde_json::to_string_pretty(&doc).unwrap_or_default().as_bytes())
}
