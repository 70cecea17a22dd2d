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

/// Which parameter of a patch a refinement check refused (see
/// [`LbmError::Patch`]): the set-up a scene file or a caller gives per patch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PatchField {
    /// The refinement ratio `n`.
    Ratio,
    /// The position of fine node 0.
    Origin,
    /// Fine nodes per axis.
    Dims,
    /// The box as a whole (origin, dims and ratio together) against its parent grid.
    Placement,
    /// The grid it is nested in.
    Parent,
    /// The coarse step it starts at.
    Start,
    /// The coarse step it is dropped at.
    Stop,
    /// The obstacle it follows.
    Follow,
}

impl PatchField {
    /// The parameter's name, as a scene file spells it inside a patch
    /// (`ratio`, `origin`, ...; empty for [`PatchField::Placement`]).
    pub fn name(self) -> &'static str {
        match self {
            PatchField::Ratio => "ratio",
            PatchField::Origin => "origin",
            PatchField::Dims => "dims",
            PatchField::Placement => "",
            PatchField::Parent => "parent",
            PatchField::Start => "start",
            PatchField::Stop => "stop",
            PatchField::Follow => "follow",
        }
    }
}

impl std::fmt::Display for PatchField {
    /// `patch.<name>`, or `patch` for the placement.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PatchField::Placement => write!(f, "patch"),
            other => write!(f, "patch.{}", other.name()),
        }
    }
}

/// ` (patch i)` for a known index, nothing otherwise.
fn patch_index(patch: &Option<usize>) -> String {
    patch.map_or_else(String::new, |i| format!(" (patch {i})"))
}

/// ` at waypoint j` for a path, nothing otherwise.
fn waypoint_text(waypoint: &Option<usize>) -> String {
    waypoint.map_or_else(String::new, |j| format!(" at waypoint {j}"))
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
    /// A patch parameter the refinement rules refuse: which patch, which of
    /// its parameters, the value and why (the rules live in
    /// [`crate::refine`]; a scene maps `field` to the key its file uses).
    #[error("invalid {field} = {value}{}: {reason}", patch_index(patch))]
    Patch {
        /// The patch's index in the driver; `None` where the check does not
        /// know it ([`crate::refine::fine_spec`] on its own).
        patch: Option<usize>,
        /// Which parameter.
        field: PatchField,
        /// The rejected value, formatted.
        value: String,
        /// Why it is rejected.
        reason: String,
    },
    /// An obstacle that does not fit in the grid.
    #[error("obstacle {index} ({what}) lies outside the grid {dims:?}{}", waypoint_text(waypoint))]
    ObstacleOutside {
        /// Obstacle index.
        index: usize,
        /// Its description (the shape where it is outside).
        what: String,
        /// For an obstacle on a path, the waypoint that puts it outside.
        waypoint: Option<usize>,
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

/// Shorthand for [`LbmError::Patch`] on a patch whose index the check does not know.
pub fn invalid_patch(field: PatchField, value: impl std::fmt::Display, reason: impl Into<String>) -> LbmError {
    LbmError::Patch { patch: None, field, value: value.to_string(), reason: reason.into() }
}

impl LbmError {
    /// A [`LbmError::Patch`] about patch `index` (other errors unchanged).
    pub fn for_patch(self, index: usize) -> Self {
        match self {
            LbmError::Patch { field, value, reason, .. } => {
                LbmError::Patch { patch: Some(index), field, value, reason }
            }
            other => other,
        }
    }
}
