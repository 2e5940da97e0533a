//! The `train` configuration, read from TOML: the shared sections (`[run]`: epochs,
//! evaluation, the data protocol; `[policy]`: the SAC learner) composed with each method's
//! own (`[encoder]` for ConTraIRL, `[c_airl]`, `[trairl]`, `[sfm]`, each defined beside its
//! method). The presets live in
//! `assets/presets/` (`quick` for a 2-core CPU, `paper` for the paper's protocol); a user
//! file overrides whole sections or single keys of the preset it names.

use serde::{Deserialize, Serialize};

use crate::algo::sac::SacConfig;
use crate::validate::{in_range, Closed, Open};

pub use crate::irl::methods::c_airl::CAirlConfig;
pub use crate::irl::methods::contrairl::{
    EncoderConfig, RewardCombination, RewardSimilarity, Sampling, SpaceConfig,
};
pub use crate::irl::methods::sfm::SfmConfig;
pub use crate::irl::methods::trairl::TrairlConfig;

pub use crate::irl::protocol::expert_pool::{DemoOutliers, TargetStates, TargetSubset};
pub use crate::irl::protocol::label_noise::LabelNoiseInto;

use crate::data::demos::DemoSet;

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
    /// Scores are means over this many last epochs (`score_epochs · eval_episodes` episodes).
    #[serde(default = "five")]
    pub score_epochs: usize,
    /// Fraction of one expert trajectory given in each target context (0.2; 0.1 and 0.05 too).
    pub target_fraction: f64,
    /// Which states of trajectory 0 a target context gets (`prefix` | `strided` | `random`).
    #[serde(default)]
    pub target_subset: TargetSubset,
    /// A control, not the paper's protocol: `true` gives the target contexts their full demo
    /// trajectories like the sources (reward learning in distribution everywhere); the
    /// summary still reports them as targets.
    #[serde(default)]
    pub all_contexts_full_demos: bool,
    /// Expert trajectories used per source context (all of the demo file when larger).
    pub source_trajectories: usize,
    /// What becomes of demo episodes whose return is more than 25% from their set's median
    /// (see [`DemoOutliers`]).
    #[serde(default)]
    pub demo_outliers: DemoOutliers,
    /// Factor-label noise, in [0, 1): a fraction p of the expert states' dynamics labels and,
    /// drawn independently, of their goal labels are replaced by another value of the factor
    /// (state level; the context follows the labels; seeded from `seed`; every method reads
    /// the same noisy pool). 0 = clean labels, no RNG draws (`irl::protocol::label_noise`).
    #[serde(default)]
    pub label_noise: f64,
    /// Which contexts a corrupted label may move a state into (see [`LabelNoiseInto`]).
    #[serde(default)]
    pub label_noise_into: LabelNoiseInto,
    pub seed: u64,
    /// What SAC optimises (see [`RewardKind`]).
    #[serde(default)]
    pub reward: RewardKind,
    /// A constant added to the learned reward of every transition SAC trains on (not to the
    /// ground truth, not to what the probe and `reward-check` read). Only termination makes
    /// it matter: with it SAC's returns are those of the paper's reward with a terminated
    /// episode continued in an absorbing state worth `−reward_shift` per step, so `1`
    /// prices a fall at the floor of Eq. 3's cosine reward, −1, for ever, and a learner can
    /// no longer earn more by ending its episode early (a negative reward per step pays
    /// that on Walker2d and Ant). 0 (the paper's reward, and the default) leaves every bit
    /// as before. Not for SFM, which trains on no reward.
    #[serde(default)]
    pub reward_shift: f32,
    /// SAC reuses a drawn transition's learned reward until the next reward-learning phase
    /// instead of recomputing it in every batch it is drawn into (for a method whose reward
    /// is a function of the row and its parameters alone; C-AIRL's running normaliser is
    /// not): the same rewards, each computed once per transition and epoch.
    #[serde(default = "yes")]
    pub relabel_cache: bool,
    /// Worker threads for the envs and the CPU backend (0 = all cores).
    pub threads: usize,
}

impl RunConfig {
    /// What the target contexts are given, from `target_fraction`, `target_subset` and
    /// `all_contexts_full_demos`.
    pub fn target_states(&self) -> TargetStates {
        if self.all_contexts_full_demos {
            TargetStates::Full
        } else {
            TargetStates::Partial(self.target_fraction, self.target_subset)
        }
    }
}

/// Applies `run.demo_outliers` to freshly loaded demos (see
/// [`crate::irl::protocol::expert_pool::screen_demo_outliers`]).
pub fn apply_demo_outliers(demos: &mut [DemoSet], run: &RunConfig) -> anyhow::Result<()> {
    crate::irl::protocol::expert_pool::screen_demo_outliers(
        demos,
        run.demo_outliers,
        run.target_states(),
    )
}

fn yes() -> bool {
    true
}

fn five() -> usize {
    5
}

/// What SAC optimises in a `train` run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardKind {
    /// The method's learned reward (ConTraIRL: R of Eq. 3). Written `"contrairl"`, the name
    /// every run's config.toml has used; `"learned"` reads the same.
    #[default]
    #[serde(rename = "contrairl", alias = "learned")]
    Learned,
    /// The env reward: an oracle reference on the same protocol (the encoders still train
    /// and are evaluated).
    GroundTruth,
}

/// Everything `contrairl-gpu train` runs with; written to `<run>/config.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub run: RunConfig,
    /// ConTraIRL's encoders (read by `--method contrairl` only).
    pub encoder: EncoderConfig,
    pub policy: PolicyConfig,
    /// C-AIRL's section (`--method c-airl`; its defaults where absent). Not written for
    /// other methods' runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c_airl: Option<CAirlConfig>,
    /// TraIRL's section (`--method trairl`; its defaults where absent). Not written for
    /// other methods' runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trairl: Option<TrairlConfig>,
    /// SFM's section (`--method sfm`; its defaults where absent). Not written for other
    /// methods' runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sfm: Option<SfmConfig>,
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
        let c: TrainConfig = toml::from_str(text).map_err(|e| one_line(source, text, &e))?;
        c.validate().map_err(|e| anyhow::anyhow!("{source}: {e}"))?;
        Ok(c)
    }

    /// A user file on top of a preset: the file's keys replace the preset's, table by table
    /// (so a file may set just `[run] epochs = 3`). The file may name its base preset with
    /// `[run] preset = "..."`; otherwise `default_preset` is used.
    pub fn from_file_over(text: &str, source: &str, default_preset: &str) -> anyhow::Result<Self> {
        let user: toml::Table = toml::from_str(text).map_err(|e| one_line(source, text, &e))?;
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
        // from the merged table, not its text: line numbers of a merged text would point
        // nowhere in the user's file
        let c: TrainConfig = toml::Value::Table(base)
            .try_into()
            .map_err(|e: toml::de::Error| anyhow::anyhow!("{source}: {}", e.message().trim()))?;
        c.validate().map_err(|e| anyhow::anyhow!("{source}: {e}"))?;
        Ok(c)
    }

    /// Checks every value before anything is written: integers a typo could break, and every
    /// float finite and in its range; each message names the key.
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
        anyhow::ensure!(r.eval_episodes > 0, "run.eval_episodes must be positive");
        anyhow::ensure!(r.score_epochs > 0, "run.score_epochs must be positive");
        in_range("run.label_noise", r.label_noise, Closed(0.0), Open(1.0))?;
        anyhow::ensure!(
            r.reward_shift.is_finite(),
            "run.reward_shift = {} must be a finite number (1 gives a terminated episode the \
             reward's floor, −1, for ever; 0 is the paper's reward)",
            r.reward_shift
        );
        anyhow::ensure!(
            r.reward_shift == 0.0 || r.reward == RewardKind::Learned,
            "run.reward_shift = {} shifts the learned reward, and run.reward = ground-truth \
             trains on the env's: set one of them",
            r.reward_shift
        );
        self.encoder.validate()?;
        let p = &self.policy;
        anyhow::ensure!(
            p.updates_per_epoch > 0,
            "policy.updates_per_epoch must be positive"
        );
        anyhow::ensure!(p.batch_size > 0, "policy.batch_size must be positive");
        anyhow::ensure!(
            !p.hidden.is_empty() && !p.hidden.contains(&0),
            "policy.hidden must be a non-empty list of positive sizes"
        );
        in_range("policy.lr", p.lr as f64, Open(0.0), Closed(1.0))?;
        in_range(
            "policy.weight_decay",
            p.weight_decay as f64,
            Closed(0.0),
            Closed(1.0),
        )?;
        in_range("policy.gamma", p.gamma as f64, Open(0.0), Open(1.0))?;
        in_range("policy.tau", p.tau as f64, Open(0.0), Closed(1.0))?;
        in_range("policy.ou_sigma", p.ou_sigma, Closed(0.0), Closed(10.0))?;
        anyhow::ensure!(
            p.buffer_size >= p.learning_starts,
            "policy.buffer_size must hold the learning_starts warm-up"
        );
        if let Some(c) = &self.c_airl {
            c.validate()?;
        }
        if let Some(c) = &self.trairl {
            c.validate()?;
        }
        if let Some(c) = &self.sfm {
            c.validate()?;
        }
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

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a TrainConfig always serialises")
    }
}

/// A TOML error of `text` as one line: `source: line L, column C: message`.
fn one_line(source: &str, text: &str, e: &toml::de::Error) -> anyhow::Error {
    let at = e.span().map(|span| {
        let before = &text[..span.start.min(text.len())];
        let line = before.matches('\n').count() + 1;
        let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
        format!("line {line}, column {column}: ")
    });
    anyhow::anyhow!(
        "{source}: {}{}",
        at.unwrap_or_default(),
        e.message().trim().replace('\n', " ")
    )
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

    /// Every shipped experiment file (`experiments/*/*.toml`, the commands of docs/experiments/) is a valid
    /// config over the quick preset, and those that pin the joint space off say so (the
    /// sweep grids of `experiments/sweeps/` are checked by `sweep::grid`'s tests).
    #[test]
    fn every_experiment_file_is_a_valid_config() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
        let mut files = 0;
        for dir in std::fs::read_dir(&root).unwrap() {
            let dir = dir.unwrap().path();
            if dir.ends_with("sweeps") {
                continue;
            }
            for f in std::fs::read_dir(&dir).unwrap() {
                let path = f.unwrap().path();
                if path.extension().is_none_or(|e| e != "toml") {
                    continue;
                }
                let text = std::fs::read_to_string(&path).unwrap();
                let name = path.display().to_string();
                let c = TrainConfig::from_file_over(&text, &name, "quick")
                    .unwrap_or_else(|e| panic!("{e}"));
                assert!(
                    c.encoder.joint_weight == 0.0 || c.encoder.factorized,
                    "{name}"
                );
                files += 1;
            }
        }
        assert!(files >= 20, "{files} experiment files");
    }

    #[test]
    fn non_finite_and_out_of_range_floats_and_unknown_names_are_refused() {
        for (text, key) in [
            ("[encoder]\nlr = nan\n", "encoder.lr"),
            ("[encoder]\nlr = inf\n", "encoder.lr"),
            ("[encoder]\nweight_decay = -1.0\n", "encoder.weight_decay"),
            (
                "[encoder.goal]\nbandwidth = 0.0\n",
                "encoder.goal.bandwidth",
            ),
            (
                "[encoder.dynamics]\ndiff_margin = nan\n",
                "encoder.dynamics.diff_margin",
            ),
            (
                "[encoder.dynamics]\nmargin_range = [0.5, inf]\n",
                "margin_range[1]",
            ),
            ("[policy]\ngamma = 1.0\n", "policy.gamma"),
            ("[policy]\ntau = nan\n", "policy.tau"),
            ("[policy]\nou_sigma = -0.1\n", "policy.ou_sigma"),
            ("[run]\ntarget_fraction = nan\n", "run.target_fraction"),
            ("[encoder]\njoint_weight = 1.5\n", "encoder.joint_weight"),
            (
                "[encoder]\njoint_weight = 1.0\nfactorized = false\n",
                "encoder.factorized",
            ),
        ] {
            let err = TrainConfig::from_file_over(text, "my.toml", "quick")
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("my.toml") && err.contains(key),
                "{text}: {err}"
            );
        }
        let err =
            TrainConfig::from_file_over("[run]\nreward = \"grond-truth\"\n", "my.toml", "quick")
                .unwrap_err()
                .to_string();
        assert!(
            err.contains("grond-truth")
                && err.contains("contrairl")
                && err.contains("ground-truth"),
            "{err}"
        );
        let c =
            TrainConfig::from_file_over("[run]\nreward = \"ground-truth\"\n", "my.toml", "quick")
                .unwrap();
        assert_eq!(c.run.reward, RewardKind::GroundTruth);
    }

    #[test]
    fn reward_shift_is_a_finite_number_for_a_learned_reward() {
        assert_eq!(TrainConfig::preset("quick").unwrap().run.reward_shift, 0.0);
        let c =
            TrainConfig::from_file_over("[run]\nreward_shift = 1.0\n", "my.toml", "quick").unwrap();
        assert_eq!(c.run.reward_shift, 1.0);
        for (text, says) in [
            ("[run]\nreward_shift = nan\n", "finite"),
            ("[run]\nreward_shift = inf\n", "finite"),
            (
                "[run]\nreward_shift = 1.0\nreward = \"ground-truth\"\n",
                "ground-truth",
            ),
        ] {
            let err = TrainConfig::from_file_over(text, "my.toml", "quick")
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("run.reward_shift") && err.contains(says),
                "{text}: {err}"
            );
        }
    }

    #[test]
    fn out_of_range_noise_is_refused_by_the_config() {
        use crate::irl::config::TrainConfig;
        for v in ["1.0", "-0.1", "nan", "1.5"] {
            let text = format!("[run]\nlabel_noise = {v}\n");
            let err = TrainConfig::from_file_over(&text, "my.toml", "quick")
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("my.toml")
                    && err.contains("run.label_noise")
                    && err.contains("[0, 1)"),
                "{v}: {err}"
            );
        }
        let c =
            TrainConfig::from_file_over("[run]\nlabel_noise = 0.05\n", "my.toml", "quick").unwrap();
        assert_eq!(c.run.label_noise, 0.05);
        assert_eq!(TrainConfig::preset("quick").unwrap().run.label_noise, 0.0);
    }
}
