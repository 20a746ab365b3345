//! Conversions between NumPy arrays (float64, C order) and the library's nalgebra types, and
//! the Python exceptions every binding raises: shape errors are `ValueError`s naming the
//! argument, the expected and the actual shape; errors of the library crates are
//! `hamnav.HamnavError`s carrying the Rust message (with its whole context chain).

use hamnav_lie::Vector12;
use nalgebra::{Matrix3, Vector3, Vector6};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pyo3::create_exception!(
    hamnav,
    HamnavError,
    pyo3::exceptions::PyException,
    "An error of the hamnav library: bad input (a file, a field, a value); the message is the Rust error's."
);

/// A float64 NumPy array (any shape).
pub type Arr<'py> = Bound<'py, PyArrayDyn<f64>>;

/// Two arrays (e.g. `(q_dot, zeta_dot)`).
pub type ArrPair<'py> = (Arr<'py>, Arr<'py>);

/// A library error as a `HamnavError` with the whole context chain.
pub fn err(e: impl std::fmt::Display) -> PyErr {
    HamnavError::new_err(e.to_string())
}

/// An `anyhow` error with its context chain (`outer: inner: ...`).
pub fn anyhow_err(e: &anyhow::Error) -> PyErr {
    HamnavError::new_err(format!("{e:#}"))
}

/// `obj` as a contiguous float64 array (lists and other dtypes are converted by NumPy).
pub fn as_f64<'py>(obj: &Bound<'py, PyAny>) -> PyResult<PyReadonlyArrayDyn<'py, f64>> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np.getattr("ascontiguousarray")?.call1((obj, "float64"))?;
    let arr = arr.cast_into::<PyArrayDyn<f64>>().map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(arr.readonly())
}

/// A float64 array of `shape` holding `data` (C order).
pub fn array<'py>(py: Python<'py>, data: Vec<f64>, shape: &[usize]) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    PyArray1::from_vec(py, data).reshape(shape.to_vec())
}

/// A readable description of a shape (`(3, 12)`).
pub fn shape_str(shape: &[usize]) -> String {
    let inner: Vec<String> = shape.iter().map(usize::to_string).collect();
    if inner.len() == 1 { format!("({},)", inner[0]) } else { format!("({})", inner.join(", ")) }
}

/// Checks that `arr` has `ndim` dimensions ending in `tail`; returns its shape.
pub fn check_shape(
    name: &str,
    arr: &PyReadonlyArrayDyn<'_, f64>,
    tail: &[usize],
    what: &str,
) -> PyResult<Vec<usize>> {
    let shape = arr.shape().to_vec();
    let ok = shape.len() >= tail.len() && shape[shape.len() - tail.len()..] == *tail;
    if !ok {
        return Err(PyValueError::new_err(format!(
            "`{name}` has shape {}, expected {what}",
            shape_str(&shape)
        )));
    }
    Ok(shape)
}

/// A batch of `q` (`(B, 12)` or `(12,)`): the coordinates and whether the input was a single one.
pub fn batch_q(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<Vector12>, bool)> {
    let arr = as_f64(obj)?;
    let shape = check_shape(name, &arr, &[12], "(B, 12) or (12,): q = [p (m), r1, r2, r3] (rows of R)")?;
    if shape.len() > 2 {
        return Err(PyValueError::new_err(format!(
            "`{name}` has shape {}, expected (B, 12) or (12,)",
            shape_str(&shape)
        )));
    }
    let flat = arr.as_slice()?;
    Ok((flat.chunks_exact(12).map(Vector12::from_column_slice).collect(), shape.len() == 1))
}

/// A batch of 6-vectors (`(B, 6)` or `(6,)`).
pub fn batch6(obj: &Bound<'_, PyAny>, name: &str, what: &str) -> PyResult<(Vec<Vector6<f64>>, bool)> {
    let arr = as_f64(obj)?;
    let shape = check_shape(name, &arr, &[6], what)?;
    if shape.len() > 2 {
        return Err(PyValueError::new_err(format!(
            "`{name}` has shape {}, expected {what}",
            shape_str(&shape)
        )));
    }
    let flat = arr.as_slice()?;
    Ok((flat.chunks_exact(6).map(Vector6::from_column_slice).collect(), shape.len() == 1))
}

/// A batch of rows of `m` entries (`(B, m)` or `(m,)`).
pub fn batch_rows(obj: &Bound<'_, PyAny>, name: &str, m: usize) -> PyResult<(Vec<Vec<f64>>, bool)> {
    let arr = as_f64(obj)?;
    let shape = arr.shape().to_vec();
    let ok = matches!(shape.len(), 1 | 2) && shape[shape.len() - 1] == m;
    if !ok {
        return Err(PyValueError::new_err(format!(
            "`{name}` has shape {}, expected (B, {m}) or ({m},): one entry per model input",
            shape_str(&shape)
        )));
    }
    let flat = arr.as_slice()?;
    let rows = if m == 0 {
        vec![Vec::new(); if shape.len() == 2 { shape[0] } else { 1 }]
    } else {
        flat.chunks_exact(m).map(<[f64]>::to_vec).collect()
    };
    Ok((rows, shape.len() == 1))
}

/// A 3-vector.
pub fn vec3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vector3<f64>> {
    let arr = as_f64(obj)?;
    if arr.shape() != [3] {
        return Err(PyValueError::new_err(format!(
            "`{name}` has shape {}, expected (3,)",
            shape_str(arr.shape())
        )));
    }
    Ok(Vector3::from_column_slice(arr.as_slice()?))
}

/// A 3 x 3 matrix given row by row (`(3, 3)`, NumPy's order).
pub fn mat3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Matrix3<f64>> {
    let arr = as_f64(obj)?;
    if arr.shape() != [3, 3] {
        return Err(PyValueError::new_err(format!(
            "`{name}` has shape {}, expected (3, 3)",
            shape_str(arr.shape())
        )));
    }
    Ok(Matrix3::from_row_slice(arr.as_slice()?))
}

/// A JSON value as a Python object (through the `json` module).
pub fn json_to_py<'py>(py: Python<'py>, value: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(err)?;
    py.import("json")?.getattr("loads")?.call1((text,))
}

/// A Python object (dict, list, numbers, strings) as JSON (through the `json` module).
pub fn py_to_json(obj: &Bound<'_, PyAny>) -> PyResult<serde_json::Value> {
    let text: String = obj.py().import("json")?.getattr("dumps")?.call1((obj,))?.extract()?;
    serde_json::from_str(&text).map_err(err)
}

/// A configuration given as a TOML string or a dict, as JSON for serde.
pub fn config_value(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<serde_json::Value> {
    if let Ok(text) = obj.extract::<String>() {
        let table: toml::Table =
            toml::from_str(&text).map_err(|e| err(format!("{what}: invalid TOML: {e}")))?;
        return serde_json::to_value(table).map_err(err);
    }
    if obj.is_instance_of::<pyo3::types::PyDict>() {
        return py_to_json(obj);
    }
    Err(pyo3::exceptions::PyTypeError::new_err(format!("{what} must be a TOML string or a dict")))
}
