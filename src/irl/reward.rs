//! A method's learned reward plugged into SAC: every sampled batch is relabelled under the
//! model's current parameters (the off-policy-correct choice; `imitation`'s
//! `ReplayBufferRewardWrapper`), rows `(s, s′, context, d, g, ψ′, term)`; the ground truth
//! stays in the batch for logging only.

use crate::algo::sac::{RewardSource, SampledBatch};
use crate::engine::Backend;

use super::expert_data::StateNorm;
use super::method::{RewardModel, RewardRows, RewardUse};

/// A [`RewardModel`] as a [`RewardSource`] for M agents; agent m runs context m of the
/// table, `contexts[m]` = (dynamics id, goal id).
pub struct LearnedReward<'a, 'm, B: Backend> {
    pub backend: &'a B,
    pub model: &'a mut (dyn RewardModel<B> + 'm),
    pub norm: &'a StateNorm,
    pub contexts: &'a [(u32, u32)],
}

/// The rows of a SAC batch `(M, B)`: agent m's rows are context m's.
pub fn batch_rows(batch: &SampledBatch, norm: &StateNorm, contexts: &[(u32, u32)]) -> RewardRows {
    let rows = batch.models * batch.batch;
    let mut states = batch.obs.clone();
    let mut next_states = batch.next_obs.clone();
    norm.apply(&mut states);
    norm.apply(&mut next_states);
    let context: Vec<u32> = (0..rows).map(|i| (i / batch.batch) as u32).collect();
    RewardRows {
        states,
        next_states,
        dynamics: context.iter().map(|&c| contexts[c as usize].0).collect(),
        goal: context.iter().map(|&c| contexts[c as usize].1).collect(),
        context,
        next_phase: batch.next_phase.clone(),
        terminated: batch.terminated.clone(),
    }
}

impl<B: Backend> RewardSource for LearnedReward<'_, '_, B> {
    fn name(&self) -> &str {
        self.model.method().key()
    }

    fn relabel(&mut self, batch: &SampledBatch, out: &mut [f32]) -> anyhow::Result<()> {
        let rows = batch_rows(batch, self.norm, self.contexts);
        let r = self.model.reward(self.backend, &rows, RewardUse::Train)?;
        out.copy_from_slice(&r);
        Ok(())
    }
}
