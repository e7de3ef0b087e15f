//! The environment contract and the paper's domains.
//!
//! The contract is Gymnasium's, in Rust: [`Environment::reset`] from an optional
//! seed gives the first observation; [`Environment::step`] with a discrete action
//! gives an [`Outcome`] — observation, reward, `terminated` (a true end: the value
//! after it is 0) and `truncated` (the time limit: the future is unknown). Each
//! domain owns its random stream; none uses a global generator. Domains are `Send`
//! and `Clone` so trials run on threads.
//!
//! Implement [`Environment`] for your own domain and every agent of emrl runs on it;
//! register it ([`registry`], [`domain`]) and experiment files, the CLI and the Python
//! package name it too.

use thiserror::Error;

/// Box-shaped observation bounds, per dimension (`low[i] <= s[i] <= high[i]`).
#[derive(Debug, Clone, PartialEq)]
pub struct Bounds {
    pub low: Vec<f64>,
    pub high: Vec<f64>,
}

impl Bounds {
    pub fn new(low: Vec<f64>, high: Vec<f64>) -> Self {
        assert_eq!(
            low.len(),
            high.len(),
            "bounds: low and high differ in length"
        );
        Bounds { low, high }
    }
    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        self.low.len()
    }
    /// `high[i] - low[i]`.
    pub fn range(&self, i: usize) -> f64 {
        self.high[i] - self.low[i]
    }
    /// Whether `s` has the right length and lies inside the box.
    pub fn contains(&self, s: &[f64]) -> bool {
        s.len() == self.dim()
            && s.iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(v, (lo, hi))| v.is_finite() && v >= lo && v <= hi)
    }
}

/// What one step gives (Gymnasium's `(observation, reward, terminated, truncated)`).
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub observation: Vec<f64>,
    pub reward: f64,
    /// A true end of the episode (goal, crash): the value after it is 0.
    pub terminated: bool,
    /// The time limit cut the episode: its future is unknown.
    pub truncated: bool,
    /// The episode reached its goal on this step (Gymnasium's `info["is_success"]`):
    /// true only with `terminated`; a crash (robot-nav) terminates without success.
    pub success: bool,
}

/// One observed transition `(s, a, r, s', terminated, truncated)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub state: Vec<f64>,
    pub action: usize,
    pub reward: f64,
    pub next_state: Vec<f64>,
    pub terminated: bool,
    pub truncated: bool,
}

/// Errors of environments.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EnvError {
    #[error("action {action} is out of range: this environment has {num_actions} actions (0..{num_actions})")]
    InvalidAction { action: usize, num_actions: usize },
    #[error("state {state:?} is not allowed: {reason}")]
    InvalidState { state: Vec<f64>, reason: String },
    #[error("step called before reset, or after the episode ended; call reset first")]
    NeedsReset,
}

/// The environment contract (Gymnasium's), for discrete actions.
pub trait Environment: Send {
    /// Starts an episode and returns the first observation. `Some(seed)` reseeds
    /// the environment's own random stream first (Gymnasium's `reset(seed=…)`);
    /// `None` continues the stream, so a run seeded once at its first episode is
    /// reproducible.
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64>;

    /// Applies `action` (in `0..num_actions()`).
    fn step(&mut self, action: usize) -> Result<Outcome, EnvError>;

    /// The number of discrete actions.
    fn num_actions(&self) -> usize;

    /// The box the agents scale by (RBF grids, tilings, the clustering's Σ₀): the
    /// observation's own limits, or for a dimension without limits (cart-pole's
    /// velocities) documented scaling bounds that an observation may leave.
    fn bounds(&self) -> &Bounds;

    /// The number of steps after which an episode is truncated, if any.
    fn time_limit(&self) -> Option<usize>;

    /// The current state (the last observation).
    fn state(&self) -> &[f64];

    /// Overrides the state after a reset (for debugging and `rollout --start`).
    /// Fails for a state outside the bounds or otherwise not allowed (in an
    /// obstacle, already terminal).
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError>;

    /// A short name, e.g. `puddle-world`.
    fn name(&self) -> &str;
}

impl<E: Environment + ?Sized> Environment for Box<E> {
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        (**self).reset(seed)
    }
    fn step(&mut self, action: usize) -> Result<Outcome, EnvError> {
        (**self).step(action)
    }
    fn num_actions(&self) -> usize {
        (**self).num_actions()
    }
    fn bounds(&self) -> &Bounds {
        (**self).bounds()
    }
    fn time_limit(&self) -> Option<usize> {
        (**self).time_limit()
    }
    fn state(&self) -> &[f64] {
        (**self).state()
    }
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        (**self).set_state(state)
    }
    fn name(&self) -> &str {
        (**self).name()
    }
}

impl<E: Environment + ?Sized> Environment for &mut E {
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        (**self).reset(seed)
    }
    fn step(&mut self, action: usize) -> Result<Outcome, EnvError> {
        (**self).step(action)
    }
    fn num_actions(&self) -> usize {
        (**self).num_actions()
    }
    fn bounds(&self) -> &Bounds {
        (**self).bounds()
    }
    fn time_limit(&self) -> Option<usize> {
        (**self).time_limit()
    }
    fn state(&self) -> &[f64] {
        (**self).state()
    }
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        (**self).set_state(state)
    }
    fn name(&self) -> &str {
        (**self).name()
    }
}

pub mod acrobot;
pub mod boyan_chain;
pub mod cart_pole;
pub mod domain;
pub mod mountain_car;
pub mod policy;
pub mod puddle_world;
pub mod registry;
mod render;
pub mod robot_nav;
pub mod rollout;
pub mod time_limit;

pub use acrobot::{Acrobot, AcrobotParams};
pub use boyan_chain::{BoyanChain, BoyanChainParams};
pub use cart_pole::{CartPole, CartPoleParams};
pub use domain::{DomainInfo, DomainParams, Goal, InputFile, LoadedDomain, MapRaster, TrueValues};
pub use mountain_car::{MountainCar, MountainCarParams};
pub use policy::UniformPolicy;
pub use puddle_world::{PuddleWorld, PuddleWorldParams};
pub use registry::{DomainError, DomainSpec, ENV_NAMES};
pub use rollout::{rollout, RolloutError, StepRecord};
pub use time_limit::TimeLimit;
