//! SFM's hyperparameters (paper table "SFM", l. 795–812 of `contrairl.tex`) and the freedoms
//! the paper leaves, each with the recommended reading of `docs/methods.md`
//! as its default.

use serde::{Deserialize, Serialize};

pub use crate::irl::protocol::contexts::Descriptor;
use crate::irl::protocol::instance_noise::noise_reading;

/// Which policy optimiser follows SFM's objective (`sfm.actor`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SfmActor {
    /// SFM's own learner (`sfm_td3.py`): deterministic TD3-style actors on twin successor
    /// feature critics ψ_k(s, a), batched over the contexts.
    Td3,
    /// The project's SAC, the one every other method trains ("the same SAC implementation
    /// and hyperparameters for all approaches"), on SFM's implied reward
    /// r_k(s) = ŵ_kᵀ φ(s; c_k), ŵ_k = w_k/‖w_k‖, w_k = μ^E_k − μ^π_k: the matching direction
    /// between the expert's and the learner's mean base features (no SF critic).
    #[default]
    Sac,
}

impl SfmActor {
    /// Its name in configs (`td3`, `sac`).
    pub fn key(self) -> &'static str {
        match self {
            SfmActor::Td3 => "td3",
            SfmActor::Sac => "sac",
        }
    }
}

/// SFM hyperparameters; the defaults are the paper's table where it has a value and
/// the reading `docs/methods.md` recommends where it does not, except the policy optimiser,
/// the feature budget and the instance noise (`actor`, `feature_updates`, `feature_lr`,
/// `state_noise`), the setting the in-distribution gate selected (`docs/experiments/baseline-tuning.md`; SFM as first run:
/// `experiments/baseline-tuning/sfm-untuned.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SfmConfig {
    /// Hidden sizes of the base-feature trunk (table: activation tanh; sizes not given,
    /// `docs/methods.md`: [64, 64, 64]); the first is the width of the context-modulated input
    /// layer. The trunk ends in a tanh layer of `features` units, then φ = √d · x/‖x‖.
    pub feature_hidden: Vec<usize>,
    /// Hidden sizes of the descriptor MLP generating the input layer's W(c), b(c) (ReLU).
    pub hyper_hidden: Vec<usize>,
    /// Dimension d of the base features φ(s; c) (not in the table; the reading of `docs/methods.md` is 64, the SFM code's 128).
    pub features: usize,
    /// The policy optimiser (see [`SfmActor`]); `td3` trains the SF critics and actors
    /// below, `sac` trains `[policy]`'s SAC and leaves every TD3 key unused.
    pub actor: SfmActor,
    /// Rows per context of the learner's mean features μ^π_k under `actor = "sac"`, drawn
    /// from its replay after each epoch's feature steps.
    pub learner_rows: usize,
    /// Hidden sizes of every context's twin SF critics ψ_k(s, a) → ℝ^d (ReLU, as SAC: [256, 256]).
    pub sf_hidden: Vec<usize>,
    /// Hidden sizes of every context's deterministic actor π_k(s) → tanh (ReLU, [256, 256]).
    pub actor_hidden: Vec<usize>,
    /// SF discount γ (table: 0.99; TD3 only: under `sac` the feature means are undiscounted
    /// and SAC discounts with `policy.gamma`).
    pub gamma: f32,
    /// AdamW learning rates (table: 5e-4 each; `feature_lr` 1e-3, the gate's selection).
    pub sf_lr: f32,
    pub actor_lr: f32,
    pub feature_lr: f32,
    /// Decoupled weight decay of every net (table: 1e-3).
    pub weight_decay: f32,
    /// TD3 target-policy noise σ and its clip (table: 0.2, 0.5).
    pub target_noise: f32,
    pub noise_clip: f32,
    /// Exploration noise σ of the acting policy (table: 0.1).
    pub action_noise: f32,
    /// Polyak rate of the SF targets (the repo: 1 − 0.995).
    pub tau: f32,
    /// Actor (and target) update every this many SF updates (the repo: 2).
    pub policy_delay: usize,
    /// EMA rate β of the learner's SF estimate ψ̃^π (the repo: 0.98), read debiased.
    pub ema: f64,
    /// Discriminator (feature) steps per epoch (the paper table's budget 10; the gate's
    /// selection 250, ConTraIRL's encoder budget).
    pub feature_updates: usize,
    /// Expert states per discriminator step (table: 2048), stratified ⌈batch / M⌉ per context,
    /// as many learner states beside them.
    pub feature_batch: usize,
    /// Instance noise: the std of `N(0, σ²)` added to every normalised state of a feature
    /// (discriminator) step (a GAN regulariser; ConTraIRL's `encoder.state_noise`, not in the
    /// paper; default 0.3, the gate's selection); 0 = none. The mean features μ^E, μ^π and
    /// ψ^E see clean states.
    pub state_noise: f32,
    /// Rows per context of every SF / actor update (the paper's table: 2048 in all; the
    /// SFM code 1024); absent: `policy.batch_size`, every other method's SAC batch. The
    /// oracle's protocol does not see it.
    pub batch: Option<usize>,
    /// How a context is described to the features' input layer (see [`Descriptor`]); the
    /// paper's reading, the default, is `factors` (SFM "conditions on contextual factors"),
    /// `joint` the monolithic variant.
    pub descriptor: Descriptor,
}

impl Default for SfmConfig {
    fn default() -> Self {
        SfmConfig {
            actor: SfmActor::Sac,
            learner_rows: 2048,
            feature_hidden: vec![64, 64, 64],
            hyper_hidden: vec![32],
            features: 64,
            sf_hidden: vec![256, 256],
            actor_hidden: vec![256, 256],
            gamma: 0.99,
            sf_lr: 5e-4,
            actor_lr: 5e-4,
            feature_lr: 1e-3,
            weight_decay: 1e-3,
            target_noise: 0.2,
            noise_clip: 0.5,
            action_noise: 0.1,
            tau: 0.005,
            policy_delay: 2,
            ema: 0.98,
            feature_updates: 250,
            feature_batch: 2048,
            state_noise: 0.3,
            batch: None,
            descriptor: Descriptor::Factors,
        }
    }
}

impl SfmConfig {
    /// The reading and reward-learning budget in a few words, for a report row (e.g.
    /// `factors, SAC on ŵᵀφ; 250 feature steps/epoch × 2048+2048 rows, lr 0.001`).
    pub fn reading(&self) -> String {
        let actor = match self.actor {
            SfmActor::Sac => "SAC on ŵᵀφ".to_string(),
            SfmActor::Td3 => format!(
                "TD3 on SF critics {:?}{}",
                self.sf_hidden,
                self.batch.map_or(String::new(), |b| format!(", batch {b}"))
            ),
        };
        format!(
            "{}, {actor}; {} feature steps/epoch × {}+{} rows, lr {}{}",
            self.descriptor.key(),
            self.feature_updates,
            self.feature_batch,
            self.feature_batch,
            self.feature_lr,
            noise_reading(self.state_noise)
        )
    }

    /// Checks every key, naming it (`sfm.<key>`) in the error.
    pub fn validate(&self) -> anyhow::Result<()> {
        let sizes = [
            ("feature_hidden", &self.feature_hidden),
            ("sf_hidden", &self.sf_hidden),
            ("actor_hidden", &self.actor_hidden),
        ];
        for (k, v) in sizes {
            anyhow::ensure!(
                !v.is_empty() && v.iter().all(|&h| h > 0),
                "sfm.{k} must be a non-empty list of positive sizes (got {v:?})"
            );
        }
        anyhow::ensure!(
            self.hyper_hidden.iter().all(|&h| h > 0),
            "sfm.hyper_hidden sizes must be positive (got {:?})",
            self.hyper_hidden
        );
        anyhow::ensure!(self.features > 0, "sfm.features must be positive");
        anyhow::ensure!(
            self.gamma > 0.0 && self.gamma < 1.0,
            "sfm.gamma must be in (0, 1) (got {})",
            self.gamma
        );
        for (k, v) in [
            ("sf_lr", self.sf_lr),
            ("actor_lr", self.actor_lr),
            ("feature_lr", self.feature_lr),
        ] {
            anyhow::ensure!(
                v > 0.0 && v.is_finite(),
                "sfm.{k} must be positive (got {v})"
            );
        }
        for (k, v) in [
            ("weight_decay", self.weight_decay),
            ("target_noise", self.target_noise),
            ("noise_clip", self.noise_clip),
            ("action_noise", self.action_noise),
            ("state_noise", self.state_noise),
        ] {
            anyhow::ensure!(v >= 0.0 && v.is_finite(), "sfm.{k} must be ≥ 0 (got {v})");
        }
        anyhow::ensure!(
            self.tau > 0.0 && self.tau <= 1.0,
            "sfm.tau must be in (0, 1] (got {})",
            self.tau
        );
        anyhow::ensure!(self.policy_delay > 0, "sfm.policy_delay must be positive");
        anyhow::ensure!(
            (0.0..1.0).contains(&self.ema),
            "sfm.ema must be in [0, 1) (got {})",
            self.ema
        );
        anyhow::ensure!(self.feature_batch > 0, "sfm.feature_batch must be positive");
        anyhow::ensure!(self.batch != Some(0), "sfm.batch must be positive");
        anyhow::ensure!(self.learner_rows > 0, "sfm.learner_rows must be positive");
        self.ensure_keys_of_its_actor()
    }

    /// Refuses a key the chosen actor never reads set away from its default (a silent no-op
    /// otherwise): the TD3 learner's keys under `sac`, `learner_rows` under `td3`.
    fn ensure_keys_of_its_actor(&self) -> anyhow::Result<()> {
        let d = SfmConfig::default();
        let unused: Vec<&str> = match self.actor {
            SfmActor::Sac => [
                ("batch", self.batch != d.batch),
                ("sf_hidden", self.sf_hidden != d.sf_hidden),
                ("actor_hidden", self.actor_hidden != d.actor_hidden),
                ("gamma", self.gamma != d.gamma),
                ("sf_lr", self.sf_lr != d.sf_lr),
                ("actor_lr", self.actor_lr != d.actor_lr),
                ("target_noise", self.target_noise != d.target_noise),
                ("noise_clip", self.noise_clip != d.noise_clip),
                ("action_noise", self.action_noise != d.action_noise),
                ("tau", self.tau != d.tau),
                ("policy_delay", self.policy_delay != d.policy_delay),
                ("ema", self.ema != d.ema),
            ]
            .into_iter()
            .filter_map(|(k, set)| set.then_some(k))
            .collect(),
            SfmActor::Td3 => (self.learner_rows != d.learner_rows)
                .then_some("learner_rows")
                .into_iter()
                .collect(),
        };
        let Some(k) = unused.first() else {
            return Ok(());
        };
        match self.actor {
            SfmActor::Sac => anyhow::bail!(
                "sfm.{k} is a key of SFM's TD3 learner, unused with sfm.actor = \"sac\" (SAC trains with [policy]'s settings): remove it or set sfm.actor = \"td3\""
            ),
            SfmActor::Td3 => anyhow::bail!(
                "sfm.{k} is a key of sfm.actor = \"sac\", unused by the TD3 learner: remove it or set sfm.actor = \"sac\""
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_errors_name_the_key() {
        SfmConfig::default().validate().unwrap();
        let bad = [
            SfmConfig {
                gamma: 1.0,
                ..SfmConfig::default()
            },
            SfmConfig {
                sf_hidden: vec![],
                ..SfmConfig::default()
            },
            SfmConfig {
                noise_clip: -1.0,
                ..SfmConfig::default()
            },
            SfmConfig {
                policy_delay: 0,
                ..SfmConfig::default()
            },
        ];
        for (c, key) in bad.iter().zip([
            "sfm.gamma",
            "sfm.sf_hidden",
            "sfm.noise_clip",
            "sfm.policy_delay",
        ]) {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
    }

    #[test]
    fn unknown_keys_are_refused() {
        let e = toml::from_str::<SfmConfig>("gama = 0.9")
            .unwrap_err()
            .to_string();
        assert!(e.contains("gama"), "{e}");
    }
}
