//! The root package's integration tests: the conformance suite, validation, refinement, stiff cases, bad input.
//!
//! One test binary per package: every file here is a module of it, so the
//! release build links the dependencies (wgpu among them) once instead of
//! once per file. Run one file's tests with `--test suite <file>::`.

mod bad_input;
mod checkpoint;
mod collision_models;
mod common;
mod conformance;
mod conformance_fields;
mod conformance_refine;
mod device_counters;
mod early_warning;
mod equilibrium_gpu;
mod invariants;
mod long_run;
mod obstacle_force;
mod refinement;
mod refinement_extremes;
mod refinement_transforms;
mod shaders;
mod smoke_render;
mod stiff_cases;
mod thread_count_determinism;
mod two_way;
mod two_way_physics;
mod validation;
