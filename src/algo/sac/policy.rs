//! The actor of one agent on the host: the deterministic policy `a = tanh(mean)` used for
//! evaluation, demos and checkpoints (acting during training draws on the engine,
//! `Backend::policy_sample`).

use crate::data::checkpoint::{Checkpoint, Tensor};
use crate::engine::nn::MlpSpec;
use crate::engine::shapes::{LOG_STD_MAX, LOG_STD_MIN};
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
        let head = self.head(obs);
        for (o, m) in out.iter_mut().zip(&head) {
            *o = m.tanh();
        }
        unscale(&self.ctrl_range, out);
    }

    /// `obs` (raw) → env action drawn from the squashed Gaussian with standard-normal
    /// draws `eps` (one per action dim): `tanh(mean + exp(clamp(log_std)) · eps)`, rescaled
    /// to the control range — SAC's acting distribution.
    pub fn sample(&self, obs: &[f64], eps: &[f32], out: &mut [f32]) {
        let head = self.head(obs);
        let a = out.len();
        for (k, o) in out.iter_mut().enumerate() {
            let log_std = head[a + k].clamp(LOG_STD_MIN, LOG_STD_MAX);
            *o = (head[k] + log_std.exp() * eps[k]).tanh();
        }
        unscale(&self.ctrl_range, out);
    }

    /// The actor's output `[mean | log_std]` for a raw observation.
    fn head(&self, obs: &[f64]) -> Vec<f32> {
        mlp_forward(&self.spec, &self.params, &self.obs_norm.normalize(obs))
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3 → 4 → 2·2 actor with a known head, control range [−2, 2] and [0, 1].
    fn policy(log_std: f32) -> SacPolicy {
        let spec = MlpSpec {
            models: 1,
            sizes: vec![3, 4, 4],
            hidden: Act::Relu,
            output: Act::Identity,
        };
        let mut params: Vec<f32> = (0..spec.param_count())
            .map(|i| ((i * 7 % 11) as f32 - 5.0) / 10.0)
            .collect();
        // the output layer's bias sets log_std through a zero weight row
        let layers = spec.layers(1);
        let (d, at, _) = layers[1];
        for k in 2..4 {
            params[at.w + k * d.inp..at.w + (k + 1) * d.inp].fill(0.0);
            params[at.b + k] = log_std;
        }
        SacPolicy {
            spec,
            params,
            obs_norm: ObsNorm::new(3, 10.0, false),
            ctrl_range: vec![(-2.0, 2.0), (0.0, 1.0)],
        }
    }

    #[test]
    fn a_zero_draw_samples_the_deterministic_action() {
        let p = policy(0.3);
        let obs = [0.5, -1.0, 2.0];
        let (mut a, mut s) = ([0f32; 2], [0f32; 2]);
        p.act(&obs, &mut a);
        p.sample(&obs, &[0.0, 0.0], &mut s);
        assert_eq!(a, s);
    }

    #[test]
    fn a_draw_moves_the_pre_tanh_action_by_std_times_eps_with_log_std_clamped() {
        let obs = [0.5, -1.0, 2.0];
        for (log_std, used) in [(0.3f32, 0.3f32), (5.0, LOG_STD_MAX), (-30.0, LOG_STD_MIN)] {
            let p = policy(log_std);
            let head = mlp_forward(&p.spec, &p.params, &p.obs_norm.normalize(&obs));
            let eps = [0.7f32, -1.3];
            let mut s = [0f32; 2];
            p.sample(&obs, &eps, &mut s);
            let mut want = [0f32; 2];
            for k in 0..2 {
                want[k] = (head[k] + used.exp() * eps[k]).tanh();
            }
            unscale(&p.ctrl_range, &mut want);
            assert_eq!(s, want, "log_std {log_std}");
        }
    }
}
