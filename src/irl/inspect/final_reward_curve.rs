//! The learning curve under the final reward: every epoch's policies (kept by the run in
//! `checkpoints/history/epoch-NNNN/`) replayed with the run's own evaluation seeds and scored
//! by the reward the run ended with, and per context the Pearson r of that learned return
//! against the ground-truth return across epochs.
//!
//! The per-epoch `learned_return` of `metrics.csv` scores epoch e's policy under epoch e's
//! reward; an adversarially calibrated reward keeps pushing whatever the learner does down,
//! so those values need not rise while the learner improves. Under one fixed reward (the final
//! one) the curve asks what the paper's learning-curve figure asks: does a policy that earns
//! more of the true return also earn more of the learned one? The ground-truth returns
//! replayed here equal the run's recorded ones exactly (same policy, same reset seeds).

use std::path::Path;

use crate::algo::sac::SacPolicy;
use crate::data::checkpoint::Checkpoint;
use crate::engine::Backend;
use crate::envs::ContextTable;

use crate::irl::eval::{evaluate, LearnedScorer};
use crate::irl::run::{epoch_dir, policy_path};
use crate::stats::pearson;

/// Epochs `1..=last` whose policies are all in the history, in order (a run from before the
/// history was kept has none).
pub fn epochs_kept(run: &Path, table: &ContextTable, last: usize) -> Vec<usize> {
    (1..=last)
        .filter(|&e| {
            let dir = epoch_dir(run, e);
            table
                .contexts
                .iter()
                .all(|c| policy_path(&dir, table, c).is_file())
        })
        .collect()
}

/// Ground-truth and final-reward returns of every kept epoch's policies, per context.
#[derive(Clone, Debug, PartialEq)]
pub struct FinalRewardCurve {
    pub epochs: Vec<usize>,
    pub contexts: Vec<String>,
    pub splits: Vec<String>,
    /// `[context][epoch]`: mean over the evaluation episodes.
    pub ground_truth: Vec<Vec<f64>>,
    pub learned: Vec<Vec<f64>>,
}

impl FinalRewardCurve {
    /// Pearson r of learned vs ground-truth return across the epochs of context `c`.
    pub fn r(&self, c: usize) -> Option<f64> {
        pearson(&self.learned[c], &self.ground_truth[c])
    }

    /// Mean of [`Self::r`] over the contexts of `split` that have one.
    pub fn split_r(&self, split: &str) -> Option<f64> {
        let v: Vec<f64> = (0..self.contexts.len())
            .filter(|&c| self.splits[c] == split)
            .filter_map(|c| self.r(c))
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    }

    /// `epoch,context,split,ground_truth_return,learned_return_final_reward`.
    pub fn csv(&self) -> String {
        let mut s =
            String::from("epoch,context,split,ground_truth_return,learned_return_final_reward\n");
        for (c, name) in self.contexts.iter().enumerate() {
            for (i, e) in self.epochs.iter().enumerate() {
                s.push_str(&format!(
                    "{e},{name},{},{},{}\n",
                    self.splits[c], self.ground_truth[c][i], self.learned[c][i]
                ));
            }
        }
        s
    }

    /// A table: per context, r across epochs and the first/last epochs' returns.
    pub fn markdown(&self) -> String {
        let (first, last) = (self.epochs[0], *self.epochs.last().unwrap());
        let mut s = format!(
            "\n### Learning curve under the final reward (epochs {first}–{last})\n\nEvery epoch's policies replayed with the run's evaluation seeds (ground-truth returns as recorded) and scored by the final reward; r = Pearson r of learned vs ground-truth return across the {} epochs.\n\n| context | split | r | true return, epoch {first} → {last} | learned return, epoch {first} → {last} |\n|---|---|---:|---:|---:|\n",
            self.epochs.len()
        );
        let cell = |x: Option<f64>| x.map_or("–".to_string(), |v| format!("{v:+.2}"));
        for (c, name) in self.contexts.iter().enumerate() {
            let (g, l) = (&self.ground_truth[c], &self.learned[c]);
            s.push_str(&format!(
                "| {name} | {} | {} | {:.0} → {:.0} | {:.0} → {:.0} |\n",
                self.splits[c],
                cell(self.r(c)),
                g[0],
                g[g.len() - 1],
                l[0],
                l[l.len() - 1]
            ));
        }
        s.push_str(&format!(
            "\nMean r: target contexts {}, source contexts {}.\n",
            cell(self.split_r("target")),
            cell(self.split_r("source"))
        ));
        s
    }
}

/// Replays the policies of `epochs` (from [`epochs_kept`]) for `episodes` deterministic
/// episodes each, reset seeds from `seed` (the run's [`crate::irl::protocol::seeds::eval_seed`]), and scores
/// them with `model` (learned returns shifted by `shift`, `run.reward_shift`, as in training's
/// evaluation). `None` when fewer than one epoch is kept.
pub fn measure<B: Backend>(
    scorer: &mut LearnedScorer<'_, B>,
    run: &Path,
    epochs: &[usize],
    episodes: usize,
    seed: u64,
    shift: f32,
) -> anyhow::Result<Option<FinalRewardCurve>> {
    if epochs.is_empty() {
        return Ok(None);
    }
    let table = scorer.table;
    let m = table.contexts.len();
    let mut ground_truth = vec![Vec::with_capacity(epochs.len()); m];
    let mut learned = vec![Vec::with_capacity(epochs.len()); m];
    for &e in epochs {
        let dir = epoch_dir(run, e);
        let policies = table
            .contexts
            .iter()
            .map(|c| {
                let path = policy_path(&dir, table, c);
                SacPolicy::from_checkpoint(&Checkpoint::load(&path)?, table.env)
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let evals = evaluate(
            scorer,
            &table.contexts,
            &policies,
            &vec![0.0; m],
            episodes,
            seed,
            shift,
        )?;
        for (c, ev) in evals.iter().enumerate() {
            ground_truth[c].push(ev.ground_truth().0);
            learned[c].push(ev.learned().0);
        }
    }
    Ok(Some(FinalRewardCurve {
        epochs: epochs.to_vec(),
        contexts: table.contexts.iter().map(|c| c.name.clone()).collect(),
        splits: table.contexts.iter().map(|c| c.split.to_string()).collect(),
        ground_truth,
        learned,
    }))
}
