//! The Slurm executor: one array task per unfinished run, written as a plain bash script
//! (`DIR/sweep/slurm.sh`) that a user can read and resubmit, and submitted with
//! `sbatch --array`. Each task calls `contrairl-gpu train` into the same run directory a
//! local sweep would use — `--resume` when the directory holds a run already — so the two
//! executors, and `sweep --status`, see one layout on shared storage.

use std::path::{Path, PathBuf};
use std::process::Command;

use super::grid::PlannedRun;
use super::plan::Sweep;

/// What `--slurm` is given.
#[derive(Clone, Debug)]
pub struct SlurmOptions {
    /// CPU threads per run (`--cpus-per-task` and `train --threads`).
    pub threads: usize,
    /// Passed to `sbatch` as they are (partition, time, GPUs, account …).
    pub sbatch_args: Vec<String>,
}

/// Writes the array script for `runs` (the sweep's unfinished ones, in task order); returns
/// its path. Paths in it are absolute, so the tasks do not depend on where Slurm starts them.
pub fn write_script(
    sweep: &Sweep,
    runs: &[&PlannedRun],
    opts: &SlurmOptions,
) -> anyhow::Result<PathBuf> {
    let cwd = std::env::current_dir()?;
    let exe = std::env::current_exe()
        .map_err(|e| anyhow::anyhow!("cannot find this program's own path: {e}"))?;
    // (an absolute sweep directory stays as it is)
    let dir = cwd.join(&sweep.dir);
    let abs_sweep = Sweep {
        dir: dir.clone(),
        entries: sweep.entries.clone(),
    };
    let mut s = String::new();
    s.push_str("#!/usr/bin/env bash\n");
    s.push_str(&format!(
        "# Written by `contrairl-gpu sweep --slurm` for {}: one array task per unfinished run\n# (tasks 0–{}). Submit again with: sbatch --array=0-{} {}\n",
        dir.display(),
        runs.len().saturating_sub(1),
        runs.len().saturating_sub(1),
        dir.join("sweep/slurm.sh").display()
    ));
    s.push_str("#SBATCH --job-name=contrairl-sweep\n");
    s.push_str(&format!("#SBATCH --cpus-per-task={}\n", opts.threads));
    s.push_str(&format!(
        "#SBATCH --output={}/sweep/slurm/%A_%a.out\n",
        dir.display()
    ));
    s.push_str("set -uo pipefail\n");
    s.push_str(&format!("cd {}\n", quote(&cwd.display().to_string())));
    s.push_str(&format!("bin={}\n", quote(&exe.display().to_string())));
    s.push_str("case \"${SLURM_ARRAY_TASK_ID:?run this script as a Slurm array task (sbatch --array)}\" in\n");
    for (i, r) in runs.iter().enumerate() {
        let new = abs_sweep.train_args(r, opts.threads, false);
        let cont = abs_sweep.train_args(r, opts.threads, true);
        s.push_str(&format!(
            "  {i}) name={}\n     new=({})\n     resume=({}) ;;\n",
            quote(&r.name),
            new.iter().map(|a| quote(a)).collect::<Vec<_>>().join(" "),
            cont.iter().map(|a| quote(a)).collect::<Vec<_>>().join(" ")
        ));
    }
    s.push_str("  *) echo \"no run for array task $SLURM_ARRAY_TASK_ID\" >&2; exit 2 ;;\nesac\n");
    s.push_str(&format!("sweep={}\n", quote(&dir.display().to_string())));
    s.push_str(concat!(
        "log=\"$sweep/sweep/logs/$name.log\"\n",
        "rm -f \"$sweep/sweep/failed/$name\"\n",
        "if [ -f \"$sweep/$name/run.toml\" ]; then args=(\"${resume[@]}\"); else args=(\"${new[@]}\"); fi\n",
        "echo \"== slurm job ${SLURM_ARRAY_JOB_ID:-?} task $SLURM_ARRAY_TASK_ID on $(hostname): $bin ${args[*]}\" >> \"$log\"\n",
        "\"$bin\" \"${args[@]}\" >> \"$log\" 2>&1\n",
        "rc=$?\n",
        "if [ $rc -ne 0 ]; then\n",
        "  mkdir -p \"$sweep/sweep/failed\"\n",
        "  echo \"train exited with status $rc in Slurm job ${SLURM_ARRAY_JOB_ID:-?} task $SLURM_ARRAY_TASK_ID; its output: $log\" > \"$sweep/sweep/failed/$name\"\n",
        "fi\n",
        "exit $rc\n",
    ));
    std::fs::create_dir_all(dir.join("sweep/slurm"))?;
    let path = dir.join("sweep/slurm.sh");
    crate::data::write_atomic(&path, s.as_bytes())?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755))?;
    }
    Ok(path)
}

/// `sbatch --parsable --array=0-(n-1) ARGS script`; returns the job id.
pub fn submit(script: &Path, tasks: usize, opts: &SlurmOptions) -> anyhow::Result<String> {
    let mut cmd = Command::new("sbatch");
    cmd.arg("--parsable")
        .arg(format!("--array=0-{}", tasks - 1))
        .args(&opts.sbatch_args)
        .arg(script);
    let out = cmd.output().map_err(|e| {
        anyhow::anyhow!(
            "cannot run sbatch ({e}): --slurm needs Slurm's `sbatch` on PATH; without a cluster, leave out --slurm to run the sweep here (the script is written: {})",
            script.display()
        )
    })?;
    anyhow::ensure!(
        out.status.success(),
        "sbatch failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr).trim()
    );
    let id = String::from_utf8_lossy(&out.stdout).trim().to_string();
    // `--parsable` prints `jobid` or `jobid;cluster`
    Ok(id.split(';').next().unwrap_or("").to_string())
}

/// A word for bash: single-quoted, `'` written as `'\''`.
fn quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-+=:,".contains(c))
    {
        return s.to_string();
    }
    format!("'{}'", s.replace('\'', r"'\''"))
}

#[cfg(test)]
mod tests {
    use super::quote;

    #[test]
    fn words_are_quoted_for_bash() {
        assert_eq!(quote("runs/a-b_1.0"), "runs/a-b_1.0");
        assert_eq!(quote("a b"), "'a b'");
        assert_eq!(quote("it's"), r"'it'\''s'");
        assert_eq!(quote(""), "''");
    }
}
