//! NumPy arrays in and out: inputs of any float dtype cast to the library's (f32 states
//! and actions, as the replay holds them; f64 simulator state), shapes checked with a
//! message naming the argument; outputs as new arrays.

use numpy::{
    AllowTypeChange, PyArray1, PyArrayLike1, PyArrayLike2, PyArrayMethods, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::errors::bad_input;

/// A `(n, cols)` array as row-major values and `n`.
pub fn rows<T: numpy::Element + Copy>(
    name: &str,
    a: &PyArrayLike2<'_, T, AllowTypeChange>,
    cols: usize,
) -> PyResult<(Vec<T>, usize)> {
    let shape = a.shape();
    if shape[1] != cols {
        return Err(bad_input(format!(
            "{name} must have shape (n, {cols}); got ({}, {})",
            shape[0], shape[1]
        )));
    }
    Ok((a.as_array().iter().copied().collect(), shape[0]))
}

/// A `(n,)` array as values, checked against the `n` of the other arguments.
pub fn column<T: numpy::Element + Copy>(
    name: &str,
    a: &PyArrayLike1<'_, T, AllowTypeChange>,
    n: usize,
) -> PyResult<Vec<T>> {
    if a.len() != n {
        return Err(bad_input(format!(
            "{name} must have shape ({n},), one value per row; got ({},)",
            a.len()
        )));
    }
    Ok(a.as_array().iter().copied().collect())
}

/// Values as a new `(n, cols)` array.
pub fn to_2d<'py, T: numpy::Element>(
    py: Python<'py>,
    values: Vec<T>,
    cols: usize,
) -> PyResult<Bound<'py, numpy::PyArray2<T>>> {
    let n = values.len() / cols.max(1);
    PyArray1::from_vec(py, values).reshape([n, cols])
}
