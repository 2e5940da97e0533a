//! A sweep's output directory: the runs a grid plans there, what each run directory holds
//! now (not started, partly trained, running in another process, done, failed), and the
//! `train` command that starts or continues each one — the same for both executors.
//!
//! ```text
//! DIR/<run name>/                 one train run directory per grid point
//! DIR/sweep/grid.toml             the grid, as last given
//! DIR/sweep/plan.json             run names, coordinates and epochs (what `--status` reads)
//! DIR/sweep/plan.lock             held while a sweep plans (two may start on DIR at once)
//! DIR/sweep/configs/<name>.toml   the config file each run's `train --config` reads
//! DIR/sweep/logs/<name>.log       each run's `train` output, appended across restarts
//! DIR/sweep/failed/<name>         present while the run's last attempt failed: why
//! DIR/sweep/slurm.sh              the array script (`--slurm`), its tasks' output in slurm/
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::grid::{Grid, PlannedRun};
use crate::data::checkpoint::Checkpoint;
use crate::data::write_atomic;
use crate::irl::config::TrainConfig;
use crate::irl::run::lock::is_locked;
use crate::irl::run::read_run;
use crate::report::groups::flatten;

/// What a run directory holds now.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RunState {
    /// No `run.toml` yet.
    NotStarted,
    /// Started, `done` epochs checkpointed, no process on it.
    Partial { done: usize },
    /// Another process holds its lock (a local sweep, a Slurm task, a `train`).
    Running { done: usize },
    /// `done` ≥ the grid's epochs.
    Done { done: usize },
}

impl RunState {
    pub fn is_done(&self) -> bool {
        matches!(self, RunState::Done { .. })
    }
    pub fn epochs_done(&self) -> usize {
        match *self {
            RunState::NotStarted => 0,
            RunState::Partial { done } | RunState::Running { done } | RunState::Done { done } => {
                done
            }
        }
    }
}

/// One entry of `plan.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PlanEntry {
    pub name: String,
    pub coords: Vec<(String, String)>,
    pub epochs: usize,
}

/// A sweep directory with the runs planned in it.
#[derive(Clone, Debug)]
pub struct Sweep {
    pub dir: PathBuf,
    pub entries: Vec<PlanEntry>,
}

impl Sweep {
    /// Plans `grid`'s runs in `dir`: checks every existing run directory against its planned
    /// config (a changed grid must not pass off an old run as one of its points), then writes
    /// the grid, the plan and the per-run config files. Nothing is trained.
    pub fn plan(
        grid_path: &Path,
        grid: &Grid,
        runs: &[PlannedRun],
        dir: &Path,
    ) -> anyhow::Result<Self> {
        for r in runs {
            check_existing(r, &dir.join(&r.name))?;
        }
        let meta = dir.join("sweep");
        std::fs::create_dir_all(meta.join("configs"))
            .and_then(|_| std::fs::create_dir_all(meta.join("logs")))
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", meta.display()))?;
        // two sweeps (disjoint --only) may start on one directory at once: each writes the
        // same files through the same `.partial` names, so planning takes turns
        let _planning = lock_planning(&meta)?;
        let text = std::fs::read(grid_path)
            .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", grid.source))?;
        write_atomic(&meta.join("grid.toml"), &text)?;
        for r in runs {
            write_atomic(
                &config_path(dir, &r.name),
                toml::to_string(&r.overrides)?.as_bytes(),
            )?;
        }
        let entries: Vec<PlanEntry> = runs
            .iter()
            .map(|r| PlanEntry {
                name: r.name.clone(),
                coords: r.coords.clone(),
                epochs: r.config.run.epochs,
            })
            .collect();
        write_atomic(
            &meta.join("plan.json"),
            serde_json::to_string_pretty(&entries)?.as_bytes(),
        )?;
        Ok(Self {
            dir: dir.to_path_buf(),
            entries,
        })
    }

    /// The same sweep with only the entries `keep` marks (`sweep --only`), in plan order.
    pub fn restricted(&self, keep: &[bool]) -> Self {
        debug_assert_eq!(keep.len(), self.entries.len());
        Self {
            dir: self.dir.clone(),
            entries: self
                .entries
                .iter()
                .zip(keep)
                .filter(|(_, &k)| k)
                .map(|(e, _)| e.clone())
                .collect(),
        }
    }

    /// The sweep planned in `dir` earlier (for `--status`).
    pub fn open(dir: &Path) -> anyhow::Result<Self> {
        let path = dir.join("sweep/plan.json");
        let text = std::fs::read_to_string(&path).map_err(|e| {
            anyhow::anyhow!(
                "{}: not a sweep directory (cannot read {}: {e}); make one with `contrairl-gpu sweep --grid GRID.toml --out {}`",
                dir.display(),
                path.display(),
                dir.display()
            )
        })?;
        let entries =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            entries,
        })
    }

    pub fn run_dir(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
    pub fn log_path(&self, name: &str) -> PathBuf {
        self.dir.join("sweep/logs").join(format!("{name}.log"))
    }
    pub fn failed_path(&self, name: &str) -> PathBuf {
        self.dir.join("sweep/failed").join(name)
    }

    /// The state of run `e` now.
    pub fn state(&self, e: &PlanEntry) -> anyhow::Result<RunState> {
        run_state(&self.run_dir(&e.name), e.epochs)
    }

    /// Why the run's last attempt failed, while that is the latest news of it.
    pub fn failure(&self, name: &str) -> Option<String> {
        std::fs::read_to_string(self.failed_path(name))
            .ok()
            .map(|s| s.trim().to_string())
    }

    /// Records a failed attempt (cleared by [`Sweep::clear_failure`] when the run restarts).
    pub fn record_failure(&self, name: &str, why: &str) -> anyhow::Result<()> {
        let p = self.failed_path(name);
        std::fs::create_dir_all(p.parent().expect("has a parent"))?;
        write_atomic(&p, why.as_bytes())
    }

    pub fn clear_failure(&self, name: &str) {
        let _ = std::fs::remove_file(self.failed_path(name));
    }

    /// The `train` arguments that start run `r`, or continue it once started.
    pub fn train_args(&self, r: &PlannedRun, threads: usize, started: bool) -> Vec<String> {
        let dir = self.run_dir(&r.name).display().to_string();
        let mut a: Vec<String> = vec!["train".into()];
        let mut push = |k: &str, v: String| {
            a.push(k.into());
            a.push(v);
        };
        if started {
            push("--resume", dir);
            push("--epochs", r.config.run.epochs.to_string());
        } else {
            push("--method", r.method.key().into());
            push("--env", r.env.clone());
            push("--demos", r.demos.display().to_string());
            if let Some(c) = &r.contexts {
                push("--contexts", c.display().to_string());
            }
            push("--preset", r.preset.clone());
            push(
                "--config",
                config_path(&self.dir, &r.name).display().to_string(),
            );
            push("--out", dir);
        }
        push("--device", r.device.clone());
        push("--threads", threads.to_string());
        a
    }
}

fn config_path(dir: &Path, name: &str) -> PathBuf {
    dir.join("sweep/configs").join(format!("{name}.toml"))
}

/// The state of the run directory `dir` for a grid asking `epochs` epochs: the epoch its
/// last checkpoint committed (read from the header alone), and whether a process holds it.
pub fn run_state(dir: &Path, epochs: usize) -> anyhow::Result<RunState> {
    if !dir.join("run.toml").exists() {
        return Ok(if is_locked(dir)? {
            RunState::Running { done: 0 }
        } else {
            RunState::NotStarted
        });
    }
    let done = match LastCheckpoint::read(dir)? {
        Some(c) => c.field::<usize>("epoch")?,
        None => 0,
    };
    Ok(if is_locked(dir)? {
        RunState::Running { done }
    } else if done >= epochs {
        RunState::Done { done }
    } else {
        RunState::Partial { done }
    })
}

/// Seconds per epoch of the run in `dir` so far: its last checkpoint's wall time (start-up,
/// resumes and the first epoch's random fill included) over its epochs; `None` before its
/// first checkpoint.
pub fn run_pace(dir: &Path) -> anyhow::Result<Option<f64>> {
    let Some(c) = LastCheckpoint::read(dir)? else {
        return Ok(None);
    };
    let (epoch, wall) = (c.field::<f64>("epoch")?, c.field::<f64>("wall_s")?);
    Ok((epoch > 0.0).then(|| wall / epoch))
}

/// The header of a run's last committed checkpoint (`checkpoints/state.safetensors`), read
/// without its tensors.
struct LastCheckpoint {
    path: PathBuf,
    meta: std::collections::BTreeMap<String, String>,
}

impl LastCheckpoint {
    /// `None` before the run's first checkpoint.
    fn read(dir: &Path) -> anyhow::Result<Option<Self>> {
        let path = dir.join("checkpoints/state.safetensors");
        if !path.exists() {
            return Ok(None);
        }
        let meta = Checkpoint::read_metadata(&path)?;
        Ok(Some(Self { path, meta }))
    }

    /// Metadata `key`, parsed; a missing or malformed one names the file.
    fn field<T: std::str::FromStr>(&self, key: &str) -> anyhow::Result<T>
    where
        T::Err: std::fmt::Display,
    {
        let p = self.path.display();
        self.meta
            .get(key)
            .ok_or_else(|| anyhow::anyhow!("{p}: no `{key}` in its metadata"))?
            .parse::<T>()
            .map_err(|e| anyhow::anyhow!("{p}: {key}: {e}"))
    }
}

/// An existing run directory must be the planned run: same method, env, demos, contexts and
/// config (its thread count and epochs aside: the sweep sets both).
fn check_existing(r: &PlannedRun, dir: &Path) -> anyhow::Result<()> {
    if !dir.join("run.toml").exists() {
        return Ok(());
    }
    let (spec, config) = read_run(dir)?;
    let mut diffs = Vec::new();
    if spec.method != r.method {
        diffs.push(format!("method {} (the grid: {})", spec.method, r.method));
    }
    if spec.env != r.env {
        diffs.push(format!("env {} (the grid: {})", spec.env, r.env));
    }
    if spec.demos != r.demos {
        diffs.push(format!(
            "demos {} (the grid: {})",
            spec.demos.display(),
            r.demos.display()
        ));
    }
    if spec.contexts != r.contexts {
        diffs.push("a different contexts file".into());
    }
    diffs.extend(config_diffs(&config, &r.config));
    anyhow::ensure!(
        diffs.is_empty(),
        "{} holds a run that is not this grid point: {}; give the sweep another --out, or move that run away",
        dir.display(),
        diffs.join(", ")
    );
    Ok(())
}

/// Holds `meta/plan.lock` exclusively until dropped, waiting for another process's turn.
fn lock_planning(meta: &Path) -> anyhow::Result<std::fs::File> {
    let path = meta.join("plan.lock");
    let file = std::fs::File::create(&path)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", path.display()))?;
    file.lock()
        .map_err(|e| anyhow::anyhow!("cannot lock {}: {e}", path.display()))?;
    Ok(file)
}

/// The dotted keys in which two configs differ, `run.threads` and `run.epochs` aside.
fn config_diffs(had: &TrainConfig, want: &TrainConfig) -> Vec<String> {
    let flat = |c: &TrainConfig| {
        let mut f = flatten(c);
        f.remove("run.threads");
        f.remove("run.epochs");
        f
    };
    let (a, b) = (flat(had), flat(want));
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| {
            let show = |v: Option<&String>| v.map_or("absent", String::as_str).to_string();
            format!("{k} = {} (the grid: {})", show(a.get(k)), show(b.get(k)))
        })
        .collect()
}
