//! `contrairl-gpu sweep`: plan a grid of runs in a directory and run the unfinished ones
//! here or as a Slurm array; `--status` reads where a sweep stands (see [`crate::sweep`]).

use std::path::PathBuf;

use anyhow::Result;

use crate::sweep::grid::Grid;
use crate::sweep::local::{run_local, LocalOptions};
use crate::sweep::plan::{RunState, Sweep};
use crate::sweep::select::select;
use crate::sweep::slurm::{submit, write_script, SlurmOptions};
use crate::sweep::status_table;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Grid file: [base] train flags, [set] config keys of every run, [axes] lists of values
    /// (docs/sweeps-and-reports.md).
    #[arg(long, required_unless_present = "status", conflicts_with = "status")]
    pub grid: Option<PathBuf>,
    /// Sweep directory: one run directory per grid point, and `sweep/` (plan, configs, logs).
    #[arg(long, required_unless_present = "status", conflicts_with = "status")]
    pub out: Option<PathBuf>,
    /// Print where the sweep in this directory stands (any executor) and exit.
    #[arg(long, value_name = "DIR")]
    pub status: Option<PathBuf>,
    /// Runs at a time (local executor). Default: one per core, or the cores divided by
    /// --threads; never more than the runs left to do (docs/performance.md: on small shapes
    /// runs side by side get more epochs per hour than threads within a run).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Threads per run. Default: the cores divided by the runs at a time (local), 1 (Slurm).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Only the grid points whose run names match one of these comma-separated patterns
    /// (`*` = any characters), e.g. 'sfm_*' or 'contrairl_seed-*,c-airl_*': the whole grid
    /// is planned, these alone are listed, run or submitted (two sweeps with disjoint --only
    /// may run the same directory at once).
    #[arg(long, value_name = "PATTERNS")]
    pub only: Option<String>,
    /// List the runs and their states; start nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Submit the unfinished runs as one Slurm array job (`sbatch --array`) instead.
    #[arg(long)]
    pub slurm: bool,
    /// Arguments for sbatch, as one string split at spaces, e.g. "--partition=gpu --time=4:00:00 --gpus=1".
    #[arg(long, requires = "slurm", allow_hyphen_values = true)]
    pub slurm_args: Option<String>,
    /// With --slurm: write the array script, do not submit it.
    #[arg(long, requires = "slurm")]
    pub no_submit: bool,
}

pub fn run(a: &Args) -> Result<bool> {
    if let Some(dir) = &a.status {
        let sweep = Sweep::open(dir)?;
        let names: Vec<&str> = sweep.entries.iter().map(|e| e.name.as_str()).collect();
        let keep = select(a.only.as_deref(), &names)?;
        print!("{}", status_table(&sweep.restricted(&keep))?);
        return Ok(true);
    }
    let (grid_path, out) = (
        a.grid.as_ref().expect("clap"),
        a.out.as_ref().expect("clap"),
    );
    // every flag checked before anything is written
    let local = local_options(a)?;
    let grid = Grid::read(grid_path)?;
    let runs = grid.expand()?;
    let names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
    let keep = select(a.only.as_deref(), &names)?;
    let sweep = Sweep::plan(grid_path, &grid, &runs, out)?.restricted(&keep);
    let runs: Vec<_> = runs
        .into_iter()
        .zip(&keep)
        .filter_map(|(r, &k)| k.then_some(r))
        .collect();
    if a.dry_run {
        print!("{}", status_table(&sweep)?);
        return Ok(true);
    }
    if a.slurm {
        let opts = SlurmOptions {
            threads: local.threads.unwrap_or(1),
            sbatch_args: a
                .slurm_args
                .as_deref()
                .unwrap_or("")
                .split_whitespace()
                .map(String::from)
                .collect(),
        };
        let mut pending = Vec::new();
        for (r, e) in runs.iter().zip(&sweep.entries) {
            if matches!(
                sweep.state(e)?,
                RunState::NotStarted | RunState::Partial { .. }
            ) {
                pending.push(r);
            }
        }
        if pending.is_empty() {
            println!(
                "nothing to submit: every run of {} is done or running",
                out.display()
            );
            return Ok(true);
        }
        let script = write_script(&sweep, &pending, &opts)?;
        println!(
            "{} unfinished runs of {} → {}",
            pending.len(),
            runs.len(),
            script.display()
        );
        for (i, r) in pending.iter().enumerate() {
            println!("  task {i}: {}", r.name);
        }
        if a.no_submit {
            println!("not submitted (--no-submit)");
        } else {
            let id = submit(&script, pending.len(), &opts)?;
            println!(
                "submitted Slurm array job {id} ({} tasks); watch it with `contrairl-gpu sweep --status {}`",
                pending.len(),
                out.display()
            );
        }
        return Ok(true);
    }
    let o = run_local(&sweep, &runs, local)?;
    println!(
        "sweep {}: {} finished now, {} done before, {} busy elsewhere, {} failed",
        out.display(),
        o.finished.len(),
        o.already_done.len(),
        o.busy.len(),
        o.failed.len()
    );
    for (name, why) in &o.failed {
        println!("  FAILED {name}: {why}");
    }
    if !o.failed.is_empty() {
        println!("fix what the logs say, then run the same command again: finished runs are skipped, the rest resumed");
    }
    Ok(o.failed.is_empty())
}

/// `--jobs` and `--threads` as given, checked before anything is written: never more threads
/// than cores.
fn local_options(a: &Args) -> Result<LocalOptions> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    anyhow::ensure!(
        !(a.slurm && a.jobs.is_some()),
        "--jobs is for the local executor; under --slurm every task runs where Slurm places it"
    );
    anyhow::ensure!(a.jobs != Some(0), "--jobs must be at least 1");
    anyhow::ensure!(a.threads != Some(0), "--threads must be at least 1");
    if !a.slurm {
        let jobs = a.jobs.unwrap_or(1);
        let threads = a.threads.unwrap_or(1);
        anyhow::ensure!(
            jobs * threads <= cores,
            "{jobs} runs at a time × {threads} threads = {} threads on {cores} cores: lower --jobs or --threads (oversubscribed runs only slow each other down)",
            jobs * threads
        );
    }
    Ok(LocalOptions {
        jobs: a.jobs,
        threads: a.threads,
        cores,
    })
}
