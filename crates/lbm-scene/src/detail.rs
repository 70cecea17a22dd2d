//! How much detail a frame and a smoke field hold inside a box: what a
//! patch adds to a picture, measured (issue 16, item 5; `lbm detail`).
//!
//! - In the image: the high-pass energy of the luminance inside the box's
//!   screen footprint, `mean (L - G_sigma * L)^2`, where `G_sigma` is a
//!   Gaussian blur (`lbm detail` takes sigma = half a coarse cell on screen,
//!   so what is left is the structure finer than the coarse grid can
//!   carry); and that energy as a fraction of the footprint's luminance
//!   variance. The footprint is the box's projected bounding rectangle
//!   rounded outwards, so it holds up to a pixel of margin on each side.
//! - Against the reference frame: the RMS luminance difference inside the
//!   footprint. Energy counts any fine structure, right or wrong (noise,
//!   ripples the reference does not have); the difference says how close
//!   to the reference the frame is.
//! - In the field: the smoke's gradient energy `mean |grad s|^2` over the
//!   nodes inside the box, by central differences on the field's own nodes,
//!   in per-coarse-length units.

use lbm_core::render::{Camera, Image, cross, dot, normalize, sub};
use lbm_core::smoke::ScalarGrid;

/// Luminance in [0, 1] of each pixel (Rec. 709 weights on the encoded values).
pub fn luminance(img: &Image) -> Vec<f64> {
    img.rgb
        .chunks_exact(3)
        .map(|p| (0.2126 * p[0] as f64 + 0.7152 * p[1] as f64 + 0.0722 * p[2] as f64) / 255.0)
        .collect()
}

/// A pixel rectangle `[x0, x1) x [y0, y1)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    /// First column.
    pub x0: usize,
    /// One past the last column.
    pub x1: usize,
    /// First row.
    pub y0: usize,
    /// One past the last row.
    pub y1: usize,
}

/// Pixel position of domain point `p` seen by `cam` (`None` behind the eye).
pub fn project(cam: &Camera, p: [f64; 3]) -> Option<[f64; 2]> {
    let fwd = normalize(sub(cam.target, cam.eye));
    let right = normalize(cross(fwd, cam.up));
    let up = cross(right, fwd);
    let r = sub(p, cam.eye);
    let z = dot(r, fwd);
    if z <= 0.0 {
        return None;
    }
    let t = (cam.fov_deg.to_radians() / 2.0).tan();
    let aspect = cam.width as f64 / cam.height as f64;
    let sx = dot(r, right) / z / (t * aspect);
    let sy = dot(r, up) / z / t;
    // The inverse of Camera::ray's pixel-centre mapping.
    Some([(sx + 1.0) * cam.width as f64 / 2.0 - 0.5, (1.0 - sy) * cam.height as f64 / 2.0 - 0.5])
}

/// The screen rectangle holding the box `[lo, hi]`, clipped to the image,
/// and the pixels one domain unit spans at the box centre (`None` if a
/// corner lies behind the eye or the rectangle is empty).
pub fn footprint(cam: &Camera, lo: [f64; 3], hi: [f64; 3]) -> Option<(Rect, f64)> {
    let (mut a, mut b) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for k in 0..8 {
        let c: [f64; 3] = std::array::from_fn(|i| if k >> i & 1 == 1 { hi[i] } else { lo[i] });
        let q = project(cam, c)?;
        for i in 0..2 {
            a[i] = a[i].min(q[i]);
            b[i] = b[i].max(q[i]);
        }
    }
    let clip = |v: f64, n: usize| v.clamp(0.0, n as f64) as usize;
    let r = Rect {
        x0: clip(a[0].floor(), cam.width),
        x1: clip(b[0].ceil() + 1.0, cam.width),
        y0: clip(a[1].floor(), cam.height),
        y1: clip(b[1].ceil() + 1.0, cam.height),
    };
    let mid: [f64; 3] = std::array::from_fn(|i| 0.5 * (lo[i] + hi[i]));
    // One unit along the camera's right axis, at the centre's depth.
    let right = normalize(cross(normalize(sub(cam.target, cam.eye)), cam.up));
    let (p, q) = (project(cam, mid)?, project(cam, std::array::from_fn(|i| mid[i] + right[i]))?);
    let px_per_unit = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
    (r.x1 > r.x0 && r.y1 > r.y0).then_some((r, px_per_unit))
}

/// `values` (`w x h`, row by row) blurred by a Gaussian of standard
/// deviation `sigma` pixels, separable, truncated at 3 sigma, with the
/// edge pixels repeated beyond the image.
pub fn gaussian_blur(values: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    if sigma.is_nan() || sigma <= 0.0 {
        // No blur (and no 0/0 in the kernel).
        return values.to_vec();
    }
    let r = (3.0 * sigma).ceil().max(1.0) as i64;
    let k: Vec<f64> = (-r..=r).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp()).collect();
    let norm: f64 = k.iter().sum();
    let pass = |src: &[f64], along_x: bool| -> Vec<f64> {
        let mut out = vec![0.0; src.len()];
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for (j, kv) in k.iter().enumerate() {
                    let o = j as i64 - r;
                    let (xx, yy) = if along_x {
                        ((x as i64 + o).clamp(0, w as i64 - 1) as usize, y)
                    } else {
                        (x, (y as i64 + o).clamp(0, h as i64 - 1) as usize)
                    };
                    s += kv * src[xx + w * yy];
                }
                out[x + w * y] = s / norm;
            }
        }
        out
    };
    pass(&pass(values, true), false)
}

/// Image detail in `rect`: `(high-pass energy, its fraction of the
/// luminance variance)`, with the Gaussian of width `sigma` pixels
/// (0 and 0 for a flat rectangle).
pub fn image_detail(img: &Image, rect: Rect, sigma: f64) -> (f64, f64) {
    let (w, h) = (img.width, img.height);
    let lum = luminance(img);
    let blur = gaussian_blur(&lum, w, h, sigma);
    let (mut n, mut sum, mut sum2, mut hp) = (0.0, 0.0, 0.0, 0.0);
    for y in rect.y0..rect.y1.min(h) {
        for x in rect.x0..rect.x1.min(w) {
            let (l, g) = (lum[x + w * y], blur[x + w * y]);
            n += 1.0;
            sum += l;
            sum2 += l * l;
            hp += (l - g) * (l - g);
        }
    }
    if n == 0.0 {
        return (0.0, 0.0);
    }
    let var = (sum2 / n - (sum / n).powi(2)).max(0.0);
    let hp = hp / n;
    (hp, if var > 0.0 { hp / var } else { 0.0 })
}

/// RMS luminance difference of `a` and `b` inside `rect` (0 for an empty
/// rectangle); `None` if the frames differ in size.
pub fn footprint_difference(a: &Image, b: &Image, rect: Rect) -> Option<f64> {
    if (a.width, a.height) != (b.width, b.height) {
        return None;
    }
    let (la, lb) = (luminance(a), luminance(b));
    let (mut n, mut sum) = (0.0, 0.0);
    for y in rect.y0..rect.y1.min(a.height) {
        for x in rect.x0..rect.x1.min(a.width) {
            let d = la[x + a.width * y] - lb[x + a.width * y];
            n += 1.0;
            sum += d * d;
        }
    }
    Some(if n > 0.0 { (sum / n).sqrt() } else { 0.0 })
}

/// Mean `|grad s|^2` over the nodes of `g` inside the box `[lo, hi]` (the
/// grid's own domain units) whose six neighbours exist, by central
/// differences; times `scale^2` (the grid's units per coarse unit, squared)
/// so fields of differently scaled scenes compare. 0 if no node qualifies.
pub fn gradient_energy(g: &ScalarGrid, lo: [f64; 3], hi: [f64; 3], scale: f64) -> f64 {
    let n = g.dims.arr();
    let (mut sum, mut count) = (0.0, 0usize);
    for z in 1..n[2].saturating_sub(1) {
        for y in 1..n[1].saturating_sub(1) {
            for x in 1..n[0].saturating_sub(1) {
                let p = g.position([x, y, z]);
                if (0..3).any(|a| p[a] < lo[a] || p[a] > hi[a]) {
                    continue;
                }
                let at = |c: [usize; 3]| g.data[g.dims.idx(c[0], c[1], c[2])] as f64;
                let d = |a: usize| {
                    let (mut m, mut q) = ([x, y, z], [x, y, z]);
                    m[a] -= 1;
                    q[a] += 1;
                    (at(q) - at(m)) / (2.0 * g.spacing)
                };
                sum += d(0).powi(2) + d(1).powi(2) + d(2).powi(2);
                count += 1;
            }
        }
    }
    if count == 0 { 0.0 } else { sum / count as f64 * scale * scale }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lbm_core::grid::Dims;

    fn image(w: usize, h: usize, f: impl Fn(usize, usize) -> f64) -> Image {
        let mut rgb = Vec::with_capacity(3 * w * h);
        for y in 0..h {
            for x in 0..w {
                let v = (f(x, y).clamp(0.0, 1.0) * 255.0).round() as u8;
                rgb.extend_from_slice(&[v, v, v]);
            }
        }
        Image { width: w, height: h, rgb }
    }

    /// A flat image has no detail; a linear ramp keeps almost none inside
    /// (a Gaussian leaves a linear function as it is, so only 8-bit
    /// rounding, at most half a level, is left: energy under (0.5/255)^2);
    /// a one-pixel checkerboard is nearly all detail (its blur at sigma 2
    /// is within 1 % of the mean, so the fraction is above 0.95).
    #[test]
    fn image_detail_separates_flat_smooth_and_fine() {
        let (w, h) = (64, 48);
        let inner = Rect { x0: 8, x1: 56, y0: 8, y1: 40 };
        let flat = image(w, h, |_, _| 0.4);
        assert_eq!(image_detail(&flat, inner, 2.0), (0.0, 0.0));
        let ramp = image(w, h, |x, y| 0.1 + 0.01 * x as f64 + 0.005 * y as f64);
        let (e, f) = image_detail(&ramp, inner, 2.0);
        println!("ramp: energy {e:.3e}, fraction {f:.3e}");
        assert!(e < (0.5f64 / 255.0).powi(2), "{e}");
        let check = image(w, h, |x, y| if (x + y) % 2 == 0 { 0.8 } else { 0.2 });
        let (e, f) = image_detail(&check, inner, 2.0);
        println!("checkerboard: energy {e:.4}, fraction {f:.4}");
        assert!(f > 0.95 && e > 0.95 * 0.09, "{e} {f}");
    }

    /// The footprint of a box in front of a camera holds the projection of
    /// its centre, and a point projected lands on the pixel whose ray
    /// passes through it.
    #[test]
    fn footprint_difference_is_the_rms_inside_the_rectangle() {
        let mut a = Image { width: 8, height: 6, rgb: vec![0; 8 * 6 * 3] };
        let b = a.clone();
        // Grey 255 (luminance 1) on two pixels inside the rectangle, one outside.
        for (x, y) in [(2, 2), (3, 3), (7, 5)] {
            a.rgb[3 * (x + 8 * y)..3 * (x + 8 * y) + 3].copy_from_slice(&[255; 3]);
        }
        let rect = Rect { x0: 1, x1: 5, y0: 1, y1: 5 };
        let d = footprint_difference(&a, &b, rect).unwrap();
        // Two of 16 pixels differ by 1: RMS sqrt(2 / 16).
        assert!((d - (2.0f64 / 16.0).sqrt()).abs() < 1e-12, "{d}");
        assert_eq!(footprint_difference(&a, &a, rect), Some(0.0));
        let small = Image { width: 4, height: 6, rgb: vec![0; 4 * 6 * 3] };
        assert_eq!(footprint_difference(&a, &small, rect), None);
    }

    #[test]
    fn projection_inverts_the_camera_ray() {
        let cam = Camera { width: 320, height: 200, ..Camera::looking_at([5.0, 30.0, 60.0], [20.0, 10.0, 12.0]) };
        for p in [[20.0, 10.0, 12.0], [3.0, 4.0, 5.0], [30.0, 15.0, 2.0]] {
            let q = project(&cam, p).unwrap();
            let d = cam.ray(q[0], q[1]);
            let r = normalize(sub(p, cam.eye));
            let err = (0..3).map(|a| (d[a] - r[a]).abs()).fold(0.0, f64::max);
            println!("{p:?} -> pixel {q:?}, ray direction error {err:.2e}");
            assert!(err < 1e-12);
        }
        let (r, ppu) = footprint(&cam, [14.0, 6.0, 8.0], [26.0, 14.0, 16.0]).unwrap();
        let c = project(&cam, [20.0, 10.0, 12.0]).unwrap();
        println!("footprint {r:?}, {ppu:.2} px per unit");
        assert!((r.x0 as f64) < c[0] && c[0] < r.x1 as f64 && (r.y0 as f64) < c[1] && c[1] < r.y1 as f64);
        assert!(ppu > 1.0 && ppu < 320.0);
        assert!(footprint(&cam, [-10.0, 60.0, 80.0], [0.0, 70.0, 90.0]).is_none(), "behind the eye");
    }

    /// Central differences are exact on a linear field: `s = 0.3 x - 0.2 y +
    /// 0.1 z` on a grid of spacing 0.5 has `|grad s|^2 = 0.14` per domain
    /// unit, and 0.56 per coarse unit when the grid's units are half a
    /// coarse unit (`scale` 2).
    #[test]
    fn gradient_energy_of_a_linear_field() {
        let d = Dims::new(12, 10, 8);
        let mut g = ScalarGrid::new(d, [1.0, 2.0, 3.0], 0.5, [false; 3]);
        for c in 0..d.cells() {
            let p = g.position(d.coords(c));
            g.data[c] = (0.3 * p[0] - 0.2 * p[1] + 0.1 * p[2]) as f32;
        }
        let e = gradient_energy(&g, [0.0; 3], [100.0; 3], 1.0);
        println!("linear field: {e:.6} (exact 0.14)");
        assert!((e - 0.14).abs() < 1e-5, "{e}");
        assert!((gradient_energy(&g, [0.0; 3], [100.0; 3], 2.0) - 0.56).abs() < 4e-5);
        assert_eq!(gradient_energy(&g, [50.0; 3], [60.0; 3], 1.0), 0.0, "no node in the box");
    }
}
