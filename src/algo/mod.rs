//! Learning algorithms: ARS (linear expert policies), SAC, expert demo sets from either,
//! episode recording, normalisation, and how trained parameters are checkpointed.

pub mod ars;
pub mod episodes;
pub mod expert;
pub mod normalizer;
pub mod params;
pub mod phase_times;
pub mod sac;
