//! The host loop of SFM's TD3-style learner (`sfm_td3.py`): M agents, one env per context,
//! stepped together; uniform random actions before `learning_starts`, then
//! `clip(π(s) + N(0, σ_a²), −1, 1)`; replay; `gradient_steps` SF/actor updates every
//! `train_freq` env steps through [`PolicyAgent`]. It shares SAC's env stepping, replay and
//! schedule settings (`[policy]`), so budgets match the other methods.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::algo::sac::policy::unscale;
use crate::algo::sac::replay::{ReplayBuffer, SampledBatch};
use crate::algo::sac::trainer::{EpisodeLog, RewardLog, RunningEpisode};
use crate::algo::sac::{SacConfig, SacPolicy};
use crate::data::checkpoint::{Borrowed, Checkpoint};
use crate::engine::Backend;
use crate::envs::{Env, VecEnv};
use crate::irl::learned_reward::batch_rows;
use crate::irl::protocol::expert_pool::StateNorm;

use crate::irl::method::PolicyAgent;

/// M TD3-style SFM agents and their envs (the networks live in the SFM model).
pub struct Td3Trainer {
    pub config: SacConfig,
    /// σ of the exploration noise (`sfm.action_noise`).
    pub action_noise: f32,
    pub envs: VecEnv,
    pub buffers: Vec<ReplayBuffer>,
    rngs: Vec<ChaCha8Rng>,
    ctrl_range: Vec<(f64, f64)>,
    /// Env steps taken by each agent.
    pub timesteps: usize,
    running: Vec<RunningEpisode>,
    /// Finished episodes per agent.
    pub episodes: Vec<Vec<EpisodeLog>>,
    pub last_rewards: RewardLog,
    batch: SampledBatch,
}

impl Td3Trainer {
    pub fn new(
        config: SacConfig,
        action_noise: f32,
        envs: Vec<Env>,
        seeds: &[u64],
        threads: usize,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            config.batch_size > 0 && config.train_freq > 0,
            "batch size and train freq must be positive"
        );
        let kind = envs[0].kind();
        let ctrl_range = Env::load_model(kind)?.ctrl_range();
        let envs = VecEnv::new(envs, threads)?;
        let (o, a, m) = (envs.obs_dim(), envs.act_dim(), seeds.len());
        Ok(Td3Trainer {
            buffers: (0..m)
                .map(|_| ReplayBuffer::new(o, a, config.buffer_size))
                .collect(),
            rngs: seeds
                .iter()
                .map(|&s| ChaCha8Rng::seed_from_u64(s ^ 0x7D3))
                .collect(),
            ctrl_range,
            timesteps: 0,
            running: vec![RunningEpisode::default(); m],
            episodes: vec![Vec::new(); m],
            last_rewards: RewardLog::default(),
            batch: SampledBatch::default(),
            config,
            action_noise,
            envs,
        })
    }

    pub fn models(&self) -> usize {
        self.buffers.len()
    }

    /// Actions of every agent in `[-1, 1]`, `(M, A)`: uniform before `learning_starts`, else
    /// `clip(π(s) + N(0, σ_a²), −1, 1)`.
    fn actions<B: Backend>(
        &mut self,
        b: &B,
        agent: &mut dyn PolicyAgent<B>,
        norm: &StateNorm,
    ) -> anyhow::Result<Vec<f32>> {
        let (m, a) = (self.models(), self.envs.act_dim());
        if self.timesteps < self.config.learning_starts {
            let mut out = vec![0.0f32; m * a];
            for (row, rng) in out.chunks_exact_mut(a).zip(&mut self.rngs) {
                row.iter_mut()
                    .for_each(|v| *v = rng.gen_range(-1.0f32..1.0));
            }
            return Ok(out);
        }
        let mut x = Vec::new();
        self.envs.observations(&mut x);
        let mut x: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        norm.apply(&mut x);
        let mut out = agent.act(b, &x)?;
        for (row, rng) in out.chunks_exact_mut(a).zip(&mut self.rngs) {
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
        let (m, o, a) = (self.models(), self.envs.obs_dim(), self.envs.act_dim());
        let mut obs = Vec::new();
        self.envs.observations(&mut obs);
        let actions = self.actions(b, agent, norm)?;
        let mut env_actions = actions.clone();
        for row in env_actions.chunks_exact_mut(a) {
            unscale(&self.ctrl_range, row);
        }
        let out = self.envs.step(&env_actions)?;
        for k in 0..m {
            // a finished episode was reset already: its true last observation is `final_obs`
            // (truncated → bootstrapped from it, terminated → not)
            let now = self.envs.envs()[k].obs();
            if let Some(log) = self.running[k].record(
                &mut self.buffers[k],
                &obs[k * o..(k + 1) * o],
                &actions[k * a..(k + 1) * a],
                &out.outcomes[k],
                out.final_obs[k].as_deref().unwrap_or(now),
                self.timesteps + 1,
            ) {
                self.episodes[k].push(log);
            }
        }
        self.timesteps += 1;
        let c = &self.config;
        if self.timesteps > c.learning_starts && self.timesteps.is_multiple_of(c.train_freq) {
            for _ in 0..c.gradient_steps {
                self.train_once(b, agent, norm, contexts)?;
            }
        }
        Ok(())
    }

    fn train_once<B: Backend>(
        &mut self,
        b: &B,
        agent: &mut dyn PolicyAgent<B>,
        norm: &StateNorm,
        contexts: &[(u32, u32)],
    ) -> anyhow::Result<()> {
        let (m, o, a, bs) = (
            self.models(),
            self.envs.obs_dim(),
            self.envs.act_dim(),
            self.config.batch_size,
        );
        self.batch.clear(m, bs, o, a);
        for k in 0..m {
            self.buffers[k].sample_into(&mut self.rngs[k], bs, &mut self.batch);
        }
        let rows = batch_rows(&self.batch, norm, contexts);
        let r = agent.update(b, &rows, &self.batch.actions)?;
        let mean = |v: &[f32], k: usize| v[k * bs..(k + 1) * bs].iter().sum::<f32>() / bs as f32;
        self.last_rewards = RewardLog {
            train_reward: (0..m).map(|k| mean(&r, k)).collect(),
            ground_truth_reward: (0..m).map(|k| mean(&self.batch.env_reward, k)).collect(),
        };
        Ok(())
    }

    /// Starts a fresh episode in every env, env `k` and its RNG re-seeded from `(seed, k)`
    /// (as [`crate::algo::sac::SacTrainer::restart_episodes`]), and re-seeds the agent.
    pub fn restart_episodes<B: Backend>(
        &mut self,
        agent: &mut dyn PolicyAgent<B>,
        seed: u64,
    ) -> anyhow::Result<()> {
        for k in 0..self.models() {
            let s = seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(k as u64);
            self.envs.env_mut(k).seed(s);
            self.rngs[k] = ChaCha8Rng::seed_from_u64(s ^ 0x7D3);
            self.running[k] = RunningEpisode::default();
        }
        agent.reseed(seed);
        self.envs.reset_all()?;
        Ok(())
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
            ctrl_range: self.ctrl_range.clone(),
        })
    }

    /// The step count under `prefix` into `ck`, and the replay buffers borrowed, for
    /// [`Checkpoint::save_with`] (the networks are the model's).
    pub fn save_state<'a>(&'a self, ck: &mut Checkpoint, prefix: &str) -> Vec<Borrowed<'a>> {
        let replay = ReplayBuffer::save_all(&self.buffers, ck, prefix);
        ck.meta(&format!("{prefix}timesteps"), self.timesteps);
        replay
    }

    pub fn load_state(&mut self, ck: &Checkpoint, path: &Path, prefix: &str) -> anyhow::Result<()> {
        let (o, a, cap) = (
            self.envs.obs_dim(),
            self.envs.act_dim(),
            self.config.buffer_size,
        );
        self.buffers = ReplayBuffer::load_all(ck, path, prefix, self.models(), (o, a, cap))?;
        self.timesteps = ck.get_meta(path, &format!("{prefix}timesteps"))?.parse()?;
        Ok(())
    }
}
