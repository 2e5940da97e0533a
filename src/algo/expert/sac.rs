//! SAC experts: one agent per context, all unfinished contexts trained side by side in one
//! batched update, checkpointed every `checkpoint_every` env steps so an interrupted or
//! extended run continues where it stopped.

use std::path::{Path, PathBuf};

use super::{
    context_seed, evaluate_and_write, outputs, trained_steps, ExpertJob, ExpertProgress, Trained,
    Trainer,
};
use crate::algo::sac::{GroundTruth, SacConfig, SacTrainer};
use crate::data::checkpoint::Checkpoint;
use crate::engine::Backend;
use crate::envs::{Context, ContextTable, Env};

/// The training state of a SAC expert run in demo directory `out`: beside the context's own
/// files for a one-context run (so one array task per context can share a directory), else
/// `<out>/sac.train.safetensors` (all the run's contexts together).
fn sac_state_path(out: &Path, table: &ContextTable, contexts: &[Context]) -> PathBuf {
    match contexts {
        [c] => outputs(out, table, c)
            .demo
            .with_extension("sac.train.safetensors"),
        _ => out.join("sac.train.safetensors"),
    }
}

/// The seed every env and host RNG is re-seeded from when training continues after the
/// checkpoint at `timesteps` env steps ([`SacTrainer::restart_episodes`]): a resumed run then
/// draws what the uninterrupted one drew.
fn restart_seed(seed: u64, timesteps: usize) -> u64 {
    seed.wrapping_mul(0x2545_F491_4F6C_DD1D)
        .wrapping_add(timesteps as u64)
}

/// What a state file records of its run: the contexts trained together, the SAC config and
/// the seed. A rerun must match the config and seed, and its unfinished contexts must be
/// among the file's.
struct RunKey {
    contexts: Vec<String>,
    config: String,
    seed: String,
}

impl RunKey {
    fn new(contexts: &[&Context], config: &SacConfig, seed: u64) -> Self {
        RunKey {
            contexts: contexts.iter().map(|c| c.name.clone()).collect(),
            config: format!("{config:?}"),
            seed: seed.to_string(),
        }
    }

    fn read(ck: &Checkpoint) -> anyhow::Result<Self> {
        Ok(RunKey {
            contexts: ck
                .get_meta("contexts")?
                .split(',')
                .map(str::to_string)
                .collect(),
            config: ck.get_meta("sac_config")?.to_string(),
            seed: ck.get_meta("seed")?.to_string(),
        })
    }

    fn write(&self, ck: &mut Checkpoint) {
        ck.meta("contexts", self.contexts.join(","));
        ck.meta("sac_config", &self.config);
        ck.meta("seed", &self.seed);
    }

    /// Refuses to resume this state file's run for a rerun with `config` and `seed` whose
    /// unfinished contexts are `todo`, saying what the file holds.
    fn check(
        &self,
        todo: &[&Context],
        config: &SacConfig,
        seed: u64,
        path: &Path,
    ) -> anyhow::Result<()> {
        let want = RunKey::new(todo, config, seed);
        let missing: Vec<&str> = want
            .contexts
            .iter()
            .map(String::as_str)
            .filter(|n| !self.contexts.iter().any(|f| f == n))
            .collect();
        let why = if !missing.is_empty() {
            format!(
                "holds a SAC run of {} without {}",
                self.contexts.join(","),
                missing.join(",")
            )
        } else if self.config != want.config {
            format!(
                "holds a SAC run with config {}, but this run has {}",
                self.config, want.config
            )
        } else if self.seed != want.seed {
            format!(
                "holds a SAC run with seed {}, but this run has {}",
                self.seed, want.seed
            )
        } else {
            return Ok(());
        };
        anyhow::bail!(
            "{}: {why}. Rerun with that run's --contexts, --seed and --sac-* flags to resume \
             or extend it, or delete the file to start over",
            path.display()
        )
    }
}

/// SAC experts for every context of `job` without a finished expert of `job.steps` env
/// steps, trained together on `b`, then evaluated and written one by one. Every
/// `checkpoint_every` env steps (and at the end) the whole training state (networks,
/// optimisers, replay buffers, observation statistics) is written to
/// `DIR/sac.train.safetensors` (one context: `DIR/<dynamics>/<goal>.sac.train.safetensors`), and
/// training goes on with a fresh episode in every env; a rerun resumes from the file, and a
/// rerun with a larger `--steps` extends the finished run. Runs that resume at a checkpoint
/// continue bit-identically.
pub fn train_sac<B: Backend>(
    b: &B,
    job: &ExpertJob,
    config: SacConfig,
    checkpoint_every: u64,
    progress: &mut dyn ExpertProgress,
) -> anyhow::Result<()> {
    anyhow::ensure!(checkpoint_every > 0, "--checkpoint-every must be positive");
    let mut todo: Vec<&Context> = Vec::new();
    for c in &job.contexts {
        match trained_steps(job, c)? {
            Some(n) if n >= job.steps => progress.line(&format!(
                "{}: done already ({n} env steps); delete {} to redo",
                c.name,
                outputs(&job.out, &job.table, c).demo.display()
            )),
            _ => todo.push(c),
        }
    }
    if todo.is_empty() {
        return Ok(());
    }
    // The contexts trained together: a state file's, when one exists (a run interrupted
    // while its experts were written has fewer unfinished contexts than it trains), else the
    // unfinished ones.
    let state = sac_state_path(&job.out, &job.table, &job.contexts);
    let saved = if state.is_file() {
        let ck = Checkpoint::load(&state)?;
        let key = RunKey::read(&ck)?;
        key.check(&todo, &config, job.seed, &state)?;
        Some((ck, key))
    } else {
        None
    };
    let train: Vec<&Context> = match &saved {
        Some((_, key)) => key
            .contexts
            .iter()
            .map(|n| job.table.find(n))
            .collect::<Result<_, _>>()?,
        None => todo.clone(),
    };
    let key = RunKey::new(&train, &config, job.seed);
    let seeds: Vec<u64> = train.iter().map(|c| context_seed(job.seed, c)).collect();
    let envs = train
        .iter()
        .zip(&seeds)
        .map(|(c, &s)| Env::for_context(&job.table, c, job.model.clone(), s))
        .collect::<Result<Vec<_>, _>>()?;
    let mut trainer = SacTrainer::new(b, config, envs, &seeds, 0)?;
    if let Some((ck, _)) = &saved {
        trainer.load_state(b, ck, "sac.")?;
        progress.line(&format!(
            "resuming the SAC run of {} context(s) at {} env steps from {}",
            train.len(),
            trainer.env_loop.timesteps,
            state.display()
        ));
    }
    let total = job.steps as usize;
    progress.line(&format!(
        "SAC on {} for {} context(s) x {} env steps",
        b.name(),
        train.len(),
        job.steps
    ));
    progress.start(None, job.steps, trainer.env_loop.timesteps as u64);
    while trainer.env_loop.timesteps < total {
        if trainer.env_loop.timesteps > 0 {
            // every chunk after a checkpoint starts here, resumed or not (as `train`'s epochs)
            trainer.restart_episodes(restart_seed(job.seed, trainer.env_loop.timesteps))?;
        }
        let every = checkpoint_every as usize;
        let next = ((trainer.env_loop.timesteps / every + 1) * every).min(total);
        trainer.train(
            b,
            next - trainer.env_loop.timesteps,
            &mut GroundTruth,
            &mut |t| report(t, progress),
        )?;
        let mut ck = Checkpoint::default();
        key.write(&mut ck);
        let replay = trainer.save_state(b, &mut ck, "sac.")?;
        ck.save_with(&state, &replay)?;
    }
    progress.finish();
    for (m, c) in train.iter().enumerate() {
        if !todo.iter().any(|t| t.name == c.name) {
            continue; // written before an interruption
        }
        let policy = trainer.policy(b, m)?;
        let act = |obs: &[f64], a: &mut [f32]| policy.act(obs, a);
        let expert = Trained {
            act: &act,
            checkpoint: policy.to_checkpoint(),
            trainer: Trainer::Sac,
            train_env_steps: trainer.env_loop.timesteps as u64,
            seed: seeds[m],
        };
        evaluate_and_write(job, c, expert, progress)?;
    }
    Ok(())
}

/// The progress bar after an env step: every 1000 steps, each context's last episode return
/// and the batch's mean rewards.
fn report<B: Backend>(t: &SacTrainer<B>, progress: &mut dyn ExpertProgress) {
    let status = t.env_loop.timesteps.is_multiple_of(1000).then(|| {
        let last: Vec<String> = t
            .env_loop
            .episodes
            .iter()
            .map(|e| {
                e.last()
                    .map_or("-".into(), |e| format!("{:.0}", e.ground_truth_return))
            })
            .collect();
        let r = &t.env_loop.last_rewards;
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
        format!(
            "last returns {} | batch reward: train {:.3}, ground truth {:.3}",
            last.join(" "),
            mean(&r.train_reward),
            mean(&r.ground_truth_reward)
        )
    });
    progress.advance(t.env_loop.timesteps as u64, status);
}
