//! Recording whole episodes of a deterministic policy: evaluation returns and demo trajectories.

use crate::data::demos::Trajectory;
use crate::envs::{Env, EnvError};
use rayon::prelude::*;

/// Runs `episodes` episodes of `act` (obs → action), episode k reset with seed `seed + k`,
/// in parallel; returns the trajectories in episode order.
pub fn record(
    make_env: &(dyn Fn(u64) -> Result<Env, EnvError> + Sync),
    act: &(dyn Fn(&[f64], &mut [f32]) + Sync),
    episodes: usize,
    seed: u64,
) -> Result<Vec<Trajectory>, EnvError> {
    (0..episodes as u64)
        .into_par_iter()
        .map(|k| {
            let mut env = make_env(seed.wrapping_add(k))?;
            let ad = env.kind().action_dim();
            let mut tr = Trajectory {
                obs: Vec::new(),
                actions: Vec::new(),
                rewards: Vec::new(),
            };
            let mut action = vec![0.0f32; ad];
            tr.obs.extend(env.obs().iter().map(|&x| x as f32));
            loop {
                act(env.obs(), &mut action);
                let out = env.step(&action)?;
                tr.actions.extend_from_slice(&action);
                tr.rewards.push(out.reward);
                tr.obs.extend(env.obs().iter().map(|&x| x as f32));
                if out.terminated || out.truncated {
                    break;
                }
            }
            Ok(tr)
        })
        .collect()
}

/// Mean and (population) standard deviation.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len().max(1) as f64;
    let mean = xs.iter().sum::<f64>() / n;
    (
        mean,
        (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt(),
    )
}
