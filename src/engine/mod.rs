//! The compute engine: one [`Backend`] trait with a native CPU backend ([`CpuBackend`]) and a
//! wgpu backend ([`GpuBackend`]) whose WGSL kernels run the contrastive losses, the
//! context-modulated encoders and the SAC networks, all batched over a leading model dim M.
//!
//! Layout conventions: every tensor is a flat row-major f32 buffer; shapes are documented per
//! kernel, e.g. `x: (M, B, in)`. Parameters of one network live in one flat buffer (so one
//! Adam dispatch updates them all); a layer finds its weights and bias by [`ParamAt`].
//!
//! Code written against `B: Backend` runs unchanged on both backends. On the GPU kernels are
//! recorded and run when a `read`, a `write` or `sync` submits them; every such host round
//! trip is counted ([`Backend::transfers`]) — a SAC update is one submit and no readback.
//!
//! ```
//! use contrairl_gpu::engine::nn::{Adam, AdamConfig, Mlp, MlpSpec};
//! use contrairl_gpu::engine::{Act, Backend, CpuBackend};
//!
//! # fn main() -> contrairl_gpu::engine::Result<()> {
//! let b = CpuBackend::new(); // or a GpuBackend from engine::select(..)
//! // 2 independent critics (M = 2), 5 → 16 → 1, batch 8
//! let spec = MlpSpec { models: 2, sizes: vec![5, 16, 1], hidden: Act::Relu, output: Act::Identity };
//! let mut net = Mlp::new(&b, spec.clone(), 8, 0)?;
//! let mut opt = Adam::new(&b, AdamConfig::default(), spec.param_count())?;
//! let x = b.upload(&vec![0.5; 2 * 8 * 5])?; // (M, B, in)
//! let target = b.upload(&vec![1.0; 2 * 8])?; // (M, B, 1)
//! let (mut dq, mut loss) = (b.zeros(2 * 8)?, b.zeros(2)?);
//! net.forward(&b, &x)?;
//! b.mse(2, 8, net.output(), &target, &mut dq, &mut loss, 0)?; // one mean per model
//! net.backward(&b, &x, &dq, None)?;
//! opt.step(&b, &mut net.params, &net.grads)?; // one AdamW dispatch for all models
//! let losses = b.read(&loss)?; // the only readback
//! assert_eq!(losses.len(), 2);
//! # Ok(())
//! # }
//! ```

pub mod backend;
pub mod bench;
pub mod checks;
pub mod clock;
pub mod cpu;
pub mod devices;
pub mod error;
pub mod gpu;
pub mod nn;
pub mod peak;
pub mod rng;
pub mod shapes;
pub mod tanh;
pub mod testing;
pub mod transfers;
pub mod vmath;

pub use backend::Backend;
pub use cpu::{CpuBackend, GemmLib};
pub use devices::{select, DeviceRequest, SelectedBackend};
pub use error::{EngineError, Result};
pub use gpu::{GpuBackend, GpuBuf, GpuIdx};
pub use shapes::{
    Act, AdamStep, CrossSpec, GatherDims, LinearDims, PairwiseSpec, ParamAt, PolicyDims, PolicyDraw,
};
pub use transfers::Transfers;
