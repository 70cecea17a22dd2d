//! The one error type of the project.

use thiserror::Error;

/// Which grid a message is about: the coarse grid or the patch with this index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GridId {
    /// The coarse grid covering the domain.
    Coarse,
    /// A fine grid (patch), by its index in the refinement driver.
    Patch(usize),
}

impl std::fmt::Display for GridId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GridId::Coarse => write!(f, "coarse grid"),
            GridId::Patch(i) => write!(f, "patch {i}"),
        }
    }
}

/// Every failure the library reports.
#[derive(Debug, Error)]
pub enum LbmError {
    /// A parameter is out of its valid range. `field` names it.
    #[error("invalid {field} = {value}: {reason}")]
    InvalidParameter {
        /// The parameter's name as the user spells it (e.g. `tau`, `dims.x`).
        field: &'static str,
        /// The rejected value, formatted.
        value: String,
        /// Why it is rejected.
        reason: String,
    },
    /// A grid that is empty or larger than the stated memory limit.
    #[error("grid {dims:?} needs {bytes} bytes ({gib:.2} GiB): {reason}")]
    GridSize {
        /// Requested dimensions.
        dims: [usize; 3],
        /// Bytes the grid would need.
        bytes: u128,
        /// The same in GiB.
        gib: f64,
        /// Why it is rejected.
        reason: String,
    },
    /// An obstacle that does not fit in the grid.
    #[error("obstacle {index} ({what}) lies outside the grid {dims:?}")]
    ObstacleOutside {
        /// Obstacle index.
        index: usize,
        /// Its description.
        what: String,
        /// Grid dimensions.
        dims: [usize; 3],
    },
    /// The run became unstable; the first bad cell found.
    #[error("unstable at step {step} on {grid}, cell {cell:?}: {quantity} = {value}")]
    Unstable {
        /// Step at which the check fired.
        step: u64,
        /// Which grid.
        grid: GridId,
        /// Cell coordinates on that grid.
        cell: [usize; 3],
        /// Which quantity failed (e.g. `population`, `|u|`).
        quantity: String,
        /// Its value.
        value: f64,
    },
    /// Buffers of mismatched length passed to a backend.
    #[error("{what}: expected {expected} values, got {got}")]
    LengthMismatch {
        /// Which buffer.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// An output file could not be written (the path and the OS's reason).
    #[error("cannot write {path}: {reason}")]
    Output {
        /// The file.
        path: String,
        /// What the OS said.
        reason: String,
    },
    /// A failure inside a device backend (adapter, shader, transfer).
    #[error("backend: {0}")]
    Backend(String),
}

/// Result alias.
pub type Result<T, E = LbmError> = std::result::Result<T, E>;

/// Shorthand for [`LbmError::InvalidParameter`].
pub fn invalid(field: &'static str, value: impl std::fmt::Display, reason: impl Into<String>) -> LbmError {
    LbmError::InvalidParameter { field, value: value.to_string(), reason: reason.into() }
}
