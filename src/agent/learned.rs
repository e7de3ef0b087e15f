//! What a trained agent learned, as plain data: the learned state an agent hands to a
//! saved-agent file ([`crate::agent::saved`]) through [`Agent::saved_state`](super::Agent::saved_state).
//!
//! A leaf of the agent layer: it names the clusters' and the feature maps' parameter
//! types and nothing of the agents, so the agents and the saved-agent files both
//! depend on it and not on each other.

use crate::cluster::mixture::MixtureState;
use crate::features::{RbfGridParams, TileCodingParams};
use serde::{Deserialize, Serialize};

/// The clusters and weights of an `online-em` agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClusterState {
    pub bounds_low: Vec<f64>,
    pub bounds_high: Vec<f64>,
    pub num_actions: usize,
    pub mixture: MixtureState,
    /// `n_j`: departures recorded from each cluster (Section III-A).
    pub departures: Vec<u64>,
    /// The weights `w` of Eq. 24.
    pub weights: Vec<f64>,
    /// The clusters' values (`v` or `(Φw)_j`), saved when the readout reads them
    /// (`normalised`, `optimistic`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cluster_values: Option<Vec<f64>>,
}

/// The feature map and weights of a linear agent (`lstd`, `online-lspi`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearState {
    pub bounds_low: Vec<f64>,
    pub bounds_high: Vec<f64>,
    pub num_actions: usize,
    pub rbf: RbfGridParams,
    /// θ (online LSPI) or w (LSTD), `num_actions` blocks.
    pub theta: Vec<f64>,
}

/// The tile coding and weights of a `sarsa-lambda` agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TileState {
    pub bounds_low: Vec<f64>,
    pub bounds_high: Vec<f64>,
    pub num_actions: usize,
    pub tiles: TileCodingParams,
    /// w, `num_actions` blocks of `tilings × tiles per tiling`.
    pub weights: Vec<f64>,
}

/// The clusters and plan of a `cluster-rmax` agent: what its acting rule reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerState {
    pub bounds_low: Vec<f64>,
    pub bounds_high: Vec<f64>,
    pub num_actions: usize,
    /// The centres, `k × d`, in the state normalised to `[0, 1]^d` by the bounds.
    pub centres: Vec<f64>,
    /// Q(c, a), `k × num_actions`.
    pub q: Vec<f64>,
    /// Whether (c, a) is known, `k × num_actions`.
    pub known: Vec<bool>,
}

/// What an agent learned, as much as its Q function needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
#[allow(clippy::large_enum_variant)] // built once per save / load
pub enum LearnedState {
    Clusters(ClusterState),
    Linear(LinearState),
    Tiles(TileState),
    Planner(PlannerState),
}

impl LearnedState {
    /// The `kind` tag of the state in a saved-agent file.
    pub fn kind(&self) -> &'static str {
        match self {
            LearnedState::Clusters(_) => "clusters",
            LearnedState::Linear(_) => "linear",
            LearnedState::Tiles(_) => "tiles",
            LearnedState::Planner(_) => "planner",
        }
    }
}
