//! `Policy`: a trained policy file (`*.policy.safetensors`: SAC's squashed-Gaussian MLP or
//! ARS's linear policy), batched actions in the actuators' control range.

use std::path::PathBuf;

use numpy::{AllowTypeChange, PyArray1, PyArray2, PyArrayLike2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use contrairl_gpu::algo::expert::{load_policy, ExpertPolicy};
use contrairl_gpu::envs::EnvKind;

use crate::arrays::{rows, to_2d};
use crate::errors::{bad_input, ensure_exists, to_py};

/// A policy checkpoint of an env, deterministic (`act`) or sampled (`sample`, SAC only).
#[pyclass(unsendable, module = "contrairl._native")]
pub struct Policy {
    env: EnvKind,
    inner: ExpertPolicy,
    context: Option<String>,
}

impl Policy {
    fn obs_rows(
        &self,
        obs: &PyArrayLike2<'_, f64, AllowTypeChange>,
    ) -> PyResult<(Vec<f64>, usize)> {
        rows("obs", obs, self.env.obs_dim())
    }
}

#[pymethods]
impl Policy {
    #[new]
    fn new(path: PathBuf) -> PyResult<Self> {
        ensure_exists(&path, "policy file")?;
        let (env, inner, ck) = load_policy(&path).map_err(to_py)?;
        Ok(Policy {
            env,
            inner,
            context: ck.metadata.get("context").cloned(),
        })
    }

    /// The env it acts in, e.g. `halfcheetah`.
    #[getter]
    fn env(&self) -> &'static str {
        self.env.short_name()
    }

    /// `sac` (an MLP with a squashed Gaussian head) or `linear` (ARS).
    #[getter]
    fn kind(&self) -> &'static str {
        match self.inner {
            ExpertPolicy::Sac(_) => "sac",
            ExpertPolicy::Linear(_) => "linear",
        }
    }

    /// The context it was trained in, where the file records one.
    #[getter]
    fn context(&self) -> Option<String> {
        self.context.clone()
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }

    #[getter]
    fn action_dim(&self) -> usize {
        self.env.action_dim()
    }

    /// Everything the policy computes with, as arrays (for an export such as ONNX): `kind`;
    /// SAC: `layers` (a list of `(W (out, in), b (out,))` float32, ReLU between, the last
    /// layer's output `[mean | log_std]`), `obs_mean`, `obs_var` (float64), `obs_clip`,
    /// `normalize_obs` (x ↦ clip((x − mean)/sqrt(var + 1e-8), ±clip) when true), `ctrl_low`,
    /// `ctrl_high` (the action is low + (tanh(mean) + 1)/2 · (high − low)); linear:
    /// `weights` `(action_dim, obs_dim)`, `obs_mean`, `obs_std` (float64; the action is
    /// clip(W (x − mean)/std, −1, 1)).
    fn parameters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("kind", self.kind())?;
        match &self.inner {
            ExpertPolicy::Sac(p) => {
                let layers = PyList::empty(py);
                for (dims, at, _) in p.spec.layers(1) {
                    let w = p.params[at.w..at.w + dims.w_len()].to_vec();
                    let b = p.params[at.b..at.b + dims.b_len()].to_vec();
                    layers.append((to_2d(py, w, dims.inp)?, PyArray1::from_vec(py, b)))?;
                }
                d.set_item("layers", layers)?;
                d.set_item("obs_mean", PyArray1::from_slice(py, &p.obs_norm.mean))?;
                d.set_item("obs_var", PyArray1::from_slice(py, &p.obs_norm.var))?;
                d.set_item("obs_clip", p.obs_norm.clip)?;
                d.set_item("normalize_obs", p.obs_norm.enabled)?;
                let (low, high): (Vec<f64>, Vec<f64>) = p.ctrl_range.iter().copied().unzip();
                d.set_item("ctrl_low", PyArray1::from_vec(py, low))?;
                d.set_item("ctrl_high", PyArray1::from_vec(py, high))?;
            }
            ExpertPolicy::Linear(p) => {
                d.set_item("weights", to_2d(py, p.weights.clone(), p.obs_dim)?)?;
                d.set_item("obs_mean", PyArray1::from_slice(py, &p.obs_mean))?;
                d.set_item("obs_std", PyArray1::from_slice(py, &p.obs_std))?;
            }
        }
        Ok(d)
    }

    /// Deterministic actions of raw observations `(n, obs_dim)`: `(n, action_dim)` float32
    /// (SAC: tanh of the mean; ARS: the clipped linear map), in the control range.
    fn act<'py>(
        &self,
        py: Python<'py>,
        obs: PyArrayLike2<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (x, n) = self.obs_rows(&obs)?;
        let (o, a) = (self.env.obs_dim(), self.env.action_dim());
        let mut out = vec![0f32; n * a];
        for (row, act) in x.chunks_exact(o).zip(out.chunks_exact_mut(a)) {
            self.inner.act(row, act);
        }
        to_2d(py, out, a)
    }

    /// Sampled actions of raw observations `(n, obs_dim)` with standard-normal draws `eps`
    /// `(n, action_dim)`: tanh(mean + std · eps) in the control range (SAC only).
    fn sample<'py>(
        &self,
        py: Python<'py>,
        obs: PyArrayLike2<'py, f64, AllowTypeChange>,
        eps: PyArrayLike2<'py, f32, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let ExpertPolicy::Sac(p) = &self.inner else {
            return Err(bad_input(
                "a linear (ARS) policy has no action distribution: use act()".into(),
            ));
        };
        let (x, n) = self.obs_rows(&obs)?;
        let (o, a) = (self.env.obs_dim(), self.env.action_dim());
        let (e, ne) = rows("eps", &eps, a)?;
        if ne != n {
            return Err(bad_input(format!(
                "eps must have one row per observation: {n} observations, {ne} rows"
            )));
        }
        let mut out = vec![0f32; n * a];
        for ((row, eps), act) in x
            .chunks_exact(o)
            .zip(e.chunks_exact(a))
            .zip(out.chunks_exact_mut(a))
        {
            p.sample(row, eps, act);
        }
        to_2d(py, out, a)
    }
}
