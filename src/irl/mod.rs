//! Inverse RL on the paper's protocol (Sec. 3–5), in layers; each imports only those above it
//! in this list (`tests/layers.rs` holds the rule):
//!
//! - [`protocol`]: the data every method reads — expert pool, state normalisation, target
//!   subsets, demo outliers, factor-label noise, context ids and descriptors, seed streams.
//! - [`method`]: the one interface every method implements ([`method::RewardModel`], the
//!   policy-owning [`method::PolicyAgent`]) and [`method::Method`], the methods' names.
//! - [`learned_reward`]: a method's learned reward as a SAC [`crate::algo::sac::RewardSource`].
//! - [`methods`]: one folder per method, each with its own config section.
//! - [`config`]: the `train` configuration, composed of the shared sections and the methods'.
//! - [`registry`]: the one place that builds a method from its name.
//! - [`eval`]: evaluation, the reward probe, per-epoch metrics and scores.
//! - [`run`]: the epoch loop, its learners, run directory, checkpoints and resume.
//! - [`inspect`]: what a trained reward rewards (`reward-check`'s analyses).

pub mod protocol;

pub mod method;

pub mod learned_reward;

pub mod methods;

pub mod config;

pub mod registry;

pub mod eval;

pub mod run;

pub mod inspect;
