//! The `[c_airl]` section of a `train` config: C-AIRL's sizes and optimiser (paper table
//! "C-AIRL", l. 787–799 of `contrairl.tex`) and the freedoms the paper leaves, each a switch
//! with the recommended reading of `docs/methods.md` as its default.

use serde::{Deserialize, Serialize};

pub use crate::irl::protocol::contexts::Descriptor;
use crate::irl::protocol::instance_noise::noise_reading;

/// C-AIRL hyperparameters; every key may be left out. The sizes, batch and weight decay are
/// the paper's table; the budget (`updates_per_epoch`, `lr`), the policy's reward, the
/// instance noise and the gradient penalty are the setting the in-distribution gate selected
/// (`docs/experiments/baseline-tuning.md`): the table's 10 steps at 3e-4 per epoch reach 0.43
/// of the oracle in distribution, 250 at 1e-3 with the shaped reward 0.74, with instance
/// noise 0.3 on the discriminator's states 0.84, and with a gradient penalty of weight 1 on g
/// 0.92 over three seeds (C-AIRL as first run: `experiments/baseline-tuning/c-airl-untuned.toml`;
/// without the penalty: `experiments/baseline-tuning/c-airl-no-penalty.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CAirlConfig {
    /// Hidden sizes of the shared g_θ(s; c) (table: [64, 64, 64], tanh); the first is the
    /// width of the context-modulated input layer, then a linear output of 1.
    pub reward_hidden: Vec<usize>,
    /// Hidden sizes of the descriptor MLP generating the input layer's W(c), b(c) (ReLU; the
    /// same mechanism and size as ConTraIRL's encoders, paper l. 296).
    pub hyper_hidden: Vec<usize>,
    /// Hidden sizes of every context's shaping net h_{φ_k}(s) (table: [64, 64, 64], tanh),
    /// then a linear output of 1; one net per context, batched over the M contexts.
    pub shaping_hidden: Vec<usize>,
    /// Discriminator gradient steps per epoch (table: 10; the default 250 is ConTraIRL's
    /// encoder budget).
    pub updates_per_epoch: usize,
    /// Expert transitions per step (table: 2048), stratified: ⌈batch / M⌉ from every context;
    /// as many learner transitions beside them (imitation's `demo_batch_size` reading).
    pub batch: usize,
    /// AdamW learning rate (table: 3e-4; default 1e-3).
    pub lr: f32,
    /// AdamW decoupled weight decay (table: 1e-3).
    pub weight_decay: f32,
    /// λ of a WGAN-GP gradient penalty on the reward net, `λ · mean (‖∇ₛ g(ŝ; c)‖ − 1)²` at
    /// interpolates `ŝ = α s_E + (1 − α) s_L` of each context's expert and learner rows
    /// (Discriminator-Actor-Critic's regulariser of an off-policy adversarial imitation
    /// discriminator, λ = 10 there; no AIRL reference penalises, and the paper names none);
    /// on g alone, not the shaping nets; 0 = none. Default 1: the in-distribution gate's
    /// best over three seeds that also passes the one-epoch learning check (λ = 10 gates
    /// lower and fails the check; `docs/experiments/baseline-tuning.md`).
    pub lambda_gp: f32,
    /// How a context is described to the input layer (see [`Descriptor`]); the paper's
    /// reading, the default, is `factors` (C-AIRL "conditions on contextual factors" and every
    /// baseline gets "the same factor labels"), `joint` the monolithic variant.
    pub descriptor: Descriptor,
    /// What SAC is trained on (see [`PolicyReward`]).
    pub reward: PolicyReward,
    /// Learner rows come from each context's most recent `learner_window` transitions
    /// (AIRL-ME's queue of recent rollouts); 0 draws from the whole replay, the random
    /// warm-up included.
    pub learner_window: usize,
    /// Instance noise: the std of `N(0, σ²)` added to every normalised s and s′ of a
    /// discriminator batch (a GAN regulariser; ConTraIRL's `encoder.state_noise`, not in the
    /// paper; default 0.3, the gate's selection); 0 = none.
    pub state_noise: f32,
}

impl Default for CAirlConfig {
    fn default() -> Self {
        CAirlConfig {
            reward_hidden: vec![64, 64, 64],
            hyper_hidden: vec![32],
            shaping_hidden: vec![64, 64, 64],
            updates_per_epoch: 250,
            batch: 2048,
            lr: 1e-3,
            weight_decay: 1e-3,
            lambda_gp: 1.0,
            descriptor: Descriptor::Factors,
            reward: PolicyReward::Shaped,
            learner_window: 0,
            state_noise: 0.3,
        }
    }
}

/// The reward SAC optimises (`docs/methods.md`). All are relabelled per batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyReward {
    /// `RunningNorm(g(s; c))`, the unshaped reward on the current state s (AIRL-ME's
    /// `custom_rewards.py`); the statistics follow every SAC batch and are frozen for
    /// evaluation.
    NormalizedG,
    /// `g(s; c)` without normalisation (the "disentangled" reward as such).
    G,
    /// The shaped logit `f = g(s; c) + γ(1 − term) h_c(s′) − h_c(s)` (imitation's
    /// `reward_train`), the default: the gate's best setting. Fu et al.'s `f − log π` is not
    /// offered: with SAC it double-counts the entropy bonus (`docs/methods.md`).
    Shaped,
}

impl CAirlConfig {
    /// The reading and reward-learning budget in a few words, for a report row (e.g.
    /// `factors, SAC on shaped f; 250 disc. steps/epoch × 2048+2048 rows, lr 0.001`).
    pub fn reading(&self) -> String {
        let reward = match self.reward {
            PolicyReward::NormalizedG => "RunningNorm(g)",
            PolicyReward::G => "g",
            PolicyReward::Shaped => "shaped f",
        };
        let mut s = format!(
            "{}, SAC on {reward}; {} disc. steps/epoch × {}+{} rows, lr {}",
            self.descriptor.key(),
            self.updates_per_epoch,
            self.batch,
            self.batch,
            self.lr
        );
        if self.learner_window > 0 {
            s += &format!(", learner window {}", self.learner_window);
        }
        if self.lambda_gp > 0.0 {
            s += &format!(", gradient penalty λ {}", self.lambda_gp);
        }
        s + &noise_reading(self.state_noise)
    }

    /// Every value checked before anything is written; each message names the key.
    pub fn validate(&self) -> anyhow::Result<()> {
        for (key, sizes) in [
            ("c_airl.reward_hidden", &self.reward_hidden),
            ("c_airl.shaping_hidden", &self.shaping_hidden),
        ] {
            anyhow::ensure!(
                !sizes.is_empty() && !sizes.contains(&0),
                "{key} must be a non-empty list of positive sizes"
            );
        }
        anyhow::ensure!(
            !self.hyper_hidden.contains(&0),
            "c_airl.hyper_hidden sizes must be positive"
        );
        anyhow::ensure!(
            self.updates_per_epoch > 0,
            "c_airl.updates_per_epoch must be positive"
        );
        anyhow::ensure!(self.batch > 0, "c_airl.batch must be positive");
        anyhow::ensure!(
            self.lr.is_finite() && self.lr > 0.0 && self.lr <= 1.0,
            "c_airl.lr = {} must be a finite number in (0, 1]",
            self.lr
        );
        anyhow::ensure!(
            self.weight_decay.is_finite() && (0.0..=1.0).contains(&self.weight_decay),
            "c_airl.weight_decay = {} must be a finite number in [0, 1]",
            self.weight_decay
        );
        anyhow::ensure!(
            self.lambda_gp.is_finite() && self.lambda_gp >= 0.0,
            "c_airl.lambda_gp = {} must be a finite number ≥ 0",
            self.lambda_gp
        );
        anyhow::ensure!(
            self.state_noise.is_finite() && self.state_noise >= 0.0,
            "c_airl.state_noise = {} must be a finite number ≥ 0",
            self.state_noise
        );
        Ok(())
    }
}
