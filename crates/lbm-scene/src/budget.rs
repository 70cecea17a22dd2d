//! One memory budget for everything a scene implies, counted before any
//! grid is allocated and enforced against the machine's memory by
//! [`crate::SceneFile::check`] (so `lbm check` and `lbm run` refuse the same
//! scenes, and `run` allocates nothing for a scene that cannot fit).
//!
//! Each item is what the CPU reference allocates (the wgpu backend holds the
//! same fields on the device and a copy of the geometry on the host), in
//! f32 populations: per grid two population buffers and the geometry, each
//! patch's face buffers (and, two-way, its restriction buffer), the
//! vorticity force fields and the scratch of computing them, the density
//! and velocity the CPU grids keep from a read until the next step, the
//! smoke fields and the velocity the advection samples, the render volume (at
//! the finest spacing, capped by [`MAX_RENDER_CELLS`]) with its light volume
//! and the image. Each item names the scene key that sizes it, which is the
//! key a refusal names.

use lbm_core::grid::{Dims, GridSpec};
use lbm_core::refine::Coupling;

use crate::Scene;

/// Most cells of the render volume (and of its light volume): 2^24 (256^3), 64 MiB
/// of f32 each. A finer finest spacing is rendered at the finest spacing
/// `1/k` (k <= the patches' ratio) whose volume fits; a 512x512 frame does
/// not resolve more.
pub const MAX_RENDER_CELLS: u128 = 1 << 24;

/// Geometry per cell: the kind byte, the obstacle id (u16) and, on the GPU,
/// the packed u32 flags.
const GEOMETRY_BYTES: u128 = 7;
/// Transient f64 fields of the CPU's vorticity confinement per cell of the
/// largest grid: omega (24), |omega| (8), its gradient (24), the per-cell
/// force (12), the SoA force (12) and the macroscopic fields (16).
const VORTICITY_SCRATCH_BYTES: u128 = 96;
/// The density and velocity a CPU grid keeps from its first read after a
/// change, per cell: four f32.
const KEPT_MACRO_BYTES: u128 = 16;
/// The CPU smoke advection's sampler per cell of every grid: f64 density
/// and velocity (32) from the f32 macroscopic fields (16).
const SAMPLER_BYTES: u128 = 48;

/// One line of the budget.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Item {
    /// The scene key that sizes it (what a refusal names).
    pub key: String,
    /// What it is.
    pub what: String,
    /// Bytes.
    pub bytes: u128,
}

/// Nodes on the surface of a box of `d` nodes (the interface layout of a
/// patch: its outer layer).
fn surface(d: Dims) -> u128 {
    let (x, y, z) = (d.nx as u128, d.ny as u128, d.nz as u128);
    let inner = |v: u128| v.saturating_sub(2);
    x * y * z - inner(x) * inner(y) * inner(z)
}

/// The spacing the render volume is resampled at for a finest total ratio
/// `ratio` over the coarse grid `coarse`: `1/ratio`, or the finest `1/k`
/// whose volume has at most [`MAX_RENDER_CELLS`] cells.
pub fn render_spacing(coarse: Dims, ratio: usize) -> f64 {
    let fits = |k: usize| render_cells(coarse, 1.0 / k as f64) <= MAX_RENDER_CELLS;
    let ratio = ratio.max(1);
    if fits(ratio) {
        return 1.0 / ratio as f64;
    }
    // The cell count grows with k: bisect for the largest k that fits
    // (k = 1 always does, or the coarse grid itself is the volume).
    let (mut lo, mut hi) = (1usize, ratio);
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if fits(mid) { lo = mid } else { hi = mid }
    }
    1.0 / lo as f64
}

/// Cells of the volume resampled over `coarse` at `spacing` (as the smoke's `resample`).
pub fn render_cells(coarse: Dims, spacing: f64) -> u128 {
    coarse
        .arr()
        .iter()
        .map(|&n| if n == 1 { 1 } else { (((n - 1) as f64 / spacing).round() as u128).saturating_add(1) })
        .fold(1u128, u128::saturating_mul)
}

/// The budget of `scene`, largest item first.
pub fn estimate(scene: &Scene) -> Vec<Item> {
    let q = 19u128;
    let pops = |s: &GridSpec| s.dims.cells() as u128 * 2 * q * 4;
    let mut items = Vec::new();
    let coarse = &scene.coarse;
    let n_coarse = coarse.dims.cells() as u128;
    items.push(Item { key: "domain.size".into(), what: "coarse grid populations".into(), bytes: pops(coarse) });
    items.push(Item {
        key: "domain.size".into(),
        what: "coarse grid geometry".into(),
        bytes: n_coarse * GEOMETRY_BYTES,
    });
    let mut all_cells = n_coarse;
    let mut largest = n_coarse;
    // Smoke density nodes, every grid at its resolution factor.
    let smoke_cells = |d: Dims, whole: bool, s: usize| {
        let periodic = std::array::from_fn(|a| whole && coarse.boundaries.periodic_axis(a));
        lbm_core::smoke::smoke_dims(d, periodic, s).cells() as u128
    };
    let mut all_smoke = smoke_cells(coarse.dims, true, scene.smoke_resolution);
    let mut max_ratio = scene.density_ratio(None).max(1);
    for (i, p) in scene.patches.iter().enumerate() {
        let d = p.spec.dims;
        let cells = d.cells() as u128;
        all_cells += cells;
        largest = largest.max(cells);
        all_smoke += smoke_cells(d, false, p.smoke_resolution);
        max_ratio = max_ratio.max(scene.density_ratio(Some(i)));
        let key = format!("patches[{i}].dims");
        items.push(Item { key: key.clone(), what: format!("patch {i} populations"), bytes: cells * 2 * q * 4 });
        items.push(Item { key: key.clone(), what: format!("patch {i} geometry"), bytes: cells * GEOMETRY_BYTES });
        let mut faces = 3 * surface(d) * q * 4;
        if p.spec.coupling == Coupling::TwoWay {
            let r = p.spec.ratio as u128;
            faces += cells / (r * r * r).max(1) * q * 4;
        }
        items.push(Item { key, what: format!("patch {i} face and restriction buffers"), bytes: faces });
    }
    if scene.vorticity > 0.0 {
        items.push(Item {
            key: "vorticity.strength".into(),
            what: "vorticity force fields (every grid)".into(),
            bytes: all_cells * 12,
        });
        items.push(Item {
            key: "vorticity.strength".into(),
            what: "vorticity scratch (largest grid)".into(),
            bytes: largest * VORTICITY_SCRATCH_BYTES,
        });
    }
    if scene.vorticity > 0.0 || !scene.smoke.is_empty() || scene.vtk_every.is_some() {
        // The first read of a grid's velocity after a step is kept for the
        // next reader (confinement at the start of a step reads what the
        // smoke read at the end of the last): f32 density and velocity.
        let key = if scene.vorticity > 0.0 {
            "vorticity.strength"
        } else if scene.smoke.is_empty() {
            "output.vtk"
        } else {
            "smoke.sources"
        };
        items.push(Item {
            key: key.into(),
            what: "density and velocity kept from a read (every grid, CPU backend)".into(),
            bytes: all_cells * KEPT_MACRO_BYTES,
        });
    }
    if !scene.smoke.is_empty() {
        // A resolution factor is what makes the densities large, when there is one.
        let finer = scene.smoke_resolution > 1 || scene.patches.iter().any(|p| p.smoke_resolution > 1);
        items.push(Item {
            key: if finer { "smoke.resolution" } else { "smoke.sources" }.into(),
            what: "smoke densities and their advection copies (every grid, at its smoke.resolution)".into(),
            bytes: all_smoke * 8,
        });
        items.push(Item {
            key: "smoke.sources".into(),
            what: "smoke advection velocity sampler (every grid)".into(),
            bytes: all_cells * SAMPLER_BYTES,
        });
    }
    if let Some(png) = &scene.png {
        let cells = render_cells(coarse.dims, render_spacing(coarse.dims, max_ratio));
        items.push(Item {
            key: "output.png".into(),
            what: format!("render volume and light volume (spacing 1/{max_ratio} or the cap)"),
            bytes: cells * 8,
        });
        let (w, h) = (png.camera.width as u128, png.camera.height as u128);
        items.push(Item { key: "output.png.width/height".into(), what: "frame and its PNG".into(), bytes: w * h * 7 });
    }
    if let Some(a) = &scene.animation {
        let (w, h) = (a.frame.camera.width as u128, a.frame.camera.height as u128);
        if scene.png.is_none() {
            let cells = render_cells(coarse.dims, render_spacing(coarse.dims, max_ratio));
            items.push(Item {
                key: "output.animation".into(),
                what: format!("render volume and light volume (spacing 1/{max_ratio} or the cap)"),
                bytes: cells * 8,
            });
        }
        // A frame's RGB and RGBA copies and its indices while quantised.
        let mut frame = w * h * 8;
        if a.format == crate::AnimationFormat::Gif {
            // The GIF in memory and its copy while written: LZW's codes are
            // at most 12 bits per 8-bit index (1.5 bytes per pixel), plus a
            // 768-byte palette per frame.
            frame += 2 * a.frames(scene.steps) as u128 * (w * h * 3 / 2 + 800);
        }
        items.push(Item {
            key: "output.animation".into(),
            what: format!("{:?} animation frames", a.format),
            bytes: frame,
        });
    }
    items.sort_by_key(|i| std::cmp::Reverse(i.bytes));
    items
}

/// Bytes the scene may use: `LBM_MEMORY_LIMIT` (bytes, or with a K, M, G
/// or T suffix: powers of 1024) if set, else 90 % of the machine's
/// available memory (`MemAvailable` in /proc/meminfo); `None` where neither
/// is known (then nothing is refused).
pub fn available() -> Option<(u128, String)> {
    if let Ok(v) = std::env::var("LBM_MEMORY_LIMIT") {
        return parse_size(&v).map(|b| (b, format!("LBM_MEMORY_LIMIT = {v}")));
    }
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u128 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some((kib * 1024 / 10 * 9, format!("90 % of the {:.1} GiB available", gib(kib * 1024))))
}

/// `123`, `64K`, `512M`, `24G`, `1T` (powers of 1024) as bytes.
pub fn parse_size(s: &str) -> Option<u128> {
    let s = s.trim();
    let (num, mul) = match s.chars().last()? {
        'K' | 'k' => (&s[..s.len() - 1], 1u128 << 10),
        'M' | 'm' => (&s[..s.len() - 1], 1 << 20),
        'G' | 'g' => (&s[..s.len() - 1], 1 << 30),
        'T' | 't' => (&s[..s.len() - 1], 1 << 40),
        _ => (s, 1),
    };
    num.trim().parse::<u128>().ok().and_then(|v| v.checked_mul(mul))
}

/// Bytes as GiB.
pub fn gib(b: u128) -> f64 {
    b as f64 / (1u128 << 30) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse() {
        assert_eq!(parse_size("123"), Some(123));
        assert_eq!(parse_size("2K"), Some(2048));
        assert_eq!(parse_size("24G"), Some(24 << 30));
        assert_eq!(parse_size("x"), None);
        assert_eq!(parse_size(""), None);
    }

    #[test]
    fn render_spacing_is_capped() {
        let d = Dims::new(41, 41, 41);
        // Fig. 5 at ratio 2 and 4: uncapped (81^3, 161^3 cells).
        assert_eq!(render_spacing(d, 2), 0.5);
        assert_eq!(render_spacing(d, 4), 0.25);
        // Ratio 100 would be 4001^3 = 6.4e10 cells: capped to the largest 1/k that fits.
        let s = render_spacing(d, 100);
        let k = (1.0 / s).round() as usize;
        println!("ratio 100 renders at 1/{k}: {} cells", render_cells(d, s));
        assert!(render_cells(d, s) <= MAX_RENDER_CELLS);
        assert!(render_cells(d, 1.0 / (k + 1) as f64) > MAX_RENDER_CELLS);
        // A ratio of 2^40 (found by the fuzzer: the old search stepped k down
        // one at a time, for hours) is as quick, and its count saturates.
        let t = std::time::Instant::now();
        assert_eq!(render_spacing(d, 1 << 40), s);
        assert!(t.elapsed().as_secs_f64() < 0.1);
        assert_eq!(render_cells(d, 1e-30), u128::MAX);
    }
}
