//! `Agent`: one of emrl's agents, built through the experiments' method registry
//! ([`emrl::experiment::build_agent`], so parameters get the same checks and
//! messages as an experiment file's `[methods.params]`), or one loaded from a saved
//! file (`load`); observations read from numpy arrays or sequences.

use crate::convert::{agent_error, json_to_py, saved_error, table_of, value_error};
use emrl::agent::saved::{SavedAgent, TrainingInfo};
use emrl::agent::{Agent, AgentError};
use emrl::env::{Bounds, DomainSpec};
use emrl::seed::{derive_seed as emrl_derive_seed, rng_from_seed, Rng};
use numpy::{PyArray1, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use rand::Rng as _;
use std::sync::Mutex;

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
pub(crate) fn load(path: std::path::PathBuf) -> PyResult<PyAgent> {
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

/// For the overhead benchmark: `n` steps of `agent` at the fixed observation `obs`
/// (reward -1), called from Rust; the mean seconds per step (the agent's own cost).
#[pyfunction]
pub(crate) fn bench_agent_steps(
    agent: &Bound<'_, PyAgent>,
    obs: Vec<f64>,
    n: usize,
) -> PyResult<f64> {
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
