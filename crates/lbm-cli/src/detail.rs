//! `lbm detail`: what a patch adds to a picture, measured. Runs a refined
//! scene, the same scene without its patches and a uniformly finer version
//! of it on the CPU, renders each from its own (same) camera, and compares
//! the detail inside the patch's box: the image's high-pass energy in the
//! box's screen footprint and the smoke's gradient energy in the box
//! (`lbm_scene::detail`). Writes the three frames side by side.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use lbm_core::cpu::CpuBackend;
use lbm_core::lattice::D3Q19;
use lbm_core::refine::PatchId;
use lbm_core::render::Image;
use lbm_scene::detail::{footprint, footprint_difference, gradient_energy, image_detail};
use lbm_scene::{Pipeline, PngPlan, Scene};

/// `lbm detail` arguments.
#[derive(clap::Args)]
pub struct Args {
    /// The scene with the patch (its `[output.png]` camera is used).
    #[arg(long)]
    refined: PathBuf,
    /// The same scene without patches.
    #[arg(long)]
    coarse: PathBuf,
    /// The same scene on a uniform grid `fine_scale` times finer.
    #[arg(long)]
    fine: PathBuf,
    /// Coarse steps to run (the fine scene runs `fine_scale` times as many).
    #[arg(long)]
    steps: u64,
    /// Fine-scene units per coarse unit.
    #[arg(long, default_value_t = 2.0)]
    fine_scale: f64,
    /// Where the coarse origin lies in fine-scene units: a coarse point `p`
    /// is `fine_scale * p + fine_offset` there (0.5 when both domains' walls
    /// coincide: coarse nodes at 0..n-1, fine at 0..2n-1).
    #[arg(long, default_value_t = 0.5)]
    fine_offset: f64,
    /// The refined scene's patch whose box is measured.
    #[arg(long, default_value_t = 0)]
    patch: usize,
    /// Where the side-by-side frame (refined | coarse | fine) is written.
    #[arg(long, default_value = "out/detail.png")]
    image: PathBuf,
}

struct Measured {
    name: &'static str,
    steps: u64,
    wall: f64,
    frame: Image,
    smoke: f64,
}

fn load(path: &std::path::Path) -> Result<(Scene, PngPlan), String> {
    let mut s = Scene::load(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let png = s.png.clone().ok_or_else(|| format!("{}: no [output.png] camera to render with", path.display()))?;
    // Nothing written: the frames are rendered here, on demand.
    s.png = None;
    s.animation = None;
    s.forces_every = None;
    s.probes = None;
    s.vtk_every = None;
    Ok((s, png))
}

/// Renders `p` (a run of `steps` steps that took `wall` seconds) and
/// measures the smoke's gradient energy in the box `[lo, hi]` (the scene's
/// own units) on a grid of spacing `h`, times `scale^2`.
fn measure(
    name: &'static str,
    (mut p, wall): (Pipeline<CpuBackend<D3Q19, f32>>, f64),
    png: &PngPlan,
    steps: u64,
    box_: ([f64; 3], [f64; 3]),
    h: f64,
    scale: f64,
) -> Result<Measured, String> {
    let err = |e: lbm_core::error::LbmError| format!("{name}: {e}");
    let frame = p.render_now(png).map_err(err)?;
    let vol = p.smoke_volume(h).map_err(err)?.ok_or_else(|| format!("{name}: the scene has no smoke"))?;
    let smoke = gradient_energy(&vol, box_.0, box_.1, scale);
    eprintln!("  {name}: {steps} steps in {wall:.1} s");
    Ok(Measured { name, steps, wall, frame, smoke })
}

/// The CPU pipeline of `scene` after `steps` steps, and the seconds they took.
fn advance(name: &str, scene: Scene, steps: u64) -> Result<(Pipeline<CpuBackend<D3Q19, f32>>, f64), String> {
    let t = Instant::now();
    let err = |e: lbm_core::error::LbmError| format!("{name}: {e}");
    let mut p = Pipeline::new(CpuBackend::<D3Q19, f32>::new(), scene).map_err(err)?;
    for _ in 0..steps {
        p.step().map_err(err)?;
    }
    Ok((p, t.elapsed().as_secs_f64()))
}

/// Runs `lbm detail`: exit 0, or 2 with the reason.
pub fn run(a: Args) -> ExitCode {
    match go(a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn go(a: Args) -> Result<(), String> {
    if !(a.fine_scale >= 1.0 && a.fine_scale <= 16.0 && a.fine_scale.fract() == 0.0) {
        return Err(format!("--fine-scale = {}: must be a whole number from 1 to 16", a.fine_scale));
    }
    let (refined, png_r) = load(&a.refined)?;
    let (coarse, png_c) = load(&a.coarse)?;
    let (fine, png_f) = load(&a.fine)?;
    if a.patch >= refined.patches.len() {
        return Err(format!("--patch = {}: {} has {} patches", a.patch, a.refined.display(), refined.patches.len()));
    }
    if !coarse.patches.is_empty() || !fine.patches.is_empty() {
        return Err("--coarse and --fine must be scenes without patches".into());
    }
    // Before any step: the frames must compare pixel for pixel.
    let size = |p: &PngPlan| (p.camera.width, p.camera.height);
    for (name, p) in [("--coarse", &png_c), ("--fine", &png_f)] {
        if size(p) != size(&png_r) {
            return Err(format!(
                "{name}: its frame is {}x{}, the refined scene's {}x{}",
                size(p).0,
                size(p).1,
                size(&png_r).0,
                size(&png_r).1
            ));
        }
    }
    let (s, o) = (a.fine_scale, a.fine_offset);
    // The patch's box where it is at the last step: run the refined scene first.
    let pr = advance("refined", refined, a.steps)?;
    let spec =
        pr.0.simulation()
            .patch_spec(PatchId(a.patch))
            .cloned()
            .ok_or_else(|| format!("patch {} is not active at step {}: pick a step while it runs", a.patch, a.steps))?;
    let lo = spec.origin;
    let hi: [f64; 3] = std::array::from_fn(|i| spec.origin[i] + spec.spacing * (spec.dims.arr()[i] - 1) as f64);
    let h = spec.spacing;
    // Before the two other runs: the box must be in view.
    let (rect, ppu) = footprint(&png_r.camera, lo, hi).ok_or("the patch's box is not in front of the camera")?;
    let r = measure("refined", pr, &png_r, a.steps, (lo, hi), h, 1.0)?;
    let c = measure("uniform coarse", advance("uniform coarse", coarse, a.steps)?, &png_c, a.steps, (lo, hi), h, 1.0)?;
    let map = |p: [f64; 3]| p.map(|v| s * v + o);
    // The fine scene's units are 1/s coarse units: its gradients per coarse
    // length are s times its own.
    let fine_steps = a.steps.saturating_mul(s as u64);
    let f = measure(
        "uniform fine",
        advance("uniform fine", fine, fine_steps)?,
        &png_f,
        fine_steps,
        (map(lo), map(hi)),
        h * s,
        s,
    )?;

    // Half a coarse cell on screen: the high-pass keeps what is finer than
    // the coarse grid resolves (wavelengths under about 2.7 coarse cells).
    let sigma = 0.5 * ppu;
    println!(
        "Patch {} box [{:.2}, {:.2}, {:.2}] .. [{:.2}, {:.2}, {:.2}] at step {}; its screen footprint x {}..{}, y {}..{} of {}x{}; \
         {:.1} px per coarse cell, high-pass sigma {:.2} px; smoke on a grid of spacing {} coarse units.\n",
        a.patch,
        lo[0],
        lo[1],
        lo[2],
        hi[0],
        hi[1],
        hi[2],
        a.steps,
        rect.x0,
        rect.x1,
        rect.y0,
        rect.y1,
        r.frame.width,
        r.frame.height,
        ppu,
        sigma,
        h
    );
    println!(
        "| run | steps | wall s | image high-pass energy (1e-4) | of the footprint's variance | vs fine | smoke gradient energy | vs fine | RMS luminance difference from fine (1e-2) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let (ef, _) = image_detail(&f.frame, rect, sigma);
    let ratio = |a: f64, b: f64| if b > 0.0 { format!("{:.2}", a / b) } else { "-".to_string() };
    for m in [&r, &c, &f] {
        let (e, frac) = image_detail(&m.frame, rect, sigma);
        println!(
            "| {} | {} | {:.1} | {:.3} | {:.3} | {} | {:.4e} | {} | {:.2} |",
            m.name,
            m.steps,
            m.wall,
            e * 1e4,
            frac,
            ratio(e, ef),
            m.smoke,
            ratio(m.smoke, f.smoke),
            100.0 * footprint_difference(&m.frame, &f.frame, rect).expect("frame sizes were checked")
        );
    }
    // Side by side, a grey line between.
    let (w, hgt) = (r.frame.width, r.frame.height);
    let gap = 4;
    let total = 3 * w + 2 * gap;
    let mut rgb = vec![128u8; 3 * total * hgt];
    for (k, m) in [&r, &c, &f].iter().enumerate() {
        for y in 0..hgt {
            let dst = 3 * (y * total + k * (w + gap));
            rgb[dst..dst + 3 * w].copy_from_slice(&m.frame.rgb[3 * y * w..3 * (y + 1) * w]);
        }
    }
    if let Some(d) = a.image.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
    }
    let img = Image { width: total, height: hgt, rgb };
    lbm_scene::output::write_png(&a.image, &img).map_err(|e| format!("{}: {e}", a.image.display()))?;
    println!("\nframes (refined | uniform coarse | uniform fine): {}", a.image.display());
    Ok(())
}
