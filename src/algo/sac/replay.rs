//! Per-agent replay buffers (SB3 `ReplayBuffer` with `handle_timeout_termination=True`).
//!
//! Observations are stored raw and normalised when sampled with the current statistics, as SB3
//! does under `VecNormalize`. Termination and truncation are stored apart: only a termination
//! stops the bootstrap; a time-limit truncation stores the observation that ended the episode
//! (`VecStep::final_obs`) as `next_obs` and bootstraps from it.

use rand::Rng;

use crate::algo::params::take;
use crate::data::checkpoint::{Borrowed, Checkpoint, Tensor, View};

/// One transition of one agent.
#[derive(Clone, Debug)]
pub struct Transition<'a> {
    pub obs: &'a [f64],
    /// Action in the policy's squashed space `[-1, 1]^A` (after the exploration noise).
    pub action: &'a [f32],
    /// The env's ground-truth reward.
    pub reward: f64,
    /// For a truncated episode, the observation that ended it (not the reset one).
    pub next_obs: &'a [f64],
    /// The MDP ended: no bootstrap.
    pub terminated: bool,
    /// The time limit ended the episode: bootstrap from `next_obs`.
    pub truncated: bool,
    /// Phase ψ = t'/T of `next_obs` (t' its step in the episode, T the time limit), for
    /// phase-conditioned learned rewards (paper Sec. 3.3).
    pub next_phase: f32,
}

#[cfg(test)]
impl<'a> Transition<'a> {
    /// A step that stays at `x` (s′ = s) under a zero one-dimensional action, neither
    /// terminated nor truncated: the filler transition of a test.
    pub(crate) fn standing(x: &'a [f64], reward: f64, next_phase: f32) -> Self {
        Transition {
            obs: x,
            action: &[0.0],
            reward,
            next_obs: x,
            terminated: false,
            truncated: false,
            next_phase,
        }
    }
}

/// A ring buffer of one agent's transitions.
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    capacity: usize,
    len: usize,
    pos: usize,
    /// Transitions pushed since this buffer was made or restored: the ordinal of the next
    /// one (slot `ordinal mod capacity`).
    pushes: u64,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    next_phase: Vec<f32>,
}

impl ReplayBuffer {
    pub fn new(obs_dim: usize, act_dim: usize, capacity: usize) -> Self {
        assert!(capacity > 0, "replay capacity must be positive");
        ReplayBuffer {
            obs_dim,
            act_dim,
            capacity,
            len: 0,
            pos: 0,
            pushes: 0,
            obs: Vec::new(),
            next_obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            terminated: Vec::new(),
            truncated: Vec::new(),
            next_phase: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Bytes one transition takes in memory and in a checkpoint: two observations, the
    /// action, reward and next phase as f32, the two flags as one byte each.
    pub fn bytes_per_row(obs_dim: usize, act_dim: usize) -> usize {
        (2 * obs_dim + act_dim + 2) * 4 + 2
    }

    /// Bytes the stored transitions take ([`ReplayBuffer::bytes_per_row`] × len).
    pub fn stored_bytes(&self) -> usize {
        self.len * Self::bytes_per_row(self.obs_dim, self.act_dim)
    }

    pub fn push(&mut self, t: &Transition) {
        assert_eq!(t.obs.len(), self.obs_dim);
        assert_eq!(t.next_obs.len(), self.obs_dim);
        assert_eq!(t.action.len(), self.act_dim);
        let (o, a) = (self.obs_dim, self.act_dim);
        let obs = t.obs.iter().map(|&x| x as f32);
        let next = t.next_obs.iter().map(|&x| x as f32);
        if self.len < self.capacity {
            self.obs.extend(obs);
            self.next_obs.extend(next);
            self.actions.extend_from_slice(t.action);
            self.rewards.push(t.reward as f32);
            self.terminated.push(t.terminated);
            self.truncated.push(t.truncated);
            self.next_phase.push(t.next_phase);
            self.len += 1;
        } else {
            let i = self.pos;
            for (d, s) in self.obs[i * o..(i + 1) * o].iter_mut().zip(obs) {
                *d = s;
            }
            for (d, s) in self.next_obs[i * o..(i + 1) * o].iter_mut().zip(next) {
                *d = s;
            }
            self.actions[i * a..(i + 1) * a].copy_from_slice(t.action);
            self.rewards[i] = t.reward as f32;
            self.terminated[i] = t.terminated;
            self.truncated[i] = t.truncated;
            self.next_phase[i] = t.next_phase;
        }
        self.pos = (self.pos + 1) % self.capacity;
        self.pushes += 1;
    }

    /// The ordinal of the transition now in slot `i` (its place in the push order): two
    /// draws with one ordinal are one transition, so a learned reward can be cached per
    /// ordinal while the buffer wraps.
    pub fn ordinal(&self, i: usize) -> u64 {
        debug_assert!(i < self.len);
        let (p, c, i) = (self.pushes, self.capacity as u64, i as u64);
        p - 1 - (p - 1 - i) % c
    }

    /// Stored transition `i` (in insertion order until the buffer wraps):
    /// `(obs, action, reward, next_obs, terminated, truncated)`.
    pub fn get(&self, i: usize) -> (&[f32], &[f32], f32, &[f32], bool, bool) {
        let (o, a) = (self.obs_dim, self.act_dim);
        (
            &self.obs[i * o..(i + 1) * o],
            &self.actions[i * a..(i + 1) * a],
            self.rewards[i],
            &self.next_obs[i * o..(i + 1) * o],
            self.terminated[i],
            self.truncated[i],
        )
    }

    /// Phase ψ of stored transition `i`'s next observation.
    pub fn next_phase(&self, i: usize) -> f32 {
        self.next_phase[i]
    }

    /// The slot of the `k`-th most recent transition (`k = 0`: the last one pushed); it sits
    /// just before `pos` in the ring.
    fn recent_slot(&self, k: usize) -> usize {
        debug_assert!(k < self.len);
        (self.pos + self.capacity - 1 - k) % self.capacity
    }

    /// The slots of the most recent `n` transitions (all when fewer are stored), newest first.
    pub fn most_recent(&self, n: usize) -> Vec<usize> {
        (0..n.min(self.len)).map(|k| self.recent_slot(k)).collect()
    }

    /// A slot drawn uniformly from the most recent `window` transitions (`0`, or a window
    /// past the stored ones: from the whole buffer).
    fn draw_slot(&self, rng: &mut impl Rng, window: usize) -> usize {
        if window == 0 || window >= self.len {
            rng.gen_range(0..self.len)
        } else {
            self.recent_slot(rng.gen_range(0..window))
        }
    }

    /// Appends `n` uniformly drawn transitions (with replacement, as SB3) to the rows of `out`.
    pub fn sample_into(&self, rng: &mut impl Rng, n: usize, out: &mut SampledBatch) {
        self.sample_recent_into(rng, n, 0, out);
    }

    /// [`ReplayBuffer::sample_into`] from the most recent `window` transitions only (`0`:
    /// the whole buffer): a reward learner's learner rows from the current policy's
    /// neighbourhood instead of the whole history (warm-up included).
    pub fn sample_recent_into(
        &self,
        rng: &mut impl Rng,
        n: usize,
        window: usize,
        out: &mut SampledBatch,
    ) {
        assert!(self.len > 0, "sampling from an empty replay buffer");
        let (o, a) = (self.obs_dim, self.act_dim);
        for _ in 0..n {
            let i = self.draw_slot(rng, window);
            out.obs.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
            out.next_obs
                .extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            out.actions
                .extend_from_slice(&self.actions[i * a..(i + 1) * a]);
            out.env_reward.push(self.rewards[i]);
            out.terminated.push(self.terminated[i]);
            out.next_phase.push(self.next_phase[i]);
            out.slots.push(i as u32);
            out.ordinals.push(self.ordinal(i));
        }
    }

    /// Appends the `next_obs` and `next_phase` of `n` transitions drawn uniformly from the
    /// most recent `window` ones (`0`: the whole buffer) — the learner states of the
    /// calibration loss, paper Eq. 9. `obs: (n, o)`, `phase: (n,)`.
    pub fn sample_states(
        &self,
        rng: &mut impl Rng,
        n: usize,
        window: usize,
        obs: &mut Vec<f32>,
        phase: &mut Vec<f32>,
    ) {
        assert!(self.len > 0, "sampling from an empty replay buffer");
        let o = self.obs_dim;
        for _ in 0..n {
            let i = self.draw_slot(rng, window);
            obs.extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            phase.push(self.next_phase[i]);
        }
    }

    /// The storage indices of the most recent `max` episode segments, oldest first, each in
    /// step order — the learner *trajectories* of a trajectory-level loss (TraIRL's f-IRL
    /// covariance, `docs/methods.md`). A segment is a maximal run of consecutive transitions
    /// of one episode: it starts where `next_phase` is that of step 1 and ends at a
    /// termination, a truncation, or where the next segment starts (an episode cut by the
    /// epoch's restart, or the one still running, ends where its transitions end). A segment
    /// whose start the ring has overwritten is left out.
    pub fn episode_segments(&self, max: usize) -> Vec<Vec<usize>> {
        let first = crate::envs::phase_of_step(1);
        let start = if self.len < self.capacity {
            0
        } else {
            self.pos
        };
        let mut segments: Vec<Vec<usize>> = Vec::new();
        let mut current: Option<Vec<usize>> = None;
        for j in 0..self.len {
            let i = (start + j) % self.capacity;
            if self.next_phase[i] == first {
                if let Some(s) = current.take() {
                    segments.push(s);
                }
                current = Some(Vec::new());
            }
            if let Some(s) = current.as_mut() {
                s.push(i);
                if self.terminated[i] || self.truncated[i] {
                    segments.extend(current.take());
                }
            }
        }
        segments.extend(current);
        let skip = segments.len().saturating_sub(max);
        segments.split_off(skip)
    }

    /// The whole buffer for a checkpoint, under `<prefix><name>`: its position as a small
    /// tensor in `ck`, the arrays borrowed in their own precision (flags as `BOOL`), so the
    /// save copies none of them ([`Checkpoint::save_with`]).
    pub fn save_into<'a>(&'a self, ck: &mut Checkpoint, prefix: &str) -> Vec<Borrowed<'a>> {
        let (n, o, a) = (self.len, self.obs_dim, self.act_dim);
        ck.insert(
            &format!("{prefix}pos"),
            Tensor::f32(&[1], &[self.pos as f32]),
        );
        let b = |name: &str, shape: &[usize], view| {
            Borrowed::new(format!("{prefix}{name}"), shape, view)
        };
        vec![
            b("obs", &[n, o], View::F32(&self.obs)),
            b("next_obs", &[n, o], View::F32(&self.next_obs)),
            b("actions", &[n, a], View::F32(&self.actions)),
            b("rewards", &[n], View::F32(&self.rewards)),
            b("terminated", &[n], View::Bool(&self.terminated)),
            b("truncated", &[n], View::Bool(&self.truncated)),
            b("next_phase", &[n], View::F32(&self.next_phase)),
        ]
    }

    /// [`ReplayBuffer::save_into`] of every buffer of `buffers`, buffer `k` under
    /// `<prefix>replay.<k>.` (the layout SAC's and SFM's trainers share).
    pub fn save_all<'a>(
        buffers: &'a [ReplayBuffer],
        ck: &mut Checkpoint,
        prefix: &str,
    ) -> Vec<Borrowed<'a>> {
        let mut views = Vec::new();
        for (k, rb) in buffers.iter().enumerate() {
            views.extend(rb.save_into(ck, &format!("{prefix}replay.{k}.")));
        }
        views
    }

    /// Restores `models` buffers written by [`ReplayBuffer::save_all`] under `prefix` in
    /// `ck` (read from `path`), each of `capacity` transitions of `obs_dim` / `act_dim`.
    pub fn load_all(
        ck: &Checkpoint,
        prefix: &str,
        models: usize,
        (obs_dim, act_dim, capacity): (usize, usize, usize),
    ) -> anyhow::Result<Vec<Self>> {
        (0..models)
            .map(|k| {
                let mut get =
                    |name: &str, len: usize| take(ck, &format!("{prefix}replay.{k}.{name}"), len);
                Self::from_arrays(obs_dim, act_dim, capacity, &mut get)
            })
            .collect()
    }

    /// Restores a buffer written by [`ReplayBuffer::save_into`] (flags stored as `BOOL`, or
    /// as 0/1 floats by earlier versions); `get(name)` returns the
    /// array or an error naming what is missing or malformed.
    pub fn from_arrays(
        obs_dim: usize,
        act_dim: usize,
        capacity: usize,
        get: &mut dyn FnMut(&str, usize) -> anyhow::Result<Vec<f32>>,
    ) -> anyhow::Result<Self> {
        let rewards = get("rewards", usize::MAX)?;
        let n = rewards.len();
        anyhow::ensure!(
            n <= capacity,
            "replay buffer of {n} rows exceeds capacity {capacity}"
        );
        let flag = |v: Vec<f32>| v.into_iter().map(|x| x != 0.0).collect::<Vec<_>>();
        let pos = get("pos", 1)?[0] as usize;
        anyhow::ensure!(
            pos < capacity,
            "replay position {pos} past capacity {capacity}"
        );
        Ok(ReplayBuffer {
            obs_dim,
            act_dim,
            capacity,
            len: n,
            pos,
            // consistent with `pos` (pushes ≡ pos mod capacity, every slot written)
            pushes: if n < capacity {
                n as u64
            } else {
                (capacity + pos) as u64
            },
            obs: get("obs", n * obs_dim)?,
            next_obs: get("next_obs", n * obs_dim)?,
            actions: get("actions", n * act_dim)?,
            rewards,
            terminated: flag(get("terminated", n)?),
            truncated: flag(get("truncated", n)?),
            next_phase: get("next_phase", n)?,
        })
    }
}

/// A minibatch of every agent, `(M, B, ·)` row-major, observations raw (unnormalised).
#[derive(Clone, Debug, Default)]
pub struct SampledBatch {
    pub models: usize,
    pub batch: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// `(M, B, obs)`.
    pub obs: Vec<f32>,
    /// `(M, B, A)` in `[-1, 1]`.
    pub actions: Vec<f32>,
    /// `(M, B, obs)`: the true next observation (also for truncated episodes).
    pub next_obs: Vec<f32>,
    /// `(M, B)`: the env's ground-truth reward.
    pub env_reward: Vec<f32>,
    /// `(M, B)`: termination only (a truncation is *not* a done here).
    pub terminated: Vec<bool>,
    /// `(M, B)`: phase ψ of `next_obs`.
    pub next_phase: Vec<f32>,
    /// `(M, B)`: the slot each row was drawn from in its agent's buffer.
    pub slots: Vec<u32>,
    /// `(M, B)`: the drawn transition's ordinal ([`ReplayBuffer::ordinal`]).
    pub ordinals: Vec<u64>,
}

impl SampledBatch {
    pub fn clear(&mut self, models: usize, batch: usize, obs_dim: usize, act_dim: usize) {
        *self = SampledBatch {
            models,
            batch,
            obs_dim,
            act_dim,
            obs: std::mem::take(&mut self.obs),
            actions: std::mem::take(&mut self.actions),
            next_obs: std::mem::take(&mut self.next_obs),
            env_reward: std::mem::take(&mut self.env_reward),
            terminated: std::mem::take(&mut self.terminated),
            next_phase: std::mem::take(&mut self.next_phase),
            slots: std::mem::take(&mut self.slots),
            ordinals: std::mem::take(&mut self.ordinals),
        };
        self.obs.clear();
        self.actions.clear();
        self.next_obs.clear();
        self.env_reward.clear();
        self.terminated.clear();
        self.next_phase.clear();
        self.slots.clear();
        self.ordinals.clear();
    }

    /// Appends the rows of `other` (one agent's, of the same dims) after this batch's.
    pub fn append(&mut self, other: &SampledBatch) {
        self.obs.extend_from_slice(&other.obs);
        self.actions.extend_from_slice(&other.actions);
        self.next_obs.extend_from_slice(&other.next_obs);
        self.env_reward.extend_from_slice(&other.env_reward);
        self.terminated.extend_from_slice(&other.terminated);
        self.next_phase.extend_from_slice(&other.next_phase);
        self.slots.extend_from_slice(&other.slots);
        self.ordinals.extend_from_slice(&other.ordinals);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn ring_buffer_overwrites_oldest_and_keeps_flags_apart() {
        let mut rb = ReplayBuffer::new(1, 1, 2);
        for i in 0..3 {
            let x = [i as f64];
            rb.push(&Transition {
                obs: &x,
                action: &[0.5],
                reward: i as f64,
                next_obs: &x,
                terminated: i == 2,
                truncated: i == 1,
                next_phase: i as f32 / 10.0,
            });
        }
        assert_eq!(rb.len(), 2);
        assert_eq!(rb.rewards, vec![2.0, 1.0]);
        assert_eq!(rb.terminated, vec![true, false]);
        assert_eq!(rb.truncated, vec![false, true]);
        let mut out = SampledBatch::default();
        out.clear(1, 8, 1, 1);
        rb.sample_into(&mut rand_chacha::ChaCha8Rng::seed_from_u64(0), 8, &mut out);
        assert_eq!(out.obs.len(), 8);
        assert!(out.env_reward.iter().all(|&r| r == 1.0 || r == 2.0));
        // slot 0 was overwritten by the third push: ordinals follow the push order
        assert_eq!([rb.ordinal(0), rb.ordinal(1)], [2, 1]);
        for j in 0..8 {
            assert_eq!(
                out.ordinals[j] as f32, out.env_reward[j],
                "reward i was push i"
            );
            assert_eq!(out.ordinals[j] % 2, out.slots[j] as u64);
        }
    }

    /// Segments split at episode starts and ends, the ring's overwritten start dropped, the
    /// most recent kept.
    #[test]
    fn episode_segments_follow_the_episodes() {
        let mut rb = ReplayBuffer::new(1, 1, 10);
        // steps (1-based within the episode) and the end flags: an episode of 3 ending in
        // truncation, one of 2 terminated, one of 4 cut (restart), then one still running
        let steps = [1, 2, 3, 1, 2, 1, 2, 3, 4, 1, 2, 3];
        let ends = [3, 5];
        for (n, &t) in steps.iter().enumerate() {
            let x = [n as f64];
            rb.push(&Transition {
                obs: &x,
                action: &[0.0],
                reward: 0.0,
                next_obs: &x,
                terminated: n + 1 == ends[1],
                truncated: n + 1 == ends[0],
                next_phase: crate::envs::phase_of_step(t),
            });
        }
        // 12 pushed into 10 slots: the first episode lost its first two steps
        let obs = |segs: Vec<Vec<usize>>| -> Vec<Vec<f32>> {
            segs.iter()
                .map(|s| s.iter().map(|&i| rb.get(i).0[0]).collect())
                .collect()
        };
        assert_eq!(
            obs(rb.episode_segments(10)),
            vec![
                vec![3.0, 4.0],
                vec![5.0, 6.0, 7.0, 8.0],
                vec![9.0, 10.0, 11.0]
            ]
        );
        assert_eq!(obs(rb.episode_segments(1)), vec![vec![9.0, 10.0, 11.0]]);
        assert!(rb.episode_segments(0).is_empty());
    }

    /// A window draws only the most recent transitions, across the ring's wrap-around.
    #[test]
    fn sample_states_window_takes_the_most_recent() {
        let mut rb = ReplayBuffer::new(1, 1, 5);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for i in 0..8 {
            let x = [i as f64];
            rb.push(&Transition::standing(&x, 0.0, i as f32));
            // the 3 most recent of the i + 1 pushed so far
            let (mut obs, mut phase) = (Vec::new(), Vec::new());
            rb.sample_states(&mut rng, 200, 3, &mut obs, &mut phase);
            let lo = (i as f32 - 2.0).max(0.0);
            assert!(
                phase.iter().all(|&p| p >= lo && p <= i as f32),
                "{i}: {phase:?}"
            );
            assert_eq!(obs, phase, "next_obs and phase of the same rows");
            if i >= 2 {
                for want in [lo, i as f32] {
                    assert!(phase.contains(&want), "{i}: never drew {want}");
                }
            }
        }
    }

    /// The slots of the most recent transitions, newest first, and whole transitions drawn
    /// from a window of them, across the ring's wrap-around.
    #[test]
    fn most_recent_and_windowed_draws_follow_the_push_order() {
        let mut rb = ReplayBuffer::new(1, 1, 4);
        for i in 0..10 {
            let x = [i as f64];
            rb.push(&Transition::standing(&x, i as f64, i as f32));
        }
        let pushed = |slots: &[usize]| -> Vec<f32> { slots.iter().map(|&i| rb.get(i).2).collect() };
        assert_eq!(pushed(&rb.most_recent(3)), vec![9.0, 8.0, 7.0]);
        assert_eq!(pushed(&rb.most_recent(99)), vec![9.0, 8.0, 7.0, 6.0]);
        assert_eq!(rb.next_phase(rb.most_recent(1)[0]), 9.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut out = SampledBatch::default();
        out.clear(1, 100, 1, 1);
        rb.sample_recent_into(&mut rng, 100, 2, &mut out);
        assert!(out.env_reward.iter().all(|&r| r == 8.0 || r == 9.0));
        assert!(out.env_reward.contains(&8.0) && out.env_reward.contains(&9.0));
        // a window of 0 is the whole buffer, the same draws as `sample_into`
        let (mut a, mut b) = (SampledBatch::default(), SampledBatch::default());
        rb.sample_recent_into(
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(4),
            50,
            0,
            &mut a,
        );
        rb.sample_into(&mut rand_chacha::ChaCha8Rng::seed_from_u64(4), 50, &mut b);
        assert_eq!(a.ordinals, b.ordinals);
    }
}
