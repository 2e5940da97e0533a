//! SFM as a [`RewardModel`]: the shared features φ(s; c) (trained in the epoch's
//! reward-learning phase) and, by `sfm.actor`:
//! - `td3`: the per-context expert SFs ψ^E_k and the TD3-style [`SfLearner`] the run loop's
//!   TD3 learner drives through [`PolicyAgent`]; its reward, the implied
//!   r̃_k(s) = (ψ^E_k − ψ̃^π_k)ᵀ φ(s; c_k) (`docs/methods.md`), is for the learned-vs-true
//!   return curves and `reward-check`; no SAC trains on it;
//! - `sac`: the expert's and the learner's mean features μ^E_k, μ^π_k, refreshed each epoch,
//!   and the reward r_k(s) = ŵ_kᵀ φ(s; c_k), ŵ_k = (μ^E_k − μ^π_k)/‖μ^E_k − μ^π_k‖, that the
//!   run loop's SAC trains on (the SF critic's Q = wᵀψ^π, learned by SAC's own critic).
//!
//! Every input of φ, ψ and π is a state normalised with the expert pool's [`StateNorm`]
//! (the learner does not keep its own running statistics), so the expert states bootstrap ψ
//! directly and the exported policy folds that normalisation into its [`ObsNorm`].

use rand::Rng;

use crate::algo::sac::obs_norm::ObsNorm;
use crate::algo::sac::SampledBatch;
use crate::data::checkpoint::{Checkpoint, Tensor};
use crate::engine::nn::{InContext, MlpSpec};
use crate::engine::Backend;
use crate::irl::method::{
    EpochData, Losses, Method, MethodContext, PolicyAgent, RewardModel, RewardRows, RewardUse,
};
use crate::irl::protocol::contexts::descriptors;
use crate::irl::protocol::expert_pool::{ExpertPool, StateNorm};
use crate::irl::protocol::instance_noise::add_instance_noise;
use crate::irl::protocol::seeds::{epoch_rng, EpochStream};

use super::config::{SfmActor, SfmConfig};
use super::features::{FeatureOpt, Features};
use super::learner::{SfBatch, SfLearner, SfStats};
use super::ops;

/// Checkpoint prefix of every SFM tensor.
const NAME: &str = "sfm";

/// Metric names of the epoch's losses: the feature discriminator's BCE, and the SF TD loss,
/// the actor objective and the SF gap ‖(1 − γ)(ψ^E − ψ̃^π)‖ of the last policy phase (means
/// over its updates and contexts).
const LOSS_NAMES: [&str; 4] = ["loss_features", "loss_sf", "loss_actor", "sf_gap"];

/// Rows of one φ inference pass (longer inputs run in chunks).
const INFER_ROWS: usize = 256;

/// Sums of the policy phase's statistics, reported (as means) by the next epoch's
/// [`RewardModel::learn`] and kept in the checkpoint in between.
#[derive(Clone, Debug, Default)]
struct PhaseStats {
    sf: f64,
    actor: f64,
    n_sf: usize,
    n_actor: usize,
}

/// SFM's model: features, their optimiser, the learner and the expert SFs.
pub struct Sfm<B: Backend> {
    pub config: SfmConfig,
    pub features: Features<B>,
    infer: Features<B>,
    opt: FeatureOpt<B>,
    /// The TD3-style actors and SF critics (`sfm.actor = "td3"`); `None` when SAC trains on
    /// the reward.
    pub learner: Option<SfLearner<B>>,
    /// μ^π_k `(M, d)`: the learner's mean features over its replay (`sfm.actor = "sac"`).
    pub learner_mean: Vec<f64>,
    /// Descriptor rows `(M, c_dim)` of the contexts (`sfm.descriptor`), on the backend.
    desc: B::Buf,
    /// ψ^E of every context `(M, d)` (`td3`); μ^E, its mean features (`sac`).
    pub expert_sf: Vec<f64>,
    /// The pool's state statistics (every input of φ, ψ, π).
    norm: Option<StateNorm>,
    obs_dim: usize,
    models: usize,
    seed: u64,
    stats: PhaseStats,
    /// Pool rows of every expert trajectory window, per context, in time order.
    windows: Vec<Vec<Vec<usize>>>,
}

/// The error of asking `sfm.actor = "sac"` for its TD3 learner.
fn no_td3() -> anyhow::Error {
    anyhow::anyhow!("sfm.actor = \"sac\" has no TD3 actor: SAC trains on SFM's reward")
}

/// The expert windows of every context: chains of pool rows linked by `next`, each from a
/// row no other row leads to.
fn windows(pool: &ExpertPool) -> Vec<Vec<Vec<usize>>> {
    let mut has_prev = vec![false; pool.len()];
    for j in pool.next.iter().flatten() {
        has_prev[*j] = true;
    }
    pool.rows_of_context
        .iter()
        .map(|rows| {
            rows.iter()
                .filter(|&&i| !has_prev[i])
                .map(|&start| {
                    let mut w = vec![start];
                    while let Some(j) = pool.next[*w.last().unwrap()] {
                        w.push(j);
                    }
                    w
                })
                .collect()
        })
        .collect()
}

impl<B: Backend> Sfm<B> {
    /// The model of `config` (its `[sfm]` section, defaults where absent) for the contexts of
    /// `table`; with `pool` (training) its expert windows, which must start at t = 0.
    pub fn new(b: &B, config: &SfmConfig, ctx: &MethodContext<'_>) -> anyhow::Result<Self> {
        let (c, table, pool) = (config.clone(), ctx.table, ctx.pool);
        c.validate()?;
        let m = table.contexts.len();
        let (o, a) = (table.env.obs_dim(), table.env.action_dim());
        let wins = pool.map(windows).unwrap_or_else(|| vec![Vec::new(); m]);
        if let Some(pool) = pool {
            for (context, w) in table.contexts.iter().zip(&wins) {
                anyhow::ensure!(
                    !w.is_empty() && w.iter().all(|w| pool.phase[w[0]] == 0.0),
                    "sfm needs expert windows that start at t = 0 (the start-state SF); {} has none under run.target_subset = {:?} (use \"prefix\")",
                    context.name,
                    ctx.target_subset
                );
            }
        }
        let desc_rows = descriptors(table, c.descriptor);
        let c_dim = desc_rows.len() / m;
        let desc = b.upload(&desc_rows)?;
        let seed = ctx.seed;
        let per = c.feature_batch.div_ceil(m);
        let features = Features::new(b, &c, o, m, c_dim, 2 * per * m, seed ^ 0x5F3)?;
        let mut infer = Features::new(b, &c, o, m, c_dim, INFER_ROWS, seed ^ 0x5F3)?;
        infer.copy_from(b, &features)?;
        let opt = FeatureOpt::new(b, &c, &features)?;
        let boot = wins.iter().map(Vec::len).max().unwrap_or(1).max(1);
        let seeds: Vec<u64> = (0..m as u64).map(|k| seed ^ 0x5F4 ^ (k << 20)).collect();
        let learner = match c.actor {
            SfmActor::Td3 => Some(SfLearner::new(
                b,
                &c,
                o,
                a,
                c.batch.unwrap_or(ctx.policy_batch),
                boot,
                &seeds,
            )?),
            SfmActor::Sac => None,
        };
        Ok(Sfm {
            expert_sf: vec![0.0; m * c.features],
            learner_mean: vec![0.0; m * c.features],
            norm: pool.map(|p| p.norm.clone()),
            config: c,
            features,
            infer,
            opt,
            learner,
            desc,
            obs_dim: o,
            models: m,
            seed,
            stats: PhaseStats::default(),
            windows: wins,
        })
    }

    /// φ `(n, d)` of pool-normalised `states: (n, obs)` in contexts `context: (n,)`.
    pub fn phi(&mut self, b: &B, states: &[f32], context: &[u32]) -> anyhow::Result<Vec<f32>> {
        let (o, d) = (self.obs_dim, self.config.features);
        let n = context.len();
        let mut out = Vec::with_capacity(n * d);
        let mut x = vec![0.0f32; INFER_ROWS * o];
        let mut g = vec![0u32; INFER_ROWS];
        for start in (0..n).step_by(INFER_ROWS) {
            let len = (n - start).min(INFER_ROWS);
            x.iter_mut().for_each(|v| *v = 0.0);
            g.iter_mut().for_each(|v| *v = 0);
            x[..len * o].copy_from_slice(&states[start * o..(start + len) * o]);
            g[..len].copy_from_slice(&context[start..start + len]);
            let (xs, gs) = (b.upload(&x)?, b.upload_u32(&g)?);
            self.infer
                .forward(b, InContext::new(&self.desc, &xs, &gs))?;
            out.extend_from_slice(&b.read(self.infer.phi())?[..len * d]);
        }
        Ok(out)
    }

    /// ψ^E of every context from the current φ, ψ₁ and π: the mean over its windows of the
    /// discounted feature sum, bootstrapped at the window's last state (`docs/methods.md`).
    fn refresh_expert_sf(&mut self, b: &B, pool: &ExpertPool) -> anyhow::Result<()> {
        let (o, d, m) = (self.obs_dim, self.config.features, self.models);
        let gamma = self.config.gamma;
        let n = self.td3()?.eval_rows;
        let mut last = vec![0.0f32; m * n * o];
        for (k, wins) in self.windows.iter().enumerate() {
            for slot in 0..n {
                let w = &wins[slot % wins.len()];
                let i = *w.last().unwrap();
                last[(k * n + slot) * o..(k * n + slot + 1) * o]
                    .copy_from_slice(&pool.states[i * o..(i + 1) * o]);
            }
        }
        let (_, boot) = self.td3()?.policy_sf(b, &last, n)?;
        let windows = self.windows.clone();
        for (k, wins) in windows.iter().enumerate() {
            let mut sf = vec![0.0f64; d];
            for (slot, w) in wins.iter().enumerate() {
                let mut states = Vec::with_capacity(w.len() * o);
                for &i in w {
                    states.extend_from_slice(&pool.states[i * o..(i + 1) * o]);
                }
                let phi = self.phi(b, &states, &vec![k as u32; w.len()])?;
                let bs = &boot[(k * n + slot) * d..(k * n + slot + 1) * d];
                let e = ops::expert_sf(&phi, bs, gamma, d);
                sf.iter_mut()
                    .zip(e)
                    .for_each(|(s, v)| *s += v / wins.len() as f64);
            }
            self.expert_sf[k * d..(k + 1) * d].copy_from_slice(&sf);
        }
        Ok(())
    }

    /// The TD3 learner, or the error that `sfm.actor = "sac"` has none.
    fn td3(&mut self) -> anyhow::Result<&mut SfLearner<B>> {
        self.learner.as_mut().ok_or_else(no_td3)
    }

    /// μ^E_k, the mean features of context k's expert states, and μ^π_k, the mean features
    /// of `learner_rows` states of its replay (`sfm.actor = "sac"`), under the current φ.
    fn refresh_mean_features(
        &mut self,
        b: &B,
        data: &EpochData<'_>,
        rng: &mut impl Rng,
    ) -> anyhow::Result<()> {
        let (o, d) = (self.obs_dim, self.config.features);
        let pool = data.pool;
        let mean = |phi: &[f32]| -> Vec<f64> {
            let n = (phi.len() / d).max(1) as f64;
            let mut mu = vec![0.0f64; d];
            for row in phi.chunks_exact(d) {
                mu.iter_mut()
                    .zip(row)
                    .for_each(|(m, &x)| *m += x as f64 / n);
            }
            mu
        };
        for (k, rows) in pool.rows_of_context.iter().enumerate() {
            let mut states = Vec::with_capacity(rows.len() * o);
            for &i in rows {
                states.extend_from_slice(&pool.states[i * o..(i + 1) * o]);
            }
            let phi = self.phi(b, &states, &vec![k as u32; rows.len()])?;
            self.expert_sf[k * d..(k + 1) * d].copy_from_slice(&mean(&phi));
            let n = self.config.learner_rows;
            let mut learner = SampledBatch::default();
            learner.clear(1, n, o, 0);
            data.buffers[k].sample_into(rng, n, &mut learner);
            pool.norm.apply(&mut learner.obs);
            let phi = self.phi(b, &learner.obs, &vec![k as u32; n])?;
            self.learner_mean[k * d..(k + 1) * d].copy_from_slice(&mean(&phi));
        }
        Ok(())
    }

    /// w `(M, d)`: ψ^E − ψ̃^π (`td3`), or the unit direction (μ^E − μ^π)/‖μ^E − μ^π‖ (`sac`;
    /// zero where the two means coincide, as before the first epoch).
    fn direction(&self) -> Vec<f64> {
        let d = self.config.features;
        match &self.learner {
            Some(l) => l.direction(&self.expert_sf),
            None => {
                let mut w = self.mean_gap();
                for r in w.chunks_exact_mut(d) {
                    let norm = r.iter().map(|x| x * x).sum::<f64>().sqrt();
                    if norm > 0.0 {
                        r.iter_mut().for_each(|x| *x /= norm);
                    }
                }
                w
            }
        }
    }

    /// μ^E − μ^π `(M, d)` (`sac`).
    fn mean_gap(&self) -> Vec<f64> {
        self.expert_sf
            .iter()
            .zip(&self.learner_mean)
            .map(|(e, l)| e - l)
            .collect()
    }

    /// The feature gap averaged over the contexts: ‖(1 − γ)(ψ^E − ψ̃^π)‖ (`td3`), or
    /// ‖μ^E − μ^π‖ (`sac`), both on the scale of a mean feature.
    fn gap(&self) -> f64 {
        let d = self.config.features;
        let (w, scale) = match &self.learner {
            Some(l) => (l.direction(&self.expert_sf), 1.0 - self.config.gamma as f64),
            None => (self.mean_gap(), 1.0),
        };
        w.chunks_exact(d)
            .map(|r| scale * r.iter().map(|x| x * x).sum::<f64>().sqrt())
            .sum::<f64>()
            / self.models as f64
    }
}

impl<B: Backend> RewardModel<B> for Sfm<B> {
    fn method(&self) -> Method {
        Method::Sfm
    }

    fn loss_names(&self) -> &'static [&'static str] {
        &LOSS_NAMES
    }

    /// `sfm.feature_updates` BCE steps of φ's discriminator, each on ⌈batch / M⌉ expert and
    /// as many learner states of every context (`docs/methods.md`), then ψ^E (`td3`) or μ^E
    /// and μ^π (`sac`) refreshed under the new φ. Also reports the previous policy phase's SF
    /// statistics (`td3`; 0 under `sac`).
    fn learn(&mut self, b: &B, data: &EpochData<'_>) -> anyhow::Result<Losses> {
        let pool = data.pool;
        self.norm = Some(pool.norm.clone());
        let mut rng = epoch_rng(EpochStream::Sfm, self.seed, data.epoch);
        let (o, m) = (self.obs_dim, self.models);
        let per = self.features.rows / (2 * m);
        let mut labels = vec![1.0f32; per * m];
        labels.extend(vec![0.0f32; per * m]);
        let mut feature_loss = 0.0f64;
        let k_steps = self.config.feature_updates;
        for _ in 0..k_steps {
            let mut states = Vec::with_capacity(2 * per * m * o);
            let mut groups = Vec::with_capacity(2 * per * m);
            for (k, rows) in pool.rows_of_context.iter().enumerate() {
                for _ in 0..per {
                    let i = rows[rng.gen_range(0..rows.len())];
                    states.extend_from_slice(&pool.states[i * o..(i + 1) * o]);
                    groups.push(k as u32);
                }
            }
            let mut learner = SampledBatch::default();
            for k in 0..m {
                learner.clear(1, per, o, 0);
                data.buffers[k].sample_into(&mut rng, per, &mut learner);
                pool.norm.apply(&mut learner.obs);
                states.extend_from_slice(&learner.obs);
                groups.extend(std::iter::repeat_n(k as u32, per));
            }
            add_instance_noise(&mut states, self.config.state_noise, &mut rng);
            let (xs, gs) = (b.upload(&states)?, b.upload_u32(&groups)?);
            let l =
                self.features
                    .loss_and_grads(b, InContext::new(&self.desc, &xs, &gs), &labels)?;
            self.opt.step(b, &mut self.features)?;
            feature_loss += l as f64 / k_steps.max(1) as f64;
        }
        self.infer.copy_from(b, &self.features)?;
        match self.config.actor {
            SfmActor::Td3 => self.refresh_expert_sf(b, pool)?,
            SfmActor::Sac => self.refresh_mean_features(b, data, &mut rng)?,
        }
        let s = std::mem::take(&mut self.stats);
        let mean = |v: f64, n: usize| if n == 0 { 0.0 } else { v / n as f64 };
        let parts = [
            feature_loss as f32,
            mean(s.sf, s.n_sf) as f32,
            mean(s.actor, s.n_actor) as f32,
            self.gap() as f32,
        ];
        Ok(Losses {
            total: parts[0],
            parts: LOSS_NAMES.iter().copied().zip(parts).collect(),
        })
    }

    /// The implied reward wᵀ φ(s; c_k) of every row: w = ψ^E_k − ψ̃^π_k (`td3`) or the unit
    /// ŵ_k (`sac`).
    fn reward(&mut self, b: &B, rows: &RewardRows, _why: RewardUse) -> anyhow::Result<Vec<f32>> {
        let d = self.config.features;
        let phi = self.phi(b, &rows.states, &rows.context)?;
        Ok(ops::implied_rewards(
            &self.direction(),
            &phi,
            &rows.context,
            d,
        ))
    }

    /// Under `sac` the reward is fixed between two reward-learning phases (φ and ŵ change only
    /// there), so SAC's relabelling may cache it; under `td3` no SAC trains on it.
    fn reward_is_per_row(&self) -> bool {
        self.learner.is_none()
    }

    fn save(&self, b: &B, ck: &mut Checkpoint) -> anyhow::Result<()> {
        self.opt
            .save(b, &self.features, ck, &format!("{NAME}.features"))?;
        match &self.learner {
            Some(l) => l.save(b, ck, &format!("{NAME}."))?,
            None => ck.insert(
                &format!("{NAME}.learner_mean"),
                Tensor::f64(&[self.learner_mean.len()], self.learner_mean.clone()),
            ),
        }
        ck.insert(
            &format!("{NAME}.expert_sf"),
            Tensor::f64(&[self.expert_sf.len()], self.expert_sf.clone()),
        );
        let s = &self.stats;
        ck.insert(
            &format!("{NAME}.phase_stats"),
            Tensor::f64(&[4], vec![s.sf, s.actor, s.n_sf as f64, s.n_actor as f64]),
        );
        Ok(())
    }

    fn load(&mut self, b: &B, ck: &Checkpoint) -> anyhow::Result<()> {
        self.opt
            .load(b, &mut self.features, ck, &format!("{NAME}.features"))?;
        self.infer.copy_from(b, &self.features)?;
        let mean_key = format!("{NAME}.learner_mean");
        let written_by = if ck.tensors.contains_key(&mean_key) {
            SfmActor::Sac
        } else {
            SfmActor::Td3
        };
        anyhow::ensure!(
            written_by == self.config.actor,
            "{}: written by SFM with sfm.actor = {:?}, but the config says {:?}: set sfm.actor = \"{}\" in the run's [sfm] section (runs written before the key existed are td3)",
            ck.source.display(),
            written_by,
            self.config.actor,
            written_by.key()
        );
        match &mut self.learner {
            Some(l) => l.load(b, ck, &format!("{NAME}."))?,
            None => {
                self.learner_mean = ck.tensor(&mean_key, &[self.learner_mean.len()])?.to_vec();
            }
        }
        self.expert_sf = ck
            .tensor(&format!("{NAME}.expert_sf"), &[self.expert_sf.len()])?
            .to_vec();
        let s = ck.tensor(&format!("{NAME}.phase_stats"), &[4])?;
        self.stats = PhaseStats {
            sf: s[0],
            actor: s[1],
            n_sf: s[2] as usize,
            n_actor: s[3] as usize,
        };
        Ok(())
    }

    fn policy_agent(&mut self) -> Option<&mut dyn PolicyAgent<B>> {
        match self.learner {
            Some(_) => Some(self),
            None => None,
        }
    }
}

impl<B: Backend> PolicyAgent<B> for Sfm<B> {
    fn act(&mut self, b: &B, states: &[f32]) -> anyhow::Result<Vec<f32>> {
        self.td3()?.act(b, states, 1)
    }

    fn update(&mut self, b: &B, rows: &RewardRows, actions: &[f32]) -> anyhow::Result<Vec<f32>> {
        let d = self.config.features;
        let phi = self.phi(b, &rows.states, &rows.context)?;
        let expert_sf = std::mem::take(&mut self.expert_sf);
        let learner = self.td3()?;
        let batch = SfBatch {
            obs: rows.states.clone(),
            next_obs: rows.next_states.clone(),
            actions: actions.to_vec(),
            noise: learner.draw_noise(),
            terminated: rows.terminated.clone(),
            phi,
        };
        let stats = learner.update(b, &batch, &expert_sf);
        self.expert_sf = expert_sf;
        let SfStats {
            sf_loss,
            actor_objective,
        } = stats?;
        let m = self.models as f64;
        self.stats.sf += sf_loss.iter().map(|&x| x as f64).sum::<f64>() / m;
        self.stats.n_sf += 1;
        if let Some(a) = actor_objective {
            self.stats.actor += a.iter().sum::<f64>() / m;
            self.stats.n_actor += 1;
        }
        Ok(ops::implied_rewards(
            &self.direction(),
            &batch.phi,
            &rows.context,
            d,
        ))
    }

    fn policy(&self, b: &B, m: usize) -> anyhow::Result<(MlpSpec, Vec<f32>, ObsNorm)> {
        let learner = self.learner.as_ref().ok_or_else(no_td3)?;
        let o = learner.obs_dim;
        let (spec, out) = learner.sac_head(b, m)?;
        let norm = self.norm.as_ref().ok_or_else(|| {
            anyhow::anyhow!("sfm: no state statistics (the model was not trained here)")
        })?;
        // (x − μ)/√(var + 1e-8) with var = std² − 1e-8 is the pool's (x − μ)/std, clip ±10
        let obs_norm = ObsNorm {
            mean: norm.mean.clone(),
            var: norm.std.iter().map(|s| s * s - 1e-8).collect(),
            count: 1.0,
            clip: 10.0,
            enabled: true,
        };
        debug_assert_eq!(obs_norm.mean.len(), o);
        Ok((spec, out, obs_norm))
    }

    fn reseed(&mut self, seed: u64) {
        if let Some(l) = &mut self.learner {
            l.reseed(seed);
        }
    }

    fn action_noise(&self) -> f32 {
        self.config.action_noise
    }

    fn batch_size(&self) -> usize {
        self.learner.as_ref().map_or(0, |l| l.batch)
    }
}
