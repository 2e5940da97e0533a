//! A trained reward loaded from a run directory for reuse (e.g. on other pairings, by
//! `reward-check` and `render`), and the state normaliser every reward checkpoint carries.

use std::path::Path;

use crate::data::checkpoint::{Checkpoint, Tensor};
use crate::engine::Backend;
use crate::envs::ContextTable;
use crate::irl::method::{ensure_method, RewardModel, RewardRows, RewardUse};
use crate::irl::protocol::StateNorm;
use crate::irl::registry;

use super::dir::{context_table, read_run, RunSpec};

pub(super) fn save_norm(ck: &mut Checkpoint, norm: &StateNorm) {
    ck.insert(
        "state_norm.mean",
        Tensor::f64(&[norm.mean.len()], norm.mean.clone()),
    );
    ck.insert(
        "state_norm.std",
        Tensor::f64(&[norm.std.len()], norm.std.clone()),
    );
}

/// A trained reward, loaded from a run directory for reuse (e.g. on other pairings).
pub struct TrainedReward<B: Backend + 'static> {
    pub model: Box<dyn RewardModel<B>>,
    pub norm: StateNorm,
    pub table: ContextTable,
    /// What the run trained on (method, env, demo directory, contexts file).
    pub spec: RunSpec,
    pub epoch: usize,
    /// `run.reward_shift`: what SAC got on top of the model's reward.
    pub shift: f32,
}

impl<B: Backend + 'static> TrainedReward<B> {
    /// The reward of being in raw states `(n, obs)` of `context` at phases `phase` (each row
    /// taken as s = s′, not terminal; ConTraIRL: R(s, d, g) of Eq. 3), as evaluation sees it.
    pub fn reward(
        &mut self,
        b: &B,
        context: &str,
        raw_states: &[f32],
        phase: &[f32],
    ) -> anyhow::Result<Vec<f32>> {
        let n = phase.len();
        self.reward_of_transitions(b, context, raw_states, raw_states, phase, &vec![false; n])
    }

    /// The reward of raw transitions `(s, s′)` (`(n, obs)` each) of `context`, with the phase
    /// ψ′ of s′ and whether the episode terminated at s′ (`(n,)` each): the rows SAC's
    /// batches are relabelled with, seen as evaluation sees them (statistics frozen), without
    /// `run.reward_shift`.
    pub fn reward_of_transitions(
        &mut self,
        b: &B,
        context: &str,
        raw_states: &[f32],
        raw_next_states: &[f32],
        next_phase: &[f32],
        terminated: &[bool],
    ) -> anyhow::Result<Vec<f32>> {
        let c = self.table.find(context)?.clone();
        let n = next_phase.len();
        let o = self.norm.mean.len();
        anyhow::ensure!(
            raw_states.len() == n * o && raw_next_states.len() == n * o && terminated.len() == n,
            "transitions of {n} rows need states and next states of {n} × {o} values and {n} termination flags (got {}, {} and {})",
            raw_states.len(),
            raw_next_states.len(),
            terminated.len()
        );
        let (mut x, mut x2) = (raw_states.to_vec(), raw_next_states.to_vec());
        self.norm.apply(&mut x);
        self.norm.apply(&mut x2);
        let rows = RewardRows {
            states: x,
            next_states: x2,
            context: vec![c.id as u32; n],
            dynamics: vec![c.dynamics as u32; n],
            goal: vec![c.goal as u32; n],
            next_phase: next_phase.to_vec(),
            terminated: terminated.to_vec(),
        };
        self.model.reward(b, &rows, RewardUse::Evaluate)
    }
}

/// Loads `<run>/checkpoints/reward.safetensors` with the run's config and context table; a
/// checkpoint of another method than the run's is refused.
pub fn load_reward<B: Backend + 'static>(b: &B, dir: &Path) -> anyhow::Result<TrainedReward<B>> {
    let (spec, config) = read_run(dir)?;
    let (kind, table) = context_table(&spec)?;
    let path = dir.join("checkpoints/reward.safetensors");
    anyhow::ensure!(
        path.is_file(),
        "{}: no checkpoints/reward.safetensors (train writes it after each epoch: the run has not finished one)",
        dir.display()
    );
    let ck = Checkpoint::load_verified(&path)?;
    ensure_method(&ck, spec.method)?;
    let mut model = registry::build(spec.method, b, &config, &table, None)?;
    model.load(b, &ck)?;
    let o = kind.obs_dim();
    let norm = StateNorm {
        mean: ck.tensor("state_norm.mean", &[o])?.to_vec(),
        std: ck.tensor("state_norm.std", &[o])?.to_vec(),
    };
    Ok(TrainedReward {
        model,
        norm,
        table,
        spec,
        epoch: ck.get_meta("epoch")?.parse()?,
        shift: config.run.reward_shift,
    })
}
