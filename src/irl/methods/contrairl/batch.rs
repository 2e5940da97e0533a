//! The states of an encoder update: N expert rows drawn from the pool as `encoder.sampling`
//! says, N learner rows from the contexts' replays, and the optional instance noise.

use rand_chacha::ChaCha8Rng;

use crate::irl::protocol::expert_pool::ExpertPool;
use crate::irl::protocol::instance_noise::add_instance_noise;

use super::config::Sampling;

/// The states of one encoder update: N expert rows then N learner rows.
#[derive(Clone, Debug, Default)]
pub struct EncoderBatch {
    /// `(2N, obs)`, normalised.
    pub states: Vec<f32>,
    /// `(2N,)` dynamics and goal ids of every row.
    pub dynamics: Vec<u32>,
    pub goal: Vec<u32>,
    /// `(2N,)` phases ψ.
    pub phase: Vec<f32>,
}

/// `(context m, rng, obs, phase)`: appends one raw learner state of context m and its phase.
pub type LearnerSampler<'a> = dyn FnMut(usize, &mut ChaCha8Rng, &mut Vec<f32>, &mut Vec<f32>) + 'a;

/// Draws one encoder batch: N expert states from the pool (as `sampling` says) and N learner
/// states, learner row `i` from context `i mod M` via `learner(context, rng)` → (raw state,
/// phase).
pub fn sample_batch(
    pool: &ExpertPool,
    n: usize,
    sampling: Sampling,
    rng: &mut ChaCha8Rng,
    learner_contexts: &[(u32, u32)],
    learner: &mut LearnerSampler<'_>,
) -> EncoderBatch {
    let o = pool.obs_dim;
    let mut batch = EncoderBatch::default();
    let rows = match sampling {
        Sampling::Pooled => pool.sample(rng, n),
        Sampling::Balanced => pool.sample_balanced(rng, n),
    };
    for i in rows {
        batch
            .states
            .extend_from_slice(&pool.states[i * o..(i + 1) * o]);
        batch.dynamics.push(pool.dynamics[i]);
        batch.goal.push(pool.goal[i]);
        batch.phase.push(pool.phase[i]);
    }
    let mut raw = Vec::with_capacity(n * o);
    let m = learner_contexts.len();
    for i in 0..n {
        let k = i % m;
        learner(k, rng, &mut raw, &mut batch.phase);
        batch.dynamics.push(learner_contexts[k].0);
        batch.goal.push(learner_contexts[k].1);
    }
    pool.norm.apply(&mut raw);
    batch.states.extend_from_slice(&raw);
    batch
}

/// Adds instance noise `N(0, sigma²)` to every normalised state of `batch` (no draws at
/// `sigma = 0`, so runs without noise keep their RNG stream).
pub fn add_state_noise(batch: &mut EncoderBatch, sigma: f32, rng: &mut ChaCha8Rng) {
    add_instance_noise(&mut batch.states, sigma, rng);
}
