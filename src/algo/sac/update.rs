//! The SAC update of M independent agents in one batched engine step.
//!
//! Soft Actor-Critic: Haarnoja et al., "Soft Actor-Critic Algorithms and Applications"
//! (arXiv:1812.05905), as implemented by Stable-Baselines3 `SAC.train` (v2): entropy
//! coefficient step, then critics, then actor, then the Polyak update of the target critics.
//! The networks run batched over M on the engine (`(M, B, ·)` tensors), and so do the pieces
//! between them (twin minimum, TD target, the losses' gradients, the α step: `Backend::sac_*`),
//! so on the GPU an update is the batch's five writes and one submit, with no readback; the
//! per-agent losses stay on the device until [`Sac::stats`] reads them.

use crate::engine::nn::{Adam, AdamConfig, Mlp, MlpSpec};
use crate::engine::{Act, Backend, PolicyDims, PolicyDraw};

use super::config::SacConfig;
use super::entropy::EntropyCoef;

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
    rewards: B::Buf,  // (M, B)
    not_done: B::Buf, // (M, B): 1 − terminated
    cin_half: B::Buf, // (M, B, o+A)
    cin: B::Buf,      // (2M, B, o+A): the same rows for both critics
    // policy samples (M, B, A) / (M, B)
    a_next: B::Buf,
    eps_next: B::Buf,
    logp_next: B::Buf,
    a_pi: B::Buf,
    eps_pi: B::Buf,
    logp_pi: B::Buf,
    alpha: B::Buf, // (M,): α of this update, before its own step
    y: B::Buf,     // (M, B): the TD target
    // gradients
    dq: B::Buf,          // (2M, B)
    dcin: B::Buf,        // (2M, B, o+A)
    dobs_unused: B::Buf, // (2M, B, o)
    dact_twin: B::Buf,   // (2M, B, A)
    dact: B::Buf,        // (M, B, A)
    dlogp: B::Buf,       // (M, B)
    dhead: B::Buf,       // (M, B, 2A)
    // per-agent losses of the last update (M,)
    critic_loss: B::Buf,
    actor_loss: B::Buf,
    alpha_loss: B::Buf,
    q_mean: B::Buf,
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
    /// `log α` per agent and its optimiser.
    pub(super) entropy: EntropyCoef<B>,
    pub target_entropy: f32,
    /// Noise seed of each agent's policy draws, `(M,)`.
    draw_seeds: B::Idx,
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
        let adam = AdamConfig::adamw(config.lr, config.weight_decay);
        let (o, a) = (obs_dim, act_dim);
        let bufs = Bufs {
            obs: b.zeros(m * bs * o)?,
            actions: b.zeros(m * bs * a)?,
            next_obs: b.zeros(m * bs * o)?,
            rewards: b.zeros(m * bs)?,
            not_done: b.zeros(m * bs)?,
            cin_half: b.zeros(m * bs * (o + a))?,
            cin: b.zeros(2 * m * bs * (o + a))?,
            a_next: b.zeros(m * bs * a)?,
            eps_next: b.zeros(m * bs * a)?,
            logp_next: b.zeros(m * bs)?,
            a_pi: b.zeros(m * bs * a)?,
            eps_pi: b.zeros(m * bs * a)?,
            logp_pi: b.zeros(m * bs)?,
            alpha: b.zeros(m)?,
            y: b.zeros(m * bs)?,
            dq: b.zeros(2 * m * bs)?,
            dcin: b.zeros(2 * m * bs * (o + a))?,
            dobs_unused: b.zeros(2 * m * bs * o)?,
            dact_twin: b.zeros(2 * m * bs * a)?,
            dact: b.zeros(m * bs * a)?,
            dlogp: b.zeros(m * bs)?,
            dhead: b.zeros(m * bs * 2 * a)?,
            critic_loss: b.zeros(m)?,
            actor_loss: b.zeros(m)?,
            alpha_loss: b.zeros(m)?,
            q_mean: b.zeros(m)?,
        };
        let draw_seeds: Vec<u32> = ids.iter().map(|(_, _, d)| *d).collect();
        Ok(Sac {
            actor_opt: Adam::new(b, adam, actor_spec.param_count())?,
            critic_opt: Adam::new(b, adam, critic_spec.param_count())?,
            entropy: EntropyCoef::new(b, m, config.init_alpha)?,
            target_entropy: config.target_entropy.unwrap_or(-(act_dim as f32)),
            draw_seeds: b.upload_u32(&draw_seeds)?,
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

    /// The shape of the policy head's draws and of the per-agent pieces: `(M, B, A)`.
    fn dims(&self) -> PolicyDims {
        PolicyDims {
            models: self.models,
            batch: self.config.batch_size,
            act_dim: self.act_dim,
        }
    }

    /// The GEMM flops of one [`Sac::update`], counted from the shapes: with `F` a net's
    /// forward flops on the batch and `F₁` its first layer's, the actor runs two forwards (s′
    /// and s) and a backward with weight gradients and no input gradient at its first layer
    /// (`4 F_A − F_A₁`); the twin critics (2M models) three forwards (the target at s′, at
    /// the replayed a, at ã), a backward with weight gradients (`2 F_C − F_C₁`) and an input
    /// gradient pass for the actor (`F_C`): `6 F_C − F_C₁`. The elementwise work (heads,
    /// losses, AdamW, Polyak) is not counted.
    pub fn update_flops(&self) -> f64 {
        let bs = self.config.batch_size;
        let count = |spec: &MlpSpec, forwards: f64| {
            let layers = spec.layers(bs);
            let f: f64 = layers.iter().map(|(d, _, _)| d.forward_flops()).sum();
            forwards * f - layers[0].0.forward_flops()
        };
        count(&self.actor.spec, 4.0) + count(&self.critic.spec, 6.0)
    }

    /// `log α` of every agent `(M,)` (a read of the device's values).
    pub fn log_alpha(&self, b: &B) -> crate::engine::Result<Vec<f32>> {
        b.read(&self.entropy.log_alpha)
    }

    /// The losses of the last update (a read of the device's values).
    pub fn stats(&self, b: &B) -> crate::engine::Result<UpdateStats> {
        let x = &self.bufs;
        Ok(UpdateStats {
            critic_loss: b.read(&x.critic_loss)?,
            actor_loss: b.read(&x.actor_loss)?,
            alpha_loss: b.read(&x.alpha_loss)?,
            alpha: b.read(&x.alpha)?,
            q_mean: b.read(&x.q_mean)?,
        })
    }

    /// Samples `a ~ π(·|s)` for the actor's last forward, each agent with its own noise
    /// stream `(seed_m, counter)`, so agent m's draws do not depend on M.
    fn sample_policy(&mut self, b: &B, counter: u32, next: bool) -> crate::engine::Result<()> {
        let d = self.dims();
        let x = &mut self.bufs;
        let (acts, eps, logp) = if next {
            (&mut x.a_next, &mut x.eps_next, &mut x.logp_next)
        } else {
            (&mut x.a_pi, &mut x.eps_pi, &mut x.logp_pi)
        };
        let draw = PolicyDraw {
            counter,
            deterministic: false,
        };
        b.policy_sample(
            d,
            draw,
            &self.draw_seeds,
            self.actor.output(),
            acts,
            eps,
            logp,
        )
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
    /// On the GPU the work is submitted, not waited for; [`Sac::stats`] reads its losses.
    pub fn update(
        &mut self,
        b: &B,
        obs: &[f32],
        actions: &[f32],
        next_obs: &[f32],
        rewards: &[f32],
        terminated: &[bool],
    ) -> crate::engine::Result<()> {
        let (m, bs, a) = (self.models, self.config.batch_size, self.act_dim);
        let d = self.dims();
        let not_done: Vec<f32> = terminated
            .iter()
            .map(|&t| if t { 0.0 } else { 1.0 })
            .collect();
        // Every host→device write first: on the GPU a write lands before the work recorded
        // after it, so the update below is one command buffer.
        b.write(&mut self.bufs.obs, obs)?;
        b.write(&mut self.bufs.actions, actions)?;
        b.write(&mut self.bufs.next_obs, next_obs)?;
        b.write(&mut self.bufs.rewards, rewards)?;
        b.write(&mut self.bufs.not_done, &not_done)?;
        let counter = 2 * self.updates;
        self.updates += 1;
        b.exp(m, &self.entropy.log_alpha, &mut self.bufs.alpha)?;

        // --- TD target (no gradient): y = r + γ (1 − d) (min_j Q'_j(s', a') − α log π(a'|s')),
        // a' ~ π(·|s'). `d` is the *termination* flag only: a transition cut by the time limit
        // has d = 0 and bootstraps from its true final observation (stored as s').
        self.actor.forward(b, &self.bufs.next_obs)?;
        self.sample_policy(b, counter + 1, true)?;
        self.critic_input(b, true, Which::Next)?;
        self.critic_target.forward(b, &self.bufs.cin)?;
        let x = &mut self.bufs;
        b.sac_td_target(
            d,
            self.config.gamma,
            self.critic_target.output(),
            &x.logp_next,
            &x.alpha,
            &x.rewards,
            &x.not_done,
            &mut x.y,
        )?;

        // --- Entropy coefficient (SB3 order: first): J(α) = −log α (log π(ã|s) + H̄), ã ~ π(·|s).
        self.actor.forward(b, &self.bufs.obs)?;
        self.sample_policy(b, counter, false)?;
        let x = &mut self.bufs;
        let (lr, h) = (self.config.lr, self.target_entropy);
        self.entropy
            .step(b, d, lr, h, &x.logp_pi, &mut x.alpha_loss)?;

        // --- Critics: J(Q) = ½ Σ_j mean_b (Q_j(s, a) − y)²  ⇒  dJ/dQ_j = (Q_j − y) / B.
        self.critic_input(b, false, Which::Replayed)?;
        self.critic.forward(b, &self.bufs.cin)?;
        let x = &mut self.bufs;
        b.sac_critic_grad(
            d,
            self.critic.output(),
            &x.y,
            &mut x.dq,
            &mut x.critic_loss,
            &mut x.q_mean,
        )?;
        self.critic.backward(b, &x.cin, &x.dq, None)?;
        self.critic_opt
            .step(b, &mut self.critic.params, &self.critic.grads)?;

        // --- Actor: J(π) = mean_b (α log π(ã|s) − min_j Q_j(s, ã)), through the updated
        // critics (as SB3); the gradient reaches ã only through the smaller critic (ties: Q_0).
        self.critic_input(b, false, Which::Pi)?;
        self.critic.forward(b, &self.bufs.cin)?;
        let x = &mut self.bufs;
        b.sac_actor_grad(
            d,
            self.critic.output(),
            &x.logp_pi,
            &x.alpha,
            &mut x.dq,
            &mut x.dlogp,
            &mut x.actor_loss,
        )?;
        // only dJ/da flows on: the critics' weight gradients are not needed here
        self.critic.backward_input(b, &x.cin, &x.dq, &mut x.dcin)?;
        let (o, cols) = (self.obs_dim, 2 * m * bs);
        b.split_cols(cols, o, a, &x.dcin, &mut x.dobs_unused, &mut x.dact_twin)?;
        b.add_halves(m * bs * a, &x.dact_twin, &mut x.dact)?;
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
        b.flush()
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

    /// The quick preset's HalfCheetah update (12 agents, [64, 64], batch 256), counted by
    /// hand: actor 17 → 64 → 64 → 12, critic 23 → 64 → 64 → 1 over 24 models.
    #[test]
    fn update_flops_count_the_shapes() {
        let config = SacConfig {
            hidden: vec![64, 64],
            batch_size: 256,
            ..SacConfig::default()
        };
        let cpu = crate::engine::CpuBackend::new();
        let seeds: Vec<u64> = (0..12).collect();
        let sac = Sac::new(&cpu, config, 17, 6, &seeds).unwrap();
        let fwd = |models: f64, layers: &[(f64, f64)]| -> (f64, f64) {
            let per: Vec<f64> = layers
                .iter()
                .map(|(i, o)| 2.0 * 256.0 * i * o * models)
                .collect();
            (per.iter().sum(), per[0])
        };
        let (fa, fa1) = fwd(12.0, &[(17.0, 64.0), (64.0, 64.0), (64.0, 12.0)]);
        let (fc, fc1) = fwd(24.0, &[(23.0, 64.0), (64.0, 64.0), (64.0, 1.0)]);
        let want = 4.0 * fa - fa1 + 6.0 * fc - fc1;
        assert_eq!(sac.update_flops(), want);
        assert!((0.5e9..0.6e9).contains(&want), "{want}");
    }
}
