//! Solid shapes: the inside test the voxeliser uses on every grid, bounds,
//! rigid moves, and the first ray hit the renderer shades.

use std::sync::Arc;

use super::mesh::TriMesh;
use super::vec3::{Rotation, add, at, box_corners, cross, distance_to_line, dot, norm, normalize, scale, sub};

/// Shape of an obstacle or a smoke source, in domain (coarse-lattice) units.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// Sphere: a node is solid if its distance to `center` is at most `radius`.
    Sphere {
        /// Centre.
        center: [f64; 3],
        /// Radius.
        radius: f64,
    },
    /// Axis-aligned box: a node is solid if `min <= p <= max` on every axis.
    Cuboid {
        /// Lower corner.
        min: [f64; 3],
        /// Upper corner.
        max: [f64; 3],
    },
    /// A box turned by `rotation` about its centre: `p` is inside if
    /// `|(R^T (p - center))_a| <= half[a]` on every axis.
    OrientedBox {
        /// Centre.
        center: [f64; 3],
        /// Half the edge lengths, in the box's own axes.
        half: [f64; 3],
        /// Box axes to domain axes.
        rotation: Rotation,
    },
    /// Solid circular cylinder with flat ends: the points within `radius`
    /// of the axis from `a` to `b` whose projection on the axis lies between
    /// the two. A cylinder that spans the domain has its ends outside it.
    Cylinder {
        /// Centre of one end.
        a: [f64; 3],
        /// Centre of the other end.
        b: [f64; 3],
        /// Radius.
        radius: f64,
    },
    /// Capsule: the points within `radius` of the segment from `a` to `b`.
    Capsule {
        /// One end of the segment.
        a: [f64; 3],
        /// The other end.
        b: [f64; 3],
        /// Radius.
        radius: f64,
    },
    /// Tube (a hollow cylinder, e.g. a pipe wall or the outer cylinder of a
    /// Couette cell): the points whose projection on the axis from `a` to
    /// `b` lies between the two and whose distance to the axis is between
    /// `inner` and `outer`. The hole is fluid.
    Tube {
        /// Centre of one end.
        a: [f64; 3],
        /// Centre of the other end.
        b: [f64; 3],
        /// Radius of the hole.
        inner: f64,
        /// Outer radius.
        outer: f64,
    },
    /// A closed triangle mesh (already scaled, turned and placed).
    Mesh(Arc<TriMesh>),
}

/// Where `p` projects on the segment `a -> b`: the parameter `s` (0 at `a`,
/// 1 at `b`) and the squared distance from `p` to the axis line.
#[inline]
fn axis_coords(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> (f64, f64) {
    let w = sub(b, a);
    let ww = dot(w, w);
    let ap = sub(p, a);
    let s = if ww > 0.0 { dot(ap, w) / ww } else { 0.0 };
    let r = sub(ap, scale(w, s));
    (s, dot(r, r))
}

impl Shape {
    /// True if the point `p` (domain units) is inside.
    #[inline]
    pub fn contains(&self, p: [f64; 3]) -> bool {
        match self {
            Shape::Sphere { center, radius } => {
                let d = sub(p, *center);
                dot(d, d) <= radius * radius
            }
            Shape::Cuboid { min, max } => (0..3).all(|a| p[a] >= min[a] && p[a] <= max[a]),
            Shape::OrientedBox { center, half, rotation } => {
                let l = rotation.apply_inverse(sub(p, *center));
                (0..3).all(|a| l[a].abs() <= half[a])
            }
            Shape::Cylinder { a, b, radius } => {
                let (s, d2) = axis_coords(p, *a, *b);
                (0.0..=1.0).contains(&s) && d2 <= radius * radius
            }
            Shape::Tube { a, b, inner, outer } => {
                let (s, d2) = axis_coords(p, *a, *b);
                (0.0..=1.0).contains(&s) && d2 <= outer * outer && d2 >= inner * inner
            }
            Shape::Capsule { a, b, radius } => {
                let (s, _) = axis_coords(p, *a, *b);
                let c = add(*a, scale(sub(*b, *a), s.clamp(0.0, 1.0)));
                let d = sub(p, c);
                dot(d, d) <= radius * radius
            }
            Shape::Mesh(m) => m.contains(p),
        }
    }

    /// Axis-aligned bounding box `(min, max)`.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        match self {
            Shape::Sphere { center, radius } => (center.map(|c| c - radius), center.map(|c| c + radius)),
            Shape::Cuboid { min, max } => (*min, *max),
            Shape::OrientedBox { center, half, rotation } => {
                // Half extent along domain axis i: sum_j |R_ij| half_j.
                let m = &rotation.m;
                let e: [f64; 3] = std::array::from_fn(|i| (0..3).map(|j| m[i][j].abs() * half[j]).sum());
                (sub(*center, e), add(*center, e))
            }
            Shape::Cylinder { a, b, radius } | Shape::Tube { a, b, outer: radius, .. } => {
                // The end discs: along axis i a disc of radius r reaches
                // r sqrt(1 - w_i^2) from its centre (w the unit axis).
                let w = normalize(sub(*b, *a));
                let e: [f64; 3] = std::array::from_fn(|i| radius * (1.0 - w[i] * w[i]).max(0.0).sqrt());
                (std::array::from_fn(|i| a[i].min(b[i]) - e[i]), std::array::from_fn(|i| a[i].max(b[i]) + e[i]))
            }
            Shape::Capsule { a, b, radius } => {
                (std::array::from_fn(|i| a[i].min(b[i]) - radius), std::array::from_fn(|i| a[i].max(b[i]) + radius))
            }
            Shape::Mesh(m) => m.bounds(),
        }
    }

    /// The same shape moved by `d`.
    pub fn translated(&self, d: [f64; 3]) -> Shape {
        match self {
            Shape::Sphere { center, radius } => Shape::Sphere { center: add(*center, d), radius: *radius },
            Shape::Cuboid { min, max } => Shape::Cuboid { min: add(*min, d), max: add(*max, d) },
            Shape::OrientedBox { center, half, rotation } => {
                Shape::OrientedBox { center: add(*center, d), half: *half, rotation: *rotation }
            }
            Shape::Cylinder { a, b, radius } => Shape::Cylinder { a: add(*a, d), b: add(*b, d), radius: *radius },
            Shape::Capsule { a, b, radius } => Shape::Capsule { a: add(*a, d), b: add(*b, d), radius: *radius },
            Shape::Tube { a, b, inner, outer } => {
                Shape::Tube { a: add(*a, d), b: add(*b, d), inner: *inner, outer: *outer }
            }
            Shape::Mesh(m) => {
                Shape::Mesh(Arc::new(m.mapped(|v| add(v, d)).expect("a translated closed mesh stays closed")))
            }
        }
    }

    /// The same shape turned by `rotation` about `pivot`. A box becomes an
    /// [`Shape::OrientedBox`] (unless the rotation is the identity); the
    /// other shapes keep their kind.
    pub fn rotated(&self, rotation: &Rotation, pivot: [f64; 3]) -> Shape {
        if rotation.is_identity() {
            return self.clone();
        }
        let turn = |p: [f64; 3]| rotation.about(pivot, p);
        match self {
            Shape::Sphere { center, radius } => Shape::Sphere { center: turn(*center), radius: *radius },
            Shape::Cuboid { min, max } => {
                let c: [f64; 3] = std::array::from_fn(|a| 0.5 * (min[a] + max[a]));
                let half = std::array::from_fn(|a| 0.5 * (max[a] - min[a]));
                Shape::OrientedBox { center: turn(c), half, rotation: *rotation }
            }
            Shape::OrientedBox { center, half, rotation: r0 } => {
                Shape::OrientedBox { center: turn(*center), half: *half, rotation: rotation.then_after(r0) }
            }
            Shape::Cylinder { a, b, radius } => Shape::Cylinder { a: turn(*a), b: turn(*b), radius: *radius },
            Shape::Capsule { a, b, radius } => Shape::Capsule { a: turn(*a), b: turn(*b), radius: *radius },
            Shape::Tube { a, b, inner, outer } => {
                Shape::Tube { a: turn(*a), b: turn(*b), inner: *inner, outer: *outer }
            }
            Shape::Mesh(m) => Shape::Mesh(Arc::new(m.mapped(turn).expect("a turned closed mesh stays closed"))),
        }
    }

    /// Centre of the shape: of its bounding box for a mesh, else its own.
    pub fn center(&self) -> [f64; 3] {
        match self {
            Shape::Sphere { center, .. } | Shape::OrientedBox { center, .. } => *center,
            Shape::Cylinder { a, b, .. } | Shape::Capsule { a, b, .. } | Shape::Tube { a, b, .. } => {
                scale(add(*a, *b), 0.5)
            }
            _ => {
                let (lo, hi) = self.bounds();
                scale(add(lo, hi), 0.5)
            }
        }
    }

    /// The problem with the shape's own sizes, if any (radius positive and
    /// finite, `min <= max`, half sizes non-negative, distinct axis ends).
    pub fn size_problem(&self) -> Option<&'static str> {
        let r_ok = |r: f64| r.is_finite() && r > 0.0;
        match self {
            Shape::Sphere { radius, .. } if !r_ok(*radius) => Some("radius must be positive"),
            Shape::Cuboid { min, max } if (0..3).any(|a| min[a] > max[a] || min[a].is_nan() || max[a].is_nan()) => {
                Some("min <= max on every axis")
            }
            Shape::OrientedBox { half, .. } if !half.iter().all(|h| h.is_finite() && *h >= 0.0) => {
                Some("half sizes must be non-negative")
            }
            Shape::Cylinder { a, b, radius } | Shape::Capsule { a, b, radius } => {
                if !r_ok(*radius) {
                    Some("radius must be positive")
                } else if matches!(self, Shape::Cylinder { .. }) && a == b {
                    Some("the two ends of a cylinder must differ")
                } else {
                    None
                }
            }
            Shape::Tube { a, b, inner, outer } => {
                if !r_ok(*outer) || !inner.is_finite() || *inner < 0.0 || inner >= outer {
                    Some("a tube needs 0 <= inner radius < outer radius")
                } else if a == b {
                    Some("the two ends of a tube must differ")
                } else {
                    None
                }
            }
            _ => None,
        }
    }

    /// The axis (unit) and a point on it of a shape that is unchanged by
    /// any rotation about that line: cylinders, capsules and tubes. A
    /// sphere is unchanged by rotations about any line through its centre
    /// (`None` here; see [`Shape::turns_into_itself`]).
    fn symmetry_axis(&self) -> Option<([f64; 3], [f64; 3])> {
        match self {
            Shape::Cylinder { a, b, .. } | Shape::Capsule { a, b, .. } | Shape::Tube { a, b, .. } => {
                Some((normalize(sub(*b, *a)), *a))
            }
            _ => None,
        }
    }

    /// True if every rotation about the axis `axis` (unit) through `pivot`
    /// maps the shape onto itself, so a body spinning so keeps its cells and
    /// only its wall velocity changes: a sphere about a line through its
    /// centre, a cylinder, capsule or tube about its own axis (to 1e-9 of
    /// the shape's size).
    pub fn turns_into_itself(&self, axis: [f64; 3], pivot: [f64; 3]) -> bool {
        let (lo, hi) = self.bounds();
        let tol = 1e-9 * (1.0 + norm(sub(hi, lo)));
        match self {
            Shape::Sphere { center, .. } => norm(sub(*center, pivot)) <= tol,
            _ => match self.symmetry_axis() {
                Some((w, p0)) => {
                    let parallel = norm(cross(normalize(axis), w)) <= 1e-9;
                    parallel && distance_to_line(p0, pivot, w) <= tol
                }
                None => false,
            },
        }
    }

    /// The largest distance from a point of the shape to the line through
    /// `pivot` along `axis` (unit): exact for spheres, and for cylinders,
    /// capsules and tubes parallel to the line; an upper bound otherwise
    /// (the bounding box's corners). A body spinning about that line moves
    /// no faster than `|omega|` times this.
    pub fn reach_from_line(&self, axis: [f64; 3], pivot: [f64; 3]) -> f64 {
        let w = normalize(axis);
        let off = |p: [f64; 3]| distance_to_line(p, pivot, w);
        match self {
            Shape::Sphere { center, radius } => off(*center) + radius,
            Shape::Cylinder { a, b, radius }
            | Shape::Capsule { a, b, radius }
            | Shape::Tube { a, b, outer: radius, .. } => off(*a).max(off(*b)) + radius,
            _ => {
                let (lo, hi) = self.bounds();
                box_corners(lo, hi).into_iter().map(off).fold(0.0, f64::max)
            }
        }
    }

    /// First hit of the ray `o + t d` (`d` a unit vector, `t > 0`) on the
    /// surface: distance and outward unit normal.
    pub fn ray_hit(&self, o: [f64; 3], d: [f64; 3]) -> Option<(f64, [f64; 3])> {
        match self {
            Shape::Sphere { center, radius } => ray_sphere(o, d, *center, *radius),
            Shape::Cuboid { min, max } => ray_box_normal(o, d, *min, *max),
            Shape::OrientedBox { center, half, rotation } => {
                let lo = rotation.apply_inverse(sub(o, *center));
                let ld = rotation.apply_inverse(d);
                let (t, n) = ray_box_normal(lo, ld, half.map(|h| -h), *half)?;
                Some((t, rotation.apply(n)))
            }
            Shape::Cylinder { a, b, radius } => ray_tube(o, d, *a, *b, 0.0, *radius),
            Shape::Capsule { a, b, radius } => ray_capsule(o, d, *a, *b, *radius),
            Shape::Tube { a, b, inner, outer } => ray_tube(o, d, *a, *b, *inner, *outer),
            Shape::Mesh(m) => m.ray_hit(o, d),
        }
    }
}

fn ray_sphere(o: [f64; 3], d: [f64; 3], center: [f64; 3], radius: f64) -> Option<(f64, [f64; 3])> {
    let oc = sub(o, center);
    let b = dot(oc, d);
    let c = dot(oc, oc) - radius * radius;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    let t = if -b - sq > 0.0 { -b - sq } else { -b + sq };
    (t > 0.0).then(|| (t, normalize(sub(at(o, d, t), center))))
}

/// Entry and exit distances of a ray through an axis-aligned box, if it hits.
pub fn ray_box(o: [f64; 3], d: [f64; 3], lo: [f64; 3], hi: [f64; 3]) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for a in 0..3 {
        if d[a].abs() < 1e-300 {
            if o[a] < lo[a] || o[a] > hi[a] {
                return None;
            }
            continue;
        }
        let (mut ta, mut tb) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t0 = t0.max(ta);
        t1 = t1.min(tb);
    }
    (t0 <= t1).then_some((t0, t1))
}

fn ray_box_normal(o: [f64; 3], d: [f64; 3], min: [f64; 3], max: [f64; 3]) -> Option<(f64, [f64; 3])> {
    let (t0, _) = ray_box(o, d, min, max)?;
    let p = at(o, d, t0);
    let mut nrm = [0.0; 3];
    let mut best = f64::INFINITY;
    for a in 0..3 {
        for (face, sign) in [(min[a], -1.0), (max[a], 1.0)] {
            let e = (p[a] - face).abs();
            if e < best {
                best = e;
                nrm = [0.0; 3];
                nrm[a] = sign;
            }
        }
    }
    Some((t0, nrm))
}

/// A ray `o + t d` in the frame of the axis from `a` to `b`: the axis'
/// length and unit vector, the ray's origin and direction along it
/// (`os`, `ds`) and across it (`operp`, `dperp`).
struct AxisRay {
    len: f64,
    w: [f64; 3],
    os: f64,
    ds: f64,
    operp: [f64; 3],
    dperp: [f64; 3],
}

impl AxisRay {
    fn new(o: [f64; 3], d: [f64; 3], a: [f64; 3], b: [f64; 3]) -> Self {
        let axis = sub(b, a);
        let w = normalize(axis);
        let oa = sub(o, a);
        let (os, ds) = (dot(oa, w), dot(d, w));
        Self { len: dot(axis, axis).sqrt(), w, os, ds, operp: sub(oa, scale(w, os)), dperp: sub(d, scale(w, ds)) }
    }

    /// The crossings of the side `|operp + t dperp| = r` (r > 0) whose
    /// axial coordinate lies in `[0, len]`, with the radial normal times
    /// `sign` (+1 away from the axis, -1 towards it).
    fn side(&self, r: f64, sign: f64, best: &mut Option<(f64, [f64; 3])>) {
        let (qa, qb, qc) =
            (dot(self.dperp, self.dperp), dot(self.operp, self.dperp), dot(self.operp, self.operp) - r * r);
        if qa <= 1e-300 || r <= 0.0 {
            return;
        }
        let disc = qb * qb - qa * qc;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            for t in [(-qb - sq) / qa, (-qb + sq) / qa] {
                if (0.0..=self.len).contains(&(self.os + t * self.ds)) {
                    nearer(best, t, scale(normalize(add(self.operp, scale(self.dperp, t))), sign));
                }
            }
        }
    }
}

/// Keeps the nearer of `best` and the hit at `t > 0` with normal `n`.
fn nearer(best: &mut Option<(f64, [f64; 3])>, t: f64, n: [f64; 3]) {
    if t > 0.0 && best.is_none_or(|(bt, _)| t < bt) {
        *best = Some((t, n));
    }
}

/// First hit on a capsule: its side and the hemispheres at both ends.
fn ray_capsule(o: [f64; 3], d: [f64; 3], a: [f64; 3], b: [f64; 3], r: f64) -> Option<(f64, [f64; 3])> {
    let ray = AxisRay::new(o, d, a, b);
    let mut best = None;
    ray.side(r, 1.0, &mut best);
    for (c, outside) in [(a, -1.0), (b, 1.0)] {
        if let Some((t0, t1)) = ray_sphere_both(o, d, c, r) {
            for t in [t0, t1] {
                let s = ray.os + t * ray.ds;
                let cap = if outside < 0.0 { s <= 0.0 } else { s >= ray.len };
                if cap {
                    nearer(&mut best, t, normalize(sub(at(o, d, t), c)));
                }
            }
        }
    }
    best
}

/// First hit on a tube (a flat-ended cylinder when `inner = 0`): its outer
/// side (normal away from the axis), the side of its hole (normal towards
/// the axis) and its two annular ends. The ray starts outside the solid,
/// so the nearest crossing is an entry.
fn ray_tube(o: [f64; 3], d: [f64; 3], a: [f64; 3], b: [f64; 3], inner: f64, outer: f64) -> Option<(f64, [f64; 3])> {
    let ray = AxisRay::new(o, d, a, b);
    let mut best = None;
    ray.side(outer, 1.0, &mut best);
    ray.side(inner, -1.0, &mut best);
    if ray.ds.abs() > 1e-300 {
        for (s_cap, n) in [(0.0, scale(ray.w, -1.0)), (ray.len, ray.w)] {
            let t = (s_cap - ray.os) / ray.ds;
            let q = add(ray.operp, scale(ray.dperp, t));
            let r2 = dot(q, q);
            if r2 <= outer * outer && r2 >= inner * inner {
                nearer(&mut best, t, n);
            }
        }
    }
    best
}

/// Both roots of a ray and a sphere (entry first), if it meets it.
fn ray_sphere_both(o: [f64; 3], d: [f64; 3], c: [f64; 3], r: f64) -> Option<(f64, f64)> {
    let oc = sub(o, c);
    let b = dot(oc, d);
    let disc = b * b - (dot(oc, oc) - r * r);
    (disc >= 0.0).then(|| (-b - disc.sqrt(), -b + disc.sqrt()))
}

impl std::fmt::Display for Shape {
    /// `sphere at [x, y, z], radius r`, `box [x0, y0, z0] to [x1, y1, z1]`, ...
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = |p: [f64; 3]| format!("[{}, {}, {}]", p[0], p[1], p[2]);
        match self {
            Shape::Sphere { center, radius } => write!(f, "sphere at {}, radius {radius}", v(*center)),
            Shape::Cuboid { min, max } => write!(f, "box {} to {}", v(*min), v(*max)),
            Shape::OrientedBox { center, half, .. } => {
                write!(f, "turned box at {}, half sizes {}", v(*center), v(*half))
            }
            Shape::Cylinder { a, b, radius } => write!(f, "cylinder {} to {}, radius {radius}", v(*a), v(*b)),
            Shape::Capsule { a, b, radius } => write!(f, "capsule {} to {}, radius {radius}", v(*a), v(*b)),
            Shape::Tube { a, b, inner, outer } => {
                write!(f, "tube {} to {}, radii {inner} to {outer}", v(*a), v(*b))
            }
            Shape::Mesh(m) => {
                let (lo, hi) = m.bounds();
                write!(f, "mesh of {} triangles in {} to {}", m.triangles().len(), v(lo), v(hi))
            }
        }
    }
}
