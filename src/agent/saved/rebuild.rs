//! A saved agent's Q function rebuilt from its state, one function per kind of
//! state (clusters, linear, tiles, planner). Each checks the parameter table as the
//! trained agent's was and every length and number of the state against it, so a
//! file that loads gives finite Q values of the right shape.

use super::policy::{SavedPolicy, SavedQ};
use super::{field, ClusterState, LearnedState, LinearState, PlannerState, SavedAgent};
use super::{SavedError, TileState};
use crate::agent::cluster_rmax::{ClusterRmaxParams, PlannerReadout};
use crate::agent::online_em::{OnlineEmParams, Readout};
use crate::cluster::mixture::Mixture;
use crate::env::Bounds;
use crate::features::{RbfGrid, TileCoding};

impl SavedAgent {
    /// The read-only agent that gives the saved Q values.
    pub fn policy_agent(&self) -> Result<SavedPolicy, SavedError> {
        let file = self.source.as_str();
        let q = match &self.state {
            LearnedState::Clusters(c) => clusters(file, &self.params, c)?,
            LearnedState::Linear(l) => linear(file, &self.method, &self.params, l)?,
            LearnedState::Tiles(l) => tiles(file, &self.params, l)?,
            LearnedState::Planner(p) => planner(file, &self.params, p)?,
        };
        Ok(SavedPolicy::new(self.method.clone(), q))
    }
}

/// The state's bounds `(low, high)`, checked: as many of each, at least one, finite,
/// with high > low.
fn bounds(file: &str, lo: &[f64], hi: &[f64]) -> Result<Bounds, SavedError> {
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
}

/// An online-EM agent's mixture, with its weights (kernel readout) or its clusters'
/// values (normalised or optimistic readout).
fn clusters(file: &str, params: &toml::Table, c: &ClusterState) -> Result<SavedQ, SavedError> {
    let b = bounds(file, &c.bounds_low, &c.bounds_high)?;
    let params = OnlineEmParams::from_saved_table(params)
        .map_err(|e| field(file, "params", e, "the parameters of online-em"))?;
    let checked = params
        .check(&b, c.num_actions)
        .map_err(|e| field(file, &format!("params.{}", e.field), e.found, e.allowed))?;
    let mix = Mixture::from_state(checked.mixture().clone(), c.mixture.clone()).map_err(|e| {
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
    Ok(match checked.readout().readout() {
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
    })
}

/// An LSTD or online-LSPI agent's RBF grid and θ.
fn linear(
    file: &str,
    method: &str,
    params: &toml::Table,
    l: &LinearState,
) -> Result<SavedQ, SavedError> {
    let b = bounds(file, &l.bounds_low, &l.bounds_high)?;
    // The parameter table, checked as the trained agent's was (unknown keys
    // and bad values refused), though only the grid of the state is used.
    let checked = if method == "lstd" {
        crate::params::from_table::<crate::agent::LstdParams>(params)
            .map_err(|e| field(file, "params", e, "the parameters of lstd"))?
            .check(&b, l.num_actions)
            .map(drop)
    } else {
        crate::params::from_table::<crate::agent::OnlineLspiParams>(params)
            .map_err(|e| field(file, "params", e, "the parameters of online-lspi"))?
            .check(&b, l.num_actions)
            .map(drop)
    };
    checked.map_err(|e| field(file, &format!("params.{}", e.field), e.found, e.allowed))?;
    let grid = RbfGrid::new(&l.rbf, &b, l.num_actions)
        .map_err(|e| field(file, &format!("state.rbf.{}", e.field), e.found, e.allowed))?;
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
    Ok(SavedQ::Linear {
        grid,
        theta: l.theta.clone(),
    })
}

/// A Sarsa(λ) agent's tile coding and weights.
fn tiles(file: &str, params: &toml::Table, l: &TileState) -> Result<SavedQ, SavedError> {
    let b = bounds(file, &l.bounds_low, &l.bounds_high)?;
    crate::params::from_table::<crate::agent::SarsaLambdaParams>(params)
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
    Ok(SavedQ::Tiles {
        coding,
        w: l.weights.clone(),
    })
}

/// A cluster-rmax agent's planned readout.
fn planner(file: &str, params: &toml::Table, p: &PlannerState) -> Result<SavedQ, SavedError> {
    let b = bounds(file, &p.bounds_low, &p.bounds_high)?;
    let params: ClusterRmaxParams = toml::Value::Table(params.clone())
        .try_into()
        .map_err(|e| field(file, "params", e, "the parameters of cluster-rmax"))?;
    let checked = params
        .check(&b, p.num_actions)
        .map_err(|e| field(file, &format!("params.{}", e.field), e.found, e.allowed))?;
    let readout = PlannerReadout::new(checked, p.centres.clone(), p.q.clone(), p.known.clone())
        .map_err(|e| field(file, &format!("state.{}", e.field), e.found, e.allowed))?;
    Ok(SavedQ::Planner(Box::new(readout)))
}
