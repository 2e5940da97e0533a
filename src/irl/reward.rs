//! The learned reward plugged into SAC: every sampled batch is relabelled with
//! R(s', d, g) of Eq. 6 on its next states s' at their phases, under the current encoders
//! and expert buffers (the ground truth stays in the batch for logging only).

use crate::algo::sac::{RewardSource, SampledBatch};
use crate::engine::Backend;

use super::expert_data::StateNorm;
use super::model::ContraModel;

/// Eq. 6 as a [`RewardSource`] for M agents; agent m runs context `contexts[m]` =
/// (dynamics id, goal id).
pub struct LearnedReward<'a, B: Backend> {
    pub backend: &'a B,
    pub model: &'a mut ContraModel<B>,
    pub norm: &'a StateNorm,
    pub contexts: &'a [(u32, u32)],
}

impl<B: Backend> RewardSource for LearnedReward<'_, B> {
    fn name(&self) -> &str {
        "contrairl"
    }

    fn relabel(&mut self, batch: &SampledBatch, out: &mut [f32]) -> anyhow::Result<()> {
        let rows = batch.models * batch.batch;
        let mut states = batch.next_obs.clone();
        self.norm.apply(&mut states);
        let (mut d, mut g) = (Vec::with_capacity(rows), Vec::with_capacity(rows));
        for i in 0..rows {
            let (di, gi) = self.contexts[i / batch.batch];
            d.push(di);
            g.push(gi);
        }
        let r = self
            .model
            .reward(self.backend, &states, &d, &g, &batch.next_phase)?;
        out.copy_from_slice(&r);
        Ok(())
    }
}
