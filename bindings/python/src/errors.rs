//! How the library's errors reach Python: bad input (a malformed run directory, a wrong
//! shape, a checkpoint of another kind) as `ValueError`, a name that is not in a table as
//! `KeyError`, a path that does not exist as `FileNotFoundError`; each with the library's
//! whole message (its cause chain), which says what to do.

use std::path::Path;

use pyo3::exceptions::{PyFileNotFoundError, PyKeyError, PyValueError};
use pyo3::PyErr;

use contrairl_gpu::envs::ContextError;

/// `ValueError` with the error and its causes, or `KeyError` where the root cause is an
/// unknown context or env.
pub fn to_py(e: anyhow::Error) -> PyErr {
    let message = format!("{e:#}");
    let unknown_name = e.chain().any(|c| {
        matches!(
            c.downcast_ref::<ContextError>(),
            Some(ContextError::Unknown { .. })
        ) || c
            .downcast_ref::<contrairl_gpu::envs::UnknownEnv>()
            .is_some()
    });
    if unknown_name {
        PyKeyError::new_err(message)
    } else {
        PyValueError::new_err(message)
    }
}

/// `FileNotFoundError` naming `what` when `path` does not exist.
pub fn ensure_exists(path: &Path, what: &str) -> Result<(), PyErr> {
    if path.exists() {
        Ok(())
    } else {
        Err(PyFileNotFoundError::new_err(format!(
            "{}: no such {what}",
            path.display()
        )))
    }
}

/// `ValueError` with `message`.
pub fn bad_input(message: String) -> PyErr {
    PyValueError::new_err(message)
}
