//! # emrl — model-based reinforcement learning by on-line clustering
//!
//! A Rust implementation of Tziortziotis & Blekas, "Model-based reinforcement
//! learning using on-line clustering": an agent that clusters state-action pairs
//! on-line with EM (Gaussian × multinomial clusters, a kernel rule that creates
//! clusters), counts the transitions between clusters as a semi-MDP, and
//! recomputes a least-squares value function over the clusters at every step.
//! Its baselines (LSTD and online LSPI over Gaussian RBF grids, Sarsa(λ) over tile
//! codings), the paper's domains and its experiments are here too.
//!
//! The data flow runs one way, and the modules follow it:
//!
//! * [`env`](mod@env) — the environment contract (Gymnasium's `reset` / `step`) and the domains;
//! * [`features`] — Gaussian RBF grids and tile codings for the baselines;
//! * [`cluster`] — the paper's Section III: the on-line mixture, the cluster
//!   transition model and the least-squares evaluation (Eqs. 11–25);
//! * [`agent`] — one interface, four methods (`online-em`, `lstd`, `online-lspi`,
//!   `sarsa-lambda`);
//! * [`schedule`] — ε and λ schedules;
//! * [`experiment`] — experiment files, seeded parallel trials, results;
//! * `plot` — learning curves and policy maps, read from results.
//!
//! Randomness is always explicit: see [`seed`]. Parameters are plain serde structs
//! validated once into checked values: see [`params`].
//!
//! The command line, its progress bars and the plots (`plot`) come with the default
//! `cli` feature; `emrl = { version = "0.1", default-features = false }` builds the
//! agents, the domains and the experiments alone.
//!
//! An agent on a domain, for a few episodes:
//!
//! ```
//! use emrl::env::{PuddleWorld, PuddleWorldParams};
//! use emrl::{run_episode, Agent, Environment, OnlineEmAgent, OnlineEmParams, TimeLimit};
//!
//! let world = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
//! let mut env = TimeLimit::new(world, 300);
//! let params = OnlineEmParams::default();
//! let mut agent = OnlineEmAgent::new(&params, env.bounds(), env.num_actions(), 7).unwrap();
//! for episode in 0..3 {
//!     let r = run_episode(&mut agent, &mut env, (episode == 0).then_some(7)).unwrap();
//!     assert!(r.steps >= 1 && r.steps <= 300 && r.ret <= 0.0);
//! }
//! assert!(agent.diagnostics().basis_size > 0);
//! ```

// `!(x <= tol)` is used on purpose so that a NaN counts as a failure, and the
// numeric kernels index several arrays in step as the equations do.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod agent;
pub mod cluster;
pub mod env;
pub mod experiment;
pub mod features;
pub mod input;
pub mod params;
#[cfg(feature = "cli")]
pub mod plot;
pub mod schedule;
pub mod seed;
pub mod settings;

pub use agent::{
    run_episode, Agent, AgentError, EpisodeError, EpisodeResult, LstdAgent, LstdParams,
    OnlineEmAgent, OnlineEmParams, OnlineLspiAgent, OnlineLspiParams, RandomAgent,
    SarsaLambdaAgent, SarsaLambdaParams,
};
pub use env::{Bounds, DomainSpec, EnvError, Environment, Outcome, TimeLimit};
