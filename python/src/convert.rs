//! Values across the boundary: Python values as the library's TOML parameter
//! tables, JSON text as Python objects, and the library's errors as Python
//! exceptions (`ValueError` for bad input, `RuntimeError` for a call out of order,
//! `OSError` for files).

use emrl::agent::saved::SavedError;
use emrl::agent::AgentError;
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

/// A Python value as TOML: bool, int, float, str, list / tuple, dict (numpy scalars
/// through `int()` / `float()`). `key` names the value in errors.
fn to_toml(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v.extract().map_err(|_| {
            PyValueError::new_err(format!("{key}: the integer {v} does not fit in 64 bits"))
        })?;
        return Ok(toml::Value::Integer(i));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if v.is_instance_of::<PyDict>() {
        return Ok(toml::Value::Table(dict_to_table(
            v.downcast::<PyDict>()?,
            &format!("{key}."),
        )?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for (i, item) in v.try_iter()?.enumerate() {
            out.push(to_toml(&format!("{key}[{i}]"), &item?)?);
        }
        return Ok(toml::Value::Array(out));
    }
    // numpy scalars and arrays: integers stay integers.
    if v.hasattr("dtype")? && v.hasattr("tolist")? {
        return to_toml(key, &v.call_method0("tolist")?);
    }
    Err(PyTypeError::new_err(format!(
        "{key}: found a value of type {}, expected a bool, int, float, str, list or dict",
        v.get_type().name()?
    )))
}

fn dict_to_table(d: &Bound<'_, PyDict>, prefix: &str) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    for (k, v) in d.iter() {
        let key: String = k.extract().map_err(|_| {
            PyTypeError::new_err(format!("{prefix}: parameter names are strings, found {k}"))
        })?;
        let value = to_toml(&format!("{prefix}{key}"), &v)?;
        t.insert(key, value);
    }
    Ok(t)
}

pub(crate) fn table_of(params: Option<&Bound<'_, PyDict>>) -> PyResult<toml::Table> {
    match params {
        Some(d) => dict_to_table(d, ""),
        None => Ok(toml::Table::new()),
    }
}

/// A JSON text as a Python object (through the standard `json` module).
pub(crate) fn json_to_py<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

pub(crate) fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

pub(crate) fn agent_error(e: AgentError) -> PyErr {
    match e {
        AgentError::NotInEpisode => PyRuntimeError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

pub(crate) fn saved_error(e: SavedError) -> PyErr {
    match e {
        SavedError::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}
