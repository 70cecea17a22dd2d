//! The seeded generator of the unit tests: xorshift64 (13, 7, 17), the top
//! 53 bits as a double. Deterministic, so a failing case reruns as it was.

/// A seeded xorshift64 generator (the seed must not be 0).
pub(crate) struct Rng(pub u64);

impl Rng {
    /// The next value in `[0, 1)`.
    pub(crate) fn unit(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The next value in `[-1, 1)`.
    pub(crate) fn sym(&mut self) -> f64 {
        2.0 * self.unit() - 1.0
    }
}
