//! Demo files from Python: trajectories written in the library's demo format (the file
//! training reads, `<dynamics>/<goal>.npz`) and read back, each checked by the library's own
//! loader — for importing and exporting other formats (Minari) in the package.

use std::path::{Path, PathBuf};

use numpy::{AllowTypeChange, PyArray1, PyArrayLike1, PyArrayLike2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use contrairl_gpu::data::demos::{demo_path, DemoSet, Trajectory};
use contrairl_gpu::envs::{ContextTable, EnvKind, MAX_EPISODE_STEPS};

use crate::arrays::{column, rows, to_2d};
use crate::env::{env_kind, table_of};
use crate::errors::{bad_input, ensure_exists, to_py};

type TrajectoryIn<'py> = (
    PyArrayLike2<'py, f32, AllowTypeChange>,
    PyArrayLike2<'py, f32, AllowTypeChange>,
    PyArrayLike1<'py, f64, AllowTypeChange>,
    bool,
);

fn table(env: &str) -> PyResult<ContextTable> {
    table_of(env_kind(env)?)
}

/// One trajectory checked against the env: `(T+1, obs)` states, `(T, act)` actions, `(T,)`
/// rewards, T in 1..=1000, finite; one shorter than the time limit must have ended by
/// termination (the demo format reads it so), in an env that terminates.
fn trajectory(kind: EnvKind, k: usize, t: &TrajectoryIn<'_>) -> PyResult<Trajectory> {
    let (obs, actions, rewards, terminated) = t;
    let (obs, states) = rows(&format!("trajectory {k}: obs"), obs, kind.obs_dim())?;
    let steps = states.saturating_sub(1);
    if !(1..=MAX_EPISODE_STEPS).contains(&steps) {
        return Err(bad_input(format!(
            "trajectory {k}: {states} states make {steps} steps; a trajectory has 1 to {MAX_EPISODE_STEPS} steps (T + 1 states)"
        )));
    }
    let (actions, n_act) = rows(
        &format!("trajectory {k}: actions"),
        actions,
        kind.action_dim(),
    )?;
    if n_act != steps {
        return Err(bad_input(format!(
            "trajectory {k}: {states} states need {steps} actions, got {n_act}"
        )));
    }
    let rewards = column(&format!("trajectory {k}: rewards"), rewards, steps)?;
    if *terminated && !kind.terminates() {
        return Err(bad_input(format!(
            "trajectory {k} is marked terminated, but {} never terminates: its episodes end at the {MAX_EPISODE_STEPS}-step limit",
            kind.gym_id()
        )));
    }
    if !*terminated && steps < MAX_EPISODE_STEPS {
        return Err(bad_input(format!(
            "trajectory {k} was cut at {steps} steps without terminating: the demo format reads an episode shorter than the {MAX_EPISODE_STEPS}-step limit as terminated, so a truncated one would be mislabelled; give whole episodes"
        )));
    }
    Ok(Trajectory {
        obs,
        actions,
        rewards,
    })
}

/// Writes `trajectories` (a list of `(obs, actions, rewards, terminated)`) of `context` as
/// the demo file of a demo directory `out_dir` (`<dynamics>/<goal>.npz`, atomically), then
/// reads it back with the library's loader; the path written.
#[pyfunction]
pub fn write_demos(
    out_dir: PathBuf,
    env: &str,
    context: &str,
    trajectories: Vec<TrajectoryIn<'_>>,
) -> PyResult<String> {
    let table = table(env)?;
    let c = table.find(context).map_err(|e| to_py(e.into()))?.clone();
    if trajectories.is_empty() {
        return Err(bad_input(format!("no trajectories to write for {context}")));
    }
    let trajectories = trajectories
        .iter()
        .enumerate()
        .map(|(k, t)| trajectory(table.env, k, t))
        .collect::<PyResult<Vec<_>>>()?;
    let set = DemoSet {
        env: table.env,
        context: c.clone(),
        trajectories,
    };
    let path = demo_path(&out_dir, &table, &c);
    set.save(&path, &table).map_err(|e| to_py(e.into()))?;
    DemoSet::load(&path, &table).map_err(|e| to_py(e.into()))?;
    Ok(path.display().to_string())
}

/// Reads a demo file of `env` with the library's checks: a dict with `context`, `split` and
/// `trajectories`, each a dict of `obs` `(T+1, obs_dim)` float32, `actions` `(T, act)`
/// float32, `rewards` `(T,)` float64 and `terminated` (shorter than the time limit).
#[pyfunction]
pub fn read_demos<'py>(py: Python<'py>, path: PathBuf, env: &str) -> PyResult<Bound<'py, PyDict>> {
    ensure_exists(&path, "demo file")?;
    let table = table(env)?;
    let set = DemoSet::load(Path::new(&path), &table).map_err(|e| to_py(e.into()))?;
    let d = PyDict::new(py);
    d.set_item("context", &set.context.name)?;
    d.set_item("split", set.context.split.to_string())?;
    let (o, a) = (set.env.obs_dim(), set.env.action_dim());
    let mut list = Vec::new();
    for t in set.trajectories {
        let steps = t.len();
        let tr = PyDict::new(py);
        tr.set_item("obs", to_2d(py, t.obs, o)?)?;
        tr.set_item("actions", to_2d(py, t.actions, a)?)?;
        tr.set_item("rewards", PyArray1::from_vec(py, t.rewards))?;
        tr.set_item("terminated", steps < MAX_EPISODE_STEPS)?;
        list.push(tr);
    }
    d.set_item("trajectories", list)?;
    Ok(d)
}
