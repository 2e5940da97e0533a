//! ConTraIRL end to end (paper Sec. 3–5, Algorithm 1).
//!
//! - [`config`]: the `train` configuration and its presets (`assets/presets/`).
//! - [`expert_data`]: source trajectories and the fixed target-context prefixes, normalised.
//! - [`centroids`]: phase-binned expert abstraction buffers (Eq. 7–8).
//! - [`model`]: the dual encoders, L_total = L_E − L_L (Eq. 10) and the reward (Eq. 6).
//! - [`reward`]: the learned reward as a SAC [`crate::algo::sac::RewardSource`].
//! - [`eval`]: ground-truth and learned returns, normalised scores, Pearson r.
//! - [`probe`]: the learned reward on expert, random and learner episodes (reward quality).
//! - [`scores`]: oracle- and expert-normalised scores over the last epochs, per-context r.
//! - [`inspect`]: what the learned reward rewards: by phase, and across contexts.
//! - [`run`]: the training loop, run directory, checkpoints and resume.

pub mod centroids;
pub mod config;
pub mod eval;
pub mod expert_data;
pub mod inspect;
pub mod metrics;
pub mod model;
pub mod probe;
pub mod reward;
pub mod run;
pub mod scores;
pub mod slope;
pub mod summary;
