//! The actor of one agent on the host: the deterministic policy `a = tanh(mean)` used for
//! evaluation, demos and checkpoints (acting during training draws on the engine,
//! `Backend::policy_sample`).

use crate::data::checkpoint::{Checkpoint, Tensor};
use crate::engine::nn::MlpSpec;
use crate::engine::Act;
use crate::envs::{Env, EnvKind};

use super::obs_norm::ObsNorm;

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
        debug_assert!(l < last || act == Act::Identity);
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
        let head = mlp_forward(&self.spec, &self.params, &x); // [mean | log_std]
        for (o, m) in out.iter_mut().zip(&head) {
            *o = m.tanh();
        }
        unscale(&self.ctrl_range, out);
    }
}

/// `[-1, 1]` → `[low, high]` in place (SB3 `unscale_action`).
pub fn unscale(ctrl_range: &[(f64, f64)], a: &mut [f32]) {
    for (v, &(lo, hi)) in a.iter_mut().zip(ctrl_range) {
        *v = (lo + 0.5 * (f64::from(*v) + 1.0) * (hi - lo)) as f32;
    }
}

impl SacPolicy {
    /// A safetensors checkpoint: `actor_params` (f32, the layout of [`MlpSpec::layers`] for
    /// one model), `obs_mean`, `obs_var` (f64, `(obs,)`); metadata `policy = sac_mlp`,
    /// `hidden` (e.g. `256,256`), `obs_count`, `clip_obs`, `normalize_obs`.
    pub fn to_checkpoint(&self) -> Checkpoint {
        let mut ck = Checkpoint::default();
        ck.insert(
            "actor_params",
            Tensor::f32(&[self.params.len()], &self.params),
        );
        let o = self.obs_norm.mean.len();
        ck.insert("obs_mean", Tensor::f64(&[o], self.obs_norm.mean.clone()));
        ck.insert("obs_var", Tensor::f64(&[o], self.obs_norm.var.clone()));
        ck.meta("policy", "sac_mlp");
        let hidden = &self.spec.sizes[1..self.spec.sizes.len() - 1];
        let hidden: Vec<String> = hidden.iter().map(|h| h.to_string()).collect();
        ck.meta("hidden", hidden.join(","));
        ck.meta("obs_count", self.obs_norm.count);
        ck.meta("clip_obs", self.obs_norm.clip);
        ck.meta("normalize_obs", self.obs_norm.enabled);
        ck
    }

    /// Loads a policy written by [`SacPolicy::to_checkpoint`] for an env of `kind`, checking
    /// every shape against the env's observation and action sizes.
    pub fn from_checkpoint(ck: &Checkpoint, kind: EnvKind) -> anyhow::Result<Self> {
        let (o, a) = (kind.obs_dim(), kind.action_dim());
        let hidden: Vec<usize> = ck
            .get_meta("hidden")?
            .split(',')
            .map(|h| h.trim().parse())
            .collect::<Result<_, _>>()
            .map_err(|e| anyhow::anyhow!("{}: bad `hidden` metadata: {e}", ck.source.display()))?;
        let mut sizes = vec![o];
        sizes.extend(&hidden);
        sizes.push(2 * a);
        let spec = MlpSpec {
            models: 1,
            sizes,
            hidden: Act::Relu,
            output: Act::Identity,
        };
        let parse = |k: &str| -> anyhow::Result<String> { Ok(ck.get_meta(k)?.to_string()) };
        let params = ck.tensor("actor_params", &[spec.param_count()])?;
        let obs_norm = ObsNorm {
            mean: ck.tensor("obs_mean", &[o])?.to_vec(),
            var: ck.tensor("obs_var", &[o])?.to_vec(),
            count: parse("obs_count")?.parse()?,
            clip: parse("clip_obs")?.parse()?,
            enabled: parse("normalize_obs")?.parse()?,
        };
        Ok(SacPolicy {
            params: params.iter().map(|&x| x as f32).collect(),
            spec,
            obs_norm,
            ctrl_range: Env::load_model(kind)?.ctrl_range(),
        })
    }
}
