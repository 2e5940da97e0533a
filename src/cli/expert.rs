//! `contrairl-gpu expert`: train an expert per context on its ground-truth reward, evaluate it,
//! and write its demo set, policy checkpoint and the returns table. Resumable.

use crate::algo::ars::{Ars, ArsConfig, LinearPolicy};
use crate::algo::episodes::{mean_std, record};
use crate::data::checkpoint::Checkpoint;
use crate::data::demos::{demo_path, DemoSet};
use crate::envs::{Context, ContextTable, Env, EnvKind};
use anyhow::{bail, Context as _, Result};
use std::path::{Path, PathBuf};

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Algo {
    /// Augmented Random Search with linear policies (CPU).
    Ars,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Environment, e.g. `swimmer`.
    #[arg(long)]
    pub env: String,
    /// Comma-separated context names (default: every context of the env).
    #[arg(long, value_delimiter = ',')]
    pub contexts: Vec<String>,
    /// Training budget per context, in env steps.
    #[arg(long, default_value_t = 2_000_000)]
    pub steps: u64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, value_enum, default_value_t = Algo::Ars)]
    pub algo: Algo,
    /// Output directory (one demo set per context; reruns resume or skip finished contexts).
    #[arg(long)]
    pub out: PathBuf,
    /// Deterministic evaluation episodes per context (≥ 10).
    #[arg(long, default_value_t = 10)]
    pub eval_episodes: usize,
    /// Trajectories stored per context (the first ones of the evaluation).
    #[arg(long, default_value_t = 5)]
    pub demo_episodes: usize,
    /// ARS: directions per iteration N (default per env, ARS paper Table 9).
    #[arg(long)]
    pub ars_directions: Option<usize>,
    /// ARS: best directions used b.
    #[arg(long)]
    pub ars_top: Option<usize>,
    /// ARS: step size α.
    #[arg(long)]
    pub ars_step_size: Option<f64>,
    /// ARS: exploration noise ν.
    #[arg(long)]
    pub ars_noise: Option<f64>,
}

impl Args {
    fn ars_config(&self, kind: EnvKind) -> Result<ArsConfig> {
        let mut c = ArsConfig::for_env(kind);
        c.directions = self.ars_directions.unwrap_or(c.directions);
        c.top = self.ars_top.unwrap_or(c.top.min(c.directions));
        c.step_size = self.ars_step_size.unwrap_or(c.step_size);
        c.noise = self.ars_noise.unwrap_or(c.noise);
        if c.directions == 0 || c.top == 0 || c.top > c.directions {
            bail!(
                "ARS needs 1 <= --ars-top <= --ars-directions (got {} and {})",
                c.top,
                c.directions
            );
        }
        if !(c.step_size > 0.0 && c.noise > 0.0) {
            bail!("--ars-step-size and --ars-noise must be positive");
        }
        Ok(c)
    }
}

/// File names of one context's outputs.
struct Outputs {
    demo: PathBuf,
    policy: PathBuf,
    train_state: PathBuf,
}

fn outputs(out: &Path, table: &ContextTable, c: &Context) -> Outputs {
    let demo = demo_path(out, table, c);
    Outputs {
        policy: demo.with_extension("policy.safetensors"),
        train_state: demo.with_extension("train.safetensors"),
        demo,
    }
}

const EVAL_SEED_OFFSET: u64 = 1_000_000_007;

pub fn run(args: &Args) -> Result<()> {
    let kind: EnvKind = args.env.parse()?;
    if args.eval_episodes < 10 {
        bail!(
            "--eval-episodes must be at least 10 (got {})",
            args.eval_episodes
        );
    }
    if args.demo_episodes == 0 || args.demo_episodes > args.eval_episodes {
        bail!(
            "--demo-episodes must be between 1 and --eval-episodes ({})",
            args.eval_episodes
        );
    }
    let table = ContextTable::builtin(kind)?;
    let contexts: Vec<Context> = if args.contexts.is_empty() {
        table.contexts.clone()
    } else {
        args.contexts
            .iter()
            .map(|n| table.find(n).cloned())
            .collect::<Result<_, _>>()?
    };
    let config = args.ars_config(kind)?;
    let model = Env::load_model(kind)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    write_manifest(&args.out)?;

    for c in &contexts {
        let o = outputs(&args.out, &table, c);
        if o.demo.is_file() && o.policy.is_file() {
            let ck = Checkpoint::load(&o.policy)?;
            let trained: u64 = ck
                .get_meta(&o.policy, "train_env_steps")?
                .parse()
                .unwrap_or(0);
            if trained >= args.steps {
                println!(
                    "{}: done already ({trained} env steps; {}); delete it to redo",
                    c.name,
                    o.demo.display()
                );
                continue;
            }
        }
        let make_env = |seed: u64| Env::for_context(&table, c, model.clone(), seed);
        let context_seed = args.seed.wrapping_mul(1_000_003).wrapping_add(c.id as u64);
        let mut ars = if o.train_state.is_file() {
            let ck = Checkpoint::load(&o.train_state)?;
            let ars = Ars::from_checkpoint(&ck, &o.train_state, kind)?;
            println!(
                "{}: resuming at iteration {} ({} env steps)",
                c.name, ars.iteration, ars.env_steps
            );
            ars
        } else {
            Ars::new(kind, config.clone(), context_seed)
        };
        let bar = indicatif::ProgressBar::new(args.steps);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} {bar:30} {pos}/{len} steps {elapsed} {msg}",
            )
            .unwrap(),
        );
        bar.set_prefix(c.name.clone());
        bar.set_position(ars.env_steps.min(args.steps));
        while ars.env_steps < args.steps {
            let rep = ars.iterate(&make_env)?;
            bar.set_position(rep.env_steps.min(args.steps));
            bar.set_message(format!(
                "iter {} train return {:.1}",
                rep.iteration, rep.mean_rollout_return
            ));
            if rep.iteration % 5 == 0 {
                ars.to_checkpoint().save(&o.train_state)?;
            }
        }
        ars.to_checkpoint().save(&o.train_state)?;
        bar.finish_and_clear();

        let policy = ars.policy.clone();
        let act = |obs: &[f64], a: &mut [f32]| policy.act(obs, a);
        let trajectories = record(
            &make_env,
            &act,
            args.eval_episodes,
            EVAL_SEED_OFFSET + context_seed,
        )?;
        let returns: Vec<f64> = trajectories.iter().map(|t| t.ret()).collect();
        let (mean, std) = mean_std(&returns);
        println!(
            "{}: expert return {mean:.1} ± {std:.1} over {} episodes ({} env steps of ARS)",
            c.name,
            returns.len(),
            ars.env_steps
        );

        let set = DemoSet {
            env: kind,
            context: c.clone(),
            trajectories: trajectories[..args.demo_episodes].to_vec(),
        };
        let mut ck = policy.to_checkpoint();
        ck.meta("algo", "ars");
        ck.meta("env", kind.short_name());
        ck.meta("context", &c.name);
        ck.meta("eval_return_mean", mean);
        ck.meta("eval_return_std", std);
        ck.meta("eval_episodes", returns.len());
        ck.meta("train_env_steps", ars.env_steps);
        ck.meta("seed", context_seed);
        ck.save(&o.policy)?;
        set.save(&o.demo, &table)?;
    }
    write_returns_table(&args.out, &table)?;
    println!("returns table: {}", args.out.join("returns.csv").display());
    Ok(())
}

/// `returns.csv`: one row per context whose expert exists in `out`.
fn write_returns_table(out: &Path, table: &ContextTable) -> Result<()> {
    let mut csv =
        String::from("context,split,return_mean,return_std,episodes,algo,train_env_steps,seed\n");
    for c in &table.contexts {
        let o = outputs(out, table, c);
        if !o.policy.is_file() {
            continue;
        }
        let ck = Checkpoint::load(&o.policy)?;
        let m = |k: &str| ck.get_meta(&o.policy, k).map(str::to_string);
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
    std::fs::write(out.join("returns.csv"), csv)
        .with_context(|| format!("writing {}/returns.csv", out.display()))?;
    Ok(())
}

/// Appends the command line to `MANIFEST.md` so the set says how it was made.
fn write_manifest(out: &Path) -> Result<()> {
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
    let cmd: Vec<String> = std::env::args().skip(1).collect();
    writeln!(f, "    contrairl-gpu {}", cmd.join(" "))?;
    Ok(())
}

/// Loads an expert policy checkpoint written by `expert` (used by `eval`).
pub fn load_policy(path: &Path) -> Result<(EnvKind, LinearPolicy, Checkpoint)> {
    let ck = Checkpoint::load(path)?;
    let env: EnvKind = ck.get_meta(path, "env")?.parse()?;
    match ck.get_meta(path, "policy")? {
        "linear" => Ok((env, LinearPolicy::from_checkpoint(&ck, path, env)?, ck)),
        other => bail!("{}: unsupported policy kind `{other}`", path.display()),
    }
}
