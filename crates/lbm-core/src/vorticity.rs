//! Vorticity confinement (Fedkiw, Stam and Jensen 2001) as a per-cell body
//! force: `F = eps h (N x omega)`, `N = grad|omega| / |grad|omega||`.
//!
//! Scaling per grid: `omega` is computed in the grid's own lattice units and
//! `h` is the grid's spacing in coarse units (1 on the coarse grid, `1/n` on
//! a patch). With `omega_f = omega_c / n` and `F_f = F_c / n` (acoustic
//! scaling), the coarse-unit force `eps (1/n) (N x omega_c)` becomes
//! `eps (1/n) (N x omega_f)` in fine lattice units: the same formula, so the
//! force is in each grid's lattice units and fades as the grid is refined,
//! as Fedkiw et al. intend.

use rayon::prelude::*;

use crate::grid::Dims;

/// Neighbours of a cell along each axis (`None`: outside a non-periodic
/// edge, or solid), found with strides rather than coordinates.
#[inline(always)]
fn neighbours(dims: Dims, solid: &[bool], periodic: [bool; 3], c: [usize; 3], i: usize) -> [[Option<usize>; 2]; 3] {
    let n = dims.arr();
    let stride = [1, n[0], n[0] * n[1]];
    // A plain loop: `std::array::from_fn` over this body was left as a call.
    let mut out = [[None; 2]; 3];
    for a in 0..3 {
        let lo = if c[a] > 0 {
            Some(i - stride[a])
        } else if periodic[a] {
            Some(i + (n[a] - 1) * stride[a])
        } else {
            None
        };
        let hi = if c[a] + 1 < n[a] {
            Some(i + stride[a])
        } else if periodic[a] {
            Some(i - (n[a] - 1) * stride[a])
        } else {
            None
        };
        out[a] = [lo.filter(|&j| !solid[j]), hi.filter(|&j| !solid[j])];
    }
    out
}

/// Central difference along one axis, in cells: one-sided where one
/// neighbour is missing, zero where both are.
#[inline(always)]
fn diff(nb: [Option<usize>; 2], here: usize, value: impl Fn(usize) -> f64) -> f64 {
    match (nb[0], nb[1]) {
        (Some(m), Some(p)) => 0.5 * (value(p) - value(m)),
        (None, Some(p)) => value(p) - value(here),
        (Some(m), None) => value(here) - value(m),
        (None, None) => 0.0,
    }
}

/// `curl u` at fluid cell `i` (coordinates `c`), in cells.
#[inline(always)]
fn curl_at(dims: Dims, u: &[[f32; 3]], solid: &[bool], periodic: [bool; 3], c: [usize; 3], i: usize) -> [f64; 3] {
    let nb = neighbours(dims, solid, periodic, c, i);
    let d = |a: usize, comp: usize| diff(nb[a], i, |j| u[j][comp] as f64);
    [d(1, 2) - d(2, 1), d(2, 0) - d(0, 2), d(0, 1) - d(1, 0)]
}

/// `grad mag` at fluid cell `i` (coordinates `c`), in cells.
#[inline(always)]
fn gradient_at(dims: Dims, mag: &[f64], solid: &[bool], periodic: [bool; 3], c: [usize; 3], i: usize) -> [f64; 3] {
    let nb = neighbours(dims, solid, periodic, c, i);
    [diff(nb[0], i, |j| mag[j]), diff(nb[1], i, |j| mag[j]), diff(nb[2], i, |j| mag[j])]
}

/// Vorticity `curl u` per cell in lattice units of the grid (zero in solids).
pub fn vorticity(dims: Dims, u: &[[f32; 3]], solid: &[bool], periodic: [bool; 3]) -> Vec<[f64; 3]> {
    (0..dims.cells())
        .into_par_iter()
        .map(|i| {
            if solid[i] {
                return [0.0; 3];
            }
            curl_at(dims, u, solid, periodic, dims.coords(i), i)
        })
        .collect()
}

/// `grad |omega|` per cell from `mag = |omega|`, with the differences of
/// [`vorticity`] (zero in solids).
pub fn magnitude_gradient(dims: Dims, mag: &[f64], solid: &[bool], periodic: [bool; 3]) -> Vec<[f64; 3]> {
    (0..dims.cells())
        .into_par_iter()
        .map(|i| {
            if solid[i] {
                return [0.0; 3];
            }
            gradient_at(dims, mag, solid, periodic, dims.coords(i), i)
        })
        .collect()
}

/// Below this `|grad|omega||` the direction `N` is round-off (flat
/// `|omega|`) and the cell gets no force (the WGSL twin uses the same).
pub const FLAT_GRADIENT: f64 = 1e-12;

/// The vorticity and its magnitude at the inner cells `1..len-1` of a run
/// (all their neighbours one stride away and fluid) from the velocity of
/// the run and of the runs beside it at `y - 1`, `y + 1`, `z - 1`, `z + 1`
/// (`u`, in that order): central differences, the operations of [`curl_at`]. Its
/// own function, so that the outputs are known not to overlap and the
/// loop vectorises.
#[inline(never)]
fn curl_inner(u: [&[[f32; 3]]; 5], wx: &mut [f64], wy: &mut [f64], wz: &mut [f64], mag: &mut [f64]) {
    let nx = wx.len();
    let (wy, wz, mag) = (&mut wy[..nx], &mut wz[..nx], &mut mag[..nx]);
    let [c, ym, yp, zm, zp] = u.map(|r| &r[..nx]);
    let d = |lo: &[f32; 3], hi: &[f32; 3], k: usize| 0.5 * (hi[k] as f64 - lo[k] as f64);
    for x in 1..nx - 1 {
        let v0 = d(&ym[x], &yp[x], 2) - d(&zm[x], &zp[x], 1);
        let v1 = d(&zm[x], &zp[x], 0) - d(&c[x - 1], &c[x + 1], 2);
        let v2 = d(&c[x - 1], &c[x + 1], 1) - d(&ym[x], &yp[x], 0);
        (wx[x], wy[x], wz[x]) = (v0, v1, v2);
        mag[x] = (v0 * v0 + v1 * v1 + v2 * v2).sqrt();
    }
}

/// The confinement force at the inner cells `1..len-1` of a run from the
/// vorticity magnitude of the run and of the four beside it (`m`, as in
/// [`curl_inner`]) and the run's vorticity `o`: central differences,
/// the operations of [`gradient_at`], then [`confine`].
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn force_inner(m: [&[f64]; 5], o: [&[f64]; 3], rx: &mut [f32], ry: &mut [f32], rz: &mut [f32], eps: f64, h: f64) {
    let nx = rx.len();
    let (ry, rz) = (&mut ry[..nx], &mut rz[..nx]);
    let [c, ym, yp, zm, zp] = m.map(|r| &r[..nx]);
    let [ox, oy, oz] = o.map(|r| &r[..nx]);
    for x in 1..nx - 1 {
        let g = [0.5 * (c[x + 1] - c[x - 1]), 0.5 * (yp[x] - ym[x]), 0.5 * (zp[x] - zm[x])];
        [rx[x], ry[x], rz[x]] = confine(g, [ox[x], oy[x], oz[x]], eps, h);
    }
}

/// The confinement force `eps h (N x omega)` per cell, structure of arrays
/// `a * cells + i` as [`crate::backend::Backend::set_force_field`] takes it,
/// in the grid's lattice units (see the module docs for `h`). Solid cells and
/// cells where `|grad|omega||` is below [`FLAT_GRADIENT`] get no force.
///
/// Two parallel passes over rows: `omega` and `|omega|` together, then
/// `grad |omega|`, `N` and the force, written straight into the three
/// planes. The arithmetic is that of [`vorticity`] and
/// [`magnitude_gradient`], operation for operation, so the result is the
/// same to the bit (a test holds it to that).
///
/// The runs of cells whose six neighbours are one stride away and fluid
/// ([`ConfinementPlan`]) take straight-line central differences in loops
/// that vectorise; the other cells (row ends, the rows on the `y` and `z`
/// edges, cells beside a solid) go through the general neighbour search.
/// Both compute `0.5 (v(i + s) - v(i - s))` per axis, so which path a cell
/// takes does not change its bits.
pub fn confinement_force(
    dims: Dims,
    u: &[[f32; 3]],
    solid: &[bool],
    periodic: [bool; 3],
    eps: f64,
    h: f64,
) -> Vec<f32> {
    let mut out = vec![0.0f32; 3 * dims.cells()];
    confinement_force_into(&ConfinementPlan::new(dims, solid.to_vec(), periodic), u, eps, h, &mut out);
    out
}

/// What [`confinement_force`] needs of a grid's geometry: its solid cells
/// and, per row, the runs of cells whose six neighbours are one stride away
/// and fluid. It depends on the geometry only, so a grid keeps it while
/// that stays the same.
#[derive(Clone, Debug)]
pub struct ConfinementPlan {
    dims: Dims,
    periodic: [bool; 3],
    solid: Vec<bool>,
    /// Row `r`'s runs are `runs[row_start[r]..row_start[r + 1]]`.
    row_start: Vec<u32>,
    /// Runs `[a, b)` of x, inside `1..nx - 1`.
    runs: Vec<(u32, u32)>,
}

impl ConfinementPlan {
    /// The plan of a grid of `dims` with these solid cells.
    pub fn new(dims: Dims, solid: Vec<bool>, periodic: [bool; 3]) -> Self {
        assert_eq!(solid.len(), dims.cells(), "one solid flag per cell");
        let (nx, ny, nz) = (dims.nx, dims.ny, dims.nz);
        let (sy, sz) = (nx, nx * ny);
        let mut row_start = vec![0u32];
        let mut runs = Vec::new();
        for row in 0..ny * nz {
            let (y, z) = (row % ny, row / ny);
            // Off the y and z edges a neighbour is one stride away, periodic
            // or not; along x only the ends wrap or clamp.
            if nx >= 3 && y > 0 && z > 0 && y + 1 < ny && z + 1 < nz {
                let i0 = row * nx;
                let free = |x: usize| {
                    let i = i0 + x;
                    ![i, i - 1, i + 1, i - sy, i + sy, i - sz, i + sz].iter().any(|&j| solid[j])
                };
                let mut x = 1;
                while x < nx - 1 {
                    if free(x) {
                        let a = x;
                        while x < nx - 1 && free(x) {
                            x += 1;
                        }
                        runs.push((a as u32, x as u32));
                    } else {
                        x += 1;
                    }
                }
            }
            row_start.push(runs.len() as u32);
        }
        Self { dims, periodic, solid, row_start, runs }
    }

    /// The solid flag of every cell.
    pub fn solid(&self) -> &[bool] {
        &self.solid
    }

    /// The cells that take the straight-line differences.
    pub fn straight_cells(&self) -> usize {
        self.runs.iter().map(|&(a, b)| (b - a) as usize).sum()
    }

    /// Row `row`'s runs, as ranges of x.
    fn row_runs(&self, row: usize) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        let rs = &self.runs[self.row_start[row] as usize..self.row_start[row + 1] as usize];
        rs.iter().map(|&(a, b)| a as usize..b as usize)
    }
}

/// [`confinement_force`] on a grid's [`ConfinementPlan`], written into
/// `out` (`3 * cells`, every value overwritten), so a grid's force field
/// can take it in place.
pub fn confinement_force_into(plan: &ConfinementPlan, u: &[[f32; 3]], eps: f64, h: f64, out: &mut [f32]) {
    let (dims, solid, periodic) = (plan.dims, &plan.solid[..], plan.periodic);
    let n = dims.cells();
    assert_eq!(u.len(), n, "one velocity per cell");
    assert_eq!(out.len(), 3 * n, "the force field holds three values per cell");
    let nx = dims.nx;
    let (sy, sz) = (nx, nx * dims.ny);
    // The vorticity by component (x, y, z planes of `n`) and its magnitude.
    let mut w = vec![0.0f64; 3 * n];
    let mut mag = vec![0.0f64; n];
    {
        let (wx, rest) = w.split_at_mut(n);
        let (wy, wz) = rest.split_at_mut(n);
        let rows = wx.par_chunks_mut(nx).zip(wy.par_chunks_mut(nx)).zip(wz.par_chunks_mut(nx));
        rows.zip(mag.par_chunks_mut(nx)).enumerate().for_each(|(row, (((wx, wy), wz), mr))| {
            let (y, z) = (row % dims.ny, row / dims.ny);
            let base = row * nx;
            let general = |x: usize, wx: &mut [f64], wy: &mut [f64], wz: &mut [f64], mr: &mut [f64]| {
                let i = base + x;
                if !solid[i] {
                    let v = curl_at(dims, u, solid, periodic, [x, y, z], i);
                    (wx[x], wy[x], wz[x]) = (v[0], v[1], v[2]);
                    mr[x] = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                }
            };
            let mut x = 0;
            for run in plan.row_runs(row) {
                (x..run.start).for_each(|x| general(x, wx, wy, wz, mr));
                // The run and a cell either side: its inner cells are the run.
                let (a, b) = (run.start - 1, run.end + 1);
                let r = |at: usize| &u[at + a..at + b];
                let rows = [r(base), r(base - sy), r(base + sy), r(base - sz), r(base + sz)];
                curl_inner(rows, &mut wx[a..b], &mut wy[a..b], &mut wz[a..b], &mut mr[a..b]);
                x = run.end;
            }
            (x..nx).for_each(|x| general(x, wx, wy, wz, mr));
        });
    }
    let (fx, rest) = out.split_at_mut(n);
    let (fy, fz) = rest.split_at_mut(n);
    let (w, mag) = (&w, &mag);
    let rows = fx.par_chunks_mut(nx).zip(fy.par_chunks_mut(nx)).zip(fz.par_chunks_mut(nx));
    rows.enumerate().for_each(|(row, ((rx, ry), rz))| {
        let (y, z) = (row % dims.ny, row / dims.ny);
        let base = row * nx;
        let (ox, oy, oz) = (&w[base..base + nx], &w[n + base..n + base + nx], &w[2 * n + base..2 * n + base + nx]);
        let general = |x: usize, rx: &mut [f32], ry: &mut [f32], rz: &mut [f32]| {
            let i = base + x;
            [rx[x], ry[x], rz[x]] = if solid[i] {
                [0.0; 3]
            } else {
                confine(gradient_at(dims, mag, solid, periodic, [x, y, z], i), [ox[x], oy[x], oz[x]], eps, h)
            };
        };
        let mut x = 0;
        for run in plan.row_runs(row) {
            (x..run.start).for_each(|x| general(x, rx, ry, rz));
            let (a, b) = (run.start - 1, run.end + 1);
            let r = |at: usize| &mag[at + a..at + b];
            let m = [r(base), r(base - sy), r(base + sy), r(base - sz), r(base + sz)];
            force_inner(m, [&ox[a..b], &oy[a..b], &oz[a..b]], &mut rx[a..b], &mut ry[a..b], &mut rz[a..b], eps, h);
            x = run.end;
        }
        (x..nx).for_each(|x| general(x, rx, ry, rz));
    });
}

/// The confinement force `eps h (N x omega)` of a cell with vorticity `o`
/// and gradient `g` of its magnitude, `N = g / |g|`; none where the
/// gradient is flat (a NaN gradient is not flat: it passes on). Without a
/// branch, so that the loops calling it vectorise.
#[inline(always)]
fn confine(g: [f64; 3], o: [f64; 3], eps: f64, h: f64) -> [f32; 3] {
    let gl = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    let nn = [g[0] / gl, g[1] / gl, g[2] / gl];
    let cross = [nn[1] * o[2] - nn[2] * o[1], nn[2] * o[0] - nn[0] * o[2], nn[0] * o[1] - nn[1] * o[0]];
    let flat = gl < FLAT_GRADIENT;
    cross.map(|c| if flat { 0.0 } else { (eps * h * c) as f32 })
}

/// The cells within `k` cells of a solid cell along every axis at once (the
/// box `|dx|, |dy|, |dz| <= k` around the cell holds a solid; solids
/// themselves included): where [`FieldBackend::vorticity_confinement`]
/// with a wall gap puts no force. Periodic axes wrap; past a closed edge
/// there is no solid. Three separable passes, one per axis (a box is the
/// product of its three intervals); each pass ORs its input shifted by
/// `1..=k` cells each way into it, a whole row or plane at a time.
///
/// [`FieldBackend::vorticity_confinement`]: crate::fields::FieldBackend::vorticity_confinement
pub fn wall_layer(dims: Dims, solid: &[bool], periodic: [bool; 3], k: usize) -> Vec<bool> {
    let mut cur = solid.to_vec();
    if k == 0 {
        return cur;
    }
    let n = dims.arr();
    let mut prev = cur.clone();
    // Along x, within each row.
    let (len, reach) = (n[0], k.min(n[0]));
    cur.par_chunks_mut(len).zip(prev.par_chunks(len)).for_each(|(out, row)| {
        for d in 1..=reach {
            // Cell x takes x - d and x + d: inside the row, then wrapped.
            or_into(&mut out[d..], &row[..len - d]);
            or_into(&mut out[..len - d], &row[d..]);
            if periodic[0] {
                or_into(&mut out[..d], &row[len - d..]);
                or_into(&mut out[len - d..], &row[..d]);
            }
        }
    });
    // Along y and z: whole rows (planes) of the line at c - d and c + d.
    for a in 1..3 {
        let (len, reach) = (n[a], k.min(n[a]));
        let line = if a == 1 { n[0] } else { n[0] * n[1] };
        prev.copy_from_slice(&cur);
        cur.par_chunks_mut(line).enumerate().for_each(|(r, out)| {
            let c = r % len;
            let base = r - c;
            let src = |j: usize| &prev[(base + j) * line..(base + j + 1) * line];
            for d in 1..=reach {
                if c >= d {
                    or_into(out, src(c - d));
                } else if periodic[a] {
                    or_into(out, src(c + len - d));
                }
                if c + d < len {
                    or_into(out, src(c + d));
                } else if periodic[a] {
                    or_into(out, src(c + d - len));
                }
            }
        });
    }
    cur
}

/// `out[i] |= v[i]` over the shorter of the two.
#[inline]
fn or_into(out: &mut [bool], v: &[bool]) {
    for (o, &v) in out.iter_mut().zip(v) {
        *o |= v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::Rng;

    /// Whether row `(y, z)` lies off the `y` and `z` edges (so its cells'
    /// neighbours along those axes are the cells one stride away, periodic or
    /// not) and neither it nor the rows `y +- 1`, `z +- 1` hold a solid cell:
    /// then every cell of the row but its two ends has all six neighbours, in
    /// the grid and fluid.
    fn clear_row(dims: Dims, solid: &[bool], y: usize, z: usize) -> bool {
        let nx = dims.nx;
        if nx < 3 || y == 0 || z == 0 || y + 1 >= dims.ny || z + 1 >= dims.nz {
            return false;
        }
        let row = |yy: usize, zz: usize| {
            let s = dims.idx(0, yy, zz);
            !solid[s..s + nx].iter().any(|&b| b)
        };
        row(y, z) && row(y - 1, z) && row(y + 1, z) && row(y, z - 1) && row(y, z + 1)
    }

    /// The multi-pass composition the fused [`confinement_force`] replaced:
    /// [`vorticity`], `|omega|`, [`magnitude_gradient`], then the force.
    fn composed(dims: Dims, u: &[[f32; 3]], solid: &[bool], periodic: [bool; 3], eps: f64, h: f64) -> Vec<f32> {
        let n = dims.cells();
        let w = vorticity(dims, u, solid, periodic);
        let mag: Vec<f64> = w.iter().map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()).collect();
        let grad = magnitude_gradient(dims, &mag, solid, periodic);
        let mut out = vec![0.0f32; 3 * n];
        for i in 0..n {
            let g = grad[i];
            let gl = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            if solid[i] || gl < FLAT_GRADIENT {
                continue;
            }
            let nn = g.map(|v| v / gl);
            let o = w[i];
            let cross = [nn[1] * o[2] - nn[2] * o[1], nn[2] * o[0] - nn[0] * o[2], nn[0] * o[1] - nn[1] * o[0]];
            for a in 0..3 {
                out[a * n + i] = (eps * h * cross[a]) as f32;
            }
        }
        out
    }

    /// The separable wall layer is the box search it stands for: every cell
    /// within `k` cells of a solid on every axis at once, wrapping on
    /// periodic axes (also where `2k + 1` exceeds the axis), none past a
    /// closed edge.
    #[test]
    fn the_wall_layer_is_the_box_around_each_solid() {
        let mut rng = Rng(0x2545_f491_4f6c_dd1d);
        for (dims, periodic, k) in [
            (Dims::new(13, 9, 7), [true, false, true], 1),
            (Dims::new(13, 9, 7), [true, false, true], 2),
            (Dims::new(8, 11, 1), [false, true, false], 3),
            (Dims::new(5, 4, 6), [true, true, false], 3),
        ] {
            let n = dims.cells();
            let solid: Vec<bool> = (0..n).map(|_| rng.unit() < 0.02).collect();
            let got = wall_layer(dims, &solid, periodic, k);
            let size = dims.arr();
            let k = k as i64;
            let mut layer = 0;
            for i in 0..n {
                let c = dims.coords(i);
                let mut want = false;
                for j in (0..n).filter(|&j| solid[j]) {
                    let s = dims.coords(j);
                    want |= (0..3).all(|a| {
                        let (len, d) = (size[a] as i64, s[a] as i64 - c[a] as i64);
                        if periodic[a] { (-k..=k).any(|o| (o - d).rem_euclid(len) == 0) } else { d.abs() <= k }
                    });
                }
                assert_eq!(got[i], want, "{dims:?} {periodic:?} k {k}: cell {c:?}");
                layer += usize::from(want && !solid[i]);
            }
            println!("{dims:?} {periodic:?} k {k}: {layer} fluid cells in the layer");
            assert!(layer > 0, "no fluid cell in the layer: nothing tested");
        }
    }

    /// Bit for bit the composition, on a random field with solids, across
    /// periodic and closed axes and a grid of one cell in z.
    #[test]
    fn fused_force_equals_the_composed_passes() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let mut next = || rng.unit();
        let mut straight_beside_solids = 0;
        for (dims, periodic) in [
            (Dims::new(13, 9, 7), [true, false, true]),
            (Dims::new(8, 11, 1), [false, true, false]),
            (Dims::new(5, 5, 5), [false; 3]),
            (Dims::new(24, 10, 9), [true, false, true]),
            (Dims::new(16, 7, 6), [false; 3]),
        ] {
            let n = dims.cells();
            let u: Vec<[f32; 3]> = (0..n).map(|_| std::array::from_fn(|_| (0.1 * (next() - 0.5)) as f32)).collect();
            // Dense solids on the small grids; on the two larger ones so few
            // that most rows are clear and take the straight-line path.
            let p_solid = if n > 600 { 0.004 } else { 0.15 };
            let solid: Vec<bool> = (0..n).map(|_| next() < p_solid).collect();
            let clear = (0..dims.ny * dims.nz).filter(|r| clear_row(dims, &solid, r % dims.ny, r / dims.ny)).count();
            let plan = ConfinementPlan::new(dims, solid.clone(), periodic);
            // Straight-line cells in rows that hold or border a solid.
            let beside: usize = (0..dims.ny * dims.nz)
                .filter(|r| !clear_row(dims, &solid, r % dims.ny, r / dims.ny))
                .map(|r| plan.row_runs(r).map(|x| x.len()).sum::<usize>())
                .sum();
            straight_beside_solids += beside;
            if n > 600 {
                assert!(clear > 0, "no clear row on {dims:?}: the straight-line path is untested");
            }
            let got = confinement_force(dims, &u, &solid, periodic, 0.3, 0.5);
            let want = composed(dims, &u, &solid, periodic, 0.3, 0.5);
            let forced = got.iter().filter(|v| **v != 0.0).count();
            println!(
                "{dims:?} {periodic:?}: {forced} non-zero components of {}, {clear} clear rows, {} straight-line \
                 cells ({beside} in rows beside a solid)",
                3 * n,
                plan.straight_cells()
            );
            assert!(forced > n, "too few forced cells to test anything");
            let same = got.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "fused confinement force differs from the composed passes");
            // Written in place over a field that held something else (a
            // grid's last force field): the cells it puts no force on
            // (solids, flat gradients) must not keep the old values.
            let mut reused = vec![f32::NAN; 3 * n];
            confinement_force_into(&plan, &u, 0.3, 0.5, &mut reused);
            let same = reused.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "the force written over an old field differs");
        }
        // The runs between solids, not only whole clear rows, must have been
        // taken, or that half of the plan went untested.
        assert!(straight_beside_solids > 0, "no straight-line cell beside a solid");
    }
}
