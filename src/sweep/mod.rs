//! `contrairl-gpu sweep`: a grid of runs (methods, envs, seeds, target fractions, label
//! noise, any config key) expanded to one `train` run directory each, named from its
//! coordinates, and run to completion here ([`local`]) or as a Slurm array ([`slurm`]);
//! finished runs are skipped and interrupted ones resumed by both.
//!
//! - [`grid`]: the grid file and its expansion into resolved, validated runs.
//! - [`plan`]: the sweep directory, each run's state, and the `train` command of each run.
//! - [`local`], [`slurm`]: the two executors.

pub mod grid;
pub mod local;
pub mod plan;
pub mod slurm;

use plan::{RunState, Sweep};

/// `sweep --status`: one line per planned run (its state, epochs, and why it failed when
/// its last attempt did), counts first.
pub fn status_table(sweep: &Sweep) -> anyhow::Result<String> {
    let mut rows = Vec::new();
    let (mut done, mut running, mut partial, mut fresh, mut failed) = (0, 0, 0, 0, 0);
    for e in &sweep.entries {
        let state = sweep.state(e)?;
        let failure = sweep.failure(&e.name);
        let word = match (&state, &failure) {
            (RunState::Done { .. }, _) => {
                done += 1;
                "done"
            }
            (RunState::Running { .. }, _) => {
                running += 1;
                "running"
            }
            (_, Some(_)) => {
                failed += 1;
                "failed"
            }
            (RunState::Partial { .. }, None) => {
                partial += 1;
                "stopped"
            }
            (RunState::NotStarted, None) => {
                fresh += 1;
                "not started"
            }
        };
        let note = match (&state, failure) {
            (RunState::Done { .. } | RunState::Running { .. }, _) => String::new(),
            (_, Some(why)) => why,
            _ => String::new(),
        };
        rows.push(format!(
            "| {} | {word} | {}/{} | {} |",
            e.name,
            state.epochs_done(),
            e.epochs,
            note.replace('|', "\\|")
        ));
    }
    let mut s = format!(
        "sweep {}: {} runs — {done} done, {running} running, {partial} stopped (resumable), {fresh} not started, {failed} failed\n\n| run | state | epochs | note |\n|---|---|---|---|\n",
        sweep.dir.display(),
        sweep.entries.len()
    );
    for r in rows {
        s.push_str(&r);
        s.push('\n');
    }
    Ok(s)
}
