//! facade
pub use lbm_core as core;
