//! Every rejected set-up returns its error, and the message names the field
//! and the value.

use lbm::core::prelude::*;

fn try_new(spec: GridSpec, obstacles: Vec<Obstacle>) -> Result<Simulation<CpuBackend<D3Q19, f32>>> {
    Simulation::new(CpuBackend::new(), spec, obstacles, RunParams::default())
}

fn err_text(r: Result<Simulation<CpuBackend<D3Q19, f32>>>) -> String {
    match r {
        Ok(_) => panic!("set-up was accepted"),
        Err(e) => {
            println!("rejected: {e}");
            e.to_string()
        }
    }
}

fn box8(tau: f64) -> GridSpec {
    GridSpec::new(Dims::new(8, 8, 8), tau, Boundaries::periodic())
}

#[test]
fn tau_at_or_below_one_half() {
    for tau in [0.5, 0.3, -1.0, f64::NAN] {
        let m = err_text(try_new(box8(tau), vec![]));
        assert!(m.contains("tau") && m.contains(&tau.to_string()), "{m}");
    }
}

#[test]
fn speed_at_or_above_sound() {
    let spec = GridSpec::new(
        Dims::new(8, 8, 8),
        0.8,
        Boundaries::closed().with(Face::XMin, FaceBc::inlet([0.6, 0.0, 0.0])).with(Face::XMax, FaceBc::Outflow),
    );
    let m = err_text(try_new(spec, vec![]));
    assert!(m.contains("boundary velocity") && m.contains("0.6") && m.contains("speed of sound"), "{m}");
    let fast = Obstacle::moving(Shape::Sphere { center: [4.0; 3], radius: 1.0 }, [0.0, 0.0, -0.7]);
    let m = err_text(try_new(box8(0.8), vec![fast]));
    assert!(m.contains("obstacle velocity") && m.contains("0.7"), "{m}");
}

#[test]
fn mach_above_0_3_warns() {
    let u = 0.35 * lbm::core::grid::CS;
    let spec = GridSpec::new(
        Dims::new(8, 8, 8),
        0.8,
        Boundaries::closed().with(Face::XMin, FaceBc::inlet([u, 0.0, 0.0])).with(Face::XMax, FaceBc::Outflow),
    );
    let s = try_new(spec.clone(), vec![]).unwrap();
    println!("warnings: {:?}", s.warnings());
    assert!(s.warnings().iter().any(|w| w.contains("x_min") && w.contains("Mach 0.350")));
    let slow = spec.with(0.8, 0.25 * lbm::core::grid::CS);
    assert!(try_new(slow, vec![]).unwrap().warnings().is_empty());
}

trait WithInlet {
    fn with(self, tau: f64, u: f64) -> Self;
}
impl WithInlet for GridSpec {
    fn with(mut self, tau: f64, u: f64) -> Self {
        self.tau = tau;
        self.boundaries.faces[0] = FaceBc::inlet([u, 0.0, 0.0]);
        self
    }
}

#[test]
fn empty_and_absurd_grids() {
    let m = err_text(try_new(GridSpec::new(Dims::new(0, 8, 8), 0.8, Boundaries::periodic()), vec![]));
    assert!(m.contains("[0, 8, 8]") && m.contains("at least 1"), "{m}");
    let m = err_text(try_new(GridSpec::new(Dims::new(4000, 4000, 4000), 0.8, Boundaries::periodic()), vec![]));
    // 64e9 cells * (2 * 19 * 4 + 1) bytes
    assert!(m.contains("9792000000000 bytes"), "{m}");
}

#[test]
fn obstacle_outside_the_grid() {
    let o = Obstacle::fixed(Shape::Sphere { center: [12.0, 4.0, 4.0], radius: 2.0 });
    let m = err_text(try_new(box8(0.8), vec![o]));
    assert!(m.contains("obstacle 0") && m.contains("sphere at [12, 4, 4]") && m.contains("outside"), "{m}");
    let b = Obstacle::fixed(Shape::Cuboid { min: [2.0, 2.0, 2.0], max: [1.0, 5.0, 5.0] });
    let m = err_text(try_new(box8(0.8), vec![b]));
    assert!(m.contains("obstacle shape"), "{m}");
}

#[test]
fn unpaired_periodic_face() {
    let spec = GridSpec::new(Dims::new(8, 8, 8), 0.8, Boundaries::periodic().with(Face::YMax, FaceBc::WALL));
    let m = err_text(try_new(spec, vec![]));
    assert!(m.contains("boundaries") && m.contains("axis 1"), "{m}");
}

#[test]
fn instability_stops_with_step_grid_and_cell() {
    // tau barely above 1/2 and a lid near Mach 0.9 in a small box: BGK blows up.
    let spec = GridSpec::new(
        Dims::new(16, 16, 16),
        0.5001,
        Boundaries::closed().with(Face::YMax, FaceBc::Wall { velocity: [0.5, 0.0, 0.0] }),
    );
    let mut s = Simulation::new(
        CpuBackend::<D3Q19, f32>::new(),
        spec,
        vec![],
        RunParams { check_every: 10, ..Default::default() },
    )
    .unwrap();
    let e = s.run(5000).expect_err("run should go unstable");
    println!("stopped: {e}");
    match e {
        LbmError::Unstable { step, grid, cell, .. } => {
            assert_eq!(step % 10, 0, "checks run every 10 steps");
            assert_eq!(grid, GridId::Coarse);
            assert!(cell.iter().all(|&c| c < 16));
        }
        other => panic!("wrong error {other}"),
    }
}

mod patches {
    use lbm::core::prelude::*;
    use lbm::core::refine::{PatchSchedule, PatchSpec, Refined};

    fn refined() -> Refined<CpuBackend<D3Q19, f32>> {
        let spec = GridSpec::new(Dims::new(20, 16, 16), 0.7, Boundaries::closed());
        let o = Obstacle::moving(Shape::Sphere { center: [8.0, 8.0, 8.0], radius: 2.0 }, [0.05, 0.0, 0.0]);
        Refined::new(Simulation::new(CpuBackend::new(), spec, vec![o], RunParams::default()).unwrap())
    }

    fn rejected(spec: PatchSpec, follow: Option<usize>, schedule: PatchSchedule) -> String {
        let mut r = refined();
        r.add_patch(PatchSpec::new([2.0, 2.0, 2.0], Dims::new(7, 7, 7), 2), None, PatchSchedule::ALWAYS).unwrap();
        let e = r.add_patch(spec, follow, schedule).expect_err("patch accepted");
        println!("rejected: {e}");
        e.to_string()
    }

    #[test]
    fn ratio_below_two() {
        let m = rejected(PatchSpec::new([10.0, 4.0, 4.0], Dims::new(5, 5, 5), 1), None, PatchSchedule::ALWAYS);
        assert!(m.contains("patch.ratio") && m.contains("1"), "{m}");
    }

    #[test]
    fn outside_the_domain() {
        let m = rejected(PatchSpec::new([15.0, 4.0, 4.0], Dims::new(21, 5, 5), 2), None, PatchSchedule::ALWAYS);
        assert!(m.contains("axis 0") && m.contains("outside the coarse nodes"), "{m}");
    }

    #[test]
    fn origin_off_the_lattice() {
        let m = rejected(PatchSpec::new([10.1, 4.0, 4.0], Dims::new(5, 5, 5), 2), None, PatchSchedule::ALWAYS);
        assert!(m.contains("patch.origin") && m.contains("10.1"), "{m}");
    }

    #[test]
    fn overlapping_another_patch() {
        let m = rejected(PatchSpec::new([4.0, 4.0, 4.0], Dims::new(5, 5, 5), 2), None, PatchSchedule::ALWAYS);
        assert!(m.contains("overlap") && m.contains("0 and 1"), "{m}");
    }

    #[test]
    fn stop_before_start_and_unknown_obstacle() {
        let m = rejected(
            PatchSpec::new([10.0, 4.0, 4.0], Dims::new(5, 5, 5), 2),
            None,
            PatchSchedule { start: 50, stop: Some(20) },
        );
        assert!(m.contains("patch.stop") && m.contains("20") && m.contains("50"), "{m}");
        let m = rejected(PatchSpec::new([10.0, 4.0, 4.0], Dims::new(5, 5, 5), 2), Some(3), PatchSchedule::ALWAYS);
        assert!(m.contains("patch.follow") && m.contains("3"), "{m}");
    }

    #[test]
    fn too_small() {
        let m = rejected(PatchSpec::new([10.0, 4.0, 4.0], Dims::new(2, 5, 5), 2), None, PatchSchedule::ALWAYS);
        assert!(m.contains("patch.dims") && m.contains("at least 3"), "{m}");
    }
}
