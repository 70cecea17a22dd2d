//! The analytic solutions the studies and the validation tests measure the
//! solver against, in lattice units of the grid they run on: the decaying
//! shear wave, the Taylor-Green vortex, the force-driven channel
//! (Poiseuille) and circular Couette flow. `lbm accuracy` builds its reference cases from them
//! (`accuracy::Setup`), and `tests/validation.rs` checks the single-grid
//! solver on them.
//!
//! Positions are node coordinates of the grid (node `i` at `x = i`); `nu` is
//! the kinematic viscosity, `(tau - 1/2) / 3` for BGK.

use std::f64::consts::PI;

/// A shear wave `u = u0 exp(-nu k^2 t) sin(k x)`, the velocity across the
/// wave vector (a shear mode has no convective term, so this is exact for
/// the incompressible Navier-Stokes equations at any amplitude).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShearWave {
    /// Amplitude at `t = 0`.
    pub u0: f64,
    /// Wave number, `2 pi / wavelength`.
    pub k: f64,
    /// Kinematic viscosity.
    pub nu: f64,
}

impl ShearWave {
    /// A wave of amplitude `u0` and `wavelength` nodes in a fluid of viscosity `nu`.
    pub fn new(u0: f64, wavelength: f64, nu: f64) -> ShearWave {
        ShearWave { u0, k: 2.0 * PI / wavelength, nu }
    }

    /// Decay rate of the amplitude, `nu k^2`.
    pub fn decay_rate(&self) -> f64 {
        self.nu * self.k * self.k
    }

    /// The velocity across the wave at coordinate `x` along the wave vector, after time `t`.
    pub fn velocity(&self, x: f64, t: f64) -> f64 {
        let a = self.u0 * (-self.decay_rate() * t).exp();
        a * (self.k * x).sin()
    }
}

/// The 2-D Taylor-Green vortex, `u = u0 exp(-2 nu k^2 t) (-cos kx sin ky,
/// sin kx cos ky, 0)`, with its pressure as density (extruded along z in 3-D).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaylorGreen {
    /// Velocity amplitude at `t = 0`.
    pub u0: f64,
    /// Wave number, `2 pi / wavelength`, the same along x and y.
    pub k: f64,
    /// Kinematic viscosity.
    pub nu: f64,
}

impl TaylorGreen {
    /// A vortex of amplitude `u0` and period `wavelength` nodes in x and y, viscosity `nu`.
    pub fn new(u0: f64, wavelength: f64, nu: f64) -> TaylorGreen {
        TaylorGreen { u0, k: 2.0 * PI / wavelength, nu }
    }

    /// Decay rate of the velocity amplitude, `2 nu k^2`.
    pub fn decay_rate(&self) -> f64 {
        2.0 * self.nu * self.k * self.k
    }

    /// Velocity amplitude after time `t`.
    fn amplitude(&self, t: f64) -> f64 {
        self.u0 * (-self.decay_rate() * t).exp()
    }

    /// The velocity at `(x, y)` after time `t`.
    pub fn velocity(&self, x: f64, y: f64, t: f64) -> [f64; 3] {
        let a = self.amplitude(t);
        let (x, y) = (self.k * x, self.k * y);
        [-a * x.cos() * y.sin(), a * x.sin() * y.cos(), 0.0]
    }

    /// The density at `(x, y)` after time `t`: the vortex's pressure
    /// `p = -rho a^2 / 4 (cos 2kx + cos 2ky)` as density (`c_s^2 = 1/3`) about 1.
    pub fn density(&self, x: f64, y: f64, t: f64) -> f64 {
        let a = self.amplitude(t);
        let (x, y) = (self.k * x, self.k * y);
        1.0 - 0.75 * a * a * ((2.0 * x).cos() + (2.0 * y).cos())
    }
}

/// Steady force-driven flow between two half-way bounce-back walls at
/// `y = -1/2` and `y = width - 1/2`: the parabola `u_x = F / (2 nu) (y +
/// 1/2)(width - 1/2 - y)`, which the lattice reproduces up to its
/// second-order error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Poiseuille {
    /// Distance between the walls (nodes across the channel).
    pub width: f64,
    /// Kinematic viscosity.
    pub nu: f64,
    /// Body force per unit volume along x.
    pub force: f64,
}

impl Poiseuille {
    /// The channel whose centreline velocity is `umax`: `F = 8 nu umax / width^2`.
    pub fn with_centreline(width: f64, nu: f64, umax: f64) -> Poiseuille {
        Poiseuille { width, nu, force: 8.0 * nu * umax / (width * width) }
    }

    /// The velocity along the channel at node coordinate `y` across it.
    pub fn velocity(&self, y: f64) -> f64 {
        self.force / (2.0 * self.nu) * (y + 0.5) * (self.width - 0.5 - y)
    }
}

/// Steady circular Couette flow between an inner cylinder of radius `r1`
/// turning at `omega` and a fixed outer one of radius `r2`: the azimuthal
/// velocity `u(r) = A r + B / r` with `A = -omega r1^2 / (r2^2 - r1^2)` and
/// `B = omega r1^2 r2^2 / (r2^2 - r1^2)` (exact for the incompressible
/// Navier-Stokes equations; no radial velocity).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Couette {
    /// Inner radius.
    pub r1: f64,
    /// Outer radius.
    pub r2: f64,
    /// Angular velocity of the inner cylinder.
    pub omega: f64,
}

impl Couette {
    /// The azimuthal velocity at distance `r` from the axis.
    pub fn velocity(&self, r: f64) -> f64 {
        let d = self.r2 * self.r2 - self.r1 * self.r1;
        let a = -self.omega * self.r1 * self.r1 / d;
        let b = self.omega * self.r1 * self.r1 * self.r2 * self.r2 / d;
        a * r + b / r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn couette_moves_with_both_walls_and_solves_the_azimuthal_equation() {
        let c = Couette { r1: 8.0, r2: 24.0, omega: 0.002 };
        assert!((c.velocity(8.0) - 0.016).abs() < 1e-15);
        assert!(c.velocity(24.0).abs() < 1e-15);
        // u'' + u'/r - u/r^2 = 0, by central differences (exact to h^2).
        let (r, h) = (13.7, 1e-3);
        let (um, u0, up) = (c.velocity(r - h), c.velocity(r), c.velocity(r + h));
        let res = (up - 2.0 * u0 + um) / (h * h) + (up - um) / (2.0 * h * r) - u0 / (r * r);
        assert!(res.abs() < 1e-8, "residual {res}");
    }

    #[test]
    fn poiseuille_solves_the_steady_momentum_equation_with_no_slip_at_the_walls() {
        let p = Poiseuille::with_centreline(16.0, 0.1, 0.02);
        // nu u'' = -F; a parabola's second difference is exact.
        let (y, h) = (5.3, 0.25);
        let d2 = (p.velocity(y + h) - 2.0 * p.velocity(y) + p.velocity(y - h)) / (h * h);
        assert!((p.nu * d2 + p.force).abs() < 1e-12 * p.force);
        assert_eq!(p.velocity(-0.5), 0.0);
        assert!(p.velocity(15.5).abs() < 1e-15);
        assert!((p.velocity(7.5) / 0.02 - 1.0).abs() < 1e-12);
    }

    #[test]
    fn waves_start_at_their_amplitude_and_decay_at_their_rate() {
        let (sw, tg) = (ShearWave::new(0.01, 32.0, 0.1), TaylorGreen::new(0.01, 48.0, 0.1));
        assert_eq!(sw.velocity(8.0, 0.0), 0.01 * (sw.k * 8.0).sin());
        let t = 1.0 / sw.decay_rate();
        assert!((sw.velocity(8.0, t) / sw.velocity(8.0, 0.0) - (-1.0f64).exp()).abs() < 1e-14);
        let (x, y) = (3.0, 5.0);
        let u = tg.velocity(x, y, 0.0);
        assert_eq!(u[0], -0.01 * (tg.k * x).cos() * (tg.k * y).sin());
        let later = tg.velocity(x, y, 1.0 / tg.decay_rate());
        assert!((later[1] / u[1] - (-1.0f64).exp()).abs() < 1e-14);
        // The density deviation goes as the square of the amplitude.
        let (d0, d1) = (tg.density(x, y, 0.0) - 1.0, tg.density(x, y, 1.0 / tg.decay_rate()) - 1.0);
        assert!((d1 / d0 - (-2.0f64).exp()).abs() < 1e-12);
    }
}
