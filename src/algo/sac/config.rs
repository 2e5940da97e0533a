//! SAC hyperparameters. Defaults are the paper's appendix table where it gives one, and
//! Stable-Baselines3's `SAC` defaults otherwise.

/// Every knob of [`super::Sac`] and [`super::SacTrainer`].
#[derive(Clone, Debug, PartialEq)]
pub struct SacConfig {
    /// Hidden layer sizes of the actor and of each critic (paper: [256, 256]).
    pub hidden: Vec<usize>,
    /// Adam learning rate of actor, critics and entropy coefficient (paper: 1e-3).
    pub lr: f32,
    /// Decoupled (AdamW) weight decay of actor and critics (paper: 5e-4). The entropy
    /// coefficient uses plain Adam, as in SB3.
    pub weight_decay: f32,
    /// Minibatch size per agent (paper: 1024).
    pub batch_size: usize,
    /// Discount γ (paper: 0.99).
    pub gamma: f32,
    /// Polyak coefficient of the target critics, `θ' ← (1 − τ) θ' + τ θ` (paper: 0.01).
    pub tau: f32,
    /// Initial entropy coefficient α; SB3's `ent_coef = "auto"` starts at 1.0.
    pub init_alpha: f32,
    /// Target entropy; `None` is SB3's default `−|A|`.
    pub target_entropy: Option<f32>,
    /// Env steps (per agent) of uniform random actions before learning starts (paper: 1000).
    pub learning_starts: usize,
    /// Env steps between updates (paper: 1).
    pub train_freq: usize,
    /// Gradient steps per update (paper: 1).
    pub gradient_steps: usize,
    /// Replay capacity per agent (SB3: 1e6).
    pub buffer_size: usize,
    /// σ of the Ornstein–Uhlenbeck action noise (paper: 0.2); `0` disables it.
    pub ou_sigma: f64,
    /// θ of the OU noise (SB3's `OrnsteinUhlenbeckActionNoise` default 0.15).
    pub ou_theta: f64,
    /// dt of the OU noise (SB3 default 1e-2).
    pub ou_dt: f64,
    /// Normalise observations with running statistics (SB3 `VecNormalize(norm_reward=False)`).
    pub normalize_obs: bool,
    /// Clip of normalised observations (SB3 `clip_obs` = 10).
    pub clip_obs: f64,
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            hidden: vec![256, 256],
            lr: 1e-3,
            weight_decay: 5e-4,
            batch_size: 1024,
            gamma: 0.99,
            tau: 0.01,
            init_alpha: 1.0,
            target_entropy: None,
            learning_starts: 1000,
            train_freq: 1,
            gradient_steps: 1,
            buffer_size: 1_000_000,
            ou_sigma: 0.2,
            ou_theta: 0.15,
            ou_dt: 1e-2,
            normalize_obs: true,
            clip_obs: 10.0,
        }
    }
}
