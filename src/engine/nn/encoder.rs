//! A context-conditioned network (Sec. 4.1): the context-modulated input layer, then an MLP
//! trunk to the output. ConTraIRL's encoders Φ(s, c) → z (ReLU, linear output), C-AIRL's
//! g(s; c), TraIRL's VAE encoder and SFM's base features (tanh) are each one of these.
//! (Normalisation and the losses are separate kernels.)

use crate::engine::error::Result;
use crate::engine::shapes::Act;
use crate::engine::Backend;

use super::hyper::{HyperLayer, InContext};
use super::mlp::{Mlp, MlpSpec};

/// Sizes of one encoder.
#[derive(Clone, Debug, PartialEq)]
pub struct EncoderSpec {
    pub state_dim: usize,
    /// Factor values (rows of the descriptor table).
    pub groups: usize,
    pub descriptor_dim: usize,
    /// Hidden sizes of the descriptor MLP that generates `W(c), b(c)`.
    pub hyper_hidden: Vec<usize>,
    /// Encoder hidden sizes; the first is the context-modulated layer's width.
    pub hidden: Vec<usize>,
    /// Output width (ConTraIRL: the latent dimension).
    pub latent: usize,
    /// Activation of the input layer and of every hidden layer of the trunk.
    pub act: Act,
    /// Activation of the output layer.
    pub output: Act,
}

impl EncoderSpec {
    /// A tanh network (input layer and trunk), its output activation `output`: the
    /// baselines' conditioned nets (C-AIRL's g, TraIRL's VAE encoder, SFM's base features).
    pub fn tanh(
        state_dim: usize,
        groups: usize,
        descriptor_dim: usize,
        hyper_hidden: &[usize],
        hidden: &[usize],
        latent: usize,
        output: Act,
    ) -> Self {
        EncoderSpec {
            state_dim,
            groups,
            descriptor_dim,
            hyper_hidden: hyper_hidden.to_vec(),
            hidden: hidden.to_vec(),
            latent,
            act: Act::Tanh,
            output,
        }
    }

    /// The paper's dynamics encoder: hidden [32, 32, 32, 32], latent 4 (appendix table).
    pub fn paper_dynamics(state_dim: usize, groups: usize) -> Self {
        EncoderSpec {
            state_dim,
            groups,
            descriptor_dim: groups,
            hyper_hidden: vec![32],
            hidden: vec![32, 32, 32, 32],
            latent: 4,
            act: Act::Relu,
            output: Act::Identity,
        }
    }

    /// The paper's goal encoder: hidden [8, 8, 8], latent 2 (appendix table).
    pub fn paper_goal(state_dim: usize, groups: usize) -> Self {
        EncoderSpec {
            state_dim,
            groups,
            descriptor_dim: groups,
            hyper_hidden: vec![32],
            hidden: vec![8, 8, 8],
            latent: 2,
            act: Act::Relu,
            output: Act::Identity,
        }
    }
}

pub struct Encoder<B: Backend> {
    pub spec: EncoderSpec,
    pub input: HyperLayer<B>,
    pub trunk: Mlp<B>,
    dh: B::Buf,
}

impl<B: Backend> Encoder<B> {
    pub fn new(b: &B, spec: EncoderSpec, batch: usize, seed: u64) -> Result<Self> {
        let h0 = spec.hidden[0];
        let input = HyperLayer::new(
            b,
            spec.groups,
            spec.descriptor_dim,
            &spec.hyper_hidden,
            spec.state_dim,
            h0,
            spec.act,
            batch,
            seed,
        )?;
        let mut sizes = spec.hidden.clone();
        sizes.push(spec.latent);
        let trunk = Mlp::new(
            b,
            MlpSpec {
                models: 1,
                sizes,
                hidden: spec.act,
                output: spec.output,
            },
            batch,
            seed.wrapping_add(1),
        )?;
        Ok(Encoder {
            dh: b.zeros(batch * h0)?,
            spec,
            input,
            trunk,
        })
    }

    /// States `rows.x: (N, state_dim)` in their contexts → `z: (N, latent)`.
    pub fn forward(&mut self, b: &B, rows: InContext<'_, B>) -> Result<()> {
        self.input.forward(b, rows)?;
        self.trunk.forward(b, self.input.output())
    }

    pub fn output(&self) -> &B::Buf {
        self.trunk.output()
    }

    /// From dL/dz `(N, latent)`: writes `input.ctx.grads` and `trunk.grads`.
    pub fn backward(&mut self, b: &B, rows: InContext<'_, B>, dz: &B::Buf) -> Result<()> {
        self.trunk
            .backward(b, self.input.output(), dz, Some(&mut self.dh))?;
        self.input.backward(b, rows, &self.dh, None)
    }

    /// Copies `other`'s parameters (an inference copy follows the trained one).
    pub fn copy_from(&mut self, b: &B, other: &Encoder<B>) -> Result<()> {
        let n = b.len(&other.input.ctx.params);
        b.copy(&other.input.ctx.params, 0, &mut self.input.ctx.params, 0, n)?;
        let n = b.len(&other.trunk.params);
        b.copy(&other.trunk.params, 0, &mut self.trunk.params, 0, n)
    }
}
