//! The method and domain registries: names in experiment files → agents and environments.
//!
//! [`build_agent`] turns `method` + its `[methods.params]` table into a boxed
//! [`Agent`]; [`setup`] turns an experiment's `[domain]` (+ `policy`) into the
//! factories the runner uses. A Rust user can bypass both and hand the runner
//! their own factories (see [`super::runner::Setup`]).

use super::runner::{AgentFactory, Setup, ValueReference};
use super::spec::{ExperimentError, ExperimentSpec, MethodEntry};
use crate::agent::random::{RandomAgent, RandomParams};
use crate::agent::Agent;
use crate::env::{Bounds, Environment};
use serde::de::DeserializeOwned;

/// Methods known to this registry.
pub const METHODS: &[&str] = &["random", "online-em", "lstd", "online-lspi"];

/// Deserialises a params table into a params struct; the error names the field.
fn params<P: DeserializeOwned>(method: &str, table: &toml::Table) -> Result<P, String> {
    toml::Value::Table(table.clone())
        .try_into::<P>()
        .map_err(|e| format!("[methods.params] of '{method}': {}", e.to_string().trim()))
}

/// Builds the agent `method` with `params` for an environment with `bounds` and `num_actions`.
pub fn build_agent(method: &str, table: &toml::Table, bounds: &Bounds, num_actions: usize, seed: u64)
    -> Result<Box<dyn Agent>, String> {
    match method {
        "random" => {
            let p: RandomParams = params(method, table)?;
            Ok(Box::new(RandomAgent::new(&p, bounds, num_actions, seed)))
        }
        "online-em" | "lstd" | "online-lspi" => {
            Err(format!("method '{method}' is not built into this version of emrl (its branch has not been merged)"))
        }
        other => {
            let hint = crate::params::did_you_mean(other, METHODS).map(|s| format!(" (did you mean '{s}'?)")).unwrap_or_default();
            Err(format!("unknown method '{other}'{hint}; known methods: {}", METHODS.join(", ")))
        }
    }
}

/// The factories, value reference and map data of an experiment's domain.
pub fn setup(spec: &ExperimentSpec, file: &str) -> Result<Setup, ExperimentError> {
    let bad = |field: &str, message: String| ExperimentError::Invalid { file: file.to_string(), field: field.to_string(), message };
    let _ = &spec.policy;
    let env = spec.domain.get("env").and_then(|v| v.as_str()).unwrap_or("");
    Err(bad("domain.env", format!("domain '{env}' is not built into this version of emrl (the domains branch has not been merged)")))
}

/// Checks an experiment fully before it runs: builds its domain once and every
/// method once, so a typo fails at load time with the file and field named.
pub fn validate(spec: &ExperimentSpec, file: &str) -> Result<Setup, ExperimentError> {
    let setup = setup(spec, file)?;
    let env = (setup.make_env)(0).map_err(|m| ExperimentError::Invalid { file: file.into(), field: "domain".into(), message: m })?;
    for (i, m) in spec.methods.iter().enumerate() {
        (setup.make_agent)(m, env.bounds(), env.num_actions(), 0)
            .map_err(|msg| ExperimentError::Invalid { file: file.into(), field: format!("methods[{i}]"), message: msg })?;
    }
    Ok(setup)
}

/// The default agent factory: [`build_agent`] on the entry's method and params.
pub fn agent_factory() -> AgentFactory {
    Box::new(|m: &MethodEntry, b: &Bounds, n: usize, seed: u64| build_agent(&m.method, &m.params, b, n, seed))
}

#[allow(dead_code)]
fn _types(_: &dyn Environment, _: ValueReference) {}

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
        let e = build_agent("random", &t, &b, 2, 1).err().unwrap();
        assert!(e.contains("epsilon"), "{e}");
        let e = build_agent("online-emm", &toml::Table::new(), &b, 2, 1).err().unwrap();
        assert!(e.contains("did you mean 'online-em'"), "{e}");
    }
}
