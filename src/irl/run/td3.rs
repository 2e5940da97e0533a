//! The host loop of SFM's TD3-style learner (`sfm_td3.py`): M agents, one env per context,
//! stepped together; uniform random actions before `learning_starts`, then
//! `clip(π(s) + N(0, σ_a²), −1, 1)`; replay; `gradient_steps` SF/actor updates every
//! `train_freq` env steps through [`PolicyAgent`]. It shares SAC's env stepping, replay and
//! schedule settings (`[policy]`), so budgets match the other methods.

use rand::Rng;
use rand_distr::StandardNormal;

use crate::algo::sac::{EnvLoop, SacConfig, SacPolicy};
use crate::data::checkpoint::{Borrowed, Checkpoint};
use crate::engine::Backend;
use crate::envs::Env;
use crate::irl::learned_reward::batch_rows;
use crate::irl::protocol::expert_pool::StateNorm;

use crate::irl::method::PolicyAgent;

/// M TD3-style SFM agents and their envs (the networks live in the SFM model).
pub struct Td3Trainer {
    pub config: SacConfig,
    /// σ of the exploration noise (`sfm.action_noise`).
    pub action_noise: f32,
    /// The envs, replay buffers, host RNGs and episode logs.
    pub env_loop: EnvLoop,
}

impl Td3Trainer {
    pub fn new(
        config: SacConfig,
        action_noise: f32,
        envs: Vec<Env>,
        seeds: &[u64],
        threads: usize,
    ) -> anyhow::Result<Self> {
        let rng_seeds: Vec<u64> = seeds.iter().map(|&s| s ^ 0x7D3).collect();
        Ok(Td3Trainer {
            env_loop: EnvLoop::new(envs, threads, &config, &rng_seeds)?,
            config,
            action_noise,
        })
    }

    pub fn models(&self) -> usize {
        self.env_loop.models()
    }

    /// Actions of every agent in `[-1, 1]`, `(M, A)`: uniform before `learning_starts`, else
    /// `clip(π(s) + N(0, σ_a²), −1, 1)`.
    fn actions<B: Backend>(
        &mut self,
        b: &B,
        agent: &mut dyn PolicyAgent<B>,
        norm: &StateNorm,
    ) -> anyhow::Result<Vec<f32>> {
        let el = &mut self.env_loop;
        if el.warming_up(&self.config) {
            return Ok(el.uniform_actions());
        }
        let mut x = Vec::new();
        el.envs.observations(&mut x);
        let mut x: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        norm.apply(&mut x);
        let mut out = agent.act(b, &x)?;
        for (row, rng) in out.chunks_exact_mut(el.envs.act_dim()).zip(&mut el.rngs) {
            for v in row {
                let n: f32 = rng.sample(StandardNormal);
                *v = (*v + self.action_noise * n).clamp(-1.0, 1.0);
            }
        }
        Ok(out)
    }

    /// One env step of every agent, then (past `learning_starts`, every `train_freq` steps)
    /// `gradient_steps` updates. `contexts[m]` = (dynamics id, goal id) of agent m.
    pub fn step<B: Backend>(
        &mut self,
        b: &B,
        agent: &mut dyn PolicyAgent<B>,
        norm: &StateNorm,
        contexts: &[(u32, u32)],
    ) -> anyhow::Result<()> {
        let actions = self.actions(b, agent, norm)?;
        self.env_loop.step(&actions)?;
        if self.env_loop.update_due(&self.config) {
            for _ in 0..self.config.gradient_steps {
                self.env_loop.sample(self.config.batch_size);
                let batch = &self.env_loop.batch;
                let rows = batch_rows(batch, norm, contexts);
                let r = agent.update(b, &rows, &batch.actions)?;
                self.env_loop.log_rewards(&r);
            }
        }
        Ok(())
    }

    /// Starts a fresh episode in every env, env `k` and its RNG re-seeded from `(seed, k)`
    /// (as [`crate::algo::sac::SacTrainer::restart_episodes`]), and re-seeds the agent.
    pub fn restart_episodes<B: Backend>(
        &mut self,
        agent: &mut dyn PolicyAgent<B>,
        seed: u64,
    ) -> anyhow::Result<()> {
        agent.reseed(seed);
        self.env_loop.restart_episodes(seed, 0x7D3)
    }

    /// Agent `m`'s deterministic policy.
    pub fn policy<B: Backend>(
        &self,
        b: &B,
        agent: &dyn PolicyAgent<B>,
        m: usize,
    ) -> anyhow::Result<SacPolicy> {
        let (spec, params, obs_norm) = agent.policy(b, m)?;
        Ok(SacPolicy {
            spec,
            params,
            obs_norm,
            ctrl_range: self.env_loop.ctrl_range().to_vec(),
        })
    }

    /// The step count under `prefix` into `ck`, and the replay buffers borrowed, for
    /// [`Checkpoint::save_with`] (the networks are the model's).
    pub fn save_state<'a>(&'a self, ck: &mut Checkpoint, prefix: &str) -> Vec<Borrowed<'a>> {
        self.env_loop.save_state(ck, prefix)
    }

    pub fn load_state(&mut self, ck: &Checkpoint, prefix: &str) -> anyhow::Result<()> {
        self.env_loop
            .load_state(ck, prefix, self.config.buffer_size)
    }
}
