//! Per-epoch, per-context metrics of a run: one row per (epoch, context), appended to
//! `metrics.jsonl` and `metrics.csv`, and the same numbers as a TensorBoard log; on resume the
//! files are rewritten up to the checkpoint.

use std::collections::BTreeMap;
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
    /// The learned reward's return, shifted by `run.reward_shift` per step (the return SAC
    /// maximises; `irl::eval::shifted_return`).
    pub learned_return: f64,
    pub learned_return_std: f64,
    /// Mean length in env steps of this epoch's evaluation episodes (shorter than the time
    /// limit where they terminated: a fall); absent in rows written before the column.
    #[serde(default)]
    pub episode_length: Option<f64>,
    pub expert_return: f64,
    /// Mean return of a uniform-random policy in this context ([`crate::irl::eval::scores`]).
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
    /// The method's total loss, mean over this epoch's reward-learning updates.
    pub loss_total: f64,
    /// The method's loss parts by metric name (ConTraIRL: `loss_structure_d`, …; C-AIRL:
    /// `loss_disc_expert`, …), flattened into the row: each is a key of its own in the JSONL
    /// and a column of the CSV.
    #[serde(flatten)]
    pub losses: BTreeMap<String, f64>,
    /// Pearson r of learned vs ground-truth returns over this epoch's episodes of all contexts.
    pub pearson_r_epoch: Option<f64>,
}

/// The CSV columns before the loss parts (`loss_total` last) and after them.
const HEADER_HEAD: &str = "epoch,context,split,env_steps,wall_s,ground_truth_return,ground_truth_return_std,learned_return,learned_return_std,episode_length,expert_return,random_return,oracle_return,normalized_score,oracle_normalized_score,train_reward,train_reward_ground_truth,loss_total";
const HEADER_TAIL: &str = "pearson_r_epoch";

fn opt(x: Option<f64>) -> String {
    x.map(|v| format!("{v}")).unwrap_or_default()
}

impl MetricsRow {
    /// One CSV line, the loss parts in the order of `loss_names` (empty where absent).
    fn csv(&self, loss_names: &[&str]) -> String {
        let parts: String = loss_names
            .iter()
            .map(|n| format!(",{}", opt(self.losses.get(*n).copied())))
            .collect();
        format!(
            "{},{},{},{},{:.3},{},{},{},{},{},{},{},{},{},{},{},{},{}{parts},{}",
            self.epoch,
            self.context,
            self.split,
            self.env_steps,
            self.wall_s,
            self.ground_truth_return,
            self.ground_truth_return_std,
            self.learned_return,
            self.learned_return_std,
            opt(self.episode_length),
            self.expert_return,
            self.random_return,
            opt(self.oracle_return),
            opt(self.normalized_score),
            opt(self.oracle_normalized_score),
            self.train_reward,
            self.train_reward_ground_truth,
            self.loss_total,
            opt(self.pearson_r_epoch),
        )
    }
}

/// Reads `metrics.jsonl` (missing file = no rows); a malformed line is an error naming it.
pub fn read_rows(path: &Path) -> anyhow::Result<Vec<MetricsRow>> {
    crate::data::read_jsonl(path)
}

/// Writes all rows to `<dir>/metrics.jsonl` and `<dir>/metrics.csv` (each atomically); the
/// CSV has a column per name of `loss_names` (the method's loss parts) after `loss_total`.
pub fn write_all(dir: &Path, rows: &[MetricsRow], loss_names: &[&str]) -> anyhow::Result<()> {
    let mut jsonl = String::new();
    let mut csv = String::from(HEADER_HEAD);
    for n in loss_names {
        csv.push(',');
        csv.push_str(n);
    }
    csv.push_str(&format!(",{HEADER_TAIL}\n"));
    for r in rows {
        jsonl.push_str(&serde_json::to_string(r)?);
        jsonl.push('\n');
        csv.push_str(&r.csv(loss_names));
        csv.push('\n');
    }
    crate::data::write_atomic(&dir.join("metrics.jsonl"), jsonl.as_bytes())?;
    crate::data::write_atomic(&dir.join("metrics.csv"), csv.as_bytes())?;
    write_tensorboard(dir, rows)
}

/// The run's TensorBoard log, beside the metrics (`tensorboard --logdir <run>`).
pub const TENSORBOARD_FILE: &str = "tensorboard/events.out.tfevents.contrairl-gpu";

/// Every numeric column of every row as the scalar `<column>/<context>` at step = epoch and
/// wall time = the row's `wall_s`, in `<dir>/`[`TENSORBOARD_FILE`]: rewritten whole with the
/// metrics (atomically), so a resumed run holds each step once.
fn write_tensorboard(dir: &Path, rows: &[MetricsRow]) -> anyhow::Result<()> {
    use crate::data::tfevents::{encode, Scalar};
    let mut scalars = Vec::new();
    for r in rows {
        let serde_json::Value::Object(fields) = serde_json::to_value(r)? else {
            unreachable!("a metrics row serialises to an object")
        };
        for (column, v) in fields {
            if matches!(column.as_str(), "epoch" | "context" | "split") {
                continue;
            }
            if let Some(x) = v.as_f64() {
                scalars.push(Scalar {
                    tag: format!("{column}/{}", r.context),
                    step: r.epoch as i64,
                    wall_time: r.wall_s,
                    value: x as f32,
                });
            }
        }
    }
    let path = dir.join(TENSORBOARD_FILE);
    std::fs::create_dir_all(path.parent().expect("the file has a folder"))?;
    crate::data::write_atomic(&path, &encode(&scalars))
}
