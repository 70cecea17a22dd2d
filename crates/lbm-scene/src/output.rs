//! Output files, each written to a temporary name in the same folder and
//! renamed into place, so a reader (or a crash) never sees half a file.

use std::io::Write;
use std::path::{Path, PathBuf};

use lbm_core::render::Image;

/// Writes `bytes` to `path` via `path.tmp` and a rename. On failure the
/// temporary file is removed (a full disk leaves no truncated `.tmp`) and
/// `path` keeps what it held before.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    let r = write();
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

/// Encodes an RGB8 image as PNG and writes it atomically.
pub fn write_png(path: &Path, img: &Image) -> std::io::Result<()> {
    let mut buf = Vec::new();
    let enc = image::codecs::png::PngEncoder::new(&mut buf);
    image::ImageEncoder::write_image(
        enc,
        &img.rgb,
        img.width as u32,
        img.height as u32,
        image::ExtendedColorType::Rgb8,
    )
    .map_err(std::io::Error::other)?;
    write_atomic(path, &buf)
}

/// A CSV table kept in memory and rewritten whole (atomically) on flush.
#[derive(Clone, Debug)]
pub struct CsvTable {
    path: PathBuf,
    text: String,
    dirty: bool,
}

impl CsvTable {
    /// A table with this header line (no newline).
    pub fn new(path: PathBuf, header: &str) -> Self {
        Self { path, text: format!("{header}\n"), dirty: true }
    }
    /// Appends one row (no newline).
    pub fn row(&mut self, line: String) {
        self.text.push_str(&line);
        self.text.push('\n');
        self.dirty = true;
    }
    /// The rows so far, header first.
    pub fn text(&self) -> &str {
        &self.text
    }
    /// Replaces the rows (a checkpoint's restore); the file is rewritten at the next flush.
    pub fn set_text(&mut self, text: String) {
        self.text = text;
        self.dirty = true;
    }
    /// The file it is written to.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// Writes the file if rows were added since the last flush.
    pub fn flush(&mut self) -> std::io::Result<()> {
        if self.dirty {
            write_atomic(&self.path, self.text.as_bytes())?;
            self.dirty = false;
        }
        Ok(())
    }
    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.text.len()
    }
}

/// One named point-data array of a VTK ImageData file.
pub enum VtkArray<'a> {
    /// One value per point.
    Scalar(&'a str, &'a [f32]),
    /// Three values per point.
    Vector(&'a str, &'a [[f32; 3]]),
}

/// A VTK XML ImageData (`.vti`, ASCII) of a grid with `dims` points at
/// `origin` with `spacing`, x fastest.
pub fn vti(dims: [usize; 3], origin: [f64; 3], spacing: f64, arrays: &[VtkArray]) -> String {
    let ext = format!("0 {} 0 {} 0 {}", dims[0] - 1, dims[1] - 1, dims[2] - 1);
    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"LittleEndian\">\n");
    s.push_str(&format!(
        "<ImageData WholeExtent=\"{ext}\" Origin=\"{} {} {}\" Spacing=\"{spacing} {spacing} {spacing}\">\n",
        origin[0], origin[1], origin[2]
    ));
    s.push_str(&format!("<Piece Extent=\"{ext}\">\n<PointData>\n"));
    for a in arrays {
        match a {
            VtkArray::Scalar(name, v) => {
                s.push_str(&format!("<DataArray type=\"Float32\" Name=\"{name}\" format=\"ascii\">\n"));
                for x in v.iter() {
                    s.push_str(&format!("{x} "));
                }
            }
            VtkArray::Vector(name, v) => {
                s.push_str(&format!(
                    "<DataArray type=\"Float32\" Name=\"{name}\" NumberOfComponents=\"3\" format=\"ascii\">\n"
                ));
                for x in v.iter() {
                    s.push_str(&format!("{} {} {} ", x[0], x[1], x[2]));
                }
            }
        }
        s.push_str("\n</DataArray>\n");
    }
    s.push_str("</PointData>\n</Piece>\n</ImageData>\n</VTKFile>\n");
    s
}

/// A ParaView `.pvd` collection listing `(time, part, file name)`: entries
/// sharing a time with different parts load as one multiblock data set.
pub fn pvd(entries: &[(u64, usize, String)]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n<Collection>\n",
    );
    for (t, part, f) in entries {
        s.push_str(&format!("<DataSet timestep=\"{t}\" group=\"\" part=\"{part}\" file=\"{f}\"/>\n"));
    }
    s.push_str("</Collection>\n</VTKFile>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A write that fails (here the rename, onto a folder) leaves no `.tmp`
    /// behind and the target as it was (issue 14, defect 8).
    #[test]
    fn a_failed_write_leaves_no_temporary() {
        let d = std::env::temp_dir().join(format!("lbm-output-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("frame.png")).unwrap();
        let e = write_atomic(&d.join("frame.png"), b"data").unwrap_err();
        println!("failed as expected: {e}");
        assert!(!d.join("frame.png.tmp").exists(), "the temporary is removed");
        assert!(d.join("frame.png").is_dir(), "the target is untouched");
        let _ = std::fs::remove_dir_all(&d);
    }
}
