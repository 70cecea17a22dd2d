//! Schaefer and Turek's 2D-1 benchmark (Re 20, a cylinder in a channel with
//! the parabolic inflow) on uniform grids: drag and lift coefficients
//! against the reference values, per resolution and wall rule.
//!
//! `cargo run --release -p lbm-studies --example schaefer_turek [D[:U]...]`
//! (default `10 20`: D cells across the cylinder, mean inflow U lattice
//! units, default 0.05)

use lbm_core::geometry::Walls;
use lbm_studies::schaefer_turek::{CD_REF, CL_REF, U_MEAN, run};

fn main() -> lbm_core::error::Result<()> {
    let parse = |a: String| -> (usize, f64) {
        let mut it = a.split(':');
        let d = it.next().and_then(|d| d.parse().ok()).expect("D[:U], D in cells");
        (d, it.next().map_or(U_MEAN, |u| u.parse().expect("D[:U], U in lattice units")))
    };
    let mut ds: Vec<(usize, f64)> = std::env::args().skip(1).map(parse).collect();
    if ds.is_empty() {
        ds = vec![(10, U_MEAN), (20, U_MEAN)];
    }
    println!("| walls | D | U | cells | tau | steps | C_d | C_d error | C_l | C_l error | seconds |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for (name, walls) in [("interpolated", Walls::Interpolated), ("staircase", Walls::Staircase)] {
        for &(d, u) in &ds {
            let r = run(d, walls, u)?;
            println!(
                "| {name} | {d} | {u} | {} | {:.3} | {} | {:.4} | {:+.2} % | {:.4} | {:+.0} % | {:.0} |",
                r.cells,
                r.tau,
                r.steps,
                r.cd,
                100.0 * (r.cd / CD_REF - 1.0),
                r.cl,
                100.0 * (r.cl / CL_REF - 1.0),
                r.seconds
            );
        }
    }
    Ok(())
}
