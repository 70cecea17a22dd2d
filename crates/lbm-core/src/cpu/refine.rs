//! Refinement stages of the CPU backend (twins of `shaders/refine_*.wgsl`):
//! spatial interpolation into a packed face buffer, temporal interpolation,
//! rescaling, the patch stream-collide, patch filling and shifting.

use rayon::prelude::*;

use super::boundaries::Bounce;
use super::stream_collide::{self, InterfaceIn};
use super::{CpuBackend, CpuGrid};
use crate::backend::{StepParams, feq_shifted};
use crate::error::{LbmError, Result};
use crate::geometry::{Source, pull_source};
use crate::lattice::{Lattice, MAX_Q};
use crate::real::Real;
use crate::refine::{
    FaceLayout, InterpMode, RefineBackend, Rescale, STENCIL_LEN, Stencil, TimeLevel, filter_cells, mode_stencil,
    rescale, shift_of, temporal_interp,
};

/// A face buffer in host memory: pre-collision populations over a layout,
/// stored shifted by `w_q` like the grids.
#[derive(Clone, Debug)]
pub struct CpuFace<R> {
    layout: FaceLayout,
    entries: Vec<(u32, u32)>,
    data: Vec<R>,
    cache: Option<SpatialCache<R>>,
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
    /// Per node: up to [`STENCIL_LEN`] (index into `cells`, weight); `None`: no fluid neighbour.
    stencils: Vec<Option<[(u32, R); STENCIL_LEN]>>,
    /// Per cell and direction: how the pre-collision value is read (a
    /// plain pull, or a bounce-back with Ladd's term, half-way or interpolated).
    pulls: Vec<[Pull<R>; MAX_Q]>,
    /// Filtered moments: per gathered cell, the cells (indices into the
    /// gathered list) whose non-equilibrium parts it averages; empty for
    /// cells that are only neighbours.
    filter: Vec<Vec<u32>>,
}

/// One pre-collision read: `bounce.value(buf[at], buf)` (a plain pull
/// or a half-way bounce-back reads only `buf[at]`).
#[derive(Clone, Copy, Debug)]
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
        let n = coarse.spec.dims.cells();
        let filtered = mode == InterpMode::FilteredMoments;
        let st: Vec<Option<Stencil>> =
            layout.positions.par_iter().map(|&p| mode_stencil(mode, &coarse.spec, &coarse.geom, p)).collect();
        let mut centres: Vec<usize> =
            st.iter().flatten().flat_map(|s| s.iter().filter(|e| e.1 != 0.0).map(|e| e.0)).collect();
        centres.sort_unstable();
        centres.dedup();
        let lists: Vec<Vec<usize>> = if filtered {
            centres.par_iter().map(|&c| filter_cells::<L>(&coarse.spec, &coarse.geom, c)).collect()
        } else {
            vec![]
        };
        let mut cells: Vec<usize> = centres.clone();
        cells.extend(lists.iter().flatten());
        cells.sort_unstable();
        cells.dedup();
        let index = |c: usize| cells.binary_search(&c).expect("gathered") as u32;
        let mut filter = vec![vec![]; cells.len()];
        for (c, l) in centres.iter().zip(&lists) {
            filter[index(*c) as usize] = l.iter().map(|&x| index(x)).collect();
        }
        let stencils = st
            .iter()
            .map(|s| {
                s.map(|s| {
                    s.map(|(c, w)| {
                        if w == 0.0 {
                            (0, R::zero())
                        } else {
                            (cells.binary_search(&c).expect("gathered") as u32, R::from_f64(w))
                        }
                    })
                })
            })
            .collect();
        let faces = &coarse.spec.boundaries.faces;
        let pulls = cells
            .par_iter()
            .map(|&c| {
                std::array::from_fn(|q| {
                    if q >= L::Q {
                        return Pull::plain(0);
                    }
                    if stored {
                        return Pull::plain(q * n + c);
                    }
                    match pull_source(&coarse.geom, faces, coarse.spec.dims.coords(c), L::E[q]) {
                        Source::Cell(s) => Pull::plain(q * n + s),
                        Source::BounceBack { velocity, wall, .. } => {
                            Pull { at: (L::OPP[q] * n + c) as u32, bounce: Bounce::of::<L>(velocity, wall, q, c, n) }
                        }
                    }
                })
            })
            .collect();
        Self { key: (coarse.geom_key, mode, stored), stencils, pulls, filter }
    }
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
        Ok(CpuFace { layout: layout.clone(), entries, data: vec![R::zero(); L::Q * layout.len()], cache: None })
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
        Ok(super::unshift::<L, R>(&face.data, face.layout.len()))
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
        if face.cache.as_ref().is_none_or(|c| c.key != (coarse.geom_key, mode, stored)) {
            face.cache = Some(self.run(|| SpatialCache::build::<L>(coarse, &face.layout, mode, stored)));
        }
        let cache = face.cache.as_ref().expect("built above");
        let nodes: Vec<[R; MAX_Q]> = self.run(|| {
            // The pre-collision populations of each coarse cell the stencils
            // touch, pulled once (neighbouring fine nodes share cells).
            let pre: Vec<[R; MAX_Q]> = cache
                .pulls
                .par_iter()
                .map(|p| std::array::from_fn(|q| if q < L::Q { p[q].read(buf) } else { R::zero() }))
                .collect();
            // Moment modes: each cell's rho - 1, u and f - f^eq, once.
            let cell_moments: Vec<(R, [R; 3], [R; MAX_Q])> = if mode == InterpMode::Populations {
                vec![]
            } else {
                pre.par_iter()
                    .map(|f| {
                        let (rd, u) = moments::<L, R>(f, force, half);
                        let neq = std::array::from_fn(|q| {
                            if q < L::Q { f[q] - feq_shifted::<L, R>(q, rd, u) } else { R::zero() }
                        });
                        (rd, u, neq)
                    })
                    .collect()
            };
            // Filtered moments: the non-equilibrium part averaged over each
            // stencil cell and its fluid neighbours.
            let filtered_neq: Vec<[R; MAX_Q]> = if filtered {
                cache
                    .filter
                    .par_iter()
                    .map(|l| {
                        let mut out = [R::zero(); MAX_Q];
                        if l.is_empty() {
                            return out;
                        }
                        for &j in l {
                            let neq = &cell_moments[j as usize].2;
                            for q in 0..L::Q {
                                out[q] += neq[q];
                            }
                        }
                        let inv = R::one() / R::from_f64(l.len() as f64);
                        out.iter_mut().for_each(|v| *v *= inv);
                        out
                    })
                    .collect()
            } else {
                vec![]
            };
            cache
                .stencils
                .par_iter()
                .map(|st| {
                    let mut out = [R::zero(); MAX_Q];
                    // No fluid coarse neighbour: rest state (the driver marks such nodes solid).
                    let Some(st) = st else { return out };
                    match mode {
                        InterpMode::Populations => {
                            for &(c, w) in st.iter().filter(|e| e.1 != R::zero()) {
                                let f = &pre[c as usize];
                                for q in 0..L::Q {
                                    out[q] += w * f[q];
                                }
                            }
                        }
                        InterpMode::Moments | InterpMode::FilteredMoments => {
                            // Interpolate rho, u and f_neq; rebuild f = f^eq(rho, u) + f_neq.
                            let (mut rd, mut u) = (R::zero(), [R::zero(); 3]);
                            let mut neq = [R::zero(); MAX_Q];
                            for &(c, w) in st.iter().filter(|e| e.1 != R::zero()) {
                                let (crd, cu, cneq) = &cell_moments[c as usize];
                                let cneq = if filtered { &filtered_neq[c as usize] } else { cneq };
                                rd += w * *crd;
                                for a in 0..3 {
                                    u[a] += w * cu[a];
                                }
                                for q in 0..L::Q {
                                    neq[q] += w * cneq[q];
                                }
                            }
                            for q in 0..L::Q {
                                out[q] = feq_shifted::<L, R>(q, rd, u) + neq[q];
                            }
                        }
                    }
                    out
                })
                .collect()
        });
        let m = face.layout.len();
        for (k, v) in nodes.iter().enumerate() {
            for q in 0..L::Q {
                face.data[q * m + k] = v[q];
            }
        }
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
        let data = &face.data;
        let blocks: Vec<(usize, Vec<R>)> = self.run(|| {
            (0..m.div_ceil(BLOCK))
                .into_par_iter()
                .map(|b| {
                    let (k0, len) = (b * BLOCK, BLOCK.min(m - b * BLOCK));
                    let mut v = vec![R::zero(); L::Q * len];
                    for q in 0..L::Q {
                        v[q * len..(q + 1) * len].copy_from_slice(&data[q * m + k0..q * m + k0 + len]);
                    }
                    rescale::<L, R>(&mut v, len, r, &shift);
                    (k0, v)
                })
                .collect()
        });
        for (k0, v) in blocks {
            let len = v.len() / L::Q;
            for q in 0..L::Q {
                face.data[q * m + k0..q * m + k0 + len].copy_from_slice(&v[q * len..(q + 1) * len]);
            }
        }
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
        write_collided::<L, R>(fine, face, p, true);
        Ok(())
    }

    fn fill_current(&self, grid: &mut CpuGrid<R>, face: &CpuFace<R>, p: &StepParams<R>) -> Result<()> {
        if face.layout.dims != grid.spec.dims {
            return Err(LbmError::Backend("fill_current: the face layout does not match the grid".into()));
        }
        write_collided::<L, R>(grid, face, p, false);
        Ok(())
    }

    fn shift_patch(&self, fine: &mut CpuGrid<R>, by: [i32; 3]) -> Result<()> {
        for a in 0..3 {
            fine.spec.origin[a] += by[a] as f64 * fine.spec.spacing;
        }
        // Stencils read through the origin: caches built on the old one are stale.
        fine.geom_key = super::next_key();
        let d = fine.spec.dims;
        let n = d.cells();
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
/// and into the previous one too when `both`.
fn write_collided<L: Lattice, R: Real>(grid: &mut CpuGrid<R>, face: &CpuFace<R>, p: &StepParams<R>, both: bool) {
    let n = grid.spec.dims.cells();
    let cells = &face.layout.cells;
    let cur = grid.cur;
    stream_collide::collide_soa::<L, R>(&grid.spec.collision.clone(), p, &face.data, face.layout.len(), |k, q, v| {
        let c = cells[k] as usize;
        grid.f[cur][q * n + c] = v;
        if both {
            grid.f[1 - cur][q * n + c] = v;
        }
    });
}

/// Density deviation and velocity of shifted pre-collision populations.
#[inline]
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
