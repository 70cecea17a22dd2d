//! Obstacles, their voxelisation on a grid of any resolution, and the pull
//! rule that every backend follows at walls and obstacles.

use std::sync::Arc;

use crate::error::{LbmError, Result, invalid};
use crate::grid::{CellKind, Dims, Face, FaceBc, GridSpec, check_velocity};

/// Shape of an obstacle, in domain (coarse-lattice) units.
#[derive(Clone, Copy, Debug, PartialEq)]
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
}

impl Shape {
    /// True if the point `p` (domain units) is inside.
    #[inline]
    pub fn contains(&self, p: [f64; 3]) -> bool {
        match *self {
            Shape::Sphere { center, radius } => {
                let d: f64 = (0..3).map(|a| (p[a] - center[a]).powi(2)).sum();
                d <= radius * radius
            }
            Shape::Cuboid { min, max } => (0..3).all(|a| p[a] >= min[a] && p[a] <= max[a]),
        }
    }
    /// Axis-aligned bounding box `(min, max)`.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        match *self {
            Shape::Sphere { center, radius } => (center.map(|c| c - radius), center.map(|c| c + radius)),
            Shape::Cuboid { min, max } => (min, max),
        }
    }
    /// The same shape moved by `d`.
    pub fn translated(&self, d: [f64; 3]) -> Shape {
        let add = |p: [f64; 3]| [p[0] + d[0], p[1] + d[1], p[2] + d[2]];
        match *self {
            Shape::Sphere { center, radius } => Shape::Sphere { center: add(center), radius },
            Shape::Cuboid { min, max } => Shape::Cuboid { min: add(min), max: add(max) },
        }
    }
    /// Centre of the shape.
    pub fn center(&self) -> [f64; 3] {
        let (lo, hi) = self.bounds();
        [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0]
    }
}

/// One point of an obstacle's path: at coarse time `t` the shape is
/// displaced by `offset` (domain units) from where it was defined.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Waypoint {
    /// Coarse time.
    pub t: f64,
    /// Displacement of the shape at `t`.
    pub offset: [f64; 3],
}

/// How an obstacle moves. Velocities are in lattice units, i.e. domain
/// units per coarse step, the same on every grid under acoustic scaling.
#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    /// Constant velocity (zero: at rest).
    Constant([f64; 3]),
    /// Piecewise-linear path through waypoints with strictly increasing
    /// times: the velocity is constant on each segment. Before the first
    /// waypoint the obstacle rests at the first, after the last at the last.
    Path(Arc<[Waypoint]>),
}

/// A solid body in the flow: a shape and its motion.
#[derive(Clone, Debug, PartialEq)]
pub struct Obstacle {
    /// Shape at time 0 before any displacement (for a path: where the
    /// waypoints' offsets are measured from).
    pub shape: Shape,
    /// Motion.
    pub motion: Motion,
}

impl Obstacle {
    /// A static obstacle.
    pub fn fixed(shape: Shape) -> Self {
        Self { shape, motion: Motion::Constant([0.0; 3]) }
    }
    /// An obstacle moving at constant `velocity`.
    pub fn moving(shape: Shape, velocity: [f64; 3]) -> Self {
        Self { shape, motion: Motion::Constant(velocity) }
    }
    /// An obstacle following `waypoints` (checked by [`validate_obstacles`]).
    pub fn along(shape: Shape, waypoints: Vec<Waypoint>) -> Self {
        Self { shape, motion: Motion::Path(waypoints.into()) }
    }
    /// True if it ever moves.
    pub fn is_moving(&self) -> bool {
        self.segment_velocities().iter().any(|v| v.iter().any(|&c| c != 0.0))
    }
    /// Displacement at coarse time `t`.
    pub fn offset_at(&self, t: f64) -> [f64; 3] {
        match &self.motion {
            Motion::Constant(v) => v.map(|c| c * t),
            Motion::Path(w) => {
                let (Some(first), Some(last)) = (w.first(), w.last()) else { return [0.0; 3] };
                if t <= first.t {
                    return first.offset;
                }
                if t >= last.t {
                    return last.offset;
                }
                let j = w.partition_point(|p| p.t <= t);
                let (a, b) = (w[j - 1], w[j]);
                let s = (t - a.t) / (b.t - a.t);
                std::array::from_fn(|k| a.offset[k] + s * (b.offset[k] - a.offset[k]))
            }
        }
    }
    /// Velocity at coarse time `t`: on a path, that of the segment holding
    /// `[t, t + dt)` for small `dt` (zero before the first and from the last
    /// waypoint on).
    pub fn velocity_at(&self, t: f64) -> [f64; 3] {
        match &self.motion {
            Motion::Constant(v) => *v,
            Motion::Path(w) => {
                let j = w.partition_point(|p| p.t <= t);
                if j == 0 || j == w.len() {
                    return [0.0; 3];
                }
                segment_velocity(w[j - 1], w[j])
            }
        }
    }
    /// Every velocity the obstacle takes (one per path segment).
    pub fn segment_velocities(&self) -> Vec<[f64; 3]> {
        match &self.motion {
            Motion::Constant(v) => vec![*v],
            Motion::Path(w) => w.windows(2).map(|p| segment_velocity(p[0], p[1])).collect(),
        }
    }
    /// Largest speed along each axis over the whole motion.
    pub fn max_axis_speed(&self) -> f64 {
        self.segment_velocities().iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()))
    }
    /// Shape at coarse time `t`.
    pub fn shape_at(&self, t: f64) -> Shape {
        self.shape.translated(self.offset_at(t))
    }
}

fn segment_velocity(a: Waypoint, b: Waypoint) -> [f64; 3] {
    std::array::from_fn(|k| (b.offset[k] - a.offset[k]) / (b.t - a.t))
}

/// Checks obstacles against the domain of the coarse grid `spec`.
pub fn validate_obstacles(spec: &GridSpec, obstacles: &[Obstacle]) -> Result<()> {
    let d = spec.dims.arr();
    for (i, o) in obstacles.iter().enumerate() {
        if let Motion::Path(w) = &o.motion {
            if w.is_empty() {
                return Err(invalid("obstacle waypoints", "[]", "a path needs at least one waypoint"));
            }
            for (j, p) in w.iter().enumerate() {
                if !p.t.is_finite() || p.t < 0.0 || !p.offset.iter().all(|c| c.is_finite()) {
                    return Err(invalid(
                        "obstacle waypoints",
                        format!("waypoint {j}: t = {}, offset {:?}", p.t, p.offset),
                        "times and offsets must be finite, t >= 0",
                    ));
                }
                if j > 0 && p.t <= w[j - 1].t {
                    return Err(invalid(
                        "obstacle waypoints",
                        format!("t = {} after t = {}", p.t, w[j - 1].t),
                        "waypoint times must increase strictly",
                    ));
                }
            }
        }
        let ok = match o.shape {
            Shape::Sphere { radius, .. } => radius.is_finite() && radius > 0.0,
            Shape::Cuboid { min, max } => (0..3).all(|a| min[a] <= max[a]),
        };
        if !ok {
            return Err(invalid("obstacle shape", o.shape.to_string(), "radius must be positive, min <= max"));
        }
        // A path is checked at every waypoint (the domain is a box, so the
        // segments between stay inside too); a constant velocity at t = 0.
        let shapes: Vec<(Option<usize>, Shape)> = match &o.motion {
            Motion::Constant(_) => vec![(None, o.shape)],
            Motion::Path(w) => w.iter().enumerate().map(|(j, p)| (Some(j), o.shape.translated(p.offset))).collect(),
        };
        for (waypoint, shape) in shapes {
            let (lo, hi) = shape.bounds();
            let inside = (0..3).all(|a| {
                let top = spec.origin[a] + spec.spacing * (d[a] as f64 - 1.0);
                lo[a] >= spec.origin[a] - 0.5 * spec.spacing && hi[a] <= top + 0.5 * spec.spacing
            });
            if !inside {
                return Err(LbmError::ObstacleOutside { index: i, what: shape.to_string(), waypoint, dims: d });
            }
        }
        // After the domain: a path that leaves the domain is named by its
        // waypoint even when it is also too fast.
        for v in o.segment_velocities() {
            check_velocity("obstacle velocity", v)?;
        }
    }
    Ok(())
}

impl std::fmt::Display for Shape {
    /// `sphere at [x, y, z], radius r` or `box [x0, y0, z0] to [x1, y1, z1]`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = |p: [f64; 3]| format!("[{}, {}, {}]", p[0], p[1], p[2]);
        match self {
            Shape::Sphere { center, radius } => write!(f, "sphere at {}, radius {radius}", v(*center)),
            Shape::Cuboid { min, max } => write!(f, "box {} to {}", v(*min), v(*max)),
        }
    }
}

/// Per-cell geometry of one grid: kinds, which obstacle a solid belongs to,
/// and the obstacles' velocities.
#[derive(Clone, Debug, PartialEq)]
pub struct Geometry {
    /// Dimensions the arrays refer to.
    pub dims: Dims,
    /// [`CellKind`] per cell, as bytes.
    pub kind: Vec<u8>,
    /// 0 for non-obstacle cells, `k + 1` for cells of obstacle `k`.
    pub solid_id: Vec<u16>,
    /// Velocity of obstacle `k` at `velocity[k]`, lattice units.
    pub velocity: Vec<[f64; 3]>,
}

impl Geometry {
    /// All fluid, with inlet/outlet nodes on the faces that have them.
    pub fn from_faces(spec: &GridSpec) -> Self {
        let dims = spec.dims;
        let mut g = Self { dims, kind: vec![0; dims.cells()], solid_id: vec![0; dims.cells()], velocity: vec![] };
        for f in Face::ALL {
            let k = match spec.boundaries.get(f) {
                FaceBc::Inlet { .. } => CellKind::Inlet,
                FaceBc::Outflow | FaceBc::PressureOutlet { .. } => CellKind::Outlet,
                _ => continue,
            };
            let a = f.axis();
            let n = dims.arr();
            let layer = if f.is_max() { n[a] - 1 } else { 0 };
            for z in 0..dims.nz {
                for y in 0..dims.ny {
                    for x in 0..dims.nx {
                        if [x, y, z][a] == layer {
                            g.kind[dims.idx(x, y, z)] = k as u8;
                        }
                    }
                }
            }
        }
        g
    }

    /// Faces plus obstacles at coarse time `t`, voxelised at the grid's own
    /// resolution (cell centres `origin + spacing * (i, j, k)`).
    pub fn voxelise(spec: &GridSpec, obstacles: &[Obstacle], t: f64) -> Self {
        let mut g = Self::from_faces(spec);
        g.velocity = obstacles.iter().map(|o| o.velocity_at(t)).collect();
        for (k, o) in obstacles.iter().enumerate() {
            g.paint(spec, &o.shape_at(t), k);
        }
        g
    }

    /// Marks the nodes inside `shape` as solid cells of obstacle `k`.
    pub fn paint(&mut self, spec: &GridSpec, shape: &Shape, k: usize) {
        let dims = self.dims;
        let (lo, hi) = shape.bounds();
        let range = |a: usize, n: usize| {
            let l = ((lo[a] - spec.origin[a]) / spec.spacing).ceil().max(0.0) as usize;
            let h = ((hi[a] - spec.origin[a]) / spec.spacing).floor();
            if h < 0.0 { (1, 0) } else { (l, (h as usize).min(n - 1)) }
        };
        let (x0, x1) = range(0, dims.nx);
        let (y0, y1) = range(1, dims.ny);
        let (z0, z1) = range(2, dims.nz);
        for z in z0..=z1 {
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let p = [
                        spec.origin[0] + spec.spacing * x as f64,
                        spec.origin[1] + spec.spacing * y as f64,
                        spec.origin[2] + spec.spacing * z as f64,
                    ];
                    if shape.contains(p) {
                        let i = dims.idx(x, y, z);
                        self.kind[i] = CellKind::Obstacle as u8;
                        self.solid_id[i] = (k + 1) as u16;
                    }
                }
            }
        }
    }

    /// Kind of cell `i`.
    #[inline(always)]
    pub fn kind_at(&self, i: usize) -> CellKind {
        CellKind::from_u8(self.kind[i])
    }

    /// Number of fluid (non-solid) cells.
    pub fn fluid_cells(&self) -> usize {
        self.kind.iter().filter(|&&k| !CellKind::from_u8(k).is_solid()).count()
    }

    /// Velocity of a solid cell (0 for walls).
    pub fn solid_velocity(&self, i: usize) -> [f64; 3] {
        match self.solid_id[i] {
            0 => [0.0; 3],
            k => self.velocity[k as usize - 1],
        }
    }
}

/// Where the population `q` of a fluid cell comes from in a pull step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Source {
    /// Streamed from this cell index (periodic wrap and zero-gradient clamp applied).
    Cell(usize),
    /// Bounced back at a wall or solid moving with `velocity`; `obstacle` is
    /// `k + 1` for obstacle `k`, 0 for domain walls and static wall cells.
    BounceBack {
        /// Wall velocity.
        velocity: [f64; 3],
        /// Obstacle id (0: not an obstacle).
        obstacle: u16,
    },
}

/// The pull rule, shared by all backends: where population `q` of cell
/// `(x, y, z)` comes from. An out-of-domain source on a wall face bounces
/// back; on a periodic face it wraps; on inlet, outflow and interface faces
/// it is clamped to the boundary row (zero gradient). A solid source bounces back.
#[inline]
pub fn pull_source(geom: &Geometry, faces: &[FaceBc; 6], c: [usize; 3], e: [i32; 3]) -> Source {
    let n = geom.dims.arr();
    let mut s = [0usize; 3];
    let mut wall: Option<[f64; 3]> = None;
    for a in 0..3 {
        let v = c[a] as i64 - e[a] as i64;
        s[a] = if v < 0 || v >= n[a] as i64 {
            let face = if v < 0 { 2 * a } else { 2 * a + 1 };
            match faces[face] {
                FaceBc::Periodic => v.rem_euclid(n[a] as i64) as usize,
                FaceBc::Wall { velocity } => {
                    wall.get_or_insert(velocity);
                    c[a]
                }
                _ => c[a],
            }
        } else {
            v as usize
        };
    }
    if let Some(velocity) = wall {
        return Source::BounceBack { velocity, obstacle: 0 };
    }
    let i = geom.dims.idx(s[0], s[1], s[2]);
    if geom.kind_at(i).is_solid() {
        Source::BounceBack { velocity: geom.solid_velocity(i), obstacle: geom.solid_id[i] }
    } else {
        Source::Cell(i)
    }
}

#[cfg(test)]
mod motion_tests {
    use super::*;
    use crate::grid::{Boundaries, Dims};

    fn path(points: &[(f64, [f64; 3])]) -> Obstacle {
        let shape = Shape::Sphere { center: [10.0; 3], radius: 2.0 };
        Obstacle::along(shape, points.iter().map(|&(t, offset)| Waypoint { t, offset }).collect())
    }

    #[test]
    fn a_path_is_piecewise_linear_and_rests_at_its_ends() {
        let o = path(&[(10.0, [1.0, 0.0, 0.0]), (20.0, [3.0, 0.0, 0.0]), (40.0, [3.0, -1.0, 0.5])]);
        assert_eq!(o.offset_at(0.0), [1.0, 0.0, 0.0]);
        assert_eq!(o.velocity_at(5.0), [0.0; 3]);
        assert_eq!(o.offset_at(15.0), [2.0, 0.0, 0.0]);
        assert_eq!(o.velocity_at(10.0), [0.2, 0.0, 0.0]);
        // At a waypoint the next segment's velocity applies.
        assert_eq!(o.velocity_at(20.0), [0.0, -0.05, 0.025]);
        assert_eq!(o.offset_at(30.0), [3.0, -0.5, 0.25]);
        assert_eq!(o.offset_at(99.0), [3.0, -1.0, 0.5]);
        assert_eq!(o.velocity_at(40.0), [0.0; 3]);
        assert!(o.is_moving());
        assert_eq!(o.max_axis_speed(), 0.2);
        assert!(!path(&[(0.0, [1.0; 3]), (5.0, [1.0; 3])]).is_moving());
    }

    #[test]
    fn bad_paths_are_rejected_naming_the_field() {
        let spec = GridSpec::new(Dims::new(24, 24, 24), 0.6, Boundaries::closed());
        let msg = |o: Obstacle| validate_obstacles(&spec, &[o]).unwrap_err().to_string();
        let m = msg(path(&[(0.0, [0.0; 3]), (0.0, [1.0, 0.0, 0.0])]));
        assert!(m.contains("waypoints") && m.contains("increase"), "{m}");
        // 6 cells in 10 steps: 0.6 > c_s.
        let m = msg(path(&[(0.0, [0.0; 3]), (10.0, [6.0, 0.0, 0.0])]));
        assert!(m.contains("obstacle velocity") && m.contains("0.6"), "{m}");
        // The second waypoint puts the sphere through the x_max face.
        let m = msg(path(&[(0.0, [0.0; 3]), (100.0, [13.0, 0.0, 0.0])]));
        assert!(m.contains("outside") || m.contains("domain"), "{m}");
        assert!(validate_obstacles(&spec, &[path(&[(0.0, [0.0; 3]), (100.0, [5.0, 0.0, 0.0])])]).is_ok());
    }
}
