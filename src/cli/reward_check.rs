//! `contrairl-gpu reward-check`: the reward probe of a trained run (see
//! [`crate::irl::probe`]): held-out expert, uniform-random and learner episodes per context,
//! their learned and ground-truth returns, and the Pearson r between the two.

use std::path::PathBuf;

use anyhow::Result;

use crate::algo::sac::SacPolicy;
use crate::data::checkpoint::Checkpoint;
use crate::data::demos::{demo_path, load_dir};
use crate::engine::CpuBackend;
use crate::irl::probe::{markdown, probe};
use crate::irl::run::load_reward;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directory written by `train`.
    #[arg(long)]
    pub run: PathBuf,
    /// Random-policy and learner episodes per context.
    #[arg(long, default_value_t = 2)]
    pub episodes: usize,
    /// Seed of the random policy and the episode resets.
    #[arg(long, default_value_t = 4242)]
    pub seed: u64,
}

pub fn run(args: &Args) -> Result<()> {
    let b = CpuBackend::new();
    let mut reward = load_reward(&b, &args.run)?;
    let table = reward.table.clone();
    let demos = load_dir(&reward.spec.demos, &table)?;
    let policies = table
        .contexts
        .iter()
        .map(|c| {
            let path = demo_path(&args.run.join("checkpoints/policies"), &table, c)
                .with_extension("policy.safetensors");
            SacPolicy::from_checkpoint(&Checkpoint::load(&path)?, &path, table.env)
        })
        .collect::<Result<Vec<_>>>()?;
    let episodes = probe(
        &b,
        &mut reward.model,
        &reward.norm,
        &table,
        &demos,
        &policies,
        4,
        args.episodes,
        args.seed,
    )?;
    println!("reward of {} at epoch {}", args.run.display(), reward.epoch);
    print!("{}", markdown(&episodes, &table));
    Ok(())
}
