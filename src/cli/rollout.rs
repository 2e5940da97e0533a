//! `contrairl-gpu rollout`: episodes of a random or zero policy in one context.

use crate::envs::{ContextTable, Env, EnvKind, RewardTerms};
use anyhow::{Context as _, Result};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;
use std::sync::Arc;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Policy {
    /// Uniform over each actuator's control range.
    Random,
    /// All controls zero.
    Zero,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Environment, e.g. `halfcheetah` (see `contrairl-gpu envs`).
    #[arg(long)]
    pub env: String,
    /// Context name, e.g. `halfcheetah/front-leg/walk-forward`; omitted: the unmodified v5 task.
    #[arg(long)]
    pub context: Option<String>,
    #[arg(long, value_enum, default_value_t = Policy::Random)]
    pub policy: Policy,
    #[arg(long, default_value_t = 5)]
    pub episodes: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A context table to use instead of the built-in one (format: assets/contexts/*.toml).
    #[arg(long)]
    pub contexts: Option<PathBuf>,
    /// An MJCF model to use instead of the built-in one (same actuators as the env's).
    #[arg(long)]
    pub mjcf: Option<PathBuf>,
}

pub fn run(args: &Args) -> Result<()> {
    let kind: EnvKind = args.env.parse()?;
    let model = match &args.mjcf {
        Some(path) => Arc::new(crate::mujoco::Model::from_xml_file(path)?),
        None => Env::load_model(kind)?,
    };
    let mut env = match &args.context {
        Some(name) => {
            let table = match &args.contexts {
                Some(path) => ContextTable::from_file(path)?,
                None => ContextTable::builtin(kind)?,
            };
            if table.env != kind {
                anyhow::bail!("context table is for {}, not {kind}", table.env);
            }
            let ctx = table.find(name)?;
            println!("context {} ({} split)", ctx.name, ctx.split);
            Env::for_context(&table, ctx, model.clone(), args.seed)?
        }
        None => {
            println!("{} (unmodified Gymnasium task)", kind.gym_id());
            Env::with_task(
                kind,
                model.clone(),
                crate::envs::Task::gymnasium(),
                None,
                args.seed,
            )?
        }
    };
    let ranges = model.ctrl_range();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed ^ 0x9e37_79b9_7f4a_7c15);
    let bar = indicatif::ProgressBar::new((args.episodes * crate::envs::MAX_EPISODE_STEPS) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} steps {elapsed}").unwrap(),
    );

    let mut returns = Vec::with_capacity(args.episodes);
    let mut lines = Vec::new();
    let mut action = vec![0.0f32; kind.action_dim()];
    for ep in 0..args.episodes {
        env.reset()?;
        let (mut ret, mut sum, mut len) = (0.0, RewardTerms::default(), 0usize);
        loop {
            for (a, (lo, hi)) in action.iter_mut().zip(&ranges) {
                *a = match args.policy {
                    Policy::Random => rng.gen_range(*lo as f32..*hi as f32),
                    Policy::Zero => 0.0,
                };
            }
            let out = env
                .step(&action)
                .with_context(|| format!("episode {ep}, step {len}"))?;
            ret += out.reward;
            sum.forward += out.terms.forward;
            sum.ctrl += out.terms.ctrl;
            sum.contact += out.terms.contact;
            sum.survive += out.terms.survive;
            len += 1;
            bar.inc(1);
            if out.terminated || out.truncated {
                let how = if out.terminated {
                    "terminated"
                } else {
                    "truncated"
                };
                lines.push(format!(
                    "episode {ep:>3}: return {ret:>10.3}  length {len:>4} ({how})  forward {:>9.3}  ctrl {:>9.3}  contact {:>8.3}  survive {:>7.1}",
                    sum.forward, sum.ctrl, sum.contact, sum.survive
                ));
                break;
            }
        }
        returns.push(ret);
    }
    bar.finish_and_clear();
    for l in lines {
        println!("{l}");
    }
    let (mean, std) = crate::stats::mean_std(&returns);
    println!(
        "return over {} episodes: {mean:.3} ± {std:.3}",
        returns.len()
    );
    Ok(())
}
