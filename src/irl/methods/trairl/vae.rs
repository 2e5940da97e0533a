//! TraIRL's conditioned VAE encoder E_ω(s; c) → [μ | log σ²]: the context-modulated input
//! layer (tanh), a tanh trunk and a linear output `(rows, 2 · latent)`.

use crate::engine::nn::{Encoder, EncoderSpec};
use crate::engine::shapes::Act;
use crate::engine::Backend;

use super::config::TrairlConfig;

/// The encoder for `contexts` contexts with descriptors of `c_dim`, batches of `rows`.
pub(super) fn vae_encoder<B: Backend>(
    b: &B,
    config: &TrairlConfig,
    obs_dim: usize,
    contexts: usize,
    c_dim: usize,
    rows: usize,
    seed: u64,
) -> anyhow::Result<Encoder<B>> {
    let spec = EncoderSpec::tanh(
        obs_dim,
        contexts,
        c_dim,
        &config.hyper_hidden,
        &config.encoder_hidden,
        2 * config.latent,
        Act::Identity,
    );
    Ok(Encoder::new(b, spec, rows, seed)?)
}
