//! The loaded agent: a saved Q function behind the [`Agent`] trait, computed by the
//! trained agents' own code (so the values agree exactly), acting greedily with
//! learning disabled.

use crate::agent::clock::EpisodeClock;
use crate::agent::cluster_rmax::PlannerReadout;
use crate::agent::online_em::{cluster_q, cluster_readout};
use crate::agent::online_lspi::linear_q;
use crate::agent::sarsa_lambda::tile_q;
use crate::agent::{argmax_first, Agent, AgentError, Diagnostics};
use crate::cluster::mixture::Mixture;
use crate::features::{RbfGrid, TileCoding};

/// The saved Q function, rebuilt from the state ([`super::rebuild`]).
#[derive(Debug, Clone)]
pub(super) enum SavedQ {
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
    clock: EpisodeClock,
}

impl SavedPolicy {
    /// A loaded agent giving `q`'s values, before its first episode.
    pub(super) fn new(method: String, q: SavedQ) -> Self {
        let (dim, num_actions) = match &q {
            SavedQ::Clusters { mix, .. } | SavedQ::ValueClusters { mix, .. } => {
                (mix.dim(), mix.num_actions())
            }
            SavedQ::Linear { grid, .. } => (grid.dim(), grid.num_actions()),
            SavedQ::Tiles { coding, .. } => (coding.dim(), coding.num_actions()),
            SavedQ::Planner(r) => (r.dim(), r.num_actions()),
        };
        SavedPolicy {
            method,
            q,
            dim,
            num_actions,
            clock: EpisodeClock::default(),
        }
    }
    fn act(&self, obs: &[f64]) -> Result<usize, AgentError> {
        let mut q = vec![0.0; self.num_actions];
        self.q_values(obs, &mut q);
        if q.iter().any(|x| !x.is_finite()) {
            return Err(self.clock.non_finite("Q"));
        }
        Ok(argmax_first(&q))
    }
}

impl Agent for SavedPolicy {
    fn method(&self) -> &str {
        &self.method
    }
    fn begin_episode(&mut self, observation: &[f64]) -> Result<usize, AgentError> {
        self.clock.begin(observation, self.dim)?;
        self.act(observation)
    }
    fn step(
        &mut self,
        reward: f64,
        observation: &[f64],
        terminated: bool,
        truncated: bool,
    ) -> Result<Option<usize>, AgentError> {
        // the step counts before the reward is checked; the observation after an
        // episode's last step is not looked at
        self.clock.next_step()?;
        self.clock.count_step();
        if !reward.is_finite() {
            return Err(self.clock.non_finite("reward"));
        }
        if terminated || truncated {
            self.clock.end();
            return Ok(None);
        }
        self.clock.check(observation, self.dim)?;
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
            total_steps: self.clock.total_steps(),
            ..Default::default()
        }
    }
}
