//! Evaluation after each epoch (paper Sec. 5): deterministic episodes of every context's
//! policy; ground-truth return, return under the method's learned reward (summed over the
//! episode), normalised score = ground-truth return / the context's expert return, and the
//! Pearson correlation of learned and ground-truth returns across episodes.
//!
//! - [`probe`]: the learned reward on expert, random and learner episodes (reward quality).
//! - [`metrics`]: the per-epoch rows of `metrics.jsonl|csv` (losses by name).
//! - [`scores`]: oracle- and expert-normalised scores over the last epochs, the oracle cache.

pub mod metrics;
pub mod probe;
pub mod scores;

use crate::algo::episodes::record;
use crate::algo::sac::SacPolicy;
use crate::engine::Backend;
use crate::envs::{Context, ContextTable, Env, MAX_EPISODE_STEPS};
use crate::stats::mean_std;

use crate::irl::method::{RewardModel, RewardRows, RewardUse};
use crate::irl::protocol::expert_pool::{phase_of_step, StateNorm};

/// One context's evaluation.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ContextEval {
    pub context: String,
    pub split: String,
    pub ground_truth_returns: Vec<f64>,
    pub learned_returns: Vec<f64>,
    /// Env steps of each episode (below the time limit where it terminated).
    pub episode_lengths: Vec<usize>,
    pub expert_return: f64,
}

impl ContextEval {
    pub fn ground_truth(&self) -> (f64, f64) {
        mean_std(&self.ground_truth_returns)
    }
    pub fn learned(&self) -> (f64, f64) {
        mean_std(&self.learned_returns)
    }
    /// Mean episode length in env steps.
    pub fn episode_length(&self) -> f64 {
        let lengths: Vec<f64> = self.episode_lengths.iter().map(|&l| l as f64).collect();
        mean_std(&lengths).0
    }
    /// Mean ground-truth return / expert return (NaN when the expert return is not positive).
    pub fn normalized_score(&self) -> f64 {
        if self.expert_return > 0.0 {
            self.ground_truth().0 / self.expert_return
        } else {
            f64::NAN
        }
    }
}

/// Phase of each reward of an episode of `steps` transitions: `(steps,)`, ψ_t = t/T for
/// t = 1..=steps (the reward of a transition is that of the state it reaches; one definition,
/// [`phase_of_step`], shared with the expert pool).
pub fn step_phases(steps: usize) -> Vec<f32> {
    (1..=steps).map(phase_of_step).collect()
}

/// A run's learned reward as evaluation reads it: the method's model on a backend, the
/// state normalisation training used, the contexts of `table`.
pub struct LearnedScorer<'a, B: Backend> {
    pub b: &'a B,
    pub model: &'a mut dyn RewardModel<B>,
    pub norm: &'a StateNorm,
    pub table: &'a ContextTable,
}

impl<B: Backend> LearnedScorer<'_, B> {
    /// Per-step learned rewards of a trajectory `obs: (T+1, o)` in context `c`: `(T,)`, r_t
    /// the reward of the transition s_{t−1} → s_t at ψ_t from [`step_phases`], the same
    /// labelling SAC trains on (ConTraIRL: R(s_t, d, g) of Eq. 3). An episode shorter than
    /// the time limit ended by termination.
    pub fn rewards(&mut self, obs: &[f32], c: &Context) -> anyhow::Result<Vec<f32>> {
        let obs_dim = self.table.env.obs_dim();
        let steps = obs.len() / obs_dim - 1;
        if steps == 0 {
            return Ok(Vec::new());
        }
        let rows = RewardRows::trajectory(
            obs,
            obs_dim,
            self.norm,
            (c.id as u32, c.dynamics as u32, c.goal as u32),
            step_phases(steps),
            steps < MAX_EPISODE_STEPS,
        );
        self.model.reward(self.b, &rows, RewardUse::Evaluate)
    }

    /// Learned return of a trajectory `obs: (T+1, o)` in context `c`: the sum of
    /// [`LearnedScorer::rewards`].
    pub fn ret(&mut self, obs: &[f32], c: &Context) -> anyhow::Result<f64> {
        let r = self.rewards(obs, c)?;
        Ok(r.iter().map(|&x| x as f64).sum())
    }
}

/// Learned return with `run.reward_shift` `shift`: [`LearnedScorer::ret`] + shift per step, the
/// return SAC maximises (with 1, the paper's reward with a fall continued at −1 to the time
/// limit, up to a constant). 0 adds nothing.
pub fn shifted_return(learned: f64, steps: usize, shift: f32) -> f64 {
    if shift == 0.0 {
        learned
    } else {
        learned + shift as f64 * steps as f64
    }
}

/// Evaluates `policies[m]` in `contexts[m]` for `episodes` episodes (reset seeds from `seed`);
/// the learned returns are [`shifted_return`]s with `shift` (`run.reward_shift`).
pub fn evaluate<B: Backend>(
    scorer: &mut LearnedScorer<'_, B>,
    contexts: &[Context],
    policies: &[SacPolicy],
    expert_returns: &[f64],
    episodes: usize,
    seed: u64,
    shift: f32,
) -> anyhow::Result<Vec<ContextEval>> {
    let table = scorer.table;
    let env_model = Env::load_model(table.env)?;
    let mut out = Vec::with_capacity(contexts.len());
    for (m, c) in contexts.iter().enumerate() {
        let make_env = |s: u64| Env::for_context(table, c, env_model.clone(), s);
        let policy = &policies[m];
        let act = |obs: &[f64], a: &mut [f32]| policy.act(obs, a);
        let trajectories = record(&make_env, &act, episodes, seed)?;
        let mut learned = Vec::with_capacity(episodes);
        for tr in &trajectories {
            let r = scorer.ret(&tr.obs, c)?;
            learned.push(shifted_return(r, tr.len(), shift));
        }
        out.push(ContextEval {
            context: c.name.clone(),
            split: c.split.to_string(),
            ground_truth_returns: trajectories.iter().map(|t| t.ret()).collect(),
            learned_returns: learned,
            episode_lengths: trajectories.iter().map(|t| t.len()).collect(),
            expert_return: expert_returns[m],
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shifted_return_adds_the_shift_per_step_and_nothing_at_zero() {
        assert_eq!(shifted_return(-3.25, 40, 0.0), -3.25);
        assert_eq!(shifted_return(-0.0, 7, 0.0).to_bits(), (-0.0f64).to_bits());
        assert_eq!(shifted_return(-3.25, 40, 1.0), 36.75);
        assert_eq!(shifted_return(2.0, 0, 1.0), 2.0);
    }
}
