//! The field stages beside the lattice as backend capabilities: vorticity
//! confinement, smoke advection and volume rendering.
//!
//! [`FieldBackend`] extends [`RefineBackend`] the way `RefineBackend`
//! extends [`crate::backend::Backend`]: its state (smoke densities, a
//! resampled volume, the renderer's compiled kernels) lives where the grids
//! live, and each stage reads the grids there. The scene pipeline is
//! written once against this trait; with the wgpu backend nothing but the
//! finished image (and what a caller downloads explicitly) leaves the
//! device.
//!
//! The CPU implementation ([`CpuBackend`] with D3Q19 and f32 populations,
//! the scene pipeline's configuration) is the reference:
//! [`crate::vorticity::confinement_force`], [`crate::smoke::Smoke`] advected
//! with a [`FieldSampler`] of the grids, and [`crate::render::render`].

use crate::cpu::{CpuBackend, CpuGrid};
use crate::error::{LbmError, Result};
use crate::geometry::Shape;
use crate::grid::GridSpec;
use crate::lattice::D3Q19;
use crate::refine::{FieldSampler, RefineBackend};
use crate::render::{Camera, Image, Light, RenderParams, render};
use crate::smoke::{ScalarGrid, Smoke, SmokeParams, SmokeSource};
use crate::vorticity::{ConfinementPlan, confinement_force_into, wall_layer};
use rayon::prelude::*;

/// Vorticity confinement, smoke and rendering where the backend's grids live.
pub trait FieldBackend: RefineBackend {
    /// Smoke densities: a coarse field over the domain and one fine field
    /// per active patch slot.
    type Smoke: Send;
    /// A density volume resampled on a regular grid, ready to render.
    type Volume;
    /// What rendering keeps between frames (compiled kernels, buffers).
    type Renderer: Send;

    /// Sets `grid`'s force field to the confinement force `eps h (N x omega)`
    /// of its current velocity (the velocity with the field it holds now),
    /// in the grid's lattice units, as [`crate::vorticity::confinement_force`]:
    /// `h` is the grid's spacing in coarse units, solid cells and cells where
    /// `|grad|omega||` vanishes get none. Nor do the cells within
    /// `wall_gap` cells of this grid of a solid ([`crate::vorticity::wall_layer`];
    /// 0: only the solids themselves): the vorticity there is the walls'
    /// shear layer, not a vortex that the grid lets decay, and pushing it
    /// drives the near-wall cells unstable at low `tau` (docs/scenes.md).
    fn vorticity_confinement(&self, grid: &mut Self::Grid, eps: f64, h: f64, wall_gap: usize) -> Result<()>;

    /// Zero density on the coarse grid `coarse` with its sources (not yet applied).
    fn create_smoke(&self, coarse: &GridSpec, sources: Vec<SmokeSource>, params: SmokeParams) -> Result<Self::Smoke>;

    /// Raises the nodes inside each source to its density, on every field.
    fn smoke_apply_sources(&self, smoke: &mut Self::Smoke) -> Result<()>;

    /// Slot `i` gets the fine field of `patches[i]` (`None`: inactive); a
    /// new or moved patch is filled from the current blended density, a
    /// stopped one dropped ([`crate::smoke::Smoke::sync_patches`]).
    fn smoke_sync_patches(&self, smoke: &mut Self::Smoke, patches: &[Option<GridSpec>]) -> Result<()>;

    /// One semi-Lagrangian step of `dt` coarse steps, then the sources: the
    /// velocity at a point comes from the first of `patches` (current spec
    /// and grid, in slot order, deepest first) whose box holds it, else from
    /// `coarse`.
    fn smoke_advect(
        &self,
        smoke: &mut Self::Smoke,
        coarse: &Self::Grid,
        patches: &[(&GridSpec, &Self::Grid)],
        dt: f64,
    ) -> Result<()>;

    /// Bytes of density: the coarse field first, then each fine field.
    fn smoke_bytes(&self, smoke: &Self::Smoke) -> Vec<usize>;

    /// The coarse density (downloaded where it is on a device).
    fn smoke_coarse(&self, smoke: &Self::Smoke) -> Result<ScalarGrid>;

    /// The fine density of slot `slot`, if that patch is active.
    fn smoke_fine(&self, smoke: &Self::Smoke, slot: usize) -> Result<Option<ScalarGrid>>;

    /// Sets the coarse density (`slot` `None`) or the fine density of an
    /// active slot to `data` (`dims.idx` order), exactly: a checkpoint's
    /// restore.
    fn smoke_set(&self, smoke: &mut Self::Smoke, slot: Option<usize>, data: &[f32]) -> Result<()>;

    /// The blended density on a regular grid over the domain at `spacing`.
    fn smoke_resample(&self, smoke: &Self::Smoke, spacing: f64) -> Result<Self::Volume>;

    /// A host density as a volume of this backend.
    fn upload_volume(&self, grid: &ScalarGrid) -> Result<Self::Volume>;

    /// Bytes of a volume's density.
    fn volume_bytes(&self, volume: &Self::Volume) -> usize;

    /// The renderer (kernels compiled now on a device).
    fn create_renderer(&self) -> Result<Self::Renderer>;

    /// Renders `volume` with `obstacles` ([`crate::render::render`]): light
    /// volume, then one ray per pixel; returns the image on the host.
    fn render(
        &self,
        renderer: &mut Self::Renderer,
        volume: &Self::Volume,
        obstacles: &[Shape],
        camera: &Camera,
        light: &Light,
        params: &RenderParams,
    ) -> Result<Image>;
}

/// The rayon reference (the scene pipeline's D3Q19 / f32 configuration).
impl FieldBackend for CpuBackend<D3Q19, f32> {
    type Smoke = Smoke;
    type Volume = ScalarGrid;
    type Renderer = ();

    fn vorticity_confinement(&self, grid: &mut CpuGrid<f32>, eps: f64, h: f64, wall_gap: usize) -> Result<()> {
        let spec = grid.spec().clone();
        let periodic = std::array::from_fn(|a| spec.boundaries.periodic_axis(a));
        // The plan (solid cells, straight-line runs) and the wall layer are
        // kept while the geometry (and the gap) stay the same.
        if grid.confinement.as_ref().is_none_or(|(k, _)| *k != grid.geom_key) {
            let solid = grid.geometry().solid_mask();
            let plan = self.run(|| ConfinementPlan::new(spec.dims, solid, periodic));
            grid.confinement = Some((grid.geom_key, plan));
        }
        let key = (grid.geom_key, wall_gap);
        if wall_gap > 0 && grid.wall_layer.as_ref().is_none_or(|(k, _)| *k != key) {
            let solid = grid.confinement.as_ref().expect("built above").1.solid();
            let near = self.run(|| wall_layer(spec.dims, solid, periodic, wall_gap));
            grid.wall_layer = Some((key, near));
        }
        // The velocity of the current state, with the force field it was
        // made with, before that field is replaced in place.
        self.kept_macroscopic(grid);
        let mut f = grid.force_field.take().unwrap_or_default();
        f.resize(3 * spec.dims.cells(), 0.0);
        let m = grid.macros.get().expect("computed above");
        let plan = &grid.confinement.as_ref().expect("built above").1;
        let near = grid.wall_layer.as_ref().filter(|_| wall_gap > 0).map(|(_, near)| near);
        self.run(|| {
            confinement_force_into(plan, &m.u, eps, h, &mut f);
            if let Some(near) = near {
                let n = spec.dims.cells();
                f.par_chunks_mut(n).for_each(|plane| {
                    plane.iter_mut().zip(near).filter(|(_, w)| **w).for_each(|(v, _)| *v = 0.0);
                });
            }
        });
        grid.force_field = Some(f);
        grid.changed();
        Ok(())
    }

    fn create_smoke(&self, coarse: &GridSpec, sources: Vec<SmokeSource>, params: SmokeParams) -> Result<Smoke> {
        Ok(Smoke::new(coarse, sources, params))
    }

    fn smoke_apply_sources(&self, smoke: &mut Smoke) -> Result<()> {
        self.run(|| smoke.apply_sources());
        Ok(())
    }

    fn smoke_sync_patches(&self, smoke: &mut Smoke, patches: &[Option<GridSpec>]) -> Result<()> {
        self.run(|| smoke.sync_patches(patches));
        Ok(())
    }

    fn smoke_advect(
        &self,
        smoke: &mut Smoke,
        coarse: &CpuGrid<f32>,
        patches: &[(&GridSpec, &CpuGrid<f32>)],
        dt: f64,
    ) -> Result<()> {
        let mut grids = Vec::with_capacity(patches.len() + 1);
        for (spec, g) in patches {
            if spec.dims != g.dims() {
                return Err(LbmError::Backend(format!(
                    "smoke advect: patch spec {:?} does not match its grid {:?}",
                    spec.dims,
                    g.dims()
                )));
            }
            grids.push(((*spec).clone(), self.kept_macroscopic(g)));
        }
        grids.push((coarse.spec().clone(), self.kept_macroscopic(coarse)));
        let sampler = FieldSampler::borrowed(grids);
        let speed = sampler.speed_bound();
        self.run(|| smoke.advect_within(|p| sampler.velocity(p), dt, speed));
        Ok(())
    }

    fn smoke_bytes(&self, smoke: &Smoke) -> Vec<usize> {
        smoke.bytes()
    }

    fn smoke_coarse(&self, smoke: &Smoke) -> Result<ScalarGrid> {
        Ok(smoke.coarse().clone())
    }

    fn smoke_fine(&self, smoke: &Smoke, slot: usize) -> Result<Option<ScalarGrid>> {
        Ok(smoke.fine(slot).cloned())
    }

    fn smoke_set(&self, smoke: &mut Smoke, slot: Option<usize>, data: &[f32]) -> Result<()> {
        let g = match slot {
            None => smoke.coarse_mut(),
            Some(i) => {
                smoke.fine_mut(i).ok_or_else(|| LbmError::Backend(format!("smoke: patch slot {i} is inactive")))?
            }
        };
        if g.data.len() != data.len() {
            return Err(LbmError::LengthMismatch { what: "smoke density", expected: g.data.len(), got: data.len() });
        }
        g.data.copy_from_slice(data);
        Ok(())
    }

    fn smoke_resample(&self, smoke: &Smoke, spacing: f64) -> Result<ScalarGrid> {
        Ok(self.run(|| smoke.resample(spacing)))
    }

    fn upload_volume(&self, grid: &ScalarGrid) -> Result<ScalarGrid> {
        Ok(grid.clone())
    }

    fn volume_bytes(&self, volume: &ScalarGrid) -> usize {
        volume.bytes()
    }

    fn create_renderer(&self) -> Result<()> {
        Ok(())
    }

    fn render(
        &self,
        _: &mut (),
        volume: &ScalarGrid,
        obstacles: &[Shape],
        camera: &Camera,
        light: &Light,
        params: &RenderParams,
    ) -> Result<Image> {
        Ok(self.run(|| render(volume, obstacles, camera, light, params)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::{Backend, equilibrium_populations};
    use crate::geometry::{Geometry, Obstacle};
    use crate::grid::{Boundaries, Dims};

    /// The confinement force of a fresh grid of `geom` holding `f`.
    fn fresh_force(spec: &GridSpec, geom: &Geometry, f: &[f32], gap: usize) -> Vec<f32> {
        let cpu = CpuBackend::<D3Q19, f32>::new();
        let mut g = cpu.create_grid(spec, geom).unwrap();
        cpu.upload_populations(&mut g, f).unwrap();
        cpu.vorticity_confinement(&mut g, 0.05, 1.0, gap).unwrap();
        cpu.download_force_field(&g).unwrap().expect("a field")
    }

    /// Equilibrium populations of a swirl about the z axis through (9, 7),
    /// so that the confinement force is nonzero.
    fn swirl(dims: Dims) -> Vec<f32> {
        let n = dims.cells();
        let rho = vec![1.0f32; n];
        let u: Vec<[f32; 3]> = (0..n)
            .map(|c| {
                let p = dims.coords(c);
                let (x, y) = (p[0] as f32 - 9.0, p[1] as f32 - 7.0);
                let s = 0.02 * (-(x * x + y * y) / 20.0).exp();
                [-s * y, s * x, 0.001 * p[2] as f32]
            })
            .collect();
        equilibrium_populations::<D3Q19, f32>(&rho, &u)
    }

    /// A grid keeps its wall layer between calls; a new geometry (the
    /// sphere moved one cell) or another gap must not reuse it: the force
    /// after each change is, bit for bit, that of a fresh grid.
    #[test]
    fn the_kept_wall_layer_follows_the_geometry_and_the_gap() {
        let dims = Dims::new(18, 14, 12);
        let spec = GridSpec::new(dims, 0.6, Boundaries::periodic());
        let f = swirl(dims);
        let at = |x: f64| {
            Geometry::voxelise(&spec, &[Obstacle::fixed(Shape::Sphere { center: [x, 7.0, 6.0], radius: 2.5 })], 0.0)
        };
        let cpu = CpuBackend::<D3Q19, f32>::new();
        let (g1, g2) = (at(5.0), at(6.0));
        let mut grid = cpu.create_grid(&spec, &g1).unwrap();
        let step = |grid: &mut CpuGrid<f32>, geom: &Geometry, gap: usize, what: &str| {
            cpu.upload_populations(grid, &f).unwrap();
            cpu.set_force_field(grid, None).unwrap();
            cpu.vorticity_confinement(grid, 0.05, 1.0, gap).unwrap();
            let got = cpu.download_force_field(grid).unwrap().expect("a field");
            let want = fresh_force(&spec, geom, &f, gap);
            let zeros = got.iter().filter(|v| **v == 0.0).count();
            println!("{what}: {zeros} zero components of {}", got.len());
            assert!(
                got.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits()),
                "{what}: not the fresh grid's force"
            );
            zeros
        };
        let z1 = step(&mut grid, &g1, 2, "gap 2");
        step(&mut grid, &g1, 2, "gap 2 again");
        cpu.set_geometry(&mut grid, &g2).unwrap();
        step(&mut grid, &g2, 2, "gap 2, sphere moved");
        let z3 = step(&mut grid, &g2, 1, "gap 1");
        assert!(z3 < z1, "a narrower gap leaves fewer cells without force ({z3} vs {z1})");
        assert!(g1 != g2, "the sphere's move must change the cells");
    }

    /// Confinement writes its force over the grid's last one in place, so
    /// the velocity it reads must be taken with that last force (Guo's
    /// `u = (j - F/2) / rho`) before the field is replaced: a second call
    /// gives, bit for bit, the force of the velocity under the first call's
    /// field, which differs from the velocity without a field.
    #[test]
    fn a_second_confinement_reads_the_velocity_under_the_first_force() {
        let dims = Dims::new(18, 14, 12);
        let spec = GridSpec::new(dims, 0.6, Boundaries::periodic());
        let f = swirl(dims);
        let geom =
            Geometry::voxelise(&spec, &[Obstacle::fixed(Shape::Sphere { center: [6.0, 7.0, 6.0], radius: 2.5 })], 0.0);
        let solid = geom.solid_mask();
        let cpu = CpuBackend::<D3Q19, f32>::new();
        let mut grid = cpu.create_grid(&spec, &geom).unwrap();
        cpu.upload_populations(&mut grid, &f).unwrap();
        let force_of = |g: &CpuGrid<f32>| {
            // On a copy, so that the grid's own kept velocity stays unmade.
            let m = cpu.macroscopic(&g.clone()).unwrap();
            crate::vorticity::confinement_force(dims, &m.u, &solid, [true; 3], 0.05, 1.0)
        };
        let unforced = force_of(&grid);
        cpu.vorticity_confinement(&mut grid, 0.05, 1.0, 0).unwrap();
        let want = force_of(&grid);
        cpu.vorticity_confinement(&mut grid, 0.05, 1.0, 0).unwrap();
        let got = cpu.download_force_field(&grid).unwrap().expect("a field");
        let moved = want.iter().zip(&unforced).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
        println!("{moved} of {} force components move with the first field", want.len());
        assert!(moved > 0, "the first field does not change the velocity: nothing tested");
        assert!(
            got.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits()),
            "not the velocity under the first force"
        );
    }
}
