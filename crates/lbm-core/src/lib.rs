//! # lbm-core
//!
//! CPU reference of a locally-refined lattice Boltzmann solver after Zhao,
//! Qiu, Fan and Kaufman, "Flow Simulation with Locally-Refined LBM" (I3D 2007).
//!
//! - [`lattice`]: D3Q19 and D2Q9 velocity sets, one table each.
//! - [`grid`]: dimensions, placement, relaxation, face boundary conditions.
//! - [`geometry`]: obstacles, voxelisation, the pull rule at walls.
//! - [`backend`]: the [`Backend`](backend::Backend) trait every device implements.
//! - [`cpu`]: the rayon backend.
//! - [`reference`](mod@reference): the plain f64 oracle every backend is tested against.
//! - [`solver`]: the single-grid driver with the instability check.
//! - [`refine`]: patches, their transforms and the refinement driver.
//! - [`fields`]: vorticity confinement, smoke and rendering as backend
//!   capabilities ([`fields::FieldBackend`]).
//!
//! ```
//! use lbm_core::prelude::*;
//! let spec = GridSpec::new(Dims::new(16, 8, 8), 0.8, Boundaries::periodic());
//! let mut sim = Simulation::new(CpuBackend::<D3Q19, f32>::new(), spec, vec![], RunParams::default()).unwrap();
//! sim.run(10).unwrap();
//! let d = sim.diagnostics().unwrap();
//! assert!((d.mass - 16.0 * 64.0).abs() < 1e-2);
//! ```
#![warn(missing_docs)]

pub mod backend;
pub mod checkpoint;
pub mod cpu;
pub mod error;
pub mod fields;
pub mod geometry;
pub mod grid;
pub mod lattice;
pub mod real;
pub mod reference;
pub mod refine;
pub mod render;
pub mod smoke;
pub mod solver;
#[cfg(test)]
mod test_rng;
pub mod vorticity;

/// The names most programs need.
pub mod prelude {
    pub use crate::backend::{Backend, Diagnostics, MacroFields, StepParams, equilibrium_populations, feq};
    pub use crate::cpu::CpuBackend;
    pub use crate::error::{GridId, LbmError, Result};
    pub use crate::geometry::{Geometry, Motion, Obstacle, Shape, Waypoint};
    pub use crate::grid::{
        Boundaries, CellKind, ChannelAcoustics, Collision, Dims, Face, FaceBc, GridSpec, QUIET_RAMP_PERIODS,
        ramp_ringing,
    };
    pub use crate::lattice::{D2Q9, D3Q19, Lattice};
    pub use crate::real::Real;
    pub use crate::solver::{RunParams, Simulation};
}
