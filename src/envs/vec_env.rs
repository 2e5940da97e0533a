//! `VecEnv`: many envs (e.g. one per context) stepped together on a thread pool.
//!
//! Each env owns its RNG, so results for a given seed do not depend on the thread count.
//! Episodes that end are reset automatically; the observation that ended them is kept in
//! `VecStep::final_obs` (SB3's `terminal_observation`), needed to bootstrap truncations.

use super::{Env, EnvError, StepOutcome};
use rayon::prelude::*;

/// Results of one vectorized step, for N envs.
#[derive(Clone, Debug, Default)]
pub struct VecStep {
    /// Outcome per env, shape (N,).
    pub outcomes: Vec<StepOutcome>,
    /// Observation that ended an episode (before the automatic reset), per env.
    pub final_obs: Vec<Option<Vec<f64>>>,
}

/// One env's outcome and, if its episode ended, the observation that ended it.
type EnvStep = (StepOutcome, Option<Vec<f64>>);

/// N environments stepped in parallel.
pub struct VecEnv {
    envs: Vec<Env>,
    pool: rayon::ThreadPool,
    obs_dim: usize,
    act_dim: usize,
}

impl VecEnv {
    /// Wraps `envs` (all of one kind) with a pool of `threads` workers (0 = all cores).
    pub fn new(envs: Vec<Env>, threads: usize) -> Result<Self, EnvError> {
        let first = envs.first().expect("VecEnv needs at least one env");
        let (obs_dim, act_dim) = (first.kind().obs_dim(), first.kind().action_dim());
        assert!(
            envs.iter().all(|e| e.kind() == first.kind()),
            "VecEnv envs must share one kind"
        );
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("failed to start the env thread pool");
        Ok(VecEnv {
            envs,
            pool,
            obs_dim,
            act_dim,
        })
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }
    pub fn env_mut(&mut self, k: usize) -> &mut Env {
        &mut self.envs[k]
    }
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Current observations, shape (N, obs_dim) row-major, written into `out`.
    pub fn observations(&self, out: &mut Vec<f64>) {
        out.clear();
        for e in &self.envs {
            out.extend_from_slice(e.obs());
        }
    }

    /// Steps every env with its row of `actions` (shape (N, act_dim) row-major).
    pub fn step(&mut self, actions: &[f32]) -> Result<VecStep, EnvError> {
        let (n, a) = (self.envs.len(), self.act_dim);
        if actions.len() != n * a {
            return Err(EnvError::ActionShape {
                env: self.envs[0].kind(),
                got: actions.len(),
                want: n * a,
            });
        }
        let results: Vec<Result<EnvStep, EnvError>> = self.pool.install(|| {
            self.envs
                .par_iter_mut()
                .zip(actions.par_chunks(a))
                .map(|(env, act)| {
                    let out = env.step(act)?;
                    let final_obs = if out.terminated || out.truncated {
                        let last = env.obs().to_vec();
                        env.reset()?;
                        Some(last)
                    } else {
                        None
                    };
                    Ok((out, final_obs))
                })
                .collect()
        });
        let mut step = VecStep {
            outcomes: Vec::with_capacity(n),
            final_obs: Vec::with_capacity(n),
        };
        for r in results {
            let (o, f) = r?;
            step.outcomes.push(o);
            step.final_obs.push(f);
        }
        Ok(step)
    }

    /// Resets every env.
    pub fn reset_all(&mut self) -> Result<(), EnvError> {
        for e in &mut self.envs {
            e.reset()?;
        }
        Ok(())
    }
}
