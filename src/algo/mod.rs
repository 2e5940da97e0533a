//! Learning algorithms: ARS (linear expert policies), SAC, episode recording, normalisation.

pub mod ars;
pub mod episodes;
pub mod normalizer;
pub mod sac;
