//! `contrairl-gpu reward-check`: how a trained run's learned reward ranks states in each
//! context: held-out expert trajectories (never given to training) vs a uniform-random policy
//! vs the run's own learner policy, as mean per-step reward of Eq. 6.

use std::path::PathBuf;

use anyhow::Result;

use crate::algo::episodes::record;
use crate::algo::sac::SacPolicy;
use crate::data::checkpoint::Checkpoint;
use crate::data::demos::{demo_path, load_dir};
use crate::engine::CpuBackend;
use crate::envs::Env;
use crate::irl::expert_data::phase_of_step;
use crate::irl::run::{load_reward, RunSpec, TrainedReward};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directory written by `train`.
    #[arg(long)]
    pub run: PathBuf,
    /// Episodes of the random and learner policies per context.
    #[arg(long, default_value_t = 2)]
    pub episodes: usize,
}

fn mean_reward(
    r: &mut TrainedReward<CpuBackend>,
    b: &CpuBackend,
    ctx: &str,
    obs: &[f32],
    o: usize,
) -> Result<f64> {
    let n = obs.len() / o - 1;
    let phase: Vec<f32> = (1..=n).map(phase_of_step).collect();
    let v = r.reward(b, ctx, &obs[o..], &phase)?;
    Ok(v.iter().map(|&x| x as f64).sum::<f64>() / n.max(1) as f64)
}

pub fn run(args: &Args) -> Result<()> {
    let b = CpuBackend::new();
    let mut reward = load_reward(&b, &args.run)?;
    let spec: RunSpec = toml::from_str(&std::fs::read_to_string(args.run.join("run.toml"))?)?;
    let table = reward.table.clone();
    let kind = table.env;
    let o = kind.obs_dim();
    let sets = load_dir(&spec.demos, &table)?;
    let model = Env::load_model(kind)?;
    println!(
        "mean per-step learned reward (epoch {}): held-out expert | random policy | learner",
        reward.epoch
    );
    for c in &table.contexts {
        let trajs = &sets[c.id].trajectories;
        let held: Vec<&_> = trajs.iter().skip(1).collect();
        let mut expert = 0.0;
        for t in &held {
            expert += mean_reward(&mut reward, &b, &c.name, &t.obs, o)? / held.len().max(1) as f64;
        }
        let make_env = |s: u64| Env::for_context(&table, c, model.clone(), s);
        let random = |_: &[f64], a: &mut [f32]| {
            use rand::Rng;
            let mut rng = rand::thread_rng();
            a.iter_mut().for_each(|v| *v = rng.gen_range(-1.0..1.0));
        };
        let mut rnd = 0.0;
        for t in record(&make_env, &random, args.episodes, 99)? {
            rnd += mean_reward(&mut reward, &b, &c.name, &t.obs, o)? / args.episodes as f64;
        }
        let path = demo_path(&args.run.join("checkpoints/policies"), &table, c)
            .with_extension("policy.safetensors");
        let policy = SacPolicy::from_checkpoint(&Checkpoint::load(&path)?, &path, kind)?;
        let act = |x: &[f64], a: &mut [f32]| policy.act(x, a);
        let mut learner = 0.0;
        for t in record(&make_env, &act, args.episodes, 99)? {
            learner += mean_reward(&mut reward, &b, &c.name, &t.obs, o)? / args.episodes as f64;
        }
        let held_note = if held.is_empty() {
            " (no held-out trajectory)"
        } else {
            ""
        };
        println!(
            "{:<36} {:>6}  {:+.4} | {:+.4} | {:+.4}{held_note}",
            c.name, c.split, expert, rnd, learner
        );
    }
    Ok(())
}
