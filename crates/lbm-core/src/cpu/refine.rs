//! Refinement stages of the CPU backend (twins of `shaders/refine_*.wgsl`):
//! spatial interpolation into a packed face buffer, temporal interpolation,
//! rescaling, the patch stream-collide, patch filling and shifting.

use rayon::prelude::*;

use super::boundaries::Bounce;
use super::kernel::InterfaceIn;
use super::kernel::{OutPtr, wrap};
use super::stream_collide;
use super::{CpuBackend, CpuGrid};
use crate::backend::{StepParams, feq_shifted};
use crate::error::{LbmError, Result};
use crate::grid::Dims;
use crate::lattice::{Lattice, MAX_Q};
use crate::real::Real;
use crate::refine::{
    FaceLayout, InterpMode, RefineBackend, Rescale, Stencil, TimeLevel, filter_cells_into, mode_stencil, rescale,
    shift_of, temporal_interp,
};

/// A face buffer in host memory: pre-collision populations over a layout,
/// stored shifted by `w_q` like the grids.
#[derive(Clone, Debug)]
pub struct CpuFace<R> {
    layout: FaceLayout,
    entries: Vec<(u32, u32)>,
    data: Vec<R>,
    /// Whether the layout's cells strictly increase (so parallel writes at
    /// them never meet); the layouts the driver builds always do.
    distinct: bool,
    cache: Option<SpatialCache<R>>,
    /// Per-call work space of spatial interpolation, kept between calls.
    scratch: Scratch<R>,
}

/// Cells per block of the spatial interpolation's work space.
const LANES: usize = 16;

/// Work space of [`RefineBackend::spatial_interp`]: per gathered cell, its
/// slots ([`at`]).
#[derive(Clone, Debug, Default)]
struct Scratch<R> {
    /// Populations: the pre-collision values (`Q` slots). Moment modes:
    /// `rho - 1`, `u` and `f - f^eq` (`4 + Q` slots).
    cells: Vec<R>,
    /// Filtered moments: each stencil cell's averaged `f - f^eq` (`Q` slots).
    filtered: Vec<R>,
}

/// Slot `slot` of gathered cell `g` in a work space of `slots` slots per
/// cell (each cell's slots side by side, so the sums over directions run
/// over contiguous values).
#[inline(always)]
fn at(g: usize, slots: usize, slot: usize) -> usize {
    g * slots + slot
}

/// What spatial interpolation derives from the coarse geometry alone, kept
/// while the coarse grid and its geometry stay the same (a static patch
/// builds it once).
#[derive(Clone, Debug)]
struct SpatialCache<R> {
    /// [`CpuGrid::geom_key`] of the coarse grid it was built for, the mode
    /// (stencil order, the filter's neighbour lists), and whether the cells
    /// are read as stored ([`TimeLevel::Stored`]) rather than pulled.
    key: (u64, InterpMode, bool),
    /// Per node, its stencil's entries of nonzero weight (index into
    /// `cells`, index among the stencil cells, weight), in stencil order:
    /// `entries[start[k]..start[k + 1]]`. None (no fluid coarse
    /// neighbour): the rest state.
    start: Vec<u32>,
    entries: Vec<(u32, u32, R)>,
    /// The gathered coarse cells, in increasing order: the stencils' cells
    /// and the further cells the filter reads.
    cells: Vec<u32>,
    /// How many cells the stencils use.
    centres: usize,
    /// Per block of [`LANES`] gathered cells: whether they are consecutive
    /// cells all read by the plain pull (so each direction is one
    /// contiguous run of the source buffer).
    runs: Vec<bool>,
    /// Per gathered cell: [`PLAIN`] where every direction is read at
    /// `q s + c + offset[q]` (planes `s` cells apart, [`CpuGrid::stride`]),
    /// else its row in `pulls`.
    special: Vec<u32>,
    /// The plain pull's offset per direction (`-e_q` as a cell index
    /// step; 0 for cells read as stored).
    offset: [isize; MAX_Q],
    /// Per cell and direction: how the pre-collision value is read (a
    /// plain pull, a periodic wrap, or a bounce-back with Ladd's term,
    /// half-way or interpolated), for cells whose reads are not all plain.
    pulls: Vec<[Pull<R>; MAX_Q]>,
    /// Filtered moments: per stencil cell, the gathered cells whose
    /// non-equilibrium parts it averages (itself first):
    /// `filter[filter_start[i]..filter_start[i + 1]]`.
    filter_start: Vec<u32>,
    filter: Vec<u32>,
}

/// [`SpatialCache::special`]: every read is the plain pull.
const PLAIN: u32 = u32::MAX;

/// One pre-collision read: `bounce.value(buf[at], buf)` (a plain pull
/// or a half-way bounce-back reads only `buf[at]`).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Pull<R> {
    at: u32,
    bounce: Bounce<R>,
}

impl<R: Real> Pull<R> {
    fn plain(at: usize) -> Self {
        Self { at: at as u32, bounce: Bounce::plain(R::zero()) }
    }
    #[inline]
    fn read(&self, buf: &[R]) -> R {
        self.bounce.value(buf[self.at as usize], buf)
    }
}

impl<R: Real> SpatialCache<R> {
    fn build<L: Lattice>(coarse: &CpuGrid<R>, layout: &FaceLayout, mode: InterpMode, stored: bool) -> Self {
        let d = coarse.spec.dims;
        let n = d.cells();
        let filtered = mode == InterpMode::FilteredMoments;
        let st: Vec<Option<Stencil>> =
            layout.positions.par_iter().map(|&p| mode_stencil(mode, &coarse.spec, &coarse.geom, p)).collect();
        // The cells read, marked on the grid so that they come out in
        // increasing order without a sort: the stencils' cells (of nonzero
        // weight), then the further cells the filter averages. This costs
        // about 9 bytes and two scans per cell of the source grid on every
        // build, which a moving body pays every step: cheap on the grids
        // measured (docs/performance.md), a cost on a large coarse grid
        // with a small face.
        const CENTRE: u8 = 2;
        const FILTERED: u8 = 1;
        let mut mark = vec![0u8; n];
        for s in st.iter().flatten() {
            for &(c, w) in s.iter() {
                if w != 0.0 {
                    mark[c] = CENTRE;
                }
            }
        }
        let centres: Vec<usize> = (0..n).filter(|&c| mark[c] == CENTRE).collect();
        // Per centre, the cells its filter averages (itself first), flat.
        let (lists, list_len): (Vec<usize>, Vec<u32>) = if filtered {
            let parts: Vec<(Vec<usize>, Vec<u32>)> = centres
                .par_chunks(256)
                .map(|chunk| {
                    let mut flat = Vec::with_capacity(chunk.len() * L::Q);
                    let mut len = Vec::with_capacity(chunk.len());
                    for &c in chunk {
                        let k = flat.len();
                        filter_cells_into::<L>(&coarse.spec, &coarse.geom, c, &mut flat);
                        len.push((flat.len() - k) as u32);
                    }
                    (flat, len)
                })
                .collect();
            parts.into_iter().fold((vec![], vec![]), |(mut f, mut l), (pf, pl)| {
                f.extend(pf);
                l.extend(pl);
                (f, l)
            })
        } else {
            (vec![], vec![])
        };
        for &c in &lists {
            if mark[c] == 0 {
                mark[c] = FILTERED;
            }
        }
        let cells: Vec<usize> = (0..n).filter(|&c| mark[c] != 0).collect();
        // Each marked cell's index among the gathered cells, and each
        // centre's among the centres.
        let mut slot = vec![u32::MAX; n];
        for (i, &c) in cells.iter().enumerate() {
            slot[c] = i as u32;
        }
        let mut centre_slot = vec![u32::MAX; n];
        for (i, &c) in centres.iter().enumerate() {
            centre_slot[c] = i as u32;
        }
        let mut filter_start = Vec::with_capacity(list_len.len() + 1);
        filter_start.push(0u32);
        for &l in &list_len {
            filter_start.push(filter_start.last().expect("pushed") + l);
        }
        let filter: Vec<u32> = lists.iter().map(|&x| slot[x]).collect();
        let mut start = Vec::with_capacity(st.len() + 1);
        start.push(0u32);
        let mut entries = vec![];
        for s in &st {
            if let Some(s) = s {
                entries
                    .extend(s.iter().filter(|e| e.1 != 0.0).map(|&(c, w)| (slot[c], centre_slot[c], R::from_f64(w))));
            }
            start.push(entries.len() as u32);
        }
        let offset = if stored { [0; MAX_Q] } else { plain_offsets::<L>(d) };
        // Each cell's reads, unless they are all the plain pull.
        let (special, pulls) =
            if stored { (vec![PLAIN; cells.len()], vec![]) } else { pull_rows::<L, R>(coarse, &cells, &offset) };
        let runs = (0..cells.len().div_ceil(LANES))
            .map(|b| {
                let g = b * LANES..(b + 1) * LANES;
                g.end <= cells.len()
                    && cells[g.end - 1] - cells[g.start] == LANES - 1
                    && special[g].iter().all(|&s| s == PLAIN)
            })
            .collect();
        Self {
            key: (coarse.geom_key, mode, stored),
            start,
            entries,
            cells: cells.iter().map(|&c| c as u32).collect(),
            centres: centres.len(),
            runs,
            special,
            offset,
            pulls,
            filter_start,
            filter,
        }
    }

    /// The pre-collision values of gathered cells `g0..g0 + LANES` (lanes
    /// past the end stay zero), direction by direction, from `buf` (planes
    /// `n` cells apart, [`CpuGrid::stride`]).
    #[inline]
    fn gather<L: Lattice>(&self, buf: &[R], n: usize, g0: usize) -> [[R; LANES]; MAX_Q] {
        let mut f = [[R::zero(); LANES]; MAX_Q];
        if self.runs[g0 / LANES] {
            let c = self.cells[g0] as usize;
            for q in 0..L::Q {
                let i = (q * n + c).wrapping_add_signed(self.offset[q]);
                f[q].copy_from_slice(&buf[i..i + LANES]);
            }
            return f;
        }
        for j in 0..LANES.min(self.cells.len() - g0) {
            let g = g0 + j;
            let c = self.cells[g] as usize;
            match self.special[g] {
                PLAIN => {
                    for q in 0..L::Q {
                        f[q][j] = buf[(q * n + c).wrapping_add_signed(self.offset[q])];
                    }
                }
                row => {
                    let p = &self.pulls[row as usize];
                    for q in 0..L::Q {
                        f[q][j] = p[q].read(buf);
                    }
                }
            }
        }
        f
    }
}

/// The plain pull's offset per direction on a grid of `d`: `-e_q` as a
/// cell index step (0 past `L::Q`).
fn plain_offsets<L: Lattice>(d: Dims) -> [isize; MAX_Q] {
    let step = [1i64, d.nx as i64, (d.nx * d.ny) as i64];
    std::array::from_fn(
        |q| {
            if q >= L::Q { 0 } else { -(0..3).map(|a| L::E[q][a] as i64 * step[a]).sum::<i64>() as isize }
        },
    )
}

/// The pre-collision reads of each of `cells` (fluid cells of `grid`),
/// direction by direction, from the grid's boundary tables: a direction
/// with a bounce-back link reads through it, any other is the pull from
/// the cell `-e_q` away (wrapped across a periodic face, clamped at any
/// other, as the stream-collide kernel pulls). Per cell, [`PLAIN`] where
/// every read is the plain pull `q s + c + offset[q]` from inside the grid
/// (planes `s` cells apart, [`CpuGrid::stride`]),
/// else its row in the second vector, which holds only those cells' rows
/// (most cells are plain, and a row per cell would be 380 bytes each).
#[allow(clippy::type_complexity)]
fn pull_rows<L: Lattice, R: Real>(
    grid: &CpuGrid<R>,
    cells: &[usize],
    offset: &[isize; MAX_Q],
) -> (Vec<u32>, Vec<[Pull<R>; MAX_Q]>) {
    let d = grid.spec.dims;
    let (n, dn) = (grid.stride(), d.arr());
    let per: [bool; 3] = std::array::from_fn(|a| grid.spec.boundaries.periodic_axis(a));
    let bc = &grid.bc;
    // The axes some direction moves along (z is not one on D2Q9).
    let moves: [bool; 3] = std::array::from_fn(|a| (0..L::Q).any(|q| L::E[q][a] != 0));
    let row_of = |c: usize| -> Option<[Pull<R>; MAX_Q]> {
        debug_assert!(!grid.geom.kind_at(c).is_solid(), "a gathered cell is fluid");
        let x = d.coords(c);
        let r = x[1] + d.ny * x[2];
        let links = &bc.links[bc.row_links[r] as usize..bc.row_links[r + 1] as usize];
        let lo = links.partition_point(|l| (l.x as usize) < x[0]);
        let mine = &links[lo..lo + links[lo..].partition_point(|l| l.x as usize == x[0])];
        // No link and one cell or more from every edge a direction crosses:
        // each read is `c - e_q`, inside the grid, the plain pull.
        let mut interior = mine.is_empty();
        for a in 0..3 {
            interior &= !moves[a] || (x[a] >= 1 && x[a] + 1 < dn[a]);
        }
        if interior {
            return None;
        }
        let mut plain = mine.is_empty();
        let mut row = [Pull::plain(0); MAX_Q];
        for q in 0..L::Q {
            if let Some(l) = mine.iter().find(|l| usize::from(l.q) == q) {
                row[q] = Pull { at: (L::OPP[q] * n + c) as u32, bounce: l.bounce };
                continue;
            }
            let e = L::E[q];
            let mut inside = true;
            let mut s = [0usize; 3];
            for a in 0..3 {
                let v = x[a] as i64 - e[a] as i64;
                inside &= v >= 0 && v < dn[a] as i64;
                s[a] = wrap(v, dn[a], per[a]);
            }
            let s = d.idx(s[0], s[1], s[2]);
            plain &= inside && s as isize == c as isize + offset[q];
            row[q] = Pull::plain(q * n + s);
        }
        (!plain).then_some(row)
    };
    let parts: Vec<(Vec<u32>, Vec<[Pull<R>; MAX_Q]>)> = cells
        .par_chunks(1024)
        .map(|chunk| {
            let mut special = Vec::with_capacity(chunk.len());
            let mut rows = vec![];
            for &c in chunk {
                match row_of(c) {
                    None => special.push(PLAIN),
                    Some(row) => {
                        special.push(rows.len() as u32);
                        rows.push(row);
                    }
                }
            }
            (special, rows)
        })
        .collect();
    let mut special = Vec::with_capacity(cells.len());
    let mut rows = Vec::with_capacity(parts.iter().map(|p| p.1.len()).sum());
    for (s, r) in parts {
        let base = rows.len() as u32;
        special.extend(s.into_iter().map(|i| if i == PLAIN { PLAIN } else { base + i }));
        rows.extend(r);
    }
    (special, rows)
}

impl<R> CpuFace<R> {
    /// The layout it covers.
    pub fn layout(&self) -> &FaceLayout {
        &self.layout
    }
}

impl<L: Lattice, R: Real> RefineBackend for CpuBackend<L, R> {
    type FaceBuffer = CpuFace<R>;

    fn create_face_buffer(&self, layout: &FaceLayout) -> Result<CpuFace<R>> {
        let nx = layout.dims.nx as u32;
        let entries = layout.cells.iter().enumerate().map(|(k, &c)| (c % nx, k as u32)).collect();
        Ok(CpuFace {
            layout: layout.clone(),
            entries,
            data: vec![R::zero(); L::Q * layout.len()],
            distinct: layout.cells.windows(2).all(|w| w[0] < w[1]),
            cache: None,
            scratch: Scratch::default(),
        })
    }

    fn upload_face(&self, face: &mut CpuFace<R>, f: &[R]) -> Result<()> {
        if f.len() != face.data.len() {
            return Err(LbmError::LengthMismatch { what: "face buffer", expected: face.data.len(), got: f.len() });
        }
        let m = face.layout.len();
        for (i, (d, &v)) in face.data.iter_mut().zip(f).enumerate() {
            *d = v - R::from_f64(L::W[i / m.max(1)]);
        }
        Ok(())
    }

    fn download_face(&self, face: &CpuFace<R>) -> Result<Vec<R>> {
        Ok(super::unshift::<L, R>(&face.data, face.layout.len(), face.layout.len()))
    }

    fn save_face(&self, face: &CpuFace<R>) -> Result<Vec<R>> {
        Ok(face.data.clone())
    }

    fn load_face(&self, face: &mut CpuFace<R>, raw: &[R]) -> Result<()> {
        if raw.len() != face.data.len() {
            return Err(LbmError::LengthMismatch {
                what: "saved face buffer",
                expected: face.data.len(),
                got: raw.len(),
            });
        }
        face.data.copy_from_slice(raw);
        Ok(())
    }

    fn spatial_interp(
        &self,
        coarse: &CpuGrid<R>,
        level: TimeLevel,
        mode: InterpMode,
        face: &mut CpuFace<R>,
    ) -> Result<()> {
        let buf = match level {
            TimeLevel::Current | TimeLevel::Stored => &coarse.f[coarse.cur],
            TimeLevel::Previous => &coarse.f[1 - coarse.cur],
        };
        let stored = level == TimeLevel::Stored;
        let half = R::from_f64(0.5);
        let force = coarse.spec.force.map(R::from_f64);
        let filtered = mode == InterpMode::FilteredMoments;
        let moments = mode != InterpMode::Populations;
        if face.cache.as_ref().is_none_or(|c| c.key != (coarse.geom_key, mode, stored)) {
            face.cache = Some(self.run(|| SpatialCache::build::<L>(coarse, &face.layout, mode, stored)));
        }
        let CpuFace { layout, data, cache, scratch, .. } = face;
        let cache = cache.as_ref().expect("built above");
        let (n, m) = (coarse.stride(), layout.len());
        let slots = if moments { 4 + L::Q } else { L::Q };
        let gathered = cache.cells.len();
        scratch.cells.resize(gathered.div_ceil(LANES) * slots * LANES, R::zero());
        self.run(|| {
            // The pre-collision populations of each coarse cell the stencils
            // touch, pulled once (neighbouring fine nodes share cells); in
            // the moment modes, each cell's rho - 1, u and f - f^eq instead.
            scratch.cells.par_chunks_mut(slots * LANES).enumerate().for_each(|(b, out)| {
                let f = cache.gather::<L>(buf, n, b * LANES);
                if !moments {
                    for q in 0..L::Q {
                        for j in 0..LANES {
                            out[at(j, slots, q)] = f[q][j];
                        }
                    }
                    return;
                }
                let (rd, u) = lane_moments::<L, R>(&f, force, half);
                let mut neq = [[R::zero(); LANES]; MAX_Q];
                for q in 0..L::Q {
                    for j in 0..LANES {
                        neq[q][j] = f[q][j] - feq_shifted::<L, R>(q, rd[j], [u[0][j], u[1][j], u[2][j]]);
                    }
                }
                for j in 0..LANES {
                    out[at(j, slots, 0)] = rd[j];
                    for a in 0..3 {
                        out[at(j, slots, 1 + a)] = u[a][j];
                    }
                    for q in 0..L::Q {
                        out[at(j, slots, 4 + q)] = neq[q][j];
                    }
                }
            });
            // Filtered moments: the non-equilibrium part averaged over each
            // stencil cell and its fluid neighbours.
            if filtered {
                let centres = cache.centres;
                scratch.filtered.resize(centres.div_ceil(LANES) * L::Q * LANES, R::zero());
                let cells = &scratch.cells;
                scratch.filtered.par_chunks_mut(L::Q * LANES).enumerate().for_each(|(b, out)| {
                    for j in 0..LANES.min(centres - b * LANES) {
                        let i = b * LANES + j;
                        let list = &cache.filter[cache.filter_start[i] as usize..cache.filter_start[i + 1] as usize];
                        let mut sum = [R::zero(); MAX_Q];
                        for &g in list {
                            let neq = &cells[at(g as usize, slots, 4)..at(g as usize, slots, 4 + L::Q)];
                            for (s, &x) in sum[..L::Q].iter_mut().zip(neq) {
                                *s += x;
                            }
                        }
                        let inv = R::one() / R::from_f64(list.len() as f64);
                        for q in 0..L::Q {
                            out[at(j, L::Q, q)] = sum[q] * inv;
                        }
                    }
                });
            }
            // Each node from its stencil, straight into the face buffer.
            let (cells, filt) = (&scratch.cells, &scratch.filtered);
            let out = OutPtr(data.as_mut_ptr());
            const NODES: usize = 64;
            (0..m.div_ceil(NODES)).into_par_iter().for_each(|b| {
                for k in b * NODES..m.min((b + 1) * NODES) {
                    let entries = &cache.entries[cache.start[k] as usize..cache.start[k + 1] as usize];
                    // No fluid coarse neighbour: rest state (the driver marks such nodes solid).
                    let mut v = [R::zero(); MAX_Q];
                    if !moments {
                        for &(g, _, w) in entries {
                            let f = &cells[at(g as usize, slots, 0)..at(g as usize, slots, L::Q)];
                            for (v, &x) in v[..L::Q].iter_mut().zip(f) {
                                *v += w * x;
                            }
                        }
                    } else if !entries.is_empty() {
                        // Interpolate rho, u and f_neq; rebuild f = f^eq(rho, u) + f_neq.
                        let (mut rd, mut u) = (R::zero(), [R::zero(); 3]);
                        let mut neq = [R::zero(); MAX_Q];
                        for &(g, i, w) in entries {
                            let g = g as usize;
                            rd += w * cells[at(g, slots, 0)];
                            for a in 0..3 {
                                u[a] += w * cells[at(g, slots, 1 + a)];
                            }
                            let x = if filtered {
                                &filt[at(i as usize, L::Q, 0)..at(i as usize, L::Q, L::Q)]
                            } else {
                                &cells[at(g, slots, 4)..at(g, slots, 4 + L::Q)]
                            };
                            for (s, &x) in neq[..L::Q].iter_mut().zip(x) {
                                *s += w * x;
                            }
                        }
                        for q in 0..L::Q {
                            v[q] = feq_shifted::<L, R>(q, rd, u) + neq[q];
                        }
                    }
                    for q in 0..L::Q {
                        // SAFETY: node k's values are written by this block only, inside `data`.
                        unsafe { out.run_mut(q * m + k, 1)[0] = v[q] };
                    }
                }
            });
        });
        Ok(())
    }

    fn temporal_interp(&self, a: &CpuFace<R>, b: &CpuFace<R>, w: f64, out: &mut CpuFace<R>) -> Result<()> {
        if a.data.len() != b.data.len() || a.data.len() != out.data.len() {
            return Err(LbmError::LengthMismatch { what: "face buffers", expected: a.data.len(), got: b.data.len() });
        }
        temporal_interp(&a.data, &b.data, R::from_f64(w), &mut out.data);
        Ok(())
    }

    fn rescale(&self, face: &mut CpuFace<R>, r: &Rescale) -> Result<()> {
        // Node blocks in parallel: each block is transposed into its own small
        // SoA buffer, rescaled, and written back.
        let m = face.layout.len();
        let shift = shift_of::<L, R>(true);
        const BLOCK: usize = 256;
        let data = OutPtr(face.data.as_mut_ptr());
        self.run(|| {
            (0..m.div_ceil(BLOCK)).into_par_iter().for_each(|b| {
                let (k0, len) = (b * BLOCK, BLOCK.min(m - b * BLOCK));
                // SAFETY: block b alone reads and writes nodes k0..k0 + len
                // of each direction, which lie inside the buffer.
                let run = |q: usize| unsafe { data.run_mut(q * m + k0, len) };
                let mut v = vec![R::zero(); L::Q * len];
                for q in 0..L::Q {
                    v[q * len..(q + 1) * len].copy_from_slice(run(q));
                }
                rescale::<L, R>(&mut v, len, r, &shift);
                for q in 0..L::Q {
                    run(q).copy_from_slice(&v[q * len..(q + 1) * len]);
                }
            })
        });
        Ok(())
    }

    fn stream_collide_patch(&self, fine: &mut CpuGrid<R>, iface: &CpuFace<R>, p: &StepParams<R>) -> Result<()> {
        if iface.layout.dims != fine.spec.dims {
            return Err(LbmError::Backend("interface layout does not match the patch grid".into()));
        }
        let i = InterfaceIn {
            row_start: &iface.layout.row_start,
            entries: &iface.entries,
            face: &iface.data,
            m: iface.layout.len(),
        };
        self.run(|| stream_collide::run::<L, R>(fine, p, Some(&i), self.fast_paths));
        Ok(())
    }

    fn fill_patch(&self, fine: &mut CpuGrid<R>, face: &CpuFace<R>, p: &StepParams<R>) -> Result<()> {
        write_collided::<L, R>(self, fine, face, p, true);
        Ok(())
    }

    fn fill_current(&self, grid: &mut CpuGrid<R>, face: &CpuFace<R>, p: &StepParams<R>) -> Result<()> {
        if face.layout.dims != grid.spec.dims {
            return Err(LbmError::Backend("fill_current: the face layout does not match the grid".into()));
        }
        write_collided::<L, R>(self, grid, face, p, false);
        Ok(())
    }

    fn shift_patch(&self, fine: &mut CpuGrid<R>, by: [i32; 3]) -> Result<()> {
        for a in 0..3 {
            fine.spec.origin[a] += by[a] as f64 * fine.spec.spacing;
        }
        fine.changed();
        // Stencils read through the origin: caches built on the old one are stale.
        fine.geom_key = super::next_key();
        let d = fine.spec.dims;
        let n = fine.stride();
        let dn = d.arr();
        for buf in fine.f.iter_mut() {
            let old = buf.clone();
            for q in 0..L::Q {
                for z in 0..d.nz {
                    for y in 0..d.ny {
                        for x in 0..d.nx {
                            let s = [x as i64 + by[0] as i64, y as i64 + by[1] as i64, z as i64 + by[2] as i64];
                            if (0..3).all(|a| s[a] >= 0 && s[a] < dn[a] as i64) {
                                buf[q * n + d.idx(x, y, z)] =
                                    old[q * n + d.idx(s[0] as usize, s[1] as usize, s[2] as usize)];
                            }
                        }
                    }
                }
            }
        }
        Ok(())
    }
}

/// The layout's pre-collision values collided once (the grid's operator,
/// `p`'s uniform force) and written at its cells: into the current buffer,
/// and into the previous one too when `both`. Blocks of nodes in parallel
/// where the layout's cells are distinct (the per-node arithmetic does not
/// depend on the blocks).
fn write_collided<L: Lattice, R: Real>(
    b: &CpuBackend<L, R>,
    grid: &mut CpuGrid<R>,
    face: &CpuFace<R>,
    p: &StepParams<R>,
    both: bool,
) {
    grid.changed();
    let (n, stride) = (grid.spec.dims.cells(), grid.stride());
    let cells = &face.layout.cells;
    let m = face.layout.len();
    let collision = grid.spec.collision;
    let [f0, f1] = &mut grid.f;
    let (cur, prev) = if grid.cur == 0 { (f0, f1) } else { (f1, f0) };
    // The parallel writes need distinct cells inside the grid; anything else
    // takes the serial, bounds-checked path.
    let inside =
        cells.last().is_none_or(|&c| (c as usize) < n) && cur.len() >= L::Q * stride && prev.len() >= L::Q * stride;
    if !(face.distinct && inside) {
        stream_collide::collide_soa::<L, R>(&collision, p, &face.data, m, 0..m, |k0, q, v| {
            for (&c, &v) in cells[k0..k0 + v.len()].iter().zip(v) {
                cur[q * stride + c as usize] = v;
                if both {
                    prev[q * stride + c as usize] = v;
                }
            }
        });
        return;
    }
    let (cur, prev) = (OutPtr(cur.as_mut_ptr()), OutPtr(prev.as_mut_ptr()));
    const NODES: usize = 256;
    b.run(|| {
        (0..m.div_ceil(NODES)).into_par_iter().for_each(|blk| {
            let range = blk * NODES..m.min((blk + 1) * NODES);
            stream_collide::collide_soa::<L, R>(&collision, p, &face.data, m, range, |k0, q, v| {
                let cells = &cells[k0..k0 + v.len()];
                // SAFETY: the cells are distinct and below n (checked
                // above), and nodes k0.. are in this block only.
                let put = |out: &OutPtr<R>| {
                    for (&c, &v) in cells.iter().zip(v) {
                        unsafe { out.run_mut(q * stride + c as usize, 1)[0] = v };
                    }
                };
                put(&cur);
                if both {
                    put(&prev);
                }
            });
        })
    });
}

/// Per lane of `f`: the density deviation `sum f_q` and Guo's velocity
/// `(sum e_q f_q + F / 2) / rho`, the sums in the order of `q`; the zero
/// components of `e_q` are skipped and the unit ones added or subtracted.
#[inline(always)]
fn lane_moments<L: Lattice, R: Real>(f: &[[R; LANES]; MAX_Q], force: [R; 3], half: R) -> ([R; LANES], [[R; LANES]; 3]) {
    let mut rd = [R::zero(); LANES];
    let mut j = [[R::zero(); LANES]; 3];
    for q in 0..L::Q {
        for l in 0..LANES {
            rd[l] += f[q][l];
        }
        for a in 0..3 {
            match L::E[q][a] {
                1 => (0..LANES).for_each(|l| j[a][l] += f[q][l]),
                -1 => (0..LANES).for_each(|l| j[a][l] -= f[q][l]),
                _ => {}
            }
        }
    }
    let mut u = [[R::zero(); LANES]; 3];
    for l in 0..LANES {
        let rho = R::one() + rd[l];
        for a in 0..3 {
            u[a][l] = (j[a][l] + half * force[a]) / rho;
        }
    }
    (rd, u)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lattice::{D2Q9, D3Q19};

    /// Density deviation and velocity of shifted pre-collision populations,
    /// one cell at a time: the per-cell form the spatial interpolation
    /// used before it worked on lanes.
    fn moments<L: Lattice, R: Real>(f: &[R; MAX_Q], force: [R; 3], half: R) -> (R, [R; 3]) {
        let mut rd = R::zero();
        let mut j = [R::zero(); 3];
        for q in 0..L::Q {
            rd += f[q];
            for a in 0..3 {
                j[a] += R::from_f64(L::E[q][a] as f64) * f[q];
            }
        }
        let rho = R::one() + rd;
        (rd, std::array::from_fn(|a| (j[a] + half * force[a]) / rho))
    }

    fn lanes_have_the_per_cell_bits<L: Lattice, R: Real>() {
        let mut rng = crate::test_rng::Rng(0x2545_f491_4f6c_dd1d);
        let mut noise = move || 0.5 * rng.sym();
        for _ in 0..500 {
            let force = [0, 1, 2].map(|_| R::from_f64(1e-4 * noise()));
            let f: [[R; LANES]; MAX_Q] = std::array::from_fn(|q| {
                std::array::from_fn(|_| R::from_f64(if q < L::Q { 0.05 * noise() } else { 0.0 }))
            });
            let (rd, u) = lane_moments::<L, R>(&f, force, R::from_f64(0.5));
            for l in 0..LANES {
                let cell: [R; MAX_Q] = std::array::from_fn(|q| f[q][l]);
                let (want_rd, want_u) = moments::<L, R>(&cell, force, R::from_f64(0.5));
                assert_eq!(rd[l].to_f64().to_bits(), want_rd.to_f64().to_bits(), "rho - 1, lane {l}");
                for a in 0..3 {
                    assert_eq!(u[a][l].to_f64().to_bits(), want_u[a].to_f64().to_bits(), "u_{a}, lane {l}");
                }
            }
        }
    }

    /// The lane form skips the zero components of `e_q` and adds or
    /// subtracts the unit ones; on finite values that gives the per-cell
    /// form's bits (x + 0 * f = x, x + (-1) * f = x - f).
    #[test]
    fn lane_moments_have_the_per_cell_bits() {
        lanes_have_the_per_cell_bits::<D3Q19, f32>();
        lanes_have_the_per_cell_bits::<D3Q19, f64>();
        lanes_have_the_per_cell_bits::<D2Q9, f32>();
        lanes_have_the_per_cell_bits::<D2Q9, f64>();
    }
}

#[cfg(test)]
mod pull_tests {
    use super::*;
    use crate::backend::Backend;
    use crate::geometry::{Geometry, Obstacle, Shape, Source, Walls, pull_source};
    use crate::grid::{Boundaries, Face, FaceBc, GridSpec};
    use crate::lattice::{D2Q9, D3Q19};

    /// Each cell's reads from `pull_source` itself, the form the cache was
    /// built with before it read the boundary tables.
    fn by_pull_source<L: Lattice>(grid: &CpuGrid<f64>, c: usize) -> [Pull<f64>; MAX_Q] {
        let d = grid.spec.dims;
        let n = grid.stride();
        std::array::from_fn(|q| {
            if q >= L::Q {
                return Pull::plain(0);
            }
            match pull_source(&grid.geom, &grid.spec.boundaries.faces, d.coords(c), L::E[q]) {
                Source::Cell(s) => Pull::plain(q * n + s),
                Source::BounceBack { velocity, wall, .. } => {
                    Pull { at: (L::OPP[q] * n + c) as u32, bounce: Bounce::of::<L>(velocity, wall, q, c, n) }
                }
            }
        })
    }

    /// Every fluid cell's row from the tables against `pull_source`; returns
    /// how many cells had a read other than the plain pull.
    fn rows_match<L: Lattice>(spec: &GridSpec, obstacles: &[Obstacle]) -> usize {
        let geom = Geometry::voxelise(spec, obstacles, 0.0);
        let grid = CpuBackend::<L, f64>::new().create_grid(spec, &geom).expect("grid");
        let d = spec.dims;
        let offset = plain_offsets::<L>(d);
        let cells: Vec<usize> = (0..d.cells()).filter(|&c| !geom.kind_at(c).is_solid()).collect();
        let (rows, pulls) = pull_rows::<L, f64>(&grid, &cells, &offset);
        assert_eq!(rows.len(), cells.len());
        let mut special = 0;
        for (&c, &row) in cells.iter().zip(&rows) {
            let want = by_pull_source::<L>(&grid, c);
            match row {
                PLAIN => {
                    for q in 0..L::Q {
                        let at = (q * grid.stride()).wrapping_add_signed(offset[q] + c as isize);
                        assert_eq!(want[q], Pull::plain(at), "{} cell {:?}, q {q}: not plain", L::NAME, d.coords(c));
                    }
                }
                row => {
                    assert_eq!(pulls[row as usize], want, "{} cell {:?}: the reads differ", L::NAME, d.coords(c));
                    special += 1;
                }
            }
        }
        assert_eq!(special, pulls.len(), "each special row belongs to one cell");
        special
    }

    /// The spatial interpolation's cache reads the boundary tables the
    /// grid keeps (rebuilt where a moving body changed rows) instead of
    /// calling `pull_source` for every direction of every gathered cell:
    /// the reads must be the same, entry for entry, for walls (one
    /// moving), an inlet, an outlet, periodic wraps, half-way and
    /// interpolated obstacles, and on D2Q9.
    #[test]
    fn the_cache_reads_from_the_tables_are_pull_source_reads() {
        let spec = super::super::boundaries::every_face_kind();
        let sphere = Obstacle::moving(Shape::Sphere { center: [8.0, 10.5, 4.0], radius: 3.2 }, [-0.03, 0.0, 0.0]);
        let block = Obstacle::fixed(Shape::Cuboid { min: [14.0, 2.0, 0.0], max: [16.5, 4.5, 3.0] });
        let k = rows_match::<D3Q19>(&spec, &[sphere.clone(), block.clone()]);
        println!("D3Q19 half-way: {k} cells with a special read");
        assert!(k > 100, "walls and bodies give special reads ({k})");
        let k = rows_match::<D3Q19>(&spec, &[sphere.with_walls(Walls::Interpolated), block]);
        println!("D3Q19 interpolated: {k} cells with a special read");
        // Axes of 2 and 1 cells: periodic in y (the wrap lands inside the
        // axis both ways), walls in z, where no cell is one cell from both edges.
        let thin = GridSpec::new(
            Dims::new(9, 2, 2),
            0.6,
            Boundaries::periodic()
                .with(Face::ZMin, FaceBc::Wall { velocity: [0.0; 3] })
                .with(Face::ZMax, FaceBc::Wall { velocity: [0.01, 0.0, 0.0] }),
        );
        let k = rows_match::<D3Q19>(&thin, &[]);
        assert_eq!(k, 9 * 2 * 2, "every cell of a 2-cell axis reads across an edge");
        let flat = GridSpec::new(Dims::new(9, 2, 1), 0.6, Boundaries::periodic());
        let k = rows_match::<D3Q19>(&flat, &[]);
        println!("D3Q19 on 9x2x2 and 9x2x1: {k} special cells on the flat one");
        let spec2 = GridSpec::new(Dims::new(24, 16, 1), 0.6, Boundaries::periodic());
        let disc = Obstacle::fixed(Shape::Sphere { center: [6.0, 15.0, 0.0], radius: 3.5 });
        let k = rows_match::<D2Q9>(&spec2, &[disc]);
        println!("D2Q9: {k} cells with a special read");
        assert!(k > 10, "the disc across the periodic edge gives special reads ({k})");
    }
}
