//! What an epoch leaves in the run directory besides its checkpoint: its metrics rows and
//! the one-line report (`record`), and its wall time by phase (`timings.csv`).

use anyhow::Context as _;

use crate::algo::phase_times::PhaseTimes;
use crate::data::write_atomic;
use crate::engine::clock::{Spent, Stamp};
use crate::engine::Backend;
use crate::irl::eval::metrics::{write_all, MetricsRow};
use crate::irl::eval::scores::normalize;
use crate::irl::eval::ContextEval;
use crate::irl::method::Losses;
use crate::stats::pearson;

use super::dir::{TIMINGS, TIMINGS_HEADER};
use super::State;

impl<B: Backend> State<'_, B> {
    /// Appends the epoch's time by phase to `timings.csv`
    /// (`epoch,phase,seconds,cpu_seconds,threads`: wall seconds, the process's CPU seconds in
    /// them, the run's threads; `other` is the epoch's time outside the named phases, `epoch`
    /// the whole). Written after the checkpoint, so only committed epochs have rows; not part
    /// of the run's results (times differ from run to run). Returns the whole epoch's time.
    pub(super) fn write_timings(
        &self,
        epoch: usize,
        mut times: PhaseTimes,
        epoch_start: Stamp,
        threads: usize,
    ) -> anyhow::Result<Spent> {
        use std::io::Write;
        let path = self.dir.join(TIMINGS);
        let new = !path.exists();
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("writing {}", path.display()))?;
        let total = epoch_start.elapsed();
        let named = times.total();
        let other = Spent {
            wall: (total.wall - named.wall).max(0.0),
            cpu: (total.cpu - named.cpu).max(0.0),
        };
        let mut text = String::new();
        if new {
            text.push_str(TIMINGS_HEADER);
        }
        let rows = times
            .take()
            .into_iter()
            .chain([("other", other), ("epoch", total)]);
        for (phase, s) in rows {
            text.push_str(&format!(
                "{epoch},{phase},{:.6},{:.6},{threads}\n",
                s.wall, s.cpu
            ));
        }
        f.write_all(text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(total)
    }

    /// Appends this epoch's rows, rewrites metrics and summary; returns the one-line report.
    pub(super) fn record(
        &mut self,
        epoch: usize,
        evals: &[ContextEval],
        losses: &Losses,
        wall: f64,
    ) -> anyhow::Result<String> {
        let (x, y): (Vec<f64>, Vec<f64>) = evals
            .iter()
            .flat_map(|e| {
                e.learned_returns
                    .iter()
                    .copied()
                    .zip(e.ground_truth_returns.iter().copied())
            })
            .unzip();
        let r_epoch = pearson(&x, &y);
        let rewards = self.trainer.env_loop().last_rewards.clone();
        for (m, e) in evals.iter().enumerate() {
            let (gt, gt_std) = e.ground_truth();
            let (lr, lr_std) = e.learned();
            let s = e.normalized_score();
            let random = self.random_returns[m];
            let oracle = self
                .oracle
                .as_ref()
                .and_then(|o| o.returns.get(&e.context).copied());
            self.rows.push(MetricsRow {
                random_return: random,
                oracle_return: oracle,
                oracle_normalized_score: oracle.and_then(|o| normalize(gt, random, o)),
                epoch,
                context: e.context.clone(),
                split: e.split.clone(),
                env_steps: self.trainer.env_loop().timesteps,
                wall_s: wall,
                ground_truth_return: gt,
                ground_truth_return_std: gt_std,
                learned_return: lr,
                learned_return_std: lr_std,
                episode_length: Some(e.episode_length()),
                expert_return: e.expert_return,
                normalized_score: s.is_finite().then_some(s),
                train_reward: rewards.train_reward.get(m).copied().unwrap_or(f32::NAN) as f64,
                train_reward_ground_truth: rewards
                    .ground_truth_reward
                    .get(m)
                    .copied()
                    .unwrap_or(f32::NAN) as f64,
                loss_total: losses.total as f64,
                losses: losses
                    .parts
                    .iter()
                    .map(|&(n, v)| (n.to_string(), v as f64))
                    .collect(),
                pearson_r_epoch: r_epoch,
            });
        }
        write_all(&self.dir, &self.rows, self.model.loss_names())?;
        write_atomic(&self.dir.join("summary.md"), self.summary().as_bytes())?;
        let this_epoch: Vec<MetricsRow> = self
            .rows
            .iter()
            .filter(|r| r.epoch == epoch)
            .cloned()
            .collect();
        let mean = |split: &str, f: &dyn Fn(&MetricsRow) -> Option<f64>| {
            let v: Vec<f64> = this_epoch
                .iter()
                .filter(|r| r.split == split)
                .filter_map(f)
                .collect();
            if v.is_empty() {
                "n/a".to_string()
            } else {
                let (m, s) = crate::stats::mean_std(&v);
                format!("{m:.3} ± {s:.3}")
            }
        };
        let oracle_part = if self.oracle.is_some() {
            format!(
                "oracle-normalised targets {}, sources {}; ",
                mean("target", &|r| r.oracle_normalized_score),
                mean("source", &|r| r.oracle_normalized_score)
            )
        } else {
            String::new()
        };
        Ok(format!(
            "epoch {epoch}/{}: {oracle_part}expert-normalised targets {}, sources {}; r = {}; L_total {:.4}; {} steps/context; {wall:.0} s",
            self.config.run.epochs,
            mean("target", &|r| r.normalized_score),
            mean("source", &|r| r.normalized_score),
            r_epoch.map(|r| format!("{r:.3}")).unwrap_or_else(|| "n/a".into()),
            losses.total,
            self.trainer.env_loop().timesteps,
        ))
    }
}
