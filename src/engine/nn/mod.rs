//! Networks built from the kernels, generic over the backend: batched MLPs, the
//! context-modulated input layer, the ConTraIRL encoder, AdamW over flat parameters, and the
//! WGAN-GP gradient penalty of a tanh network with its double backprop.

pub mod adam;
pub mod encoder;
pub mod hyper;
pub mod mlp;
pub mod penalty;

pub use adam::{Adam, AdamConfig};
pub use encoder::{Encoder, EncoderSpec};
pub use hyper::{HyperLayer, InContext};
pub use mlp::{Mlp, MlpSpec};
pub use penalty::{GradPenalty, PenaltyNet};
