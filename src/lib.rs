//! contrairl-gpu: ConTraIRL (factorized contrastive abstractions for transferable inverse RL)
//! on MuJoCo locomotion, with the environments, contexts and tooling it needs.

pub mod cli;
pub mod envs;
pub mod mujoco;
