//! `contrairl-gpu reward-check`: the reward probe of a trained run (see
//! [`crate::irl::eval::probe`]) and the reward inspection (see [`crate::irl::inspect`]): held-out
//! expert, uniform-random and learner episodes per context, their learned and ground-truth
//! returns, the mean learned reward by phase, the cross-context preference matrix, and the
//! slope of the reward along a degraded expert policy (see [`crate::irl::inspect::slope`]), the
//! learning curve under the final reward (see [`crate::irl::inspect::final_reward_curve`]) and the latent maps
//! of the abstractions (see [`crate::irl::inspect::latent`]), written as CSV, markdown and PNG.
//! The measuring is [`crate::irl::inspect::reward_check`]'s; this file writes and prints it.

use std::path::PathBuf;

use anyhow::Result;

use crate::data::checkpoint::write_durably;
use crate::engine::CpuBackend;
use crate::envs::MAX_EPISODE_STEPS;
use crate::irl::inspect::reward_check::{check, CheckOptions};
use crate::irl::inspect::{replay_fit, slope};
use crate::irl::method::Method;
use crate::report::scatter;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directory written by `train`.
    #[arg(long)]
    pub run: PathBuf,
    /// The method the run is expected to have trained (refused if it trained another).
    #[arg(long, value_enum)]
    pub method: Option<Method>,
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
    /// Episodes per context and level of the slope view (0 skips it; it needs the expert
    /// policy files `*.policy.safetensors` beside the demos).
    #[arg(long, default_value_t = 2)]
    pub slope_episodes: usize,
    /// Levels of the slope view: shares of uniform-random actions mixed into the expert policy.
    #[arg(long, value_delimiter = ',', default_values_t = slope::DEFAULT_LEVELS.to_vec())]
    pub slope_levels: Vec<f64>,
    /// Expert states per context embedded for the latent maps (0 skips them; methods
    /// without abstractions have none).
    #[arg(long, default_value_t = 300)]
    pub latent_states: usize,
    /// Most recent replay transitions per context whose learned reward is set against the
    /// true reward (0 skips it).
    #[arg(long, default_value_t = replay_fit::DEFAULT_TRANSITIONS)]
    pub replay_transitions: usize,
    /// Where the inspection files go (default: RUN/inspect).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(args: &Args) -> Result<()> {
    let opts = CheckOptions {
        method: args.method,
        episodes: args.episodes,
        expert_episodes: args.expert_episodes,
        seed: args.seed,
        phase_bins: args.phase_bins as usize,
        slope_episodes: args.slope_episodes,
        slope_levels: args.slope_levels.clone(),
        latent_states: args.latent_states,
        replay_transitions: args.replay_transitions,
    };
    let c = check(&CpuBackend::new(), &args.run, &opts)?;
    let out = args.out.clone().unwrap_or_else(|| args.run.join("inspect"));
    let mut written = c.inspection.write(&out, &c.header)?;
    written.extend(crate::report::inspection::write_heatmaps(
        &c.inspection,
        &out,
    )?);
    if let Some(s) = &c.slope {
        let path = out.join("slope.csv");
        write_durably(&path, s.csv().as_bytes())?;
        written.push(path);
    }
    if let Some(l) = &c.latent {
        let path = out.join("latent.csv");
        write_durably(&path, l.csv().as_bytes())?;
        written.push(path);
        let path = out.join("latent.png");
        let title = format!(
            "Latent maps of {} at epoch {} (PCA of the unit latents, expert states)",
            args.run.display(),
            c.epoch
        );
        scatter::write_png(&path, &title, l)?;
        written.push(path);
    }
    if let Some(f) = &c.replay_fit {
        let path = out.join("replay_fit.csv");
        write_durably(&path, f.csv().as_bytes())?;
        written.push(path);
    }
    if let Some(h) = &c.curve {
        let path = out.join("hindsight.csv");
        write_durably(&path, h.csv().as_bytes())?;
        written.push(path);
    }
    print!("{}{}", c.header, c.inspection.markdown());
    println!("\nwrote {}:", out.display());
    for p in &written {
        println!("  {}", p.display());
    }
    Ok(())
}
