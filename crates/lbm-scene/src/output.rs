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
    // fdeflate's level: a Fig. 5 frame (512x512) in 0.5 ms instead of the
    // default level's 11.9 ms, at 38 KB instead of 26 KB (docs/performance.md).
    enc.set_compression(png::Compression::Fast);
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

/// An animated GIF (looping), kept whole in memory and rewritten
/// atomically after every frame: the file on disk is always a complete
/// GIF of the frames so far, so a run that stops early (Ctrl-C, an
/// instability, a crash) keeps a playable animation of what it reached.
///
/// Each frame gets its own 256-colour palette from the NeuQuant quantiser
/// (the `gif` crate's, through `color_quant`, at speed 10); a frame with at
/// most 256 colours is stored exactly. GIF delays are whole centiseconds, so
/// `fps` plays as `100 / round(100 / fps)` frames per second.
pub struct GifAnimation {
    path: PathBuf,
    enc: gif::Encoder<Vec<u8>>,
    width: u16,
    height: u16,
    delay_cs: u16,
    frames: u64,
}

/// NeuQuant's sampling factor: 1 (best, slowest) to 30; 10 is the
/// quantiser's own suggested compromise.
const GIF_QUANT_SPEED: i32 = 10;

impl GifAnimation {
    /// An empty animation of `width x height` frames at `fps` (1..=100)
    /// that will be written to `path`. Writes nothing yet.
    pub fn new(path: PathBuf, width: usize, height: usize, fps: u32) -> std::io::Result<Self> {
        let dim = |v: usize, what: &str| {
            u16::try_from(v)
                .ok()
                .filter(|&v| v > 0)
                .ok_or_else(|| std::io::Error::other(format!("GIF {what} {v}: must be 1..=65535")))
        };
        let (w, h) = (dim(width, "width")?, dim(height, "height")?);
        if !(1..=100).contains(&fps) {
            return Err(std::io::Error::other(format!("GIF at {fps} frames per second: must be 1..=100")));
        }
        let enc = Self::header(w, h)?;
        let delay_cs = (100.0 / fps as f64).round() as u16;
        Ok(Self { path, enc, width: w, height: h, delay_cs, frames: 0 })
    }

    /// An encoder that has written the header, screen descriptor and loop
    /// extension (and nothing else) into its buffer.
    fn header(w: u16, h: u16) -> std::io::Result<gif::Encoder<Vec<u8>>> {
        let mut enc = gif::Encoder::new(Vec::new(), w, h, &[]).map_err(std::io::Error::other)?;
        enc.set_repeat(gif::Repeat::Infinite).map_err(std::io::Error::other)?;
        Ok(enc)
    }

    /// Appends a frame and rewrites the file.
    pub fn push(&mut self, img: &Image) -> std::io::Result<()> {
        if (img.width, img.height) != (self.width as usize, self.height as usize) {
            return Err(std::io::Error::other(format!(
                "a {}x{} frame in a {}x{} GIF",
                img.width, img.height, self.width, self.height
            )));
        }
        let mut frame = gif::Frame::from_rgb_speed(self.width, self.height, &img.rgb, GIF_QUANT_SPEED);
        frame.delay = self.delay_cs;
        self.enc.write_frame(&frame).map_err(std::io::Error::other)?;
        self.frames += 1;
        self.write()
    }

    /// The file with the trailer appended, written atomically.
    fn write(&self) -> std::io::Result<()> {
        let mut bytes = Vec::with_capacity(self.enc.get_ref().len() + 1);
        bytes.extend_from_slice(self.enc.get_ref());
        bytes.push(0x3B);
        write_atomic(&self.path, &bytes)
    }

    /// Frames so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }
    /// The encoded frames so far, header first, without the trailer (what
    /// a checkpoint keeps).
    pub fn bytes(&self) -> &[u8] {
        self.enc.get_ref()
    }
    /// The file it is written to.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// Delay between frames, centiseconds.
    pub fn delay_cs(&self) -> u16 {
        self.delay_cs
    }

    /// Continues an animation from [`GifAnimation::bytes`] and its frame
    /// count (a checkpoint's restore) and rewrites the file. Refuses bytes
    /// that do not start with this animation's own header (another size).
    pub fn resume(&mut self, bytes: Vec<u8>, frames: u64) -> std::io::Result<()> {
        let fresh = Self::header(self.width, self.height)?;
        if !bytes.starts_with(fresh.get_ref()) {
            return Err(std::io::Error::other(format!(
                "the saved animation is not a {}x{} looping GIF",
                self.width, self.height
            )));
        }
        *self.enc.get_mut() = bytes;
        self.frames = frames;
        self.write()
    }
}

/// One decoded GIF frame.
#[derive(Clone, Debug, PartialEq)]
pub struct GifFrame {
    /// Its pixels as RGB8 (the frame's own rectangle).
    pub image: Image,
    /// Its delay, centiseconds.
    pub delay_cs: u16,
}

/// Reads every frame of a GIF (a check that the file is complete: a
/// truncated one fails).
pub fn read_gif(path: &Path) -> std::io::Result<Vec<GifFrame>> {
    let err = |e: gif::DecodingError| std::io::Error::other(format!("{}: {e}", path.display()));
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut d = opts.read_info(std::io::BufReader::new(std::fs::File::open(path)?)).map_err(err)?;
    let mut out = Vec::new();
    while let Some(f) = d.read_next_frame().map_err(err)? {
        let rgb = f.buffer.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
        let image = Image { width: f.width as usize, height: f.height as usize, rgb };
        out.push(GifFrame { image, delay_cs: f.delay });
    }
    Ok(out)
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
        // A frame-sized picture: smooth gradients, flat runs and noise, the
        // kinds of rows the compressor handles differently.
        let (w, h) = (320u32, 200u32);
        let mut seed = 7u32;
        let rgb: Vec<u8> = (0..3 * w * h)
            .map(|i| {
                let (x, y) = ((i / 3) % w, (i / 3) / w);
                seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                match y / 50 {
                    0 => (x + i % 3 * 40) as u8,
                    1 => 30,
                    2 => (seed >> 24) as u8,
                    _ => ((x * y) % 256) as u8,
                }
            })
            .collect();
        write_png(&p, &Image { width: w as usize, height: h as usize, rgb: rgb.clone() }).unwrap();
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

    fn decode_gif(path: &Path) -> Vec<(Vec<u8>, u16)> {
        read_gif(path).unwrap().into_iter().map(|f| (f.image.rgb, f.delay_cs)).collect()
    }

    /// A GIF holds every frame pushed, with the delay from the frame rate;
    /// frames of at most 256 colours come back exactly, a smooth gradient
    /// (4096 colours) within a stated bound; after each push the file on
    /// disk is a complete GIF; and an animation resumed from its bytes
    /// writes the same file as one never interrupted.
    #[test]
    fn gif_animation_round_trip_and_resume() {
        let dir = std::env::temp_dir().join(format!("lbm-gif-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (w, h) = (64usize, 48usize);
        // Frame 0 and 1: four colours in quadrants, moved by one pixel.
        let quads = |shift: usize| {
            let mut rgb = Vec::with_capacity(3 * w * h);
            for y in 0..h {
                for x in 0..w {
                    let c = [[250, 10, 10], [10, 250, 10], [10, 10, 250], [200, 200, 30]]
                        [((x + shift) * 2 / w).min(1) + 2 * (y * 2 / h)];
                    rgb.extend_from_slice(&c);
                }
            }
            Image { width: w, height: h, rgb }
        };
        // Frame 2: red along x, green along y (64 x 48 distinct colours).
        let grad = Image {
            width: w,
            height: h,
            rgb: (0..w * h).flat_map(|i| [(i % w * 4) as u8, (i / w * 5) as u8, 128]).collect(),
        };
        let frames = [quads(0), quads(1), grad];

        let full = dir.join("full.gif");
        let mut a = GifAnimation::new(full.clone(), w, h, 15).unwrap();
        assert_eq!(a.delay_cs(), 7, "15 fps: round(100 / 15) centiseconds");
        let mut after_two = Vec::new();
        for (k, f) in frames.iter().enumerate() {
            a.push(f).unwrap();
            let got = decode_gif(&full);
            assert_eq!(got.len(), k + 1, "the file after {} pushes is a complete GIF of them", k + 1);
            if k == 1 {
                after_two = a.bytes().to_vec();
            }
        }
        assert_eq!(a.frames(), 3);
        let got = decode_gif(&full);
        assert!(got.iter().all(|(_, d)| *d == 7));
        assert_eq!(got[0].0, frames[0].rgb, "four colours are stored exactly");
        assert_eq!(got[1].0, frames[1].rgb);
        // 256 palette entries over the 2-D gradient's 256 x 240 levels of
        // red and green: an even 16 x 16 lattice of entries would leave at
        // most 8 levels per channel, so 8 bounds the mean channel error.
        let err: f64 = got[2].0.iter().zip(&frames[2].rgb).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>()
            / frames[2].rgb.len() as f64;
        println!("gradient frame: mean channel error {err:.2} levels (bound 8)");
        assert!(err <= 8.0, "mean channel error {err}");

        let resumed = dir.join("resumed.gif");
        let mut b = GifAnimation::new(resumed.clone(), w, h, 15).unwrap();
        b.resume(after_two, 2).unwrap();
        assert_eq!(decode_gif(&resumed).len(), 2, "resume rewrites the file at once");
        b.push(&frames[2]).unwrap();
        assert_eq!(std::fs::read(&resumed).unwrap(), std::fs::read(&full).unwrap());

        let mut c = GifAnimation::new(dir.join("other.gif"), w + 1, h, 15).unwrap();
        let e = c.resume(a.bytes().to_vec(), 3).unwrap_err().to_string();
        println!("refused as expected: {e}");
        assert!(e.contains("65x48"), "{e}");
        let e = c.push(&frames[0]).unwrap_err().to_string();
        assert!(e.contains("64x48 frame in a 65x48"), "{e}");
        assert!(GifAnimation::new(dir.join("x.gif"), 0, h, 15).is_err());
        assert!(GifAnimation::new(dir.join("x.gif"), w, h, 0).is_err());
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
