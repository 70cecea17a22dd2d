//! What the CPU-vs-GPU conformance files share: stated tolerances, the
//! element-wise comparison that prints its largest differences, and a
//! seeded generator.

/// A stated tolerance: `|x - y| <= max(rel * |x + y|, abs)`.
#[derive(Clone, Copy, Debug)]
pub struct Tol {
    /// Absolute part.
    pub abs: f64,
    /// Relative part, against `|x + y|`.
    pub rel: f64,
    /// Why this bound.
    pub why: &'static str,
}

/// Compares `got` with `want` element by element and prints the largest
/// differences; a NaN anywhere fails.
pub fn compare(what: &str, got: &[f32], want: &[f32], tol: Tol) {
    compare_with(what, got, want, tol, false);
}

/// As [`compare`], but a NaN in both at the same index counts as equal
/// (for states that plant a NaN on purpose).
pub fn compare_nan_equal(what: &str, got: &[f32], want: &[f32], tol: Tol) {
    compare_with(what, got, want, tol, true);
}

fn compare_with(what: &str, got: &[f32], want: &[f32], tol: Tol, nan_equal: bool) {
    assert_eq!(got.len(), want.len(), "{what}: lengths differ");
    let (mut max_abs, mut at_abs, mut max_rel, mut bad) = (0.0f64, 0, 0.0f64, None);
    for (i, (&x, &y)) in got.iter().zip(want).enumerate() {
        let (x, y) = (x as f64, y as f64);
        if nan_equal && x.is_nan() && y.is_nan() || x == y {
            continue;
        }
        let d = (x - y).abs();
        let s = (x + y).abs();
        if d > max_abs || d.is_nan() {
            max_abs = d;
            at_abs = i;
        }
        if s > 0.0 {
            max_rel = max_rel.max(d / s);
        }
        if (d.is_nan() || d > (tol.rel * s).max(tol.abs)) && bad.is_none() {
            bad = Some((i, x, y));
        }
    }
    println!(
        "{what}: max abs diff {max_abs:.3e} (at {at_abs}), max rel diff {max_rel:.3e}; \
         tolerance abs {:.1e} rel {:.1e} ({})",
        tol.abs, tol.rel, tol.why
    );
    if let Some((i, x, y)) = bad {
        panic!("{what}[{i}]: got {x:e}, want {y:e}, |diff| {:e} outside tolerance {tol:?}", (x - y).abs());
    }
}

/// SplitMix64: a small seeded generator, so every run sees the same states.
pub struct Rng(pub u64);

impl Rng {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [-1, 1).
    pub fn sym(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}
