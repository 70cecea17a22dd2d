//! Shader checks that need no GPU: every WGSL file in `shaders/` parses and
//! validates with naga (with the generated lattice constants and split
//! bindings in front, for several splits), the generated constants equal
//! `lbm_core::lattice::D3Q19` bit for bit, and the `#[repr(C)]` structs of
//! `lbm_gpu::uniforms` have the size naga's layouter gives their WGSL twins.
#![cfg(feature = "gpu")]

use std::path::{Path, PathBuf};

use lbm::core::lattice::{D3Q19, Lattice};
use lbm::gpu::naga;
use lbm::gpu::shader::{self, FILES};
use lbm::gpu::uniforms::{
    DiagPartial, FaceParams, ForcePartial, GridParams, RefillCell, RefillHeader, RefineParams, ShiftParams,
    StencilEntry,
};

fn wgsl_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).expect("shaders/ exists") {
        let p = e.unwrap().path();
        if p.is_dir() {
            wgsl_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "wgsl") {
            out.push(p);
        }
    }
}

#[test]
fn every_shader_file_is_validated() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut found = vec![];
    wgsl_files(&root.join("shaders"), &mut found);
    // A stage file, or a file a stage includes (its deps), or common.wgsl.
    let mut known: Vec<&str> =
        FILES.iter().flat_map(|f| f.deps.iter().chain(std::iter::once(f))).map(|f| f.path).collect();
    known.push("shaders/shared/common.wgsl");
    for p in &found {
        let rel = p.strip_prefix(root).unwrap().to_string_lossy().replace('\\', "/");
        assert!(known.contains(&rel.as_str()), "{rel} is not part of any stage, so nothing validates it");
    }
    for f in FILES {
        // The embedded text is the file on disk (its deps too).
        for d in f.deps.iter().chain(std::iter::once(&f)) {
            let disk = std::fs::read_to_string(root.join(d.path)).unwrap();
            assert_eq!(disk, d.text, "{} changed since the build", d.path);
        }
        for per in [19, 8, 4, 3, 2, 1] {
            let src = shader::source(&f, per);
            match shader::validate(&src, f.path) {
                Ok(_) => println!("{}: valid with {per} planes per binding", f.path),
                Err(e) => panic!("{} with {per} planes per binding:\n{e}", f.path),
            }
        }
    }
}

/// Flattens a constant expression into its scalar leaves.
fn leaves(m: &naga::Module, h: naga::Handle<naga::Expression>, out: &mut Vec<f64>) {
    match &m.global_expressions[h] {
        naga::Expression::Literal(l) => out.push(match *l {
            naga::Literal::F32(v) => v as f64,
            naga::Literal::I32(v) => v as f64,
            naga::Literal::U32(v) => v as f64,
            ref other => panic!("unexpected literal {other:?}"),
        }),
        naga::Expression::Compose { components, .. } => components.iter().for_each(|&c| leaves(m, c, out)),
        naga::Expression::Splat { size, value } => {
            for _ in 0..*size as usize {
                leaves(m, *value, out);
            }
        }
        naga::Expression::ZeroValue(ty) => {
            let n = match m.types[*ty].inner {
                naga::TypeInner::Vector { size, .. } => size as usize,
                _ => 1,
            };
            out.extend(std::iter::repeat_n(0.0, n));
        }
        other => panic!("unexpected constant expression {other:?}"),
    }
}

fn constant(m: &naga::Module, name: &str) -> Vec<f64> {
    let (_, c) =
        m.constants.iter().find(|(_, c)| c.name.as_deref() == Some(name)).unwrap_or_else(|| panic!("no {name}"));
    let mut v = vec![];
    leaves(m, c.init, &mut v);
    v
}

#[test]
fn lattice_constants_match_the_rust_table() {
    let src = shader::lattice_constants::<D3Q19>();
    let m = naga::front::wgsl::parse_str(&src).unwrap_or_else(|e| panic!("{}", e.emit_to_string(&src)));
    assert_eq!(constant(&m, "Q"), vec![D3Q19::Q as f64]);
    let e: Vec<f64> = D3Q19::E.iter().flatten().map(|&v| v as f64).collect();
    assert_eq!(constant(&m, "E"), e);
    let opp: Vec<f64> = D3Q19::OPP.iter().map(|&v| v as f64).collect();
    assert_eq!(constant(&m, "OPP"), opp);
    // W rounded to f32 exactly as the CPU's R::from_f64, bit for bit.
    let w = constant(&m, "W");
    for q in 0..D3Q19::Q {
        assert_eq!((w[q] as f32).to_bits(), (D3Q19::W[q] as f32).to_bits(), "W[{q}]");
    }
    // The regularised operator's constants: f64 products rounded once.
    let cs2 = constant(&m, "CS2");
    assert_eq!((cs2[0] as f32).to_bits(), (D3Q19::CS2 as f32).to_bits(), "CS2");
    for (name, k) in [("W_45", 4.5), ("W_15", 1.5)] {
        let v = constant(&m, name);
        for q in 0..D3Q19::Q {
            assert_eq!((v[q] as f32).to_bits(), ((D3Q19::W[q] * k) as f32).to_bits(), "{name}[{q}]");
        }
    }
    let num = constant(&m, "W_NUM");
    for q in 0..D3Q19::Q {
        assert_eq!(num[q] / shader::W_DEN as f64, D3Q19::W[q], "W_NUM[{q}]");
    }
    println!("{src}");
}

/// naga's size of the struct `name` in the stage `file`.
fn wgsl_size(file: &shader::ShaderFile, name: &str) -> u32 {
    let src = shader::source(file, 19);
    let (m, _) = shader::validate(&src, file.path).unwrap();
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(m.to_ctx()).unwrap();
    let (h, _) = m
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("no struct {name} in {}", file.path));
    layouter[h].size
}

#[test]
fn host_structs_match_wgsl_layouts() {
    let checks: [(&shader::ShaderFile, &str, usize); 10] = [
        (&shader::STREAM_COLLIDE, "Params", size_of::<GridParams>()),
        (&shader::STREAM_COLLIDE, "FaceBc", size_of::<FaceParams>()),
        (&shader::DIAGNOSTICS, "DiagPartial", size_of::<DiagPartial>()),
        (&shader::BOUNDARIES, "ForcePartial", size_of::<ForcePartial>()),
        (&shader::BOUNDARIES, "RefillCell", size_of::<RefillCell>()),
        // The list is a header then the cells: its fixed part is the header.
        (&shader::BOUNDARIES, "RefillList", size_of::<RefillHeader>() + size_of::<RefillCell>()),
        (&shader::REFINE_SPATIAL, "RefineParams", size_of::<RefineParams>()),
        (&shader::REFINE_SPATIAL, "StencilEntry", size_of::<StencilEntry>()),
        (&shader::REFINE_SHIFT, "ShiftParams", size_of::<ShiftParams>()),
        (&shader::STREAM_COLLIDE_PATCH, "Params", size_of::<GridParams>()),
    ];
    for (file, name, host) in checks {
        let wgsl = wgsl_size(file, name) as usize;
        println!("{name}: WGSL {wgsl} bytes, Rust {host} bytes");
        assert_eq!(wgsl, host, "{name} in {} and its Rust twin differ", file.path);
    }
}

/// naga's member offsets of the struct `name` in the stage `file`, by member name.
fn wgsl_offsets(file: &shader::ShaderFile, name: &str) -> Vec<(String, u32)> {
    let src = shader::source(file, 19);
    let (m, _) = shader::validate(&src, file.path).unwrap();
    let ty = m.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).map(|(_, t)| t);
    match ty.map(|t| &t.inner) {
        Some(naga::TypeInner::Struct { members, .. }) => {
            members.iter().map(|mb| (mb.name.clone().unwrap_or_default(), mb.offset)).collect()
        }
        _ => panic!("no struct {name} in {}", file.path),
    }
}

#[test]
fn uniform_fields_sit_where_the_shaders_read_them() {
    // Same size is not enough: two fields swapped would pass the size check.
    use std::mem::offset_of;
    let grid = [
        ("omega", offset_of!(GridParams, omega)),
        ("has_force", offset_of!(GridParams, has_force)),
        ("has_field", offset_of!(GridParams, has_field)),
        ("collision", offset_of!(GridParams, collision)),
        ("step_force", offset_of!(GridParams, step_force)),
        ("spec_force", offset_of!(GridParams, spec_force)),
        ("omega_minus", offset_of!(GridParams, omega_minus)),
        ("faces", offset_of!(GridParams, faces)),
    ];
    let refine = [
        ("factor", offset_of!(RefineParams, factor)),
        ("force_coef", offset_of!(RefineParams, force_coef)),
        ("has_force", offset_of!(RefineParams, has_force)),
        ("omega", offset_of!(RefineParams, omega)),
        ("model", offset_of!(RefineParams, model)),
        ("force", offset_of!(RefineParams, force)),
        ("factor_minus", offset_of!(RefineParams, factor_minus)),
        ("omega_minus", offset_of!(RefineParams, omega_minus)),
        ("regularize", offset_of!(RefineParams, regularize)),
        ("split_force", offset_of!(RefineParams, split_force)),
    ];
    for (file, name, fields) in
        [(&shader::STREAM_COLLIDE, "Params", &grid[..]), (&shader::REFINE_RESCALE, "RefineParams", &refine[..])]
    {
        let wgsl = wgsl_offsets(file, name);
        for &(field, host) in fields {
            let at = wgsl.iter().find(|(n, _)| n == field).unwrap_or_else(|| panic!("{name}.{field} not in WGSL")).1;
            assert_eq!(at as usize, host, "{name}.{field}: WGSL offset {at}, Rust {host}");
        }
        println!("{name}: {} field offsets agree", fields.len());
    }
}
