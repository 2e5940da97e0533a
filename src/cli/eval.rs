//! `contrairl-gpu eval`: ground-truth return of a policy checkpoint in one context.

use super::PolicyInContext;
use crate::algo::episodes::record;
use crate::envs::{ContextTable, Env};
use crate::stats::mean_std;
use anyhow::{bail, Result};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub target: PolicyInContext,
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    #[arg(long, default_value_t = 12345)]
    pub seed: u64,
}

pub fn run(args: &Args) -> Result<()> {
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let (kind, policy, ck) = crate::algo::expert::load_policy(&args.target.policy)?;
    let table = ContextTable::builtin(kind)?;
    let c = table.find(&args.target.context)?;
    let model = Env::load_model(kind)?;
    let make_env = |seed: u64| Env::for_context(&table, c, model.clone(), seed);
    let act = |obs: &[f64], a: &mut [f32]| policy.act(obs, a);
    let trajectories = record(&make_env, &act, args.episodes, args.seed)?;
    let returns: Vec<f64> = trajectories.iter().map(|t| t.ret()).collect();
    let (mean, std) = mean_std(&returns);
    let lengths: Vec<f64> = trajectories.iter().map(|t| t.len() as f64).collect();
    let (steps, steps_std) = mean_std(&lengths);
    let trained = ck
        .metadata
        .get("context")
        .map(String::as_str)
        .unwrap_or("?");
    println!(
        "policy {} (trained on {trained}) in {}: return {mean:.2} ± {std:.2} over {} episodes of {steps:.1} ± {steps_std:.1} steps",
        args.target.policy.display(),
        c.name,
        returns.len()
    );
    Ok(())
}
