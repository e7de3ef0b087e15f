//! The errors of the experiment layer, below every module of it: loading, validating
//! and running experiments ([`ExperimentError`]), building agents by name
//! ([`MethodError`]) and running one trial ([`TrialError`]).

use crate::agent::AgentError;
use crate::env::{DomainError, EnvError};
use crate::params::{ParamError, TableError};
use thiserror::Error;

/// Errors of loading, validating and running experiments.
#[derive(Debug, Error)]
pub enum ExperimentError {
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: field `{field}`: {message}")]
    Invalid {
        file: String,
        field: String,
        message: String,
    },
    #[error("unknown experiment '{id}'{hint}; shipped experiments: {known}")]
    UnknownId {
        id: String,
        hint: String,
        known: String,
    },
    /// The cause is part of the message and not an error source, so that a chain
    /// of causes (`{:#}`) does not print it twice.
    #[error("{path}: {cause}")]
    Io { path: String, cause: std::io::Error },
    #[error("experiment {experiment}, method {label}, trial {trial}: {error}")]
    Trial {
        experiment: String,
        label: String,
        trial: usize,
        error: Box<TrialError>,
    },
    #[error(
        "another emrl run holds {dir} (pid {pid}); wait for it to finish, or use another --out"
    )]
    Locked { dir: String, pid: String },
    /// A merge found trials that no shard has finished: by method label, the trial
    /// numbers (and, where known, the shard of each), with why the first one is missing.
    #[error("{}", missing_message(experiment, missing, why))]
    MissingTrials {
        experiment: String,
        missing: Vec<(String, Vec<usize>)>,
        why: String,
    },
    /// A file emrl would read is a FIFO, a socket, a device or a folder.
    #[error(
        "{path}: is {kind}, not a regular file; emrl reads only regular files (a FIFO would \
         block, a device may never end)"
    )]
    NotRegularInput { path: String, kind: String },
    /// A file too large to be one emrl wrote.
    #[error("{path}: larger than {limit} bytes, the limit for this kind of file")]
    TooLarge { path: String, limit: u64 },
    /// Another process holds the lock file `path` (`holder` names it: `shard 1/4`).
    #[error(
        "{path}: {holder} is already running into this folder (another process holds this lock); \
         wait for it to finish"
    )]
    Busy { path: String, holder: String },
    /// A CSV file that cannot be written or read as records.
    #[error("{path}: {cause}")]
    Csv { path: String, cause: csv::Error },
    /// A JSON file that cannot be written or read as what emrl writes there.
    #[error("{path}: {cause}")]
    Json {
        path: String,
        cause: serde_json::Error,
    },
    /// A file that is not what emrl writes there (`why` says what is wrong).
    #[error("{path}: {why}")]
    Damaged { path: String, why: String },
    /// The folder holds results of an older layout, which this version cannot resume.
    #[error(
        "{found}: these results were written by an older version of emrl (results layout 1, \
         trials/<label>.<trial>.csv), which this version ({version}, layout {layout}) cannot \
         resume; to keep them, use another --out; to discard them, remove {dir}"
    )]
    OlderLayout {
        found: String,
        version: String,
        layout: u32,
        dir: String,
    },
    /// The folder's trial results were written with different settings.
    #[error(
        "{path}: these trial results were written with a different `{field}`{detail}; to keep \
         them, use another --out; to discard them, remove {dir}"
    )]
    DifferentRun {
        path: String,
        field: String,
        detail: String,
        dir: String,
    },
    /// The folder's shards were run with different settings.
    #[error(
        "{path}: the shards of this folder were run with `{field}` = {was}, this run has {now}; \
         run every shard and the merge with the same settings (--trials, --episodes, --seed, \
         --quick, the N of --shard K/N and the same experiments), or use another --out"
    )]
    DifferentShards {
        path: String,
        field: String,
        was: String,
        now: String,
    },
    /// `--shard K/N` that is not one.
    #[error(
        "--shard: found '{text}', {why}; allowed K/N with 0 <= K < N <= {max} (e.g. 0/4 … 3/4)"
    )]
    ShardArgument {
        text: String,
        why: String,
        max: usize,
    },
    /// A value that `emrl slurm` would write into its submit script but cannot be
    /// written there safely (`what` names the flag or argument).
    #[error(
        "{what}: {value} {why}; a value written into the SLURM script must be UTF-8 text \
         without control characters (no newline, carriage return, tab or NUL)"
    )]
    ScriptValue {
        what: String,
        value: String,
        why: String,
    },
    /// A file emrl would write (or a lock file it would open) is not a regular file:
    /// `kind` says what it is (`a symbolic link`, `a FIFO`, `a device`, …).
    #[error(
        "{path}: is {kind}; emrl writes only to a regular file or a new name, never through \
         a link or into a special file: remove it, or choose another path"
    )]
    NotRegular { path: String, kind: String },
    /// A folder of a results folder (`<out>/<id>`, `trials`, `trials/<label>`) is a
    /// link or not a folder: emrl does not follow links out of a results folder.
    #[error(
        "{path}: is {kind}, not a folder; emrl does not follow links out of a results \
         folder: remove it (a run makes the folder again), or choose another --out"
    )]
    NotAFolder { path: String, kind: String },
    /// The trials' thread pool could not start.
    #[error("cannot start {threads} threads: {cause}")]
    Threads {
        threads: usize,
        cause: rayon::ThreadPoolBuildError,
    },
    /// A plot that could not be drawn.
    #[error("plot {path}: {message}")]
    Plot { path: String, message: String },
    /// A broken invariant of emrl itself (a bug).
    #[error("internal: {0}")]
    Internal(&'static str),
}

/// `episode 3, step 7: non-finite Q` — the trial's episode (from 1) only, not also
/// the agent's count from 0.
fn agent_message(episode: usize, error: &AgentError) -> String {
    crate::agent::episode::agent_failure(episode, error)
}

fn missing_message(experiment: &str, missing: &[(String, Vec<usize>)], why: &str) -> String {
    let n: usize = missing.iter().map(|(_, t)| t.len()).sum();
    let parts: Vec<String> = missing
        .iter()
        .map(|(label, trials)| {
            let list: Vec<String> = trials.iter().map(|t| t.to_string()).collect();
            format!(
                "method {label} trial{} {}",
                if trials.len() == 1 { "" } else { "s" },
                list.join(", ")
            )
        })
        .collect();
    format!(
        "experiment {experiment}: {n} trial{} not finished: {} ({why}); rerun the shards that \
         hold them with the same settings, then merge again",
        if n == 1 { "" } else { "s" },
        parts.join("; ")
    )
}

impl ExperimentError {
    pub(crate) fn io(path: &std::path::Path, cause: std::io::Error) -> Self {
        ExperimentError::Io {
            path: path.display().to_string(),
            cause,
        }
    }
    /// A file that could not be read by [`crate::input::read_regular`].
    pub(crate) fn read(path: &std::path::Path, e: crate::input::ReadError) -> Self {
        use crate::input::ReadError;
        match e {
            ReadError::NotRegular { kind } => ExperimentError::NotRegularInput {
                path: path.display().to_string(),
                kind: kind.to_string(),
            },
            ReadError::TooLarge { limit } => ExperimentError::TooLarge {
                path: path.display().to_string(),
                limit,
            },
            ReadError::Io(cause) => ExperimentError::io(path, cause),
        }
    }
    pub(crate) fn csv(path: &std::path::Path, cause: csv::Error) -> Self {
        ExperimentError::Csv {
            path: path.display().to_string(),
            cause,
        }
    }
    pub(crate) fn json(path: &std::path::Path, cause: serde_json::Error) -> Self {
        ExperimentError::Json {
            path: path.display().to_string(),
            cause,
        }
    }
    pub(crate) fn damaged(path: &std::path::Path, why: impl Into<String>) -> Self {
        ExperimentError::Damaged {
            path: path.display().to_string(),
            why: why.into(),
        }
    }
    /// The CSV writer's buffer could not be taken back (an I/O error in effect).
    pub(crate) fn csv_into_inner<W>(path: &std::path::Path, e: csv::IntoInnerError<W>) -> Self {
        ExperimentError::io(path, e.into_error())
    }
}

/// Why [`build_agent`](super::build_agent) could not build an agent.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MethodError {
    /// A method this registry does not know (with the closest known name, if any).
    #[error(
        "unknown method '{name}'{}; known methods: {}",
        suggestion.as_ref().map(|s| format!(" (did you mean '{s}'?)")).unwrap_or_default(),
        known.join(", ")
    )]
    Unknown {
        name: String,
        suggestion: Option<String>,
        /// The known methods ([`METHODS`](super::registry::METHODS)).
        known: &'static [&'static str],
    },
    /// The parameter table does not deserialise into the method's parameters.
    #[error("[methods.params] of '{method}': {error}")]
    Table { method: String, error: TableError },
    /// A parameter value the method does not allow.
    #[error("[methods.params] of '{method}': {error}")]
    Invalid { method: String, error: ParamError },
}

/// Why a trial stopped before its last episode.
#[derive(Debug, Error)]
pub enum TrialError {
    /// The trial's environment could not be built.
    #[error("{0}")]
    Domain(DomainError),
    /// The trial's agent could not be built.
    #[error("{0}")]
    Method(MethodError),
    /// A policy map over a domain of one state dimension.
    #[error("a policy map needs 2 or more state dimensions; {env} has {dim}")]
    PolicyMapDims { env: String, dim: usize },
    /// The environment refused a step.
    #[error("episode {episode}, step {step}: {error}")]
    Env {
        episode: usize,
        step: usize,
        error: EnvError,
    },
    /// The agent failed (a non-finite value, a wrong observation). `episode` counts
    /// from 1, as the records do; the agent's own episode count (from 0) is not shown.
    #[error("{}", agent_message(*episode, error))]
    Agent { episode: usize, error: AgentError },
    /// An episode's return is not finite.
    #[error("episode {episode}: non-finite return {ret}")]
    NonFiniteReturn { episode: usize, ret: f64 },
    /// A value estimate's RMSE is not finite.
    #[error("episode {episode}: non-finite value estimate (RMSE {rmse})")]
    NonFiniteRmse { episode: usize, rmse: f64 },
}

#[cfg(test)]
mod tests {
    use super::*;

    /// #26: `episode 1: non-finite Q at episode 0, step 3` gave two episode numbers.
    #[test]
    fn an_agent_failure_names_the_trial_episode_once() {
        let e = TrialError::Agent {
            episode: 1,
            error: AgentError::non_finite("Q", 0, 3),
        };
        assert_eq!(e.to_string(), "episode 1, step 3: non-finite Q");
        let e = TrialError::Agent {
            episode: 2,
            error: AgentError::NotInEpisode,
        };
        assert!(e.to_string().starts_with("episode 2: step called"), "{e}");
    }
}
