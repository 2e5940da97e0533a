//! The policy learner the loop drives: SAC on the method's relabelled reward, or the TD3
//! learner of a method that owns its policies ([`PolicyAgent`]: SFM's actors and SF critics
//! train on its own successor features; the networks live in the model, this holds the envs
//! and replay).

use crate::algo::sac::{EnvLoop, SacPolicy, SacTrainer};
use crate::data::checkpoint::{Borrowed, Checkpoint};
use crate::engine::Backend;
use crate::irl::method::{PolicyAgent, RewardModel};

use super::td3::Td3Trainer;

/// SAC, or the TD3 learner of a policy-owning method.
pub(super) enum Learner<B: Backend> {
    Sac(Box<SacTrainer<B>>),
    Td3(Box<Td3Trainer>),
}

/// The policy-owning agent in `model`, or why a TD3 learner has none.
pub(super) fn policy_agent<B: Backend>(
    model: &mut dyn RewardModel<B>,
) -> anyhow::Result<&mut dyn PolicyAgent<B>> {
    let method = model.method();
    model
        .policy_agent()
        .ok_or_else(|| anyhow::anyhow!("method {method} has no SF agent for the TD3 learner"))
}

impl<B: Backend> Learner<B> {
    /// The envs, replay buffers, step count and episode logs of either learner.
    pub(super) fn env_loop(&self) -> &EnvLoop {
        match self {
            Learner::Sac(t) => &t.env_loop,
            Learner::Td3(t) => &t.env_loop,
        }
    }

    pub(super) fn restart_episodes(
        &mut self,
        model: &mut dyn RewardModel<B>,
        seed: u64,
    ) -> anyhow::Result<()> {
        match self {
            Learner::Sac(t) => t.restart_episodes(seed),
            Learner::Td3(t) => t.restart_episodes(policy_agent(model)?, seed),
        }
    }

    pub(super) fn policy(
        &self,
        b: &B,
        model: &mut dyn RewardModel<B>,
        m: usize,
    ) -> anyhow::Result<SacPolicy> {
        match self {
            Learner::Sac(t) => t.policy(b, m),
            Learner::Td3(t) => t.policy(b, policy_agent(model)?, m),
        }
    }

    /// SAC's state under `sac.`, the TD3 learner's replay under `td3.` (its networks are in
    /// the model's part of the checkpoint); the replay buffers come back borrowed.
    pub(super) fn save_state<'a>(
        &'a self,
        b: &B,
        ck: &mut Checkpoint,
    ) -> anyhow::Result<Vec<Borrowed<'a>>> {
        match self {
            Learner::Sac(t) => t.save_state(b, ck, "sac."),
            Learner::Td3(t) => Ok(t.save_state(ck, "td3.")),
        }
    }

    pub(super) fn load_state(&mut self, b: &B, ck: &Checkpoint) -> anyhow::Result<()> {
        match self {
            Learner::Sac(t) => t.load_state(b, ck, "sac."),
            Learner::Td3(t) => t.load_state(ck, "td3."),
        }
    }
}
