//! The single-grid driver, written once against [`Backend`]: set-up
//! validation, stepping, moving obstacles and the instability check.

use crate::backend::{Backend, Diagnostics, MacroFields, StepParams};
use crate::error::{GridId, LbmError, Result};
use crate::geometry::{Geometry, Obstacle, validate_obstacles};
use crate::grid::{CS, FaceBc, GridSpec, mach_warning};
use crate::lattice::Lattice;
use crate::real::Real;

/// Driver parameters, with documented defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunParams {
    /// Run the instability check every this many steps (default 50; 0 = never).
    pub check_every: u64,
    /// Largest |u| (lattice units) accepted by the check before the run is
    /// stopped as a runaway (default `c_s`, i.e. Mach 1).
    pub max_speed: f64,
    /// Early warning: the smallest population accepted (default -0.05; the
    /// weights are 1/36 to 1/3, so a population this negative means the
    /// distribution has left the physical range).
    pub min_population: f64,
    /// Early warning: the largest factor by which max |u| may grow from one
    /// check to the next once it is above `growth_floor` (default 4).
    pub max_growth: f64,
    /// Speeds below this are not tested for growth (default 0.1, Mach 0.17: a
    /// flow starting from rest, or the pressure wave of an impulsive start,
    /// grows fast but stays below it; a blow-up passes it on its way to Mach 1).
    pub growth_floor: f64,
    /// Coarse steps over which every inlet's velocity rises from rest to its
    /// full value, smoothly: the factor `(1 - cos(pi t / T)) / 2` at time
    /// `t < T` (zero slope at both ends, so the start sends no pressure
    /// pulse through the domain; default 0: full velocity from the first
    /// step). See [`RunParams::inlet_factor`].
    pub inlet_ramp: f64,
}

impl RunParams {
    /// The factor on every inlet velocity for the state at time `t` (coarse
    /// steps; a patch's substeps fall between): 1 without a ramp or from
    /// `t = inlet_ramp` on.
    pub fn inlet_factor(&self, t: f64) -> f64 {
        let ramp = self.inlet_ramp;
        if ramp > 0.0 && t < ramp { 0.5 * (1.0 - (std::f64::consts::PI * t.max(0.0) / ramp).cos()) } else { 1.0 }
    }
}

impl Default for RunParams {
    fn default() -> Self {
        Self {
            check_every: 50,
            max_speed: CS,
            min_population: -0.05,
            max_growth: 4.0,
            growth_floor: 0.1,
            inlet_ramp: 0.0,
        }
    }
}

/// What the early warning remembers from one check to the next, per grid.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CheckState {
    /// Max |u| at the last check.
    pub last_max_speed: f64,
}

/// What a [`Simulation`] carries from one step to the next, for checkpoints
/// ([`Simulation::save`], [`Simulation::restore`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SimState<R> {
    /// Steps done.
    pub step: u64,
    /// The geometry in use.
    pub geom: Geometry,
    /// The step the geometry was last voxelised for (moving obstacles).
    pub geom_time: Option<u64>,
    /// The instability check's memory.
    pub check: CheckState,
    /// The grid as the backend stores it.
    pub grid: crate::backend::GridState<R>,
}

/// One grid with its obstacles, stepped on backend `B`.
pub struct Simulation<B: Backend> {
    backend: B,
    grid: B::Grid,
    spec: GridSpec,
    obstacles: Vec<Obstacle>,
    geom: Geometry,
    params: RunParams,
    step: u64,
    geom_time: Option<u64>,
    check_state: CheckState,
    warnings: Vec<String>,
}

impl<B: Backend> Simulation<B> {
    /// Validates the set-up and allocates the grid at rest (`rho = 1`, `u = 0`).
    /// Mach warnings are collected in [`Simulation::warnings`].
    pub fn new(backend: B, spec: GridSpec, obstacles: Vec<Obstacle>, params: RunParams) -> Result<Self> {
        spec.validate(<B::Lattice as Lattice>::Q, std::mem::size_of::<B::Real>(), <B::Lattice as Lattice>::D)?;
        validate_obstacles(&spec, &obstacles)?;
        if !(params.inlet_ramp.is_finite() && params.inlet_ramp >= 0.0) {
            return Err(crate::error::invalid(
                "inlet_ramp",
                params.inlet_ramp,
                "must be a finite number of coarse steps >= 0 (0: no ramp)",
            ));
        }
        if !backend.supports_collision(&spec.collision) {
            return Err(crate::error::invalid(
                "collision",
                spec.collision.name(),
                format!("not implemented by the {} backend", backend.name()),
            ));
        }
        let mut warnings = Vec::new();
        for f in crate::grid::Face::ALL {
            if let FaceBc::Wall { velocity } | FaceBc::Inlet { velocity, .. } = spec.boundaries.get(f) {
                warnings.extend(mach_warning(f.name(), velocity));
            }
        }
        for (i, o) in obstacles.iter().enumerate() {
            for v in o.segment_velocities() {
                warnings.extend(mach_warning(&format!("obstacle {i} velocity"), v));
            }
        }
        let geom = Geometry::voxelise(&spec, &obstacles, 0.0);
        let grid = backend.create_grid(&spec, &geom)?;
        Ok(Self {
            backend,
            grid,
            spec,
            obstacles,
            geom,
            params,
            step: 0,
            geom_time: Some(0),
            check_state: CheckState::default(),
            warnings,
        })
    }

    /// Warnings raised at set-up (e.g. Mach above 0.3).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }
    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }
    /// The device grid.
    pub fn grid(&self) -> &B::Grid {
        &self.grid
    }
    /// The device grid, mutably (to upload an initial state).
    pub fn grid_mut(&mut self) -> &mut B::Grid {
        &mut self.grid
    }
    /// The backend, the device grid (mutable) and the spec at once.
    pub fn parts_mut(&mut self) -> (&B, &mut B::Grid, &GridSpec) {
        (&self.backend, &mut self.grid, &self.spec)
    }
    /// As [`Simulation::parts_mut`], with the geometry.
    pub fn grid_parts_mut(&mut self) -> (&B, &mut B::Grid, &GridSpec, &Geometry) {
        (&self.backend, &mut self.grid, &self.spec, &self.geom)
    }
    /// The grid description.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }
    /// Current geometry.
    pub fn geometry(&self) -> &Geometry {
        &self.geom
    }
    /// Steps done.
    pub fn time(&self) -> u64 {
        self.step
    }

    /// Advances one step: moves obstacles (re-voxelise, refill uncovered
    /// cells), streams and collides, and runs the check when due.
    pub fn step(&mut self) -> Result<()> {
        // The whole step on one of the pool's threads: its parallel loops
        // then start without waking a worker each ([`crate::backend::HostPool`]).
        self.backend.host_pool().run(|| {
            self.prepare()?;
            self.advance()
        })
    }

    /// Brings the geometry to the current time (moving obstacles are
    /// voxelised at their position at the start of the step, and the cells
    /// they uncover refilled). [`Simulation::step`] calls it; the refinement
    /// driver calls it first so that its transforms see the same geometry.
    pub fn prepare(&mut self) -> Result<()> {
        if self.geom_time == Some(self.step) || !self.obstacles.iter().any(Obstacle::is_moving) {
            return Ok(());
        }
        let next = Geometry::voxelise(&self.spec, &self.obstacles, self.step as f64);
        // A path changes the velocity at its waypoints even where the cells
        // stay, and interpolated walls move their distances every step.
        if next != self.geom {
            let uncovered = uncovered_cells(&self.geom, &next);
            self.backend.set_geometry(&mut self.grid, &next)?;
            self.backend.refill(&mut self.grid, &uncovered)?;
            self.geom = next;
        }
        self.geom_time = Some(self.step);
        Ok(())
    }

    /// Everything the next step depends on (see [`SimState`]).
    pub fn save(&self) -> Result<SimState<B::Real>> {
        Ok(SimState {
            step: self.step,
            geom: self.geom.clone(),
            geom_time: self.geom_time,
            check: self.check_state,
            grid: self.backend.save_state(&self.grid)?,
        })
    }

    /// Continues from `s` (saved by a simulation of the same set-up): the
    /// next step is the one the saved run would have taken, bit for bit.
    pub fn restore(&mut self, s: &SimState<B::Real>) -> Result<()> {
        if s.geom.dims != self.spec.dims {
            return Err(crate::error::invalid(
                "saved geometry",
                format!("{:?}", s.geom.dims.arr()),
                format!("the grid is {:?}", self.spec.dims.arr()),
            ));
        }
        self.backend.set_geometry(&mut self.grid, &s.geom)?;
        self.backend.load_state(&mut self.grid, &s.grid)?;
        self.geom = s.geom.clone();
        self.geom_time = s.geom_time;
        self.check_state = s.check;
        self.step = s.step;
        Ok(())
    }

    /// The stream-collide step and the check, with the geometry as it is.
    pub fn advance(&mut self) -> Result<()> {
        // The inlets take the ramp's factor for the state this step makes.
        let p = StepParams::from_spec(&self.spec).with_inlet(self.params.inlet_factor((self.step + 1) as f64));
        self.backend.stream_collide(&mut self.grid, &p)?;
        self.step += 1;
        if self.params.check_every > 0 && self.step.is_multiple_of(self.params.check_every) {
            self.check()?;
        }
        Ok(())
    }

    /// The obstacles.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }
    /// Driver parameters.
    pub fn params(&self) -> &RunParams {
        &self.params
    }

    /// Runs `n` steps, stopping at the first failed check.
    pub fn run(&mut self, n: u64) -> Result<()> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    /// Checks for NaN/Inf, runaway velocity and the early-warning signs now.
    pub fn check(&mut self) -> Result<Diagnostics> {
        let d = self.backend.diagnostics(&self.grid)?;
        check_diagnostics(&d, &self.spec, self.step, GridId::Coarse, &self.params, &mut self.check_state)?;
        Ok(d)
    }

    /// Replaces the state with these post-collision populations (SoA).
    pub fn set_populations(&mut self, f: &[B::Real]) -> Result<()> {
        self.backend.upload_populations(&mut self.grid, f)
    }
    /// Downloads the current populations (SoA).
    pub fn populations(&self) -> Result<Vec<B::Real>> {
        self.backend.download_populations(&self.grid)
    }
    /// Sets the state to the equilibrium of `(rho, u)` given per cell coordinates.
    pub fn set_equilibrium(&mut self, field: impl Fn([usize; 3]) -> (f64, [f64; 3])) -> Result<()> {
        let d = self.spec.dims;
        let (rho, u): (Vec<B::Real>, Vec<[B::Real; 3]>) = (0..d.cells())
            .map(|i| {
                let (r, v) = field(d.coords(i));
                (B::Real::from_f64(r), v.map(B::Real::from_f64))
            })
            .unzip();
        self.set_populations(&crate::backend::equilibrium_populations::<B::Lattice, B::Real>(&rho, &u))
    }

    /// Diagnostics of the current state.
    pub fn diagnostics(&self) -> Result<Diagnostics> {
        self.backend.diagnostics(&self.grid)
    }
    /// Density and velocity fields.
    pub fn fields(&self) -> Result<MacroFields<B::Real>> {
        self.backend.macroscopic(&self.grid)
    }
    /// Force on each obstacle from the last step (momentum exchange).
    pub fn obstacle_forces(&self) -> Result<Vec<[f64; 3]>> {
        self.backend.obstacle_forces(&self.grid, self.obstacles.len())
    }
}

/// Turns diagnostics into an [`LbmError::Unstable`] when they show NaN/Inf,
/// a speed above `max_speed`, a population below `min_population`, or max
/// |u| growing faster than `max_growth` per check; updates `state`.
pub fn check_diagnostics(
    d: &Diagnostics,
    spec: &GridSpec,
    step: u64,
    grid: GridId,
    p: &RunParams,
    state: &mut CheckState,
) -> Result<()> {
    let fail = |cell: usize, quantity: String, value: f64| LbmError::Unstable {
        step,
        grid,
        cell: spec.dims.coords(cell),
        quantity,
        value,
    };
    if let Some(c) = d.first_non_finite {
        return Err(fail(c, "population (NaN or Inf)".into(), f64::NAN));
    }
    if d.max_speed.is_nan() || d.max_speed > p.max_speed {
        return Err(fail(d.max_speed_cell, format!("|u| (limit {:.4})", p.max_speed), d.max_speed));
    }
    if d.min_population < p.min_population {
        return Err(fail(
            d.min_population_cell,
            format!("population (early warning: below {})", p.min_population),
            d.min_population,
        ));
    }
    let last = state.last_max_speed;
    state.last_max_speed = d.max_speed;
    if last >= p.growth_floor && d.max_speed > p.max_growth * last {
        return Err(fail(
            d.max_speed_cell,
            format!(
                "growth of max |u| (early warning: x{:.1} since the last check, limit x{})",
                d.max_speed / last,
                p.max_growth
            ),
            d.max_speed,
        ));
    }
    Ok(())
}

/// Cells solid in `old` and fluid in `new`, with the velocity of the obstacle that left them.
pub fn uncovered_cells(old: &Geometry, new: &Geometry) -> Vec<(u32, [f64; 3])> {
    (0..new.kind.len())
        .filter(|&i| old.kind_at(i).is_solid() && !new.kind_at(i).is_solid())
        .map(|i| (i as u32, old.solid_velocity(i)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::RunParams;

    #[test]
    fn the_inlet_ramp_rises_smoothly_from_rest_to_one() {
        let p = RunParams { inlet_ramp: 200.0, ..RunParams::default() };
        assert_eq!(p.inlet_factor(0.0), 0.0);
        assert!((p.inlet_factor(100.0) - 0.5).abs() < 1e-15);
        assert_eq!(p.inlet_factor(200.0), 1.0);
        assert_eq!(p.inlet_factor(1e6), 1.0);
        // Rising, with zero slope at both ends (second order in the distance).
        let f: Vec<f64> = (0..=200).map(|t| p.inlet_factor(t as f64)).collect();
        assert!(f.windows(2).all(|w| w[1] > w[0]), "not rising");
        assert!(f[1] < 1e-3 && 1.0 - f[199] < 1e-3, "ends: {} and {}", f[1], f[199]);
        assert_eq!(RunParams::default().inlet_factor(0.0), 1.0, "no ramp: full from the start");
    }
}
