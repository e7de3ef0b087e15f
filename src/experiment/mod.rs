//! Experiments: files that describe a figure, seeded parallel trials, results.
//!
//! * [`spec`] — experiment files (TOML) and the shipped ones;
//! * [`registry`] — method and domain names → agents and environments;
//! * [`runner`] — seeded parallel trials writing per-trial files;
//! * [`results`] — records, curves, confidence intervals, `summary.json`, claim checks;
//! * [`shard`] — a run split into shards (SLURM job arrays) and merged;
//! * [`report`] — `REPORT.md` over a set of finished experiments;
//! * [`reproduce`] — `reproduce all`: every shipped experiment, the report after each.
//!
//! Plots read from results files: see `crate::plot` (feature `cli`).

mod errors;
pub mod files;
mod grids;
pub mod registry;
pub mod report;
pub mod reproduce;
pub mod results;
mod resume;
pub mod runner;
mod setup;
pub mod shard;
pub mod spec;
mod trial;

pub use registry::{build_agent, setup, validate, MethodError};
pub use reproduce::{reproduce_all, ReproduceError, ReproducedAll};
pub use results::{EpisodeRecord, Summary};
pub use runner::{run_experiment, RunOptions, RunOutcome, Setup, TRIAL_STEP_CAP};
pub use spec::{ExperimentError, ExperimentSpec, Measure, MethodEntry};
