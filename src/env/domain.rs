//! What a domain tells the layers above about itself.
//!
//! Each domain's parameter type implements [`DomainParams`]: the facts that the
//! experiment layer, the CLI and the Python binding need ([`DomainInfo`]:
//! dimensions, actions, the arrow of each action, the reward range, a typical
//! episode length; the true values where they are known), and
//! [`DomainParams::load`], which checks the parameters and reads the domain's files
//! once into a [`LoadedDomain`]: it builds the environments and holds what is
//! drawn (the map raster of policy plots, a picture of a state). The registry
//! ([`super::DomainSpec`]) dispatches to them, so no layer above `env/` names a
//! domain: adding one is its module here plus one line of the registry, and the
//! compiler asks for the rest.

use super::Bounds;
use super::Environment;
use std::path::Path;
use std::sync::Arc;

/// What an episode of a domain is for: the measures that tell a failing trial
/// (the report's "stuck trials") read it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Goal {
    /// Reach a terminal state (the goal; a crash also ends the episode): an episode
    /// that runs into the time limit has failed. Every domain of the paper.
    Reach,
    /// Last until the time limit (cart-pole): an episode that terminates has failed.
    Survive,
}

/// A domain's facts, from its parameters alone (no file is read).
#[derive(Debug, Clone, PartialEq)]
pub struct DomainInfo {
    /// State dimensions (the observation's length).
    pub obs_dim: usize,
    /// Discrete actions.
    pub n_actions: usize,
    /// The arrow `(dx, dy)` of each action in the first two state dimensions, for
    /// policy maps (`None` for an action without one, e.g. Mountain Car's coast);
    /// `None` for a domain whose actions are not moves in the plane.
    pub action_directions: Option<Vec<Option<[f64; 2]>>>,
    /// The least and the greatest reward of one step.
    pub reward_range: [f64; 2],
    /// Whether the task is to reach a terminal state or to last.
    pub goal: Goal,
    /// Steps per episode to expect, at most the time limit: a rough figure that
    /// balances shards (`experiment::shard`); results never depend on it.
    pub expected_steps: f64,
}

/// True values `V(s)` at reference states (the RMSE measure's reference).
#[derive(Debug, Clone, PartialEq)]
pub struct TrueValues {
    pub states: Vec<Vec<f64>>,
    pub values: Vec<f64>,
}

/// Raster of a 2-d map for policy plots: `blocked[iy][ix]` over `bounds`, plus an
/// optional target rectangle `[x0, y0, x1, y1]`.
#[derive(Debug, Clone, PartialEq)]
pub struct MapRaster {
    pub bounds: Bounds,
    pub blocked: Vec<Vec<bool>>,
    pub target: Option<[f64; 4]>,
}

/// A file a domain read: which parameter names it, what it is, where it is and the
/// SHA-256 of its bytes (recorded in saved agents, `agent::saved`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputFile {
    /// The domain parameter that names the file (`map`).
    pub param: String,
    /// What the file is, for messages (`map YAML`, `map image`).
    pub role: String,
    /// Its absolute path (or, for a built-in map, its name and `(built in)`).
    pub path: String,
    /// SHA-256 of its bytes, lower-case hex.
    pub sha256: String,
}

/// What a domain's parameter type answers for the layers above.
pub trait DomainParams {
    /// The error of [`load`](Self::load) (a parameter or a file).
    type Error: super::registry::IntoDomainError;

    /// The domain's facts for these parameters (without checking them).
    fn info(&self) -> DomainInfo;

    /// Makes the paths of the files the domain reads absolute (relative to the
    /// working directory), so that a saved agent names the same files wherever it
    /// is loaded; a domain that reads no files is left as it is.
    fn make_paths_absolute(&mut self) {}

    /// The true values of the uniformly random policy, where they are known.
    fn uniform_random_values(&self) -> Option<TrueValues> {
        None
    }

    /// Checks the parameters and reads the domain's files (a relative path is
    /// relative to `base`, or to the working directory without one).
    fn load(&self, base: Option<&Path>) -> Result<Arc<dyn LoadedDomain>, Self::Error>;
}

/// A checked domain, its files read: it builds environments. For the domains that
/// read no files it is a fresh environment, cloned for each build.
pub trait LoadedDomain: Send + Sync {
    /// An environment whose random stream starts at `seed` or at 0 (a domain that
    /// is seeded only by `reset` ignores it).
    fn build(&self, seed: u64) -> Box<dyn Environment>;

    /// The map (obstacles and target) that policy plots draw under the arrows.
    fn map_raster(&self) -> Option<MapRaster> {
        None
    }

    /// Digests of the content read from files, by parameter (e.g. `map`: its YAML
    /// and image), so that a run whose files changed is not resumed.
    fn inputs(&self) -> Vec<(&'static str, String)> {
        Vec::new()
    }

    /// The files read, one by one (a robot map's YAML and image), each with its
    /// path and SHA-256, so that a saved agent can name the file that changed.
    fn input_files(&self) -> Vec<InputFile> {
        Vec::new()
    }

    /// An RGB picture of `state`, `w × h × 3` bytes, row-major from the top; `None`
    /// for a domain without one.
    fn frame(&self, _state: &[f64], _w: usize, _h: usize) -> Option<Vec<u8>> {
        None
    }
}
