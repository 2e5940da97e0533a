//! The C-AIRL discriminator on any [`Backend`]: the shared reward net g_θ(s; c) behind the
//! context-modulated input layer, the per-context shaping nets h_{φ_k}, the structured logit
//! and its BCE loss, one AdamW step; all from the engine's existing kernels.
//!
//! One update on `R = 2rM` rows, context-major: context k's r expert transitions, then its r
//! learner transitions (rows `2rk .. 2r(k+1)`), so the rows are at once the `(R,)` batch of
//! the shared g and the `(M, 2r)` model-major batch of the M shaping nets:
//!
//! ```text
//! g   = g_θ(s; c)                                   (R, 1)    gathered layer + tanh MLP
//! h   = h_φ(s),  h′ = h_φ(s′)                       (M, 2r, 1) batched tanh MLPs (shared φ)
//! f   = g + γ (1 − term) ⊙ h′ − h                   (R,)      AIRL's logit, state-only
//! L   = 1/(2M) Σ_k [ BCE(f_E,k, 1) + BCE(f_L,k, 0) ] (each a mean over its r rows)
//!     + λ_GP · mean_ŝ (‖∇ₛ g(ŝ; c)‖ − 1)²,  ŝ = α s_E + (1 − α) s_L   (rM,)  c_airl.lambda_gp
//! ```
//!
//! (AIRL, Fu et al. 2018, with the log π term dropped for state-only demos and AIRL-ME's
//! per-environment h; `docs/methods.md`.) `(1 − term) ⊙ h′` is `rowwise_dot` with
//! dim 1. Backward: dL/df = (σ(f) − y)/(2Mr); dL/dg = dL/df, dL/dh = −dL/df,
//! dL/dh′ = γ (1 − term) ⊙ dL/df; the two h passes' gradients are summed into one step.
//! The penalty's gradient is the engine's exact double backprop ([`GradPenalty`] with the
//! gathered first layer): its trunk part is added to g's trunk gradient, its table part sent
//! through the descriptor MLP and added to the hypernetwork's.

use crate::algo::params::{load_trained, save_trained};
use crate::data::checkpoint::Checkpoint;
use crate::engine::nn::{
    Adam, AdamConfig, Encoder, EncoderSpec, GradPenalty, InContext, Mlp, MlpSpec, PenaltyNet,
};
use crate::engine::shapes::Act;
use crate::engine::Backend;

use super::config::CAirlConfig;

/// One discriminator batch: rows context-major, `r` expert then `r` learner rows per context.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DiscBatch {
    /// `(R, obs)`, normalised s and s′.
    pub states: Vec<f32>,
    pub next_states: Vec<f32>,
    /// `(R,)`: the episode terminated at s′ (never for expert rows).
    pub terminated: Vec<bool>,
    /// `(rM,)`: the penalty's α of context k's i-th expert and learner rows at `rk + i`
    /// (empty without a penalty).
    pub alpha: Vec<f32>,
}

/// Losses of one update: the total and its expert / learner halves (means over contexts),
/// and how well the logit tells the two apart.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DiscLosses {
    /// `1/M Σ_k BCE(f_E,k, 1)`.
    pub expert: f32,
    /// `1/M Σ_k BCE(f_L,k, 0)`.
    pub learner: f32,
    /// Share of expert rows with f > 0 (classified expert), before the step.
    pub accuracy_expert: f32,
    /// Share of learner rows with f < 0 (classified learner), before the step.
    pub accuracy_learner: f32,
    /// λ_GP P, the weighted gradient penalty (0 without one).
    pub penalty: f32,
}

impl DiscLosses {
    /// L = ½ (expert + learner) + λ_GP P: the mean BCE over all rows and the penalty.
    pub fn total(&self) -> f32 {
        0.5 * (self.expert + self.learner) + self.penalty
    }
}

/// The gradient penalty on g: its weight, the double backprop and its inputs.
struct Penalty<B: Backend> {
    lambda: f32,
    gp: GradPenalty<B>,
    /// `(rM, obs)` interpolates and their contexts `(rM,)`.
    points: B::Buf,
    groups: B::Idx,
    /// The hypernetwork's gradient of the BCE, kept while the penalty's goes through it.
    hyper_grads: B::Buf,
}

/// Shares of rows the logit `f: (R,)` classifies right, `(expert, learner)`, the rows in
/// blocks of `r` expert then `r` learner rows per context; a logit of 0 counts as wrong.
fn classified(logit: &[f32], r: usize) -> (f32, f32) {
    let (mut expert, mut learner) = (0usize, 0usize);
    for block in logit.chunks(2 * r) {
        expert += block[..r].iter().filter(|&&f| f > 0.0).count();
        learner += block[r..].iter().filter(|&&f| f < 0.0).count();
    }
    let half = (logit.len() / 2).max(1) as f32;
    (expert as f32 / half, learner as f32 / half)
}

/// The shared g: the gathered input layer then a tanh trunk to one output.
fn reward_net<B: Backend>(
    b: &B,
    config: &CAirlConfig,
    obs_dim: usize,
    contexts: usize,
    descriptor_dim: usize,
    rows: usize,
    seed: u64,
) -> anyhow::Result<Encoder<B>> {
    let spec = EncoderSpec::tanh(
        obs_dim,
        contexts,
        descriptor_dim,
        &config.hyper_hidden,
        &config.reward_hidden,
        1,
        Act::Identity,
    );
    Ok(Encoder::new(b, spec, rows, seed)?)
}

/// The shaping nets' spec: M tanh MLPs `obs → 1`.
fn shaping_spec(config: &CAirlConfig, obs_dim: usize, contexts: usize) -> MlpSpec {
    let mut sizes = vec![obs_dim];
    sizes.extend_from_slice(&config.shaping_hidden);
    sizes.push(1);
    MlpSpec {
        models: contexts,
        sizes,
        hidden: Act::Tanh,
        output: Act::Identity,
    }
}

/// g, the shaping nets, their optimisers, the update buffers and inference copies.
pub struct Discriminator<B: Backend> {
    pub gamma: f32,
    pub contexts: usize,
    /// Expert (and learner) rows per context of an update.
    pub per_context: usize,
    /// Descriptor of every context `(M, c_dim)`.
    descriptors: B::Buf,
    pub g: Encoder<B>,
    /// h_φ on s; it owns the parameters and the summed gradient.
    pub h: Mlp<B>,
    /// h_φ on s′ (a copy of `h`'s parameters after every step).
    h_next: Mlp<B>,
    opt_hyper: Adam<B>,
    opt_trunk: Adam<B>,
    opt_h: Adam<B>,
    /// Context of every update row `(R,)` and the BCE labels `(R,)`.
    row_contexts: B::Idx,
    labels: B::Buf,
    mask: B::Buf,
    masked: B::Buf,
    logit: B::Buf,
    dlogit: B::Buf,
    dg: B::Buf,
    dh: B::Buf,
    dh_next: B::Buf,
    loss: B::Buf,
    penalty: Option<Penalty<B>>,
    /// Inference: g over `infer_rows` rows, h over `infer_per_context` rows of each context.
    g_infer: Encoder<B>,
    h_infer: Mlp<B>,
    pub infer_rows: usize,
    pub infer_per_context: usize,
    pub updates: usize,
}

impl<B: Backend> Discriminator<B> {
    /// For `contexts` contexts with `descriptors: (M, c_dim)` (row-major), updates of
    /// `per_context` expert + as many learner rows per context, inference passes of
    /// `infer_per_context` rows per context.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        b: &B,
        config: &CAirlConfig,
        gamma: f32,
        obs_dim: usize,
        descriptors: &[f32],
        contexts: usize,
        per_context: usize,
        infer_per_context: usize,
        seed: u64,
    ) -> anyhow::Result<Self> {
        let c_dim = descriptors.len() / contexts;
        let rows = 2 * per_context * contexts;
        let infer_rows = infer_per_context * contexts;
        let g = reward_net(b, config, obs_dim, contexts, c_dim, rows, seed)?;
        let g_infer = reward_net(b, config, obs_dim, contexts, c_dim, infer_rows, seed)?;
        let hs = shaping_spec(config, obs_dim, contexts);
        let h_seed = seed ^ 0x5_4A9E;
        let h = Mlp::new(b, hs.clone(), 2 * per_context, h_seed)?;
        let h_next = Mlp::new(b, hs.clone(), 2 * per_context, h_seed)?;
        let h_infer = Mlp::new(b, hs, infer_per_context, h_seed)?;
        let adam = AdamConfig::adamw(config.lr, config.weight_decay);
        let ids: Vec<u32> = (0..rows).map(|i| (i / (2 * per_context)) as u32).collect();
        let labels: Vec<f32> = (0..rows)
            .map(|i| f32::from(u8::from(i % (2 * per_context) < per_context)))
            .collect();
        let z = |n: usize| b.zeros(n);
        let rm = per_context * contexts;
        let penalty = if config.lambda_gp > 0.0 {
            let groups: Vec<u32> = (0..rm).map(|i| (i / per_context) as u32).collect();
            Some(Penalty {
                lambda: config.lambda_gp,
                gp: GradPenalty::gathered(b, g.input.dims, &g.trunk.spec, rm)?,
                points: z(rm * obs_dim)?,
                groups: b.upload_u32(&groups)?,
                hyper_grads: z(b.len(&g.input.ctx.grads))?,
            })
        } else {
            None
        };
        Ok(Discriminator {
            gamma,
            contexts,
            per_context,
            descriptors: b.upload(descriptors)?,
            opt_hyper: Adam::new(b, adam, b.len(&g.input.ctx.params))?,
            opt_trunk: Adam::new(b, adam, b.len(&g.trunk.params))?,
            opt_h: Adam::new(b, adam, b.len(&h.params))?,
            row_contexts: b.upload_u32(&ids)?,
            labels: b.upload(&labels)?,
            mask: z(rows)?,
            masked: z(rows)?,
            logit: z(rows)?,
            dlogit: z(rows)?,
            dg: z(rows)?,
            dh: z(rows)?,
            dh_next: z(rows)?,
            loss: z(2 * contexts)?,
            penalty,
            g,
            h,
            h_next,
            g_infer,
            h_infer,
            infer_rows,
            infer_per_context,
            updates: 0,
        })
    }

    /// Rows of an update, `R = 2rM`.
    pub fn rows(&self) -> usize {
        2 * self.per_context * self.contexts
    }

    /// L of `batch` and its gradient in `g`'s and `h`'s `grads` (no parameter change).
    pub fn loss_and_grads(&mut self, b: &B, batch: &DiscBatch) -> anyhow::Result<DiscLosses> {
        let (rows, r, m) = (self.rows(), self.per_context, self.contexts);
        anyhow::ensure!(
            batch.terminated.len() == rows,
            "C-AIRL batch of {} rows, expected 2 · {r} · {m} = {rows}",
            batch.terminated.len()
        );
        let s = b.upload(&batch.states)?;
        let s_next = b.upload(&batch.next_states)?;
        let mask: Vec<f32> = batch
            .terminated
            .iter()
            .map(|&t| if t { 0.0 } else { 1.0 })
            .collect();
        b.write(&mut self.mask, &mask)?;
        // f = g + γ (1 − term) ⊙ h′ − h
        self.g
            .forward(b, InContext::new(&self.descriptors, &s, &self.row_contexts))?;
        self.h.forward(b, &s)?;
        self.h_next.forward(b, &s_next)?;
        b.rowwise_dot(rows, 1, self.h_next.output(), &self.mask, &mut self.masked)?;
        b.fill_zero(&mut self.logit)?;
        b.axpy(rows, 1.0, self.g.trunk.output(), &mut self.logit)?;
        b.axpy(rows, self.gamma, &self.masked, &mut self.logit)?;
        b.axpy(rows, -1.0, self.h.output(), &mut self.logit)?;
        // 2M blocks of r rows: (expert, learner) of every context, each BCE a mean over r
        b.bce_logits(
            2 * m,
            r,
            &self.logit,
            &self.labels,
            &mut self.dlogit,
            &mut self.loss,
            0,
        )?;
        let w = 1.0 / (2 * m) as f32;
        b.fill_zero(&mut self.dg)?;
        b.axpy(rows, w, &self.dlogit, &mut self.dg)?;
        let rows_in = InContext::new(&self.descriptors, &s, &self.row_contexts);
        self.g.backward(b, rows_in, &self.dg)?;
        b.fill_zero(&mut self.dh)?;
        b.axpy(rows, -w, &self.dlogit, &mut self.dh)?;
        self.h.backward(b, &s, &self.dh, None)?;
        b.rowwise_dot(rows, 1, &self.dlogit, &self.mask, &mut self.masked)?;
        b.fill_zero(&mut self.dh_next)?;
        b.axpy(rows, self.gamma * w, &self.masked, &mut self.dh_next)?;
        self.h_next.backward(b, &s_next, &self.dh_next, None)?;
        let n = b.len(&self.h.grads);
        b.axpy(n, 1.0, &self.h_next.grads, &mut self.h.grads)?;
        let penalty = self.add_penalty(b, batch)?;
        let loss = b.read(&self.loss)?;
        let mean = |k: usize| loss.iter().skip(k).step_by(2).sum::<f32>() / m as f32;
        let (expert_right, learner_right) = classified(&b.read(&self.logit)?, r);
        Ok(DiscLosses {
            expert: mean(0),
            learner: mean(1),
            accuracy_expert: expert_right,
            accuracy_learner: learner_right,
            penalty,
        })
    }

    /// With a penalty: λ P at the batch's interpolates, its gradient added to g's (after the
    /// BCE's backward, on the same forward of the descriptor MLP); `Ok(0)` without one.
    fn add_penalty(&mut self, b: &B, batch: &DiscBatch) -> anyhow::Result<f32> {
        let (r, m, rows) = (self.per_context, self.contexts, self.rows());
        let Some(pen) = self.penalty.as_mut() else {
            return Ok(0.0);
        };
        anyhow::ensure!(
            batch.alpha.len() == r * m,
            "C-AIRL batch with {} penalty weights α, expected {r} · {m} = {}",
            batch.alpha.len(),
            r * m
        );
        // ŝ = α s_E + (1 − α) s_L, context k's i-th pair at rows 2rk + i and 2rk + r + i
        let o = batch.states.len() / rows;
        let mut points = Vec::with_capacity(r * m * o);
        for (j, &a) in batch.alpha.iter().enumerate() {
            let (k, i) = (j / r, j % r);
            let (e, l) = (2 * r * k + i, 2 * r * k + r + i);
            let (se, sl) = (
                &batch.states[e * o..(e + 1) * o],
                &batch.states[l * o..(l + 1) * o],
            );
            points.extend(se.iter().zip(sl).map(|(&x, &y)| a * x + (1.0 - a) * y));
        }
        b.write(&mut pen.points, &points)?;
        let net = PenaltyNet {
            params: &self.g.trunk.params,
            gathered: Some((self.g.input.ctx.output(), &pen.groups)),
        };
        let p = pen.gp.penalty(b, net, &pen.points, Some(pen.lambda))?;
        let n = b.len(&self.g.trunk.grads);
        b.axpy(n, 1.0, &pen.gp.grads, &mut self.g.trunk.grads)?;
        let dtable = pen
            .gp
            .dtable
            .as_ref()
            .expect("a gathered penalty has dtable");
        let ctx = &mut self.g.input.ctx;
        let n = b.len(&ctx.grads);
        b.copy(&ctx.grads, 0, &mut pen.hyper_grads, 0, n)?;
        ctx.backward(b, &self.descriptors, dtable, None)?;
        b.axpy(n, 1.0, &pen.hyper_grads, &mut ctx.grads)?;
        Ok(pen.lambda * p)
    }

    /// One update: the loss, its gradient and an AdamW step of g (both parameter buffers)
    /// and h; the h′ and inference copies follow.
    pub fn update(&mut self, b: &B, batch: &DiscBatch) -> anyhow::Result<DiscLosses> {
        let l = self.loss_and_grads(b, batch)?;
        anyhow::ensure!(
            l.total().is_finite(),
            "C-AIRL update {} produced a non-finite loss {l:?}; lower c_airl.lr or check the demos",
            self.updates + 1
        );
        self.opt_hyper
            .step(b, &mut self.g.input.ctx.params, &self.g.input.ctx.grads)?;
        self.opt_trunk
            .step(b, &mut self.g.trunk.params, &self.g.trunk.grads)?;
        self.opt_h.step(b, &mut self.h.params, &self.h.grads)?;
        self.updates += 1;
        self.sync(b)?;
        Ok(l)
    }

    /// The copies (h on s′, inference nets) take the trained parameters (after every step
    /// and load; call it after changing parameters by hand).
    pub fn sync(&mut self, b: &B) -> anyhow::Result<()> {
        let n = b.len(&self.h.params);
        b.copy(&self.h.params, 0, &mut self.h_next.params, 0, n)?;
        b.copy(&self.h.params, 0, &mut self.h_infer.params, 0, n)?;
        self.g_infer.copy_from(b, &self.g)?;
        Ok(())
    }

    /// g_θ(s; c) `(n,)` of normalised `states: (n, obs)` in contexts `contexts: (n,)`.
    pub fn reward_g(
        &mut self,
        b: &B,
        states: &[f32],
        contexts: &[u32],
    ) -> anyhow::Result<Vec<f32>> {
        let o = states.len() / contexts.len().max(1);
        let n = self.infer_rows;
        let mut out = Vec::with_capacity(contexts.len());
        for (rows, c) in states.chunks(n * o).zip(contexts.chunks(n)) {
            let mut x = rows.to_vec();
            x.resize(n * o, 0.0);
            let mut ids = c.to_vec();
            ids.resize(n, 0);
            let (xb, ib) = (b.upload(&x)?, b.upload_u32(&ids)?);
            self.g_infer
                .forward(b, InContext::new(&self.descriptors, &xb, &ib))?;
            out.extend_from_slice(&b.read(self.g_infer.trunk.output())?[..c.len()]);
        }
        Ok(out)
    }

    /// h_{φ_c}(s) `(n,)` of normalised `states: (n, obs)` in contexts `contexts: (n,)`: each
    /// pass fills every context's block with up to `infer_per_context` of its rows.
    pub fn shaping(&mut self, b: &B, states: &[f32], contexts: &[u32]) -> anyhow::Result<Vec<f32>> {
        let o = states.len() / contexts.len().max(1);
        let (m, per) = (self.contexts, self.infer_per_context);
        let mut rows_of: Vec<Vec<usize>> = vec![Vec::new(); m];
        for (i, &c) in contexts.iter().enumerate() {
            rows_of[c as usize].push(i);
        }
        let passes = rows_of
            .iter()
            .map(|r| r.len().div_ceil(per))
            .max()
            .unwrap_or(0);
        let mut out = vec![0.0f32; contexts.len()];
        for p in 0..passes {
            let mut x = vec![0.0f32; m * per * o];
            for (k, rows) in rows_of.iter().enumerate() {
                for (j, &i) in rows.iter().skip(p * per).take(per).enumerate() {
                    x[(k * per + j) * o..(k * per + j + 1) * o]
                        .copy_from_slice(&states[i * o..(i + 1) * o]);
                }
            }
            let xb = b.upload(&x)?;
            self.h_infer.forward(b, &xb)?;
            let h = b.read(self.h_infer.output())?;
            for (k, rows) in rows_of.iter().enumerate() {
                for (j, &i) in rows.iter().skip(p * per).take(per).enumerate() {
                    out[i] = h[k * per + j];
                }
            }
        }
        Ok(out)
    }

    /// Both networks under `<name>.<part>`, their optimisers' moments under `<name>.<part>.adam`.
    pub fn save(&self, b: &B, ck: &mut Checkpoint, name: &str) -> anyhow::Result<()> {
        let parts = [
            ("g.hyper", &self.g.input.ctx.params, &self.opt_hyper),
            ("g.trunk", &self.g.trunk.params, &self.opt_trunk),
            ("h", &self.h.params, &self.opt_h),
        ];
        save_trained(b, ck, name, &parts)?;
        ck.meta(&format!("{name}.updates"), self.updates);
        Ok(())
    }

    pub fn load(&mut self, b: &B, ck: &Checkpoint, name: &str) -> anyhow::Result<()> {
        let mut parts = [
            ("g.hyper", &mut self.g.input.ctx.params, &mut self.opt_hyper),
            ("g.trunk", &mut self.g.trunk.params, &mut self.opt_trunk),
            ("h", &mut self.h.params, &mut self.opt_h),
        ];
        load_trained(b, ck, name, &mut parts)?;
        self.updates = ck.get_meta(&format!("{name}.updates"))?.parse()?;
        self.sync(b)
    }
}
