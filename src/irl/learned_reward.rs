//! A method's learned reward plugged into SAC: every sampled batch is relabelled under the
//! model's current parameters (the off-policy-correct choice; `imitation`'s
//! `ReplayBufferRewardWrapper`), rows `(s, s′, context, d, g, ψ′, term)` — each drawn
//! transition computed once between two reward-learning phases where the reward is a
//! function of the row (`run.relabel_cache`); the ground truth stays in the batch for
//! logging only. `run.reward_shift` is added here, to what SAC trains on and nothing else.

use std::collections::HashMap;

use crate::algo::sac::{RewardSource, SampledBatch};
use crate::engine::Backend;

use crate::irl::method::{RewardModel, RewardRows, RewardUse};
use crate::irl::protocol::expert_pool::StateNorm;

/// A [`RewardModel`] as a [`RewardSource`] for M agents; agent m runs context m of the
/// table, `contexts[m]` = (dynamics id, goal id). Made afresh for every run of policy steps
/// (after each reward-learning phase), so its cache never outlives the parameters it holds
/// rewards of.
pub struct LearnedReward<'a, 'm, B: Backend> {
    backend: &'a B,
    model: &'a mut (dyn RewardModel<B> + 'm),
    norm: &'a StateNorm,
    contexts: &'a [(u32, u32)],
    /// `None`: every batch relabelled in full.
    cache: Option<RelabelCache>,
    /// `run.reward_shift`, added to every relabelled reward (the cache holds the model's own).
    shift: f32,
}

impl<'a, 'm, B: Backend> LearnedReward<'a, 'm, B> {
    /// With `cache` (`run.relabel_cache`) a transition's reward is computed once and reused
    /// in every later batch it is drawn into — where the model says its reward is a function
    /// of the row alone ([`RewardModel::reward_is_per_row`]); otherwise every batch in full.
    /// `shift` is added to every reward SAC gets (`run.reward_shift`; 0 adds nothing).
    pub fn new(
        backend: &'a B,
        model: &'a mut (dyn RewardModel<B> + 'm),
        norm: &'a StateNorm,
        contexts: &'a [(u32, u32)],
        cache: bool,
        shift: f32,
    ) -> Self {
        let cache = (cache && model.reward_is_per_row()).then(RelabelCache::default);
        LearnedReward {
            backend,
            model,
            norm,
            contexts,
            cache,
            shift,
        }
    }

    /// The cache's counts, `None` without one.
    pub fn cache(&self) -> Option<&RelabelCache> {
        self.cache.as_ref()
    }
}

/// Rewards already computed, by agent and replay slot, each with the ordinal of the
/// transition it belongs to (a slot is reused when the ring wraps).
#[derive(Debug, Default)]
pub struct RelabelCache {
    /// `[agent][slot]`: `(ordinal, reward)`, ordinal `u64::MAX` where none is held.
    slots: Vec<Vec<(u64, f32)>>,
    /// Transitions whose reward was computed, and rows served from the cache (drawn rows
    /// are one or the other, or a repeat of a computed transition in its own batch).
    pub computed: usize,
    pub reused: usize,
}

impl RelabelCache {
    fn get(&self, agent: usize, slot: usize, ordinal: u64) -> Option<f32> {
        let &(o, r) = self.slots.get(agent)?.get(slot)?;
        (o == ordinal).then_some(r)
    }

    fn put(&mut self, agent: usize, slot: usize, ordinal: u64, reward: f32) {
        if self.slots.len() <= agent {
            self.slots.resize_with(agent + 1, Vec::new);
        }
        let s = &mut self.slots[agent];
        if s.len() <= slot {
            s.resize(slot + 1, (u64::MAX, 0.0));
        }
        s[slot] = (ordinal, reward);
    }
}

/// The rows of a SAC batch `(M, B)`: agent m's rows are context m's.
pub fn batch_rows(batch: &SampledBatch, norm: &StateNorm, contexts: &[(u32, u32)]) -> RewardRows {
    let all: Vec<usize> = (0..batch.models * batch.batch).collect();
    subset_rows(batch, &all, norm, contexts)
}

/// Rows `which` (indices into the `(M, B)` batch) of a SAC batch, in that order.
fn subset_rows(
    batch: &SampledBatch,
    which: &[usize],
    norm: &StateNorm,
    contexts: &[(u32, u32)],
) -> RewardRows {
    let o = batch.obs_dim;
    let mut states = Vec::with_capacity(which.len() * o);
    let mut next_states = Vec::with_capacity(which.len() * o);
    for &i in which {
        states.extend_from_slice(&batch.obs[i * o..(i + 1) * o]);
        next_states.extend_from_slice(&batch.next_obs[i * o..(i + 1) * o]);
    }
    norm.apply(&mut states);
    norm.apply(&mut next_states);
    let context: Vec<u32> = which.iter().map(|&i| (i / batch.batch) as u32).collect();
    RewardRows {
        states,
        next_states,
        dynamics: context.iter().map(|&c| contexts[c as usize].0).collect(),
        goal: context.iter().map(|&c| contexts[c as usize].1).collect(),
        context,
        next_phase: which.iter().map(|&i| batch.next_phase[i]).collect(),
        terminated: which.iter().map(|&i| batch.terminated[i]).collect(),
    }
}

impl<B: Backend> RewardSource for LearnedReward<'_, '_, B> {
    fn name(&self) -> &str {
        self.model.method().key()
    }

    fn relabel(&mut self, batch: &SampledBatch, out: &mut [f32]) -> anyhow::Result<()> {
        self.model_reward(batch, out)?;
        if self.shift != 0.0 {
            out.iter_mut().for_each(|r| *r += self.shift);
        }
        Ok(())
    }
}

impl<B: Backend> LearnedReward<'_, '_, B> {
    /// The model's reward of every row of `batch` into `out`, from the cache where it holds one.
    fn model_reward(&mut self, batch: &SampledBatch, out: &mut [f32]) -> anyhow::Result<()> {
        let Some(cache) = &mut self.cache else {
            let rows = batch_rows(batch, self.norm, self.contexts);
            let r = self.model.reward(self.backend, &rows, RewardUse::Train)?;
            out.copy_from_slice(&r);
            return Ok(());
        };
        let bs = batch.batch;
        // rows to compute, one per transition (a batch may draw one several times), and
        // every row waiting for one of them
        let mut missing: Vec<usize> = Vec::new();
        let mut first_of: HashMap<(usize, u32), usize> = HashMap::new();
        let mut waiting: Vec<(usize, usize)> = Vec::new();
        for (i, o) in out.iter_mut().enumerate() {
            let (agent, slot) = (i / bs, batch.slots[i]);
            if let Some(r) = cache.get(agent, slot as usize, batch.ordinals[i]) {
                *o = r;
                cache.reused += 1;
                continue;
            }
            let at = *first_of.entry((agent, slot)).or_insert_with(|| {
                missing.push(i);
                missing.len() - 1
            });
            waiting.push((i, at));
        }
        if missing.is_empty() {
            return Ok(());
        }
        let rows = subset_rows(batch, &missing, self.norm, self.contexts);
        let r = self.model.reward(self.backend, &rows, RewardUse::Train)?;
        for (&i, &r) in missing.iter().zip(&r) {
            cache.put(i / bs, batch.slots[i] as usize, batch.ordinals[i], r);
        }
        for (i, at) in waiting {
            out[i] = r[at];
        }
        cache.computed += missing.len();
        Ok(())
    }
}

#[cfg(test)]
mod tests {

    use rand::SeedableRng;

    use super::*;
    use crate::algo::sac::{ReplayBuffer, Transition};
    use crate::data::checkpoint::Checkpoint;
    use crate::engine::CpuBackend;
    use crate::irl::method::{EpochData, Losses, Method};

    /// A per-row reward (the first coordinate of s′), counting the rows it is asked for;
    /// `per_row = false` plays a batch-statistics reward.
    struct FirstCoordinate {
        per_row: bool,
        rows: usize,
    }

    impl RewardModel<CpuBackend> for FirstCoordinate {
        fn method(&self) -> Method {
            Method::Contrairl
        }
        fn loss_names(&self) -> &'static [&'static str] {
            &["loss_total"]
        }
        fn learn(&mut self, _: &CpuBackend, _: &EpochData<'_>) -> anyhow::Result<Losses> {
            Ok(Losses::zero(self.loss_names()))
        }
        fn reward(
            &mut self,
            _: &CpuBackend,
            rows: &RewardRows,
            _: RewardUse,
        ) -> anyhow::Result<Vec<f32>> {
            self.rows += rows.len();
            let o = rows.next_states.len() / rows.len();
            Ok(rows.next_states.iter().step_by(o).copied().collect())
        }
        fn reward_is_per_row(&self) -> bool {
            self.per_row
        }
        fn save(&self, _: &CpuBackend, _: &mut Checkpoint) -> anyhow::Result<()> {
            Ok(())
        }
        fn load(&mut self, _: &CpuBackend, _: &Checkpoint) -> anyhow::Result<()> {
            Ok(())
        }
    }

    /// One transition into each agent's buffer, its first coordinate `k + ordinal / 100`
    /// (within the normaliser's ±10 clamp), so a wrong cache hit shows as a wrong reward.
    fn push(buffers: &mut [ReplayBuffer], ordinal: usize) {
        for (k, rb) in buffers.iter_mut().enumerate() {
            let x = [k as f64 + ordinal as f64 / 100.0, 0.0];
            rb.push(&Transition::standing(&x, 0.0, 0.0));
        }
    }

    /// The normaliser that leaves the 2-d test states as they are.
    fn identity_norm() -> StateNorm {
        StateNorm {
            mean: vec![0.0; 2],
            std: vec![1.0; 2],
        }
    }

    /// A batch of 8 transitions from each buffer.
    fn draw(buffers: &[ReplayBuffer], rng: &mut impl rand::Rng, batch: &mut SampledBatch) {
        batch.clear(2, 8, 2, 1);
        for rb in buffers {
            rb.sample_into(rng, 8, batch);
        }
    }

    #[test]
    fn cache_computes_each_transition_once_and_follows_the_ring() {
        let cpu = CpuBackend::new();
        let norm = identity_norm();
        let contexts = [(0, 0), (1, 1)];
        let mut buffers = vec![ReplayBuffer::new(2, 1, 4), ReplayBuffer::new(2, 1, 4)];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut batch = SampledBatch::default();
        for per_row in [true, false] {
            let mut model = FirstCoordinate { per_row, rows: 0 };
            let mut src = LearnedReward::new(&cpu, &mut model, &norm, &contexts, true, 0.0);
            assert_eq!(src.cache().is_some(), per_row);
            let mut drawn = 0;
            for step in 0..12 {
                push(&mut buffers, step);
                draw(&buffers, &mut rng, &mut batch);
                let mut out = vec![0.0; 16];
                src.relabel(&batch, &mut out).unwrap();
                drawn += 16;
                // every reward is its own transition's, also after slots were reused
                for (i, r) in out.iter().enumerate() {
                    assert_eq!(*r, batch.next_obs[2 * i], "row {i} at step {step}");
                }
            }
            let cache = src.cache().map(|c| (c.computed, c.reused));
            if per_row {
                let (computed, reused) = cache.unwrap();
                // each transition pushed (12 per agent) computed once at most
                assert!(computed <= 24, "{computed}");
                assert!(computed + reused <= drawn && reused > drawn / 2, "{reused}");
                assert_eq!(model.rows, computed);
            } else {
                assert_eq!(model.rows, drawn, "no cache: every row computed");
            }
        }
    }

    /// `run.reward_shift` moves every reward SAC gets by the shift, also those served from
    /// the cache (which keeps the model's own: a doubly shifted reuse would show).
    #[test]
    fn shift_is_added_once_to_every_relabelled_reward() {
        let cpu = CpuBackend::new();
        let norm = identity_norm();
        let contexts = [(0, 0), (1, 1)];
        for cache in [true, false] {
            let mut buffers = vec![ReplayBuffer::new(2, 1, 4), ReplayBuffer::new(2, 1, 4)];
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            let mut batch = SampledBatch::default();
            let (mut plain, mut shifted) = (
                FirstCoordinate {
                    per_row: true,
                    rows: 0,
                },
                FirstCoordinate {
                    per_row: true,
                    rows: 0,
                },
            );
            let mut a = LearnedReward::new(&cpu, &mut plain, &norm, &contexts, cache, 0.0);
            let mut b = LearnedReward::new(&cpu, &mut shifted, &norm, &contexts, cache, 1.5);
            for step in 0..8 {
                push(&mut buffers, step);
                draw(&buffers, &mut rng, &mut batch);
                let (mut ra, mut rb) = (vec![0.0; 16], vec![0.0; 16]);
                a.relabel(&batch, &mut ra).unwrap();
                b.relabel(&batch, &mut rb).unwrap();
                for i in 0..16 {
                    assert_eq!(ra[i], batch.next_obs[2 * i], "row {i}, step {step}");
                    assert_eq!(rb[i], ra[i] + 1.5, "row {i}, step {step}, cache {cache}");
                }
            }
            if cache {
                assert!(b.cache().unwrap().reused > 0, "the cache served rows");
            }
        }
    }
}
