//! `emrl._emrl`: the Python binding of emrl, a thin shell over the library.
//!
//! * [`PyAgent`] — one of emrl's agents (built through the experiments' method
//!   registry, [`emrl::experiment::build_agent`], so parameters get the same checks
//!   and messages as an experiment file's `[methods.params]`), or a loaded one;
//! * [`PyEnv`] — one of emrl's domains (built through [`emrl::env::DomainSpec`]);
//! * [`reproduce`] — a shipped experiment, through the library's runner.
//!
//! The Gymnasium-facing parts (spaces, `gymnasium.Env` subclasses, `train`) are
//! Python, in `emrl/`. Every Rust error is a value here and becomes a Python
//! exception carrying the Rust message: `ValueError` for bad input, `RuntimeError`
//! for a call out of order, `OSError` for files.

use emrl::agent::saved::{SavedAgent, SavedError, TrainingInfo};
use emrl::agent::{Agent, AgentError};
use emrl::env::{Bounds, DomainSpec, Environment};
use emrl::seed::{derive_seed as emrl_derive_seed, rng_from_seed, Rng, SeedPart};
use numpy::{PyArray1, PyArray3, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use rand::Rng as _;
use std::sync::Mutex;

// ---------------------------------------------------------------------------
// Python values -> TOML tables (the parameter tables of the library)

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

fn table_of(params: Option<&Bound<'_, PyDict>>) -> PyResult<toml::Table> {
    match params {
        Some(d) => dict_to_table(d, ""),
        None => Ok(toml::Table::new()),
    }
}

/// A JSON text as a Python object (through the standard `json` module).
fn json_to_py<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn agent_error(e: AgentError) -> PyErr {
    match e {
        AgentError::NotInEpisode => PyRuntimeError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

fn saved_error(e: SavedError) -> PyErr {
    match e {
        SavedError::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// Reads an observation into `buf`: a 1-D numpy array of float64 or float32 (the
/// fast paths), or any sequence of numbers. Its length and values are checked by
/// the agent (the library's messages).
fn read_obs(obs: &Bound<'_, PyAny>, buf: &mut Vec<f64>) -> PyResult<()> {
    buf.clear();
    if let Ok(a) = obs.downcast::<PyArray1<f64>>() {
        let r = a.readonly();
        match r.as_slice() {
            Ok(s) => buf.extend_from_slice(s),
            Err(_) => buf.extend(r.as_array().iter().copied()),
        }
        return Ok(());
    }
    if let Ok(a) = obs.downcast::<PyArray1<f32>>() {
        let r = a.readonly();
        buf.extend(r.as_array().iter().map(|&x| x as f64));
        return Ok(());
    }
    if let Ok(a) = obs.downcast::<PyUntypedArray>() {
        if a.ndim() != 1 {
            return Err(PyValueError::new_err(format!(
                "observation has shape {:?}, the agent expects a flat vector (shape (d,))",
                a.shape()
            )));
        }
        let f = obs.call_method1("astype", ("float64",)).map_err(|_| {
            PyTypeError::new_err(format!(
                "observation: an array of dtype {}, expected numbers",
                a.dtype()
            ))
        })?;
        return read_obs(&f, buf);
    }
    if obs.is_instance_of::<PyString>() {
        return Err(PyTypeError::new_err(
            "observation: found a str, expected a sequence of numbers",
        ));
    }
    let v: Vec<f64> = obs.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "observation: found a value of type {}, expected a numpy array or a sequence of numbers",
            obs.get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_default()
        ))
    })?;
    buf.extend(v);
    Ok(())
}

/// The checks of `q_values` / `greedy_action` (the agents' own messages for a step).
fn check_obs(obs: &[f64], dim: usize) -> PyResult<()> {
    if obs.len() != dim {
        return Err(agent_error(AgentError::ObservationDim {
            found: obs.len(),
            expected: dim,
        }));
    }
    if let Some(x) = obs.iter().find(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "non-finite observation: found {x}, expected finite numbers"
        )));
    }
    Ok(())
}

fn bounds_of(low: Vec<f64>, high: Vec<f64>) -> PyResult<Bounds> {
    if low.len() != high.len() {
        return Err(PyValueError::new_err(format!(
            "observation bounds: low has {} entries, high {}",
            low.len(),
            high.len()
        )));
    }
    Ok(Bounds::new(low, high))
}

// ---------------------------------------------------------------------------
// Agents

struct AgentState {
    /// The method as experiment files spell it (`online-em`, …).
    method: String,
    /// The parameter table the agent was built with (as given).
    params: toml::Table,
    agent: Box<dyn Agent>,
    bounds: Bounds,
    /// Actions of the environment (LSTD's own agent has one: the policy is folded in).
    num_actions: usize,
    /// LSTD: the uniformly random policy it evaluates, drawing the environment's actions.
    policy: Option<Rng>,
    /// The domain the agent is trained on, if it is one of emrl's (for `save`).
    domain: Option<DomainSpec>,
    /// A loaded agent: the file it came from (read-only; learning disabled).
    saved: Option<SavedAgent>,
    episodes: usize,
    train_seed: u64,
    obs: Vec<f64>,
    last_obs: Vec<f64>,
}

impl AgentState {
    fn act(&mut self, a: usize) -> usize {
        match &mut self.policy {
            Some(rng) => rng.gen_range(0..self.num_actions),
            None => a,
        }
    }
}

/// One of emrl's agents (`OnlineEM`, `OnlineLSPI`, `LSTD`, `SarsaLambda`, `ClusterRMax` in Python are
/// its subclasses), or a loaded agent (`emrl.load`).
#[pyclass(module = "emrl._emrl", name = "Agent", subclass)]
pub struct PyAgent {
    state: Mutex<AgentState>,
}

impl PyAgent {
    fn st(&mut self) -> &mut AgentState {
        self.state.get_mut().unwrap_or_else(|p| p.into_inner())
    }
}

#[pymethods]
impl PyAgent {
    /// `Agent(method, low, high, num_actions, seed=0, params=None)`: builds `method`
    /// for observations in the box `[low, high]` and `num_actions` discrete actions.
    /// The agent's random stream is seeded from `derive_seed(seed, ["train", "agent"])`,
    /// as `emrl train --seed` seeds it.
    #[new]
    #[pyo3(signature = (method, low, high, num_actions, seed = 0, params = None))]
    fn new(
        method: &str,
        low: Vec<f64>,
        high: Vec<f64>,
        num_actions: usize,
        seed: u64,
        params: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let table = table_of(params)?;
        let bounds = bounds_of(low, high)?;
        if num_actions == 0 {
            return Err(PyValueError::new_err(
                "action space: found 0 actions, expected at least 1",
            ));
        }
        let agent_seed = emrl_derive_seed(seed, &["train".into(), "agent".into()]);
        // LSTD evaluates a policy folded into the environment: its own agent has one
        // action, and the uniformly random policy draws the environment's.
        let (inner_actions, policy) = if method == "lstd" {
            (
                1,
                Some(rng_from_seed(emrl_derive_seed(
                    seed,
                    &["train".into(), "policy".into()],
                ))),
            )
        } else {
            (num_actions, None)
        };
        let agent =
            emrl::experiment::build_agent(method, &table, &bounds, inner_actions, agent_seed)
                .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let dim = bounds.dim();
        Ok(PyAgent {
            state: Mutex::new(AgentState {
                method: method.to_string(),
                params: table,
                agent,
                bounds,
                num_actions,
                policy,
                domain: None,
                saved: None,
                episodes: 0,
                train_seed: seed,
                obs: Vec::with_capacity(dim),
                last_obs: Vec::with_capacity(dim),
            }),
        })
    }

    /// Starts an episode at `obs`; returns the first action.
    fn begin_episode(&mut self, obs: &Bound<'_, PyAny>) -> PyResult<usize> {
        let s = self.st();
        read_obs(obs, &mut s.obs)?;
        let a = s.agent.begin_episode(&s.obs).map_err(agent_error)?;
        std::mem::swap(&mut s.obs, &mut s.last_obs);
        Ok(s.act(a))
    }

    /// Learns from the reward of the last action and the next observation `obs`
    /// (the episode goes on); returns the next action.
    fn step(&mut self, reward: f64, obs: &Bound<'_, PyAny>) -> PyResult<usize> {
        let s = self.st();
        read_obs(obs, &mut s.obs)?;
        let a = s
            .agent
            .step(reward, &s.obs, false, false)
            .map_err(agent_error)?;
        std::mem::swap(&mut s.obs, &mut s.last_obs);
        match a {
            Some(a) => Ok(s.act(a)),
            None => Err(PyRuntimeError::new_err(
                "the agent ended the episode on a step that was neither terminated nor truncated",
            )),
        }
    }

    /// Ends the episode with the last reward: `terminated=True` for a true end (the
    /// value after it is 0), `False` for a truncation (the time limit), which
    /// bootstraps from `obs`, the last observation (default: the previous one).
    #[pyo3(signature = (reward, terminated, obs = None))]
    fn end_episode(
        &mut self,
        reward: f64,
        terminated: bool,
        obs: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let s = self.st();
        match obs {
            Some(o) => read_obs(o, &mut s.obs)?,
            None => {
                s.obs.clear();
                s.obs.extend_from_slice(&s.last_obs);
            }
        }
        s.agent
            .step(reward, &s.obs, terminated, !terminated)
            .map_err(agent_error)?;
        Ok(())
    }

    /// `Q(obs, a)` for every action (LSTD: the one value `V(obs)`).
    fn q_values<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let s = self.st();
        read_obs(obs, &mut s.obs)?;
        check_obs(&s.obs, s.bounds.dim())?;
        let mut q = vec![0.0; s.agent.num_actions()];
        s.agent.q_values(&s.obs, &mut q);
        Ok(PyArray1::from_vec(py, q))
    }

    /// The greedy action at `obs` (ties to the lowest index), no learning. LSTD, which
    /// evaluates the uniformly random policy, gives that policy's action (as
    /// `emrl evaluate` folds it into the domain).
    fn greedy_action(&mut self, obs: &Bound<'_, PyAny>) -> PyResult<usize> {
        let s = self.st();
        read_obs(obs, &mut s.obs)?;
        check_obs(&s.obs, s.bounds.dim())?;
        let a = s.agent.greedy_action(&s.obs);
        Ok(s.act(a))
    }

    /// The method's name (`online-em`, `online-lspi`, `lstd`, `sarsa-lambda`, `cluster-rmax`).
    #[getter]
    fn method(&mut self) -> String {
        self.st().method.clone()
    }

    /// The number of actions.
    #[getter]
    fn num_actions(&mut self) -> usize {
        self.st().num_actions
    }

    /// The observation bounds `(low, high)` the agent was built for.
    #[getter]
    fn bounds(&mut self) -> (Vec<f64>, Vec<f64>) {
        let s = self.st();
        (s.bounds.low.clone(), s.bounds.high.clone())
    }

    /// Whether the agent was loaded from a file (it acts greedily and does not learn).
    #[getter]
    fn read_only(&mut self) -> bool {
        self.st().saved.is_some()
    }

    /// Episodes trained through `emrl.train`.
    #[getter]
    fn episodes(&mut self) -> usize {
        self.st().episodes
    }

    /// The parameter table as given (a dict).
    #[getter]
    fn params<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(&self.st().params).map_err(value_error)?;
        json_to_py(py, &text)
    }

    /// What the agent reports about itself: basis size, steps, residual, ….
    fn diagnostics<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = self.st().agent.diagnostics();
        let out = PyDict::new(py);
        out.set_item("basis_size", d.basis_size)?;
        out.set_item("total_steps", d.total_steps)?;
        out.set_item("residual", d.residual)?;
        out.set_item("max_abs_q", d.max_abs_q)?;
        out.set_item("ill_conditioned_solves", d.ill_conditioned_solves)?;
        out.set_item("value_p10", d.value_p10)?;
        out.set_item("value_p90", d.value_p90)?;
        out.set_item("unknown_share", d.unknown_share)?;
        Ok(out)
    }

    /// Records the domain the agent is trained on, for `save`: one of emrl's env
    /// names and its parameter dict (checked as `--set` is), or `None` (a domain emrl
    /// cannot rebuild: `save` will refuse). The domain's bounds and actions must be
    /// the agent's.
    #[pyo3(signature = (env = None, params = None))]
    fn set_domain(
        &mut self,
        env: Option<&str>,
        params: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<()> {
        let table = table_of(params)?;
        let s = self.st();
        let Some(env) = env else {
            s.domain = None;
            return Ok(());
        };
        let spec = DomainSpec::from_table(env, &table).map_err(value_error)?;
        // R-MAX's optimism must cover the domain's rewards (cart-pole's are +1).
        let r_max = spec.info().reward_range[1];
        if let Some(short) =
            emrl::experiment::registry::optimism_shortfall(s.agent.as_ref(), Some(r_max))
        {
            return Err(PyValueError::new_err(format!("domain {env}: {short}")));
        }
        let built = spec.build().map_err(value_error)?;
        let b = built.bounds();
        let same = b.dim() == s.bounds.dim()
            && (0..b.dim()).all(|i| {
                let tol = 1e-9 * (1.0 + b.range(i).abs());
                (b.low[i] - s.bounds.low[i]).abs() <= tol
                    && (b.high[i] - s.bounds.high[i]).abs() <= tol
            });
        if !same || built.num_actions() != s.num_actions {
            return Err(PyValueError::new_err(format!(
                "domain {env}: state bounds {:?} .. {:?} and {} actions, but the agent was built for {:?} .. {:?} and {} actions",
                b.low, b.high, built.num_actions(), s.bounds.low, s.bounds.high, s.num_actions
            )));
        }
        s.domain = Some(spec);
        Ok(())
    }

    /// The domain recorded for `save`, as `(env, params)`, or `None`.
    #[getter]
    fn domain<'py>(&mut self, py: Python<'py>) -> PyResult<Option<(String, Bound<'py, PyAny>)>> {
        let Some(spec) = self.st().domain.clone() else {
            return Ok(None);
        };
        let mut v = serde_json::to_value(&spec).map_err(value_error)?;
        if let Some(o) = v.as_object_mut() {
            o.remove("env");
        }
        Ok(Some((
            spec.env_name().to_string(),
            json_to_py(py, &v.to_string())?,
        )))
    }

    /// Adds `episodes` trained with `seed` to the training record (`emrl.train` calls it).
    fn record_training(&mut self, episodes: usize, seed: u64) {
        let s = self.st();
        s.episodes += episodes;
        s.train_seed = seed;
    }

    /// Saves the agent in the format of `emrl train --save` (`emrl evaluate --agent`
    /// reads it). Needs the domain (`set_domain`; `emrl.train` records it for emrl's
    /// environments and Gymnasium's MountainCar-v0).
    fn save(&mut self, path: std::path::PathBuf) -> PyResult<()> {
        let s = self.st();
        if let Some(saved) = &s.saved {
            return saved.save(&path).map_err(saved_error);
        }
        let Some(domain) = s.domain.clone() else {
            return Err(PyValueError::new_err(format!(
                "cannot save {}: the file records the domain the agent was trained on, so that `emrl evaluate` can rebuild it, \
                 and this agent has none; train it with emrl.train on one of emrl's environments (emrl/...-v0) or Gymnasium's \
                 MountainCar-v0, or call set_domain(env, params)",
                path.display()
            )));
        };
        // online-em's table is saved resolved (preset and defaults written out), as the CLI does.
        let params = if s.method == "online-em" {
            let p = emrl::agent::online_em::OnlineEmParams::from_table(&s.params)
                .map_err(|e| PyValueError::new_err(e.to_string()))?;
            toml::Table::try_from(&p).map_err(value_error)?
        } else {
            s.params.clone()
        };
        let policy = s.policy.as_ref().map(|_| "uniform-random".to_string());
        let d = s.agent.diagnostics();
        let saved = SavedAgent::new(
            s.agent.as_ref(),
            params,
            domain,
            policy,
            TrainingInfo {
                episodes: s.episodes,
                seed: s.train_seed,
                total_steps: d.total_steps,
            },
        )
        .map_err(saved_error)?;
        saved.save(&path).map_err(saved_error)
    }

    fn __repr__(&mut self) -> String {
        let s = self.st();
        format!(
            "<emrl agent {} ({} dims, {} actions{}{})>",
            s.method,
            s.bounds.dim(),
            s.num_actions,
            if s.saved.is_some() { ", loaded" } else { "" },
            s.domain
                .as_ref()
                .map(|d| format!(", on {}", d.env_name()))
                .unwrap_or_default()
        )
    }
}

/// Loads a file written by `emrl train --save` or `Agent.save`: a read-only agent
/// whose Q values equal the trained agent's bit for bit.
#[pyfunction]
fn load(path: std::path::PathBuf) -> PyResult<PyAgent> {
    let saved = SavedAgent::load(&path).map_err(saved_error)?;
    let policy_agent = saved.policy_agent().map_err(saved_error)?;
    let (low, high) = saved.state_bounds();
    let (low, high) = (low.to_vec(), high.to_vec());
    let env = saved.build_env(0).map_err(saved_error)?;
    let num_actions = env.num_actions();
    let policy = saved
        .policy
        .as_ref()
        .map(|_| rng_from_seed(emrl_derive_seed(saved.training.seed, &["load".into()])));
    let dim = low.len();
    Ok(PyAgent {
        state: Mutex::new(AgentState {
            method: saved.method.clone(),
            params: saved.params.clone(),
            agent: Box::new(policy_agent),
            bounds: Bounds::new(low, high),
            num_actions,
            policy,
            domain: Some(saved.domain.clone()),
            episodes: saved.training.episodes,
            train_seed: saved.training.seed,
            saved: Some(saved),
            obs: Vec::with_capacity(dim),
            last_obs: Vec::with_capacity(dim),
        }),
    })
}

// ---------------------------------------------------------------------------
// Environments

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

// ---------------------------------------------------------------------------
// Experiments and helpers

/// `derive_seed(base, parts)`: emrl's seed derivation (parts are str or int).
#[pyfunction]
fn derive_seed(base: u64, parts: &Bound<'_, PyList>) -> PyResult<u64> {
    let mut strings = Vec::new();
    let mut ints = Vec::new();
    for p in parts.iter() {
        if let Ok(s) = p.extract::<String>() {
            strings.push(Some(s));
            ints.push(0);
        } else {
            let i: u64 = p.extract().map_err(|_| {
                PyTypeError::new_err("derive_seed: parts are str or non-negative int")
            })?;
            strings.push(None);
            ints.push(i);
        }
    }
    let parts: Vec<SeedPart<'_>> = strings
        .iter()
        .zip(&ints)
        .map(|(s, &i)| match s {
            Some(s) => SeedPart::Str(s),
            None => SeedPart::Int(i),
        })
        .collect();
    Ok(emrl_derive_seed(base, &parts))
}

/// Runs the shipped experiment `id` as `emrl reproduce ID` does (the same files under
/// `<out>/<id>/`, plots included) and returns its summary (`summary.json`) as a dict;
/// `id = "all"` runs every figure and writes `<out>/REPORT.md` too, and returns the
/// summaries by id.
#[pyfunction]
#[pyo3(signature = (id, trials = None, episodes = None, seed = None, jobs = None, out = "results".into(), quick = false))]
#[allow(clippy::too_many_arguments)]
fn reproduce<'py>(
    py: Python<'py>,
    id: &str,
    trials: Option<usize>,
    episodes: Option<usize>,
    seed: Option<u64>,
    jobs: Option<usize>,
    out: std::path::PathBuf,
    quick: bool,
) -> PyResult<Bound<'py, PyAny>> {
    if jobs == Some(0) {
        return Err(PyValueError::new_err(
            "jobs: found 0, allowed an integer >= 1",
        ));
    }
    if trials == Some(0) || episodes == Some(0) {
        return Err(PyValueError::new_err("trials and episodes must be >= 1"));
    }
    let opts = emrl::experiment::RunOptions {
        trials,
        episodes,
        seed,
        jobs,
        quick,
        out,
        progress: false,
    };
    let id = id.to_string();
    let text = py
        .allow_threads(move || -> Result<String, String> {
            if id == "all" {
                return reproduce_all(&opts);
            }
            let summary = reproduce_one(&id, &opts).map_err(|e| e.to_string())?;
            serde_json::to_string(&summary).map_err(|e| e.to_string())
        })
        .map_err(PyValueError::new_err)?;
    json_to_py(py, &text)
}

/// One shipped experiment, run and plotted as `emrl reproduce ID` does.
fn reproduce_one(
    id: &str,
    opts: &emrl::experiment::RunOptions,
) -> Result<emrl::experiment::Summary, emrl::experiment::ExperimentError> {
    let spec = emrl::experiment::spec::shipped_spec(id)?;
    let file = format!("experiments/{id}.toml");
    let setup = emrl::experiment::validate(&spec, &file)?;
    let outcome = emrl::experiment::run_experiment(&spec, &setup, opts)?;
    emrl::plot::plot_results(&outcome.dir)?;
    Ok(outcome.summary)
}

/// `reproduce all`: every figure in turn, `REPORT.md` rewritten after each (the
/// library's [`emrl::experiment::reproduce_all`], as the CLI); the summaries as one JSON
/// object by id. A failed experiment is listed in the report and, after the others have
/// run, is the error.
fn reproduce_all(opts: &emrl::experiment::RunOptions) -> Result<String, String> {
    use emrl::experiment::report::Entry;
    use emrl::experiment::{ExperimentError, ReproduceError};
    let all = emrl::experiment::reproduce_all(
        opts,
        false,
        |spec, _file| reproduce_one(&spec.id, opts),
        // another run is writing into the same folder: leave it alone
        |e| matches!(e, ExperimentError::Locked { .. }),
        |e| e,
    )
    .map_err(|e: ReproduceError<ExperimentError>| e.to_string())?;
    let failures: Vec<String> = all
        .failures()
        .iter()
        .map(|(id, e)| format!("{id}: {e}"))
        .collect();
    if !failures.is_empty() {
        return Err(format!(
            "{} experiment(s) failed (see {}): {}",
            failures.len(),
            opts.out.join("REPORT.md").display(),
            failures.join("; ")
        ));
    }
    let mut summaries = serde_json::Map::new();
    for e in &all.entries {
        if let Entry::Done(s) = e {
            summaries.insert(
                s.experiment.clone(),
                serde_json::to_value(s).map_err(|e| e.to_string())?,
            );
        }
    }
    serde_json::to_string(&summaries).map_err(|e| e.to_string())
}

/// For the overhead benchmark: `n` steps of `agent` at the fixed observation `obs`
/// (reward -1), called from Rust; the mean seconds per step (the agent's own cost).
#[pyfunction]
fn bench_agent_steps(agent: &Bound<'_, PyAgent>, obs: Vec<f64>, n: usize) -> PyResult<f64> {
    let mut guard = agent.borrow_mut();
    let s = guard.st();
    s.agent.begin_episode(&obs).map_err(agent_error)?;
    let t = std::time::Instant::now();
    for _ in 0..n {
        let a = s
            .agent
            .step(-1.0, &obs, false, false)
            .map_err(agent_error)?;
        std::hint::black_box(a);
    }
    Ok(t.elapsed().as_secs_f64() / n.max(1) as f64)
}

/// The ids of the shipped experiments (`reproduce` runs any of them).
#[pyfunction]
fn experiment_ids() -> Vec<String> {
    emrl::experiment::spec::shipped()
        .iter()
        .map(|(id, _)| id.to_string())
        .collect()
}

/// The env names of emrl's domains.
#[pyfunction]
fn env_names() -> Vec<&'static str> {
    emrl::env::ENV_NAMES.to_vec()
}

/// The parameter keys of the domain `name` (None for an unknown name).
#[pyfunction]
fn env_keys(name: &str) -> Option<Vec<&'static str>> {
    DomainSpec::keys(name).map(|k| k.to_vec())
}

#[pymodule]
fn _emrl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyAgent>()?;
    m.add_class::<PyEnv>()?;
    m.add_function(wrap_pyfunction!(load, m)?)?;
    m.add_function(wrap_pyfunction!(derive_seed, m)?)?;
    m.add_function(wrap_pyfunction!(reproduce, m)?)?;
    m.add_function(wrap_pyfunction!(experiment_ids, m)?)?;
    m.add_function(wrap_pyfunction!(bench_agent_steps, m)?)?;
    m.add_function(wrap_pyfunction!(env_names, m)?)?;
    m.add_function(wrap_pyfunction!(env_keys, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("saved_format_version", emrl::agent::saved::FORMAT_VERSION)?;
    Ok(())
}
