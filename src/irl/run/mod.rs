//! The epoch loop of every method (Algorithm 1's shape: the method's reward-learning phase,
//! then K_policy SAC updates per context on the relabelled reward, then evaluation), with a
//! run directory that survives interruption:
//!
//! ```text
//! <run>/config.toml        the resolved TrainConfig
//! <run>/run.toml           method, env, demo directory and its digest, contexts file
//! <run>/metrics.jsonl|csv  one row per (epoch, context)
//! <run>/tensorboard/       the same rows as TensorBoard scalars
//! <run>/summary.md         target-context table of the last epoch (paper Table 1 style)
//! <run>/timings.csv        wall and CPU seconds by phase per epoch
//! <run>/provenance.jsonl   the build, device, threads and CPU of every start and resume
//! <run>/lock               held by the process writing the run ([`crate::irl::run::lock`])
//! <run>/checkpoints/state.safetensors   everything needed to resume (after each epoch)
//! <run>/checkpoints/reward.safetensors  the method's reward model, state normaliser
//! <run>/checkpoints/policies/<dynamics>/<goal>.policy.safetensors   (loadable by `eval`)
//! <run>/checkpoints/history/epoch-NNNN/<dynamics>/<goal>.policy.safetensors   every epoch's
//!                          policies, for the learning curve under the final reward
//!                          (`reward-check`)
//! ```
//!
//! Each epoch restarts every env's episode from a seed derived from (seed, epoch) and the
//! method draws its batches from an RNG seeded the same way, so resuming from the checkpoint
//! of epoch e reproduces the uninterrupted run bit for bit on the CPU backend. The loop knows
//! the method only through [`RewardModel`].

mod dir;
mod learner;
pub mod lock;
mod oracle;
pub mod provenance;
mod record;
pub mod summary;
pub mod td3;
mod trained_reward;

pub use dir::{
    context_table, epoch_dir, policy_path, read_run, RunSpec, DEFAULT_ORACLE_CACHE, HISTORY, STATE,
    TIMINGS, TIMINGS_HEADER,
};
pub use oracle::train_oracle;
pub use trained_reward::{load_reward, TrainedReward};

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::algo::phase_times::PhaseTimes;
use crate::algo::sac::{GroundTruth, RewardSource, SacConfig, SacPolicy, SacTrainer};
use crate::data::checkpoint::Checkpoint;
use crate::data::demos::{demo_path, load_dir};
use crate::data::write_atomic;
use crate::engine::clock::{share_words, Stamp};
use crate::engine::Backend;
use crate::envs::{ContextTable, Env};
use crate::irl::config::{apply_demo_outliers, RewardKind, TrainConfig};
use crate::irl::eval::metrics::{read_rows, write_all, MetricsRow};
use crate::irl::eval::probe::{markdown as probe_markdown, probe};
use crate::irl::eval::scores::{find_oracle, oracle_key, random_returns, Oracle};
use crate::irl::eval::{evaluate, ContextEval, LearnedScorer};
use crate::irl::learned_reward::LearnedReward;
use crate::irl::method::{ensure_method, EpochData, Losses, Method, RewardModel, METHOD_META};
use crate::irl::protocol::contexts::context_ids;
use crate::irl::protocol::{seeds, ExpertPool};
use crate::irl::registry;

use dir::{checked_demos_digest, remove_unfinished};
use learner::{policy_agent, Learner};
use lock::RunLock;
use summary::markdown;
use td3::Td3Trainer;
use trained_reward::save_norm;

/// Progress callbacks (the CLI draws bars; tests stay quiet).
pub trait Progress {
    fn epoch_start(&mut self, _epoch: usize, _epochs: usize, _policy_steps: usize) {}
    fn policy_step(&mut self) {}
    fn epoch_end(&mut self, _line: &str) {}
}

/// No output.
pub struct Quiet;
impl Progress for Quiet {}

/// Everything a training run holds.
struct State<'a, B: Backend> {
    b: &'a B,
    dir: PathBuf,
    config: TrainConfig,
    table: ContextTable,
    pool: ExpertPool,
    demos: Vec<crate::data::demos::DemoSet>,
    expert_returns: Vec<f64>,
    /// Uniform-random policy's return per context, and the oracle of this protocol if cached.
    random_returns: Vec<f64>,
    oracle: Option<Oracle>,
    oracle_file: Option<PathBuf>,
    ctx_ids: Vec<(u32, u32)>,
    method: Method,
    model: Box<dyn RewardModel<B> + 'a>,
    trainer: Learner<B>,
    rows: Vec<MetricsRow>,
    wall_before: f64,
    device: String,
}

/// Starts a new run in `dir` (which must not hold a run yet) and trains it to the end.
pub fn train_new<B: Backend>(
    b: &B,
    dir: &Path,
    spec: &RunSpec,
    config: &TrainConfig,
    progress: &mut dyn Progress,
) -> anyhow::Result<String> {
    if dir.join("run.toml").exists() {
        anyhow::bail!(
            "{} already holds a run; continue it with `--resume {}` or choose another --out",
            dir.display(),
            dir.display()
        );
    }
    let created = !dir.exists();
    std::fs::create_dir_all(dir.join("checkpoints/policies"))
        .map_err(|e| anyhow::anyhow!("cannot create the run directory {}: {e}", dir.display()))?;
    // held to the end; refused before anything is written or cleaned up
    let _lock = RunLock::acquire(dir)?;
    if dir.join("run.toml").exists() {
        anyhow::bail!(
            "{} already holds a run (another process started it just now); continue it with `--resume {}`",
            dir.display(),
            dir.display()
        );
    }
    let result = State::new(b, dir, spec, config).and_then(|mut st| {
        let spec = RunSpec {
            demos_sha256: Some(checked_demos_digest(spec, &st.table)?),
            ..spec.clone()
        };
        write_atomic(&dir.join("config.toml"), config.to_toml().as_bytes())?;
        write_atomic(&dir.join("run.toml"), toml::to_string(&spec)?.as_bytes())?;
        st.run(1, progress)
    });
    result.map_err(|e| {
        if dir.join(STATE).exists() {
            // a checkpoint exists: keep the run for `--resume`
            return e.context(format!(
                "the run stopped; its last checkpoint is kept: continue with `--resume {}`",
                dir.display()
            ));
        }
        match remove_unfinished(dir, created) {
            Ok(()) => e.context(format!(
                "the run failed before its first checkpoint; removed what it wrote in {}, so the same command can run again",
                dir.display()
            )),
            Err(rm) => e.context(format!(
                "the run failed before its first checkpoint, and cleaning {} failed too ({rm}); delete it by hand",
                dir.display()
            )),
        }
    })
}

/// Continues the run in `dir` from its last checkpoint; `epochs` may extend it.
pub fn resume<B: Backend>(
    b: &B,
    dir: &Path,
    epochs: Option<usize>,
    progress: &mut dyn Progress,
) -> anyhow::Result<String> {
    let (spec, mut config) = read_run(dir)?;
    let _lock = RunLock::acquire(dir)?;
    if let Some(e) = epochs {
        config.run.epochs = e;
        write_atomic(&dir.join("config.toml"), config.to_toml().as_bytes())?;
    }
    let mut st = State::new(b, dir, &spec, &config)?;
    checked_demos_digest(&spec, &st.table)
        .map_err(|e| e.context(format!("cannot resume {}", dir.display())))?;
    let path = dir.join(STATE);
    if !path.exists() {
        // interrupted before the first epoch finished: start over
        return st.run(1, progress);
    }
    let ck = Checkpoint::load_verified(&path)?;
    ensure_method(&ck, spec.method)?;
    let done: usize = ck.get_meta("epoch")?.parse()?;
    st.model.load(b, &ck)?;
    st.trainer.load_state(b, &ck)?;
    st.wall_before = ck.get_meta("wall_s")?.parse()?;
    st.rows = read_rows(&dir.join("metrics.jsonl"))?
        .into_iter()
        .filter(|r| r.epoch <= done)
        .collect();
    write_all(dir, &st.rows, st.model.loss_names())?;
    if done >= config.run.epochs {
        return st.final_summary();
    }
    st.run(done + 1, progress)
}

impl<'a, B: Backend> State<'a, B> {
    fn new(b: &'a B, dir: &Path, spec: &RunSpec, config: &TrainConfig) -> anyhow::Result<Self> {
        let (kind, table) = context_table(spec)?;
        let mut demos = load_dir(&spec.demos, &table).map_err(|e| {
            anyhow::anyhow!("{e}\n(the demo directory must hold `<dynamics>/<goal>.npz` for every context of {}; make them with `contrairl-gpu expert --env {}`)", kind.gym_id(), spec.env)
        })?;
        for (d, c) in demos.iter().zip(&table.contexts) {
            anyhow::ensure!(
                d.context.name == c.name,
                "{}: holds context {}, expected {}",
                demo_path(&spec.demos, &table, c).display(),
                d.context.name,
                c.name
            );
        }
        apply_demo_outliers(&mut demos, &config.run)?;
        let mut pool = ExpertPool::build(
            &table,
            &demos,
            config.run.target_states(),
            config.run.source_trajectories,
        )?;
        let seed = config.run.seed;
        let noisy = crate::irl::protocol::label_noise::corrupt(
            &mut pool,
            &table,
            config.run.label_noise,
            config.run.label_noise_into,
            seed,
        )?;
        if noisy.dynamics + noisy.goal > 0 {
            tracing::info!(
                "label noise {}: {} dynamics and {} goal labels of {} expert states corrupted",
                config.run.label_noise,
                noisy.dynamics,
                noisy.goal,
                noisy.states
            );
        }
        let mut model = registry::build(spec.method, b, config, &table, Some(&pool))?;
        let env_model = Env::load_model(kind)?;
        let envs = table
            .contexts
            .iter()
            .map(|c| Env::for_context(&table, c, env_model.clone(), seeds::env_seed(seed, c.id)))
            .collect::<Result<Vec<_>, _>>()?;
        let agent_seeds: Vec<u64> = table
            .contexts
            .iter()
            .map(|c| seeds::agent_seed(seed, c.id))
            .collect();
        let method = spec.method;
        let trainer = if let Some(agent) = model.policy_agent() {
            anyhow::ensure!(
                config.run.reward != RewardKind::GroundTruth,
                "run.reward = ground-truth trains SAC on the env reward; {} learns no reward for SAC (run the oracle with another method)",
                method.title()
            );
            anyhow::ensure!(
                config.run.reward_shift == 0.0,
                "run.reward_shift = {} shifts a learned reward for SAC; {}'s TD3 learner trains on its own objective, not a reward: leave it 0",
                config.run.reward_shift,
                method.title()
            );
            // the agent's own batch (`sfm.batch`), the rest of SAC's schedule as every method's
            let sac = SacConfig {
                batch_size: agent.batch_size(),
                ..config.sac()
            };
            Learner::Td3(Box::new(Td3Trainer::new(
                sac,
                agent.action_noise(),
                envs,
                &agent_seeds,
                config.run.threads,
            )?))
        } else {
            Learner::Sac(Box::new(SacTrainer::new(
                b,
                config.sac(),
                envs,
                &agent_seeds,
                config.run.threads,
            )?))
        };
        let key = oracle_key(&spec.env, spec.contexts.as_deref(), config);
        let (oracle, oracle_file) = find_oracle(&spec.oracle_cache(), &key)?.unzip();
        Ok(State {
            random_returns: random_returns(&table)?,
            oracle,
            oracle_file,
            b,
            dir: dir.to_path_buf(),
            expert_returns: demos.iter().map(|d| d.mean_return()).collect(),
            ctx_ids: context_ids(&table),
            method: spec.method,
            config: config.clone(),
            table,
            pool,
            demos,
            model,
            trainer,
            rows: Vec::new(),
            wall_before: 0.0,
            device: b.name(),
        })
    }

    /// Epochs `first..=epochs` of Algorithm 1; returns the final summary markdown.
    fn run(&mut self, first: usize, progress: &mut dyn Progress) -> anyhow::Result<String> {
        let start = Instant::now();
        provenance::append(
            &self.dir,
            &provenance::Segment::now(first, &self.device, rayon::current_num_threads()),
        )?;
        let (seed, epochs) = (self.config.run.seed, self.config.run.epochs);
        let k_policy = self.config.policy.updates_per_epoch;
        for epoch in first..=epochs {
            let warmup = if epoch == 1 {
                self.config.policy.learning_starts
            } else {
                0
            };
            progress.epoch_start(epoch, epochs, warmup + k_policy);
            let epoch_start = Stamp::now();
            let mut times = PhaseTimes::default();
            self.trainer
                .restart_episodes(self.model.as_mut(), seeds::epoch_restart_seed(seed, epoch))?;
            let b = self.b;
            // fills the learner buffer with random-action states (SAC's learning_starts)
            self.timed_policy_steps(warmup, false, progress, &mut times)?;
            // the oracle (ground-truth reward) does not need the reward model trained
            let losses = if self.config.run.reward == RewardKind::GroundTruth {
                Losses::zero(self.model.loss_names())
            } else {
                let data = EpochData {
                    epoch,
                    seed,
                    pool: &self.pool,
                    buffers: &self.trainer.env_loop().buffers,
                    contexts: &self.ctx_ids,
                };
                times.time("reward learning", || self.model.learn(b, &data))?
            };
            let truth = self.config.run.reward == RewardKind::GroundTruth;
            self.timed_policy_steps(k_policy, truth, progress, &mut times)?;
            let evals = times.time("evaluate", || self.evaluate())?;
            let wall = self.wall_before + start.elapsed().as_secs_f64();
            let line = times.time("record", || self.record(epoch, &evals, &losses, wall))?;
            times.time("checkpoint", || self.checkpoint(epoch, wall))?;
            let threads = rayon::current_num_threads();
            let spent = self.write_timings(epoch, times, epoch_start, threads)?;
            let share = spent.share(threads).unwrap_or(1.0);
            progress.epoch_end(&format!("{line} · {}", share_words(share, threads)));
        }
        self.final_summary()
    }

    /// [`Self::policy_steps`] with its time by phase added to `times`: SAC's own phases
    /// (acting, env step, replay, relabel, update), or one `policy steps` phase for TD3.
    fn timed_policy_steps(
        &mut self,
        n: usize,
        ground_truth: bool,
        progress: &mut dyn Progress,
        times: &mut PhaseTimes,
    ) -> anyhow::Result<()> {
        let start = Stamp::now();
        self.policy_steps(n, ground_truth, progress)?;
        match &mut self.trainer {
            Learner::Sac(t) => times.merge(std::mem::take(&mut t.env_loop.times)),
            Learner::Td3(_) => times.add("policy steps", start),
        }
        Ok(())
    }

    /// `n` env steps of every agent, SAC on the learned reward (the env's with
    /// `ground_truth`) or SFM's TD3 learner on its own features.
    fn policy_steps(
        &mut self,
        n: usize,
        ground_truth: bool,
        progress: &mut dyn Progress,
    ) -> anyhow::Result<()> {
        let b = self.b;
        match &mut self.trainer {
            Learner::Sac(t) => {
                let mut learned = LearnedReward::new(
                    b,
                    self.model.as_mut(),
                    &self.pool.norm,
                    &self.ctx_ids,
                    self.config.run.relabel_cache,
                    self.config.run.reward_shift,
                );
                let mut truth = GroundTruth;
                let reward: &mut dyn RewardSource = if ground_truth {
                    &mut truth
                } else {
                    &mut learned
                };
                for _ in 0..n {
                    t.step(b, reward)?;
                    progress.policy_step();
                }
            }
            Learner::Td3(t) => {
                let agent = policy_agent(self.model.as_mut())?;
                for _ in 0..n {
                    t.step(b, agent, &self.pool.norm, &self.ctx_ids)?;
                    progress.policy_step();
                }
            }
        }
        Ok(())
    }

    fn policies(&mut self) -> anyhow::Result<Vec<SacPolicy>> {
        (0..self.trainer.env_loop().models())
            .map(|m| self.trainer.policy(self.b, self.model.as_mut(), m))
            .collect()
    }

    /// The summary of the last epoch plus the reward probe, written to `summary.md` and
    /// `probe.jsonl`.
    fn final_summary(&mut self) -> anyhow::Result<String> {
        let policies = self.policies()?;
        let mut scorer = LearnedScorer {
            b: self.b,
            model: self.model.as_mut(),
            norm: &self.pool.norm,
            table: &self.table,
        };
        let episodes = probe(
            &mut scorer,
            &self.demos,
            &policies,
            4,
            self.config.run.eval_episodes.max(2),
            seeds::probe_seed(self.config.run.seed),
        )?;
        let mut jsonl = String::new();
        for e in &episodes {
            jsonl.push_str(&serde_json::to_string(e)?);
            jsonl.push('\n');
        }
        write_atomic(&self.dir.join("probe.jsonl"), jsonl.as_bytes())?;
        let md =
            self.summary() + &probe_markdown(&episodes, &self.table, self.config.run.reward_shift);
        write_atomic(&self.dir.join("summary.md"), md.as_bytes())?;
        Ok(md)
    }

    fn summary(&self) -> String {
        let md = markdown(
            self.method.title(),
            &self.table.env.to_string(),
            &self.device,
            &self.rows,
            self.config.run.score_epochs,
            self.config.run.eval_episodes,
            self.oracle.as_ref(),
        );
        match &self.oracle_file {
            Some(f) => md + &format!("\nOracle: `{}`.\n", f.display()),
            None => md,
        }
    }

    fn evaluate(&mut self) -> anyhow::Result<Vec<ContextEval>> {
        let policies = self.policies()?;
        let mut scorer = LearnedScorer {
            b: self.b,
            model: self.model.as_mut(),
            norm: &self.pool.norm,
            table: &self.table,
        };
        evaluate(
            &mut scorer,
            &self.table.contexts,
            &policies,
            &self.expert_returns,
            self.config.run.eval_episodes,
            seeds::eval_seed(self.config.run.seed),
            self.config.run.reward_shift,
        )
    }

    /// Writes the epoch's checkpoints: the reward and the policies first, the training state
    /// last — it is the commit point ([`STATE`]): a kill before it leaves the previous epoch's
    /// state, and resuming recomputes this epoch and rewrites the rest.
    fn checkpoint(&mut self, epoch: usize, wall: f64) -> anyhow::Result<()> {
        let b = self.b;
        let mut reward = Checkpoint::default();
        self.model.save(b, &mut reward)?;
        reward.meta(METHOD_META, self.method);
        save_norm(&mut reward, &self.pool.norm);
        reward.meta("env", self.table.env);
        reward.meta("epoch", epoch);
        let ck_dir = self.dir.join("checkpoints");
        reward.save(&ck_dir.join("reward.safetensors"))?;
        let history = dir::epoch_dir(&self.dir, epoch);
        let policies = self.policies()?;
        for (c, policy) in self.table.contexts.iter().zip(policies) {
            let mut ck = policy.to_checkpoint();
            ck.meta("env", self.table.env);
            ck.meta("context", &c.name);
            ck.meta("epoch", epoch);
            for dir in [&ck_dir.join("policies"), &history] {
                let path = dir::policy_path(dir, &self.table, c);
                if let Some(p) = path.parent() {
                    std::fs::create_dir_all(p)?;
                }
                ck.save(&path)?;
            }
        }
        let mut state = reward;
        let replay = self.trainer.save_state(b, &mut state)?;
        state.meta("wall_s", wall);
        state.save_with(&self.dir.join(STATE), &replay)?;
        Ok(())
    }
}
