//! The run directories a report reads: the given paths expanded (a directory holding run
//! directories stands for all of them, at any depth), and per run its `run.toml`,
//! `config.toml`, metrics and scores ([`crate::irl::eval::scores`], unchanged).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::irl::config::{RewardKind, TrainConfig};
use crate::irl::eval::metrics::{read_rows, MetricsRow};
use crate::irl::eval::scores::{context_scores, find_oracle, oracle_key, ContextScore, Oracle};
use crate::irl::run::provenance::{self, Segment};
use crate::irl::run::{read_run, RunSpec};

/// One run directory, read.
#[derive(Clone, Debug)]
pub struct RunRecord {
    pub dir: PathBuf,
    /// A short name unique in the report (the directory's name, with its parent's when two
    /// runs share one).
    pub name: String,
    pub spec: RunSpec,
    pub config: TrainConfig,
    /// `metrics.jsonl` (empty: not evaluated yet).
    pub rows: Vec<MetricsRow>,
    /// The oracle of the run's protocol: from the oracle cache (or the shipped ones), else
    /// the `oracle_return` the run wrote into its metrics.
    pub oracle: Option<Oracle>,
    /// Per context, scores over the last `run.score_epochs` epochs evaluated.
    pub scores: Vec<ContextScore>,
    /// The builds that ran it (`provenance.jsonl`; empty for runs made before it existed).
    pub provenance: Vec<Segment>,
}

impl RunRecord {
    /// Epochs evaluated so far.
    pub fn epochs_done(&self) -> usize {
        self.rows.iter().map(|r| r.epoch).max().unwrap_or(0)
    }

    /// Fewer epochs evaluated than configured.
    pub fn unfinished(&self) -> bool {
        self.epochs_done() < self.config.run.epochs
    }

    /// An oracle run (SAC on the ground-truth reward).
    pub fn is_oracle(&self) -> bool {
        self.config.run.reward == RewardKind::GroundTruth
    }

    /// `(first, last)` epoch of the scores' average, when evaluated.
    pub fn score_epochs(&self) -> Option<(usize, usize)> {
        let last = self.epochs_done();
        let k = self.scores.first()?.epochs;
        Some((last + 1 - k, last))
    }
}

/// Run directories (holding `run.toml`) at or under `path`, sorted; a run directory's own
/// subdirectories are not searched.
fn runs_under(path: &Path, out: &mut Vec<PathBuf>) -> anyhow::Result<()> {
    if path.join("run.toml").is_file() {
        out.push(path.to_path_buf());
        return Ok(());
    }
    let mut children: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| anyhow::anyhow!("{}: cannot read the directory: {e}", path.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    children.sort();
    for c in children {
        runs_under(&c, out)?;
    }
    Ok(())
}

/// The run directories of `paths`: each a run directory or a directory that holds some.
/// A path that is neither, or no path at all, is an error that says so.
pub fn expand(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    anyhow::ensure!(!paths.is_empty(), "no run directories given");
    let mut out = Vec::new();
    let mut seen = BTreeSet::new();
    for p in paths {
        anyhow::ensure!(p.exists(), "{}: no such directory", p.display());
        anyhow::ensure!(
            p.is_dir(),
            "{}: not a directory (give run directories or directories that hold them)",
            p.display()
        );
        let mut found = Vec::new();
        runs_under(p, &mut found)?;
        anyhow::ensure!(
            !found.is_empty(),
            "{}: not a run directory (no run.toml) and holds no run directories",
            p.display()
        );
        for f in found {
            if seen.insert(f.canonicalize().unwrap_or_else(|_| f.clone())) {
                out.push(f);
            }
        }
    }
    Ok(out)
}

/// The oracle a run is scored against: the cache's (or a shipped one), else the per-context
/// `oracle_return` of its last evaluated epoch.
fn oracle_of(
    spec: &RunSpec,
    config: &TrainConfig,
    rows: &[MetricsRow],
) -> anyhow::Result<Option<Oracle>> {
    let key = oracle_key(&spec.env, spec.contexts.as_deref(), config);
    if let Some((o, _)) = find_oracle(&spec.oracle_cache(), &key)? {
        return Ok(Some(o));
    }
    let last = rows.iter().map(|r| r.epoch).max().unwrap_or(0);
    let returns: std::collections::BTreeMap<String, f64> = rows
        .iter()
        .filter(|r| r.epoch == last)
        .filter_map(|r| r.oracle_return.map(|o| (r.context.clone(), o)))
        .collect();
    Ok((!returns.is_empty()).then(|| Oracle {
        key,
        env: spec.env.clone(),
        epochs: config.run.epochs,
        score_epochs: config.run.score_epochs,
        returns,
    }))
}

/// Reads one run directory.
pub fn load(dir: &Path) -> anyhow::Result<RunRecord> {
    let (spec, config) = read_run(dir)?;
    let rows = read_rows(&dir.join("metrics.jsonl"))?;
    let oracle = oracle_of(&spec, &config, &rows)?;
    let scores = context_scores(
        &rows,
        config.run.score_epochs,
        config.run.eval_episodes,
        oracle.as_ref(),
    );
    Ok(RunRecord {
        dir: dir.to_path_buf(),
        name: String::new(),
        spec,
        config,
        rows,
        oracle,
        scores,
        provenance: provenance::read(dir)?,
    })
}

/// Gives every run a unique short name: its directory name, or `parent-name` where two
/// runs share a name.
pub fn name_runs(runs: &mut [RunRecord]) {
    let base = |d: &Path| {
        d.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| d.display().to_string())
    };
    let names: Vec<String> = runs.iter().map(|r| base(&r.dir)).collect();
    for (i, r) in runs.iter_mut().enumerate() {
        let shared = names.iter().filter(|n| **n == names[i]).count() > 1;
        r.name = match (shared, r.dir.parent()) {
            (true, Some(p)) => format!("{}-{}", base(p), names[i]),
            _ => names[i].clone(),
        };
    }
}
