//! What the device benchmark measures of the adapter itself: its identity
//! and the bandwidth of a plain copy kernel (`shaders/copy.wgsl`), the
//! roofline the lattice kernels are held against.

use std::time::{Duration, Instant};

use lbm_core::backend::Backend;
use lbm_core::error::{LbmError, Result};

use crate::backend::GpuBackend;
use crate::context::{Access, kind};
use crate::shader;

/// The adapter as wgpu reports it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AdapterReport {
    /// Adapter name, e.g. `"NVIDIA H100 80GB HBM3"`.
    pub name: String,
    /// Driver name.
    pub driver: String,
    /// Driver version and details.
    pub driver_info: String,
    /// Graphics API, e.g. `"Vulkan"`.
    pub api: String,
    /// Discrete, integrated, virtual or CPU.
    pub device_type: String,
    /// Largest storage binding, bytes.
    pub max_binding_bytes: u64,
    /// Whether the adapter has timestamp queries.
    pub timestamps: bool,
}

/// One bandwidth measurement of the copy kernel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CopyBandwidth {
    /// Bytes copied per pass (each read once and written once).
    pub bytes: u64,
    /// Passes timed.
    pub passes: u32,
    /// Read + write bytes per second from the wall clock over all passes
    /// (submission and the final wait included).
    pub wall_bytes_per_s: f64,
    /// Read + write bytes per second of the last pass from timestamp
    /// queries (kernel only), if the adapter has them.
    pub kernel_bytes_per_s: Option<f64>,
}

impl CopyBandwidth {
    /// The better of the two estimates, the bandwidth the kernels are held against.
    pub fn best(&self) -> f64 {
        self.kernel_bytes_per_s.map_or(self.wall_bytes_per_s, |k| k.max(self.wall_bytes_per_s))
    }
}

impl GpuBackend {
    /// The adapter's identity and the limits the benchmark reports.
    pub fn adapter_report(&self) -> AdapterReport {
        let i = &self.ctx.info;
        AdapterReport {
            name: i.name.clone(),
            driver: i.driver.clone(),
            driver_info: i.driver_info.clone(),
            api: format!("{:?}", i.backend),
            device_type: format!("{:?}", i.device_type),
            max_binding_bytes: self.ctx.max_binding_bytes(),
            timestamps: self.has_timestamps(),
        }
    }

    /// Copies a buffer of about `bytes` bytes (rounded down to 16, capped at
    /// the largest storage binding) into another `passes` times after one
    /// untimed pass, and returns the read + write bandwidth.
    pub fn copy_bandwidth(&self, bytes: u64, passes: u32) -> Result<CopyBandwidth> {
        let ctx = &self.ctx;
        let bytes = bytes.min(ctx.max_binding_bytes()).min(ctx.limits.max_buffer_size) / 16 * 16;
        let count = bytes / 16;
        if count == 0 || count > u32::MAX as u64 || passes == 0 {
            return Err(lbm_core::error::invalid("copy bandwidth", bytes, "needs at least 16 bytes and one pass"));
        }
        let layout = ctx.layout("copy", 0, &[Access::Read, Access::ReadWrite, Access::Uniform]);
        let pipeline = ctx
            .pipeline("copy", &shader::source(&shader::COPY, 19), "copy", &[None, Some(&layout)])
            .map_err(|e| LbmError::Backend(format!("{} (copy): {e}", shader::COPY.path)))?;
        let (src, dst, params) = ctx.checked("copy bandwidth buffers", || {
            let src = ctx.storage("copy source", bytes);
            let dst = ctx.storage("copy destination", bytes);
            let params = ctx.uniform("copy params", 16);
            ctx.write(kind::PROBE, &params, 0, bytemuck::cast_slice(&[count as u32, 0, 0, 0]));
            Ok((src, dst, params))
        })?;
        let bg = ctx.bind_group("copy", &layout, 0, &[&src, &dst, &params]);
        let launch = ctx.fold(count.div_ceil(256) as u32)?;
        ctx.dispatch("copy", &pipeline, &[None, Some(&bg)], launch);
        self.sync()?;
        let t0 = Instant::now();
        for _ in 0..passes {
            ctx.dispatch("copy", &pipeline, &[None, Some(&bg)], launch);
        }
        self.sync()?;
        let wall = t0.elapsed().max(Duration::from_nanos(1));
        let moved = 2.0 * bytes as f64;
        let kernel = ctx.last_pass_time()?.filter(|d| !d.is_zero()).map(|d| moved / d.as_secs_f64());
        Ok(CopyBandwidth {
            bytes,
            passes,
            wall_bytes_per_s: moved * passes as f64 / wall.as_secs_f64(),
            kernel_bytes_per_s: kernel,
        })
    }

    /// Evaluates the WGSL references `feq`, `feq_shifted` and `guo_source`
    /// (`shaders/shared/common.wgsl`) on the device for each case
    /// `[rho, u_x, u_y, u_z, F_x, F_y, F_z]`: per case, `Q` values of `feq`,
    /// then `Q` of `feq_shifted(rho - 1)`, then `Q` of `guo_source`.
    pub fn equilibrium_probe(&self, cases: &[[f32; 7]]) -> Result<Vec<f32>> {
        let ctx = &self.ctx;
        let q = 19u64;
        if cases.is_empty() || cases.len() > u32::MAX as usize {
            return Err(lbm_core::error::invalid("equilibrium probe cases", cases.len(), "needs 1 to 2^32 - 1 cases"));
        }
        let layout = ctx.layout("equilibrium probe", 0, &[Access::Read, Access::ReadWrite, Access::Uniform]);
        let pipeline = ctx
            .pipeline(
                "equilibrium probe",
                &shader::source(&shader::EQUILIBRIUM_PROBE, 19),
                "equilibrium_probe",
                &[None, Some(&layout)],
            )
            .map_err(|e| LbmError::Backend(format!("{} (equilibrium_probe): {e}", shader::EQUILIBRIUM_PROBE.path)))?;
        let n = cases.len() as u64;
        let out_bytes = 3 * q * n * 4;
        let (input, output, params) = ctx.checked("equilibrium probe buffers", || {
            let input = ctx.storage("probe input", 7 * 4 * n);
            let output = ctx.storage("probe output", out_bytes);
            let params = ctx.uniform("probe params", 16);
            ctx.write(kind::PROBE, &input, 0, bytemuck::cast_slice(cases));
            ctx.write(kind::PROBE, &params, 0, bytemuck::cast_slice(&[n as u32, 0, 0, 0]));
            Ok((input, output, params))
        })?;
        let bg = ctx.bind_group("equilibrium probe", &layout, 0, &[&input, &output, &params]);
        ctx.dispatch("equilibrium probe", &pipeline, &[None, Some(&bg)], ctx.fold(n.div_ceil(64) as u32)?);
        let bytes = ctx.read(kind::PROBE, &output, 0, out_bytes)?;
        Ok(bytemuck::cast_slice(&bytes).to_vec())
    }
}
