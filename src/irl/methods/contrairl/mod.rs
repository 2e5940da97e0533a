//! ConTraIRL behind the method interface (paper Sec. 3–4, Algorithm 1 phases 1–2).
//!
//! - [`model`]: the dual encoders, L_total = L_E − L_L (Eq. 10) and the reward (Eq. 3).
//! - [`centroids`]: phase-binned expert abstraction buffers (Eq. 4–5).
//! - this file: [`ContraModel`] as a [`RewardModel`]: an epoch's encoder phase and centroid
//!   refresh, the reward R(s′, d, g) of a row at the phase of s′.
//!
//! Equation numbers everywhere in the code are the paper's own (every numbered `equation` / `align` line in order; the unnumbered context assumption of
//! Sec. 3.1 does not count):
//!
//! | Eq. | what |
//! |-----|------|
//! | 1 | dynamics alignment criterion: Φ_d(s_i, d_i) ≈ Φ_d(s_j, d_j) ⇔ d_i = d_j and \|ψ_i − ψ_j\| < δ |
//! | 2 | the same for goals in Z_g |
//! | 3 | the reward R(s, d, g) = ½ (sim(Φ_d(s, d), z̄_d(ψ(s))) + sim(Φ_g(s, g), z̄_g(ψ(s)))) |
//! | 4 | the dynamics centroid z̄^d(ψ): mean Φ_d(s′, d) over expert states of d with \|ψ(s′) − ψ\| < δ |
//! | 5 | the goal centroid z̄^g(ψ), the same for g |
//! | 6 | cosine similarity sim(z_i, z_j) = z_iᵀz_j / (‖z_i‖ ‖z_j‖) |
//! | 7 | the pairwise margin loss: 1 − sim for positives (y = 1), max(0, sim − ε) for negatives |
//! | 8 | L_E: Eq. 7 in both spaces, averaged over expert pairs |
//! | 9 | L_L = E[log D(s_E)] + E[log(1 − D(s_L))], D = σ(R) |
//! | 10 | L_total = L_E − L_L, minimised by the encoders |

pub mod batch;
pub mod centroids;
pub mod config;
pub mod model;
pub mod space;

use crate::data::checkpoint::Checkpoint;
use crate::engine::Backend;
use crate::irl::method::{
    Abstraction, EpochData, Losses, Method, MethodContext, RewardModel, RewardRows, RewardUse,
};
use crate::irl::protocol::contexts::context_ids;
use crate::irl::protocol::seeds::{epoch_rng, EpochStream};

pub use batch::{add_state_noise, sample_batch, EncoderBatch};
pub use config::{EncoderConfig, RewardCombination, RewardSimilarity, Sampling, SpaceConfig};
pub use model::{ContraModel, EncoderLosses};

/// The model of the `[encoder]` section for the contexts of `ctx`; with the expert pool, its
/// first centroids from the untrained encoders.
pub fn build<B: Backend>(
    b: &B,
    config: &EncoderConfig,
    ctx: &MethodContext<'_>,
) -> anyhow::Result<ContraModel<B>> {
    let table = ctx.table;
    let mut model = ContraModel::new(
        b,
        config,
        table.env.obs_dim(),
        table.dynamics.len(),
        table.goals.len(),
        &context_ids(table),
        ctx.infer_rows(),
        ctx.seed,
    )?;
    if let Some(pool) = ctx.pool {
        model.refresh_centroids(b, pool)?;
    }
    Ok(model)
}

/// Metric names of [`EncoderLosses::parts`], in the metrics columns' order: the first six
/// without the joint space, all ten with it (`encoder.joint_weight > 0`).
const LOSS_NAMES_JOINT: [&str; 10] = [
    "loss_structure_d",
    "loss_structure_g",
    "loss_expert_learner_d",
    "loss_expert_learner_g",
    "loss_calib_expert",
    "loss_calib_learner",
    "loss_structure_joint",
    "loss_expert_learner_joint",
    "loss_calib_joint_expert",
    "loss_calib_joint_learner",
];

impl<B: Backend> ContraModel<B> {
    /// The metric names of this model's losses.
    fn names(&self) -> &'static [&'static str] {
        if self.joint.is_some() {
            &LOSS_NAMES_JOINT
        } else {
            &LOSS_NAMES_JOINT[..6]
        }
    }
}

impl<B: Backend> RewardModel<B> for ContraModel<B> {
    fn method(&self) -> Method {
        Method::Contrairl
    }

    fn loss_names(&self) -> &'static [&'static str] {
        self.names()
    }

    /// Phase 1: K_enc encoder updates on expert and learner states; then phase 2, the
    /// centroids from the updated encoders. The mean losses of phase 1.
    fn learn(&mut self, b: &B, data: &EpochData<'_>) -> anyhow::Result<Losses> {
        let mut rng = epoch_rng(EpochStream::Contrairl, data.seed, data.epoch);
        let n = self.config.batch;
        let k = self.config.updates_per_epoch;
        let (sampling, window) = (self.config.sampling, self.config.learner_window);
        let mut mean = EncoderLosses::default();
        for _ in 0..k {
            let buffers = data.buffers;
            let mut learner = |m: usize,
                               rng: &mut rand_chacha::ChaCha8Rng,
                               obs: &mut Vec<f32>,
                               phase: &mut Vec<f32>| {
                buffers[m].sample_states(rng, 1, window, obs, phase)
            };
            let mut batch = sample_batch(
                data.pool,
                n,
                sampling,
                &mut rng,
                data.contexts,
                &mut learner,
            );
            add_state_noise(&mut batch, self.config.state_noise, &mut rng);
            let l = self.update(b, &batch)?;
            mean.add_scaled(1.0 / k as f32, &l);
        }
        self.refresh_centroids(b, data.pool)?;
        Ok(Losses {
            total: mean.total(),
            parts: self.names().iter().copied().zip(mean.parts()).collect(),
        })
    }

    /// R(s′, d, g) of Eq. 3 at the phase of s′ (s and the termination do not enter), with the
    /// joint space's share where `encoder.joint_weight > 0`.
    /// Eq. 3 of the row's next state, context and phase under fixed encoders and centroids.
    fn reward_is_per_row(&self) -> bool {
        true
    }

    fn reward(&mut self, b: &B, rows: &RewardRows, _why: RewardUse) -> anyhow::Result<Vec<f32>> {
        ContraModel::reward(
            self,
            b,
            &rows.next_states,
            &rows.dynamics,
            &rows.goal,
            &rows.next_phase,
        )
    }

    /// The encoders (two, or three with the joint space), their optimiser moments and the
    /// centroid buffers.
    fn save(&self, b: &B, ck: &mut Checkpoint) -> anyhow::Result<()> {
        self.dynamics.save(b, ck, "dynamics")?;
        self.goal.save(b, ck, "goal")?;
        if let Some(j) = &self.joint {
            j.space.save(b, ck, "joint")?;
        }
        ck.meta("encoder_updates", self.updates);
        Ok(())
    }

    fn load(&mut self, b: &B, ck: &Checkpoint) -> anyhow::Result<()> {
        self.dynamics.load(b, ck, "dynamics")?;
        self.goal.load(b, ck, "goal")?;
        if let Some(j) = &mut self.joint {
            j.space.load(b, ck, "joint")?;
        }
        self.updates = ck.get_meta("encoder_updates")?.parse()?;
        Ok(())
    }

    fn abstractions(
        &mut self,
        b: &B,
        states: &[f32],
        dynamics: &[u32],
        goal: &[u32],
    ) -> anyhow::Result<Vec<Abstraction>> {
        ContraModel::abstractions(self, b, states, dynamics, goal)
    }
}
