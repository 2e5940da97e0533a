//! The heat maps of a reward inspection (`reward-check`): the mean learned reward by phase
//! per context and behaviour, and the cross-context preference matrix, as PNG.

use std::path::{Path, PathBuf};

use crate::irl::eval::probe::Behaviour;
use crate::irl::inspect::{short, Inspection};

use super::heatmap::{write_png, Heatmap};

/// Heat map of behaviour `b`: rows = contexts, columns = phase bins.
fn phase_heatmap(ins: &Inspection, b: Behaviour, title: &str) -> Heatmap {
    let m = ins.contexts.len();
    Heatmap {
        title: title.to_string(),
        rows: (0..m).map(|i| ins.row_label(i)).collect(),
        cols: (0..ins.bins).map(|k| ins.bin_label(k)).collect(),
        x_label: "phase ψ".into(),
        values: (0..m)
            .flat_map(|i| ins.profile(i, b).bins.iter().map(|x| x.value()))
            .map(|v| v.unwrap_or(f64::NAN))
            .collect(),
        marked: Vec::new(),
    }
}

fn preference_heatmap(ins: &Inspection) -> Heatmap {
    let p = &ins.preference;
    let (k, rows) = p.diagonal_wins();
    Heatmap {
        title: format!(
            "{}: mean learned reward of row context's R on column context's expert states (diagonal wins {k} of {rows}; red = row winner)",
            ins.env
        ),
        rows: (0..p.m).map(|r| ins.row_label(r)).collect(),
        cols: ins.contexts.iter().map(|c| short(c).to_string()).collect(),
        x_label: "expert states of".into(),
        values: (0..p.m * p.m)
            .map(|i| p.value(i / p.m, i % p.m).unwrap_or(f64::NAN))
            .collect(),
        marked: (0..p.m).filter_map(|r| p.winner(r).map(|c| (r, c))).collect(),
    }
}

/// Draws `reward_by_phase_expert.png`, `reward_by_phase.png` and `preference.png` into `dir`
/// (which exists); returns the paths written.
pub fn write_heatmaps(ins: &Inspection, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let env = &ins.env;
    let expert = |what: &str| {
        phase_heatmap(
            ins,
            Behaviour::Expert,
            &format!("{env}: mean learned reward by phase, expert states{what}"),
        )
    };
    let panels = [
        (
            "reward_by_phase_expert.png",
            vec![expert(" (targets: held-out trajectories)")],
        ),
        (
            "reward_by_phase.png",
            vec![
                expert(" (targets: held-out)"),
                phase_heatmap(
                    ins,
                    Behaviour::Random,
                    &format!("{env}: uniform-random policy"),
                ),
                phase_heatmap(ins, Behaviour::Learner, &format!("{env}: learner policy")),
            ],
        ),
        ("preference.png", vec![preference_heatmap(ins)]),
    ];
    for (name, p) in panels {
        let path = dir.join(name);
        write_png(&path, &p)?;
        written.push(path);
    }
    Ok(written)
}
