//! Learning algorithms: ARS (linear expert policies), episode recording, normalisation.

pub mod ars;
pub mod episodes;
pub mod normalizer;
