//! An expert policy of either kind, loaded from the checkpoint the expert run wrote.

use std::path::Path;

use anyhow::bail;

use crate::algo::ars::LinearPolicy;
use crate::algo::sac::SacPolicy;
use crate::data::checkpoint::Checkpoint;
use crate::envs::EnvKind;

/// An expert policy loaded from a checkpoint.
pub enum ExpertPolicy {
    Linear(LinearPolicy),
    Sac(SacPolicy),
}

impl ExpertPolicy {
    /// Deterministic action for a raw observation.
    pub fn act(&self, obs: &[f64], a: &mut [f32]) {
        match self {
            ExpertPolicy::Linear(p) => p.act(obs, a),
            ExpertPolicy::Sac(p) => p.act(obs, a),
        }
    }
}

/// Loads an expert policy checkpoint written by the expert run (used by `eval` and
/// `reward-check`): its env, the policy and the checkpoint (with the evaluation metadata).
pub fn load_policy(path: &Path) -> anyhow::Result<(EnvKind, ExpertPolicy, Checkpoint)> {
    let ck = Checkpoint::load(path)?;
    let env: EnvKind = ck.get_meta("env")?.parse()?;
    let policy = match ck.get_meta("policy")? {
        "linear" => ExpertPolicy::Linear(LinearPolicy::from_checkpoint(&ck, env)?),
        "sac_mlp" => ExpertPolicy::Sac(SacPolicy::from_checkpoint(&ck, env)?),
        other => bail!("{}: unsupported policy kind `{other}`", path.display()),
    };
    Ok((env, policy, ck))
}
