//! The actor of one agent on the host: acting (stochastic, for exploration) and the
//! deterministic policy `a = tanh(mean)` used for evaluation, demos and checkpoints.

use crate::engine::nn::MlpSpec;
use crate::engine::rng::normal;
use crate::engine::shapes::{LOG_STD_MAX, LOG_STD_MIN};

use super::obs_norm::ObsNorm;

/// `a_k = tanh(mean_k + exp(clamp(log_std_k)) ε_k)` from one head row `[mean | log_std]`, with
/// `ε_k = normal(seed, counter, k)` (the engine's counter-based draws), or `ε = 0` when
/// `deterministic`.
pub fn squash_sample(head: &[f32], seed: u32, counter: u32, deterministic: bool, out: &mut [f32]) {
    let a = out.len();
    for k in 0..a {
        let eps = if deterministic {
            0.0
        } else {
            normal(seed, counter, k as u32)
        };
        let ls = head[a + k].clamp(LOG_STD_MIN, LOG_STD_MAX);
        out[k] = (head[k] + ls.exp() * eps).tanh();
    }
}

/// Host forward of a one-model MLP (ReLU hidden layers, identity output), in f32.
pub fn mlp_forward(spec: &MlpSpec, params: &[f32], x: &[f32]) -> Vec<f32> {
    assert_eq!(spec.models, 1);
    let mut h = x.to_vec();
    let layers = spec.layers(1);
    let last = layers.len() - 1;
    for (l, (d, at, act)) in layers.into_iter().enumerate() {
        let w = &params[at.w..at.w + d.w_len()];
        let b = &params[at.b..at.b + d.b_len()];
        let y: Vec<f32> = (0..d.out)
            .map(|o| {
                let z = b[o] + crate::engine::cpu::dot(&h, &w[o * d.inp..(o + 1) * d.inp]);
                act.apply(z)
            })
            .collect();
        debug_assert!(l < last || act == crate::engine::Act::Identity);
        h = y;
    }
    h
}

/// One agent's deterministic policy: observation normalisation, actor, tanh, and the
/// rescaling from `[-1, 1]` to the actuators' control range.
#[derive(Clone, Debug)]
pub struct SacPolicy {
    pub spec: MlpSpec,
    pub params: Vec<f32>,
    pub obs_norm: ObsNorm,
    /// `(low, high)` per action dim.
    pub ctrl_range: Vec<(f64, f64)>,
}

impl SacPolicy {
    /// `obs` (raw) → env action (in the control range), deterministic.
    pub fn act(&self, obs: &[f64], out: &mut [f32]) {
        let x = self.obs_norm.normalize(obs);
        let head = mlp_forward(&self.spec, &self.params, &x);
        squash_sample(&head, 0, 0, true, out);
        unscale(&self.ctrl_range, out);
    }
}

/// `[-1, 1]` → `[low, high]` in place (SB3 `unscale_action`).
pub fn unscale(ctrl_range: &[(f64, f64)], a: &mut [f32]) {
    for (v, &(lo, hi)) in a.iter_mut().zip(ctrl_range) {
        *v = (lo + 0.5 * (f64::from(*v) + 1.0) * (hi - lo)) as f32;
    }
}
