//! The run's markdown summary: target contexts like the paper's Table 1, sources apart, each
//! context scored over the last `score_epochs` epochs against a uniform-random policy and
//! the oracle (SAC on the ground truth, same protocol; [`crate::irl::eval::scores`]), the paper's
//! expert-normalised score beside it, and Pearson r of learned vs true return per context.

use crate::irl::eval::metrics::MetricsRow;
use crate::irl::eval::scores::{context_scores, split_mean, ContextScore, Oracle};

/// `x` with `digits` decimals, `n/a` when absent.
fn cell_to(x: Option<f64>, digits: usize) -> String {
    x.map(|v| format!("{v:.digits$}"))
        .unwrap_or_else(|| "n/a".into())
}

fn cell(x: Option<f64>) -> String {
    cell_to(x, 3)
}

/// Whether a learner's evaluation episodes end before the time limit anywhere in `scores`
/// (a terminating env: then the tables show the episode length, the first sign of a
/// learner that falls, or that learned to).
fn episodes_end_early(scores: &[ContextScore]) -> bool {
    scores.iter().any(|s| {
        s.episode_length
            .is_some_and(|l| l < crate::envs::MAX_EPISODE_STEPS as f64 - 0.5)
    })
}

fn section(out: &mut String, title: &str, scores: &[&ContextScore], lengths: bool) {
    let (head, rule) = if lengths {
        (" learner steps |", "---:|")
    } else {
        ("", "")
    };
    out.push_str(&format!(
        "\n### {title}\n\n| context | random | expert | oracle | learner (mean ± std of epochs) | oracle-normalised | expert-normalised | r (epochs) | expert level |{head}\n|---|---:|---:|---:|---:|---:|---:|---:|---:|{rule}\n"
    ));
    for s in scores {
        let steps = if lengths {
            format!(" {} |", cell_to(s.episode_length, 1))
        } else {
            String::new()
        };
        out.push_str(&format!(
            "| {} | {:.1} | {:.1} | {} | {:.1} ± {:.1} | {} | {} | {} | {} |{steps}\n",
            s.context,
            s.random,
            s.expert,
            s.oracle
                .map(|o| format!("{o:.1}"))
                .unwrap_or_else(|| "n/a".into()),
            s.learner,
            s.learner_std,
            cell(s.oracle_normalized),
            cell(s.expert_normalized),
            cell(s.pearson_r),
            cell(s.expert_level),
        ));
    }
}

/// `mean ± std (n)` of one column over a split.
fn split_line(scores: &[ContextScore], split: &str) -> String {
    let f = |m: Option<(f64, f64, usize)>| {
        m.map(|(m, s, n)| format!("**{m:.3} ± {s:.3}** ({n})"))
            .unwrap_or_else(|| "n/a".into())
    };
    format!(
        "oracle-normalised {}, expert-normalised {}, per-context r {}; expert level {}",
        f(split_mean(scores, split, |c| c.oracle_normalized)),
        f(split_mean(scores, split, |c| c.expert_normalized)),
        f(split_mean(scores, split, |c| c.pearson_r)),
        f(split_mean(scores, split, |c| c.expert_level)),
    )
}

/// Markdown for the run of `method` (its title, e.g. `ConTraIRL`) so far: scores over the
/// last `score_epochs` epochs of `rows`.
pub fn markdown(
    method: &str,
    env: &str,
    device: &str,
    rows: &[MetricsRow],
    score_epochs: usize,
    eval_episodes: usize,
    oracle: Option<&Oracle>,
) -> String {
    let Some(last) = rows.iter().map(|r| r.epoch).max() else {
        return "no evaluation yet\n".into();
    };
    let steps = rows
        .iter()
        .find(|r| r.epoch == last)
        .map_or(0, |r| r.env_steps);
    let scores = context_scores(rows, score_epochs, eval_episodes, oracle);
    let k = scores.first().map_or(0, |s| s.epochs);
    let mut out = format!(
        "# {method} on {env}: epoch {last}, {steps} env steps per context ({device})\n\nScores are means over the last {k} epochs ({} evaluation episodes per context); oracle-normalised = (R − R_random) / (R_oracle − R_random), expert-normalised = R / R_expert; r = Pearson r of learned vs ground-truth return across all epochs of the context; expert level = the expert's own oracle-normalised score, what exact imitation of the demos reaches.\n",
        k * eval_episodes
    );
    if oracle.is_none() {
        out.push_str("\nNo oracle for this protocol in the oracle cache: make it with `contrairl-gpu train --oracle` and this run's env, preset, config and seed (`--oracle-cache` if not `runs/oracle`) to get oracle-normalised scores.\n");
    }
    let of = |split: &str| -> Vec<&ContextScore> {
        scores.iter().filter(|s| s.split == split).collect()
    };
    let lengths = episodes_end_early(&scores);
    if lengths {
        out.push_str(&format!(
            "Learner steps = the mean length of the learner's evaluation episodes over those epochs (the time limit is {}; shorter episodes ended in a fall).\n",
            crate::envs::MAX_EPISODE_STEPS
        ));
    }
    section(
        &mut out,
        "Target contexts (unseen pairings)",
        &of("target"),
        lengths,
    );
    section(&mut out, "Source contexts", &of("source"), lengths);
    out.push_str(&format!(
        "\nTargets: {}.\n\nSources: {}.\n",
        split_line(&scores, "target"),
        split_line(&scores, "source")
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(length: Option<f64>) -> Vec<MetricsRow> {
        (1..=3)
            .flat_map(|epoch| {
                ["a/x", "b/y"].map(|c| MetricsRow {
                    epoch,
                    context: c.into(),
                    split: if c == "a/x" { "target" } else { "source" }.into(),
                    ground_truth_return: 10.0 * epoch as f64,
                    expert_return: 100.0,
                    episode_length: length.map(|l| l + epoch as f64),
                    ..MetricsRow::default()
                })
            })
            .collect()
    }

    #[test]
    fn learner_steps_column_only_where_episodes_end_early() {
        let early = markdown(
            "ConTraIRL",
            "walker2d",
            "cpu",
            &rows(Some(100.0)),
            2,
            10,
            None,
        );
        assert!(early.contains("| learner steps |"), "{early}");
        // epochs 2 and 3: lengths 102 and 103
        assert!(early.contains("| 102.5 |"), "{early}");
        for full in [Some(997.0), None] {
            let md = markdown("ConTraIRL", "halfcheetah", "cpu", &rows(full), 2, 10, None);
            assert!(!md.contains("learner steps"), "{md}");
        }
    }
}
