//! `contrairl-gpu sweep`: a grid of runs (methods, envs, seeds, target fractions, label
//! noise, any config key) expanded to one `train` run directory each, named from its
//! coordinates, and run to completion here ([`local`]) or as a Slurm array ([`slurm`]);
//! finished runs are skipped and interrupted ones resumed by both.
//!
//! - [`grid`]: the grid file and its expansion into resolved, validated runs.
//! - [`plan`]: the sweep directory, each run's state, and the `train` command of each run.
//! - [`select`]: `--only`, the grid points one command acts on.
//! - [`local`], [`slurm`]: the two executors.

pub mod grid;
pub mod local;
pub mod plan;
pub mod select;
pub mod slurm;

use plan::{run_pace, RunState, Sweep};

/// `sweep --status`: one line per planned run (its state, epochs, its pace and the time it
/// has left, and why it failed when its last attempt did), counts and the time left first.
/// A run's pace is its own seconds per epoch so far; a run with no epoch yet borrows the
/// mean pace of its other seeds (the runs whose coordinates differ only in `seed`), marked ≈.
pub fn status_table(sweep: &Sweep) -> anyhow::Result<String> {
    let mut states = Vec::new();
    for e in &sweep.entries {
        let dir = sweep.run_dir(&e.name);
        states.push((sweep.state(e)?, run_pace(&dir)?));
    }
    let siblings = |e: &plan::PlanEntry| -> Vec<(String, String)> {
        e.coords.iter().filter(|c| c.0 != "seed").cloned().collect()
    };
    let sibling_pace = |e: &plan::PlanEntry| -> Option<f64> {
        let key = siblings(e);
        let paces: Vec<f64> = sweep
            .entries
            .iter()
            .zip(&states)
            .filter(|(o, _)| siblings(o) == key)
            .filter_map(|(_, (_, p))| *p)
            .collect();
        (!paces.is_empty()).then(|| paces.iter().sum::<f64>() / paces.len() as f64)
    };
    let mut words = Vec::new();
    let mut rows = String::new();
    let (mut left_total, mut unknown) = (0.0, 0);
    for (e, (state, pace)) in sweep.entries.iter().zip(&states) {
        let (word, note) = match (state, sweep.failure(&e.name)) {
            (RunState::Done { .. }, _) => ("done", String::new()),
            (RunState::Running { .. }, _) => ("running", String::new()),
            (_, Some(why)) => ("failed", why),
            (RunState::Partial { .. }, None) => ("stopped", String::new()),
            (RunState::NotStarted, None) => ("not started", String::new()),
        };
        words.push(word);
        let (pace_cell, left_cell) = match (pace, state.is_done()) {
            (Some(p), true) => (seconds(*p), String::new()),
            (_, true) => (String::new(), String::new()),
            (own, false) => {
                let todo = e.epochs.saturating_sub(state.epochs_done()) as f64;
                match own.map(|p| (p, "")).or(sibling_pace(e).map(|p| (p, "≈"))) {
                    Some((p, mark)) => {
                        left_total += todo * p;
                        (
                            format!("{mark}{}", seconds(p)),
                            format!("{mark}{}", duration(todo * p)),
                        )
                    }
                    None => {
                        unknown += 1;
                        ("—".into(), "—".into())
                    }
                }
            }
        };
        rows.push_str(&format!(
            "| {} | {word} | {}/{} | {pace_cell} | {left_cell} | {} |\n",
            e.name,
            state.epochs_done(),
            e.epochs,
            note.replace('|', "\\|")
        ));
    }
    let n = |w: &str| words.iter().filter(|x| **x == w).count();
    let (more, unmeasured) = match unknown {
        0 => ("", String::new()),
        k => ("more than ", format!("; {k} not yet measured")),
    };
    Ok(format!(
        "sweep {}: {} runs — {} done, {} running, {} stopped (resumable), {} not started, {} failed\n\
         time left: {more}{} of run time (the unfinished runs at their pace, summed: divide by the runs at a time{unmeasured})\n\n\
         | run | state | epochs | s per epoch | left | note |\n|---|---|---|---:|---:|---|\n{rows}",
        sweep.dir.display(),
        sweep.entries.len(),
        n("done"),
        n("running"),
        n("stopped"),
        n("not started"),
        n("failed"),
        duration(left_total)
    ))
}

/// A pace in seconds: whole seconds, two decimals below 10 s (a tiny run's epoch is a
/// fraction of a second, which must not read as 0).
fn seconds(secs: f64) -> String {
    if secs < 10.0 {
        format!("{secs:.2}")
    } else {
        format!("{secs:.0}")
    }
}

/// `secs` as minutes below an hour, else hours with one decimal.
fn duration(secs: f64) -> String {
    if secs < 3600.0 {
        format!("{:.0} min", secs / 60.0)
    } else {
        format!("{:.1} h", secs / 3600.0)
    }
}
