//! Experts per context, trained on the ground-truth reward (ARS with linear policies, or SAC
//! with all contexts side by side), evaluated, and written as a demo directory: per context
//! its demo set, policy checkpoint (the evaluation in its metadata) and training state, plus
//! `returns.csv` and `MANIFEST.md`. Reruns resume. The `expert` subcommand is a thin front end.

mod ars;
mod files;
mod policy;
mod sac;

use std::path::PathBuf;
use std::sync::Arc;

use crate::algo::episodes::record;
use crate::data::checkpoint::Checkpoint;
use crate::data::demos::DemoSet;
use crate::envs::{Context, ContextTable, Env, EnvKind};
use crate::mujoco::Model;
use crate::stats::mean_std;

pub use ars::train_ars;
pub use files::{outputs, write_manifest, write_returns_table, Outputs};
pub use policy::{load_policy, ExpertPolicy};
pub use sac::train_sac;

/// What to train and where to write it (checked by the caller).
pub struct ExpertJob {
    pub env: EnvKind,
    pub table: ContextTable,
    /// The contexts to train, each with its own expert.
    pub contexts: Vec<Context>,
    /// The env's MuJoCo model, shared by every env of the job.
    pub model: Arc<Model>,
    /// Training budget per context, in env steps.
    pub steps: u64,
    pub seed: u64,
    /// The demo directory (one demo set per context).
    pub out: PathBuf,
    /// Deterministic evaluation episodes per context.
    pub eval_episodes: usize,
    /// Trajectories stored per context: the first ones of the evaluation (≤ `eval_episodes`).
    pub demo_episodes: usize,
}

/// What an expert run reports (the CLI prints the lines and draws a bar).
pub trait ExpertProgress {
    /// A line for the user: a context skipped or resumed, the start of a run, an expert's
    /// evaluation.
    fn line(&mut self, _line: &str) {}
    /// Training starts: `total` env steps, `done` of them already; `label` names the context
    /// (ARS trains one at a time) or is `None` (SAC trains them all together).
    fn start(&mut self, _label: Option<&str>, _total: u64, _done: u64) {}
    /// `done` env steps so far; a `status`, when given, replaces the last one.
    fn advance(&mut self, _done: u64, _status: Option<String>) {}
    /// Training ended.
    fn finish(&mut self) {}
}

/// The algorithm that trained an expert, as its checkpoint and the user see it.
#[derive(Clone, Copy)]
enum Trainer {
    Ars,
    Sac,
}

impl Trainer {
    /// The `algo` metadata of the policy checkpoint.
    fn key(self) -> &'static str {
        match self {
            Trainer::Ars => "ars",
            Trainer::Sac => "sac",
        }
    }
    fn label(self) -> &'static str {
        match self {
            Trainer::Ars => "ARS",
            Trainer::Sac => "SAC",
        }
    }
}

/// Evaluation episode k of an expert is reset with seed `EVAL_SEED_OFFSET + its seed + k`.
const EVAL_SEED_OFFSET: u64 = 1_000_000_007;

/// The training seed of context `c`'s expert.
fn context_seed(seed: u64, c: &Context) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(c.id as u64)
}

/// Env steps trained by context `c`'s finished expert in `job.out` (its demo set and policy
/// both written), if it has one; a policy without a readable count counts as 0.
fn trained_steps(job: &ExpertJob, c: &Context) -> anyhow::Result<Option<u64>> {
    let o = outputs(&job.out, &job.table, c);
    if !(o.demo.is_file() && o.policy.is_file()) {
        return Ok(None);
    }
    let ck = Checkpoint::load(&o.policy)?;
    let steps = ck.get_meta("train_env_steps")?.parse().unwrap_or(0);
    Ok(Some(steps))
}

/// A trained expert of context `c`.
struct Trained<'a> {
    /// Deterministic action for a raw observation.
    act: &'a (dyn Fn(&[f64], &mut [f32]) + Sync),
    /// The policy's checkpoint, without the evaluation.
    checkpoint: Checkpoint,
    trainer: Trainer,
    train_env_steps: u64,
    seed: u64,
}

/// Evaluates `expert` in context `c` (`job.eval_episodes` deterministic episodes), then writes
/// its policy checkpoint with the evaluation in its metadata, and its demo set: the first
/// `job.demo_episodes` evaluation episodes.
fn evaluate_and_write(
    job: &ExpertJob,
    c: &Context,
    expert: Trained<'_>,
    progress: &mut dyn ExpertProgress,
) -> anyhow::Result<()> {
    let o = outputs(&job.out, &job.table, c);
    let make_env = |seed: u64| Env::for_context(&job.table, c, job.model.clone(), seed);
    let trajectories = record(
        &make_env,
        expert.act,
        job.eval_episodes,
        EVAL_SEED_OFFSET + expert.seed,
    )?;
    let returns: Vec<f64> = trajectories.iter().map(|t| t.ret()).collect();
    let (mean, std) = mean_std(&returns);
    progress.line(&format!(
        "{}: expert return {mean:.1} ± {std:.1} over {} episodes ({} env steps of {})",
        c.name,
        returns.len(),
        expert.train_env_steps,
        expert.trainer.label()
    ));
    let mut ck = expert.checkpoint;
    ck.meta("algo", expert.trainer.key());
    ck.meta("env", job.env.short_name());
    ck.meta("context", &c.name);
    ck.meta("eval_return_mean", mean);
    ck.meta("eval_return_std", std);
    ck.meta("eval_episodes", returns.len());
    ck.meta("train_env_steps", expert.train_env_steps);
    ck.meta("seed", expert.seed);
    ck.save(&o.policy)?;
    let set = DemoSet {
        env: job.env,
        context: c.clone(),
        trajectories: trajectories[..job.demo_episodes].to_vec(),
    };
    set.save(&o.demo, &job.table)?;
    Ok(())
}
