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
    record_each(make_env, episodes, seed, &|_| Box::new(|o, a| act(o, a)))
}

/// Runs `episodes` episodes of a uniform-random policy (actions ~ U[−1, 1]), in parallel;
/// episode k is reset with seed `seed + k` and draws its actions from its own RNG seeded from
/// the same number, so the result does not depend on how episodes meet the threads.
pub fn record_uniform(
    make_env: &(dyn Fn(u64) -> Result<Env, EnvError> + Sync),
    episodes: usize,
    seed: u64,
) -> Result<Vec<Trajectory>, EnvError> {
    use rand::{Rng, SeedableRng};
    record_each(make_env, episodes, seed, &|s| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s ^ 0x0A11_D0E5);
        Box::new(move |_, a| a.iter_mut().for_each(|v| *v = rng.gen_range(-1.0..1.0)))
    })
}

/// Runs `episodes` episodes of `act` where each step's action is, with probability
/// `random_share`, uniform in [−1, 1] instead (an ε-mixture of a policy with the uniform one);
/// episode k is reset with seed `seed + k` and draws its coins and actions from its own RNG.
pub fn record_mixed(
    make_env: &(dyn Fn(u64) -> Result<Env, EnvError> + Sync),
    act: &(dyn Fn(&[f64], &mut [f32]) + Sync),
    random_share: f64,
    episodes: usize,
    seed: u64,
) -> Result<Vec<Trajectory>, EnvError> {
    use rand::{Rng, SeedableRng};
    record_each(make_env, episodes, seed, &|s| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s ^ 0x5107_E000);
        Box::new(move |o, a| {
            if rng.gen_bool(random_share) {
                a.iter_mut().for_each(|v| *v = rng.gen_range(-1.0..1.0));
            } else {
                act(o, a);
            }
        })
    })
}

/// An episode's policy, made for its reset seed.
type EpisodePolicy<'a> = Box<dyn FnMut(&[f64], &mut [f32]) + 'a>;

/// Episodes `k = 0..episodes` in parallel, each reset with seed `seed + k` and acting with
/// `policy_for(seed + k)`; in episode order.
fn record_each<'a>(
    make_env: &(dyn Fn(u64) -> Result<Env, EnvError> + Sync),
    episodes: usize,
    seed: u64,
    policy_for: &(dyn Fn(u64) -> EpisodePolicy<'a> + Sync),
) -> Result<Vec<Trajectory>, EnvError> {
    (0..episodes as u64)
        .into_par_iter()
        .map(|k| {
            let s = seed.wrapping_add(k);
            let mut env = make_env(s)?;
            one_episode(&mut env, &mut *policy_for(s))
        })
        .collect()
}

/// One episode of `act` from the env's current state to its end.
fn one_episode(
    env: &mut Env,
    act: &mut dyn FnMut(&[f64], &mut [f32]),
) -> Result<Trajectory, EnvError> {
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
            return Ok(tr);
        }
    }
}
