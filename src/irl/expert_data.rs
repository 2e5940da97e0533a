//! The expert states ConTraIRL learns from (paper Sec. 5): every state of the source contexts'
//! trajectories, and in each target context only a fixed prefix of its first trajectory
//! (`target_fraction` of it: 20% by default, 10% and 5% supported). Each state carries its
//! context, dynamics and goal ids and its phase ψ = t / T (T the env's time limit, 1000).
//! States are normalised with statistics of this pool (paper: "state normalization").

use rand::Rng;

use crate::data::demos::DemoSet;
use crate::envs::{ContextTable, Split, MAX_EPISODE_STEPS};

/// Phase ψ = t / T of the state reached after `t` steps.
pub fn phase_of_step(t: usize) -> f32 {
    t as f32 / MAX_EPISODE_STEPS as f32
}

/// States given to the method in a target context: the first `⌈fraction · (T + 1)⌉` states of
/// trajectory 0 (a predetermined portion, identical across runs and methods).
pub fn target_prefix_len(states_in_trajectory: usize, fraction: f64) -> usize {
    ((fraction * states_in_trajectory as f64).ceil() as usize).clamp(1, states_in_trajectory)
}

/// Per-dimension mean and standard deviation; `normalize` is `clip((x − μ)/σ, ±10)`.
#[derive(Clone, Debug, PartialEq)]
pub struct StateNorm {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

impl StateNorm {
    pub fn fit(states: &[f32], dim: usize) -> Self {
        let n = (states.len() / dim).max(1) as f64;
        let mut mean = vec![0.0; dim];
        for row in states.chunks_exact(dim) {
            for (m, &x) in mean.iter_mut().zip(row) {
                *m += x as f64 / n;
            }
        }
        let mut var = vec![0.0; dim];
        for row in states.chunks_exact(dim) {
            for ((v, &m), &x) in var.iter_mut().zip(&mean).zip(row) {
                *v += (x as f64 - m).powi(2) / n;
            }
        }
        StateNorm {
            mean,
            std: var.into_iter().map(|v| (v + 1e-8).sqrt()).collect(),
        }
    }

    /// Normalises rows of `dim` values in place.
    pub fn apply(&self, x: &mut [f32]) {
        let dim = self.mean.len();
        for row in x.chunks_exact_mut(dim) {
            for ((v, &m), &s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = ((*v as f64 - m) / s).clamp(-10.0, 10.0) as f32;
            }
        }
    }
}

/// Labelled, normalised expert states of every context.
#[derive(Clone, Debug)]
pub struct ExpertPool {
    pub obs_dim: usize,
    /// `(S, obs_dim)`, normalised with [`ExpertPool::norm`].
    pub states: Vec<f32>,
    pub context: Vec<u32>,
    pub dynamics: Vec<u32>,
    pub goal: Vec<u32>,
    pub phase: Vec<f32>,
    pub norm: StateNorm,
    /// States given per context (index = context id).
    pub per_context: Vec<usize>,
}

impl ExpertPool {
    /// Builds the pool from one demo set per context of `table` (in table order).
    pub fn build(
        table: &ContextTable,
        demos: &[DemoSet],
        target_fraction: f64,
        source_trajectories: usize,
    ) -> anyhow::Result<Self> {
        let obs_dim = table.env.obs_dim();
        let mut raw = Vec::new();
        let (mut context, mut dynamics, mut goal, mut phase) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut per_context = vec![0; table.contexts.len()];
        for set in demos {
            let c = &set.context;
            anyhow::ensure!(
                !set.trajectories.is_empty(),
                "the demos of {} hold no trajectory",
                c.name
            );
            let (trajs, prefix) = match c.split {
                Split::Source => (source_trajectories.min(set.trajectories.len()), None),
                Split::Target => (1, Some(target_fraction)),
            };
            for tr in &set.trajectories[..trajs] {
                let states = tr.obs.len() / obs_dim;
                let keep = prefix.map_or(states, |f| target_prefix_len(states, f));
                raw.extend_from_slice(&tr.obs[..keep * obs_dim]);
                for t in 0..keep {
                    context.push(c.id as u32);
                    dynamics.push(c.dynamics as u32);
                    goal.push(c.goal as u32);
                    phase.push(phase_of_step(t));
                }
                per_context[c.id] += keep;
            }
        }
        anyhow::ensure!(!raw.is_empty(), "no expert states");
        let norm = StateNorm::fit(&raw, obs_dim);
        norm.apply(&mut raw);
        Ok(ExpertPool {
            obs_dim,
            states: raw,
            context,
            dynamics,
            goal,
            phase,
            norm,
            per_context,
        })
    }

    pub fn len(&self) -> usize {
        self.phase.len()
    }
    pub fn is_empty(&self) -> bool {
        self.phase.is_empty()
    }

    /// `n` indices drawn uniformly (with replacement).
    pub fn sample(&self, rng: &mut impl Rng, n: usize) -> Vec<usize> {
        (0..n).map(|_| rng.gen_range(0..self.len())).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_prefix_is_the_stated_fraction() {
        assert_eq!(target_prefix_len(1001, 0.2), 201);
        assert_eq!(target_prefix_len(1001, 0.1), 101);
        assert_eq!(target_prefix_len(1001, 0.05), 51);
        assert_eq!(target_prefix_len(10, 1.0), 10);
        assert_eq!(target_prefix_len(10, 1e-9), 1);
    }

    #[test]
    fn norm_centres_and_scales() {
        let x = [1.0f32, 10.0, 3.0, 30.0];
        let n = StateNorm::fit(&x, 2);
        let mut y = x;
        n.apply(&mut y);
        assert!(
            (y[0] + 1.0).abs() < 1e-4 && (y[2] - 1.0).abs() < 1e-4,
            "{y:?}"
        );
        assert!(
            (y[1] + 1.0).abs() < 1e-4 && (y[3] - 1.0).abs() < 1e-4,
            "{y:?}"
        );
    }
}
