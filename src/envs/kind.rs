//! `EnvKind`: the five supported environments and their fixed Gymnasium v5 constants.

use std::fmt;
use std::str::FromStr;

/// One of the supported MuJoCo environments (Gymnasium v5 semantics, default arguments).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum EnvKind {
    Ant,
    HalfCheetah,
    Walker2d,
    Swimmer,
    /// Not part of the paper; the small task on which SAC is checked to learn.
    InvertedPendulum,
}

/// An env name that is not one of ours.
#[derive(Debug, thiserror::Error)]
#[error("unknown environment `{given}`; valid names: {}", EnvKind::ALL.iter().map(|k| k.short_name()).collect::<Vec<_>>().join(", "))]
pub struct UnknownEnv {
    pub given: String,
}

impl EnvKind {
    pub const ALL: [EnvKind; 5] = [
        EnvKind::Ant,
        EnvKind::HalfCheetah,
        EnvKind::Walker2d,
        EnvKind::Swimmer,
        EnvKind::InvertedPendulum,
    ];

    /// The four locomotion envs of the paper (the ones with context tables).
    pub const PAPER: [EnvKind; 4] = [
        EnvKind::Ant,
        EnvKind::HalfCheetah,
        EnvKind::Walker2d,
        EnvKind::Swimmer,
    ];

    /// Whether an unhealthy state (a fall) ends the episode: Ant, Walker2d, InvertedPendulum.
    pub fn terminates(self) -> bool {
        super::task::terminates(self)
    }

    /// Gymnasium id, e.g. `HalfCheetah-v5`.
    pub fn gym_id(self) -> &'static str {
        match self {
            EnvKind::Ant => "Ant-v5",
            EnvKind::HalfCheetah => "HalfCheetah-v5",
            EnvKind::Walker2d => "Walker2d-v5",
            EnvKind::Swimmer => "Swimmer-v5",
            EnvKind::InvertedPendulum => "InvertedPendulum-v5",
        }
    }

    /// Lower-case name used on the command line and in context names, e.g. `halfcheetah`.
    pub fn short_name(self) -> &'static str {
        match self {
            EnvKind::Ant => "ant",
            EnvKind::HalfCheetah => "halfcheetah",
            EnvKind::Walker2d => "walker2d",
            EnvKind::Swimmer => "swimmer",
            EnvKind::InvertedPendulum => "invertedpendulum",
        }
    }

    /// Physics steps per env step (Gymnasium's `frame_skip`).
    pub fn frame_skip(self) -> usize {
        match self {
            EnvKind::Ant | EnvKind::HalfCheetah => 5,
            EnvKind::Walker2d | EnvKind::Swimmer => 4,
            EnvKind::InvertedPendulum => 2,
        }
    }

    /// Observation size of the v5 default observation.
    pub fn obs_dim(self) -> usize {
        match self {
            EnvKind::Ant => 105,
            EnvKind::HalfCheetah | EnvKind::Walker2d => 17,
            EnvKind::Swimmer => 8,
            EnvKind::InvertedPendulum => 4,
        }
    }

    /// Action size (number of actuators).
    pub fn action_dim(self) -> usize {
        match self {
            EnvKind::Ant => 8,
            EnvKind::HalfCheetah | EnvKind::Walker2d => 6,
            EnvKind::Swimmer => 2,
            EnvKind::InvertedPendulum => 1,
        }
    }
}

impl fmt::Display for EnvKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.short_name())
    }
}

impl FromStr for EnvKind {
    type Err = UnknownEnv;

    /// Accepts the short name (`halfcheetah`), the Gymnasium id (`HalfCheetah-v5`) or the
    /// id without version, case-insensitively; `walker` is accepted for Walker2d (the paper's name).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let norm = s.to_ascii_lowercase().replace(['-', '_'], "");
        let norm = norm.strip_suffix("v5").unwrap_or(&norm);
        EnvKind::ALL
            .into_iter()
            .find(|k| k.short_name() == norm || (norm == "walker" && *k == EnvKind::Walker2d))
            .ok_or_else(|| UnknownEnv {
                given: s.to_string(),
            })
    }
}
