//! The env side of an off-policy loop, shared by SAC's ([`super::trainer::SacTrainer`]) and
//! SFM's TD3-style learner: M agents, one env each, stepped together into their own replay
//! buffers; uniform warm-up actions; the training schedule; episode logs; replay sampling;
//! the replay and step count in checkpoints. What an agent acts with and learns from is the
//! caller's.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::algo::phase_times::PhaseTimes;
use crate::data::checkpoint::{Borrowed, Checkpoint};
use crate::engine::clock::Stamp;
use crate::envs::{Env, StepOutcome, VecEnv};

use super::config::SacConfig;
use super::policy::unscale;
use super::replay::{ReplayBuffer, SampledBatch, Transition};

/// One finished episode of one agent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeLog {
    /// Env steps of this agent when the episode ended.
    pub timestep: usize,
    /// Ground-truth (env) return.
    pub ground_truth_return: f64,
    pub length: usize,
    pub truncated: bool,
}

/// One agent's episode in progress: its ground-truth return and length so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunningEpisode {
    ret: f64,
    len: usize,
}

impl RunningEpisode {
    /// Stores the episode's next step in `replay` and counts it. `next_obs` is the
    /// observation the step led to (for a finished episode, which the env has reset already,
    /// the one that ended it); truncated → stored as s′ and bootstrapped, terminated → d = 1,
    /// no bootstrap. At the episode's end returns its log (`timestep`: the agent's env steps
    /// with this one) and begins the next.
    pub fn record(
        &mut self,
        replay: &mut ReplayBuffer,
        obs: &[f64],
        action: &[f32],
        outcome: &StepOutcome,
        next_obs: &[f64],
        timestep: usize,
    ) -> Option<EpisodeLog> {
        replay.push(&Transition {
            obs,
            action,
            reward: outcome.reward,
            next_obs,
            terminated: outcome.terminated,
            truncated: outcome.truncated && !outcome.terminated,
            next_phase: crate::envs::phase_of_step(self.len + 1),
        });
        self.ret += outcome.reward;
        self.len += 1;
        if !(outcome.terminated || outcome.truncated) {
            return None;
        }
        let log = EpisodeLog {
            timestep,
            ground_truth_return: self.ret,
            length: self.len,
            truncated: !outcome.terminated,
        };
        *self = RunningEpisode::default();
        Some(log)
    }
}

/// Means of the last update's sampled batch, per agent: the reward trained on next to the
/// env's ground-truth reward (they differ when a learned reward relabels the batch).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RewardLog {
    pub train_reward: Vec<f32>,
    pub ground_truth_reward: Vec<f32>,
}

/// M agents' envs, replay buffers, host RNGs and episode logs.
pub struct EnvLoop {
    pub envs: VecEnv,
    pub buffers: Vec<ReplayBuffer>,
    /// Agent k's host RNG: its warm-up actions, replay samples and (the caller's) action
    /// noise, in the order they are drawn.
    pub rngs: Vec<ChaCha8Rng>,
    ctrl_range: Vec<(f64, f64)>,
    /// Env steps taken by each agent.
    pub timesteps: usize,
    running: Vec<RunningEpisode>,
    /// Finished episodes per agent.
    pub episodes: Vec<Vec<EpisodeLog>>,
    pub last_rewards: RewardLog,
    /// The last [`EnvLoop::sample`]: `B` transitions of every agent, agent after agent.
    pub batch: SampledBatch,
    /// Wall time of the loop by phase since the caller last took it (`timings.csv`).
    pub times: PhaseTimes,
    /// Each agent's rows of the last [`EnvLoop::sample`], drawn in parallel.
    parts: Vec<SampledBatch>,
}

impl EnvLoop {
    /// Agent k steps `envs[k]` on `threads` workers, into a replay buffer of
    /// `config.buffer_size`; `rng_seeds[k]` seeds its host RNG.
    pub fn new(
        envs: Vec<Env>,
        threads: usize,
        config: &SacConfig,
        rng_seeds: &[u64],
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            config.batch_size > 0 && config.train_freq > 0,
            "batch size and train freq must be positive"
        );
        anyhow::ensure!(
            envs.len() == rng_seeds.len(),
            "{} envs but {} seeds",
            envs.len(),
            rng_seeds.len()
        );
        let ctrl_range = Env::load_model(envs[0].kind())?.ctrl_range();
        let envs = VecEnv::new(envs, threads)?;
        let (o, a, m) = (envs.obs_dim(), envs.act_dim(), rng_seeds.len());
        Ok(EnvLoop {
            buffers: (0..m)
                .map(|_| ReplayBuffer::new(o, a, config.buffer_size))
                .collect(),
            rngs: rng_seeds
                .iter()
                .map(|&s| ChaCha8Rng::seed_from_u64(s))
                .collect(),
            ctrl_range,
            timesteps: 0,
            running: vec![RunningEpisode::default(); m],
            episodes: vec![Vec::new(); m],
            last_rewards: RewardLog::default(),
            batch: SampledBatch::default(),
            times: PhaseTimes::default(),
            parts: vec![SampledBatch::default(); m],
            envs,
        })
    }

    pub fn models(&self) -> usize {
        self.buffers.len()
    }

    /// The actuators' control ranges, which map an action in `[-1, 1]` onto the env's.
    pub fn ctrl_range(&self) -> &[(f64, f64)] {
        &self.ctrl_range
    }

    /// Whether the warm-up (`learning_starts` env steps of uniform actions) is still on.
    pub fn warming_up(&self, config: &SacConfig) -> bool {
        self.timesteps < config.learning_starts
    }

    /// Uniform actions in `[-1, 1]`, `(M, A)`: row k from agent k's RNG.
    pub fn uniform_actions(&mut self) -> Vec<f32> {
        let a = self.envs.act_dim();
        let mut out = vec![0.0f32; self.models() * a];
        for (row, rng) in out.chunks_exact_mut(a).zip(&mut self.rngs) {
            row.iter_mut()
                .for_each(|v| *v = rng.gen_range(-1.0f32..1.0));
        }
        out
    }

    /// Steps every env with `actions` `(M, A)` in `[-1, 1]` (scaled onto the control
    /// ranges), stores each agent's transition and counts the step; a finished episode goes
    /// into [`EnvLoop::episodes`]. `(M,)`: whether agent k's episode ended.
    pub fn step(&mut self, actions: &[f32]) -> anyhow::Result<Vec<bool>> {
        let (m, o, a) = (self.models(), self.envs.obs_dim(), self.envs.act_dim());
        let start = Stamp::now();
        let mut obs = Vec::new();
        self.envs.observations(&mut obs);
        let mut env_actions = actions.to_vec();
        for row in env_actions.chunks_exact_mut(a) {
            unscale(&self.ctrl_range, row);
        }
        self.times.add("act", start);
        let start = Stamp::now();
        let out = self.envs.step(&env_actions)?;
        self.times.add("env step", start);
        let start = Stamp::now();
        let mut ended = vec![false; m];
        for k in 0..m {
            // A finished episode was reset already: its true last observation is
            // `final_obs` (truncated → bootstrapped from it, terminated → not).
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
                ended[k] = true;
            }
        }
        self.timesteps += 1;
        self.times.add("replay push", start);
        Ok(ended)
    }

    /// Whether this step is followed by `gradient_steps` updates: past `learning_starts`,
    /// every `train_freq` env steps.
    pub fn update_due(&self, config: &SacConfig) -> bool {
        self.timesteps > config.learning_starts && self.timesteps.is_multiple_of(config.train_freq)
    }

    /// `B` transitions of every agent from its own buffer and RNG into
    /// [`EnvLoop::batch`].
    pub fn sample(&mut self, batch_size: usize) {
        let start = Stamp::now();
        let (m, o, a) = (self.models(), self.envs.obs_dim(), self.envs.act_dim());
        // each agent from its own buffer and RNG, agents in parallel (the same draws), then
        // its rows after the agent before's
        self.parts
            .par_iter_mut()
            .zip(&self.buffers)
            .zip(self.rngs.par_iter_mut())
            .for_each(|((part, buffer), rng)| {
                part.clear(1, batch_size, o, a);
                buffer.sample_into(rng, batch_size, part);
            });
        self.batch.clear(m, batch_size, o, a);
        for part in &self.parts {
            self.batch.append(part);
        }
        self.times.add("replay sample", start);
    }

    /// [`EnvLoop::last_rewards`] from the rewards `r` `(M, B)` the last batch trained on.
    pub fn log_rewards(&mut self, r: &[f32]) {
        let m = self.models();
        let bs = r.len() / m;
        let mean = |v: &[f32], k: usize| v[k * bs..(k + 1) * bs].iter().sum::<f32>() / bs as f32;
        self.last_rewards = RewardLog {
            train_reward: (0..m).map(|k| mean(r, k)).collect(),
            ground_truth_reward: (0..m).map(|k| mean(&self.batch.env_reward, k)).collect(),
        };
    }

    /// Starts a fresh episode in every env, env k re-seeded from `(seed, k)` and its host
    /// RNG from that seed `^ rng_salt`: everything the next steps draw then follows from
    /// `seed` and the saved state alone, so a run resumed from a checkpoint taken here
    /// continues identically. Unfinished episodes are dropped from the logs (their
    /// transitions stay in replay).
    pub fn restart_episodes(&mut self, seed: u64, rng_salt: u64) -> anyhow::Result<()> {
        for k in 0..self.models() {
            let s = seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(k as u64);
            self.envs.env_mut(k).seed(s);
            self.rngs[k] = ChaCha8Rng::seed_from_u64(s ^ rng_salt);
            self.running[k] = RunningEpisode::default();
        }
        self.envs.reset_all()?;
        Ok(())
    }

    /// The step count under `prefix` into `ck`, and the replay buffers borrowed, for
    /// [`Checkpoint::save_with`].
    pub fn save_state<'a>(&'a self, ck: &mut Checkpoint, prefix: &str) -> Vec<Borrowed<'a>> {
        let replay = ReplayBuffer::save_all(&self.buffers, ck, prefix);
        ck.meta(&format!("{prefix}timesteps"), self.timesteps);
        replay
    }

    /// Restores what [`EnvLoop::save_state`] wrote, into buffers of `buffer_size`.
    pub fn load_state(
        &mut self,
        ck: &Checkpoint,
        prefix: &str,
        buffer_size: usize,
    ) -> anyhow::Result<()> {
        let (o, a) = (self.envs.obs_dim(), self.envs.act_dim());
        self.buffers = ReplayBuffer::load_all(ck, prefix, self.models(), (o, a, buffer_size))?;
        self.timesteps = ck.get_meta(&format!("{prefix}timesteps"))?.parse()?;
        Ok(())
    }
}
