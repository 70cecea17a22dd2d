//! Checkpoint and restart of the refinement driver: a run stopped at step
//! k, written to bytes ([`checkpoint::encode`]), read back and restored
//! into a driver built the same way, continues bit for bit like the run
//! that never stopped: on the CPU in f32 and f64 and on the GPU against
//! itself, through a moving sphere with a following two-way patch, a
//! nested child, a patch that starts after the checkpoint and one that
//! stops before it, and a force field. Corrupted, truncated and
//! mismatched files are refused with a reason.

use crate::common;

use lbm::core::checkpoint::{self, Checkpoint};
use lbm::core::prelude::*;
use lbm::core::refine::{PatchSchedule, PatchSpec, RefineBackend, Refined};

trait Rb: RefineBackend<Lattice = D3Q19> + Clone {}
impl<T: RefineBackend<Lattice = D3Q19> + Clone> Rb for T {}

/// A channel with a sphere moving along x, a following two-way patch with
/// a nested one-way child, a static patch that starts at step 7 and one
/// that stops at step 4, and a force field on the coarse grid.
fn build<B: Rb>(b: &B) -> Refined<B> {
    let spec = GridSpec::new(
        Dims::new(24, 12, 12),
        0.6,
        Boundaries::closed()
            .with(Face::XMin, FaceBc::inlet([0.05, 0.0, 0.0]))
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
    );
    let sphere = Obstacle::moving(Shape::Sphere { center: [8.0, 6.0, 6.0], radius: 2.0 }, [0.04, 0.0, 0.0]);
    let sim = Simulation::new(b.clone(), spec, vec![sphere], RunParams { check_every: 3, ..RunParams::default() })
        .expect("coarse simulation");
    let mut r = Refined::new(sim);
    let p = r
        .add_nested(None, PatchSpec::new([4.0, 2.0, 2.0], Dims::new(17, 17, 17), 2), Some(0), PatchSchedule::ALWAYS)
        .unwrap();
    r.add_nested(Some(p), PatchSpec::paper([6.0, 4.0, 4.0], Dims::new(9, 9, 9), 2), Some(0), PatchSchedule::ALWAYS)
        .unwrap();
    r.add_nested(
        None,
        PatchSpec::new([17.0, 2.0, 2.0], Dims::new(7, 7, 7), 2),
        None,
        PatchSchedule { start: 7, stop: None },
    )
    .unwrap();
    r.add_nested(
        None,
        PatchSpec::paper([17.0, 6.0, 6.0], Dims::new(7, 7, 7), 2),
        None,
        PatchSchedule { start: 0, stop: Some(4) },
    )
    .unwrap();
    let n = r.coarse().spec().dims.cells();
    let mut rng = common::unit_rng(5);
    let field: Vec<B::Real> = (0..3 * n).map(|_| B::Real::from_f64(2e-5 * (rng() - 0.5))).collect();
    r.for_each_grid_mut(|b, id, _, g| if id == GridId::Coarse { b.set_force_field(g, Some(&field)) } else { Ok(()) })
        .unwrap();
    r
}

/// Every grid's stored state, for a bit-for-bit comparison.
/// A grid's id and its two stored population buffers.
type Stored<R> = (GridId, Vec<R>, Vec<R>);

fn states<B: Rb>(r: &mut Refined<B>) -> Vec<Stored<B::Real>> {
    let mut v = Vec::new();
    r.for_each_grid_mut(|b, id, _, g| {
        let s = b.save_state(g)?;
        let [a, c] = s.buffers;
        v.push((id, a, c));
        Ok(())
    })
    .unwrap();
    v
}

fn bit_identical<R: Real>(what: &str, a: &[R], b: &[R]) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let diff = a.iter().zip(b).filter(|(x, y)| x.to_f64().to_bits() != y.to_f64().to_bits()).count();
    println!("{what}: {} values, {diff} differ in any bit", a.len());
    assert_eq!(diff, 0, "{what}: a restarted run must match bit for bit");
}

/// Runs 12 steps straight; and 5 steps, a checkpoint through bytes, a new
/// driver restored from it, 7 more steps: the two must agree in every bit.
fn restart_is_bit_identical<B: Rb>(what: &str, b: &B) {
    let (k, total) = (5u64, 12u64);
    let mut straight = build(b);
    straight.run(total).unwrap();

    let mut first = build(b);
    first.run(k).unwrap();
    let ck =
        Checkpoint { scene_hash: "test".into(), state: first.save().unwrap(), extra: vec![("x".into(), vec![1, 2])] };
    let bytes = checkpoint::encode(&ck);
    println!("{what}: checkpoint at step {k}: {} bytes", bytes.len());
    let back: Checkpoint<B::Real> = checkpoint::decode(&bytes).unwrap();
    assert_eq!(back, ck, "{what}: decode(encode(c)) == c");
    drop(first);

    let mut resumed = build(b);
    resumed.restore(&back.state).unwrap();
    assert_eq!(resumed.time(), k);
    resumed.run(total - k).unwrap();

    let (sa, sb) = (states(&mut straight), states(&mut resumed));
    assert_eq!(sa.len(), sb.len(), "{what}: the same grids are live");
    assert!(sa.len() >= 3, "{what}: coarse grid, followed patch, child and the late patch");
    for ((id, a0, a1), (jd, b0, b1)) in sa.iter().zip(&sb) {
        assert_eq!(id, jd);
        bit_identical(&format!("{what}, {id}, buffer 0"), a0, b0);
        bit_identical(&format!("{what}, {id}, buffer 1"), a1, b1);
    }
    let (fa, fb) = (straight.obstacle_forces().unwrap(), resumed.obstacle_forces().unwrap());
    println!("{what}: forces {fa:?} / {fb:?}");
    assert_eq!(fa, fb, "{what}: composite obstacle forces");
}

#[test]
fn cpu_f32_restart_is_bit_identical() {
    restart_is_bit_identical("CPU f32", &CpuBackend::<D3Q19, f32>::new());
}

#[test]
fn cpu_f64_restart_is_bit_identical() {
    restart_is_bit_identical("CPU f64", &CpuBackend::<D3Q19, f64>::new());
}

#[cfg(feature = "gpu")]
#[test]
fn gpu_restart_is_bit_identical() {
    let Some(b) = common::gpu::plain() else { return };
    restart_is_bit_identical("GPU", b);
}

/// A flipped byte anywhere, a truncation, another precision or version:
/// each refused with its reason, never a panic or a wrong state.
#[test]
fn corrupted_and_mismatched_checkpoints_are_refused() {
    let b = CpuBackend::<D3Q19, f32>::new();
    let mut r = build(&b);
    r.run(3).unwrap();
    let bytes = checkpoint::encode(&Checkpoint { scene_hash: "h".into(), state: r.save().unwrap(), extra: vec![] });
    let reason = |bytes: &[u8]| match checkpoint::decode::<f32>(bytes) {
        Ok(_) => panic!("a damaged checkpoint was accepted"),
        Err(e) => e.to_string(),
    };
    for at in [12, 13, 40, bytes.len() / 2, bytes.len() - 9, bytes.len() - 1] {
        let mut c = bytes.clone();
        c[at] ^= 0x10;
        let e = reason(&c);
        println!("flipped byte {at}: {e}");
        assert!(e.contains("checksum"), "{e}");
    }
    for len in [0, 7, 20, bytes.len() / 3, bytes.len() - 1] {
        let e = reason(&bytes[..len]);
        println!("truncated to {len}: {e}");
        assert!(e.contains("checksum") || e.contains("truncated") || e.contains("not an lbm checkpoint"), "{e}");
    }
    let e = match checkpoint::decode::<f64>(&bytes) {
        Ok(_) => panic!("an f32 checkpoint read as f64"),
        Err(e) => e.to_string(),
    };
    println!("as f64: {e}");
    assert!(e.contains("4-byte floats"), "{e}");
    let mut v = bytes.clone();
    v[8] = 9;
    let e = reason(&v);
    println!("version 9: {e}");
    assert!(e.contains("version 9"), "{e}");
    let mut m = bytes.clone();
    m[0] = b'X';
    assert!(reason(&m).contains("not an lbm checkpoint"));
}
