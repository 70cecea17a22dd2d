//! Reading triangle meshes for `shape = "mesh"`: STL (binary or ASCII,
//! through `stl_io`) and Wavefront OBJ (through `tobj`, every object of the
//! file, polygons fanned into triangles). The surface is checked by
//! [`TriMesh::new`]: closed, consistently oriented, enclosing a volume.

use std::path::Path;

use lbm_core::geometry::TriMesh;

/// Reads `path` by its extension (`.stl` or `.obj`, any case); the error is
/// a sentence for the scene's problem list.
pub fn load(path: &Path) -> Result<TriMesh, String> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let mesh = match ext.as_deref() {
        Some("stl") => read_stl(path)?,
        Some("obj") => read_obj(path)?,
        _ => return Err("a mesh file must end in .stl or .obj".to_string()),
    };
    mesh.map_err(|e| match e {
        lbm_core::error::LbmError::InvalidParameter { value, reason, .. } => format!("{value} {reason}"),
        other => other.to_string(),
    })
}

type Built = lbm_core::error::Result<TriMesh>;

fn read_stl(path: &Path) -> Result<Built, String> {
    let mut f = std::fs::File::open(path).map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    let stl = stl_io::read_stl(&mut f).map_err(|e| format!("not a readable STL file: {e}"))?;
    let vertices = stl.vertices.iter().map(|v| v.0.map(f64::from)).collect();
    let triangles = stl.faces.iter().map(|t| t.vertices.map(|i| i as u32)).collect();
    Ok(TriMesh::new(vertices, triangles))
}

fn read_obj(path: &Path) -> Result<Built, String> {
    let opts = tobj::LoadOptions { triangulate: true, single_index: false, ..Default::default() };
    let (models, _) = tobj::load_obj(path, &opts).map_err(|e| format!("not a readable OBJ file: {e}"))?;
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for m in &models {
        let first = vertices.len() as u32;
        vertices.extend(m.mesh.positions.chunks_exact(3).map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]));
        triangles.extend(m.mesh.indices.chunks_exact(3).map(|t| [first + t[0], first + t[1], first + t[2]]));
    }
    if triangles.is_empty() {
        return Err("the OBJ file has no faces".to_string());
    }
    Ok(TriMesh::new(vertices, triangles))
}

/// Writes `mesh` as a binary STL file (normals from the outward triangles).
pub fn write_stl(path: &Path, mesh: &TriMesh) -> std::io::Result<()> {
    let f = |p: [f64; 3]| stl_io::Vector::new([p[0] as f32, p[1] as f32, p[2] as f32]);
    let tris: Vec<stl_io::Triangle> = (0..mesh.triangles().len())
        .map(|t| {
            let [a, b, c] = mesh.corners(t);
            let n = lbm_core::geometry::vec3::normalize(lbm_core::geometry::vec3::cross(
                lbm_core::geometry::vec3::sub(b, a),
                lbm_core::geometry::vec3::sub(c, a),
            ));
            stl_io::Triangle { normal: f(n), vertices: [f(a), f(b), f(c)] }
        })
        .collect();
    let mut file = std::io::BufWriter::new(std::fs::File::create(path)?);
    stl_io::write_stl(&mut file, tris.iter())
}

/// Outline of the symmetric NACA 4-digit section of relative `thickness`
/// (0.15 for NACA 0015), unit chord from x = -1/2 (leading edge) to 1/2,
/// with the closed trailing edge (last coefficient -0.1036) and cosine
/// spacing: `2 n` points from the trailing edge over the upper surface to
/// the leading edge and back under it. Convex, so a fan from the first
/// point caps it ([`TriMesh::prism`]).
pub fn naca_symmetric(thickness: f64, n: usize) -> Vec<[f64; 2]> {
    let half = |x: f64| {
        5.0 * thickness * (0.2969 * x.sqrt() - 0.1260 * x - 0.3516 * x * x + 0.2843 * x.powi(3) - 0.1036 * x.powi(4))
    };
    let x = |i: usize| 0.5 * (1.0 - (std::f64::consts::PI * i as f64 / n as f64).cos());
    let mut out: Vec<[f64; 2]> = (0..=n).rev().map(|i| [x(i) - 0.5, half(x(i))]).collect();
    out.extend((1..n).map(|i| [x(i) - 0.5, -half(x(i))]));
    // Exactly closed at the trailing edge and on the chord at the nose.
    out[0][1] = 0.0;
    out[n][1] = 0.0;
    out
}

/// The wing of `scenes/wing.toml`: a NACA 0015 section of unit chord swept
/// over a span of 1 (z from -1/2 to 1/2), 2 x 64 outline points (508
/// triangles). `cargo run -p lbm-scene --example make_meshes` writes it to
/// `scenes/meshes/naca0015.stl`.
pub fn naca0015_wing() -> TriMesh {
    TriMesh::prism(&naca_symmetric(0.15, 64), 2, -0.5, 0.5).expect("a convex section swept is closed")
}
