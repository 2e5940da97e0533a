//! SFM, the paper's non-adversarial baseline (Jain et al., ICLR 2025, arXiv 2411.07007;
//! `arnavkj1995/SFM@acd1979`), in the ConTraIRL setting of `docs/methods.md`: shared,
//! adversarially learned base features φ(s; c) with the joint-context hyper input layer,
//! and by `sfm.actor` either the project's SAC on the implied reward ŵᵀφ(s) of the mean
//! features' gap (the default) or SFM's own per-context twin SF critics ψ_k(s, a) and
//! deterministic TD3 actors batched over the M contexts, expert SFs from the demos (targets
//! from their subset), the SF-gap actor objective and the implied reward (ψ^E − ψ̃^π)ᵀφ(s).
//!
//! - [`config`]: the hyperparameters (paper table "SFM") and their validation.
//! - [`ops`]: host pieces: target smoothing, twin-mean TD target, expert SF, EMA, reward.
//! - [`features`]: φ and its BCE discriminator head.
//! - [`learner`]: the TD3-style actors and SF critics.
//! - [`model`]: SFM as a [`crate::irl::method::RewardModel`] (features phase, expert SFs or
//!   mean features, implied reward) and, under `td3`, the
//!   [`crate::irl::method::PolicyAgent`] the run loop's TD3 learner drives (its env loop and
//!   replay are the run loop's TD3 learner).

pub mod config;
pub mod features;
pub mod learner;
pub mod model;
pub mod ops;

pub use config::{SfmActor, SfmConfig};
pub use model::Sfm;
