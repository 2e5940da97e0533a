//! Where a group's epochs spend their time: each run's `timings.csv` (wall and CPU seconds by
//! phase per epoch, written by `train`) averaged over its epochs after the first (the first
//! also fills the replay with random actions) and over the group's runs, with the CPU share
//! that says whether the runs had their threads (a busy machine reads slow).

use std::fmt::Write as _;

use crate::engine::clock::{share_words, BUSY_SHARE};

use super::groups::Group;
use super::runs::RunRecord;

pub const CSV_HEADER: &str =
    "group,env,method,phase,seconds_per_epoch,share,cpu_seconds_per_epoch,cpu_share\n";

/// One group's mean seconds per epoch by phase (first-seen order; `epoch` is the whole).
pub struct GroupTimes {
    pub group: usize,
    pub phases: Vec<(String, f64)>,
    /// Mean CPU seconds per epoch by phase, where every averaged row has them.
    pub cpu: Option<Vec<f64>>,
    /// CPU time / (wall time × threads) over the averaged epochs (`None`: rows without CPU
    /// time, written before the CPU clock).
    pub cpu_share: Option<f64>,
    /// The runs' threads (the most seen), for the share's words.
    pub threads: usize,
    /// Epochs averaged, over all its runs.
    pub epochs: usize,
}

/// One row of `timings.csv`.
struct Row {
    epoch: usize,
    phase: String,
    wall: f64,
    /// `(cpu seconds, threads)`; `None` in rows written before the CPU clock.
    cpu: Option<(f64, usize)>,
}

/// The rows of `run`'s `timings.csv` (none when it has no such file: runs made before it
/// existed, or not started). Rows are `epoch,phase,seconds,cpu_seconds,threads`, or
/// `epoch,phase,seconds` in runs written before the CPU clock (a run resumed across it has
/// both).
fn read(run: &RunRecord) -> anyhow::Result<Vec<Row>> {
    let path = run.dir.join(crate::irl::run::TIMINGS);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(Vec::new());
    };
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let parse = || -> Option<Row> {
            let cpu = match f.len() {
                3 => None,
                5 => Some((f[3].parse().ok()?, f[4].parse().ok()?)),
                _ => return None,
            };
            Some(Row {
                epoch: f[0].parse().ok()?,
                phase: f[1].to_string(),
                wall: f[2].parse().ok()?,
                cpu,
            })
        };
        let Some(row) = parse() else {
            anyhow::bail!(
                "{}:{}: malformed row `{line}` (want epoch,phase,seconds,cpu_seconds,threads)",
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
        let mut sums: Vec<(String, f64, f64)> = Vec::new();
        let (mut epochs, mut all_cpu) = (0, true);
        // the whole epochs' CPU seconds and available thread-seconds
        let (mut cpu_epochs, mut avail) = (0.0, 0.0);
        let mut threads_seen: Vec<usize> = Vec::new();
        for &i in &g.runs {
            let rows = read(&runs[i])?;
            let mut seen = std::collections::BTreeSet::new();
            for r in rows.into_iter().filter(|r| r.epoch > 1) {
                seen.insert(r.epoch);
                let cpu = r.cpu.map_or(0.0, |c| c.0);
                all_cpu &= r.cpu.is_some();
                if let (Some((c, t)), "epoch") = (r.cpu, r.phase.as_str()) {
                    cpu_epochs += c;
                    avail += r.wall * t as f64;
                    threads_seen.push(t);
                }
                match sums.iter_mut().find(|(p, _, _)| *p == r.phase) {
                    Some((_, s, c)) => {
                        *s += r.wall;
                        *c += cpu;
                    }
                    None => sums.push((r.phase, r.wall, cpu)),
                }
            }
            epochs += seen.len();
        }
        if epochs > 0 {
            let n = epochs as f64;
            threads_seen.sort_unstable();
            let threads = most_common(&threads_seen).unwrap_or(1);
            out.push(GroupTimes {
                group: gi,
                cpu: all_cpu.then(|| sums.iter().map(|(_, _, c)| c / n).collect()),
                cpu_share: (all_cpu && avail > 0.0).then(|| cpu_epochs / avail),
                phases: sums.into_iter().map(|(p, s, _)| (p, s / n)).collect(),
                threads,
                epochs,
            });
        }
    }
    Ok(out)
}

/// The most frequent value of a sorted slice.
fn most_common(sorted: &[usize]) -> Option<usize> {
    sorted
        .chunk_by(|a, b| a == b)
        .max_by_key(|run| run.len())
        .map(|run| run[0])
}

/// The share of `t` in words (`n/a` without CPU times).
fn share_cell(t: &GroupTimes) -> String {
    t.cpu_share
        .map_or_else(|| "n/a".into(), |s| format!("{:.0}%", 100.0 * s))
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
| group | env | method | variant | s per epoch | × ConTraIRL | CPU share | threads | epochs averaged |\n|---|---|---|---|---:|---:|---:|---:|---:|\n",
    );
    for ((gi, secs, ratio), t) in epoch_costs(times, groups).into_iter().zip(times) {
        let g = &groups[gi];
        let ratio = ratio.map_or_else(|| "n/a".into(), |r| format!("{r:.2}"));
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {secs:.2} | {ratio} | {} | {} | {} |",
            g.id,
            g.env,
            g.method,
            g.label,
            share_cell(t),
            t.threads,
            t.epochs
        );
    }
    md.push_str(
        "\nCPU share: the process's CPU time over wall time × threads, over the whole epochs; \
         near 100% the runs had their cores, well below it the machine was busy (or the runs \
         oversubscribed it) and the seconds read slow.\n",
    );
    let busy: Vec<String> = times
        .iter()
        .filter(|t| t.cpu_share.is_some_and(|s| s < BUSY_SHARE))
        .map(|t| format!("{} ({})", groups[t.group].id, share_cell(t)))
        .collect();
    if !busy.is_empty() {
        let _ = writeln!(
            md,
            "\n**Below 80% of their threads**: {} — compare their times with care.",
            busy.join(", ")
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
        let share = t
            .cpu_share
            .map_or_else(|| "no CPU times".into(), |s| share_words(s, t.threads));
        let _ = writeln!(
            md,
            "\n{} ({}, {}, {}): {:.2} s per epoch, mean of {} epochs after the first; {share}\n\n| phase | s per epoch | share | CPU s per epoch |\n|---|---:|---:|---:|",
            g.id, g.env, g.method, g.label, total, t.epochs
        );
        for (k, (p, s)) in t.phases.iter().enumerate().filter(|(_, p)| p.0 != "epoch") {
            let cpu = t
                .cpu
                .as_ref()
                .map_or_else(|| "n/a".into(), |c| format!("{:.3}", c[k]));
            let _ = writeln!(
                md,
                "| {p} | {s:.3} | {:.1}% | {cpu} |",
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
        for (k, (p, s)) in t.phases.iter().enumerate() {
            // the phase's own CPU share: its CPU seconds over its wall seconds × threads
            let (cpu, share) = match &t.cpu {
                Some(c) => (
                    format!("{:.6}", c[k]),
                    format!("{:.4}", c[k] / (s * t.threads as f64).max(1e-12)),
                ),
                None => (String::new(), String::new()),
            };
            let _ = writeln!(
                out,
                "{},{},{},{p},{s:.6},{:.4},{cpu},{share}",
                g.id,
                g.env,
                g.method,
                s / total
            );
        }
    }
}
