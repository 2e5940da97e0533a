//! Reward inspection of a trained run: what the learned reward R(s, d, g) rewards (any method),
//! measured on the probe's episodes ([`crate::irl::eval::probe::collect`]: expert trajectories — held
//! out for target contexts —, uniform-random and learner episodes of every context).
//!
//! - **Reward by phase**: per context, behaviour and bin of ψ (equal bins of [0, 1]), the mean
//!   per-step reward under the context's own (d, g), each step at its phase
//!   ([`crate::irl::eval::step_phases`], the labelling evaluation and SAC use).
//! - **Cross-context preference**: entry (c, c') is the mean per-step R(·; d_c, g_c) over the
//!   expert states of context c'. A reward that has learned its context scores its own
//!   context's experts highest: the diagonal wins its row.
//! - **What else each reward pays for**: per row, the best other context's experts against the
//!   row's own experts and its uniform-random episodes. A runner-up far above random is a
//!   behaviour SAC can settle in (docs/experiments/stability.md).
//!
//! [`Inspection::write`] puts `reward_by_phase.csv`, `preference.csv` and `inspect.md` into a
//! directory; `report::inspection` draws the heat maps beside them.
//!
//! - [`slope`]: the reward along a degraded expert policy.
//! - [`final_reward_curve`]: every epoch's policies scored by the final reward.
//! - [`latent`]: latent maps of the abstractions (PCA) and what factor each space carries.
//! - [`replay_fit`]: the learned against the true reward on the learner's replay.
//! - [`reward_check`]: all of the above for one trained run (`reward-check`).

pub mod final_reward_curve;
pub mod latent;
pub mod replay_fit;
pub mod reward_check;
pub mod slope;

use std::path::{Path, PathBuf};

use crate::engine::Backend;
use crate::envs::Split;

use crate::data::write_atomic;
use crate::irl::eval::probe::{Behaviour, ProbeTrajectory};
use crate::irl::eval::{step_phases, LearnedScorer};

/// ψ is an f32 (t / T), so t / T on a bin edge may land a hair below it; within this many
/// bin widths of an edge a step counts in the upper bin. Smaller than the 1 / T spacing of
/// steps for any bin count up to T.
const EDGE_EPS: f64 = 1e-4;

/// Bin of phase ψ among `bins` equal bins `[k/bins, (k+1)/bins)` of [0, 1]; ψ = 1 falls in
/// the last bin.
pub fn phase_bin(psi: f32, bins: usize) -> usize {
    let x = (psi.clamp(0.0, 1.0) as f64 * bins as f64 + EDGE_EPS).floor();
    (x as usize).min(bins - 1)
}

/// `[lo, hi)` of bin `k` of `bins`.
pub fn bin_edges(k: usize, bins: usize) -> (f64, f64) {
    (k as f64 / bins as f64, (k + 1) as f64 / bins as f64)
}

/// A running mean of rewards.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Mean {
    pub sum: f64,
    pub count: usize,
}

impl Mean {
    pub fn add(&mut self, rewards: &[f32]) {
        self.sum += rewards.iter().map(|&r| r as f64).sum::<f64>();
        self.count += rewards.len();
    }
    /// The mean; `None` without data.
    pub fn value(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum / self.count as f64)
    }
}

/// Mean reward per phase bin: `bins[k]` holds the steps whose ψ falls in bin k.
#[derive(Clone, Debug, PartialEq)]
pub struct PhaseProfile {
    pub bins: Vec<Mean>,
}

impl PhaseProfile {
    pub fn new(bins: usize) -> Self {
        PhaseProfile {
            bins: vec![Mean::default(); bins],
        }
    }

    /// Adds rewards `(T,)` at phases `(T,)`.
    pub fn add(&mut self, rewards: &[f32], phases: &[f32]) {
        assert_eq!(rewards.len(), phases.len(), "one phase per reward");
        let n = self.bins.len();
        for (&r, &psi) in rewards.iter().zip(phases) {
            self.bins[phase_bin(psi, n)].add(&[r]);
        }
    }

    /// The mean over all bins together.
    pub fn overall(&self) -> Mean {
        self.bins.iter().fold(Mean::default(), |a, m| Mean {
            sum: a.sum + m.sum,
            count: a.count + m.count,
        })
    }
}

/// The `(M, M)` cross-context preference matrix.
#[derive(Clone, Debug, PartialEq)]
pub struct Preference {
    pub m: usize,
    /// `(M, M)` row-major: `means[c · M + c']` = R(·; d_c, g_c) over the experts of c'.
    pub means: Vec<Mean>,
}

impl Preference {
    pub fn value(&self, row: usize, col: usize) -> Option<f64> {
        self.means[row * self.m + col].value()
    }

    /// The column (and its value) scoring highest under row `row`'s reward among the columns
    /// with data, leaving out `skip`.
    fn best(&self, row: usize, skip: Option<usize>) -> Option<(usize, f64)> {
        (0..self.m)
            .filter(|&c| Some(c) != skip)
            .filter_map(|c| self.value(row, c).map(|v| (c, v)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// The column whose experts score highest under row `row`'s reward (`None`: no data).
    pub fn winner(&self, row: usize) -> Option<usize> {
        self.best(row, None).map(|(c, _)| c)
    }

    /// The other context whose experts score highest under row `row`'s reward: the behaviour
    /// this reward pays for besides its own (`None`: no other column has data).
    pub fn runner_up(&self, row: usize) -> Option<(usize, f64)> {
        self.best(row, Some(row))
    }

    /// `(K, M)`: rows whose own context wins, of the rows with data.
    pub fn diagonal_wins(&self) -> (usize, usize) {
        let winners: Vec<Option<usize>> = (0..self.m).map(|r| self.winner(r)).collect();
        let rows = winners.iter().flatten().count();
        let wins = winners
            .iter()
            .enumerate()
            .filter(|(r, w)| **w == Some(*r))
            .count();
        (wins, rows)
    }
}

/// Everything the inspection measured.
#[derive(Clone, Debug, PartialEq)]
pub struct Inspection {
    pub env: String,
    /// Context names `(M,)`, table order.
    pub contexts: Vec<String>,
    /// `(M,)`.
    pub splits: Vec<Split>,
    pub bins: usize,
    /// `(M, 3)` row-major: the profile of context m and behaviour `Behaviour::ALL[k]`.
    pub by_phase: Vec<PhaseProfile>,
    pub preference: Preference,
}

fn behaviour_index(b: Behaviour) -> usize {
    Behaviour::ALL
        .iter()
        .position(|&x| x == b)
        .expect("every behaviour is in ALL")
}

/// Measures both views on the probe's `trajectories` with `bins` phase bins.
pub fn inspect<B: Backend>(
    scorer: &mut LearnedScorer<'_, B>,
    trajectories: &[ProbeTrajectory],
    bins: usize,
) -> anyhow::Result<Inspection> {
    anyhow::ensure!(bins >= 1, "the phase needs at least one bin");
    let table = scorer.table;
    Ok(Inspection {
        env: table.env.to_string(),
        contexts: table.contexts.iter().map(|c| c.name.clone()).collect(),
        splits: table.contexts.iter().map(|c| c.split).collect(),
        bins,
        by_phase: by_phase(scorer, trajectories, bins)?,
        preference: preference(scorer, trajectories)?,
    })
}

/// `(M, 3)` phase profiles: every episode under its own context's reward.
fn by_phase<B: Backend>(
    scorer: &mut LearnedScorer<'_, B>,
    trajectories: &[ProbeTrajectory],
    bins: usize,
) -> anyhow::Result<Vec<PhaseProfile>> {
    let table = scorer.table;
    let k = Behaviour::ALL.len();
    let mut out = vec![PhaseProfile::new(bins); table.contexts.len() * k];
    for tr in trajectories {
        let c = &table.contexts[tr.context];
        let r = scorer.rewards(&tr.obs, c)?;
        out[tr.context * k + behaviour_index(tr.behaviour)].add(&r, &step_phases(r.len()));
    }
    Ok(out)
}

/// The preference matrix: every context's reward on every context's expert episodes.
fn preference<B: Backend>(
    scorer: &mut LearnedScorer<'_, B>,
    trajectories: &[ProbeTrajectory],
) -> anyhow::Result<Preference> {
    let table = scorer.table;
    let m = table.contexts.len();
    let mut means = vec![Mean::default(); m * m];
    let experts: Vec<&ProbeTrajectory> = trajectories
        .iter()
        .filter(|t| t.behaviour == Behaviour::Expert)
        .collect();
    for row in &table.contexts {
        for tr in &experts {
            let r = scorer.rewards(&tr.obs, row)?;
            means[row.id * m + tr.context].add(&r);
        }
    }
    Ok(Preference { m, means })
}

/// `env/dynamics/goal` → `dynamics/goal` (the env is in every title).
pub fn short(name: &str) -> &str {
    name.split_once('/').map_or(name, |(_, rest)| rest)
}

/// Digits that print the edges of `bins` bins exactly (to 3 places).
fn edge_digits(bins: usize) -> usize {
    match bins {
        b if 10 % b == 0 => 1,
        b if 100 % b == 0 => 2,
        _ => 3,
    }
}

/// A markdown cell: the signed value to 3 places, or `n/a`.
fn signed(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".into(), |v| format!("{v:+.3}"))
}

fn csv_value(v: Option<f64>) -> String {
    v.map_or_else(String::new, |v| format!("{v}"))
}

impl Inspection {
    /// The profile of context `m` and behaviour `b`.
    pub fn profile(&self, m: usize, b: Behaviour) -> &PhaseProfile {
        &self.by_phase[m * Behaviour::ALL.len() + behaviour_index(b)]
    }

    /// A phase bin's edges as a column label.
    pub fn bin_label(&self, k: usize) -> String {
        let (lo, hi) = bin_edges(k, self.bins);
        let p = edge_digits(self.bins);
        format!("{lo:.p$}–{hi:.p$}")
    }

    /// A context as a row label: `dynamics/goal (split)`.
    pub fn row_label(&self, m: usize) -> String {
        format!("{} ({})", short(&self.contexts[m]), self.splits[m])
    }

    /// `reward_by_phase.csv`: one line per context × behaviour × bin (mean empty when the bin
    /// holds no step).
    pub fn phase_csv(&self) -> String {
        let mut s =
            String::from("context,split,behaviour,phase_bin,phase_lo,phase_hi,mean_reward,count\n");
        for (m, name) in self.contexts.iter().enumerate() {
            for b in Behaviour::ALL {
                for (k, mean) in self.profile(m, b).bins.iter().enumerate() {
                    let (lo, hi) = bin_edges(k, self.bins);
                    s.push_str(&format!(
                        "{name},{},{b},{k},{lo},{hi},{},{}\n",
                        self.splits[m],
                        csv_value(mean.value()),
                        mean.count
                    ));
                }
            }
        }
        s
    }

    /// `preference.csv`: the `(M, M)` matrix with a row per reward, a column per expert set,
    /// and the winning column of each row.
    pub fn preference_csv(&self) -> String {
        let p = &self.preference;
        let mut s = format!("reward_of,split,{},winner\n", self.contexts.join(","));
        for (r, name) in self.contexts.iter().enumerate() {
            let values: Vec<String> = (0..p.m).map(|c| csv_value(p.value(r, c))).collect();
            let winner = p.winner(r).map_or("", |c| self.contexts[c].as_str());
            s.push_str(&format!(
                "{name},{},{},{winner}\n",
                self.splits[r],
                values.join(",")
            ));
        }
        s
    }

    /// Markdown: the phase profiles (expert, random, learner rows per context) and the
    /// preference matrix with each row's winner in bold.
    pub fn markdown(&self) -> String {
        self.phase_markdown() + &self.preference_markdown()
    }

    fn phase_markdown(&self) -> String {
        let bins: Vec<String> = (0..self.bins).map(|k| self.bin_label(k)).collect();
        let mut s = format!(
            "\n### Learned reward by phase ({}: mean per-step R(s, d, g) under the context's own d, g; {} bins of ψ)\n\n\
             Expert rows of target contexts are held-out trajectories; \"expert first\" counts the bins where experts score above both random and learner.\n\n\
             | context | behaviour | {} | all | expert first |\n|---|---|{}---:|---:|\n",
            self.env,
            self.bins,
            bins.join(" | "),
            "---:|".repeat(self.bins)
        );
        for m in 0..self.contexts.len() {
            for b in Behaviour::ALL {
                let p = self.profile(m, b);
                let cells: Vec<String> = p.bins.iter().map(|x| signed(x.value())).collect();
                let (name, first) = match b {
                    Behaviour::Expert => (self.row_label(m), self.expert_first(m)),
                    _ => (String::new(), String::new()),
                };
                s.push_str(&format!(
                    "| {name} | {b} | {} | {} | {first} |\n",
                    cells.join(" | "),
                    signed(p.overall().value())
                ));
            }
        }
        s
    }

    /// `"K/N"`: bins of context `m` where experts beat random and learner, of those with all
    /// three.
    fn expert_first(&self, m: usize) -> String {
        let get = |b, k: usize| self.profile(m, b).bins[k].value();
        let (mut wins, mut bins) = (0, 0);
        for k in 0..self.bins {
            let (Some(e), Some(r), Some(l)) = (
                get(Behaviour::Expert, k),
                get(Behaviour::Random, k),
                get(Behaviour::Learner, k),
            ) else {
                continue;
            };
            bins += 1;
            wins += usize::from(e > r && e > l);
        }
        format!("{wins}/{bins}")
    }

    fn preference_markdown(&self) -> String {
        let p = &self.preference;
        let cols: Vec<&str> = self.contexts.iter().map(|c| short(c)).collect();
        let mut s = format!(
            "\n### Cross-context preference ({}: row = whose reward R(·; d, g), column = whose expert states, mean per-step reward; **bold** = the row's highest)\n\n\
             | reward of \\ experts of | {} | own experts first? |\n|---|{}---|\n",
            self.env,
            cols.join(" | "),
            "---:|".repeat(p.m)
        );
        for r in 0..p.m {
            let w = p.winner(r);
            let cells: Vec<String> = (0..p.m)
                .map(|c| match p.value(r, c) {
                    None => "n/a".into(),
                    Some(v) if w == Some(c) => format!("**{v:+.3}**"),
                    Some(v) => format!("{v:+.3}"),
                })
                .collect();
            let verdict = match w {
                None => "n/a".to_string(),
                Some(c) if c == r => "yes".to_string(),
                Some(c) => format!("no: {}", cols[c]),
            };
            s.push_str(&format!(
                "| {} | {} | {verdict} |\n",
                self.row_label(r),
                cells.join(" | ")
            ));
        }
        let (k, rows) = p.diagonal_wins();
        s.push_str(&format!("\nDiagonal wins in {k} of {rows} rows.\n"));
        s + &self.runner_up_markdown()
    }

    /// Per context: its reward on its own experts, on the best other context's experts and on
    /// its own uniform-random episodes; "trap" = runner-up − random, in reward per step.
    fn runner_up_markdown(&self) -> String {
        let p = &self.preference;
        let mut s = String::from(
            "\n### What else each reward pays for (mean per-step R of the row's reward; trap = runner-up − random: \
             how much better than random another context's behaviour scores)\n\n\
             | reward of | own experts | runner-up experts | runner-up | random | trap |\n|---|---:|---|---:|---:|---:|\n",
        );
        for r in 0..p.m {
            let random = self.profile(r, Behaviour::Random).overall().value();
            let (name, value) = match p.runner_up(r) {
                Some((c, v)) => (short(&self.contexts[c]).to_string(), Some(v)),
                None => ("n/a".to_string(), None),
            };
            let trap = value.zip(random).map(|(v, q)| v - q);
            s.push_str(&format!(
                "| {} | {} | {name} | {} | {} | {} |\n",
                self.row_label(r),
                signed(p.value(r, r)),
                signed(value),
                signed(random),
                signed(trap)
            ));
        }
        s
    }

    /// Writes the CSVs and `inspect.md` (`preamble` then [`Inspection::markdown`]) into `dir`
    /// (created); returns the paths written. The heat maps are drawn by
    /// `report::inspection::write_heatmaps`.
    pub fn write(&self, dir: &Path, preamble: &str) -> anyhow::Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
        let mut written = Vec::new();
        let mut text = |name: &str, body: String| {
            let path = dir.join(name);
            write_atomic(&path, body.as_bytes())?;
            written.push(path);
            anyhow::Ok(())
        };
        text("reward_by_phase.csv", self.phase_csv())?;
        text("preference.csv", self.preference_csv())?;
        text("inspect.md", format!("{preamble}{}", self.markdown()))?;
        Ok(written)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steps t = 1..=1000 at ψ = t/1000 with reward t: bin 0 holds t = 1..99, bins 1..8 a
    /// hundred steps each (t = 100k..100k+99, step 700 included despite f32 rounding), bin 9
    /// holds t = 900..=1000.
    #[test]
    fn phase_bins_split_an_episode_at_the_edges() {
        let phases = step_phases(1000);
        let rewards: Vec<f32> = (1..=1000).map(|t| t as f32).collect();
        let mut p = PhaseProfile::new(10);
        p.add(&rewards, &phases);
        let counts: Vec<usize> = p.bins.iter().map(|m| m.count).collect();
        assert_eq!(counts, [99, 100, 100, 100, 100, 100, 100, 100, 100, 101]);
        assert_eq!(p.bins[0].value(), Some(50.0));
        assert_eq!(p.bins[7].value(), Some(749.5));
        assert_eq!(p.bins[9].value(), Some(950.0));
        assert_eq!(p.overall().value(), Some(500.5));
        assert_eq!(PhaseProfile::new(3).bins[1].value(), None);
        assert_eq!(phase_bin(0.0, 4), 0);
        assert_eq!(phase_bin(1.0, 4), 3);
        assert_eq!(phase_bin(0.7, 10), 7);
        assert_eq!(bin_edges(2, 4), (0.5, 0.75));
    }

    fn matrix(rows: &[[f64; 3]]) -> Preference {
        Preference {
            m: 3,
            means: rows
                .iter()
                .flatten()
                .map(|&v| Mean {
                    sum: 2.0 * v,
                    count: if v.is_nan() { 0 } else { 2 },
                })
                .collect(),
        }
    }

    #[test]
    fn preference_winners_and_diagonal_count() {
        let p = matrix(&[[0.9, 0.1, 0.2], [0.5, 0.4, 0.3], [f64::NAN, 0.0, 0.7]]);
        assert_eq!(p.winner(0), Some(0));
        assert_eq!(p.winner(1), Some(0), "row 1 prefers context 0's experts");
        assert_eq!(p.winner(2), Some(2));
        assert_eq!(p.value(2, 0), None);
        assert_eq!(p.diagonal_wins(), (2, 3));
        assert_eq!(p.runner_up(0), Some((2, 0.2)));
        assert_eq!(
            p.runner_up(1),
            Some((0, 0.5)),
            "the winner when the diagonal loses"
        );
        assert_eq!(
            p.runner_up(2),
            Some((1, 0.0)),
            "columns without data are skipped"
        );
        let empty = matrix(&[[f64::NAN; 3], [0.0, 1.0, 0.0], [f64::NAN; 3]]);
        assert_eq!(empty.winner(0), None);
        assert_eq!(empty.diagonal_wins(), (1, 1));
    }

    #[test]
    fn tables_name_every_cell_and_the_winner() {
        let names = ["e/a/x", "e/b/y", "e/c/z"];
        let by_phase = (0..9)
            .map(|i| {
                let mut p = PhaseProfile::new(2);
                p.add(&[i as f32, 1.0], &[0.1, 0.9]);
                p
            })
            .collect();
        let ins = Inspection {
            env: "e".into(),
            contexts: names.iter().map(|s| s.to_string()).collect(),
            splits: vec![Split::Source, Split::Target, Split::Source],
            bins: 2,
            by_phase,
            preference: matrix(&[[0.9, 0.1, 0.2], [0.5, 0.4, 0.3], [0.0, 0.0, 0.7]]),
        };
        let csv = ins.phase_csv();
        assert_eq!(csv.lines().count(), 1 + 3 * 3 * 2);
        assert!(csv.contains("e/b/y,target,random,0,0,0.5,4,1\n"), "{csv}");
        let pref = ins.preference_csv();
        assert_eq!(pref.lines().count(), 4);
        assert!(pref.contains("e/b/y,target,0.5,0.4,0.3,e/a/x\n"), "{pref}");
        let md = ins.markdown();
        assert!(
            md.contains("| no: a/x |") && md.contains("**+0.700**"),
            "{md}"
        );
        assert!(md.contains("Diagonal wins in 2 of 3 rows."), "{md}");
        assert!(md.contains("| 0.0–0.5 | 0.5–1.0 |"), "{md}");
        // row a/x: random episodes (profile 1) average 1.0, runner-up c/z's experts 0.2
        assert!(
            md.contains("| +0.900 | c/z | +0.200 | +1.000 | -0.800 |"),
            "{md}"
        );
    }
}
