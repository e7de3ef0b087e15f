//! One file per subcommand; each parses its arguments and calls the library.

pub mod evaluate;
pub mod experiment;
pub mod policy_map;
pub mod rollout;
pub mod train;

/// The step cap of `train` and `evaluate` for a domain without a time limit of its own
/// (a [`TimeLimit`](emrl::env::TimeLimit)).
pub const STEP_CAP: usize = 1_000_000;
