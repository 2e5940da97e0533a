//! AdamW with decoupled weight decay over one flat parameter buffer (one dispatch per step).

use crate::engine::error::Result;
use crate::engine::shapes::AdamStep;
use crate::engine::Backend;

/// Hyperparameters; the defaults are the paper's (appendix table: lr 1e-3, weight decay 5e-4)
/// with PyTorch's betas and eps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamConfig {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 5e-4,
        }
    }
}

impl AdamConfig {
    /// AdamW at learning rate `lr` with decoupled weight decay `weight_decay`, the default
    /// moments (β = 0.9, 0.999; ε = 1e-8).
    pub fn adamw(lr: f32, weight_decay: f32) -> Self {
        AdamConfig {
            lr,
            weight_decay,
            ..AdamConfig::default()
        }
    }
}

/// Optimiser state (moments on the device) for one flat parameter buffer.
pub struct Adam<B: Backend> {
    pub config: AdamConfig,
    m: B::Buf,
    v: B::Buf,
    t: u32,
}

impl<B: Backend> Adam<B> {
    pub fn new(b: &B, config: AdamConfig, n_params: usize) -> Result<Self> {
        Ok(Adam {
            config,
            m: b.zeros(n_params)?,
            v: b.zeros(n_params)?,
            t: 0,
        })
    }

    /// One step: `params ← AdamW(params, grads)`.
    pub fn step(&mut self, b: &B, params: &mut B::Buf, grads: &B::Buf) -> Result<()> {
        self.t += 1;
        let c = self.config;
        let step = AdamStep {
            lr: c.lr,
            beta1: c.beta1,
            beta2: c.beta2,
            eps: c.eps,
            weight_decay: c.weight_decay,
            t: self.t,
        };
        b.adam(&step, params, grads, &mut self.m, &mut self.v)
    }

    pub fn steps_taken(&self) -> u32 {
        self.t
    }

    /// The moments `(m, v)` on the host and the step count, for checkpoints.
    pub fn export(&self, b: &B) -> Result<(Vec<f32>, Vec<f32>, u32)> {
        Ok((b.read(&self.m)?, b.read(&self.v)?, self.t))
    }

    /// Restores what [`Adam::export`] returned (lengths must match).
    pub fn import(&mut self, b: &B, m: &[f32], v: &[f32], t: u32) -> Result<()> {
        b.write(&mut self.m, m)?;
        b.write(&mut self.v, v)?;
        self.t = t;
        Ok(())
    }
}
