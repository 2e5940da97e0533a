//! The files of a demo directory: per context its demo set, policy checkpoint and training
//! state; `returns.csv` over the experts; `MANIFEST.md`, the commands that made it.

use std::path::{Path, PathBuf};

use anyhow::Context as _;

use crate::data::checkpoint::Checkpoint;
use crate::data::demos::demo_path;
use crate::envs::{Context, ContextTable};

/// File names of one context's outputs.
pub struct Outputs {
    /// The demo set (`<dynamics>/<goal>.npz`).
    pub demo: PathBuf,
    /// The expert's policy checkpoint, its evaluation in the metadata.
    pub policy: PathBuf,
    /// ARS: the training state an interrupted run resumes from.
    pub train_state: PathBuf,
}

/// The outputs of context `c` in the demo directory `out`.
pub fn outputs(out: &Path, table: &ContextTable, c: &Context) -> Outputs {
    let demo = demo_path(out, table, c);
    Outputs {
        policy: demo.with_extension("policy.safetensors"),
        train_state: demo.with_extension("train.safetensors"),
        demo,
    }
}

/// Writes `returns.csv`: one row per context whose expert exists in `out`; returns its path.
pub fn write_returns_table(out: &Path, table: &ContextTable) -> anyhow::Result<PathBuf> {
    let mut csv =
        String::from("context,split,return_mean,return_std,episodes,algo,train_env_steps,seed\n");
    for c in &table.contexts {
        let o = outputs(out, table, c);
        if !o.policy.is_file() {
            continue;
        }
        let ck = Checkpoint::load(&o.policy)?;
        let m = |k: &str| ck.get_meta(k).map(str::to_string);
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{}\n",
            c.name,
            c.split,
            m("eval_return_mean")?,
            m("eval_return_std")?,
            m("eval_episodes")?,
            m("algo")?,
            m("train_env_steps")?,
            m("seed")?
        ));
    }
    let path = out.join("returns.csv");
    std::fs::write(&path, csv).with_context(|| format!("writing {}/returns.csv", out.display()))?;
    Ok(path)
}

/// Appends the command line `args` (without the program name) to `MANIFEST.md`, so the set
/// says how it was made.
pub fn write_manifest(out: &Path, args: &[String]) -> anyhow::Result<()> {
    use std::io::Write;
    let path = out.join("MANIFEST.md");
    let new = !path.exists();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    if new {
        writeln!(
            f,
            "# Expert demo set\n\nMade by contrairl-gpu {} with these commands (reruns resume):\n",
            env!("CARGO_PKG_VERSION")
        )?;
    }
    writeln!(f, "    contrairl-gpu {}", args.join(" "))?;
    Ok(())
}
