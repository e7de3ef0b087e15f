//! What the runner needs to run an experiment ([`Setup`]): the factories of a trial's
//! environment and agent, and the domain's extras (value reference, action directions,
//! map). The registry makes one from an experiment file; a Rust user may make their own.

use super::errors::MethodError;
use super::spec::MethodEntry;
use crate::agent::Agent;
pub use crate::env::MapRaster;
use crate::env::{Bounds, DomainError, Environment, TrueValues};
use std::collections::BTreeMap;

/// The true values at reference states, for the RMSE measure.
#[derive(Debug, Clone, PartialEq)]
pub struct ValueReference {
    pub states: Vec<Vec<f64>>,
    pub values: Vec<f64>,
}

impl From<TrueValues> for ValueReference {
    fn from(t: TrueValues) -> Self {
        ValueReference {
            states: t.states,
            values: t.values,
        }
    }
}

impl ValueReference {
    /// RMSE of `V(s) = Q(s, 0)` against the reference.
    pub fn rmse(&self, agent: &dyn Agent, q: &mut [f64]) -> f64 {
        let mut sum = 0.0;
        for (s, v) in self.states.iter().zip(&self.values) {
            agent.q_values(s, q);
            sum += (q[0] - v).powi(2);
        }
        (sum / self.states.len().max(1) as f64).sqrt()
    }
}

/// Builds a trial's environment from its seed.
pub type EnvFactory = Box<dyn Fn(u64) -> Result<Box<dyn Environment>, DomainError> + Send + Sync>;
/// Builds a trial's agent from its method entry, the domain's bounds and actions, and its seed.
pub type AgentFactory = Box<
    dyn Fn(&MethodEntry, &Bounds, usize, u64) -> Result<Box<dyn Agent>, MethodError> + Send + Sync,
>;

/// What the runner needs to run an experiment: factories and per-domain extras.
pub struct Setup {
    /// Builds a fresh environment for a trial (the argument is the trial's env seed).
    pub make_env: EnvFactory,
    /// Builds a fresh agent for a trial.
    pub make_agent: AgentFactory,
    /// True values for the RMSE measure, if the domain has them.
    pub reference: Option<ValueReference>,
    /// The direction `(dx, dy)` of each action, for policy arrows (`None`: an
    /// action drawn as a dot), as [`crate::env::DomainInfo::action_directions`].
    pub directions: Option<Vec<Option<[f64; 2]>>>,
    /// The map for policy plots.
    pub map: Option<MapRaster>,
    /// Digests of the content the domain reads from files (e.g. `domain.map`: its
    /// YAML and image), recorded in `run.json` so that a changed file is not resumed.
    pub inputs: BTreeMap<String, String>,
}
