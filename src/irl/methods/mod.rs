//! The reward-learning methods, one folder each, each with its own `config.rs`: siblings that
//! import none of each other, the shared config, the registry, the loop or evaluation.
//!
//! - [`contrairl`]: ConTraIRL — dual encoders, L_total (Eq. 10), phase centroids (Eq. 4–5),
//!   reward Eq. 3.
//! - [`c_airl`]: C-AIRL — context-conditioned AIRL-ME (the paper's baseline).
//! - [`trairl`]: TraIRL — VAE abstraction, WGAN-GP critic, f-IRL reward (the paper's baseline).
//! - [`sfm`]: SFM — successor feature matching (the paper's baseline).

pub mod c_airl;
pub mod contrairl;
pub mod sfm;
pub mod trairl;
