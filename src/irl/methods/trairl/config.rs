//! The `[trairl]` section of a `train` config: TraIRL's sizes, weights and optimisers (paper
//! table "TraIRL", l. 752–781 of `contrairl.tex`) and the freedoms the paper leaves, each a
//! switch with the recommended reading of `docs/methods.md` as its default.

use serde::{Deserialize, Serialize};

use crate::irl::protocol::instance_noise::noise_reading;

/// TraIRL hyperparameters; every key may be left out. The defaults are the paper's table but
/// for the budget (steps per epoch and learning rates), the setting the in-distribution gate
/// selected (`docs/experiments/baseline-tuning.md`): 50 steps of each part at 1e-3 reach 0.67
/// of the oracle in distribution where the table's 10 at 3e-4 stay far below
/// (`experiments/baseline-tuning/trairl-untuned.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrairlConfig {
    /// Encoder hidden sizes (table: [32, 32, 32], tanh); the first is the width of the
    /// context-modulated input layer, then a linear output of `2 · latent` (μ, log σ²).
    pub encoder_hidden: Vec<usize>,
    /// Hidden sizes of the descriptor MLP generating the input layer's W(c), b(c) (ReLU; the
    /// same mechanism and size as ConTraIRL's encoders).
    pub hyper_hidden: Vec<usize>,
    /// Hidden sizes of every context's decoder head z → ŝ (table: [32, 32, 32], tanh), then a
    /// linear output of the state size; one head per context, batched over the M contexts.
    pub decoder_hidden: Vec<usize>,
    /// Hidden sizes of the WGAN critic D(z) (table: [32, 32], tanh), then a linear output of
    /// 1 with no clamp (its gradient penalty's double backprop takes any depth).
    pub critic_hidden: Vec<usize>,
    /// Hidden sizes of the reward r_θ(z) (table: [32, 32, 32], tanh), then linear 1 clamped
    /// at ±`reward_clamp`.
    pub reward_hidden: Vec<usize>,
    /// Latent dimension of the abstraction z (table: 8).
    pub latent: usize,
    /// λ_D, read as the weight of the KL term in the VAE loss (table: 0.1; `docs/methods.md`,
    /// freedom 3).
    pub lambda_kl: f32,
    /// λ_VAE, weight of the VAE loss (reconstruction + λ_D · KL) in the encoder update (1.0).
    pub lambda_vae: f32,
    /// λ_WGAN, weight of the encoder's W1 gap term E_L D(z̄) − E_E D(z̄) (1.0).
    pub lambda_wgan: f32,
    /// λ_F, weight of the f-IRL covariance reward loss (1.0).
    pub lambda_f: f32,
    /// Weight of the WGAN-GP gradient penalty E(‖∇_ẑ D(ẑ)‖ − 1)² (f-IRL: 10).
    pub lambda_gp: f32,
    /// Critic steps per epoch (table: 10; default 50).
    pub critic_updates: usize,
    /// VAE (encoder + decoders) steps per epoch (table: 10; default 50).
    pub vae_updates: usize,
    /// Reward steps per epoch (table: 10; default 50).
    pub reward_updates: usize,
    /// Expert states per critic / VAE step (table: 2048), stratified: ⌈batch / M⌉ from every
    /// context, as many learner states beside them.
    pub batch: usize,
    /// Learner trajectories per context in the reward's covariance and the learner rows of
    /// the critic and VAE: the most recent episode segments of each context's replay (f-IRL
    /// keeps the latest 32).
    pub trajectories: usize,
    /// AdamW learning rate of the reward (table: 3e-4; default 1e-3).
    pub reward_lr: f32,
    /// AdamW learning rate of the encoder and decoders (table: 3e-4; default 1e-3).
    pub vae_lr: f32,
    /// Adam learning rate of the critic (the table's other nets: 3e-4; default 1e-3).
    pub critic_lr: f32,
    /// Decoupled weight decay of the reward and the VAE (table: 1e-3); torch's L2 in the
    /// references (a small difference).
    pub weight_decay: f32,
    /// Decoupled weight decay of the critic (0, freedom 14).
    pub critic_weight_decay: f32,
    /// Adam β₁ of the critic (f-IRL `SMMIRLCritic`: 0, with β₂ 0.9).
    pub critic_beta1: f32,
    pub critic_beta2: f32,
    /// Global gradient-norm clip of the reward step (f-IRL: 1.0; 0 = none).
    pub reward_grad_clip: f32,
    /// The reward's clamp ±value (f-IRL `clamp_magnitude`: 10).
    pub reward_clamp: f32,
    /// The reward loss also trains the encoder (the paper's "line 243", freedom 4); default
    /// frozen.
    pub encoder_reward_grad: bool,
    /// What the encoder's input layer is told about the context (see [`Conditioning`]).
    pub conditioning: Conditioning,
    /// Instance noise: the std of `N(0, σ²)` added to every normalised state of a critic
    /// batch (the adversarial part; the VAE and the reward see clean states), as C-AIRL's
    /// and SFM's `state_noise`; 0 = none.
    pub state_noise: f32,
}

impl Default for TrairlConfig {
    fn default() -> Self {
        TrairlConfig {
            encoder_hidden: vec![32, 32, 32],
            hyper_hidden: vec![32],
            decoder_hidden: vec![32, 32, 32],
            critic_hidden: vec![32, 32],
            reward_hidden: vec![32, 32, 32],
            latent: 8,
            lambda_kl: 0.1,
            lambda_vae: 1.0,
            lambda_wgan: 1.0,
            lambda_f: 1.0,
            lambda_gp: 10.0,
            critic_updates: 50,
            vae_updates: 50,
            reward_updates: 50,
            batch: 2048,
            trajectories: 32,
            reward_lr: 1e-3,
            vae_lr: 1e-3,
            critic_lr: 1e-3,
            weight_decay: 1e-3,
            critic_weight_decay: 0.0,
            critic_beta1: 0.0,
            critic_beta2: 0.9,
            reward_grad_clip: 1.0,
            reward_clamp: 10.0,
            encoder_reward_grad: false,
            conditioning: Conditioning::default(),
            state_noise: 0.0,
        }
    }
}

/// How the encoder's context-modulated input layer sees context k = (d, g) (`docs/methods.md`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Conditioning {
    /// One-hot of the joint context id: "conditions on context monolithically".
    #[default]
    Joint,
    /// `onehot(d) ⊕ onehot(g)`: factor labels (favours the baseline).
    Factors,
    /// Every context the same descriptor: an unconditioned encoder, the context only picks
    /// the decoder head (pure TraIRL; it cannot represent goal-dependent rewards).
    None,
}

impl TrairlConfig {
    /// The reading and reward-learning budget in a few words, for a report row (e.g.
    /// `joint, SAC; 50 critic + 50 VAE + 50 reward steps/epoch, lr 0.001`).
    pub fn reading(&self) -> String {
        let conditioning = match self.conditioning {
            Conditioning::Joint => "joint",
            Conditioning::Factors => "factors",
            Conditioning::None => "unconditioned",
        };
        let lr = if self.critic_lr == self.vae_lr && self.vae_lr == self.reward_lr {
            format!("lr {}", self.reward_lr)
        } else {
            format!(
                "lr {} / {} / {}",
                self.critic_lr, self.vae_lr, self.reward_lr
            )
        };
        format!(
            "{conditioning}, SAC; {} critic + {} VAE + {} reward steps/epoch, {lr}{}",
            self.critic_updates,
            self.vae_updates,
            self.reward_updates,
            noise_reading(self.state_noise)
        )
    }

    /// Every value checked before anything is written; each message names the key.
    pub fn validate(&self) -> anyhow::Result<()> {
        for (key, sizes) in [
            ("trairl.encoder_hidden", &self.encoder_hidden),
            ("trairl.decoder_hidden", &self.decoder_hidden),
            ("trairl.reward_hidden", &self.reward_hidden),
        ] {
            anyhow::ensure!(
                !sizes.is_empty() && !sizes.contains(&0),
                "{key} must be a non-empty list of positive sizes"
            );
        }
        anyhow::ensure!(
            !self.critic_hidden.is_empty() && !self.critic_hidden.contains(&0),
            "trairl.critic_hidden must be a non-empty list of positive sizes, not {:?}",
            self.critic_hidden
        );
        anyhow::ensure!(
            !self.hyper_hidden.contains(&0),
            "trairl.hyper_hidden sizes must be positive"
        );
        anyhow::ensure!(
            (1..=64).contains(&self.latent),
            "trairl.latent = {} must be in 1..=64",
            self.latent
        );
        for (key, n) in [
            ("trairl.critic_updates", self.critic_updates),
            ("trairl.vae_updates", self.vae_updates),
            ("trairl.reward_updates", self.reward_updates),
            ("trairl.batch", self.batch),
            ("trairl.trajectories", self.trajectories),
        ] {
            anyhow::ensure!(n > 0, "{key} must be positive");
        }
        for (key, v, lo, hi) in [
            ("trairl.lambda_kl", self.lambda_kl, 0.0, 1e3),
            ("trairl.lambda_vae", self.lambda_vae, 0.0, 1e3),
            ("trairl.lambda_wgan", self.lambda_wgan, 0.0, 1e3),
            ("trairl.lambda_f", self.lambda_f, 0.0, 1e3),
            ("trairl.lambda_gp", self.lambda_gp, 0.0, 1e3),
            ("trairl.weight_decay", self.weight_decay, 0.0, 1.0),
            (
                "trairl.critic_weight_decay",
                self.critic_weight_decay,
                0.0,
                1.0,
            ),
            ("trairl.critic_beta1", self.critic_beta1, 0.0, 0.999),
            ("trairl.critic_beta2", self.critic_beta2, 0.0, 0.9999),
            ("trairl.reward_grad_clip", self.reward_grad_clip, 0.0, 1e6),
            ("trairl.state_noise", self.state_noise, 0.0, 1e3),
        ] {
            anyhow::ensure!(
                v.is_finite() && (lo..=hi).contains(&v),
                "{key} = {v} must be a finite number in [{lo}, {hi}]"
            );
        }
        for (key, v) in [
            ("trairl.reward_lr", self.reward_lr),
            ("trairl.vae_lr", self.vae_lr),
            ("trairl.critic_lr", self.critic_lr),
        ] {
            anyhow::ensure!(
                v.is_finite() && v > 0.0 && v <= 1.0,
                "{key} = {v} must be a finite number in (0, 1]"
            );
        }
        anyhow::ensure!(
            self.reward_clamp.is_finite() && self.reward_clamp > 0.0,
            "trairl.reward_clamp = {} must be a finite positive number",
            self.reward_clamp
        );
        Ok(())
    }
}
