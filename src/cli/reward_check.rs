//! `contrairl-gpu reward-check`: the reward probe of a trained run (see
//! [`crate::irl::probe`]) and the reward inspection (see [`crate::irl::inspect`]): held-out
//! expert, uniform-random and learner episodes per context, their learned and ground-truth
//! returns, the mean learned reward by phase, and the cross-context preference matrix,
//! written as CSV, markdown and PNG heat maps.

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::algo::sac::SacPolicy;
use crate::data::checkpoint::Checkpoint;
use crate::data::demos::{demo_path, load_dir};
use crate::engine::CpuBackend;
use crate::envs::{ContextTable, MAX_EPISODE_STEPS};
use crate::irl::inspect::inspect;
use crate::irl::probe::{collect, markdown, score};
use crate::irl::run::load_reward;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directory written by `train`.
    #[arg(long)]
    pub run: PathBuf,
    /// Random-policy and learner episodes per context.
    #[arg(long, default_value_t = 2)]
    pub episodes: usize,
    /// Expert trajectories per context (for target contexts held-out ones: all but the first).
    #[arg(long, default_value_t = 4)]
    pub expert_episodes: usize,
    /// Seed of the random policy and the episode resets.
    #[arg(long, default_value_t = 4242)]
    pub seed: u64,
    /// Equal bins of the phase ψ ∈ [0, 1] for the reward-by-phase view.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=MAX_EPISODE_STEPS as i64))]
    pub phase_bins: u32,
    /// Where the inspection files go (default: RUN/inspect).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The run's learner policy of every context, in table order.
fn policies(run: &Path, table: &ContextTable) -> Result<Vec<SacPolicy>> {
    table
        .contexts
        .iter()
        .map(|c| {
            let path = demo_path(&run.join("checkpoints/policies"), table, c)
                .with_extension("policy.safetensors");
            SacPolicy::from_checkpoint(&Checkpoint::load(&path)?, &path, table.env)
        })
        .collect()
}

pub fn run(args: &Args) -> Result<()> {
    let b = CpuBackend::new();
    let mut reward = load_reward(&b, &args.run)?;
    let table = reward.table.clone();
    let demos = load_dir(&reward.spec.demos, &table)?;
    let policies = policies(&args.run, &table)?;
    let trajectories = collect(
        &table,
        &demos,
        &policies,
        args.expert_episodes,
        args.episodes,
        args.seed,
    )?;
    let episodes = score(&b, &mut reward.model, &reward.norm, &table, &trajectories)?;
    let inspection = inspect(
        &b,
        &mut reward.model,
        &reward.norm,
        &table,
        &trajectories,
        args.phase_bins as usize,
    )?;
    let header = format!(
        "# Reward of {} at epoch {}\n{}",
        args.run.display(),
        reward.epoch,
        markdown(&episodes, &table)
    );
    let out = args.out.clone().unwrap_or_else(|| args.run.join("inspect"));
    let written = inspection.write(&out, &header)?;
    print!("{header}{}", inspection.markdown());
    println!("\nwrote {}:", out.display());
    for p in &written {
        println!("  {}", p.display());
    }
    Ok(())
}
