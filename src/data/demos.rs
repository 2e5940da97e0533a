//! Expert demonstration sets: per context, K trajectories of states (T+1 rows each) with
//! actions, rewards and phase ψ = t/T (T the time limit), stored as one `.npz` per context.
//!
//! Layout of a demo directory for one env (e.g. `assets/demos/swimmer/`):
//! `<dynamics>/<goal>.npz` per context, `returns.csv` (per-context expert returns) and
//! `MANIFEST.md` (command, seeds). Keys of each `.npz` (all loadable with `np.load`):
//!
//! | key | shape | dtype | meaning |
//! |---|---|---|---|
//! | `env_id`, `context`, `dynamics`, `goal`, `split` | () | `<U` | names |
//! | `context_id`, `dynamics_id`, `goal_id` | () | int64 | indices in the context table |
//! | `obs` | (S, obs_dim) | float32 | states of all trajectories, each with T_k + 1 rows |
//! | `phase` | (S,) | float32 | ψ = t / T of each state, T = 1000 the time limit ([`crate::envs::phase_of_step`]) |
//! | `episode` | (S,) | int64 | trajectory index k of each state |
//! | `actions` | (Σ T_k, act_dim) | float32 | actions (not used by state-only IRL) |
//! | `rewards` | (Σ T_k,) | float64 | ground-truth rewards |
//! | `lengths`, `returns` | (K,) | int64, float64 | T_k and ground-truth return per trajectory |

use crate::data::npz::{NpzError, NpzIn, NpzOut};
use crate::envs::{Context, ContextTable, EnvKind};
use std::path::{Path, PathBuf};

/// One state-only expert trajectory (actions and rewards kept for analysis).
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// (T+1, obs_dim) row-major.
    pub obs: Vec<f32>,
    /// (T, act_dim) row-major.
    pub actions: Vec<f32>,
    /// (T,).
    pub rewards: Vec<f64>,
}

impl Trajectory {
    /// Number of transitions T (the trajectory has T + 1 states).
    pub fn len(&self) -> usize {
        self.rewards.len()
    }
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
    pub fn ret(&self) -> f64 {
        self.rewards.iter().sum()
    }
}

/// Why a demo set could not be written or used.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error(transparent)]
    Npz(#[from] NpzError),
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
    #[error("{path}: cannot create the demo directory: {err}")]
    Io { path: String, err: std::io::Error },
    #[error("{path}: cannot read the demo file: {err}")]
    Read { path: String, err: std::io::Error },
}

/// The trajectories of one context.
#[derive(Clone, Debug)]
pub struct DemoSet {
    pub env: EnvKind,
    pub context: Context,
    pub trajectories: Vec<Trajectory>,
}

/// Where the demo file of `context` lives under `dir`: `<dir>/<dynamics>/<goal>.npz`.
pub fn demo_path(dir: &Path, table: &ContextTable, context: &Context) -> PathBuf {
    dir.join(&table.dynamics_of(context).name)
        .join(format!("{}.npz", table.goal_of(context).name))
}

/// How far an episode's return may sit from the median of its demo set (as a share of the
/// median's magnitude) before [`DemoSet::outliers`] names it: the demo sets' 25% consistency bar.
pub const OUTLIER_SHARE: f64 = 0.25;

impl DemoSet {
    /// `(episode, return, median)` of every trajectory whose return is more than `share` ×
    /// |median| from the median return of the set — e.g. an episode in which the expert
    /// flipped over, whose states would enter the expert pool as expert behaviour.
    pub fn outliers(&self, share: f64) -> Vec<(usize, f64, f64)> {
        let mut r: Vec<f64> = self.trajectories.iter().map(Trajectory::ret).collect();
        if r.len() < 2 {
            return Vec::new();
        }
        let returns = r.clone();
        r.sort_by(f64::total_cmp);
        let n = r.len();
        let median = if n % 2 == 1 {
            r[n / 2]
        } else {
            0.5 * (r[n / 2 - 1] + r[n / 2])
        };
        returns
            .into_iter()
            .enumerate()
            .filter(|&(_, x)| (x - median).abs() > share * median.abs())
            .map(|(i, x)| (i, x, median))
            .collect()
    }

    /// Writes the set (atomically: a partial file is renamed into place when complete).
    pub fn save(&self, path: &Path, table: &ContextTable) -> Result<(), DemoError> {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|err| DemoError::Io {
                path: parent.display().to_string(),
                err,
            })?;
        }
        let (od, ad) = (self.env.obs_dim(), self.env.action_dim());
        let mut obs = Vec::new();
        let mut phase = Vec::new();
        let mut episode = Vec::new();
        let mut actions = Vec::new();
        let mut rewards = Vec::new();
        for (k, tr) in self.trajectories.iter().enumerate() {
            obs.extend_from_slice(&tr.obs);
            phase.extend((0..=tr.len()).map(crate::envs::phase_of_step));
            episode.extend(std::iter::repeat_n(k as i64, tr.len() + 1));
            actions.extend_from_slice(&tr.actions);
            rewards.extend_from_slice(&tr.rewards);
        }
        let lengths: Vec<i64> = self.trajectories.iter().map(|t| t.len() as i64).collect();
        let returns: Vec<f64> = self.trajectories.iter().map(Trajectory::ret).collect();
        let s = (obs.len() / od) as u64;
        let mut out = NpzOut::create(path)?;
        out.string("env_id", self.env.gym_id())?;
        out.string("context", &self.context.name)?;
        out.string("dynamics", &table.dynamics_of(&self.context).name)?;
        out.string("goal", &table.goal_of(&self.context).name)?;
        out.string("split", &self.context.split.to_string())?;
        out.array("context_id", &[], &[self.context.id as i64])?;
        out.array("dynamics_id", &[], &[self.context.dynamics as i64])?;
        out.array("goal_id", &[], &[self.context.goal as i64])?;
        out.array("obs", &[s, od as u64], &obs)?;
        out.array("phase", &[s], &phase)?;
        out.array("episode", &[s], &episode)?;
        out.array(
            "actions",
            &[(actions.len() / ad) as u64, ad as u64],
            &actions,
        )?;
        out.array("rewards", &[rewards.len() as u64], &rewards)?;
        out.array("lengths", &[lengths.len() as u64], &lengths)?;
        out.array("returns", &[returns.len() as u64], &returns)?;
        out.finish()?;
        Ok(())
    }

    /// Reads and validates a demo file against `table`: the context must exist with the same
    /// factors, shapes must agree, and every value must be finite.
    pub fn load(path: &Path, table: &ContextTable) -> Result<Self, DemoError> {
        let p = path.display().to_string();
        let invalid = |message: String| DemoError::Invalid {
            path: p.clone(),
            message,
        };
        let mut npz = NpzIn::open(path)?;
        let env_id = npz.string("env_id")?;
        let env: EnvKind = env_id
            .parse()
            .map_err(|e: crate::envs::UnknownEnv| invalid(e.to_string()))?;
        if env != table.env {
            return Err(invalid(format!(
                "demos are for {}, expected {}",
                env.gym_id(),
                table.env.gym_id()
            )));
        }
        let name = npz.string("context")?;
        let context = table
            .find(&name)
            .map_err(|e| invalid(e.to_string()))?
            .clone();
        let (dyn_name, goal_name) = (npz.string("dynamics")?, npz.string("goal")?);
        if dyn_name != table.dynamics_of(&context).name || goal_name != table.goal_of(&context).name
        {
            return Err(invalid(format!("context `{name}` is stored with factors ({dyn_name}, {goal_name}), which differ from the table")));
        }
        let (od, ad) = (env.obs_dim(), env.action_dim());
        let (oshape, obs) = npz.array_f32("obs")?;
        let (_, actions) = npz.array_f32("actions")?;
        let (_, rewards) = npz.array_f64("rewards")?;
        let (_, lengths) = npz.array::<i64>("lengths")?;
        if oshape.len() != 2 || oshape[1] != od as u64 {
            return Err(invalid(format!(
                "`obs` has shape {oshape:?}, expected (S, {od}) for {}",
                env.gym_id()
            )));
        }
        if lengths.iter().any(|&l| l <= 0) {
            return Err(invalid("`lengths` must be positive".into()));
        }
        let total_t: usize = lengths.iter().map(|&l| l as usize).sum();
        let total_s = total_t + lengths.len();
        if obs.len() != total_s * od || actions.len() != total_t * ad || rewards.len() != total_t {
            return Err(invalid(format!(
                "shapes disagree: lengths sum to {total_t} transitions ({total_s} states) but obs has {} rows, actions {} rows, rewards {}",
                obs.len() / od,
                actions.len() / ad.max(1),
                rewards.len()
            )));
        }
        if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
            return Err(invalid(format!(
                "`obs` holds a non-finite value at state {}",
                i / od
            )));
        }
        if rewards.iter().any(|r| !r.is_finite()) {
            return Err(invalid("`rewards` holds a non-finite value".into()));
        }
        let (mut so, mut sa) = (0, 0);
        let trajectories = lengths
            .iter()
            .map(|&l| {
                let l = l as usize;
                let tr = Trajectory {
                    obs: obs[so * od..(so + l + 1) * od].to_vec(),
                    actions: actions[sa * ad..(sa + l) * ad].to_vec(),
                    rewards: rewards[sa..sa + l].to_vec(),
                };
                so += l + 1;
                sa += l;
                tr
            })
            .collect();
        Ok(DemoSet {
            env,
            context,
            trajectories,
        })
    }

    /// Mean ground-truth return over the trajectories.
    pub fn mean_return(&self) -> f64 {
        self.trajectories.iter().map(Trajectory::ret).sum::<f64>()
            / self.trajectories.len().max(1) as f64
    }
}

/// SHA-256 (hex) of the demo files a run over `table` reads from `dir`: each context's
/// `<dynamics>/<goal>.npz` in table order, as its relative path, byte length and bytes. A run
/// records it in `run.toml` so that a resume refuses changed demos and reports do not pool
/// runs made with different demo sets.
pub fn digest(dir: &Path, table: &ContextTable) -> Result<String, DemoError> {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    for c in &table.contexts {
        let path = demo_path(dir, table, c);
        let bytes = std::fs::read(&path).map_err(|err| DemoError::Read {
            path: path.display().to_string(),
            err,
        })?;
        let rel = format!(
            "{}/{}.npz",
            table.dynamics_of(c).name,
            table.goal_of(c).name
        );
        h.update((rel.len() as u64).to_le_bytes());
        h.update(rel.as_bytes());
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// Loads the demo set of every context of `table` from `dir`; a missing context is an error
/// that names the file expected.
pub fn load_dir(dir: &Path, table: &ContextTable) -> Result<Vec<DemoSet>, DemoError> {
    if !dir.is_dir() {
        return Err(DemoError::Invalid {
            path: dir.display().to_string(),
            message: "not a directory (make demos with `contrairl-gpu expert`, or use assets/demos/<env>)".into(),
        });
    }
    table
        .contexts
        .iter()
        .map(|c| {
            let path = demo_path(dir, table, c);
            if !path.is_file() {
                return Err(DemoError::Invalid {
                    path: path.display().to_string(),
                    message: format!(
                        "missing: no demos for context {} ({} split)",
                        c.name, c.split
                    ),
                });
            }
            DemoSet::load(&path, table)
        })
        .collect()
}
