//! The one module that talks to wgpu directly: adapter and device set-up,
//! buffers, bind groups, pipelines, dispatches, readback, error scopes,
//! timestamp queries and the transfer counters. Every other module goes
//! through [`Context`].
//!
//! # Recording
//!
//! Dispatches and buffer copies are *recorded* into one open command
//! encoder (the batch) and reach the device together, in one
//! `queue.submit`, when [`Context::flush`] runs: from
//! [`lbm_core::backend::Backend::submit`] (the scene pipeline calls it once
//! per coarse step), before every readback, in [`Context::wait`], and when
//! the batch holds [`MAX_PASSES`] passes.
//!
//! Writes keep their place among the recorded commands. `queue.write_buffer`
//! lands before the *next* submission, ahead of everything recorded in it,
//! so two writes of one uniform inside a batch would both land before the
//! first dispatch and every dispatch would see the last value. While a batch
//! is open, [`Context::write`] therefore stages the bytes in a host arena
//! and records a copy from the arena buffer to the target at that point of
//! the command stream; the arena is uploaded once, just before the batch is
//! submitted. With no batch open (nothing recorded yet) a write goes
//! straight to the queue, which orders it before everything recorded later;
//! a write too large for the arena ends the batch first.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lbm_core::backend::{DeviceCounters, Transfer};
use lbm_core::error::{LbmError, Result};

/// Most passes in one submission: the batch is submitted when it has this
/// many (each pass has its own pair of timestamp queries).
pub(crate) const MAX_PASSES: u32 = 512;
/// Bytes of the write arena of one batch; a write that does not fit ends the
/// batch and goes straight to the queue.
const ARENA_BYTES: u64 = 1 << 20;
/// Writes larger than this go straight to the queue (after ending the
/// batch) rather than through the arena.
const ARENA_MAX_WRITE: usize = 64 << 10;

/// What a transfer carries, for [`DeviceCounters`].
pub(crate) mod kind {
    /// Uniform parameters of a dispatch.
    pub const PARAMS: &str = "parameters";
    /// Populations (uploads, downloads).
    pub const POPULATIONS: &str = "populations";
    /// Cell flags and wall tables.
    pub const GEOMETRY: &str = "geometry";
    /// A force field set from the host.
    pub const FORCE_FIELD: &str = "force field";
    /// Interpolation stencils and face node cells.
    pub const STENCILS: &str = "stencils";
    /// Face buffer values.
    pub const FACE: &str = "face buffer";
    /// Cell lists (refill) and boxes (force exclusion).
    pub const LISTS: &str = "cell lists";
    /// Smoke densities, sources and field tables.
    pub const SMOKE: &str = "smoke";
    /// A density volume for the renderer.
    pub const VOLUME: &str = "volume";
    /// Obstacle shapes for the renderer.
    pub const SHAPES: &str = "shapes";
    /// Density and velocity planes.
    pub const MACRO: &str = "macroscopic";
    /// Instability-check reductions.
    pub const DIAGNOSTICS: &str = "diagnostics";
    /// Momentum-exchange partials.
    pub const FORCES: &str = "obstacle forces";
    /// A rendered image.
    pub const IMAGE: &str = "image";
    /// Timestamp queries.
    pub const TIMESTAMPS: &str = "timestamps";
    /// The bandwidth probe's buffers.
    pub const PROBE: &str = "bandwidth probe";
}

/// How to pick the device.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct GpuOptions {
    /// Use the first adapter whose name contains this (case-insensitive).
    /// Default: `None`, which reads `WGPU_ADAPTER_NAME` and otherwise takes
    /// wgpu's default adapter for `WGPU_BACKEND` / `WGPU_POWER_PREF`.
    pub adapter_name: Option<String>,
    /// Most population planes (one plane = one direction for all cells) per
    /// storage binding. Default `None`: as many as the adapter's
    /// `max_storage_buffer_binding_size` allows. Tests set a small value to
    /// run the split-binding path on small grids.
    pub planes_per_binding: Option<u32>,
}

/// Errors no scope caught (e.g. from a dropped resource), kept until the
/// next checked call reports them.
type Uncaptured = Arc<Mutex<Option<String>>>;

/// Begin/end timestamps of every pass of a batch (pair `k` for pass `k`),
/// and the last pass's pair copied out at submission.
struct Timer {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    read: wgpu::Buffer,
    period_ns: f32,
    recorded: bool,
}

/// The open batch: the encoder commands are recorded into, the staged
/// writes, and how many passes it holds.
#[derive(Default)]
struct Batch {
    encoder: Option<wgpu::CommandEncoder>,
    staged: Vec<u8>,
    passes: u32,
}

/// Submissions and transfers so far.
#[derive(Default)]
struct Counts {
    submissions: u64,
    up: BTreeMap<&'static str, Transfer>,
    down: BTreeMap<&'static str, Transfer>,
}

fn count(map: &mut BTreeMap<&'static str, Transfer>, kind: &'static str, bytes: u64) {
    let t = map.entry(kind).or_default();
    t.count += 1;
    t.bytes += bytes;
}

/// A wgpu device with its queue, the limits it was opened with and the
/// optional pass timer.
pub(crate) struct Context {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    pub(crate) info: wgpu::AdapterInfo,
    pub(crate) limits: wgpu::Limits,
    timer: Option<Mutex<Timer>>,
    uncaptured: Uncaptured,
    batch: Mutex<Batch>,
    /// Source of the staged writes (COPY_SRC | COPY_DST, [`ARENA_BYTES`]).
    arena: wgpu::Buffer,
    counts: Mutex<Counts>,
    /// The submission before the last one (what [`Context::submit`] waits for).
    in_flight: Mutex<Option<wgpu::SubmissionIndex>>,
    /// [`TRACE_ENV`] was set: every pass is submitted, waited for and timed.
    trace: bool,
}

/// Set to `1` to profile on any adapter, timestamps or not: each compute
/// pass is submitted on its own with everything recorded before it, waited
/// for, and its wall time printed to stderr (`lbm-gpu trace: pass LABEL MS`),
/// as is each pipeline's creation. The first pass of a pipeline includes any
/// compilation the driver defers to first use (lavapipe compiles with LLVM
/// there). It serialises the batch, so totals are not a run's speed.
pub const TRACE_ENV: &str = "LBM_GPU_TRACE";

fn backend_err(what: &str, e: impl std::fmt::Display) -> LbmError {
    LbmError::Backend(format!("{what}: {e}"))
}

/// Buffer access of one binding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Access {
    /// A uniform buffer.
    Uniform,
    /// A read-only storage buffer.
    Read,
    /// A read-write storage buffer.
    ReadWrite,
}

impl Context {
    /// Opens the adapter chosen by `opts` (or the environment) with its own
    /// limits, and TIMESTAMP_QUERY when it has it.
    pub(crate) fn new(opts: &GpuOptions) -> Result<Self> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let wanted =
            opts.adapter_name.clone().or_else(|| std::env::var("WGPU_ADAPTER_NAME").ok()).filter(|s| !s.is_empty());
        let adapter = match wanted {
            Some(name) => {
                let lower = name.to_lowercase();
                let all = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
                let names: Vec<String> = all.iter().map(|a| a.get_info().name).collect();
                all.into_iter().find(|a| a.get_info().name.to_lowercase().contains(&lower)).ok_or_else(|| {
                    LbmError::Backend(format!("no GPU adapter named like {name:?} (found: {names:?})"))
                })?
            }
            None => pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::from_env().unwrap_or_default(),
                ..Default::default()
            }))
            .map_err(|e| backend_err("no GPU adapter", e))?,
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        let features = adapter.features() & wgpu::Features::TIMESTAMP_QUERY;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("lbm-gpu"),
            required_features: features,
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| backend_err(&format!("request_device on {}", info.name), e))?;
        let uncaptured: Uncaptured = Arc::default();
        let sink = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut s = sink.lock().unwrap_or_else(|p| p.into_inner());
            s.get_or_insert_with(|| e.to_string());
        }));
        let timer = features.contains(wgpu::Features::TIMESTAMP_QUERY).then(|| {
            let usage = wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC;
            Mutex::new(Timer {
                set: device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("pass timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count: 2 * MAX_PASSES,
                }),
                resolve: buffer(&device, "timestamps", 16 * MAX_PASSES as u64, usage),
                read: buffer(
                    &device,
                    "timestamps readback",
                    16,
                    wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                ),
                period_ns: queue.get_timestamp_period(),
                recorded: false,
            })
        });
        let arena =
            buffer(&device, "write arena", ARENA_BYTES, wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST);
        Ok(Self {
            device,
            queue,
            info,
            limits,
            timer,
            uncaptured,
            batch: Mutex::default(),
            arena,
            counts: Mutex::default(),
            in_flight: Mutex::default(),
            trace: std::env::var(TRACE_ENV).is_ok_and(|v| v == "1"),
        })
    }

    /// Largest storage binding, in bytes.
    pub(crate) fn max_binding_bytes(&self) -> u64 {
        self.limits.max_storage_buffer_binding_size.min(self.limits.max_buffer_size)
    }

    /// Runs `f` inside validation, out-of-memory and internal error scopes
    /// and turns what they caught (or an earlier uncaptured error) into
    /// [`LbmError::Backend`].
    pub(crate) fn checked<T>(&self, what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let scopes = [
            self.device.push_error_scope(wgpu::ErrorFilter::Validation),
            self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory),
            self.device.push_error_scope(wgpu::ErrorFilter::Internal),
        ];
        let out = f();
        let mut first = None;
        for s in scopes.into_iter().rev() {
            if let Some(e) = pollster::block_on(s.pop()) {
                first.get_or_insert(e.to_string());
            }
        }
        if first.is_none() {
            first = self.uncaptured.lock().unwrap_or_else(|p| p.into_inner()).take();
        }
        match first {
            Some(e) => Err(LbmError::Backend(format!("{what}: {e}"))),
            None => out,
        }
    }

    /// A buffer of `bytes` bytes (rounded up to 4) for `usage`.
    pub(crate) fn buffer(&self, label: &str, bytes: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
        buffer(&self.device, label, bytes, usage)
    }

    /// A storage buffer that can also be written and copied from.
    pub(crate) fn storage(&self, label: &str, bytes: u64) -> wgpu::Buffer {
        self.buffer(
            label,
            bytes,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
        )
    }

    /// A uniform buffer.
    pub(crate) fn uniform(&self, label: &str, bytes: u64) -> wgpu::Buffer {
        self.buffer(label, bytes, wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST)
    }

    /// Writes `data` at `offset` of `buf`, in order with the recorded
    /// commands (see the module docs), counted under `kind`. `offset` and
    /// the length are multiples of 4, as every caller's data is.
    pub(crate) fn write(&self, kind: &'static str, buf: &wgpu::Buffer, offset: u64, data: &[u8]) {
        if data.is_empty() {
            return;
        }
        count(&mut self.lock_counts().up, kind, data.len() as u64);
        let mut guard = self.lock_batch();
        let b = &mut *guard;
        if let Some(enc) = b.encoder.as_mut() {
            let at = b.staged.len().next_multiple_of(4);
            if data.len() <= ARENA_MAX_WRITE && (at + data.len()) as u64 <= ARENA_BYTES {
                enc.copy_buffer_to_buffer(&self.arena, at as u64, buf, offset, data.len() as u64);
                b.staged.resize(at, 0);
                b.staged.extend_from_slice(data);
                return;
            }
            // Too large for the arena: what was recorded goes first.
            self.submit_batch(b);
        }
        self.queue.write_buffer(buf, offset, data);
    }

    fn lock_batch(&self) -> std::sync::MutexGuard<'_, Batch> {
        self.batch.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn lock_counts(&self) -> std::sync::MutexGuard<'_, Counts> {
        self.counts.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The open encoder of `b`, opened now if there is none.
    fn encoder<'a>(&self, b: &'a mut Batch) -> &'a mut wgpu::CommandEncoder {
        b.encoder.get_or_insert_with(|| {
            self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("batch") })
        })
    }

    /// Submits the open batch, if any: the staged writes, then its commands,
    /// then (with timestamps) the copy of the last pass's pair.
    fn submit_batch(&self, b: &mut Batch) {
        let Some(mut enc) = b.encoder.take() else {
            return;
        };
        if let Some(t) = self.timer.as_ref()
            && b.passes > 0
        {
            let mut t = t.lock().unwrap_or_else(|p| p.into_inner());
            enc.resolve_query_set(&t.set, 0..2 * b.passes, &t.resolve, 0);
            enc.copy_buffer_to_buffer(&t.resolve, 16 * (b.passes as u64 - 1), &t.read, 0, 16);
            t.recorded = true;
        }
        if !b.staged.is_empty() {
            self.queue.write_buffer(&self.arena, 0, &b.staged);
            b.staged.clear();
        }
        b.passes = 0;
        let index = self.queue.submit([enc.finish()]);
        self.lock_counts().submissions += 1;
        let mut f = self.in_flight.lock().unwrap_or_else(|p| p.into_inner());
        *f = Some(index);
    }

    /// Submits what was recorded (nothing if nothing was) and reports an
    /// error the device raised since the last check.
    pub(crate) fn flush(&self) -> Result<()> {
        {
            let mut b = self.lock_batch();
            self.submit_batch(&mut b);
        }
        self.take_uncaptured()
    }

    /// [`Context::flush`], then waits until the device has finished the
    /// submission *before* this one: the host records the next step while
    /// the device runs this one, and at most two steps are in flight.
    pub(crate) fn submit(&self) -> Result<()> {
        let before = self.in_flight.lock().unwrap_or_else(|p| p.into_inner()).clone();
        self.flush()?;
        if let Some(index) = before {
            self.device
                .poll(wgpu::PollType::Wait { submission_index: Some(index), timeout: None })
                .map_err(|e| backend_err("waiting for the previous step", e))?;
        }
        self.take_uncaptured()
    }

    /// The first error no scope caught, as [`LbmError::Backend`].
    fn take_uncaptured(&self) -> Result<()> {
        match self.uncaptured.lock().unwrap_or_else(|p| p.into_inner()).take() {
            Some(e) => Err(LbmError::Backend(format!("device error: {e}"))),
            None => Ok(()),
        }
    }

    /// Submissions and transfers since the device was opened.
    pub(crate) fn counters(&self) -> DeviceCounters {
        let c = self.lock_counts();
        let own = |m: &BTreeMap<&'static str, Transfer>| m.iter().map(|(k, v)| (k.to_string(), *v)).collect();
        DeviceCounters { submissions: c.submissions, uploads: own(&c.up), downloads: own(&c.down) }
    }

    /// A bind group layout with one compute-visible buffer per entry,
    /// bindings `first..first + entries.len()`.
    pub(crate) fn layout(&self, label: &str, first: u32, entries: &[Access]) -> wgpu::BindGroupLayout {
        let at: Vec<(u32, Access)> = entries.iter().enumerate().map(|(i, &a)| (first + i as u32, a)).collect();
        self.layout_at(label, &at)
    }

    /// A bind group layout with one compute-visible buffer per `(binding, access)`.
    pub(crate) fn layout_at(&self, label: &str, entries: &[(u32, Access)]) -> wgpu::BindGroupLayout {
        let e: Vec<wgpu::BindGroupLayoutEntry> = entries
            .iter()
            .map(|&(binding, a)| wgpu::BindGroupLayoutEntry {
                binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: match a {
                        Access::Uniform => wgpu::BufferBindingType::Uniform,
                        Access::Read => wgpu::BufferBindingType::Storage { read_only: true },
                        Access::ReadWrite => wgpu::BufferBindingType::Storage { read_only: false },
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        self.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(label), entries: &e })
    }

    /// A bind group binding whole buffers at `first..`.
    pub(crate) fn bind_group(
        &self,
        label: &str,
        layout: &wgpu::BindGroupLayout,
        first: u32,
        buffers: &[&wgpu::Buffer],
    ) -> wgpu::BindGroup {
        let at: Vec<(u32, &wgpu::Buffer)> = buffers.iter().enumerate().map(|(i, &b)| (first + i as u32, b)).collect();
        self.bind_group_at(label, layout, &at)
    }

    /// A bind group binding whole buffers at the given bindings.
    pub(crate) fn bind_group_at(
        &self,
        label: &str,
        layout: &wgpu::BindGroupLayout,
        buffers: &[(u32, &wgpu::Buffer)],
    ) -> wgpu::BindGroup {
        let e: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .map(|&(binding, b)| wgpu::BindGroupEntry { binding, resource: b.as_entire_binding() })
            .collect();
        self.device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(label), layout, entries: &e })
    }

    /// A bind group binding `(buffer, offset, size)` ranges at `first..`
    /// (offsets must be multiples of the adapter's offset alignment).
    pub(crate) fn bind_group_ranges(
        &self,
        label: &str,
        layout: &wgpu::BindGroupLayout,
        first: u32,
        ranges: &[(&wgpu::Buffer, u64, u64)],
    ) -> wgpu::BindGroup {
        let e: Vec<wgpu::BindGroupEntry> = ranges
            .iter()
            .enumerate()
            .map(|(i, &(b, offset, size))| wgpu::BindGroupEntry {
                binding: first + i as u32,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: b,
                    offset,
                    size: wgpu::BufferSize::new(size),
                }),
            })
            .collect();
        self.device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(label), layout, entries: &e })
    }

    /// Alignment of uniform binding offsets, in bytes.
    pub(crate) fn uniform_alignment(&self) -> u64 {
        self.limits.min_uniform_buffer_offset_alignment.max(16) as u64
    }

    /// Compiles `source` and builds the compute pipeline of `entry`;
    /// `layouts[i]` is bind group `i` (`None` leaves it unused).
    pub(crate) fn pipeline(
        &self,
        label: &str,
        source: &str,
        entry: &str,
        layouts: &[Option<&wgpu::BindGroupLayout>],
    ) -> Result<wgpu::ComputePipeline> {
        self.checked(&format!("compiling {label}"), || {
            let module = self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(Cow::Borrowed(source)),
            });
            let layout = self.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(label),
                bind_group_layouts: layouts,
                immediate_size: 0,
            });
            Ok(self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(label),
                layout: Some(&layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            }))
        })
    }

    /// Workgroup counts `[x, y]` covering `n` workgroups of a 1-D launch,
    /// folded into y when x would pass the per-dimension limit.
    pub(crate) fn fold(&self, n: u32) -> Result<[u32; 2]> {
        let max = self.limits.max_compute_workgroups_per_dimension.max(1);
        let n = n.max(1);
        let x = n.min(max);
        let y = n.div_ceil(x);
        if y > max {
            return Err(LbmError::Backend(format!("limit exceeded: {n} workgroups need more than {max} x {max}")));
        }
        Ok([x, y])
    }

    /// Records one compute pass (timed when the adapter can) and submits it.
    pub(crate) fn dispatch(
        &self,
        label: &str,
        pipeline: &wgpu::ComputePipeline,
        groups: &[Option<&wgpu::BindGroup>],
        workgroups: [u32; 2],
    ) {
        self.dispatch_pass(label, &[Dispatch { pipeline, groups: groups.to_vec(), workgroups }]);
    }

    /// Records several dispatches in one compute pass (timed as one when the
    /// adapter can) into the open batch. Each dispatch sees what the ones
    /// before it wrote (WebGPU orders dispatches of a pass as separate usage
    /// scopes).
    pub(crate) fn dispatch_pass(&self, label: &str, steps: &[Dispatch<'_>]) {
        let mut b = self.lock_batch();
        if b.passes >= MAX_PASSES {
            self.submit_batch(&mut b);
        }
        let k = b.passes;
        let timer = self.timer.as_ref().map(|t| t.lock().unwrap_or_else(|p| p.into_inner()));
        let enc = self.encoder(&mut b);
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(label),
                timestamp_writes: timer.as_ref().map(|t| wgpu::ComputePassTimestampWrites {
                    query_set: &t.set,
                    beginning_of_pass_write_index: Some(2 * k),
                    end_of_pass_write_index: Some(2 * k + 1),
                }),
            });
            for s in steps {
                pass.set_pipeline(s.pipeline);
                for (i, g) in s.groups.iter().enumerate() {
                    if let Some(g) = g {
                        pass.set_bind_group(i as u32, *g, &[]);
                    }
                }
                pass.dispatch_workgroups(s.workgroups[0], s.workgroups[1], 1);
            }
        }
        drop(timer);
        b.passes += 1;
        drop(b);
        if self.trace {
            // Profiling only: everything recorded so far, this pass last, run
            // to completion. Errors stay for the next checked call.
            let t0 = Instant::now();
            let _ = self.flush().and_then(|_| self.drain());
            eprintln!("lbm-gpu trace: pass {label} {:.3} ms", t0.elapsed().as_secs_f64() * 1e3);
        }
    }

    /// With [`TRACE_ENV`] set, prints how long `what` took to stderr.
    pub(crate) fn trace_since(&self, what: &str, t0: Instant) {
        if self.trace {
            eprintln!("lbm-gpu trace: {what} {:.3} ms", t0.elapsed().as_secs_f64() * 1e3);
        }
    }

    /// Records copies of `(src, src_offset, dst, dst_offset, bytes)` ranges
    /// into the open batch.
    pub(crate) fn copy_ranges(&self, ranges: &[(&wgpu::Buffer, u64, &wgpu::Buffer, u64, u64)]) {
        if ranges.iter().all(|r| r.4 == 0) {
            return;
        }
        let mut b = self.lock_batch();
        let enc = self.encoder(&mut b);
        for &(src, so, dst, d_o, bytes) in ranges {
            if bytes > 0 {
                enc.copy_buffer_to_buffer(src, so, dst, d_o, bytes);
            }
        }
    }

    /// Records a copy of the first `bytes` bytes of `src` to the start of `dst`.
    pub(crate) fn copy(&self, src: &wgpu::Buffer, dst: &wgpu::Buffer, bytes: u64) {
        self.copy_ranges(&[(src, 0, dst, 0, bytes)]);
    }

    /// Submits the open batch and waits for all submitted work.
    pub(crate) fn wait(&self) -> Result<()> {
        self.flush()?;
        self.drain()
    }

    /// Waits for everything submitted so far (submits nothing).
    fn drain(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| backend_err("waiting for the queue", e))
    }

    /// Copies `bytes` bytes of `src` from `offset` into host memory (the
    /// copy ends the open batch, which is submitted with it), counted
    /// under `kind`.
    pub(crate) fn read(&self, kind: &'static str, src: &wgpu::Buffer, offset: u64, bytes: u64) -> Result<Vec<u8>> {
        let staging = self.buffer("readback", bytes, wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST);
        self.copy_ranges(&[(src, offset, &staging, 0, bytes)]);
        count(&mut self.lock_counts().down, kind, bytes);
        self.flush()?;
        map_read(self, &staging, bytes)
    }

    /// Duration of the last recorded pass, if the adapter has timestamps
    /// and a pass ran.
    pub(crate) fn last_pass_time(&self) -> Result<Option<Duration>> {
        let Some(t) = &self.timer else {
            return Ok(None);
        };
        // Passes still in the batch: their pair is copied out at submission.
        self.flush()?;
        let t = t.lock().unwrap_or_else(|p| p.into_inner());
        if !t.recorded {
            return Ok(None);
        }
        count(&mut self.lock_counts().down, kind::TIMESTAMPS, 16);
        let raw = map_read(self, &t.read, 16)?;
        let ticks: [u64; 2] = bytemuck::pod_read_unaligned(&raw);
        let ns = ticks[1].saturating_sub(ticks[0]) as f64 * t.period_ns as f64;
        Ok(Some(Duration::from_nanos(ns as u64)))
    }
}

/// One dispatch of [`Context::dispatch_pass`].
pub(crate) struct Dispatch<'a> {
    /// The pipeline.
    pub pipeline: &'a wgpu::ComputePipeline,
    /// Bind group `i` (`None`: unused).
    pub groups: Vec<Option<&'a wgpu::BindGroup>>,
    /// Workgroup counts in x and y.
    pub workgroups: [u32; 2],
}

fn buffer(device: &wgpu::Device, label: &str, bytes: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(4).next_multiple_of(4),
        usage,
        mapped_at_creation: false,
    })
}

/// Maps `buf` (MAP_READ), copies its first `bytes` bytes out and unmaps it.
fn map_read(ctx: &Context, buf: &wgpu::Buffer, bytes: u64) -> Result<Vec<u8>> {
    let slice = buf.slice(..bytes);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    ctx.drain()?;
    rx.recv()
        .map_err(|e| backend_err("readback callback", e))?
        .map_err(|e| backend_err("mapping a readback buffer", e))?;
    let out = {
        let view = slice.get_mapped_range().map_err(|e| backend_err("mapped range", e))?;
        view.to_vec()
    };
    buf.unmap();
    Ok(out)
}
