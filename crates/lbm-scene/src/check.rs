//! [`SceneFile::check`]: every field checked, every problem collected, each
//! naming the key the user wrote. The rules of the solver are lbm-core's
//! (`check_tau`, `check_velocity`, `validate_obstacles`, ...): this module
//! calls them and maps their errors to scene keys; it checks by itself only
//! what lbm-core cannot know (the run length, outputs, the memory budget).

use lbm_core::error::LbmError;
use lbm_core::geometry::{Obstacle, Shape, Waypoint, validate_obstacles};
use lbm_core::grid::{
    Boundaries, Dims, Face, FaceBc, GridSpec, check_force, check_outlet_rho, check_tau, check_velocity,
};
use lbm_core::render::{Camera, Light, RenderParams};
use lbm_core::smoke::SmokeSource;
use std::path::PathBuf;

use crate::file::RampDef;
use crate::{
    AnimationFormat, AnimationPlan, MAX_VORTICITY, MAX_WALL_GAP_CELLS, ObstacleDef, PngDef, PngPlan, Problem, Scene,
    SceneError, SceneFile, budget, format_vec, problem, reason_of,
};

impl SceneFile {
    /// Checks every field, collecting every problem; returns the scene in lattice units.
    pub fn check(&self) -> Result<Scene, SceneError> {
        let mut p: Vec<Problem> = Vec::new();
        let given = &self.domain.size;
        let size: [usize; 3] = match given[..] {
            [x, y, z] => [x, y, z],
            [x, y] => {
                p.push(problem(
                    "domain.size",
                    format!("{given:?}"),
                    "2-D scenes (D2Q9) are not supported: the scene pipeline (obstacles, patches, smoke, \
                     rendering) is 3-D; give [nx, ny, nz], e.g. a thin slab periodic in z for a 2-D flow",
                ));
                [x, y, 3]
            }
            _ => {
                p.push(problem("domain.size", format!("{given:?}"), "give three cell counts [nx, ny, nz]"));
                [3; 3]
            }
        };
        if given.len() != 3 {
            // Everything else is placed in the domain: checked against a
            // stand-in it would only add problems that are not there.
            return Err(SceneError { problems: p });
        }
        if given.len() == 3 && size.iter().any(|&v| v < 3) {
            p.push(problem("domain.size", format!("{size:?}"), "every axis needs at least 3 cells"));
        }
        let dims = Dims::new(size[0].max(3), size[1].max(3), size[2].max(3));

        // Relaxation time. Each problem names the key that produced it.
        let f = &self.fluid;
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let mut tau_key = "fluid.viscosity";
        let (tau, tau_note) = match (f.viscosity, f.reynolds) {
            (Some(nu), None) => {
                let tau = GridSpec::tau_from_viscosity(nu);
                (tau, format!("tau = {tau:.4} from viscosity {nu}"))
            }
            (None, Some(re)) => {
                tau_key = "fluid.reynolds";
                let mut ok = true;
                if !positive(re) {
                    p.push(problem("fluid.reynolds", re, "must be positive and finite"));
                    ok = false;
                }
                if let Some(u) = f.velocity {
                    if !positive(u) {
                        p.push(problem("fluid.velocity", u, "a speed in lattice units: must be positive and finite"));
                        ok = false;
                    } else if let Err(e) = check_velocity("fluid.velocity", [u, 0.0, 0.0]) {
                        let reason = format!("{}; keep it below 0.1 (Mach 0.17)", reason_of(&e));
                        p.push(problem("fluid.velocity", u, reason));
                        ok = false;
                    }
                }
                if let Some(l) = f.length
                    && !positive(l)
                {
                    p.push(problem("fluid.length", l, "must be positive and finite (coarse cells)"));
                    ok = false;
                }
                match (f.length, f.velocity) {
                    (Some(l), Some(u)) if ok => {
                        let nu = u * l / re;
                        let tau = GridSpec::tau_from_viscosity(nu);
                        (tau, format!("tau = {tau:.4} from Re = {re} (U = {u}, L = {l}: nu = {nu:.5})"))
                    }
                    (Some(_), Some(_)) => (1.0, String::new()),
                    _ => {
                        p.push(problem(
                            "fluid.reynolds",
                            re,
                            "needs fluid.length and fluid.velocity (lattice units) to give a viscosity",
                        ));
                        (1.0, String::new())
                    }
                }
            }
            (Some(nu), Some(re)) => {
                p.push(problem("fluid", format!("viscosity = {nu}, reynolds = {re}"), "give one of the two"));
                (1.0, String::new())
            }
            (None, None) => {
                p.push(problem("fluid", "(none)", "needs viscosity or reynolds"));
                (1.0, String::new())
            }
        };
        if let Err(e) = check_tau(tau) {
            let value = match tau_key {
                "fluid.reynolds" => format!(
                    "{} (viscosity {}, tau = {tau})",
                    f.reynolds.unwrap_or(f64::NAN),
                    GridSpec::viscosity_from_tau(tau)
                ),
                _ => format!("{} (tau = {tau})", f.viscosity.unwrap_or(f64::NAN)),
            };
            p.push(problem(tau_key, value, reason_of(&e)));
        } else if (tau as f32) <= 0.5 || 1.0 / (tau as f32) >= 2.0 {
            // The kernels run in f32: a tau this close to 1/2 is 1/2 there.
            let given = match tau_key {
                "fluid.reynolds" => f.reynolds.unwrap_or(f64::NAN),
                _ => f.viscosity.unwrap_or(f64::NAN),
            };
            p.push(problem(
                tau_key,
                format!("{given} (tau = {tau})"),
                "tau rounds to 0.5 in f32 (omega = 2): no viscosity is left; lower the Reynolds number or raise the viscosity",
            ));
        }

        // Faces.
        let mut faces = [FaceBc::WALL; 6];
        let b = &self.boundaries;
        for (face, def) in Face::ALL.iter().zip([&b.x_min, &b.x_max, &b.y_min, &b.y_max, &b.z_min, &b.z_max]) {
            let Some(def) = def else { continue };
            let key = format!("boundaries.{}", face.name());
            match def.to_bc() {
                Ok(bc) => {
                    if let FaceBc::Wall { velocity } | FaceBc::Inlet { velocity, .. } = bc
                        && let Err(e) = check_velocity("velocity", velocity)
                    {
                        p.push(problem(format!("{key}.velocity"), format_vec(velocity), reason_of(&e)));
                        continue;
                    }
                    if let FaceBc::PressureOutlet { rho } = bc
                        && let Err(e) = check_outlet_rho(rho)
                    {
                        p.push(problem(format!("{key}.rho"), rho, reason_of(&e)));
                        continue;
                    }
                    faces[*face as usize] = bc;
                }
                Err(reason) => p.push(problem(key, def.to_string(), reason)),
            }
        }
        // Parabolic inlets, once every face is known.
        let mut parabolic = faces;
        for (face, def) in Face::ALL.iter().zip([&b.x_min, &b.x_max, &b.y_min, &b.y_max, &b.z_min, &b.z_max]) {
            if let (Some(def), FaceBc::Inlet { velocity, .. }) = (def, faces[*face as usize])
                && def.parabolic()
            {
                let profile = lbm_core::grid::InletProfile::parabolic(&faces, *face, dims);
                if profile == (lbm_core::grid::InletProfile::Parabolic { lo: [0.0; 3], hi: [0.0; 3] }) {
                    p.push(problem(
                        format!("boundaries.{}.profile", face.name()),
                        "\"parabolic\"",
                        "no other axis has walls on both sides to bound the profile",
                    ));
                }
                parabolic[*face as usize] = FaceBc::Inlet { velocity, profile };
            }
        }
        let boundaries = Boundaries { faces: parabolic };
        // A bad tau or force was reported above under its own key: the grid
        // is checked with stand-ins, so that its other problems still show.
        let mut coarse = GridSpec::new(dims, tau.max(0.500001), boundaries);
        // The channel's lowest acoustic mode, if an inlet faces a pressure
        // outlet: what an inlet ramp must not excite.
        let acoustics = coarse.channel_acoustics();
        let any_inlet = [&b.x_min, &b.x_max, &b.y_min, &b.y_max, &b.z_min, &b.z_max]
            .iter()
            .any(|d| d.as_ref().is_some_and(|d| d.kind == crate::file::FaceKind::Inlet));
        let (inlet_ramp, ramp_given) = match &b.inlet_ramp {
            None => (0.0, Some("none (a sudden start)".to_string())),
            Some(RampDef::Steps(r)) => {
                if !(r.is_finite() && *r > 0.0) {
                    p.push(problem("boundaries.inlet_ramp", r, "must be a positive number of coarse steps"));
                    (0.0, None)
                } else if !any_inlet {
                    p.push(problem("boundaries.inlet_ramp", r, "no face is an inlet: there is nothing to ramp"));
                    (0.0, None)
                } else {
                    (*r, Some(format!("{r}")))
                }
            }
            Some(RampDef::Named(name)) if name == "auto" => match acoustics {
                Some(c) => (lbm_core::grid::QUIET_RAMP_PERIODS * c.period, None),
                None => {
                    p.push(problem(
                        "boundaries.inlet_ramp",
                        "\"auto\"",
                        "needs an inlet face opposite a pressure_outlet face (the channel whose acoustic period it \
                         is timed by); give the ramp in coarse steps",
                    ));
                    (0.0, None)
                }
            },
            Some(RampDef::Named(name)) => {
                p.push(problem(
                    "boundaries.inlet_ramp",
                    format!("\"{name}\""),
                    "must be a positive number of coarse steps or \"auto\"",
                ));
                (0.0, None)
            }
        };
        let mut warnings = Vec::new();
        if let (Some(c), Some(given)) = (acoustics, ramp_given) {
            let left = lbm_core::grid::ramp_ringing(inlet_ramp, c.period);
            if left > 0.01 {
                warnings.push(format!(
                    "warning: boundaries.inlet_ramp = {given}: the channel from {} to {} rings with a period of \
                     {:.1} coarse steps and a viscous decay time in the bulk of {:.2e} steps, and this start leaves about {:.0} % \
                     of a sudden start's standing pressure wave in it; inlet_ramp = \"auto\" ramps over {:.0} \
                     steps ({} periods), where the channel's modes cancel",
                    c.inlet.name(),
                    c.outlet.name(),
                    c.period,
                    c.decay,
                    100.0 * left,
                    lbm_core::grid::QUIET_RAMP_PERIODS * c.period,
                    lbm_core::grid::QUIET_RAMP_PERIODS,
                ));
            }
        }
        match self.fluid.collision() {
            Ok(c) => coarse.collision = c,
            Err((key, value, reason)) => p.push(problem(key, value, reason)),
        }
        let force = self.fluid.force.unwrap_or([0.0; 3]);
        match check_force(force) {
            Ok(()) => coarse.force = force,
            Err(e) => p.push(problem("fluid.force", format_vec(force), reason_of(&e))),
        }
        if let Err(e) = coarse.validate(19, 4, 3) {
            // Velocities and densities were checked per face above.
            match &e {
                LbmError::GridSize { .. } => p.push(problem("domain.size", format!("{size:?}"), reason_of(&e))),
                _ => p.push(problem("boundaries", "", reason_of(&e))),
            }
        }
        for f in Face::ALL {
            if let FaceBc::Wall { velocity } | FaceBc::Inlet { velocity, .. } = boundaries.get(f) {
                warnings.extend(lbm_core::grid::mach_warning(f.name(), velocity));
            }
        }

        // Obstacles.
        let shapes = crate::file::ShapeContext { size, base: &self.base };
        let mut obstacles = Vec::new();
        for (i, o) in self.obstacles.iter().enumerate() {
            let key = format!("obstacles[{i}]");
            match o.shape_def().to_shape(&key, &shapes) {
                Ok(shape) => {
                    let ob = match (&o.waypoints, o.velocity) {
                        (Some(_), Some(_)) => {
                            p.push(problem(
                                format!("{key}.waypoints"),
                                "given with velocity",
                                "give either velocity or waypoints, not both",
                            ));
                            Obstacle::fixed(shape.clone())
                        }
                        (Some(w), None) if w.iter().any(|q| q.len() != 4 && q.len() != 7) => {
                            let j = w.iter().position(|q| q.len() != 4 && q.len() != 7).unwrap_or(0);
                            p.push(problem(
                                format!("{key}.waypoints[{j}]"),
                                format!("{:?}", w[j]),
                                "a waypoint is [t, x, y, z] or [t, x, y, z, rx, ry, rz] (a turn in radians)",
                            ));
                            Obstacle::fixed(shape.clone())
                        }
                        (Some(w), None) => {
                            // The shape is placed where its path starts (offset 0
                            // there), so that a patch following it is placed and
                            // checked where it first is, not where the shape's own
                            // keys put it (a mesh file's origin, say).
                            let c = shape.center();
                            let first = w.first().map_or(c, |q| [q[1], q[2], q[3]]);
                            let start = if w.first().is_some_and(|q| q.iter().all(|v| v.is_finite())) {
                                shape.translated(std::array::from_fn(|a| first[a] - c[a]))
                            } else {
                                shape.clone()
                            };
                            let c = start.center();
                            let path = w.iter().map(|q| {
                                let at = Waypoint::at(q[0], std::array::from_fn(|a| q[a + 1] - c[a]));
                                if q.len() == 7 { at.turned([q[4], q[5], q[6]]) } else { at }
                            });
                            Obstacle::along(start, path.collect())
                        }
                        (None, v) => Obstacle::moving(shape.clone(), v.unwrap_or([0.0; 3])),
                    };
                    let ob = match o.walls() {
                        Ok(w) => ob.with_walls(w),
                        Err(reason) => {
                            p.push(problem(format!("{key}.walls"), o.walls.as_deref().unwrap_or(""), reason));
                            ob
                        }
                    };
                    // Waypoints with turns (or refused above for their length).
                    let turning_path = o.waypoints.as_ref().is_some_and(|w| w.iter().any(|q| q.len() != 4));
                    let ob = match (o.angular_velocity, o.pivot) {
                        (None, Some(_)) if turning_path && !ob.path_turns() => ob,
                        (None, Some(q)) if turning_path => {
                            // The pivot moves with the shape to where its path starts.
                            let moved = lbm_core::geometry::vec3::sub(ob.shape.center(), shape.center());
                            ob.with_spin([0.0; 3], std::array::from_fn(|a| q[a] + moved[a]))
                        }
                        (None, Some(v)) => {
                            p.push(problem(
                                format!("{key}.pivot"),
                                format_vec(v),
                                "applies with angular_velocity or turning waypoints only",
                            ));
                            ob
                        }
                        (Some(w), pivot) => {
                            // The pivot moves with the shape to where its path starts.
                            let moved = lbm_core::geometry::vec3::sub(ob.shape.center(), shape.center());
                            let pivot = pivot.map_or(ob.shape.center(), |q| std::array::from_fn(|a| q[a] + moved[a]));
                            ob.with_spin(w, pivot)
                        }
                        (None, None) => ob,
                    };
                    if let Err(e) = validate_obstacles(&coarse, std::slice::from_ref(&ob)) {
                        p.push(obstacle_problem(&coarse, &key, o, &shape, &e));
                    } else if let Some(pr) = self.leaves_during_run(&coarse, &key, o, &ob) {
                        p.push(pr);
                    }
                    for v in ob.segment_velocities() {
                        warnings.extend(lbm_core::grid::mach_warning(&format!("{key}.velocity"), v));
                    }
                    obstacles.push(ob);
                }
                Err(e) => {
                    p.push(e);
                    obstacles.push(Obstacle::fixed(Shape::Sphere { center: [0.0; 3], radius: 1.0 }));
                }
            }
        }

        // Patches: each checked against its parent grid, then siblings for overlap.
        let patches = self.check_patches(&coarse, &obstacles, &mut p);

        // Smoke.
        let mut smoke = Vec::new();
        if let Some(s) = &self.smoke {
            if s.sources.is_empty() {
                p.push(problem("smoke.sources", "[]", "a smoke section needs at least one source"));
            }
            for (i, src) in s.sources.iter().enumerate() {
                let key = format!("smoke.sources[{i}]");
                if src.shape == crate::ShapeKind::Mesh {
                    p.push(problem(
                        format!("{key}.shape"),
                        "\"mesh\"",
                        "smoke sources are spheres, boxes, cylinders or capsules; a mesh can be an obstacle",
                    ));
                    continue;
                }
                match src.shape_def().to_shape(&key, &shapes) {
                    Ok(shape) => {
                        if !(src.density.is_finite() && src.density > 0.0) {
                            p.push(problem(format!("{key}.density"), src.density, "must be positive"));
                        }
                        let (lo, hi) = shape.bounds();
                        if (0..3).any(|a| hi[a] < -0.5 || lo[a] > size[a] as f64 - 0.5) {
                            p.push(problem(
                                key.clone(),
                                shape.to_string(),
                                format!(
                                    "lies entirely outside the domain (cells 0..{} x 0..{} x 0..{})",
                                    size[0] - 1,
                                    size[1] - 1,
                                    size[2] - 1
                                ),
                            ));
                        }
                        smoke.push(SmokeSource { shape, density: src.density as f32 });
                    }
                    Err(e) => p.push(e),
                }
            }
        }
        let smoke_resolution = self.smoke.as_ref().and_then(|s| s.resolution).unwrap_or(1);
        if let Err(reason) = crate::patches::check_smoke_resolution(smoke_resolution, true) {
            p.push(problem("smoke.resolution", smoke_resolution, reason));
        }
        let smoke_cutoff =
            self.smoke.as_ref().and_then(|s| s.cutoff).unwrap_or(lbm_core::smoke::SmokeParams::default().cutoff);
        if !(0.0..1.0).contains(&smoke_cutoff) {
            p.push(problem(
                "smoke.cutoff",
                smoke_cutoff,
                "must be at least 0 and below 1 (a fraction of the largest source density)",
            ));
        }
        let vorticity = self.vorticity.as_ref().map_or(0.0, |v| v.strength);
        if !(vorticity.is_finite() && vorticity >= 0.0) {
            p.push(problem("vorticity.strength", vorticity, "must be zero or positive"));
        } else if vorticity > MAX_VORTICITY {
            p.push(problem(
                "vorticity.strength",
                vorticity,
                format!(
                    "above {MAX_VORTICITY}: the confinement force eps h |omega| (|omega| up to about 0.2 per step) \
                     would add more than 0.1 lattice units of speed per step; 0.2 blew up a 24x14x14 channel past a sphere \
                     within 150 steps; the shipped scenes use 0.005"
                ),
            ));
        }

        let wall_gap = self.vorticity.as_ref().and_then(|v| v.wall_gap).unwrap_or(0.0);
        if !(wall_gap.is_finite() && wall_gap >= 0.0) {
            p.push(problem("vorticity.wall_gap", wall_gap, "must be finite, zero or positive (coarse cells)"));
        }

        // Outputs.
        let out = self.output.clone().unwrap_or_default();
        let every_ok = |p: &mut Vec<Problem>, key: &str, v: u64| {
            if v == 0 {
                p.push(problem(key, 0, "must be at least 1"));
            }
        };
        let domain_center = [(size[0] as f64 - 1.0) / 2.0, (size[1] as f64 - 1.0) / 2.0, (size[2] as f64 - 1.0) / 2.0];
        // One frame plan for PNG frames and for the animation: `g` gives the
        // camera, light and extinction, `w x h` the size; problems with the
        // size are named under `size_key`.
        let frame_plan = |p: &mut Vec<Problem>, g: &PngDef, every: u64, (w, h): (usize, usize), size_key: &str| {
            let cam = g.camera.clone().unwrap_or_default();
            if w == 0 || h == 0 || w > 8192 || h > 8192 {
                p.push(problem(size_key, format!("{w}x{h}"), "must be 1..=8192"));
            }
            let fov = cam.fov.unwrap_or(40.0);
            if !(fov > 1.0 && fov < 170.0) {
                p.push(problem("output.png.camera.fov", fov, "degrees, between 1 and 170"));
            }
            let (w, h) = (w.clamp(1, 8192), h.clamp(1, 8192));
            let mut camera = match cam.eye {
                Some(eye) => Camera::looking_at(eye, cam.target.unwrap_or(domain_center)),
                None => {
                    // From the front, above and a little upstream, as close as
                    // the whole domain box (walls at -1/2 and n - 1/2) allows.
                    let lo = [-0.5; 3];
                    let hi = size.map(|n| n as f64 - 0.5);
                    let mut c = Camera::framing(lo, hi, [0.2, -0.6, -2.2], fov.clamp(1.0, 170.0), w, h, 0.92);
                    if let Some(t) = cam.target {
                        c.eye = std::array::from_fn(|a| c.eye[a] + t[a] - c.target[a]);
                        c.target = t;
                    }
                    c
                }
            };
            camera.width = w;
            camera.height = h;
            camera.fov_deg = fov.clamp(1.0, 170.0);
            if let Some(up) = cam.up {
                camera.up = up;
            }
            let lt = g.light.clone().unwrap_or_default();
            let mut light = Light::default();
            if let Some(d) = lt.direction {
                if d.iter().all(|&c| c == 0.0) {
                    p.push(problem("output.png.light.direction", format!("{d:?}"), "must not be zero"));
                }
                light.direction = d;
            }
            if let Some(i) = lt.intensity {
                light.intensity = i;
            }
            let mut params = RenderParams::default();
            if let Some(e) = g.extinction {
                if e.is_nan() || e <= 0.0 {
                    p.push(problem("output.png.extinction", e, "must be positive"));
                }
                params.extinction = e;
            }
            if let Some(e) = g.exposure {
                if !(e > 0.0 && e <= f32::MAX as f64) {
                    p.push(problem("output.png.exposure", e, "must be positive and finite in f32 (the GPU's)"));
                }
                params.exposure = e;
            }
            if let Some(o) = &g.outline {
                let mut ol = lbm_core::render::Outline::default();
                if let Some(c) = o.color {
                    if !c.iter().all(|v| (0.0..=1.0).contains(v)) {
                        p.push(problem("output.png.outline.color", format!("{c:?}"), "must be sRGB values in [0, 1]"));
                    }
                    ol.color = c.map(lbm_core::render::srgb_to_linear);
                }
                if let Some(w) = o.width {
                    if !(0.25..=16.0).contains(&w) {
                        p.push(problem("output.png.outline.width", w, "must be from 0.25 to 16 (pixels)"));
                    }
                    ol.width = w;
                }
                params.outline = Some(ol);
            }
            if let Some(e) = g.encoding {
                params.encoding = match e {
                    crate::EncodingDef::Srgb => lbm_core::render::Encoding::Srgb,
                    crate::EncodingDef::Linear => lbm_core::render::Encoding::Linear,
                };
            }
            PngPlan { every: every.max(1), camera, light, params }
        };
        let png = out.png.as_ref().map(|g| {
            every_ok(&mut p, "output.png.every", g.every);
            frame_plan(&mut p, g, g.every, (g.width.unwrap_or(512), g.height.unwrap_or(512)), "output.png.width/height")
        });
        let animation = out.animation.as_ref().map(|a| {
            every_ok(&mut p, "output.animation.every", a.every);
            let fps = a.fps.unwrap_or(15);
            if !(1..=50).contains(&fps) {
                p.push(problem(
                    "output.animation.fps",
                    fps,
                    "must be 1..=50 (a GIF stores whole centiseconds, and players slow delays under 2 to 10)",
                ));
            }
            let base = out.png.as_ref().map_or((320, 320), |g| (g.width.unwrap_or(512), g.height.unwrap_or(512)));
            let size = (a.width.unwrap_or(base.0), a.height.unwrap_or(base.1));
            // The camera, light and extinction of [output.png] were checked
            // (and named) above: only the size's problems count here.
            let mut own = Vec::new();
            let defaults = PngDef { every: a.every, ..PngDef::default() };
            let frame = frame_plan(
                &mut own,
                out.png.as_ref().unwrap_or(&defaults),
                a.every,
                size,
                "output.animation.width/height",
            );
            p.extend(own.into_iter().filter(|q| q.key == "output.animation.width/height"));
            AnimationPlan { format: a.format.unwrap_or(AnimationFormat::Gif), fps: fps.clamp(1, 50), frame }
        });
        if let Some(v) = out.vtk.as_ref() {
            every_ok(&mut p, "output.vtk.every", v.every);
        }
        if let Some(v) = out.forces.as_ref() {
            every_ok(&mut p, "output.forces.every", v.every);
            if self.obstacles.is_empty() {
                p.push(problem("output.forces", "set", "the scene has no obstacles"));
            }
        }
        let probes = out.probes.as_ref().map(|pr| {
            every_ok(&mut p, "output.probes.every", pr.every);
            for (i, pt) in pr.points.iter().enumerate() {
                if (0..3).any(|a| !(pt[a] >= 0.0 && pt[a] <= size[a] as f64 - 1.0)) {
                    p.push(problem(format!("output.probes.points[{i}]"), format!("{pt:?}"), "outside the domain"));
                }
            }
            (pr.every.max(1), pr.points.clone())
        });
        if self.steps == 0 {
            p.push(problem("steps", 0, "must be at least 1"));
        }
        if self.fluid.check_every == Some(0) {
            p.push(problem("fluid.check_every", 0, "must be at least 1"));
        }

        if !p.is_empty() {
            return Err(SceneError { problems: p });
        }
        coarse.tau = tau;
        let scene = Scene {
            steps: self.steps,
            backend: self.backend,
            coarse,
            tau,
            tau_note,
            obstacles,
            patches,
            smoke,
            smoke_blend: self.smoke.as_ref().and_then(|s| s.blend_width).unwrap_or(3.0),
            smoke_resolution,
            smoke_cutoff,
            vorticity,
            vorticity_wall_gap: wall_gap,
            check_every: self.fluid.check_every.unwrap_or(50),
            inlet_ramp,
            acoustics,
            out_dir: out.dir.clone().unwrap_or_else(|| PathBuf::from("out")),
            png,
            animation,
            vtk_every: out.vtk.map(|v| v.every),
            forces_every: out.forces.map(|v| v.every),
            probes,
            warnings,
        };
        // The wall gap in cells of the finest grid: the GPU looks at every
        // cell of the (2k + 1)^3 box around each cell (shaders/vorticity.wgsl).
        let finest = (0..scene.patches.len()).map(|i| scene.total_ratio(i)).max().unwrap_or(1);
        let cells = crate::wall_gap_cells(wall_gap, 1.0 / finest as f64);
        if cells > MAX_WALL_GAP_CELLS {
            return Err(SceneError {
                problems: vec![problem(
                    "vorticity.wall_gap",
                    wall_gap,
                    format!(
                        "is {cells} cells of the finest grid (spacing 1/{finest}); at most {MAX_WALL_GAP_CELLS}: \
                         the shear layer it keeps the force off is a cell or two thick, and the GPU looks at \
                         every cell of the (2 cells + 1)^3 box around each cell"
                    ),
                )],
            });
        }
        // One budget for every allocation the scene implies, before any is made.
        if let Some((limit, source)) = budget::available() {
            let items = budget::estimate(&scene);
            let total: u128 = items.iter().map(|i| i.bytes).sum();
            if total > limit {
                let top: Vec<String> =
                    items.iter().take(3).map(|i| format!("{} {:.2} GiB", i.what, budget::gib(i.bytes))).collect();
                return Err(SceneError {
                    problems: vec![problem(
                        items[0].key.clone(),
                        format!("{:.2} GiB in all", budget::gib(total)),
                        format!(
                            "the scene needs more memory than it may use ({:.2} GiB: {source}); largest: {}",
                            budget::gib(limit),
                            top.join(", ")
                        ),
                    )],
                });
            }
        }
        Ok(scene)
    }
}

impl SceneFile {
    /// Whether obstacle `o` (key `key`, built as `ob`, inside the domain at
    /// every waypoint or at step 0), moving at a constant velocity, leaves
    /// the domain before the last step (naming the step): the run length is
    /// the scene's, so lbm-core cannot check it. `None` when it stays inside.
    fn leaves_during_run(&self, coarse: &GridSpec, key: &str, o: &ObstacleDef, ob: &Obstacle) -> Option<Problem> {
        if o.waypoints.is_some() {
            return None;
        }
        let d = coarse.dims.arr();
        let v = o.velocity.unwrap_or([0.0; 3]);
        if v.iter().all(|c| c.is_finite()) && v.iter().any(|&c| c != 0.0) {
            let last = Obstacle::fixed(ob.shape.translated(v.map(|c| c * self.steps as f64)));
            if validate_obstacles(coarse, &[last]).is_err() {
                // The first whole step at which it is out.
                let (lo, hi) = ob.shape.bounds();
                let mut t_out = f64::INFINITY;
                for a in 0..3 {
                    if v[a] > 0.0 {
                        t_out = t_out.min((d[a] as f64 - 0.5 - hi[a]) / v[a]);
                    } else if v[a] < 0.0 {
                        t_out = t_out.min((-0.5 - lo[a]) / v[a]);
                    }
                }
                return Some(problem(
                    format!("{key}.velocity"),
                    format_vec(v),
                    format!(
                        "moves the obstacle out of {} after step {} of the run's {} steps",
                        domain_text(coarse),
                        t_out.floor().max(0.0) as u64,
                        self.steps
                    ),
                ));
            }
        }
        None
    }
}

/// The domain as messages describe it.
fn domain_text(coarse: &GridSpec) -> String {
    let d = coarse.dims.arr();
    format!("the domain (cells 0..{} x 0..{} x 0..{}, walls half a cell out)", d[0] - 1, d[1] - 1, d[2] - 1)
}

/// A core obstacle error (from [`validate_obstacles`] on obstacle `o`, key
/// `key`, shape `shape`) as a problem naming the key the user wrote: the
/// waypoint that leaves the domain, the path, the velocity, or the obstacle.
fn obstacle_problem(coarse: &GridSpec, key: &str, o: &ObstacleDef, shape: &Shape, e: &LbmError) -> Problem {
    let domain = domain_text(coarse);
    match e {
        LbmError::ObstacleOutside { what, waypoint: Some(j), .. } => {
            let q = o.waypoints.as_ref().and_then(|w| w.get(*j)).cloned().unwrap_or_default();
            let q: Vec<String> = q.iter().map(|v| v.to_string()).collect();
            problem(
                format!("{key}.waypoints[{j}]"),
                format!("[{}]", q.join(", ")),
                format!("puts the obstacle ({what}) outside {domain}"),
            )
        }
        LbmError::ObstacleOutside { what, waypoint: None, .. } => problem(key, what, format!("lies outside {domain}")),
        LbmError::InvalidParameter { field: "obstacle waypoints", value, reason } => {
            problem(format!("{key}.waypoints"), value, reason.clone())
        }
        LbmError::InvalidParameter { field: "obstacle spin", value, reason } if o.angular_velocity.is_none() => {
            // Waypoints that turn the body: only the pivot is the user's.
            problem(format!("{key}.pivot"), format_vec(o.pivot.unwrap_or([f64::NAN; 3])), format!("{value}: {reason}"))
        }
        LbmError::InvalidParameter { field: "obstacle spin", value, reason } => {
            let w = o.angular_velocity.unwrap_or([f64::NAN; 3]);
            problem(format!("{key}.angular_velocity"), format!("{} ({value})", format_vec(w)), reason.clone())
        }
        LbmError::InvalidParameter { field: "obstacle velocity", value, reason } => match o.velocity {
            Some(v) if o.waypoints.is_none() => problem(format!("{key}.velocity"), format_vec(v), reason.clone()),
            _ => problem(format!("{key}.waypoints"), value, reason.clone()),
        },
        other => problem(key, shape.to_string(), reason_of(other)),
    }
}
