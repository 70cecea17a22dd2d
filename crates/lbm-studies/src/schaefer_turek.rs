//! Schaefer and Turek's 2D-1 benchmark (1996): steady flow at Re = 20 past
//! a circular cylinder in a channel, with the parabolic inflow, on a D3Q19
//! slab one cell thick and periodic across (there are no 2-D scenes). The
//! channel is `4.1 D` high and `22 D` long, the cylinder's centre `2 D` from
//! the inlet and `2 D` above the lower wall (so slightly off the channel's
//! middle: the lift is small but not zero). Reference values: drag
//! coefficient 5.5795, lift coefficient 0.0106 (the benchmark's bounds are
//! 5.57-5.59 and 0.0104-0.0110).
//!
//! [`run_layout`] runs it on one uniform grid or on a coarse grid with a
//! two-way patch around the cylinder and its near wake ([`Layout`]). With a
//! patch the slab is two coarse cells thick (a patch needs a 3-D parent) and
//! the patch spans it whole, periodic like the coarse grid; the flow stays
//! independent of z, so this is the same problem as the one-cell slab.

use std::time::Instant;

use lbm_core::geometry::Walls;
use lbm_core::grid::InletProfile;
use lbm_core::prelude::*;
use lbm_core::refine::{PatchSchedule, PatchSpec, Refined};

/// The benchmark's drag coefficient.
pub const CD_REF: f64 = 5.5795;
/// The benchmark's lift coefficient.
pub const CL_REF: f64 = 0.0106;
/// The default mean inflow velocity, lattice units (the parabola's peak is
/// 1.5 times it: Mach 0.13).
pub const U_MEAN: f64 = 0.05;

/// Where the run puts its cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// One uniform grid, `d` cells across the cylinder.
    Uniform,
    /// The coarse grid (`d` cells across) and one two-way patch of this
    /// ratio over `[2 D - D, 2 D + 2.5 D]` in x and the cylinder's centre
    /// `+- D` in y (moments interpolated, the project's default coupling).
    Patch(usize),
}

impl Layout {
    /// Cells across the cylinder on the finest grid, for coarse `d`.
    pub fn finest_diameter(self, d: usize) -> usize {
        match self {
            Layout::Uniform => d,
            Layout::Patch(n) => n * d,
        }
    }

    /// A short name for tables.
    pub fn name(self) -> String {
        match self {
            Layout::Uniform => "uniform".into(),
            Layout::Patch(n) => format!("coarse + patch (n = {n})"),
        }
    }
}

/// A measured run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BenchmarkRun {
    /// Cells across the cylinder's diameter on the coarse (or only) grid.
    pub diameter: usize,
    /// The grid layout.
    pub layout: Layout,
    /// Cells, all grids.
    pub cells: usize,
    /// Relaxation time of the coarse (or only) grid.
    pub tau: f64,
    /// Mean inflow velocity, lattice units.
    pub u_mean: f64,
    /// Coarse steps run.
    pub steps: u64,
    /// Drag coefficient `2 F_x / (U_mean^2 D)` per unit depth.
    pub cd: f64,
    /// Lift coefficient `2 F_y / (U_mean^2 D)` per unit depth.
    pub cl: f64,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// The benchmark with `d` cells across the cylinder on one uniform grid,
/// walls `walls` and mean inflow `u_mean`: [`run_layout`] with
/// [`Layout::Uniform`].
pub fn run(d: usize, walls: Walls, u_mean: f64) -> Result<BenchmarkRun> {
    run_layout(d, walls, u_mean, Layout::Uniform)
}

/// The benchmark with `d` cells across the cylinder on the coarse (or only)
/// grid, walls `walls` and mean inflow `u_mean` (lattice units; the
/// viscosity follows from Re = 20 on the coarse grid, and a patch keeps it
/// under acoustic scaling), run until the drag changes by less than `1e-6`
/// of itself over `100 d` coarse steps (one physical time for every
/// resolution: 1000 steps at `d = 10`; at most `60 L / U` steps).
pub fn run_layout(d: usize, walls: Walls, u_mean: f64, layout: Layout) -> Result<BenchmarkRun> {
    let dd = d as f64;
    let (nx, ny) = ((22.0 * dd).round() as usize, (4.1 * dd).round() as usize);
    let nz = if layout == Layout::Uniform { 1 } else { 2 };
    // Walls half a cell out: the channel is y in [-1/2, ny - 1/2], the
    // inlet nodes at x = 0.
    let h = ny as f64;
    let nu = u_mean * dd / 20.0;
    let tau = GridSpec::tau_from_viscosity(nu);
    let faces = Boundaries::periodic().with(Face::YMin, FaceBc::WALL).with(Face::YMax, FaceBc::WALL);
    let dims = Dims::new(nx, ny, nz);
    let profile = InletProfile::parabolic(&faces.faces, Face::XMin, dims);
    let boundaries = faces
        .with(Face::XMin, FaceBc::Inlet { velocity: [1.5 * u_mean, 0.0, 0.0], profile })
        .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 });
    let spec = GridSpec::new(dims, tau, boundaries);
    let (cx, cy) = (2.0 * dd, -0.5 + 2.0 * dd);
    let depth = nz as f64;
    let cylinder = Obstacle::fixed(Shape::Cylinder { a: [cx, cy, -0.5], b: [cx, cy, depth - 0.5], radius: 0.5 * dd })
        .with_walls(walls);
    let mut s = Simulation::new(CpuBackend::<D3Q19, f64>::new(), spec, vec![cylinder], RunParams::default())?;
    // Start from the inflow profile everywhere (outside the cylinder).
    s.set_equilibrium(|p| {
        let y = p[1] as f64 + 0.5;
        (1.0, [6.0 * u_mean * y * (h - y) / (h * h), 0.0, 0.0])
    })?;
    let mut r = Refined::new(s);
    let mut cells = nx * ny * nz;
    if let Layout::Patch(n) = layout {
        // Coarse nodes: the patch's interface lies on them.
        let (x0, x1) = ((cx - dd).floor(), (cx + 2.5 * dd).ceil());
        let (y0, y1) = ((cy - dd).floor(), (cy + dd).ceil());
        let fine = |lo: f64, hi: f64| ((hi - lo) as usize) * n + 1;
        let pdims = Dims::new(fine(x0, x1), fine(y0, y1), n * nz);
        cells += pdims.cells();
        r.add_patch(PatchSpec::new([x0, y0, 0.0], pdims, n), None, PatchSchedule::ALWAYS)?;
    }
    let clock = Instant::now();
    let scale = 2.0 / (u_mean * u_mean * dd * depth);
    let max_steps = (60.0 * nx as f64 / u_mean) as u64;
    let mut last = f64::NAN;
    let mut force = [0.0; 3];
    let every = 100 * d as u64;
    while r.time() < max_steps {
        r.run(every)?;
        force = r.obstacle_forces()?[0];
        let cd = force[0] * scale;
        if (cd - last).abs() < 1e-6 * cd.abs() {
            break;
        }
        last = cd;
    }
    Ok(BenchmarkRun {
        diameter: d,
        layout,
        cells,
        tau,
        u_mean,
        steps: r.time(),
        cd: force[0] * scale,
        cl: force[1] * scale,
        seconds: clock.elapsed().as_secs_f64(),
    })
}
