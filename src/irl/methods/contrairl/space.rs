//! One latent space of ConTraIRL (Φ_d, Φ_g, or the joint Φ_dg): its context-modulated
//! encoder and AdamW optimisers, the phase centroids (Eq. 4–5), the buffers of its update
//! (Eq. 7–9 in this space) and the inference passes that give the reward's similarity.

use crate::algo::params::{load_trained, save_trained};
use crate::data::checkpoint::{Checkpoint, Tensor};
use crate::engine::nn::{Adam, AdamConfig, Encoder, EncoderSpec, InContext};
use crate::engine::shapes::Act;
use crate::engine::Backend;

use super::centroids::PhaseCentroids;
use super::config::{EncoderConfig, SpaceConfig};

/// One latent space: its encoder, optimiser, centroids and update buffers.
pub struct Space<B: Backend> {
    pub config: SpaceConfig,
    pub groups: usize,
    /// One-hot descriptors of the factor values `(G, G)`.
    pub(super) descriptors: B::Buf,
    pub encoder: Encoder<B>,
    /// Inference passes (reward relabelling, buffer refresh, evaluation): a full one of the
    /// SAC batch of all agents, so relabelling a batch is one pass without padding, and a
    /// small one for the few rows a cached relabel still needs (`run.relabel_cache`).
    infer: [InferPass<B>; 2],
    pub(super) opt_ctx: Adam<B>,
    pub(super) opt_trunk: Adam<B>,
    pub centroids: PhaseCentroids,
    pub(super) n: usize,
    pub(super) u: B::Buf,
    pub(super) norms: B::Buf,
    pub(super) u_e: B::Buf,
    pub(super) u_l: B::Buf,
    pub(super) du_pair: B::Buf,
    pub(super) du_cross_e: B::Buf,
    pub(super) du_cross_l: B::Buf,
    pub(super) du_marg: B::Buf,
    pub(super) du: B::Buf,
    pub(super) dz: B::Buf,
    pub(super) sim: B::Buf,
    pub(super) dsim: B::Buf,
    pub(super) du_cal: B::Buf,
    pub(super) dc_unused: B::Buf,
    pub(super) loss: B::Buf,
}

/// One inference pass of `rows` rows: a copy of the encoder and its buffers.
struct InferPass<B: Backend> {
    pub(super) rows: usize,
    pub(super) encoder: Encoder<B>,
    /// `(rows, k)` unit latents, `(rows,)` norms, `(rows, k)` centroids, `(rows,)` cosines.
    pub(super) u: B::Buf,
    pub(super) norms: B::Buf,
    pub(super) c: B::Buf,
    pub(super) sim: B::Buf,
}

impl<B: Backend> InferPass<B> {
    pub(super) fn new(b: &B, spec: EncoderSpec, rows: usize, seed: u64) -> anyhow::Result<Self> {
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
    pub(super) fn new(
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
            act: Act::Relu,
            output: Act::Identity,
        };
        let n = train.batch;
        let k = config.latent;
        let encoder = Encoder::new(b, spec.clone(), 2 * n, seed)?;
        let infer = [
            InferPass::new(b, spec.clone(), infer_rows, seed)?,
            InferPass::new(b, spec, small_pass_rows(infer_rows), seed)?,
        ];
        let adam = AdamConfig::adamw(train.lr, train.weight_decay);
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
    pub(super) fn forward_and_margins(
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
        self.encoder
            .forward(b, InContext::new(&self.descriptors, states, groups))?;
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
    pub(super) fn backward(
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
        self.encoder.backward(
            b,
            InContext::new(&self.descriptors, states, groups),
            &self.dz,
        )?;
        Ok(())
    }

    /// One AdamW step of both parameter buffers on the gradients of [`Space::backward`], then
    /// the inference copy of the encoder follows.
    pub(super) fn step(&mut self, b: &B) -> anyhow::Result<()> {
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
    pub(super) fn sync_infer(&mut self, b: &B) -> anyhow::Result<()> {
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
    pub(super) fn chunks(&self, n: usize) -> Vec<(usize, usize, usize)> {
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
            pass.encoder
                .forward(b, InContext::new(&self.descriptors, &xb, &gb))?;
            let z = b.read(pass.encoder.output())?;
            out.extend_from_slice(&z[..len * k]);
        }
        Ok(out)
    }

    /// The phase centroids (Eq. 4–5) of expert `states` with factor ids `groups` at `phases`,
    /// on the grid and tolerance the centroids were made with.
    pub(super) fn refresh_centroids(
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
            pass.encoder
                .forward(b, InContext::new(&self.descriptors, &xb, &gb))?;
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

    pub(super) fn load(&mut self, b: &B, ck: &Checkpoint, name: &str) -> anyhow::Result<()> {
        let mut parts = [
            (
                "hyper",
                &mut self.encoder.input.ctx.params,
                &mut self.opt_ctx,
            ),
            ("trunk", &mut self.encoder.trunk.params, &mut self.opt_trunk),
        ];
        load_trained(b, ck, name, &mut parts)?;
        self.sync_infer(b)?;
        let c = &mut self.centroids;
        let data = ck.tensor(&format!("{name}.centroids"), &[c.groups, c.bins, c.dim])?;
        c.data = data.iter().map(|&x| x as f32).collect();
        let counts = ck.tensor(&format!("{name}.centroid_counts"), &[c.groups, c.bins])?;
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
