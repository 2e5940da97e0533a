//! Everything `reward-check` measures of a trained run, in one call: the reward probe on
//! held-out expert, uniform-random and learner episodes, the reward by phase and across
//! contexts, the slope along a degraded expert policy, the learning curve under the final
//! reward and the latent maps. The command line writes and prints what this returns.

use std::path::Path;

use crate::algo::expert::{load_policy, outputs, ExpertPolicy};
use crate::algo::sac::SacPolicy;
use crate::data::checkpoint::Checkpoint;
use crate::data::demos::load_dir;
use crate::engine::Backend;
use crate::envs::ContextTable;
use crate::irl::config::apply_demo_outliers;
use crate::irl::eval::probe::{collect, markdown, score, ProbeEpisode};
use crate::irl::eval::LearnedScorer;
use crate::irl::method::Method;
use crate::irl::protocol::seeds::eval_seed;
use crate::irl::run::{load_reward, policy_path, read_run, HISTORY};

use super::final_reward_curve::{self, FinalRewardCurve};
use super::latent::{self, LatentMaps};
use super::replay_fit::{self, ReplayFit};
use super::slope::{self, Slope};
use super::{inspect, Inspection};

/// What to measure (the `reward-check` flags).
#[derive(Clone, Debug, PartialEq)]
pub struct CheckOptions {
    /// The method the run is expected to have trained (refused if it trained another).
    pub method: Option<Method>,
    /// Random-policy and learner episodes per context.
    pub episodes: usize,
    /// Expert trajectories per context (for target contexts held-out ones).
    pub expert_episodes: usize,
    /// Seed of the random policy and the episode resets.
    pub seed: u64,
    /// Equal bins of the phase ψ ∈ [0, 1] for the reward-by-phase view.
    pub phase_bins: usize,
    /// Episodes per context and level of the slope view (0 skips it).
    pub slope_episodes: usize,
    /// Shares of uniform-random actions mixed into the expert policy.
    pub slope_levels: Vec<f64>,
    /// Expert states per context embedded for the latent maps (0 skips them).
    pub latent_states: usize,
    /// Most recent replay transitions per context scored against the true reward (0 skips it).
    pub replay_transitions: usize,
}

/// The measurements of one trained run.
pub struct RewardCheck {
    pub method: Method,
    /// The epoch of the reward checkpoint.
    pub epoch: usize,
    pub episodes: Vec<ProbeEpisode>,
    pub inspection: Inspection,
    pub slope: Option<Slope>,
    pub latent: Option<LatentMaps>,
    pub curve: Option<FinalRewardCurve>,
    /// `None` when skipped or the run has no state checkpoint.
    pub replay_fit: Option<ReplayFit>,
    /// The markdown before the inspection's own: the probe, slope, curve and latent maps.
    pub header: String,
}

/// The run's learner policy of every context, in table order.
fn policies(run: &Path, table: &ContextTable) -> anyhow::Result<Vec<SacPolicy>> {
    table
        .contexts
        .iter()
        .map(|c| {
            let path = policy_path(&run.join("checkpoints/policies"), table, c);
            SacPolicy::from_checkpoint(&Checkpoint::load(&path)?, table.env)
        })
        .collect()
}

/// The expert policy of every context, from the demo directory, in table order.
fn expert_policies(demos: &Path, table: &ContextTable) -> anyhow::Result<Vec<ExpertPolicy>> {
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

/// Measures the reward of the run in `run` as `opts` says.
pub fn check<B: Backend + 'static>(
    b: &B,
    run: &Path,
    opts: &CheckOptions,
) -> anyhow::Result<RewardCheck> {
    slope::validate_levels(&opts.slope_levels)?;
    let mut reward = load_reward(b, run)?;
    if let Some(m) = opts.method {
        anyhow::ensure!(
            m == reward.spec.method,
            "{} is a {} run, not {m}",
            run.display(),
            reward.spec.method
        );
    }
    let table = reward.table.clone();
    let (_, config) = read_run(run)?;
    let mut demos = load_dir(&reward.spec.demos, &table)?;
    apply_demo_outliers(&mut demos, &config.run)?;
    let policies = policies(run, &table)?;
    let trajectories = collect(
        &table,
        &demos,
        &policies,
        opts.expert_episodes,
        opts.episodes,
        opts.seed,
    )?;
    let mut scorer = LearnedScorer {
        b,
        model: reward.model.as_mut(),
        norm: &reward.norm,
        table: &table,
    };
    let episodes = score(&mut scorer, &trajectories)?;
    let inspection = inspect(&mut scorer, &trajectories, opts.phase_bins)?;
    let slope = if opts.slope_episodes == 0 {
        None
    } else {
        let experts = expert_policies(&reward.spec.demos, &table)?;
        let act = |c: usize, o: &[f64], a: &mut [f32]| experts[c].act(o, a);
        let mut ret = |c: usize, obs: &[f32]| scorer.ret(obs, &table.contexts[c]);
        Some(slope::measure(
            &table,
            &act,
            &mut ret,
            &opts.slope_levels,
            opts.slope_episodes,
            opts.seed,
        )?)
    };
    let latent = if opts.latent_states == 0 {
        None
    } else {
        latent::measure(&mut scorer, &trajectories, opts.latent_states)?
    };
    let kept = final_reward_curve::epochs_kept(run, &table, reward.epoch);
    let curve = final_reward_curve::measure(
        &mut scorer,
        run,
        &kept,
        config.run.eval_episodes,
        eval_seed(config.run.seed),
        config.run.reward_shift,
    )?;
    let replay_fit = replay_fit::measure(
        &mut scorer,
        run,
        config.policy.buffer_size,
        opts.replay_transitions,
    )?;
    let curve_md = match &curve {
        Some(h) => h.markdown(),
        None => format!(
            "\n(No learning curve under the final reward: {} keeps no per-epoch policies in {HISTORY}; runs started before they were kept have none.)\n",
            run.display(),
        ),
    };
    let header = format!(
        "# Reward of {} ({}) at epoch {}\n{}{}{}{}{}",
        run.display(),
        reward.spec.method.title(),
        reward.epoch,
        markdown(&episodes, &table, config.run.reward_shift),
        replay_fit
            .as_ref()
            .map(|f| f.markdown())
            .unwrap_or_default(),
        slope.as_ref().map(|s| s.markdown()).unwrap_or_default(),
        curve_md,
        latent.as_ref().map(|l| l.markdown()).unwrap_or_default()
    );
    Ok(RewardCheck {
        method: reward.spec.method,
        epoch: reward.epoch,
        episodes,
        inspection,
        slope,
        latent,
        curve,
        replay_fit,
        header,
    })
}
