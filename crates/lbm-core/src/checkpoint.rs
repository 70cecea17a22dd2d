//! Checkpoint files: a [`RefinedState`] and named extra sections (what a
//! caller such as the scene pipeline adds: smoke fields, CSV rows, ...) in
//! one versioned, checksummed binary file.
//!
//! Layout (little endian): the magic `LBMCKPT\0`, the format version (u32),
//! the population size in bytes (u8: 4 or 8), the scene hash (a string),
//! the state, the extra sections, and last the FNV-1a 64 hash of every
//! byte before it. Strings and arrays carry their length (u64). Reading
//! checks, in order: the magic, the version, the checksum (a flipped or
//! missing byte anywhere is found here), the precision, then every length
//! against what is left; a file from another scene is refused by the caller
//! comparing [`Checkpoint::scene_hash`].

use crate::backend::GridState;
use crate::error::{LbmError, Result};
use crate::geometry::Geometry;
use crate::grid::Dims;
use crate::real::Real;
use crate::refine::{LiveState, RefinedState};
use crate::solver::{CheckState, SimState};

/// First bytes of every checkpoint.
pub const MAGIC: &[u8; 8] = b"LBMCKPT\0";
/// The format this build writes and reads.
pub const VERSION: u32 = 3;

/// A checkpoint's content.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint<R> {
    /// The scene it belongs to (the caller's hash of it).
    pub scene_hash: String,
    /// The driver's state.
    pub state: RefinedState<R>,
    /// Named sections the caller adds.
    pub extra: Vec<(String, Vec<u8>)>,
}

/// FNV-1a, 64 bits.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn bad(reason: impl Into<String>) -> LbmError {
    LbmError::InvalidParameter { field: "checkpoint", value: "file".into(), reason: reason.into() }
}

/// Little-endian writer.
#[derive(Default)]
pub struct Writer {
    /// What was written.
    pub bytes: Vec<u8>,
}

impl Writer {
    /// A u8.
    pub fn u8(&mut self, v: u8) {
        self.bytes.push(v);
    }
    /// A u64.
    pub fn u64(&mut self, v: u64) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    /// An f64 (bit exact).
    pub fn f64(&mut self, v: f64) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    /// Length-prefixed bytes.
    pub fn bytes(&mut self, b: &[u8]) {
        self.u64(b.len() as u64);
        self.bytes.extend_from_slice(b);
    }
    /// A string.
    pub fn str(&mut self, s: &str) {
        self.bytes(s.as_bytes());
    }
    /// Length-prefixed plain-old-data values, as stored in memory (little endian machines).
    pub fn pod<T: bytemuck::Pod>(&mut self, v: &[T]) {
        self.u64(v.len() as u64);
        self.bytes.extend_from_slice(bytemuck::cast_slice(v));
    }
}

/// Little-endian reader over a checked payload.
pub struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    /// Reads `b` from its start.
    pub fn new(b: &'a [u8]) -> Self {
        Self { b, at: 0 }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.b.len());
        let Some(end) = end else {
            return Err(bad(format!("truncated: {n} bytes wanted at byte {}, {} there", self.at, self.b.len())));
        };
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    /// A u8.
    pub fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }
    /// A u64.
    pub fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }
    /// An f64.
    pub fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }
    /// Length-prefixed bytes.
    pub fn bytes(&mut self) -> Result<&'a [u8]> {
        let n = self.u64()?;
        self.take(usize::try_from(n).map_err(|_| bad("a length beyond memory"))?)
    }
    /// A string.
    pub fn str(&mut self) -> Result<String> {
        String::from_utf8(self.bytes()?.to_vec()).map_err(|_| bad("a string is not UTF-8"))
    }
    /// Length-prefixed plain-old-data values.
    pub fn pod<T: bytemuck::Pod>(&mut self) -> Result<Vec<T>> {
        let n = usize::try_from(self.u64()?).map_err(|_| bad("a length beyond memory"))?;
        let bytes = n.checked_mul(std::mem::size_of::<T>()).ok_or_else(|| bad("a length beyond memory"))?;
        let src = self.take(bytes)?;
        let mut v = vec![T::zeroed(); n];
        bytemuck::cast_slice_mut::<T, u8>(&mut v).copy_from_slice(src);
        Ok(v)
    }
    /// Whether everything was read.
    pub fn done(&self) -> bool {
        self.at == self.b.len()
    }
}

fn put_geom(w: &mut Writer, g: &Geometry) {
    for v in g.dims.arr() {
        w.u64(v as u64);
    }
    w.pod(&g.kind);
    w.pod(&g.solid_id);
    let flat: Vec<f64> = g.velocity.iter().flatten().copied().collect();
    w.pod(&flat);
    // Version 2: the interpolated-wall links.
    let cells: Vec<u32> = g.links.iter().map(|l| l.cell).collect();
    let e: Vec<u8> = g.links.iter().flat_map(|l| l.e.map(|v| v as u8)).collect();
    let delta: Vec<f64> = g.links.iter().map(|l| l.delta).collect();
    w.pod(&cells);
    w.pod(&e);
    w.pod(&delta);
    // Version 3: the spins (omega, pivot per obstacle).
    let spin: Vec<f64> = g.spin.iter().flat_map(|s| s.omega.into_iter().chain(s.pivot)).collect();
    w.pod(&spin);
}

fn get_geom(r: &mut Reader<'_>) -> Result<Geometry> {
    let d: Vec<usize> = (0..3).map(|_| r.u64().map(|v| v as usize)).collect::<Result<_>>()?;
    let dims = Dims::new(d[0], d[1], d[2]);
    let kind: Vec<u8> = r.pod()?;
    let solid_id: Vec<u16> = r.pod()?;
    let flat: Vec<f64> = r.pod()?;
    if kind.len() != dims.cells() || solid_id.len() != dims.cells() || !flat.len().is_multiple_of(3) {
        return Err(bad("a geometry's arrays do not match its dimensions"));
    }
    let velocity = flat.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    let cells: Vec<u32> = r.pod()?;
    let e: Vec<u8> = r.pod()?;
    let delta: Vec<f64> = r.pod()?;
    if e.len() != 3 * cells.len() || delta.len() != cells.len() || cells.iter().any(|&c| c as usize >= dims.cells()) {
        return Err(bad("a geometry's wall links do not match"));
    }
    // Geometry::wall_delta searches the links by cell.
    let sorted = cells.windows(2).all(|w| w[0] <= w[1]);
    let offsets = e.iter().all(|&v| matches!(v as i8, -1..=1));
    if !sorted || !offsets || !delta.iter().all(|d| (0.0..=1.0).contains(d)) {
        return Err(bad("a geometry's wall links are out of order or out of range"));
    }
    let links = (0..cells.len())
        .map(|k| crate::geometry::WallLink {
            cell: cells[k],
            e: [e[3 * k] as i8, e[3 * k + 1] as i8, e[3 * k + 2] as i8],
            delta: delta[k],
        })
        .collect();
    let flat: Vec<f64> = r.pod()?;
    if !flat.len().is_multiple_of(6) || !flat.iter().all(|v| v.is_finite()) {
        return Err(bad("a geometry's spins do not match"));
    }
    let spin = flat
        .chunks(6)
        .map(|c| crate::geometry::GridSpin { omega: [c[0], c[1], c[2]], pivot: [c[3], c[4], c[5]] })
        .collect();
    Ok(Geometry { dims, kind, solid_id, velocity, spin, links })
}

fn put_grid<R: Real>(w: &mut Writer, g: &GridState<R>) {
    w.pod(&g.buffers[0]);
    w.pod(&g.buffers[1]);
    w.u8(g.current as u8);
    match &g.force {
        None => w.u8(0),
        Some(f) => {
            w.u8(1);
            w.pod(f);
        }
    }
}

fn get_grid<R: Real>(r: &mut Reader<'_>) -> Result<GridState<R>> {
    let a = r.pod()?;
    let b = r.pod()?;
    let current = r.u8()? as usize;
    let force = match r.u8()? {
        0 => None,
        1 => Some(r.pod()?),
        _ => return Err(bad("a force-field flag is neither 0 nor 1")),
    };
    Ok(GridState { buffers: [a, b], current, force })
}

fn put_opt_u64(w: &mut Writer, v: Option<u64>) {
    match v {
        None => w.u8(0),
        Some(x) => {
            w.u8(1);
            w.u64(x);
        }
    }
}

fn get_opt_u64(r: &mut Reader<'_>) -> Result<Option<u64>> {
    Ok(match r.u8()? {
        0 => None,
        _ => Some(r.u64()?),
    })
}

/// The checkpoint as bytes.
pub fn encode<R: Real>(c: &Checkpoint<R>) -> Vec<u8> {
    let mut w = Writer::default();
    w.bytes.extend_from_slice(MAGIC);
    w.bytes.extend_from_slice(&VERSION.to_le_bytes());
    w.u8(std::mem::size_of::<R>() as u8);
    w.str(&c.scene_hash);
    let s = &c.state.coarse;
    w.u64(s.step);
    put_geom(&mut w, &s.geom);
    put_opt_u64(&mut w, s.geom_time);
    w.f64(s.check.last_max_speed);
    put_grid(&mut w, &s.grid);
    w.u64(c.state.patches.len() as u64);
    for (offset, live) in &c.state.patches {
        for &o in offset {
            w.u64(o as u64);
        }
        match live {
            None => w.u8(0),
            Some(l) => {
                w.u8(1);
                put_geom(&mut w, &l.geom);
                put_grid(&mut w, &l.grid);
                w.pod(&l.faces[0]);
                w.pod(&l.faces[1]);
                w.u8(l.fresh as u8);
                w.u8(l.filled_now as u8);
                w.f64(l.fine_time);
                w.f64(l.check.last_max_speed);
            }
        }
    }
    w.u64(c.extra.len() as u64);
    for (name, data) in &c.extra {
        w.str(name);
        w.bytes(data);
    }
    let h = fnv1a64(&w.bytes);
    w.u64(h);
    w.bytes
}

/// Reads a checkpoint written by [`encode`] with populations of type `R`.
pub fn decode<R: Real>(bytes: &[u8]) -> Result<Checkpoint<R>> {
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err(bad("not an lbm checkpoint (its first bytes are not LBMCKPT)"));
    }
    if bytes.len() < 12 + 1 + 8 {
        return Err(bad(format!("truncated: {} bytes", bytes.len())));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if version != VERSION {
        return Err(bad(format!("format version {version}; this lbm reads version {VERSION}")));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 8);
    let stored = u64::from_le_bytes(tail.try_into().expect("8 bytes"));
    let computed = fnv1a64(body);
    if stored != computed {
        return Err(bad(format!(
            "checksum mismatch (stored {stored:016x}, computed {computed:016x}): the file is corrupted or truncated"
        )));
    }
    let mut r = Reader::new(&body[12..]);
    let size = r.u8()? as usize;
    if size != std::mem::size_of::<R>() {
        return Err(bad(format!(
            "its populations are {size}-byte floats, this run's are {} ({})",
            std::mem::size_of::<R>(),
            R::NAME
        )));
    }
    let scene_hash = r.str()?;
    let step = r.u64()?;
    let geom = get_geom(&mut r)?;
    let geom_time = get_opt_u64(&mut r)?;
    let check = CheckState { last_max_speed: r.f64()? };
    let grid = get_grid(&mut r)?;
    let coarse = SimState { step, geom, geom_time, check, grid };
    let np = r.u64()? as usize;
    let mut patches = Vec::with_capacity(np.min(1 << 16));
    for _ in 0..np {
        let offset = [r.u64()? as i64, r.u64()? as i64, r.u64()? as i64];
        let live = match r.u8()? {
            0 => None,
            _ => {
                let geom = get_geom(&mut r)?;
                let grid = get_grid(&mut r)?;
                let faces = [r.pod()?, r.pod()?];
                let fresh = r.u8()? != 0;
                let filled_now = r.u8()? != 0;
                let fine_time = r.f64()?;
                let check = CheckState { last_max_speed: r.f64()? };
                Some(LiveState { geom, grid, faces, fresh, filled_now, fine_time, check })
            }
        };
        patches.push((offset, live));
    }
    let ne = r.u64()? as usize;
    let mut extra = Vec::with_capacity(ne.min(1 << 16));
    for _ in 0..ne {
        let name = r.str()?;
        extra.push((name, r.bytes()?.to_vec()));
    }
    if !r.done() {
        return Err(bad("bytes left over after the last section"));
    }
    Ok(Checkpoint { scene_hash, state: RefinedState { coarse, patches }, extra })
}
