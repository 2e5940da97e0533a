//! Augmented Random Search (ARS V2-t, Mania et al. 2018, "Simple random search provides a
//! competitive approach to reinforcement learning", Alg. 2) with linear policies: the cheap
//! CPU expert trainer behind `contrairl-gpu expert --algo ars`.
//!
//! Each iteration samples N directions δ_i, runs the policy with weights W ± ν δ_i, keeps the
//! b directions with the best max(r+, r−), and steps W += α / (b σ_R) Σ (r+ − r−) δ_i, σ_R the
//! std of those 2b returns. States are normalised by running statistics of every state seen.
//! Rollouts run in parallel; each draws its reset seed from (seed, iteration, direction, sign),
//! so a run is identical whatever the thread count.

use super::normalizer::RunningStats;
use crate::data::checkpoint::{Checkpoint, CheckpointError, Tensor};
use crate::envs::{Env, EnvError, EnvKind};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

/// ARS hyperparameters (defaults per env from the ARS paper's Table 9, V2-t, except Swimmer:
/// its ν = 0.01 with N = 1 stalled near return 37 here within 1M steps, while N = 8, b = 4,
/// ν = 0.03 reached 353 in 0.6M steps).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ArsConfig {
    /// Directions sampled per iteration (N).
    pub directions: usize,
    /// Best directions used in the update (b ≤ N).
    pub top: usize,
    /// Step size α.
    pub step_size: f64,
    /// Exploration noise ν.
    pub noise: f64,
    /// Episodes per perturbed policy, each from its own reset, their returns averaged (the
    /// ARS paper uses 1). More of them rank a direction by its mean over initial states, not
    /// by one lucky start: a linear policy with few actuators can swim either way depending
    /// on the start (Swimmer's joint-2/forward).
    #[serde(default = "one_rollout")]
    pub rollouts: usize,
    /// Subtracted from each step's reward while training (the paper removes the alive bonus
    /// of Ant/Walker2d so that standing still is not a local optimum); evaluation uses the true reward.
    pub survival_shift: f64,
}

fn one_rollout() -> usize {
    1
}

impl ArsConfig {
    pub fn for_env(kind: EnvKind) -> Self {
        let (directions, top, step_size, noise, survival_shift) = match kind {
            EnvKind::Swimmer => (8, 4, 0.02, 0.03, 0.0),
            EnvKind::HalfCheetah => (32, 4, 0.02, 0.03, 0.0),
            EnvKind::Walker2d => (40, 30, 0.03, 0.025, 1.0),
            EnvKind::Ant => (60, 20, 0.015, 0.025, 1.0),
            EnvKind::InvertedPendulum => (4, 2, 0.02, 0.03, 0.0),
        };
        ArsConfig {
            directions,
            top,
            step_size,
            noise,
            rollouts: 1,
            survival_shift,
        }
    }
}

/// A linear policy on normalised observations: a = clip(W (s − μ) / σ, −1, 1).
#[derive(Clone, Debug, PartialEq)]
pub struct LinearPolicy {
    pub obs_dim: usize,
    pub act_dim: usize,
    /// (act_dim, obs_dim) row-major.
    pub weights: Vec<f64>,
    pub obs_mean: Vec<f64>,
    pub obs_std: Vec<f64>,
}

const MIN_OBS_STD: f64 = 1e-2;

impl LinearPolicy {
    pub fn zeros(kind: EnvKind) -> Self {
        let (o, a) = (kind.obs_dim(), kind.action_dim());
        LinearPolicy {
            obs_dim: o,
            act_dim: a,
            weights: vec![0.0; o * a],
            obs_mean: vec![0.0; o],
            obs_std: vec![1.0; o],
        }
    }

    /// Writes the action for `obs` into `out`, with weights `w` (the policy's own or perturbed).
    fn act_with(&self, w: &[f64], obs: &[f64], norm: &mut [f64], out: &mut [f32]) {
        for ((n, x), (m, s)) in norm
            .iter_mut()
            .zip(obs)
            .zip(self.obs_mean.iter().zip(&self.obs_std))
        {
            *n = (x - m) / s;
        }
        for (a, row) in out.iter_mut().zip(w.chunks_exact(self.obs_dim)) {
            let v: f64 = row.iter().zip(norm.iter()).map(|(w, x)| w * x).sum();
            *a = v.clamp(-1.0, 1.0) as f32;
        }
    }

    /// The deterministic action for `obs`.
    pub fn act(&self, obs: &[f64], out: &mut [f32]) {
        let mut norm = vec![0.0; self.obs_dim];
        self.act_with(&self.weights, obs, &mut norm, out);
    }

    pub fn to_checkpoint(&self) -> Checkpoint {
        let mut ck = Checkpoint::default();
        ck.insert(
            "weights",
            Tensor::f64(&[self.act_dim, self.obs_dim], self.weights.clone()),
        );
        ck.insert(
            "obs_mean",
            Tensor::f64(&[self.obs_dim], self.obs_mean.clone()),
        );
        ck.insert(
            "obs_std",
            Tensor::f64(&[self.obs_dim], self.obs_std.clone()),
        );
        ck.meta("policy", "linear");
        ck
    }

    pub fn from_checkpoint(ck: &Checkpoint, kind: EnvKind) -> Result<Self, CheckpointError> {
        let (o, a) = (kind.obs_dim(), kind.action_dim());
        Ok(LinearPolicy {
            obs_dim: o,
            act_dim: a,
            weights: ck.tensor("weights", &[a, o])?.to_vec(),
            obs_mean: ck.tensor("obs_mean", &[o])?.to_vec(),
            obs_std: ck.tensor("obs_std", &[o])?.to_vec(),
        })
    }
}

/// Result of one rollout.
struct Rollout {
    /// Return under the training reward (true reward minus the survival shift).
    shifted_return: f64,
    stats: RunningStats,
    steps: usize,
}

/// Runs one episode of `policy` with weights `w` on a fresh reset of `env`.
fn rollout(
    env: &mut Env,
    policy: &LinearPolicy,
    w: &[f64],
    shift: f64,
) -> Result<Rollout, EnvError> {
    env.reset()?;
    let mut stats = RunningStats::new(policy.obs_dim);
    let mut norm = vec![0.0; policy.obs_dim];
    let mut action = vec![0.0f32; policy.act_dim];
    let (mut ret, mut steps) = (0.0, 0);
    loop {
        stats.push(env.obs());
        policy.act_with(w, env.obs(), &mut norm, &mut action);
        let out = match env.step(&action) {
            Ok(o) => o,
            // An unstable simulation ends the episode; what was earned so far stands.
            Err(EnvError::Simulation(_)) => break,
            Err(e) => return Err(e),
        };
        ret += out.reward - shift;
        steps += 1;
        if out.terminated || out.truncated {
            break;
        }
    }
    Ok(Rollout {
        shifted_return: ret,
        stats,
        steps,
    })
}

/// ARS training state for one context.
#[derive(Clone, Debug)]
pub struct Ars {
    pub config: ArsConfig,
    pub policy: LinearPolicy,
    pub stats: RunningStats,
    pub iteration: u64,
    pub env_steps: u64,
    pub seed: u64,
}

/// What one iteration did.
#[derive(Clone, Copy, Debug)]
pub struct IterationReport {
    pub iteration: u64,
    pub env_steps: u64,
    /// Mean training return over the 2N rollouts.
    pub mean_rollout_return: f64,
}

fn mix(seed: u64, a: u64, b: u64) -> u64 {
    // splitmix64 over the combined words: decorrelated seeds for every (iteration, rollout).
    let mut z =
        seed ^ a.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ b.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl Ars {
    pub fn new(kind: EnvKind, config: ArsConfig, seed: u64) -> Self {
        Ars {
            config,
            policy: LinearPolicy::zeros(kind),
            stats: RunningStats::new(kind.obs_dim()),
            iteration: 0,
            env_steps: 0,
            seed,
        }
    }

    /// One ARS iteration; `make_env(seed)` builds a fresh env of the context being learned.
    pub fn iterate(
        &mut self,
        make_env: &(dyn Fn(u64) -> Result<Env, EnvError> + Sync),
    ) -> Result<IterationReport, EnvError> {
        let cfg = &self.config;
        let n_w = self.policy.weights.len();
        let mut rng = ChaCha8Rng::seed_from_u64(mix(self.seed, self.iteration, u64::MAX));
        let deltas: Vec<Vec<f64>> = (0..cfg.directions)
            .map(|_| (0..n_w).map(|_| StandardNormal.sample(&mut rng)).collect())
            .collect();
        // job j = 2i + (0 for +δ_i, 1 for −δ_i), its q-th episode seeded by j + q·2N (so one
        // episode per perturbation keeps the seeds of the ARS paper's single rollout)
        let (n2, reps) = (2 * cfg.directions, cfg.rollouts.max(1));
        let jobs: Vec<(usize, f64)> = (0..reps)
            .flat_map(|_| (0..cfg.directions).flat_map(|i| [(i, 1.0), (i, -1.0)]))
            .collect();
        let policy = &self.policy;
        let (iteration, seed, noise, shift) =
            (self.iteration, self.seed, cfg.noise, cfg.survival_shift);
        let results: Vec<Result<Rollout, EnvError>> = jobs
            .par_iter()
            .enumerate()
            .map(|(j, &(i, sign))| {
                let mut env = make_env(mix(seed, iteration, j as u64))?;
                let w: Vec<f64> = policy
                    .weights
                    .iter()
                    .zip(&deltas[i])
                    .map(|(w, d)| w + sign * noise * d)
                    .collect();
                rollout(&mut env, policy, &w, shift)
            })
            .collect();
        let rollouts = results.into_iter().collect::<Result<Vec<_>, _>>()?;
        let mut iter_stats = RunningStats::new(self.policy.obs_dim);
        let mut steps = 0;
        for r in &rollouts {
            iter_stats.merge(&r.stats);
            steps += r.steps;
        }
        // (r+, r−) of direction i: the mean over its episodes
        let mean_of = |j: usize| {
            (0..reps)
                .map(|q| rollouts[j + q * n2].shifted_return)
                .sum::<f64>()
                / reps as f64
        };
        let returns: Vec<(f64, f64)> = (0..cfg.directions)
            .map(|i| (mean_of(2 * i), mean_of(2 * i + 1)))
            .collect();
        let mut order: Vec<usize> = (0..cfg.directions).collect();
        order.sort_by(|&a, &b| {
            let (ka, kb) = (
                returns[a].0.max(returns[a].1),
                returns[b].0.max(returns[b].1),
            );
            kb.total_cmp(&ka).then(a.cmp(&b))
        });
        let best = &order[..cfg.top.min(cfg.directions)];
        let used: Vec<f64> = best
            .iter()
            .flat_map(|&i| [returns[i].0, returns[i].1])
            .collect();
        let mean = used.iter().sum::<f64>() / used.len() as f64;
        let sigma =
            (used.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / used.len() as f64).sqrt();
        if sigma > 1e-12 {
            let scale = cfg.step_size / (best.len() as f64 * sigma);
            for &i in best {
                let diff = returns[i].0 - returns[i].1;
                for (w, d) in self.policy.weights.iter_mut().zip(&deltas[i]) {
                    *w += scale * diff * d;
                }
            }
        }
        self.stats.merge(&iter_stats);
        self.policy.obs_mean.clone_from(&self.stats.mean);
        self.policy.obs_std = self.stats.std(MIN_OBS_STD);
        self.iteration += 1;
        self.env_steps += steps as u64;
        let mean_rollout_return =
            rollouts.iter().map(|r| r.shifted_return).sum::<f64>() / rollouts.len() as f64;
        Ok(IterationReport {
            iteration: self.iteration,
            env_steps: self.env_steps,
            mean_rollout_return,
        })
    }

    /// Training state as a checkpoint (to resume an interrupted run).
    pub fn to_checkpoint(&self) -> Checkpoint {
        let mut ck = self.policy.to_checkpoint();
        ck.insert(
            "stats_mean",
            Tensor::f64(&[self.stats.dim()], self.stats.mean.clone()),
        );
        ck.insert(
            "stats_m2",
            Tensor::f64(&[self.stats.dim()], self.stats.m2.clone()),
        );
        ck.meta("algo", "ars");
        ck.meta("stats_count", self.stats.count);
        ck.meta("iteration", self.iteration);
        ck.meta("env_steps", self.env_steps);
        ck.meta("seed", self.seed);
        ck.meta(
            "config",
            serde_json::to_string(&self.config).expect("config serialises"),
        );
        ck
    }

    /// Restores a state written by `to_checkpoint`.
    pub fn from_checkpoint(ck: &Checkpoint, kind: EnvKind) -> Result<Self, CheckpointError> {
        let o = kind.obs_dim();
        fn num<T: std::str::FromStr>(ck: &Checkpoint, key: &str) -> Result<T, CheckpointError>
        where
            T::Err: std::fmt::Display,
        {
            ck.get_meta(key)?
                .parse::<T>()
                .map_err(|e| CheckpointError::Format {
                    path: ck.source.display().to_string(),
                    message: format!("metadata `{key}`: {e}"),
                })
        }
        let config: ArsConfig =
            serde_json::from_str(ck.get_meta("config")?).map_err(|e| CheckpointError::Format {
                path: ck.source.display().to_string(),
                message: format!("metadata `config`: {e}"),
            })?;
        Ok(Ars {
            config,
            policy: LinearPolicy::from_checkpoint(ck, kind)?,
            stats: RunningStats {
                count: num(ck, "stats_count")?,
                mean: ck.tensor("stats_mean", &[o])?.to_vec(),
                m2: ck.tensor("stats_m2", &[o])?.to_vec(),
            },
            iteration: num(ck, "iteration")?,
            env_steps: num(ck, "env_steps")?,
            seed: num(ck, "seed")?,
        })
    }
}
