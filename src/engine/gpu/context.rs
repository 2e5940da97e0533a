//! wgpu instance, adapter enumeration and device creation (limits, error capture).

use std::sync::{Arc, Mutex};

use crate::engine::error::{EngineError, Result};

/// A summary of one adapter: what `contrairl-gpu devices` prints.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: String,
    /// `DiscreteGpu`, `IntegratedGpu`, `VirtualGpu`, `Cpu` (software) or `Other`.
    pub device_type: String,
    pub driver: String,
    pub is_software: bool,
    pub max_storage_buffer_binding_size: u64,
    pub max_buffer_size: u64,
    pub max_storage_buffers_per_shader_stage: u32,
    pub max_compute_workgroup_storage_size: u32,
    pub max_compute_invocations_per_workgroup: u32,
    pub max_compute_workgroups_per_dimension: u32,
}

impl AdapterSummary {
    pub fn of(adapter: &wgpu::Adapter) -> Self {
        let info = adapter.get_info();
        let l = adapter.limits();
        AdapterSummary {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            driver: format!("{} {}", info.driver, info.driver_info)
                .trim()
                .to_string(),
            is_software: info.device_type == wgpu::DeviceType::Cpu,
            max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
            max_buffer_size: l.max_buffer_size,
            max_storage_buffers_per_shader_stage: l.max_storage_buffers_per_shader_stage,
            max_compute_workgroup_storage_size: l.max_compute_workgroup_storage_size,
            max_compute_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
            max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
        }
    }

    /// `name (backend, type)`.
    pub fn short(&self) -> String {
        format!("{} ({}, {})", self.name, self.backend, self.device_type)
    }
}

/// A headless instance over every compiled-in backend (`WGPU_BACKEND` etc. are honoured).
pub fn instance() -> wgpu::Instance {
    wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env())
}

/// All adapters the instance finds.
pub fn adapters(instance: &wgpu::Instance) -> Vec<wgpu::Adapter> {
    pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
}

/// What this engine needs from a device: at least 9 storage buffers per stage for the
/// pairwise kernel, everything else at the WebGPU defaults or the adapter's maximum.
pub fn required_limits(adapter: &wgpu::Adapter) -> Result<wgpu::Limits> {
    let have = adapter.limits();
    let need_storage = 8;
    if have.max_storage_buffers_per_shader_stage < need_storage {
        return Err(EngineError::DeviceCreation {
            adapter: adapter.get_info().name,
            message: format!(
                "{} storage buffers per shader stage, the engine needs {need_storage}",
                have.max_storage_buffers_per_shader_stage
            ),
        });
    }
    Ok(have)
}

/// Errors wgpu reports asynchronously (validation, out of memory), collected for `flush`.
pub type ErrorSink = Arc<Mutex<Vec<String>>>;

/// Opens a device on `adapter` and routes uncaptured errors into the returned sink.
pub fn open(adapter: &wgpu::Adapter) -> Result<(wgpu::Device, wgpu::Queue, ErrorSink)> {
    let limits = required_limits(adapter)?;
    let desc = wgpu::DeviceDescriptor {
        label: Some("contrairl-gpu engine"),
        required_features: wgpu::Features::empty(),
        required_limits: limits,
        ..Default::default()
    };
    let (device, queue) = pollster::block_on(adapter.request_device(&desc)).map_err(|e| {
        EngineError::DeviceCreation {
            adapter: adapter.get_info().name,
            message: e.to_string(),
        }
    })?;
    let sink: ErrorSink = Arc::new(Mutex::new(Vec::new()));
    let s = sink.clone();
    device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
        s.lock().expect("error sink").push(e.to_string());
    }));
    Ok((device, queue, sink))
}
