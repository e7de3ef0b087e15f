//! One file per subcommand; each parses its arguments and calls the library.

pub mod evaluate;
pub mod experiment;
pub mod policy_map;
pub mod rollout;
pub mod train;
