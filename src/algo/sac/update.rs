//! The SAC update of M independent agents in one batched engine step.
//!
//! Soft Actor-Critic: Haarnoja et al., "Soft Actor-Critic Algorithms and Applications"
//! (arXiv:1812.05905), as implemented by Stable-Baselines3 `SAC.train` (v2): entropy
//! coefficient step, then critics, then actor, then the Polyak update of the target critics.
//! The networks run batched over M on the engine (`(M, B, ·)` tensors); the few `(M, B)`
//! vectors in between (twin minimum, TD target, the α loss) are read back and computed on the
//! host, which is exact on both backends.

use crate::engine::nn::{Adam, AdamConfig, Mlp, MlpSpec};
use crate::engine::{Act, Backend, PolicyDims, PolicyDraw};

use super::config::SacConfig;

/// What one update measured, per agent `(M,)`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// `0.5 Σ_j mean_b (Q_j − y)²` (SB3's critic loss).
    pub critic_loss: Vec<f32>,
    /// `mean_b (α log π − min_j Q_j)`.
    pub actor_loss: Vec<f32>,
    /// `−mean_b log α (log π + H̄)`.
    pub alpha_loss: Vec<f32>,
    /// α used by this update (before its own α step).
    pub alpha: Vec<f32>,
    /// `mean_b Q_0(s, a)` on the replayed actions.
    pub q_mean: Vec<f32>,
}

/// Plain Adam on one scalar (PyTorch `torch.optim.Adam`), for log α.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct ScalarAdam {
    pub(super) m: f64,
    pub(super) v: f64,
    pub(super) t: i32,
}

impl ScalarAdam {
    fn step(&mut self, p: &mut f32, g: f32, lr: f32) {
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        let g = g as f64;
        self.t += 1;
        self.m = b1 * self.m + (1.0 - b1) * g;
        self.v = b2 * self.v + (1.0 - b2) * g * g;
        let c1 = 1.0 - b1.powi(self.t);
        let c2 = 1.0 - b2.powi(self.t);
        *p -= (lr as f64 * (self.m / c1) / ((self.v / c2).sqrt() + eps)) as f32;
    }
}

/// Lays out per-model parameter vectors (each of `single`'s layout, one model) as one flat
/// buffer of `single` with `models = per_model.len()` (layer-major: all W, then all b).
pub fn stack_params(single: &MlpSpec, per_model: &[Vec<f32>]) -> Vec<f32> {
    assert_eq!(single.models, 1);
    let mut out = Vec::with_capacity(single.param_count() * per_model.len());
    for (d, at, _) in single.layers(1) {
        for p in per_model {
            out.extend_from_slice(&p[at.w..at.w + d.w_len()]);
        }
        for p in per_model {
            out.extend_from_slice(&p[at.b..at.b + d.b_len()]);
        }
    }
    out
}

/// Inverse of [`stack_params`]: model `m`'s parameters in `single`'s layout.
pub fn unstack_params(single: &MlpSpec, models: usize, stacked: &[f32], m: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(single.param_count());
    let mut off = 0;
    for (d, _, _) in single.layers(1) {
        let (w, b) = (d.w_len(), d.b_len());
        out.extend_from_slice(&stacked[off + m * w..off + (m + 1) * w]);
        off += models * w;
        out.extend_from_slice(&stacked[off + m * b..off + (m + 1) * b]);
        off += models * b;
    }
    out
}

/// The soft TD target of every transition, `(M, B)`:
/// `y = r + γ (1 − d) (min(Q'_0, Q'_1)(s', a') − α log π(a'|s'))`, with `q_next: (2M, B)`
/// (critic 0 of every agent, then critic 1), `logp_next: (M, B)`, `alpha: (M,)`.
///
/// `d` is `terminated` only. A transition cut by the time limit is *not* done: it
/// bootstraps from its real last observation `s'` (the replay stores `final_obs` there).
pub fn td_target(
    batch: usize,
    gamma: f32,
    alpha: &[f32],
    rewards: &[f32],
    terminated: &[bool],
    q_next: &[f32],
    logp_next: &[f32],
) -> Vec<f32> {
    let n = rewards.len();
    (0..n)
        .map(|i| {
            let min_q = q_next[i].min(q_next[n + i]);
            let soft = min_q - alpha[i / batch] * logp_next[i];
            let not_done = if terminated[i] { 0.0 } else { 1.0 };
            rewards[i] + not_done * gamma * soft
        })
        .collect()
}

/// Seeds of one agent: network inits, the policy noise of its updates, its host RNG.
pub fn agent_seeds(seed: u64) -> (u64, [u64; 2], u32) {
    let mix = |k: u64| seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(k);
    (mix(1), [mix(2), mix(3)], (mix(4) >> 32) as u32)
}

/// Device buffers of one update, allocated once.
struct Bufs<B: Backend> {
    obs: B::Buf,      // (M, B, o), normalised
    actions: B::Buf,  // (M, B, A)
    next_obs: B::Buf, // (M, B, o), normalised
    cin_half: B::Buf, // (M, B, o+A)
    cin: B::Buf,      // (2M, B, o+A): the same rows for both critics
    // policy samples (M, B, A) / (M, B)
    a_next: B::Buf,
    eps_next: B::Buf,
    logp_next: B::Buf,
    a_pi: B::Buf,
    eps_pi: B::Buf,
    logp_pi: B::Buf,
    // one agent's slice for its own policy draw
    head_1: B::Buf,
    a_1: B::Buf,
    eps_1: B::Buf,
    logp_1: B::Buf,
    // gradients
    dq: B::Buf,          // (2M, B)
    dcin: B::Buf,        // (2M, B, o+A)
    dobs_unused: B::Buf, // (2M, B, o)
    dact_twin: B::Buf,   // (2M, B, A)
    dact: B::Buf,        // (M, B, A)
    dlogp: B::Buf,       // (M, B)
    dhead: B::Buf,       // (M, B, 2A)
}

/// M SAC agents: their actors, twin critics, target critics, optimisers and entropy
/// coefficients, updated together.
pub struct Sac<B: Backend> {
    pub config: SacConfig,
    pub models: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// `(M, B, o) → (M, B, 2A)` = `[mean | log_std]`.
    pub actor: Mlp<B>,
    /// Both critics of every agent as one MLP over `2M` models: model `j·M + m` is critic
    /// `j ∈ {0, 1}` of agent `m`; `(2M, B, o + A) → (2M, B, 1)`.
    pub critic: Mlp<B>,
    pub critic_target: Mlp<B>,
    pub(super) actor_opt: Adam<B>,
    pub(super) critic_opt: Adam<B>,
    /// `log α` per agent.
    pub log_alpha: Vec<f32>,
    pub(super) alpha_opt: Vec<ScalarAdam>,
    pub target_entropy: f32,
    /// Noise seed of each agent's policy draws.
    draw_seeds: Vec<u32>,
    /// Updates done so far (the noise counter).
    pub updates: u32,
    bufs: Bufs<B>,
}

impl<B: Backend> Sac<B> {
    /// The actor's spec for `models` agents.
    pub fn actor_spec(
        config: &SacConfig,
        models: usize,
        obs_dim: usize,
        act_dim: usize,
    ) -> MlpSpec {
        let mut sizes = vec![obs_dim];
        sizes.extend(&config.hidden);
        sizes.push(2 * act_dim);
        MlpSpec {
            models,
            sizes,
            hidden: Act::Relu,
            output: Act::Identity,
        }
    }

    /// One critic's spec over `models` networks.
    pub fn critic_spec(
        config: &SacConfig,
        models: usize,
        obs_dim: usize,
        act_dim: usize,
    ) -> MlpSpec {
        let mut sizes = vec![obs_dim + act_dim];
        sizes.extend(&config.hidden);
        sizes.push(1);
        MlpSpec {
            models,
            sizes,
            hidden: Act::Relu,
            output: Act::Identity,
        }
    }

    /// One agent per seed; agent `m` depends on `seeds[m]` only (not on M or its position).
    pub fn new(
        b: &B,
        config: SacConfig,
        obs_dim: usize,
        act_dim: usize,
        seeds: &[u64],
    ) -> crate::engine::Result<Self> {
        let m = seeds.len();
        let bs = config.batch_size;
        let actor1 = Self::actor_spec(&config, 1, obs_dim, act_dim);
        let critic1 = Self::critic_spec(&config, 1, obs_dim, act_dim);
        let ids: Vec<_> = seeds.iter().map(|&s| agent_seeds(s)).collect();
        let actor_p: Vec<Vec<f32>> = ids.iter().map(|(a, _, _)| actor1.init_params(*a)).collect();
        // critic j of every agent, then the next j: model j·M + m
        let critic_p: Vec<Vec<f32>> = (0..2)
            .flat_map(|j| ids.iter().map(move |(_, c, _)| c[j]))
            .map(|s| critic1.init_params(s))
            .collect();
        let actor_spec = Self::actor_spec(&config, m, obs_dim, act_dim);
        let critic_spec = Self::critic_spec(&config, 2 * m, obs_dim, act_dim);
        let actor = Mlp::with_params(
            b,
            actor_spec.clone(),
            bs,
            b.upload(&stack_params(&actor1, &actor_p))?,
        )?;
        let critic_params = stack_params(&critic1, &critic_p);
        let critic = Mlp::with_params(b, critic_spec.clone(), bs, b.upload(&critic_params)?)?;
        // SB3 starts the target critics as copies of the critics.
        let critic_target =
            Mlp::with_params(b, critic_spec.clone(), bs, b.upload(&critic_params)?)?;
        let adam = AdamConfig {
            lr: config.lr,
            weight_decay: config.weight_decay,
            ..AdamConfig::default()
        };
        let (o, a) = (obs_dim, act_dim);
        let bufs = Bufs {
            obs: b.zeros(m * bs * o)?,
            actions: b.zeros(m * bs * a)?,
            next_obs: b.zeros(m * bs * o)?,
            cin_half: b.zeros(m * bs * (o + a))?,
            cin: b.zeros(2 * m * bs * (o + a))?,
            a_next: b.zeros(m * bs * a)?,
            eps_next: b.zeros(m * bs * a)?,
            logp_next: b.zeros(m * bs)?,
            a_pi: b.zeros(m * bs * a)?,
            eps_pi: b.zeros(m * bs * a)?,
            logp_pi: b.zeros(m * bs)?,
            head_1: b.zeros(bs * 2 * a)?,
            a_1: b.zeros(bs * a)?,
            eps_1: b.zeros(bs * a)?,
            logp_1: b.zeros(bs)?,
            dq: b.zeros(2 * m * bs)?,
            dcin: b.zeros(2 * m * bs * (o + a))?,
            dobs_unused: b.zeros(2 * m * bs * o)?,
            dact_twin: b.zeros(2 * m * bs * a)?,
            dact: b.zeros(m * bs * a)?,
            dlogp: b.zeros(m * bs)?,
            dhead: b.zeros(m * bs * 2 * a)?,
        };
        Ok(Sac {
            actor_opt: Adam::new(b, adam, actor_spec.param_count())?,
            critic_opt: Adam::new(b, adam, critic_spec.param_count())?,
            log_alpha: vec![config.init_alpha.ln(); m],
            alpha_opt: vec![ScalarAdam::default(); m],
            target_entropy: config.target_entropy.unwrap_or(-(act_dim as f32)),
            draw_seeds: ids.iter().map(|(_, _, d)| *d).collect(),
            updates: 0,
            config,
            models: m,
            obs_dim,
            act_dim,
            actor,
            critic,
            critic_target,
            bufs,
        })
    }

    /// Samples `a ~ π(·|s)` for the actor's last forward, each agent with its own noise
    /// stream `(seed_m, counter)`, so agent m's draws do not depend on M.
    fn sample_policy(&mut self, b: &B, counter: u32, next: bool) -> crate::engine::Result<()> {
        let (bs, a) = (self.config.batch_size, self.act_dim);
        let x = &mut self.bufs;
        let (acts, eps, logp) = if next {
            (&mut x.a_next, &mut x.eps_next, &mut x.logp_next)
        } else {
            (&mut x.a_pi, &mut x.eps_pi, &mut x.logp_pi)
        };
        for m in 0..self.models {
            b.copy(
                self.actor.output(),
                m * bs * 2 * a,
                &mut x.head_1,
                0,
                bs * 2 * a,
            )?;
            let d = PolicyDims {
                models: 1,
                batch: bs,
                act_dim: a,
            };
            let draw = PolicyDraw {
                seed: self.draw_seeds[m],
                counter,
                deterministic: false,
            };
            b.policy_sample(d, draw, &x.head_1, &mut x.a_1, &mut x.eps_1, &mut x.logp_1)?;
            b.copy(&x.a_1, 0, acts, m * bs * a, bs * a)?;
            b.copy(&x.eps_1, 0, eps, m * bs * a, bs * a)?;
            b.copy(&x.logp_1, 0, logp, m * bs, bs)?;
        }
        Ok(())
    }

    /// `cin = [s | a]` twice (once per critic) from `(M, B, o)` and `(M, B, A)`.
    fn critic_input(&mut self, b: &B, obs_next: bool, act: Which) -> crate::engine::Result<()> {
        let (m, bs, o, a) = (
            self.models,
            self.config.batch_size,
            self.obs_dim,
            self.act_dim,
        );
        let x = &mut self.bufs;
        let s = if obs_next { &x.next_obs } else { &x.obs };
        let act = match act {
            Which::Replayed => &x.actions,
            Which::Next => &x.a_next,
            Which::Pi => &x.a_pi,
        };
        b.concat_cols(m * bs, o, a, s, act, &mut x.cin_half)?;
        let n = m * bs * (o + a);
        b.copy(&x.cin_half, 0, &mut x.cin, 0, n)?;
        b.copy(&x.cin_half, 0, &mut x.cin, n, n)
    }

    /// One gradient step of every agent on `(M, B)` transitions: `obs`, `next_obs` normalised
    /// `(M, B, o)`, `actions (M, B, A)`, training `rewards (M, B)` and `terminated (M, B)`.
    pub fn update(
        &mut self,
        b: &B,
        obs: &[f32],
        actions: &[f32],
        next_obs: &[f32],
        rewards: &[f32],
        terminated: &[bool],
    ) -> crate::engine::Result<UpdateStats> {
        let (m, bs, a) = (self.models, self.config.batch_size, self.act_dim);
        let gamma = self.config.gamma;
        b.write(&mut self.bufs.obs, obs)?;
        b.write(&mut self.bufs.actions, actions)?;
        b.write(&mut self.bufs.next_obs, next_obs)?;
        let counter = 2 * self.updates;
        self.updates += 1;
        let alpha: Vec<f32> = self.log_alpha.iter().map(|l| l.exp()).collect();

        // --- TD target (no gradient): y = r + γ (1 − d) (min_j Q'_j(s', a') − α log π(a'|s')),
        // a' ~ π(·|s'). `d` is the *termination* flag only: a transition cut by the time limit
        // has d = 0 and bootstraps from its true final observation (stored as s').
        self.actor.forward(b, &self.bufs.next_obs)?;
        self.sample_policy(b, counter + 1, true)?;
        self.critic_input(b, true, Which::Next)?;
        self.critic_target.forward(b, &self.bufs.cin)?;
        let q_next = b.read(self.critic_target.output())?; // (2M, B)
        let logp_next = b.read(&self.bufs.logp_next)?; // (M, B)
        let y = td_target(bs, gamma, &alpha, rewards, terminated, &q_next, &logp_next);

        // --- Entropy coefficient (SB3 order: first): J(α) = −log α (log π(ã|s) + H̄), ã ~ π(·|s).
        self.actor.forward(b, &self.bufs.obs)?;
        self.sample_policy(b, counter, false)?;
        let logp_pi = b.read(&self.bufs.logp_pi)?;
        let mut stats = UpdateStats {
            alpha: alpha.clone(),
            ..UpdateStats::default()
        };
        for agent in 0..m {
            let mean_lp = logp_pi[agent * bs..(agent + 1) * bs].iter().sum::<f32>() / bs as f32;
            let g = -(mean_lp + self.target_entropy); // dJ/dlog α
            stats
                .alpha_loss
                .push(-self.log_alpha[agent] * (mean_lp + self.target_entropy));
            self.alpha_opt[agent].step(&mut self.log_alpha[agent], g, self.config.lr);
        }

        // --- Critics: J(Q) = ½ Σ_j mean_b (Q_j(s, a) − y)²  ⇒  dJ/dQ_j = (Q_j − y) / B.
        self.critic_input(b, false, Which::Replayed)?;
        self.critic.forward(b, &self.bufs.cin)?;
        let q = b.read(self.critic.output())?;
        let mut dq = vec![0.0f32; 2 * m * bs];
        let mut closs = vec![0.0f32; m];
        let mut qmean = vec![0.0f32; m];
        for j in 0..2 {
            for i in 0..m * bs {
                let e = q[j * m * bs + i] - y[i];
                dq[j * m * bs + i] = e / bs as f32;
                closs[i / bs] += 0.5 * e * e / bs as f32;
                if j == 0 {
                    qmean[i / bs] += q[i] / bs as f32;
                }
            }
        }
        b.write(&mut self.bufs.dq, &dq)?;
        self.critic
            .backward(b, &self.bufs.cin, &self.bufs.dq, None)?;
        self.critic_opt
            .step(b, &mut self.critic.params, &self.critic.grads)?;

        // --- Actor: J(π) = mean_b (α log π(ã|s) − min_j Q_j(s, ã)), through the updated
        // critics (as SB3); the gradient reaches ã only through the smaller critic (ties: Q_0).
        self.critic_input(b, false, Which::Pi)?;
        self.critic.forward(b, &self.bufs.cin)?;
        let q_pi = b.read(self.critic.output())?;
        let mut aloss = vec![0.0f32; m];
        for i in 0..m * bs {
            let (q0, q1) = (q_pi[i], q_pi[m * bs + i]);
            let first = q0 <= q1;
            dq[i] = if first { -1.0 / bs as f32 } else { 0.0 };
            dq[m * bs + i] = if first { 0.0 } else { -1.0 / bs as f32 };
            aloss[i / bs] += (alpha[i / bs] * logp_pi[i] - q0.min(q1)) / bs as f32;
        }
        b.write(&mut self.bufs.dq, &dq)?;
        let x = &mut self.bufs;
        // only dJ/da flows on: the critics' weight gradients are not needed here
        self.critic.backward_input(b, &x.cin, &x.dq, &mut x.dcin)?;
        let (o, cols) = (self.obs_dim, 2 * m * bs);
        b.split_cols(cols, o, a, &x.dcin, &mut x.dobs_unused, &mut x.dact_twin)?;
        let dtwin = b.read(&x.dact_twin)?;
        let n = m * bs * a;
        let dact: Vec<f32> = (0..n).map(|i| dtwin[i] + dtwin[n + i]).collect();
        b.write(&mut x.dact, &dact)?;
        let dlogp: Vec<f32> = (0..m * bs).map(|i| alpha[i / bs] / bs as f32).collect();
        b.write(&mut x.dlogp, &dlogp)?;
        let d = PolicyDims {
            models: m,
            batch: bs,
            act_dim: a,
        };
        b.policy_backward(
            d,
            self.actor.output(),
            &x.a_pi,
            &x.eps_pi,
            &x.dact,
            &x.dlogp,
            &mut x.dhead,
        )?;
        self.actor.backward(b, &x.obs, &x.dhead, None)?;
        self.actor_opt
            .step(b, &mut self.actor.params, &self.actor.grads)?;

        // --- Target critics: θ' ← (1 − τ) θ' + τ θ.
        b.polyak(
            self.config.tau,
            &self.critic.params,
            &mut self.critic_target.params,
        )?;
        b.sync()?;

        stats.critic_loss = closs;
        stats.actor_loss = aloss;
        stats.q_mean = qmean;
        Ok(stats)
    }
}

#[derive(Clone, Copy)]
enum Which {
    Replayed,
    Next,
    Pi,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stack_then_unstack_is_identity() {
        let spec = MlpSpec {
            models: 1,
            sizes: vec![3, 4, 2],
            hidden: Act::Relu,
            output: Act::Identity,
        };
        let ps: Vec<Vec<f32>> = (0..3).map(|s| spec.init_params(s)).collect();
        let st = stack_params(&spec, &ps);
        for (m, p) in ps.iter().enumerate() {
            assert_eq!(&unstack_params(&spec, 3, &st, m), p);
        }
    }

    #[test]
    fn td_target_bootstraps_unless_terminated() {
        // M = 2 agents, B = 2: q_next (2M, B) = critic 0 rows then critic 1 rows
        let q_next = [1.0, 5.0, 2.0, 2.0, 3.0, 4.0, 1.0, 9.0];
        let logp = [0.5, 0.5, -1.0, 0.0];
        let alpha = [0.1, 2.0];
        let y = td_target(
            2,
            0.9,
            &alpha,
            &[1.0; 4],
            &[false, true, false, false],
            &q_next,
            &logp,
        );
        assert!((y[0] - (1.0 + 0.9 * (1.0 - 0.05))).abs() < 1e-6); // min picks critic 0
        assert_eq!(y[1], 1.0); // terminated: reward only
        assert!((y[2] - (1.0 + 0.9 * (1.0 + 2.0))).abs() < 1e-6); // min picks critic 1
        assert!((y[3] - (1.0 + 0.9 * 2.0)).abs() < 1e-6);
    }

    #[test]
    fn scalar_adam_first_step_is_lr_sign() {
        let mut p = 0.0f32;
        ScalarAdam::default().step(&mut p, 3.0, 1e-3);
        assert!((p + 1e-3).abs() < 1e-7, "{p}");
    }
}
