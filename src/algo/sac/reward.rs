//! Where the reward a SAC batch trains on comes from: the env's ground truth, or a learned
//! reward model that relabels each sampled batch with its current parameters (the IRL methods
//! plug in here, the way `imitation` swaps a learned reward in while keeping the true one).

use super::replay::SampledBatch;

/// A reward for sampled transitions. The ground-truth reward stays in
/// [`SampledBatch::env_reward`] for logging.
pub trait RewardSource {
    /// Short name for logs, e.g. `ground-truth`.
    fn name(&self) -> &str;
    /// Writes the training reward `(M, B)` of every transition of `batch` into `out`.
    fn relabel(&mut self, batch: &SampledBatch, out: &mut [f32]) -> anyhow::Result<()>;
}

/// The env's own (context) reward.
#[derive(Clone, Copy, Debug, Default)]
pub struct GroundTruth;

impl RewardSource for GroundTruth {
    fn name(&self) -> &str {
        "ground-truth"
    }
    fn relabel(&mut self, batch: &SampledBatch, out: &mut [f32]) -> anyhow::Result<()> {
        out.copy_from_slice(&batch.env_reward);
        Ok(())
    }
}
