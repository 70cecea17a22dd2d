//! Writes the mesh files the shipped scenes read (`scenes/meshes/`).
//! Run from the repository root: `cargo run -p lbm-scene --example make_meshes`.

use std::path::Path;

fn main() -> std::io::Result<()> {
    let dir = Path::new("scenes/meshes");
    std::fs::create_dir_all(dir)?;
    let wing = lbm_scene::mesh::naca0015_wing();
    let path = dir.join("naca0015.stl");
    lbm_scene::mesh::write_stl(&path, &wing)?;
    println!("{}: {} triangles, {} bytes", path.display(), wing.triangles().len(), std::fs::metadata(&path)?.len());
    Ok(())
}
