//! The reference cases of `lbm accuracy`: their set-ups in coarse lattice
//! units (the analytic ones built on [`crate::cases`]), their description
//! for the document, and the error measures. One run of a set-up is
//! `runner::run`.
//!
//! Every case is D3Q19, BGK unless `--collision` says otherwise
//! ([`Setup::with_collision`]). A resolution `res` is the number of coarse cells
//! across the case's reference length (the wavelength, the channel width,
//! the sphere diameter). The fine grids (uniform fine, patch) have ratio
//! [`RATIO`] and follow the paper's acoustic scaling (`tau_f = n (tau_c -
//! 1/2) + 1/2`, eq. 3; `n` fine steps per coarse step; force `F/n`), so
//! lattice velocities are the same on every grid and the runs cover the same
//! physical time.

use std::f64::consts::PI;

use lbm_core::prelude::*;
use lbm_core::refine::{Coupling, FieldSampler, InterpMode, PatchSpec, tau_fine};

use crate::cases::{Poiseuille, ShearWave, TaylorGreen};

/// Refinement ratio of the uniform fine grid and of the patches.
pub const RATIO: usize = 2;

/// Shear wave: tau (nu = 1/15). Away from tau = 1/2 + sqrt(1/12), where
/// BGK's leading dispersion error of a shear mode cancels.
const SW_TAU: f64 = 0.7;
/// Shear wave amplitude (lattice units; a shear wave has no convective term).
const SW_U0: f64 = 0.01;
/// Shear wave extent in y and z, coarse cells (the wave depends on x only).
const SW_THICK: usize = 4;

/// Taylor-Green: tau (nu = 1/10).
const TG_TAU: f64 = 0.8;
/// Taylor-Green: `u0 N` held fixed (diffusive scaling: Mach ~ 1/N, Re = u0 N / nu = 6.4).
const TG_U0_N: f64 = 0.64;
/// Taylor-Green extent in z, coarse cells.
const TG_THICK: usize = 4;

/// Channel: tau (nu = 1/10).
const CH_TAU: f64 = 0.8;
/// Channel: centreline velocity of the parabola.
const CH_UMAX: f64 = 0.02;
/// Channel: length (periodic x) and depth (periodic z), coarse cells. The
/// depth is 4, not the 2 it was: the moment modes' 3-node stencils wrap onto
/// the same node on a periodic axis of 2 nodes, and there lbm-core's moment
/// interpolation gives the paper's trilinear numbers (one-way) and a two-way
/// patch settles with the whole channel about 10 % below the parabola at
/// every h (8, 16, 32); from 3 cells on neither happens. The flow does not
/// vary along z, so the depth changes nothing else.
const CH_LEN: usize = 8;
const CH_DEPTH: usize = 4;
/// Channel: coarse steps = CH_DIFFUSIVE_TIMES h^2 / nu. The run starts from
/// the analytic parabola, so what it must shed is the difference between that
/// and the discrete steady state (the error being measured) and the start-up
/// of the non-equilibrium part; the slowest mode decays as exp(-pi^2 nu t / h^2),
/// to 0.7 % of its start after 0.5 h^2/nu.
const CH_DIFFUSIVE_TIMES: f64 = 0.5;

/// Sphere: inlet velocity.
pub const SP_U: f64 = 0.05;
/// Sphere: Reynolds number `U D / nu` held fixed (acoustic scaling: tau_c = 1/2 + 3 U D / Re).
pub const SP_RE: f64 = 15.0;
/// Sphere: coarse steps per coarse cell of diameter (1.5 channel lengths at U).
pub const SP_STEPS_PER_D: u64 = 250;
/// Sphere: the same with `--quick`.
pub const SP_STEPS_PER_D_QUICK: u64 = 50;
/// Sphere: channel length, width and height in diameters; the sphere sits at
/// (2, 2, 2) diameters, on the channel's axis.
pub const SP_BOX: [usize; 3] = [8, 4, 4];
const SP_CENTRE: f64 = 2.0;

/// A reference case.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, clap::ValueEnum)]
pub enum Case {
    /// Decaying shear wave u_y = u0 sin(k x), periodic box.
    ShearWave,
    /// Extruded Taylor-Green vortex, periodic box.
    TaylorGreen,
    /// Force-driven channel between half-way bounce-back walls (Poiseuille).
    Channel,
    /// Flow past a sphere in a walled channel (inlet, fixed-density outlet).
    Sphere,
}

impl Case {
    /// Every case, in the order they run and are reported.
    pub const ALL: [Case; 4] = [Case::ShearWave, Case::TaylorGreen, Case::Channel, Case::Sphere];
    /// Name in text.
    pub fn name(self) -> &'static str {
        match self {
            Case::ShearWave => "shear wave",
            Case::TaylorGreen => "Taylor-Green vortex",
            Case::Channel => "force-driven channel",
            Case::Sphere => "flow past a sphere",
        }
    }
    /// Name in the CSV and on the command line.
    pub fn key(self) -> &'static str {
        match self {
            Case::ShearWave => "shear-wave",
            Case::TaylorGreen => "taylor-green",
            Case::Channel => "channel",
            Case::Sphere => "sphere",
        }
    }
    /// What `res` counts.
    pub fn res_name(self) -> &'static str {
        match self {
            Case::ShearWave | Case::TaylorGreen => "N (cells per wavelength)",
            Case::Channel => "h (cells across the channel)",
            Case::Sphere => "D (cells per sphere diameter)",
        }
    }
    /// Why `res` is not a resolution this case can run at, if it is not:
    /// the periodic cases place their patches at N/4 and N/8, so N is a
    /// multiple of 8; the channel needs 4 cells across for its patches'
    /// stencils, and the sphere 2 cells per diameter.
    pub fn check_res(self, res: usize) -> std::result::Result<(), String> {
        let (min, multiple) = match self {
            Case::ShearWave | Case::TaylorGreen => (8, 8),
            Case::Channel => (4, 1),
            Case::Sphere => (2, 1),
        };
        if res < min || !res.is_multiple_of(multiple) {
            let what = if multiple > 1 { format!("a multiple of {multiple}") } else { format!("at least {min}") };
            return Err(format!("{} = {res} for the {}: must be {what}", self.res_symbol(), self.name()));
        }
        Ok(())
    }
    /// Short symbol of `res`.
    pub fn res_symbol(self) -> &'static str {
        match self {
            Case::ShearWave | Case::TaylorGreen => "N",
            Case::Channel => "h",
            Case::Sphere => "D",
        }
    }
}

/// Which grids a run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Layout {
    /// The coarse grid alone.
    Coarse,
    /// One grid at `RATIO` times the coarse resolution over the whole domain.
    Fine,
    /// The coarse grid and a one-way patch, interpolating raw populations (the paper).
    PatchPopulations,
    /// The coarse grid and a one-way patch, interpolating moments (rho, u, f_neq).
    PatchMoments,
    /// The coarse grid and a two-way patch (moments; the fine solution
    /// restricted back onto the coarse nodes it covers).
    PatchTwoWay,
    /// The two-way patch with a two-way patch of ratio `RATIO` nested in it
    /// ([`Setup::child`]): finest spacing `1 / RATIO^2` coarse cells.
    TwoLevel,
}

impl Layout {
    /// Every layout.
    pub const ALL: [Layout; 6] = [
        Layout::Coarse,
        Layout::Fine,
        Layout::PatchPopulations,
        Layout::PatchMoments,
        Layout::PatchTwoWay,
        Layout::TwoLevel,
    ];
    /// Name in text.
    pub fn name(self) -> &'static str {
        match self {
            Layout::Coarse => "uniform coarse",
            Layout::Fine => "uniform fine (n = 2)",
            Layout::PatchPopulations => "coarse + patch, paper (populations)",
            Layout::PatchMoments => "coarse + patch, moments",
            Layout::PatchTwoWay => "coarse + patch, two-way",
            Layout::TwoLevel => "coarse + two levels, two-way",
        }
    }
    /// Short name (plot legend).
    pub fn short(self) -> &'static str {
        match self {
            Layout::Coarse => "uniform coarse",
            Layout::Fine => "uniform fine",
            Layout::PatchPopulations => "patch, paper",
            Layout::PatchMoments => "patch, moments",
            Layout::PatchTwoWay => "patch, two-way",
            Layout::TwoLevel => "two levels, two-way",
        }
    }
    /// Name in the CSV.
    pub fn key(self) -> &'static str {
        match self {
            Layout::Coarse => "coarse",
            Layout::Fine => "fine",
            Layout::PatchPopulations => "patch-populations",
            Layout::PatchMoments => "patch-moments",
            Layout::PatchTwoWay => "patch-two-way",
            Layout::TwoLevel => "two-level-two-way",
        }
    }
    /// Ratio of the finest grid to the coarse grid.
    pub fn finest_ratio(self) -> usize {
        match self {
            Layout::Coarse => 1,
            Layout::TwoLevel => RATIO * RATIO,
            _ => RATIO,
        }
    }
    /// The patch of this layout on the coarse grid, from the set-up's box
    /// (`None`: a uniform layout). The one-way layouts are the paper's
    /// coupling whatever `PatchSpec::new` defaults to.
    pub(crate) fn patch(self, s: &Setup) -> Option<PatchSpec> {
        let p = s.patch;
        match self {
            Layout::Coarse | Layout::Fine => None,
            Layout::PatchPopulations => {
                Some(p.with_mode(InterpMode::Populations).with_coupling(Coupling::OneWay).with_filter(false))
            }
            Layout::PatchMoments => {
                Some(p.with_mode(InterpMode::Moments).with_coupling(Coupling::OneWay).with_filter(false))
            }
            Layout::PatchTwoWay | Layout::TwoLevel => {
                Some(p.with_mode(InterpMode::Moments).with_coupling(Coupling::TwoWay).with_filter(false))
            }
        }
    }
}

/// One case at one resolution, in coarse lattice units.
#[derive(Clone, Debug)]
pub struct Setup {
    /// The case.
    pub case: Case,
    /// Coarse cells across the reference length.
    pub res: usize,
    /// The coarse grid.
    pub coarse: GridSpec,
    /// Obstacles (the sphere).
    pub obstacles: Vec<Obstacle>,
    /// Coarse steps to run.
    pub steps: u64,
    /// The patch of the refined layouts (its mode and coupling are set per
    /// layout). Its box is also the region where the analytic cases measure
    /// the error.
    pub patch: PatchSpec,
    /// The two-level layout's inner patch, nested in `patch` (ratio `RATIO`
    /// relative to it; origin in coarse units): the middle half of the patch
    /// along the axes it does not span whole, or the near field of the sphere.
    pub child: PatchSpec,
    /// Wave number (shear wave, Taylor-Green), coarse units.
    k: f64,
    /// Amplitude (shear wave, Taylor-Green).
    u0: f64,
}

impl Setup {
    /// The same set-up with every obstacle's wall rule `walls`.
    pub fn with_walls(mut self, walls: lbm_core::geometry::Walls) -> Setup {
        self.obstacles = self.obstacles.into_iter().map(|o| o.with_walls(walls)).collect();
        self
    }

    /// The same set-up with the collision operator `c` on every grid (the
    /// fine grids take the coarse grid's).
    pub fn with_collision(mut self, c: Collision) -> Setup {
        self.coarse.collision = c;
        self
    }

    /// The sphere's inflow as the duct's parabolic profile (zero on the side
    /// walls, U on the axis) instead of uniform, and the fluid started with
    /// the same profile. The other cases are unchanged.
    pub fn with_parabolic_inlet(mut self) -> Setup {
        if self.case == Case::Sphere {
            let b = &mut self.coarse.boundaries;
            let profile = lbm_core::grid::InletProfile::parabolic(&b.faces, Face::XMin, self.coarse.dims);
            *b = b.with(Face::XMin, FaceBc::Inlet { velocity: [SP_U, 0.0, 0.0], profile });
        }
        self
    }

    /// The sphere's inlet profile factor at domain point `p` (1 for a uniform inlet).
    fn inlet_factor(&self, p: [f64; 3]) -> f64 {
        match self.coarse.boundaries.get(Face::XMin) {
            FaceBc::Inlet { profile, .. } => profile.factor(p),
            _ => 1.0,
        }
    }

    /// The set-up of `case` at resolution `res`; `quick` shortens the sphere run.
    pub fn new(case: Case, res: usize, quick: bool) -> Setup {
        let n = RATIO;
        let nf = n as f64;
        match case {
            Case::ShearWave => {
                let coarse = GridSpec::new(Dims::new(res, SW_THICK, SW_THICK), SW_TAU, Boundaries::periodic());
                let wave = ShearWave::new(SW_U0, res as f64, coarse.viscosity());
                // Until the amplitude has fallen to 1/e: nu k^2 t = 1.
                let steps = (1.0 / wave.decay_rate()).round() as u64;
                // x in [N/4, 3N/4] (coarse nodes), spanning the periodic y and z.
                let lo = (res / 4) as f64;
                let span = res / 2;
                let patch = PatchSpec::new([lo, 0.0, 0.0], Dims::new(span * n + 1, SW_THICK * n, SW_THICK * n), n);
                let (clo, cspan) = middle_half(res / 4, span);
                let m = n * n;
                let child = PatchSpec::new([clo, 0.0, 0.0], Dims::new(cspan * m + 1, SW_THICK * m, SW_THICK * m), n);
                Setup { case, res, coarse, obstacles: vec![], steps, patch, child, k: wave.k, u0: wave.u0 }
            }
            Case::TaylorGreen => {
                let coarse = GridSpec::new(Dims::new(res, res, TG_THICK), TG_TAU, Boundaries::periodic());
                let vortex = TaylorGreen::new(TG_U0_N / res as f64, res as f64, coarse.viscosity());
                // Until the amplitude has fallen to 1/e: 2 nu k^2 t = 1.
                let steps = (1.0 / vortex.decay_rate()).round() as u64;
                let lo = (res / 4) as f64;
                let span = res / 2;
                let patch = PatchSpec::new([lo, lo, 0.0], Dims::new(span * n + 1, span * n + 1, TG_THICK * n), n);
                let (clo, cspan) = middle_half(res / 4, span);
                let m = n * n;
                let child = PatchSpec::new([clo, clo, 0.0], Dims::new(cspan * m + 1, cspan * m + 1, TG_THICK * m), n);
                Setup { case, res, coarse, obstacles: vec![], steps, patch, child, k: vortex.k, u0: vortex.u0 }
            }
            Case::Channel => {
                let h = res;
                let nu = GridSpec::viscosity_from_tau(CH_TAU);
                let force = Poiseuille::with_centreline(h as f64, nu, CH_UMAX).force;
                let coarse = GridSpec::new(
                    Dims::new(CH_LEN, h, CH_DEPTH),
                    CH_TAU,
                    Boundaries::periodic().with(Face::YMin, FaceBc::WALL).with(Face::YMax, FaceBc::WALL),
                )
                .with_force([force, 0.0, 0.0]);
                let steps = (CH_DIFFUSIVE_TIMES * (h * h) as f64 / nu).ceil() as u64;
                // x in [2, 6], the whole cross-section: first node half a fine cell inside the wall.
                let wall = -0.5 + 0.5 / nf;
                let patch = PatchSpec::new([2.0, wall, 0.0], Dims::new((CH_LEN / 2) * n + 1, h * n, CH_DEPTH * n), n);
                // x in [3, 5], the whole cross-section again: it meets the
                // walls the patch meets, half a finest cell inside them.
                let (clo, cspan) = middle_half(2, CH_LEN / 2);
                let m = n * n;
                let child =
                    PatchSpec::new([clo, -0.5 + 0.5 / m as f64, 0.0], Dims::new(cspan * m + 1, h * m, CH_DEPTH * m), n);
                Setup { case, res, coarse, obstacles: vec![], steps, patch, child, k: 0.0, u0: CH_UMAX }
            }
            Case::Sphere => {
                let d = res;
                let df = d as f64;
                let tau = GridSpec::tau_from_viscosity(SP_U * df / SP_RE);
                // The inlet and the outlet hold on the first and last node
                // rows, 8 D apart (8 D + 1 nodes); the side walls lie half a
                // cell outside the end rows, 4 D apart. So every length is
                // the same number of diameters at every D.
                let coarse = GridSpec::new(
                    Dims::new(SP_BOX[0] * d + 1, SP_BOX[1] * d, SP_BOX[2] * d),
                    tau,
                    Boundaries::closed()
                        .with(Face::XMin, FaceBc::inlet([SP_U, 0.0, 0.0]))
                        .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 }),
                );
                let c = sphere_centre(d);
                let obstacles = vec![Obstacle::fixed(Shape::Sphere { center: c, radius: df / 2.0 })];
                let per_d = if quick { SP_STEPS_PER_D_QUICK } else { SP_STEPS_PER_D };
                // [c - D, c + 2.5 D] x [c - D, c + D]^2: the sphere, half a
                // diameter of fluid around it and 2 diameters of wake.
                let patch = PatchSpec::new(
                    [c[0] - df, c[1] - df, c[2] - df],
                    Dims::new(7 * d * n / 2 + 1, 2 * d * n + 1, 2 * d * n + 1),
                    n,
                );
                // [c - 3D/4, c + 3D/2] x [c - 3D/4, c + 3D/4]^2: the sphere with
                // D/4 of fluid around it and one diameter of wake, D/4 (at least
                // one patch cell) inside the patch's interface.
                let m = n * n;
                let child = PatchSpec::new(
                    [c[0] - 0.75 * df, c[1] - 0.75 * df, c[2] - 0.75 * df],
                    Dims::new(9 * d * m / 4 + 1, 3 * d * m / 2 + 1, 3 * d * m / 2 + 1),
                    n,
                );
                Setup { case, res, coarse, obstacles, steps: per_d * d as u64, patch, child, k: 0.0, u0: SP_U }
            }
        }
    }

    /// The grid of a uniform layout (`Coarse` or `Fine`), or the coarse grid of a patch layout.
    pub fn grid(&self, layout: Layout) -> GridSpec {
        if layout != Layout::Fine {
            return self.coarse.clone();
        }
        let n = RATIO;
        let nf = n as f64;
        let c = &self.coarse;
        let d = c.dims.arr();
        let b = &c.boundaries;
        let open = |f: Face| matches!(b.get(f), FaceBc::Inlet { .. } | FaceBc::PressureOutlet { .. });
        // An axis whose two faces are an inlet and an outlet (or two of
        // either): their conditions hold at the first and last node rows, so
        // the fine grid's rows sit on the coarse grid's there, and the
        // channel has the same length on both (n (d - 1) + 1 nodes from 0).
        let node_rows = |a: usize| open(Face::ALL[2 * a]) && open(Face::ALL[2 * a + 1]);
        GridSpec {
            dims: Dims::new(
                if node_rows(0) { (d[0] - 1) * n + 1 } else { d[0] * n },
                if node_rows(1) { (d[1] - 1) * n + 1 } else { d[1] * n },
                if node_rows(2) { (d[2] - 1) * n + 1 } else { d[2] * n },
            ),
            // Otherwise, on a non-periodic axis the first node sits half a
            // fine cell inside the half-way wall, so both grids put the wall
            // at -1/2.
            origin: std::array::from_fn(|a| if b.periodic_axis(a) || node_rows(a) { 0.0 } else { -0.5 + 0.5 / nf }),
            spacing: 1.0 / nf,
            tau: tau_fine(c.tau, n),
            force: c.force.map(|f| f / nf),
            boundaries: c.boundaries,
            collision: c.collision,
        }
    }

    /// Steps of the layout's first grid over the run (fine steps for `Fine`).
    pub fn grid_steps(&self, layout: Layout) -> u64 {
        if layout == Layout::Fine { self.steps * RATIO as u64 } else { self.steps }
    }

    /// Cells and cell updates of a run of this layout (known before it runs).
    pub fn size(&self, layout: Layout) -> (usize, u64) {
        let g = self.grid(layout).dims.cells();
        let p = self.patch.dims.cells();
        match layout {
            Layout::Coarse | Layout::Fine => (g, g as u64 * self.grid_steps(layout)),
            Layout::PatchPopulations | Layout::PatchMoments | Layout::PatchTwoWay => {
                (g + p, (g + RATIO * p) as u64 * self.steps)
            }
            Layout::TwoLevel => {
                let c = self.child.dims.cells();
                (g + p + c, (g + RATIO * p + RATIO * RATIO * c) as u64 * self.steps)
            }
        }
    }

    /// Finest spacing of the layout, in reference lengths.
    pub fn h(&self, layout: Layout) -> f64 {
        1.0 / (self.res * layout.finest_ratio()) as f64
    }

    /// Initial density and velocity at domain point `p` (coarse units).
    pub(crate) fn initial(&self, p: [f64; 3]) -> (f64, [f64; 3]) {
        match self.case {
            Case::ShearWave => (1.0, self.exact(p, 0.0)),
            // With the vortex's pressure as density.
            Case::TaylorGreen => (self.taylor_green().density(p[0], p[1], 0.0), self.exact(p, 0.0)),
            Case::Channel => (1.0, self.exact(p, 0.0)),
            Case::Sphere => (1.0, [SP_U * self.inlet_factor(p), 0.0, 0.0]),
        }
    }

    /// The analytic velocity at domain point `p` after `t` coarse steps.
    pub fn exact(&self, p: [f64; 3], t: f64) -> [f64; 3] {
        let nu = self.coarse.viscosity();
        match self.case {
            Case::ShearWave => [0.0, ShearWave { u0: self.u0, k: self.k, nu }.velocity(p[0], t), 0.0],
            Case::TaylorGreen => self.taylor_green().velocity(p[0], p[1], t),
            // Walls at y = -1/2 and h - 1/2.
            Case::Channel => {
                [Poiseuille { width: self.res as f64, nu, force: self.coarse.force[0] }.velocity(p[1]), 0.0, 0.0]
            }
            Case::Sphere => [f64::NAN; 3],
        }
    }

    /// The Taylor-Green case's vortex.
    fn taylor_green(&self) -> TaylorGreen {
        TaylorGreen { u0: self.u0, k: self.k, nu: self.coarse.viscosity() }
    }

    /// Sphere: the domain point (coarse units) of a point given in diameters,
    /// measured from the inlet corner where the walls meet (at -1/2).
    pub fn domain_point(&self, p: [f64; 3]) -> [f64; 3] {
        let d = self.res as f64;
        // x from the inlet's node row, y and z from the half-way walls.
        [p[0] * d, p[1] * d - 0.5, p[2] * d - 0.5]
    }
}

/// The middle half of `span` coarse cells from `lo`: its first coarse node
/// and its cells (whole numbers, so both sit on the coarse lattice).
fn middle_half(lo: usize, span: usize) -> (f64, usize) {
    let inner = span / 2;
    ((lo + (span - inner) / 2) as f64, inner)
}

fn sphere_centre(d: usize) -> [f64; 3] {
    let c = SP_CENTRE * d as f64;
    // SP_CENTRE diameters from the inlet's node row and from the side walls.
    [c, c - 0.5, c - 0.5]
}

/// The Schiller-Naumann correlation for an unbounded sphere, `24/Re (1 + 0.15 Re^0.687)`.
pub fn schiller_naumann(re: f64) -> f64 {
    24.0 / re * (1.0 + 0.15 * re.powf(0.687))
}

/// Points near the sphere where its velocity error is measured, in
/// diameters: a lattice of spacing D/12 in the box [c - D, c + 2D] x
/// [c - D, c + D]^2 around the centre c, outside the radius D/2 + D/12.
pub fn sphere_probes() -> Vec<[f64; 3]> {
    let s = 1.0 / 12.0;
    let c = SP_CENTRE;
    let mut v = Vec::new();
    for i in 0..=36 {
        for j in 0..=24 {
            for k in 0..=24 {
                let p = [c - 1.0 + s * i as f64, c - 1.0 + s * j as f64, c - 1.0 + s * k as f64];
                let r2 = (0..3).map(|a| (p[a] - c).powi(2)).sum::<f64>();
                if r2 > (0.5 + s).powi(2) {
                    v.push(p);
                }
            }
        }
    }
    v
}

/// Relative L2 error of the velocity against the analytic solution over the
/// patch box, each part of it on the finest grid covering it:
/// `sqrt(sum h^3 |u - u_exact|^2 / sum h^3 |u_exact|^2)` over the nodes of
/// each grid (`grids`, finest first) inside the patch box and outside the
/// boxes of the finer grids before it, `h` that grid's spacing (the volume a
/// node stands for). With one grid in the box (uniform layouts, one patch)
/// `h^3` cancels and this is the plain node sum over that grid.
pub fn analytic_error(s: &Setup, grids: &[(GridSpec, MacroFields<f64>)]) -> f64 {
    let eps = 1e-9;
    let inside = |p: [f64; 3], lo: [f64; 3], hi: [f64; 3]| (0..3).all(|a| p[a] >= lo[a] - eps && p[a] <= hi[a] + eps);
    let box_of = |g: &GridSpec| {
        let d = g.dims.arr();
        (g.origin, std::array::from_fn::<f64, 3, _>(|a| g.origin[a] + g.spacing * (d[a] - 1) as f64))
    };
    let (lo, hi) = (s.patch.origin, s.patch.max_corner());
    let (mut num, mut den) = (0.0, 0.0);
    for (k, (spec, m)) in grids.iter().enumerate() {
        let finer: Vec<([f64; 3], [f64; 3])> = grids[..k].iter().map(|g| box_of(&g.0)).collect();
        let vol = spec.spacing.powi(3);
        for i in 0..spec.dims.cells() {
            let c = spec.dims.coords(i);
            let p: [f64; 3] = std::array::from_fn(|a| spec.origin[a] + spec.spacing * c[a] as f64);
            if !inside(p, lo, hi) || finer.iter().any(|&(a, b)| inside(p, a, b)) {
                continue;
            }
            let e = s.exact(p, s.steps as f64);
            for a in 0..3 {
                num += vol * (m.u[i][a] - e[a]).powi(2);
                den += vol * e[a] * e[a];
            }
        }
    }
    (num / den).sqrt()
}

/// Relative L2 error of the velocity against the analytic solution over the
/// nodes of the last grid in `grids` (the coarse grid, or the uniform one)
/// outside the patch box: the part of the domain that no patch covers, where
/// two-way coupling is to carry the patch's solution and one-way coupling
/// leaves the coarse grid's own.
pub fn analytic_error_outside(s: &Setup, grids: &[(GridSpec, MacroFields<f64>)]) -> f64 {
    let eps = 1e-9;
    let (spec, m) = grids.last().expect("at least one grid");
    let (lo, hi) = (s.patch.origin, s.patch.max_corner());
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..spec.dims.cells() {
        let c = spec.dims.coords(i);
        let p: [f64; 3] = std::array::from_fn(|a| spec.origin[a] + spec.spacing * c[a] as f64);
        if (0..3).all(|a| p[a] >= lo[a] - eps && p[a] <= hi[a] + eps) {
            continue;
        }
        let e = s.exact(p, s.steps as f64);
        for a in 0..3 {
            num += (m.u[i][a] - e[a]).powi(2);
            den += e[a] * e[a];
        }
    }
    (num / den).sqrt()
}

/// The velocity at each probe (diameters), trilinear on the finest grid there.
pub fn sample_probes(s: &Setup, grids: &[(GridSpec, MacroFields<f64>)], probes: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let sampler = FieldSampler::new(grids.to_vec());
    probes.iter().map(|&p| sampler.sample(s.domain_point(p)).1).collect()
}

/// Relative L2 difference of two velocity samples: `sqrt(sum |u - r|^2 / sum |r|^2)`.
pub fn relative_l2(u: &[[f64; 3]], reference: &[[f64; 3]]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (a, b) in u.iter().zip(reference) {
        for k in 0..3 {
            num += (a[k] - b[k]).powi(2);
            den += b[k] * b[k];
        }
    }
    (num / den).sqrt()
}

/// How the analytic cases' error covers the patch box, in words.
const ERROR_REGION: &str = "every node on the finest grid covering it, weighted by the volume it stands for (h^3; \
     with one grid in the box, as in every layout but the two-level one, the plain node sum); \"error outside the \
     patch box\": the same norm over the nodes of the coarse grid (of the uniform grid in the uniform layouts) \
     outside the box, the part no patch covers";

/// The set-up of `case` in words, for the document.
pub fn describe(case: Case, res: &[usize], quick: bool) -> String {
    let list = res.iter().map(|r| r.to_string()).collect::<Vec<_>>().join(", ");
    let nu = GridSpec::viscosity_from_tau;
    match case {
        Case::ShearWave => format!(
            "Periodic box N x {SW_THICK} x {SW_THICK} coarse cells, N = {list}; u_y = u0 sin(2 pi x / N), u0 = {SW_U0}, \
             rho = 1, started at equilibrium; tau_c = {SW_TAU} (nu = {:.4}); run until nu k^2 t = 1 (amplitude \
             1/e), round(N^2 / (4 pi^2 nu)) coarse steps. Patch: x in [N/4, 3N/4], spanning y and z (periodic \
             on the patch); the two-level layout's inner patch: x in [3N/8, 5N/8], spanning y and z. Error: \
             relative L2 norm of the velocity against u0 exp(-nu k^2 t) sin(k x) over the patch box, {ERROR_REGION}.",
            nu(SW_TAU)
        ),
        Case::TaylorGreen => format!(
            "Periodic box N x N x {TG_THICK} coarse cells (the 2-D vortex extruded along z), N = {list}; \
             u = u0 (-cos kx sin ky, sin kx cos ky, 0) with the vortex's pressure as density, u0 N = {TG_U0_N} \
             (diffusive scaling: the Mach number falls as 1/N, Re = u0 N / nu = {:.1}); tau_c = {TG_TAU} \
             (nu = {:.4}); run until 2 nu k^2 t = 1, round(N^2 / (8 pi^2 nu)) coarse steps. Patch: \
             [N/4, 3N/4]^2, spanning z; inner patch of the two-level layout: [3N/8, 5N/8]^2, spanning z. Error: \
             relative L2 norm of the velocity against u0 exp(-2 nu k^2 t) (-cos kx sin ky, sin kx cos ky, 0) \
             over the patch box, {ERROR_REGION}.",
            TG_U0_N / nu(TG_TAU),
            nu(TG_TAU)
        ),
        Case::Channel => format!(
            "Channel {CH_LEN} x h x {CH_DEPTH} coarse cells, h = {list}: half-way bounce-back walls at y = -1/2 and \
             h - 1/2, periodic x and z ({CH_DEPTH} cells deep: with 2, as in earlier versions of this document, \
             the moment modes' 3-node stencils wrap onto one node along z, and lbm-core's moment interpolation \
             then gave the paper's trilinear numbers one-way and a two-way flow 10 % below the parabola at every \
             h, a defect reported with this document; the flow does not vary along z), driven by a uniform force F = 8 nu u_max / h^2 (Guo), u_max = {CH_UMAX}; \
             tau_c = {CH_TAU} (nu = {:.4}); started from the parabola (at equilibrium) and run {CH_DIFFUSIVE_TIMES} h^2 / nu \
             coarse steps, so that the difference between the parabola and the discrete steady state, and the \
             start-up of the non-equilibrium part, decay to 0.7 % of their start (the slowest mode goes as \
             exp(-pi^2 nu t / h^2)). Patch: x in [2, 6], the \
             whole cross-section (its first and last nodes half a fine cell inside the walls), spanning z; \
             inner patch of the two-level layout: x in [3, 5], the whole cross-section again (half a finest \
             cell inside the walls), spanning z. Error: relative L2 norm of the velocity against the parabola \
             F/(2 nu) (y + 1/2)(h - 1/2 - y) over the patch box, {ERROR_REGION}.",
            nu(CH_TAU)
        ),
        Case::Sphere => format!(
            "Channel {} x {} x {} sphere diameters, D = {list} coarse cells per diameter: velocity inlet U = {SP_U} \
             at x_min (the fluid starts with the inlet's velocity everywhere), fixed-density outlet at x_max, both on node rows 8 D \
             apart (8 D + 1 nodes), half-way bounce-back walls on the four sides, 4 D apart; a sphere of diameter \
             D at ({SP_CENTRE}, {SP_CENTRE}, {SP_CENTRE}) diameters from the inlet row and the side walls, on the \
             channel's axis, so that every length is the same number of diameters at every D (before session \
             14 the channel had 8 D nodes and the sphere sat at 2 D - 1/2 from the inlet, lengths that differ \
             by a cell, a first-order error of its own in the comparison of resolutions) (blockage: sphere area / channel section = pi/64 = {:.1} %, \
             D / width = 1/4). Re = U D / nu = {SP_RE} at every resolution (acoustic scaling: tau_c = 1/2 + 3 U D / \
             Re, from {:.3} to {:.3}); {} coarse steps per cell of diameter ({} channel lengths at U){}. Patch: \
             [c - D, c + 2.5 D] x [c - D, c + D]^2 around the centre c, which leaves D/2 of fluid between the \
             sphere and the patch's faces upstream and to the sides ({} coarse cells at D = {}). The two-level \
             layout's inner patch: [c - 3D/4, c + 3D/2] x [c - 3D/4, c + 3D/4]^2, D/4 of fluid around the \
             sphere and one diameter of wake, D/4 inside the outer patch's interface. Velocity error: relative \
             L2 norm of the velocity difference against the reference run over {} probe points, a lattice of \
             spacing D/12 in [c - D, c + 2D] x [c - D, c + D]^2 outside the radius D/2 + D/12, every run \
             sampled (trilinear) on its finest grid there. Drag: C_d = 2 F_x / (rho U^2 pi D^2 / 4), F_x by \
             momentum exchange composed over the grids (`Refined::obstacle_forces`: each bounce-back link \
             counted on the finest grid that owns its fluid node, a grid of spacing h contributing h^2 times \
             its own momentum exchange, so in coarse units), the same call in every layout.",
            SP_BOX[0],
            SP_BOX[1],
            SP_BOX[2],
            100.0 * PI / 64.0,
            GridSpec::tau_from_viscosity(SP_U * res[0] as f64 / SP_RE),
            GridSpec::tau_from_viscosity(SP_U * *res.last().unwrap_or(&1) as f64 / SP_RE),
            if quick { SP_STEPS_PER_D_QUICK } else { SP_STEPS_PER_D },
            if quick { SP_STEPS_PER_D_QUICK } else { SP_STEPS_PER_D } as f64 * SP_U / SP_BOX[0] as f64,
            if quick { " (--quick: far from steady)" } else { "" },
            res[0] as f64 / 2.0,
            res[0],
            sphere_probes().len(),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sphere_channel_is_the_same_in_diameters_at_every_resolution() {
        // The inlet and outlet rows 8 D apart, the sphere 2 D from the inlet
        // row and from the side walls (at -1/2 and 4 D - 1/2): in diameters
        // nothing may depend on D, or the comparison of resolutions carries a
        // first-order error of the set-up itself.
        for d in [3, 5, 7, 9] {
            let s = Setup::new(Case::Sphere, d, false);
            let df = d as f64;
            assert_eq!(s.coarse.dims.nx, SP_BOX[0] * d + 1);
            let Shape::Sphere { center, radius } = s.obstacles[0].shape.clone() else { panic!("a sphere") };
            assert_eq!(center, [2.0 * df, 2.0 * df - 0.5, 2.0 * df - 0.5]);
            assert_eq!(radius, df / 2.0);
            assert_eq!(s.domain_point([SP_CENTRE; 3]), center);
            // The uniform fine grid's end rows on the coarse grid's: x from 0 to 8 D.
            let f = s.grid(Layout::Fine);
            assert_eq!(f.origin[0], 0.0);
            assert_eq!(f.origin[0] + f.spacing * (f.dims.nx - 1) as f64, SP_BOX[0] as f64 * df);
            // Across: half a fine cell inside the same walls.
            assert_eq!(f.origin[1], -0.5 + 0.25);
            assert_eq!(f.dims.ny, SP_BOX[1] * d * RATIO);
        }
    }

    #[test]
    fn the_parabolic_inlet_is_zero_on_the_walls_and_u_on_the_axis() {
        let s = Setup::new(Case::Sphere, 4, false).with_parabolic_inlet();
        let w = (SP_BOX[1] * 4) as f64;
        let axis = [0.0, 0.5 * w - 0.5, 0.5 * w - 0.5];
        assert!((s.initial(axis).1[0] - SP_U).abs() < 1e-15, "{:?}", s.initial(axis));
        assert!(s.initial([0.0, -0.5, axis[2]]).1[0].abs() < 1e-15);
        assert!(s.initial([0.0, axis[1], w - 0.5]).1[0].abs() < 1e-15);
        let FaceBc::Inlet { profile, .. } = s.coarse.boundaries.get(Face::XMin) else { panic!("an inlet") };
        assert!(matches!(profile, lbm_core::grid::InletProfile::Parabolic { .. }));
        // The uniform set-up is left as it was.
        assert_eq!(Setup::new(Case::Sphere, 4, false).initial(axis).1, [SP_U, 0.0, 0.0]);
    }
}
