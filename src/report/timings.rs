//! Where a group's epochs spend their time: each run's `timings.csv` (wall seconds by phase
//! per epoch, written by `train`) averaged over its epochs after the first (the first also
//! fills the replay with random actions) and over the group's runs.

use std::fmt::Write as _;

use super::groups::Group;
use super::runs::RunRecord;

pub const CSV_HEADER: &str = "group,env,method,phase,seconds_per_epoch,share\n";

/// One group's mean seconds per epoch by phase (first-seen order; `epoch` is the whole).
pub struct GroupTimes {
    pub group: usize,
    pub phases: Vec<(String, f64)>,
    /// Epochs averaged, over all its runs.
    pub epochs: usize,
}

/// `(epoch, phase, seconds)` rows of `run`'s `timings.csv` (none when it has no such file:
/// runs made before it existed, or not started).
fn read(run: &RunRecord) -> anyhow::Result<Vec<(usize, String, f64)>> {
    let path = run.dir.join(crate::irl::run::TIMINGS);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(Vec::new());
    };
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let parsed = (f.len() == 3)
            .then(|| Some((f[0].parse().ok()?, f[1].to_string(), f[2].parse().ok()?)))
            .flatten();
        let Some(row) = parsed else {
            anyhow::bail!(
                "{}:{}: malformed row `{line}` (want epoch,phase,seconds)",
                path.display(),
                i + 1
            );
        };
        rows.push(row);
    }
    Ok(rows)
}

/// The groups whose runs have timings.
pub fn group_times(runs: &[RunRecord], groups: &[Group]) -> anyhow::Result<Vec<GroupTimes>> {
    let mut out = Vec::new();
    for (gi, g) in groups.iter().enumerate() {
        let mut sums: Vec<(String, f64)> = Vec::new();
        let mut epochs = 0;
        for &i in &g.runs {
            let rows = read(&runs[i])?;
            let mut seen = std::collections::BTreeSet::new();
            for (epoch, phase, secs) in rows.into_iter().filter(|r| r.0 > 1) {
                seen.insert(epoch);
                match sums.iter_mut().find(|(p, _)| *p == phase) {
                    Some((_, s)) => *s += secs,
                    None => sums.push((phase, secs)),
                }
            }
            epochs += seen.len();
        }
        if epochs > 0 {
            for (_, s) in &mut sums {
                *s /= epochs as f64;
            }
            out.push(GroupTimes {
                group: gi,
                phases: sums,
                epochs,
            });
        }
    }
    Ok(out)
}

fn epoch_secs(t: &GroupTimes) -> f64 {
    t.phases
        .iter()
        .find(|p| p.0 == "epoch")
        .map_or(0.0, |p| p.1)
}

/// The epoch cost of every group against its env's ConTraIRL group (the one at its preset,
/// else the first): `(group index, seconds per epoch, ratio)`, the ratio `None` where the
/// env has no ConTraIRL group with timings.
fn epoch_costs(times: &[GroupTimes], groups: &[Group]) -> Vec<(usize, f64, Option<f64>)> {
    let reference = |env: &str| {
        let of_env = || {
            times.iter().filter(move |t| {
                groups[t.group].env == env && groups[t.group].method == "ConTraIRL"
            })
        };
        of_env()
            .find(|t| groups[t.group].label == "preset")
            .or_else(|| of_env().next())
            .map(epoch_secs)
    };
    times
        .iter()
        .map(|t| {
            let secs = epoch_secs(t);
            let ratio = reference(&groups[t.group].env).map(|r| secs / r.max(1e-12));
            (t.group, secs, ratio)
        })
        .collect()
}

/// One row per group: seconds per epoch and the ratio to its env's ConTraIRL epoch.
pub fn cost_markdown(times: &[GroupTimes], groups: &[Group]) -> String {
    let mut md = String::from(
        "
| group | env | method | variant | s per epoch | × ConTraIRL | epochs averaged |\n|---|---|---|---|---:|---:|---:|\n",
    );
    for ((gi, secs, ratio), t) in epoch_costs(times, groups).into_iter().zip(times) {
        let g = &groups[gi];
        let ratio = ratio.map_or_else(|| "n/a".into(), |r| format!("{r:.2}"));
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {secs:.2} | {ratio} | {} |",
            g.id, g.env, g.method, g.label, t.epochs
        );
    }
    md
}

/// A markdown table per group: seconds per epoch and share of the epoch, by phase.
pub fn markdown(times: &[GroupTimes], groups: &[Group]) -> String {
    let mut md = String::new();
    for t in times {
        let g = &groups[t.group];
        let total = epoch_secs(t);
        let _ = writeln!(
            md,
            "\n{} ({}, {}, {}): {:.2} s per epoch, mean of {} epochs after the first\n\n| phase | s per epoch | share |\n|---|---:|---:|",
            g.id, g.env, g.method, g.label, total, t.epochs
        );
        for (p, s) in t.phases.iter().filter(|p| p.0 != "epoch") {
            let _ = writeln!(
                md,
                "| {p} | {s:.3} | {:.1}% |",
                100.0 * s / total.max(1e-12)
            );
        }
    }
    md
}

pub fn csv_lines(times: &[GroupTimes], groups: &[Group], out: &mut String) {
    for t in times {
        let g = &groups[t.group];
        let total = epoch_secs(t).max(1e-12);
        for (p, s) in &t.phases {
            let _ = writeln!(
                out,
                "{},{},{},{p},{s:.6},{:.4}",
                g.id,
                g.env,
                g.method,
                s / total
            );
        }
    }
}
