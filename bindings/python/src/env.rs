//! The envs as the library steps them (`RustEnv`: Gymnasium v5 physics, the context's
//! disabled actuators and goal), and the context tables, for the Gymnasium envs of the
//! Python package and for checking them against the library.

use numpy::{AllowTypeChange, PyArray1, PyArrayLike1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use contrairl_gpu::envs::{ContextTable, Env, EnvKind, Task};

use crate::arrays::column;
use crate::errors::to_py;

/// The env named `env` (`KeyError` for another name).
pub(crate) fn env_kind(env: &str) -> PyResult<EnvKind> {
    env.parse::<EnvKind>()
        .map_err(|e| to_py(anyhow::Error::new(e)))
}

/// The built-in context table of `kind`.
pub(crate) fn table_of(kind: EnvKind) -> PyResult<ContextTable> {
    ContextTable::builtin(kind).map_err(|e| to_py(e.into()))
}

/// The envs of the paper that have context tables: `["ant", "halfcheetah", "swimmer", "walker2d"]`.
#[pyfunction]
pub fn envs() -> Vec<&'static str> {
    [
        EnvKind::Ant,
        EnvKind::HalfCheetah,
        EnvKind::Swimmer,
        EnvKind::Walker2d,
    ]
    .iter()
    .map(|k| k.short_name())
    .collect()
}

/// The contexts of `env` in table order, each a dict: `name`, `id`, `dynamics`, `goal`
/// (factor names), `split` (`source`/`target`), `disabled_joints`, `disabled_actuators`
/// (actuator indices whose controls are held at 0), `direction` (unit xy direction of the
/// rewarded velocity), `target_speed` (m/s for a walk goal, else None), and the env's
/// `gym_id` (its Gymnasium v5 id) and `ctrl_cost_weight`.
#[pyfunction]
pub fn contexts<'py>(py: Python<'py>, env: &str) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let kind = env_kind(env)?;
    let table = table_of(kind)?;
    let model = Env::load_model(kind).map_err(|e| to_py(e.into()))?;
    table
        .contexts
        .iter()
        .map(|c| {
            let task = Task::for_context(&table, c, &model).map_err(|e| to_py(e.into()))?;
            let d = PyDict::new(py);
            d.set_item("name", &c.name)?;
            d.set_item("id", c.id)?;
            d.set_item("dynamics", &table.dynamics_of(c).name)?;
            d.set_item("goal", &table.goal_of(c).name)?;
            d.set_item("split", c.split.to_string())?;
            d.set_item(
                "disabled_joints",
                table.dynamics_of(c).disabled_joints.clone(),
            )?;
            d.set_item("disabled_actuators", task.disabled_actuators.clone())?;
            d.set_item("direction", task.direction.to_vec())?;
            d.set_item("target_speed", task.target_speed)?;
            d.set_item("gym_id", kind.gym_id())?;
            Ok(d)
        })
        .collect()
}

/// One env of the library: `RustEnv("halfcheetah", "halfcheetah/back-leg/run-forward")`,
/// or the unmodified v5 task without a context.
#[pyclass(unsendable, module = "contrairl._native")]
pub struct RustEnv {
    env: Env,
    context: Option<String>,
}

#[pymethods]
impl RustEnv {
    #[new]
    #[pyo3(signature = (env, context=None, seed=0))]
    fn new(env: &str, context: Option<String>, seed: u64) -> PyResult<Self> {
        let kind = env_kind(env)?;
        let env = match &context {
            None => Env::gymnasium(kind, seed),
            Some(name) => {
                let table = table_of(kind)?;
                let c = table.find(name).map_err(|e| to_py(e.into()))?;
                let model = Env::load_model(kind).map_err(|e| to_py(e.into()))?;
                Env::for_context(&table, c, model, seed)
            }
        }
        .map_err(|e| to_py(e.into()))?;
        Ok(RustEnv { env, context })
    }

    #[getter]
    fn context(&self) -> Option<String> {
        self.context.clone()
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.env.kind().obs_dim()
    }

    #[getter]
    fn action_dim(&self) -> usize {
        self.env.kind().action_dim()
    }

    /// Steps taken in the episode.
    #[getter]
    fn t(&self) -> usize {
        self.env.t()
    }

    /// Seconds per env step (frame skip × timestep).
    #[getter]
    fn dt(&self) -> f64 {
        self.env.dt()
    }

    /// The observation: `(obs_dim,)` float64.
    fn obs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.env.obs())
    }

    /// `(qpos, qvel)` of the simulation, float64.
    fn state<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>) {
        (
            PyArray1::from_slice(py, self.env.data().qpos()),
            PyArray1::from_slice(py, self.env.data().qvel()),
        )
    }

    /// A reset with the library's own reset noise; the observation.
    fn reset<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let obs = self.env.reset().map_err(|e| to_py(e.into()))?;
        Ok(PyArray1::from_slice(py, obs))
    }

    /// A reset to the exact state `(qpos, qvel)` (e.g. one a Gymnasium env reset to); the
    /// observation.
    fn reset_to<'py>(
        &mut self,
        py: Python<'py>,
        qpos: PyArrayLike1<'py, f64, AllowTypeChange>,
        qvel: PyArrayLike1<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let model = self.env.data().model();
        let q = column("qpos", &qpos, model.nq())?;
        let v = column("qvel", &qvel, model.nv())?;
        let obs = self.env.reset_to(&q, &v).map_err(|e| to_py(e.into()))?;
        Ok(PyArray1::from_slice(py, obs))
    }

    /// One step on `action` `(action_dim,)` (cast to float32 as Gymnasium's action space
    /// is): `(obs, reward, terminated, truncated, info)` with the reward terms
    /// (`reward_forward`, `reward_ctrl`, `reward_contact`, `reward_survive`) and
    /// `x_velocity`, `y_velocity` in `info`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyArrayLike1<'py, f32, AllowTypeChange>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f64>>,
        f64,
        bool,
        bool,
        Bound<'py, PyDict>,
    )> {
        let a = column("action", &action, self.env.kind().action_dim())?;
        let out = self.env.step(&a).map_err(|e| to_py(e.into()))?;
        let info = PyDict::new(py);
        info.set_item("reward_forward", out.terms.forward)?;
        info.set_item("reward_ctrl", out.terms.ctrl)?;
        info.set_item("reward_contact", out.terms.contact)?;
        info.set_item("reward_survive", out.terms.survive)?;
        info.set_item("x_velocity", out.x_velocity)?;
        info.set_item("y_velocity", out.y_velocity)?;
        Ok((
            PyArray1::from_slice(py, self.env.obs()),
            out.reward,
            out.terminated,
            out.truncated,
            info,
        ))
    }
}
