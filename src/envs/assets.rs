//! The MJCF models and context tables, embedded at build time so the binary is self-contained.
//!
//! The MJCF files in `assets/mjcf/` are Gymnasium 1.4.0's own (MIT, see
//! `assets/mjcf/LICENSE-gymnasium`): the reference rollouts replay exactly only on the
//! identical compiled model.

use super::EnvKind;

/// MJCF text of the model of `kind`.
pub fn mjcf(kind: EnvKind) -> &'static str {
    match kind {
        EnvKind::Ant => include_str!("../../assets/mjcf/ant.xml"),
        EnvKind::HalfCheetah => include_str!("../../assets/mjcf/half_cheetah.xml"),
        EnvKind::Walker2d => include_str!("../../assets/mjcf/walker2d_v5.xml"),
        EnvKind::Swimmer => include_str!("../../assets/mjcf/swimmer.xml"),
        EnvKind::InvertedPendulum => include_str!("../../assets/mjcf/inverted_pendulum.xml"),
    }
}

/// Context table (TOML) of `kind`, or `None` for envs outside the paper.
pub fn context_table(kind: EnvKind) -> Option<&'static str> {
    match kind {
        EnvKind::Ant => Some(include_str!("../../assets/contexts/ant.toml")),
        EnvKind::HalfCheetah => Some(include_str!("../../assets/contexts/halfcheetah.toml")),
        EnvKind::Walker2d => Some(include_str!("../../assets/contexts/walker2d.toml")),
        EnvKind::Swimmer => Some(include_str!("../../assets/contexts/swimmer.toml")),
        EnvKind::InvertedPendulum => None,
    }
}
