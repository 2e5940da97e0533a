//! Learning algorithms: ARS (linear expert policies), SAC, expert demo sets from either,
//! episode recording, normalisation.

pub mod ars;
pub mod episodes;
pub mod expert;
pub mod normalizer;
pub mod phase_times;
pub mod sac;
