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

use plan::{RunState, Sweep};

/// `sweep --status`: one line per planned run (its state, epochs, and why it failed when
/// its last attempt did), counts first.
pub fn status_table(sweep: &Sweep) -> anyhow::Result<String> {
    let mut words = Vec::new();
    let mut rows = String::new();
    for e in &sweep.entries {
        let state = sweep.state(e)?;
        let (word, note) = match (&state, sweep.failure(&e.name)) {
            (RunState::Done { .. }, _) => ("done", String::new()),
            (RunState::Running { .. }, _) => ("running", String::new()),
            (_, Some(why)) => ("failed", why),
            (RunState::Partial { .. }, None) => ("stopped", String::new()),
            (RunState::NotStarted, None) => ("not started", String::new()),
        };
        words.push(word);
        rows.push_str(&format!(
            "| {} | {word} | {}/{} | {} |\n",
            e.name,
            state.epochs_done(),
            e.epochs,
            note.replace('|', "\\|")
        ));
    }
    let n = |w: &str| words.iter().filter(|x| **x == w).count();
    Ok(format!(
        "sweep {}: {} runs — {} done, {} running, {} stopped (resumable), {} not started, {} failed\n\n| run | state | epochs | note |\n|---|---|---|---|\n{rows}",
        sweep.dir.display(),
        sweep.entries.len(),
        n("done"),
        n("running"),
        n("stopped"),
        n("not started"),
        n("failed")
    ))
}
