//! Soft Actor-Critic with Stable-Baselines3's semantics (Haarnoja et al. 2018,
//! arXiv:1812.05905; SB3 `SAC`), for M agents (one per context) trained in one batched update
//! on the engine.
//!
//! - [`config`]: hyperparameters (the paper's table, SB3 defaults elsewhere).
//! - [`replay`]: per-agent replay buffers, termination stored apart from truncation.
//! - [`update`]: the update itself, top to bottom in [`Sac::update`]; `entropy`: its α.
//! - [`reward`]: where the training reward comes from (ground truth or a learned model).
//! - [`env_loop`]: the env side of an off-policy loop (M envs into M replay buffers, the
//!   warm-up, the training schedule, episode logs), shared with SFM's TD3-style learner.
//! - [`trainer`]: SAC's loop on it (the stochastic policy, OU noise, observation statistics,
//!   the updates).
//! - [`state`]: checkpoints of the whole training state (resume).
//! - [`policy`], [`obs_norm`]: the deterministic host policy and SB3 `VecNormalize` statistics.

pub mod config;
mod entropy;
pub mod env_loop;
pub mod obs_norm;
pub mod policy;
pub mod replay;
pub mod reward;
pub mod state;
pub mod trainer;
pub mod update;

pub use config::SacConfig;
pub use env_loop::{EnvLoop, EpisodeLog, RewardLog};
pub use policy::SacPolicy;
pub use replay::{ReplayBuffer, SampledBatch, Transition};
pub use reward::{GroundTruth, RewardSource};
pub use trainer::SacTrainer;
pub use update::{Sac, UpdateStats};
