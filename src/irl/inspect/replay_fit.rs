//! The learned reward against the true reward on the learner's own experience: per context,
//! Pearson r between the reward the method gives the most recent transitions of the
//! context's replay (the run's last checkpoint) and the env's reward of the same
//! transitions. A reward that has learned its task ranks what the learner did as the task
//! does (r well above 0); a reward learner that learns nothing sits near 0, and a negative r
//! pays the learner for doing worse.

use std::path::Path;

use crate::algo::sac::replay::ReplayBuffer;
use crate::data::checkpoint::Checkpoint;
use crate::engine::Backend;
use crate::envs::Split;
use crate::irl::eval::LearnedScorer;
use crate::irl::method::{RewardRows, RewardUse};
use crate::irl::run::STATE;
use crate::stats::pearson;

/// Replay transitions per context scored by default (the most recent ones).
pub const DEFAULT_TRANSITIONS: usize = 5000;

/// One context's fit.
#[derive(Clone, Debug, PartialEq)]
pub struct ContextFit {
    pub context: String,
    pub split: Split,
    /// Transitions scored (the most recent `min(asked, stored)`).
    pub transitions: usize,
    /// Mean true (env) and learned reward per transition.
    pub true_mean: f64,
    pub learned_mean: f64,
    /// Pearson r of learned vs true reward over the transitions (`None` without spread).
    pub pearson_r: Option<f64>,
}

/// The fit of every context, in table order.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayFit {
    pub contexts: Vec<ContextFit>,
}

/// The checkpoint key prefix of the run's learner (`sac.` or SFM's `td3.`), found from the
/// first context's replay.
fn learner_prefix(ck: &Checkpoint) -> Option<&'static str> {
    ["sac.", "td3."]
        .into_iter()
        .find(|p| ck.tensors.contains_key(&format!("{p}replay.0.rewards")))
}

/// Scores the most recent `transitions` of every context's replay in `<run>/`[`STATE`]
/// (`capacity`: the run's `policy.buffer_size`) with `model` (states normalised with `norm`,
/// as training does). `None` when the run has no state checkpoint yet.
pub fn measure<B: Backend>(
    scorer: &mut LearnedScorer<'_, B>,
    run: &Path,
    capacity: usize,
    transitions: usize,
) -> anyhow::Result<Option<ReplayFit>> {
    let table = scorer.table;
    let path = run.join(STATE);
    if transitions == 0 || !path.exists() {
        return Ok(None);
    }
    let ck = Checkpoint::load(&path)?;
    let prefix = learner_prefix(&ck).ok_or_else(|| {
        anyhow::anyhow!(
            "{}: no learner replay in the state checkpoint",
            path.display()
        )
    })?;
    let dims = (table.env.obs_dim(), table.env.action_dim(), capacity);
    let buffers = ReplayBuffer::load_all(&ck, prefix, table.contexts.len(), dims)?;
    let mut contexts = Vec::with_capacity(table.contexts.len());
    for (c, buffer) in table.contexts.iter().zip(&buffers) {
        let k = c.id;
        let slots = buffer.most_recent(transitions);
        let n = slots.len();
        let mut rows = RewardRows {
            context: vec![k as u32; n],
            dynamics: vec![c.dynamics as u32; n],
            goal: vec![c.goal as u32; n],
            ..RewardRows::default()
        };
        let mut truth = Vec::with_capacity(n);
        for &i in &slots {
            let (obs, _, reward, next_obs, terminated, _) = buffer.get(i);
            rows.states.extend_from_slice(obs);
            rows.next_states.extend_from_slice(next_obs);
            rows.next_phase.push(buffer.next_phase(i));
            rows.terminated.push(terminated);
            truth.push(f64::from(reward));
        }
        scorer.norm.apply(&mut rows.states);
        scorer.norm.apply(&mut rows.next_states);
        let learned: Vec<f64> = if n == 0 {
            Vec::new()
        } else {
            scorer
                .model
                .reward(scorer.b, &rows, RewardUse::Evaluate)?
                .into_iter()
                .map(f64::from)
                .collect()
        };
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        contexts.push(ContextFit {
            context: c.name.clone(),
            split: c.split,
            transitions: n,
            true_mean: mean(&truth),
            learned_mean: mean(&learned),
            pearson_r: pearson(&learned, &truth),
        });
    }
    Ok(Some(ReplayFit { contexts }))
}

impl ReplayFit {
    /// `context,split,transitions,true_mean,learned_mean,pearson_r` rows.
    pub fn csv(&self) -> String {
        let mut s = String::from("context,split,transitions,true_mean,learned_mean,pearson_r\n");
        for c in &self.contexts {
            let r = c.pearson_r.map_or(String::new(), |r| r.to_string());
            s.push_str(&format!(
                "{},{},{},{},{},{r}\n",
                c.context, c.split, c.transitions, c.true_mean, c.learned_mean
            ));
        }
        s
    }

    /// Mean r over the contexts of `split` that have one.
    pub fn mean_r(&self, split: Split) -> Option<f64> {
        let r: Vec<f64> = self
            .contexts
            .iter()
            .filter(|c| c.split == split)
            .filter_map(|c| c.pearson_r)
            .collect();
        (!r.is_empty()).then(|| r.iter().sum::<f64>() / r.len() as f64)
    }

    /// A markdown table, one row per context, and the mean r of sources and targets.
    pub fn markdown(&self) -> String {
        let mut s = String::from(
            "\n### The learned reward on the learner's replay\n\nPer context, the most recent replay transitions of the run's last checkpoint: mean true and learned reward per transition, and Pearson r of learned vs true reward across them (near 0: the reward does not rank the learner's behaviour as the task does).\n\n| context | split | transitions | true | learned | r |\n|---|---|---:|---:|---:|---:|\n",
        );
        let fmt = |r: Option<f64>| r.map_or("n/a".to_string(), |r| format!("{r:+.2}"));
        for c in &self.contexts {
            s.push_str(&format!(
                "| {} | {} | {} | {:.3} | {:+.3} | {} |\n",
                c.context,
                c.split,
                c.transitions,
                c.true_mean,
                c.learned_mean,
                fmt(c.pearson_r)
            ));
        }
        s.push_str(&format!(
            "\nMean r: sources {}, targets {}.\n",
            fmt(self.mean_r(Split::Source)),
            fmt(self.mean_r(Split::Target))
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fit(split: Split, r: Option<f64>) -> ContextFit {
        ContextFit {
            context: "c".into(),
            split,
            transitions: 10,
            true_mean: 1.0,
            learned_mean: 0.5,
            pearson_r: r,
        }
    }

    #[test]
    fn mean_r_is_per_split_and_skips_contexts_without_one() {
        let f = ReplayFit {
            contexts: vec![
                fit(Split::Source, Some(0.5)),
                fit(Split::Source, Some(0.1)),
                fit(Split::Source, None),
                fit(Split::Target, Some(-0.2)),
            ],
        };
        assert!((f.mean_r(Split::Source).unwrap() - 0.3).abs() < 1e-12);
        assert!((f.mean_r(Split::Target).unwrap() + 0.2).abs() < 1e-12);
        assert!(f.markdown().contains("sources +0.30, targets -0.20"));
        assert_eq!(f.csv().lines().count(), 5);
    }
}
