//! TraIRL's conditioned VAE encoder E_ω(s; c) → [μ | log σ²]: the context-modulated input
//! layer (tanh), a tanh trunk and a linear output.

use crate::engine::nn::{HyperLayer, Mlp, MlpSpec};
use crate::engine::shapes::Act;
use crate::engine::Backend;

use super::config::TrairlConfig;

/// The conditioned encoder: the gathered input layer (tanh), a tanh trunk, a linear output
/// `(rows, 2 · latent)` = `[μ | log σ²]`.
pub struct VaeEncoder<B: Backend> {
    pub input: HyperLayer<B>,
    pub trunk: Mlp<B>,
    dh: B::Buf,
}

impl<B: Backend> VaeEncoder<B> {
    #[allow(clippy::too_many_arguments)]
    pub(super) fn new(
        b: &B,
        config: &TrairlConfig,
        obs_dim: usize,
        contexts: usize,
        c_dim: usize,
        rows: usize,
        seed: u64,
    ) -> anyhow::Result<Self> {
        let h0 = config.encoder_hidden[0];
        let input = HyperLayer::new(
            b,
            contexts,
            c_dim,
            &config.hyper_hidden,
            obs_dim,
            h0,
            Act::Tanh,
            rows,
            seed,
        )?;
        let mut sizes = config.encoder_hidden.clone();
        sizes.push(2 * config.latent);
        let spec = MlpSpec {
            models: 1,
            sizes,
            hidden: Act::Tanh,
            output: Act::Identity,
        };
        Ok(VaeEncoder {
            input,
            trunk: Mlp::new(b, spec, rows, seed.wrapping_add(1))?,
            dh: b.zeros(rows * h0)?,
        })
    }

    pub(super) fn forward(
        &mut self,
        b: &B,
        descriptors: &B::Buf,
        states: &B::Buf,
        contexts: &B::Idx,
    ) -> anyhow::Result<()> {
        self.input.forward(b, descriptors, states, contexts)?;
        self.trunk.forward(b, self.input.output())?;
        Ok(())
    }

    /// `[μ | log σ²]` `(rows, 2 · latent)` of the last forward.
    pub(super) fn output(&self) -> &B::Buf {
        self.trunk.output()
    }

    /// From d`[μ | log σ²]`: writes `input.ctx.grads` and `trunk.grads`.
    pub(super) fn backward(
        &mut self,
        b: &B,
        descriptors: &B::Buf,
        states: &B::Buf,
        contexts: &B::Idx,
        dout: &B::Buf,
    ) -> anyhow::Result<()> {
        self.trunk
            .backward(b, self.input.output(), dout, Some(&mut self.dh))?;
        self.input
            .backward(b, descriptors, states, contexts, &self.dh, None)?;
        Ok(())
    }

    pub(super) fn copy_from(&mut self, b: &B, other: &VaeEncoder<B>) -> anyhow::Result<()> {
        let n = b.len(&other.input.ctx.params);
        b.copy(&other.input.ctx.params, 0, &mut self.input.ctx.params, 0, n)?;
        let n = b.len(&other.trunk.params);
        b.copy(&other.trunk.params, 0, &mut self.trunk.params, 0, n)?;
        Ok(())
    }
}
