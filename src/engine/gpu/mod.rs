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

use crate::engine::error::{EngineError, Result};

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
    /// Submits, readbacks and writes so far ([`crate::engine::Backend::transfers`]).
    pub(crate) transfers: std::cell::Cell<crate::engine::Transfers>,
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
            transfers: Default::default(),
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
        self.count(|t| {
            t.writes += 1;
            t.bytes_written += bytes.len() as u64;
        });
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

    /// Updates the transfer counters.
    pub(crate) fn count(&self, f: impl FnOnce(&mut crate::engine::Transfers)) {
        let mut t = self.transfers.get();
        f(&mut t);
        self.transfers.set(t);
    }

    /// Submits the recorded work without waiting; returns its index.
    fn submit(&self) -> Result<Option<wgpu::SubmissionIndex>> {
        let taken = self.rec.borrow_mut().take();
        let index = taken.map(|(cmd, uniforms)| {
            self.count(|t| {
                t.submits += 1;
                t.bytes_written += uniforms.len() as u64;
            });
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
        self.count(|t| {
            t.readbacks += 1;
            t.bytes_read += bytes;
        });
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
