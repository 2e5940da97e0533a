//! The host loop of SAC (SB3 `OffPolicyAlgorithm.learn`): M agents, one env each (one per
//! context), stepped together; uniform random actions before `learning_starts`, then the
//! stochastic policy; OU action noise; replay; `gradient_steps` batched updates every
//! `train_freq` env steps; the ground-truth return logged beside the training reward.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::algo::phase_times::PhaseTimes;
use crate::engine::nn::Mlp;
use crate::engine::{Backend, PolicyDims, PolicyDraw};
use crate::envs::{Env, StepOutcome, VecEnv};

use super::config::SacConfig;
use super::obs_norm::ObsNorm;
use super::policy::{unscale, SacPolicy};
use super::replay::{ReplayBuffer, SampledBatch, Transition};
use super::reward::RewardSource;
use super::update::{agent_seeds, unstack_params, Sac};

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
    pub envs: VecEnv,
    pub buffers: Vec<ReplayBuffer>,
    pub obs_norm: Vec<ObsNorm>,
    rngs: Vec<ChaCha8Rng>,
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
    ctrl_range: Vec<(f64, f64)>,
    /// Env steps taken by each agent.
    pub timesteps: usize,
    running: Vec<RunningEpisode>,
    /// Finished episodes per agent.
    pub episodes: Vec<Vec<EpisodeLog>>,
    pub last_rewards: RewardLog,
    batch: SampledBatch,
    /// Wall time of `step` by phase since the caller last took it (`timings.csv`).
    pub times: PhaseTimes,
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
        anyhow::ensure!(
            envs.len() == seeds.len(),
            "{} envs but {} seeds",
            envs.len(),
            seeds.len()
        );
        anyhow::ensure!(
            config.batch_size > 0 && config.train_freq > 0,
            "batch size and train freq must be positive"
        );
        let kind = envs[0].kind();
        let ctrl_range = Env::load_model(kind)?.ctrl_range();
        let envs = VecEnv::new(envs, threads)?;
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
            buffers: (0..m)
                .map(|_| ReplayBuffer::new(o, a, config.buffer_size))
                .collect(),
            obs_norm,
            rngs: seeds
                .iter()
                .map(|&s| ChaCha8Rng::seed_from_u64(agent_seeds(s).0 ^ 0x5AC))
                .collect(),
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
            ctrl_range,
            timesteps: 0,
            running: vec![RunningEpisode::default(); m],
            episodes: vec![Vec::new(); m],
            last_rewards: RewardLog::default(),
            batch: SampledBatch::default(),
            times: PhaseTimes::default(),
            sac,
            envs,
        })
    }

    pub fn models(&self) -> usize {
        self.sac.models
    }

    /// Actions of every agent in `[-1, 1]`, `(M, A)`: uniform before `learning_starts`, else
    /// `a ~ π(·|s)`; then `clip(a + OU noise, −1, 1)` (SB3 `_sample_action`).
    fn actions(&mut self, b: &B) -> anyhow::Result<Vec<f32>> {
        let (m, o, a) = (self.models(), self.sac.obs_dim, self.sac.act_dim);
        let mut out = vec![0.0f32; m * a];
        if self.timesteps < self.sac.config.learning_starts {
            for (row, rng) in out.chunks_exact_mut(a).zip(&mut self.rngs) {
                row.iter_mut()
                    .for_each(|v| *v = rng.gen_range(-1.0f32..1.0));
            }
        } else {
            let mut x = vec![0.0f32; m * o];
            for (k, e) in self.envs.envs().iter().enumerate() {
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
                counter: self.timesteps as u32,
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
                let n = self.noise[k].sample(&mut self.rngs[k]);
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
        let (m, a) = (self.models(), self.sac.act_dim);
        let start = Instant::now();
        let mut obs = Vec::new();
        self.envs.observations(&mut obs);
        let actions = self.actions(b)?;
        let mut env_actions = actions.clone();
        for row in env_actions.chunks_exact_mut(a) {
            unscale(&self.ctrl_range, row);
        }
        self.times.add("act", start);
        let start = Instant::now();
        let out = self.envs.step(&env_actions)?;
        self.times.add("env step", start);
        let start = Instant::now();
        let o = self.sac.obs_dim;
        for k in 0..m {
            // A finished episode was reset already: its true last observation is `final_obs`.
            let now = self.envs.envs()[k].obs();
            let next = out.final_obs[k].as_deref().unwrap_or(now);
            if let Some(log) = self.running[k].record(
                &mut self.buffers[k],
                &obs[k * o..(k + 1) * o],
                &actions[k * a..(k + 1) * a],
                &out.outcomes[k],
                next,
                self.timesteps + 1,
            ) {
                self.episodes[k].push(log);
                self.noise[k].reset();
            }
            self.obs_norm[k].update(now);
        }
        self.timesteps += 1;
        self.times.add("replay push", start);
        let c = &self.sac.config;
        let (starts, freq, grad_steps) = (c.learning_starts, c.train_freq, c.gradient_steps);
        if self.timesteps > starts && self.timesteps.is_multiple_of(freq) {
            for _ in 0..grad_steps {
                self.train_once(b, reward)?;
            }
        }
        Ok(())
    }

    /// Samples B transitions per agent, relabels them, normalises and runs one update.
    fn train_once(&mut self, b: &B, reward: &mut dyn RewardSource) -> anyhow::Result<()> {
        let (m, o, a, bs) = (
            self.models(),
            self.sac.obs_dim,
            self.sac.act_dim,
            self.sac.config.batch_size,
        );
        let start = Instant::now();
        self.batch.clear(m, bs, o, a);
        for k in 0..m {
            self.buffers[k].sample_into(&mut self.rngs[k], bs, &mut self.batch);
        }
        self.times.add("replay sample", start);
        let start = Instant::now();
        let mut r = vec![0.0f32; m * bs];
        reward.relabel(&self.batch, &mut r)?;
        self.times.add("relabel", start);
        let start = Instant::now();
        let mut obs = vec![0.0f32; m * bs * o];
        let mut next = vec![0.0f32; m * bs * o];
        for i in 0..m * bs {
            let n = &self.obs_norm[i / bs];
            let rows = i * o..(i + 1) * o;
            n.normalize_into(
                self.batch.obs[rows.clone()].iter().map(|&x| x as f64),
                &mut obs[rows.clone()],
            );
            n.normalize_into(
                self.batch.next_obs[rows.clone()].iter().map(|&x| x as f64),
                &mut next[rows],
            );
        }
        self.times.add("replay sample", start);
        let start = Instant::now();
        self.sac.update(
            b,
            &obs,
            &self.batch.actions,
            &next,
            &r,
            &self.batch.terminated,
        )?;
        self.times.add("sac update", start);
        let mean = |v: &[f32], k: usize| v[k * bs..(k + 1) * bs].iter().sum::<f32>() / bs as f32;
        self.last_rewards = RewardLog {
            train_reward: (0..m).map(|k| mean(&r, k)).collect(),
            ground_truth_reward: (0..m).map(|k| mean(&self.batch.env_reward, k)).collect(),
        };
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
        for k in 0..self.models() {
            let s = seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(k as u64);
            self.envs.env_mut(k).seed(s);
            self.rngs[k] = ChaCha8Rng::seed_from_u64(s ^ 0x5AC);
            self.noise[k].reset();
            self.running[k] = RunningEpisode::default();
        }
        self.envs.reset_all()?;
        for (n, e) in self.obs_norm.iter_mut().zip(self.envs.envs()) {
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
            ctrl_range: self.ctrl_range.clone(),
        })
    }
}
