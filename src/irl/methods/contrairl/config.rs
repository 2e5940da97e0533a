//! The `[encoder]` section of a `train` config: ConTraIRL's dual encoders, their losses'
//! margins and optimiser (paper appendix, Table "Hyperparameters of ConTraIRL"), the expert
//! buffers' phase grid, the ablation switches and how the reward joins the two spaces.

use serde::{Deserialize, Serialize};

use crate::engine::shapes::{CrossSpec, PairwiseSpec};
use crate::validate::{in_range, Closed, Open};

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
    /// away from the expert states (docs/experiments/stability.md).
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
    /// factors' transfer where it does not. Not in the paper (docs/training.md, The joint space).
    #[serde(default)]
    pub joint_weight: f32,
}

/// How each space's similarity enters the reward given to SAC.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardSimilarity {
    /// The cosine of Eq. 6, as in Eq. 3. Flat at its floor: d cos θ / dθ = −sin θ → 0 as
    /// θ → π, so a learner whose states all sit near the antipode of the centroid gets no
    /// gradient (docs/experiments/stability.md).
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
    /// random or standing learner's ≈ −0.8 (docs/experiments/stability.md, The wrong-direction trap).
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

/// How an encoder batch draws its N expert rows (the learner rows are always context
/// `i mod M` for row `i`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Sampling {
    /// Uniformly from the pooled expert states: a target context with its few states is
    /// ≈ 1% of the expert rows but 1/M of the learner rows, so the calibration's prior odds
    /// differ per context (the first reading, kept for the record).
    #[default]
    Pooled,
    /// Row `i` from the states of context `i mod M`: expert and learner rows of every
    /// context in equal shares (a target's states reused), so L_L sees balanced classes.
    Balanced,
}

impl EncoderConfig {
    /// The reading and reward-learning budget in a few words, for a report row (e.g.
    /// `factors (Φ_d, Φ_g) + joint space w 1, SAC; 250 encoder steps/epoch × 1024 rows, lr 0.001`).
    pub fn reading(&self) -> String {
        let spaces = match (self.factorized, self.joint_weight > 0.0) {
            (true, true) => format!("factors (Φ_d, Φ_g) + joint space w {}", self.joint_weight),
            (true, false) => "factors (Φ_d, Φ_g)".to_string(),
            (false, _) => "joint (one space)".to_string(),
        };
        let ta = if self.temporal_alignment {
            ""
        } else {
            ", w/o TA"
        };
        format!(
            "{spaces}{ta}, SAC; {} encoder steps/epoch × {} rows, lr {}",
            self.updates_per_epoch, self.batch, self.lr
        )
    }

    /// Checks every value of the section; each message names the key.
    pub fn validate(&self) -> anyhow::Result<()> {
        let e = self;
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
        Ok(())
    }

    /// The pairwise expert-structure loss of one space over `n` states.
    pub fn pairwise(&self, space: &SpaceConfig, n: usize) -> PairwiseSpec {
        PairwiseSpec {
            n,
            dim: space.latent,
            delta: self.phase_tolerance,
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
}

fn yes() -> bool {
    true
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
