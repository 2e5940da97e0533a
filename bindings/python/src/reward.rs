//! `LearnedReward`: the learned reward of a finished run of any method, for any context of
//! its table (targets included), on batches of transitions.

use std::path::PathBuf;

use numpy::{AllowTypeChange, PyArray1, PyArrayLike1, PyArrayLike2};
use pyo3::prelude::*;

use contrairl_gpu::engine::CpuBackend;
use contrairl_gpu::envs::Split;
use contrairl_gpu::irl::run::{load_reward, TrainedReward};

use crate::arrays::{column, rows};
use crate::errors::{ensure_exists, to_py};

/// The reward a run learned, loaded from its directory (`checkpoints/reward.safetensors`
/// with the run's config, state normaliser and context table), on the CPU backend.
#[pyclass(unsendable, module = "contrairl._native")]
pub struct LearnedReward {
    backend: CpuBackend,
    inner: TrainedReward<CpuBackend>,
}

#[pymethods]
impl LearnedReward {
    #[new]
    fn new(run_dir: PathBuf) -> PyResult<Self> {
        ensure_exists(&run_dir, "run directory")?;
        let backend = CpuBackend::new();
        let inner = load_reward(&backend, &run_dir).map_err(to_py)?;
        Ok(LearnedReward { backend, inner })
    }

    /// The method that learned it: `contrairl`, `c-airl`, `trairl` or `sfm`.
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.spec.method.key()
    }

    /// The env of the run, e.g. `halfcheetah`.
    #[getter]
    fn env(&self) -> String {
        self.inner.table.env.short_name().to_string()
    }

    /// The epoch whose reward this is (the run's last checkpoint).
    #[getter]
    fn epoch(&self) -> usize {
        self.inner.epoch
    }

    /// `run.reward_shift`: the constant the run's SAC got on top of this reward per step.
    #[getter]
    fn shift(&self) -> f32 {
        self.inner.shift
    }

    /// Observation size of the env.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.table.env.obs_dim()
    }

    /// Every context of the run's table, in table order (e.g. `halfcheetah/full/run-forward`).
    #[getter]
    fn contexts(&self) -> Vec<String> {
        self.inner
            .table
            .contexts
            .iter()
            .map(|c| c.name.clone())
            .collect()
    }

    /// The target contexts (a fraction of one expert trajectory each in training).
    #[getter]
    fn target_contexts(&self) -> Vec<String> {
        self.inner
            .table
            .of_split(Split::Target)
            .map(|c| c.name.clone())
            .collect()
    }

    /// The reward of `n` transitions s → s′ in `context`: `obs`, `next_obs` `(n, obs_dim)`
    /// raw observations, `next_phase` `(n,)` the phase ψ′ = t′/1000 of s′, `terminated`
    /// `(n,)` whether the episode terminated at s′ (a time-limit truncation is not). The
    /// model's reward, statistics frozen, without `shift`: `(n,)` float32.
    #[pyo3(signature = (context, obs, next_obs, next_phase, terminated))]
    fn transitions<'py>(
        &mut self,
        py: Python<'py>,
        context: &str,
        obs: PyArrayLike2<'py, f32, AllowTypeChange>,
        next_obs: PyArrayLike2<'py, f32, AllowTypeChange>,
        next_phase: PyArrayLike1<'py, f32, AllowTypeChange>,
        terminated: PyArrayLike1<'py, bool, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let o = self.inner.table.env.obs_dim();
        let (s, n) = rows("obs", &obs, o)?;
        let (s2, n2) = rows("next_obs", &next_obs, o)?;
        if n2 != n {
            return Err(crate::errors::bad_input(format!(
                "obs has {n} rows but next_obs has {n2}: one next observation per observation"
            )));
        }
        let psi = column("next_phase", &next_phase, n)?;
        if let Some(p) = psi.iter().find(|p| !(0.0..=1.0).contains(*p)) {
            return Err(crate::errors::bad_input(format!(
                "next_phase must lie in [0, 1] (t′ / {}); got {p}",
                contrairl_gpu::envs::MAX_EPISODE_STEPS
            )));
        }
        let term = column("terminated", &terminated, n)?;
        let r = self
            .inner
            .reward_of_transitions(&self.backend, context, &s, &s2, &psi, &term)
            .map_err(to_py)?;
        Ok(PyArray1::from_vec(py, r))
    }
}
