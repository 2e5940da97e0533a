//! Environments: Gymnasium-v5-exact MuJoCo locomotion tasks, their factorized contexts
//! (dynamics × goal, paper Appendix tables) and vectorized stepping.

mod assets;
mod context;
mod env;
mod kind;
pub mod reference;
mod task;
mod vec_env;

pub use context::{Context, ContextError, ContextTable, DynamicsFactor, GoalFactor, Split};
pub use env::{Env, EnvError, StepOutcome};
pub use kind::{EnvKind, UnknownEnv};
pub use task::{RewardTerms, Task};
pub use vec_env::{VecEnv, VecStep};

/// Gymnasium's `TimeLimit` for every env here: an episode is truncated after this many steps.
pub const MAX_EPISODE_STEPS: usize = 1000;
