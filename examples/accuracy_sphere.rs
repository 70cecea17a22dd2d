//! Error against run time for flow past a sphere (issue: refinement,
//! "Measure"): velocity error near the sphere against a uniform fine run,
//! and wall time, for uniform coarse, coarse + patch (both interpolation
//! modes) and uniform fine. Writes `docs/accuracy.md` and `docs/accuracy.csv`.
//!
//! `cargo run --release --example accuracy_sphere [-- --steps N]`

use lbm::core::prelude::*;
use lbm::core::refine::{FieldSampler, InterpMode, PatchSchedule, PatchSpec, Refined};
use std::fmt::Write as _;
use std::time::Instant;

const N: [usize; 3] = [48, 24, 24];
const U_IN: f64 = 0.05;
const TAU_C: f64 = 0.56;
const CENTER: [f64; 3] = [12.0, 11.7, 11.6];
const RADIUS: f64 = 3.0;

fn boundaries() -> Boundaries {
    Boundaries::closed()
        .with(Face::XMin, FaceBc::Inlet { velocity: [U_IN, 0.0, 0.0] })
        .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 })
}

fn sphere() -> Obstacle {
    Obstacle::fixed(Shape::Sphere { center: CENTER, radius: RADIUS })
}

/// A grid covering the domain at `n` times the coarse resolution, its first
/// node half a fine cell inside the half-way walls so both put them at -1/2.
fn uniform_spec(n: usize) -> GridSpec {
    let nf = n as f64;
    let off = -0.5 + 0.5 / nf;
    GridSpec {
        dims: Dims::new(N[0] * n, N[1] * n, N[2] * n),
        origin: [off; 3],
        spacing: 1.0 / nf,
        tau: n as f64 * (TAU_C - 0.5) + 0.5,
        force: [0.0; 3],
        boundaries: boundaries(),
        collision: Collision::Bgk,
    }
}

fn sim(spec: GridSpec) -> Simulation<CpuBackend<D3Q19, f32>> {
    let mut s = Simulation::new(CpuBackend::new(), spec, vec![sphere()], RunParams::default()).expect("valid set-up");
    s.set_equilibrium(|_| (1.0, [U_IN, 0.0, 0.0])).unwrap();
    s
}

/// Points around the sphere where the error is measured: a lattice of
/// spacing 1/2 in the box [c - 2r, c + 4r] x [c - 2r, c + 2r]^2, outside r + 1/2.
fn probes() -> Vec<[f64; 3]> {
    let mut v = Vec::new();
    let steps = |lo: f64, hi: f64| (0..).map(move |k| lo + 0.5 * k as f64).take_while(move |x| *x <= hi);
    for x in steps(CENTER[0] - 2.0 * RADIUS, CENTER[0] + 4.0 * RADIUS) {
        for y in steps(CENTER[1] - 2.0 * RADIUS, CENTER[1] + 2.0 * RADIUS) {
            for z in steps(CENTER[2] - 2.0 * RADIUS, CENTER[2] + 2.0 * RADIUS) {
                let d2 = (x - CENTER[0]).powi(2) + (y - CENTER[1]).powi(2) + (z - CENTER[2]).powi(2);
                if d2 > (RADIUS + 0.5).powi(2) {
                    v.push([x, y, z]);
                }
            }
        }
    }
    v
}

struct Row {
    name: &'static str,
    cells: usize,
    updates_per_coarse_step: usize,
    bytes: u128,
    seconds: f64,
    error: f64,
    drag: f64,
}

fn error(s: &FieldSampler, reference: &[[f64; 3]], pts: &[[f64; 3]]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (p, r) in pts.iter().zip(reference) {
        let u = s.sample(*p).1;
        num += (0..3).map(|a| (u[a] - r[a]).powi(2)).sum::<f64>();
        den += (0..3).map(|a| r[a] * r[a]).sum::<f64>();
    }
    (num / den).sqrt()
}

fn main() {
    let steps: u64 =
        std::env::args().skip_while(|a| a != "--steps").nth(1).map_or(1500, |v| v.parse().expect("--steps N"));
    let pts = probes();
    let area = std::f64::consts::PI * RADIUS * RADIUS;
    let cd = |fx: f64, spacing: f64| 2.0 * fx * spacing * spacing / (U_IN * U_IN * area);
    println!(
        "flow past a sphere: coarse {N:?}, r = {RADIUS}, u_in = {U_IN}, tau_c = {TAU_C}, {steps} coarse steps, {} probe points",
        pts.len()
    );

    // Reference: uniform grid at twice the resolution, twice the steps.
    let t = Instant::now();
    let mut fine = sim(uniform_spec(2));
    fine.run(2 * steps).unwrap();
    let fine_secs = t.elapsed().as_secs_f64();
    let fs = FieldSampler::new(vec![(fine.spec().clone(), fine.fields().unwrap())]);
    let reference: Vec<[f64; 3]> = pts.iter().map(|p| fs.sample(*p).1).collect();
    let mut rows = vec![Row {
        name: "uniform fine (n = 2), reference",
        cells: fine.spec().dims.cells(),
        updates_per_coarse_step: 2 * fine.spec().dims.cells(),
        bytes: fine.spec().bytes(19, 4),
        seconds: fine_secs,
        error: 0.0,
        drag: cd(fine.obstacle_forces().unwrap()[0][0], 0.5),
    }];

    let t = Instant::now();
    let mut coarse = sim(uniform_spec(1));
    coarse.run(steps).unwrap();
    let secs = t.elapsed().as_secs_f64();
    let cs = FieldSampler::new(vec![(coarse.spec().clone(), coarse.fields().unwrap())]);
    rows.push(Row {
        name: "uniform coarse",
        cells: coarse.spec().dims.cells(),
        updates_per_coarse_step: coarse.spec().dims.cells(),
        bytes: coarse.spec().bytes(19, 4),
        seconds: secs,
        error: error(&cs, &reference, &pts),
        drag: cd(coarse.obstacle_forces().unwrap()[0][0], 1.0),
    });

    for (name, mode) in [
        ("coarse + patch (paper: populations)", InterpMode::Populations),
        ("coarse + patch (moments)", InterpMode::Moments),
    ] {
        let t = Instant::now();
        let mut r = Refined::new(sim(uniform_spec(1)));
        let p = PatchSpec::new([6.0, 5.5, 5.5], Dims::new(41, 27, 27), 2).with_mode(mode);
        let id = r.add_patch(p, None, PatchSchedule::ALWAYS).unwrap();
        r.run(steps).unwrap();
        let secs = t.elapsed().as_secs_f64();
        let sampler = r.sampler().unwrap();
        let patch_cells = p.dims.cells();
        let fine_force = {
            let b = r.backend();
            b.obstacle_forces(r.patch_grid(id).unwrap(), 1).unwrap()[0][0]
        };
        rows.push(Row {
            name,
            cells: r.coarse().spec().dims.cells() + patch_cells,
            updates_per_coarse_step: r.coarse().spec().dims.cells() + 2 * patch_cells,
            bytes: r.grid_bytes().iter().map(|g| g.1).sum(),
            seconds: secs,
            error: error(&sampler, &reference, &pts),
            drag: cd(fine_force, 0.5),
        });
    }

    let mut md = String::new();
    let mut csv = String::from(
        "configuration,cells,cell_updates_per_coarse_step,bytes,wall_seconds,velocity_error_rel_l2,drag_coefficient\n",
    );
    writeln!(md, "| configuration | cells | cell updates / coarse step | bytes | wall s | velocity error (rel. L2 vs reference) | C_d |").unwrap();
    writeln!(md, "|---|---|---|---|---|---|---|").unwrap();
    for r in &rows {
        writeln!(
            md,
            "| {} | {} | {} | {} | {:.2} | {:.2e} | {:.3} |",
            r.name, r.cells, r.updates_per_coarse_step, r.bytes, r.seconds, r.error, r.drag
        )
        .unwrap();
        writeln!(
            csv,
            "{},{},{},{},{:.4},{:.6e},{:.5}",
            r.name, r.cells, r.updates_per_coarse_step, r.bytes, r.seconds, r.error, r.drag
        )
        .unwrap();
    }
    print!("{md}");
    let threads = rayon::current_num_threads();
    let doc = format!(
        "# Accuracy against run time\n\n\
Produced by `cargo run --release --example accuracy_sphere` (this file and\n\
`docs/accuracy.csv` are written by it; numbers below are from its last run).\n\n\
## Flow past a sphere, error near the sphere against a uniform fine run\n\n\
Channel {nx}x{ny}x{nz} coarse cells, velocity inlet u = {U_IN} at x_min, fixed-density\n\
outlet at x_max, half-way bounce-back walls elsewhere; sphere r = {RADIUS} at\n\
{CENTER:?}; tau_c = {TAU_C} (nu = {nu:.4}, Re = u 2r / nu = {re:.1}); {steps} coarse steps\n\
(the fine grids take 2 steps per coarse step), D3Q19 BGK, f32, CPU backend\n\
({threads} rayon threads). The reference is a uniform grid at twice the\n\
resolution; the error is the relative L2 norm of the velocity difference\n\
over {np} probe points on a lattice of spacing 1/2 in the box\n\
[c - 2r, c + 4r] x [c - 2r, c + 2r]^2 around the sphere, outside r + 1/2, each\n\
configuration sampled through its finest grid there (trilinear). The patch\n\
covers [6, 26] x [5.5, 18.5]^2 with n = 2. C_d = 2 F_x / (u^2 pi r^2) from\n\
momentum exchange on the finest grid holding the sphere.\n\n{md}\n\
Wall times are single measurements on a shared 2-core machine, not\n\
benchmarks (see `docs/performance.md` and `cargo bench --bench refinement`).\n",
        nx = N[0],
        ny = N[1],
        nz = N[2],
        nu = (TAU_C - 0.5) / 3.0,
        re = U_IN * 2.0 * RADIUS * 3.0 / (TAU_C - 0.5),
        np = pts.len(),
    );
    std::fs::write("docs/accuracy.md", doc).expect("write docs/accuracy.md");
    std::fs::write("docs/accuracy.csv", csv).expect("write docs/accuracy.csv");
    println!("wrote docs/accuracy.md and docs/accuracy.csv");
}
