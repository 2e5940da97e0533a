//! SFM's shared base features φ_η(s; c) and the state-only discriminator they are the last
//! hidden layer of (`docs/methods.md`, a reconstruction: the public repo lacks its "adv"
//! features). Every op is a backend call, so the network runs on every backend.
//!
//! ```text
//! h₀ = tanh(W(c) s + b(c))                     (rows, h₀)   context-modulated input layer
//! x  = trunk_tanh(h₀)                          (rows, d)    tanh hidden layers, tanh output
//! φ  = √d · x / ‖x‖                            (rows, d)    the repo's "L2" features
//! D  = wᵀφ + b                                 (rows,)      logit, expert = 1
//! L_φ = mean BCE(D, y)                         expert rows y = 1, learner rows y = 0
//! ```

use crate::algo::params::{load_trained, save_trained};
use crate::data::checkpoint::Checkpoint;
use crate::engine::nn::{Adam, AdamConfig, Encoder, EncoderSpec, InContext, Mlp, MlpSpec};
use crate::engine::shapes::Act;
use crate::engine::Backend;

use super::config::SfmConfig;

/// φ and its discriminator head, for batches of a fixed `rows`.
pub struct Features<B: Backend> {
    /// φ before its normalisation: the context-modulated input layer and the tanh trunk.
    pub net: Encoder<B>,
    /// `d → 1`, identity: the discriminator's logit.
    pub head: Mlp<B>,
    pub rows: usize,
    pub d: usize,
    u: B::Buf,
    norms: B::Buf,
    phi: B::Buf,
    dphi: B::Buf,
    du: B::Buf,
    dz: B::Buf,
    dlogit: B::Buf,
    labels: B::Buf,
    loss: B::Buf,
}

/// The three parameter buffers of [`Features`] (finite differences, optimisers).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FeaturePart {
    Hyper,
    Trunk,
    Head,
}

impl FeaturePart {
    pub const ALL: [FeaturePart; 3] = [FeaturePart::Hyper, FeaturePart::Trunk, FeaturePart::Head];
    fn key(self) -> &'static str {
        match self {
            FeaturePart::Hyper => "hyper",
            FeaturePart::Trunk => "trunk",
            FeaturePart::Head => "head",
        }
    }
}

impl<B: Backend> Features<B> {
    /// `groups` contexts with descriptors of `c_dim`, states of `obs_dim`, batches of `rows`.
    pub fn new(
        b: &B,
        config: &SfmConfig,
        obs_dim: usize,
        groups: usize,
        c_dim: usize,
        rows: usize,
        seed: u64,
    ) -> anyhow::Result<Self> {
        let d = config.features;
        let spec = EncoderSpec::tanh(
            obs_dim,
            groups,
            c_dim,
            &config.hyper_hidden,
            &config.feature_hidden,
            d,
            Act::Tanh,
        );
        let net = Encoder::new(b, spec, rows, seed)?;
        let head = Mlp::new(
            b,
            MlpSpec {
                models: 1,
                sizes: vec![d, 1],
                hidden: Act::Identity,
                output: Act::Identity,
            },
            rows,
            seed.wrapping_add(2),
        )?;
        Ok(Features {
            net,
            head,
            rows,
            d,
            u: b.zeros(rows * d)?,
            norms: b.zeros(rows)?,
            phi: b.zeros(rows * d)?,
            dphi: b.zeros(rows * d)?,
            du: b.zeros(rows * d)?,
            dz: b.zeros(rows * d)?,
            dlogit: b.zeros(rows)?,
            labels: b.zeros(rows)?,
            loss: b.zeros(1)?,
        })
    }

    pub fn params(&self, part: FeaturePart) -> &B::Buf {
        match part {
            FeaturePart::Hyper => &self.net.input.ctx.params,
            FeaturePart::Trunk => &self.net.trunk.params,
            FeaturePart::Head => &self.head.params,
        }
    }
    pub fn params_mut(&mut self, part: FeaturePart) -> &mut B::Buf {
        match part {
            FeaturePart::Hyper => &mut self.net.input.ctx.params,
            FeaturePart::Trunk => &mut self.net.trunk.params,
            FeaturePart::Head => &mut self.head.params,
        }
    }
    pub fn grads(&self, part: FeaturePart) -> &B::Buf {
        match part {
            FeaturePart::Hyper => &self.net.input.ctx.grads,
            FeaturePart::Trunk => &self.net.trunk.grads,
            FeaturePart::Head => &self.head.grads,
        }
    }

    /// φ `(rows, d)` of states `x.x: (rows, obs)` in their contexts; then
    /// [`Features::phi`] holds it.
    pub fn forward(&mut self, b: &B, x: InContext<'_, B>) -> anyhow::Result<()> {
        self.net.forward(b, x)?;
        b.l2_normalize(
            self.rows,
            self.d,
            self.net.output(),
            &mut self.u,
            &mut self.norms,
        )?;
        b.fill_zero(&mut self.phi)?;
        b.axpy(
            self.rows * self.d,
            (self.d as f32).sqrt(),
            &self.u,
            &mut self.phi,
        )?;
        Ok(())
    }

    /// The last forward's φ `(rows, d)`.
    pub fn phi(&self) -> &B::Buf {
        &self.phi
    }

    /// The BCE discriminator loss of a batch (`labels: (rows,)`, expert 1, learner 0) and
    /// the gradients of every part.
    pub fn loss_and_grads(
        &mut self,
        b: &B,
        x: InContext<'_, B>,
        labels: &[f32],
    ) -> anyhow::Result<f32> {
        self.forward(b, x)?;
        self.head.forward(b, &self.phi)?;
        b.write(&mut self.labels, labels)?;
        b.bce_logits(
            1,
            self.rows,
            self.head.output(),
            &self.labels,
            &mut self.dlogit,
            &mut self.loss,
            0,
        )?;
        self.head
            .backward(b, &self.phi, &self.dlogit, Some(&mut self.dphi))?;
        b.fill_zero(&mut self.du)?;
        b.axpy(
            self.rows * self.d,
            (self.d as f32).sqrt(),
            &self.dphi,
            &mut self.du,
        )?;
        b.l2_normalize_backward(
            self.rows,
            self.d,
            &self.u,
            &self.norms,
            &self.du,
            &mut self.dz,
        )?;
        self.net.backward(b, x, &self.dz)?;
        Ok(b.read(&self.loss)?[0])
    }

    /// Copies every parameter from `other` (same config, another batch size).
    pub fn copy_from(&mut self, b: &B, other: &Features<B>) -> anyhow::Result<()> {
        for p in FeaturePart::ALL {
            let n = b.len(other.params(p));
            b.copy(other.params(p), 0, self.params_mut(p), 0, n)?;
        }
        Ok(())
    }
}

/// [`Features`] with its three AdamW optimisers.
pub struct FeatureOpt<B: Backend> {
    opts: Vec<Adam<B>>,
}

impl<B: Backend> FeatureOpt<B> {
    pub fn new(b: &B, config: &SfmConfig, f: &Features<B>) -> anyhow::Result<Self> {
        let c = AdamConfig::adamw(config.feature_lr, config.weight_decay);
        Ok(FeatureOpt {
            opts: FeaturePart::ALL
                .iter()
                .map(|&p| Adam::new(b, c, b.len(f.params(p))))
                .collect::<Result<_, _>>()?,
        })
    }

    /// One step on the gradients [`Features::loss_and_grads`] left.
    pub fn step(&mut self, b: &B, f: &mut Features<B>) -> anyhow::Result<()> {
        let Features { net, head, .. } = f;
        let (input, trunk) = (&mut net.input, &mut net.trunk);
        self.opts[0].step(b, &mut input.ctx.params, &input.ctx.grads)?;
        self.opts[1].step(b, &mut trunk.params, &trunk.grads)?;
        self.opts[2].step(b, &mut head.params, &head.grads)?;
        Ok(())
    }

    /// Parameters under `<name>.<part>`, moments under `<name>.<part>.adam`.
    pub fn save(
        &self,
        b: &B,
        f: &Features<B>,
        ck: &mut Checkpoint,
        name: &str,
    ) -> anyhow::Result<()> {
        let parts: Vec<_> = FeaturePart::ALL
            .iter()
            .zip(&self.opts)
            .map(|(p, opt)| (p.key(), f.params(*p), opt))
            .collect();
        save_trained(b, ck, name, &parts)
    }

    pub fn load(
        &mut self,
        b: &B,
        f: &mut Features<B>,
        ck: &Checkpoint,
        name: &str,
    ) -> anyhow::Result<()> {
        let Features { net, head, .. } = f;
        let (input, trunk) = (&mut net.input, &mut net.trunk);
        // in the order of `FeaturePart::ALL`
        let params = [&mut input.ctx.params, &mut trunk.params, &mut head.params];
        let mut parts: Vec<_> = FeaturePart::ALL
            .iter()
            .zip(params)
            .zip(&mut self.opts)
            .map(|((p, params), opt)| (p.key(), params, opt))
            .collect();
        load_trained(b, ck, name, &mut parts)
    }
}
