//! The wgpu backend's integration tests.
//!
//! One test binary per package: every file here is a module of it, so the
//! release build links the dependencies (wgpu among them) once instead of
//! once per file. Run one file's tests with `--test gpu <file>::`.

mod common;
mod device;
mod obstacle_forces;
mod refine_restrict;
mod render_smoke;
