//! The scene file as written: serde structs, unknown keys rejected.

use serde::Deserialize;
use std::path::PathBuf;

use crate::{Problem, format_vec, problem};
use lbm_core::geometry::Shape;
use lbm_core::grid::FaceBc;
use lbm_core::refine::Coupling;

/// Top level of a scene file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Coarse steps to run (default 1000).
    #[serde(default = "default_steps")]
    pub steps: u64,
    /// Backend: `cpu`, `gpu` or `auto` (default `auto`).
    #[serde(default)]
    pub backend: BackendChoice,
    /// The coarse grid.
    pub domain: DomainDef,
    /// Viscosity or Reynolds number, body force, check interval.
    pub fluid: FluidDef,
    /// Per-face conditions; a face not given is a wall at rest.
    #[serde(default)]
    pub boundaries: BoundariesDef,
    /// Obstacles, referred to by index.
    #[serde(default)]
    pub obstacles: Vec<ObstacleDef>,
    /// Fine grids.
    #[serde(default)]
    pub patches: Vec<PatchDef>,
    /// Smoke sources (no section: no smoke stage).
    pub smoke: Option<SmokeDef>,
    /// Vorticity confinement (no section or strength 0: no stage).
    pub vorticity: Option<VorticityDef>,
    /// Outputs.
    pub output: Option<OutputDef>,
    /// Folder that relative paths in the file (mesh files) start from: the
    /// scene file's own folder when it was read by [`crate::Scene::load`],
    /// else the working directory.
    #[serde(skip)]
    pub base: PathBuf,
}

fn default_steps() -> u64 {
    1000
}

/// Which device runs the scene.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BackendChoice {
    /// The rayon CPU backend.
    Cpu,
    /// The wgpu backend (fails if there is no adapter).
    Gpu,
    /// The GPU if one opens, else the CPU with a printed reason.
    #[default]
    Auto,
}

/// `[domain]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DomainDef {
    /// Coarse cells per axis, `[nx, ny, nz]` (a 2-D `[nx, ny]` is refused
    /// by name: there are no 2-D scenes).
    pub size: Vec<usize>,
}

/// `[fluid]`: give `viscosity`, or `reynolds` with `length` and `velocity`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluidDef {
    /// Kinematic viscosity, coarse lattice units; `tau = 3 nu + 1/2`.
    pub viscosity: Option<f64>,
    /// Reynolds number `U L / nu`.
    pub reynolds: Option<f64>,
    /// Reference length `L` for `reynolds`, coarse cells.
    pub length: Option<f64>,
    /// Reference speed `U` for `reynolds`, lattice units.
    pub velocity: Option<f64>,
    /// Uniform body force, coarse lattice units (default none).
    pub force: Option<[f64; 3]>,
    /// Instability check every this many steps (default 50).
    pub check_every: Option<u64>,
    /// Collision operator of every grid: `"bgk"` (default), `"trt"` or
    /// `"regularized"` (also spelled `"regularised"`).
    pub collision: Option<String>,
    /// TRT's magic parameter `Lambda` (default 1/4; 3/16 makes half-way
    /// bounce-back exact for Poiseuille flow). Only with `collision = "trt"`.
    pub magic: Option<f64>,
}

impl FluidDef {
    /// The collision operator the keys give, or why not (naming the key).
    pub fn collision(&self) -> Result<lbm_core::grid::Collision, (&'static str, String, String)> {
        use lbm_core::grid::Collision;
        let c = match self.collision.as_deref() {
            None | Some("bgk") => Collision::Bgk,
            Some("trt") => Collision::Trt { magic: self.magic.unwrap_or(0.25) },
            Some("regularized" | "regularised") => Collision::Regularized,
            Some(other) => {
                let why = "must be \"bgk\", \"trt\" or \"regularized\"".to_string();
                return Err(("fluid.collision", format!("{other:?}"), why));
            }
        };
        match (c, self.magic) {
            (Collision::Trt { magic }, _) if !(magic.is_finite() && magic > 0.0) => {
                Err(("fluid.magic", magic.to_string(), "TRT's magic parameter must be positive and finite".into()))
            }
            (Collision::Trt { .. }, _) | (_, None) => Ok(c),
            (_, Some(m)) => Err(("fluid.magic", m.to_string(), "applies to collision = \"trt\" only".into())),
        }
    }
}

/// `[boundaries]`: one entry per face.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundariesDef {
    /// Face x = 0.
    pub x_min: Option<FaceDef>,
    /// Face x = max.
    pub x_max: Option<FaceDef>,
    /// Face y = 0.
    pub y_min: Option<FaceDef>,
    /// Face y = max.
    pub y_max: Option<FaceDef>,
    /// Face z = 0.
    pub z_min: Option<FaceDef>,
    /// Face z = max.
    pub z_max: Option<FaceDef>,
    /// Coarse steps over which every inlet's velocity rises smoothly from
    /// rest to its full value (`RunParams::inlet_ramp`; default none), or
    /// `"auto"`: 2.5 periods of the channel's lowest acoustic mode.
    pub inlet_ramp: Option<RampDef>,
}

/// `inlet_ramp = 600` (coarse steps) or `inlet_ramp = "auto"`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum RampDef {
    /// Coarse steps.
    Steps(f64),
    /// A named choice: only `"auto"`.
    Named(String),
}

/// Kind of a face condition.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaceKind {
    /// Wraps to the opposite face (both must say so).
    Periodic,
    /// Half-way bounce-back, optionally moving tangentially (`velocity`).
    Wall,
    /// Velocity inlet (`velocity` required).
    Inlet,
    /// Zero-gradient outflow.
    Outflow,
    /// Outflow at fixed density (`rho`, default 1).
    PressureOutlet,
}

/// One face: `{ type = "inlet", velocity = [0.05, 0, 0] }`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaceDef {
    /// The condition.
    #[serde(rename = "type")]
    pub kind: FaceKind,
    /// Wall or inlet velocity, lattice units.
    pub velocity: Option<[f64; 3]>,
    /// Outlet density.
    pub rho: Option<f64>,
    /// Inlet only: `"uniform"` (default) or `"parabolic"` (Poiseuille's
    /// profile across every other axis bounded by walls on both sides,
    /// `velocity` at its peak).
    pub profile: Option<String>,
}

impl std::fmt::Display for FaceDef {
    /// As the user writes it: `{ type = "inlet", velocity = [0.05, 0, 0] }`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match self.kind {
            FaceKind::Periodic => "periodic",
            FaceKind::Wall => "wall",
            FaceKind::Inlet => "inlet",
            FaceKind::Outflow => "outflow",
            FaceKind::PressureOutlet => "pressure_outlet",
        };
        write!(f, "{{ type = \"{kind}\"")?;
        if let Some(v) = self.velocity {
            write!(f, ", velocity = [{}, {}, {}]", v[0], v[1], v[2])?;
        }
        if let Some(r) = self.rho {
            write!(f, ", rho = {r}")?;
        }
        if let Some(p) = &self.profile {
            write!(f, ", profile = \"{p}\"")?;
        }
        write!(f, " }}")
    }
}

impl FaceDef {
    /// True if the face asks for the parabolic inlet profile (the profile
    /// needs the other faces, so [`SceneFile::check`] sets it).
    pub fn parabolic(&self) -> bool {
        self.profile.as_deref() == Some("parabolic")
    }
    pub(crate) fn to_bc(&self) -> Result<FaceBc, String> {
        let no = |what: &str, set: bool| {
            if set { Err(format!("`{what}` does not apply to this face type")) } else { Ok(()) }
        };
        if self.kind != FaceKind::Inlet {
            no("profile", self.profile.is_some())?;
        } else if !matches!(self.profile.as_deref(), None | Some("uniform") | Some("parabolic")) {
            return Err("profile must be \"uniform\" or \"parabolic\"".to_string());
        }
        Ok(match self.kind {
            FaceKind::Periodic => {
                no("velocity", self.velocity.is_some())?;
                no("rho", self.rho.is_some())?;
                FaceBc::Periodic
            }
            FaceKind::Wall => {
                no("rho", self.rho.is_some())?;
                FaceBc::Wall { velocity: self.velocity.unwrap_or([0.0; 3]) }
            }
            FaceKind::Inlet => {
                no("rho", self.rho.is_some())?;
                FaceBc::inlet(self.velocity.ok_or("an inlet needs velocity = [ux, uy, uz]")?)
            }
            FaceKind::Outflow => {
                no("velocity", self.velocity.is_some())?;
                no("rho", self.rho.is_some())?;
                FaceBc::Outflow
            }
            FaceKind::PressureOutlet => {
                no("velocity", self.velocity.is_some())?;
                FaceBc::PressureOutlet { rho: self.rho.unwrap_or(1.0) }
            }
        })
    }
}

/// Kind of a shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShapeKind {
    /// `center` and `radius`.
    Sphere,
    /// `min` and `max` corners (and `rotation` about the centre).
    Box,
    /// `from`, `to` and `radius`; or `axis`, `center` and `radius` for one
    /// that spans the domain.
    Cylinder,
    /// `from`, `to` and `radius`: the points within `radius` of the segment.
    Capsule,
    /// A hollow cylinder (pipe wall): `radius` (outer) and `inner_radius`,
    /// with `from` and `to`, or `axis` and `center` to span the domain.
    Tube,
    /// A triangle mesh read from `file` (STL, binary or ASCII, or OBJ), with
    /// `scale`, `rotation` and `center`.
    Mesh,
}

/// `scale = 2.0` or `scale = [sx, sy, sz]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum ScaleDef {
    /// The same on every axis.
    Uniform(f64),
    /// Per axis.
    PerAxis([f64; 3]),
}

impl ScaleDef {
    /// Per-axis factors.
    pub fn factors(&self) -> [f64; 3] {
        match *self {
            ScaleDef::Uniform(s) => [s; 3],
            ScaleDef::PerAxis(s) => s,
        }
    }
}

/// The shape keys shared by obstacles and smoke sources (see
/// [`ObstacleDef`] for what each means).
#[derive(Clone, Debug, Default)]
pub struct ShapeDef {
    /// Sphere, box, cylinder, capsule or mesh (`None` only in [`Default`]).
    pub shape: Option<ShapeKind>,
    /// Sphere centre; spanning cylinder's axis point; where a mesh's centre goes.
    pub center: Option<[f64; 3]>,
    /// Sphere, cylinder or capsule radius, coarse cells.
    pub radius: Option<f64>,
    /// Tube: radius of its hole.
    pub inner_radius: Option<f64>,
    /// Box lower corner.
    pub min: Option<[f64; 3]>,
    /// Box upper corner.
    pub max: Option<[f64; 3]>,
    /// Cylinder or capsule: one end.
    pub from: Option<[f64; 3]>,
    /// Cylinder or capsule: the other end.
    pub to: Option<[f64; 3]>,
    /// Cylinder spanning the domain along `"x"`, `"y"` or `"z"`.
    pub axis: Option<String>,
    /// Mesh file, relative to the scene file.
    pub file: Option<PathBuf>,
    /// Mesh scale.
    pub scale: Option<ScaleDef>,
    /// Degrees about x, then y, then z (fixed axes), about the shape's centre.
    pub rotation: Option<[f64; 3]>,
}

/// What a shape needs from the scene: the domain and where files are.
pub(crate) struct ShapeContext<'a> {
    /// Coarse cells per axis.
    pub size: [usize; 3],
    /// Folder of the scene file (mesh paths are relative to it).
    pub base: &'a std::path::Path,
}

impl ShapeDef {
    pub(crate) fn to_shape(&self, key: &str, cx: &ShapeContext<'_>) -> Result<Shape, Problem> {
        use lbm_core::geometry::Rotation;
        let kind = self.shape.unwrap_or(ShapeKind::Sphere);
        let name = format!("{kind:?}").to_lowercase();
        let miss = |what: &str| problem(format!("{key}.{what}"), "(missing)", format!("a {name} needs {what}"));
        let set: [(&str, bool); 10] = [
            ("center", self.center.is_some()),
            ("radius", self.radius.is_some()),
            ("inner_radius", self.inner_radius.is_some()),
            ("min", self.min.is_some()),
            ("max", self.max.is_some()),
            ("from", self.from.is_some()),
            ("to", self.to.is_some()),
            ("axis", self.axis.is_some()),
            ("file", self.file.is_some()),
            ("scale", self.scale.is_some()),
        ];
        let allowed: &[&str] = match kind {
            ShapeKind::Sphere => &["center", "radius"],
            ShapeKind::Box => &["min", "max"],
            ShapeKind::Cylinder => &["center", "radius", "from", "to", "axis"],
            ShapeKind::Capsule => &["radius", "from", "to"],
            ShapeKind::Tube => &["center", "radius", "inner_radius", "from", "to", "axis"],
            ShapeKind::Mesh => &["center", "file", "scale"],
        };
        if let Some((k, _)) = set.iter().find(|(k, on)| *on && !allowed.contains(k)) {
            return Err(problem(format!("{key}.{k}"), "set", format!("does not apply to a {name}")));
        }
        let radius = || -> Result<f64, Problem> {
            let r = self.radius.ok_or_else(|| miss("radius"))?;
            if !(r.is_finite() && r > 0.0) {
                return Err(problem(format!("{key}.radius"), r, "must be positive"));
            }
            Ok(r)
        };
        let finite = |what: &str, v: [f64; 3]| -> Result<[f64; 3], Problem> {
            if v.iter().all(|c| c.is_finite()) {
                Ok(v)
            } else {
                Err(problem(format!("{key}.{what}"), format_vec(v), "must be finite"))
            }
        };
        let rotation = match self.rotation {
            Some(r) => Rotation::from_degrees_xyz(finite("rotation", r)?),
            None => Rotation::IDENTITY,
        };
        let shape = match kind {
            ShapeKind::Sphere => Shape::Sphere {
                center: finite("center", self.center.ok_or_else(|| miss("center"))?)?,
                radius: radius()?,
            },
            ShapeKind::Box => {
                let min = finite("min", self.min.ok_or_else(|| miss("min"))?)?;
                let max = finite("max", self.max.ok_or_else(|| miss("max"))?)?;
                if (0..3).any(|a| min[a] > max[a]) {
                    return Err(problem(format!("{key}.max"), format!("{max:?}"), format!("below min = {min:?}")));
                }
                Shape::Cuboid { min, max }
            }
            ShapeKind::Cylinder | ShapeKind::Capsule | ShapeKind::Tube => {
                let r = radius()?;
                let (a, b) = match (&self.axis, self.from, self.to) {
                    (Some(axis), None, None) => {
                        let k = match axis.as_str() {
                            "x" => 0,
                            "y" => 1,
                            "z" => 2,
                            _ => return Err(problem(format!("{key}.axis"), axis, "must be \"x\", \"y\" or \"z\"")),
                        };
                        let c = finite("center", self.center.ok_or_else(|| miss("center"))?)?;
                        // Ends on the domain's faces, half a cell beyond the last nodes.
                        let (mut a, mut b) = (c, c);
                        (a[k], b[k]) = (-0.5, cx.size[k] as f64 - 0.5);
                        (a, b)
                    }
                    (Some(_), _, _) => {
                        return Err(problem(
                            format!("{key}.axis"),
                            "set",
                            "give axis (spanning the domain) or from and to, not both",
                        ));
                    }
                    (None, from, to) => {
                        if self.center.is_some() {
                            return Err(problem(
                                format!("{key}.center"),
                                "set",
                                "with from and to, a cylinder needs no center",
                            ));
                        }
                        let a = finite("from", from.ok_or_else(|| miss("from (or axis)"))?)?;
                        let b = finite("to", to.ok_or_else(|| miss("to"))?)?;
                        if kind != ShapeKind::Capsule && a == b {
                            return Err(problem(
                                format!("{key}.to"),
                                format_vec(b),
                                format!("equals from: a {name} needs two distinct ends"),
                            ));
                        }
                        (a, b)
                    }
                };
                match kind {
                    ShapeKind::Cylinder => Shape::Cylinder { a, b, radius: r },
                    ShapeKind::Capsule => Shape::Capsule { a, b, radius: r },
                    _ => {
                        let inner = self.inner_radius.ok_or_else(|| miss("inner_radius"))?;
                        if !(inner.is_finite() && inner >= 0.0 && inner < r) {
                            return Err(problem(
                                format!("{key}.inner_radius"),
                                inner,
                                format!("must be at least 0 and below radius = {r}"),
                            ));
                        }
                        Shape::Tube { a, b, inner, outer: r }
                    }
                }
            }
            ShapeKind::Mesh => {
                let file = self.file.as_ref().ok_or_else(|| miss("file"))?;
                let path = cx.base.join(file);
                let mesh = crate::mesh::load(&path)
                    .map_err(|reason| problem(format!("{key}.file"), file.display(), reason))?;
                let s = self.scale.map_or([1.0; 3], |s| s.factors());
                if !s.iter().all(|v| v.is_finite() && *v != 0.0) {
                    return Err(problem(format!("{key}.scale"), format_vec(s), "factors must be finite and nonzero"));
                }
                let (lo, hi) = mesh.bounds();
                let c0: [f64; 3] = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
                let c = finite("center", self.center.unwrap_or(c0))?;
                // Scale and turn about the file's bounding-box centre, which lands on `center`.
                let placed = mesh
                    .mapped(|p| {
                        let q = std::array::from_fn(|a| s[a] * (p[a] - c0[a]));
                        let r = rotation.apply(q);
                        std::array::from_fn(|a| c[a] + r[a])
                    })
                    .map_err(|e| problem(format!("{key}.scale"), format_vec(s), crate::reason_of(&e)))?;
                return Ok(Shape::Mesh(std::sync::Arc::new(placed)));
            }
        };
        let pivot = shape.center();
        Ok(shape.rotated(&rotation, pivot))
    }
}

/// Defines a scene struct with the shape keys of [`ShapeDef`] in front of
/// its own fields, and its `shape_def`. serde's `flatten` cannot share the
/// keys: it does not work with `deny_unknown_fields`.
macro_rules! with_shape_keys {
    ($(#[$m:meta])* pub struct $name:ident { $($(#[$fm:meta])* pub $f:ident: $t:ty,)* }) => {
        $(#[$m])*
        pub struct $name {
            /// Sphere, box, cylinder, capsule, tube or mesh.
            pub shape: ShapeKind,
            /// Sphere centre; for a cylinder along `axis`, a point on its axis; for
            /// a mesh, where the centre of its bounding box in the file goes.
            pub center: Option<[f64; 3]>,
            /// Sphere, cylinder or capsule radius, coarse cells; a tube's
            /// outer radius.
            pub radius: Option<f64>,
            /// Tube: radius of its hole (fluid), below `radius`.
            pub inner_radius: Option<f64>,
            /// Box lower corner.
            pub min: Option<[f64; 3]>,
            /// Box upper corner.
            pub max: Option<[f64; 3]>,
            /// Cylinder or capsule: centre of one end.
            pub from: Option<[f64; 3]>,
            /// Cylinder or capsule: centre of the other end.
            pub to: Option<[f64; 3]>,
            /// Cylinder through the whole domain along `"x"`, `"y"` or `"z"` (with
            /// `center` and `radius`, instead of `from` and `to`).
            pub axis: Option<String>,
            /// Mesh: an STL (binary or ASCII) or OBJ file, relative to the scene
            /// file. It must be closed (watertight).
            pub file: Option<PathBuf>,
            /// Mesh: scale factor, one number or `[sx, sy, sz]`, about its centre
            /// (default 1: file units are coarse cells).
            pub scale: Option<ScaleDef>,
            /// `[rx, ry, rz]` degrees about x, then y, then z (fixed axes), about
            /// the shape's centre (default none).
            pub rotation: Option<[f64; 3]>,
            $($(#[$fm])* pub $f: $t,)*
        }

        impl $name {
            /// The shape fields.
            pub fn shape_def(&self) -> ShapeDef {
                ShapeDef {
                    shape: Some(self.shape),
                    center: self.center,
                    radius: self.radius,
                    inner_radius: self.inner_radius,
                    min: self.min,
                    max: self.max,
                    from: self.from,
                    to: self.to,
                    axis: self.axis.clone(),
                    file: self.file.clone(),
                    scale: self.scale,
                    rotation: self.rotation,
                }
            }
        }
    };
}

with_shape_keys! {
/// `[[obstacles]]`: a shape and its motion.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleDef {
    /// Constant velocity, lattice units (default at rest).
    pub velocity: Option<[f64; 3]>,
    /// A path instead: `[[t, x, y, z], ...]`, the shape's centre at coarse
    /// step `t`, times increasing; straight at constant speed between
    /// waypoints, at rest before the first and after the last. A waypoint
    /// `[t, x, y, z, rx, ry, rz]` also turns the body to the rotation vector
    /// `r` (radians) about `pivot`, at constant angular velocity between.
    pub waypoints: Option<Vec<Vec<f64>>>,
    /// `"staircase"` (half-way bounce-back, the default) or
    /// `"interpolated"` (Bouzidi's, with the wall's distance on each link
    /// from the exact shape).
    pub walls: Option<String>,
    /// Spin: `[wx, wy, wz]`, radians per coarse step about the axis
    /// through `pivot` (right-handed). A body spun about its own axis of
    /// symmetry (a cylinder, capsule or tube about its axis, a sphere about
    /// its centre) keeps its cells and only moves its wall; any other turns.
    pub angular_velocity: Option<[f64; 3]>,
    /// The point the spin's axis goes through, coarse units, where the
    /// shape's keys put it (default: the shape's centre).
    pub pivot: Option<[f64; 3]>,
}
}

impl ObstacleDef {
    /// The wall rule `walls` names (staircase when absent), or why not.
    pub fn walls(&self) -> Result<lbm_core::geometry::Walls, String> {
        use lbm_core::geometry::Walls;
        match self.walls.as_deref() {
            None | Some("staircase") => Ok(Walls::Staircase),
            Some("interpolated") => Ok(Walls::Interpolated),
            Some(_) => Err("must be \"staircase\" or \"interpolated\"".to_string()),
        }
    }
}

/// `[[patches]]`: a fine grid.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatchDef {
    /// Fine nodes per axis.
    pub dims: [usize; 3],
    /// Refinement ratio `n >= 2` (default 2).
    #[serde(default = "default_ratio")]
    pub ratio: usize,
    /// Position of fine node 0, coarse units (a multiple of `1/(2n)`).
    pub origin: Option<[f64; 3]>,
    /// Follow this obstacle: the box is centred on it (plus `offset`) and moves with it.
    pub follow: Option<usize>,
    /// Offset of the box centre from the followed obstacle's centre, coarse units.
    pub offset: Option<[f64; 3]>,
    /// First coarse step with the patch (default 0).
    #[serde(default)]
    pub start: u64,
    /// Coarse step at which it is dropped (default never).
    pub stop: Option<u64>,
    /// `"one-way"` (the paper: the parent drives the patch and never reads
    /// it) or `"two-way"` (the parent also takes the fine solution inside
    /// the patch after each of its steps). Default two-way.
    pub coupling: Option<String>,
    /// Two-way only: Lagrava's filtered restriction (default false).
    #[serde(default)]
    pub filter: bool,
    /// How the parent's state is interpolated at the patch's interface:
    /// `"populations"` (the paper's eq. 2: trilinear, population by
    /// population) or `"moments"` (rho, u and f - f^eq, tri-quadratic).
    /// Default: populations for a one-way patch, moments for a two-way one.
    pub interpolation: Option<String>,
    /// Nest the patch in this earlier patch (its index in `patches`): the
    /// ratio is then relative to that patch, the origin (still in coarse
    /// units) must be the parent's origin plus a multiple of `1/(2n)` parent
    /// cells, and the box must stay one parent cell inside the parent's
    /// interface. Default: on the coarse grid.
    pub parent: Option<usize>,
    /// Smoke density nodes per lattice node of this patch per axis (default
    /// 1; at most 8): smoke finer than the flow, advected with the patch's
    /// velocity interpolated. Needs a `[smoke]` section.
    pub smoke_resolution: Option<usize>,
}

impl PatchDef {
    /// The interpolation mode `interpolation` asks for (`None`: the coupling's default).
    pub fn interpolation(&self) -> Result<Option<lbm_core::refine::InterpMode>, String> {
        use lbm_core::refine::InterpMode;
        match self.interpolation.as_deref() {
            None => Ok(None),
            Some("populations") => Ok(Some(InterpMode::Populations)),
            Some("moments") => Ok(Some(InterpMode::Moments)),
            Some(_) => Err("must be \"populations\" or \"moments\"".to_string()),
        }
    }
    /// The coupling named by `coupling` (two-way when absent), or the
    /// reason the value is rejected.
    pub fn coupling(&self) -> Result<Coupling, String> {
        match self.coupling.as_deref() {
            None | Some("two-way") => Ok(Coupling::TwoWay),
            Some("one-way") => Ok(Coupling::OneWay),
            Some(_) => Err("must be \"one-way\" or \"two-way\"".to_string()),
        }
    }
}

fn default_ratio() -> usize {
    2
}

/// `[smoke]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmokeDef {
    /// Emitting regions.
    pub sources: Vec<SourceDef>,
    /// Blend width across patch edges, the patch's lattice nodes (default 3).
    pub blend_width: Option<f64>,
    /// Density nodes per coarse lattice node per axis (default 1; at most
    /// 8). A patch sets its own with `smoke_resolution`.
    pub resolution: Option<usize>,
    /// Advected values below this fraction of the largest source density
    /// become 0 (default 1e-6; 0 keeps every value).
    pub cutoff: Option<f64>,
}

with_shape_keys! {
/// `[[smoke.sources]]`: a shape whose nodes are kept at `density`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceDef {
    /// Density kept inside (default 1).
    #[serde(default = "one")]
    pub density: f64,
}
}

fn one() -> f64 {
    1.0
}

/// `[vorticity]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VorticityDef {
    /// Confinement strength `eps` (0 disables the stage).
    pub strength: f64,
    /// Distance from the obstacles, in coarse cells, inside which no cell
    /// gets the force (default 0: every fluid cell does). Per axis, a box;
    /// each grid rounds it up to whole cells of its own.
    pub wall_gap: Option<f64>,
}

/// `[output]`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputDef {
    /// Folder (default `out`; `--out` overrides).
    pub dir: Option<PathBuf>,
    /// PNG frames.
    pub png: Option<PngDef>,
    /// An animation (GIF or numbered PNGs), rendered with `[output.png]`'s
    /// camera, light and extinction when that table is there.
    pub animation: Option<AnimationDef>,
    /// VTK ImageData snapshots of the coarse grid.
    pub vtk: Option<EveryDef>,
    /// Obstacle force CSV.
    pub forces: Option<EveryDef>,
    /// Point probe CSV.
    pub probes: Option<ProbesDef>,
}

/// An interval.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EveryDef {
    /// Every this many steps.
    pub every: u64,
}

/// `[output.png]`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PngDef {
    /// A frame every this many steps.
    pub every: u64,
    /// Width in pixels (default 512).
    pub width: Option<usize>,
    /// Height in pixels (default 512).
    pub height: Option<usize>,
    /// Extinction per unit density and length (default 0.25).
    pub extinction: Option<f64>,
    /// Factor on the linear colour before encoding (default 1).
    pub exposure: Option<f64>,
    /// `"srgb"` (default: gamma-correct, as viewers expect) or `"linear"`.
    pub encoding: Option<EncodingDef>,
    /// Camera (default: above and in front of the domain centre).
    pub camera: Option<CameraDef>,
    /// Light (default from above-left).
    pub light: Option<LightDef>,
    /// Lines along the edges of the domain box (default none).
    pub outline: Option<OutlineDef>,
}

/// `output.png.outline`: `{}` for the defaults.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutlineDef {
    /// Line colour, sRGB in [0, 1] (default 0.55 grey).
    pub color: Option<[f64; 3]>,
    /// Line width, pixels (default 1.5; 0.25 to 16).
    pub width: Option<f64>,
}

/// `[output.animation]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnimationDef {
    /// A frame every this many steps (and after the last step).
    pub every: u64,
    /// `"gif"` (default: one looping `animation.gif`) or `"png-seq"`
    /// (`anim_000020.png`, ...).
    pub format: Option<AnimationFormat>,
    /// Frames per second of playback (default 15; a GIF stores whole
    /// centiseconds, 1..=50).
    pub fps: Option<u32>,
    /// Width in pixels (default `[output.png]`'s, else 320).
    pub width: Option<usize>,
    /// Height in pixels (default `[output.png]`'s, else 320).
    pub height: Option<usize>,
}

/// `output.png.encoding`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EncodingDef {
    /// The sRGB transfer curve.
    Srgb,
    /// Linear values as they are.
    Linear,
}

/// How an animation is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AnimationFormat {
    /// One looping animated GIF, `animation.gif`.
    Gif,
    /// Numbered PNG frames, `anim_NNNNNN.png`.
    PngSeq,
}

/// `[output.png.camera]`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraDef {
    /// Eye, coarse units.
    pub eye: Option<[f64; 3]>,
    /// Point looked at (default the domain centre).
    pub target: Option<[f64; 3]>,
    /// Up vector (default +y).
    pub up: Option<[f64; 3]>,
    /// Vertical field of view, degrees (default 40).
    pub fov: Option<f64>,
}

/// `[output.png.light]`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightDef {
    /// Direction the light travels.
    pub direction: Option<[f64; 3]>,
    /// Intensity (default 1).
    pub intensity: Option<f64>,
}

/// `[output.probes]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProbesDef {
    /// Every this many steps.
    pub every: u64,
    /// Points, coarse units.
    pub points: Vec<[f64; 3]>,
}
