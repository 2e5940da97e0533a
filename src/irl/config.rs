//! The `train` configuration: every knob of ConTraIRL (paper appendix, Table "Hyperparameters
//! of ConTraIRL") and of the SAC learner, read from TOML. The presets live in
//! `assets/presets/` (`quick` for a 2-core CPU, `paper` for the paper's protocol); a user
//! file overrides whole sections or single keys of the preset it names.

use serde::{Deserialize, Serialize};

use crate::algo::sac::SacConfig;
use crate::engine::shapes::{CrossSpec, PairwiseSpec};

pub use super::c_airl::CAirlConfig;
pub use super::sfm::SfmConfig;
pub use super::trairl::TrairlConfig;

pub use super::expert_data::TargetSubset;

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
    /// How the expert and learner rows of an encoder batch are drawn (see [`Sampling`]).
    #[serde(default)]
    pub sampling: Sampling,
    /// Learner states for L_L and the expert–learner margin come from the most recent
    /// `learner_window` transitions of each context's replay (env steps; 0 = the whole
    /// replay, which after many epochs is mostly the policy of long ago).
    #[serde(default)]
    pub learner_window: usize,
    /// Instance noise: standard deviation of Gaussian noise added to every normalised state
    /// of an encoder batch (expert and learner rows, both losses) before the update; 0 = none.
    /// Not in the paper: it smooths the expert–learner boundary so that the reward has a slope
    /// away from the expert states (README: Reward learning experiments).
    #[serde(default)]
    pub state_noise: f32,
    /// Phase grid of the expert abstraction buffers ("expert buffer update steps", 500):
    /// centroids at ψ_k = k / (bins − 1).
    pub phase_bins: usize,
    /// How the policy's reward joins the two spaces' similarities (see [`RewardCombination`]);
    /// L_L always calibrates the paper's mean.
    #[serde(default)]
    pub reward_combination: RewardCombination,
    /// The weight w of `min(sim_d, sim_g)` in `reward_combination = "weighted"`:
    /// `R = w·min + (1 − w)·max`, w in [0.5, 1] (0.5 is Eq. 3's mean, 1 is "min"). Read only
    /// by "weighted".
    #[serde(default = "three_quarters")]
    pub reward_min_weight: f32,
    /// What SAC's reward makes of each space's cosine before the join (see
    /// [`RewardSimilarity`]); L_L always calibrates the cosine.
    #[serde(default)]
    pub reward_similarity: RewardSimilarity,
    /// Weight w of a third, joint-context space Φ_dg(s, (d, g)) beside the factorised two
    /// (0 = none, the paper). Φ_dg is trained as the "w/o factorization" ablation's one space
    /// (its own L_E and calibration logit sim_dg / τ_d, on the same batches, the dynamics
    /// encoder's sizes and margins), and SAC's reward becomes
    /// `R = (1 − w·cov)·R_factorised + w·cov·sim_dg`, where cov = 1 in the phase bins that
    /// the context's own demos reach (every bin of a source, a target's subset) and 0 elsewhere.
    /// So a context's reward leans on its own demonstrations where it has them and on the
    /// factors' transfer where it does not. Not in the paper (README: "The joint space").
    #[serde(default)]
    pub joint_weight: f32,
}

/// How each space's similarity enters the reward given to SAC.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardSimilarity {
    /// The cosine of Eq. 6, as in Eq. 3. Flat at its floor: d cos θ / dθ = −sin θ → 0 as
    /// θ → π, so a learner whose states all sit near the antipode of the centroid gets no
    /// gradient (README: "the flat floor").
    #[default]
    Cosine,
    /// `1 − 2θ/π` with θ = arccos(cos): the same order and range [−1, 1], linear in the
    /// angle, so its slope is the same at the floor as at the top. Not in the paper.
    Angle,
    /// The cosine where it is ≥ 0 and `arcsin(cos)` (= π/2 − θ) below: linear in the angle
    /// only on the lower half, joined with value and slope 1 at θ = π/2, range [−π/2, 1].
    /// No flat floor, and the cosine's gentle slope near the expert. Not in the paper.
    AngleFloor,
}

impl RewardSimilarity {
    /// The reward's value of one cosine similarity.
    pub fn apply(self, cos: f32) -> f32 {
        match self {
            RewardSimilarity::Cosine => cos,
            RewardSimilarity::Angle => {
                1.0 - std::f32::consts::FRAC_2_PI * cos.clamp(-1.0, 1.0).acos()
            }
            RewardSimilarity::AngleFloor if cos >= 0.0 => cos,
            RewardSimilarity::AngleFloor => cos.max(-1.0).asin(),
        }
    }
}

fn three_quarters() -> f32 {
    0.75
}

/// How the reward given to SAC joins `sim_d = cos(Φ_d, z̄_d(ψ))` and `sim_g = cos(Φ_g, z̄_g(ψ))`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardCombination {
    /// `R = ½ (sim_d + sim_g)`, the paper's Eq. 3. Half of it pays for the right dynamics
    /// alone: the same-dynamics, opposite-goal gait scores R ≈ ½ (1 − 1) = 0, far above a
    /// random or standing learner's ≈ −0.8 (README: "The wrong-direction trap").
    #[default]
    Mean,
    /// `R = min(sim_d, sim_g)`: a state scores only as well as its worse factor, so the
    /// wrong-direction gait scores as low as random. Not in the paper.
    Min,
    /// `R = w·min(sim_d, sim_g) + (1 − w)·max(sim_d, sim_g)` with w =
    /// `encoder.reward_min_weight`: between the two above. The wrong-direction gait
    /// (sim_d ≈ 1, sim_g ≈ −1) scores 1 − 2w (−0.5 at w = 0.75) and both factors keep a
    /// gradient. Not in the paper.
    Weighted,
}

impl RewardCombination {
    /// The reward of one state from its two similarities; `min_weight` is read only by
    /// [`RewardCombination::Weighted`].
    pub fn join(self, sim_d: f32, sim_g: f32, min_weight: f32) -> f32 {
        match self {
            RewardCombination::Mean => 0.5 * (sim_d + sim_g),
            RewardCombination::Min => sim_d.min(sim_g),
            RewardCombination::Weighted => {
                min_weight * sim_d.min(sim_g) + (1.0 - min_weight) * sim_d.max(sim_g)
            }
        }
    }
}

/// What `train` and `reward-check` do with a demo episode whose return is more than 25% from
/// its set's median ([`crate::data::demos::DemoSet::outliers`]; e.g. an expert that flipped over).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DemoOutliers {
    /// Use it like any other episode (a warning names it).
    #[default]
    Keep,
    /// Leave it out of the expert pool, the expert return and the probe's expert episodes.
    /// A target context whose trajectory 0 (the one its subset comes from) is an outlier
    /// is refused.
    Drop,
}

/// Where `run.label_noise` may move a state (`irl::label_noise`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LabelNoiseInto {
    /// Any other value of the factor that forms a context of the table (the reading of
    /// session 8): a 201-state target receives ≈ 10k·p states of the sources (HalfCheetah).
    #[default]
    Any,
    /// Only values whose new context is a source context: no state is relabelled into a
    /// target (a target's own states may still be relabelled away); states with no such
    /// value keep their labels, and the round(p·S) relabelled are drawn among the others.
    Sources,
}

/// How an encoder batch draws its N expert rows (the learner rows are always context
/// `i mod M` for row `i`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Sampling {
    /// Uniformly from the pooled expert states: a target context with its few states is
    /// ≈ 1% of the expert rows but 1/M of the learner rows, so the calibration's prior odds
    /// differ per context (the reading of sessions 1–2, kept for the record).
    #[default]
    Pooled,
    /// Row `i` from the states of context `i mod M`: expert and learner rows of every
    /// context in equal shares (a target's states reused), so L_L sees balanced classes.
    Balanced,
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
    /// the same noisy pool). 0 = clean labels, no RNG draws (`irl::label_noise`).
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
    /// The learned reward R of Eq. 3.
    #[default]
    Contrairl,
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

    /// Adds `method`'s section with its defaults where the config has none, so that the
    /// run's config.toml records every value of the section the method trains with.
    pub fn add_method_section(&mut self, method: super::method::Method) {
        use super::method::Method;
        match method {
            Method::CAirl => {
                self.c_airl.get_or_insert_with(Default::default);
            }
            Method::Trairl => {
                self.trairl.get_or_insert_with(Default::default);
            }
            Method::Sfm => {
                self.sfm.get_or_insert_with(Default::default);
            }
            Method::Contrairl => {}
        }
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
            r.reward_shift == 0.0 || r.reward == RewardKind::Contrairl,
            "run.reward_shift = {} shifts the learned reward, and run.reward = ground-truth \
             trains on the env's: set one of them",
            r.reward_shift
        );
        let e = &self.encoder;
        anyhow::ensure!(e.batch >= 2, "encoder.batch must be at least 2");
        anyhow::ensure!(
            e.updates_per_epoch > 0,
            "encoder.updates_per_epoch must be positive"
        );
        in_range("encoder.lr", e.lr as f64, Open(0.0), Closed(1.0))?;
        in_range(
            "encoder.weight_decay",
            e.weight_decay as f64,
            Closed(0.0),
            Closed(1.0),
        )?;
        in_range(
            "encoder.phase_tolerance",
            e.phase_tolerance as f64,
            Open(0.0),
            Open(0.5),
        )?;
        in_range(
            "encoder.state_noise",
            e.state_noise as f64,
            Closed(0.0),
            Closed(10.0),
        )?;
        anyhow::ensure!(e.phase_bins >= 2, "encoder.phase_bins must be at least 2");
        in_range(
            "encoder.reward_min_weight",
            e.reward_min_weight as f64,
            Closed(0.5),
            Closed(1.0),
        )?;
        in_range(
            "encoder.joint_weight",
            e.joint_weight as f64,
            Closed(0.0),
            Closed(1.0),
        )?;
        anyhow::ensure!(
            e.joint_weight == 0.0 || e.factorized,
            "encoder.joint_weight = {} needs encoder.factorized = true (without factorisation \
             the one space is already the joint one); set one of them back",
            e.joint_weight
        );
        for (name, s) in [("dynamics", &e.dynamics), ("goal", &e.goal)] {
            anyhow::ensure!(
                (1..=crate::engine::shapes::MAX_PAIR_DIM).contains(&s.latent),
                "encoder.{name}.latent = {} must be in 1..=8",
                s.latent
            );
            anyhow::ensure!(
                !s.hidden.is_empty() && !s.hidden.contains(&0),
                "encoder.{name}.hidden must be a non-empty list of positive sizes"
            );
            anyhow::ensure!(
                !s.hyper_hidden.contains(&0),
                "encoder.{name}.hyper_hidden sizes must be positive"
            );
            let key = |k: &str| format!("encoder.{name}.{k}");
            // margins are cosine similarities
            for (k, v) in [
                ("expert_learner_margin", s.expert_learner_margin),
                ("diff_margin", s.diff_margin),
                ("margin_range[0]", s.margin_range[0]),
                ("margin_range[1]", s.margin_range[1]),
            ] {
                in_range(&key(k), v as f64, Closed(-1.0), Closed(1.0))?;
            }
            in_range(
                &key("bandwidth"),
                s.bandwidth as f64,
                Open(0.0),
                Closed(100.0),
            )?;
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

/// One end of an allowed interval.
#[derive(Clone, Copy)]
enum Bound {
    Open(f64),
    Closed(f64),
}
use Bound::{Closed, Open};

/// `key = v` must be finite and within `(lo, hi)` / `[lo, hi]` as the bounds say.
fn in_range(key: &str, v: f64, lo: Bound, hi: Bound) -> anyhow::Result<()> {
    let above = match lo {
        Open(l) => v > l,
        Closed(l) => v >= l,
    };
    let below = match hi {
        Open(h) => v < h,
        Closed(h) => v <= h,
    };
    if v.is_finite() && above && below {
        return Ok(());
    }
    let (l, lb) = match lo {
        Open(l) => (l, '('),
        Closed(l) => (l, '['),
    };
    let (h, hb) = match hi {
        Open(h) => (h, ')'),
        Closed(h) => (h, ']'),
    };
    anyhow::bail!("{key} = {v} must be a finite number in {lb}{l}, {h}{hb}")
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
    fn reward_similarities_keep_the_order_and_the_floor_of_each_map() {
        use std::f32::consts::{FRAC_2_PI, FRAC_PI_2, PI};
        let (cosine, angle, floor) = (
            RewardSimilarity::Cosine,
            RewardSimilarity::Angle,
            RewardSimilarity::AngleFloor,
        );
        assert_eq!([angle.apply(1.0), angle.apply(-1.0)], [1.0, -1.0]);
        assert!(angle.apply(0.0).abs() < 1e-6);
        assert_eq!([floor.apply(1.0), floor.apply(0.5)], [1.0, 0.5]);
        assert!((floor.apply(-1.0) + FRAC_PI_2).abs() < 1e-6);
        // value and slope 1 on both sides of the join at cos = 0
        let h = 1e-3;
        let below = (floor.apply(0.0) - floor.apply(-h)) / h;
        assert!((below - 1.0).abs() < 1e-3, "slope below the join {below}");
        // per radian of angle near the antipode (θ = π − 0.05): the cosine is flat there, the
        // angle maps are not (2/π and 1)
        let gain = |m: RewardSimilarity| (m.apply((PI - 0.05).cos()) - m.apply(-1.0)) / 0.05;
        assert!(gain(cosine) < 0.03, "{}", gain(cosine));
        assert!((gain(angle) - FRAC_2_PI).abs() < 1e-2, "{}", gain(angle));
        assert!((gain(floor) - 1.0).abs() < 1e-2, "{}", gain(floor));
        for w in [-1.0f32, -0.7, -0.2, 0.0, 0.3, 0.9].windows(2) {
            for m in [cosine, angle, floor] {
                assert!(m.apply(w[0]) < m.apply(w[1]), "{m:?} keeps the order");
            }
        }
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

    /// Every shipped experiment file (`experiments/*/*.toml`, the README's commands) is a valid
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
}
