//! contrairl-gpu: ConTraIRL (factorized contrastive abstractions for transferable inverse RL)
//! on MuJoCo locomotion, with the environments, contexts and tooling it needs.

pub mod algo;
pub mod cli;
pub mod data;
pub mod engine;
pub mod envs;
pub mod irl;
pub mod mujoco;
pub mod report;
pub mod stats;
pub mod sweep;
pub mod validate;
