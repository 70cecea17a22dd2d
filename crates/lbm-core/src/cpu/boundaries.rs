//! Boundary tables of the CPU kernel (twin of `shaders/boundaries.wgsl`):
//! bounce-back links and per-cell special operations, sorted by row so the
//! stream-collide kernel applies them right after gathering a row.

use super::CpuGrid;
use crate::backend::feq_shifted;
use crate::geometry::{Bouzidi, Geometry, Source, Wall, pull_source};
use crate::grid::{CellKind, Face, FaceBc, GridSpec};
use crate::lattice::Lattice;
use crate::real::Real;

/// How a bounced-back population is read:
/// `own * first + other * src[second] + add`, where `first` is `f*_opp(q)`
/// of the link's cell, `src` the source buffer and `add` Ladd's moving-wall
/// term (`2 w_q rho_0 (e_q . u_w) / c_s^2`, `rho_0 = 1`), scaled for an
/// interpolated wall
/// ([`crate::geometry::Bouzidi`]). Half-way: `own = 1`, `other = 0`, and
/// nothing but `first` is read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounce<R> {
    /// Weight of `first`: 1 half-way.
    pub own: R,
    /// Weight of the second population: 0 half-way.
    pub other: R,
    /// Index `j stride + cell` of the second population in the source
    /// buffer (planes `stride` cells apart: the cells rounded up to an odd
    /// number of 64-byte lines).
    pub second: u32,
    /// Moving-wall term.
    pub add: R,
}

impl<R: Real> Bounce<R> {
    /// `first + add`: a plain read (with `add = 0`) or a half-way bounce-back.
    pub fn plain(add: R) -> Self {
        Self { own: R::one(), other: R::zero(), second: 0, add }
    }
    /// The read of population `q` of cell `c` (SoA storage, planes `n`
    /// cells apart) bounced back from a wall moving with `velocity` at `wall`.
    pub(crate) fn of<L: Lattice>(velocity: [f64; 3], wall: Wall, q: usize, c: usize, n: usize) -> Self {
        let e = L::E[q];
        let eu: f64 = (0..3).map(|a| e[a] as f64 * velocity[a]).sum();
        let add = 2.0 * L::W[q] * eu / L::CS2;
        match wall {
            Wall::HalfWay => Self::plain(R::from_f64(add)),
            Wall::At { delta, beyond } => {
                let b = Bouzidi::new(delta, beyond.is_some());
                let second = match (b.same_cell, beyond) {
                    (true, _) => q * n + c,
                    (false, Some(j)) => L::OPP[q] * n + j,
                    (false, None) => 0,
                };
                Self {
                    own: R::from_f64(b.own),
                    other: R::from_f64(b.other),
                    second: second as u32,
                    add: R::from_f64(b.add_scale * add),
                }
            }
        }
    }
    /// The value read, from `first` and the source buffer.
    #[inline(always)]
    pub fn value(&self, first: R, src: &[R]) -> R {
        if self.other == R::zero() && self.own == R::one() {
            first + self.add
        } else {
            self.own * first + self.other * src[self.second as usize] + self.add
        }
    }
}

/// A bounce-back link: population `q` of the cell at `x` in its row comes
/// back from the wall as `bounce.value(f*_opp(q)(cell), src)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Link<R> {
    /// x coordinate in the row.
    pub x: u32,
    /// Direction filled by the bounce-back.
    pub q: u8,
    /// `k + 1` for obstacle `k`; 0 for walls.
    pub obstacle: u16,
    /// How the value is read.
    pub bounce: Bounce<R>,
}

/// What happens to a cell after collision, beside the plain BGK update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SpecialOp<R> {
    /// Solid: carries the rest equilibrium, never read by fluid cells.
    Solid,
    /// Velocity inlet: equilibrium part moved to this velocity (at the
    /// pulled density), non-equilibrium part kept.
    Inlet([R; 3]),
    /// Fixed-density outlet: equilibrium part reset to this density.
    Pressure(R),
}

/// A special cell, by its x coordinate in the row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Special<R> {
    /// x coordinate in the row.
    pub x: u32,
    /// What to do.
    pub op: SpecialOp<R>,
}

/// Links and specials with per-row offsets (`rows + 1` entries each).
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct BoundaryTables<R> {
    pub links: Vec<Link<R>>,
    pub row_links: Vec<u32>,
    pub specials: Vec<Special<R>>,
    pub row_specials: Vec<u32>,
}

impl<R: Real> BoundaryTables<R> {
    pub(crate) fn build<L: Lattice>(spec: &GridSpec, geom: &Geometry) -> Self {
        let d = spec.dims;
        let mut t = Self::with_row_capacity(d.ny * d.nz);
        for z in 0..d.nz {
            for y in 0..d.ny {
                t.push_row::<L>(spec, geom, y, z);
            }
        }
        t
    }

    /// The tables for `new`, given `self` built for `old` on the same grid:
    /// only the rows whose entries can differ are built again, the others
    /// are copied. A row's links read the kinds and obstacle ids of its own
    /// cells and of their neighbours one cell away (in y and z: the rows
    /// next to it, wrapped across any face, which at worst rebuilds a row
    /// that did not need it), so a row is rebuilt where it or a row next to
    /// it has a cell whose kind or obstacle id changed. Everything else a
    /// link reads (the obstacles' velocities and spins, the interpolated
    /// walls' distances) is compared whole, and any change there rebuilds
    /// every row: a moving body with interpolated walls or a spin gets the
    /// full build, as before. The result equals `build(spec, new)`.
    pub(crate) fn rebuild<L: Lattice>(&self, spec: &GridSpec, old: &Geometry, new: &Geometry) -> Self {
        let d = spec.dims;
        let rows = d.ny * d.nz;
        let same_rest =
            old.dims == new.dims && old.velocity == new.velocity && old.spin == new.spin && old.links == new.links;
        if !same_rest || self.row_links.len() != rows + 1 || self.row_specials.len() != rows + 1 {
            return Self::build::<L>(spec, new);
        }
        let nx = d.nx;
        let changed: Vec<bool> = (0..rows)
            .map(|r| {
                let s = r * nx..(r + 1) * nx;
                old.kind[s.clone()] != new.kind[s.clone()] || old.solid_id[s.clone()] != new.solid_id[s]
            })
            .collect();
        let (ny, nz) = (d.ny as i64, d.nz as i64);
        let dirty = |y: usize, z: usize| {
            (-1..=1i64).any(|dz| {
                (-1..=1i64).any(|dy| {
                    let yy = (y as i64 + dy).rem_euclid(ny) as usize;
                    let zz = (z as i64 + dz).rem_euclid(nz) as usize;
                    changed[zz * d.ny + yy]
                })
            })
        };
        let mut t = Self::with_row_capacity(rows);
        t.links.reserve(self.links.len());
        t.specials.reserve(self.specials.len());
        for z in 0..d.nz {
            for y in 0..d.ny {
                if dirty(y, z) {
                    t.push_row::<L>(spec, new, y, z);
                } else {
                    let r = z * d.ny + y;
                    let links = self.row_links[r] as usize..self.row_links[r + 1] as usize;
                    let specials = self.row_specials[r] as usize..self.row_specials[r + 1] as usize;
                    t.links.extend_from_slice(&self.links[links]);
                    t.specials.extend_from_slice(&self.specials[specials]);
                    t.row_links.push(t.links.len() as u32);
                    t.row_specials.push(t.specials.len() as u32);
                }
            }
        }
        t
    }

    fn with_row_capacity(rows: usize) -> Self {
        let mut t = Self {
            row_links: Vec::with_capacity(rows + 1),
            row_specials: Vec::with_capacity(rows + 1),
            ..Self::default()
        };
        t.row_links.push(0);
        t.row_specials.push(0);
        t
    }

    /// Appends row `(y, z)`'s specials and links and closes the row.
    fn push_row<L: Lattice>(&mut self, spec: &GridSpec, geom: &Geometry, y: usize, z: usize) {
        let d = spec.dims;
        let faces = &spec.boundaries.faces;
        for x in 0..d.nx {
            let c = d.idx(x, y, z);
            let kind = geom.kind_at(c);
            let op = match kind {
                k if k.is_solid() => Some(SpecialOp::Solid),
                CellKind::Inlet => inlet_velocity(spec, [x, y, z]).map(|u| SpecialOp::Inlet(u.map(R::from_f64))),
                CellKind::Outlet => outlet_density(spec, [x, y, z]).map(|r| SpecialOp::Pressure(R::from_f64(r))),
                _ => None,
            };
            if let Some(op) = op {
                self.specials.push(Special { x: x as u32, op });
            }
            if kind.is_solid() {
                continue;
            }
            for q in 1..L::Q {
                if let Source::BounceBack { velocity, obstacle, wall } = pull_source(geom, faces, [x, y, z], L::E[q]) {
                    let bounce = Bounce::of::<L>(velocity, wall, q, c, super::plane_stride::<R>(d.cells()));
                    self.links.push(Link { x: x as u32, q: q as u8, obstacle, bounce });
                }
            }
        }
        self.row_links.push(self.links.len() as u32);
        self.row_specials.push(self.specials.len() as u32);
    }
}

/// Velocity of the inlet face(s) a cell lies on (the first in face order),
/// with the face's profile at the cell's position.
pub(crate) fn inlet_velocity(spec: &GridSpec, c: [usize; 3]) -> Option<[f64; 3]> {
    let p: [f64; 3] = std::array::from_fn(|a| spec.origin[a] + spec.spacing * c[a] as f64);
    face_of(spec, c).find_map(|f| spec.boundaries.get(f).inlet_velocity_at(p))
}

/// Density of a pressure-outlet face a cell lies on (`None` for zero-gradient).
pub(crate) fn outlet_density(spec: &GridSpec, c: [usize; 3]) -> Option<f64> {
    face_of(spec, c).find_map(|f| match spec.boundaries.get(f) {
        FaceBc::PressureOutlet { rho } => Some(rho),
        _ => None,
    })
}

fn face_of(spec: &GridSpec, c: [usize; 3]) -> impl Iterator<Item = Face> + '_ {
    let n = spec.dims.arr();
    Face::ALL.into_iter().filter(move |f| {
        let a = f.axis();
        c[a] == if f.is_max() { n[a] - 1 } else { 0 }
    })
}

/// Momentum exchange over the bounce-back links of the last step: the
/// population `f*_i` sent into the wall and the one returned both carry
/// momentum, `dP = e_i (f*_i + returned)` with `i = opp(q)` (half-way:
/// `returned = f*_i + add`).
pub(crate) fn obstacle_forces<L: Lattice, R: Real>(grid: &CpuGrid<R>, n: usize) -> Vec<[f64; 3]> {
    link_forces::<L, R>(grid, n, &[], 1.0)
}

/// As [`obstacle_forces`] in gauge form (the rest state's share `2 w_i e_i`
/// left out, see [`crate::backend::Backend::obstacle_forces_excluding`]),
/// leaving out the links whose fluid cell lies in one of the `exclude`
/// boxes (cell ranges `[lo, hi)` per axis).
pub(crate) fn obstacle_forces_excluding<L: Lattice, R: Real>(
    grid: &CpuGrid<R>,
    n: usize,
    exclude: &[crate::backend::CellBox],
) -> Vec<[f64; 3]> {
    link_forces::<L, R>(grid, n, exclude, 0.0)
}

/// Momentum exchange over the links outside `exclude`, with `rest` times
/// the rest state's part `2 w_i`.
fn link_forces<L: Lattice, R: Real>(
    grid: &CpuGrid<R>,
    n: usize,
    exclude: &[crate::backend::CellBox],
    rest: f64,
) -> Vec<[f64; 3]> {
    let d = grid.spec.dims;
    let stride = grid.stride();
    let prev = &grid.f[1 - grid.cur];
    let mut out = vec![[0.0f64; 3]; n];
    let rows = d.ny * d.nz;
    for r in 0..rows {
        let (lo, hi) = (grid.bc.row_links[r] as usize, grid.bc.row_links[r + 1] as usize);
        for l in &grid.bc.links[lo..hi] {
            if l.obstacle == 0 || l.obstacle as usize > n {
                continue;
            }
            let c = r * d.nx + l.x as usize;
            if !exclude.is_empty() {
                let p = [l.x as usize, r % d.ny, r / d.ny];
                if exclude.iter().any(|b| b.contains(p)) {
                    continue;
                }
            }
            let i = L::OPP[l.q as usize];
            // Sent f*_i(c), got back the link's value; stored values are
            // shifted by w_i: add it back to each.
            let sent = prev[i * stride + c];
            let got = l.bounce.value(sent, prev);
            let dp = sent.to_f64() + got.to_f64() + 2.0 * rest * L::W[i];
            let e = L::E[i];
            let o = &mut out[l.obstacle as usize - 1];
            for a in 0..3 {
                o[a] += e[a] as f64 * dp;
            }
        }
    }
    out
}

/// Refills uncovered cells with the equilibrium at the mean density of
/// their fluid neighbours that are not in the list themselves (a listed
/// neighbour holds the solid's rest state, not fluid), and the wall
/// velocity; a cell with no such neighbour gets density 1. No cell reads
/// another's refilled value, so the order does not matter (and the GPU
/// refills every cell at once).
pub(crate) fn refill<L: Lattice, R: Real>(grid: &mut CpuGrid<R>, cells: &[(u32, [f64; 3])]) {
    grid.changed();
    let d = grid.spec.dims;
    let n = grid.stride();
    let f = &mut grid.f[grid.cur];
    let mut listed: Vec<u32> = cells.iter().map(|c| c.0).collect();
    listed.sort_unstable();
    for &(c, u) in cells {
        let [x, y, z] = d.coords(c as usize);
        let (mut sum, mut cnt) = (0.0f64, 0usize);
        for e in &L::E[1..L::Q] {
            let s = [x as i64 + e[0] as i64, y as i64 + e[1] as i64, z as i64 + e[2] as i64];
            if (0..3).any(|a| s[a] < 0 || s[a] >= d.arr()[a] as i64) {
                continue;
            }
            let j = d.idx(s[0] as usize, s[1] as usize, s[2] as usize);
            if grid.geom.kind_at(j).is_solid() || listed.binary_search(&(j as u32)).is_ok() {
                continue;
            }
            sum += (0..L::Q).map(|q| f[q * n + j].to_f64()).sum::<f64>();
            cnt += 1;
        }
        // `sum` adds shifted populations: it is the summed density deviation.
        let rho_dev = R::from_f64(if cnt > 0 { sum / cnt as f64 } else { 0.0 });
        let u = u.map(R::from_f64);
        for q in 0..L::Q {
            f[q * n + c as usize] = feq_shifted::<L, R>(q, rho_dev, u);
        }
    }
}

/// A 20 x 12 x 10 grid with every kind of face the tables handle: an inlet
/// and a pressure outlet in x, periodic in y, a wall at rest and a moving
/// wall in z (for tests).
#[cfg(test)]
pub(crate) fn every_face_kind() -> GridSpec {
    use crate::grid::{Boundaries, Dims};
    let faces = Boundaries::periodic()
        .with(Face::XMin, FaceBc::inlet([0.05, 0.0, 0.0]))
        .with(Face::XMax, FaceBc::PressureOutlet { rho: 1.0 })
        .with(Face::ZMin, FaceBc::Wall { velocity: [0.0; 3] })
        .with(Face::ZMax, FaceBc::Wall { velocity: [0.02, 0.0, 0.0] });
    GridSpec::new(Dims::new(20, 12, 10), 0.6, faces)
}

#[cfg(test)]
mod tests {
    use super::{BoundaryTables, every_face_kind};
    use crate::geometry::{Geometry, Obstacle, Shape, Walls};
    use crate::grid::{Boundaries, Dims, GridSpec};
    use crate::lattice::{D2Q9, D3Q19, Lattice};

    /// Steps `obstacles` through `times`, rebuilding the tables from the
    /// previous step's each time, and compares with a full build: they must
    /// be equal entry for entry (the rebuild promises `build`'s result).
    /// Returns how many rows the geometry changed in, summed over the steps,
    /// so the caller can see the rebuild was tested on changing rows.
    fn rebuild_matches_build<L: Lattice>(spec: &GridSpec, obstacles: &[Obstacle], times: &[f64]) -> usize {
        let mut old = Geometry::voxelise(spec, obstacles, times[0]);
        let mut tables = BoundaryTables::<f32>::build::<L>(spec, &old);
        let mut changed_rows = 0;
        for &t in &times[1..] {
            let new = Geometry::voxelise(spec, obstacles, t);
            let nx = spec.dims.nx;
            changed_rows += (0..spec.dims.ny * spec.dims.nz)
                .filter(|r| old.kind[r * nx..(r + 1) * nx] != new.kind[r * nx..(r + 1) * nx])
                .count();
            let rebuilt = tables.rebuild::<L>(spec, &old, &new);
            let full = BoundaryTables::<f32>::build::<L>(spec, &new);
            assert!(rebuilt == full, "{} at t = {t}: the rebuilt tables differ from a full build", L::NAME);
            (tables, old) = (rebuilt, new);
        }
        changed_rows
    }

    #[test]
    fn rebuilding_the_rows_a_moving_body_changed_gives_the_full_build() {
        // Periodic in y, walls in z (the dilation wraps either way), an inlet
        // and an outlet in x; a sphere crossing the periodic y edge and a
        // box, both moving, so rows change, appear and empty between steps.
        let spec = every_face_kind();
        let sphere = Obstacle::moving(Shape::Sphere { center: [8.0, 10.5, 4.0], radius: 3.2 }, [-0.3, 0.35, 0.1]);
        let block = Obstacle::moving(Shape::Cuboid { min: [14.0, 2.0, 0.0], max: [16.5, 4.5, 3.0] }, [0.0, 0.25, 0.3]);
        let times: Vec<f64> = (0..12).map(|k| k as f64).collect();
        let n = rebuild_matches_build::<D3Q19>(&spec, &[sphere.clone(), block], &times);
        println!("D3Q19 staircase: {n} changed rows over {} steps", times.len() - 1);
        assert!(n > 20, "the bodies should change rows at most steps ({n})");

        // Interpolated walls (the wall distances change: every row rebuilt).
        let round = sphere.clone().with_walls(Walls::Interpolated);
        let n = rebuild_matches_build::<D3Q19>(&spec, &[round], &times);
        println!("D3Q19 interpolated: {n} changed rows");
        // A spinning body at rest: the geometry does not change, the spin does not either.
        let spun = Obstacle::fixed(Shape::Sphere { center: [10.0, 6.0, 5.0], radius: 3.0 })
            .with_spin([0.0, 0.0, 0.01], [10.0, 6.0, 5.0]);
        rebuild_matches_build::<D3Q19>(&spec, &[spun], &times);

        // D2Q9: one row per y.
        let spec2 = GridSpec::new(Dims::new(24, 16, 1), 0.6, Boundaries::periodic());
        let disc = Obstacle::moving(Shape::Sphere { center: [6.0, 8.0, 0.0], radius: 3.5 }, [0.4, 0.3, 0.0]);
        let n = rebuild_matches_build::<D2Q9>(&spec2, &[disc], &times);
        println!("D2Q9: {n} changed rows");
        assert!(n > 10, "the disc should change rows ({n})");
    }
}
