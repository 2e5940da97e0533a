//! A run directory: what it holds (`run.toml`, `config.toml`, the checkpoints, every epoch's
//! policies), reading it back, and the clean-up of a run that failed before its first
//! checkpoint.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::data::demos::demo_path;
use crate::envs::{Context, ContextTable, EnvKind};
use crate::irl::config::TrainConfig;
use crate::irl::method::Method;

use super::lock::LOCK_FILE;

/// What a run trains on, stored in `<run>/run.toml`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    /// The reward-learning method (runs from before methods existed are ConTraIRL's).
    #[serde(default)]
    pub method: Method,
    pub env: String,
    pub demos: PathBuf,
    /// A context table file, when not the built-in one.
    pub contexts: Option<PathBuf>,
    /// Where oracle runs are cached ([`crate::irl::eval::scores`]); default [`DEFAULT_ORACLE_CACHE`].
    #[serde(default)]
    pub oracle_cache: Option<PathBuf>,
    /// SHA-256 of the demo files ([`crate::data::demos::digest`]), recorded when the run
    /// starts and checked on resume; `None` in runs from before it was recorded.
    #[serde(default)]
    pub demos_sha256: Option<String>,
}

/// The oracle cache when a run names none (relative to the working directory).
pub const DEFAULT_ORACLE_CACHE: &str = "runs/oracle";

impl RunSpec {
    pub fn oracle_cache(&self) -> PathBuf {
        self.oracle_cache
            .clone()
            .unwrap_or_else(|| PathBuf::from(DEFAULT_ORACLE_CACHE))
    }
}

/// The `run.toml` and `config.toml` of a run directory.
pub fn read_run(dir: &Path) -> anyhow::Result<(RunSpec, TrainConfig)> {
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name)).map_err(|e| {
            anyhow::anyhow!(
                "{}: not a run directory (cannot read {name}: {e})",
                dir.display()
            )
        })
    };
    let spec: RunSpec = toml::from_str(&read("run.toml")?)
        .map_err(|e| anyhow::anyhow!("{}/run.toml: {e}", dir.display()))?;
    let config = TrainConfig::parse(
        &read("config.toml")?,
        &format!("{}/config.toml", dir.display()),
    )?;
    Ok((spec, config))
}

/// Loads the table of a run.
pub fn context_table(spec: &RunSpec) -> anyhow::Result<(EnvKind, ContextTable)> {
    let kind: EnvKind = spec.env.parse()?;
    let table = match &spec.contexts {
        Some(p) => ContextTable::from_file(p)?,
        None => ContextTable::builtin(kind)?,
    };
    anyhow::ensure!(
        table.env == kind,
        "the context table is for {}, not {}",
        table.env.gym_id(),
        kind.gym_id()
    );
    Ok((kind, table))
}

/// The digest of the run's demo files, checked against the one `spec` records (if any).
pub(super) fn checked_demos_digest(spec: &RunSpec, table: &ContextTable) -> anyhow::Result<String> {
    let found = crate::data::demos::digest(&spec.demos, table)?;
    if let Some(recorded) = &spec.demos_sha256 {
        anyhow::ensure!(
            *recorded == found,
            "the demo files in {} changed since the run started (run.toml records demos_sha256 = {recorded}, the files now hash to {found}); restore the demos the run was made with, or start a new run",
            spec.demos.display()
        );
    }
    Ok(found)
}

/// `checkpoints/state.safetensors`: written last in every epoch, so it is the commit point of
/// the epoch — a run directory holds a finished epoch exactly when its state file says so.
pub const STATE: &str = "checkpoints/state.safetensors";
/// Wall and CPU time by phase per epoch (`State::write_timings`).
pub const TIMINGS: &str = "timings.csv";
/// Its header: wall seconds, the process's CPU seconds in them, the run's threads per row
/// (runs written before the CPU clock have `epoch,phase,seconds` rows).
pub const TIMINGS_HEADER: &str = "epoch,phase,seconds,cpu_seconds,threads\n";

/// Where a run keeps every epoch's policies (relative to the run directory).
pub const HISTORY: &str = "checkpoints/history";

/// `<run>/checkpoints/history/epoch-NNNN`: the policies after epoch `epoch`.
pub fn epoch_dir(run: &Path, epoch: usize) -> PathBuf {
    run.join(HISTORY).join(format!("epoch-{epoch:04}"))
}

/// The file of context `c`'s policy under a policy directory (`<d>/<g>.policy.safetensors`).
pub fn policy_path(dir: &Path, table: &ContextTable, c: &Context) -> PathBuf {
    demo_path(dir, table, c).with_extension("policy.safetensors")
}

/// The files `train_new` writes, removed after a failure before the first checkpoint; the
/// directory itself too when `train_new` created it and nothing else is in it.
pub(super) fn remove_unfinished(dir: &Path, created: bool) -> std::io::Result<()> {
    for f in [
        "config.toml",
        "run.toml",
        "metrics.jsonl",
        "metrics.csv",
        "summary.md",
        "probe.jsonl",
        super::provenance::PROVENANCE,
        LOCK_FILE,
    ] {
        match std::fs::remove_file(dir.join(f)) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
            _ => {}
        }
    }
    for d in ["checkpoints", "tensorboard"] {
        match std::fs::remove_dir_all(dir.join(d)) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
            _ => {}
        }
    }
    if created && std::fs::read_dir(dir)?.next().is_none() {
        std::fs::remove_dir(dir)?;
    }
    Ok(())
}
