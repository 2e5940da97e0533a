//! Networks built from the kernels, generic over the backend: batched MLPs, the
//! context-modulated input layer, the ConTraIRL encoder, and AdamW over flat parameters.

pub mod adam;
pub mod encoder;
pub mod hyper;
pub mod mlp;

pub use adam::{Adam, AdamConfig};
pub use encoder::{Encoder, EncoderSpec};
pub use hyper::{HyperLayer, InContext};
pub use mlp::{Mlp, MlpSpec};
