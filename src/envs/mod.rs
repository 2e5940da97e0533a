//! Environments: Gymnasium-v5-exact MuJoCo locomotion tasks, their factorized contexts
//! (dynamics × goal, paper Appendix tables) and vectorized stepping.

mod assets;
mod context;
mod env;
mod kind;
mod task;
mod vec_env;

pub use context::{Context, ContextError, ContextTable, DynamicsFactor, GoalFactor, Split};
pub use env::{Env, EnvError, StepOutcome};
pub use kind::{EnvKind, UnknownEnv};
pub use task::{RewardTerms, Task};
pub use vec_env::{VecEnv, VecStep};

/// Gymnasium's `TimeLimit` for every env here: an episode is truncated after this many steps.
pub const MAX_EPISODE_STEPS: usize = 1000;

/// The relative temporal phase ψ of the state reached after `t` steps: ψ = t / T with T the
/// time limit ([`MAX_EPISODE_STEPS`]) — the paper's "normalized timestep t/T" with T the
/// trajectory horizon. The one definition used by the demo files, the replay, the expert
/// pool and evaluation; an episode that terminates early simply ends at a phase below 1.
pub fn phase_of_step(t: usize) -> f32 {
    t as f32 / MAX_EPISODE_STEPS as f32
}
