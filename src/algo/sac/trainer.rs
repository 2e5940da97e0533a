//! The host loop of SAC (SB3 `OffPolicyAlgorithm.learn`): M agents, one env each (one per
//! context), stepped together; uniform random actions before `learning_starts`, then the
//! stochastic policy; OU action noise; replay; `gradient_steps` batched updates every
//! `train_freq` env steps; the ground-truth return logged beside the training reward.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

use crate::engine::clock::Stamp;
use crate::engine::nn::Mlp;
use crate::engine::{Backend, PolicyDims, PolicyDraw};
use crate::envs::Env;

use super::config::SacConfig;
use super::env_loop::EnvLoop;
use super::obs_norm::ObsNorm;
use super::policy::SacPolicy;
use super::reward::RewardSource;
use super::update::{agent_seeds, unstack_params, Sac};

/// Ornstein–Uhlenbeck noise, SB3 `OrnsteinUhlenbeckActionNoise` with μ = 0:
/// `x ← x + θ (μ − x) dt + σ √dt N(0, 1)`, reset to 0 at every episode end.
#[derive(Clone, Debug)]
struct OuNoise {
    x: Vec<f64>,
    theta: f64,
    sigma: f64,
    dt: f64,
}

impl OuNoise {
    fn sample(&mut self, rng: &mut ChaCha8Rng) -> &[f64] {
        for x in &mut self.x {
            let n: f64 = rng.sample(StandardNormal);
            *x += self.theta * (0.0 - *x) * self.dt + self.sigma * self.dt.sqrt() * n;
        }
        &self.x
    }
    fn reset(&mut self) {
        self.x.iter_mut().for_each(|x| *x = 0.0);
    }
}

/// M SAC agents and their envs.
pub struct SacTrainer<B: Backend> {
    pub sac: Sac<B>,
    /// The envs, replay buffers, host RNGs, episode logs and phase times.
    pub env_loop: EnvLoop,
    pub obs_norm: Vec<ObsNorm>,
    noise: Vec<OuNoise>,
    /// Noise seed of each agent's acting draws, `(M,)`.
    act_seeds: B::Idx,
    /// The actor at batch 1 for acting (parameters copied from `sac.actor` each step).
    acting: Mlp<B>,
    act_in: B::Buf,
    /// The draw of each agent's action `(M, A)`, its noise `(M, A)` and log π `(M,)`: only
    /// the actions are read back.
    act_out: B::Buf,
    act_noise: B::Buf,
    act_logp: B::Buf,
}

impl<B: Backend> SacTrainer<B> {
    /// Agent `m` runs `envs[m]` and is seeded by `seeds[m]` alone (networks, noise, replay
    /// sampling), so a batch of agents reproduces each agent trained alone.
    pub fn new(
        b: &B,
        config: SacConfig,
        envs: Vec<Env>,
        seeds: &[u64],
        threads: usize,
    ) -> anyhow::Result<Self> {
        let rng_seeds: Vec<u64> = seeds.iter().map(|&s| agent_seeds(s).0 ^ 0x5AC).collect();
        let env_loop = EnvLoop::new(envs, threads, &config, &rng_seeds)?;
        let envs = &env_loop.envs;
        let (o, a, m) = (envs.obs_dim(), envs.act_dim(), seeds.len());
        let sac = Sac::new(b, config.clone(), o, a, seeds)?;
        let acting_spec = Sac::<B>::actor_spec(&config, m, o, a);
        let acting = Mlp::with_params(
            b,
            acting_spec.clone(),
            1,
            b.zeros(acting_spec.param_count())?,
        )?;
        let mut obs_norm: Vec<ObsNorm> = (0..m)
            .map(|_| ObsNorm::new(o, config.clip_obs, config.normalize_obs))
            .collect();
        for (n, e) in obs_norm.iter_mut().zip(envs.envs()) {
            n.update(e.obs()); // VecNormalize also counts the first reset observation
        }
        let noise = OuNoise {
            x: vec![0.0; a],
            theta: config.ou_theta,
            sigma: config.ou_sigma,
            dt: config.ou_dt,
        };
        Ok(SacTrainer {
            obs_norm,
            noise: vec![noise; m],
            act_seeds: b.upload_u32(
                &seeds
                    .iter()
                    .map(|&s| agent_seeds(s).2 ^ 0xA5A5_A5A5)
                    .collect::<Vec<_>>(),
            )?,
            act_in: b.zeros(m * o)?,
            act_out: b.zeros(m * a)?,
            act_noise: b.zeros(m * a)?,
            act_logp: b.zeros(m)?,
            acting,
            sac,
            env_loop,
        })
    }

    pub fn models(&self) -> usize {
        self.sac.models
    }

    /// Actions of every agent in `[-1, 1]`, `(M, A)`: uniform before `learning_starts`, else
    /// `a ~ π(·|s)`; then `clip(a + OU noise, −1, 1)` (SB3 `_sample_action`).
    fn actions(&mut self, b: &B) -> anyhow::Result<Vec<f32>> {
        let (m, o, a) = (self.models(), self.sac.obs_dim, self.sac.act_dim);
        let mut out;
        if self.env_loop.warming_up(&self.sac.config) {
            out = self.env_loop.uniform_actions();
        } else {
            let mut x = vec![0.0f32; m * o];
            for (k, e) in self.env_loop.envs.envs().iter().enumerate() {
                self.obs_norm[k]
                    .normalize_into(e.obs().iter().copied(), &mut x[k * o..(k + 1) * o]);
            }
            b.write(&mut self.act_in, &x)?;
            let n = b.len(&self.sac.actor.params);
            b.copy(&self.sac.actor.params, 0, &mut self.acting.params, 0, n)?;
            self.acting.forward(b, &self.act_in)?;
            let d = PolicyDims {
                models: m,
                batch: 1,
                act_dim: a,
            };
            let draw = PolicyDraw {
                counter: self.env_loop.timesteps as u32,
                deterministic: false,
            };
            b.policy_sample(
                d,
                draw,
                &self.act_seeds,
                self.acting.output(),
                &mut self.act_out,
                &mut self.act_noise,
                &mut self.act_logp,
            )?;
            out = b.read(&self.act_out)?; // (M, A): the only readback of a step
        }
        if self.sac.config.ou_sigma > 0.0 {
            for k in 0..m {
                let n = self.noise[k].sample(&mut self.env_loop.rngs[k]);
                for (v, &e) in out[k * a..(k + 1) * a].iter_mut().zip(n) {
                    *v = (*v + e as f32).clamp(-1.0, 1.0);
                }
            }
        }
        Ok(out)
    }

    /// One env step of every agent, then (past `learning_starts`, every `train_freq` steps)
    /// `gradient_steps` updates on batches labelled by `reward`.
    pub fn step(&mut self, b: &B, reward: &mut dyn RewardSource) -> anyhow::Result<()> {
        let start = Stamp::now();
        let actions = self.actions(b)?;
        self.env_loop.times.add("act", start);
        let ended = self.env_loop.step(&actions)?;
        let start = Stamp::now();
        for (k, &ended) in ended.iter().enumerate() {
            if ended {
                self.noise[k].reset();
            }
            self.obs_norm[k].update(self.env_loop.envs.envs()[k].obs());
        }
        self.env_loop.times.add("replay push", start);
        if self.env_loop.update_due(&self.sac.config) {
            for _ in 0..self.sac.config.gradient_steps {
                self.train_once(b, reward)?;
            }
        }
        Ok(())
    }

    /// Samples B transitions per agent, relabels them, normalises and runs one update.
    fn train_once(&mut self, b: &B, reward: &mut dyn RewardSource) -> anyhow::Result<()> {
        let (m, o, bs) = (self.models(), self.sac.obs_dim, self.sac.config.batch_size);
        self.env_loop.sample(bs);
        let batch = &self.env_loop.batch;
        let times = &mut self.env_loop.times;
        let start = Stamp::now();
        let mut r = vec![0.0f32; m * bs];
        reward.relabel(batch, &mut r)?;
        times.add("relabel", start);
        let start = Stamp::now();
        let mut obs = vec![0.0f32; m * bs * o];
        let mut next = vec![0.0f32; m * bs * o];
        // agent k's rows with its own statistics, agents in parallel (the same bits)
        let per_agent = bs * o;
        let norms = &self.obs_norm;
        obs.par_chunks_mut(per_agent)
            .zip(next.par_chunks_mut(per_agent))
            .enumerate()
            .for_each(|(k, (ob, nx))| {
                let (n, rows) = (&norms[k], k * per_agent..(k + 1) * per_agent);
                let sd = n.std();
                n.normalize_rows(&sd, &batch.obs[rows.clone()], ob);
                n.normalize_rows(&sd, &batch.next_obs[rows], nx);
            });
        times.add("replay sample", start);
        let start = Stamp::now();
        self.sac
            .update(b, &obs, &batch.actions, &next, &r, &batch.terminated)?;
        times.add("sac update", start);
        self.env_loop.log_rewards(&r);
        Ok(())
    }

    /// Runs `steps` env steps per agent, calling `on_step` after each (progress, logging).
    pub fn train(
        &mut self,
        b: &B,
        steps: usize,
        reward: &mut dyn RewardSource,
        on_step: &mut dyn FnMut(&Self),
    ) -> anyhow::Result<()> {
        for _ in 0..steps {
            self.step(b, reward)?;
            on_step(self);
        }
        Ok(())
    }

    /// Starts a fresh episode in every env, with env `k` and its host RNG re-seeded from
    /// `(seed, k)`: everything the next steps draw then follows from `seed` and the saved
    /// state alone, so a run resumed from a checkpoint taken here continues identically.
    /// Unfinished episodes are dropped from the logs (their transitions stay in replay).
    pub fn restart_episodes(&mut self, seed: u64) -> anyhow::Result<()> {
        self.env_loop.restart_episodes(seed, 0x5AC)?;
        self.noise.iter_mut().for_each(OuNoise::reset);
        for (n, e) in self.obs_norm.iter_mut().zip(self.env_loop.envs.envs()) {
            n.update(e.obs());
        }
        Ok(())
    }

    /// Agent `m`'s deterministic policy, with a copy of its parameters and statistics.
    pub fn policy(&self, b: &B, m: usize) -> anyhow::Result<SacPolicy> {
        let (o, a) = (self.sac.obs_dim, self.sac.act_dim);
        let spec = Sac::<B>::actor_spec(&self.sac.config, 1, o, a);
        let all = b.read(&self.sac.actor.params)?;
        Ok(SacPolicy {
            params: unstack_params(&spec, self.models(), &all, m),
            spec,
            obs_norm: self.obs_norm[m].clone(),
            ctrl_range: self.env_loop.ctrl_range().to_vec(),
        })
    }
}
