//! WGSL sources: the files in `shaders/`, the lattice constants generated
//! from [`lbm_core::lattice::D3Q19`], and the bindings of fields split over
//! several storage buffers.
//!
//! A stage's full source is, in order: the generated lattice constants, the
//! generated split-field bindings and accessors, `shaders/shared/common.wgsl`,
//! then the stage file. WGSL declarations are order-free, so the files use
//! `Q`, `E`, `W`, `OPP`, `src_load(q, c)`, `dst_store(q, c, v)` and so on as
//! if they were written there.

use std::fmt::Write;

use lbm_core::lattice::{D3Q19, Lattice};

/// `shaders/shared/common.wgsl`: uniform, cell flags, wall table, `feq`, pull rule.
pub const COMMON: &str = include_str!("../../../shaders/shared/common.wgsl");

/// One WGSL file of `shaders/` and what it needs generated in front of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShaderFile {
    /// Path relative to the repository root, for messages.
    pub path: &'static str,
    /// Its text.
    pub text: &'static str,
    /// Split fields it binds beside the force field of group 0.
    pub fields: &'static [SplitField],
    /// Files whose text goes in front of this one (after `common.wgsl`), in
    /// order: shared declarations and functions of other stages it calls.
    /// Their split fields are bound too.
    pub deps: &'static [ShaderFile],
}

/// A field of `planes` planes of one f32 per cell, stored as groups of
/// planes in separate buffers (one binding each) so that no binding passes
/// the adapter's `max_storage_buffer_binding_size`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SplitField {
    /// Name prefix: bindings `<name>_0..`, accessors `<name>_load` and `<name>_store`.
    pub name: &'static str,
    /// Bind group.
    pub group: u32,
    /// Binding of the first buffer; the others follow.
    pub first_binding: u32,
    /// Number of planes.
    pub planes: u32,
    /// True for `read_write` (also generates `<name>_store`).
    pub writable: bool,
}

impl SplitField {
    /// Number of buffers (bindings) with at most `per` planes each.
    pub fn buffers(&self, per: u32) -> u32 {
        self.planes.div_ceil(per.clamp(1, self.planes))
    }
    /// Planes of buffer `g`: `start..end`.
    pub fn planes_of(&self, per: u32, g: u32) -> std::ops::Range<u32> {
        let per = per.clamp(1, self.planes);
        g * per..((g + 1) * per).min(self.planes)
    }
}

/// Populations read by a stage (group 1).
pub const SRC: SplitField = SplitField { name: "src", group: 1, first_binding: 0, planes: 19, writable: false };
/// Populations written by stream-collide (group 2).
pub const DST: SplitField = SplitField { name: "dst", group: 2, first_binding: 0, planes: 19, writable: true };
/// Macroscopic output: rho, ux, uy, uz (group 2).
pub const MACRO_OUT: SplitField = SplitField { name: "out", group: 2, first_binding: 0, planes: 4, writable: true };
/// Populations updated in place by refill (group 3).
pub const POP_RW: SplitField = SplitField { name: "pop", group: 3, first_binding: 0, planes: 19, writable: true };
/// The per-cell body force, SoA `a * cells + i` (group 0, after the fixed bindings).
pub const FORCE: SplitField = SplitField { name: "force", group: 0, first_binding: 3, planes: 3, writable: false };

/// Velocity planes read by vorticity confinement: the `macroscopic` output
/// (rho, ux, uy, uz; group 1).
pub const VEL: SplitField = SplitField { name: "vel", group: 1, first_binding: 0, planes: 4, writable: false };
/// Vorticity and its magnitude (wx, wy, wz, |omega|; group 2).
pub const OMEGA: SplitField = SplitField { name: "omega", group: 2, first_binding: 0, planes: 4, writable: true };
/// The confinement force before it is copied into the force field (group 3).
pub const FOUT: SplitField = SplitField { name: "fout", group: 3, first_binding: 0, planes: 3, writable: true };

/// `shaders/stream_collide.wgsl`.
pub const STREAM_COLLIDE: ShaderFile = ShaderFile {
    path: "shaders/stream_collide.wgsl",
    text: include_str!("../../../shaders/stream_collide.wgsl"),
    fields: &[SRC, DST],
    deps: &[BOUNCE_SHARED],
};
/// `shaders/macroscopic.wgsl`.
pub const MACROSCOPIC: ShaderFile = ShaderFile {
    path: "shaders/macroscopic.wgsl",
    text: include_str!("../../../shaders/macroscopic.wgsl"),
    fields: &[SRC, MACRO_OUT],
    deps: &[],
};
/// `shaders/diagnostics.wgsl`.
pub const DIAGNOSTICS: ShaderFile = ShaderFile {
    path: "shaders/diagnostics.wgsl",
    text: include_str!("../../../shaders/diagnostics.wgsl"),
    fields: &[SRC],
    deps: &[],
};
/// `shaders/shared/bounce.wgsl`: one link's bounce-back, half-way or
/// interpolated. Not a stage: put in front of the stages that pull.
pub const BOUNCE_SHARED: ShaderFile = ShaderFile {
    path: "shaders/shared/bounce.wgsl",
    text: include_str!("../../../shaders/shared/bounce.wgsl"),
    fields: &[],
    deps: &[],
};
/// `shaders/boundaries.wgsl`: obstacle forces and refill.
pub const BOUNDARIES: ShaderFile = ShaderFile {
    path: "shaders/boundaries.wgsl",
    text: include_str!("../../../shaders/boundaries.wgsl"),
    fields: &[SRC, POP_RW],
    deps: &[BOUNCE_SHARED],
};

/// `shaders/shared/refine.wgsl`: the face buffer bindings of the refinement
/// stages (group 3) and their uniform. Not a stage: included by them.
pub const REFINE_SHARED: ShaderFile = ShaderFile {
    path: "shaders/shared/refine.wgsl",
    text: include_str!("../../../shaders/shared/refine.wgsl"),
    fields: &[],
    deps: &[],
};
/// `shaders/stream_collide_patch.wgsl`: interface nodes of a patch, collided
/// from the face buffer after the plain step (uses `stream_collide.wgsl`).
pub const STREAM_COLLIDE_PATCH: ShaderFile = ShaderFile {
    path: "shaders/stream_collide_patch.wgsl",
    text: include_str!("../../../shaders/stream_collide_patch.wgsl"),
    fields: &[],
    deps: &[REFINE_SHARED, BOUNCE_SHARED, STREAM_COLLIDE],
};
/// `shaders/refine_spatial.wgsl`: interpolation of pulled source populations
/// over the host's `mode_stencil` stencils (trilinear, eq. 2, or tri-quadratic).
pub const REFINE_SPATIAL: ShaderFile = ShaderFile {
    path: "shaders/refine_spatial.wgsl",
    text: include_str!("../../../shaders/refine_spatial.wgsl"),
    fields: &[SRC],
    deps: &[REFINE_SHARED, BOUNCE_SHARED],
};
/// `shaders/refine_temporal.wgsl`: linear interpolation between two face buffers (eq. 1).
pub const REFINE_TEMPORAL: ShaderFile = ShaderFile {
    path: "shaders/refine_temporal.wgsl",
    text: include_str!("../../../shaders/refine_temporal.wgsl"),
    fields: &[],
    deps: &[REFINE_SHARED],
};
/// `shaders/refine_rescale.wgsl`: Filippova-Haenel rescaling with the Guo term (eq. 4).
pub const REFINE_RESCALE: ShaderFile = ShaderFile {
    path: "shaders/refine_rescale.wgsl",
    text: include_str!("../../../shaders/refine_rescale.wgsl"),
    fields: &[],
    deps: &[REFINE_SHARED],
};
/// `shaders/refine_fill.wgsl`: one collision of face values into a patch (uses `stream_collide.wgsl`).
pub const REFINE_FILL: ShaderFile = ShaderFile {
    path: "shaders/refine_fill.wgsl",
    text: include_str!("../../../shaders/refine_fill.wgsl"),
    fields: &[DST],
    deps: &[REFINE_SHARED, BOUNCE_SHARED, STREAM_COLLIDE],
};
/// `shaders/refine_shift.wgsl`: moves a patch's data by whole cells.
pub const REFINE_SHIFT: ShaderFile = ShaderFile {
    path: "shaders/refine_shift.wgsl",
    text: include_str!("../../../shaders/refine_shift.wgsl"),
    fields: &[SRC, DST],
    deps: &[],
};

/// `shaders/vorticity.wgsl`: vorticity confinement, curl and force.
pub const VORTICITY: ShaderFile = ShaderFile {
    path: "shaders/vorticity.wgsl",
    text: include_str!("../../../shaders/vorticity.wgsl"),
    fields: &[VEL, OMEGA, FOUT],
    deps: &[],
};

/// `shaders/copy.wgsl`: the device benchmark's bandwidth probe.
pub const COPY: ShaderFile =
    ShaderFile { path: "shaders/copy.wgsl", text: include_str!("../../../shaders/copy.wgsl"), fields: &[], deps: &[] };

/// `shaders/equilibrium_probe.wgsl`: the WGSL equilibrium and source
/// references evaluated on given inputs, for the device test.
pub const EQUILIBRIUM_PROBE: ShaderFile = ShaderFile {
    path: "shaders/equilibrium_probe.wgsl",
    text: include_str!("../../../shaders/equilibrium_probe.wgsl"),
    fields: &[],
    deps: &[],
};

/// `shaders/shared/shapes.wgsl`: obstacle and source shapes (`Shape`). Not a stage.
pub const SHAPES_SHARED: ShaderFile = ShaderFile {
    path: "shaders/shared/shapes.wgsl",
    text: include_str!("../../../shaders/shared/shapes.wgsl"),
    fields: &[],
    deps: &[],
};
/// `shaders/smoke_advect.wgsl`: semi-Lagrangian smoke advection, sources, resampling.
pub const SMOKE_ADVECT: ShaderFile = ShaderFile {
    path: "shaders/smoke_advect.wgsl",
    text: include_str!("../../../shaders/smoke_advect.wgsl"),
    fields: &[],
    deps: &[SHAPES_SHARED],
};
/// `shaders/shared/mesh.wgsl`: triangle meshes (`TriMesh`) for the render
/// stages, with their two buffers. Not a stage.
pub const MESH_SHARED: ShaderFile = ShaderFile {
    path: "shaders/shared/mesh.wgsl",
    text: include_str!("../../../shaders/shared/mesh.wgsl"),
    fields: &[],
    deps: &[],
};
/// `shaders/shared/render.wgsl`: the view uniform and volume sampling of the
/// render stages. Not a stage.
pub const RENDER_SHARED: ShaderFile = ShaderFile {
    path: "shaders/shared/render.wgsl",
    text: include_str!("../../../shaders/shared/render.wgsl"),
    fields: &[],
    deps: &[],
};
/// `shaders/render_light.wgsl`: the light volume, one dispatch per slice.
pub const RENDER_LIGHT: ShaderFile = ShaderFile {
    path: "shaders/render_light.wgsl",
    text: include_str!("../../../shaders/render_light.wgsl"),
    fields: &[],
    deps: &[SHAPES_SHARED, MESH_SHARED, RENDER_SHARED],
};
/// `shaders/render_rays.wgsl`: one ray per pixel through the density and light volumes.
pub const RENDER_RAYS: ShaderFile = ShaderFile {
    path: "shaders/render_rays.wgsl",
    text: include_str!("../../../shaders/render_rays.wgsl"),
    fields: &[],
    deps: &[SHAPES_SHARED, MESH_SHARED, RENDER_SHARED],
};

/// Every stage file, for validation.
pub const FILES: [ShaderFile; 16] = [
    STREAM_COLLIDE,
    MACROSCOPIC,
    DIAGNOSTICS,
    BOUNDARIES,
    STREAM_COLLIDE_PATCH,
    REFINE_SPATIAL,
    REFINE_TEMPORAL,
    REFINE_RESCALE,
    REFINE_FILL,
    REFINE_SHIFT,
    VORTICITY,
    COPY,
    EQUILIBRIUM_PROBE,
    SMOKE_ADVECT,
    RENDER_LIGHT,
    RENDER_RAYS,
];

/// `v` as an exact WGSL hexadecimal f32 literal (no decimal rounding).
pub fn wgsl_f32(v: f32) -> String {
    if v == 0.0 {
        return if v.is_sign_negative() { "-0.0f" } else { "0.0f" }.into();
    }
    assert!(v.is_normal(), "only normal constants are emitted, got {v}");
    let b = v.to_bits();
    let sign = if b >> 31 == 1 { "-" } else { "" };
    let exp = ((b >> 23) & 0xff) as i32 - 127;
    let frac = (b & 0x7f_ffff) << 1;
    format!("{sign}0x1.{frac:06x}p{exp}f")
}

/// Common denominator of the weights: `W_NUM[q] = W_DEN * w_q` are integers.
pub const W_DEN: u32 = 36;

/// The WGSL constant block of lattice `L`: `Q`, `E`, `W` (rounded to f32
/// as the CPU's `R::from_f64` does), `OPP`, `W_NUM = 36 w` as integers
/// (for exact sums of weights), and for the regularised collision `CS2`
/// (`c_s^2`), `W_45 = 4.5 w` and `W_15 = 1.5 w`, each product taken in f64
/// and rounded once, as the CPU's `R::from_f64(L::W[q] * 4.5)`.
pub fn lattice_constants<L: Lattice>() -> String {
    let q = L::Q;
    let mut s = format!("// generated from lbm_core::lattice::{}\nconst Q: u32 = {q}u;\n", L::NAME);
    let e: Vec<String> = L::E.iter().map(|e| format!("vec3<i32>({}, {}, {})", e[0], e[1], e[2])).collect();
    let w: Vec<String> = L::W.iter().map(|&w| wgsl_f32(w as f32)).collect();
    let o: Vec<String> = L::OPP.iter().map(|o| format!("{o}u")).collect();
    let num: Vec<String> = L::W
        .iter()
        .map(|&w| {
            let v = w * W_DEN as f64;
            assert!((v - v.round()).abs() < 1e-9, "{} weight {w} is not a multiple of 1/{W_DEN}", L::NAME);
            format!("{}", v.round() as i32)
        })
        .collect();
    let _ = writeln!(s, "const E = array<vec3<i32>, {q}>({});", e.join(", "));
    let _ = writeln!(s, "const W = array<f32, {q}>({});", w.join(", "));
    let _ = writeln!(s, "const OPP = array<u32, {q}>({});", o.join(", "));
    let _ = writeln!(s, "const W_NUM = array<i32, {q}>({});", num.join(", "));
    let scaled = |k: f64| -> String { L::W.iter().map(|&w| wgsl_f32((w * k) as f32)).collect::<Vec<_>>().join(", ") };
    let _ = writeln!(s, "const CS2: f32 = {};", wgsl_f32(L::CS2 as f32));
    let _ = writeln!(s, "const W_45 = array<f32, {q}>({});", scaled(4.5));
    let _ = writeln!(s, "const W_15 = array<f32, {q}>({});", scaled(1.5));
    s
}

/// Bindings and accessors of `field` with at most `per` planes per buffer.
pub fn split_field(field: &SplitField, per: u32) -> String {
    let per = per.clamp(1, field.planes);
    let k = field.buffers(per);
    let n = field.name;
    let access = if field.writable { "read_write" } else { "read" };
    let mut s = format!("// {n}: {} planes, {per} per binding, {k} bindings\n", field.planes);
    for g in 0..k {
        let _ = writeln!(
            s,
            "@group({}) @binding({}) var<storage, {access}> {n}_{g}: array<f32>;",
            field.group,
            field.first_binding + g
        );
    }
    let index = if k == 1 { "q * params.cells + c".to_string() } else { format!("(q % {per}u) * params.cells + c") };
    let arms = |body: &dyn Fn(u32) -> String| {
        let mut a = String::new();
        for g in 0..k - 1 {
            let _ = writeln!(a, "        case {g}u: {{ {} }}", body(g));
        }
        let _ = writeln!(a, "        default: {{ {} }}", body(k - 1));
        a
    };
    if k == 1 {
        let _ = writeln!(s, "fn {n}_load(q: u32, c: u32) -> f32 {{\n    return {n}_0[{index}];\n}}");
        if field.writable {
            let _ = writeln!(s, "fn {n}_store(q: u32, c: u32, v: f32) {{\n    {n}_0[{index}] = v;\n}}");
        }
    } else {
        let _ = writeln!(
            s,
            "fn {n}_load(q: u32, c: u32) -> f32 {{\n    let i = {index};\n    var v: f32;\n    switch (q / {per}u) {{\n{}    }}\n    return v;\n}}",
            arms(&|g| format!("v = {n}_{g}[i];"))
        );
        if field.writable {
            let _ = writeln!(
                s,
                "fn {n}_store(q: u32, c: u32, v: f32) {{\n    let i = {index};\n    switch (q / {per}u) {{\n{}    }}\n}}",
                arms(&|g| format!("{n}_{g}[i] = v;"))
            );
        }
    }
    s
}

/// Marker comment in front of a loop `for (var q = A; q < Q; q++) { .. }`
/// that [`unroll`] expands.
pub const UNROLL: &str = "// @unroll";

/// Expands every loop marked with [`UNROLL`] into one block per direction,
/// `{ const q = Ku; <body> }`: lattice tables and per-direction arrays are
/// then indexed by constants, which compilers keep in registers (lavapipe
/// otherwise spills them to memory and gathers, about 10x slower). The
/// files stay valid WGSL as written; the marked body may not use `break`
/// or `continue`.
pub fn unroll<L: Lattice>(src: &str, path: &str) -> String {
    let mut out = String::with_capacity(src.len() * 4);
    let mut rest = src;
    while let Some(i) = rest.find(UNROLL) {
        out.push_str(&rest[..i]);
        let after = rest[i + UNROLL.len()..].trim_start();
        let bad = |why: &str| -> ! { panic!("{path}: {UNROLL} loop: {why}") };
        let Some((header, body_and_rest)) = after.split_once('{') else { bad("no loop body") };
        let h = header.trim();
        let Some(h) = h.strip_prefix("for (var ").and_then(|h| h.strip_suffix(")")) else {
            bad("expected `for (var q = A; q < Q; q++)`")
        };
        let parts: Vec<&str> = h.split(';').map(str::trim).collect();
        let Some((name, start)) = parts[0].split_once('=') else { bad("no start value") };
        let (name, start) = (name.trim(), start.trim().trim_end_matches('u'));
        let Ok(start) = start.parse::<usize>() else { bad("start must be an integer literal") };
        if parts.len() != 3 || parts[1] != format!("{name} < Q") || parts[2] != format!("{name}++") {
            bad("expected `q < Q; q++`");
        }
        let mut depth = 1;
        let end = body_and_rest
            .char_indices()
            .find_map(|(j, ch)| {
                match ch {
                    '{' => depth += 1,
                    '}' => depth -= 1,
                    _ => {}
                }
                (depth == 0).then_some(j)
            })
            .unwrap_or_else(|| bad("unbalanced braces"));
        let body = &body_and_rest[..end];
        if body.contains("break") || body.contains("continue") {
            bad("break/continue would change meaning when unrolled");
        }
        for k in start..L::Q {
            let _ = writeln!(out, "{{ const {name} = {k}u;{body}}}");
        }
        rest = &body_and_rest[end + 1..];
    }
    out.push_str(rest);
    out
}

/// The complete source of `file` for buffers of at most `per` planes: the
/// generated constants and bindings (the split fields of `file` and of its
/// dependencies, each once), `common.wgsl`, the dependencies, then `file`.
pub fn source(file: &ShaderFile, per: u32) -> String {
    let mut s = lattice_constants::<D3Q19>();
    s.push_str(&split_field(&FORCE, per));
    let mut fields: Vec<&SplitField> = Vec::new();
    for f in file.deps.iter().chain(std::iter::once(file)).flat_map(|d| d.fields) {
        if !fields.contains(&f) {
            fields.push(f);
        }
    }
    for f in fields {
        s.push_str(&split_field(f, per));
    }
    s.push_str("// shaders/shared/common.wgsl\n");
    s.push_str(&unroll::<D3Q19>(COMMON, "shaders/shared/common.wgsl"));
    for d in file.deps.iter().chain(std::iter::once(file)) {
        let _ = writeln!(s, "// {}", d.path);
        s.push_str(&unroll::<D3Q19>(d.text, d.path));
    }
    s
}

/// Parses and validates `source` with naga; the error text points at the
/// line (named `path`) with a caret.
pub fn validate(source: &str, path: &str) -> Result<(naga::Module, naga::valid::ModuleInfo), String> {
    let module = naga::front::wgsl::parse_str(source).map_err(|e| e.emit_to_string_with_path(source, path))?;
    let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::default())
        .validate(&module)
        .map_err(|e| e.emit_to_string_with_path(source, path))?;
    Ok((module, info))
}

#[cfg(test)]
mod tests {
    use super::*;
    use lbm_core::geometry::Geometry;
    use lbm_core::grid::GridSpec;

    #[test]
    fn hex_literals_are_exact() {
        for v in [1.0f32 / 3.0, 1.0 / 18.0, 1.0 / 36.0, -2.5, 1.0, 0.1] {
            let s = wgsl_f32(v);
            let t = s.trim_end_matches('f');
            let neg = t.starts_with('-');
            let t = t.trim_start_matches('-').trim_start_matches("0x1.");
            let (m, e) = t.split_once('p').unwrap();
            let m = u32::from_str_radix(m, 16).unwrap();
            let e: i32 = e.parse().unwrap();
            let back = (1.0 + m as f64 / (1u64 << 24) as f64) * 2f64.powi(e);
            assert_eq!((if neg { -back } else { back }) as f32, v, "{s}");
        }
    }

    #[test]
    fn stencil_len_matches_lbm_core() {
        // refine_spatial indexes `stencils[STENCIL_LEN * k + s]`; the host
        // uploads lbm_core::refine::STENCIL_LEN entries per node.
        let want = format!("const STENCIL_LEN: u32 = {}u;", lbm_core::refine::STENCIL_LEN);
        assert!(REFINE_SHARED.text.contains(&want), "shared/refine.wgsl must declare `{want}`");
        // refine_spatial reads only the first TRILINEAR_LEN entries in mode 0,
        // where mode_stencil puts fluid_stencil's weights: the type below
        // stops compiling if that stencil changes length.
        type Trilinear = fn(&GridSpec, &Geometry, [f64; 3]) -> Option<[(usize, f64); 8]>;
        let _: Trilinear = lbm_core::refine::fluid_stencil;
        assert!(REFINE_SHARED.text.contains("const TRILINEAR_LEN: u32 = 8u;"), "shared/refine.wgsl: TRILINEAR_LEN");
    }

    #[test]
    fn every_stage_validates_for_several_splits() {
        for f in FILES {
            for per in [19, 16, 3, 1] {
                let src = source(&f, per);
                if let Err(e) = validate(&src, f.path) {
                    panic!("{} with {per} planes per binding:\n{e}", f.path);
                }
            }
        }
    }
}
