//! Command-line interface: one module per subcommand (its `Args` and `run`).

mod bench;
mod check_env;
mod devices;
mod envs;
mod eval;
mod expert;
mod render;
mod report;
mod reward_check;
mod rollout;
mod sweep;
mod train;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// A policy checkpoint and the context to run it in (`eval`, `render`).
#[derive(clap::Args, Debug)]
pub struct PolicyInContext {
    /// Policy checkpoint (`*.policy.safetensors` of `expert` or of a run's checkpoints/).
    #[arg(long)]
    pub policy: PathBuf,
    /// Context to run it in, e.g. `halfcheetah/front-leg/walk-forward` (it may differ from
    /// the one the policy was trained in).
    #[arg(long)]
    pub context: String,
}

/// ConTraIRL on MuJoCo: environments, contexts, training and benchmarks.
#[derive(Parser, Debug)]
#[command(name = "contrairl-gpu", version, about)]
pub struct Cli {
    /// More log output (-v info, -vv debug); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// List environments, their dynamics and goal factors, and contexts with their splits.
    Envs(envs::Args),
    /// Run episodes of a random or zero policy in one context; print returns and reward terms.
    Rollout(rollout::Args),
    /// Replay Gymnasium reference rollouts (.npz) and report the largest errors.
    CheckEnv(check_env::Args),
    /// Train an expert per context (ARS or batched SAC), evaluate it and write its demo set. Resumable.
    Expert(expert::Args),
    /// Train a reward-learning method (ConTraIRL, Algorithm 1, or `--method c-airl|trairl|sfm`) on every
    /// context of an env; resumable run directory.
    Train(train::Args),
    /// A grid of runs (methods, envs, seeds, any config key), one run directory each, run here
    /// or as a Slurm array; finished runs skipped, interrupted ones resumed.
    Sweep(sweep::Args),
    /// Probe and inspect the learned reward of a run: expert, random and learner states per
    /// context, reward by phase and across contexts (CSV, markdown, PNG in RUN/inspect).
    RewardCheck(reward_check::Args),
    /// Tables (markdown, CSV), learning curves and heat maps from run directories, runs
    /// grouped over seeds.
    Report(report::Args),
    /// Render an episode of a policy checkpoint headless (MuJoCo on EGL/Mesa) to a GIF or MP4,
    /// with a run's learned reward as a strip under the frames.
    Render(render::Args),
    /// Ground-truth return of a policy checkpoint in a context.
    Eval(eval::Args),
    /// List GPU adapters (hardware and software) and what `--device auto` would choose.
    Devices(devices::Args),
    /// Benchmark the compute engine on each backend side by side.
    Bench(bench::Args),
}

/// Runs the parsed command; the exit code says whether it succeeded.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Envs(a) => envs::run(&a).map(|_| ExitCode::SUCCESS),
        Command::Rollout(a) => rollout::run(&a).map(|_| ExitCode::SUCCESS),
        Command::CheckEnv(a) => check_env::run(&a),
        Command::Expert(a) => expert::run(&a).map(|_| ExitCode::SUCCESS),
        Command::Train(a) => train::run(&a).map(|_| ExitCode::SUCCESS),
        Command::Sweep(a) => Ok(if sweep::run(&a)? {
            ExitCode::SUCCESS
        } else {
            ExitCode::FAILURE
        }),
        Command::RewardCheck(a) => reward_check::run(&a).map(|_| ExitCode::SUCCESS),
        Command::Report(a) => report::run(&a).map(|_| ExitCode::SUCCESS),
        Command::Render(a) => render::run(&a).map(|_| ExitCode::SUCCESS),
        Command::Eval(a) => eval::run(&a).map(|_| ExitCode::SUCCESS),
        Command::Devices(a) => devices::run(&a).map(|_| ExitCode::SUCCESS),
        Command::Bench(a) => bench::run(&a).map(|_| ExitCode::SUCCESS),
    }
}

/// Logs to stderr through `tracing` (colours only on a terminal); `-v` raises the level,
/// `RUST_LOG` overrides it.
pub fn init_logging(verbose: u8) {
    let level = match verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        .try_init();
}
