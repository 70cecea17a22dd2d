//! The refinement transforms of the reference backend, node by node in f64:
//! spatial interpolation (eq. 2, and the moment modes), temporal
//! interpolation (eq. 1), the Filippova-Haenel rescaling (eq. 4, with the
//! TRT and regularised forms), the patch step, filling and shifting.

use rayon::prelude::*;

use super::{RefGrid, ReferenceBackend, collide_cell, dot, e_of, guo_source, moments, pull, rest, step};
use crate::backend::{StepParams, feq};
use crate::error::{LbmError, Result};
use crate::lattice::Lattice;
use crate::real::Real;
use crate::refine::{FaceLayout, InterpMode, RefineBackend, Rescale, TimeLevel, filter_cells, mode_stencil};

/// A face buffer of the reference backend: plain f64 pre-collision
/// populations, node-major (`k * Q + q`).
#[derive(Clone, Debug)]
pub struct RefFace {
    layout: FaceLayout,
    data: Vec<f64>,
}

impl RefFace {
    /// The layout it covers.
    pub fn layout(&self) -> &FaceLayout {
        &self.layout
    }
}

/// Node-major f64 from SoA `R` over `m` nodes, checking the length.
fn face_from<L: Lattice, R: Real>(f: &[R], m: usize, what: &'static str) -> Result<Vec<f64>> {
    if f.len() != L::Q * m {
        return Err(LbmError::LengthMismatch { what, expected: L::Q * m, got: f.len() });
    }
    Ok(super::from_soa::<L, R>(f, m))
}

/// The pre-collision populations of every cell of `g` at `level`, cell-major.
fn pre_collision<L: Lattice>(g: &RefGrid, level: TimeLevel) -> Vec<f64> {
    let buf = match level {
        TimeLevel::Stored => return g.f[g.cur].clone(),
        TimeLevel::Current => &g.f[g.cur],
        TimeLevel::Previous => &g.f[1 - g.cur],
    };
    let mut out = vec![0.0; buf.len()];
    out.par_chunks_mut(L::Q).enumerate().for_each(|(c, o)| {
        for q in 0..L::Q {
            o[q] = pull::<L>(&g.spec, &g.geom, buf, c, q);
        }
    });
    out
}

/// Density, velocity (with the grid's uniform force) and `f - f^eq` of one cell.
fn cell_moments<L: Lattice>(f: &[f64], force: [f64; 3]) -> (f64, [f64; 3], Vec<f64>) {
    let (rho, u) = moments::<L>(f, force);
    let neq = (0..L::Q).map(|q| f[q] - feq::<L, f64>(q, rho, u)).collect();
    (rho, u, neq)
}

/// The Filippova-Haenel rescaling of one node's plain pre-collision
/// populations (docs/numerics.md): `f = f^eq + (gradient part of f - f^eq)
/// scaled + the force part rebuilt`. The force part of `f - f^eq` is
/// `(tau_s - 1/2) S` for BGK and regularised BGK, and `(tau+_s - 1/2) S+ +
/// (tau-_s - 1/2) S-` for TRT; the gradient part scales by `r.factor`
/// (TRT's antisymmetric part by `factor_minus`); regularised BGK first
/// projects the gradient part on its first- and second-order Hermite
/// moments.
pub fn rescale_node<L: Lattice>(f: &mut [f64], r: &Rescale) {
    let force = r.force;
    let (rho, u) = moments::<L>(f, force);
    let fe: Vec<f64> = (0..L::Q).map(|q| feq::<L, f64>(q, rho, u)).collect();
    let s: Vec<f64> = (0..L::Q).map(|q| guo_source::<L>(q, u, force)).collect();
    // (factor on the antisymmetric part, source-grid force weights, target-grid force weights), for (S+, S-).
    let (factor_minus, from, to) = match r.trt {
        Some(t) => (t.factor_minus, t.coarse_force, t.fine_force),
        None => {
            // force_coef = (1 - factor)(tau_s - 1/2): the force part is (tau_s - 1/2) S on both grids.
            let w = if r.factor == 1.0 { 0.0 } else { r.force_coef / (1.0 - r.factor) };
            (r.factor, [w; 2], [w; 2])
        }
    };
    let split = |v: &[f64], q: usize| (0.5 * (v[q] + v[L::OPP[q]]), 0.5 * (v[q] - v[L::OPP[q]]));
    let mut grad: Vec<f64> = (0..L::Q)
        .map(|q| {
            let (sp, sm) = split(&s, q);
            f[q] - fe[q] - from[0] * sp - from[1] * sm
        })
        .collect();
    if r.regularize {
        let mut m = [0.0f64; 3];
        let mut pi = [[0.0f64; 3]; 3];
        for q in 0..L::Q {
            let e = e_of::<L>(q);
            for a in 0..3 {
                m[a] += e[a] * grad[q];
                for b in 0..3 {
                    pi[a][b] += e[a] * e[b] * grad[q];
                }
            }
        }
        for q in 0..L::Q {
            let e = e_of::<L>(q);
            let mut qpi = 0.0;
            for a in 0..3 {
                for b in 0..3 {
                    qpi += (e[a] * e[b] - if a == b { L::CS2 } else { 0.0 }) * pi[a][b];
                }
            }
            grad[q] = L::W[q] * (dot(e, m) / L::CS2 + qpi / (2.0 * L::CS2 * L::CS2));
        }
    }
    for q in 0..L::Q {
        let (gp, gm) = split(&grad, q);
        let (sp, sm) = split(&s, q);
        f[q] = fe[q] + r.factor * gp + factor_minus * gm + to[0] * sp + to[1] * sm;
    }
}

/// Collides each node of `face` once (the grid's operator, `p`'s uniform
/// force) and writes it at its cell: into the current buffer, and into the
/// previous one too when `both`.
fn write_collided<L: Lattice, R: Real>(grid: &mut RefGrid, face: &RefFace, p: &StepParams<R>, both: bool) {
    let (omega, force, collision) = (p.omega.to_f64(), p.force.map(R::to_f64), grid.spec.collision);
    let cur = grid.cur;
    for (k, &c) in face.layout.cells.iter().enumerate() {
        let mut v = face.data[k * L::Q..(k + 1) * L::Q].to_vec();
        collide_cell::<L>(&collision, omega, force, &mut v);
        let c = c as usize * L::Q;
        grid.f[cur][c..c + L::Q].copy_from_slice(&v);
        if both {
            grid.f[1 - cur][c..c + L::Q].copy_from_slice(&v);
        }
    }
}

impl<L: Lattice, R: Real> RefineBackend for ReferenceBackend<L, R> {
    type FaceBuffer = RefFace;

    fn create_face_buffer(&self, layout: &FaceLayout) -> Result<RefFace> {
        Ok(RefFace { layout: layout.clone(), data: rest::<L>(layout.len()) })
    }

    fn upload_face(&self, face: &mut RefFace, f: &[R]) -> Result<()> {
        face.data = face_from::<L, R>(f, face.layout.len(), "face buffer")?;
        Ok(())
    }

    fn download_face(&self, face: &RefFace) -> Result<Vec<R>> {
        Ok(super::to_soa::<L, R>(&face.data, face.layout.len()))
    }

    fn save_face(&self, face: &RefFace) -> Result<Vec<R>> {
        self.download_face(face)
    }

    fn load_face(&self, face: &mut RefFace, raw: &[R]) -> Result<()> {
        face.data = face_from::<L, R>(raw, face.layout.len(), "saved face buffer")?;
        Ok(())
    }

    fn spatial_interp(&self, src: &RefGrid, level: TimeLevel, mode: InterpMode, face: &mut RefFace) -> Result<()> {
        let pre = pre_collision::<L>(src, level);
        let cell = |c: usize| &pre[c * L::Q..(c + 1) * L::Q];
        let force = src.spec.force;
        // Moment modes: f - f^eq of a stencil cell, averaged over its filter
        // neighbourhood for the filtered mode.
        let neq_of = |c: usize| -> Vec<f64> {
            if mode != InterpMode::FilteredMoments {
                return cell_moments::<L>(cell(c), force).2;
            }
            let list = filter_cells::<L>(&src.spec, &src.geom, c);
            let mut avg = vec![0.0; L::Q];
            for &j in &list {
                for (a, v) in avg.iter_mut().zip(cell_moments::<L>(cell(j), force).2) {
                    *a += v / list.len() as f64;
                }
            }
            avg
        };
        let nodes: Vec<Vec<f64>> = face
            .layout
            .positions
            .par_iter()
            .map(|&p| {
                // No fluid source node: the rest state (the driver marks such nodes solid).
                let Some(st) = mode_stencil(mode, &src.spec, &src.geom, p) else { return rest::<L>(1) };
                let used = st.iter().filter(|e| e.1 != 0.0);
                let mut out = vec![0.0; L::Q];
                if mode == InterpMode::Populations {
                    for &(c, w) in used {
                        for q in 0..L::Q {
                            out[q] += w * cell(c)[q];
                        }
                    }
                    return out;
                }
                let (mut rho, mut u) = (0.0, [0.0; 3]);
                let mut neq = vec![0.0; L::Q];
                for &(c, w) in used {
                    let (cr, cu, _) = cell_moments::<L>(cell(c), force);
                    rho += w * cr;
                    for a in 0..3 {
                        u[a] += w * cu[a];
                    }
                    for (n, v) in neq.iter_mut().zip(neq_of(c)) {
                        *n += w * v;
                    }
                }
                for q in 0..L::Q {
                    out[q] = feq::<L, f64>(q, rho, u) + neq[q];
                }
                out
            })
            .collect();
        face.data = nodes.concat();
        Ok(())
    }

    fn temporal_interp(&self, a: &RefFace, b: &RefFace, w: f64, out: &mut RefFace) -> Result<()> {
        if a.data.len() != b.data.len() || a.data.len() != out.data.len() {
            return Err(LbmError::LengthMismatch { what: "face buffers", expected: a.data.len(), got: b.data.len() });
        }
        for ((o, x), y) in out.data.iter_mut().zip(&a.data).zip(&b.data) {
            *o = (1.0 - w) * x + w * y;
        }
        Ok(())
    }

    fn rescale(&self, face: &mut RefFace, r: &Rescale) -> Result<()> {
        face.data.par_chunks_mut(L::Q).for_each(|f| rescale_node::<L>(f, r));
        Ok(())
    }

    fn stream_collide_patch(&self, fine: &mut RefGrid, iface: &RefFace, p: &StepParams<R>) -> Result<()> {
        if iface.layout.dims != fine.spec.dims {
            return Err(LbmError::Backend("interface layout does not match the patch grid".into()));
        }
        step::<L>(fine, super::StepF64::of(p), Some((&iface.layout.cells, &iface.data)));
        Ok(())
    }

    fn fill_patch(&self, fine: &mut RefGrid, face: &RefFace, p: &StepParams<R>) -> Result<()> {
        write_collided::<L, R>(fine, face, p, true);
        Ok(())
    }

    fn fill_current(&self, grid: &mut RefGrid, face: &RefFace, p: &StepParams<R>) -> Result<()> {
        if face.layout.dims != grid.spec.dims {
            return Err(LbmError::Backend("fill_current: the face layout does not match the grid".into()));
        }
        write_collided::<L, R>(grid, face, p, false);
        Ok(())
    }

    fn shift_patch(&self, fine: &mut RefGrid, by: [i32; 3]) -> Result<()> {
        for a in 0..3 {
            fine.spec.origin[a] += by[a] as f64 * fine.spec.spacing;
        }
        let d = fine.spec.dims;
        let n = d.arr();
        for buf in fine.f.iter_mut() {
            let old = buf.clone();
            for c in 0..d.cells() {
                let p = d.coords(c);
                let s: [i64; 3] = std::array::from_fn(|a| p[a] as i64 + by[a] as i64);
                if (0..3).all(|a| s[a] >= 0 && s[a] < n[a] as i64) {
                    let j = d.idx(s[0] as usize, s[1] as usize, s[2] as usize);
                    buf[c * L::Q..(c + 1) * L::Q].copy_from_slice(&old[j * L::Q..(j + 1) * L::Q]);
                }
            }
        }
        Ok(())
    }
}
