//! The one interface every reward-learning method implements, and what the run loop hands it:
//! the reward-learning phase of an epoch on expert states and learner samples, the reward of
//! a batch of rows, save/load for a bit-exact resume, a name and its losses by metric name.
//! The run loop, evaluation, probe, inspection, metrics and summary know only this trait.

use serde::{Deserialize, Serialize};

use crate::algo::sac::obs_norm::ObsNorm;
use crate::algo::sac::replay::ReplayBuffer;
use crate::data::checkpoint::Checkpoint;
use crate::engine::nn::MlpSpec;
use crate::engine::Backend;
use crate::envs::ContextTable;
use crate::irl::protocol::expert_pool::{ExpertPool, StateNorm, TargetSubset};

/// Which reward-learning method a run trains (recorded in `<run>/run.toml`).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// ConTraIRL (the paper): factorised contrastive abstractions, reward of Eq. 3.
    #[default]
    Contrairl,
    /// C-AIRL, the paper's baseline: context-conditioned AIRL-ME,
    /// f = g(s; c) + γ(1 − term) h_c(s′) − h_c(s) (docs/methods.md).
    CAirl,
    /// TraIRL, the paper's transfer-IRL baseline: a VAE abstraction with a conditioned
    /// encoder and per-context decoders, a WGAN-GP critic and an f-IRL reward on it
    /// (docs/methods.md).
    Trairl,
    /// SFM, the paper's non-adversarial baseline: successor feature matching with shared
    /// adversarial base features, SAC on its implied reward or its own TD3-style actors
    /// (docs/methods.md).
    Sfm,
}

impl Method {
    /// The name in run.toml, checkpoints and `--method` (`contrairl`, `c-airl`, `trairl`,
    /// `sfm`).
    pub fn key(self) -> &'static str {
        match self {
            Method::Contrairl => "contrairl",
            Method::CAirl => "c-airl",
            Method::Trairl => "trairl",
            Method::Sfm => "sfm",
        }
    }

    /// The name in titles (`ConTraIRL`, `C-AIRL`, `TraIRL`, `SFM`).
    pub fn title(self) -> &'static str {
        match self {
            Method::Contrairl => "ConTraIRL",
            Method::CAirl => "C-AIRL",
            Method::Trairl => "TraIRL",
            Method::Sfm => "SFM",
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.key())
    }
}

impl std::str::FromStr for Method {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> anyhow::Result<Self> {
        match s {
            "contrairl" => Ok(Method::Contrairl),
            "c-airl" => Ok(Method::CAirl),
            "trairl" => Ok(Method::Trairl),
            "sfm" => Ok(Method::Sfm),
            _ => anyhow::bail!(
                "unknown method `{s}`; the methods are: contrairl, c-airl, trairl, sfm"
            ),
        }
    }
}

/// What a method's constructor is told of the run beside its own config section.
#[derive(Clone, Copy)]
pub struct MethodContext<'a> {
    /// The env's contexts, in table order (the method's groups).
    pub table: &'a ContextTable,
    /// The expert pool when training, to start from the expert data (ConTraIRL: the first
    /// phase centroids); `None` when loading a trained reward, whose checkpoint supplies
    /// that state.
    pub pool: Option<&'a ExpertPool>,
    /// `run.seed`.
    pub seed: u64,
    /// `run.target_subset`: which states of a target's trajectory the pool holds.
    pub target_subset: TargetSubset,
    /// SAC's batch per agent (`policy.batch_size`): an inference pass of every agent's batch
    /// has `policy_batch × contexts` rows.
    pub policy_batch: usize,
    /// SAC's discount γ (`policy.gamma`).
    pub gamma: f32,
}

impl MethodContext<'_> {
    /// Rows of one inference pass over every agent's SAC batch.
    pub fn infer_rows(&self) -> usize {
        self.policy_batch * self.table.contexts.len()
    }
}

/// The checkpoint metadata key naming the method that wrote a checkpoint.
pub const METHOD_META: &str = "method";

/// The method a checkpoint was written by; checkpoints from before the key existed are
/// ConTraIRL's.
pub fn checkpoint_method(ck: &Checkpoint) -> anyhow::Result<Method> {
    ck.metadata
        .get(METHOD_META)
        .map_or(Ok(Method::Contrairl), |m| m.parse())
}

/// Refuses a checkpoint at `path` written by another method than `expected`.
pub fn ensure_method(ck: &Checkpoint, expected: Method) -> anyhow::Result<()> {
    let found = checkpoint_method(ck)?;
    anyhow::ensure!(
        found == expected,
        "{}: written by method {found}, but the run is {expected}",
        ck.source.display()
    );
    Ok(())
}

/// A method's losses of one reward-learning phase (means over its updates): the total and
/// the parts, each under its metric name (a metrics column): the loss terms (`loss_…`) and
/// the readings that show whether the reward learner learns (C-AIRL's
/// `disc_accuracy_…`, SFM's `sf_gap`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Losses {
    pub total: f32,
    pub parts: Vec<(&'static str, f32)>,
}

impl Losses {
    /// All zero (a ground-truth run, which learns no reward), with the method's part names.
    pub fn zero(names: &[&'static str]) -> Self {
        Losses {
            total: 0.0,
            parts: names.iter().map(|&n| (n, 0.0)).collect(),
        }
    }
}

/// What the reward-learning phase of one epoch draws from.
pub struct EpochData<'a> {
    /// 1-based epoch (seeds the phase's batches, so a resumed epoch draws the same).
    pub epoch: usize,
    pub seed: u64,
    /// Normalised expert states of every context (the protocol's target subset included).
    pub pool: &'a ExpertPool,
    /// Each context's learner replay, in table order (raw states).
    pub buffers: &'a [ReplayBuffer],
    /// `(dynamics id, goal id)` of every context, in table order.
    pub contexts: &'a [(u32, u32)],
}

/// Transitions `s → s′` whose reward a model gives, `n` rows, states normalised with the
/// pool's [`StateNorm`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RewardRows {
    /// `(n, obs)`: s and s′.
    pub states: Vec<f32>,
    pub next_states: Vec<f32>,
    /// `(n,)`: context id (table index), its dynamics and goal ids.
    pub context: Vec<u32>,
    pub dynamics: Vec<u32>,
    pub goal: Vec<u32>,
    /// `(n,)`: phase ψ of s′.
    pub next_phase: Vec<f32>,
    /// `(n,)`: the episode terminated at s′ (a time-limit truncation is not a termination).
    pub terminated: Vec<bool>,
}

impl RewardRows {
    pub fn len(&self) -> usize {
        self.next_phase.len()
    }
    pub fn is_empty(&self) -> bool {
        self.next_phase.is_empty()
    }

    /// The `T` transitions of one trajectory `obs: (T+1, o)` (raw) in context `context` =
    /// `(id, dynamics, goal)`, at phases `next_phase: (T,)`; no termination inside it, the
    /// last one terminal when `terminated`.
    pub fn trajectory(
        obs: &[f32],
        obs_dim: usize,
        norm: &StateNorm,
        context: (u32, u32, u32),
        next_phase: Vec<f32>,
        terminated: bool,
    ) -> Self {
        let steps = next_phase.len();
        debug_assert_eq!(obs.len(), (steps + 1) * obs_dim);
        let mut states = obs[..steps * obs_dim].to_vec();
        let mut next_states = obs[obs_dim..].to_vec();
        norm.apply(&mut states);
        norm.apply(&mut next_states);
        let mut term = vec![false; steps];
        if let Some(last) = term.last_mut() {
            *last = terminated;
        }
        RewardRows {
            states,
            next_states,
            context: vec![context.0; steps],
            dynamics: vec![context.1; steps],
            goal: vec![context.2; steps],
            next_phase,
            terminated: term,
        }
    }
}

/// Why a reward is asked for: SAC's training batches may update statistics the reward
/// keeps (C-AIRL's running normaliser); evaluation and inspection see them frozen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RewardUse {
    Train,
    Evaluate,
}

/// One learned abstraction of a batch of states: `z: (n, latent)`, row `i` the embedding of
/// state `i` in its own context.
#[derive(Clone, Debug, PartialEq)]
pub struct Abstraction {
    /// Its name in tables and plots (`Φ_d`, `Φ_g`, `Φ`).
    pub name: &'static str,
    pub latent: usize,
    pub z: Vec<f32>,
}

/// A learned reward: trained once per epoch, asked for rewards by SAC and evaluation.
pub trait RewardModel<B: Backend> {
    fn method(&self) -> Method;

    /// Metric names of [`Losses::parts`], in metrics-column order (`loss_total` is first).
    fn loss_names(&self) -> &'static [&'static str];

    /// The reward-learning phase of an epoch (e.g. K_enc encoder updates and the centroid
    /// refresh of Algorithm 1): the mean losses.
    fn learn(&mut self, b: &B, data: &EpochData<'_>) -> anyhow::Result<Losses>;

    /// The reward `(n,)` of every row.
    fn reward(&mut self, b: &B, rows: &RewardRows, why: RewardUse) -> anyhow::Result<Vec<f32>>;

    /// Whether a row's training reward depends on that row and the parameters alone — not
    /// on the other rows of its batch nor on statistics SAC's batches update — so that it
    /// may be computed once per transition between two reward-learning phases
    /// (`run.relabel_cache`). `false` unless a method says so.
    fn reward_is_per_row(&self) -> bool {
        false
    }

    /// Everything a resume needs (parameters, optimiser moments, statistics).
    fn save(&self, b: &B, ck: &mut Checkpoint) -> anyhow::Result<()>;

    /// Restores what [`RewardModel::save`] wrote.
    fn load(&mut self, b: &B, ck: &Checkpoint) -> anyhow::Result<()>;

    /// The policy-owning agent of a method whose policies train on its own objective
    /// instead of SAC on a reward (SFM); `None` for every reward-for-SAC method.
    fn policy_agent(&mut self) -> Option<&mut dyn PolicyAgent<B>> {
        None
    }

    /// The method's state abstractions of normalised `states: (n, obs)`, row `i` in the
    /// context with `dynamics[i]` and `goal[i]` (ConTraIRL: Φ_d and Φ_g), for the latent maps
    /// of `reward-check`; empty for a method that learns none.
    fn abstractions(
        &mut self,
        _b: &B,
        _states: &[f32],
        _dynamics: &[u32],
        _goal: &[u32],
    ) -> anyhow::Result<Vec<Abstraction>> {
        Ok(Vec::new())
    }
}

/// A method that trains its own policies instead of handing SAC a reward (SFM's TD3-style
/// actors on its successor features): what the run loop's TD3 learner needs from it — acting,
/// one update on a replay batch, and the deterministic policy of an agent for evaluation.
pub trait PolicyAgent<B: Backend> {
    /// `π_k(s)` `(M, act)` of one pool-normalised state per agent `(M, obs)`.
    fn act(&mut self, b: &B, states: &[f32]) -> anyhow::Result<Vec<f32>>;
    /// One SF (and every `policy_delay`-th, actor) update on `rows` (pool-normalised, agent
    /// m's rows are context m's) with `actions: (M, B, act)`; returns the implied reward of
    /// every row `(M · B,)`.
    fn update(&mut self, b: &B, rows: &RewardRows, actions: &[f32]) -> anyhow::Result<Vec<f32>>;
    /// Agent `m`'s deterministic actor as a [`SacPolicy`](crate::algo::sac::SacPolicy)
    /// network: `(spec, params, obs_norm)` with `tanh(mean)` = π_m(s).
    fn policy(&self, b: &B, m: usize) -> anyhow::Result<(MlpSpec, Vec<f32>, ObsNorm)>;
    /// Re-seeds its noise draws at each epoch start (resumable).
    fn reseed(&mut self, seed: u64);
    /// σ of the Gaussian exploration noise on its actions while it collects experience.
    fn action_noise(&self) -> f32;
    /// Rows per agent of each update's replay batch.
    fn batch_size(&self) -> usize;
}
