//! Velocity sets. One table per lattice holds the velocities, weights and
//! opposites; the CPU code and the WGSL constants are both taken from it.

/// Largest number of velocities of any lattice here (D3Q19); per-cell
/// scratch arrays have this length.
pub const MAX_Q: usize = 19;

/// A discrete velocity set (DdQq).
pub trait Lattice: Copy + Send + Sync + std::fmt::Debug + Default + 'static {
    /// Name, e.g. `"D3Q19"`.
    const NAME: &'static str;
    /// Spatial dimension (2 or 3). A 2-D lattice runs on grids with `nz = 1`.
    const D: usize;
    /// Number of velocities.
    const Q: usize;
    /// Velocities `e_i` in lattice units; `E[0]` is the rest velocity.
    const E: &'static [[i32; 3]];
    /// Weights `w_i`, summing to 1.
    const W: &'static [f64];
    /// `OPP[i]` is the index of `-e_i`.
    const OPP: &'static [usize];
    /// Squared lattice speed of sound.
    const CS2: f64 = 1.0 / 3.0;
}

/// D3Q19: rest, 6 axis and 12 edge directions (paper Fig. 8). Production lattice.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct D3Q19;

/// D2Q9: the 2-D lattice, used for validation cases (lid-driven cavity, Taylor-Green).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct D2Q9;

const W0_19: f64 = 1.0 / 3.0;
const WA_19: f64 = 1.0 / 18.0;
const WE_19: f64 = 1.0 / 36.0;

impl Lattice for D3Q19 {
    const NAME: &'static str = "D3Q19";
    const D: usize = 3;
    const Q: usize = 19;
    // Opposite pairs sit next to each other: OPP[i] = i ^ 1 pattern shifted by the rest.
    const E: &'static [[i32; 3]] = &[
        [0, 0, 0],
        [1, 0, 0],
        [-1, 0, 0],
        [0, 1, 0],
        [0, -1, 0],
        [0, 0, 1],
        [0, 0, -1],
        [1, 1, 0],
        [-1, -1, 0],
        [1, -1, 0],
        [-1, 1, 0],
        [1, 0, 1],
        [-1, 0, -1],
        [1, 0, -1],
        [-1, 0, 1],
        [0, 1, 1],
        [0, -1, -1],
        [0, 1, -1],
        [0, -1, 1],
    ];
    const W: &'static [f64] = &[
        W0_19, WA_19, WA_19, WA_19, WA_19, WA_19, WA_19, WE_19, WE_19, WE_19, WE_19, WE_19, WE_19, WE_19, WE_19, WE_19,
        WE_19, WE_19, WE_19,
    ];
    const OPP: &'static [usize] = &[0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15, 18, 17];
}

impl Lattice for D2Q9 {
    const NAME: &'static str = "D2Q9";
    const D: usize = 2;
    const Q: usize = 9;
    const E: &'static [[i32; 3]] =
        &[[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [1, 1, 0], [-1, -1, 0], [1, -1, 0], [-1, 1, 0]];
    const W: &'static [f64] =
        &[4.0 / 9.0, 1.0 / 9.0, 1.0 / 9.0, 1.0 / 9.0, 1.0 / 9.0, 1.0 / 36.0, 1.0 / 36.0, 1.0 / 36.0, 1.0 / 36.0];
    const OPP: &'static [usize] = &[0, 2, 1, 4, 3, 6, 5, 8, 7];
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check<L: Lattice>() {
        assert_eq!(L::E.len(), L::Q);
        assert_eq!(L::W.len(), L::Q);
        assert_eq!(L::OPP.len(), L::Q);
        let wsum: f64 = L::W.iter().sum();
        assert!((wsum - 1.0).abs() < 1e-15, "{} weights sum to {wsum}", L::NAME);
        for i in 0..L::Q {
            let o = L::OPP[i];
            for d in 0..3 {
                assert_eq!(L::E[o][d], -L::E[i][d], "{} opp of {i}", L::NAME);
            }
            assert_eq!(L::W[o], L::W[i]);
            if L::D == 2 {
                assert_eq!(L::E[i][2], 0);
            }
        }
        // Isotropy: sum w e_a e_b = cs2 delta_ab; sum w e_a = 0.
        for a in 0..L::D {
            let m1: f64 = (0..L::Q).map(|i| L::W[i] * L::E[i][a] as f64).sum();
            assert!(m1.abs() < 1e-15);
            for b in 0..L::D {
                let m2: f64 = (0..L::Q).map(|i| L::W[i] * (L::E[i][a] * L::E[i][b]) as f64).sum();
                let want = if a == b { L::CS2 } else { 0.0 };
                assert!((m2 - want).abs() < 1e-15, "{} m2[{a}{b}] = {m2}", L::NAME);
            }
        }
    }

    #[test]
    fn tables_are_consistent() {
        check::<D3Q19>();
        check::<D2Q9>();
    }
}
