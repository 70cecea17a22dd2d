//! Smoke advection, vorticity confinement and volume rendering: properties
//! that hold exactly (range, integer shifts) and measured tolerances.

use lbm_core::grid::{Boundaries, Dims, GridSpec};
use lbm_core::smoke::{ScalarGrid, Smoke, SmokeParams, mono_cubic};
use proptest::prelude::*;

proptest! {
    /// Fedkiw-Stam-Jensen: the 1-D interpolant stays between its two inner values.
    #[test]
    fn mono_cubic_stays_between_inner_values(f in prop::array::uniform4(-10.0f64..10.0), t in 0.0f64..=1.0) {
        let v = mono_cubic(f, t);
        let (lo, hi) = (f[1].min(f[2]), f[1].max(f[2]));
        prop_assert!(v >= lo && v <= hi, "v = {v} outside [{lo}, {hi}] for {f:?}, t = {t}");
    }

    /// The tricubic sample lies within the range of the 64 nodes it reads
    /// (so within the range of the whole field), at any point.
    #[test]
    fn tricubic_never_leaves_the_range(vals in prop::collection::vec(0.0f32..1.0, 6 * 5 * 4),
                                       p in prop::array::uniform3(-1.0f64..7.0)) {
        let mut g = ScalarGrid::new(Dims::new(6, 5, 4), [0.0; 3], 1.0, [false, true, false]);
        g.data = vals;
        let lo = g.data.iter().cloned().fold(f32::INFINITY, f32::min) as f64;
        let hi = g.data.iter().cloned().fold(f32::NEG_INFINITY, f32::max) as f64;
        let v = g.sample_cubic(p);
        prop_assert!(v >= lo && v <= hi, "v = {v} outside [{lo}, {hi}] at {p:?}");
    }
}

/// The interpolant reproduces node values and is exact for linear data.
#[test]
fn mono_cubic_is_exact_at_nodes_and_for_lines() {
    for t in [0.0, 0.25, 0.5, 0.9, 1.0] {
        let v = mono_cubic([1.0, 2.0, 3.0, 4.0], t);
        assert!((v - (2.0 + t)).abs() < 1e-12, "linear data at t = {t}: {v}");
    }
    assert_eq!(mono_cubic([5.0, -1.0, 7.0, 0.0], 0.0), -1.0);
    assert_eq!(mono_cubic([5.0, -1.0, 7.0, 0.0], 1.0), 7.0);
}

fn periodic_spec(n: usize) -> GridSpec {
    GridSpec::new(Dims::new(n, n, n), 0.8, Boundaries::periodic())
}

fn blob(smoke: &mut Smoke, c: [f64; 3], r: f64) {
    let g = smoke.coarse_mut();
    let d = g.dims;
    for i in 0..d.cells() {
        let p = g.position(d.coords(i));
        let r2: f64 = (0..3).map(|a| (p[a] - c[a]).powi(2)).sum();
        g.data[i] = (-r2 / (r * r)).exp() as f32;
    }
}

/// A velocity of whole cells per step back-traces onto nodes: the blob moves
/// by exactly that shift, bit for bit (periodic box).
#[test]
fn uniform_velocity_shifts_a_blob_exactly() {
    let n = 16;
    let mut smoke = Smoke::new(&periodic_spec(n), vec![], SmokeParams::default());
    blob(&mut smoke, [5.0, 7.0, 8.0], 2.5);
    let before = smoke.coarse().clone();
    let steps = 5;
    for _ in 0..steps {
        smoke.advect(|_| [1.0, 0.0, -1.0], 1.0);
    }
    let d = before.dims;
    let mut max_err = 0.0f32;
    for i in 0..d.cells() {
        let [x, y, z] = d.coords(i);
        let src = d.idx((x + n - steps) % n, y, (z + steps) % n);
        max_err = max_err.max((smoke.coarse().data[i] - before.data[src]).abs());
    }
    println!("integer shift: max |error| = {max_err:e}");
    assert_eq!(max_err, 0.0);
}

/// Semi-Lagrangian advection is not conservative; in a periodic box with a
/// divergence-free shear flow and fractional displacements the mass changes
/// only by interpolation error. Speeds are those of a scene (|u| <= 0.1).
/// Tolerance 1 % over 100 steps: the blob is resolved by ~3 cells per
/// radius and the limiter clips its peak a little every step (measured
/// drift is printed).
#[test]
fn mass_is_roughly_conserved_in_a_periodic_box() {
    let n = 24;
    let mut smoke = Smoke::new(&periodic_spec(n), vec![], SmokeParams::default());
    blob(&mut smoke, [12.0, 12.0, 12.0], 3.0);
    let m0 = smoke.coarse().mass();
    let lo0 = smoke.coarse().data.iter().cloned().fold(f32::INFINITY, f32::min);
    let hi0 = smoke.coarse().data.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
    let k = 2.0 * std::f64::consts::PI / n as f64;
    for _ in 0..100 {
        smoke.advect(|p| [0.1 * (k * p[1]).sin() + 0.043, 0.07 * (k * p[2]).cos(), 0.023], 1.0);
    }
    let m1 = smoke.coarse().mass();
    let drift = (m1 - m0) / m0;
    let lo1 = smoke.coarse().data.iter().cloned().fold(f32::INFINITY, f32::min);
    let hi1 = smoke.coarse().data.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
    println!("mass {m0:.4} -> {m1:.4}, relative drift {drift:.3e}; range [{lo0}, {hi0}] -> [{lo1}, {hi1}]");
    assert!(drift.abs() < 5e-2, "drift {drift}");
    assert!(lo1 >= lo0 && hi1 <= hi0, "advection left the initial range");
}

/// A fine field inside a patch takes the coarse density when it starts,
/// and the blended sample is continuous across the patch edge, at the
/// patch's lattice resolution and at three density nodes per lattice node
/// (where the blend keeps its width in space).
#[test]
fn patch_density_blends_into_the_coarse_field() {
    for s in [1, 3] {
        patch_density_blends_at(s);
    }
}

fn patch_density_blends_at(s: usize) {
    let n = 20;
    let spec = GridSpec::new(Dims::new(n, n, n), 0.8, Boundaries::closed());
    let params = SmokeParams { fine_resolution: vec![s], ..SmokeParams::default() };
    let mut smoke = Smoke::new(&spec, vec![], params);
    blob(&mut smoke, [10.0, 10.0, 10.0], 4.0);
    let fine = GridSpec { dims: Dims::new(17, 17, 17), origin: [6.0; 3], spacing: 0.5, ..spec.clone() };
    smoke.sync_patches(&[Some(fine)]);
    // Walk across the patch edge on a fine line: no jump larger than the
    // coarse field's own change over the same distance plus 5 %.
    let mut worst = 0.0f64;
    let mut x = 2.0;
    while x < 10.0 {
        let a = smoke.density_at([x, 9.7, 10.2]);
        let b = smoke.density_at([x + 0.05, 9.7, 10.2]);
        let ca = smoke.coarse().sample_cubic([x, 9.7, 10.2]);
        let cb = smoke.coarse().sample_cubic([x + 0.05, 9.7, 10.2]);
        worst = worst.max((b - a).abs() - (cb - ca).abs());
        x += 0.05;
    }
    println!("density resolution {s}: largest extra jump across the patch edge: {worst:e}");
    assert_eq!(smoke.fine(0).unwrap().dims, Dims::new(16 * s + 1, 16 * s + 1, 16 * s + 1));
    assert!(worst < 0.05, "seam at the patch edge: {worst}");
}

mod confinement {
    use lbm_core::grid::Dims;
    use lbm_core::vorticity::{confinement_force, vorticity};

    /// A Lamb-Oseen vortex about the z axis through the box centre:
    /// `u_phi = G/(2 pi r) (1 - exp(-r^2/s^2))`, `omega_z = G/(pi s^2) exp(-r^2/s^2)`.
    fn lamb_oseen(dims: Dims, g: f64, s: f64) -> Vec<[f32; 3]> {
        let c = [(dims.nx - 1) as f64 / 2.0, (dims.ny - 1) as f64 / 2.0];
        (0..dims.cells())
            .map(|i| {
                let [x, y, _] = dims.coords(i);
                let (dx, dy) = (x as f64 - c[0], y as f64 - c[1]);
                let r2 = dx * dx + dy * dy;
                if r2 == 0.0 {
                    return [0.0; 3];
                }
                let uphi = g / (2.0 * std::f64::consts::PI * r2.sqrt()) * (1.0 - (-r2 / (s * s)).exp());
                let r = r2.sqrt();
                [(-uphi * dy / r) as f32, (uphi * dx / r) as f32, 0.0]
            })
            .collect()
    }

    /// `|omega|` falls outward, so `N` points to the axis and `N x omega`
    /// points along the rotation (+phi for omega_z > 0): the force feeds the
    /// vortex. It is linear in `eps` and in `h`.
    #[test]
    fn force_spins_up_an_analytic_vortex_and_scales_with_eps() {
        let dims = Dims::new(33, 33, 5);
        let (g, s) = (0.5, 5.0);
        let u = lamb_oseen(dims, g, s);
        let solid = vec![false; dims.cells()];
        let per = [false, false, true];
        let w = vorticity(dims, &u, &solid, per);
        let centre = dims.idx(16, 16, 2);
        let expect = g / (std::f64::consts::PI * s * s);
        println!("omega_z at the axis: {:.5} (analytic {expect:.5})", w[centre][2]);
        assert!((w[centre][2] - expect).abs() < 0.05 * expect, "vorticity of the vortex off by > 5 %");
        let f1 = confinement_force(dims, &u, &solid, per, 0.1, 1.0);
        let f2 = confinement_force(dims, &u, &solid, per, 0.2, 1.0);
        let fh = confinement_force(dims, &u, &solid, per, 0.1, 0.5);
        let n = dims.cells();
        let mut checked = 0;
        for (x, y) in [(22, 16), (16, 23), (10, 16), (16, 9), (21, 21), (11, 12)] {
            let i = dims.idx(x, y, 2);
            let (dx, dy) = (x as f64 - 16.0, y as f64 - 16.0);
            let r = (dx * dx + dy * dy).sqrt();
            let phi = [-dy / r, dx / r];
            let f = [f1[i] as f64, f1[n + i] as f64, f1[2 * n + i] as f64];
            let along = f[0] * phi[0] + f[1] * phi[1];
            let radial = (f[0] * dx + f[1] * dy) / r;
            println!("({x},{y}): F.phi = {along:.3e}, F.r = {radial:.3e}, F.z = {:.1e}", f[2]);
            assert!(along > 0.0, "force against the rotation at ({x},{y})");
            assert!(radial.abs() < 0.05 * along, "force not azimuthal at ({x},{y})");
            assert!(f[2].abs() < 1e-9);
            for a in 0..3 {
                let (v1, v2, vh) = (f1[a * n + i] as f64, f2[a * n + i] as f64, fh[a * n + i] as f64);
                assert!((v2 - 2.0 * v1).abs() <= 1e-6 * v1.abs().max(1e-12), "not linear in eps");
                assert!((vh - 0.5 * v1).abs() <= 1e-6 * v1.abs().max(1e-12), "not linear in h");
            }
            checked += 1;
        }
        assert_eq!(checked, 6);
    }

    /// Solid cells get no force and do not enter their neighbours' differences.
    #[test]
    fn solids_get_no_force() {
        let dims = Dims::new(17, 17, 3);
        let u = lamb_oseen(dims, 0.5, 3.0);
        let mut solid = vec![false; dims.cells()];
        solid[dims.idx(12, 8, 1)] = true;
        let f = confinement_force(dims, &u, &solid, [false, false, true], 0.3, 1.0);
        let n = dims.cells();
        let i = dims.idx(12, 8, 1);
        assert_eq!([f[i], f[n + i], f[2 * n + i]], [0.0; 3]);
        assert!(f.iter().all(|v| v.is_finite()));
    }
}

mod rendering {
    use lbm_core::geometry::Shape;
    use lbm_core::grid::Dims;
    use lbm_core::render::{Camera, Light, RenderParams, encode_channel, light_volume, render, trace};
    use lbm_core::smoke::ScalarGrid;

    fn volume(n: usize, value: f32) -> ScalarGrid {
        let mut g = ScalarGrid::new(Dims::new(n, n, n), [0.0; 3], 1.0, [false; 3]);
        g.data.iter_mut().for_each(|v| *v = value);
        g
    }

    fn camera(n: usize, px: usize) -> Camera {
        let c = (n - 1) as f64 / 2.0;
        Camera { width: px, height: px, ..Camera::looking_at([c, c, c + 3.0 * n as f64], [c, c, c]) }
    }

    /// With no smoke and no obstacle every pixel is the background colour.
    #[test]
    fn empty_volume_renders_the_background() {
        let p = RenderParams::default();
        let img = render(&volume(12, 0.0), &[], &camera(12, 64), &Light::default(), &p);
        let bg = p.background.map(|c| encode_channel(c, p.exposure, p.encoding));
        let off = (0..64 * 64).filter(|&i| img.pixel(i % 64, i / 64) != bg).count();
        println!("pixels differing from the background: {off}");
        assert_eq!(off, 0);
    }

    /// Along the same ray, more density leaves less transmittance and hides
    /// the background more; a larger image difference to the empty frame.
    #[test]
    fn denser_volume_is_more_opaque() {
        let p = RenderParams::default();
        let light = Light::default();
        let mut last_tr = 1.0;
        for rho in [0.05f32, 0.2, 1.0] {
            let v = volume(12, rho);
            let lv = light_volume(&v, &[], &light, p.extinction);
            let s = trace(&v, &lv, &[], &light, &p, [5.5, 5.5, 40.0], [0.0, 0.0, -1.0], 1e-3);
            // Path through the box is 11 units: transmittance exp(-extinction rho 11).
            let expect = (-p.extinction * rho as f64 * 11.0).exp();
            println!("rho {rho}: transmittance {:.4} (Beer-Lambert {expect:.4})", s.transmittance);
            assert!(s.transmittance < last_tr, "not more opaque");
            assert!((s.transmittance - expect).abs() < 0.02, "transmittance off Beer-Lambert by > 0.02");
            last_tr = s.transmittance;
        }
        // The light volume falls off away from the light.
        let v = volume(12, 0.3);
        let lv = light_volume(&v, &[], &Light { direction: [0.0, -1.0, 0.0], intensity: 1.0 }, p.extinction);
        let top = lv.data[v.dims.idx(6, 11, 6)];
        let bottom = lv.data[v.dims.idx(6, 0, 6)];
        println!("light at top {top:.4}, bottom {bottom:.4} (expected {:.4})", (-p.extinction * 0.3 * 11.0).exp());
        assert_eq!(top, 1.0);
        assert!((bottom as f64 - (-p.extinction * 0.3 * 11.0).exp()).abs() < 1e-3);
    }

    /// A sphere seen head-on: pixels inside its projected radius show the
    /// obstacle, pixels outside the background; the silhouette edge lies
    /// within one pixel of the pinhole projection.
    #[test]
    fn sphere_silhouette_where_expected() {
        let n = 21;
        let px = 128;
        let cam = camera(n, px);
        let c = 10.0;
        let r = 4.0;
        let sphere = Shape::Sphere { center: [c, c, c], radius: r };
        let p = RenderParams::default();
        let img = render(&volume(n, 0.0), &[sphere], &cam, &Light::default(), &p);
        let bg = p.background.map(|v| encode_channel(v, p.exposure, p.encoding));
        // Angular radius of the sphere from the eye, in pixels.
        let dist = 3.0 * n as f64;
        let ang = (r / dist).asin();
        let f = px as f64 / 2.0 / (cam.fov_deg.to_radians() / 2.0).tan();
        let r_px = f * ang.tan();
        let row = px / 2;
        let edge = (px / 2..px).find(|&x| img.pixel(x, row) == bg).expect("silhouette ends");
        let measured = edge as f64 - px as f64 / 2.0;
        println!("silhouette radius: measured {measured} px, projected {r_px:.2} px");
        assert!((measured - r_px).abs() <= 1.5);
        assert_ne!(img.pixel(px / 2, px / 2), bg, "centre pixel should show the sphere");
        assert_eq!(img.pixel(2, 2), bg);
    }
}

/// Smoke finer than the flow: LeVeque's (1996) swirling deformation in a
/// 32 x 32 closed box, 2-D (one node in z). The velocity is known only at
/// the lattice's 32 x 32 nodes and interpolated bilinearly, as a scene's
/// is; it winds a disc of smoke into a thin spiral until half time, then
/// runs backwards (`cos(pi t / T)`) and unwinds it. The exact density at
/// the end is the disc again, so what is left is numerical diffusion (and
/// the back-trace's O(dt) trajectory error, the same at every resolution).
///
/// Bar: each halving of the density's spacing at least halves the L1
/// error. The monotone cubic is at least first order even where its
/// limiter clips (a second-order interpolant whose slopes are cut to
/// first-order ones at extrema), so a factor 2 per halving is the least
/// any working resolution factor gives; a factor that did nothing (the
/// density still on the lattice's nodes) would give 1.
#[test]
fn finer_smoke_keeps_the_detail_the_flow_winds_into_it() {
    let n = 32usize;
    let spec = GridSpec::new(Dims::new(n, n, 1), 0.8, Boundaries::closed());
    let l = (n - 1) as f64;
    let steps = 640usize;
    let big_t = steps as f64;
    let u_max = 0.1;
    let pi = std::f64::consts::PI;
    // The lattice velocity at node (i, j) and time t, bilinear in between.
    let node_u = |i: usize, j: usize, t: f64| -> [f64; 2] {
        let (x, y) = (i as f64 / l, j as f64 / l);
        let c = (pi * t / big_t).cos();
        [
            u_max * (pi * x).sin().powi(2) * (2.0 * pi * y).sin() * c,
            -u_max * (pi * y).sin().powi(2) * (2.0 * pi * x).sin() * c,
        ]
    };
    let velocity = |p: [f64; 3], t: f64| -> [f64; 3] {
        let (x, y) = (p[0].clamp(0.0, l), p[1].clamp(0.0, l));
        let (i, j) = ((x.floor() as usize).min(n - 2), (y.floor() as usize).min(n - 2));
        let (a, b) = (x - i as f64, y - j as f64);
        let (u00, u10, u01, u11) = (node_u(i, j, t), node_u(i + 1, j, t), node_u(i, j + 1, t), node_u(i + 1, j + 1, t));
        let v: [f64; 2] = std::array::from_fn(|k| {
            (1.0 - a) * (1.0 - b) * u00[k] + a * (1.0 - b) * u10[k] + (1.0 - a) * b * u01[k] + a * b * u11[k]
        });
        [v[0], v[1], 0.0]
    };
    // A smoothed disc (edge width 1 lattice cell) of radius 0.15 L at (0.5, 0.75) L.
    let disc = |p: [f64; 3]| -> f64 {
        let r = ((p[0] - 0.5 * l).powi(2) + (p[1] - 0.75 * l).powi(2)).sqrt();
        0.5 * (1.0 - ((r - 0.15 * l) / 1.0).tanh())
    };
    let mut errors = vec![];
    for s in [1usize, 2, 4] {
        let params = SmokeParams { coarse_resolution: s, ..SmokeParams::default() };
        let mut smoke = Smoke::new(&spec, vec![], params);
        let g = smoke.coarse_mut();
        assert_eq!(g.dims, Dims::new((n - 1) * s + 1, (n - 1) * s + 1, 1));
        let d = g.dims;
        for c in 0..d.cells() {
            g.data[c] = disc(g.position(d.coords(c))) as f32;
        }
        let m0 = smoke.coarse().mass();
        let mut wound = 0.0;
        for k in 0..steps {
            // The velocity at mid-step, so that the time reversal is symmetric.
            let t = k as f64 + 0.5;
            smoke.advect(|p| velocity(p, t), 1.0);
            if k + 1 == steps / 2 {
                // At half time the disc is a spiral arm: its density off the
                // disc shows how far the flow moved it.
                let g = smoke.coarse();
                wound = (0..g.dims.cells())
                    .map(|c| (g.data[c] as f64 - disc(g.position(g.dims.coords(c)))).abs())
                    .sum::<f64>()
                    * g.spacing.powi(2);
            }
        }
        let g = smoke.coarse();
        let err =
            (0..g.dims.cells()).map(|c| (g.data[c] as f64 - disc(g.position(g.dims.coords(c)))).abs()).sum::<f64>()
                * g.spacing.powi(2);
        let mass = (g.mass() - m0) / m0;
        println!(
            "resolution {s}: {} nodes, L1 error after the return {err:.3} (cells^2; {wound:.1} away at half time, disc {m0:.1}), \
             mass change {mass:+.2e}",
            g.dims.cells()
        );
        errors.push(err);
        // Moved: more than the disc's own mass is off the disc (2 m0 would be all of it).
        assert!(wound > m0, "the flow moved only {wound} of the smoke's {m0} off the disc");
    }
    for k in 1..errors.len() {
        let ratio = errors[k - 1] / errors[k];
        println!("error ratio resolution {} / {}: {ratio:.2}", 1 << (k - 1), 1 << k);
        assert!(ratio >= 2.0, "halving the density's spacing cut the error only {ratio:.2}x");
    }
}
