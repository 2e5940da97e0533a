//! The run's markdown summary: target contexts like the paper's Table 1 (ground-truth return
//! of the policy trained on the learned reward, expert return, normalised score), the source
//! contexts apart, and the learned-vs-true return correlation.

use crate::algo::episodes::mean_std;

use super::eval::pearson;
use super::metrics::MetricsRow;

fn section(out: &mut String, title: &str, rows: &[&MetricsRow]) {
    out.push_str(&format!(
        "\n### {title}\n\n| context | expert return | return (mean ± std) | normalised score | learned return |\n|---|---:|---:|---:|---:|\n"
    ));
    for r in rows {
        out.push_str(&format!(
            "| {} | {:.1} | {:.1} ± {:.1} | {} | {:.1} |\n",
            r.context,
            r.expert_return,
            r.ground_truth_return,
            r.ground_truth_return_std,
            r.normalized_score
                .map(|s| format!("{s:.3}"))
                .unwrap_or_else(|| "n/a".into()),
            r.learned_return
        ));
    }
    let scores: Vec<f64> = rows.iter().filter_map(|r| r.normalized_score).collect();
    if !scores.is_empty() {
        let (m, s) = mean_std(&scores);
        out.push_str(&format!(
            "\nMean normalised score over {} contexts: **{m:.3} ± {s:.3}**\n",
            scores.len()
        ));
    }
}

/// Markdown for the last epoch in `rows` (all epochs are used for the run-level correlation).
pub fn markdown(env: &str, device: &str, rows: &[MetricsRow]) -> String {
    let Some(last) = rows.iter().map(|r| r.epoch).max() else {
        return "no evaluation yet\n".into();
    };
    let final_rows: Vec<&MetricsRow> = rows.iter().filter(|r| r.epoch == last).collect();
    let steps = final_rows.first().map_or(0, |r| r.env_steps);
    let mut out =
        format!("# ConTraIRL on {env}: epoch {last}, {steps} env steps per context ({device})\n");
    let targets: Vec<&MetricsRow> = final_rows
        .iter()
        .copied()
        .filter(|r| r.split == "target")
        .collect();
    let sources: Vec<&MetricsRow> = final_rows
        .iter()
        .copied()
        .filter(|r| r.split == "source")
        .collect();
    section(&mut out, "Target contexts (unseen pairings)", &targets);
    section(&mut out, "Source contexts", &sources);
    let (x, y): (Vec<f64>, Vec<f64>) = rows
        .iter()
        .map(|r| (r.learned_return, r.ground_truth_return))
        .unzip();
    let fmt = |r: Option<f64>| r.map(|v| format!("{v:.3}")).unwrap_or_else(|| "n/a".into());
    out.push_str(&format!(
        "\nPearson r, learned vs ground-truth return: {} over this epoch's episodes (all contexts); {} over every (epoch, context) mean of the run ({} points).\n",
        fmt(final_rows.first().and_then(|r| r.pearson_r_epoch)),
        fmt(pearson(&x, &y)),
        x.len()
    ));
    out
}
