//! Scene files: parsing, refusals, shapes and fuzzing.
//!
//! One test binary per package: every file here is a module of it, so the
//! release build links the dependencies (wgpu among them) once instead of
//! once per file. Run one file's tests with `--test scene <file>::`.

mod fuzz;
mod scenes;
mod shapes;
