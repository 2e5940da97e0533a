//! Per-epoch, per-context metrics of a run: one row per (epoch, context), appended to
//! `metrics.jsonl` and `metrics.csv`; on resume the files are rewritten up to the checkpoint.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// One evaluation row.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    pub epoch: usize,
    pub context: String,
    pub split: String,
    /// Env steps taken per context so far.
    pub env_steps: usize,
    /// Seconds of training so far (summed over resumed segments).
    pub wall_s: f64,
    pub ground_truth_return: f64,
    pub ground_truth_return_std: f64,
    pub learned_return: f64,
    pub learned_return_std: f64,
    pub expert_return: f64,
    /// Mean return of a uniform-random policy in this context ([`super::scores`]).
    #[serde(default)]
    pub random_return: f64,
    /// The oracle's return in this context (SAC on the ground truth, same protocol), when
    /// its run is in the oracle cache.
    #[serde(default)]
    pub oracle_return: Option<f64>,
    /// Ground-truth return / expert return (absent when the expert return is not positive).
    pub normalized_score: Option<f64>,
    /// (return − random) / (oracle − random) of this epoch (absent without an oracle).
    #[serde(default)]
    pub oracle_normalized_score: Option<f64>,
    /// Mean training (learned) reward of the last SAC batch, and its ground truth.
    pub train_reward: f64,
    pub train_reward_ground_truth: f64,
    /// Means over this epoch's encoder updates.
    pub loss_total: f64,
    pub loss_structure_d: f64,
    pub loss_structure_g: f64,
    pub loss_expert_learner_d: f64,
    pub loss_expert_learner_g: f64,
    pub loss_calib_expert: f64,
    pub loss_calib_learner: f64,
    /// Pearson r of learned vs ground-truth returns over this epoch's episodes of all contexts.
    pub pearson_r_epoch: Option<f64>,
}

const HEADER: &str = "epoch,context,split,env_steps,wall_s,ground_truth_return,ground_truth_return_std,learned_return,learned_return_std,expert_return,random_return,oracle_return,normalized_score,oracle_normalized_score,train_reward,train_reward_ground_truth,loss_total,loss_structure_d,loss_structure_g,loss_expert_learner_d,loss_expert_learner_g,loss_calib_expert,loss_calib_learner,pearson_r_epoch";

fn opt(x: Option<f64>) -> String {
    x.map(|v| format!("{v}")).unwrap_or_default()
}

impl MetricsRow {
    fn csv(&self) -> String {
        format!(
            "{},{},{},{},{:.3},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.epoch,
            self.context,
            self.split,
            self.env_steps,
            self.wall_s,
            self.ground_truth_return,
            self.ground_truth_return_std,
            self.learned_return,
            self.learned_return_std,
            self.expert_return,
            self.random_return,
            opt(self.oracle_return),
            opt(self.normalized_score),
            opt(self.oracle_normalized_score),
            self.train_reward,
            self.train_reward_ground_truth,
            self.loss_total,
            self.loss_structure_d,
            self.loss_structure_g,
            self.loss_expert_learner_d,
            self.loss_expert_learner_g,
            self.loss_calib_expert,
            self.loss_calib_learner,
            opt(self.pearson_r_epoch),
        )
    }
}

/// Reads `metrics.jsonl` (missing file = no rows); a malformed line is an error naming it.
pub fn read_rows(path: &Path) -> anyhow::Result<Vec<MetricsRow>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(path)?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map_err(|e| anyhow::anyhow!("{}: line {}: {e}", path.display(), i + 1))
        })
        .collect()
}

/// Writes all rows to `<dir>/metrics.jsonl` and `<dir>/metrics.csv` (each atomically).
pub fn write_all(dir: &Path, rows: &[MetricsRow]) -> anyhow::Result<()> {
    let mut jsonl = String::new();
    let mut csv = format!("{HEADER}\n");
    for r in rows {
        jsonl.push_str(&serde_json::to_string(r)?);
        jsonl.push('\n');
        csv.push_str(&r.csv());
        csv.push('\n');
    }
    write_atomic(&dir.join("metrics.jsonl"), jsonl.as_bytes())?;
    write_atomic(&dir.join("metrics.csv"), csv.as_bytes())
}

/// Writes `bytes` to `path` through `<path>.partial` and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    crate::data::checkpoint::write_durably(path, bytes)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}
