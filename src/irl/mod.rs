//! Inverse RL on the paper's protocol (Sec. 3–5): the method interface, the methods, and what
//! they share (data protocol, run loop, evaluation, probe, inspection, metrics, summary).
//!
//! - [`method`]: the [`method::RewardModel`] trait every method implements, and [`method::Method`].
//! - [`contrairl`]: ConTraIRL — dual encoders, L_total (Eq. 10), phase centroids (Eq. 4–5), reward Eq. 3.
//! - [`c_airl`]: C-AIRL — context-conditioned AIRL-ME (the paper's baseline).
//! - [`trairl`]: TraIRL — VAE abstraction, WGAN-GP critic, f-IRL reward (the paper's baseline).
//! - [`sfm`]: SFM — successor feature matching (the paper's baseline): its features, ops and learner.
//! - [`config`]: the `train` configuration and its presets (`assets/presets/`).
//! - [`expert_data`]: source trajectories and the fixed target-context subsets, normalised.
//! - [`label_noise`]: `run.label_noise`, corrupted factor labels of the expert pool.
//! - [`reward`]: a method's learned reward as a SAC [`crate::algo::sac::RewardSource`].
//! - [`eval`]: ground-truth and learned returns, normalised scores, Pearson r.
//! - [`probe`]: the learned reward on expert, random and learner episodes (reward quality).
//! - [`scores`]: oracle- and expert-normalised scores over the last epochs, per-context r.
//! - [`inspect`]: what the learned reward rewards: by phase, and across contexts.
//! - [`latent`]: latent maps of the abstractions (PCA) and what factor each space carries.
//! - [`metrics`], [`summary`]: the per-epoch rows (losses by name) and the run's markdown.
//! - [`run`]: the epoch loop, run directory, checkpoints and resume; [`run_lock`]: one writer per run.

pub mod c_airl;
pub mod config;
pub mod contrairl;
pub mod eval;
pub mod expert_data;
pub mod hindsight;
pub mod inspect;
pub mod label_noise;
pub mod latent;
pub mod method;
pub mod metrics;
pub mod probe;
pub mod reward;
pub mod run;
pub mod run_lock;
pub mod scores;
pub mod sfm;
pub mod slope;
pub mod summary;
pub mod trairl;
