//! The circular Couette table of docs/accuracy.md: the steady azimuthal
//! velocity between a spinning inner cylinder and a fixed outer tube,
//! against the analytic profile, at 8, 16 and 32 cells across the gap, with
//! interpolated and staircase walls.
//!
//! `cargo run --release -p lbm-studies --example couette [gaps...]`
//! (default 8 16 32)

use lbm_core::geometry::Walls;

fn main() -> lbm_core::error::Result<()> {
    let mut gaps: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("a gap in cells")).collect();
    if gaps.is_empty() {
        gaps = vec![8, 16, 32];
    }
    println!("| walls | gap | cells | steps | max error / U | L2 error | max radial / U | mass change | seconds |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, walls) in [("interpolated", Walls::Interpolated), ("staircase", Walls::Staircase)] {
        let mut prev: Option<f64> = None;
        for &gap in &gaps {
            let r = lbm_studies::couette::run(gap, walls)?;
            let order = prev.map_or(String::new(), |p| format!(" (order {:.2})", (p / r.l2_error).log2()));
            prev = Some(r.l2_error);
            println!(
                "| {name} | {gap} | {} | {} | {:.2e} | {:.2e}{order} | {:.1e} | {:.1e} | {:.1} |",
                r.cells, r.steps, r.max_error, r.l2_error, r.max_radial, r.mass_change, r.seconds
            );
        }
    }
    Ok(())
}
