//! The backend trait: device-resident grids, explicit transfers, kernels.
//!
//! Shaped after burn's `Backend`: a backend instance owns a device (the CPU
//! with a rayon pool, or a wgpu device); grids are handles to fields that
//! live on it. Uploads and downloads are the only transfers; every other
//! method runs on the device. One instance holds any number of grids, so the
//! refinement driver keeps a coarse grid and its patches side by side.

use crate::error::Result;
use crate::geometry::Geometry;
use crate::grid::GridSpec;
use crate::lattice::Lattice;
use crate::real::Real;

/// Per-step parameters of the fused stream-collide kernel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepParams<R> {
    /// Relaxation rate `1 / tau` (0 means pure streaming, used by tests).
    pub omega: R,
    /// Uniform body force, this grid's lattice units (added to a force field if one is set).
    pub force: [R; 3],
    /// Factor on every inlet face's velocity this step (an inlet ramp,
    /// [`crate::solver::RunParams::inlet_ramp`]; 1: the face's own velocity).
    pub inlet: R,
}

impl<R: Real> StepParams<R> {
    /// Parameters of `spec`: `omega = 1/tau`, its uniform force.
    pub fn from_spec(spec: &GridSpec) -> Self {
        Self { omega: R::from_f64(1.0 / spec.tau), force: spec.force.map(R::from_f64), inlet: R::one() }
    }

    /// Relaxation rate `omega` and force `force`, inlets at their full velocity.
    pub fn new(omega: R, force: [R; 3]) -> Self {
        Self { omega, force, inlet: R::one() }
    }

    /// The same with every inlet velocity scaled by `factor`.
    pub fn with_inlet(self, factor: f64) -> Self {
        Self { inlet: R::from_f64(factor), ..self }
    }
}

/// Density and velocity per cell (x fastest). Solid cells report
/// `rho = 1` and their wall velocity.
#[derive(Clone, Debug, PartialEq)]
pub struct MacroFields<R> {
    /// Density.
    pub rho: Vec<R>,
    /// Velocity.
    pub u: Vec<[R; 3]>,
}

/// Whole-grid reductions, computed on the device.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Diagnostics {
    /// Sum of density over non-solid cells.
    pub mass: f64,
    /// Sum of `rho u` over non-solid cells.
    pub momentum: [f64; 3],
    /// Largest `|u|` over non-solid cells.
    pub max_speed: f64,
    /// Cell index of the largest `|u|`.
    pub max_speed_cell: usize,
    /// Smallest population anywhere in non-solid cells.
    pub min_population: f64,
    /// Cell index of the smallest population.
    pub min_population_cell: usize,
    /// First cell (lowest index) holding a NaN or infinite population.
    pub first_non_finite: Option<usize>,
    /// Number of non-solid cells summed over.
    pub fluid_cells: usize,
}

impl Diagnostics {
    /// Largest Mach number, `max |u| / c_s`.
    pub fn max_mach(&self) -> f64 {
        self.max_speed / crate::grid::CS
    }
}

/// A box of cells of one grid: `lo[a] <= x[a] < hi[a]` on every axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct CellBox {
    /// First cell per axis.
    pub lo: [u32; 3],
    /// One past the last cell per axis.
    pub hi: [u32; 3],
}

impl CellBox {
    /// Whether cell `p` lies inside.
    pub fn contains(&self, p: [usize; 3]) -> bool {
        (0..3).all(|a| p[a] >= self.lo[a] as usize && p[a] < self.hi[a] as usize)
    }
}

/// The rayon pool a backend's host-side parallel work runs on, as a handle
/// the drivers can hold while they borrow the backend's grids.
///
/// Every parallel loop entered from a thread outside the pool is handed to
/// a worker, which has to be woken, while the caller sleeps until it is
/// done: a coarse step of a refined scene enters a few dozen such loops,
/// and the wake-ups had 5.6 % of a one-thread Fig. 5 profile's samples
/// (docs/performance.md, "One pool entry per step"). [`HostPool::run`]
/// moves a whole step onto a worker, so that the loops inside it start
/// where they are called.
#[derive(Clone, Debug, Default)]
pub struct HostPool(Where);

#[derive(Clone, Debug, Default)]
enum Where {
    #[default]
    Global,
    Private(std::sync::Arc<rayon::ThreadPool>),
    Here,
}

impl HostPool {
    /// Rayon's global pool (the default).
    pub fn global() -> Self {
        Self(Where::Global)
    }
    /// A private pool.
    pub fn private(pool: std::sync::Arc<rayon::ThreadPool>) -> Self {
        Self(Where::Private(pool))
    }
    /// No pool: the step runs on the calling thread (a backend whose host
    /// side only records and submits device work gains nothing from a
    /// worker).
    pub fn here() -> Self {
        Self(Where::Here)
    }
    /// Runs `f` on a thread of the pool and returns its result: in place
    /// when the calling thread is already one of the pool's (for the global
    /// pool: any rayon worker), else handed to a worker while the caller
    /// waits. A caller on a worker of another pool waits there as rayon's
    /// `install` does; one of several threads handing over steps at once may
    /// find its step run on a worker that is waiting inside another's.
    pub fn run<T: Send>(&self, f: impl FnOnce() -> T + Send) -> T {
        match &self.0 {
            Where::Private(p) => p.install(f),
            // `scope` runs its closure on a worker of the current pool (the
            // global one from outside every pool), unlike `in_place_scope`.
            Where::Global if rayon::current_thread_index().is_none() => rayon::scope(|_| f()),
            Where::Global | Where::Here => f(),
        }
    }
}

/// A compute device that holds grids and runs the kernels on them.
pub trait Backend: Send + Sync {
    /// Scalar type of the populations.
    type Real: Real;
    /// Velocity set.
    type Lattice: Lattice;
    /// A device-resident grid: two population buffers, flags, optional force field.
    type Grid: Send;

    /// Human-readable backend and device name, e.g. `"cpu (rayon, 2 threads)"`.
    fn name(&self) -> String;

    /// Allocates a grid for `spec` with geometry `geom`, filled with the rest
    /// equilibrium (`rho = 1`, `u = 0`) in both buffers.
    fn create_grid(&self, spec: &GridSpec, geom: &Geometry) -> Result<Self::Grid>;

    /// Replaces the grid's geometry (for moving obstacles); populations are kept.
    fn set_geometry(&self, grid: &mut Self::Grid, geom: &Geometry) -> Result<()>;

    /// Uploads post-collision populations (structure of arrays, `q * cells + i`)
    /// into both buffers.
    fn upload_populations(&self, grid: &mut Self::Grid, f: &[Self::Real]) -> Result<()>;

    /// Downloads the current post-collision populations (same layout).
    fn download_populations(&self, grid: &Self::Grid) -> Result<Vec<Self::Real>>;

    /// Sets (or clears) a per-cell body force field, structure of arrays `a * cells + i`.
    fn set_force_field(&self, grid: &mut Self::Grid, force: Option<&[Self::Real]>) -> Result<()>;

    /// The grid's whole state exactly as the backend stores it (both
    /// population buffers in its own storage form, every value's bits kept,
    /// planes `cells` apart whatever padding the backend keeps between
    /// them; which buffer is current; the force field), for checkpoints: [`Backend::load_state`] of it on a
    /// grid made with the same spec and geometry continues bit for bit.
    fn save_state(&self, grid: &Self::Grid) -> Result<GridState<Self::Real>>;

    /// Restores what [`Backend::save_state`] returned (same spec and
    /// geometry; lengths are checked).
    fn load_state(&self, grid: &mut Self::Grid, state: &GridState<Self::Real>) -> Result<()>;

    /// Downloads the per-cell body force field (same layout as
    /// [`Backend::set_force_field`]), `None` when the grid has none.
    fn download_force_field(&self, grid: &Self::Grid) -> Result<Option<Vec<Self::Real>>>;

    /// One fused pull stream-collide step with the grid's boundaries.
    fn stream_collide(&self, grid: &mut Self::Grid, p: &StepParams<Self::Real>) -> Result<()>;

    /// Density and velocity of the current state, computed on the device, then downloaded.
    fn macroscopic(&self, grid: &Self::Grid) -> Result<MacroFields<Self::Real>>;

    /// Mass, momentum, max |u|, min population and NaN check, reduced on the device.
    fn diagnostics(&self, grid: &Self::Grid) -> Result<Diagnostics>;

    /// Force on each obstacle `0..n` by momentum exchange over its bounce-back
    /// links in the last step (this grid's lattice units).
    fn obstacle_forces(&self, grid: &Self::Grid, n: usize) -> Result<Vec<[f64; 3]>>;

    /// The composite force's share of one grid: as
    /// [`Backend::obstacle_forces`], counting only the links whose fluid
    /// cell lies outside every box of `exclude` (the regions finer grids
    /// own), and in gauge form: each link's momentum exchange less that of
    /// the rest state, `e_i 2 w_i`. Over a closed surface on one grid the
    /// rest part sums to zero, so this is the same force (to round-off); a
    /// surface split between grids of different spacing is not closed on
    /// either, and the rest part would add `p_0` times the mismatch of their
    /// voxel cross-sections. Required of every backend.
    fn obstacle_forces_excluding(&self, grid: &Self::Grid, n: usize, exclude: &[CellBox]) -> Result<Vec<[f64; 3]>>;

    /// Refills cells that a moving obstacle uncovered: equilibrium at the mean
    /// density of their fluid neighbours and the given wall velocity. The
    /// listed cells are not fluid yet (they hold the solid's rest state):
    /// none of them is averaged in, so no cell reads another's refilled
    /// value and the order of `cells` does not matter; a cell with no other
    /// fluid neighbour gets density 1.
    fn refill(&self, grid: &mut Self::Grid, cells: &[(u32, [f64; 3])]) -> Result<()>;

    /// Whether the kernels implement this collision operator (BGK by default;
    /// the drivers refuse a set-up the backend cannot run).
    fn supports_collision(&self, c: &crate::grid::Collision) -> bool {
        matches!(c, crate::grid::Collision::Bgk)
    }

    /// Waits until all submitted work is done (benches call it).
    fn sync(&self) -> Result<()> {
        Ok(())
    }

    /// Hands the work recorded so far to the device as one submission,
    /// without waiting for it (a backend that records commands may wait for
    /// the submission before, so the host stays at most one step ahead).
    /// The scene pipeline calls it once per coarse step. Backends that run
    /// each call eagerly, as the CPU one, have nothing to do.
    fn submit(&self) -> Result<()> {
        Ok(())
    }

    /// The pool this backend's host-side parallel loops run on: the drivers
    /// run each whole step there ([`HostPool::run`]). The global pool by
    /// default.
    fn host_pool(&self) -> HostPool {
        HostPool::global()
    }

    /// Submissions and host<->device transfers since the backend was made,
    /// by kind; `None` for a backend with no device of its own (the CPU).
    fn counters(&self) -> Option<DeviceCounters> {
        None
    }
}

/// A grid's state as the backend stores it (see [`Backend::save_state`]).
#[derive(Clone, Debug, PartialEq)]
pub struct GridState<R> {
    /// Both population buffers, SoA with planes `cells` apart, in the
    /// backend's storage form (the CPU and wgpu backends store `f_i - w_i`).
    pub buffers: [Vec<R>; 2],
    /// Which buffer holds the current post-collision state.
    pub current: usize,
    /// The force field, if one is set.
    pub force: Option<Vec<R>>,
}

/// Count and bytes of one kind of transfer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Transfer {
    /// Transfers.
    pub count: u64,
    /// Bytes moved.
    pub bytes: u64,
}

/// What a device backend counted: its queue submissions and the bytes it
/// moved each way, keyed by what they carried (`"parameters"`,
/// `"populations"`, `"diagnostics"`, `"image"`, ...).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct DeviceCounters {
    /// `queue.submit` calls.
    pub submissions: u64,
    /// Host to device.
    pub uploads: std::collections::BTreeMap<String, Transfer>,
    /// Device to host.
    pub downloads: std::collections::BTreeMap<String, Transfer>,
}

impl DeviceCounters {
    /// What happened between `before` and `self` (a later snapshot).
    pub fn since(&self, before: &DeviceCounters) -> DeviceCounters {
        let diff = |now: &std::collections::BTreeMap<String, Transfer>,
                    then: &std::collections::BTreeMap<String, Transfer>| {
            now.iter()
                .filter_map(|(k, v)| {
                    let t = then.get(k).copied().unwrap_or_default();
                    let d = Transfer { count: v.count - t.count, bytes: v.bytes - t.bytes };
                    (d.count > 0).then(|| (k.clone(), d))
                })
                .collect()
        };
        DeviceCounters {
            submissions: self.submissions - before.submissions,
            uploads: diff(&self.uploads, &before.uploads),
            downloads: diff(&self.downloads, &before.downloads),
        }
    }

    /// Bytes moved host to device, all kinds.
    pub fn upload_bytes(&self) -> u64 {
        self.uploads.values().map(|t| t.bytes).sum()
    }

    /// Bytes moved device to host, all kinds.
    pub fn download_bytes(&self) -> u64 {
        self.downloads.values().map(|t| t.bytes).sum()
    }
}

/// Equilibrium (eq. 8 with the D3Q19/D2Q9 coefficients) of direction `i`:
/// `w_i rho (1 + 3 e.u + 9/2 (e.u)^2 - 3/2 u.u)`. The reference: every other
/// copy (the shifted form, the kernels' inlined and pair-folded forms, the
/// WGSL functions) is tested against it on random `(rho, u)`.
#[inline(always)]
pub fn feq<L: Lattice, R: Real>(i: usize, rho: R, u: [R; 3]) -> R {
    let e = L::E[i];
    let eu = R::from_f64(e[0] as f64) * u[0] + R::from_f64(e[1] as f64) * u[1] + R::from_f64(e[2] as f64) * u[2];
    let usq = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
    let c = R::from_f64;
    c(L::W[i]) * rho * (R::one() + c(3.0) * eu + c(4.5) * eu * eu - c(1.5) * usq)
}

/// Guo's forcing term (Guo, Zheng and Shi 2002) of direction `i`,
/// `S_i = w_i [3 (e_i - u) + 9 (e_i . u) e_i] . F`, without its
/// `(1 - omega/2)` prefactor: the reference every kernel's copy is tested
/// against, as [`feq`] is for the equilibrium.
#[inline(always)]
pub fn guo_source<L: Lattice, R: Real>(i: usize, u: [R; 3], force: [R; 3]) -> R {
    let e = L::E[i].map(|v| R::from_f64(v as f64));
    let eu = e[0] * u[0] + e[1] * u[1] + e[2] * u[2];
    let ef = e[0] * force[0] + e[1] * force[1] + e[2] * force[2];
    let uf = u[0] * force[0] + u[1] * force[1] + u[2] * force[2];
    let c = R::from_f64;
    c(L::W[i]) * (c(3.0) * (ef - uf) + c(9.0) * eu * ef)
}

/// Equilibrium minus its rest value, `f^eq_i - w_i`, from the density
/// deviation `rho_dev = rho - 1`: the form the CPU backend stores, which keeps
/// f32 round-off relative to the deviations rather than to `w_i`
/// ("DDF shifting", as in FluidX3D).
#[inline(always)]
pub fn feq_shifted<L: Lattice, R: Real>(i: usize, rho_dev: R, u: [R; 3]) -> R {
    let e = L::E[i];
    let eu = R::from_f64(e[0] as f64) * u[0] + R::from_f64(e[1] as f64) * u[1] + R::from_f64(e[2] as f64) * u[2];
    let usq = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
    let c = R::from_f64;
    c(L::W[i]) * (rho_dev + (R::one() + rho_dev) * (c(3.0) * eu + c(4.5) * eu * eu - c(1.5) * usq))
}

/// Host helper: populations (SoA) at equilibrium with the given fields.
pub fn equilibrium_populations<L: Lattice, R: Real>(rho: &[R], u: &[[R; 3]]) -> Vec<R> {
    let n = rho.len();
    let mut f = vec![R::zero(); L::Q * n];
    for c in 0..n {
        for q in 0..L::Q {
            f[q * n + c] = feq::<L, R>(q, rho[c], u[c]);
        }
    }
    f
}

#[cfg(test)]
mod tests {
    use super::HostPool;

    /// A step handed to the pool runs on one of its workers, and a step
    /// already on a worker runs in place (the same thread), so nesting the
    /// drivers' steps costs no hand-over.
    #[test]
    fn host_pool_runs_on_a_worker_and_in_place_when_on_one() {
        assert_eq!(rayon::current_thread_index(), None, "the test starts outside every pool");
        let global = HostPool::global();
        let (outer, inner) = global.run(|| {
            let here = std::thread::current().id();
            (
                rayon::current_thread_index(),
                global.run(|| (std::thread::current().id() == here, rayon::current_thread_index())),
            )
        });
        assert!(outer.is_some(), "the global pool's step ran outside it");
        assert_eq!(inner, (true, outer), "a nested step left its worker");
        let pool = std::sync::Arc::new(rayon::ThreadPoolBuilder::new().num_threads(2).build().expect("pool"));
        let private = HostPool::private(pool.clone());
        let (mine, nested) = private.run(|| {
            let here = std::thread::current().id();
            (
                pool.current_thread_index(),
                private.run(|| (std::thread::current().id() == here, pool.current_thread_index())),
            )
        });
        assert!(mine.is_some(), "the private pool's step ran outside it");
        assert_eq!(nested, (true, mine), "a nested step left its worker");
        let caller = std::thread::current().id();
        let here = HostPool::here().run(|| (std::thread::current().id() == caller, rayon::current_thread_index()));
        assert_eq!(here, (true, None), "a step without a pool left the calling thread");
    }
}
