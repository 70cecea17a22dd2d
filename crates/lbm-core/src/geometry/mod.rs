//! Obstacles, their voxelisation on a grid of any resolution, and the pull
//! rule that every backend follows at walls and obstacles.

use std::sync::Arc;

mod mesh;
mod mesh_build;
mod shape;
pub mod vec3;

pub use mesh::{MeshBins, TriMesh};
pub use shape::{Shape, ray_box};
pub use vec3::Rotation;

use crate::error::{LbmError, Result, invalid};
use crate::grid::{CellKind, Dims, Face, FaceBc, GridSpec, check_velocity};

/// One point of an obstacle's path: at coarse time `t` the shape is
/// displaced by `offset` (domain units) from where it was defined, and
/// turned by `turn` about the obstacle's pivot ([`Obstacle::pivot`]).
///
/// Between two waypoints the body moves at the constant velocity
/// `(offset_b - offset_a) / (t_b - t_a)` and turns at the constant angular
/// velocity `(turn_b - turn_a) / (t_b - t_a)`. A turn is a rotation vector
/// (the axis times the angle, radians); while the turns share one axis
/// they are the body's orientation exactly, and otherwise its orientation
/// is the first waypoint's turn followed by each segment's rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Waypoint {
    /// Coarse time.
    pub t: f64,
    /// Displacement of the shape at `t`.
    pub offset: [f64; 3],
    /// Turn at `t` (rotation vector, radians; zero: as defined).
    pub turn: [f64; 3],
}

impl Waypoint {
    /// A waypoint that displaces the shape without turning it.
    pub fn at(t: f64, offset: [f64; 3]) -> Self {
        Self { t, offset, turn: [0.0; 3] }
    }
    /// The same waypoint with the turn `turn` (radians).
    pub fn turned(self, turn: [f64; 3]) -> Self {
        Self { turn, ..self }
    }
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

/// A rigid rotation of an obstacle, on top of its [`Motion`]: the angular
/// velocity `omega` (radians per coarse step, right-handed about
/// `omega / |omega|`) about `pivot` (domain units, where the shape is
/// defined; it moves with the obstacle's displacement). A wall point `x`
/// then moves with `v + omega x (x - pivot)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Spin {
    /// Angular velocity, radians per coarse step.
    pub omega: [f64; 3],
    /// Point on the axis, in the shape's own frame.
    pub pivot: [f64; 3],
}

/// How the links from fluid cells into an obstacle are bounced back.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Walls {
    /// Half-way bounce-back: the wall is taken midway along every link,
    /// whatever the shape (a staircase; first order on curved walls).
    #[default]
    Staircase,
    /// Bouzidi, Firdaouss and Lallemand's (2001) linear interpolated
    /// bounce-back, with the wall's distance along each link from the exact
    /// shape ([`Geometry::wall_delta`]); second order.
    Interpolated,
}

/// A solid body in the flow: a shape, its motion and its wall rule.
#[derive(Clone, Debug, PartialEq)]
pub struct Obstacle {
    /// Shape at time 0 before any displacement (for a path: where the
    /// waypoints' offsets are measured from).
    pub shape: Shape,
    /// Motion.
    pub motion: Motion,
    /// Wall rule (default staircase).
    pub walls: Walls,
    /// Rotation (`None`: the body only translates).
    pub spin: Option<Spin>,
}

impl Obstacle {
    /// A static obstacle.
    pub fn fixed(shape: Shape) -> Self {
        Self { shape, motion: Motion::Constant([0.0; 3]), walls: Walls::Staircase, spin: None }
    }
    /// An obstacle moving at constant `velocity`.
    pub fn moving(shape: Shape, velocity: [f64; 3]) -> Self {
        Self { shape, motion: Motion::Constant(velocity), walls: Walls::Staircase, spin: None }
    }
    /// An obstacle following `waypoints` (checked by [`validate_obstacles`]).
    pub fn along(shape: Shape, waypoints: Vec<Waypoint>) -> Self {
        Self { shape, motion: Motion::Path(waypoints.into()), walls: Walls::Staircase, spin: None }
    }
    /// The same obstacle with the wall rule `walls`.
    pub fn with_walls(self, walls: Walls) -> Self {
        Self { walls, ..self }
    }
    /// The same obstacle spinning with angular velocity `omega` (radians
    /// per coarse step) about `pivot` (see [`Spin`]).
    pub fn with_spin(self, omega: [f64; 3], pivot: [f64; 3]) -> Self {
        Self { spin: Some(Spin { omega, pivot }), ..self }
    }
    /// The spin, if it turns at all.
    fn turning(&self) -> Option<Spin> {
        self.spin.filter(|s| s.omega.iter().any(|&w| w != 0.0))
    }
    /// The point the body turns about, where the shape is defined: the
    /// spin's pivot, else the shape's centre.
    pub fn pivot(&self) -> [f64; 3] {
        self.spin.map_or_else(|| self.shape.center(), |s| s.pivot)
    }
    /// True if a waypoint of its path turns the body.
    pub fn path_turns(&self) -> bool {
        matches!(&self.motion, Motion::Path(w) if w.iter().any(|p| p.turn.iter().any(|&c| c != 0.0)))
    }
    /// The angular velocity of each path segment (empty without a path).
    fn segment_rates(&self) -> Vec<[f64; 3]> {
        match &self.motion {
            Motion::Path(w) => w.windows(2).map(|p| segment_rate(p[0], p[1])).collect(),
            Motion::Constant(_) => vec![],
        }
    }
    /// True if a path segment turns the body (its turns change).
    fn turns_along_path(&self) -> bool {
        self.segment_rates().iter().any(|w| w.iter().any(|&c| c != 0.0))
    }
    /// True if it ever turns: a spin, or a path whose turns change.
    pub fn spins(&self) -> bool {
        self.turning().is_some() || self.turns_along_path()
    }
    /// True if the shape itself turns with time (a body spun about its own
    /// axis of symmetry keeps its cells; only its wall velocity moves; a
    /// body whose waypoints' turns change is taken as turning, whatever its
    /// symmetry).
    pub fn turns_shape(&self) -> bool {
        self.turning().is_some_and(|s| !self.shape.turns_into_itself(vec3::normalize(s.omega), s.pivot))
            || self.turns_along_path()
    }
    /// Angular velocity at coarse time `t`, radians per coarse step: the
    /// spin's, or on a path that of the segment holding `[t, t + dt)`
    /// (zero before the first waypoint and from the last on).
    pub fn angular_velocity_at(&self, t: f64) -> [f64; 3] {
        if let Some(s) = self.turning() {
            return s.omega;
        }
        match &self.motion {
            Motion::Path(w) => {
                let j = w.partition_point(|p| p.t <= t);
                if j == 0 || j == w.len() { [0.0; 3] } else { segment_rate(w[j - 1], w[j]) }
            }
            Motion::Constant(_) => [0.0; 3],
        }
    }
    /// The body's rotation at coarse time `t` (about [`Obstacle::pivot`],
    /// before the displacement): the spin's angle `|omega| t`, or the path's
    /// first turn followed by each segment's turn up to `t`.
    pub fn rotation_at(&self, t: f64) -> Rotation {
        if let Some(s) = self.turning() {
            let w = vec3::norm(s.omega);
            return Rotation::about_axis(vec3::scale(s.omega, 1.0 / w), w * t);
        }
        let Motion::Path(w) = &self.motion else { return Rotation::IDENTITY };
        let Some(first) = w.first() else { return Rotation::IDENTITY };
        let mut r = turn_rotation(first.turn);
        for p in w.windows(2) {
            if t <= p[0].t {
                break;
            }
            let dt = t.min(p[1].t) - p[0].t;
            r = turn_rotation(vec3::scale(segment_rate(p[0], p[1]), dt)).then_after(&r);
        }
        r
    }
    /// True if it ever translates.
    pub fn translates(&self) -> bool {
        self.segment_velocities().iter().any(|v| v.iter().any(|&c| c != 0.0))
    }
    /// True if its cells or wall distances change with time (it translates,
    /// it spins and its shape is not turned into itself by the spin, or its
    /// waypoints' turns change).
    pub fn is_moving(&self) -> bool {
        self.translates() || self.turns_shape()
    }
    /// The shape turned to its angle at coarse time `t`, before the
    /// displacement.
    pub fn turned_at(&self, t: f64) -> Shape {
        if self.turns_shape() || self.path_turns() {
            self.shape.rotated(&self.rotation_at(t), self.pivot())
        } else {
            self.shape.clone()
        }
    }
    /// The spin as a grid holds it at coarse time `t` (see [`GridSpin`]).
    fn grid_spin(&self, spec: &GridSpec, t: f64) -> GridSpin {
        let omega = self.angular_velocity_at(t);
        if omega == [0.0; 3] {
            return GridSpin::default();
        }
        let p = vec3::add(self.pivot(), self.offset_at(t));
        GridSpin {
            omega: vec3::scale(omega, spec.spacing),
            pivot: std::array::from_fn(|a| (p[a] - spec.origin[a]) / spec.spacing),
        }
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
    /// Displacement at coarse time `t` of the shape's centre
    /// ([`Shape::center`]) from where the shape is defined: the offset, plus
    /// how far the turn about [`Obstacle::pivot`] has swung the centre. A
    /// body turning about its own centre (or not at all) gives the offset.
    /// A patch that follows the obstacle moves by this.
    pub fn centre_offset_at(&self, t: f64) -> [f64; 3] {
        let off = self.offset_at(t);
        if !self.spins() && !self.path_turns() {
            return off;
        }
        let c = self.shape.center();
        vec3::add(off, vec3::sub(self.rotation_at(t).about(self.pivot(), c), c))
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
    /// The fastest a point of the body moves by its rotation alone:
    /// `|omega|` times its farthest distance from the axis (0 if it does not
    /// turn); on a turning path, the largest over the segments, each with
    /// the body as it is at the segment's start (its reach from the axis is
    /// the defined shape's from the axis turned back, which keeps the
    /// shape's own exact reach).
    pub fn rim_speed(&self) -> f64 {
        if let Some(s) = self.turning() {
            return vec3::norm(s.omega) * self.shape.reach_from_line(s.omega, s.pivot);
        }
        let Motion::Path(w) = &self.motion else { return 0.0 };
        let pivot = self.pivot();
        w.windows(2)
            .map(|p| {
                let rate = segment_rate(p[0], p[1]);
                if rate == [0.0; 3] {
                    return 0.0;
                }
                let back = self.rotation_at(p[0].t).apply_inverse(rate);
                vec3::norm(rate) * self.shape.reach_from_line(back, pivot)
            })
            .fold(0.0, f64::max)
    }
    /// Largest speed along each axis over the whole motion: of the
    /// translation, plus the spin's rim speed.
    pub fn max_axis_speed(&self) -> f64 {
        let spin = self.rim_speed();
        self.segment_velocities().iter().flatten().fold(0.0f64, |m, v| m.max(v.abs())) + spin
    }
    /// Shape at coarse time `t`: turned by the spin, then displaced.
    pub fn shape_at(&self, t: f64) -> Shape {
        self.turned_at(t).translated(self.offset_at(t))
    }
}

fn segment_velocity(a: Waypoint, b: Waypoint) -> [f64; 3] {
    per_step(a.offset, b.offset, b.t - a.t)
}

/// The angular velocity from waypoint `a` to `b`.
fn segment_rate(a: Waypoint, b: Waypoint) -> [f64; 3] {
    per_step(a.turn, b.turn, b.t - a.t)
}

/// The constant rate that takes `a` to `b` in `dt` steps.
fn per_step(a: [f64; 3], b: [f64; 3], dt: f64) -> [f64; 3] {
    std::array::from_fn(|k| (b[k] - a[k]) / dt)
}

/// The rotation of a rotation vector (axis times angle; zero: none).
fn turn_rotation(turn: [f64; 3]) -> Rotation {
    Rotation::about_axis(turn, vec3::norm(turn))
}

/// The cylinder about the axis `omega` through `pivot` that holds `shape`
/// at every angle: its radius the body's reach from the axis, its ends
/// where the bounding box's corners project on the axis.
fn swept_cylinder(shape: &Shape, omega: [f64; 3], pivot: [f64; 3]) -> Shape {
    let w = vec3::normalize(omega);
    let (lo, hi) = shape.bounds();
    let (mut s0, mut s1) = (f64::INFINITY, f64::NEG_INFINITY);
    for c in vec3::box_corners(lo, hi) {
        let s = vec3::dot(vec3::sub(c, pivot), w);
        (s0, s1) = (s0.min(s), s1.max(s));
    }
    Shape::Cylinder {
        a: vec3::add(pivot, vec3::scale(w, s0)),
        b: vec3::add(pivot, vec3::scale(w, s1)),
        radius: shape.reach_from_line(omega, pivot),
    }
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
                if !p.t.is_finite() || p.t < 0.0 || !p.offset.iter().chain(&p.turn).all(|c| c.is_finite()) {
                    return Err(invalid(
                        "obstacle waypoints",
                        format!("waypoint {j}: t = {}, offset {:?}, turn {:?}", p.t, p.offset, p.turn),
                        "times, offsets and turns must be finite, t >= 0",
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
        if let Some(reason) = o.shape.size_problem() {
            return Err(invalid("obstacle shape", o.shape.to_string(), reason));
        }
        if let Some(s) = o.spin {
            if !s.omega.iter().chain(&s.pivot).all(|v| v.is_finite()) {
                return Err(invalid(
                    "obstacle spin",
                    format!("angular velocity {:?} about {:?}", s.omega, s.pivot),
                    "must be finite",
                ));
            }
            if o.turning().is_some() && o.path_turns() {
                return Err(invalid(
                    "obstacle spin",
                    format!("angular velocity {:?} on a path with turns", s.omega),
                    "a body turns by its angular velocity or by its waypoints' turns, not both",
                ));
            }
        }
        let rim = o.rim_speed();
        if rim >= crate::grid::CS {
            let what = match o.turning() {
                Some(s) => format!("angular velocity {:?}", s.omega),
                None => "the waypoints' turns".to_string(),
            };
            return Err(invalid(
                if o.turning().is_some() { "obstacle spin" } else { "obstacle waypoints" },
                what,
                format!(
                    "the body's rim would move at {rim:.4} by the rotation alone, past the lattice speed of sound {:.4}",
                    crate::grid::CS
                ),
            ));
        }
        // A path is checked at every waypoint (the domain is a box, so the
        // segments between stay inside too); a constant velocity at t = 0.
        // A body spinning into new cells is checked by the cylinder about
        // the spin's axis that holds everything it sweeps. A body turned by
        // its waypoints is checked along each segment, every degree of its
        // turn (and at each waypoint), by its bounding box turned and moved
        // there (the turned box's own bounds): between two samples a corner at distance r from
        // the pivot strays at most r (1 - cos 0.5 deg) = 4e-5 r from the
        // chord, far below a cell.
        let spun = match o.turning() {
            Some(s) if o.turns_shape() => swept_cylinder(&o.shape, s.omega, s.pivot).bounds(),
            _ => o.shape.bounds(),
        };
        // (waypoint, bounds, offset, the time of a turned sample)
        type Check = (Option<usize>, ([f64; 3], [f64; 3]), [f64; 3], Option<f64>);
        let boxes: Vec<Check> = match &o.motion {
            Motion::Constant(_) => vec![(None, spun, [0.0; 3], None)],
            Motion::Path(w) if o.path_turns() => {
                let (pivot, (min, max)) = (o.pivot(), o.shape.bounds());
                let bounding = Shape::Cuboid { min, max };
                let at = |t: f64| bounding.rotated(&o.rotation_at(t), pivot).bounds();
                let mut v = vec![(Some(0), at(w[0].t), w[0].offset, Some(w[0].t))];
                for j in 0..w.len() - 1 {
                    let angle = vec3::norm(vec3::sub(w[j + 1].turn, w[j].turn));
                    let n = (angle / 1f64.to_radians()).ceil().max(1.0) as usize;
                    for k in 1..=n {
                        let t = w[j].t + (w[j + 1].t - w[j].t) * k as f64 / n as f64;
                        v.push((Some(j + 1), at(t), o.offset_at(t), Some(t)));
                    }
                }
                v
            }
            Motion::Path(w) => w.iter().enumerate().map(|(j, p)| (Some(j), spun, p.offset, None)).collect(),
        };
        for (waypoint, (lo0, hi0), offset, turned) in boxes {
            let (lo, hi) = (vec3::add(lo0, offset), vec3::add(hi0, offset));
            let inside = (0..3).all(|a| {
                let top = spec.origin[a] + spec.spacing * (d[a] as f64 - 1.0);
                lo[a] >= spec.origin[a] - 0.5 * spec.spacing && hi[a] <= top + 0.5 * spec.spacing
            });
            if !inside {
                let what = match turned {
                    Some(t) => format!("{}, turning on its way there, at step {t:.1}", o.shape_at(t)),
                    None => o.shape.translated(offset).to_string(),
                };
                return Err(LbmError::ObstacleOutside { index: i, what, waypoint, dims: d });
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
    /// Spin of obstacle `k` at `spin[k]`, in this grid's cell indices (all
    /// zero, or empty, for bodies that do not spin).
    pub spin: Vec<GridSpin>,
    /// The links from fluid cells into obstacles with interpolated walls,
    /// sorted by cell: where the wall cuts each ([`Geometry::wall_delta`]).
    pub links: Vec<WallLink>,
}

/// An obstacle's spin on one grid: a wall point at cell coordinates `x`
/// (fractional, `(p - origin) / spacing`) moves with
/// `velocity + omega x (x - pivot)` in lattice units. `omega` is the
/// angular velocity (radians per coarse step) times the grid's spacing;
/// `pivot` is in cell coordinates.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GridSpin {
    /// Angular velocity times the spacing.
    pub omega: [f64; 3],
    /// The axis point, in cell coordinates.
    pub pivot: [f64; 3],
}

/// A link from a fluid cell to a solid neighbour of an obstacle with
/// interpolated walls: the solid node is at `cell - e` (`e` one of the 26
/// neighbour offsets, so every lattice finds its links; wrapped across
/// periodic faces, the ray then starting from the fluid node's image), and the surface
/// cuts the link at `delta` of its length from the fluid node, `0 <= delta <= 1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallLink {
    /// The fluid cell.
    pub cell: u32,
    /// Lattice offset from the solid node to the fluid cell.
    pub e: [i8; 3],
    /// Fraction of the link from the fluid node to the wall.
    pub delta: f64,
}

/// How a bounce-back link's wall lies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Wall {
    /// Midway along the link (half-way bounce-back).
    HalfWay,
    /// At `delta` of the link from the fluid node (interpolated
    /// bounce-back); `beyond` is the fluid cell on the far side of the fluid
    /// node from the wall (`cell + e_q`, wrapped across periodic faces), if
    /// there is one.
    At {
        /// Fraction of the link from the fluid node to the wall.
        delta: f64,
        /// The next fluid cell away from the wall.
        beyond: Option<usize>,
    },
}

impl Geometry {
    /// All fluid, with inlet/outlet nodes on the faces that have them.
    pub fn from_faces(spec: &GridSpec) -> Self {
        let dims = spec.dims;
        let mut g = Self {
            dims,
            kind: vec![0; dims.cells()],
            solid_id: vec![0; dims.cells()],
            velocity: vec![],
            spin: vec![],
            links: vec![],
        };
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
        if obstacles.iter().any(Obstacle::spins) {
            g.spin = obstacles.iter().map(|o| o.grid_spin(spec, t)).collect();
        }
        // Each shape at its angle, before the displacement.
        let turned: Vec<Shape> = obstacles.iter().map(|o| o.turned_at(t)).collect();
        for (k, o) in obstacles.iter().enumerate() {
            match &turned[k] {
                // A mesh is not rebuilt to move it: its rows are read shifted.
                Shape::Mesh(m) => g.paint_mesh(spec, m, k, o.offset_at(t)),
                s => g.paint(spec, &s.translated(o.offset_at(t)), k),
            }
        }
        g.find_wall_links(spec, obstacles, &turned, t);
        g
    }

    /// Where the surface cuts each link from a fluid cell into an obstacle
    /// with interpolated walls: a ray from the fluid node towards the solid
    /// one, on the exact shape. Only cells near such obstacles are visited.
    fn find_wall_links(&mut self, spec: &GridSpec, obstacles: &[Obstacle], turned: &[Shape], t: f64) {
        self.links.clear();
        let interp: Vec<usize> = (0..obstacles.len()).filter(|&k| obstacles[k].walls == Walls::Interpolated).collect();
        if interp.is_empty() {
            return;
        }
        let offsets: Vec<[f64; 3]> = obstacles.iter().map(|o| o.offset_at(t)).collect();
        let dims = self.dims;
        let n = dims.arr();
        let mut cells: Vec<usize> = Vec::new();
        for &k in &interp {
            let (lo, hi) = turned[k].bounds();
            // The nodes within one cell of the bounds, unclamped: on a
            // periodic axis those past a face are the wrapped ones (the
            // fluid cells whose links cross the face), elsewhere they drop.
            let axis: [Vec<usize>; 3] = std::array::from_fn(|a| {
                let l = ((lo[a] + offsets[k][a] - spec.origin[a]) / spec.spacing).ceil() as i64 - 1;
                let h = ((hi[a] + offsets[k][a] - spec.origin[a]) / spec.spacing).floor() as i64 + 1;
                let periodic = spec.boundaries.faces[2 * a] == FaceBc::Periodic;
                let m = n[a] as i64;
                let mut v: Vec<usize> = if periodic && h - l + 1 >= m {
                    (0..n[a]).collect()
                } else {
                    (l..=h)
                        .filter_map(|i| if periodic { Some(i.rem_euclid(m)) } else { (0..m).contains(&i).then_some(i) })
                        .map(|i| i as usize)
                        .collect()
                };
                v.sort_unstable();
                v.dedup();
                v
            });
            for &z in &axis[2] {
                for &y in &axis[1] {
                    for &x in &axis[0] {
                        cells.push(dims.idx(x, y, z));
                    }
                }
            }
        }
        cells.sort_unstable();
        cells.dedup();
        for c in cells {
            if self.kind_at(c).is_solid() {
                continue;
            }
            let p = dims.coords(c);
            for e in NEIGHBOURS {
                // Across a periodic face the solid node is the wrapped one,
                // and the ray starts from the fluid node's image beside it.
                let Some((s, shift)) =
                    wrap_periodic(&spec.boundaries.faces, n, std::array::from_fn(|a| p[a] as i64 - e[a] as i64))
                else {
                    continue;
                };
                let image: [f64; 3] = std::array::from_fn(|a| shift[a] as f64 * spec.spacing);
                let si = dims.idx(s[0], s[1], s[2]);
                let id = self.solid_id[si] as usize;
                if id == 0 || obstacles[id - 1].walls != Walls::Interpolated || !self.kind_at(si).is_solid() {
                    continue;
                }
                let k = id - 1;
                // In the shape's own frame: the node moved back by the offset.
                let node: [f64; 3] =
                    std::array::from_fn(|a| spec.origin[a] + spec.spacing * p[a] as f64 + image[a] - offsets[k][a]);
                let len = spec.spacing * ((e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) as f64).sqrt();
                let dir = [
                    -e[0] as f64 * spec.spacing / len,
                    -e[1] as f64 * spec.spacing / len,
                    -e[2] as f64 * spec.spacing / len,
                ];
                // The segment leaves the (outside) fluid node and ends in the
                // solid one, so it crosses the surface; if round-off hides the
                // crossing, the link keeps the half-way wall.
                // Across a periodic face the wall may lie on either side of
                // it: from the image towards the solid node, or (a body that
                // spans the periodic axis) from the fluid node itself, on its
                // side of the face. The nearer crossing within the link wins.
                let mut hit = turned[k].ray_hit(node, dir).map(|h| h.0);
                if shift != [0; 3] {
                    let own: [f64; 3] = std::array::from_fn(|a| node[a] - image[a]);
                    if let Some((t, _)) = turned[k].ray_hit(own, dir) {
                        hit = Some(hit.map_or(t, |h| h.min(t)));
                    }
                }
                let delta = match hit {
                    Some(t) if t <= len * (1.0 + 1e-9) => (t / len).clamp(0.0, 1.0),
                    _ => 0.5,
                };
                self.links.push(WallLink { cell: c as u32, e, delta });
            }
        }
    }

    /// Where the wall cuts the link from fluid cell `c` to the solid node
    /// at `c - e`, as a fraction of the link from `c`, if that solid node
    /// belongs to an obstacle with interpolated walls.
    pub fn wall_delta(&self, c: usize, e: [i32; 3]) -> Option<f64> {
        let lo = self.links.partition_point(|l| (l.cell as usize) < c);
        let e8 = e.map(|v| v as i8);
        self.links[lo..].iter().take_while(|l| l.cell as usize == c).find(|l| l.e == e8).map(|l| l.delta)
    }

    /// Marks the nodes inside `shape` as solid cells of obstacle `k`.
    pub fn paint(&mut self, spec: &GridSpec, shape: &Shape, k: usize) {
        let dims = self.dims;
        let (lo, hi) = shape.bounds();
        let [(x0, x1), (y0, y1), (z0, z1)] = node_range(spec, lo, hi, [0.0; 3]);
        if let Shape::Mesh(m) = shape {
            return self.paint_mesh(spec, m, k, [0.0; 3]);
        }
        for z in z0..=z1 {
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let p = [
                        spec.origin[0] + spec.spacing * x as f64,
                        spec.origin[1] + spec.spacing * y as f64,
                        spec.origin[2] + spec.spacing * z as f64,
                    ];
                    if shape.contains(p) {
                        self.mark(dims.idx(x, y, z), k);
                    }
                }
            }
        }
    }

    /// A mesh, one grid row at a time: the row's crossings are found once
    /// and the winding number swept along it (the same test as
    /// [`TriMesh::contains`] at every node).
    fn paint_mesh(&mut self, spec: &GridSpec, mesh: &TriMesh, k: usize, offset: [f64; 3]) {
        let dims = self.dims;
        let (lo, hi) = mesh.bounds();
        let [(x0, x1), (y0, y1), (z0, z1)] = node_range(spec, lo, hi, offset);
        let mut crossings = Vec::new();
        for z in z0..=z1 {
            for y in y0..=y1 {
                crossings.clear();
                let py = spec.origin[1] + spec.spacing * y as f64 - offset[1];
                let pz = spec.origin[2] + spec.spacing * z as f64 - offset[2];
                mesh.row_crossings(py, pz, &mut crossings);
                if crossings.is_empty() {
                    continue;
                }
                crossings.sort_by(|a, b| a.0.total_cmp(&b.0));
                // Winding at x: the sum over crossings with x_c > x.
                let mut ahead: i32 = crossings.iter().map(|c| c.1).sum();
                let mut next = 0;
                for x in x0..=x1 {
                    let px = spec.origin[0] + spec.spacing * x as f64 - offset[0];
                    while next < crossings.len() && crossings[next].0 <= px {
                        ahead -= crossings[next].1;
                        next += 1;
                    }
                    if ahead != 0 {
                        self.mark(dims.idx(x, y, z), k);
                    }
                }
            }
        }
    }

    #[inline]
    fn mark(&mut self, i: usize, k: usize) {
        self.kind[i] = CellKind::Obstacle as u8;
        self.solid_id[i] = (k + 1) as u16;
    }

    /// Kind of cell `i`.
    #[inline(always)]
    pub fn kind_at(&self, i: usize) -> CellKind {
        CellKind::from_u8(self.kind[i])
    }

    /// Whether each cell is solid (wall or obstacle), cell by cell.
    pub fn solid_mask(&self) -> Vec<bool> {
        self.kind.iter().map(|&k| CellKind::from_u8(k).is_solid()).collect()
    }

    /// Number of fluid (non-solid) cells.
    pub fn fluid_cells(&self) -> usize {
        self.kind.iter().filter(|&&k| !CellKind::from_u8(k).is_solid()).count()
    }

    /// Velocity of a solid cell (0 for walls), at its node.
    pub fn solid_velocity(&self, i: usize) -> [f64; 3] {
        let c = self.dims.coords(i);
        self.wall_velocity(i, c.map(|v| v as f64))
    }

    /// Velocity of the wall of solid cell `i` at the point `x` (cell
    /// coordinates): its obstacle's velocity plus its spin's
    /// `omega x (x - pivot)`; 0 for walls.
    pub fn wall_velocity(&self, i: usize, x: [f64; 3]) -> [f64; 3] {
        match self.solid_id[i] {
            0 => [0.0; 3],
            k => {
                let v = self.velocity[k as usize - 1];
                match self.spin.get(k as usize - 1) {
                    Some(s) if s.omega != [0.0; 3] => vec3::add(v, vec3::cross(s.omega, vec3::sub(x, s.pivot))),
                    _ => v,
                }
            }
        }
    }
}

/// The nodes of `spec` (inclusive index ranges per axis, empty as `(1, 0)`)
/// inside the box `lo..hi` moved by `offset`.
fn node_range(spec: &GridSpec, lo: [f64; 3], hi: [f64; 3], offset: [f64; 3]) -> [(usize, usize); 3] {
    let n = spec.dims.arr();
    std::array::from_fn(|a| {
        let l = ((lo[a] + offset[a] - spec.origin[a]) / spec.spacing).ceil().max(0.0) as usize;
        let h = ((hi[a] + offset[a] - spec.origin[a]) / spec.spacing).floor();
        if h < 0.0 { (1, 0) } else { (l, (h as usize).min(n[a] - 1)) }
    })
}

/// The node `v` of a grid of `n` nodes per axis brought inside across
/// periodic faces: the node and the shift added (nodes per axis), or `None`
/// if it lies past a face that is not periodic.
fn wrap_periodic(faces: &[FaceBc; 6], n: [usize; 3], v: [i64; 3]) -> Option<([usize; 3], [i64; 3])> {
    let mut shift = [0i64; 3];
    for a in 0..3 {
        let m = n[a] as i64;
        if v[a] < 0 || v[a] >= m {
            let face = if v[a] < 0 { 2 * a } else { 2 * a + 1 };
            if faces[face] != FaceBc::Periodic {
                return None;
            }
            shift[a] = v[a].rem_euclid(m) - v[a];
        }
    }
    Some((std::array::from_fn(|a| (v[a] + shift[a]) as usize), shift))
}

/// The 26 neighbour offsets of a node (every lattice's directions but rest
/// are among them).
const NEIGHBOURS: [[i8; 3]; 26] = {
    let mut out = [[0i8; 3]; 26];
    let mut k = 0;
    let mut i = 0;
    while i < 27 {
        let e = [(i % 3) as i8 - 1, (i / 3 % 3) as i8 - 1, (i / 9) as i8 - 1];
        if !(e[0] == 0 && e[1] == 0 && e[2] == 0) {
            out[k] = e;
            k += 1;
        }
        i += 1;
    }
    out
};

/// Where the population `q` of a fluid cell comes from in a pull step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Source {
    /// Streamed from this cell index (periodic wrap and zero-gradient clamp applied).
    Cell(usize),
    /// Bounced back at a wall or solid moving with `velocity`; `obstacle` is
    /// `k + 1` for obstacle `k`, 0 for domain walls and static wall cells;
    /// `wall` says where along the link the wall lies.
    BounceBack {
        /// Wall velocity.
        velocity: [f64; 3],
        /// Obstacle id (0: not an obstacle).
        obstacle: u16,
        /// Half-way or interpolated.
        wall: Wall,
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
        return Source::BounceBack { velocity, obstacle: 0, wall: Wall::HalfWay };
    }
    let i = geom.dims.idx(s[0], s[1], s[2]);
    if geom.kind_at(i).is_solid() {
        let here = geom.dims.idx(c[0], c[1], c[2]);
        let wall = match geom.wall_delta(here, e) {
            Some(delta) => {
                // The cell beyond, c + e, wrapped across periodic faces, if fluid.
                let beyond = wrap_periodic(faces, n, std::array::from_fn(|a| c[a] as i64 + e[a] as i64))
                    .map(|(b, _)| geom.dims.idx(b[0], b[1], b[2]))
                    .filter(|&j| !geom.kind_at(j).is_solid());
                Wall::At { delta, beyond }
            }
            None => Wall::HalfWay,
        };
        // The wall's velocity where the link meets it.
        let d = match wall {
            Wall::HalfWay => 0.5,
            Wall::At { delta, .. } => delta,
        };
        let x: [f64; 3] = std::array::from_fn(|a| c[a] as f64 - d * e[a] as f64);
        Source::BounceBack { velocity: geom.wall_velocity(i, x), obstacle: geom.solid_id[i], wall }
    } else {
        Source::Cell(i)
    }
}

/// Bouzidi, Firdaouss and Lallemand's linear interpolated bounce-back as
/// weights: the population `q` of a fluid cell whose link `-e_q` meets the
/// wall at `delta` is
/// `own * f*_opp(q)(cell) + other * f*_j(other cell) + add_scale * add`
/// with `add` Ladd's moving-wall term and, for `delta < 1/2`,
/// `j = opp(q)` at the cell beyond (`c + e_q`), else `j = q` at the cell
/// itself:
///
/// - `delta < 1/2`: `2 delta f*_opp(c) + (1 - 2 delta) f*_opp(c + e_q) + add`;
/// - `delta >= 1/2`: `(f*_opp(c) + (2 delta - 1) f*_q(c) + add) / (2 delta)`.
///
/// Both are half-way bounce-back at `delta = 1/2`. Without a cell beyond
/// (a gap one cell wide) the link keeps the plain bounce-back value
/// `f*_opp(c) + add`. The weights sum to 1, so the rule acts alike on
/// populations stored shifted by the weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bouzidi {
    /// Weight of `f*_opp(q)` at the cell.
    pub own: f64,
    /// Weight of the second population.
    pub other: f64,
    /// The second population is `f*_q` of the cell itself (else `f*_opp(q)` beyond).
    pub same_cell: bool,
    /// Factor on Ladd's term.
    pub add_scale: f64,
}

impl Bouzidi {
    /// The weights for a wall at `delta` with or without a fluid cell beyond.
    pub fn new(delta: f64, has_beyond: bool) -> Self {
        if delta < 0.5 {
            if has_beyond {
                Self { own: 2.0 * delta, other: 1.0 - 2.0 * delta, same_cell: false, add_scale: 1.0 }
            } else {
                Self { own: 1.0, other: 0.0, same_cell: false, add_scale: 1.0 }
            }
        } else {
            let inv = 1.0 / (2.0 * delta);
            Self { own: inv, other: (2.0 * delta - 1.0) * inv, same_cell: true, add_scale: inv }
        }
    }
}

#[cfg(test)]
mod motion_tests {
    use super::*;
    use crate::grid::{Boundaries, Dims};

    fn path(points: &[(f64, [f64; 3])]) -> Obstacle {
        let shape = Shape::Sphere { center: [10.0; 3], radius: 2.0 };
        Obstacle::along(shape, points.iter().map(|&(t, offset)| Waypoint::at(t, offset)).collect())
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

#[cfg(test)]
mod shape_tests;
