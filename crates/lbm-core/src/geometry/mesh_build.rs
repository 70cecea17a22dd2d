//! Closed meshes built from a description: a box, a sphere (subdivided
//! icosahedron) and a prism from a plane outline (a wing section, a car's
//! side). For tests that compare a mesh with the analytic shape, and for
//! making the shipped mesh files.

use std::collections::HashMap;

use super::mesh::TriMesh;
use super::vec3::{add, normalize, scale};
use crate::error::Result;

impl TriMesh {
    /// The box `min..max` as 12 outward triangles.
    pub fn cuboid(min: [f64; 3], max: [f64; 3]) -> Result<Self> {
        let v: Vec<[f64; 3]> = (0..8)
            .map(|k| {
                [
                    if k & 1 == 0 { min[0] } else { max[0] },
                    if k & 2 == 0 { min[1] } else { max[1] },
                    if k & 4 == 0 { min[2] } else { max[2] },
                ]
            })
            .collect();
        // Each face as a quad, corners counter-clockwise seen from outside.
        let quads = [[0, 4, 6, 2], [1, 3, 7, 5], [0, 1, 5, 4], [2, 6, 7, 3], [0, 2, 3, 1], [4, 5, 7, 6]];
        let tris = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
        Self::new(v, tris)
    }

    /// A sphere: the icosahedron subdivided `levels` times (20 * 4^levels
    /// triangles) with every vertex on the sphere. The flat triangles lie
    /// inside it by at most about `0.8 radius / 4^levels` (the icosahedron's
    /// own gap, 0.21 radius, falling about 4x per level).
    pub fn icosphere(center: [f64; 3], radius: f64, levels: u32) -> Result<Self> {
        let g = (1.0 + 5f64.sqrt()) / 2.0;
        let mut v: Vec<[f64; 3]> = [
            [-1.0, g, 0.0],
            [1.0, g, 0.0],
            [-1.0, -g, 0.0],
            [1.0, -g, 0.0],
            [0.0, -1.0, g],
            [0.0, 1.0, g],
            [0.0, -1.0, -g],
            [0.0, 1.0, -g],
            [g, 0.0, -1.0],
            [g, 0.0, 1.0],
            [-g, 0.0, -1.0],
            [-g, 0.0, 1.0],
        ]
        .map(normalize)
        .to_vec();
        let mut t: Vec<[u32; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..levels {
            let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
            let mut split = |a: u32, b: u32, v: &mut Vec<[f64; 3]>| {
                *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    v.push(normalize(scale(add(v[a as usize], v[b as usize]), 0.5)));
                    (v.len() - 1) as u32
                })
            };
            let mut next = Vec::with_capacity(t.len() * 4);
            for &[a, b, c] in &t {
                let (ab, bc, ca) = (split(a, b, &mut v), split(b, c, &mut v), split(c, a, &mut v));
                next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            t = next;
        }
        Self::new(v.into_iter().map(|p| add(center, scale(p, radius))).collect(), t)
    }

    /// A prism: the closed outline `outline` (points `(u, v)` in order,
    /// star-shaped about its first point, from which each end is capped with
    /// a fan) swept along axis `axis` (0, 1 or 2) from `lo` to `hi`. The
    /// outline's `u` and `v` are the two other axes in cyclic order
    /// (`axis` 2: u = x, v = y).
    pub fn prism(outline: &[[f64; 2]], axis: usize, lo: f64, hi: f64) -> Result<Self> {
        let n = outline.len() as u32;
        let (ua, va) = ((axis + 1) % 3, (axis + 2) % 3);
        let place = |p: [f64; 2], w: f64| {
            let mut q = [0.0; 3];
            (q[ua], q[va], q[axis]) = (p[0], p[1], w);
            q
        };
        let mut v: Vec<[f64; 3]> = outline.iter().map(|&p| place(p, lo)).collect();
        v.extend(outline.iter().map(|&p| place(p, hi)));
        let mut t = Vec::with_capacity(4 * n as usize);
        for i in 0..n {
            let j = (i + 1) % n;
            t.push([i, j, n + j]);
            t.push([i, n + j, n + i]);
        }
        for i in 1..n.saturating_sub(1) {
            t.push([0, i + 1, i]);
            t.push([n, n + i, n + i + 1]);
        }
        // `new` turns the surface outward whichever way the outline runs.
        Self::new(v, t)
    }
}
