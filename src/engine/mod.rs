//! The compute engine: one [`Backend`] trait with a native CPU backend ([`CpuBackend`]) and a
//! wgpu backend ([`GpuBackend`]) whose WGSL kernels run the contrastive losses, the
//! context-modulated encoders and the SAC networks, all batched over a leading model dim M.
//!
//! Layout conventions: every tensor is a flat row-major f32 buffer; shapes are documented per
//! kernel, e.g. `x: (M, B, in)`. Parameters of one network live in one flat buffer (so one
//! Adam dispatch updates them all); a layer finds its weights and bias by [`ParamAt`].

pub mod backend;
pub mod bench;
pub mod checks;
pub mod cpu;
pub mod devices;
pub mod error;
pub mod gpu;
pub mod nn;
pub mod rng;
pub mod shapes;

pub use backend::Backend;
pub use cpu::CpuBackend;
pub use devices::{select, DeviceRequest, SelectedBackend};
pub use error::{EngineError, Result};
pub use gpu::{GpuBackend, GpuBuf, GpuIdx};
pub use shapes::{
    Act, AdamStep, CrossSpec, GatherDims, LinearDims, PairwiseSpec, ParamAt, PolicyDims, PolicyDraw,
};
pub mod testing;
