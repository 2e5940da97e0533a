//! The extension module `contrairl._native`: a finished run's learned reward, trained
//! policies and the envs with their context tables, over the `contrairl-gpu` library, NumPy
//! in and out. The Python package `contrairl` wraps it; users import that.

mod arrays;
mod demos;
mod env;
mod errors;
mod policy;
mod reward;

use pyo3::prelude::*;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<reward::LearnedReward>()?;
    m.add_class::<policy::Policy>()?;
    m.add_class::<env::RustEnv>()?;
    m.add_function(wrap_pyfunction!(env::envs, m)?)?;
    m.add_function(wrap_pyfunction!(env::contexts, m)?)?;
    m.add_function(wrap_pyfunction!(demos::write_demos, m)?)?;
    m.add_function(wrap_pyfunction!(demos::read_demos, m)?)?;
    m.add("MAX_EPISODE_STEPS", contrairl_gpu::envs::MAX_EPISODE_STEPS)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
