//! The `lbm` command's integration tests: it is run as a user runs it.
//!
//! One test binary per package: every file here is a module of it, so the
//! release build links the dependencies (wgpu among them) once instead of
//! once per file. Run one file's tests with `--test cli <file>::`.

mod accuracy;
mod cli;
mod defects;
mod stability;
