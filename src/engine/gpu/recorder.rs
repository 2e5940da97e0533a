//! Recording of dispatches into one command encoder, with a uniform arena for the per-dispatch
//! shape metadata and a pipeline cache keyed by kernel. Nothing is submitted until `submit`.

use std::collections::HashMap;
use std::num::NonZeroU64;
use std::rc::Rc;

use super::kernels::{Kernel, Shader};

/// Bytes reserved per dispatch in the uniform arena (≥ every params struct, aligned to the
/// 256-byte `min_uniform_buffer_offset_alignment` of every adapter).
pub const SLOT: u64 = 256;
/// Dispatches recorded before an intermediate submit is forced.
pub const SLOTS: u64 = 1024;

/// A compiled kernel: its pipeline and bind group layout.
pub struct Compiled {
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
}

/// Pipeline cache: shader modules per file, pipelines per entry point, built on first use.
#[derive(Default)]
pub struct PipelineCache {
    modules: HashMap<
        Shader,
        Rc<(
            wgpu::ShaderModule,
            wgpu::BindGroupLayout,
            wgpu::PipelineLayout,
        )>,
    >,
    pipelines: HashMap<Kernel, Rc<Compiled>>,
}

impl PipelineCache {
    pub fn get(&mut self, device: &wgpu::Device, kernel: Kernel) -> Rc<Compiled> {
        if let Some(c) = self.pipelines.get(&kernel) {
            return c.clone();
        }
        let shader = kernel.shader();
        let module = self
            .modules
            .entry(shader)
            .or_insert_with(|| Rc::new(build_module(device, shader)))
            .clone();
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(kernel.entry()),
            layout: Some(&module.2),
            module: &module.0,
            entry_point: Some(kernel.entry()),
            compilation_options: Default::default(),
            cache: None,
        });
        let compiled = Rc::new(Compiled {
            pipeline,
            layout: module.1.clone(),
        });
        self.pipelines.insert(kernel, compiled.clone());
        compiled
    }
}

fn build_module(
    device: &wgpu::Device,
    shader: Shader,
) -> (
    wgpu::ShaderModule,
    wgpu::BindGroupLayout,
    wgpu::PipelineLayout,
) {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(shader.file()),
        source: wgpu::ShaderSource::Wgsl(shader.source()),
    });
    let mut entries = vec![wgpu::BindGroupLayoutEntry {
        binding: 0,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }];
    for (i, &read_only) in shader.storage().iter().enumerate() {
        entries.push(wgpu::BindGroupLayoutEntry {
            binding: i as u32 + 1,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        });
    }
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(shader.file()),
        entries: &entries,
    });
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(shader.file()),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    (module, layout, pipeline_layout)
}

/// The open command encoder and the uniform bytes of the dispatches recorded into it.
pub struct Recorder {
    pub encoder: Option<wgpu::CommandEncoder>,
    pub uniforms: Vec<u8>,
    pub slots: u64,
    pub arena: wgpu::Buffer,
}

impl Recorder {
    pub fn new(device: &wgpu::Device) -> Self {
        let arena = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("uniform arena"),
            size: SLOT * SLOTS,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Recorder {
            encoder: None,
            uniforms: Vec::with_capacity((SLOT * 16) as usize),
            slots: 0,
            arena,
        }
    }

    pub fn encoder(&mut self, device: &wgpu::Device) -> &mut wgpu::CommandEncoder {
        self.encoder.get_or_insert_with(|| {
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("engine step"),
            })
        })
    }

    pub fn full(&self) -> bool {
        self.slots >= SLOTS
    }

    /// Records one dispatch: the uniform's bytes `params` into the next slot, `bufs` at
    /// bindings `1..`.
    pub fn dispatch(
        &mut self,
        device: &wgpu::Device,
        compiled: &Compiled,
        kernel: Kernel,
        params: &[u8],
        bufs: &[&wgpu::Buffer],
        groups: [u32; 3],
    ) {
        debug_assert_eq!(
            bufs.len(),
            kernel.shader().storage().len(),
            "{kernel:?} bindings"
        );
        debug_assert!(params.len() <= SLOT as usize);
        let offset = self.slots * SLOT;
        self.uniforms.resize(offset as usize, 0);
        self.uniforms.extend_from_slice(params);
        self.uniforms.resize((offset + SLOT) as usize, 0);
        self.slots += 1;
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &self.arena,
                offset,
                size: NonZeroU64::new(SLOT),
            }),
        }];
        for (i, b) in bufs.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry {
                binding: i as u32 + 1,
                resource: b.as_entire_binding(),
            });
        }
        let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(kernel.entry()),
            layout: &compiled.layout,
            entries: &entries,
        });
        let enc = self.encoder(device);
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(kernel.entry()),
            timestamp_writes: None,
        });
        pass.set_pipeline(&compiled.pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
    }

    /// Takes the recorded work: `(command buffer, uniform bytes)`, or `None` if empty.
    pub fn take(&mut self) -> Option<(wgpu::CommandBuffer, Vec<u8>)> {
        let enc = self.encoder.take()?;
        let bytes = std::mem::take(&mut self.uniforms);
        self.slots = 0;
        Some((enc.finish(), bytes))
    }
}
