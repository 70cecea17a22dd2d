//! Conformance suite: every test is written once, generic over a backend
//! `B: Backend<Lattice = D3Q19, Real = f32>`, and instantiated by
//! `conformance_suite!` for the CPU backend with its fast paths (`mod cpu`)
//! and with the generic kernel only (`mod cpu_generic`), the wgpu backend
//! (`mod gpu`) and the wgpu backend with populations split over many
//! storage bindings (`mod gpu_split`, 3 planes per binding).
//!
//! Each test starts `B` and the oracle, the plain f64 reference backend
//! (`lbm_core::reference`), from the same host state (seeded random
//! populations near equilibrium), runs the same operations on both and
//! compares what they return, printing the max abs and rel differences,
//! within the stated tolerance `|x - y| <= max(rel * |x + y|, abs)`. The
//! tolerances bound f32 rounding, so they hold for f32 against f64 as they
//! held for two f32 backends.
//!
//! Without an adapter the GPU tests print why and pass, unless
//! `LBM_REQUIRE_GPU=1` (CI on lavapipe), where they fail.

use crate::common;

use common::compare::{Rng, Tol, compare_nan_equal};

use lbm::core::geometry::{Source, Wall, Walls, pull_source};
use lbm::core::prelude::*;
use lbm::core::reference::ReferenceBackend;

/// The backends under test.
trait Lbm: Backend<Lattice = D3Q19, Real = f32> {}
impl<T: Backend<Lattice = D3Q19, Real = f32>> Lbm for T {}

/// The oracle every backend is compared with: the plain f64 backend of
/// `lbm_core::reference` (f32 at its interface).
fn reference() -> ReferenceBackend<D3Q19, f32> {
    ReferenceBackend::new()
}

// ---------------------------------------------------------------- tolerances

/// One fused update in f32: about 20 roundings of values of size <= 1,
/// each <= 6e-8; 1e-6 leaves room for FMA contraction by the GPU compiler.
const ONE_STEP: Tol = Tol { abs: 1e-6, rel: 1e-6, why: "one f32 update: ~20 roundings of O(1) values (~1e-7), FMA" };

/// Moments of 19 values in f32 and one division.
const MOMENTS: Tol = Tol { abs: 1e-6, rel: 1e-6, why: "19-term f32 sums and one division" };

/// Exactly equal.
const EXACT: Tol = Tol { abs: 0.0, rel: 0.0, why: "same f32 operations, no rounding in between" };

/// `steps` steps: the one-step bound added up once per step. Round-off is
/// not amplified in a stable, low-Mach run (the linearised LBM update has
/// spectral radius <= 1), so differences grow at most linearly.
fn run_tol(steps: usize) -> Tol {
    Tol { abs: 1e-6 * steps as f64, rel: 1e-6 * steps as f64, why: "steps x one-step bound (no amplification)" }
}

/// Compares two scalars with a tolerance.
fn compare_scalar(what: &str, got: f64, want: f64, tol: Tol) {
    let d = (got - want).abs();
    println!(
        "{what}: got {got:.9e}, want {want:.9e}, diff {d:.3e}; tolerance abs {:.1e} rel {:.1e} ({})",
        tol.abs, tol.rel, tol.why
    );
    let ok = (got.is_nan() && want.is_nan()) || got == want || d <= (tol.rel * (got + want).abs()).max(tol.abs);
    assert!(ok, "{what}: got {got:e}, want {want:e}, outside {tol:?}");
}

// ---------------------------------------------------------------- set-ups

/// Populations near equilibrium: rho = 1 +- 2 %, |u_a| <= 0.03, plus a
/// non-equilibrium part of 1 % of w_q.
fn random_state(dims: Dims, seed: u64) -> Vec<f32> {
    let n = dims.cells();
    let mut r = Rng(seed);
    let mut f = vec![0.0f32; 19 * n];
    for c in 0..n {
        let rho = 1.0 + 0.02 * r.sym();
        let u = [0.03 * r.sym(), 0.03 * r.sym(), 0.03 * r.sym()];
        for q in 0..19 {
            let eq = feq::<D3Q19, f64>(q, rho, u);
            f[q * n + c] = (eq + 0.01 * D3Q19::W[q] * r.sym()) as f32;
        }
    }
    f
}

/// A random force field of size `scale` per component.
fn random_field(dims: Dims, seed: u64, scale: f64) -> Vec<f32> {
    let mut r = Rng(seed);
    (0..3 * dims.cells()).map(|_| (scale * r.sym()) as f32).collect()
}

/// One scenario: grid, obstacles, optional force field, initial state seed.
#[derive(Clone, Debug)]
struct Setup {
    spec: GridSpec,
    obstacles: Vec<Obstacle>,
    field: Option<Vec<f32>>,
    seed: u64,
}

impl Setup {
    fn new(spec: GridSpec) -> Self {
        Self { spec, obstacles: vec![], field: None, seed: 7 }
    }
    fn geometry(&self, t: f64) -> Geometry {
        Geometry::voxelise(&self.spec, &self.obstacles, t)
    }
    /// A grid on `b` holding the set-up's initial state.
    fn grid<B: Lbm>(&self, b: &B) -> B::Grid {
        let mut g = b.create_grid(&self.spec, &self.geometry(0.0)).expect("create_grid");
        b.upload_populations(&mut g, &random_state(self.spec.dims, self.seed)).expect("upload");
        if let Some(f) = &self.field {
            b.set_force_field(&mut g, Some(f)).expect("force field");
        }
        g
    }
}

const ODD: Dims = Dims::new(17, 12, 9);

fn spec(bc: Boundaries) -> GridSpec {
    GridSpec::new(ODD, 0.8, bc)
}

/// x inlet, x outflow (or pressure outlet), walls on y, periodic z.
fn channel(outlet: FaceBc) -> Boundaries {
    Boundaries::periodic()
        .with(Face::XMin, FaceBc::inlet([0.05, 0.01, -0.005]))
        .with(Face::XMax, outlet)
        .with(Face::YMin, FaceBc::WALL)
        .with(Face::YMax, FaceBc::WALL)
}

fn sphere(center: [f64; 3], radius: f64, velocity: [f64; 3]) -> Obstacle {
    Obstacle::moving(Shape::Sphere { center, radius }, velocity)
}

/// Everything a backend reports about a grid.
struct Report {
    f: Vec<f32>,
    rho: Vec<f32>,
    u: Vec<f32>,
    diag: Diagnostics,
}

fn report<B: Lbm>(b: &B, g: &B::Grid) -> Report {
    let m = b.macroscopic(g).expect("macroscopic");
    Report {
        f: b.download_populations(g).expect("download"),
        rho: m.rho,
        u: m.u.iter().flatten().copied().collect(),
        diag: b.diagnostics(g).expect("diagnostics"),
    }
}

/// Runs `steps` steps of `setup` with `params` on `b` and on the reference.
fn run_both<B: Lbm>(b: &B, setup: &Setup, steps: usize, params: StepParams<f32>) -> (Report, Report) {
    let cpu = reference();
    let mut g = setup.grid(b);
    let mut r = setup.grid(&cpu);
    for _ in 0..steps {
        b.stream_collide(&mut g, &params).expect("stream_collide");
        cpu.stream_collide(&mut r, &params).expect("stream_collide (cpu)");
    }
    (report(b, &g), report(&cpu, &r))
}

fn compare_diag(what: &str, got: &Diagnostics, want: &Diagnostics, want_fields: &Report, tol: Tol) {
    // f64 sums over f32 values: the sum of |rho u| bounds the f32 partial-sum error.
    let n = want_fields.rho.len();
    let abs_mom: f64 =
        (0..n).map(|c| (0..3).map(|a| (want_fields.rho[c] * want_fields.u[3 * c + a]).abs() as f64).sum::<f64>()).sum();
    let mass_tol =
        Tol { abs: tol.abs * n as f64, rel: 1e-6, why: "f32 partial sums of rho - 1, per cell tolerance x cells" };
    compare_scalar(&format!("{what} mass"), got.mass, want.mass, mass_tol);
    let mom_tol = Tol {
        abs: 64.0 * f32::EPSILON as f64 * abs_mom + tol.abs * n as f64,
        rel: 0.0,
        why: "64 eps sum|rho u| + per-cell",
    };
    for a in 0..3 {
        compare_scalar(&format!("{what} momentum[{a}]"), got.momentum[a], want.momentum[a], mom_tol);
    }
    compare_scalar(&format!("{what} max |u|"), got.max_speed, want.max_speed, tol);
    if got.max_speed_cell != want.max_speed_cell {
        // Only a near tie may pick another cell: its speed must match the maximum.
        let c = got.max_speed_cell;
        let s = (0..3).map(|a| (want_fields.u[3 * c + a] as f64).powi(2)).sum::<f64>().sqrt();
        compare_scalar(&format!("{what} |u| at the reported cell {c}"), s, want.max_speed, tol);
    }
    compare_scalar(&format!("{what} min population"), got.min_population, want.min_population, tol);
    if got.min_population_cell != want.min_population_cell {
        // Only a near tie may pick another cell: its smallest population must match the minimum.
        let c = got.min_population_cell;
        let at = (0..19).map(|q| want_fields.f[q * n + c] as f64).fold(f64::INFINITY, f64::min);
        compare_scalar(&format!("{what} min population at the reported cell {c}"), at, want.min_population, tol);
    }
    assert_eq!(got.first_non_finite, want.first_non_finite, "{what} first non-finite cell");
    assert_eq!(got.fluid_cells, want.fluid_cells, "{what} fluid cells");
}

fn compare_reports(what: &str, got: &Report, want: &Report, tol: Tol) {
    compare_nan_equal(&format!("{what} populations"), &got.f, &want.f, tol);
    compare_nan_equal(&format!("{what} rho"), &got.rho, &want.rho, tol);
    compare_nan_equal(&format!("{what} u"), &got.u, &want.u, tol);
    compare_diag(what, &got.diag, &want.diag, want, tol);
}

// ---------------------------------------------------------------- tests

fn rest_state_and_round_trip<B: Lbm>(b: &B) {
    let s = Setup::new(spec(Boundaries::periodic()));
    let g = b.create_grid(&s.spec, &s.geometry(0.0)).unwrap();
    let f = b.download_populations(&g).unwrap();
    let rest: Vec<f32> = (0..19).flat_map(|q| std::iter::repeat_n(D3Q19::W[q] as f32, ODD.cells())).collect();
    compare_nan_equal("rest state", &f, &rest, EXACT);
    // Upload then download: the shift by w_q and back, in f32 on both.
    let mine = report(b, &s.grid(b));
    let cpu = report(&reference(), &s.grid(&reference()));
    compare_nan_equal("round trip", &mine.f, &cpu.f, EXACT);
}

/// The one-step set-ups on the odd grid: every face condition, obstacles
/// (static and moving), uniform force, force field, and a step force that
/// differs from the spec's (its `StepParams`; `None`: from the spec).
fn boundary_setups() -> Vec<(&'static str, Setup, Option<StepParams<f32>>)> {
    let plain = |name, bc| (name, Setup::new(spec(bc)), None);
    let mut out = vec![
        plain("periodic", Boundaries::periodic()),
        plain("closed box", Boundaries::closed()),
        plain("moving lid", Boundaries::closed().with(Face::YMax, FaceBc::Wall { velocity: [0.08, 0.0, 0.03] })),
        // Walls moving on two axes meet at edges: the x wall wins (first axis).
        plain(
            "mixed walls",
            Boundaries::periodic()
                .with(Face::XMin, FaceBc::Wall { velocity: [0.0, 0.04, 0.0] })
                .with(Face::XMax, FaceBc::WALL)
                .with(Face::YMin, FaceBc::Wall { velocity: [0.05, 0.0, 0.02] })
                .with(Face::YMax, FaceBc::Outflow),
        ),
        plain("inlet + outflow", channel(FaceBc::Outflow)),
        plain(
            "inlet + pressure outlet",
            channel(FaceBc::PressureOutlet { rho: 1.01 }).with(Face::ZMin, FaceBc::WALL).with(Face::ZMax, FaceBc::WALL),
        ),
    ];
    let mut s = Setup::new(spec(channel(FaceBc::Outflow)));
    s.obstacles = vec![sphere([8.0, 6.0, 4.0], 2.6, [0.0; 3])];
    out.push(("static sphere", s, None));
    let mut s = Setup::new(spec(Boundaries::periodic()));
    s.obstacles = vec![
        sphere([5.0, 5.5, 4.0], 2.2, [0.03, -0.01, 0.0]),
        Obstacle::moving(Shape::Cuboid { min: [11.0, 2.0, 2.0], max: [13.5, 8.0, 5.0] }, [0.0, 0.02, 0.04]),
    ];
    out.push(("moving obstacles", s, None));
    // Interpolated walls (Bouzidi): links with the wall on either side of
    // half-way, cells with and without a fluid cell beyond.
    let mut s = Setup::new(spec(channel(FaceBc::Outflow)));
    s.obstacles = vec![sphere([8.0, 6.0, 4.0], 2.6, [0.0; 3]).with_walls(Walls::Interpolated)];
    out.push(("interpolated sphere", s, None));
    let mut s = Setup::new(spec(Boundaries::periodic()));
    s.obstacles = vec![
        sphere([5.0, 5.5, 4.0], 2.2, [0.03, -0.01, 0.0]).with_walls(Walls::Interpolated),
        Obstacle::moving(Shape::Capsule { a: [11.2, 2.3, 2.1], b: [13.4, 7.6, 5.2], radius: 1.3 }, [0.0, 0.02, 0.04])
            .with_walls(Walls::Interpolated),
    ];
    out.push(("interpolated moving obstacles", s, None));
    // A plate through the periodic x and z faces, its surface 0.29 of a
    // link from the first fluid row (delta < 1/2 reads the cell beyond):
    // links and cells beyond wrap across the faces.
    let mut s = Setup::new(spec(Boundaries::periodic()));
    let d = ODD.arr().map(|v| v as f64 - 0.5);
    s.obstacles = vec![
        Obstacle::moving(Shape::Cuboid { min: [-0.5, -0.5, -0.5], max: [d[0], 2.71, d[2]] }, [0.02, 0.0, -0.01])
            .with_walls(Walls::Interpolated),
    ];
    out.push(("interpolated plate across periodic faces", s, None));
    // Spinning bodies: a cylinder about its own axis (half-way walls) and a
    // sphere about its centre (interpolated walls) keep their cells; the
    // wall velocity omega x r is taken where each link meets the wall. A
    // box turning about an edge-parallel axis through a corner (its cells
    // change from step to step; here the first step).
    let mut s = Setup::new(spec(Boundaries::periodic()));
    s.obstacles = vec![
        Obstacle::fixed(Shape::Cylinder { a: [4.3, 5.1, -0.5], b: [4.3, 5.1, 7.5], radius: 2.4 })
            .with_spin([0.0, 0.0, 0.02], [4.3, 5.1, 0.0]),
        sphere([12.0, 6.0, 4.0], 2.3, [0.01, 0.0, 0.0])
            .with_walls(Walls::Interpolated)
            .with_spin([0.01, -0.015, 0.02], [12.0, 6.0, 4.0]),
    ];
    out.push(("spinning bodies", s, None));
    let mut s = Setup::new(spec(Boundaries::periodic()));
    s.obstacles = vec![
        Obstacle::fixed(Shape::Cuboid { min: [5.0, 3.0, 2.0], max: [9.0, 6.5, 5.0] })
            .with_walls(Walls::Interpolated)
            .with_spin([0.0, 0.0, 0.03], [5.0, 3.0, 0.0]),
    ];
    out.push(("turning box", s, None));
    // Parabolic inlets: a duct (walls on y and z, the product profile) and a
    // channel (walls on y only, periodic z: the 2-D profile).
    let duct = Boundaries::closed().with(Face::XMax, FaceBc::Outflow);
    let inlet = |b: Boundaries| {
        let profile = lbm::core::grid::InletProfile::parabolic(&b.faces, Face::XMin, ODD);
        b.with(Face::XMin, FaceBc::Inlet { velocity: [0.06, 0.01, -0.005], profile })
    };
    out.push(("parabolic duct inlet", Setup::new(spec(inlet(duct))), None));
    out.push(("parabolic channel inlet", Setup::new(spec(inlet(channel(FaceBc::Outflow)))), None));
    // An inlet ramp scales the inlet velocity per step (StepParams::inlet).
    let s = Setup::new(spec(inlet(Boundaries::closed().with(Face::XMax, FaceBc::Outflow))));
    let p = StepParams::from_spec(&s.spec).with_inlet(0.37);
    out.push(("ramped parabolic inlet", s, Some(p)));
    out.push(("uniform force", Setup::new(spec(Boundaries::periodic()).with_force([2e-4, -1e-4, 5e-5])), None));
    let mut s = Setup::new(spec(channel(FaceBc::Outflow)).with_force([1e-4, 0.0, 0.0]));
    s.field = Some(random_field(ODD, 11, 3e-4));
    s.obstacles = vec![sphere([8.0, 6.0, 4.0], 2.0, [0.0; 3])];
    out.push(("force field", s, None));
    // The step force comes from StepParams; macroscopic uses the spec's.
    let s = Setup::new(spec(Boundaries::periodic()).with_force([1e-4, 0.0, 0.0]));
    out.push(("step force != spec force", s, Some(StepParams::new(1.3, [0.0, 3e-4, -2e-4]))));
    out
}

/// One step of the set-up `name` of [`boundary_setups`] with operator `c`.
fn one_step_of<B: Lbm>(b: &B, name: &str, c: Collision) {
    let (what, mut s, p) = boundary_setups().into_iter().find(|x| x.0 == name).expect("a known set-up");
    s.spec.collision = c;
    let p = p.unwrap_or_else(|| StepParams::from_spec(&s.spec));
    let (got, want) = run_both(b, &s, 1, p);
    let label = if c == Collision::Bgk { what.to_string() } else { format!("{c:?}: {what}") };
    compare_reports(&label, &got, &want, ONE_STEP);
}

fn step_periodic<B: Lbm>(b: &B) {
    one_step_of(b, "periodic", Collision::Bgk);
}

fn step_walls<B: Lbm>(b: &B) {
    one_step_of(b, "closed box", Collision::Bgk);
}

fn step_moving_lid<B: Lbm>(b: &B) {
    one_step_of(b, "moving lid", Collision::Bgk);
}

fn step_mixed_walls<B: Lbm>(b: &B) {
    one_step_of(b, "mixed walls", Collision::Bgk);
}

fn step_inlet_outflow<B: Lbm>(b: &B) {
    one_step_of(b, "inlet + outflow", Collision::Bgk);
}

fn step_pressure_outlet<B: Lbm>(b: &B) {
    one_step_of(b, "inlet + pressure outlet", Collision::Bgk);
}

fn step_sphere<B: Lbm>(b: &B) {
    one_step_of(b, "static sphere", Collision::Bgk);
}

fn step_moving_obstacles<B: Lbm>(b: &B) {
    one_step_of(b, "moving obstacles", Collision::Bgk);
}

fn step_interpolated_sphere<B: Lbm>(b: &B) {
    one_step_of(b, "interpolated sphere", Collision::Bgk);
}

fn step_interpolated_moving<B: Lbm>(b: &B) {
    one_step_of(b, "interpolated moving obstacles", Collision::Bgk);
}

fn step_interpolated_periodic_plate<B: Lbm>(b: &B) {
    one_step_of(b, "interpolated plate across periodic faces", Collision::Bgk);
}

fn step_spinning_bodies<B: Lbm>(b: &B) {
    one_step_of(b, "spinning bodies", Collision::Bgk);
    one_step_of(b, "turning box", Collision::Bgk);
}

fn step_parabolic_inlets<B: Lbm>(b: &B) {
    one_step_of(b, "parabolic duct inlet", Collision::Bgk);
    one_step_of(b, "parabolic channel inlet", Collision::Bgk);
    one_step_of(b, "ramped parabolic inlet", Collision::Bgk);
}

fn step_uniform_force<B: Lbm>(b: &B) {
    one_step_of(b, "uniform force", Collision::Bgk);
}

fn step_force_field<B: Lbm>(b: &B) {
    one_step_of(b, "force field", Collision::Bgk);
}

fn step_force_differs_from_spec<B: Lbm>(b: &B) {
    one_step_of(b, "step force != spec force", Collision::Bgk);
}

/// TRT at the most stable magic parameter, at the one that puts walls
/// mid-link, and regularised BGK.
const OTHER_MODELS: [Collision; 3] =
    [Collision::Trt { magic: 0.25 }, Collision::Trt { magic: 3.0 / 16.0 }, Collision::Regularized];

/// One step of every set-up with `c`. Tolerance ONE_STEP as for BGK: TRT
/// adds the pair sums and the split source, the regularised operator the six
/// 19-term Pi_neq sums (of values ~1e-3) and their contraction, a few dozen
/// more f32 roundings of values <= 1, still well below 1e-6.
fn every_setup_with<B: Lbm>(b: &B, c: Collision) {
    assert!(b.supports_collision(&c), "{} declared", c.name());
    for (name, _, _) in boundary_setups() {
        one_step_of(b, name, c);
    }
}

fn step_trt_quarter<B: Lbm>(b: &B) {
    every_setup_with(b, OTHER_MODELS[0]);
}

fn step_trt_three_sixteenths<B: Lbm>(b: &B) {
    every_setup_with(b, OTHER_MODELS[1]);
}

fn step_regularized<B: Lbm>(b: &B) {
    every_setup_with(b, OTHER_MODELS[2]);
}

fn pure_streaming<B: Lbm>(b: &B) {
    // omega = 0, no force: f + 0 (feq - f) = f, so a step only moves values,
    // adding Ladd's moving-wall term at a bounce-back. The oracle adds it in
    // f64; an f32 backend rounds the sum once per step (<= 2^-24 |f|), and
    // its download rounds once more: over 3 steps at most 4 x 2^-24 |f|,
    // that is 2^-23 |x + y| in the comparison's terms. Elsewhere exact.
    let bc = Boundaries::periodic()
        .with(Face::YMin, FaceBc::WALL)
        .with(Face::YMax, FaceBc::Wall { velocity: [0.07, 0.0, -0.02] })
        .with(Face::XMin, FaceBc::Outflow)
        .with(Face::XMax, FaceBc::Outflow);
    let mut s = Setup::new(spec(bc));
    s.obstacles = vec![sphere([8.0, 6.0, 4.0], 2.5, [0.02, 0.01, 0.0])];
    let p = StepParams::new(0.0, [0.0; 3]);
    let (got, want) = run_both(b, &s, 3, p);
    let moves = Tol { abs: 0.0, rel: 2f64.powi(-23), why: "3 f32 roundings of f + Ladd's term, one of the download" };
    compare_nan_equal("pure streaming populations", &got.f, &want.f, moves);
}

fn macroscopic_with_forces<B: Lbm>(b: &B) {
    let mut s = Setup::new(spec(channel(FaceBc::Outflow)).with_force([2e-4, 1e-4, 0.0]));
    s.field = Some(random_field(ODD, 5, 2e-4));
    s.obstacles = vec![sphere([8.0, 6.0, 4.0], 2.6, [0.01, 0.0, 0.02])];
    let (got, want) = (report(b, &s.grid(b)), report(&reference(), &s.grid(&reference())));
    compare_nan_equal("macroscopic rho", &got.rho, &want.rho, MOMENTS);
    compare_nan_equal("macroscopic u", &got.u, &want.u, MOMENTS);
}

fn diagnostics_match<B: Lbm>(b: &B) {
    let mut s = Setup::new(spec(Boundaries::periodic()).with_force([1e-4, 0.0, 0.0]));
    s.obstacles = vec![sphere([8.0, 6.0, 4.0], 3.0, [0.0; 3])];
    let (got, want) = (report(b, &s.grid(b)), report(&reference(), &s.grid(&reference())));
    compare_diag("diagnostics", &got.diag, &want.diag, &want, MOMENTS);
}

fn diagnostics_non_finite<B: Lbm>(b: &B) {
    let s = Setup::new(spec(Boundaries::periodic()));
    let n = ODD.cells();
    let mut f = random_state(ODD, 3);
    f[4 * n + 700] = f32::INFINITY;
    f[9 * n + 300] = f32::NAN;
    f[2 * n + 1500] = -5.0;
    let run = |backend: &dyn Fn(&[f32]) -> Diagnostics| backend(&f);
    let got = run(&|f| {
        let mut g = b.create_grid(&s.spec, &s.geometry(0.0)).unwrap();
        b.upload_populations(&mut g, f).unwrap();
        b.diagnostics(&g).unwrap()
    });
    let cpu = reference();
    let want = run(&|f| {
        let mut g = cpu.create_grid(&s.spec, &s.geometry(0.0)).unwrap();
        cpu.upload_populations(&mut g, f).unwrap();
        cpu.diagnostics(&g).unwrap()
    });
    println!("non-finite: got {got:?}\nwant {want:?}");
    assert_eq!(got.first_non_finite, Some(300));
    assert_eq!(got.first_non_finite, want.first_non_finite);
    assert!(got.max_speed.is_nan() && want.max_speed.is_nan(), "NaN speed wins");
    assert_eq!(got.max_speed_cell, want.max_speed_cell);
    compare_scalar("min population (NaN skipped)", got.min_population, want.min_population, MOMENTS);
    assert_eq!(got.fluid_cells, want.fluid_cells);
}

fn diagnostics_min_population_cell<B: Lbm>(b: &B) {
    // A planted minimum, planted twice (same direction, same value: an exact
    // tie in f32 and f64, so the lower cell must win), a lower value in a
    // solid cell (left out), and a NaN (skipped).
    let mut s = Setup::new(spec(Boundaries::periodic()));
    s.obstacles = vec![sphere([8.0, 6.0, 4.0], 2.5, [0.0; 3])];
    let geom = s.geometry(0.0);
    let n = ODD.cells();
    let solid = (0..n).find(|&c| geom.kind_at(c).is_solid()).expect("a solid cell");
    let (low, high) = (1234, 1500);
    assert!(!geom.kind_at(low).is_solid() && !geom.kind_at(high).is_solid());
    let mut f = random_state(ODD, 9);
    f[5 * n + high] = -0.03;
    f[5 * n + low] = -0.03;
    f[8 * n + 1600] = -0.029;
    f[3 * n + solid] = -1.0;
    f[11 * n + 200] = f32::NAN;
    let diag = |backend: &dyn Fn(&[f32]) -> Diagnostics| backend(&f);
    let got = diag(&|f| {
        let mut g = b.create_grid(&s.spec, &geom).unwrap();
        b.upload_populations(&mut g, f).unwrap();
        b.diagnostics(&g).unwrap()
    });
    let cpu = reference();
    let want = diag(&|f| {
        let mut g = cpu.create_grid(&s.spec, &geom).unwrap();
        cpu.upload_populations(&mut g, f).unwrap();
        cpu.diagnostics(&g).unwrap()
    });
    println!(
        "planted minimum: got {:e} at cell {}, want {:e} at cell {}",
        got.min_population, got.min_population_cell, want.min_population, want.min_population_cell
    );
    // The upload shifts by w_q in f32 and the GPU adds it back in f32: one
    // rounding of a value of size w_q (1/18) each way.
    compare_scalar("planted min population", got.min_population, want.min_population, MOMENTS);
    assert_eq!(want.min_population_cell, low, "the reference picks the lowest of the tied cells");
    assert_eq!(got.min_population_cell, want.min_population_cell, "min population cell");
    // The unplanted state: a random minimum somewhere, same cell on both.
    let (got, want) = (report(b, &s.grid(b)), report(&cpu, &s.grid(&cpu)));
    println!(
        "random state: min at cell {} (got) / {} (want)",
        got.diag.min_population_cell, want.diag.min_population_cell
    );
    compare_diag("random state", &got.diag, &want.diag, &want, MOMENTS);
}

/// Sum over obstacle `k`'s links of |e . dP| per axis: bounds the
/// rounding of any order of summation.
fn force_scale(s: &Setup, f: &[f32], k: usize) -> [f64; 3] {
    let geom = s.geometry(0.0);
    let d = s.spec.dims;
    let n = d.cells();
    let mut out = [0.0; 3];
    for c in 0..n {
        if geom.kind_at(c).is_solid() {
            continue;
        }
        for q in 1..19 {
            if let Source::BounceBack { velocity, obstacle, wall } =
                pull_source(&geom, &s.spec.boundaries.faces, d.coords(c), D3Q19::E[q])
                && obstacle as usize == k + 1
            {
                let i = D3Q19::OPP[q];
                let e = D3Q19::E[q];
                let eu: f64 = (0..3).map(|a| e[a] as f64 * velocity[a]).sum();
                let add = (2.0 * D3Q19::W[q] * eu / D3Q19::CS2).abs();
                let fi = (f[i * n + c] as f64).abs();
                // |sent| + |each term of what came back|.
                let dp = match wall {
                    Wall::At { delta, beyond } if delta < 0.5 => {
                        fi + 2.0 * delta * fi
                            + beyond.map_or(fi, |j| (1.0 - 2.0 * delta) * (f[i * n + j] as f64).abs())
                            + add
                    }
                    Wall::At { delta, .. } => {
                        fi + (fi + (2.0 * delta - 1.0) * (f[q * n + c] as f64).abs() + add) / (2.0 * delta)
                    }
                    Wall::HalfWay => 2.0 * fi + add,
                };
                for a in 0..3 {
                    out[a] += (D3Q19::E[i][a] as f64).abs() * dp;
                }
            }
        }
    }
    out
}

fn obstacle_forces_match<B: Lbm>(b: &B) {
    forces_with_walls(b, Walls::Staircase);
}

fn interpolated_obstacle_forces_match<B: Lbm>(b: &B) {
    forces_with_walls(b, Walls::Interpolated);
}

fn forces_with_walls<B: Lbm>(b: &B, walls: Walls) {
    let mut s = Setup::new(spec(channel(FaceBc::Outflow)));
    s.obstacles = vec![
        sphere([5.0, 6.0, 4.0], 2.4, [0.0; 3]).with_walls(walls),
        sphere([12.0, 5.0, 4.0], 2.0, [0.02, 0.01, -0.01]).with_walls(walls),
    ];
    if walls == Walls::Interpolated {
        assert!(!s.geometry(0.0).links.is_empty(), "the set-up has interpolated links");
    }
    let cpu = reference();
    let p = StepParams::from_spec(&s.spec);
    let (mut g, mut r) = (s.grid(b), s.grid(&cpu));
    b.stream_collide(&mut g, &p).unwrap();
    cpu.stream_collide(&mut r, &p).unwrap();
    let got = b.obstacle_forces(&g, 2).unwrap();
    let want = cpu.obstacle_forces(&r, 2).unwrap();
    // The last step read the uploaded state: identical on both backends.
    let f0 = random_state(ODD, s.seed);
    for k in 0..2 {
        let scale = force_scale(&s, &f0, k);
        for a in 0..3 {
            // Deviations g = f - w are summed in f32 (< 32 levels of rounding);
            // the weights exactly.
            let tol =
                Tol { abs: 32.0 * f32::EPSILON as f64 * scale[a], rel: 0.0, why: "32 eps x sum over links of |e dP|" };
            compare_scalar(&format!("obstacle {k} force[{a}]"), got[k][a], want[k][a], tol);
        }
    }
    assert!(b.obstacle_forces(&g, 0).unwrap().is_empty());
}

fn refill_uncovered_cells<B: Lbm>(b: &B) {
    let mut s = Setup::new(spec(Boundaries::periodic()));
    s.obstacles = vec![sphere([6.0, 6.0, 4.0], 2.5, [0.08, 0.03, 0.0])];
    let cpu = reference();
    // Twelve steps of motion in one jump: about one cell along x.
    let (old, new) = (s.geometry(0.0), s.geometry(12.0));
    // Cells uncovered by the move, in index order, as the solver lists them.
    let cells: Vec<(u32, [f64; 3])> = (0..old.kind.len())
        .filter(|&i| old.kind_at(i).is_solid() && !new.kind_at(i).is_solid())
        .map(|i| (i as u32, old.solid_velocity(i)))
        .collect();
    assert!(cells.len() > 5, "the move uncovers cells");
    let (mut g, mut r) = (s.grid(b), s.grid(&cpu));
    let p = StepParams::from_spec(&s.spec);
    b.stream_collide(&mut g, &p).unwrap();
    cpu.stream_collide(&mut r, &p).unwrap();
    b.set_geometry(&mut g, &new).unwrap();
    cpu.set_geometry(&mut r, &new).unwrap();
    b.refill(&mut g, &cells).unwrap();
    cpu.refill(&mut r, &cells).unwrap();
    compare_reports("refill", &report(b, &g), &report(&cpu, &r), ONE_STEP);
    b.stream_collide(&mut g, &p).unwrap();
    cpu.stream_collide(&mut r, &p).unwrap();
    compare_reports("step after refill", &report(b, &g), &report(&cpu, &r), run_tol(2));
}

/// A line of cells uncovered at once, in fluid at rho = 1.1 at rest: each
/// refilled cell must get 1.1, the mean of its fluid neighbours; a neighbour
/// in the list holds the solid's rest state (rho = 1) and must not be
/// averaged in, before or after its own refill.
fn refill_leaves_out_pending_neighbours<B: Lbm>(b: &B) {
    let spec = GridSpec::new(Dims::new(9, 8, 7), 0.8, Boundaries::periodic());
    let bar = Obstacle::fixed(Shape::Cuboid { min: [2.0, 4.0, 3.0], max: [6.0, 4.0, 3.0] });
    let old = Geometry::voxelise(&spec, &[bar], 0.0);
    let new = Geometry::voxelise(&spec, &[], 0.0);
    let n = spec.dims.cells();
    let mut f = vec![0f32; 19 * n];
    for i in 0..n {
        let rho = if old.kind_at(i).is_solid() { 1.0 } else { 1.1 };
        for q in 0..19 {
            f[q * n + i] = feq::<D3Q19, f32>(q, rho, [0.0; 3]);
        }
    }
    let cells: Vec<(u32, [f64; 3])> =
        (0..n).filter(|&i| old.kind_at(i).is_solid()).map(|i| (i as u32, [0.0; 3])).collect();
    assert_eq!(cells.len(), 5, "the bar covers 5 cells");
    let mut g = b.create_grid(&spec, &old).unwrap();
    b.upload_populations(&mut g, &f).unwrap();
    b.set_geometry(&mut g, &new).unwrap();
    b.refill(&mut g, &cells).unwrap();
    let got = b.download_populations(&g).unwrap();
    let rho = |i: usize| (0..19).map(|q| got[q * n + i] as f64).sum::<f64>();
    let worst = cells.iter().map(|&(c, _)| (rho(c as usize) - 1.1).abs()).fold(0.0f64, f64::max);
    println!("refilled line: max |rho - 1.1| = {worst:.2e} (tolerance 1e-6: 19 f32 sums of values near 0.1)");
    assert!((rho(0) - 1.1).abs() < 1e-6, "fluid cell untouched: {}", rho(0));
    assert!(worst < 1e-6);
}

fn periodic_box_run<B: Lbm>(b: &B, c: Collision) {
    let mut s = Setup::new(
        GridSpec::new(Dims::new(24, 20, 16), 0.7, Boundaries::periodic())
            .with_force([1e-5, 0.0, 0.0])
            .with_collision(c),
    );
    s.seed = 21;
    let (got, want) = run_both(b, &s, 100, StepParams::from_spec(&s.spec));
    compare_reports(&format!("periodic box, {c:?}, 100 steps"), &got, &want, run_tol(100));
    // And a physical check on both: mass is conserved to f32 round-off.
    let cells = 24.0 * 20.0 * 16.0;
    let m0 = report(b, &s.grid(b)).diag.mass;
    println!("mass drift over 100 steps: {:.3e}", got.diag.mass - m0);
    assert!((got.diag.mass - m0).abs() < 1e-6 * cells);
}

/// Steps whose parameters change from one step to the next, recorded
/// without a read-back in between: on a backend that records commands and
/// submits them together, each step must see its own uniform (a write
/// between two recorded dispatches keeps its place), not the last one
/// written before the submission. Five steps of different omega and force,
/// then one read-back; the one-step bound per step.
fn steps_with_changing_parameters<B: Lbm>(b: &B) {
    let cpu = reference();
    let setup = Setup { seed: 31, ..Setup::new(spec(channel(FaceBc::Outflow))) };
    let mut g = setup.grid(b);
    let mut r = setup.grid(&cpu);
    let params = [
        StepParams::new(1.25, [0.0; 3]),
        StepParams::new(1.7, [2e-4, 0.0, 0.0]),
        StepParams::new(0.9, [0.0, -3e-4, 1e-4]),
        StepParams::new(1.7, [0.0; 3]),
        StepParams::new(1.1, [1e-4, 1e-4, 0.0]),
    ];
    for p in &params {
        b.stream_collide(&mut g, p).expect("stream_collide");
        cpu.stream_collide(&mut r, p).expect("stream_collide (cpu)");
    }
    compare_reports("five steps, each with its own omega and force", &report(b, &g), &report(&cpu, &r), run_tol(5));
    // The same steps with the last parameters throughout differ clearly, so
    // a backend that applied only the last uniform would fail above.
    let mut last = setup.grid(&cpu);
    for _ in &params {
        cpu.stream_collide(&mut last, &params[4]).expect("stream_collide (cpu)");
    }
    let (a, z) = (report(&cpu, &r).f, report(&cpu, &last).f);
    let d = a.iter().zip(&z).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    println!("the same five steps at the last parameters differ by up to {d:.3e}");
    assert!(d > 100.0 * run_tol(5).abs as f32);
}

fn periodic_box_100_steps<B: Lbm>(b: &B) {
    periodic_box_run(b, Collision::Bgk);
}

/// The run bound holds for TRT and regularised BGK as for BGK: both are
/// linearly stable at tau = 0.7 and low Mach (the regularised operator
/// damps the ghost modes more, TRT at Lambda <= 1/4 no less than BGK).
fn periodic_box_100_steps_other_models<B: Lbm>(b: &B) {
    for c in OTHER_MODELS {
        periodic_box_run(b, c);
    }
}

fn channel_sphere_200_steps<B: Lbm>(b: &B) {
    channel_sphere_run(b, Walls::Staircase);
}

fn channel_interpolated_sphere_200_steps<B: Lbm>(b: &B) {
    channel_sphere_run(b, Walls::Interpolated);
}

fn channel_sphere_run<B: Lbm>(b: &B, walls: Walls) {
    let spec = GridSpec::new(
        Dims::new(40, 17, 15),
        0.6,
        Boundaries::periodic()
            .with(Face::XMin, FaceBc::inlet([0.05, 0.0, 0.0]))
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 })
            .with(Face::YMin, FaceBc::WALL)
            .with(Face::YMax, FaceBc::WALL)
            .with(Face::ZMin, FaceBc::WALL)
            .with(Face::ZMax, FaceBc::WALL),
    );
    let mut s = Setup::new(spec);
    s.obstacles = vec![sphere([11.0, 8.0, 7.0], 3.5, [0.0; 3]).with_walls(walls)];
    let (got, want) = run_both(b, &s, 200, StepParams::from_spec(&s.spec));
    compare_reports(&format!("channel with sphere ({walls:?} walls), 200 steps"), &got, &want, run_tol(200));
}

fn moving_sphere_run<B: Lbm>(b: &B) {
    moving_sphere_with(b, Walls::Staircase);
}

fn moving_interpolated_sphere_run<B: Lbm>(b: &B) {
    moving_sphere_with(b, Walls::Interpolated);
}

fn moving_sphere_with<B: Lbm>(b: &B, walls: Walls) {
    // The solver's moving-obstacle loop: re-voxelise, refill, step. With
    // interpolated walls the distances change every step even when the
    // cells do not: the geometry is set whenever it changes at all.
    let mut s = Setup::new(GridSpec::new(Dims::new(30, 14, 12), 0.75, Boundaries::closed()));
    s.obstacles = vec![sphere([8.0, 7.0, 6.0], 3.0, [0.05, 0.0, 0.0]).with_walls(walls)];
    moving_run(b, s, &format!("moving sphere ({walls:?} walls)"));
}

fn turning_body_run<B: Lbm>(b: &B) {
    // A turned box spinning about a tilted axis through a point off its
    // centre while it translates: its cells, distances and the wall
    // velocity at every link change each step.
    let mut s = Setup::new(GridSpec::new(Dims::new(30, 14, 12), 0.75, Boundaries::closed()));
    let boxed = Shape::Cuboid { min: [6.0, 4.5, 4.0], max: [11.0, 9.0, 8.0] };
    s.obstacles = vec![
        Obstacle::moving(boxed, [0.03, 0.0, 0.0])
            .with_walls(Walls::Interpolated)
            .with_spin([0.004, 0.0, 0.012], [8.0, 6.5, 6.0]),
    ];
    moving_run(b, s, "turning box");
}

fn moving_run<B: Lbm>(b: &B, s: Setup, what: &str) {
    let cpu = reference();
    let (mut g, mut r) = (s.grid(b), s.grid(&cpu));
    let p = StepParams::from_spec(&s.spec);
    let mut geom = s.geometry(0.0);
    let steps = 60;
    for t in 0..steps {
        let next = s.geometry(t as f64);
        if next != geom {
            let cells: Vec<(u32, [f64; 3])> = (0..next.kind.len())
                .filter(|&i| geom.kind_at(i).is_solid() && !next.kind_at(i).is_solid())
                .map(|i| (i as u32, geom.solid_velocity(i)))
                .collect();
            b.set_geometry(&mut g, &next).unwrap();
            cpu.set_geometry(&mut r, &next).unwrap();
            b.refill(&mut g, &cells).unwrap();
            cpu.refill(&mut r, &cells).unwrap();
            geom = next;
        }
        b.stream_collide(&mut g, &p).unwrap();
        cpu.stream_collide(&mut r, &p).unwrap();
    }
    compare_reports(&format!("{what}, 60 steps"), &report(b, &g), &report(&cpu, &r), run_tol(steps));
    let fg = b.obstacle_forces(&g, 1).unwrap()[0];
    let fc = cpu.obstacle_forces(&r, 1).unwrap()[0];
    for a in 0..3 {
        // Forces are sums of ~200 links of size ~0.2: the population bound times that.
        let tol = Tol { abs: run_tol(steps).abs * 200.0 * 0.2 + 1e-5, rel: 0.0, why: "run bound x links x |e dP|" };
        compare_scalar(&format!("{what} force[{a}]"), fg[a], fc[a], tol);
    }
}

/// A whole face of a box uncovered at once on a patch-like grid (origin
/// and spacing of a ratio-2 patch): 1,189 cells refilled in one call,
/// against the oracle. The GPU once walked the list in one invocation and
/// left the cells past the first few hundred untouched on lavapipe; every
/// backend now refills each cell from its neighbours outside the list.
fn refill_of_a_whole_face<B: Lbm>(b: &B) {
    let mut spec = GridSpec::new(Dims::new(49, 49, 37), 0.62, Boundaries::closed());
    spec.origin = [11.5, 11.5, 3.0];
    spec.spacing = 0.5;
    let mut s = Setup::new(spec);
    // The box's y_min face lies on a layer of nodes: half a step later the
    // whole layer is fluid.
    s.obstacles =
        vec![Obstacle::moving(Shape::Cuboid { min: [13.5, 22.0, 5.0], max: [33.5, 25.0, 19.0] }, [0.0, 0.03, 0.0])];
    let cpu = reference();
    let (mut g, mut r) = (s.grid(b), s.grid(&cpu));
    let (g0, g1) = (s.geometry(0.0), s.geometry(0.5));
    let cells: Vec<(u32, [f64; 3])> = (0..g1.kind.len())
        .filter(|&i| g0.kind_at(i).is_solid() && !g1.kind_at(i).is_solid())
        .map(|i| (i as u32, g0.solid_velocity(i)))
        .collect();
    assert_eq!(cells.len(), 41 * 29, "the face's 41 x 29 nodes");
    b.set_geometry(&mut g, &g1).unwrap();
    cpu.set_geometry(&mut r, &g1).unwrap();
    b.refill(&mut g, &cells).unwrap();
    cpu.refill(&mut r, &cells).unwrap();
    compare_reports("refill of 1,189 cells", &report(b, &g), &report(&cpu, &r), ONE_STEP);
}

fn large_grid_split<B: Lbm>(b: &B) {
    // 128^3 D3Q19 f32 is 159 MB per population buffer: past lavapipe's
    // 128 MiB storage binding limit, so the GPU must split it.
    let d = Dims::new(128, 128, 128);
    let mut s = Setup::new(GridSpec::new(
        d,
        0.9,
        Boundaries::periodic().with(Face::YMin, FaceBc::WALL).with(Face::YMax, FaceBc::WALL),
    ));
    s.obstacles = vec![sphere([64.0, 64.0, 64.0], 10.0, [0.0; 3])];
    let (got, want) = run_both(b, &s, 2, StepParams::from_spec(&s.spec));
    compare_nan_equal("128^3 populations", &got.f, &want.f, run_tol(2));
    compare_nan_equal("128^3 u", &got.u, &want.u, run_tol(2));
    compare_diag("128^3", &got.diag, &want.diag, &want, run_tol(2));
}

fn rejects_bad_input<B: Lbm>(b: &B) {
    let s = Setup::new(spec(Boundaries::periodic()));
    let mut g = b.create_grid(&s.spec, &s.geometry(0.0)).unwrap();
    assert!(matches!(b.upload_populations(&mut g, &[0.0; 5]), Err(LbmError::LengthMismatch { .. })));
    assert!(matches!(b.set_force_field(&mut g, Some(&[0.0; 5])), Err(LbmError::LengthMismatch { .. })));
    let other = Geometry::from_faces(&GridSpec::new(Dims::new(4, 4, 4), 0.8, Boundaries::periodic()));
    assert!(b.set_geometry(&mut g, &other).is_err());
    let bad_tau = GridSpec::new(ODD, 0.5, Boundaries::periodic());
    assert!(b.create_grid(&bad_tau, &Geometry::from_faces(&bad_tau)).is_err());
}

/// Instantiates every test above for one backend expression of type
/// `Option<&impl Lbm>` (`None`: skip, after printing why).
macro_rules! conformance_suite {
    ($backend:expr) => {
        conformance_suite!(@tests $backend;
            rest_state_and_round_trip, step_periodic, step_walls, step_moving_lid, step_mixed_walls,
            step_inlet_outflow, step_pressure_outlet, step_sphere, step_moving_obstacles,
            step_interpolated_sphere, step_interpolated_moving, step_interpolated_periodic_plate,
            step_parabolic_inlets, step_spinning_bodies, turning_body_run, refill_of_a_whole_face,
            step_uniform_force, step_force_field, step_force_differs_from_spec, step_trt_quarter,
            step_trt_three_sixteenths, step_regularized, pure_streaming,
            macroscopic_with_forces, diagnostics_match, diagnostics_non_finite, diagnostics_min_population_cell,
            obstacle_forces_match, interpolated_obstacle_forces_match,
            refill_uncovered_cells, refill_leaves_out_pending_neighbours, periodic_box_100_steps, periodic_box_100_steps_other_models,
            channel_sphere_200_steps, channel_interpolated_sphere_200_steps, moving_sphere_run,
            moving_interpolated_sphere_run,
            large_grid_split, rejects_bad_input, steps_with_changing_parameters,
        );
    };
    (@tests $backend:expr; $($name:ident),* $(,)?) => {
        $(
            #[test]
            fn $name() {
                if let Some(b) = $backend {
                    super::$name(b);
                }
            }
        )*
    };
}

mod cpu {
    conformance_suite!(Some(&lbm::core::cpu::CpuBackend::<lbm::core::lattice::D3Q19, f32>::new()));
}

/// The CPU backend with its hand-specialised kernels off.
mod cpu_generic {
    conformance_suite!(Some(&lbm::core::cpu::CpuBackend::<lbm::core::lattice::D3Q19, f32>::new().generic_kernels()));
}

#[cfg(feature = "gpu")]
mod gpu {
    conformance_suite!(crate::common::gpu::plain());
}

#[cfg(feature = "gpu")]
mod gpu_split {
    conformance_suite!(crate::common::gpu::split());
}

/// The oracle is independent of the CPU backend: a CPU kernel that departs
/// from it fails the suite. Each case wraps the CPU backend with one
/// deliberate defect in its step, too small for anything but a comparison
/// to notice (it stays stable and conserves mass), and expects the
/// conformance test to fail. Compared with itself, as the suite once did,
/// the defect would have appeared on both sides.
mod oracle_catches {
    use lbm::core::backend::{CellBox, GridState};
    use lbm::core::cpu::CpuGrid;
    use lbm::core::prelude::*;

    /// The CPU backend with a defect in `stream_collide`.
    struct Perturbed {
        inner: CpuBackend<D3Q19, f32>,
        defect: Defect,
    }

    #[derive(Clone, Copy)]
    enum Defect {
        /// The relaxation rate off by this relative amount.
        Omega(f32),
        /// One population of one cell off by this relative amount after each step.
        OneCell(f32),
    }

    impl Backend for Perturbed {
        type Real = f32;
        type Lattice = D3Q19;
        type Grid = CpuGrid<f32>;
        fn name(&self) -> String {
            format!("{} with a defect", self.inner.name())
        }
        fn create_grid(&self, spec: &GridSpec, geom: &Geometry) -> Result<Self::Grid> {
            self.inner.create_grid(spec, geom)
        }
        fn set_geometry(&self, grid: &mut Self::Grid, geom: &Geometry) -> Result<()> {
            self.inner.set_geometry(grid, geom)
        }
        fn upload_populations(&self, grid: &mut Self::Grid, f: &[f32]) -> Result<()> {
            self.inner.upload_populations(grid, f)
        }
        fn download_populations(&self, grid: &Self::Grid) -> Result<Vec<f32>> {
            self.inner.download_populations(grid)
        }
        fn set_force_field(&self, grid: &mut Self::Grid, force: Option<&[f32]>) -> Result<()> {
            self.inner.set_force_field(grid, force)
        }
        fn save_state(&self, grid: &Self::Grid) -> Result<GridState<f32>> {
            self.inner.save_state(grid)
        }
        fn load_state(&self, grid: &mut Self::Grid, state: &GridState<f32>) -> Result<()> {
            self.inner.load_state(grid, state)
        }
        fn download_force_field(&self, grid: &Self::Grid) -> Result<Option<Vec<f32>>> {
            self.inner.download_force_field(grid)
        }
        fn stream_collide(&self, grid: &mut Self::Grid, p: &StepParams<f32>) -> Result<()> {
            match self.defect {
                Defect::Omega(e) => self.inner.stream_collide(grid, &StepParams { omega: p.omega * (1.0 + e), ..*p }),
                Defect::OneCell(e) => {
                    self.inner.stream_collide(grid, p)?;
                    // The saved state is the backend's storage, f - w: scale f there.
                    let mut s = self.inner.save_state(grid)?;
                    let n = grid.dims().cells();
                    let v = &mut s.buffers[s.current][7 * n + n / 2];
                    *v += e * (*v + D3Q19::W[7] as f32);
                    self.inner.load_state(grid, &s)
                }
            }
        }
        fn macroscopic(&self, grid: &Self::Grid) -> Result<MacroFields<f32>> {
            self.inner.macroscopic(grid)
        }
        fn diagnostics(&self, grid: &Self::Grid) -> Result<Diagnostics> {
            self.inner.diagnostics(grid)
        }
        fn obstacle_forces(&self, grid: &Self::Grid, n: usize) -> Result<Vec<[f64; 3]>> {
            self.inner.obstacle_forces(grid, n)
        }
        fn obstacle_forces_excluding(&self, grid: &Self::Grid, n: usize, exclude: &[CellBox]) -> Result<Vec<[f64; 3]>> {
            self.inner.obstacle_forces_excluding(grid, n, exclude)
        }
        fn refill(&self, grid: &mut Self::Grid, cells: &[(u32, [f64; 3])]) -> Result<()> {
            self.inner.refill(grid, cells)
        }
    }

    /// Whether `test` fails (panics) on the CPU backend with `defect`.
    fn fails(test: fn(&Perturbed), defect: Defect) -> bool {
        let b = Perturbed { inner: CpuBackend::new(), defect };
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| test(&b))).is_err()
    }

    #[test]
    fn the_unperturbed_wrapper_passes() {
        // The wrapper itself changes nothing: with zero defects the tests pass,
        // so the failures below come from the defects.
        assert!(!fails(super::step_periodic, Defect::Omega(0.0)));
        assert!(!fails(super::periodic_box_100_steps, Defect::OneCell(0.0)));
    }

    #[test]
    fn a_relaxation_rate_off_by_one_percent_fails() {
        // omega (1 + 1e-2) moves a population by 1e-2 omega |f - f^eq|: about
        // 4e-5 on the rest population of the random state (|f - f^eq| ~ 0.01 w),
        // 40 times the one-step bound of 1e-6. (The 100-step run alone would
        // not catch it: the relaxing flow keeps the difference near 2e-5,
        // under its looser bound of 1e-4; the one-step tests are the sharp ones.)
        assert!(fails(super::step_periodic, Defect::Omega(1e-2)), "omega off by 1 % must fail the one-step test");
    }

    #[test]
    fn one_population_off_by_1e_4_fails() {
        // 1e-4 of an edge population (w = 1/36) is 3e-6, three times the bound.
        assert!(fails(super::step_periodic, Defect::OneCell(1e-4)), "a 1e-4 error in one population must fail");
    }
}
