//! The epoch loop of every method (Algorithm 1's shape: the method's reward-learning phase,
//! then K_policy SAC updates per context on the relabelled reward, then evaluation), with a
//! run directory that survives interruption:
//!
//! ```text
//! <run>/config.toml        the resolved TrainConfig
//! <run>/run.toml           method, env, demo directory and its digest, contexts file
//! <run>/metrics.jsonl|csv  one row per (epoch, context)
//! <run>/summary.md         target-context table of the last epoch (paper Table 1 style)
//! <run>/lock               held by the process writing the run ([`super::run_lock`])
//! <run>/checkpoints/state.safetensors   everything needed to resume (after each epoch)
//! <run>/checkpoints/reward.safetensors  the method's reward model, state normaliser
//! <run>/checkpoints/policies/<dynamics>/<goal>.policy.safetensors   (loadable by `eval`)
//! <run>/checkpoints/history/epoch-NNNN/<dynamics>/<goal>.policy.safetensors   every epoch's
//!                          policies, for the learning curve under the final reward
//!                          (`reward-check`, [`super::hindsight`])
//! ```
//!
//! Each epoch restarts every env's episode from a seed derived from (seed, epoch) and the
//! method draws its batches from an RNG seeded the same way, so resuming from the checkpoint
//! of epoch e reproduces the uninterrupted run bit for bit on the CPU backend. The loop knows
//! the method only through [`RewardModel`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;

use serde::{Deserialize, Serialize};

use crate::algo::phase_times::PhaseTimes;
use crate::algo::sac::replay::ReplayBuffer;
use crate::algo::sac::trainer::RewardLog;
use crate::algo::sac::{GroundTruth, RewardSource, SacPolicy, SacTrainer};
use crate::data::checkpoint::{Borrowed, Checkpoint, Tensor};
use crate::data::demos::{demo_path, load_dir};
use crate::engine::Backend;
use crate::envs::{ContextTable, Env, EnvKind};

use super::config::{RewardKind, TrainConfig};
use super::eval::{evaluate, pearson, ContextEval};
use super::expert_data::{apply_demo_outliers, ExpertPool, StateNorm, TargetStates};
use super::method::{
    ensure_method, EpochData, Losses, Method, RewardModel, RewardRows, RewardUse, METHOD_META,
};
use super::metrics::{read_rows, write_all, write_atomic, MetricsRow};
use super::probe::{markdown as probe_markdown, probe};
use super::reward::LearnedReward;
use super::run_lock::{RunLock, LOCK_FILE};
use super::scores::{
    find_oracle, last_epochs_mean, load_oracle, normalize, oracle_dir, oracle_key, random_returns,
    Oracle,
};
use super::sfm::{SfAgent, Td3Trainer};
use super::summary::markdown;

/// What a run trains on, stored in `<run>/run.toml`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    /// The reward-learning method (runs from before methods existed are ConTraIRL's).
    #[serde(default)]
    pub method: Method,
    pub env: String,
    pub demos: PathBuf,
    /// A context table file, when not the built-in one.
    pub contexts: Option<PathBuf>,
    /// Where oracle runs are cached ([`super::scores`]); default [`DEFAULT_ORACLE_CACHE`].
    #[serde(default)]
    pub oracle_cache: Option<PathBuf>,
    /// SHA-256 of the demo files ([`crate::data::demos::digest`]), recorded when the run
    /// starts and checked on resume; `None` in runs from before it was recorded.
    #[serde(default)]
    pub demos_sha256: Option<String>,
}

/// The oracle cache when a run names none (relative to the working directory).
pub const DEFAULT_ORACLE_CACHE: &str = "runs/oracle";

impl RunSpec {
    pub fn oracle_cache(&self) -> PathBuf {
        self.oracle_cache
            .clone()
            .unwrap_or_else(|| PathBuf::from(DEFAULT_ORACLE_CACHE))
    }
}

/// Progress callbacks (the CLI draws bars; tests stay quiet).
pub trait Progress {
    fn epoch_start(&mut self, _epoch: usize, _epochs: usize, _policy_steps: usize) {}
    fn policy_step(&mut self) {}
    fn epoch_end(&mut self, _line: &str) {}
}

/// No output.
pub struct Quiet;
impl Progress for Quiet {}

fn mix(seed: u64, k: u64) -> u64 {
    (seed ^ 0x51ED_270B_2DAA_8F6D)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(k.wrapping_mul(0xD6E8_FEB8_6659_FD93))
}

/// `(dynamics id, goal id)` of every context of `table`, in table order.
pub fn context_ids(table: &ContextTable) -> Vec<(u32, u32)> {
    table
        .contexts
        .iter()
        .map(|c| (c.dynamics as u32, c.goal as u32))
        .collect()
}

/// The `run.toml` and `config.toml` of a run directory.
pub fn read_run(dir: &Path) -> anyhow::Result<(RunSpec, TrainConfig)> {
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name)).map_err(|e| {
            anyhow::anyhow!(
                "{}: not a run directory (cannot read {name}: {e})",
                dir.display()
            )
        })
    };
    let spec: RunSpec = toml::from_str(&read("run.toml")?)
        .map_err(|e| anyhow::anyhow!("{}/run.toml: {e}", dir.display()))?;
    let config = TrainConfig::parse(
        &read("config.toml")?,
        &format!("{}/config.toml", dir.display()),
    )?;
    Ok((spec, config))
}

/// Loads the table of a run.
pub fn context_table(spec: &RunSpec) -> anyhow::Result<(EnvKind, ContextTable)> {
    let kind: EnvKind = spec.env.parse()?;
    let table = match &spec.contexts {
        Some(p) => ContextTable::from_file(p)?,
        None => ContextTable::builtin(kind)?,
    };
    anyhow::ensure!(
        table.env == kind,
        "the context table is for {}, not {}",
        table.env.gym_id(),
        kind.gym_id()
    );
    Ok((kind, table))
}

/// Reset seed of the evaluation episodes of every epoch of a run with seed `run_seed` (the
/// same each epoch, so epochs are compared on the same start states).
pub fn eval_seed(run_seed: u64) -> u64 {
    mix(run_seed, 777)
}

/// The policy learner the loop drives (issue 11 part 1): SAC on the method's relabelled
/// reward, or, for SFM, its TD3-style actors and SF critics, which train on the model's own
/// successor features (the networks live in the model; this holds the envs and replay).
enum Learner<B: Backend> {
    Sac(Box<SacTrainer<B>>),
    Td3(Box<Td3Trainer>),
}

/// SFM's agent in `model`, or why a TD3 learner has none.
fn sf_agent<B: Backend>(model: &mut dyn RewardModel<B>) -> anyhow::Result<&mut dyn SfAgent<B>> {
    let method = model.method();
    model
        .sf_agent()
        .ok_or_else(|| anyhow::anyhow!("method {method} has no SF agent for the TD3 learner"))
}

impl<B: Backend> Learner<B> {
    fn models(&self) -> usize {
        match self {
            Learner::Sac(t) => t.models(),
            Learner::Td3(t) => t.models(),
        }
    }

    fn buffers(&self) -> &[ReplayBuffer] {
        match self {
            Learner::Sac(t) => &t.buffers,
            Learner::Td3(t) => &t.buffers,
        }
    }

    fn timesteps(&self) -> usize {
        match self {
            Learner::Sac(t) => t.timesteps,
            Learner::Td3(t) => t.timesteps,
        }
    }

    fn last_rewards(&self) -> &RewardLog {
        match self {
            Learner::Sac(t) => &t.last_rewards,
            Learner::Td3(t) => &t.last_rewards,
        }
    }

    fn restart_episodes(
        &mut self,
        model: &mut dyn RewardModel<B>,
        seed: u64,
    ) -> anyhow::Result<()> {
        match self {
            Learner::Sac(t) => t.restart_episodes(seed),
            Learner::Td3(t) => t.restart_episodes(sf_agent(model)?, seed),
        }
    }

    fn policy(&self, b: &B, model: &mut dyn RewardModel<B>, m: usize) -> anyhow::Result<SacPolicy> {
        match self {
            Learner::Sac(t) => t.policy(b, m),
            Learner::Td3(t) => t.policy(b, sf_agent(model)?, m),
        }
    }

    /// SAC's state under `sac.`, the TD3 learner's replay under `td3.` (its networks are in
    /// the model's part of the checkpoint); the replay buffers come back borrowed.
    fn save_state<'a>(&'a self, b: &B, ck: &mut Checkpoint) -> anyhow::Result<Vec<Borrowed<'a>>> {
        match self {
            Learner::Sac(t) => t.save_state(b, ck, "sac."),
            Learner::Td3(t) => Ok(t.save_state(ck, "td3.")),
        }
    }

    fn load_state(&mut self, b: &B, ck: &Checkpoint, path: &Path) -> anyhow::Result<()> {
        match self {
            Learner::Sac(t) => t.load_state(b, ck, path, "sac."),
            Learner::Td3(t) => t.load_state(ck, path, "td3."),
        }
    }
}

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

/// The digest of the run's demo files, checked against the one `spec` records (if any).
fn checked_demos_digest(spec: &RunSpec, table: &ContextTable) -> anyhow::Result<String> {
    let found = crate::data::demos::digest(&spec.demos, table)?;
    if let Some(recorded) = &spec.demos_sha256 {
        anyhow::ensure!(
            *recorded == found,
            "the demo files in {} changed since the run started (run.toml records demos_sha256 = {recorded}, the files now hash to {found}); restore the demos the run was made with, or start a new run",
            spec.demos.display()
        );
    }
    Ok(found)
}

/// `checkpoints/state.safetensors`: written last in every epoch, so it is the commit point of
/// the epoch — a run directory holds a finished epoch exactly when its state file says so.
const STATE: &str = "checkpoints/state.safetensors";
/// Wall time by phase per epoch (`State::write_timings`).
pub const TIMINGS: &str = "timings.csv";

/// The files `train_new` writes, removed after a failure before the first checkpoint; the
/// directory itself too when `train_new` created it and nothing else is in it.
fn remove_unfinished(dir: &Path, created: bool) -> std::io::Result<()> {
    for f in [
        "config.toml",
        "run.toml",
        "metrics.jsonl",
        "metrics.csv",
        "summary.md",
        "probe.jsonl",
        LOCK_FILE,
    ] {
        match std::fs::remove_file(dir.join(f)) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
            _ => {}
        }
    }
    match std::fs::remove_dir_all(dir.join("checkpoints")) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
        _ => {}
    }
    if created && std::fs::read_dir(dir)?.next().is_none() {
        std::fs::remove_dir(dir)?;
    }
    Ok(())
}

/// The oracle of the protocol `(spec, config)`: SAC on the ground-truth reward with the same
/// env, contexts, epochs, seed, evaluation and SAC settings, trained once into the oracle
/// cache (`<cache>/<key>/`, resumed if interrupted) and reused by every method and ablation
/// with that protocol. Returns it with the directory it lives in.
pub fn train_oracle<B: Backend>(
    b: &B,
    spec: &RunSpec,
    config: &TrainConfig,
    progress: &mut dyn Progress,
) -> anyhow::Result<(Oracle, PathBuf)> {
    let mut config = config.clone();
    config.run.reward = RewardKind::GroundTruth;
    // the oracle trains on the env's reward, which is never shifted
    config.run.reward_shift = 0.0;
    // the same oracle run whichever method asks for it (its reward model is never trained)
    let spec = &RunSpec {
        method: Method::Contrairl,
        ..spec.clone()
    };
    let key = oracle_key(&spec.env, spec.contexts.as_deref(), &config);
    let cache = spec.oracle_cache();
    let dir = oracle_dir(&cache, &key);
    if let Some(o) = load_oracle(&cache, &key)? {
        return Ok((o, dir));
    }
    if dir.join("run.toml").exists() {
        resume(b, &dir, None, progress)?;
    } else {
        train_new(b, &dir, spec, &config, progress)?;
    }
    let rows = read_rows(&dir.join("metrics.jsonl"))?;
    let oracle = Oracle {
        key,
        env: spec.env.clone(),
        epochs: config.run.epochs,
        score_epochs: config.run.score_epochs,
        returns: last_epochs_mean(&rows, config.run.score_epochs),
    };
    write_atomic(
        &dir.join("oracle.json"),
        serde_json::to_string_pretty(&oracle)?.as_bytes(),
    )?;
    Ok((oracle, dir))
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
    ensure_method(&ck, &path, spec.method)?;
    let done: usize = ck.get_meta(&path, "epoch")?.parse()?;
    st.model.load(b, &ck, &path)?;
    st.trainer.load_state(b, &ck, &path)?;
    st.wall_before = ck.get_meta(&path, "wall_s")?.parse()?;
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
            TargetStates::of(&config.run),
            config.run.source_trajectories,
        )?;
        let seed = config.run.seed;
        let noisy = super::label_noise::corrupt(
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
        let model = spec.method.build(b, config, &table, Some(&pool))?;
        let env_model = Env::load_model(kind)?;
        let envs = table
            .contexts
            .iter()
            .map(|c| Env::for_context(&table, c, env_model.clone(), mix(seed, c.id as u64)))
            .collect::<Result<Vec<_>, _>>()?;
        let seeds: Vec<u64> = table
            .contexts
            .iter()
            .map(|c| mix(seed ^ 0x5AC, c.id as u64))
            .collect();
        let trainer = if spec.method == Method::Sfm {
            anyhow::ensure!(
                config.run.reward != RewardKind::GroundTruth,
                "run.reward = ground-truth trains SAC on the env reward; SFM learns no reward for SAC (run the oracle with another method)"
            );
            anyhow::ensure!(
                config.run.reward_shift == 0.0,
                "run.reward_shift = {} shifts a learned reward for SAC; SFM's TD3 learner trains on its successor features, not a reward: leave it 0",
                config.run.reward_shift
            );
            let noise = config.sfm.clone().unwrap_or_default().action_noise;
            Learner::Td3(Box::new(Td3Trainer::new(
                config.sac(),
                noise,
                envs,
                &seeds,
                config.run.threads,
            )?))
        } else {
            Learner::Sac(Box::new(SacTrainer::new(
                b,
                config.sac(),
                envs,
                &seeds,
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
        let (seed, epochs) = (self.config.run.seed, self.config.run.epochs);
        let k_policy = self.config.policy.updates_per_epoch;
        for epoch in first..=epochs {
            let warmup = if epoch == 1 {
                self.config.policy.learning_starts
            } else {
                0
            };
            progress.epoch_start(epoch, epochs, warmup + k_policy);
            let epoch_start = Instant::now();
            let mut times = PhaseTimes::default();
            self.trainer
                .restart_episodes(self.model.as_mut(), mix(seed, 1_000_000 + epoch as u64))?;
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
                    buffers: self.trainer.buffers(),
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
            self.write_timings(epoch, times, epoch_start)?;
            progress.epoch_end(&line);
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
        let start = Instant::now();
        self.policy_steps(n, ground_truth, progress)?;
        match &mut self.trainer {
            Learner::Sac(t) => times.merge(std::mem::take(&mut t.times)),
            Learner::Td3(_) => times.add("policy steps", start),
        }
        Ok(())
    }

    /// Appends the epoch's time by phase to `timings.csv` (`epoch,phase,seconds`; `other`
    /// is the epoch's wall time outside the named phases). Written after the checkpoint, so
    /// only committed epochs have rows; not part of the run's results (wall times differ from
    /// run to run).
    fn write_timings(
        &self,
        epoch: usize,
        mut times: PhaseTimes,
        epoch_start: Instant,
    ) -> anyhow::Result<()> {
        use std::io::Write;
        let path = self.dir.join(TIMINGS);
        let new = !path.exists();
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("writing {}", path.display()))?;
        let total = epoch_start.elapsed().as_secs_f64();
        let other = (total - times.total()).max(0.0);
        let mut text = String::new();
        if new {
            text.push_str("epoch,phase,seconds\n");
        }
        for (phase, secs) in times.take() {
            text.push_str(&format!("{epoch},{phase},{secs:.6}\n"));
        }
        text.push_str(&format!(
            "{epoch},other,{other:.6}\n{epoch},epoch,{total:.6}\n"
        ));
        f.write_all(text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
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
                let agent = sf_agent(self.model.as_mut())?;
                for _ in 0..n {
                    t.step(b, agent, &self.pool.norm, &self.ctx_ids)?;
                    progress.policy_step();
                }
            }
        }
        Ok(())
    }

    fn policies(&mut self) -> anyhow::Result<Vec<SacPolicy>> {
        (0..self.trainer.models())
            .map(|m| self.trainer.policy(self.b, self.model.as_mut(), m))
            .collect()
    }

    /// The summary of the last epoch plus the reward probe, written to `summary.md` and
    /// `probe.jsonl`.
    fn final_summary(&mut self) -> anyhow::Result<String> {
        let policies = self.policies()?;
        let episodes = probe(
            self.b,
            self.model.as_mut(),
            &self.pool.norm,
            &self.table,
            &self.demos,
            &policies,
            4,
            self.config.run.eval_episodes.max(2),
            mix(self.config.run.seed, 4242),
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
        evaluate(
            self.b,
            self.model.as_mut(),
            &self.pool.norm,
            &self.table,
            &self.table.contexts,
            &policies,
            &self.expert_returns,
            self.config.run.eval_episodes,
            eval_seed(self.config.run.seed),
            self.config.run.reward_shift,
        )
    }

    /// Appends this epoch's rows, rewrites metrics and summary; returns the one-line report.
    fn record(
        &mut self,
        epoch: usize,
        evals: &[ContextEval],
        losses: &Losses,
        wall: f64,
    ) -> anyhow::Result<String> {
        let (x, y): (Vec<f64>, Vec<f64>) = evals
            .iter()
            .flat_map(|e| {
                e.learned_returns
                    .iter()
                    .copied()
                    .zip(e.ground_truth_returns.iter().copied())
            })
            .unzip();
        let r_epoch = pearson(&x, &y);
        let rewards = self.trainer.last_rewards().clone();
        for (m, e) in evals.iter().enumerate() {
            let (gt, gt_std) = e.ground_truth();
            let (lr, lr_std) = e.learned();
            let s = e.normalized_score();
            let random = self.random_returns[m];
            let oracle = self
                .oracle
                .as_ref()
                .and_then(|o| o.returns.get(&e.context).copied());
            self.rows.push(MetricsRow {
                random_return: random,
                oracle_return: oracle,
                oracle_normalized_score: oracle.and_then(|o| normalize(gt, random, o)),
                epoch,
                context: e.context.clone(),
                split: e.split.clone(),
                env_steps: self.trainer.timesteps(),
                wall_s: wall,
                ground_truth_return: gt,
                ground_truth_return_std: gt_std,
                learned_return: lr,
                learned_return_std: lr_std,
                episode_length: Some(e.episode_length()),
                expert_return: e.expert_return,
                normalized_score: s.is_finite().then_some(s),
                train_reward: rewards.train_reward.get(m).copied().unwrap_or(f32::NAN) as f64,
                train_reward_ground_truth: rewards
                    .ground_truth_reward
                    .get(m)
                    .copied()
                    .unwrap_or(f32::NAN) as f64,
                loss_total: losses.total as f64,
                losses: losses
                    .parts
                    .iter()
                    .map(|&(n, v)| (n.to_string(), v as f64))
                    .collect(),
                pearson_r_epoch: r_epoch,
            });
        }
        write_all(&self.dir, &self.rows, self.model.loss_names())?;
        write_atomic(&self.dir.join("summary.md"), self.summary().as_bytes())?;
        let this_epoch: Vec<MetricsRow> = self
            .rows
            .iter()
            .filter(|r| r.epoch == epoch)
            .cloned()
            .collect();
        let mean = |split: &str, f: &dyn Fn(&MetricsRow) -> Option<f64>| {
            let v: Vec<f64> = this_epoch
                .iter()
                .filter(|r| r.split == split)
                .filter_map(f)
                .collect();
            if v.is_empty() {
                "n/a".to_string()
            } else {
                let (m, s) = crate::algo::episodes::mean_std(&v);
                format!("{m:.3} ± {s:.3}")
            }
        };
        let oracle_part = if self.oracle.is_some() {
            format!(
                "oracle-normalised targets {}, sources {}; ",
                mean("target", &|r| r.oracle_normalized_score),
                mean("source", &|r| r.oracle_normalized_score)
            )
        } else {
            String::new()
        };
        Ok(format!(
            "epoch {epoch}/{}: {oracle_part}expert-normalised targets {}, sources {}; r = {}; L_total {:.4}; {} steps/context; {wall:.0} s",
            self.config.run.epochs,
            mean("target", &|r| r.normalized_score),
            mean("source", &|r| r.normalized_score),
            r_epoch.map(|r| format!("{r:.3}")).unwrap_or_else(|| "n/a".into()),
            losses.total,
            self.trainer.timesteps(),
        ))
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
        let history = super::hindsight::epoch_dir(&self.dir, epoch);
        let policies = self.policies()?;
        for (c, policy) in self.table.contexts.iter().zip(policies) {
            let mut ck = policy.to_checkpoint();
            ck.meta("env", self.table.env);
            ck.meta("context", &c.name);
            ck.meta("epoch", epoch);
            for dir in [&ck_dir.join("policies"), &history] {
                let path = super::hindsight::policy_path(dir, &self.table, c);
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

fn save_norm(ck: &mut Checkpoint, norm: &StateNorm) {
    ck.insert(
        "state_norm.mean",
        Tensor::f64(&[norm.mean.len()], norm.mean.clone()),
    );
    ck.insert(
        "state_norm.std",
        Tensor::f64(&[norm.std.len()], norm.std.clone()),
    );
}

/// A trained reward, loaded from a run directory for reuse (e.g. on other pairings).
pub struct TrainedReward<B: Backend + 'static> {
    pub model: Box<dyn RewardModel<B>>,
    pub norm: StateNorm,
    pub table: ContextTable,
    /// What the run trained on (method, env, demo directory, contexts file).
    pub spec: RunSpec,
    pub epoch: usize,
}

impl<B: Backend + 'static> TrainedReward<B> {
    /// The reward of being in raw states `(n, obs)` of `context` at phases `phase` (each row
    /// taken as s = s′, not terminal; ConTraIRL: R(s, d, g) of Eq. 3), as evaluation sees it.
    pub fn reward(
        &mut self,
        b: &B,
        context: &str,
        raw_states: &[f32],
        phase: &[f32],
    ) -> anyhow::Result<Vec<f32>> {
        let c = self.table.find(context)?.clone();
        let mut x = raw_states.to_vec();
        self.norm.apply(&mut x);
        let n = phase.len();
        let rows = RewardRows {
            states: x.clone(),
            next_states: x,
            context: vec![c.id as u32; n],
            dynamics: vec![c.dynamics as u32; n],
            goal: vec![c.goal as u32; n],
            next_phase: phase.to_vec(),
            terminated: vec![false; n],
        };
        self.model.reward(b, &rows, RewardUse::Evaluate)
    }
}

/// Loads `<run>/checkpoints/reward.safetensors` with the run's config and context table; a
/// checkpoint of another method than the run's is refused.
pub fn load_reward<B: Backend + 'static>(b: &B, dir: &Path) -> anyhow::Result<TrainedReward<B>> {
    let (spec, config) = read_run(dir)?;
    let (kind, table) = context_table(&spec)?;
    let path = dir.join("checkpoints/reward.safetensors");
    anyhow::ensure!(
        path.is_file(),
        "{}: no checkpoints/reward.safetensors (train writes it after each epoch: the run has not finished one)",
        dir.display()
    );
    let ck = Checkpoint::load_verified(&path)?;
    ensure_method(&ck, &path, spec.method)?;
    let mut model = spec.method.build(b, &config, &table, None)?;
    model.load(b, &ck, &path)?;
    let o = kind.obs_dim();
    let norm = StateNorm {
        mean: ck.tensor(&path, "state_norm.mean", &[o])?.to_vec(),
        std: ck.tensor(&path, "state_norm.std", &[o])?.to_vec(),
    };
    Ok(TrainedReward {
        model,
        norm,
        table,
        spec,
        epoch: ck.get_meta(&path, "epoch")?.parse()?,
    })
}
