//! SFM's learner: M deterministic tanh actors π_k(s) and twin vector SF critics
//! ψ_{k,1..2}(s, a) ∈ ℝ^d batched over the M contexts, trained as `sfm_td3.py` of the SFM
//! repo (`docs/methods.md`). Batches are model-major `(M, B, ·)`; states are the
//! learner's normalised observations, φ(s) comes from the shared [`super::features`].
//!
//! ```text
//! a′ = clip(π(s′) + clip(σ_t n, ±c), ±1)                                (target smoothing)
//! y  = φ(s) + γ (1 − term) ½ (ψ̄₁ + ψ̄₂)(s′, a′)                          (twin mean, no min)
//! L_ψ = mean_{B,d} (ψ₁(s,a) − y)² + mean_{B,d} (ψ₂(s,a) − y)²            (every update)
//! ψ̂^π = mean_B [ψ₁(s, π(s)) − γ (1 − term) ψ̄₁(s′, π(s′))] / (1 − γ)      (telescoped)
//! w   = ψ^E − EMA_β(ψ̂^π)                                                 (no gradient)
//! L_π = (1 − γ)² wᵀ (ψ^E − ψ̂^π),  ∂L_π/∂ψ₁(s_i, π(s_i)) = −(1 − γ) w / B  (every `delay`)
//! ψ̄ ← (1 − τ) ψ̄ + τ ψ                                                   (after the actor)
//! ```

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::algo::params::{load_adam, put, save_adam, take};
use crate::algo::sac::update::unstack_params;
use crate::data::checkpoint::{Checkpoint, Tensor};
use crate::engine::nn::{Adam, AdamConfig, Mlp, MlpSpec};
use crate::engine::shapes::Act;
use crate::engine::Backend;

use super::config::SfmConfig;
use super::ops::{self, Ema};

/// One update's batch, host side, model-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SfBatch {
    /// `(M, B, obs)`: s and s′, normalised as the actor sees them.
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// `(M, B, act)` in `[-1, 1]`.
    pub actions: Vec<f32>,
    /// `(M, B, d)`: φ(s) of the shared features.
    pub phi: Vec<f32>,
    /// `(M · B,)`: the episode terminated at s′ (no bootstrap).
    pub terminated: Vec<bool>,
    /// `(M, B, act)`: N(0, 1) draws of the target-policy smoothing.
    pub noise: Vec<f32>,
}

/// Maps the telescoped ψ̂^π `(M, d)` to `(w, ψ^E)`, both `(M, d)`.
pub type Direction<'a> = dyn FnMut(&[f64]) -> (Vec<f64>, Vec<f64>) + 'a;

/// What one update measured, per model.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SfStats {
    /// L_ψ of each model (both twins).
    pub sf_loss: Vec<f32>,
    /// L_π of each model when the actor was updated.
    pub actor_objective: Option<Vec<f64>>,
}

fn relu_mlp(models: usize, inp: usize, hidden: &[usize], out: usize, output: Act) -> MlpSpec {
    let mut sizes = vec![inp];
    sizes.extend_from_slice(hidden);
    sizes.push(out);
    MlpSpec {
        models,
        sizes,
        hidden: Act::Relu,
        output,
    }
}

/// The M actors and critics with their targets, optimisers and the learner-SF EMAs.
pub struct SfLearner<B: Backend> {
    pub config: SfmConfig,
    pub models: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub batch: usize,
    pub actor: Mlp<B>,
    pub psi: [Mlp<B>; 2],
    pub psi_target: [Mlp<B>; 2],
    actor_opt: Adam<B>,
    psi_opt: [Adam<B>; 2],
    /// ψ̃^π of every model.
    pub ema: Vec<Ema>,
    /// SF updates so far (the actor runs every `policy_delay`).
    pub updates: usize,
    rng: ChaCha8Rng,
    /// The actor and ψ₁ at `eval_rows` rows per model, for acting and the expert bootstrap
    /// (run with `actor`'s and `psi[0]`'s parameters: their own stay zero).
    eval_actor: Mlp<B>,
    eval_psi: Mlp<B>,
    pub eval_rows: usize,
    obs: B::Buf,
    next: B::Buf,
    /// `(M, B, act)`: π(s′) of the current actor for the batch in `next` (an update's SF and
    /// actor steps share it: the actor does not change between them).
    pi_next: B::Buf,
    act: B::Buf,
    x: B::Buf,
    /// `(M, B, act)`: the target-smoothing draws; `(M, B, d)`: φ(s); `(M · B,)`: γ (1 − term).
    noise: B::Buf,
    phi: B::Buf,
    discount: B::Buf,
    y: B::Buf,
    dpsi: B::Buf,
    dx: B::Buf,
    ds: B::Buf,
    da: B::Buf,
    loss: B::Buf,
    eval_in: B::Buf,
    eval_x: B::Buf,
}

impl<B: Backend> SfLearner<B> {
    /// M = `seeds.len()` models, each initialised from its own seed; updates on `batch` rows
    /// per model; acting and bootstrapping on up to `eval_rows` rows per model.
    pub fn new(
        b: &B,
        config: &SfmConfig,
        obs_dim: usize,
        act_dim: usize,
        batch: usize,
        eval_rows: usize,
        seeds: &[u64],
    ) -> anyhow::Result<Self> {
        let m = seeds.len();
        let d = config.features;
        let (o, a) = (obs_dim, act_dim);
        let actor_spec = relu_mlp(m, o, &config.actor_hidden, a, Act::Tanh);
        let psi_spec = relu_mlp(m, o + a, &config.sf_hidden, d, Act::Identity);
        // each model's parameters from its own seed, so that M models reproduce one alone
        let stacked = |spec: &MlpSpec, salt: u64| -> Vec<f32> {
            let one = MlpSpec {
                models: 1,
                ..spec.clone()
            };
            let per: Vec<Vec<f32>> = seeds.iter().map(|&s| one.init_params(s ^ salt)).collect();
            let mut out = Vec::with_capacity(spec.param_count());
            for (d1, at, _) in one.layers(1) {
                for p in &per {
                    out.extend_from_slice(&p[at.w..at.w + d1.w_len()]);
                }
                for p in &per {
                    out.extend_from_slice(&p[at.b..at.b + d1.b_len()]);
                }
            }
            out
        };
        let actor = Mlp::with_params(
            b,
            actor_spec.clone(),
            batch,
            b.upload(&stacked(&actor_spec, 0xAC7))?,
        )?;
        let p1 = stacked(&psi_spec, 0x5F1);
        let p2 = stacked(&psi_spec, 0x5F2);
        let psi = [
            Mlp::with_params(b, psi_spec.clone(), batch, b.upload(&p1)?)?,
            Mlp::with_params(b, psi_spec.clone(), batch, b.upload(&p2)?)?,
        ];
        let psi_target = [
            Mlp::with_params(b, psi_spec.clone(), batch, b.upload(&p1)?)?,
            Mlp::with_params(b, psi_spec.clone(), batch, b.upload(&p2)?)?,
        ];
        let adam = |lr: f32, n: usize| Adam::new(b, AdamConfig::adamw(lr, config.weight_decay), n);
        let n_psi = psi_spec.param_count();
        let rows = m * batch;
        let er = eval_rows.max(1);
        Ok(SfLearner {
            actor_opt: adam(config.actor_lr, actor_spec.param_count())?,
            psi_opt: [adam(config.sf_lr, n_psi)?, adam(config.sf_lr, n_psi)?],
            eval_actor: Mlp::with_params(
                b,
                actor_spec.clone(),
                er,
                b.zeros(actor_spec.param_count())?,
            )?,
            eval_psi: Mlp::with_params(b, psi_spec.clone(), er, b.zeros(n_psi)?)?,
            eval_rows: er,
            ema: vec![Ema::new(config.ema, d); m],
            updates: 0,
            rng: ChaCha8Rng::seed_from_u64(seeds.first().copied().unwrap_or(0) ^ 0x7D3),
            obs: b.zeros(rows * o)?,
            next: b.zeros(rows * o)?,
            pi_next: b.zeros(rows * a)?,
            act: b.zeros(rows * a)?,
            x: b.zeros(rows * (o + a))?,
            noise: b.zeros(rows * a)?,
            phi: b.zeros(rows * d)?,
            discount: b.zeros(rows)?,
            y: b.zeros(rows * d)?,
            dpsi: b.zeros(rows * d)?,
            dx: b.zeros(rows * (o + a))?,
            ds: b.zeros(rows * o)?,
            da: b.zeros(rows * a)?,
            loss: b.zeros(m)?,
            eval_in: b.zeros(m * er * o)?,
            eval_x: b.zeros(m * er * (o + a))?,
            config: config.clone(),
            models: m,
            obs_dim: o,
            act_dim: a,
            batch,
            actor,
            psi,
            psi_target,
        })
    }

    fn rows(&self) -> usize {
        self.models * self.batch
    }

    /// Re-seeds the target-noise draws (at each epoch start, so a resumed run draws the same).
    pub fn reseed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7D3);
    }

    /// `(M, B, act)` standard normal draws for [`SfBatch::noise`].
    pub fn draw_noise(&mut self) -> Vec<f32> {
        (0..self.rows() * self.act_dim)
            .map(|_| StandardNormal.sample(&mut self.rng))
            .collect()
    }

    /// π(s′) `(M, B, act)` of the current actor into `self.pi_next`; leaves `self.next` = s′.
    fn next_actions(&mut self, b: &B, batch: &SfBatch) -> anyhow::Result<()> {
        let n = self.rows() * self.act_dim;
        b.write(&mut self.next, &batch.next_obs)?;
        self.actor.forward(b, &self.next)?;
        b.copy(self.actor.output(), 0, &mut self.pi_next, 0, n)?;
        Ok(())
    }

    /// The target critics at `a′ = π(s′)` (from [`Self::next_actions`]), smoothed by `noise`
    /// when given: `ψ̄₁(s′, a′)` `(M, B, d)` in `psi_target[0]`'s output and, with `noise`,
    /// `ψ̄₂(s′, a′)` in `psi_target[1]`'s.
    fn target_sf(&mut self, b: &B, noise: Option<&[f32]>) -> anyhow::Result<()> {
        let (rows, o, a) = (self.rows(), self.obs_dim, self.act_dim);
        let n = rows * a;
        match noise {
            Some(draws) => {
                let c = &self.config;
                b.write(&mut self.noise, draws)?;
                let (sigma, clip) = (c.target_noise, c.noise_clip);
                b.smooth_target_actions(n, sigma, clip, &self.pi_next, &self.noise, &mut self.act)?;
            }
            None => b.copy(&self.pi_next, 0, &mut self.act, 0, n)?,
        }
        b.concat_cols(rows, o, a, &self.next, &self.act, &mut self.x)?;
        self.psi_target[0].forward(b, &self.x)?;
        if noise.is_some() {
            self.psi_target[1].forward(b, &self.x)?;
        }
        Ok(())
    }

    /// L_ψ of each model (both twins) and the gradients of `psi[0]`, `psi[1]`.
    pub fn sf_loss_and_grads(&mut self, b: &B, batch: &SfBatch) -> anyhow::Result<Vec<f32>> {
        let (m, rows, o, a, d) = (
            self.models,
            self.rows(),
            self.obs_dim,
            self.act_dim,
            self.config.features,
        );
        self.next_actions(b, batch)?;
        self.target_sf(b, Some(&batch.noise))?;
        // y = φ(s) + γ (1 − term) ½ (ψ̄₁ + ψ̄₂)(s′, a′): a termination stops the bootstrap
        // (`docs/methods.md`), a time-limit truncation does not
        let gamma = self.config.gamma;
        let discount: Vec<f32> = batch
            .terminated
            .iter()
            .map(|&t| if t { 0.0 } else { gamma })
            .collect();
        b.write(&mut self.phi, &batch.phi)?;
        b.write(&mut self.discount, &discount)?;
        b.sf_td_target(
            rows,
            d,
            &self.phi,
            self.psi_target[0].output(),
            self.psi_target[1].output(),
            &self.discount,
            &mut self.y,
        )?;
        b.write(&mut self.obs, &batch.obs)?;
        b.write(&mut self.act, &batch.actions)?;
        b.concat_cols(rows, o, a, &self.obs, &self.act, &mut self.x)?;
        let mut total = vec![0.0f32; m];
        for k in 0..2 {
            self.psi[k].forward(b, &self.x)?;
            b.mse(
                m,
                self.batch * d,
                self.psi[k].output(),
                &self.y,
                &mut self.dpsi,
                &mut self.loss,
                0,
            )?;
            self.psi[k].backward(b, &self.x, &self.dpsi, None)?;
            for (t, l) in total.iter_mut().zip(b.read(&self.loss)?) {
                *t += l;
            }
        }
        Ok(total)
    }

    /// The semi-gradient SF-gap objective L_π of each model and the actor's gradients.
    /// `direction` maps the telescoped ψ̂^π `(M, d)` to `(w, ψ^E)`, both `(M, d)` (the update
    /// folds ψ̂^π into the EMA there; a test passes fixed values).
    pub fn actor_objective_and_grads(
        &mut self,
        b: &B,
        batch: &SfBatch,
        direction: &mut Direction<'_>,
    ) -> anyhow::Result<Vec<f64>> {
        self.next_actions(b, batch)?;
        self.gap_objective_and_grads(b, batch, direction)
    }

    /// [`Self::actor_objective_and_grads`] with `self.pi_next` already π(s′) of `batch`
    /// under the current actor (after [`Self::sf_loss_and_grads`] on it: ψ changed, π did not).
    fn gap_objective_and_grads(
        &mut self,
        b: &B,
        batch: &SfBatch,
        direction: &mut Direction<'_>,
    ) -> anyhow::Result<Vec<f64>> {
        let (m, bs, rows, o, a, d) = (
            self.models,
            self.batch,
            self.rows(),
            self.obs_dim,
            self.act_dim,
            self.config.features,
        );
        let gamma = self.config.gamma;
        self.target_sf(b, None)?;
        let next1 = b.read(self.psi_target[0].output())?;
        b.write(&mut self.obs, &batch.obs)?;
        self.actor.forward(b, &self.obs)?;
        b.concat_cols(rows, o, a, &self.obs, self.actor.output(), &mut self.x)?;
        self.psi[0].forward(b, &self.x)?;
        let now = b.read(self.psi[0].output())?;
        let mut learner = Vec::with_capacity(m * d);
        for k in 0..m {
            let r = k * bs * d..(k + 1) * bs * d;
            learner.extend(ops::telescoped_sf(
                &now[r.clone()],
                &next1[r],
                &batch.terminated[k * bs..(k + 1) * bs],
                gamma,
                d,
            ));
        }
        let (w, expert) = direction(&learner);
        let objective = (0..m)
            .map(|k| {
                let r = k * d..(k + 1) * d;
                ops::gap_objective(&w[r.clone()], &expert[r.clone()], &learner[r], gamma)
            })
            .collect();
        b.write(&mut self.dpsi, &ops::actor_upstream(&w, m, bs, gamma, d))?;
        self.psi[0].backward_input(b, &self.x, &self.dpsi, &mut self.dx)?;
        b.split_cols(rows, o, a, &self.dx, &mut self.ds, &mut self.da)?;
        self.actor.backward(b, &self.obs, &self.da, None)?;
        Ok(objective)
    }

    /// One SFM-TD3 update: the SF critics every call; every `policy_delay` calls the actor
    /// towards `expert` ψ^E `(M, d)`, then the Polyak step of the SF targets.
    pub fn update(&mut self, b: &B, batch: &SfBatch, expert: &[f64]) -> anyhow::Result<SfStats> {
        let sf_loss = self.sf_loss_and_grads(b, batch)?;
        for k in 0..2 {
            let Mlp { params, grads, .. } = &mut self.psi[k];
            self.psi_opt[k].step(b, params, grads)?;
        }
        self.updates += 1;
        let mut stats = SfStats {
            sf_loss,
            actor_objective: None,
        };
        if self.updates.is_multiple_of(self.config.policy_delay) {
            let d = self.config.features;
            let mut emas = std::mem::take(&mut self.ema);
            let mut dir = |learner: &[f64]| {
                let mut w = Vec::with_capacity(learner.len());
                for (k, e) in emas.iter_mut().enumerate() {
                    e.update(&learner[k * d..(k + 1) * d]);
                    w.extend(
                        e.value()
                            .iter()
                            .zip(&expert[k * d..(k + 1) * d])
                            .map(|(l, x)| x - l),
                    );
                }
                (w, expert.to_vec())
            };
            // the SF step left π(s′) of this batch in `pi_next`, and the actor is unchanged
            let obj = self.gap_objective_and_grads(b, batch, &mut dir);
            self.ema = emas;
            stats.actor_objective = Some(obj?);
            let Mlp { params, grads, .. } = &mut self.actor;
            self.actor_opt.step(b, params, grads)?;
            for k in 0..2 {
                b.polyak(
                    self.config.tau,
                    &self.psi[k].params,
                    &mut self.psi_target[k].params,
                )?;
            }
        }
        Ok(stats)
    }

    /// `w = ψ^E − ψ̃^π` of every model `(M, d)`: the implied reward's direction.
    pub fn direction(&self, expert: &[f64]) -> Vec<f64> {
        let d = self.config.features;
        self.ema
            .iter()
            .enumerate()
            .flat_map(|(k, e)| {
                e.value()
                    .into_iter()
                    .zip(&expert[k * d..(k + 1) * d])
                    .map(|(l, x)| x - l)
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// `π_k(s)` of `obs: (M, n, obs)`, n ≤ `eval_rows`, into `eval_actor`'s output
    /// `(M, eval_rows, act)` (zero-padded rows), with the trained actor's parameters; leaves
    /// the padded states in `eval_in`.
    fn eval_actions(&mut self, b: &B, obs: &[f32], n: usize) -> anyhow::Result<()> {
        let (m, er, o) = (self.models, self.eval_rows, self.obs_dim);
        anyhow::ensure!(
            n <= er && obs.len() == m * n * o,
            "SFM actor: {n} rows per model (at most eval_rows = {er}) need {m}·{n}·{o} \
             observation floats, got {}",
            obs.len()
        );
        let mut x = vec![0.0f32; m * er * o];
        for k in 0..m {
            x[k * er * o..(k * er + n) * o].copy_from_slice(&obs[k * n * o..(k + 1) * n * o]);
        }
        b.write(&mut self.eval_in, &x)?;
        self.eval_actor
            .forward_with(b, &self.actor.params, &self.eval_in)?;
        Ok(())
    }

    /// The first `n` of every model's `eval_rows` rows of `all: (M, eval_rows, width)`.
    fn eval_head(&self, all: &[f32], n: usize, width: usize) -> Vec<f32> {
        let er = self.eval_rows;
        let mut out = Vec::with_capacity(self.models * n * width);
        for k in 0..self.models {
            out.extend_from_slice(&all[k * er * width..(k * er + n) * width]);
        }
        out
    }

    /// Deterministic actions `π_k(s)` `(M, n, act)` of `obs: (M, n, obs)`, n ≤ `eval_rows`.
    pub fn act(&mut self, b: &B, obs: &[f32], n: usize) -> anyhow::Result<Vec<f32>> {
        self.eval_actions(b, obs, n)?;
        Ok(self.eval_head(&b.read(self.eval_actor.output())?, n, self.act_dim))
    }

    /// Deterministic actions `π_k(s)` `(M, n, act)` and `ψ₁(s, π(s))` `(M, n, d)` of
    /// `obs: (M, n, obs)`, n ≤ `eval_rows` (zero-padded).
    pub fn policy_sf(
        &mut self,
        b: &B,
        obs: &[f32],
        n: usize,
    ) -> anyhow::Result<(Vec<f32>, Vec<f32>)> {
        let (m, er, o, a, d) = (
            self.models,
            self.eval_rows,
            self.obs_dim,
            self.act_dim,
            self.config.features,
        );
        self.eval_actions(b, obs, n)?;
        b.concat_cols(
            m * er,
            o,
            a,
            &self.eval_in,
            self.eval_actor.output(),
            &mut self.eval_x,
        )?;
        self.eval_psi
            .forward_with(b, &self.psi[0].params, &self.eval_x)?;
        let (acts, sf) = (
            b.read(self.eval_actor.output())?,
            b.read(self.eval_psi.output())?,
        );
        Ok((self.eval_head(&acts, n, a), self.eval_head(&sf, n, d)))
    }

    /// Actor `m` as a one-model SAC actor network `(spec, params)`: the same layers with a
    /// `2·act` identity head `[pre-tanh mean | log σ = 0]`, so that SAC's deterministic
    /// `tanh(mean)` ([`crate::algo::sac::SacPolicy`]) is π_m(s).
    pub fn sac_head(&self, b: &B, m: usize) -> anyhow::Result<(MlpSpec, Vec<f32>)> {
        let one = MlpSpec {
            models: 1,
            ..self.actor.spec.clone()
        };
        let p = unstack_params(&one, self.models, &b.read(&self.actor.params)?, m);
        let mut sizes = one.sizes.clone();
        *sizes.last_mut().expect("an MLP has sizes") = 2 * self.act_dim;
        let spec = MlpSpec {
            models: 1,
            sizes,
            hidden: Act::Relu,
            output: Act::Identity,
        };
        let mut out = Vec::with_capacity(spec.param_count());
        let layers = one.layers(1);
        let last = layers.len() - 1;
        for (l, (d, at, _)) in layers.into_iter().enumerate() {
            out.extend_from_slice(&p[at.w..at.w + d.w_len()]);
            if l == last {
                out.extend(std::iter::repeat_n(0.0, d.w_len()));
            }
            out.extend_from_slice(&p[at.b..at.b + d.b_len()]);
            if l == last {
                out.extend(std::iter::repeat_n(0.0, d.b_len()));
            }
        }
        Ok((spec, out))
    }

    /// Every learned quantity under `prefix` (parameters, targets, moments, EMAs, counts).
    pub fn save(&self, b: &B, ck: &mut Checkpoint, prefix: &str) -> anyhow::Result<()> {
        put(ck, format!("{prefix}actor"), &b.read(&self.actor.params)?);
        save_adam(b, ck, &format!("{prefix}actor.adam"), &self.actor_opt)?;
        for k in 0..2 {
            put(ck, format!("{prefix}psi{k}"), &b.read(&self.psi[k].params)?);
            put(
                ck,
                format!("{prefix}psi{k}.target"),
                &b.read(&self.psi_target[k].params)?,
            );
            save_adam(b, ck, &format!("{prefix}psi{k}.adam"), &self.psi_opt[k])?;
        }
        let sums: Vec<f64> = self.ema.iter().flat_map(|e| e.sum.clone()).collect();
        ck.insert(&format!("{prefix}ema"), Tensor::f64(&[sums.len()], sums));
        ck.meta(
            &format!("{prefix}ema.n"),
            self.ema.first().map_or(0, |e| e.n),
        );
        ck.meta(&format!("{prefix}updates"), self.updates);
        Ok(())
    }

    pub fn load(&mut self, b: &B, ck: &Checkpoint, prefix: &str) -> anyhow::Result<()> {
        let n = b.len(&self.actor.params);
        b.write(
            &mut self.actor.params,
            &take(ck, &format!("{prefix}actor"), n)?,
        )?;
        load_adam(
            b,
            ck,
            &format!("{prefix}actor.adam"),
            n,
            &mut self.actor_opt,
        )?;
        for k in 0..2 {
            let n = b.len(&self.psi[k].params);
            b.write(
                &mut self.psi[k].params,
                &take(ck, &format!("{prefix}psi{k}"), n)?,
            )?;
            b.write(
                &mut self.psi_target[k].params,
                &take(ck, &format!("{prefix}psi{k}.target"), n)?,
            )?;
            load_adam(
                b,
                ck,
                &format!("{prefix}psi{k}.adam"),
                n,
                &mut self.psi_opt[k],
            )?;
        }
        let d = self.config.features;
        let sums = ck
            .tensor(&format!("{prefix}ema"), &[self.models * d])?
            .to_vec();
        let n_ema: u32 = ck.get_meta(&format!("{prefix}ema.n"))?.parse()?;
        for (k, e) in self.ema.iter_mut().enumerate() {
            e.sum = sums[k * d..(k + 1) * d].to_vec();
            e.n = n_ema;
        }
        self.updates = ck.get_meta(&format!("{prefix}updates"))?.parse()?;
        Ok(())
    }
}
