//! The method and domain registries: names in experiment files → agents and environments.
//!
//! [`build_agent`] turns `method` + its `[methods.params]` table into a boxed
//! [`Agent`]; [`setup`] turns an experiment's `[domain]` (+ `policy`) into the
//! factories the runner uses. A Rust user can bypass both and hand the runner
//! their own factories (see [`super::Setup`]).

pub use super::errors::MethodError;
use super::setup::{AgentFactory, EnvFactory, Setup, ValueReference};
use super::spec::{ExperimentError, ExperimentSpec, Measure, MethodEntry};
use crate::agent::cluster_rmax::{ClusterRmaxAgent, ClusterRmaxParams};
use crate::agent::lstd::{LstdAgent, LstdParams};
use crate::agent::online_em::{OnlineEmAgent, OnlineEmParams};
use crate::agent::online_lspi::{OnlineLspiAgent, OnlineLspiParams};
use crate::agent::random::{RandomAgent, RandomParams};
use crate::agent::sarsa_lambda::{SarsaLambdaAgent, SarsaLambdaParams};
use crate::agent::Agent;
use crate::env::{Bounds, DomainSpec, Environment, UniformPolicy, ENV_NAMES};
use crate::params::ParamError;
use serde::de::DeserializeOwned;

/// Methods known to this registry.
pub const METHODS: &[&str] = &[
    "random",
    "online-em",
    "lstd",
    "online-lspi",
    "sarsa-lambda",
    "cluster-rmax",
];

/// Deserialises a params table into a params struct; the error names the field.
fn params<P: DeserializeOwned>(method: &str, table: &toml::Table) -> Result<P, MethodError> {
    crate::params::from_table(table).map_err(|error| MethodError::Table {
        method: method.to_string(),
        error,
    })
}

fn invalid(method: &str) -> impl FnOnce(ParamError) -> MethodError + '_ {
    move |error| MethodError::Invalid {
        method: method.to_string(),
        error,
    }
}

/// Builds the agent `method` with `params` for an environment with `bounds` and `num_actions`.
pub fn build_agent(
    method: &str,
    table: &toml::Table,
    bounds: &Bounds,
    num_actions: usize,
    seed: u64,
) -> Result<Box<dyn Agent>, MethodError> {
    match method {
        "random" => {
            let p: RandomParams = params(method, table)?;
            Ok(Box::new(RandomAgent::new(&p, bounds, num_actions, seed)))
        }
        "lstd" => {
            let p: LstdParams = params(method, table)?;
            Ok(Box::new(
                LstdAgent::new(&p, bounds, num_actions, seed).map_err(invalid(method))?,
            ))
        }
        "online-em" => {
            let p = OnlineEmParams::from_table(table).map_err(|error| MethodError::Table {
                method: method.to_string(),
                error,
            })?;
            Ok(Box::new(
                OnlineEmAgent::new(&p, bounds, num_actions, seed).map_err(invalid(method))?,
            ))
        }
        "online-lspi" => {
            let p: OnlineLspiParams = params(method, table)?;
            Ok(Box::new(
                OnlineLspiAgent::new(&p, bounds, num_actions, seed).map_err(invalid(method))?,
            ))
        }
        "sarsa-lambda" => {
            let p: SarsaLambdaParams = params(method, table)?;
            Ok(Box::new(
                SarsaLambdaAgent::new(&p, bounds, num_actions, seed).map_err(invalid(method))?,
            ))
        }
        "cluster-rmax" => {
            let p: ClusterRmaxParams = params(method, table)?;
            Ok(Box::new(
                ClusterRmaxAgent::new(&p, bounds, num_actions, seed).map_err(invalid(method))?,
            ))
        }
        other => Err(MethodError::Unknown {
            name: other.to_string(),
            suggestion: crate::params::did_you_mean(other, METHODS).map(str::to_owned),
            known: METHODS,
        }),
    }
}

/// Policies that can be folded into a domain for policy evaluation.
pub const POLICIES: &[&str] = &["uniform-random"];

/// The factories, value reference and map data of an experiment's domain.
/// `file` names the experiment file in errors; a relative path in the domain (a
/// robot map) is relative to the file's folder when the file exists on disk.
pub fn setup(spec: &ExperimentSpec, file: &str) -> Result<Setup, ExperimentError> {
    let bad = |field: &str, message: String| ExperimentError::Invalid {
        file: file.to_string(),
        field: field.to_string(),
        message,
    };
    let base = std::path::Path::new(file)
        .parent()
        .filter(|d| d.is_dir() && std::path::Path::new(file).is_file());
    let (domain, loaded) = DomainSpec::load_domain_table(&spec.domain, base)
        .map_err(|e| bad("domain", e.to_string()))?;
    let policy = match spec.policy.as_deref() {
        None => None,
        Some("uniform-random") => Some("uniform-random"),
        Some(other) => {
            return Err(bad(
                "policy",
                format!("found '{other}', allowed one of: {}", POLICIES.join(", ")),
            ))
        }
    };
    let reference = match &spec.measure {
        Measure::Rmse => {
            let values = policy
                .filter(|&p| p == "uniform-random")
                .and_then(|_| domain.uniform_random_values())
                .ok_or_else(|| {
                    bad(
                        "measure.kind",
                        format!(
                            "\"rmse\" needs the true value function: it is known for {} with policy = \"uniform-random\"",
                            envs_with_true_values()
                        ),
                    )
                })?;
            Some(ValueReference::from(values))
        }
        _ => None,
    };
    let inputs = loaded
        .inputs()
        .into_iter()
        .map(|(key, digest)| (format!("domain.{key}"), digest))
        .collect();
    let directions = domain.info().action_directions;
    let map = loaded.map_raster();
    if spec.policy_map.is_some() && policy.is_some() {
        return Err(bad(
            "policy_map",
            "a policy map needs a control experiment (no `policy`)".into(),
        ));
    }
    let make_env: EnvFactory = Box::new(move |seed: u64| {
        let env = loaded.build(seed);
        Ok(match policy {
            Some(_) => Box::new(UniformPolicy::new(env, seed)) as Box<dyn Environment>,
            None => env,
        })
    });
    Ok(Setup {
        make_env,
        make_agent: agent_factory(),
        reference,
        directions,
        map,
        inputs,
    })
}

/// The domains whose random policy's true values are known, as `env = "…"` (for
/// the RMSE measure's error), read from their defaults.
fn envs_with_true_values() -> String {
    let known: Vec<String> = ENV_NAMES
        .iter()
        .filter(|&&name| {
            DomainSpec::from_table(name, &toml::Table::new())
                .is_ok_and(|d| d.uniform_random_values().is_some())
        })
        .map(|name| format!("env = \"{name}\""))
        .collect();
    known.join(" or ")
}

/// Checks an experiment fully before it runs: builds its domain once and every
/// method once, so a typo fails at load time with the file and field named.
pub fn validate(spec: &ExperimentSpec, file: &str) -> Result<Setup, ExperimentError> {
    let setup = setup(spec, file)?;
    let env = (setup.make_env)(0).map_err(|e| ExperimentError::Invalid {
        file: file.into(),
        field: "domain".into(),
        message: e.to_string(),
    })?;
    if spec.policy_map.is_some() && env.bounds().dim() < 2 {
        return Err(ExperimentError::Invalid {
            file: file.into(),
            field: "policy_map".into(),
            message: format!(
                "a policy map spans the first two state dimensions; {} has {} (allowed: domains with 2 or more)",
                env.name(),
                env.bounds().dim()
            ),
        });
    }
    let r_max = DomainSpec::info_of_table(&spec.domain).map(|d| d.reward_range[1]);
    for (i, m) in spec.methods.iter().enumerate() {
        let invalid = |message: String| ExperimentError::Invalid {
            file: file.into(),
            field: format!("methods[{i}]"),
            message,
        };
        let agent = (setup.make_agent)(m, env.bounds(), env.num_actions(), 0)
            .map_err(|e| invalid(e.to_string()))?;
        if let Some(short) = optimism_shortfall(agent.as_ref(), r_max) {
            return Err(invalid(format!("{}: {short}", m.method)));
        }
    }
    Ok(setup)
}

/// Why an optimistic agent's value of unknown actions is too low for a domain whose
/// largest reward is `r_max` (R-MAX explores only when an unknown action is worth at
/// least `r_max / (1 − γ)`); `None` when it is not, or the agent is not optimistic.
pub fn optimism_shortfall(agent: &dyn Agent, r_max: Option<f64>) -> Option<String> {
    agent.optimism()?.shortfall(r_max?)
}

/// The default agent factory: [`build_agent`] on the entry's method and params.
pub fn agent_factory() -> AgentFactory {
    Box::new(|m: &MethodEntry, b: &Bounds, n: usize, seed: u64| {
        build_agent(&m.method, &m.params, b, n, seed)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_builds_random_and_names_bad_params_and_methods() {
        let b = Bounds::new(vec![0.0], vec![1.0]);
        let a = build_agent("random", &toml::Table::new(), &b, 2, 1).unwrap();
        assert_eq!(a.method(), "random");
        let mut t = toml::Table::new();
        t.insert("epsilon".into(), toml::Value::Float(0.1));
        let e = build_agent("random", &t, &b, 2, 1)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("epsilon"), "{e}");
        let e = build_agent("online-emm", &toml::Table::new(), &b, 2, 1)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("did you mean 'online-em'"), "{e}");
    }
}
