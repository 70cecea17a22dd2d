//! Closed triangle meshes as solid shapes.
//!
//! A [`TriMesh`] is checked when it is built: every edge must be shared by
//! exactly two triangles that run it in opposite directions (a closed,
//! consistently oriented surface), or the first edge that is not is named.
//! Its triangles are then turned outward (positive enclosed volume).
//!
//! **Inside test.** A point is inside if the winding number of the surface
//! about it is nonzero, counted along the ray from the point towards +x:
//! each triangle the ray crosses adds the sign of its normal's x component.
//! The crossing test works in the (y, z) projection with edge functions that
//! are exactly antisymmetric (an edge shared by two triangles gives the same
//! value with opposite sign to both) and a tie rule that gives a point on a
//! shared edge or vertex to exactly one triangle, so a ray through an edge
//! or a vertex is counted once, never twice or not at all. Triangles are
//! binned on a (y, z) grid so a query visits only those whose projection
//! can hold the point; a grid row `(y, z)` is voxelised with one list of
//! crossings ([`TriMesh::row_crossings`]).

use std::collections::HashMap;

use super::vec3::{cross, dot, normalize, sub};
use crate::error::{Result, invalid};

/// A closed, outward-oriented triangle mesh in domain units.
#[derive(Clone)]
pub struct TriMesh {
    vertices: Vec<[f64; 3]>,
    triangles: Vec<[u32; 3]>,
    lo: [f64; 3],
    hi: [f64; 3],
    bins: Bins,
    fingerprint: u64,
}

/// The (y, z) bins of a [`TriMesh`]: bin `(i, j)` (i along y) is
/// `j * n[0] + i`; its triangles are `items[start[k]..start[k + 1]]`. A point
/// `(y, z)` falls in bin `floor((y - lo[0]) inv[0])`, `floor((z - lo[1]) inv[1])`,
/// clamped; every triangle is listed in the bins its projected bounding box
/// touches, widened by a thousandth of a bin so that a point whose bin is
/// computed in f32 still finds it.
#[derive(Clone, Copy, Debug)]
pub struct MeshBins<'a> {
    /// Bins along y and z.
    pub n: [usize; 2],
    /// Lower corner in (y, z).
    pub lo: [f64; 2],
    /// Bins per unit length along y and z.
    pub inv: [f64; 2],
    /// CSR starts, `n[0] n[1] + 1` of them.
    pub start: &'a [u32],
    /// Triangle numbers.
    pub items: &'a [u32],
}

/// Triangles by the (y, z) cells their projected bounding boxes touch (CSR).
#[derive(Clone, Debug)]
struct Bins {
    n: [usize; 2],
    lo: [f64; 2],
    inv: [f64; 2],
    start: Vec<u32>,
    items: Vec<u32>,
}

impl PartialEq for TriMesh {
    fn eq(&self, other: &Self) -> bool {
        self.fingerprint == other.fingerprint && self.vertices == other.vertices && self.triangles == other.triangles
    }
}

impl std::fmt::Debug for TriMesh {
    /// A summary (the vertices would swamp a scene's debug print); the
    /// fingerprint tells two meshes apart.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "TriMesh {{ vertices: {}, triangles: {}, bounds: {:?} to {:?}, fingerprint: {:016x} }}",
            self.vertices.len(),
            self.triangles.len(),
            self.lo,
            self.hi,
            self.fingerprint
        )
    }
}

impl TriMesh {
    /// Builds a mesh from vertices and triangles (indices into `vertices`),
    /// checking that the surface is closed and consistently oriented, and
    /// turning it outward.
    pub fn new(vertices: Vec<[f64; 3]>, mut triangles: Vec<[u32; 3]>) -> Result<Self> {
        if triangles.is_empty() {
            return Err(invalid("mesh", "0 triangles", "a mesh needs at least 4 triangles to enclose a volume"));
        }
        if let Some((i, v)) = vertices.iter().enumerate().find(|(_, v)| !v.iter().all(|c| c.is_finite())) {
            return Err(invalid("mesh", format!("vertex {i} = {v:?}"), "coordinates must be finite"));
        }
        for (t, tri) in triangles.iter().enumerate() {
            if let Some(&i) = tri.iter().find(|&&i| i as usize >= vertices.len()) {
                return Err(invalid(
                    "mesh",
                    format!("triangle {t} = {tri:?}"),
                    format!("vertex {i} does not exist ({} vertices)", vertices.len()),
                ));
            }
            if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
                return Err(invalid("mesh", format!("triangle {t} = {tri:?}"), "uses one vertex twice"));
            }
        }
        check_closed(&vertices, &triangles)?;
        let volume = signed_volume(&vertices, &triangles);
        let (lo, hi) = bounds_of(&vertices);
        let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f64, f64::max);
        if volume.abs() <= 1e-12 * extent.powi(3) {
            return Err(invalid("mesh", format!("volume {volume:e}"), "the closed surface encloses no volume"));
        }
        if volume < 0.0 {
            for t in &mut triangles {
                t.swap(1, 2);
            }
        }
        let bins = Bins::build(&vertices, &triangles, lo, hi);
        let mut bytes = Vec::with_capacity(vertices.len() * 24 + triangles.len() * 12);
        for v in &vertices {
            v.iter().for_each(|c| bytes.extend_from_slice(&c.to_le_bytes()));
        }
        for t in &triangles {
            t.iter().for_each(|i| bytes.extend_from_slice(&i.to_le_bytes()));
        }
        let fingerprint = crate::checkpoint::fnv1a64(&bytes);
        Ok(Self { vertices, triangles, lo, hi, bins, fingerprint })
    }

    /// Builds a mesh from separate triangles (as STL stores them), joining
    /// corners with bit-identical coordinates into one vertex.
    pub fn from_triangles(triangles: &[[[f64; 3]; 3]]) -> Result<Self> {
        let mut index: HashMap<[u64; 3], u32> = HashMap::new();
        let mut vertices = Vec::new();
        let tris = triangles
            .iter()
            .map(|t| {
                t.map(|v| {
                    // +0.0 and -0.0 are the same point.
                    let key = v.map(|c| if c == 0.0 { 0u64 } else { c.to_bits() });
                    *index.entry(key).or_insert_with(|| {
                        vertices.push(v);
                        (vertices.len() - 1) as u32
                    })
                })
            })
            .collect();
        Self::new(vertices, tris)
    }

    /// The mesh with every vertex mapped by `f` (a rigid motion, a scale, ...).
    pub fn mapped(&self, f: impl Fn([f64; 3]) -> [f64; 3]) -> Result<Self> {
        Self::new(self.vertices.iter().map(|&v| f(v)).collect(), self.triangles.clone())
    }

    /// Vertices, domain units.
    pub fn vertices(&self) -> &[[f64; 3]] {
        &self.vertices
    }
    /// Triangles, outward (counter-clockwise seen from outside).
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }
    /// The three corners of triangle `t`.
    #[inline]
    pub fn corners(&self, t: usize) -> [[f64; 3]; 3] {
        self.triangles[t].map(|i| self.vertices[i as usize])
    }
    /// Axis-aligned bounding box.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        (self.lo, self.hi)
    }
    /// Enclosed volume (positive).
    pub fn volume(&self) -> f64 {
        signed_volume(&self.vertices, &self.triangles)
    }
    /// FNV-1a 64 of the vertices' and triangles' bytes.
    pub fn fingerprint(&self) -> u64 {
        self.fingerprint
    }
    /// The (y, z) bins the inside test reads, for a backend that copies them.
    pub fn bins(&self) -> MeshBins<'_> {
        let b = &self.bins;
        MeshBins { n: b.n, lo: b.lo, inv: b.inv, start: &b.start, items: &b.items }
    }

    /// Winding number of the surface about `p` (1 inside, 0 outside a
    /// closed outward surface).
    pub fn winding(&self, p: [f64; 3]) -> i32 {
        if (0..3).any(|a| p[a] < self.lo[a] || p[a] > self.hi[a]) {
            return 0;
        }
        let mut w = 0;
        self.for_each_crossing(p[1], p[2], |x, s| {
            if x > p[0] {
                w += s;
            }
        });
        w
    }

    /// True if `p` is inside (nonzero winding number).
    pub fn contains(&self, p: [f64; 3]) -> bool {
        self.winding(p) != 0
    }

    /// Every crossing of the line `(., y, z)` with the surface: its x and
    /// the sign of the crossed triangle's normal x component. Appended to
    /// `out` in no particular order.
    pub fn row_crossings(&self, y: f64, z: f64, out: &mut Vec<(f64, i32)>) {
        if y < self.lo[1] || y > self.hi[1] || z < self.lo[2] || z > self.hi[2] {
            return;
        }
        self.for_each_crossing(y, z, |x, s| out.push((x, s)));
    }

    fn for_each_crossing(&self, y: f64, z: f64, mut f: impl FnMut(f64, i32)) {
        let p = [y, z];
        for &t in self.bins.at(y, z) {
            let [a, b, c] = self.corners(t as usize);
            let q = [[a[1], a[2]], [b[1], b[2]], [c[1], c[2]]];
            let o = edge(q[0], q[1], q[2]);
            if o == 0.0 {
                continue;
            }
            let w = [edge(q[1], q[2], p), edge(q[2], q[0], p), edge(q[0], q[1], p)];
            // Edge i runs from corner i+1 to i+2; in counter-clockwise
            // order for o < 0 it runs the other way.
            let covered = (0..3).all(|i| {
                let (u, v) = (q[(i + 1) % 3], q[(i + 2) % 3]);
                if w[i] == 0.0 { if o > 0.0 { owns(u, v) } else { owns(v, u) } } else { (w[i] > 0.0) == (o > 0.0) }
            });
            if covered {
                let sum = w[0] + w[1] + w[2];
                let x = if sum != 0.0 { (w[0] * a[0] + w[1] * b[0] + w[2] * c[0]) / sum } else { a[0] };
                f(x, if o > 0.0 { 1 } else { -1 });
            }
        }
    }

    /// First crossing of the ray `o + t d` (t > 0) with the surface: `t` and
    /// the crossed triangle's outward unit normal (Moeller-Trumbore on every
    /// triangle, after a test on the bounding box).
    pub fn ray_hit(&self, o: [f64; 3], d: [f64; 3]) -> Option<(f64, [f64; 3])> {
        super::shape::ray_box(o, d, self.lo, self.hi)?;
        let mut best: Option<(f64, usize)> = None;
        for t in 0..self.triangles.len() {
            let [a, b, c] = self.corners(t);
            if let Some(s) = ray_triangle(o, d, a, b, c)
                && best.is_none_or(|(bt, _)| s < bt)
            {
                best = Some((s, t));
            }
        }
        best.map(|(s, t)| {
            let [a, b, c] = self.corners(t);
            (s, normalize(cross(sub(b, a), sub(c, a))))
        })
    }
}

/// Distance along `d` from `o` to the triangle `abc`, if the ray meets it at t > 0.
pub(crate) fn ray_triangle(o: [f64; 3], d: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Option<f64> {
    let (e1, e2) = (sub(b, a), sub(c, a));
    let p = cross(d, e2);
    let det = dot(e1, p);
    if det.abs() < 1e-300 {
        return None;
    }
    let inv = 1.0 / det;
    let s = sub(o, a);
    let u = dot(s, p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = cross(s, e1);
    let v = dot(d, q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = dot(e2, q) * inv;
    (t > 0.0).then_some(t)
}

/// Twice the signed area of `(a, b, p)` in the plane, computed the same way
/// for `(a, b)` and `(b, a)` so that swapping them flips the sign exactly.
#[inline]
fn edge(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let raw = |a: [f64; 2], b: [f64; 2]| (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
    if (a[0], a[1]) <= (b[0], b[1]) { raw(a, b) } else { -raw(b, a) }
}

/// Tie rule for a point on the edge from `a` to `b` of a counter-clockwise
/// triangle: of the two directions of an edge, exactly one owns it.
#[inline]
fn owns(a: [f64; 2], b: [f64; 2]) -> bool {
    let d = [b[0] - a[0], b[1] - a[1]];
    d[1] < 0.0 || (d[1] == 0.0 && d[0] > 0.0)
}

fn bounds_of(v: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in v {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (lo, hi)
}

fn signed_volume(v: &[[f64; 3]], tris: &[[u32; 3]]) -> f64 {
    tris.iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| v[i as usize]);
            dot(a, cross(b, c))
        })
        .sum::<f64>()
        / 6.0
}

/// Every edge must be run once in each direction. Names the first edge, in
/// triangle order, that is not.
fn check_closed(v: &[[f64; 3]], tris: &[[u32; 3]]) -> Result<()> {
    let mut runs: HashMap<(u32, u32), u32> = HashMap::with_capacity(tris.len() * 3);
    for t in tris {
        for i in 0..3 {
            *runs.entry((t[i], t[(i + 1) % 3])).or_insert(0) += 1;
        }
    }
    for (k, t) in tris.iter().enumerate() {
        for i in 0..3 {
            let (a, b) = (t[i], t[(i + 1) % 3]);
            let ahead = runs[&(a, b)];
            let back = runs.get(&(b, a)).copied().unwrap_or(0);
            if ahead == 1 && back == 1 {
                continue;
            }
            let what =
                format!("edge from vertex {a} {:?} to vertex {b} {:?} (triangle {k})", v[a as usize], v[b as usize]);
            let reason = if back == 0 && ahead == 1 {
                "is open: no other triangle shares it; the mesh must be closed (watertight)".to_string()
            } else if ahead >= 2 && back == 0 {
                format!("is run the same way by {ahead} triangles: their orientation is inconsistent")
            } else {
                format!(
                    "is shared by {} triangles ({ahead} one way, {back} the other): the surface is not manifold",
                    ahead + back
                )
            };
            return Err(invalid("mesh", what, reason));
        }
    }
    Ok(())
}

impl Bins {
    fn build(v: &[[f64; 3]], tris: &[[u32; 3]], lo: [f64; 3], hi: [f64; 3]) -> Self {
        let side = ((tris.len() as f64 / 2.0).sqrt().ceil() as usize).clamp(1, 256);
        let n = [side, side];
        let ext = [(hi[1] - lo[1]).max(1e-300), (hi[2] - lo[2]).max(1e-300)];
        let inv = [n[0] as f64 / ext[0], n[1] as f64 / ext[1]];
        let mut b = Bins { n, lo: [lo[1], lo[2]], inv, start: vec![0; n[0] * n[1] + 1], items: vec![] };
        let ranges: Vec<[usize; 4]> = tris
            .iter()
            .map(|t| {
                let c = t.map(|i| v[i as usize]);
                let (y0, y1) = (
                    c.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min),
                    c.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max),
                );
                let (z0, z1) = (
                    c.iter().map(|p| p[2]).fold(f64::INFINITY, f64::min),
                    c.iter().map(|p| p[2]).fold(f64::NEG_INFINITY, f64::max),
                );
                let (my, mz) = (1e-3 / inv[0], 1e-3 / inv[1]);
                [b.cell(0, y0 - my), b.cell(0, y1 + my), b.cell(1, z0 - mz), b.cell(1, z1 + mz)]
            })
            .collect();
        for r in &ranges {
            for j in r[2]..=r[3] {
                for i in r[0]..=r[1] {
                    b.start[j * n[0] + i + 1] += 1;
                }
            }
        }
        for k in 1..b.start.len() {
            b.start[k] += b.start[k - 1];
        }
        let mut fill = b.start.clone();
        b.items = vec![0; *b.start.last().unwrap_or(&0) as usize];
        for (t, r) in ranges.iter().enumerate() {
            for j in r[2]..=r[3] {
                for i in r[0]..=r[1] {
                    let s = &mut fill[j * n[0] + i];
                    b.items[*s as usize] = t as u32;
                    *s += 1;
                }
            }
        }
        b
    }
    /// Bin index of coordinate `x` on axis `a` (0: y, 1: z), clamped.
    #[inline]
    fn cell(&self, a: usize, x: f64) -> usize {
        (((x - self.lo[a]) * self.inv[a]).floor().max(0.0) as usize).min(self.n[a] - 1)
    }
    /// Triangles whose projection may hold `(y, z)`.
    #[inline]
    fn at(&self, y: f64, z: f64) -> &[u32] {
        let k = self.cell(1, z) * self.n[0] + self.cell(0, y);
        &self.items[self.start[k] as usize..self.start[k + 1] as usize]
    }
}
