//! The wgpu backend: device-resident buffers, WGSL kernels from `shaders/`, one command
//! buffer per step (dispatches are recorded and submitted on `sync`/`read`), and a finite
//! timeout on every wait.

pub mod context;
pub mod kernels;
mod ops;
mod recorder;
mod uniforms;

use std::cell::RefCell;
use std::sync::mpsc;
use std::time::Duration;

use wgpu::util::DeviceExt;

pub use context::AdapterSummary;
use context::ErrorSink;
use kernels::Kernel;
use recorder::{PipelineCache, Recorder};
use uniforms::Uniform;

use crate::engine::error::{check_len, EngineError, Result};
use crate::engine::shapes::{
    Act, AdamStep, CrossSpec, GatherDims, LinearDims, PairwiseSpec, ParamAt, PolicyDims, PolicyDraw,
};

/// Default limit on any wait for the device.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(120);

/// An f32 buffer on the device.
#[derive(Debug)]
pub struct GpuBuf {
    pub(crate) buffer: wgpu::Buffer,
    len: usize,
}

/// A u32 buffer on the device.
#[derive(Debug)]
pub struct GpuIdx {
    pub(crate) buffer: wgpu::Buffer,
    len: usize,
}

/// The wgpu backend on one adapter.
pub struct GpuBackend {
    device: wgpu::Device,
    queue: wgpu::Queue,
    summary: AdapterSummary,
    errors: ErrorSink,
    timeout: Duration,
    max_groups: u32,
    cache: RefCell<PipelineCache>,
    rec: RefCell<Recorder>,
    /// Scratch buffers for partial results, by slot (grown on demand, reused).
    scratch: RefCell<[Option<GpuBuf>; 2]>,
    /// Staging buffer for readbacks (grown on demand, reused).
    staging: RefCell<Option<(wgpu::Buffer, u64)>>,
    dummy_ro: wgpu::Buffer,
    dummy_rw: wgpu::Buffer,
}

const USAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

impl GpuBackend {
    /// Opens a device on `adapter`.
    pub fn new(adapter: &wgpu::Adapter) -> Result<Self> {
        let summary = AdapterSummary::of(adapter);
        let (device, queue, errors) = context::open(adapter)?;
        let dummy = |label| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: 16,
                usage: USAGE,
                mapped_at_creation: false,
            })
        };
        let (dummy_ro, dummy_rw) = (dummy("unused (read)"), dummy("unused (write)"));
        let rec = RefCell::new(Recorder::new(&device));
        Ok(GpuBackend {
            max_groups: device.limits().max_compute_workgroups_per_dimension,
            device,
            queue,
            summary,
            errors,
            timeout: DEFAULT_TIMEOUT,
            cache: RefCell::new(PipelineCache::default()),
            rec,
            scratch: RefCell::new([None, None]),
            staging: RefCell::new(None),
            dummy_ro,
            dummy_rw,
        })
    }

    /// Changes the limit on waits for the device.
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    pub fn adapter(&self) -> &AdapterSummary {
        &self.summary
    }

    fn device_error(&self, message: String) -> EngineError {
        EngineError::Device {
            adapter: self.summary.name.clone(),
            message,
        }
    }

    fn check_errors(&self) -> Result<()> {
        let mut errs = self.errors.lock().expect("error sink");
        if errs.is_empty() {
            Ok(())
        } else {
            let msg = errs.join("; ");
            errs.clear();
            Err(self.device_error(msg))
        }
    }

    fn buffer(&self, bytes: &[u8]) -> wgpu::Buffer {
        if bytes.is_empty() {
            return self.device.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size: 16,
                usage: USAGE,
                mapped_at_creation: false,
            });
        }
        self.device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: None,
                contents: bytes,
                usage: USAGE,
            })
    }

    /// Workgroup grid for `threads` threads in groups of `wg`, folding into y past the limit.
    pub(crate) fn grid(&self, threads: usize, wg: usize) -> [u32; 3] {
        let groups = threads.div_ceil(wg).max(1) as u64;
        let max = self.max_groups as u64;
        if groups <= max {
            [groups as u32, 1, 1]
        } else {
            [max as u32, groups.div_ceil(max) as u32, 1]
        }
    }

    /// Records one dispatch (submitting first if the uniform arena is full).
    pub(crate) fn dispatch<P: Uniform>(
        &self,
        kernel: Kernel,
        params: &P,
        bufs: &[&wgpu::Buffer],
        groups: [u32; 3],
    ) -> Result<()> {
        debug_assert_eq!(P::SHADER, kernel.shader(), "{kernel:?} uniform");
        if self.rec.borrow().full() {
            self.submit()?;
        }
        let compiled = self.cache.borrow_mut().get(&self.device, kernel);
        self.rec.borrow_mut().dispatch(
            &self.device,
            &compiled,
            kernel,
            bytemuck::bytes_of(params),
            bufs,
            groups,
        );
        Ok(())
    }

    /// Scratch buffer `slot` (0: partial losses, 1: partial gradients) of at least `len` f32.
    /// Work recorded earlier keeps a replaced buffer alive, so growing is always safe.
    pub(crate) fn scratch(&self, slot: usize, len: usize) -> wgpu::Buffer {
        let mut all = self.scratch.borrow_mut();
        let s = &mut all[slot];
        if s.as_ref().is_none_or(|b| b.len < len) {
            let len = len.next_power_of_two().max(256);
            *s = Some(GpuBuf {
                buffer: self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("partials"),
                    size: 4 * len as u64,
                    usage: USAGE,
                    mapped_at_creation: false,
                }),
                len,
            });
        }
        s.as_ref().expect("just set").buffer.clone()
    }

    pub(crate) fn dummies(&self) -> (&wgpu::Buffer, &wgpu::Buffer) {
        (&self.dummy_ro, &self.dummy_rw)
    }

    pub(crate) fn with_encoder(&self, f: impl FnOnce(&mut wgpu::CommandEncoder)) {
        let mut rec = self.rec.borrow_mut();
        f(rec.encoder(&self.device));
    }

    /// Submits the recorded work without waiting; returns its index.
    fn submit(&self) -> Result<Option<wgpu::SubmissionIndex>> {
        let taken = self.rec.borrow_mut().take();
        let index = taken.map(|(cmd, uniforms)| {
            if !uniforms.is_empty() {
                let arena = self.rec.borrow().arena.clone();
                self.queue.write_buffer(&arena, 0, &uniforms);
            }
            self.queue.submit([cmd])
        });
        self.check_errors()?;
        Ok(index)
    }

    /// Waits for a submission, at most `self.timeout`.
    fn wait(&self, index: Option<wgpu::SubmissionIndex>) -> Result<()> {
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: index,
                timeout: Some(self.timeout),
            })
            .map_err(|e| match e {
                wgpu::PollError::Timeout => EngineError::Timeout {
                    adapter: self.summary.name.clone(),
                    seconds: self.timeout.as_secs_f64(),
                },
                other => self.device_error(other.to_string()),
            })?;
        self.check_errors()
    }

    fn read_bytes(&self, buffer: &wgpu::Buffer, bytes: u64) -> Result<Vec<u8>> {
        let staging = {
            let mut s = self.staging.borrow_mut();
            if s.as_ref().is_none_or(|(_, cap)| *cap < bytes) {
                let cap = bytes.next_power_of_two().max(256);
                *s = Some((
                    self.device.create_buffer(&wgpu::BufferDescriptor {
                        label: Some("staging"),
                        size: cap,
                        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                        mapped_at_creation: false,
                    }),
                    cap,
                ));
            }
            s.as_ref().expect("just set").0.clone()
        };
        self.with_encoder(|enc| enc.copy_buffer_to_buffer(buffer, 0, &staging, 0, bytes));
        let index = self.submit()?;
        let (tx, rx) = mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, 0..bytes, move |r| {
            let _ = tx.send(r);
        });
        self.wait(index)?;
        match rx.recv_timeout(self.timeout) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(self.device_error(format!("mapping failed: {e}"))),
            Err(_) => {
                return Err(EngineError::Timeout {
                    adapter: self.summary.name.clone(),
                    seconds: self.timeout.as_secs_f64(),
                })
            }
        }
        let out = staging
            .get_mapped_range(0..bytes)
            .map_err(|e| self.device_error(format!("mapped range: {e}")))?
            .to_vec();
        staging.unmap();
        Ok(out)
    }
}

impl crate::engine::Backend for GpuBackend {
    type Buf = GpuBuf;
    type Idx = GpuIdx;

    fn name(&self) -> String {
        format!("wgpu {}", self.summary.short())
    }
    fn upload(&self, data: &[f32]) -> Result<GpuBuf> {
        Ok(GpuBuf {
            buffer: self.buffer(bytemuck::cast_slice(data)),
            len: data.len(),
        })
    }
    fn upload_u32(&self, data: &[u32]) -> Result<GpuIdx> {
        Ok(GpuIdx {
            buffer: self.buffer(bytemuck::cast_slice(data)),
            len: data.len(),
        })
    }
    fn zeros(&self, len: usize) -> Result<GpuBuf> {
        Ok(GpuBuf {
            buffer: self.device.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size: 4 * len.max(4) as u64,
                usage: USAGE,
                mapped_at_creation: false,
            }),
            len,
        })
    }
    fn write(&self, buf: &mut GpuBuf, data: &[f32]) -> Result<()> {
        check_len("write", "data", data.len(), buf.len, || {
            "buffer length".into()
        })?;
        // Work recorded so far must see the old contents: submit it before the write.
        self.submit()?;
        self.queue
            .write_buffer(&buf.buffer, 0, bytemuck::cast_slice(data));
        Ok(())
    }
    fn read(&self, buf: &GpuBuf) -> Result<Vec<f32>> {
        if buf.len == 0 {
            return Ok(Vec::new());
        }
        let bytes = self.read_bytes(&buf.buffer, 4 * buf.len as u64)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }
    fn len(&self, buf: &GpuBuf) -> usize {
        buf.len
    }
    fn idx_len(&self, idx: &GpuIdx) -> usize {
        idx.len
    }
    fn sync(&self) -> Result<()> {
        let index = self.submit()?;
        self.wait(index)
    }
    fn copy(
        &self,
        src: &GpuBuf,
        src_at: usize,
        dst: &mut GpuBuf,
        dst_at: usize,
        len: usize,
    ) -> Result<()> {
        crate::engine::error::check_min_len("copy", "src", src.len, src_at + len, || {
            format!("{len} from {src_at}")
        })?;
        crate::engine::error::check_min_len("copy", "dst", dst.len, dst_at + len, || {
            format!("{len} at {dst_at}")
        })?;
        if len > 0 {
            self.with_encoder(|e| {
                e.copy_buffer_to_buffer(
                    &src.buffer,
                    4 * src_at as u64,
                    &dst.buffer,
                    4 * dst_at as u64,
                    4 * len as u64,
                )
            });
        }
        Ok(())
    }
    fn fill_zero(&self, buf: &mut GpuBuf) -> Result<()> {
        self.with_encoder(|e| e.clear_buffer(&buf.buffer, 0, None));
        Ok(())
    }

    fn linear_forward(
        &self,
        d: LinearDims,
        act: Act,
        x: &GpuBuf,
        params: &GpuBuf,
        at: ParamAt,
        y: &mut GpuBuf,
    ) -> Result<()> {
        ops::linear_forward(self, d, act, x, params, at, y)
    }
    fn linear_backward(
        &self,
        d: LinearDims,
        act: Act,
        x: &GpuBuf,
        params: &GpuBuf,
        at: ParamAt,
        y: &GpuBuf,
        dy: &mut GpuBuf,
        grads: Option<&mut GpuBuf>,
        dx: Option<&mut GpuBuf>,
    ) -> Result<()> {
        ops::linear_backward(self, d, act, x, params, at, y, dy, grads, dx)
    }
    fn gather_linear_forward(
        &self,
        d: GatherDims,
        act: Act,
        x: &GpuBuf,
        groups: &GpuIdx,
        table: &GpuBuf,
        y: &mut GpuBuf,
    ) -> Result<()> {
        ops::gather_linear_forward(self, d, act, x, groups, table, y)
    }
    fn gather_linear_backward(
        &self,
        d: GatherDims,
        act: Act,
        x: &GpuBuf,
        groups: &GpuIdx,
        table: &GpuBuf,
        y: &GpuBuf,
        dy: &mut GpuBuf,
        dtable: &mut GpuBuf,
        dx: Option<&mut GpuBuf>,
    ) -> Result<()> {
        ops::gather_linear_backward(self, d, act, x, groups, table, y, dy, dtable, dx)
    }
    fn l2_normalize(
        &self,
        rows: usize,
        dim: usize,
        z: &GpuBuf,
        u: &mut GpuBuf,
        norms: &mut GpuBuf,
    ) -> Result<()> {
        ops::l2_normalize(self, rows, dim, z, u, norms)
    }
    fn l2_normalize_backward(
        &self,
        rows: usize,
        dim: usize,
        u: &GpuBuf,
        norms: &GpuBuf,
        du: &GpuBuf,
        dz: &mut GpuBuf,
    ) -> Result<()> {
        ops::l2_normalize_backward(self, rows, dim, u, norms, du, dz)
    }
    fn rowwise_dot(
        &self,
        rows: usize,
        dim: usize,
        a: &GpuBuf,
        b: &GpuBuf,
        out: &mut GpuBuf,
    ) -> Result<()> {
        ops::rowwise_dot(self, rows, dim, a, b, out)
    }
    fn rowwise_dot_backward(
        &self,
        rows: usize,
        dim: usize,
        a: &GpuBuf,
        b: &GpuBuf,
        dout: &GpuBuf,
        da: &mut GpuBuf,
        db: &mut GpuBuf,
    ) -> Result<()> {
        ops::rowwise_dot_backward(self, rows, dim, a, b, dout, da, db)
    }
    fn pairwise_margin(
        &self,
        spec: &PairwiseSpec,
        u: &GpuBuf,
        factor: &GpuIdx,
        phase: &GpuBuf,
        du: &mut GpuBuf,
        loss: &mut GpuBuf,
        loss_at: usize,
    ) -> Result<()> {
        ops::pairwise_margin(self, spec, u, factor, phase, du, loss, loss_at)
    }
    fn cross_margin(
        &self,
        spec: &CrossSpec,
        ua: &GpuBuf,
        ub: &GpuBuf,
        dua: &mut GpuBuf,
        dub: &mut GpuBuf,
        loss: &mut GpuBuf,
        loss_at: usize,
    ) -> Result<()> {
        ops::cross_margin(self, spec, ua, ub, dua, dub, loss, loss_at)
    }
    fn concat_cols(
        &self,
        rows: usize,
        da: usize,
        db: usize,
        a: &GpuBuf,
        b: &GpuBuf,
        out: &mut GpuBuf,
    ) -> Result<()> {
        ops::concat_cols(self, rows, da, db, a, b, out)
    }
    fn split_cols(
        &self,
        rows: usize,
        da: usize,
        db: usize,
        dout: &GpuBuf,
        grad_a: &mut GpuBuf,
        grad_b: &mut GpuBuf,
    ) -> Result<()> {
        ops::split_cols(self, rows, da, db, dout, grad_a, grad_b)
    }
    fn mse(
        &self,
        models: usize,
        n: usize,
        pred: &GpuBuf,
        target: &GpuBuf,
        dpred: &mut GpuBuf,
        loss: &mut GpuBuf,
        loss_at: usize,
    ) -> Result<()> {
        ops::mse(self, models, n, pred, target, dpred, loss, loss_at)
    }
    fn bce_logits(
        &self,
        models: usize,
        n: usize,
        logits: &GpuBuf,
        labels: &GpuBuf,
        dlogits: &mut GpuBuf,
        loss: &mut GpuBuf,
        loss_at: usize,
    ) -> Result<()> {
        ops::bce_logits(self, models, n, logits, labels, dlogits, loss, loss_at)
    }
    fn mean(
        &self,
        models: usize,
        n: usize,
        x: &GpuBuf,
        out: &mut GpuBuf,
        out_at: usize,
    ) -> Result<()> {
        ops::mean(self, models, n, x, out, out_at)
    }
    fn adam(
        &self,
        step: &AdamStep,
        params: &mut GpuBuf,
        grads: &GpuBuf,
        m: &mut GpuBuf,
        v: &mut GpuBuf,
    ) -> Result<()> {
        ops::adam(self, step, params, grads, m, v)
    }
    fn polyak(&self, tau: f32, source: &GpuBuf, target: &mut GpuBuf) -> Result<()> {
        ops::polyak(self, tau, source, target)
    }
    fn axpy(&self, n: usize, alpha: f32, x: &GpuBuf, y: &mut GpuBuf) -> Result<()> {
        ops::axpy(self, n, alpha, x, y)
    }
    fn policy_sample(
        &self,
        d: PolicyDims,
        draw: PolicyDraw,
        head: &GpuBuf,
        actions: &mut GpuBuf,
        noise: &mut GpuBuf,
        log_prob: &mut GpuBuf,
    ) -> Result<()> {
        ops::policy_sample(self, d, draw, head, actions, noise, log_prob)
    }
    fn policy_backward(
        &self,
        d: PolicyDims,
        head: &GpuBuf,
        actions: &GpuBuf,
        noise: &GpuBuf,
        dactions: &GpuBuf,
        dlog_prob: &GpuBuf,
        dhead: &mut GpuBuf,
    ) -> Result<()> {
        ops::policy_backward(self, d, head, actions, noise, dactions, dlog_prob, dhead)
    }
}
