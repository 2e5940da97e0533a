//! TraIRL's networks on any [`Backend`] and its three updates (`docs/methods.md`): the
//! conditioned VAE encoder E_ω(s; c) → (μ, log σ²), the per-context decoder heads, the WGAN
//! critic D(z) with its exact gradient penalty, and the reward r_θ(z).
//!
//! A critic / VAE batch holds `R = 2rM` rows: rows `0..rM` are expert states, context-major
//! (context k's r rows at `rk..r(k+1)`), rows `rM..2rM` learner states in the same layout, so
//! the expert half is at once the `(M, r, ·)` model-major batch of the M decoder heads.
//!
//! ```text
//! z̄ = μ_ω(s; c),  z̃ = μ + e^{½ lv} ⊙ ε          (n, latent)   lv = clamp(log σ², ±10)
//! gap  = Σ_k [ mean_{L_k} D(z̄) − mean_{E_k} D(z̄) ]
//! L_D  = gap + λ_GP · mean_ẑ (‖∇_ẑ D(ẑ)‖ − 1)²,  ẑ = α z̄_E + (1 − α) z̄_L     (critic; E frozen)
//! L_enc = λ_VAE · 1/M Σ_k [ mean_{E_k} ‖Dec_k(z̃) − s‖²/obs + λ_D · mean_{E_k} KL ]
//!       + λ_WGAN · gap / M                                                     (E, Dec; D frozen)
//! λ_F L_F = Σ_k Σ_{n,t} w_{n,t} clamp(r_θ(z̄_{n,t}), ±10),
//!       w_{n,t} = λ_F (C_n − C̄)/(N T),  C_n = −Σ_t D(z̄_{n,t})                 (r; E, D frozen)
//! ```
//!
//! The penalty's gradient is an exact double backprop through the critic's two tanh layers
//! composed of the backend's linear kernels and its elementwise pieces
//! (`tanh_slope(_backward)`, `mul`, `add_mul`, `penalty_outer`); the VAE's sample and KL,
//! the penalty's interpolates and the reward clamp are backend kernels too. The host keeps
//! the f-IRL covariance weights and the reward's global gradient-norm clip
//! ([`super::ops`]: reductions of a whole batch to a few values), and reads back the losses.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::algo::params::{load_trained, save_trained};
use crate::data::checkpoint::Checkpoint;
use crate::engine::nn::{
    Adam, AdamConfig, Encoder, GradPenalty, InContext, Mlp, MlpSpec, PenaltyNet,
};
use crate::engine::shapes::Act;
use crate::engine::Backend;

use super::config::TrairlConfig;
use super::ops;
use super::vae::vae_encoder;

pub(super) fn tanh_mlp(inp: usize, hidden: &[usize], out: usize, models: usize) -> MlpSpec {
    let mut sizes = vec![inp];
    sizes.extend_from_slice(hidden);
    sizes.push(out);
    MlpSpec {
        models,
        sizes,
        hidden: Act::Tanh,
        output: Act::Identity,
    }
}

/// One critic / VAE batch: `R = 2rM` normalised states (expert half, then learner half, each
/// context-major), the VAE's noise for the expert half and the penalty's interpolation
/// weights.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ModelBatch {
    /// `(R, obs)`.
    pub states: Vec<f32>,
    /// `(rM, latent)`: ε ~ N(0, I) of z̃ for the expert rows.
    pub eps: Vec<f32>,
    /// `(rM,)`: α ~ U(0, 1) of ẑ = α z̄_E + (1 − α) z̄_L (row i pairs rows i and rM + i).
    pub alpha: Vec<f32>,
}

impl ModelBatch {
    /// Noise and interpolation weights for `rm` expert rows.
    pub fn draw_noise(&mut self, rng: &mut ChaCha8Rng, rm: usize, latent: usize) {
        self.eps = (0..rm * latent)
            .map(|_| rng.sample::<f32, _>(StandardNormal))
            .collect();
        self.alpha = (0..rm).map(|_| rng.gen_range(0.0f32..1.0)).collect();
    }
}

/// Losses of one critic step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CriticLosses {
    /// Σ_k [mean_{L_k} D − mean_{E_k} D] (minimised by the critic: D high on experts).
    pub gap: f32,
    /// λ_GP · P.
    pub penalty: f32,
}

/// Losses of one VAE step (means over contexts, unweighted).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VaeLosses {
    /// 1/M Σ_k mean_{E_k} ‖Dec_k(z̃) − s‖² / obs.
    pub recon: f32,
    /// 1/M Σ_k mean_{E_k} KL.
    pub kl: f32,
    /// 1/M Σ_k [mean_{L_k} D(z̄) − mean_{E_k} D(z̄)].
    pub gap: f32,
}

impl VaeLosses {
    /// L_enc with the weights of `c`.
    pub fn total(&self, c: &TrairlConfig) -> f32 {
        c.lambda_vae * (self.recon + c.lambda_kl * self.kl) + c.lambda_wgan * self.gap
    }
}

/// Learner trajectories of every context for the reward step: their normalised states, one
/// trajectory after another.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectories {
    /// `(n, obs)`.
    pub states: Vec<f32>,
    /// `(n,)`: context of every state.
    pub contexts: Vec<u32>,
    /// Length of every trajectory, in order; `context_of[i]` its context.
    pub lens: Vec<usize>,
    pub context_of: Vec<usize>,
}

impl Trajectories {
    pub fn len(&self) -> usize {
        self.contexts.len()
    }
    pub fn is_empty(&self) -> bool {
        self.contexts.is_empty()
    }
}

/// Every network of TraIRL, its optimisers and buffers.
pub struct Nets<B: Backend> {
    pub config: TrairlConfig,
    pub obs_dim: usize,
    pub contexts: usize,
    /// Expert (and learner) rows per context of a critic / VAE step.
    pub per_context: usize,
    /// Rows of an inference pass (also the reward step's chunk).
    pub infer_rows: usize,
    /// The horizon T of the covariance's 1/T (the env's time limit).
    pub horizon: usize,
    descriptors: B::Buf,
    row_contexts: B::Idx,
    pub encoder: Encoder<B>,
    encoder_infer: Encoder<B>,
    pub decoders: Mlp<B>,
    pub critic: Mlp<B>,
    critic_infer: Mlp<B>,
    pub penalty: GradPenalty<B>,
    pub reward: Mlp<B>,
    opt_hyper: Adam<B>,
    opt_trunk: Adam<B>,
    opt_dec: Adam<B>,
    opt_critic: Adam<B>,
    opt_reward: Adam<B>,
    mu: B::Buf,
    log_var: B::Buf,
    d_enc: B::Buf,
    /// The expert half `(rM, latent)` of μ and log σ², and the learner half of μ.
    mu_e: B::Buf,
    lv_e: B::Buf,
    mu_l: B::Buf,
    /// The VAE's ε `(rM, latent)`, the penalty's α `(rM,)` of the batch.
    eps: B::Buf,
    alpha: B::Buf,
    /// KL per expert row `(rM,)`; its gradients into μ and log σ² `(rM, latent)`.
    kl_rows: B::Buf,
    dmu_e: B::Buf,
    dlv_e: B::Buf,
    d_lv: B::Buf,
    d_critic: B::Buf,
    d_critic_in: B::Buf,
    z_hat: B::Buf,
    z_tilde: B::Buf,
    d_z_tilde: B::Buf,
    d_recon: B::Buf,
    recon_loss: B::Buf,
    mu_infer: B::Buf,
    lv_infer: B::Buf,
    d_infer: B::Buf,
    /// The reward's clamped output, its mask, the weights `w` and `w ⊙ mask`, `(infer_rows,)`.
    r_clamped: B::Buf,
    r_mask: B::Buf,
    r_weights: B::Buf,
    d_reward: B::Buf,
    reward_grads: B::Buf,
    hyper_grads: B::Buf,
    trunk_grads: B::Buf,
    pub updates: [usize; 3],
}

/// Which parameter buffer a caller means (tests perturb them one by one).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    Hyper,
    Trunk,
    Decoders,
    Critic,
    Reward,
}

impl<B: Backend> Nets<B> {
    /// For `contexts` contexts with `descriptors: (M, c_dim)`, steps of `per_context`
    /// expert + learner rows per context, inference (and reward chunks) of `infer_rows`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        b: &B,
        config: &TrairlConfig,
        obs_dim: usize,
        descriptors: &[f32],
        contexts: usize,
        per_context: usize,
        infer_rows: usize,
        horizon: usize,
        seed: u64,
    ) -> anyhow::Result<Self> {
        config.validate()?;
        let c_dim = descriptors.len() / contexts;
        let l = config.latent;
        let rm = per_context * contexts;
        let rows = 2 * rm;
        let encoder = vae_encoder(b, config, obs_dim, contexts, c_dim, rows, seed)?;
        let encoder_infer = vae_encoder(b, config, obs_dim, contexts, c_dim, infer_rows, seed)?;
        let dec_spec = tanh_mlp(l, &config.decoder_hidden, obs_dim, contexts);
        let decoders = Mlp::new(b, dec_spec, per_context, seed ^ 0xDEC)?;
        let critic_spec = tanh_mlp(l, &config.critic_hidden, 1, 1);
        let critic = Mlp::new(b, critic_spec.clone(), rows, seed ^ 0xC417)?;
        let critic_infer = Mlp::new(b, critic_spec.clone(), infer_rows, seed ^ 0xC417)?;
        let penalty = GradPenalty::new(b, &critic_spec, rm)?;
        let reward = Mlp::new(
            b,
            tanh_mlp(l, &config.reward_hidden, 1, 1),
            infer_rows,
            seed ^ 0x4E3A,
        )?;
        let vae = AdamConfig::adamw(config.vae_lr, config.weight_decay);
        let critic_adam = AdamConfig {
            lr: config.critic_lr,
            beta1: config.critic_beta1,
            beta2: config.critic_beta2,
            weight_decay: config.critic_weight_decay,
            ..AdamConfig::default()
        };
        let reward_adam = AdamConfig::adamw(config.reward_lr, config.weight_decay);
        let ids: Vec<u32> = (0..rows).map(|i| ((i % rm) / per_context) as u32).collect();
        let z = |n: usize| b.zeros(n);
        Ok(Nets {
            descriptors: b.upload(descriptors)?,
            row_contexts: b.upload_u32(&ids)?,
            opt_hyper: Adam::new(b, vae, b.len(&encoder.input.ctx.params))?,
            opt_trunk: Adam::new(b, vae, b.len(&encoder.trunk.params))?,
            opt_dec: Adam::new(b, vae, b.len(&decoders.params))?,
            opt_critic: Adam::new(b, critic_adam, b.len(&critic.params))?,
            opt_reward: Adam::new(b, reward_adam, b.len(&reward.params))?,
            mu: z(rows * l)?,
            log_var: z(rows * l)?,
            d_enc: z(rows * 2 * l)?,
            mu_e: z(rm * l)?,
            lv_e: z(rm * l)?,
            mu_l: z(rm * l)?,
            eps: z(rm * l)?,
            alpha: z(rm)?,
            kl_rows: z(rm)?,
            dmu_e: z(rm * l)?,
            dlv_e: z(rm * l)?,
            d_lv: z(rows * l)?,
            d_critic: z(rows)?,
            d_critic_in: z(rows * l)?,
            z_hat: z(rm * l)?,
            z_tilde: z(rm * l)?,
            d_z_tilde: z(rm * l)?,
            d_recon: z(rm * obs_dim)?,
            recon_loss: z(contexts)?,
            mu_infer: z(infer_rows * l)?,
            lv_infer: z(infer_rows * l)?,
            d_infer: z(infer_rows * 2 * l)?,
            r_clamped: z(infer_rows)?,
            r_mask: z(infer_rows)?,
            r_weights: z(infer_rows)?,
            d_reward: z(infer_rows)?,
            reward_grads: z(b.len(&reward.params))?,
            hyper_grads: z(b.len(&encoder.input.ctx.params))?,
            trunk_grads: z(b.len(&encoder.trunk.params))?,
            config: config.clone(),
            obs_dim,
            contexts,
            per_context,
            infer_rows,
            horizon,
            encoder,
            encoder_infer,
            decoders,
            critic,
            critic_infer,
            penalty,
            reward,
            updates: [0; 3],
        })
    }

    /// Rows of a critic / VAE step, `R = 2rM`.
    pub fn rows(&self) -> usize {
        2 * self.per_context * self.contexts
    }

    /// The parameters of `part`.
    pub fn params_mut(&mut self, part: Part) -> &mut B::Buf {
        match part {
            Part::Hyper => &mut self.encoder.input.ctx.params,
            Part::Trunk => &mut self.encoder.trunk.params,
            Part::Decoders => &mut self.decoders.params,
            Part::Critic => &mut self.critic.params,
            Part::Reward => &mut self.reward.params,
        }
    }

    /// Encoder forward on the batch's rows; μ and log σ² into their buffers.
    fn encode(&mut self, b: &B, states: &B::Buf) -> anyhow::Result<()> {
        let (rows, l) = (self.rows(), self.config.latent);
        self.encoder.forward(
            b,
            InContext::new(&self.descriptors, states, &self.row_contexts),
        )?;
        b.split_cols(
            rows,
            l,
            l,
            self.encoder.output(),
            &mut self.mu,
            &mut self.log_var,
        )?;
        Ok(())
    }

    /// dD of the gap: `−scale/r` on expert rows, `+scale/r` on learner rows.
    fn gap_grad(&self, scale: f32) -> Vec<f32> {
        let (rm, r) = (self.per_context * self.contexts, self.per_context as f32);
        (0..2 * rm)
            .map(|i| if i < rm { -scale / r } else { scale / r })
            .collect()
    }

    /// Σ_k [mean_{L_k} D − mean_{E_k} D] of critic outputs `(2rM,)`.
    fn gap(&self, d: &[f32]) -> f32 {
        let rm = self.per_context * self.contexts;
        let r = self.per_context as f64;
        let e: f64 = d[..rm].iter().map(|&x| x as f64).sum();
        let l: f64 = d[rm..].iter().map(|&x| x as f64).sum();
        ((l - e) / r) as f32
    }

    /// L_D of `batch` and its gradient in `critic.grads` (no parameter change).
    pub fn critic_loss_and_grads(
        &mut self,
        b: &B,
        batch: &ModelBatch,
    ) -> anyhow::Result<CriticLosses> {
        let (rm, l) = (self.per_context * self.contexts, self.config.latent);
        self.check_batch(batch)?;
        let s = b.upload(&batch.states)?;
        self.encode(b, &s)?;
        self.critic.forward(b, &self.mu)?;
        let gap = self.gap(&b.read(self.critic.output())?);
        let dd = self.gap_grad(1.0);
        b.write(&mut self.d_critic, &dd)?;
        self.critic.backward(b, &self.mu, &self.d_critic, None)?;
        // ẑ = α z̄_E + (1 − α) z̄_L
        b.copy(&self.mu, 0, &mut self.mu_e, 0, rm * l)?;
        b.copy(&self.mu, rm * l, &mut self.mu_l, 0, rm * l)?;
        b.write(&mut self.alpha, &batch.alpha)?;
        b.lerp_rows(rm, l, &self.alpha, &self.mu_e, &self.mu_l, &mut self.z_hat)?;
        let lam = self.config.lambda_gp;
        let p = self.penalty.penalty(
            b,
            PenaltyNet::plain(&self.critic.params),
            &self.z_hat,
            Some(lam),
        )?;
        let n = b.len(&self.critic.grads);
        b.axpy(n, 1.0, &self.penalty.grads, &mut self.critic.grads)?;
        Ok(CriticLosses {
            gap,
            penalty: lam * p,
        })
    }

    fn check_batch(&self, batch: &ModelBatch) -> anyhow::Result<()> {
        let rm = self.per_context * self.contexts;
        anyhow::ensure!(
            batch.states.len() == 2 * rm * self.obs_dim
                && batch.eps.len() == rm * self.config.latent
                && batch.alpha.len() == rm,
            "TraIRL batch of {} states, {} noise values, {} weights; expected 2 · {rm} rows of {}, {rm} · {} noise values, {rm} weights",
            batch.states.len() / self.obs_dim.max(1),
            batch.eps.len(),
            batch.alpha.len(),
            self.obs_dim,
            self.config.latent
        );
        Ok(())
    }

    /// One critic step: L_D, its gradient, an Adam step (β₁ = 0 by default); the inference
    /// copy follows.
    pub fn critic_update(&mut self, b: &B, batch: &ModelBatch) -> anyhow::Result<CriticLosses> {
        let l = self.critic_loss_and_grads(b, batch)?;
        anyhow::ensure!(
            l.gap.is_finite() && l.penalty.is_finite(),
            "TraIRL critic update {} produced a non-finite loss {l:?}; lower trairl.critic_lr",
            self.updates[0] + 1
        );
        self.opt_critic
            .step(b, &mut self.critic.params, &self.critic.grads)?;
        self.updates[0] += 1;
        self.sync(b)?;
        Ok(l)
    }

    /// L_enc of `batch` and its gradient in the encoder's and decoders' `grads` (the critic
    /// frozen: no parameter change).
    pub fn vae_loss_and_grads(&mut self, b: &B, batch: &ModelBatch) -> anyhow::Result<VaeLosses> {
        self.check_batch(batch)?;
        let c = self.config.clone();
        let (m, r, l, o) = (self.contexts, self.per_context, c.latent, self.obs_dim);
        let rm = r * m;
        let s = b.upload(&batch.states)?;
        self.encode(b, &s)?;
        // the VAE on the expert half: z̃ = μ + σ ε, Dec_k(z̃), MSE per context, KL per row
        b.copy(&self.mu, 0, &mut self.mu_e, 0, rm * l)?;
        b.copy(&self.log_var, 0, &mut self.lv_e, 0, rm * l)?;
        b.write(&mut self.eps, &batch.eps)?;
        b.vae_sample_kl(
            rm,
            l,
            &self.mu_e,
            &self.lv_e,
            &self.eps,
            &mut self.z_tilde,
            &mut self.kl_rows,
        )?;
        self.decoders.forward(b, &self.z_tilde)?;
        let target = b.upload(&batch.states[..rm * o])?;
        b.mse(
            m,
            r * o,
            self.decoders.output(),
            &target,
            &mut self.d_recon,
            &mut self.recon_loss,
            0,
        )?;
        let recon = b.read(&self.recon_loss)?.iter().sum::<f32>() / m as f32;
        let kl_rows = b.read(&self.kl_rows)?;
        let kl = kl_rows.iter().map(|&x| x as f64).sum::<f64>() as f32 / rm as f32;
        // d/dDec: λ_VAE/M of each context's mean
        b.scale(rm * o, c.lambda_vae / m as f32, &mut self.d_recon)?;
        self.decoders
            .backward(b, &self.z_tilde, &self.d_recon, Some(&mut self.d_z_tilde))?;
        let w_kl = c.lambda_vae * c.lambda_kl / (m * r) as f32;
        b.vae_sample_kl_backward(
            rm,
            l,
            w_kl,
            &self.mu_e,
            &self.lv_e,
            &self.eps,
            &self.d_z_tilde,
            &mut self.dmu_e,
            &mut self.dlv_e,
        )?;
        // the W1 gap through the frozen critic, on every row
        self.critic.forward(b, &self.mu)?;
        let gap = self.gap(&b.read(self.critic.output())?) / m as f32;
        let dd = self.gap_grad(c.lambda_wgan / m as f32);
        b.write(&mut self.d_critic, &dd)?;
        self.critic
            .backward_input(b, &self.mu, &self.d_critic, &mut self.d_critic_in)?;
        // d[μ | log σ²]: the gap's on every row plus the VAE's on the expert rows
        b.axpy(rm * l, 1.0, &self.dmu_e, &mut self.d_critic_in)?;
        b.fill_zero(&mut self.d_lv)?;
        b.copy(&self.dlv_e, 0, &mut self.d_lv, 0, rm * l)?;
        b.concat_cols(2 * rm, l, l, &self.d_critic_in, &self.d_lv, &mut self.d_enc)?;
        self.encoder.backward(
            b,
            InContext::new(&self.descriptors, &s, &self.row_contexts),
            &self.d_enc,
        )?;
        Ok(VaeLosses { recon, kl, gap })
    }

    /// One VAE step: L_enc, its gradient, AdamW steps of the encoder and decoders.
    pub fn vae_update(&mut self, b: &B, batch: &ModelBatch) -> anyhow::Result<VaeLosses> {
        let l = self.vae_loss_and_grads(b, batch)?;
        anyhow::ensure!(
            l.total(&self.config).is_finite(),
            "TraIRL VAE update {} produced a non-finite loss {l:?}; lower trairl.vae_lr",
            self.updates[1] + 1
        );
        self.step_encoder(b)?;
        self.opt_dec
            .step(b, &mut self.decoders.params, &self.decoders.grads)?;
        self.updates[1] += 1;
        self.sync(b)?;
        Ok(l)
    }

    fn step_encoder(&mut self, b: &B) -> anyhow::Result<()> {
        self.opt_hyper.step(
            b,
            &mut self.encoder.input.ctx.params,
            &self.encoder.input.ctx.grads,
        )?;
        self.opt_trunk
            .step(b, &mut self.encoder.trunk.params, &self.encoder.trunk.grads)?;
        Ok(())
    }

    /// The inference copies take the trained parameters (after every step and load).
    pub fn sync(&mut self, b: &B) -> anyhow::Result<()> {
        self.encoder_infer.copy_from(b, &self.encoder)?;
        let n = b.len(&self.critic.params);
        b.copy(&self.critic.params, 0, &mut self.critic_infer.params, 0, n)?;
        Ok(())
    }

    /// z̄ = μ_ω(s; c) `(n, latent)` of normalised `states: (n, obs)` in `contexts: (n,)`,
    /// in passes of `infer_rows`.
    pub fn encode_mean(
        &mut self,
        b: &B,
        states: &[f32],
        contexts: &[u32],
    ) -> anyhow::Result<Vec<f32>> {
        let (o, l, n) = (self.obs_dim, self.config.latent, self.infer_rows);
        let mut out = Vec::with_capacity(contexts.len() * l);
        for (rows, c) in states.chunks(n * o).zip(contexts.chunks(n)) {
            self.encode_chunk(b, rows, c)?;
            out.extend_from_slice(&b.read(&self.mu_infer)?[..c.len() * l]);
        }
        Ok(out)
    }

    /// One inference pass of the encoder on up to `infer_rows` rows (zero-padded); μ in
    /// `mu_infer`; returns the uploaded states and contexts (for a backward).
    fn encode_chunk(
        &mut self,
        b: &B,
        states: &[f32],
        contexts: &[u32],
    ) -> anyhow::Result<(B::Buf, B::Idx)> {
        let (o, l, n) = (self.obs_dim, self.config.latent, self.infer_rows);
        let mut x = states.to_vec();
        x.resize(n * o, 0.0);
        let mut ids = contexts.to_vec();
        ids.resize(n, 0);
        let (xb, ib) = (b.upload(&x)?, b.upload_u32(&ids)?);
        self.encoder_infer
            .forward(b, InContext::new(&self.descriptors, &xb, &ib))?;
        b.split_cols(
            n,
            l,
            l,
            self.encoder_infer.output(),
            &mut self.mu_infer,
            &mut self.lv_infer,
        )?;
        Ok((xb, ib))
    }

    /// A network `net` of batch `infer_rows` on latents `z: (n, latent)` in passes; with
    /// `clamp = Some((c, r, mask))`, its output clamped to ±c on the device (in `r`, the
    /// mask in `mask`, both `(infer_rows,)`) before it is read.
    fn on_latents(
        b: &B,
        net: &mut Mlp<B>,
        z: &[f32],
        l: usize,
        mut clamp: Option<(f32, &mut B::Buf, &mut B::Buf)>,
    ) -> anyhow::Result<Vec<f32>> {
        let n = net.batch;
        let mut out = Vec::with_capacity(z.len() / l);
        for chunk in z.chunks(n * l) {
            let mut x = chunk.to_vec();
            x.resize(n * l, 0.0);
            net.forward(b, &b.upload(&x)?)?;
            let y = match clamp.as_mut() {
                None => b.read(net.output())?,
                Some((c, r, mask)) => {
                    b.copy(net.output(), 0, r, 0, n)?;
                    b.clamp_with_mask(n, *c, r, mask)?;
                    b.read(r)?
                }
            };
            out.extend_from_slice(&y[..chunk.len() / l]);
        }
        Ok(out)
    }

    /// D(z) `(n,)` of latents `z: (n, latent)`.
    pub fn critic_of(&mut self, b: &B, z: &[f32]) -> anyhow::Result<Vec<f32>> {
        Self::on_latents(b, &mut self.critic_infer, z, self.config.latent, None)
    }

    /// clamp(r_θ(z), ±clamp) `(n,)` of latents `z: (n, latent)`.
    pub fn reward_of_latents(&mut self, b: &B, z: &[f32]) -> anyhow::Result<Vec<f32>> {
        let clamp = (
            self.config.reward_clamp,
            &mut self.r_clamped,
            &mut self.r_mask,
        );
        Self::on_latents(b, &mut self.reward, z, self.config.latent, Some(clamp))
    }

    /// The reward SAC sees, clamp(r_θ(μ_ω(s; c))) `(n,)`.
    pub fn reward_of_states(
        &mut self,
        b: &B,
        states: &[f32],
        contexts: &[u32],
    ) -> anyhow::Result<Vec<f32>> {
        let z = self.encode_mean(b, states, contexts)?;
        self.reward_of_latents(b, &z)
    }

    /// The per-state weights of λ_F L_F (f-IRL's covariance, per context) for `traj`, from
    /// its latents `z` and the current critic.
    pub fn covariance_weights(
        &mut self,
        b: &B,
        traj: &Trajectories,
        z: &[f32],
    ) -> anyhow::Result<Vec<f32>> {
        let d = self.critic_of(b, z)?;
        let mut w = vec![0.0f32; traj.len()];
        // trajectory offsets, grouped by context
        let mut at = 0;
        let mut of_context: Vec<Vec<(usize, usize)>> = vec![Vec::new(); self.contexts];
        for (&len, &k) in traj.lens.iter().zip(&traj.context_of) {
            of_context[k].push((at, len));
            at += len;
        }
        for segs in of_context.iter().filter(|s| !s.is_empty()) {
            let dk: Vec<f32> = segs
                .iter()
                .flat_map(|&(a, l)| d[a..a + l].to_vec())
                .collect();
            let lens: Vec<usize> = segs.iter().map(|&(_, l)| l).collect();
            let wk = ops::covariance_weights(&dk, &lens, self.horizon, self.config.lambda_f);
            let mut i = 0;
            for &(a, l) in segs {
                w[a..a + l].copy_from_slice(&wk[i..i + l]);
                i += l;
            }
        }
        Ok(w)
    }

    /// λ_F L_F = Σ w ⊙ clamp(r(z̄)) over `traj` and its gradient in `reward.grads` (and,
    /// with `trairl.encoder_reward_grad`, in `encoder.{input.ctx,trunk}.grads`), for fixed
    /// weights `w` (the critic frozen). `z`: the trajectories' latents, used when the encoder
    /// is frozen.
    pub fn reward_loss_and_grads(
        &mut self,
        b: &B,
        traj: &Trajectories,
        z: &[f32],
        w: &[f32],
    ) -> anyhow::Result<f32> {
        let (o, l, n) = (self.obs_dim, self.config.latent, self.infer_rows);
        let joint = self.config.encoder_reward_grad;
        b.fill_zero(&mut self.reward_grads)?;
        b.fill_zero(&mut self.hyper_grads)?;
        b.fill_zero(&mut self.trunk_grads)?;
        let mut loss = 0.0f64;
        for (ci, chunk_w) in w.chunks(n).enumerate() {
            let rows = chunk_w.len();
            let zin = if joint {
                let (xb, ib) = self.encode_chunk(
                    b,
                    &traj.states[ci * n * o..(ci * n + rows) * o],
                    &traj.contexts[ci * n..ci * n + rows],
                )?;
                Some((xb, ib))
            } else {
                let mut x = z[ci * n * l..(ci * n + rows) * l].to_vec();
                x.resize(n * l, 0.0);
                b.write(&mut self.mu_infer, &x)?;
                None
            };
            // r = clamp(r_θ(z̄), ±c) with its mask; ∂/∂r_θ = w ⊙ mask (0 on padding rows)
            self.reward.forward(b, &self.mu_infer)?;
            b.copy(self.reward.output(), 0, &mut self.r_clamped, 0, n)?;
            let c = self.config.reward_clamp;
            b.clamp_with_mask(n, c, &mut self.r_clamped, &mut self.r_mask)?;
            let r = b.read(&self.r_clamped)?;
            for i in 0..rows {
                loss += (chunk_w[i] * r[i]) as f64;
            }
            let mut wv = chunk_w.to_vec();
            wv.resize(n, 0.0);
            b.write(&mut self.r_weights, &wv)?;
            b.mul(n, &self.r_weights, &self.r_mask, &mut self.d_reward)?;
            match zin {
                None => self
                    .reward
                    .backward(b, &self.mu_infer, &self.d_reward, None)?,
                Some((xb, ib)) => {
                    let mut dz = b.zeros(n * l)?;
                    self.reward
                        .backward(b, &self.mu_infer, &self.d_reward, Some(&mut dz))?;
                    b.fill_zero(&mut self.lv_infer)?;
                    b.concat_cols(n, l, l, &dz, &self.lv_infer, &mut self.d_infer)?;
                    self.encoder_infer.backward(
                        b,
                        InContext::new(&self.descriptors, &xb, &ib),
                        &self.d_infer,
                    )?;
                    let k = b.len(&self.hyper_grads);
                    b.axpy(
                        k,
                        1.0,
                        &self.encoder_infer.input.ctx.grads,
                        &mut self.hyper_grads,
                    )?;
                    let k = b.len(&self.trunk_grads);
                    b.axpy(
                        k,
                        1.0,
                        &self.encoder_infer.trunk.grads,
                        &mut self.trunk_grads,
                    )?;
                }
            }
            let k = b.len(&self.reward_grads);
            b.axpy(k, 1.0, &self.reward.grads, &mut self.reward_grads)?;
        }
        let k = b.len(&self.reward_grads);
        b.copy(&self.reward_grads, 0, &mut self.reward.grads, 0, k)?;
        if joint {
            let k = b.len(&self.hyper_grads);
            b.copy(
                &self.hyper_grads,
                0,
                &mut self.encoder.input.ctx.grads,
                0,
                k,
            )?;
            let k = b.len(&self.trunk_grads);
            b.copy(&self.trunk_grads, 0, &mut self.encoder.trunk.grads, 0, k)?;
        }
        Ok(loss as f32)
    }

    /// One reward step: λ_F L_F, its gradient (the reward's clipped to a global norm of
    /// `trairl.reward_grad_clip`), AdamW on r_θ (and on the encoder with
    /// `trairl.encoder_reward_grad`).
    pub fn reward_update(
        &mut self,
        b: &B,
        traj: &Trajectories,
        z: &[f32],
        w: &[f32],
    ) -> anyhow::Result<f32> {
        let loss = self.reward_loss_and_grads(b, traj, z, w)?;
        anyhow::ensure!(
            loss.is_finite(),
            "TraIRL reward update {} produced a non-finite loss {loss}; lower trairl.reward_lr",
            self.updates[2] + 1
        );
        let mut g = b.read(&self.reward.grads)?;
        ops::clip_grad_norm(&mut g, self.config.reward_grad_clip);
        b.write(&mut self.reward.grads, &g)?;
        self.opt_reward
            .step(b, &mut self.reward.params, &self.reward.grads)?;
        if self.config.encoder_reward_grad {
            self.step_encoder(b)?;
            self.sync(b)?;
        }
        self.updates[2] += 1;
        Ok(loss)
    }

    /// Every trained buffer under `<name>.<part>`, its optimiser's moments under
    /// `<name>.<part>.adam`.
    pub fn save(&self, b: &B, ck: &mut Checkpoint, name: &str) -> anyhow::Result<()> {
        let parts = [
            (
                "encoder.hyper",
                &self.encoder.input.ctx.params,
                &self.opt_hyper,
            ),
            ("encoder.trunk", &self.encoder.trunk.params, &self.opt_trunk),
            ("decoders", &self.decoders.params, &self.opt_dec),
            ("critic", &self.critic.params, &self.opt_critic),
            ("reward", &self.reward.params, &self.opt_reward),
        ];
        save_trained(b, ck, name, &parts)?;
        for (k, u) in ["critic", "vae", "reward"].iter().zip(self.updates) {
            ck.meta(&format!("{name}.updates.{k}"), u);
        }
        Ok(())
    }

    pub fn load(&mut self, b: &B, ck: &Checkpoint, name: &str) -> anyhow::Result<()> {
        let mut parts = [
            (
                "encoder.hyper",
                &mut self.encoder.input.ctx.params,
                &mut self.opt_hyper,
            ),
            (
                "encoder.trunk",
                &mut self.encoder.trunk.params,
                &mut self.opt_trunk,
            ),
            ("decoders", &mut self.decoders.params, &mut self.opt_dec),
            ("critic", &mut self.critic.params, &mut self.opt_critic),
            ("reward", &mut self.reward.params, &mut self.opt_reward),
        ];
        load_trained(b, ck, name, &mut parts)?;
        for (i, k) in ["critic", "vae", "reward"].iter().enumerate() {
            self.updates[i] = ck.get_meta(&format!("{name}.updates.{k}"))?.parse()?;
        }
        self.sync(b)
    }
}
