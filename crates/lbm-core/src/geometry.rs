//! Obstacles, their voxelisation on a grid of any resolution, and the pull
//! rule that every backend follows at walls and obstacles.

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

/// A solid body in the flow: a shape and a constant velocity (domain units
/// per coarse step; zero for a static obstacle).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obstacle {
    /// Shape at time 0.
    pub shape: Shape,
    /// Velocity in lattice units (the same on every grid under acoustic scaling).
    pub velocity: [f64; 3],
}

impl Obstacle {
    /// A static obstacle.
    pub fn fixed(shape: Shape) -> Self {
        Self { shape, velocity: [0.0; 3] }
    }
    /// True if it moves.
    pub fn is_moving(&self) -> bool {
        self.velocity.iter().any(|&v| v != 0.0)
    }
    /// Shape at coarse time `t`.
    pub fn shape_at(&self, t: f64) -> Shape {
        self.shape.translated(self.velocity.map(|v| v * t))
    }
}

/// Checks obstacles against the domain of the coarse grid `spec`.
pub fn validate_obstacles(spec: &GridSpec, obstacles: &[Obstacle]) -> Result<()> {
    let d = spec.dims.arr();
    for (i, o) in obstacles.iter().enumerate() {
        check_velocity("obstacle velocity", o.velocity)?;
        let ok = match o.shape {
            Shape::Sphere { radius, .. } => radius.is_finite() && radius > 0.0,
            Shape::Cuboid { min, max } => (0..3).all(|a| min[a] <= max[a]),
        };
        if !ok {
            return Err(invalid("obstacle shape", format!("{:?}", o.shape), "radius must be positive, min <= max"));
        }
        let (lo, hi) = o.shape.bounds();
        let inside = (0..3).all(|a| {
            let top = spec.origin[a] + spec.spacing * (d[a] as f64 - 1.0);
            lo[a] >= spec.origin[a] - 0.5 * spec.spacing && hi[a] <= top + 0.5 * spec.spacing
        });
        if !inside {
            return Err(LbmError::ObstacleOutside { index: i, what: format!("{:?}", o.shape), dims: d });
        }
    }
    Ok(())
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
        g.velocity = obstacles.iter().map(|o| o.velocity).collect();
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
