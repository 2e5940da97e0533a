//! The data every method reads, and nothing of any method: the expert pool and its state
//! normalisation with the target contexts' fixed subsets, demo outliers, factor-label noise,
//! the contexts' ids and descriptors, instance noise, and the run's seed streams.
//!
//! - [`expert_pool`]: source trajectories and the target subsets, normalised (paper Sec. 5).
//! - [`label_noise`]: `run.label_noise`, corrupted factor labels of the expert pool.
//! - [`contexts`]: `(dynamics, goal)` ids in table order and descriptor rows.
//! - [`instance_noise`]: Gaussian noise on a reward learner's batch states.
//! - [`seeds`]: every seed stream by name.

pub mod contexts;
pub mod expert_pool;
pub mod instance_noise;
pub mod label_noise;
pub mod seeds;

pub use expert_pool::{phase_of_step, ExpertPool, StateNorm, TargetStates, TargetSubset};
