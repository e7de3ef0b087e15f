//! `Env`: one of emrl's domains, built through [`emrl::env::DomainSpec`] (the
//! Gymnasium classes in `emrl.envs` wrap it), and the names and parameter keys of
//! the domains.

use crate::convert::{json_to_py, table_of, value_error};
use emrl::env::{DomainSpec, Environment};
use numpy::{PyArray1, PyArray3, PyArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Mutex;

/// One of emrl's domains (the Gymnasium classes in `emrl.envs` wrap it).
#[pyclass(module = "emrl._emrl", name = "Env")]
pub struct PyEnv {
    env: Mutex<Box<dyn Environment>>,
    spec: DomainSpec,
}

impl PyEnv {
    fn env(&mut self) -> &mut Box<dyn Environment> {
        self.env.get_mut().unwrap_or_else(|p| p.into_inner())
    }
}

#[pymethods]
impl PyEnv {
    /// `Env(name, params=None)`: the domain `name` (one of `env_names()`) with its
    /// parameters (as `--set`).
    #[new]
    #[pyo3(signature = (name, params = None))]
    fn new(name: &str, params: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let table = table_of(params)?;
        let spec = DomainSpec::from_table(name, &table).map_err(value_error)?;
        let env = spec.build().map_err(value_error)?;
        Ok(PyEnv {
            env: Mutex::new(env),
            spec,
        })
    }

    /// Starts an episode (reseeding the domain's stream when `seed` is given).
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let obs = self.env().reset(seed);
        Ok(PyArray1::from_vec(py, obs))
    }

    /// Applies `action`: `(observation, reward, terminated, truncated)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: i64,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, f64, bool, bool)> {
        let env = self.env();
        let n = env.num_actions();
        if action < 0 || action as usize >= n {
            return Err(PyValueError::new_err(format!(
                "action {action} is out of range: this environment has {n} actions (0..{n})"
            )));
        }
        let o = env.step(action as usize).map_err(|e| match e {
            emrl::env::EnvError::NeedsReset => PyRuntimeError::new_err(e.to_string()),
            _ => PyValueError::new_err(e.to_string()),
        })?;
        Ok((
            PyArray1::from_vec(py, o.observation),
            o.reward,
            o.terminated,
            o.truncated,
        ))
    }

    /// Overrides the state after a reset (as `emrl rollout --start`).
    fn set_state(&mut self, state: Vec<f64>) -> PyResult<()> {
        self.env().set_state(&state).map_err(value_error)
    }

    /// The current state.
    #[getter]
    fn state<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.env().state())
    }

    #[getter]
    fn num_actions(&mut self) -> usize {
        self.env().num_actions()
    }

    #[getter]
    fn low(&mut self) -> Vec<f64> {
        self.env().bounds().low.clone()
    }

    #[getter]
    fn high(&mut self) -> Vec<f64> {
        self.env().bounds().high.clone()
    }

    #[getter]
    fn time_limit(&mut self) -> Option<usize> {
        self.env().time_limit()
    }

    /// The env name (`puddle-world`, …).
    #[getter]
    fn name(&self) -> &'static str {
        self.spec.env_name()
    }

    /// The domain's parameters, resolved (a dict; what a saved agent records).
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let mut v = serde_json::to_value(&self.spec).map_err(value_error)?;
        if let Some(o) = v.as_object_mut() {
            o.remove("env");
        }
        json_to_py(py, &v.to_string())
    }

    /// An RGB frame (height × width × 3, uint8) of the current state, drawn by the
    /// domain (`DomainSpec::frame`; an error for a domain without a picture).
    #[pyo3(signature = (width = 400, height = 400))]
    fn render<'py>(
        &mut self,
        py: Python<'py>,
        width: usize,
        height: usize,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        if !(8..=4096).contains(&width) || !(8..=4096).contains(&height) {
            return Err(PyValueError::new_err(format!(
                "render: found {width} x {height} pixels, expected 8 to 4096 on each side"
            )));
        }
        let spec = self.spec.clone();
        let state = self.env().state().to_vec();
        let pixels = spec
            .frame(&state, width, height)
            .map_err(PyValueError::new_err)?;
        let arr = PyArray1::from_vec(py, pixels);
        arr.reshape([height, width, 3])
    }
}

/// The env names of emrl's domains.
#[pyfunction]
pub(crate) fn env_names() -> Vec<&'static str> {
    emrl::env::ENV_NAMES.to_vec()
}

/// The parameter keys of the domain `name` (None for an unknown name).
#[pyfunction]
pub(crate) fn env_keys(name: &str) -> Option<Vec<&'static str>> {
    DomainSpec::keys(name).map(|k| k.to_vec())
}
