//! Shared plumbing of the `accuracy` and `stability` commands: the charts
//! they draw in-process with plotters (an embedded font, no system fonts
//! needed; an atomic PNG write), the check of their output folder and the
//! write of their three files.

use std::path::{Path, PathBuf};
use std::sync::Once;

/// Font family name the charts use; registered from embedded DejaVu Sans.
pub const FONT: &str = "sans-serif";

/// Registers DejaVu Sans (regular and bold) under [`FONT`] once per process.
pub fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        use plotters::style::FontStyle;
        // The bytes are a valid TTF shipped by the dejavu crate; a failure
        // here is a build problem, and the chart then reports FontUnavailable.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

/// Writes an RGB8 buffer (`w * h * 3` bytes, rows top to bottom) as a PNG,
/// to a temporary name first and then renamed, so no half file is left.
pub fn save_png(path: &Path, w: u32, h: u32, rgb: Vec<u8>) -> Result<(), String> {
    if rgb.len() as u64 != 3 * w as u64 * h as u64 {
        return Err(format!("{}: buffer size mismatch", path.display()));
    }
    let mut buf = Vec::new();
    let mut enc = png::Encoder::new(&mut buf, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let tmp = path.with_extension("png.tmp");
    let encode = |e: png::EncodingError| format!("{}: {e}", tmp.display());
    let mut writer = enc.write_header().map_err(encode)?;
    writer.write_image_data(&rgb).map_err(encode)?;
    writer.finish().map_err(encode)?;
    std::fs::write(&tmp, &buf).map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
}

/// `--out` must be a folder or not exist yet, below a folder.
pub fn check_out_dir(out: &Path) -> Result<(), String> {
    if out.exists() {
        return if out.is_dir() { Ok(()) } else { Err("exists and is not a folder".into()) };
    }
    let mut up = out.parent();
    while let Some(p) = up {
        if p.as_os_str().is_empty() || p.is_dir() {
            return Ok(());
        }
        if p.exists() {
            return Err(format!("{} is not a folder", p.display()));
        }
        up = p.parent();
    }
    Ok(())
}

/// The line in a study's markdown below which sections written by other
/// commands (each names its own) are kept when the study rewrites the file.
pub const KEPT_BELOW: &str =
    "<!-- Sections below this line are written by the commands they name; a study rewriting this file keeps them. -->";

/// `md` followed by what `old` holds from the [`KEPT_BELOW`] line on (that
/// line included), if it has one.
pub fn with_kept_sections(md: &str, old: Option<&str>) -> String {
    match old.and_then(|o| o.find(KEPT_BELOW).map(|at| &o[at..])) {
        Some(tail) => format!("{}\n\n{tail}", md.trim_end()),
        None => md.to_string(),
    }
}

/// Writes a study's three files under `out`, `{stem}.md`, `{stem}.csv` and
/// `img/{stem}.png` (an RGB8 buffer: width, height, pixels), each through a
/// temporary name, once everything is computed; returns their paths. The
/// markdown keeps the sections the old file had below [`KEPT_BELOW`].
pub fn write_outputs(
    out: &Path,
    stem: &str,
    md: &str,
    csv: &str,
    png: (u32, u32, Vec<u8>),
) -> Result<Vec<PathBuf>, String> {
    let img = out.join("img");
    std::fs::create_dir_all(&img).map_err(|e| format!("{}: {e}", img.display()))?;
    let write = |path: &Path, text: &str| -> Result<(), String> {
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, text).map_err(|e| format!("{}: {e}", tmp.display()))?;
        std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
    };
    let (md_p, csv_p, png_p) =
        (out.join(format!("{stem}.md")), out.join(format!("{stem}.csv")), img.join(format!("{stem}.png")));
    write(&csv_p, csv)?;
    save_png(&png_p, png.0, png.1, png.2)?;
    let old = std::fs::read_to_string(&md_p).ok();
    write(&md_p, &with_kept_sections(md, old.as_deref()))?;
    Ok(vec![md_p, csv_p, png_p])
}

#[cfg(test)]
mod tests {
    use super::{KEPT_BELOW, with_kept_sections};

    #[test]
    fn a_rewritten_study_keeps_the_sections_below_the_marker() {
        let old = format!("# Old\nold table\n\n{KEPT_BELOW}\n\n## Validation\nkept table\n");
        let new = with_kept_sections("# New\nnew table\n", Some(&old));
        assert!(new.starts_with("# New\nnew table"), "{new}");
        assert!(!new.contains("old table"), "{new}");
        assert!(new.ends_with(&format!("{KEPT_BELOW}\n\n## Validation\nkept table\n")), "{new}");
        assert_eq!(with_kept_sections("# New\n", Some("# Old, no marker\n")), "# New\n");
        assert_eq!(with_kept_sections("# New\n", None), "# New\n");
    }
}
