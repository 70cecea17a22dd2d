//! Checkpoint and restart of a whole run: the driver's state, the smoke
//! fields and the pipeline's own bookkeeping in one file.

use lbm_core::error::{LbmError, Result};
use lbm_core::fields::FieldBackend;
use lbm_core::grid::GridSpec;
use lbm_core::lattice::D3Q19;

use super::Pipeline;

impl<B: FieldBackend<Lattice = D3Q19, Real = f32>> Pipeline<B> {
    /// The whole run state as a checkpoint file's bytes: the driver
    /// ([`Refined::save`](lbm_core::refine::Refined::save)), the smoke fields, and the pipeline's own (CSV
    /// rows so far, files written, frame and row bookkeeping, the run's
    /// mass and Mach records), tagged with the scene's hash.
    pub fn checkpoint(&self) -> Result<Vec<u8>> {
        use lbm_core::checkpoint::{Checkpoint, Writer};
        let b = self.sim.backend();
        let mut extra = Vec::new();
        let mut w = Writer::default();
        w.u64(self.cell_updates as u64);
        w.u64((self.cell_updates >> 64) as u64);
        w.f64(self.mass0);
        w.f64(self.max_mach);
        let opt = |w: &mut Writer, v: Option<u64>| {
            w.u8(v.is_some() as u8);
            w.u64(v.unwrap_or(0));
        };
        opt(&mut w, self.last_frame);
        for r in self.last_rows {
            opt(&mut w, r);
        }
        w.u64(self.render_bytes as u64);
        w.u64(self.checks);
        w.u64(self.times.frames);
        w.u64(self.files.len() as u64);
        for f in &self.files {
            w.str(&f.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default());
        }
        let vtk = self.vtk.as_ref().map_or(&[][..], |v| &v.entries[..]);
        w.u64(vtk.len() as u64);
        for (step, part, name) in vtk {
            w.u64(*step);
            w.u64(*part as u64);
            w.str(name);
        }
        for t in [&self.forces, &self.probes] {
            w.str(t.as_ref().map_or("", |t| t.text()));
        }
        extra.push(("pipeline".to_string(), w.bytes));
        if self.scene.animation.is_some() {
            // Its own section, present only when the scene has an animation.
            // (Checkpoints written before the animation and sRGB keys existed
            // are refused anyway: the scene hash covers every resolved key.)
            let mut w = Writer::default();
            opt(&mut w, self.last_anim);
            w.u64(self.times.animation_frames);
            let gif = self.gif.as_ref().map_or(&[][..], |g| g.bytes());
            w.pod(gif);
            w.u64(self.gif.as_ref().map_or(0, |g| g.frames()));
            extra.push(("animation".to_string(), w.bytes));
        }
        if let Some(sm) = &self.smoke {
            let mut w = Writer::default();
            w.pod(&sm.coarse(b)?.data);
            w.u64(self.smoke_order.len() as u64);
            for slot in 0..self.smoke_order.len() {
                match sm.fine(b, slot)? {
                    None => w.u8(0),
                    Some(g) => {
                        w.u8(1);
                        w.pod(&g.data);
                    }
                }
            }
            extra.push(("smoke".to_string(), w.bytes));
        }
        let c = Checkpoint { scene_hash: self.scene.hash(), state: self.sim.save()?, extra };
        Ok(lbm_core::checkpoint::encode(&c))
    }

    /// Continues from a checkpoint written by [`Pipeline::checkpoint`] for
    /// this scene (a pipeline just built, at step 0): refuses one from
    /// another scene, version or precision, or a damaged file.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<()> {
        use lbm_core::checkpoint::Reader;
        let c = lbm_core::checkpoint::decode::<f32>(bytes)?;
        let bad = |reason: String| LbmError::InvalidParameter { field: "checkpoint", value: "file".into(), reason };
        if c.scene_hash != self.scene.hash() {
            return Err(bad(format!(
                "written for another scene (hash {}, this scene's is {}): the scene file or its overrides changed",
                c.scene_hash,
                self.scene.hash()
            )));
        }
        self.sim.restore(&c.state)?;
        let section = |name: &str| c.extra.iter().find(|(n, _)| n == name).map(|(_, d)| d.as_slice());
        let p = section("pipeline").ok_or_else(|| bad("no pipeline section".into()))?;
        let mut r = Reader::new(p);
        self.cell_updates = r.u64()? as u128 | ((r.u64()? as u128) << 64);
        self.mass0 = r.f64()?;
        self.max_mach = r.f64()?;
        let opt = |r: &mut Reader<'_>| -> Result<Option<u64>> {
            let some = r.u8()? != 0;
            let v = r.u64()?;
            Ok(some.then_some(v))
        };
        self.last_frame = opt(&mut r)?;
        for k in 0..3 {
            self.last_rows[k] = opt(&mut r)?;
        }
        self.render_bytes = r.u64()? as u128;
        self.checks = r.u64()?;
        self.times.frames = r.u64()?;
        let nf = r.u64()? as usize;
        self.files = (0..nf).map(|_| r.str().map(|n| self.scene.out_dir.join(n))).collect::<Result<_>>()?;
        let nv = r.u64()? as usize;
        let mut entries = Vec::with_capacity(nv.min(1 << 20));
        for _ in 0..nv {
            entries.push((r.u64()?, r.u64()? as usize, r.str()?));
        }
        if let Some(v) = self.vtk.as_mut() {
            v.entries = entries;
        }
        for t in [&mut self.forces, &mut self.probes] {
            let text = r.str()?;
            if let Some(t) = t.as_mut() {
                t.set_text(text);
            }
        }
        if self.scene.animation.is_some() {
            let d = section("animation").ok_or_else(|| bad("no animation section".into()))?;
            let mut r = Reader::new(d);
            self.last_anim = opt(&mut r)?;
            self.times.animation_frames = r.u64()?;
            let bytes = r.pod::<u8>()?;
            let frames = r.u64()?;
            if let Some(g) = self.gif.as_mut() {
                g.resume(bytes, frames)
                    .map_err(|e| LbmError::Output { path: g.path().display().to_string(), reason: e.to_string() })?;
            }
        }
        if let Some(sm) = self.smoke.as_mut() {
            let d = section("smoke").ok_or_else(|| bad("no smoke section".into()))?;
            let mut r = Reader::new(d);
            let b = self.sim.backend();
            let specs: Vec<Option<GridSpec>> =
                self.smoke_order.iter().map(|&i| self.sim.patch_spec(self.patch_ids[i]).cloned()).collect();
            sm.sync(b, &specs)?;
            sm.set(b, None, &r.pod::<f32>()?)?;
            let slots = r.u64()? as usize;
            if slots != self.smoke_order.len() {
                return Err(bad(format!("{slots} smoke slots, the scene has {}", self.smoke_order.len())));
            }
            for slot in 0..slots {
                if r.u8()? != 0 {
                    sm.set(b, Some(slot), &r.pod::<f32>()?)?;
                }
            }
        }
        Ok(())
    }
}
