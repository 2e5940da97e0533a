//! The `train` configuration: every knob of ConTraIRL (paper appendix, Table "Hyperparameters
//! of ConTraIRL") and of the SAC learner, read from TOML. The presets live in
//! `assets/presets/` (`quick` for a 2-core CPU, `paper` for the paper's protocol); a user
//! file overrides whole sections or single keys of the preset it names.

use serde::{Deserialize, Serialize};

use crate::algo::sac::SacConfig;
use crate::engine::shapes::{CrossSpec, PairwiseSpec};

/// One latent space (dynamics or goal): encoder sizes and the margins of its losses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpaceConfig {
    /// Encoder hidden sizes; the first is the width of the context-modulated input layer.
    pub hidden: Vec<usize>,
    /// Latent dimension (at most 8, the pairwise kernel's limit).
    pub latent: usize,
    /// Hidden sizes of the descriptor MLP that generates `W(c), b(c)` (Sec. 4.1).
    pub hyper_hidden: Vec<usize>,
    /// "Expert-learner margin": ε of the expert × learner negative pairs (cross margin loss).
    pub expert_learner_margin: f32,
    /// "Diff margin": ε of expert pairs whose factors differ.
    pub diff_margin: f32,
    /// "Temporal alignment margin range": ε of same-factor pairs outside the phase tolerance,
    /// `hi` just past δ falling linearly to `lo` at |Δψ| = 1.
    pub margin_range: [f32; 2],
    /// "Latent bandwidth": temperature τ of this space's similarity in the calibration logit,
    /// `logit = ½ (cos_d / τ_d + cos_g / τ_g)`, `D = σ(logit)`.
    pub bandwidth: f32,
}

/// The encoders' optimisation (Algorithm 1, phase 1) and the expert buffers (phase 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderConfig {
    pub dynamics: SpaceConfig,
    pub goal: SpaceConfig,
    /// Encoder updates per epoch, K_enc (paper: 50).
    pub updates_per_epoch: usize,
    /// Expert states per update (paper: 4800); as many learner states are drawn beside them.
    pub batch: usize,
    pub lr: f32,
    pub weight_decay: f32,
    /// Phase tolerance δ (paper: ±0.05): positives, buffer windows.
    pub phase_tolerance: f32,
    /// `false`: the "w/o factorization" ablation (paper Sec. 5.2) — one latent space (the
    /// `dynamics` encoder's sizes and margins) conditioned on the joint context (d, g), and
    /// R = sim in that space; a target pairing's abstractions then come from its own partial
    /// trajectory only.
    #[serde(default = "yes")]
    pub factorized: bool,
    /// `false`: the "w/o temporal alignment" ablation — every phase is taken as 0, so
    /// positives are all same-factor pairs and each factor has one centroid for the whole
    /// trajectory.
    #[serde(default = "yes")]
    pub temporal_alignment: bool,
    /// Phase grid of the expert abstraction buffers ("expert buffer update steps", 500):
    /// centroids at ψ_k = k / (bins − 1).
    pub phase_bins: usize,
}

/// The policy-optimisation phase (Algorithm 1, phase 3) on top of [`SacConfig`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// SAC updates (= env steps) per context per epoch, K_policy (paper: 2000).
    pub updates_per_epoch: usize,
    pub hidden: Vec<usize>,
    pub batch_size: usize,
    pub lr: f32,
    pub weight_decay: f32,
    pub gamma: f32,
    pub tau: f32,
    pub learning_starts: usize,
    pub ou_sigma: f64,
    /// Replay capacity per context.
    pub buffer_size: usize,
}

/// The run: epochs, evaluation, data protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Preset name this config was built from (informational).
    pub preset: String,
    pub epochs: usize,
    /// Deterministic evaluation episodes per context after each epoch.
    pub eval_episodes: usize,
    /// Fraction of one expert trajectory given in each target context (0.2; 0.1 and 0.05 too).
    pub target_fraction: f64,
    /// Expert trajectories used per source context (all of the demo file when larger).
    pub source_trajectories: usize,
    pub seed: u64,
    /// What SAC optimises: `contrairl` (the learned reward, Eq. 6) or `ground-truth` (the env
    /// reward: an oracle reference on the same protocol; the encoders still train and are
    /// evaluated).
    #[serde(default = "default_reward")]
    pub reward: String,
    /// Worker threads for the envs and the CPU backend (0 = all cores).
    pub threads: usize,
}

fn yes() -> bool {
    true
}

fn default_reward() -> String {
    "contrairl".into()
}

/// Everything `contrairl-gpu train` runs with; written to `<run>/config.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub run: RunConfig,
    pub encoder: EncoderConfig,
    pub policy: PolicyConfig,
}

/// The presets shipped in `assets/presets/`.
pub const PRESETS: [(&str, &str); 2] = [
    ("quick", include_str!("../../assets/presets/quick.toml")),
    ("paper", include_str!("../../assets/presets/paper.toml")),
];

impl TrainConfig {
    /// A shipped preset by name.
    pub fn preset(name: &str) -> anyhow::Result<Self> {
        let (_, text) = PRESETS.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            anyhow::anyhow!(
                "unknown preset `{name}`; the presets are: {}",
                PRESETS.map(|(n, _)| n).join(", ")
            )
        })?;
        Self::parse(text, &format!("preset `{name}`"))
    }

    /// Parses a full config (every key present), then validates it.
    pub fn parse(text: &str, source: &str) -> anyhow::Result<Self> {
        let c: TrainConfig = toml::from_str(text).map_err(|e| anyhow::anyhow!("{source}: {e}"))?;
        c.validate().map_err(|e| anyhow::anyhow!("{source}: {e}"))?;
        Ok(c)
    }

    /// A user file on top of a preset: the file's keys replace the preset's, table by table
    /// (so a file may set just `[run] epochs = 3`). The file may name its base preset with
    /// `[run] preset = "..."`; otherwise `default_preset` is used.
    pub fn from_file_over(text: &str, source: &str, default_preset: &str) -> anyhow::Result<Self> {
        let user: toml::Table =
            toml::from_str(text).map_err(|e| anyhow::anyhow!("{source}: {e}"))?;
        let preset = user
            .get("run")
            .and_then(|r| r.get("preset"))
            .and_then(|p| p.as_str())
            .unwrap_or(default_preset)
            .to_string();
        let (_, base_text) = PRESETS
            .iter()
            .find(|(n, _)| *n == preset)
            .ok_or_else(|| anyhow::anyhow!("{source}: unknown preset `{preset}`"))?;
        let mut base: toml::Table = toml::from_str(base_text)?;
        merge(&mut base, user);
        let merged = toml::to_string(&base)?;
        Self::parse(&merged, source)
    }

    /// Checks ranges a typo could break, with messages that name the key.
    pub fn validate(&self) -> anyhow::Result<()> {
        let r = &self.run;
        anyhow::ensure!(r.epochs > 0, "run.epochs must be positive");
        anyhow::ensure!(
            r.target_fraction > 0.0 && r.target_fraction <= 1.0,
            "run.target_fraction = {} must be in (0, 1] (the paper uses 0.2, 0.1, 0.05)",
            r.target_fraction
        );
        anyhow::ensure!(
            r.source_trajectories > 0,
            "run.source_trajectories must be positive"
        );
        let e = &self.encoder;
        anyhow::ensure!(e.batch >= 2, "encoder.batch must be at least 2");
        anyhow::ensure!(
            e.updates_per_epoch > 0,
            "encoder.updates_per_epoch must be positive"
        );
        anyhow::ensure!(
            e.phase_tolerance > 0.0 && e.phase_tolerance < 0.5,
            "encoder.phase_tolerance = {} must be in (0, 0.5)",
            e.phase_tolerance
        );
        anyhow::ensure!(e.phase_bins >= 2, "encoder.phase_bins must be at least 2");
        for (name, s) in [("dynamics", &e.dynamics), ("goal", &e.goal)] {
            anyhow::ensure!(
                (1..=crate::engine::shapes::MAX_PAIR_DIM).contains(&s.latent),
                "encoder.{name}.latent = {} must be in 1..=8",
                s.latent
            );
            anyhow::ensure!(
                !s.hidden.is_empty(),
                "encoder.{name}.hidden must not be empty"
            );
            anyhow::ensure!(
                s.bandwidth > 0.0,
                "encoder.{name}.bandwidth must be positive"
            );
            anyhow::ensure!(
                s.margin_range[0] <= s.margin_range[1],
                "encoder.{name}.margin_range must be [lo, hi] with lo <= hi"
            );
        }
        let p = &self.policy;
        anyhow::ensure!(
            p.updates_per_epoch > 0,
            "policy.updates_per_epoch must be positive"
        );
        anyhow::ensure!(p.batch_size > 0, "policy.batch_size must be positive");
        anyhow::ensure!(
            p.buffer_size >= p.learning_starts,
            "policy.buffer_size must hold the learning_starts warm-up"
        );
        Ok(())
    }

    /// The SAC hyperparameters (SB3 defaults for the keys not in [`PolicyConfig`]).
    pub fn sac(&self) -> SacConfig {
        let p = &self.policy;
        SacConfig {
            hidden: p.hidden.clone(),
            lr: p.lr,
            weight_decay: p.weight_decay,
            batch_size: p.batch_size,
            gamma: p.gamma,
            tau: p.tau,
            learning_starts: p.learning_starts,
            ou_sigma: p.ou_sigma,
            buffer_size: p.buffer_size,
            ..SacConfig::default()
        }
    }

    /// The pairwise expert-structure loss of one space over `n` states.
    pub fn pairwise(&self, space: &SpaceConfig, n: usize) -> PairwiseSpec {
        PairwiseSpec {
            n,
            dim: space.latent,
            delta: self.encoder.phase_tolerance,
            diff_margin: space.diff_margin,
            margin_lo: space.margin_range[0],
            margin_hi: space.margin_range[1],
        }
    }

    /// The expert × learner margin loss of one space.
    pub fn cross(&self, space: &SpaceConfig, n: usize) -> CrossSpec {
        CrossSpec {
            na: n,
            nb: n,
            dim: space.latent,
            margin: space.expert_learner_margin,
        }
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a TrainConfig always serialises")
    }
}

/// `base ← user`, recursively for tables, replacing everything else.
fn merge(base: &mut toml::Table, user: toml::Table) {
    for (k, v) in user {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(u)) => merge(b, u),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_parse_and_paper_matches_the_table() {
        let q = TrainConfig::preset("quick").unwrap();
        assert_eq!(q.run.preset, "quick");
        let p = TrainConfig::preset("paper").unwrap();
        assert_eq!(p.encoder.batch, 4800);
        assert_eq!(p.encoder.updates_per_epoch, 50);
        assert_eq!(p.policy.updates_per_epoch, 2000);
        assert_eq!(p.encoder.dynamics.hidden, vec![32, 32, 32, 32]);
        assert_eq!(p.encoder.goal.hidden, vec![8, 8, 8]);
        assert_eq!((p.encoder.dynamics.latent, p.encoder.goal.latent), (4, 2));
        assert_eq!(p.policy.hidden, vec![256, 256]);
        assert_eq!(p.policy.batch_size, 1024);
        assert_eq!(p.run.target_fraction, 0.2);
    }

    #[test]
    fn a_user_file_overrides_single_keys_and_typos_are_named() {
        let c = TrainConfig::from_file_over("[run]\nepochs = 3\n", "my.toml", "quick").unwrap();
        assert_eq!(c.run.epochs, 3);
        assert_eq!(c.encoder, TrainConfig::preset("quick").unwrap().encoder);
        let err = TrainConfig::from_file_over("[run]\nepoch = 3\n", "my.toml", "quick")
            .unwrap_err()
            .to_string();
        assert!(err.contains("my.toml") && err.contains("epoch"), "{err}");
        let err = TrainConfig::from_file_over("[run]\ntarget_fraction = 1.5\n", "my.toml", "quick")
            .unwrap_err()
            .to_string();
        assert!(err.contains("target_fraction"), "{err}");
    }
}
