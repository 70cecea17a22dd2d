//! Grid descriptions: dimensions, placement in the domain, relaxation time,
//! face boundary conditions and cell kinds.

use crate::error::{LbmError, Result, invalid};

/// Bytes a grid may take before set-up refuses it (16 GiB): a guard
/// against typos such as `dims = [4000, 4000, 4000]`.
pub const MAX_GRID_BYTES: u128 = 16 << 30;

/// Grid dimensions in cells. A 2-D grid has `nz = 1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Cells along z (1 for D2Q9).
    pub nz: usize,
}

impl Dims {
    /// New dimensions.
    pub const fn new(nx: usize, ny: usize, nz: usize) -> Self {
        Self { nx, ny, nz }
    }
    /// Number of cells.
    pub const fn cells(&self) -> usize {
        self.nx * self.ny * self.nz
    }
    /// As an array.
    pub const fn arr(&self) -> [usize; 3] {
        [self.nx, self.ny, self.nz]
    }
    /// Linear index of `(x, y, z)`: x fastest.
    #[inline(always)]
    pub const fn idx(&self, x: usize, y: usize, z: usize) -> usize {
        x + self.nx * (y + self.ny * z)
    }
    /// Coordinates of linear index `i`.
    #[inline(always)]
    pub const fn coords(&self, i: usize) -> [usize; 3] {
        [i % self.nx, (i / self.nx) % self.ny, i / (self.nx * self.ny)]
    }
}

/// The six faces of a box, in the order used by every per-face array.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Face {
    /// x = 0
    XMin = 0,
    /// x = nx - 1
    XMax = 1,
    /// y = 0
    YMin = 2,
    /// y = ny - 1
    YMax = 3,
    /// z = 0
    ZMin = 4,
    /// z = nz - 1
    ZMax = 5,
}

impl Face {
    /// All faces in array order.
    pub const ALL: [Face; 6] = [Face::XMin, Face::XMax, Face::YMin, Face::YMax, Face::ZMin, Face::ZMax];
    /// Axis (0, 1, 2) the face is normal to.
    pub const fn axis(self) -> usize {
        self as usize / 2
    }
    /// True for the high face of its axis.
    pub const fn is_max(self) -> bool {
        self as usize % 2 == 1
    }
    /// Name as written in scene files and messages.
    pub const fn name(self) -> &'static str {
        ["x_min", "x_max", "y_min", "y_max", "z_min", "z_max"][self as usize]
    }
}

/// Boundary condition on one face of the domain (or of a patch that touches it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaceBc {
    /// Wraps to the opposite face; both faces of the axis must say so.
    Periodic,
    /// Half-way bounce-back wall, a half cell outside the boundary nodes,
    /// moving tangentially with `velocity` (a lid) or at rest (`[0; 3]`).
    Wall {
        /// Wall velocity in lattice units.
        velocity: [f64; 3],
    },
    /// Velocity inlet: after collision the face's nodes have their
    /// equilibrium part moved to the given velocity (times the profile at
    /// the node), at their own (pulled) density, and keep their collided
    /// non-equilibrium part, so their density and velocity are the pulled
    /// density and the inlet's (docs/numerics.md, "The velocity inlet").
    Inlet {
        /// Inflow velocity in lattice units (the peak, for a parabolic profile).
        velocity: [f64; 3],
        /// How the velocity varies over the face.
        profile: InletProfile,
    },
    /// Zero-gradient outflow: populations entering from outside are copied
    /// from the boundary node's own row (first-order extrapolation).
    Outflow,
    /// Outflow at fixed density `rho` (pressure outlet): zero-gradient, then
    /// the equilibrium part is reset to `rho` keeping the non-equilibrium part.
    PressureOutlet {
        /// Outlet density.
        rho: f64,
    },
    /// Fine-grid interface: populations come from the coarse grid through
    /// the refinement transforms. Used only on patch faces inside the domain.
    Interface,
}

/// How an inlet's velocity varies over its face.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum InletProfile {
    /// The same velocity at every node.
    #[default]
    Uniform,
    /// Poiseuille's profile: on every axis `a` with `lo[a] < hi[a]` (the
    /// walls bounding the face along that axis, domain units) the velocity
    /// is scaled by `4 (p_a - lo_a)(hi_a - p_a) / (hi_a - lo_a)^2`, 1 at the
    /// centre and 0 on the walls; other axes leave it alone. Bounded on one
    /// axis it is the 2-D channel profile, on two the product profile of a
    /// rectangular duct (mean 4/9 of the peak).
    Parabolic {
        /// Lower wall per axis.
        lo: [f64; 3],
        /// Upper wall per axis (equal to `lo`: not bounded on that axis).
        hi: [f64; 3],
    },
}

impl InletProfile {
    /// The parabolic profile of inlet face `face` of the coarse grid of
    /// `dims` (origin 0, spacing 1) with `faces`: bounded on each other axis
    /// whose two faces are walls (half-way, half a cell outside the end nodes).
    pub fn parabolic(faces: &[FaceBc; 6], face: Face, dims: Dims) -> Self {
        let n = dims.arr();
        let (mut lo, mut hi) = ([0.0; 3], [0.0; 3]);
        for a in 0..3 {
            let walls = matches!(faces[2 * a], FaceBc::Wall { .. }) && matches!(faces[2 * a + 1], FaceBc::Wall { .. });
            if a != face.axis() && walls {
                (lo[a], hi[a]) = (-0.5, n[a] as f64 - 0.5);
            }
        }
        InletProfile::Parabolic { lo, hi }
    }
    /// The factor on the inlet velocity at the point `p` (domain units).
    #[inline]
    pub fn factor(&self, p: [f64; 3]) -> f64 {
        match *self {
            InletProfile::Uniform => 1.0,
            InletProfile::Parabolic { lo, hi } => (0..3)
                .filter(|&a| hi[a] > lo[a])
                .map(|a| 4.0 * (p[a] - lo[a]) * (hi[a] - p[a]) / ((hi[a] - lo[a]) * (hi[a] - lo[a])))
                .product(),
        }
    }
}

impl FaceBc {
    /// A uniform velocity inlet.
    pub fn inlet(velocity: [f64; 3]) -> Self {
        FaceBc::Inlet { velocity, profile: InletProfile::Uniform }
    }
    /// The inlet velocity at the point `p` (domain units) of this face, if
    /// it is an inlet: its velocity times its profile's factor there.
    pub fn inlet_velocity_at(&self, p: [f64; 3]) -> Option<[f64; 3]> {
        match self {
            FaceBc::Inlet { velocity, profile } => {
                let f = profile.factor(p);
                Some(velocity.map(|v| v * f))
            }
            _ => None,
        }
    }
    /// A wall at rest.
    pub const WALL: FaceBc = FaceBc::Wall { velocity: [0.0; 3] };
}

/// Boundary conditions on the six faces.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Boundaries {
    /// Per face, in [`Face`] order.
    pub faces: [FaceBc; 6],
}

impl Boundaries {
    /// Periodic in every direction.
    pub const fn periodic() -> Self {
        Self { faces: [FaceBc::Periodic; 6] }
    }
    /// Walls at rest on every face (a closed box).
    pub const fn closed() -> Self {
        Self { faces: [FaceBc::WALL; 6] }
    }
    /// Builder: set one face.
    pub const fn with(mut self, face: Face, bc: FaceBc) -> Self {
        self.faces[face as usize] = bc;
        self
    }
    /// The condition on `face`.
    pub const fn get(&self, face: Face) -> FaceBc {
        self.faces[face as usize]
    }
    /// Whether axis `a` is periodic.
    pub fn periodic_axis(&self, a: usize) -> bool {
        matches!(self.faces[2 * a], FaceBc::Periodic)
    }
    /// Checks that periodicity is paired and values are in range.
    pub fn validate(&self, dims: Dims) -> Result<()> {
        for a in 0..3 {
            let lo = matches!(self.faces[2 * a], FaceBc::Periodic);
            let hi = matches!(self.faces[2 * a + 1], FaceBc::Periodic);
            if lo != hi {
                return Err(invalid(
                    "boundaries",
                    format!("{:?} / {:?}", self.faces[2 * a], self.faces[2 * a + 1]),
                    format!("axis {a}: a periodic face needs a periodic opposite face"),
                ));
            }
        }
        if dims.nz == 1 && !self.periodic_axis(2) {
            return Err(invalid("boundaries.z", "non-periodic", "a 2-D grid (nz = 1) must be periodic in z"));
        }
        for f in Face::ALL {
            match self.get(f) {
                FaceBc::Wall { velocity } | FaceBc::Inlet { velocity, .. } => {
                    check_velocity("boundary velocity", velocity)?
                }
                FaceBc::PressureOutlet { rho } => check_outlet_rho(rho)?,
                _ => {}
            }
        }
        Ok(())
    }
}

/// The lowest acoustic mode of a channel whose velocity inlet faces a
/// fixed-density outlet across the domain: a quarter-wave resonator (the
/// inlet holds the velocity, a closed end for sound; the outlet holds the
/// density, an open end), so its modes are the odd multiples of
/// `1 / period`. Its viscous decay time in the bulk is `1 / (nu k^2)`: at
/// tau near 1/2 it lasts for hundreds of thousands of steps, so whatever
/// the start-up leaves in it rings through the whole run (docs/numerics.md,
/// "Inlet ramp").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelAcoustics {
    /// The inlet face.
    pub inlet: Face,
    /// The pressure-outlet face opposite it.
    pub outlet: Face,
    /// Nodes along the axis between them, the resonator's length (the
    /// reflecting planes lie half a cell outside the end nodes).
    pub length: f64,
    /// Period of the lowest mode, `4 L c_s / (c_s^2 - U^2)` steps (the
    /// round trip up and down the mean flow `U`, the inlet's peak speed
    /// along the axis).
    pub period: f64,
    /// Its viscous decay time `1 / (nu k^2)`, `k = 2 pi / (4 L)`, in steps.
    pub decay: f64,
}

/// A ramp of this many lowest periods: `(k + 1/2)` periods with `k >= 1`
/// put every mode of the quarter-wave channel at a zero of the ramp's
/// spectrum (see [`ramp_ringing`]). 2.5 rather than 1.5 because the zero
/// is wider there: with the period misjudged by 3 % (the ends' half cells,
/// a mean flow still growing) 2.5 leaves about half of what 1.5 does.
pub const QUIET_RAMP_PERIODS: f64 = 2.5;

/// How much of a sudden start's standing wave a raised-cosine inlet ramp of
/// `ramp` steps leaves in a quarter-wave channel of lowest period `period`
/// (1 for `ramp = 0`), in the lossless linear limit: the ramp's
/// acceleration is a half sine of length `T`, whose spectrum at frequency
/// `f`, normalised to 1 at `f = 0`, is `cos(pi f T) / (1 - 4 f^2 T^2)`. Each
/// odd mode `m` (frequency `(2m + 1) / period`) is weighted by the `1/(2m+1)`
/// of a step's modal content, and the largest of the first four is
/// returned. Zero when `T / period` is `k + 1/2`, `k >= 1`.
pub fn ramp_ringing(ramp: f64, period: f64) -> f64 {
    let spectrum = |x: f64| {
        let d = 1.0 - 4.0 * x * x;
        if d.abs() < 1e-9 { std::f64::consts::FRAC_PI_4 } else { (std::f64::consts::PI * x).cos() / d }
    };
    let x = ramp.max(0.0) / period;
    (0..4).map(|m| (spectrum((2 * m + 1) as f64 * x) / (2 * m + 1) as f64).abs()).fold(0.0, f64::max)
}

impl GridSpec {
    /// The grid's lowest channel mode, when an inlet faces a pressure outlet
    /// across an axis (the nodes along it give the length, the grid's
    /// viscosity the decay); the longest such axis if there are several. `None` otherwise: a zero-gradient outflow lets the wave out
    /// (and the mean density float), so it is not counted.
    pub fn channel_acoustics(&self) -> Option<ChannelAcoustics> {
        let n = self.dims.arr();
        let nu = self.viscosity();
        let mut best: Option<ChannelAcoustics> = None;
        for a in 0..3 {
            for (inlet, outlet) in [(2 * a, 2 * a + 1), (2 * a + 1, 2 * a)] {
                let (FaceBc::Inlet { velocity, .. }, FaceBc::PressureOutlet { .. }) =
                    (self.boundaries.faces[inlet], self.boundaries.faces[outlet])
                else {
                    continue;
                };
                let length = n[a] as f64;
                let u = velocity[a].abs().min(0.99 * CS);
                let period = 4.0 * length * CS / (CS * CS - u * u);
                let k = 2.0 * std::f64::consts::PI / (4.0 * length);
                let decay = 1.0 / (nu * k * k);
                let c = ChannelAcoustics { inlet: Face::ALL[inlet], outlet: Face::ALL[outlet], length, period, decay };
                if best.is_none_or(|b| c.period > b.period) {
                    best = Some(c);
                }
            }
        }
        best
    }
}

/// Lattice speed of sound, `1/sqrt(3)`.
pub const CS: f64 = 0.577_350_269_189_625_8;

/// Rejects |u| >= c_s and non-finite values.
pub fn check_velocity(field: &'static str, u: [f64; 3]) -> Result<()> {
    let m = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    if !m.is_finite() {
        return Err(invalid(field, format!("{u:?}"), "velocity must be finite"));
    }
    if m >= CS {
        return Err(invalid(
            field,
            format!("{u:?}"),
            format!("|u| = {m:.4} reaches the lattice speed of sound c_s = {CS:.4} (Mach {:.3} >= 1)", m / CS),
        ));
    }
    Ok(())
}

/// Rejects an outlet density that is not positive and finite.
pub fn check_outlet_rho(rho: f64) -> Result<()> {
    if !(rho > 0.0 && rho.is_finite()) {
        return Err(invalid("boundary rho", rho, "outlet density must be positive and finite"));
    }
    Ok(())
}

/// Rejects `tau <= 1/2` and non-finite values: BGK needs a positive viscosity.
pub fn check_tau(tau: f64) -> Result<()> {
    if !(tau.is_finite() && tau > 0.5) {
        return Err(invalid("tau", tau, "BGK needs tau > 1/2 (nu = (tau - 1/2)/3 must be positive)"));
    }
    Ok(())
}

/// Rejects a uniform body force with a non-finite component.
pub fn check_force(force: [f64; 3]) -> Result<()> {
    if force.iter().any(|f| !f.is_finite()) {
        return Err(invalid("force", format!("{force:?}"), "must be finite"));
    }
    Ok(())
}

/// Mach number above which set-up warns (BGK loses accuracy and stability).
pub const MACH_WARN: f64 = 0.3;

/// A warning at set-up, if `u` exceeds [`MACH_WARN`].
pub fn mach_warning(field: &str, u: [f64; 3]) -> Option<String> {
    let m = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt() / CS;
    // Mach 0.3 itself is allowed: `0.3 * c_s` given as a velocity can come
    // back from the square root an ulp above 0.3.
    (m > MACH_WARN * (1.0 + 1e-12))
        .then(|| format!("warning: {field} has Mach {m:.3} > {MACH_WARN}: compressibility error grows as Ma^2"))
}

/// Collision operator of a grid. Patches inherit the coarse grid's.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Collision {
    /// Single relaxation time (paper eq. 6), `omega = 1/tau`.
    #[default]
    Bgk,
    /// Two relaxation times (Ginzburg): the symmetric part of `f - f^eq`
    /// relaxes with `omega+ = 1/tau` (viscosity), the antisymmetric part with
    /// `omega-` fixed by the "magic" parameter
    /// `Lambda = (1/omega+ - 1/2)(1/omega- - 1/2)`. `Lambda = 3/16` puts
    /// half-way bounce-back walls exactly mid-link for Poiseuille flow;
    /// `Lambda = 1/4` is the most stable choice.
    Trt {
        /// `Lambda`, positive.
        magic: f64,
    },
    /// Regularised BGK (Latt and Chopard 2006): before relaxing, `f - f^eq`
    /// is replaced by its projection on the second-order Hermite moments
    /// (`Pi_neq`), which removes the non-hydrodynamic ("ghost") modes.
    Regularized,
}

impl Collision {
    /// `omega-` of TRT for `omega+`; `omega+` itself for the other models.
    pub fn omega_minus(&self, omega_plus: f64) -> f64 {
        match *self {
            Collision::Trt { magic } => 1.0 / (0.5 + magic / (1.0 / omega_plus - 0.5)),
            _ => omega_plus,
        }
    }
    /// Short name.
    pub fn name(&self) -> &'static str {
        match self {
            Collision::Bgk => "BGK",
            Collision::Trt { .. } => "TRT",
            Collision::Regularized => "regularised BGK",
        }
    }
}

/// Everything that fixes a grid: size, placement, relaxation, force, faces.
#[derive(Clone, Debug, PartialEq)]
pub struct GridSpec {
    /// Cells per axis.
    pub dims: Dims,
    /// Position of cell (0,0,0) in domain (coarse-lattice) units. Default `[0; 3]`.
    pub origin: [f64; 3],
    /// Cell spacing in domain units: 1 for the coarse grid, `1/n` for a patch.
    pub spacing: f64,
    /// BGK relaxation time in this grid's lattice units; `nu = (tau - 1/2)/3`.
    pub tau: f64,
    /// Uniform body force per unit volume, this grid's lattice units.
    pub force: [f64; 3],
    /// Face boundary conditions.
    pub boundaries: Boundaries,
    /// Collision operator (default BGK).
    pub collision: Collision,
}

impl GridSpec {
    /// A coarse grid at the origin with spacing 1.
    pub fn new(dims: Dims, tau: f64, boundaries: Boundaries) -> Self {
        Self { dims, origin: [0.0; 3], spacing: 1.0, tau, force: [0.0; 3], boundaries, collision: Collision::Bgk }
    }
    /// Builder: collision operator.
    pub fn with_collision(mut self, collision: Collision) -> Self {
        self.collision = collision;
        self
    }
    /// Builder: uniform body force.
    pub fn with_force(mut self, force: [f64; 3]) -> Self {
        self.force = force;
        self
    }
    /// Kinematic viscosity in this grid's lattice units (eq. 9).
    pub fn viscosity(&self) -> f64 {
        Self::viscosity_from_tau(self.tau)
    }
    /// The relaxation time of kinematic viscosity `nu` (lattice units):
    /// `tau = 3 nu + 1/2` (eq. 9).
    pub fn tau_from_viscosity(nu: f64) -> f64 {
        3.0 * nu + 0.5
    }
    /// The kinematic viscosity of relaxation time `tau`: `nu = (tau - 1/2)/3`
    /// (eq. 9), the inverse of [`GridSpec::tau_from_viscosity`].
    pub fn viscosity_from_tau(tau: f64) -> f64 {
        (tau - 0.5) / 3.0
    }
    /// Bytes of device memory for `q` populations of `real_bytes` each,
    /// two buffers, plus one flag byte per cell.
    pub fn bytes(&self, q: usize, real_bytes: usize) -> u128 {
        self.dims.cells() as u128 * (2 * q * real_bytes + 1) as u128
    }
    /// Checks every field; `q` and `real_bytes` size the memory check.
    pub fn validate(&self, q: usize, real_bytes: usize, d: usize) -> Result<()> {
        let Dims { nx, ny, nz } = self.dims;
        let bytes = || self.bytes(q, real_bytes);
        let size_err = |reason: String| {
            let b = self.dims.arr().iter().map(|&v| v as u128).product::<u128>() * (2 * q * real_bytes + 1) as u128;
            LbmError::GridSize { dims: self.dims.arr(), bytes: b, gib: b as f64 / (1u128 << 30) as f64, reason }
        };
        if nx == 0 || ny == 0 || nz == 0 {
            return Err(size_err("every dimension must be at least 1".into()));
        }
        if nx.checked_mul(ny).and_then(|v| v.checked_mul(nz)).is_none_or(|c| c > u32::MAX as usize) {
            return Err(size_err(format!("more than {} cells", u32::MAX)));
        }
        if bytes() > MAX_GRID_BYTES {
            return Err(size_err(format!("over the limit of {} bytes", MAX_GRID_BYTES)));
        }
        if d == 2 && nz != 1 {
            return Err(invalid("dims.z", nz, "a 2-D lattice needs nz = 1"));
        }
        check_tau(self.tau)?;
        if let Collision::Trt { magic } = self.collision
            && !(magic.is_finite() && magic > 0.0)
        {
            return Err(invalid("collision.magic", magic, "the TRT magic parameter must be positive"));
        }
        if !(self.spacing.is_finite() && self.spacing > 0.0) {
            return Err(invalid("spacing", self.spacing, "must be positive"));
        }
        check_force(self.force)?;
        self.boundaries.validate(self.dims)
    }
}

/// What a cell is. Stored as one byte per cell.
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum CellKind {
    /// Ordinary fluid node.
    #[default]
    Fluid = 0,
    /// Static solid (bounce-back), not part of a named obstacle.
    Wall = 1,
    /// Solid node of an obstacle (see [`crate::geometry::Geometry::solid_id`]).
    Obstacle = 2,
    /// Velocity-inlet node.
    Inlet = 3,
    /// Outflow node (zero-gradient or fixed density).
    Outlet = 4,
}

impl CellKind {
    /// True for nodes that carry no fluid.
    #[inline(always)]
    pub const fn is_solid(self) -> bool {
        matches!(self, CellKind::Wall | CellKind::Obstacle)
    }
    /// From the stored byte.
    #[inline(always)]
    pub const fn from_u8(v: u8) -> Self {
        match v {
            1 => CellKind::Wall,
            2 => CellKind::Obstacle,
            3 => CellKind::Inlet,
            4 => CellKind::Outlet,
            _ => CellKind::Fluid,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_channel_with_an_inlet_facing_a_pressure_outlet_has_a_quarter_wave_mode() {
        let b = Boundaries::periodic()
            .with(Face::XMin, FaceBc::inlet([0.05, 0.0, 0.0]))
            .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 });
        let spec = |dims, b| GridSpec::new(dims, GridSpec::tau_from_viscosity(0.05 * 8.0 / 300.0), b);
        let c = spec(Dims::new(64, 32, 32), b).channel_acoustics().expect("a channel");
        // 4 L c_s / (c_s^2 - U^2) = 4 * 64 * 0.57735 / (1/3 - 0.0025) = 446.756 steps.
        println!("{c:?}");
        assert_eq!((c.inlet, c.outlet, c.length), (Face::XMin, Face::XMax, 64.0));
        assert!((c.period - 446.7557).abs() < 1e-3, "{}", c.period);
        // nu k^2 with k = 2 pi / 256 and nu = 1/750: 1.246e6 steps.
        assert!((c.decay / 1.2453e6 - 1.0).abs() < 1e-3, "{}", c.decay);
        // Reversed, and on another axis.
        let r = Boundaries::periodic()
            .with(Face::YMax, FaceBc::inlet([0.0, -0.05, 0.0]))
            .with(Face::YMin, FaceBc::PressureOutlet { rho: 1.0 });
        let c = spec(Dims::new(8, 64, 8), r).channel_acoustics().expect("a channel along y");
        assert_eq!((c.inlet, c.outlet), (Face::YMax, Face::YMin));
        assert!((c.period - 446.7557).abs() < 1e-3);
        // A zero-gradient outflow, or no outlet, is not a quarter-wave channel.
        let o = b.with(Face::XMax, FaceBc::Outflow);
        assert_eq!(spec(Dims::new(64, 32, 32), o).channel_acoustics(), None);
        assert_eq!(spec(Dims::new(8, 8, 8), Boundaries::closed()).channel_acoustics(), None);
    }

    #[test]
    fn the_ramp_spectrum_is_one_for_a_sudden_start_and_zero_at_half_odd_periods() {
        let p = 400.0;
        assert!((ramp_ringing(0.0, p) - 1.0).abs() < 1e-15);
        // T = P / 2: the 0/0 of the fundamental, pi / 4.
        assert!((ramp_ringing(0.5 * p, p) - std::f64::consts::FRAC_PI_4).abs() < 1e-9);
        for k in 1..6 {
            let r = ramp_ringing((k as f64 + 0.5) * p, p);
            assert!(r < 1e-12, "T = {k}.5 P: {r}");
        }
        // Between the zeros, the sidelobe of the fundamental at T = 2 P: 1 / 15.
        assert!((ramp_ringing(2.0 * p, p) - 1.0 / 15.0).abs() < 1e-12);
        // The quiet ramp with the period misjudged by 3 %, against 1.5 periods.
        let (quiet, short) = (ramp_ringing(QUIET_RAMP_PERIODS * 1.03 * p, p), ramp_ringing(1.5 * 1.03 * p, p));
        println!("3 % off: 2.5 periods leave {quiet:.4}, 1.5 periods {short:.4}");
        assert!(quiet < 0.6 * short && quiet < 0.01);
    }
}
