//! TraIRL (Gui & Doshi, arXiv 2501.01669; paper l. 295; `docs/methods.md`), the
//! paper's transfer-IRL baseline in the ConTraIRL setting: a VAE abstraction with a shared,
//! context-conditioned encoder and per-context decoder heads, a WGAN-GP critic on the
//! abstraction, and an f-IRL reward on the abstraction.
//!
//! ```text
//! z̄(s; k) = μ_ω(s; c_k)                        the abstraction (the mean, never a sample)
//! critic ×10:  min_χ  Σ_k [E_{L_k} D(z̄) − E_{E_k} D(z̄)] + λ_GP E_ẑ (‖∇D(ẑ)‖ − 1)²
//! VAE ×10:     min_ω,Dec  λ_VAE 1/M Σ_k E_{E_k}[‖Dec_k(z̃) − s‖²/obs + λ_D KL] + λ_WGAN gap/M
//! reward ×10:  min_θ  λ_F Σ_k [1/N Σ_n C_n R_n − C̄ R̄] / T,  C_n = −Σ_t D(z̄), R_n = Σ_t r_θ(z̄)
//! r_SAC(s; k) = clamp(r_θ(z̄(s; k)), ±10)       relabelled on every SAC batch
//! ```
//!
//! Per epoch (after the run loop's episode restart): the learner trajectories are each
//! context's `trairl.trajectories` most recent episode segments of its replay
//! ([`crate::algo::sac::replay::ReplayBuffer::episode_segments`]); then the critic, VAE and
//! reward steps in that order (the update order of 23JKS's `new.py`), each critic / VAE step
//! on ⌈`trairl.batch` / M⌉ expert states of every context (a target's: its prefix) and as many
//! learner states drawn uniformly from that context's trajectories; the reward steps use
//! every state of the trajectories (learner only: a target has no full expert trajectory),
//! with the covariance weights computed once from the frozen encoder and critic.
//!
//! - [`config`]: the `[trairl]` section (sizes, weights, optimisers, the spec's switches).
//! - [`model`]: the networks, the three losses with their gradients (the critic's exact
//!   gradient penalty is the engine's [`crate::engine::nn::GradPenalty`]), on any backend.
//! - [`ops`]: the host-side elementwise pieces (VAE sample + KL, penalty pieces, clamp mask,
//!   covariance weights, gradient-norm clip).

pub mod config;
pub mod model;
pub mod ops;
pub mod vae;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::data::checkpoint::Checkpoint;
use crate::engine::Backend;
use crate::envs::ContextTable;
use crate::irl::method::{
    EpochData, Losses, Method, MethodContext, RewardModel, RewardRows, RewardUse,
};
use crate::irl::protocol::expert_pool::ExpertPool;
use crate::irl::protocol::instance_noise::add_instance_noise;
use crate::irl::protocol::seeds::{epoch_rng, EpochStream};

pub use config::{Conditioning, TrairlConfig};
pub use model::{CriticLosses, ModelBatch, Nets, Part, Trajectories, VaeLosses};

/// Checkpoint prefix of every TraIRL tensor.
const NAME: &str = "trairl";

/// Metric names of the loss parts, in the metrics columns' order: the critic's gap and
/// penalty (λ_GP P), the VAE's reconstruction, KL and W1 gap (unweighted, means over
/// contexts), the reward's λ_F L_F.
const LOSS_NAMES: [&str; 6] = [
    "loss_critic_gap",
    "loss_critic_gp",
    "loss_vae_recon",
    "loss_vae_kl",
    "loss_vae_gap",
    "loss_reward",
];

/// TraIRL as a [`RewardModel`].
pub struct Trairl<B: Backend> {
    pub config: TrairlConfig,
    pub nets: Nets<B>,
    seed: u64,
}

/// Descriptor rows `(M, c_dim)` of the contexts of `table` (see [`Conditioning`]).
pub fn descriptors(table: &ContextTable, kind: Conditioning) -> Vec<f32> {
    use crate::irl::protocol::contexts::{descriptors as context_descriptors, Descriptor};
    match kind {
        Conditioning::Joint => context_descriptors(table, Descriptor::Joint),
        Conditioning::Factors => context_descriptors(table, Descriptor::Factors),
        Conditioning::None => vec![1.0; table.contexts.len()],
    }
}

/// The learner trajectories of the epoch: the `n` most recent episode segments of every
/// context's replay (states s_t, normalised with the pool's statistics), context by context.
pub fn trajectories(data: &EpochData<'_>, n: usize) -> anyhow::Result<Trajectories> {
    let pool = data.pool;
    let o = pool.obs_dim;
    let mut t = Trajectories::default();
    for (k, buffer) in data.buffers.iter().enumerate() {
        let segments = buffer.episode_segments(n);
        anyhow::ensure!(
            !segments.is_empty(),
            "trairl needs learner episodes in every context's replay, context {k} has none (set policy.learning_starts > 0)"
        );
        for seg in segments {
            for &i in &seg {
                t.states.extend_from_slice(buffer.get(i).0);
            }
            t.contexts.extend(std::iter::repeat_n(k as u32, seg.len()));
            t.lens.push(seg.len());
            t.context_of.push(k);
        }
    }
    debug_assert_eq!(t.states.len(), t.contexts.len() * o);
    pool.norm.apply(&mut t.states);
    Ok(t)
}

/// One stratified critic / VAE batch ([`model`]'s row layout): `r` expert states of every
/// context uniformly from its pool rows, then `r` learner states of every context uniformly
/// from its trajectories; the VAE noise and the penalty's α.
pub fn sample_batch(
    pool: &ExpertPool,
    traj: &Trajectories,
    r: usize,
    latent: usize,
    rng: &mut ChaCha8Rng,
) -> ModelBatch {
    let o = pool.obs_dim;
    let m = pool.rows_of_context.len();
    let mut batch = ModelBatch::default();
    for rows in &pool.rows_of_context {
        for _ in 0..r {
            let i = rows[rng.gen_range(0..rows.len())];
            batch
                .states
                .extend_from_slice(&pool.states[i * o..(i + 1) * o]);
        }
    }
    // each context's states are contiguous in `traj`
    let mut start = vec![usize::MAX; m];
    let mut count = vec![0usize; m];
    for (i, &k) in traj.contexts.iter().enumerate() {
        let k = k as usize;
        start[k] = start[k].min(i);
        count[k] += 1;
    }
    for k in 0..m {
        for _ in 0..r {
            let i = start[k] + rng.gen_range(0..count[k]);
            batch
                .states
                .extend_from_slice(&traj.states[i * o..(i + 1) * o]);
        }
    }
    batch.draw_noise(rng, r * m, latent);
    batch
}

impl<B: Backend> Trairl<B> {
    /// The model of `config` (its `[trairl]` section, defaults where absent) for the contexts
    /// of `table`; with `pool` (training), every context must have expert states.
    pub fn new(b: &B, config: &TrairlConfig, ctx: &MethodContext<'_>) -> anyhow::Result<Self> {
        let (c, table) = (config.clone(), ctx.table);
        c.validate()?;
        if let Some(pool) = ctx.pool {
            for (ctx, rows) in table.contexts.iter().zip(&pool.rows_of_context) {
                anyhow::ensure!(
                    !rows.is_empty(),
                    "trairl: {} has no expert states",
                    ctx.name
                );
            }
        }
        let m = table.contexts.len();
        let nets = Nets::new(
            b,
            &c,
            table.env.obs_dim(),
            &descriptors(table, c.conditioning),
            m,
            c.batch.div_ceil(m),
            ctx.policy_batch * m,
            crate::envs::MAX_EPISODE_STEPS,
            ctx.seed ^ 0x7A1,
        )?;
        Ok(Trairl {
            config: c,
            nets,
            seed: ctx.seed,
        })
    }
}

impl<B: Backend> RewardModel<B> for Trairl<B> {
    fn method(&self) -> Method {
        Method::Trairl
    }

    fn loss_names(&self) -> &'static [&'static str] {
        &LOSS_NAMES
    }

    /// Critic ×`critic_updates`, VAE ×`vae_updates`, reward ×`reward_updates`; the mean
    /// losses. `loss_total` is the sum of the three objectives' means: L_D + L_enc + λ_F L_F.
    fn learn(&mut self, b: &B, data: &EpochData<'_>) -> anyhow::Result<Losses> {
        let c = self.config.clone();
        let mut rng = epoch_rng(EpochStream::Trairl, self.seed, data.epoch);
        let traj = trajectories(data, c.trajectories)?;
        let r = self.nets.per_context;
        let clock = std::time::Instant::now();
        let mut critic = CriticLosses::default();
        for _ in 0..c.critic_updates {
            let mut batch = sample_batch(data.pool, &traj, r, c.latent, &mut rng);
            add_instance_noise(&mut batch.states, c.state_noise, &mut rng);
            let l = self.nets.critic_update(b, &batch)?;
            let w = 1.0 / c.critic_updates as f32;
            critic.gap += w * l.gap;
            critic.penalty += w * l.penalty;
        }
        let mut vae = VaeLosses::default();
        for _ in 0..c.vae_updates {
            let batch = sample_batch(data.pool, &traj, r, c.latent, &mut rng);
            let l = self.nets.vae_update(b, &batch)?;
            let w = 1.0 / c.vae_updates as f32;
            vae.recon += w * l.recon;
            vae.kl += w * l.kl;
            vae.gap += w * l.gap;
        }
        let t_models = clock.elapsed().as_secs_f64();
        // the critic (and, by default, the encoder) are frozen: latents and weights once
        let z = self.nets.encode_mean(b, &traj.states, &traj.contexts)?;
        let weights = self.nets.covariance_weights(b, &traj, &z)?;
        let mut reward = 0.0;
        for _ in 0..c.reward_updates {
            reward += self.nets.reward_update(b, &traj, &z, &weights)? / c.reward_updates as f32;
        }
        tracing::debug!(
            "trairl epoch {}: critic + VAE steps {t_models:.2} s, reward steps {:.2} s on {} trajectories ({} states)",
            data.epoch,
            clock.elapsed().as_secs_f64() - t_models,
            traj.lens.len(),
            traj.len()
        );
        Ok(Losses {
            total: critic.gap + critic.penalty + vae.total(&c) + reward,
            parts: LOSS_NAMES
                .iter()
                .copied()
                .zip([
                    critic.gap,
                    critic.penalty,
                    vae.recon,
                    vae.kl,
                    vae.gap,
                    reward,
                ])
                .collect(),
        })
    }

    /// clamp(r_θ(μ_ω(s; c)), ±`reward_clamp`) of every row's s (state-only, as f-IRL).
    /// The critic on the VAE's mean latent of the row's state: no sampling, no statistics.
    fn reward_is_per_row(&self) -> bool {
        true
    }

    fn reward(&mut self, b: &B, rows: &RewardRows, _why: RewardUse) -> anyhow::Result<Vec<f32>> {
        self.nets.reward_of_states(b, &rows.states, &rows.context)
    }

    /// Every network and its optimiser moments.
    fn save(&self, b: &B, ck: &mut Checkpoint) -> anyhow::Result<()> {
        self.nets.save(b, ck, NAME)
    }

    fn load(&mut self, b: &B, ck: &Checkpoint) -> anyhow::Result<()> {
        self.nets.load(b, ck, NAME)
    }
}
