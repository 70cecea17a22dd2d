//! Small 3-vector and rotation helpers on `[f64; 3]`, shared by the shapes,
//! the meshes and the renderer.

/// `a + b`.
#[inline]
pub fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
/// `a - b`.
#[inline]
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// `s a`.
#[inline]
pub fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
/// `a . b`.
#[inline]
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// `a x b`.
#[inline]
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
/// `|a|`.
#[inline]
pub fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
/// `a / |a|` (the zero vector stays zero).
#[inline]
pub fn normalize(a: [f64; 3]) -> [f64; 3] {
    let l = norm(a);
    if l > 0.0 { a.map(|v| v / l) } else { a }
}
/// The point `o + t d` of a ray.
#[inline]
pub fn at(o: [f64; 3], d: [f64; 3], t: f64) -> [f64; 3] {
    [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]]
}

/// Distance from `p` to the line through `q` along the unit vector `w`.
#[inline]
pub fn distance_to_line(p: [f64; 3], q: [f64; 3], w: [f64; 3]) -> f64 {
    let d = sub(p, q);
    norm(sub(d, scale(w, dot(d, w))))
}
/// The eight corners of the box `lo..hi` (corner `k` takes `hi` on axis
/// `i` where bit `i` of `k` is set).
pub fn box_corners(lo: [f64; 3], hi: [f64; 3]) -> [[f64; 3]; 8] {
    std::array::from_fn(|k| std::array::from_fn(|i| if k >> i & 1 == 1 { hi[i] } else { lo[i] }))
}

/// A proper rotation, as its matrix (rows): `apply(v) = M v`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rotation {
    /// Row-major matrix.
    pub m: [[f64; 3]; 3],
}

impl Default for Rotation {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Rotation {
    /// No rotation.
    pub const IDENTITY: Rotation = Rotation { m: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] };

    /// Right-handed rotation by `angle` radians about `axis` (normalised here;
    /// a zero axis gives the identity).
    pub fn about_axis(axis: [f64; 3], angle: f64) -> Self {
        let [x, y, z] = normalize(axis);
        if x == 0.0 && y == 0.0 && z == 0.0 {
            return Self::IDENTITY;
        }
        let (s, c) = angle.sin_cos();
        let k = 1.0 - c;
        Rotation {
            m: [
                [c + x * x * k, x * y * k - z * s, x * z * k + y * s],
                [y * x * k + z * s, c + y * y * k, y * z * k - x * s],
                [z * x * k - y * s, z * y * k + x * s, c + z * z * k],
            ],
        }
    }
    /// Turns `degrees[0]` about x, then `degrees[1]` about y, then
    /// `degrees[2]` about z (fixed axes): the scene's `rotation = [rx, ry, rz]`.
    pub fn from_degrees_xyz(degrees: [f64; 3]) -> Self {
        let r = |a: usize| {
            let mut e = [0.0; 3];
            e[a] = 1.0;
            Self::about_axis(e, degrees[a].to_radians())
        };
        r(2).then_after(&r(1)).then_after(&r(0))
    }
    /// `self` applied after `first`: the matrix product `self * first`.
    pub fn then_after(&self, first: &Rotation) -> Rotation {
        let (a, b) = (&self.m, &first.m);
        Rotation { m: std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum())) }
    }
    /// `M v`.
    #[inline]
    pub fn apply(&self, v: [f64; 3]) -> [f64; 3] {
        let m = &self.m;
        [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
    }
    /// `M^T v`, the inverse rotation.
    #[inline]
    pub fn apply_inverse(&self, v: [f64; 3]) -> [f64; 3] {
        let m = &self.m;
        std::array::from_fn(|j| m[0][j] * v[0] + m[1][j] * v[1] + m[2][j] * v[2])
    }
    /// `p` turned about `pivot`.
    #[inline]
    pub fn about(&self, pivot: [f64; 3], p: [f64; 3]) -> [f64; 3] {
        add(pivot, self.apply(sub(p, pivot)))
    }
    /// True if no entry differs from the identity's by more than `1e-12`.
    pub fn is_identity(&self) -> bool {
        (0..3).all(|i| (0..3).all(|j| (self.m[i][j] - if i == j { 1.0 } else { 0.0 }).abs() <= 1e-12))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotations_turn_the_way_the_right_hand_rule_says() {
        let r = Rotation::about_axis([0.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2);
        let v = r.apply([1.0, 0.0, 0.0]);
        assert!((v[0]).abs() < 1e-15 && (v[1] - 1.0).abs() < 1e-15, "{v:?}");
        let back = r.apply_inverse(v);
        assert!((back[0] - 1.0).abs() < 1e-15 && back[1].abs() < 1e-15, "{back:?}");
        // x by 90 then y by 90: e_y -> e_z -> e_x.
        let xy = Rotation::from_degrees_xyz([90.0, 90.0, 0.0]).apply([0.0, 1.0, 0.0]);
        assert!((xy[0] - 1.0).abs() < 1e-15 && xy[1].abs() < 1e-15 && xy[2].abs() < 1e-15, "{xy:?}");
        assert!(Rotation::from_degrees_xyz([0.0; 3]).is_identity());
    }
}
