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

pub use super::learned::{ClusterState, LearnedState, LinearState, PlannerState, TileState};
use super::{argmax_first, Agent, AgentError, Diagnostics};
use crate::agent::cluster_rmax::{ClusterRmaxParams, PlannerReadout};
use crate::agent::online_em::{cluster_q, cluster_readout, OnlineEmParams, Readout};
use crate::agent::online_lspi::linear_q;
use crate::agent::sarsa_lambda::tile_q;
use crate::cluster::mixture::{Mixture, MixtureState};
use crate::env::{Bounds, DomainSpec, Environment, InputFile, LoadedDomain, UniformPolicy};
use crate::features::{RbfGrid, RbfGridParams, TileCoding, TileCodingParams};
use serde::{Deserialize, Serialize};
use std::path::Path;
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

    /// The JSON text (pretty-printed).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a saved agent serialises")
    }

    /// Writes the file (via a temporary file in the same folder and a rename). A
    /// destination that is a symbolic link, a FIFO, a device or a folder is refused:
    /// only a regular file or a new name is written.
    pub fn save(&self, path: &Path) -> Result<(), SavedError> {
        let file = path.display().to_string();
        crate::experiment::files::replace(path, (self.to_json() + "\n").as_bytes()).map_err(|e| {
            match e {
                crate::experiment::ExperimentError::NotRegular { kind, .. } => SavedError::Io {
                    file,
                    message: format!(
                        "is {kind}; a saved agent is written only to a regular file or a new \
                         name, never through a link or into a special file: remove it, or \
                         choose another name"
                    ),
                },
                crate::experiment::ExperimentError::Io { cause, .. } => SavedError::Io {
                    file,
                    message: cause.to_string(),
                },
                e => SavedError::Io {
                    file,
                    message: e.to_string(),
                },
            }
        })
    }

    /// Reads and checks a file.
    pub fn load(path: &Path) -> Result<SavedAgent, SavedError> {
        let file = path.display().to_string();
        let text = read_capped(path, MAX_SAVED_BYTES).map_err(|message| SavedError::Io {
            file: file.clone(),
            message: format!("cannot read the saved agent: {message}"),
        })?;
        SavedAgent::from_json(&file, &text)
    }

    /// Parses and checks JSON text; `file` names the source in errors.
    pub fn from_json(file: &str, text: &str) -> Result<SavedAgent, SavedError> {
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| SavedError::Corrupt {
                file: file.into(),
                message: e.to_string(),
            })?;
        let obj = value
            .as_object()
            .ok_or_else(|| field(file, "(top level)", json_kind(&value), "a JSON object"))?;
        // The header first: a file of another format or version is named as such,
        // whatever the rest of its layout.
        match obj.get("format") {
            Some(serde_json::Value::String(s)) if s == FORMAT => {}
            Some(v) => {
                return Err(field(
                    file,
                    "format",
                    v,
                    format!("\"{FORMAT}\" (a file written by emrl train --save)"),
                ))
            }
            None => {
                return Err(field(
                    file,
                    "format",
                    "nothing",
                    format!("\"{FORMAT}\" (a file written by emrl train --save)"),
                ))
            }
        }
        match obj.get("format_version") {
            Some(v) if v.as_u64() == Some(FORMAT_VERSION) => {}
            Some(v) => {
                let ver = obj
                    .get("emrl_version")
                    .and_then(|v| v.as_str())
                    .unwrap_or("unknown");
                return Err(field(
                    file,
                    "format_version",
                    format!("{v} (written by emrl {ver})"),
                    format!("{FORMAT_VERSION} (this is emrl {}); re-train and save the agent with this version", env!("CARGO_PKG_VERSION")),
                ));
            }
            None => {
                return Err(field(
                    file,
                    "format_version",
                    "nothing",
                    FORMAT_VERSION.to_string(),
                ))
            }
        }
        let method = obj
            .get("method")
            .and_then(|m| m.as_str())
            .unwrap_or_default()
            .to_string();
        let Some(&(_, kind)) = SAVEABLE.iter().find(|(m, _)| *m == method) else {
            let found = obj
                .get("method")
                .map_or("nothing".to_string(), |v| v.to_string());
            let names: Vec<&str> = SAVEABLE.iter().map(|(m, _)| *m).collect();
            return Err(field(
                file,
                "method",
                found,
                format!("one of: {}", names.join(", ")),
            ));
        };
        // A key missing or unknown at the top level is the file's own error (serde's
        // path is then the root): name the key.
        let top = FIELDS
            .iter()
            .find(|k| !obj.contains_key(**k) && !OPTIONAL.contains(k))
            .map(|k| (k.to_string(), format!("missing field `{k}`")))
            .or_else(|| {
                obj.keys().find(|k| !FIELDS.contains(&k.as_str())).map(|k| {
                    let known: Vec<String> = FIELDS.iter().map(|f| format!("`{f}`")).collect();
                    let found =
                        format!("unknown field `{k}`, expected one of {}", known.join(", "));
                    (k.clone(), found)
                })
            });
        let located = top.or_else(|| locate_error(obj));
        let mut saved: SavedAgent = serde_path_to_error::deserialize(value).map_err(|e| {
            let (f, msg) = located.unwrap_or_else(|| {
                let path = e.path().to_string();
                let f = if path == "." { "(layout)".into() } else { path };
                (f, e.into_inner().to_string())
            });
            field(file, &f, msg, "the layout of format version 1")
        })?;
        if saved.state.kind() != kind {
            return Err(field(
                file,
                "state.kind",
                saved.state.kind(),
                format!("\"{kind}\" (the state of method '{method}')"),
            ));
        }
        saved.source = file.to_string();
        // Rebuilding checks every length and number.
        let policy = saved.policy_agent()?;
        saved.check_domain(&policy)?;
        Ok(saved)
    }

    /// Checks that the file's domain is the one the agent was trained on: the
    /// same number of actions and the same state bounds (a file whose `domain` was
    /// swapped for another would otherwise evaluate silently).
    fn check_domain(&self, policy: &SavedPolicy) -> Result<(), SavedError> {
        // Actions and bounds first (a swapped domain is named as such), then its files.
        let loaded = self.load_domain_unchecked()?;
        let env = self.fold_policy(loaded.build(0), 0)?;
        let (low, high) = self.state_bounds();
        if env.num_actions() != policy.num_actions {
            return Err(field(
                &self.source,
                "domain",
                format!("{} with {} actions", env.name(), env.num_actions()),
                format!(
                    "the domain the agent was trained on ({} actions, as its state)",
                    policy.num_actions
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

    /// The read-only agent that gives the saved Q values.
    pub fn policy_agent(&self) -> Result<SavedPolicy, SavedError> {
        let file = self.source.as_str();
        let bounds = |lo: &[f64], hi: &[f64]| -> Result<Bounds, SavedError> {
            if lo.len() != hi.len() || lo.is_empty() {
                return Err(field(
                    file,
                    "state.bounds_high",
                    format!("{} numbers", hi.len()),
                    format!("{} numbers (as bounds_low)", lo.len()),
                ));
            }
            if lo
                .iter()
                .zip(hi)
                .any(|(l, h)| !(l.is_finite() && h.is_finite() && h > l))
            {
                return Err(field(
                    file,
                    "state.bounds_low",
                    format!("{lo:?} / {hi:?}"),
                    "finite bounds with high > low",
                ));
            }
            Ok(Bounds::new(lo.to_vec(), hi.to_vec()))
        };
        let q = match &self.state {
            LearnedState::Clusters(c) => {
                let b = bounds(&c.bounds_low, &c.bounds_high)?;
                let params = OnlineEmParams::from_saved_table(&self.params)
                    .map_err(|e| field(file, "params", e, "the parameters of online-em"))?;
                let checked = params
                    .check(&b, c.num_actions)
                    .map_err(|e| field(file, &format!("params.{}", e.field), e.found, e.allowed))?;
                let mix = Mixture::from_state(checked.mixture().clone(), c.mixture.clone())
                    .map_err(|e| {
                        field(
                            file,
                            &format!("state.mixture.{}", e.field),
                            e.found,
                            e.allowed,
                        )
                    })?;
                let k = mix.len();
                if c.weights.len() != k {
                    return Err(field(
                        file,
                        "state.weights",
                        format!("{} numbers", c.weights.len()),
                        format!("{k} numbers (one per cluster)"),
                    ));
                }
                if let Some(x) = c.weights.iter().find(|x| !x.is_finite()) {
                    return Err(field(file, "state.weights", x, "finite numbers"));
                }
                if c.departures.len() != k {
                    return Err(field(
                        file,
                        "state.departures",
                        format!("{} numbers", c.departures.len()),
                        format!("{k} numbers (one per cluster)"),
                    ));
                }
                match checked.readout().readout() {
                    Readout::Kernel => SavedQ::Clusters {
                        mix: Box::new(mix),
                        w: c.weights.clone(),
                    },
                    Readout::Normalised | Readout::Optimistic => {
                        let cv = c.cluster_values.as_ref().ok_or_else(|| {
                            field(
                                file,
                                "state.cluster_values",
                                "nothing",
                                format!("{k} numbers (the readout on cluster values needs them)"),
                            )
                        })?;
                        if cv.len() != k {
                            return Err(field(
                                file,
                                "state.cluster_values",
                                format!("{} numbers", cv.len()),
                                format!("{k} numbers (one per cluster)"),
                            ));
                        }
                        if let Some(x) = cv.iter().find(|x| !x.is_finite()) {
                            return Err(field(file, "state.cluster_values", x, "finite numbers"));
                        }
                        SavedQ::ValueClusters {
                            mix: Box::new(mix),
                            c: cv.clone(),
                            readout: *checked.readout(),
                        }
                    }
                }
            }
            LearnedState::Linear(l) => {
                let b = bounds(&l.bounds_low, &l.bounds_high)?;
                // The parameter table, checked as the trained agent's was (unknown keys
                // and bad values refused), though only the grid of the state is used.
                let checked = if self.method == "lstd" {
                    crate::params::from_table::<crate::agent::LstdParams>(&self.params)
                        .map_err(|e| field(file, "params", e, "the parameters of lstd"))?
                        .check(&b, l.num_actions)
                        .map(drop)
                } else {
                    crate::params::from_table::<crate::agent::OnlineLspiParams>(&self.params)
                        .map_err(|e| field(file, "params", e, "the parameters of online-lspi"))?
                        .check(&b, l.num_actions)
                        .map(drop)
                };
                checked
                    .map_err(|e| field(file, &format!("params.{}", e.field), e.found, e.allowed))?;
                let grid = RbfGrid::new(&l.rbf, &b, l.num_actions).map_err(|e| {
                    field(file, &format!("state.rbf.{}", e.field), e.found, e.allowed)
                })?;
                if l.theta.len() != grid.num_features() {
                    return Err(field(
                        file,
                        "state.theta",
                        format!("{} numbers", l.theta.len()),
                        format!("{} numbers (the grid's features)", grid.num_features()),
                    ));
                }
                if let Some(x) = l.theta.iter().find(|x| !x.is_finite()) {
                    return Err(field(file, "state.theta", x, "finite numbers"));
                }
                SavedQ::Linear {
                    grid,
                    theta: l.theta.clone(),
                }
            }
            LearnedState::Tiles(l) => {
                let b = bounds(&l.bounds_low, &l.bounds_high)?;
                crate::params::from_table::<crate::agent::SarsaLambdaParams>(&self.params)
                    .map_err(|e| field(file, "params", e, "the parameters of sarsa-lambda"))?
                    .check(&b, l.num_actions)
                    .map_err(|e| field(file, &format!("params.{}", e.field), e.found, e.allowed))?;
                let coding = TileCoding::new(&l.tiles, &b, l.num_actions).map_err(|e| {
                    field(
                        file,
                        &format!("state.tiles.{}", e.field),
                        e.found,
                        e.allowed,
                    )
                })?;
                if l.weights.len() != coding.num_features() {
                    return Err(field(
                        file,
                        "state.weights",
                        format!("{} numbers", l.weights.len()),
                        format!(
                            "{} numbers (the tile coding's features)",
                            coding.num_features()
                        ),
                    ));
                }
                if let Some(x) = l.weights.iter().find(|x| !x.is_finite()) {
                    return Err(field(file, "state.weights", x, "finite numbers"));
                }
                SavedQ::Tiles {
                    coding,
                    w: l.weights.clone(),
                }
            }
            LearnedState::Planner(p) => {
                let b = bounds(&p.bounds_low, &p.bounds_high)?;
                let params: ClusterRmaxParams = toml::Value::Table(self.params.clone())
                    .try_into()
                    .map_err(|e| field(file, "params", e, "the parameters of cluster-rmax"))?;
                let checked = params
                    .check(&b, p.num_actions)
                    .map_err(|e| field(file, &format!("params.{}", e.field), e.found, e.allowed))?;
                let readout = PlannerReadout::new(
                    checked,
                    p.centres.clone(),
                    p.q.clone(),
                    p.known.clone(),
                )
                .map_err(|e| field(file, &format!("state.{}", e.field), e.found, e.allowed))?;
                SavedQ::Planner(Box::new(readout))
            }
        };
        let (dim, num_actions) = match &q {
            SavedQ::Clusters { mix, .. } | SavedQ::ValueClusters { mix, .. } => {
                (mix.dim(), mix.num_actions())
            }
            SavedQ::Linear { grid, .. } => (grid.dim(), grid.num_actions()),
            SavedQ::Tiles { coding, .. } => (coding.dim(), coding.num_actions()),
            SavedQ::Planner(r) => (r.dim(), r.num_actions()),
        };
        Ok(SavedPolicy {
            method: self.method.clone(),
            q,
            dim,
            num_actions,
            in_episode: false,
            total_steps: 0,
            episode: 0,
            step_in_episode: 0,
        })
    }
}

/// The keys of a saved-agent file, and those of them that may be left out.
const FIELDS: &[&str] = &[
    "format",
    "format_version",
    "emrl_version",
    "method",
    "params",
    "domain",
    "policy",
    "training",
    "state",
    "inputs",
];
const OPTIONAL: &[&str] = &["policy", "inputs"];

/// The largest saved-agent file read (bytes): a device such as `/dev/zero` is refused.
pub const MAX_SAVED_BYTES: u64 = 256 << 20;

/// Reads a UTF-8 text file of at most `max` bytes ([`crate::input::read_regular`]).
fn read_capped(path: &Path, max: u64) -> Result<String, String> {
    let bytes = crate::input::read_regular(path, max).map_err(|e| e.to_string())?;
    String::from_utf8(bytes).map_err(|e| format!("not UTF-8 text: {e}"))
}

/// The field at fault when the file does not deserialize: each part is tried on
/// its own (the state's main parts too), so a wrong type is named by its field.
fn locate_error(obj: &serde_json::Map<String, serde_json::Value>) -> Option<(String, String)> {
    fn try_as<T: serde::de::DeserializeOwned>(
        name: &str,
        v: Option<&serde_json::Value>,
    ) -> Option<(String, String)> {
        let v = v?;
        serde_json::from_value::<T>(v.clone())
            .err()
            .map(|e| (name.to_string(), e.to_string()))
    }
    let state = obj.get("state");
    let part = |k: &str| state.and_then(|s| s.get(k));
    try_as::<toml::Table>("params", obj.get("params"))
        .or_else(|| try_as::<DomainSpec>("domain", obj.get("domain")))
        .or_else(|| try_as::<Option<String>>("policy", obj.get("policy")))
        .or_else(|| try_as::<TrainingInfo>("training", obj.get("training")))
        .or_else(|| try_as::<Vec<InputFile>>("inputs", obj.get("inputs")))
        .or_else(|| try_as::<MixtureState>("state.mixture", part("mixture")))
        .or_else(|| try_as::<Vec<f64>>("state.weights", part("weights")))
        .or_else(|| try_as::<Vec<u64>>("state.departures", part("departures")))
        .or_else(|| try_as::<Vec<f64>>("state.theta", part("theta")))
        .or_else(|| try_as::<RbfGridParams>("state.rbf", part("rbf")))
        .or_else(|| try_as::<TileCodingParams>("state.tiles", part("tiles")))
        .or_else(|| try_as::<Vec<f64>>("state.centres", part("centres")))
        .or_else(|| try_as::<Vec<f64>>("state.q", part("q")))
        .or_else(|| try_as::<Vec<bool>>("state.known", part("known")))
        .or_else(|| try_as::<Vec<f64>>("state.bounds_low", part("bounds_low")))
        .or_else(|| try_as::<Vec<f64>>("state.bounds_high", part("bounds_high")))
        .or_else(|| try_as::<usize>("state.num_actions", part("num_actions")))
        .or_else(|| try_as::<LearnedState>("state", state))
}

fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

#[derive(Debug, Clone)]
enum SavedQ {
    Clusters {
        mix: Box<Mixture>,
        w: Vec<f64>,
    },
    /// A readout on the clusters' values (normalised or optimistic).
    ValueClusters {
        mix: Box<Mixture>,
        c: Vec<f64>,
        readout: crate::agent::online_em::ReadoutConfig,
    },
    Linear {
        grid: RbfGrid,
        theta: Vec<f64>,
    },
    Tiles {
        coding: TileCoding,
        w: Vec<f64>,
    },
    Planner(Box<PlannerReadout>),
}

/// A loaded agent: the saved Q function, acting greedily (ties to the lowest
/// action); learning is disabled (rewards are checked, then ignored).
#[derive(Debug, Clone)]
pub struct SavedPolicy {
    method: String,
    q: SavedQ,
    dim: usize,
    num_actions: usize,
    in_episode: bool,
    total_steps: u64,
    episode: usize,
    step_in_episode: usize,
}

impl SavedPolicy {
    fn check_obs(&self, obs: &[f64]) -> Result<(), AgentError> {
        crate::agent::check_observation(obs, self.dim, self.episode, self.step_in_episode)
    }
    fn non_finite(&self, quantity: &str) -> AgentError {
        AgentError::non_finite(quantity, self.episode, self.step_in_episode)
    }
    fn act(&self, obs: &[f64]) -> Result<usize, AgentError> {
        let mut q = vec![0.0; self.num_actions];
        self.q_values(obs, &mut q);
        if q.iter().any(|x| !x.is_finite()) {
            return Err(self.non_finite("Q"));
        }
        Ok(argmax_first(&q))
    }
}

impl Agent for SavedPolicy {
    fn method(&self) -> &str {
        &self.method
    }
    fn begin_episode(&mut self, observation: &[f64]) -> Result<usize, AgentError> {
        if self.in_episode {
            self.episode += 1;
            self.in_episode = false;
        }
        self.step_in_episode = 0;
        self.check_obs(observation)?;
        self.in_episode = true;
        self.act(observation)
    }
    fn step(
        &mut self,
        reward: f64,
        observation: &[f64],
        terminated: bool,
        truncated: bool,
    ) -> Result<Option<usize>, AgentError> {
        if !self.in_episode {
            return Err(AgentError::NotInEpisode);
        }
        self.step_in_episode += 1;
        self.total_steps += 1;
        if !reward.is_finite() {
            return Err(self.non_finite("reward"));
        }
        if terminated || truncated {
            self.in_episode = false;
            self.episode += 1;
            return Ok(None);
        }
        self.check_obs(observation)?;
        self.act(observation).map(Some)
    }
    fn q_values(&self, observation: &[f64], out: &mut [f64]) {
        if observation.len() != self.dim {
            out.iter_mut().for_each(|x| *x = f64::NAN);
            return;
        }
        match &self.q {
            SavedQ::Clusters { mix, w } => cluster_q(mix, w, self.num_actions, observation, out),
            SavedQ::ValueClusters { mix, c, readout } => cluster_readout(
                mix,
                &[],
                c,
                readout,
                self.num_actions,
                observation,
                out,
                None,
            ),
            SavedQ::Linear { grid, theta } => linear_q(grid, theta, observation, out),
            SavedQ::Tiles { coding, w } => tile_q(coding, w, observation, out),
            SavedQ::Planner(r) => r.q_values(observation, out),
        }
    }
    fn num_actions(&self) -> usize {
        self.num_actions
    }
    fn diagnostics(&self) -> Diagnostics {
        let basis_size = match &self.q {
            SavedQ::Clusters { mix, .. } | SavedQ::ValueClusters { mix, .. } => mix.len(),
            SavedQ::Linear { grid, .. } => grid.num_features(),
            SavedQ::Tiles { coding, .. } => coding.num_features(),
            SavedQ::Planner(r) => r.len(),
        };
        Diagnostics {
            basis_size,
            total_steps: self.total_steps,
            ..Default::default()
        }
    }
}
