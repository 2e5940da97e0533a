//! `--device auto|gpu|software|cpu`: parsing the request, listing adapters and choosing a backend.

use std::fmt;
use std::str::FromStr;

use super::cpu::CpuBackend;
use super::error::{EngineError, Result};
use super::gpu::context::{adapters, instance, AdapterSummary};
use super::gpu::GpuBackend;

/// Which backend the user asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
pub enum DeviceRequest {
    /// A hardware GPU if one exists, else the CPU backend (never the software adapter).
    #[default]
    Auto,
    /// A hardware GPU; an error if there is none.
    Gpu,
    /// The software adapter (Mesa lavapipe / llvmpipe); slow, for proving the shaders.
    Software,
    /// The native CPU backend.
    Cpu,
}

impl FromStr for DeviceRequest {
    type Err = EngineError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(DeviceRequest::Auto),
            "gpu" => Ok(DeviceRequest::Gpu),
            "software" => Ok(DeviceRequest::Software),
            "cpu" => Ok(DeviceRequest::Cpu),
            _ => Err(EngineError::UnknownDevice {
                given: s.to_string(),
            }),
        }
    }
}

impl fmt::Display for DeviceRequest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DeviceRequest::Auto => "auto",
            DeviceRequest::Gpu => "gpu",
            DeviceRequest::Software => "software",
            DeviceRequest::Cpu => "cpu",
        })
    }
}

/// The backend [`select`] took.
pub enum SelectedBackend {
    Cpu(CpuBackend),
    Gpu(Box<GpuBackend>),
}

impl SelectedBackend {
    /// E.g. `cpu (2 threads)` or `wgpu NVIDIA H100 (Vulkan, DiscreteGpu)`.
    pub fn describe(&self) -> String {
        use super::Backend;
        match self {
            SelectedBackend::Cpu(b) => b.name(),
            SelectedBackend::Gpu(b) => b.name(),
        }
    }
}

/// Every adapter wgpu finds on this machine.
pub fn list() -> Vec<AdapterSummary> {
    adapters(&instance())
        .iter()
        .map(AdapterSummary::of)
        .collect()
}

fn found(all: &[wgpu::Adapter]) -> String {
    if all.is_empty() {
        "none".to_string()
    } else {
        all.iter()
            .map(|a| AdapterSummary::of(a).short())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Rank of a hardware adapter (lower is better); software adapters are not hardware.
fn hardware_rank(a: &wgpu::Adapter) -> Option<u8> {
    match a.get_info().device_type {
        wgpu::DeviceType::DiscreteGpu => Some(0),
        wgpu::DeviceType::IntegratedGpu => Some(1),
        wgpu::DeviceType::VirtualGpu => Some(2),
        wgpu::DeviceType::Other => Some(3),
        wgpu::DeviceType::Cpu => None,
    }
}

/// Chooses and opens the backend for `request`; see [`DeviceRequest`].
pub fn select(request: DeviceRequest) -> Result<SelectedBackend> {
    if request == DeviceRequest::Cpu {
        return Ok(SelectedBackend::Cpu(CpuBackend::new()));
    }
    let all = adapters(&instance());
    let hardware = all
        .iter()
        .filter_map(|a| hardware_rank(a).map(|r| (r, a)))
        .min_by_key(|(r, _)| *r)
        .map(|(_, a)| a);
    match request {
        DeviceRequest::Auto => match hardware {
            Some(a) => Ok(SelectedBackend::Gpu(Box::new(GpuBackend::new(a)?))),
            None => Ok(SelectedBackend::Cpu(CpuBackend::new())),
        },
        DeviceRequest::Gpu => match hardware {
            Some(a) => Ok(SelectedBackend::Gpu(Box::new(GpuBackend::new(a)?))),
            None => Err(EngineError::NoAdapter {
                requested: "hardware GPU",
                found: found(&all),
            }),
        },
        DeviceRequest::Software => {
            match all
                .iter()
                .find(|a| a.get_info().device_type == wgpu::DeviceType::Cpu)
            {
                Some(a) => Ok(SelectedBackend::Gpu(Box::new(GpuBackend::new(a)?))),
                None => Err(EngineError::NoAdapter {
                    requested: "software (lavapipe/llvmpipe)",
                    found: found(&all),
                }),
            }
        }
        DeviceRequest::Cpu => unreachable!("handled above"),
    }
}

/// The software adapter's backend, for tests: `None` when this machine has none.
pub fn software() -> Option<GpuBackend> {
    match select(DeviceRequest::Software) {
        Ok(SelectedBackend::Gpu(b)) => Some(*b),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_value_and_rejects_others() {
        for (s, want) in [
            ("auto", DeviceRequest::Auto),
            ("GPU", DeviceRequest::Gpu),
            ("software", DeviceRequest::Software),
            ("cpu", DeviceRequest::Cpu),
        ] {
            assert_eq!(s.parse::<DeviceRequest>().unwrap(), want);
            assert_eq!(want.to_string(), s.to_ascii_lowercase());
        }
        let err = "cuda".parse::<DeviceRequest>().unwrap_err().to_string();
        assert!(
            err.contains("cuda") && err.contains("auto, gpu, software, cpu"),
            "{err}"
        );
    }
}
