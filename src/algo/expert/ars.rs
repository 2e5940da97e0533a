//! ARS experts, one context after the other; each resumes from its training state.

use super::{
    context_seed, evaluate_and_write, outputs, trained_steps, ExpertJob, ExpertProgress, Trained,
    Trainer,
};
use crate::algo::ars::{Ars, ArsConfig};
use crate::data::checkpoint::Checkpoint;
use crate::envs::Env;

/// Trains (or resumes) an ARS expert for every context of `job` whose policy has fewer than
/// `job.steps` env steps of training, checkpointing its state every 5 iterations, then
/// evaluates it and writes its policy and demo set. Finished contexts are skipped.
pub fn train_ars(
    job: &ExpertJob,
    config: &ArsConfig,
    progress: &mut dyn ExpertProgress,
) -> anyhow::Result<()> {
    for c in &job.contexts {
        let o = outputs(&job.out, &job.table, c);
        if let Some(trained) = trained_steps(job, c)?.filter(|&n| n >= job.steps) {
            progress.line(&format!(
                "{}: done already ({trained} env steps; {}); delete it to redo",
                c.name,
                o.demo.display()
            ));
            continue;
        }
        let make_env = |seed: u64| Env::for_context(&job.table, c, job.model.clone(), seed);
        let seed = context_seed(job.seed, c);
        let mut ars = if o.train_state.is_file() {
            let ck = Checkpoint::load(&o.train_state)?;
            let ars = Ars::from_checkpoint(&ck, job.env)?;
            progress.line(&format!(
                "{}: resuming at iteration {} ({} env steps)",
                c.name, ars.iteration, ars.env_steps
            ));
            ars
        } else {
            Ars::new(job.env, config.clone(), seed)
        };
        progress.start(Some(&c.name), job.steps, ars.env_steps.min(job.steps));
        while ars.env_steps < job.steps {
            let rep = ars.iterate(&make_env)?;
            progress.advance(
                rep.env_steps.min(job.steps),
                Some(format!(
                    "iter {} train return {:.1}",
                    rep.iteration, rep.mean_rollout_return
                )),
            );
            if rep.iteration % 5 == 0 {
                ars.to_checkpoint().save(&o.train_state)?;
            }
        }
        ars.to_checkpoint().save(&o.train_state)?;
        progress.finish();

        let policy = ars.policy.clone();
        let act = |obs: &[f64], a: &mut [f32]| policy.act(obs, a);
        let expert = Trained {
            act: &act,
            checkpoint: policy.to_checkpoint(),
            trainer: Trainer::Ars,
            train_env_steps: ars.env_steps,
            seed,
        };
        evaluate_and_write(job, c, expert, progress)?;
    }
    Ok(())
}
