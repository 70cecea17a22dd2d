//! Schaefer and Turek's 2D-1 benchmark (Re 20, a cylinder in a channel with
//! the parabolic inflow): drag and lift coefficients against the reference
//! values, per resolution, wall rule and grid layout.
//!
//! `cargo run --release -p lbm-studies --example schaefer_turek [D[:U[:n]]...]`
//! (default `10 20`: D cells across the cylinder on the coarse grid, mean
//! inflow U lattice units (default 0.05), and with `n` a two-way patch of
//! ratio n around the cylinder; without it one uniform grid). Set
//! `ST_WALLS=interpolated` or `staircase` to run one wall rule only.

use lbm_core::geometry::Walls;
use lbm_studies::schaefer_turek::{CD_REF, CL_REF, Layout, U_MEAN, run_layout};

fn main() -> lbm_core::error::Result<()> {
    let parse = |a: String| -> (usize, f64, Layout) {
        let mut it = a.split(':');
        let d = it.next().and_then(|d| d.parse().ok()).expect("D[:U[:n]], D in cells");
        let u = it.next().map_or(U_MEAN, |u| u.parse().expect("D[:U[:n]], U in lattice units"));
        let layout = it.next().map_or(Layout::Uniform, |n| Layout::Patch(n.parse().expect("D[:U[:n]], n a ratio")));
        (d, u, layout)
    };
    let mut ds: Vec<(usize, f64, Layout)> = std::env::args().skip(1).map(parse).collect();
    if ds.is_empty() {
        ds = vec![(10, U_MEAN, Layout::Uniform), (20, U_MEAN, Layout::Uniform)];
    }
    let only = std::env::var("ST_WALLS").ok();
    println!("| walls | layout | D (finest) | U | cells | tau | steps | C_d | C_d error | C_l | C_l error | seconds |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (name, walls) in [("interpolated", Walls::Interpolated), ("staircase", Walls::Staircase)] {
        if only.as_deref().is_some_and(|o| o != name) {
            continue;
        }
        for &(d, u, layout) in &ds {
            let r = run_layout(d, walls, u, layout)?;
            println!(
                "| {name} | {} | {d} ({}) | {u} | {} | {:.3} | {} | {:.4} | {:+.2} % | {:.4} | {:+.0} % | {:.0} |",
                layout.name(),
                layout.finest_diameter(d),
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
