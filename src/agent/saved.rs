//! Saved agents: a JSON file holding what a trained agent needs to give its Q values
//! again, bit for bit (`emrl train --save`, `emrl evaluate`, `emrl policy-map`).
//!
//! A [`SavedAgent`] holds a format version, the emrl version, the method and its
//! parameter table, the domain spec (so the environment can be rebuilt), the
//! training's episodes and seed, and the learned state ([`LearnedState`]): for
//! `online-em` every number of the mixture (μ, Σ and its Cholesky factor, ρ, π,
//! counts, the stepwise statistics), the departures `n_j` and the weights `w` of
//! Eq. 24; for `lstd` / `online-lspi` the RBF grid's parameters, the bounds and
//! θ / w; for `sarsa-lambda` the tile coding's parameters, the bounds and the weights
//! w; for `cluster-rmax` the bounds, the centres, the planned Q(c, a) and which pairs
//! are known. Floats round-trip exactly (serde_json with `float_roundtrip`).
//!
//! Loading gives a [`SavedPolicy`]: a read-only agent implementing [`Agent`] whose
//! Q values are computed by the same code as the trained agent's (so they agree
//! exactly) and whose learning is disabled: it acts greedily (ties to the lowest
//! action). Continuing training from a file is not supported (the transition
//! statistics and the solvers' factorisations are not saved).
//!
//! Errors name the file, the field, what was found and what is expected.

//!
//! The parts: `file` writes and reads the JSON file, `rebuild` rebuilds the Q
//! function from each kind of state, `policy` is the loaded agent.

mod file;
mod policy;
mod rebuild;

pub use super::learned::{ClusterState, LearnedState, LinearState, PlannerState, TileState};
pub use file::MAX_SAVED_BYTES;
pub use policy::SavedPolicy;

use super::Agent;
use crate::env::{DomainSpec, Environment, InputFile, LoadedDomain, UniformPolicy};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The `format` string of a saved-agent file.
pub const FORMAT: &str = "emrl-agent";
/// The layout version this build writes and reads.
pub const FORMAT_VERSION: u64 = 1;

/// Errors reading, checking or writing a saved agent.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SavedError {
    #[error("{file}: {message}")]
    Io { file: String, message: String },
    #[error("{file}: not a valid JSON file: {message}")]
    Corrupt { file: String, message: String },
    #[error("{file}: field '{field}': found {found}, expected {expected}")]
    Field {
        file: String,
        field: String,
        found: String,
        expected: String,
    },
    /// A file the domain reads (a robot map's YAML or image) is not the one the
    /// agent was trained on.
    #[error("{file}: the {role} {} (domain.{param}) {}; restore the file the agent was trained on, or train the agent again on this one", path.escape_debug(), changed_how(path, trained))]
    InputChanged {
        file: String,
        param: String,
        role: String,
        /// The file read now.
        path: String,
        /// The file the agent was trained on.
        trained: String,
    },
    #[error(
        "cannot save a '{method}' agent: only online-em, lstd, online-lspi, sarsa-lambda and cluster-rmax agents can be saved"
    )]
    NotSaveable { method: String },
}

/// How a domain's file differs from the one of training, for [`SavedError::InputChanged`].
fn changed_how(path: &str, trained: &str) -> String {
    if path == trained {
        "has changed since the agent was trained (its SHA-256 differs from the one recorded)".into()
    } else {
        format!(
            "is not the file the agent was trained on ({}, whose content differs)",
            trained.escape_debug()
        )
    }
}

fn field(
    file: &str,
    field: &str,
    found: impl std::fmt::Display,
    expected: impl Into<String>,
) -> SavedError {
    SavedError::Field {
        file: file.into(),
        field: field.into(),
        found: found.to_string(),
        expected: expected.into(),
    }
}

/// How the agent was trained (for the record; `evaluate` does not need it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingInfo {
    pub episodes: usize,
    pub seed: u64,
    pub total_steps: u64,
}

/// The methods that can be saved, and the kind of state each saves.
pub const SAVEABLE: &[(&str, &str)] = &[
    ("online-em", "clusters"),
    ("lstd", "linear"),
    ("online-lspi", "linear"),
    ("sarsa-lambda", "tiles"),
    ("cluster-rmax", "planner"),
];

/// A saved agent (the JSON file's content).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SavedAgent {
    pub format: String,
    pub format_version: u64,
    pub emrl_version: String,
    pub method: String,
    /// The method's parameter table (as given to the method registry).
    pub params: toml::Table,
    /// The domain spec (`env` and its parameters).
    pub domain: DomainSpec,
    /// A policy folded into the domain for policy evaluation (`uniform-random`), if any.
    #[serde(default)]
    pub policy: Option<String>,
    pub training: TrainingInfo,
    pub state: LearnedState,
    /// The files the domain read when the agent was trained (a robot map's YAML and
    /// image: absolute path and SHA-256); a domain whose files differ now is refused
    /// when the agent is loaded. Empty for a domain that reads no files, and in files
    /// saved before emrl recorded them (their files are not checked).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub inputs: Vec<InputFile>,
    /// Where the agent was read from (for errors; not part of the file).
    #[serde(skip)]
    pub source: String,
}

impl SavedAgent {
    /// Wraps a trained agent. Fails for an agent that cannot be saved. The domain's
    /// file paths are made absolute and its files read again for their digests
    /// ([`SavedAgent::inputs`]); a caller that read them before training sets
    /// `inputs` to what it read then.
    pub fn new(
        agent: &dyn Agent,
        params: toml::Table,
        mut domain: DomainSpec,
        policy: Option<String>,
        training: TrainingInfo,
    ) -> Result<SavedAgent, SavedError> {
        let state = agent.saved_state().ok_or_else(|| SavedError::NotSaveable {
            method: agent.method().to_string(),
        })?;
        domain.make_paths_absolute();
        let inputs = domain
            .load(None)
            .map_err(|e| {
                field(
                    "(unsaved agent)",
                    "domain",
                    e,
                    "a domain this build can make",
                )
            })?
            .input_files();
        Ok(SavedAgent {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            emrl_version: env!("CARGO_PKG_VERSION").into(),
            method: agent.method().to_string(),
            params,
            domain,
            policy,
            training,
            state,
            inputs,
            source: "(unsaved agent)".into(),
        })
    }

    /// As [`SavedAgent::new`], with the method's parameters as their serde struct.
    pub fn with_params<P: Serialize>(
        agent: &dyn Agent,
        params: &P,
        domain: DomainSpec,
        policy: Option<String>,
        training: TrainingInfo,
    ) -> Result<SavedAgent, SavedError> {
        let table = match toml::Value::try_from(params) {
            Ok(toml::Value::Table(t)) => t,
            other => {
                return Err(SavedError::Field {
                    file: "(unsaved agent)".into(),
                    field: "params".into(),
                    found: format!("{other:?}"),
                    expected: "a parameter table".into(),
                })
            }
        };
        SavedAgent::new(agent, table, domain, policy, training)
    }

    /// The read-only agent of a file that must hold `method` (the error names the
    /// file, the `method` field, what it holds and what was expected).
    pub fn policy_agent_for(&self, method: &str) -> Result<SavedPolicy, SavedError> {
        if self.method != method {
            return Err(field(
                &self.source,
                "method",
                format!("'{}'", self.method),
                format!("'{method}'"),
            ));
        }
        self.policy_agent()
    }

    /// Checks that the file's domain is the one the agent was trained on: the
    /// same number of actions and the same state bounds (a file whose `domain` was
    /// swapped for another would otherwise evaluate silently).
    fn check_domain(&self, policy: &SavedPolicy) -> Result<(), SavedError> {
        // Actions and bounds first (a swapped domain is named as such), then its files.
        let loaded = self.load_domain_unchecked()?;
        let env = self.fold_policy(loaded.build(0), 0)?;
        let (low, high) = self.state_bounds();
        if env.num_actions() != policy.num_actions() {
            return Err(field(
                &self.source,
                "domain",
                format!("{} with {} actions", env.name(), env.num_actions()),
                format!(
                    "the domain the agent was trained on ({} actions, as its state)",
                    policy.num_actions()
                ),
            ));
        }
        let b = env.bounds();
        let close = |a: &[f64], e: &[f64]| {
            a.len() == e.len()
                && a.iter()
                    .zip(e)
                    .enumerate()
                    .all(|(d, (x, y))| (x - y).abs() <= 1e-9 * (1.0 + b.range(d).abs()))
        };
        if !(close(low, &b.low) && close(high, &b.high)) {
            return Err(field(
                &self.source,
                "domain",
                format!(
                    "{} with state bounds {:?} .. {:?}",
                    env.name(),
                    b.low,
                    b.high
                ),
                format!("the domain the agent was trained on (state bounds {low:?} .. {high:?})"),
            ));
        }
        self.check_inputs(loaded.as_ref())
    }

    /// The state bounds `(low, high)` the agent was built for (as its state holds them).
    pub fn state_bounds(&self) -> (&[f64], &[f64]) {
        match &self.state {
            LearnedState::Clusters(c) => (&c.bounds_low, &c.bounds_high),
            LearnedState::Linear(l) => (&l.bounds_low, &l.bounds_high),
            LearnedState::Tiles(t) => (&t.bounds_low, &t.bounds_high),
            LearnedState::Planner(p) => (&p.bounds_low, &p.bounds_high),
        }
    }

    /// Rebuilds the environment the agent was trained on (the folded policy included),
    /// its random stream seeded with `seed`.
    /// The domain's files are checked against those of training ([`SavedAgent::inputs`]).
    pub fn build_env(&self, seed: u64) -> Result<Box<dyn Environment>, SavedError> {
        self.fold_policy(self.load_domain()?.build(0), seed)
    }

    /// `env` with the saved policy folded in (its stream seeded with `seed`).
    fn fold_policy(
        &self,
        env: Box<dyn Environment>,
        seed: u64,
    ) -> Result<Box<dyn Environment>, SavedError> {
        Ok(match self.policy.as_deref() {
            None => env,
            Some("uniform-random") => Box::new(UniformPolicy::new(env, seed)),
            Some(other) => {
                return Err(field(
                    &self.source,
                    "policy",
                    other,
                    "\"uniform-random\" or none",
                ))
            }
        })
    }

    /// Loads the domain (its files read) and checks that its files are those the
    /// agent was trained on, by SHA-256 ([`SavedAgent::inputs`]; nothing to check
    /// in a file that recorded none).
    pub fn load_domain(&self) -> Result<std::sync::Arc<dyn LoadedDomain>, SavedError> {
        let loaded = self.load_domain_unchecked()?;
        self.check_inputs(loaded.as_ref())?;
        Ok(loaded)
    }

    fn load_domain_unchecked(&self) -> Result<std::sync::Arc<dyn LoadedDomain>, SavedError> {
        self.domain
            .load(None)
            .map_err(|e| field(&self.source, "domain", e, "a domain this build can make"))
    }

    /// The files `loaded` read against those recorded at training ([`SavedAgent::inputs`]).
    fn check_inputs(&self, loaded: &dyn LoadedDomain) -> Result<(), SavedError> {
        let now = loaded.input_files();
        for trained in &self.inputs {
            let read = now
                .iter()
                .find(|f| f.param == trained.param && f.role == trained.role);
            match read {
                Some(f) if f.sha256 == trained.sha256 => {}
                Some(f) => {
                    return Err(SavedError::InputChanged {
                        file: self.source.clone(),
                        param: trained.param.clone(),
                        role: trained.role.clone(),
                        path: f.path.clone(),
                        trained: trained.path.clone(),
                    })
                }
                None => {
                    return Err(field(
                        &self.source,
                        "domain",
                        format!(
                            "{}, which reads no {}",
                            self.domain.env_name(),
                            trained.role
                        ),
                        format!(
                            "the domain the agent was trained on (its {} {})",
                            trained.role,
                            trained.path.escape_debug()
                        ),
                    ))
                }
            }
        }
        Ok(())
    }

    /// Whether the domain reads files that this saved agent has no digests of (a
    /// file saved before emrl recorded them): they are not checked.
    pub fn inputs_unchecked(&self) -> bool {
        self.inputs.is_empty()
            && self
                .domain
                .load(None)
                .is_ok_and(|d| !d.input_files().is_empty())
    }
}
