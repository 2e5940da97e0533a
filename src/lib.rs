//! contrairl-gpu: ConTraIRL (factorized contrastive abstractions for transferable inverse RL)
//! on MuJoCo locomotion, with the environments, contexts and tooling it needs.

pub mod engine;
pub mod mujoco;
