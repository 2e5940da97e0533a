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

use rand_chacha::ChaCha8Rng;

use crate::algo::params::{load_trained, save_trained};
use crate::data::checkpoint::{Checkpoint, Tensor};
use crate::engine::nn::{Adam, AdamConfig, Encoder, EncoderSpec};
use crate::engine::Backend;

use super::centroids::PhaseCentroids;
use super::config::{EncoderConfig, Sampling, SpaceConfig};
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

/// One latent space: its encoder, optimiser, centroids and update buffers.
pub struct Space<B: Backend> {
    pub config: SpaceConfig,
    pub groups: usize,
    /// One-hot descriptors of the factor values `(G, G)`.
    descriptors: B::Buf,
    pub encoder: Encoder<B>,
    /// Inference passes (reward relabelling, buffer refresh, evaluation): a full one of the
    /// SAC batch of all agents, so relabelling a batch is one pass without padding, and a
    /// small one for the few rows a cached relabel still needs (`run.relabel_cache`).
    infer: [InferPass<B>; 2],
    opt_ctx: Adam<B>,
    opt_trunk: Adam<B>,
    pub centroids: PhaseCentroids,
    n: usize,
    u: B::Buf,
    norms: B::Buf,
    u_e: B::Buf,
    u_l: B::Buf,
    du_pair: B::Buf,
    du_cross_e: B::Buf,
    du_cross_l: B::Buf,
    du_marg: B::Buf,
    du: B::Buf,
    dz: B::Buf,
    sim: B::Buf,
    dsim: B::Buf,
    du_cal: B::Buf,
    dc_unused: B::Buf,
    loss: B::Buf,
}

/// One inference pass of `rows` rows: a copy of the encoder and its buffers.
struct InferPass<B: Backend> {
    rows: usize,
    encoder: Encoder<B>,
    /// `(rows, k)` unit latents, `(rows,)` norms, `(rows, k)` centroids, `(rows,)` cosines.
    u: B::Buf,
    norms: B::Buf,
    c: B::Buf,
    sim: B::Buf,
}

impl<B: Backend> InferPass<B> {
    fn new(b: &B, spec: EncoderSpec, rows: usize, seed: u64) -> anyhow::Result<Self> {
        let k = spec.latent;
        Ok(InferPass {
            rows,
            encoder: Encoder::new(b, spec, rows, seed)?,
            u: b.zeros(rows * k)?,
            norms: b.zeros(rows)?,
            c: b.zeros(rows * k)?,
            sim: b.zeros(rows)?,
        })
    }
}

/// Rows of the small inference pass: 1/16 of the full one (at least 1).
fn small_pass_rows(infer_rows: usize) -> usize {
    (infer_rows / 16).max(1)
}

fn one_hot(g: usize) -> Vec<f32> {
    let mut v = vec![0.0; g * g];
    for i in 0..g {
        v[i * g + i] = 1.0;
    }
    v
}

impl<B: Backend> Space<B> {
    fn new(
        b: &B,
        config: &SpaceConfig,
        train: &EncoderConfig,
        obs_dim: usize,
        groups: usize,
        infer_rows: usize,
        seed: u64,
    ) -> anyhow::Result<Self> {
        let spec = EncoderSpec {
            state_dim: obs_dim,
            groups,
            descriptor_dim: groups,
            hyper_hidden: config.hyper_hidden.clone(),
            hidden: config.hidden.clone(),
            latent: config.latent,
        };
        let n = train.batch;
        let k = config.latent;
        let encoder = Encoder::new(b, spec.clone(), 2 * n, seed)?;
        let infer = [
            InferPass::new(b, spec.clone(), infer_rows, seed)?,
            InferPass::new(b, spec, small_pass_rows(infer_rows), seed)?,
        ];
        let adam = AdamConfig {
            lr: train.lr,
            weight_decay: train.weight_decay,
            ..AdamConfig::default()
        };
        let z = |len: usize| b.zeros(len);
        Ok(Space {
            opt_ctx: Adam::new(b, adam, b.len(&encoder.input.ctx.params))?,
            opt_trunk: Adam::new(b, adam, b.len(&encoder.trunk.params))?,
            descriptors: b.upload(&one_hot(groups))?,
            centroids: PhaseCentroids::compute(
                &[],
                &[],
                &[],
                groups,
                train.phase_bins,
                k,
                train.phase_tolerance,
            ),
            config: config.clone(),
            groups,
            encoder,
            infer,
            n,
            u: z(2 * n * k)?,
            norms: z(2 * n)?,
            u_e: z(n * k)?,
            u_l: z(n * k)?,
            du_pair: z(n * k)?,
            du_cross_e: z(n * k)?,
            du_cross_l: z(n * k)?,
            du_marg: z(2 * n * k)?,
            du: z(2 * n * k)?,
            dz: z(2 * n * k)?,
            sim: z(2 * n)?,
            dsim: z(2 * n)?,
            du_cal: z(2 * n * k)?,
            dc_unused: z(2 * n * k)?,
            loss: z(2)?,
        })
    }

    /// Forward of the update batch and the margin losses: fills `u`, `sim`, `du_marg`.
    #[allow(clippy::too_many_arguments)]
    fn forward_and_margins(
        &mut self,
        b: &B,
        train: &EncoderConfig,
        states: &B::Buf,
        groups: &B::Idx,
        expert_groups: &B::Idx,
        expert_phase: &B::Buf,
        centroid_rows: &B::Buf,
    ) -> anyhow::Result<()> {
        let (n, k) = (self.n, self.config.latent);
        self.encoder.forward(b, &self.descriptors, states, groups)?;
        b.l2_normalize(
            2 * n,
            k,
            self.encoder.output(),
            &mut self.u,
            &mut self.norms,
        )?;
        b.copy(&self.u, 0, &mut self.u_e, 0, n * k)?;
        b.copy(&self.u, n * k, &mut self.u_l, 0, n * k)?;
        b.pairwise_margin(
            &train.pairwise(&self.config, n),
            &self.u_e,
            expert_groups,
            expert_phase,
            &mut self.du_pair,
            &mut self.loss,
            0,
        )?;
        b.cross_margin(
            &train.cross(&self.config, n),
            &self.u_e,
            &self.u_l,
            &mut self.du_cross_e,
            &mut self.du_cross_l,
            &mut self.loss,
            1,
        )?;
        b.copy(&self.du_pair, 0, &mut self.du_marg, 0, n * k)?;
        b.copy(&self.du_cross_l, 0, &mut self.du_marg, n * k, n * k)?;
        b.axpy(n * k, 1.0, &self.du_cross_e, &mut self.du_marg)?;
        b.rowwise_dot(2 * n, k, &self.u, centroid_rows, &mut self.sim)?;
        Ok(())
    }

    /// From dL/dlogit `(2N,)` (the logit holding `weight · sim / τ` of this space): dL/du of the calibration, plus the margins' dL/du, back
    /// through the normalisation and the encoder (fills the encoder's `grads`).
    fn backward(
        &mut self,
        b: &B,
        states: &B::Buf,
        groups: &B::Idx,
        centroid_rows: &B::Buf,
        dlogit: &B::Buf,
        weight: f32,
    ) -> anyhow::Result<()> {
        let (n, k) = (self.n, self.config.latent);
        b.fill_zero(&mut self.dsim)?;
        b.axpy(
            2 * n,
            weight / self.config.bandwidth,
            dlogit,
            &mut self.dsim,
        )?;
        b.rowwise_dot_backward(
            2 * n,
            k,
            &self.u,
            centroid_rows,
            &self.dsim,
            &mut self.du_cal,
            &mut self.dc_unused,
        )?;
        b.copy(&self.du_cal, 0, &mut self.du, 0, 2 * n * k)?;
        b.axpy(2 * n * k, 1.0, &self.du_marg, &mut self.du)?;
        b.l2_normalize_backward(2 * n, k, &self.u, &self.norms, &self.du, &mut self.dz)?;
        self.encoder
            .backward(b, &self.descriptors, states, groups, &self.dz)?;
        Ok(())
    }

    /// One AdamW step of both parameter buffers on the gradients of [`Space::backward`], then
    /// the inference copy of the encoder follows.
    fn step(&mut self, b: &B) -> anyhow::Result<()> {
        self.opt_ctx.step(
            b,
            &mut self.encoder.input.ctx.params,
            &self.encoder.input.ctx.grads,
        )?;
        self.opt_trunk
            .step(b, &mut self.encoder.trunk.params, &self.encoder.trunk.grads)?;
        self.sync_infer(b)
    }

    /// Copies the trained parameters into the inference encoders (after every step and load;
    /// all start from the same seed).
    fn sync_infer(&mut self, b: &B) -> anyhow::Result<()> {
        for pass in &mut self.infer {
            let n = b.len(&self.encoder.input.ctx.params);
            b.copy(
                &self.encoder.input.ctx.params,
                0,
                &mut pass.encoder.input.ctx.params,
                0,
                n,
            )?;
            let n = b.len(&self.encoder.trunk.params);
            b.copy(
                &self.encoder.trunk.params,
                0,
                &mut pass.encoder.trunk.params,
                0,
                n,
            )?;
        }
        Ok(())
    }

    /// `(start, len, pass)` chunks covering `n` rows: full passes, the last chunk on the
    /// small pass where it fits.
    fn chunks(&self, n: usize) -> Vec<(usize, usize, usize)> {
        let (full, small) = (self.infer[0].rows, self.infer[1].rows);
        let mut out = Vec::new();
        let mut at = 0;
        while at < n {
            let len = (n - at).min(full);
            out.push((at, len, usize::from(len <= small)));
            at += len;
        }
        out
    }

    /// Raw latents `(n, k)` of normalised `states: (n, obs)` with factor ids `groups`.
    pub fn encode(&mut self, b: &B, states: &[f32], groups: &[u32]) -> anyhow::Result<Vec<f32>> {
        let o = states.len() / groups.len().max(1);
        let k = self.config.latent;
        let mut out = Vec::with_capacity(groups.len() * k);
        for (at, len, p) in self.chunks(groups.len()) {
            let pass = &mut self.infer[p];
            let g = &groups[at..at + len];
            let (x, ids) = pad(&states[at * o..(at + len) * o], g, o, pass.rows);
            let xb = b.upload(&x)?;
            let gb = b.upload_u32(&ids)?;
            pass.encoder.forward(b, &self.descriptors, &xb, &gb)?;
            let z = b.read(pass.encoder.output())?;
            out.extend_from_slice(&z[..len * k]);
        }
        Ok(out)
    }

    /// The phase centroids (Eq. 4–5) of expert `states` with factor ids `groups` at `phases`,
    /// on the grid and tolerance the centroids were made with.
    fn refresh_centroids(
        &mut self,
        b: &B,
        states: &[f32],
        groups: &[u32],
        phases: &[f32],
    ) -> anyhow::Result<()> {
        let z = self.encode(b, states, groups)?;
        let c = &self.centroids;
        self.centroids =
            PhaseCentroids::compute(&z, groups, phases, self.groups, c.bins, c.dim, c.delta);
        Ok(())
    }

    /// `sim(Φ(s, c), z̄_c(ψ))` of every row (one term of Eq. 3).
    pub fn similarity(
        &mut self,
        b: &B,
        states: &[f32],
        groups: &[u32],
        phases: &[f32],
    ) -> anyhow::Result<Vec<f32>> {
        let o = states.len() / groups.len().max(1);
        let k = self.config.latent;
        let mut out = Vec::with_capacity(groups.len());
        let mut c = Vec::with_capacity(self.infer[0].rows * k);
        for (at, len, p) in self.chunks(groups.len()) {
            let pass = &mut self.infer[p];
            let (g, ph) = (&groups[at..at + len], &phases[at..at + len]);
            let (x, ids) = pad(&states[at * o..(at + len) * o], g, o, pass.rows);
            c.clear();
            self.centroids.gather_into(g, ph, &mut c);
            c.resize(pass.rows * k, 0.0);
            let xb = b.upload(&x)?;
            let gb = b.upload_u32(&ids)?;
            b.write(&mut pass.c, &c)?;
            pass.encoder.forward(b, &self.descriptors, &xb, &gb)?;
            b.l2_normalize(
                pass.rows,
                k,
                pass.encoder.output(),
                &mut pass.u,
                &mut pass.norms,
            )?;
            b.rowwise_dot(pass.rows, k, &pass.u, &pass.c, &mut pass.sim)?;
            let sim = b.read(&pass.sim)?;
            out.extend_from_slice(&sim[..len]);
        }
        Ok(out)
    }

    /// The encoder and its optimisers under `<name>.<part>` (see [`save_trained`]), and the
    /// centroid buffers.
    pub(super) fn save(&self, b: &B, ck: &mut Checkpoint, name: &str) -> anyhow::Result<()> {
        let parts = [
            ("hyper", &self.encoder.input.ctx.params, &self.opt_ctx),
            ("trunk", &self.encoder.trunk.params, &self.opt_trunk),
        ];
        save_trained(b, ck, name, &parts)?;
        let c = &self.centroids;
        ck.insert(
            &format!("{name}.centroids"),
            Tensor::f32(&[c.groups, c.bins, c.dim], &c.data),
        );
        let counts: Vec<f32> = c.counts.iter().map(|&n| n as f32).collect();
        ck.insert(
            &format!("{name}.centroid_counts"),
            Tensor::f32(&[c.groups, c.bins], &counts),
        );
        Ok(())
    }

    pub(super) fn load(
        &mut self,
        b: &B,
        ck: &Checkpoint,
        path: &std::path::Path,
        name: &str,
    ) -> anyhow::Result<()> {
        let mut parts = [
            (
                "hyper",
                &mut self.encoder.input.ctx.params,
                &mut self.opt_ctx,
            ),
            ("trunk", &mut self.encoder.trunk.params, &mut self.opt_trunk),
        ];
        load_trained(b, ck, path, name, &mut parts)?;
        self.sync_infer(b)?;
        let c = &mut self.centroids;
        let data = ck.tensor(
            path,
            &format!("{name}.centroids"),
            &[c.groups, c.bins, c.dim],
        )?;
        c.data = data.iter().map(|&x| x as f32).collect();
        let counts = ck.tensor(
            path,
            &format!("{name}.centroid_counts"),
            &[c.groups, c.bins],
        )?;
        c.counts = counts.iter().map(|&x| x as u32).collect();
        Ok(())
    }
}

/// Pads a chunk of rows to `n` rows (zero states, group 0).
fn pad(rows: &[f32], groups: &[u32], o: usize, n: usize) -> (Vec<f32>, Vec<u32>) {
    let mut x = rows.to_vec();
    x.resize(n * o, 0.0);
    let mut ids = groups.to_vec();
    ids.resize(n, 0);
    (x, ids)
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
    if sigma == 0.0 {
        return;
    }
    let normal = rand_distr::Normal::new(0.0f32, sigma).expect("sigma is validated finite");
    for x in &mut batch.states {
        *x += rand_distr::Distribution::sample(&normal, rng);
    }
}
