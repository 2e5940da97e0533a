//! Gymnasium reference rollouts (`.npz`, format in `shared/reference/README.md`) and their
//! replay: set the recorded initial state, replay the actions, compare obs/reward/termination.

use super::{Env, EnvError, EnvKind};
use std::path::Path;

/// Why a reference file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    #[error("{path}: cannot open as .npz: {err}")]
    Open { path: String, err: std::io::Error },
    #[error("{path}: missing array `{key}` (expected keys: env_id, qpos0, qvel0, actions, obs, reward, terminated)")]
    Missing { path: String, key: String },
    #[error("{path}: array `{key}` is malformed: {message}")]
    Malformed {
        path: String,
        key: String,
        message: String,
    },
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

struct Npz<'p> {
    archive: npyz::npz::NpzArchive<std::io::BufReader<std::fs::File>>,
    path: &'p str,
}

impl Npz<'_> {
    fn array<T: npyz::Deserialize>(
        &mut self,
        key: &str,
    ) -> Result<(Vec<u64>, Vec<T>), ReferenceError> {
        let malformed = |message: String| ReferenceError::Malformed {
            path: self.path.into(),
            key: key.into(),
            message,
        };
        let npy = self
            .archive
            .by_name(key)
            .map_err(|e| malformed(e.to_string()))?
            .ok_or_else(|| ReferenceError::Missing {
                path: self.path.into(),
                key: key.into(),
            })?;
        let shape = npy.shape().to_vec();
        let dtype = npy.dtype().descr();
        let data = npy
            .into_vec::<T>()
            .map_err(|e| malformed(format!("{e} (dtype {dtype})")))?;
        Ok((shape, data))
    }

    /// A numeric array as f64, whatever its stored numeric dtype (f64, f32 or i64).
    fn array_f64(&mut self, key: &str) -> Result<(Vec<u64>, Vec<f64>), ReferenceError> {
        match self.array::<f64>(key) {
            Ok(v) => Ok(v),
            Err(ReferenceError::Malformed { .. }) => self
                .array::<i64>(key)
                .map(|(s, v)| (s, v.into_iter().map(|x| x as f64).collect()))
                .or_else(|_| {
                    self.array::<f32>(key)
                        .map(|(s, v)| (s, v.into_iter().map(f64::from).collect()))
                }),
            Err(e) => Err(e),
        }
    }
}

impl ReferenceRollout {
    /// Reads and validates one reference file.
    pub fn load(path: &Path) -> Result<Self, ReferenceError> {
        let p = path.display().to_string();
        let archive = npyz::npz::NpzArchive::open(path).map_err(|err| ReferenceError::Open {
            path: p.clone(),
            err,
        })?;
        let mut npz = Npz { archive, path: &p };
        let malformed = |key: &str, message: String| ReferenceError::Malformed {
            path: p.clone(),
            key: key.into(),
            message,
        };

        let (_, id) = npz.array::<String>("env_id")?;
        let id = id
            .first()
            .cloned()
            .ok_or_else(|| malformed("env_id", "empty".into()))?;
        let env: EnvKind = id
            .parse()
            .map_err(|e: super::UnknownEnv| malformed("env_id", e.to_string()))?;
        let (_, qpos0) = npz.array::<f64>("qpos0")?;
        let (_, qvel0) = npz.array::<f64>("qvel0")?;
        let (ashape, actions) = npz.array::<f32>("actions")?;
        let (oshape, obs) = npz.array::<f64>("obs")?;
        let (_, reward) = npz.array_f64("reward")?;
        let (_, terminated) = npz.array::<bool>("terminated")?;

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
        if let Ok((_, fs)) = npz.array::<i64>("frame_skip") {
            if fs.first().copied() != Some(env.frame_skip() as i64) {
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
