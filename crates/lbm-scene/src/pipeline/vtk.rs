//! VTK output of every grid: the snapshots a scene asks for, their ParaView
//! series, and the snapshot and report written after an instability.

use std::path::PathBuf;

use lbm_core::error::{GridId, LbmError, Result};
use lbm_core::fields::FieldBackend;
use lbm_core::grid::GridSpec;
use lbm_core::lattice::D3Q19;
use lbm_core::smoke::ScalarGrid;

use super::Pipeline;
use crate::output::{VtkArray, pvd, vti, write_atomic};

/// The VTK files written so far.
pub(super) struct VtkSeries {
    /// `(step, part, file name)`.
    pub(super) entries: Vec<(u64, usize, String)>,
}

impl<B: FieldBackend<Lattice = D3Q19, Real = f32>> Pipeline<B> {
    /// One `.vti` per grid (coarse, then each active patch at its current
    /// placement and spacing, so ParaView overlays them in domain units):
    /// density, velocity, a solid mask and the smoke density where there is
    /// smoke. Returns `(part, grid, file name)`; part 0 is the coarse grid.
    fn grid_vtis(&self, stem: &str) -> Result<Vec<(usize, GridId, String)>> {
        /// One grid's dump: id, spec, fields, solid mask, smoke density.
        type Dump = (GridId, GridSpec, lbm_core::backend::MacroFields<f32>, Vec<f32>, Option<ScalarGrid>);
        let mut grids: Vec<Dump> = Vec::new();
        let mask = |g: &lbm_core::geometry::Geometry| -> Vec<f32> {
            (0..g.kind.len()).map(|i| if g.kind_at(i).is_solid() { 1.0 } else { 0.0 }).collect()
        };
        let coarse = self.sim.coarse();
        grids.push((GridId::Coarse, self.scene.coarse.clone(), coarse.fields()?, mask(coarse.geometry()), None));
        if let Some(sm) = &self.smoke {
            grids[0].4 = Some(sm.coarse(self.sim.backend())?);
        }
        for (i, id) in self.patch_ids.iter().enumerate() {
            let (Some(spec), Some(grid), Some(geom)) =
                (self.sim.patch_spec(*id), self.sim.patch_grid(*id), self.sim.patch_geometry(*id))
            else {
                continue;
            };
            let smoke = match &self.smoke {
                Some(s) => s.fine(self.sim.backend(), self.smoke_slot(i))?.filter(|g| g.dims == spec.dims),
                None => None,
            };
            grids.push((GridId::Patch(i), spec.clone(), self.sim.backend().macroscopic(grid)?, mask(geom), smoke));
        }
        let mut out = Vec::new();
        for (part, (id, spec, f, solid, smoke)) in grids.into_iter().enumerate() {
            let mut arrays = vec![
                VtkArray::Scalar("rho", &f.rho),
                VtkArray::Vector("velocity", &f.u),
                VtkArray::Scalar("solid", &solid),
            ];
            if let Some(g) = &smoke {
                arrays.push(VtkArray::Scalar("smoke", &g.data));
            }
            let text = vti(spec.dims.arr(), spec.origin, spec.spacing, &arrays);
            let grid = match id {
                GridId::Coarse => "coarse".to_string(),
                GridId::Patch(i) => format!("patch{i}"),
            };
            let name = format!("{grid}_{stem}.vti");
            let path = self.scene.out_dir.join(&name);
            write_atomic(&path, text.as_bytes()).map_err(|e| Self::io(&path, "a VTK snapshot", e))?;
            out.push((part, id, name));
        }
        Ok(out)
    }

    pub(super) fn write_vtk(&mut self, now: u64) -> Result<()> {
        let written = self.grid_vtis(&format!("{now:06}"))?;
        let series = self.vtk.as_mut().expect("vtk stage");
        for (part, _, name) in &written {
            series.entries.push((now, *part, name.clone()));
        }
        for (_, _, name) in &written {
            self.files.push(self.scene.out_dir.join(name));
        }
        // coarse.pvd: the coarse grid's series; grids.pvd: every grid, one
        // part each, which ParaView opens as a multiblock data set.
        let coarse: Vec<(u64, usize, String)> = series.entries.iter().filter(|e| e.1 == 0).cloned().collect();
        let all = series.entries.clone();
        for (file, list) in [("coarse.pvd", coarse), ("grids.pvd", all)] {
            let p = self.scene.out_dir.join(file);
            write_atomic(&p, pvd(&list).as_bytes()).map_err(|e| Self::io(&p, "a ParaView series", e))?;
            if !self.files.contains(&p) {
                self.files.push(p);
            }
        }
        Ok(())
    }

    /// After an instability: a snapshot of every grid as it was when the
    /// check fired (`<grid>_unstable_<step>.vti`: density, velocity, solid
    /// mask) and `unstable.json` with the error and each grid's diagnostics.
    /// Written whatever the scene's outputs are; earlier outputs stay.
    pub fn write_failure_snapshot(&mut self, err: &LbmError) -> Result<Vec<PathBuf>> {
        let now = self.sim.time();
        let written = self.grid_vtis(&format!("unstable_{now:06}"))?;
        let mut grids = Vec::new();
        let coarse = self.sim.coarse();
        let mut diags = vec![(GridId::Coarse, self.scene.coarse.dims, coarse.diagnostics()?)];
        for (i, id) in self.patch_ids.iter().enumerate() {
            if let (Some(d), Some(spec)) = (self.sim.patch_diagnostics(*id)?, self.sim.patch_spec(*id)) {
                diags.push((GridId::Patch(i), spec.dims, d));
            }
        }
        for (id, dims, d) in diags {
            let at = |c: usize| dims.coords(c);
            grids.push(serde_json::json!({
                "grid": id.to_string(),
                "dims": dims.arr(),
                "mass": d.mass,
                "momentum": d.momentum,
                "max_speed": d.max_speed,
                "max_mach": d.max_mach(),
                "max_speed_cell": at(d.max_speed_cell),
                "min_population": d.min_population,
                "min_population_cell": at(d.min_population_cell),
                "first_non_finite_cell": d.first_non_finite.map(at),
                "fluid_cells": d.fluid_cells,
            }));
        }
        let error = match err {
            LbmError::Unstable { step, grid, cell, quantity, value } => serde_json::json!({
                "step": step, "grid": grid.to_string(), "cell": cell, "quantity": quantity, "value": value,
            }),
            other => serde_json::json!({ "message": other.to_string() }),
        };
        let doc = serde_json::json!({
            "message": err.to_string(),
            "error": error,
            "step": now,
            "grids": grids,
            "snapshots": written.iter().map(|w| w.2.clone()).collect::<Vec<_>>(),
        });
        let p = self.scene.out_dir.join("unstable.json");
        let text = serde_json::to_string_pretty(&doc).unwrap_or_default();
        write_atomic(&p, text.as_bytes()).map_err(|e| Self::io(&p, "the failure report", e))?;
        let mut paths: Vec<PathBuf> = written.iter().map(|w| self.scene.out_dir.join(&w.2)).collect();
        paths.push(p);
        self.files.extend(paths.iter().cloned());
        Ok(paths)
    }
}
