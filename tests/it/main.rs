//! The integration tests, one binary (issue #27): a module per behaviour, so the suite
//! links once. Modules that run the `emrl` binary need the `cli` feature, those that
//! decode the PNGs it writes `png` too.

mod common;

#[cfg(all(feature = "cli", feature = "png"))]
mod cli_experiments;
#[cfg(feature = "cli")]
mod cli_input_edges;
mod cluster_rmax;
mod experiment_files;
mod experiment_runner;
mod fuzz_small;
mod gymnasium_domains;
#[cfg(feature = "cli")]
mod limits;
mod lstd_chain;
mod map_errors;
#[cfg(feature = "cli")]
mod messages;
mod numerical_guards;
mod online_em_agent;
mod online_em_evaluation;
mod online_em_index;
mod online_em_max_stay;
mod online_em_mixture;
mod online_em_model;
mod online_em_values;
mod online_lspi;
mod rbf;
#[cfg(all(feature = "cli", feature = "png"))]
mod reproduce_all_quick;
#[cfg(feature = "cli")]
mod results_folder;
#[cfg(feature = "cli")]
mod resume;
mod robot_nav;
#[cfg(feature = "cli")]
mod rollout_cli;
mod sarsa_lambda;
mod saved_agents;
#[cfg(feature = "cli")]
mod saved_robustness;
#[cfg(feature = "cli")]
mod security;
#[cfg(feature = "cli")]
mod shards;
