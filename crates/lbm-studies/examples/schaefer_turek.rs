//! Schaefer and Turek's 2D-1 benchmark (Re 20, a cylinder in a channel with
//! the parabolic inflow) on uniform grids: drag and lift coefficients
//! against the reference values, per resolution and wall rule.
//!
//! `cargo run --release -p lbm-studies --example schaefer_turek [diameters...]`
//! (default 10 20)

use lbm_core::geometry::Walls;
use lbm_studies::schaefer_turek::{CD_REF, CL_REF, run};

fn main() -> lbm_core::error::Result<()> {
    let mut ds: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("a diameter in cells")).collect();
    if ds.is_empty() {
        ds = vec![10, 20];
    }
    println!("| walls | D | cells | tau | steps | C_d | C_d error | C_l | C_l error | seconds |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (name, walls) in [("interpolated", Walls::Interpolated), ("staircase", Walls::Staircase)] {
        for &d in &ds {
            let r = run(d, walls)?;
            println!(
                "| {name} | {d} | {} | {:.3} | {} | {:.4} | {:+.2} % | {:.4} | {:+.0} % | {:.0} |",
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
