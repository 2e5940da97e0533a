//! The ConTraIRL reward model (paper Sec. 3–4): the dual context-modulated encoders Φ_d, Φ_g,
//! their objective L_total = L_E − L_L (Eq. 10) and the reward of Eq. 3, on any [`Backend`].
//!
//! One encoder update, per space s ∈ {d, g}, on `N` expert states (rows `0..N`) and `N`
//! learner states (rows `N..2N`) pushed through the encoder together:
//!
//! ```text
//! z = Φ_s(x, c_s)                                (2N, k)
//! u = z / ‖z‖                                    (2N, k)
//! L_E,s = pairwise margin loss over expert pairs (Eq. 7–8; positives: same factor, |Δψ| < δ)
//!       + expert × learner margin loss           (every pair a negative, ε = expert-learner margin)
//! sim_s = u · z̄_s(c_s, ψ)                         (2N,)  cosine to the phase centroid (Eq. 3)
//! ```
//! then `logit = ½ (sim_d / τ_d + sim_g / τ_g)`, `D = σ(logit)` and
//! `−L_L = BCE(D_expert, 1) + BCE(D_learner, 0)` (Eq. 9, each a mean over its N states), so
//! `L_total = Σ_s L_E,s − L_L`. The gradients meet in dL/du and flow back through the
//! normalisation and the encoder; AdamW updates both encoders. Without the bandwidths
//! (τ = 1) the logit is exactly R of Eq. 3.
//!
//! With `encoder.joint_weight > 0` a third space Φ_dg(s, (d, g)) on the joint context is
//! trained beside them as the "w/o factorization" ablation trains its one space (its own
//! margins and its own calibration logit `sim_dg / τ_d`), and the reward takes its similarity
//! in the phase bins the context's own demos reach (see [`ContraModel::reward`]).

use crate::engine::Backend;

use super::batch::EncoderBatch;
use super::config::EncoderConfig;
use super::space::Space;
use crate::irl::method::Abstraction;
use crate::irl::protocol::expert_pool::ExpertPool;

/// Losses of one encoder update (means over the batch).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct EncoderLosses {
    /// Expert-structure pairwise loss per space (Eq. 8).
    pub structure_d: f32,
    pub structure_g: f32,
    /// Expert × learner margin loss per space.
    pub expert_learner_d: f32,
    pub expert_learner_g: f32,
    /// `−E[log D(s_E)]` and `−E[log(1 − D(s_L))]`; their sum is −L_L (Eq. 9).
    pub calib_expert: f32,
    pub calib_learner: f32,
    /// The joint space's four (`encoder.joint_weight > 0`; 0 otherwise): its Eq. 8 and
    /// expert × learner margins, and its own calibration with `D = σ(sim_dg / τ_d)`.
    pub structure_joint: f32,
    pub expert_learner_joint: f32,
    pub calib_joint_expert: f32,
    pub calib_joint_learner: f32,
}

impl EncoderLosses {
    /// The ten parts in metric order (names in `contrairl::LOSS_NAMES_JOINT`; a model
    /// without the joint space reports the first six).
    pub fn parts(&self) -> [f32; 10] {
        [
            self.structure_d,
            self.structure_g,
            self.expert_learner_d,
            self.expert_learner_g,
            self.calib_expert,
            self.calib_learner,
            self.structure_joint,
            self.expert_learner_joint,
            self.calib_joint_expert,
            self.calib_joint_learner,
        ]
    }

    /// L_total = L_E − L_L (Eq. 10), plus the joint space's own where it is trained.
    pub fn total(&self) -> f32 {
        self.parts().iter().sum()
    }

    /// `self + w · other`, part by part (the epoch mean of the updates' losses).
    pub fn add_scaled(&mut self, w: f32, other: &EncoderLosses) {
        let fields = [
            (&mut self.structure_d, other.structure_d),
            (&mut self.structure_g, other.structure_g),
            (&mut self.expert_learner_d, other.expert_learner_d),
            (&mut self.expert_learner_g, other.expert_learner_g),
            (&mut self.calib_expert, other.calib_expert),
            (&mut self.calib_learner, other.calib_learner),
            (&mut self.structure_joint, other.structure_joint),
            (&mut self.expert_learner_joint, other.expert_learner_joint),
            (&mut self.calib_joint_expert, other.calib_joint_expert),
            (&mut self.calib_joint_learner, other.calib_joint_learner),
        ];
        for (sum, v) in fields {
            *sum += w * v;
        }
    }
}

/// Both encoders, the calibration buffers and the expert pool they learn from.
pub struct ContraModel<B: Backend> {
    pub config: EncoderConfig,
    pub dynamics: Space<B>,
    pub goal: Space<B>,
    logit: B::Buf,
    labels: B::Buf,
    dlogit: B::Buf,
    bce: B::Buf,
    pub updates: usize,
    /// `(dynamics, goal)` of every context, for the joint context id (the no-factorisation
    /// ablation and the joint space).
    contexts: Vec<(u32, u32)>,
    /// The joint-context space Φ_dg of `encoder.joint_weight > 0`, with its own calibration.
    pub joint: Option<JointSpace<B>>,
}

/// A third space conditioned on the joint context (d, g) beside the factorised two, trained
/// as the "w/o factorization" ablation's one space and calibrated on its own:
/// `logit_dg = sim_dg / τ_d`, `D_dg = σ(logit_dg)`, BCE as in Eq. 9.
pub struct JointSpace<B: Backend> {
    pub space: Space<B>,
    logit: B::Buf,
    dlogit: B::Buf,
    bce: B::Buf,
}

impl<B: Backend> ContraModel<B> {
    /// Both encoders for `n_dynamics` and `n_goals` factor values; `contexts` lists each
    /// context's `(d, g)`; `infer_rows` is the inference pass size (see [`Space`]).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        b: &B,
        config: &EncoderConfig,
        obs_dim: usize,
        n_dynamics: usize,
        n_goals: usize,
        contexts: &[(u32, u32)],
        infer_rows: usize,
        seed: u64,
    ) -> anyhow::Result<Self> {
        let n = config.batch;
        anyhow::ensure!(
            config.joint_weight == 0.0 || config.factorized,
            "encoder.joint_weight = {} needs encoder.factorized = true",
            config.joint_weight
        );
        // Without factorisation the one space used (the dynamics encoder's) is conditioned on
        // the joint context.
        let n_dynamics = if config.factorized {
            n_dynamics
        } else {
            contexts.len()
        };
        let mut labels = vec![1.0f32; n];
        labels.resize(2 * n, 0.0);
        let joint = if config.joint_weight > 0.0 {
            Some(JointSpace {
                // the seed of the no-factorisation ablation's space: Φ_dg starts where that
                // ablation's Φ starts
                space: Space::new(
                    b,
                    &config.dynamics,
                    config,
                    obs_dim,
                    contexts.len(),
                    infer_rows,
                    seed ^ 0xD,
                )?,
                logit: b.zeros(2 * n)?,
                dlogit: b.zeros(2 * n)?,
                bce: b.zeros(2)?,
            })
        } else {
            None
        };
        Ok(ContraModel {
            dynamics: Space::new(
                b,
                &config.dynamics,
                config,
                obs_dim,
                n_dynamics,
                infer_rows,
                seed ^ 0xD,
            )?,
            goal: Space::new(
                b,
                &config.goal,
                config,
                obs_dim,
                n_goals,
                infer_rows,
                seed ^ 0x6,
            )?,
            logit: b.zeros(2 * n)?,
            labels: b.upload(&labels)?,
            dlogit: b.zeros(2 * n)?,
            bce: b.zeros(2)?,
            config: config.clone(),
            updates: 0,
            contexts: contexts.to_vec(),
            joint,
        })
    }

    /// The factor ids each space is conditioned on: `(d, g)` as given, or, without
    /// factorisation (`encoder.factorized = false`), the joint context id (only the first
    /// space is used then).
    fn space_ids(&self, dynamics: &[u32], goal: &[u32]) -> anyhow::Result<(Vec<u32>, Vec<u32>)> {
        if self.config.factorized {
            return Ok((dynamics.to_vec(), goal.to_vec()));
        }
        Ok((
            joint_ids(&self.contexts, dynamics, goal)?,
            vec![0; goal.len()],
        ))
    }

    /// The phases the model sees: as given, or all 0 without temporal alignment
    /// (`encoder.temporal_alignment = false`: positives are all same-factor pairs and each
    /// factor has one centroid over the whole trajectory).
    fn phases(&self, phase: &[f32]) -> Vec<f32> {
        if self.config.temporal_alignment {
            phase.to_vec()
        } else {
            vec![0.0; phase.len()]
        }
    }

    /// One update of both encoders on `batch` (N expert rows, then N learner rows).
    pub fn update(&mut self, b: &B, batch: &EncoderBatch) -> anyhow::Result<EncoderLosses> {
        let losses = self.loss_and_grads(b, batch)?;
        anyhow::ensure!(
            losses.total().is_finite(),
            "encoder update {} produced a non-finite loss {losses:?}; lower encoder.lr or check the demos",
            self.updates + 1
        );
        self.dynamics.step(b)?;
        if self.config.factorized {
            self.goal.step(b)?;
        }
        if let Some(j) = &mut self.joint {
            j.space.step(b)?;
        }
        self.updates += 1;
        Ok(losses)
    }

    /// L_total of `batch` and its gradient in both encoders' `grads` (no parameter change).
    pub fn loss_and_grads(&mut self, b: &B, batch: &EncoderBatch) -> anyhow::Result<EncoderLosses> {
        let n = self.config.batch;
        anyhow::ensure!(
            batch.phase.len() == 2 * n,
            "encoder batch of {} rows, expected 2N = {}",
            batch.phase.len(),
            2 * n
        );
        let (ids_d, ids_g) = self.space_ids(&batch.dynamics, &batch.goal)?;
        let phase = self.phases(&batch.phase);
        let states = b.upload(&batch.states)?;
        let phase_e = b.upload(&phase[..n])?;
        let mut rows_d = Vec::with_capacity(2 * n * self.dynamics.config.latent);
        self.dynamics
            .centroids
            .gather_into(&ids_d, &phase, &mut rows_d);
        let mut rows_g = Vec::with_capacity(2 * n * self.goal.config.latent);
        if self.config.factorized {
            self.goal.centroids.gather_into(&ids_g, &phase, &mut rows_g);
        } else {
            rows_g.resize(2 * n * self.goal.config.latent, 0.0); // the goal space is unused
        }
        let (cd, cg) = (b.upload(&rows_d)?, b.upload(&rows_g)?);
        let (gd, gg) = (b.upload_u32(&ids_d)?, b.upload_u32(&ids_g)?);
        let (gd_e, gg_e) = (b.upload_u32(&ids_d[..n])?, b.upload_u32(&ids_g[..n])?);
        let cfg = self.config.clone();
        let factorized = cfg.factorized;
        // R = ½ (sim_d + sim_g) (Eq. 3), or sim of the single joint space without factorisation
        let w = if factorized { 0.5 } else { 1.0 };
        self.dynamics
            .forward_and_margins(b, &cfg, &states, &gd, &gd_e, &phase_e, &cd)?;
        b.fill_zero(&mut self.logit)?;
        b.axpy(
            2 * n,
            w / self.dynamics.config.bandwidth,
            &self.dynamics.sim,
            &mut self.logit,
        )?;
        if factorized {
            self.goal
                .forward_and_margins(b, &cfg, &states, &gg, &gg_e, &phase_e, &cg)?;
            b.axpy(
                2 * n,
                w / self.goal.config.bandwidth,
                &self.goal.sim,
                &mut self.logit,
            )?;
        }
        b.bce_logits(
            2,
            n,
            &self.logit,
            &self.labels,
            &mut self.dlogit,
            &mut self.bce,
            0,
        )?;
        self.dynamics
            .backward(b, &states, &gd, &cd, &self.dlogit, w)?;
        let lg = if factorized {
            self.goal.backward(b, &states, &gg, &cg, &self.dlogit, w)?;
            b.read(&self.goal.loss)?
        } else {
            vec![0.0; 2]
        };
        let (ld, bce) = (b.read(&self.dynamics.loss)?, b.read(&self.bce)?);
        let mut losses = EncoderLosses {
            structure_d: ld[0],
            expert_learner_d: ld[1],
            structure_g: lg[0],
            expert_learner_g: lg[1],
            calib_expert: bce[0],
            calib_learner: bce[1],
            ..EncoderLosses::default()
        };
        if let Some(j) = &mut self.joint {
            let ids = joint_ids(&self.contexts, &batch.dynamics, &batch.goal)?;
            let mut rows = Vec::with_capacity(2 * n * j.space.config.latent);
            j.space.centroids.gather_into(&ids, &phase, &mut rows);
            let c = b.upload(&rows)?;
            let (g, g_e) = (b.upload_u32(&ids)?, b.upload_u32(&ids[..n])?);
            j.space
                .forward_and_margins(b, &cfg, &states, &g, &g_e, &phase_e, &c)?;
            b.fill_zero(&mut j.logit)?;
            b.axpy(
                2 * n,
                1.0 / j.space.config.bandwidth,
                &j.space.sim,
                &mut j.logit,
            )?;
            b.bce_logits(2, n, &j.logit, &self.labels, &mut j.dlogit, &mut j.bce, 0)?;
            j.space.backward(b, &states, &g, &c, &j.dlogit, 1.0)?;
            let (l, bce) = (b.read(&j.space.loss)?, b.read(&j.bce)?);
            losses.structure_joint = l[0];
            losses.expert_learner_joint = l[1];
            losses.calib_joint_expert = bce[0];
            losses.calib_joint_learner = bce[1];
        }
        Ok(losses)
    }

    /// Recomputes both spaces' phase centroids from the expert pool (Algorithm 1, phase 2).
    pub fn refresh_centroids(&mut self, b: &B, pool: &ExpertPool) -> anyhow::Result<()> {
        let (ids_d, ids_g) = self.space_ids(&pool.dynamics, &pool.goal)?;
        let phase = self.phases(&pool.phase);
        self.dynamics
            .refresh_centroids(b, &pool.states, &ids_d, &phase)?;
        if let Some(j) = &mut self.joint {
            let ids = joint_ids(&self.contexts, &pool.dynamics, &pool.goal)?;
            j.space.refresh_centroids(b, &pool.states, &ids, &phase)?;
        }
        if self.config.factorized {
            self.goal
                .refresh_centroids(b, &pool.states, &ids_g, &phase)?;
        }
        Ok(())
    }

    /// Φ_d(s, d) and Φ_g(s, g) of normalised `states: (n, obs)` (without factorisation: the
    /// one joint space Φ(s, c)), `(n, latent)` as the encoders output them (Eq. 6 normalises).
    pub fn abstractions(
        &mut self,
        b: &B,
        states: &[f32],
        dynamics: &[u32],
        goal: &[u32],
    ) -> anyhow::Result<Vec<Abstraction>> {
        let (ids_d, ids_g) = self.space_ids(dynamics, goal)?;
        let factorized = self.config.factorized;
        let mut spaces = vec![Abstraction {
            name: if factorized { "Φ_d" } else { "Φ" },
            latent: self.dynamics.config.latent,
            z: self.dynamics.encode(b, states, &ids_d)?,
        }];
        if factorized {
            spaces.push(Abstraction {
                name: "Φ_g",
                latent: self.goal.config.latent,
                z: self.goal.encode(b, states, &ids_g)?,
            });
        }
        if let Some(j) = &mut self.joint {
            let ids = joint_ids(&self.contexts, dynamics, goal)?;
            spaces.push(Abstraction {
                name: "Φ_dg",
                latent: j.space.config.latent,
                z: j.space.encode(b, states, &ids)?,
            });
        }
        Ok(spaces)
    }

    /// The reward of Eq. 3, `R = ½ (sim_d + sim_g)` (or the min or weighted join that
    /// `encoder.reward_combination` names, of the cosines or their angles as
    /// `encoder.reward_similarity` says), of normalised `states: (n, obs)` (without
    /// factorisation: the one joint space's similarity). With the joint space of weight w:
    /// `(1 − w)·R + w·sim_dg` in the `(context, phase bin)` cells that own expert states
    /// reached, R elsewhere.
    pub fn reward(
        &mut self,
        b: &B,
        states: &[f32],
        dynamics: &[u32],
        goal: &[u32],
        phase: &[f32],
    ) -> anyhow::Result<Vec<f32>> {
        let (ids_d, ids_g) = self.space_ids(dynamics, goal)?;
        let phase = self.phases(phase);
        let e = &self.config;
        let (join, w, sim) = (
            e.reward_combination,
            e.reward_min_weight,
            e.reward_similarity,
        );
        let sd = self.dynamics.similarity(b, states, &ids_d, &phase)?;
        if !self.config.factorized {
            return Ok(sd.into_iter().map(|d| sim.apply(d)).collect());
        }
        let sg = self.goal.similarity(b, states, &ids_g, &phase)?;
        let factorised = sd
            .iter()
            .zip(&sg)
            .map(|(&d, &g)| join.join(sim.apply(d), sim.apply(g), w));
        let Some(j) = &mut self.joint else {
            return Ok(factorised.collect());
        };
        // R = (1 − w·cov)·R_factorised + w·cov·sim_dg, cov = 1 where the context's own demos
        // reach the phase bin
        let weight = self.config.joint_weight;
        let ids = joint_ids(&self.contexts, dynamics, goal)?;
        let sj = j.space.similarity(b, states, &ids, &phase)?;
        let c = &j.space.centroids;
        Ok(factorised
            .zip(&sj)
            .zip(ids.iter().zip(&phase))
            .map(|((r, &s), (&id, &psi))| {
                if c.count(id, psi) > 0 {
                    (1.0 - weight) * r + weight * sim.apply(s)
                } else {
                    r
                }
            })
            .collect())
    }
}

/// The joint context id (the index into `contexts`, the `(d, g)` of every context) of every
/// `(d, g)` row.
fn joint_ids(contexts: &[(u32, u32)], dynamics: &[u32], goal: &[u32]) -> anyhow::Result<Vec<u32>> {
    dynamics
        .iter()
        .zip(goal)
        .map(|(&d, &g)| {
            contexts
                .iter()
                .position(|&c| c == (d, g))
                .map(|c| c as u32)
                .ok_or_else(|| anyhow::anyhow!("no context has dynamics {d} and goal {g}"))
        })
        .collect()
}
