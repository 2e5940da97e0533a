//! SAC experts: one agent per context, all unfinished contexts trained side by side in one
//! batched update.

use super::{
    context_seed, evaluate_and_write, outputs, ExpertJob, ExpertProgress, Trained, Trainer,
};
use crate::algo::sac::{GroundTruth, SacConfig, SacTrainer};
use crate::engine::Backend;
use crate::envs::{Context, Env};

/// SAC experts for every unfinished context of `job`, trained together on `b`, then evaluated
/// and written one by one. Resumes per context: finished contexts are skipped; an interrupted
/// SAC run restarts its contexts from scratch (the replay buffers are not saved).
pub fn train_sac<B: Backend>(
    b: &B,
    job: &ExpertJob,
    config: SacConfig,
    progress: &mut dyn ExpertProgress,
) -> anyhow::Result<()> {
    let todo: Vec<&Context> = job
        .contexts
        .iter()
        .filter(|c| {
            let o = outputs(&job.out, &job.table, c);
            let done = o.demo.is_file() && o.policy.is_file();
            if done {
                progress.line(&format!(
                    "{}: done already; delete {} to redo",
                    c.name,
                    o.demo.display()
                ));
            }
            !done
        })
        .collect();
    if todo.is_empty() {
        return Ok(());
    }
    let seeds: Vec<u64> = todo.iter().map(|c| context_seed(job.seed, c)).collect();
    let envs = todo
        .iter()
        .zip(&seeds)
        .map(|(c, &s)| Env::for_context(&job.table, c, job.model.clone(), s))
        .collect::<Result<Vec<_>, _>>()?;
    let mut trainer = SacTrainer::new(b, config, envs, &seeds, 0)?;
    progress.line(&format!(
        "SAC on {} for {} context(s) x {} env steps",
        b.name(),
        todo.len(),
        job.steps
    ));
    progress.start(None, job.steps, 0);
    trainer.train(b, job.steps as usize, &mut GroundTruth, &mut |t| {
        let status = t.timesteps.is_multiple_of(1000).then(|| {
            let last: Vec<String> = t
                .episodes
                .iter()
                .map(|e| {
                    e.last()
                        .map_or("-".into(), |e| format!("{:.0}", e.ground_truth_return))
                })
                .collect();
            let r = &t.last_rewards;
            let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
            format!(
                "last returns {} | batch reward: train {:.3}, ground truth {:.3}",
                last.join(" "),
                mean(&r.train_reward),
                mean(&r.ground_truth_reward)
            )
        });
        progress.advance(t.timesteps as u64, status);
    })?;
    progress.finish();
    for (m, c) in todo.iter().enumerate() {
        let policy = trainer.policy(b, m)?;
        let act = |obs: &[f64], a: &mut [f32]| policy.act(obs, a);
        let expert = Trained {
            act: &act,
            checkpoint: policy.to_checkpoint(),
            trainer: Trainer::Sac,
            train_env_steps: trainer.timesteps as u64,
            seed: seeds[m],
        };
        evaluate_and_write(job, c, expert, progress)?;
    }
    Ok(())
}
