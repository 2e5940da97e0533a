//! C-AIRL: a context-conditioned AIRL-ME (paper l. 296; `docs/methods.md`), the
//! paper's baseline that shares ConTraIRL's context-modulated input layer but learns no
//! expert structure.
//!
//! ```text
//! f_k(s, s′) = g_θ(s; c_k) + γ (1 − term) h_{φ_k}(s′) − h_{φ_k}(s)     (AIRL's logit)
//! L = BCE(f, y), y = 1 on expert transitions, 0 on learner ones          (state-only)
//! r_SAC(s; k) = RunningNorm(g_θ(s; c_k))                                 (AIRL-ME)
//! ```
//!
//! Per epoch: `c_airl.updates_per_epoch` discriminator steps, each on ⌈batch / M⌉ expert
//! transitions (consecutive pool states of one trajectory; a target context's come from its
//! prefix) and as many learner transitions (uniform over the context's replay, with their
//! terminations) from every context, with `c_airl.state_noise` on their states and, with
//! `c_airl.lambda_gp`, a gradient penalty on g at interpolates of the two; then the run
//! loop's SAC updates on the relabelled reward.
//!
//! - [`config`]: the `[c_airl]` section (sizes, optimiser, the switches of the spec).
//! - [`model`]: g, the shaping nets, the loss and its gradient, on any backend.
//! - [`norm`]: the running reward normaliser.

pub mod config;
pub mod model;
pub mod norm;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::algo::sac::SampledBatch;
use crate::data::checkpoint::{Checkpoint, Tensor};
use crate::engine::Backend;
use crate::irl::method::{
    EpochData, Losses, Method, MethodContext, RewardModel, RewardRows, RewardUse,
};
use crate::irl::protocol::contexts::descriptors;
use crate::irl::protocol::expert_pool::ExpertPool;
use crate::irl::protocol::instance_noise::add_instance_noise;
use crate::irl::protocol::seeds::{epoch_rng, EpochStream};

pub use config::{CAirlConfig, Descriptor, PolicyReward};
pub use model::{DiscBatch, DiscLosses, Discriminator};
pub use norm::RunningNorm;

/// Checkpoint prefix of every C-AIRL tensor.
const NAME: &str = "c_airl";

/// Metric names of [`DiscLosses`], in the metrics columns' order: the two BCE halves, then
/// the shares of expert and learner rows the discriminator classifies right (before each
/// step, so a share near 0.5 on both is a discriminator that has not learned), then λ_GP P.
const LOSS_NAMES: [&str; 5] = [
    "loss_disc_expert",
    "loss_disc_learner",
    "disc_accuracy_expert",
    "disc_accuracy_learner",
    "loss_disc_penalty",
];

/// C-AIRL as a [`RewardModel`]: the discriminator, the reward normaliser, the switches.
pub struct CAirl<B: Backend> {
    pub config: CAirlConfig,
    pub disc: Discriminator<B>,
    pub norm: RunningNorm,
    seed: u64,
}

/// Pool rows of context k that have their successor in the pool (the expert transitions).
fn expert_pairs(pool: &ExpertPool) -> Vec<Vec<usize>> {
    pool.rows_of_context
        .iter()
        .map(|rows| {
            rows.iter()
                .copied()
                .filter(|&i| pool.next[i].is_some())
                .collect()
        })
        .collect()
}

/// One stratified discriminator batch ([`model`]'s row layout): for every context, `r`
/// expert transitions drawn uniformly from its pool pairs, then `r` learner transitions from
/// the most recent `window` of its replay (0: all of it; raw there, normalised with the
/// pool's statistics here).
pub fn sample_batch(
    data: &EpochData<'_>,
    pairs: &[Vec<usize>],
    r: usize,
    window: usize,
    rng: &mut ChaCha8Rng,
) -> DiscBatch {
    let pool = data.pool;
    let o = pool.obs_dim;
    let mut batch = DiscBatch::default();
    let mut learner = SampledBatch::default();
    for (k, rows) in pairs.iter().enumerate() {
        for _ in 0..r {
            let i = rows[rng.gen_range(0..rows.len())];
            let j = pool.next[i].expect("expert pairs have a successor");
            batch
                .states
                .extend_from_slice(&pool.states[i * o..(i + 1) * o]);
            batch
                .next_states
                .extend_from_slice(&pool.states[j * o..(j + 1) * o]);
            batch.terminated.push(false); // an expert trajectory end is not a termination
        }
        learner.clear(1, r, o, 0);
        data.buffers[k].sample_recent_into(rng, r, window, &mut learner);
        pool.norm.apply(&mut learner.obs);
        pool.norm.apply(&mut learner.next_obs);
        batch.states.extend_from_slice(&learner.obs);
        batch.next_states.extend_from_slice(&learner.next_obs);
        batch.terminated.extend_from_slice(&learner.terminated);
    }
    batch
}

impl<B: Backend> CAirl<B> {
    /// The model of `config` (its `[c_airl]` section, defaults where absent) for the contexts
    /// of `table`; with `pool` (training), every context must have an expert transition.
    pub fn new(b: &B, config: &CAirlConfig, ctx: &MethodContext<'_>) -> anyhow::Result<Self> {
        let (c, table) = (config.clone(), ctx.table);
        c.validate()?;
        if let Some(pool) = ctx.pool {
            for (context, rows) in table.contexts.iter().zip(expert_pairs(pool)) {
                anyhow::ensure!(
                    !rows.is_empty(),
                    "c-airl needs consecutive expert states (s, s′); {} has none under run.target_subset = {:?} (use \"prefix\")",
                    context.name,
                    ctx.target_subset
                );
            }
        }
        let m = table.contexts.len();
        let disc = Discriminator::new(
            b,
            &c,
            ctx.gamma,
            table.env.obs_dim(),
            &descriptors(table, c.descriptor),
            m,
            c.batch.div_ceil(m),
            ctx.policy_batch,
            ctx.seed ^ 0xCA1,
        )?;
        Ok(CAirl {
            config: c,
            disc,
            norm: RunningNorm::default(),
            seed: ctx.seed,
        })
    }
}

impl<B: Backend> RewardModel<B> for CAirl<B> {
    fn method(&self) -> Method {
        Method::CAirl
    }

    fn loss_names(&self) -> &'static [&'static str] {
        &LOSS_NAMES
    }

    /// `c_airl.updates_per_epoch` discriminator steps (`docs/methods.md`); the mean losses.
    fn learn(&mut self, b: &B, data: &EpochData<'_>) -> anyhow::Result<Losses> {
        let mut rng = epoch_rng(EpochStream::CAirl, self.seed, data.epoch);
        let pairs = expert_pairs(data.pool);
        let k = self.config.updates_per_epoch;
        let mut mean = DiscLosses::default();
        for _ in 0..k {
            let mut batch = sample_batch(
                data,
                &pairs,
                self.disc.per_context,
                self.config.learner_window,
                &mut rng,
            );
            let sigma = self.config.state_noise;
            add_instance_noise(&mut batch.states, sigma, &mut rng);
            add_instance_noise(&mut batch.next_states, sigma, &mut rng);
            if self.config.lambda_gp > 0.0 {
                let rm = self.disc.per_context * self.disc.contexts;
                batch.alpha = (0..rm).map(|_| rng.gen::<f32>()).collect();
            }
            let l = self.disc.update(b, &batch)?;
            let w = 1.0 / k as f32;
            mean.expert += w * l.expert;
            mean.learner += w * l.learner;
            mean.accuracy_expert += w * l.accuracy_expert;
            mean.accuracy_learner += w * l.accuracy_learner;
            mean.penalty += w * l.penalty;
        }
        Ok(Losses {
            total: mean.total(),
            parts: LOSS_NAMES
                .iter()
                .copied()
                .zip([
                    mean.expert,
                    mean.learner,
                    mean.accuracy_expert,
                    mean.accuracy_learner,
                    mean.penalty,
                ])
                .collect(),
        })
    }

    /// `g` and the shaped logit are; `RunningNorm(g)` (the default) is not: its statistics
    /// follow every SAC batch.
    fn reward_is_per_row(&self) -> bool {
        self.config.reward != PolicyReward::NormalizedG
    }

    /// The reward of `c_airl.reward` on every row: by default RunningNorm(g(s; c)), the
    /// statistics updated first on SAC's batches ([`RewardUse::Train`]).
    fn reward(&mut self, b: &B, rows: &RewardRows, why: RewardUse) -> anyhow::Result<Vec<f32>> {
        let mut g = self.disc.reward_g(b, &rows.states, &rows.context)?;
        match self.config.reward {
            PolicyReward::NormalizedG => {
                if why == RewardUse::Train {
                    self.norm.update(&g);
                }
                self.norm.apply(&mut g);
            }
            PolicyReward::G => {}
            PolicyReward::Shaped => {
                let h = self.disc.shaping(b, &rows.states, &rows.context)?;
                let h_next = self.disc.shaping(b, &rows.next_states, &rows.context)?;
                let gamma = self.disc.gamma;
                for (i, f) in g.iter_mut().enumerate() {
                    let alive = if rows.terminated[i] { 0.0 } else { 1.0 };
                    *f += gamma * alive * h_next[i] - h[i];
                }
            }
        }
        Ok(g)
    }

    /// The discriminator, its optimiser moments and the reward normaliser.
    fn save(&self, b: &B, ck: &mut Checkpoint) -> anyhow::Result<()> {
        self.disc.save(b, ck, NAME)?;
        ck.insert(
            &format!("{NAME}.reward_norm"),
            Tensor::f64(&[3], self.norm.to_array()),
        );
        Ok(())
    }

    fn load(&mut self, b: &B, ck: &Checkpoint) -> anyhow::Result<()> {
        self.disc.load(b, ck, NAME)?;
        self.norm = RunningNorm::from_array(&ck.tensor(&format!("{NAME}.reward_norm"), &[3])?);
        Ok(())
    }
}
