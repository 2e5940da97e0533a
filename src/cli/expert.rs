//! `contrairl-gpu expert`: train an expert per context on its ground-truth reward, evaluate it,
//! and write its demo set, policy checkpoint and the returns table. Resumable. The arguments
//! and progress bars; the work is [`crate::algo::expert`].

use crate::algo::ars::ArsConfig;
use crate::algo::expert::{
    train_ars, train_sac, write_manifest, write_returns_table, ExpertJob, ExpertProgress,
};
use crate::algo::sac::SacConfig;
use crate::engine::{select, DeviceRequest, SelectedBackend};
use crate::envs::{Context, ContextTable, Env, EnvKind};
use anyhow::{bail, Context as _, Result};
use std::path::PathBuf;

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
    /// ARS: episodes per perturbed policy, their returns averaged (ARS paper: 1).
    #[arg(long)]
    pub ars_rollouts: Option<usize>,
    /// SAC: compute device (`auto`, `gpu`, `software`, `cpu`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// SAC: hidden layer sizes (paper: 256,256).
    #[arg(long, value_delimiter = ',', default_value = "256,256")]
    pub sac_hidden: Vec<usize>,
    /// SAC: minibatch size per context (paper: 1024).
    #[arg(long, default_value_t = 1024)]
    pub sac_batch: usize,
    /// SAC: discount γ in (0, 1) (paper: 0.99; Swimmer's SAC in RL Baselines3 Zoo uses 0.9999,
    /// its reward being a slow drift that 0.99 barely sees).
    #[arg(long, default_value_t = 0.99)]
    pub sac_gamma: f32,
    /// SAC: env steps between checkpoints of the whole training state, replay buffers included
    /// (`<out>/sac.train.safetensors`; one context: `<out>/<dynamics>/<goal>.sac.train.safetensors`);
    /// a rerun resumes from the last.
    #[arg(long, default_value_t = 20_000)]
    pub checkpoint_every: u64,
}

impl Args {
    fn ars_config(&self, kind: EnvKind) -> Result<ArsConfig> {
        let mut c = ArsConfig::for_env(kind);
        c.directions = self.ars_directions.unwrap_or(c.directions);
        c.top = self.ars_top.unwrap_or(c.top.min(c.directions));
        c.step_size = self.ars_step_size.unwrap_or(c.step_size);
        c.noise = self.ars_noise.unwrap_or(c.noise);
        c.rollouts = self.ars_rollouts.unwrap_or(c.rollouts);
        if c.directions == 0 || c.top == 0 || c.top > c.directions {
            bail!(
                "ARS needs 1 <= --ars-top <= --ars-directions (got {} and {})",
                c.top,
                c.directions
            );
        }
        if c.rollouts == 0 {
            bail!("--ars-rollouts must be at least 1");
        }
        if !(c.step_size > 0.0 && c.noise > 0.0) {
            bail!("--ars-step-size and --ars-noise must be positive");
        }
        Ok(c)
    }

    fn sac_config(&self) -> Result<SacConfig> {
        let config = SacConfig {
            hidden: self.sac_hidden.clone(),
            batch_size: self.sac_batch,
            gamma: self.sac_gamma,
            ..SacConfig::default()
        };
        if config.hidden.is_empty() || config.hidden.contains(&0) || config.batch_size == 0 {
            bail!("--sac-hidden needs positive sizes and --sac-batch must be positive");
        }
        if !(config.gamma > 0.0 && config.gamma < 1.0) {
            bail!("--sac-gamma must be in (0, 1) (got {})", config.gamma);
        }
        Ok(config)
    }
}

/// The expert run's lines on stdout and one progress bar while it trains.
#[derive(Default)]
struct Bar {
    bar: Option<indicatif::ProgressBar>,
}

impl ExpertProgress for Bar {
    fn line(&mut self, line: &str) {
        println!("{line}");
    }
    fn start(&mut self, label: Option<&str>, total: u64, done: u64) {
        let bar = indicatif::ProgressBar::new(total);
        let template = match label {
            Some(_) => "{prefix} {bar:30} {pos}/{len} steps {elapsed} {msg}",
            None => "{bar:30} {pos}/{len} steps {elapsed} {msg}",
        };
        bar.set_style(indicatif::ProgressStyle::with_template(template).unwrap());
        if let Some(label) = label {
            bar.set_prefix(label.to_string());
        }
        bar.set_position(done);
        self.bar = Some(bar);
    }
    fn advance(&mut self, done: u64, status: Option<String>) {
        if let Some(bar) = &self.bar {
            bar.set_position(done);
            if let Some(status) = status {
                bar.set_message(status);
            }
        }
    }
    fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}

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
    write_manifest(&args.out, &std::env::args().skip(1).collect::<Vec<_>>())?;
    let job = ExpertJob {
        env: kind,
        table,
        contexts,
        model,
        steps: args.steps,
        seed: args.seed,
        out: args.out.clone(),
        eval_episodes: args.eval_episodes,
        demo_episodes: args.demo_episodes,
    };
    let mut bar = Bar::default();
    match args.algo {
        Algo::Sac => {
            let backend = select(args.device.parse::<DeviceRequest>()?)?;
            let config = args.sac_config()?;
            match backend {
                SelectedBackend::Cpu(b) => {
                    train_sac(&b, &job, config, args.checkpoint_every, &mut bar)?
                }
                SelectedBackend::Gpu(b) => {
                    train_sac(b.as_ref(), &job, config, args.checkpoint_every, &mut bar)?
                }
            }
        }
        Algo::Ars => train_ars(&job, &args.ars_config(kind)?, &mut bar)?,
    }
    let path = write_returns_table(&args.out, &job.table)?;
    println!("returns table: {}", path.display());
    Ok(())
}
