//! What only the wgpu backend has: adapter selection errors, binding limits
//! turned into typed errors, timestamp queries, device memory accounting.
//! Without an adapter these tests print why and pass, unless
//! `LBM_REQUIRE_GPU=1`, where they fail.

use lbm_core::prelude::*;
use lbm_gpu::{GpuBackend, GpuOptions};

use crate::common;
use common::gpu;

#[test]
fn unknown_adapter_name_is_a_backend_error() {
    let r = GpuBackend::with_options(GpuOptions {
        adapter_name: Some("no such adapter 1234".into()),
        ..Default::default()
    });
    match r {
        Err(LbmError::Backend(msg)) => {
            println!("{msg}");
            assert!(msg.contains("no such adapter 1234"));
        }
        Err(e) => panic!("wrong error kind: {e}"),
        Ok(b) => panic!("found {}", b.device_name()),
    }
}

#[test]
fn zero_planes_per_binding_is_rejected() {
    let r = GpuBackend::with_options(GpuOptions { planes_per_binding: Some(0), ..Default::default() });
    assert!(matches!(r, Err(LbmError::InvalidParameter { .. })));
}

#[test]
fn names_and_timestamps() {
    let Some(b) = gpu() else { return };
    println!("{} / {} / max binding {} bytes", b.name(), b.device_name(), b.max_binding_bytes());
    assert!(b.name().contains(b.device_name()));
    let spec = GridSpec::new(Dims::new(9, 8, 7), 0.8, Boundaries::periodic());
    let mut g = b.create_grid(&spec, &Geometry::from_faces(&spec)).unwrap();
    b.stream_collide(&mut g, &StepParams::from_spec(&spec)).unwrap();
    b.sync().unwrap();
    let t = b.last_kernel_time().unwrap();
    println!("timestamps: {}, last kernel: {t:?}", b.has_timestamps());
    assert_eq!(t.is_some(), b.has_timestamps());
}

#[test]
fn a_plane_past_the_binding_limit_is_a_limit_error() {
    let Some(b) = gpu() else { return };
    // The smallest cube whose single population plane passes the limit.
    let side = ((b.max_binding_bytes() / 4) as f64).cbrt() as usize + 1;
    if side > 800 {
        println!("binding limit {} bytes: a cube of {side}^3 is past the grid size guard", b.max_binding_bytes());
        return;
    }
    let spec = GridSpec::new(Dims::new(side, side, side), 0.8, Boundaries::periodic());
    match b.planes_per_binding(spec.dims.cells()) {
        Err(LbmError::Backend(msg)) => {
            println!("{msg}");
            assert!(msg.contains("limit exceeded"));
        }
        other => panic!("{side}^3: expected a limit error, got {other:?}"),
    }
}

#[test]
fn too_many_bindings_is_a_limit_error() {
    let Some(plain) = gpu() else { return };
    // One plane per binding: stream-collide binds 2 + 3 + 2 * 19 = 43 storage buffers.
    let b = GpuBackend::with_options(GpuOptions { planes_per_binding: Some(1), ..Default::default() }).unwrap();
    let spec = GridSpec::new(Dims::new(5, 4, 3), 0.8, Boundaries::periodic());
    let r = b.create_grid(&spec, &Geometry::from_faces(&spec));
    let limit = b.max_binding_bytes();
    println!("{} (max binding {limit} bytes): {:?}", plain.device_name(), r.as_ref().map(|_| ()));
    match r {
        Err(LbmError::Backend(msg)) => assert!(msg.contains("limit exceeded"), "{msg}"),
        Err(e) => panic!("wrong error kind: {e}"),
        Ok(g) => assert_eq!(g.planes_per_binding(), 1, "an adapter with more than 43 storage buffers per stage"),
    }
}

#[test]
fn device_memory_is_what_the_grid_needs() {
    let Some(b) = gpu() else { return };
    let spec = GridSpec::new(Dims::new(17, 12, 9), 0.8, Boundaries::periodic());
    let n = spec.dims.cells() as u64;
    let g = b.create_grid(&spec, &Geometry::from_faces(&spec)).unwrap();
    // Two population buffers, 4-byte cell flags, the uniform, the wall
    // table (7 slots of 32 floats) and one 4-byte stand-in force buffer.
    let uniform = std::mem::size_of::<lbm_gpu::uniforms::GridParams>() as u64;
    let want = 2 * 19 * 4 * n + 4 * n + uniform + 7 * 32 * 4 + 4;
    assert_eq!(g.device_bytes(), want);
    // Stages allocate scratch only when they run.
    b.macroscopic(&g).unwrap();
    assert_eq!(g.device_bytes(), want + 16 * n);
}
