//! `contrairl-gpu reward-check`: the reward probe of a trained run (see
//! [`crate::irl::eval::probe`]) and the reward inspection (see [`crate::irl::inspect`]): held-out
//! expert, uniform-random and learner episodes per context, their learned and ground-truth
//! returns, the mean learned reward by phase, the cross-context preference matrix, and the
//! slope of the reward along a degraded expert policy (see [`crate::irl::inspect::slope`]), the
//! learning curve under the final reward (see [`crate::irl::inspect::final_reward_curve`]) and the latent maps
//! of the abstractions (see [`crate::irl::inspect::latent`]), written as CSV, markdown and PNG.

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::algo::expert::{load_policy, outputs, ExpertPolicy};
use crate::algo::sac::SacPolicy;
use crate::data::checkpoint::{write_durably, Checkpoint};
use crate::data::demos::{demo_path, load_dir};
use crate::engine::CpuBackend;
use crate::envs::{ContextTable, MAX_EPISODE_STEPS};
use crate::irl::config::apply_demo_outliers;
use crate::irl::eval::learned_return;
use crate::irl::eval::probe::{collect, markdown, score};
use crate::irl::inspect::final_reward_curve;
use crate::irl::inspect::inspect;
use crate::irl::inspect::latent;
use crate::irl::inspect::slope;
use crate::irl::method::Method;
use crate::irl::protocol::seeds::eval_seed;
use crate::irl::run::{load_reward, read_run};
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

/// The expert policy of every context, from the demo directory, in table order.
fn expert_policies(demos: &Path, table: &ContextTable) -> Result<Vec<ExpertPolicy>> {
    table
        .contexts
        .iter()
        .map(|c| {
            let path = outputs(demos, table, c).policy;
            anyhow::ensure!(
                path.exists(),
                "{}: no expert policy for the slope view of {}; pass --slope-episodes 0 to skip it",
                path.display(),
                c.name
            );
            let (env, policy, _) = load_policy(&path)?;
            anyhow::ensure!(
                env == table.env,
                "{}: a {env} policy in a {} demo set",
                path.display(),
                table.env
            );
            Ok(policy)
        })
        .collect()
}

pub fn run(args: &Args) -> Result<()> {
    slope::validate_levels(&args.slope_levels)?;
    let b = CpuBackend::new();
    let mut reward = load_reward(&b, &args.run)?;
    if let Some(m) = args.method {
        anyhow::ensure!(
            m == reward.spec.method,
            "{} is a {} run, not {m}",
            args.run.display(),
            reward.spec.method
        );
    }
    let table = reward.table.clone();
    let (_, config) = read_run(&args.run)?;
    let mut demos = load_dir(&reward.spec.demos, &table)?;
    apply_demo_outliers(&mut demos, &config.run)?;
    let policies = policies(&args.run, &table)?;
    let trajectories = collect(
        &table,
        &demos,
        &policies,
        args.expert_episodes,
        args.episodes,
        args.seed,
    )?;
    let episodes = score(
        &b,
        reward.model.as_mut(),
        &reward.norm,
        &table,
        &trajectories,
    )?;
    let inspection = inspect(
        &b,
        reward.model.as_mut(),
        &reward.norm,
        &table,
        &trajectories,
        args.phase_bins as usize,
    )?;
    let slope = if args.slope_episodes == 0 {
        None
    } else {
        let experts = expert_policies(&reward.spec.demos, &table)?;
        let act = |c: usize, o: &[f64], a: &mut [f32]| experts[c].act(o, a);
        let (b, model, norm, o) = (&b, reward.model.as_mut(), &reward.norm, table.env.obs_dim());
        let mut ret = |c: usize, obs: &[f32]| {
            learned_return(b, &mut *model, norm, obs, o, &table.contexts[c])
        };
        Some(slope::measure(
            &table,
            &act,
            &mut ret,
            &args.slope_levels,
            args.slope_episodes,
            args.seed,
        )?)
    };
    let latent = if args.latent_states == 0 {
        None
    } else {
        latent::measure(
            &b,
            reward.model.as_mut(),
            &reward.norm,
            &table,
            &trajectories,
            args.latent_states,
        )?
    };
    let kept = final_reward_curve::epochs_kept(&args.run, &table, reward.epoch);
    let curve = final_reward_curve::measure(
        &b,
        reward.model.as_mut(),
        &reward.norm,
        &table,
        &args.run,
        &kept,
        config.run.eval_episodes,
        eval_seed(config.run.seed),
        config.run.reward_shift,
    )?;
    let curve_md = match &curve {
        Some(h) => h.markdown(),
        None => format!(
            "\n(No learning curve under the final reward: {} keeps no per-epoch policies in {}; runs started before they were kept have none.)\n",
            args.run.display(),
            crate::irl::run::HISTORY
        ),
    };
    let header = format!(
        "# Reward of {} ({}) at epoch {}\n{}{}{}{}",
        args.run.display(),
        reward.spec.method.title(),
        reward.epoch,
        markdown(&episodes, &table, config.run.reward_shift),
        slope.as_ref().map(|s| s.markdown()).unwrap_or_default(),
        curve_md,
        latent.as_ref().map(|l| l.markdown()).unwrap_or_default()
    );
    let out = args.out.clone().unwrap_or_else(|| args.run.join("inspect"));
    let mut written = inspection.write(&out, &header)?;
    written.extend(crate::report::inspection::write_heatmaps(
        &inspection,
        &out,
    )?);
    if let Some(s) = &slope {
        let path = out.join("slope.csv");
        write_durably(&path, s.csv().as_bytes())?;
        written.push(path);
    }
    if let Some(l) = &latent {
        let path = out.join("latent.csv");
        write_durably(&path, l.csv().as_bytes())?;
        written.push(path);
        let path = out.join("latent.png");
        let title = format!(
            "Latent maps of {} at epoch {} (PCA of the unit latents, expert states)",
            args.run.display(),
            reward.epoch
        );
        scatter::write_png(&path, &title, l)?;
        written.push(path);
    }
    if let Some(h) = &curve {
        let path = out.join("hindsight.csv");
        write_durably(&path, h.csv().as_bytes())?;
        written.push(path);
    }
    print!("{header}{}", inspection.markdown());
    println!("\nwrote {}:", out.display());
    for p in &written {
        println!("  {}", p.display());
    }
    Ok(())
}
