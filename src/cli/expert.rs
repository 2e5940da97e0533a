//! `contrairl-gpu expert`: train an expert per context on its ground-truth reward, evaluate it,
//! and write its demo set, policy checkpoint and the returns table. Resumable.

use crate::algo::ars::{Ars, ArsConfig, LinearPolicy};
use crate::algo::episodes::{mean_std, record};
use crate::algo::sac::{GroundTruth, SacConfig, SacPolicy, SacTrainer};
use crate::data::checkpoint::Checkpoint;
use crate::data::demos::{demo_path, DemoSet};
use crate::engine::{select, Backend, DeviceRequest, SelectedBackend};
use crate::envs::{Context, ContextTable, Env, EnvKind};
use anyhow::{bail, Context as _, Result};
use std::path::{Path, PathBuf};

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Algo {
    /// Augmented Random Search with linear policies (CPU).
    Ars,
    /// Soft Actor-Critic (SB3 semantics, the paper's settings), one agent per context, all
    /// requested contexts trained together in one batched update.
    Sac,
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
    /// SAC: compute device (`auto`, `gpu`, `software`, `cpu`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// SAC: hidden layer sizes (paper: 256,256).
    #[arg(long, value_delimiter = ',', default_value = "256,256")]
    pub sac_hidden: Vec<usize>,
    /// SAC: minibatch size per context (paper: 1024).
    #[arg(long, default_value_t = 1024)]
    pub sac_batch: usize,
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
    let model = Env::load_model(kind)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    write_manifest(&args.out)?;
    if args.algo == Algo::Sac {
        match select(args.device.parse::<DeviceRequest>()?)? {
            SelectedBackend::Cpu(b) => run_sac(&b, args, kind, &table, &contexts)?,
            SelectedBackend::Gpu(b) => run_sac(b.as_ref(), args, kind, &table, &contexts)?,
        }
        write_returns_table(&args.out, &table)?;
        println!("returns table: {}", args.out.join("returns.csv").display());
        return Ok(());
    }
    let config = args.ars_config(kind)?;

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
        let context_seed = context_seed(args.seed, c);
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

fn context_seed(seed: u64, c: &Context) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(c.id as u64)
}

/// SAC experts for every unfinished context of `contexts`, trained side by side (one agent
/// per context, one batched update). Resumes per context: finished contexts are skipped; an
/// interrupted SAC run restarts its contexts from scratch (the replay buffers are not saved).
fn run_sac<B: Backend>(
    b: &B,
    args: &Args,
    kind: EnvKind,
    table: &ContextTable,
    contexts: &[Context],
) -> Result<()> {
    let model = Env::load_model(kind)?;
    let todo: Vec<&Context> = contexts
        .iter()
        .filter(|c| {
            let o = outputs(&args.out, table, c);
            let done = o.demo.is_file() && o.policy.is_file();
            if done {
                println!(
                    "{}: done already; delete {} to redo",
                    c.name,
                    o.demo.display()
                );
            }
            !done
        })
        .collect();
    if todo.is_empty() {
        return Ok(());
    }
    let config = SacConfig {
        hidden: args.sac_hidden.clone(),
        batch_size: args.sac_batch,
        ..SacConfig::default()
    };
    if config.hidden.is_empty() || config.hidden.contains(&0) || config.batch_size == 0 {
        bail!("--sac-hidden needs positive sizes and --sac-batch must be positive");
    }
    let seeds: Vec<u64> = todo.iter().map(|c| context_seed(args.seed, c)).collect();
    let envs = todo
        .iter()
        .zip(&seeds)
        .map(|(c, &s)| Env::for_context(table, c, model.clone(), s))
        .collect::<Result<Vec<_>, _>>()?;
    let mut trainer = SacTrainer::new(b, config, envs, &seeds, 0)?;
    println!(
        "SAC on {} for {} context(s) x {} env steps",
        b.name(),
        todo.len(),
        args.steps
    );
    let bar = indicatif::ProgressBar::new(args.steps);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} steps {elapsed} {msg}")
            .unwrap(),
    );
    trainer.train(b, args.steps as usize, &mut GroundTruth, &mut |t| {
        bar.set_position(t.timesteps as u64);
        if t.timesteps.is_multiple_of(1000) {
            let last: Vec<String> = t
                .episodes
                .iter()
                .map(|e| {
                    e.last()
                        .map_or("-".into(), |e| format!("{:.0}", e.ground_truth_return))
                })
                .collect();
            let r = &t.last_rewards;
            let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
            bar.set_message(format!(
                "last returns {} | batch reward: train {:.3}, ground truth {:.3}",
                last.join(" "),
                mean(&r.train_reward),
                mean(&r.ground_truth_reward)
            ));
        }
    })?;
    bar.finish_and_clear();
    for (m, c) in todo.iter().enumerate() {
        let o = outputs(&args.out, table, c);
        let policy = trainer.policy(b, m)?;
        let make_env = |seed: u64| Env::for_context(table, c, model.clone(), seed);
        let act = |obs: &[f64], a: &mut [f32]| policy.act(obs, a);
        let trajectories = record(
            &make_env,
            &act,
            args.eval_episodes,
            EVAL_SEED_OFFSET + seeds[m],
        )?;
        let returns: Vec<f64> = trajectories.iter().map(|t| t.ret()).collect();
        let (mean, std) = mean_std(&returns);
        println!(
            "{}: expert return {mean:.1} ± {std:.1} over {} episodes ({} env steps of SAC)",
            c.name,
            returns.len(),
            trainer.timesteps
        );
        let mut ck = policy.to_checkpoint();
        ck.meta("algo", "sac");
        ck.meta("env", kind.short_name());
        ck.meta("context", &c.name);
        ck.meta("eval_return_mean", mean);
        ck.meta("eval_return_std", std);
        ck.meta("eval_episodes", returns.len());
        ck.meta("train_env_steps", trainer.timesteps);
        ck.meta("seed", seeds[m]);
        ck.save(&o.policy)?;
        let set = DemoSet {
            env: kind,
            context: (*c).clone(),
            trajectories: trajectories[..args.demo_episodes].to_vec(),
        };
        set.save(&o.demo, table)?;
    }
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

/// An expert policy loaded from a checkpoint.
pub enum ExpertPolicy {
    Linear(LinearPolicy),
    Sac(SacPolicy),
}

impl ExpertPolicy {
    /// Deterministic action for a raw observation.
    pub fn act(&self, obs: &[f64], a: &mut [f32]) {
        match self {
            ExpertPolicy::Linear(p) => p.act(obs, a),
            ExpertPolicy::Sac(p) => p.act(obs, a),
        }
    }
}

/// Loads an expert policy checkpoint written by `expert` (used by `eval`).
pub fn load_policy(path: &Path) -> Result<(EnvKind, ExpertPolicy, Checkpoint)> {
    let ck = Checkpoint::load(path)?;
    let env: EnvKind = ck.get_meta(path, "env")?.parse()?;
    let policy = match ck.get_meta(path, "policy")? {
        "linear" => ExpertPolicy::Linear(LinearPolicy::from_checkpoint(&ck, path, env)?),
        "sac_mlp" => ExpertPolicy::Sac(SacPolicy::from_checkpoint(&ck, path, env)?),
        other => bail!("{}: unsupported policy kind `{other}`", path.display()),
    };
    Ok((env, policy, ck))
}
