//! Gymnasium reference rollouts (`.npz`, format in docs/environments.md) and their
//! replay: set the recorded initial state, replay the actions, compare obs/reward/termination.

use super::npz::{NpzError, NpzIn};
use crate::envs::{Env, EnvError, EnvKind};
use std::path::Path;

/// Why a reference file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    #[error(
        "{0} (a reference rollout holds env_id, qpos0, qvel0, actions, obs, reward, terminated)"
    )]
    Npz(#[from] NpzError),
    #[error("{path}: {message}")]
    Mismatch { path: String, message: String },
    #[error("{path}: {err}")]
    Env { path: String, err: EnvError },
}

/// One recorded rollout.
#[derive(Clone, Debug)]
pub struct ReferenceRollout {
    pub env: EnvKind,
    pub qpos0: Vec<f64>,
    pub qvel0: Vec<f64>,
    /// Shape (T, nu).
    pub actions: Vec<f32>,
    /// Shape (T+1, obs_dim).
    pub obs: Vec<f64>,
    /// Shape (T,).
    pub reward: Vec<f64>,
    /// Shape (T,).
    pub terminated: Vec<bool>,
    pub steps: usize,
}

impl ReferenceRollout {
    /// Reads and validates one reference file.
    pub fn load(path: &Path) -> Result<Self, ReferenceError> {
        let p = path.display().to_string();
        let mut npz = NpzIn::open(path)?;
        let id = npz.string("env_id")?;
        let env: EnvKind = id
            .parse()
            .map_err(|e: crate::envs::UnknownEnv| npz.malformed("env_id", e.to_string()))?;
        let (_, qpos0) = npz.array::<f64>("qpos0")?;
        let (_, qvel0) = npz.array::<f64>("qvel0")?;
        let (ashape, actions) = npz.array::<f32>("actions")?;
        let (oshape, obs) = npz.array::<f64>("obs")?;
        let (_, reward) = npz.array_f64("reward")?;
        let (_, terminated) = npz.array::<bool>("terminated")?;
        let malformed =
            |key: &str, message: String| ReferenceError::Npz(npz.malformed(key, message));

        let steps = reward.len();
        let want_a = [steps as u64, env.action_dim() as u64];
        if ashape != want_a {
            return Err(malformed(
                "actions",
                format!("shape {ashape:?}, expected {want_a:?} for {}", env.gym_id()),
            ));
        }
        let want_o = [steps as u64 + 1, env.obs_dim() as u64];
        if oshape != want_o {
            return Err(malformed(
                "obs",
                format!("shape {oshape:?}, expected {want_o:?} for {}", env.gym_id()),
            ));
        }
        if terminated.len() != steps {
            return Err(malformed(
                "terminated",
                format!("length {}, expected {steps}", terminated.len()),
            ));
        }
        if let Ok(fs) = npz.int("frame_skip") {
            if fs != env.frame_skip() as i64 {
                return Err(ReferenceError::Mismatch {
                    path: p.clone(),
                    message: format!(
                        "frame_skip {fs:?} differs from {}'s {}",
                        env.gym_id(),
                        env.frame_skip()
                    ),
                });
            }
        }
        Ok(ReferenceRollout {
            env,
            qpos0,
            qvel0,
            actions,
            obs,
            reward,
            terminated,
            steps,
        })
    }
}

/// Largest deviations found when replaying a rollout.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct ReplayReport {
    pub steps: usize,
    pub max_obs_error: f64,
    pub max_reward_error: f64,
    /// Steps whose termination flag differs from the recording.
    pub termination_mismatches: usize,
}

impl ReplayReport {
    /// Whether every error is within `tol` and all termination flags agree.
    pub fn within(&self, tol: f64) -> bool {
        self.max_obs_error <= tol
            && self.max_reward_error <= tol
            && self.termination_mismatches == 0
    }
}

/// Replays `rollout` through our Gymnasium-v5 env of the same kind.
pub fn replay(rollout: &ReferenceRollout, path: &str) -> Result<ReplayReport, ReferenceError> {
    let env_err = |err: EnvError| ReferenceError::Env {
        path: path.into(),
        err,
    };
    let mut env = Env::gymnasium(rollout.env, 0).map_err(env_err)?;
    let (od, ad) = (rollout.env.obs_dim(), rollout.env.action_dim());
    let obs0 = env
        .reset_to(&rollout.qpos0, &rollout.qvel0)
        .map_err(env_err)?;
    let mut report = ReplayReport {
        steps: 0,
        ..Default::default()
    };
    report.max_obs_error = max_abs_diff(obs0, &rollout.obs[..od]);
    for t in 0..rollout.steps {
        let out = env
            .step(&rollout.actions[t * ad..(t + 1) * ad])
            .map_err(env_err)?;
        report.steps += 1;
        let want = &rollout.obs[(t + 1) * od..(t + 2) * od];
        report.max_obs_error = report.max_obs_error.max(max_abs_diff(env.obs(), want));
        report.max_reward_error = report
            .max_reward_error
            .max((out.reward - rollout.reward[t]).abs());
        if out.terminated != rollout.terminated[t] {
            report.termination_mismatches += 1;
        }
        if rollout.terminated[t] || out.terminated {
            break;
        }
    }
    Ok(report)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            if x.is_nan() || y.is_nan() {
                f64::INFINITY
            } else {
                (x - y).abs()
            }
        })
        .fold(0.0, f64::max)
}
