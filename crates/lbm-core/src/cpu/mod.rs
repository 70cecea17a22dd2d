//! The rayon CPU backend: the reference implementation of [`Backend`].
//!
//! One module per kernel stage, named as the WGSL file of the GPU backend
//! (`stream_collide.rs` <-> `shaders/stream_collide.wgsl`, ...).

#[cfg(test)]
mod against_reference;
mod boundaries;
mod d3q19;
mod diagnostics;
mod kernel;
mod macroscopic;
mod planes;
mod refine;
mod stream_collide;

use std::marker::PhantomData;
use std::sync::Arc;

use crate::backend::{Backend, Diagnostics, HostPool, MacroFields, StepParams};
use crate::error::{LbmError, Result};
use crate::geometry::Geometry;
use crate::grid::{Dims, GridSpec};
use crate::lattice::Lattice;
use crate::real::Real;

pub use boundaries::{Bounce, Link, Special, SpecialOp};
pub use refine::CpuFace;

/// The CPU backend for lattice `L` and scalar `R`, running on a rayon pool.
#[derive(Clone)]
pub struct CpuBackend<L, R> {
    pool: Option<Arc<rayon::ThreadPool>>,
    /// Whether hand-specialised kernels ([`d3q19`]) may run where they apply.
    fast_paths: bool,
    _m: PhantomData<(L, R)>,
}

impl<L, R> std::fmt::Debug for CpuBackend<L, R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kernels = if self.fast_paths { "" } else { ", generic kernels" };
        write!(f, "CpuBackend({} threads{kernels})", self.threads())
    }
}

impl<L, R> Default for CpuBackend<L, R> {
    fn default() -> Self {
        Self::new()
    }
}

impl<L, R> CpuBackend<L, R> {
    /// Runs on rayon's global pool.
    pub fn new() -> Self {
        Self { pool: None, fast_paths: true, _m: PhantomData }
    }
    /// The same backend with the hand-specialised kernels turned off: every
    /// cell runs the generic kernel (for tests and benchmarks that compare
    /// the two on the same state; the results agree to rounding).
    pub fn generic_kernels(mut self) -> Self {
        self.fast_paths = false;
        self
    }
    /// Whether the hand-specialised kernels run where they apply.
    pub fn fast_paths(&self) -> bool {
        self.fast_paths
    }
    /// Runs on a private pool of `threads` threads (results are bit-identical for any count).
    pub fn with_threads(threads: usize) -> Result<Self> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| LbmError::Backend(format!("rayon pool: {e}")))?;
        Ok(Self { pool: Some(Arc::new(pool)), fast_paths: true, _m: PhantomData })
    }
    /// [`Backend::macroscopic`] where it is kept: computed on the first call
    /// after a change, then read in place (the field stages read it without
    /// a copy).
    pub(crate) fn kept_macroscopic<'g>(&self, grid: &'g CpuGrid<R>) -> &'g MacroFields<R>
    where
        L: Lattice,
        R: Real,
    {
        grid.macros.get_or_init(|| self.run(|| macroscopic::run::<L, R>(grid)))
    }
    /// Number of worker threads.
    pub fn threads(&self) -> usize {
        self.pool.as_ref().map_or_else(rayon::current_num_threads, |p| p.current_num_threads())
    }
    /// Runs `f` on the backend's pool.
    pub(crate) fn run<T: Send>(&self, f: impl FnOnce() -> T + Send) -> T {
        match &self.pool {
            Some(p) => p.install(f),
            None => f(),
        }
    }
}

/// The distance, in cells, from one population plane of a [`CpuGrid`] of
/// `cells` cells to the next: the cells rounded up to whole 64-byte lines,
/// and to an odd number of lines. With planes a multiple of 4 KiB apart (a
/// 128^3 or 256^3 grid unpadded) the 19 lines a chunk of the stream-collide
/// kernel writes, one per plane at the same cell, all fall in the same
/// L1 set (8 ways) and evict each other; an odd number of lines puts each
/// plane's line in a set of its own (docs/performance.md, "Chunks of one
/// register, planes an odd number of lines apart, buffers half a page
/// apart"). At most two lines per plane are added.
pub(crate) fn plane_stride<R>(cells: usize) -> usize {
    let per_line = (64 / std::mem::size_of::<R>()).max(1);
    (cells.div_ceil(per_line) | 1) * per_line
}

/// The `n` values of each plane of padded storage `f` (planes `stride`
/// apart), copied bit for bit, planes `n` apart.
pub(crate) fn unpad<L: Lattice, R: Real>(f: &[R], n: usize, stride: usize) -> Vec<R> {
    let mut out = Vec::with_capacity(L::Q * n);
    for q in 0..L::Q {
        out.extend_from_slice(&f[q * stride..q * stride + n]);
    }
    out
}

/// Adds the weights back to shifted, padded populations (see [`CpuGrid`]):
/// the plain SoA populations, planes `n` apart.
pub(crate) fn unshift<L: Lattice, R: Real>(f: &[R], n: usize, stride: usize) -> Vec<R> {
    let mut out = unpad::<L, R>(f, n, stride);
    for q in 0..L::Q {
        let w = R::from_f64(L::W[q]);
        out[q * n..(q + 1) * n].iter_mut().for_each(|v| *v += w);
    }
    out
}

/// A grid held in host memory: two SoA population buffers and the
/// pre-computed boundary links of its geometry. Populations are stored
/// shifted by their weights, `f_i - w_i` (see [`crate::backend::feq_shifted`]);
/// uploads and downloads convert, so callers always see `f_i`. The planes
/// are a little more than the cell count apart (rounded up to an odd
/// number of 64-byte lines, for the kernel's cache behaviour); downloads
/// and saved states have them `cells` apart.
#[derive(Clone, Debug)]
pub struct CpuGrid<R> {
    pub(crate) spec: GridSpec,
    pub(crate) f: [planes::Planes<R>; 2],
    /// Which of `f` holds the current (post-collision) state.
    pub(crate) cur: usize,
    pub(crate) geom: Geometry,
    /// Unique per grid and per geometry change: caches built from the
    /// geometry (refinement stencils) are keyed on it.
    pub(crate) geom_key: u64,
    pub(crate) bc: boundaries::BoundaryTables<R>,
    pub(crate) force_field: Option<Vec<R>>,
    /// The cells near a solid where vorticity confinement puts no force
    /// ([`crate::vorticity::wall_layer`]), for the `geom_key` and wall gap
    /// it was built with.
    pub(crate) wall_layer: Option<((u64, usize), Vec<bool>)>,
    /// What vorticity confinement reads of the geometry every step (solid
    /// cells, straight-line runs), for the `geom_key` it was built with.
    pub(crate) confinement: Option<(u64, crate::vorticity::ConfinementPlan)>,
    /// Density and velocity of the current state, computed by the first
    /// [`Backend::macroscopic`] after a change and kept until the next
    /// (vorticity confinement at the start of a step reads what the smoke
    /// advection at the end of the last one computed). Every method that
    /// changes the populations, the force field, the geometry or the spec
    /// empties it ([`CpuGrid::changed`]).
    pub(crate) macros: std::sync::OnceLock<MacroFields<R>>,
}

impl<R> CpuGrid<R> {
    /// Drops what was derived from the state (called by every method that
    /// changes it).
    #[inline]
    pub(crate) fn changed(&mut self) {
        self.macros.take();
    }
}

impl<R: Real> CpuGrid<R> {
    /// The grid's description.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }
    /// Dimensions.
    pub fn dims(&self) -> Dims {
        self.spec.dims
    }
    /// The geometry in use.
    pub fn geometry(&self) -> &Geometry {
        &self.geom
    }
    /// The distance in cells between two population planes of the buffers
    /// ([`plane_stride`]).
    pub(crate) fn stride(&self) -> usize {
        plane_stride::<R>(self.spec.dims.cells())
    }
}

impl<L: Lattice, R: Real> Backend for CpuBackend<L, R> {
    type Real = R;
    type Lattice = L;
    type Grid = CpuGrid<R>;

    fn name(&self) -> String {
        let kernels = if self.fast_paths { "" } else { ", generic kernels" };
        format!("cpu (rayon, {} threads, {} {}{kernels})", self.threads(), L::NAME, R::NAME)
    }

    fn host_pool(&self) -> HostPool {
        self.pool.clone().map_or_else(HostPool::global, HostPool::private)
    }

    fn create_grid(&self, spec: &GridSpec, geom: &Geometry) -> Result<CpuGrid<R>> {
        spec.validate(L::Q, std::mem::size_of::<R>(), L::D)?;
        check_geom(spec, geom)?;
        // Stored shifted by the weights: the rest equilibrium is all zeros.
        let len = L::Q * plane_stride::<R>(spec.dims.cells());
        let buffer = |i| planes::Planes::zeroed(len, planes::Planes::<R>::phase_of(i));
        let bc = boundaries::BoundaryTables::build::<L>(spec, geom);
        Ok(CpuGrid {
            spec: spec.clone(),
            f: [buffer(0), buffer(1)],
            cur: 0,
            geom: geom.clone(),
            geom_key: next_key(),
            bc,
            force_field: None,
            wall_layer: None,
            confinement: None,
            macros: std::sync::OnceLock::new(),
        })
    }

    fn set_geometry(&self, grid: &mut CpuGrid<R>, geom: &Geometry) -> Result<()> {
        check_geom(&grid.spec, geom)?;
        grid.changed();
        // A moving body changes a few rows per step: rebuild those only.
        grid.bc = grid.bc.rebuild::<L>(&grid.spec, &grid.geom, geom);
        grid.geom = geom.clone();
        grid.geom_key = next_key();
        Ok(())
    }

    fn upload_populations(&self, grid: &mut CpuGrid<R>, f: &[R]) -> Result<()> {
        let want = L::Q * grid.spec.dims.cells();
        if f.len() != want {
            return Err(LbmError::LengthMismatch { what: "populations", expected: want, got: f.len() });
        }
        let (n, stride) = (grid.spec.dims.cells(), grid.stride());
        grid.changed();
        for q in 0..L::Q {
            let w = R::from_f64(L::W[q]);
            for (d, &s) in grid.f[0][q * stride..q * stride + n].iter_mut().zip(&f[q * n..(q + 1) * n]) {
                *d = s - w;
            }
        }
        let (a, b) = grid.f.split_at_mut(1);
        b[0].copy_from_slice(&a[0]);
        Ok(())
    }

    fn download_populations(&self, grid: &CpuGrid<R>) -> Result<Vec<R>> {
        Ok(unshift::<L, R>(&grid.f[grid.cur], grid.spec.dims.cells(), grid.stride()))
    }

    fn set_force_field(&self, grid: &mut CpuGrid<R>, force: Option<&[R]>) -> Result<()> {
        if let Some(f) = force {
            let want = 3 * grid.spec.dims.cells();
            if f.len() != want {
                return Err(LbmError::LengthMismatch { what: "force field", expected: want, got: f.len() });
            }
        }
        grid.changed();
        grid.force_field = force.map(<[R]>::to_vec);
        Ok(())
    }

    fn save_state(&self, grid: &CpuGrid<R>) -> Result<crate::backend::GridState<R>> {
        // Saved without the padding: planes `cells` apart, as documented.
        let (n, s) = (grid.spec.dims.cells(), grid.stride());
        let buffers = grid.f.each_ref().map(|f| unpad::<L, R>(f, n, s));
        Ok(crate::backend::GridState { buffers, current: grid.cur, force: grid.force_field.clone() })
    }

    fn load_state(&self, grid: &mut CpuGrid<R>, s: &crate::backend::GridState<R>) -> Result<()> {
        let n = L::Q * grid.spec.dims.cells();
        for b in &s.buffers {
            if b.len() != n {
                return Err(LbmError::LengthMismatch { what: "saved populations", expected: n, got: b.len() });
            }
        }
        if s.current > 1 {
            return Err(crate::error::invalid("saved current buffer", s.current, "must be 0 or 1"));
        }
        self.set_force_field(grid, s.force.as_deref())?;
        grid.changed();
        let (cells, stride) = (grid.spec.dims.cells(), grid.stride());
        for (f, b) in grid.f.iter_mut().zip(&s.buffers) {
            for q in 0..L::Q {
                f[q * stride..q * stride + cells].copy_from_slice(&b[q * cells..(q + 1) * cells]);
            }
        }
        grid.cur = s.current;
        Ok(())
    }

    fn download_force_field(&self, grid: &CpuGrid<R>) -> Result<Option<Vec<R>>> {
        Ok(grid.force_field.clone())
    }

    fn stream_collide(&self, grid: &mut CpuGrid<R>, p: &StepParams<R>) -> Result<()> {
        self.run(|| stream_collide::run::<L, R>(grid, p, None, self.fast_paths));
        Ok(())
    }

    fn macroscopic(&self, grid: &CpuGrid<R>) -> Result<MacroFields<R>> {
        Ok(self.kept_macroscopic(grid).clone())
    }

    fn diagnostics(&self, grid: &CpuGrid<R>) -> Result<Diagnostics> {
        Ok(self.run(|| diagnostics::run::<L, R>(grid)))
    }

    fn obstacle_forces(&self, grid: &CpuGrid<R>, n: usize) -> Result<Vec<[f64; 3]>> {
        Ok(boundaries::obstacle_forces::<L, R>(grid, n))
    }

    fn obstacle_forces_excluding(
        &self,
        grid: &CpuGrid<R>,
        n: usize,
        exclude: &[crate::backend::CellBox],
    ) -> Result<Vec<[f64; 3]>> {
        Ok(boundaries::obstacle_forces_excluding::<L, R>(grid, n, exclude))
    }

    fn supports_collision(&self, _: &crate::grid::Collision) -> bool {
        true
    }

    fn refill(&self, grid: &mut CpuGrid<R>, cells: &[(u32, [f64; 3])]) -> Result<()> {
        boundaries::refill::<L, R>(grid, cells);
        Ok(())
    }
}

/// A fresh key for [`CpuGrid::geom_key`].
fn next_key() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

fn check_geom(spec: &GridSpec, geom: &Geometry) -> Result<()> {
    let n = spec.dims.cells();
    if geom.dims != spec.dims || geom.kind.len() != n || geom.solid_id.len() != n {
        return Err(LbmError::LengthMismatch { what: "geometry", expected: n, got: geom.kind.len() });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Obstacle, Shape};
    use crate::grid::{Boundaries, Face, FaceBc};
    use crate::lattice::D3Q19;
    use crate::refine::{FaceLayout, InterpMode, RefineBackend, TimeLevel};

    /// The kept density and velocity are never stale: after each method
    /// that changes a grid (and a first read that fills the cache), the
    /// backend's `macroscopic` equals a computation from the state itself.
    #[test]
    fn the_kept_velocity_follows_every_change() {
        let b = CpuBackend::<D3Q19, f32>::new();
        let spec = GridSpec::new(
            Dims::new(14, 10, 8),
            0.6,
            Boundaries::periodic()
                .with(Face::XMin, FaceBc::inlet([0.04, 0.0, 0.0]))
                .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
        );
        // Moving, so the cells it uncovers are refilled with its velocity
        // (not the rest state they held as solids).
        let ball =
            |x: f64| vec![Obstacle::moving(Shape::Sphere { center: [x, 5.0, 4.0], radius: 2.2 }, [0.05, 0.0, 0.0])];
        let geom = Geometry::voxelise(&spec, &ball(6.0), 0.0);
        let mut g = b.create_grid(&spec, &geom).unwrap();
        let p = StepParams::from_spec(&spec);
        let mut checked = 0;
        let mut check = |g: &CpuGrid<f32>, what: &str| {
            let kept = b.macroscopic(g).unwrap();
            assert!(g.macros.get().is_some(), "{what}: the read is kept");
            assert_eq!(kept, macroscopic::run::<D3Q19, f32>(g), "{what}: stale density or velocity");
            checked += 1;
        };
        check(&g, "created");
        for _ in 0..3 {
            b.stream_collide(&mut g, &p).unwrap();
        }
        check(&g, "stream-collide");
        let n = spec.dims.cells();
        let field: Vec<f32> = (0..3 * n).map(|i| 1e-4 * ((i % 7) as f32 - 3.0)).collect();
        b.set_force_field(&mut g, Some(&field)).unwrap();
        check(&g, "force field");
        let moved = Geometry::voxelise(&spec, &ball(7.0), 0.0);
        b.set_geometry(&mut g, &moved).unwrap();
        check(&g, "geometry");
        b.refill(&mut g, &crate::solver::uncovered_cells(&geom, &moved)).unwrap();
        check(&g, "refill");
        let saved = b.save_state(&g).unwrap();
        b.stream_collide(&mut g, &p).unwrap();
        check(&g, "another step");
        // (load_state sets the saved force field first, which empties the
        // cache too.)
        b.load_state(&mut g, &saved).unwrap();
        check(&g, "load state");
        let f = b.download_populations(&g).unwrap();
        b.upload_populations(&mut g, &f.iter().map(|v| v * 1.001).collect::<Vec<_>>()).unwrap();
        check(&g, "upload");
        // A layout over the grid's own interior, interpolated from it and
        // collided back in (the restriction's last stage).
        let layout = FaceLayout::from_cells(&spec, |c| {
            c[0] > 2 && c[0] < 10 && !moved.kind_at(spec.dims.idx(c[0], c[1], c[2])).is_solid()
        });
        let mut face = b.create_face_buffer(&layout).unwrap();
        b.spatial_interp(&g, TimeLevel::Current, InterpMode::Moments, &mut face).unwrap();
        b.fill_current(&mut g, &face, &p).unwrap();
        check(&g, "fill current");
        b.fill_patch(&mut g, &face, &p).unwrap();
        check(&g, "fill patch");
        b.shift_patch(&mut g, [1, 0, 0]).unwrap();
        check(&g, "shift");
        b.stream_collide_patch(&mut g, &face, &p).unwrap();
        check(&g, "patch step");
        assert_eq!(checked, 12);
    }

    /// The plane stride is the cells rounded up to an odd number of whole
    /// lines, at most two lines more, for f32 and f64.
    #[test]
    fn planes_are_an_odd_number_of_lines_apart() {
        fn check<R>(cells: usize) {
            let per_line = 64 / std::mem::size_of::<R>();
            let s = plane_stride::<R>(cells);
            assert!(s >= cells && s - cells < 2 * per_line, "{cells} cells: stride {s}");
            assert!(
                s.is_multiple_of(per_line) && (s / per_line) % 2 == 1,
                "{cells} cells: stride {s} not an odd number of lines"
            );
        }
        for cells in (1..5000).chain([128usize.pow(3), 256usize.pow(3), 130usize.pow(3), 82 * 42 * 42]) {
            check::<f32>(cells);
            check::<f64>(cells);
        }
        assert_eq!(plane_stride::<f32>(128usize.pow(3)), 128usize.pow(3) + 16);
    }

    /// Downloads and saved states show the planes `cells` apart, without
    /// the padding, and a saved state loads back into a grid's padded
    /// planes: the values, cell by cell, of a random state after a step.
    #[test]
    fn the_padding_is_not_seen_outside_the_grid() {
        let spec = GridSpec::new(Dims::new(13, 7, 5), 0.7, Boundaries::periodic());
        let (b, geom) = (CpuBackend::<D3Q19, f32>::new(), Geometry::from_faces(&spec));
        let n = spec.dims.cells();
        let mut g = b.create_grid(&spec, &geom).unwrap();
        let stride = g.stride();
        assert!(stride > n, "455 cells are not a whole number of lines: padded to {stride}");
        let mut rng = crate::test_rng::Rng(0x9e37_79b9);
        let f: Vec<f32> = (0..19 * n).map(|k| (D3Q19::W[k / n] * (1.0 + 0.1 * (rng.unit() - 0.5))) as f32).collect();
        b.upload_populations(&mut g, &f).unwrap();
        b.stream_collide(&mut g, &StepParams::from_spec(&spec)).unwrap();
        // A stored -0.0 is saved as -0.0 (the state keeps every value's bits).
        let cur = g.cur;
        g.f[cur][3 * stride + 5] = -0.0;
        // Nothing writes into the padding.
        for (i, buf) in g.f.iter().enumerate() {
            for q in 0..19 {
                assert!(
                    buf[q * stride + n..(q + 1) * stride].iter().all(|&v| v.to_bits() == 0),
                    "buffer {i}, plane {q}"
                );
            }
        }
        let saved = b.save_state(&g).unwrap();
        let down = b.download_populations(&g).unwrap();
        assert_eq!(down.len(), 19 * n);
        for (i, buf) in saved.buffers.iter().enumerate() {
            assert_eq!(buf.len(), 19 * n);
            for q in 0..19 {
                for c in 0..n {
                    let stored = g.f[i][q * stride + c];
                    assert_eq!(buf[q * n + c].to_bits(), stored.to_bits(), "buffer {i}, q {q}, cell {c}");
                    if i == g.cur {
                        assert_eq!(down[q * n + c].to_bits(), (stored + D3Q19::W[q] as f32).to_bits());
                    }
                }
            }
        }
        let mut h = b.create_grid(&spec, &geom).unwrap();
        b.load_state(&mut h, &saved).unwrap();
        assert_eq!(b.save_state(&h).unwrap(), saved);
        assert_eq!(b.download_populations(&h).unwrap(), down);
        println!("{n} cells, planes {stride} apart: downloads and states unpadded");
    }
}
