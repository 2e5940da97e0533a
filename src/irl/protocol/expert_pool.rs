//! The expert states ConTraIRL learns from (paper Sec. 5): every state of the source contexts'
//! trajectories, and in each target context only a fixed subset of its first trajectory
//! (`target_fraction` of its states: 20% by default, 10% and 5% supported; which states is
//! [`TargetSubset`]). Each state carries its context, dynamics and goal ids and its phase
//! ψ = t / T (T the env's time limit, 1000). States are normalised with statistics of this
//! pool (paper: "state normalization").

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::data::demos::{DemoSet, OUTLIER_SHARE};
use crate::envs::{ContextTable, Split};

pub use crate::envs::phase_of_step;

/// States given to the method in a target context: the first `⌈fraction · (T + 1)⌉` states of
/// trajectory 0 (a predetermined portion, identical across runs and methods).
pub fn target_prefix_len(states_in_trajectory: usize, fraction: f64) -> usize {
    ((fraction * states_in_trajectory as f64).ceil() as usize).clamp(1, states_in_trajectory)
}

/// Which states of trajectory 0 a target context gets — the paper says only "a fixed subset
/// … a predetermined portion of that trajectory". Every reading is identical for every
/// method, run and seed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetSubset {
    /// The first `⌈f·(T+1)⌉` states (phases 0 … f).
    #[default]
    Prefix,
    /// Every `⌈1/f⌉`-th state from t = 0, each with its true phase (all phases covered).
    Strided,
    /// `⌈f·(T+1)⌉` states drawn without replacement by a fixed RNG (seeded with the context
    /// id only, so the same for every run), in time order.
    Random,
}

/// What the target contexts are given.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TargetStates {
    /// The paper's protocol: a fraction of trajectory 0, chosen as the subset says.
    Partial(f64, TargetSubset),
    /// The in-distribution control: full demos, like a source.
    Full,
}

/// Time steps `t` (row indices of the trajectory) of the states a target context gets.
pub fn target_steps(
    states: usize,
    fraction: f64,
    subset: TargetSubset,
    context: usize,
) -> Vec<usize> {
    let k = target_prefix_len(states, fraction);
    match subset {
        TargetSubset::Prefix => (0..k).collect(),
        TargetSubset::Strided => {
            let stride = ((1.0 / fraction).ceil() as usize).max(1);
            (0..states).step_by(stride).collect()
        }
        TargetSubset::Random => {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x7A26_E700 + context as u64);
            let mut steps = rand::seq::index::sample(&mut rng, states, k).into_vec();
            steps.sort_unstable();
            steps
        }
    }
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
    /// The row of the state that follows this one in its trajectory, when the pool holds it
    /// (the expert transitions (s, s′) of methods with a next-state term, e.g. C-AIRL).
    pub next: Vec<Option<usize>>,
    pub norm: StateNorm,
    /// States given per context (index = context id).
    pub per_context: Vec<usize>,
    /// Pool rows of each context (index = context id).
    pub rows_of_context: Vec<Vec<usize>>,
}

impl ExpertPool {
    /// Builds the pool from one demo set per context of `table` (in table order).
    pub fn build(
        table: &ContextTable,
        demos: &[DemoSet],
        target_fraction: TargetStates,
        source_trajectories: usize,
    ) -> anyhow::Result<Self> {
        let obs_dim = table.env.obs_dim();
        let mut raw = Vec::new();
        let (mut context, mut dynamics, mut goal, mut phase) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut next: Vec<Option<usize>> = Vec::new();
        let mut per_context = vec![0; table.contexts.len()];
        for set in demos {
            let c = &set.context;
            anyhow::ensure!(
                !set.trajectories.is_empty(),
                "the demos of {} hold no trajectory",
                c.name
            );
            let full = (source_trajectories.min(set.trajectories.len()), false);
            let (trajs, partial) = match (c.split, target_fraction) {
                (Split::Source, _) => full,
                (Split::Target, TargetStates::Partial(..)) => (1, true),
                (Split::Target, TargetStates::Full) => full,
            };
            for tr in &set.trajectories[..trajs] {
                let states = tr.obs.len() / obs_dim;
                let steps: Vec<usize> =
                    if let (true, TargetStates::Partial(f, subset)) = (partial, target_fraction) {
                        target_steps(states, f, subset, c.id)
                    } else {
                        (0..states).collect()
                    };
                for (j, &t) in steps.iter().enumerate() {
                    let row = next.len();
                    let follows = steps.get(j + 1) == Some(&(t + 1));
                    next.push(follows.then_some(row + 1));
                    raw.extend_from_slice(&tr.obs[t * obs_dim..(t + 1) * obs_dim]);
                    context.push(c.id as u32);
                    dynamics.push(c.dynamics as u32);
                    goal.push(c.goal as u32);
                    phase.push(phase_of_step(t));
                }
                per_context[c.id] += steps.len();
            }
        }
        anyhow::ensure!(!raw.is_empty(), "no expert states");
        let norm = StateNorm::fit(&raw, obs_dim);
        norm.apply(&mut raw);
        let mut rows_of_context = vec![Vec::new(); table.contexts.len()];
        for (i, &c) in context.iter().enumerate() {
            rows_of_context[c as usize].push(i);
        }
        Ok(ExpertPool {
            rows_of_context,
            obs_dim,
            states: raw,
            context,
            dynamics,
            goal,
            phase,
            next,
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

    /// `n` indices, row `i` drawn uniformly from the states of context `i mod M` (every
    /// context an equal share however few states it has; a target's states are reused).
    pub fn sample_balanced(&self, rng: &mut impl Rng, n: usize) -> Vec<usize> {
        let m = self.rows_of_context.len();
        (0..n)
            .map(|i| {
                let rows = &self.rows_of_context[i % m];
                rows[rng.gen_range(0..rows.len())]
            })
            .collect()
    }
}

/// What `train` and `reward-check` do with a demo episode whose return is more than 25% from
/// its set's median ([`crate::data::demos::DemoSet::outliers`]; e.g. an expert that flipped over).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DemoOutliers {
    /// Use it like any other episode (a warning names it).
    #[default]
    Keep,
    /// Leave it out of the expert pool, the expert return and the probe's expert episodes.
    /// A target context whose trajectory 0 (the one its subset comes from) is an outlier
    /// is refused.
    Drop,
}

/// Applies `run.demo_outliers` (`what`) to freshly loaded demos: with `Keep` a warning names every
/// episode whose return is more than [`OUTLIER_SHARE`] from its set's median; with `Drop`
/// those episodes are removed (and said so). A target context whose trajectory 0 — the one its
/// fixed subset comes from — is an outlier is refused under `Drop`, since dropping it would
/// change the protocol's target states; replace that demo file instead.
pub fn screen_demo_outliers(
    demos: &mut [DemoSet],
    what: DemoOutliers,
    targets: TargetStates,
) -> anyhow::Result<()> {
    let targets_partial = matches!(targets, TargetStates::Partial(..));
    for d in demos.iter_mut() {
        let found = d.outliers(OUTLIER_SHARE);
        if found.is_empty() {
            continue;
        }
        let list = found
            .iter()
            .map(|(e, r, _)| format!("episode {e} (return {r:.1})"))
            .collect::<Vec<_>>()
            .join(", ");
        let median = found[0].2;
        let share = 100.0 * OUTLIER_SHARE;
        match what {
            DemoOutliers::Keep => tracing::warn!(
                "{}: {list} more than {share:.0}% from the set's median return {median:.1}; used as expert behaviour (an inconsistent expert misleads the reward: set run.demo_outliers = \"drop\" or replace the demos)",
                d.context.name
            ),
            DemoOutliers::Drop => {
                anyhow::ensure!(
                    !(targets_partial
                        && d.context.split == Split::Target
                        && found.iter().any(|o| o.0 == 0)),
                    "{}: trajectory 0, the one the target subset comes from, has return {:.1}, more than {share:.0}% from the set's median {median:.1}; run.demo_outliers = \"drop\" cannot drop it: replace the demos of this context",
                    d.context.name,
                    found[0].1
                );
                let mut episode = 0..;
                d.trajectories.retain(|_| {
                    let e = episode.next();
                    !found.iter().any(|o| Some(o.0) == e)
                });
                tracing::info!(
                    "{}: dropped {list}, more than {share:.0}% from the median return {median:.1} (run.demo_outliers = \"drop\")",
                    d.context.name
                );
            }
        }
    }
    Ok(())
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
    fn target_subsets_have_the_stated_size_and_phases() {
        let prefix = target_steps(1001, 0.2, TargetSubset::Prefix, 3);
        assert_eq!(prefix, (0..201).collect::<Vec<_>>());
        let strided = target_steps(1001, 0.2, TargetSubset::Strided, 3);
        assert_eq!(strided.len(), 201);
        assert_eq!((strided[1], *strided.last().unwrap()), (5, 1000));
        assert_eq!(target_steps(1001, 0.05, TargetSubset::Strided, 0).len(), 51);
        let random = target_steps(1001, 0.2, TargetSubset::Random, 3);
        assert_eq!(random.len(), 201);
        assert!(random.windows(2).all(|w| w[0] < w[1]), "sorted, no repeats");
        assert!(*random.last().unwrap() > 800, "spread over the trajectory");
        assert_eq!(
            random,
            target_steps(1001, 0.2, TargetSubset::Random, 3),
            "fixed"
        );
        assert_ne!(
            random,
            target_steps(1001, 0.2, TargetSubset::Random, 4),
            "per context"
        );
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
