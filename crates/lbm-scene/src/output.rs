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
    let buf = encode_png(img.width as u32, img.height as u32, &img.rgb)?;
    write_atomic(path, &buf)
}

/// PNG bytes of an RGB8 buffer (`width * height * 3` bytes, rows top to
/// bottom, 8 bits per channel).
pub fn encode_png(width: u32, height: u32, rgb: &[u8]) -> std::io::Result<Vec<u8>> {
    if rgb.len() as u64 != 3 * width as u64 * height as u64 {
        return Err(std::io::Error::other(format!(
            "PNG of {width}x{height}: {} bytes of RGB, expected {}",
            rgb.len(),
            3 * width as u64 * height as u64
        )));
    }
    let mut buf = Vec::new();
    let mut enc = png::Encoder::new(&mut buf, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(std::io::Error::other)?;
    w.write_image_data(rgb).map_err(std::io::Error::other)?;
    w.finish().map_err(std::io::Error::other)?;
    Ok(buf)
}

/// Reads a PNG as RGB8: `(width, height, rgb)`. Palette, grey and 16-bit
/// images are expanded to 8-bit RGB, and alpha is dropped, so any PNG a
/// viewer shows reads back as its colours.
pub fn read_png_rgb(path: &Path) -> std::io::Result<(u32, u32, Vec<u8>)> {
    let file = std::io::BufReader::new(std::fs::File::open(path)?);
    let mut dec = png::Decoder::new(file);
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let err = |e: png::DecodingError| std::io::Error::other(format!("{}: {e}", path.display()));
    let mut reader = dec.read_info().map_err(err)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| std::io::Error::other(format!("{}: image too large", path.display())))?;
    let mut raw = vec![0u8; size];
    let info = reader.next_frame(&mut raw).map_err(err)?;
    raw.truncate(info.buffer_size());
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => {
            return Err(std::io::Error::other(format!("{}: palette left unexpanded", path.display())));
        }
    };
    let rgb = raw
        .chunks_exact(channels)
        .flat_map(|p| if channels < 3 { [p[0], p[0], p[0]] } else { [p[0], p[1], p[2]] })
        .collect();
    Ok((info.width, info.height, rgb))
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

    /// An RGB image survives the PNG round trip exactly; a grey+alpha PNG
    /// (not what the project writes, but what a viewer may save) reads
    /// back as grey RGB; a buffer of the wrong size is refused.
    #[test]
    fn png_round_trip() {
        let dir = std::env::temp_dir().join(format!("lbm-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (w, h) = (7u32, 5u32);
        let rgb: Vec<u8> = (0..3 * w * h).map(|i| (i * 37 % 251) as u8).collect();
        let img = Image { width: w as usize, height: h as usize, rgb: rgb.clone() };
        let p = dir.join("rgb.png");
        write_png(&p, &img).unwrap();
        assert_eq!(read_png_rgb(&p).unwrap(), (w, h, rgb));

        let mut buf = Vec::new();
        let mut enc = png::Encoder::new(&mut buf, 2, 1);
        enc.set_color(png::ColorType::GrayscaleAlpha);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().unwrap();
        wr.write_image_data(&[10, 255, 200, 0]).unwrap();
        wr.finish().unwrap();
        let g = dir.join("grey.png");
        std::fs::write(&g, &buf).unwrap();
        assert_eq!(read_png_rgb(&g).unwrap(), (2, 1, vec![10, 10, 10, 200, 200, 200]));

        let err = encode_png(3, 3, &[0; 5]).unwrap_err().to_string();
        println!("{err}");
        assert!(err.contains("5 bytes") && err.contains("expected 27"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }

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
