//! `reproduce all`: every shipped experiment in turn, `REPORT.md` rewritten after
//! each (so an interrupted run still has one), shared by `emrl reproduce all` and the
//! Python package's `emrl.reproduce("all")`.

use super::report::{self, Entry};
use super::spec::{self, ExperimentError, ExperimentSpec};
use super::{RunOptions, Summary};
use std::time::Instant;
use thiserror::Error;

/// What `reproduce all` ran: one entry per shipped experiment (in order), and the
/// report's total run time.
pub struct ReproducedAll {
    pub entries: Vec<Entry>,
    pub total_wall_s: f64,
}

impl ReproducedAll {
    /// The experiments that failed: `(id, error)`.
    pub fn failures(&self) -> Vec<(&str, &str)> {
        self.entries
            .iter()
            .filter_map(|e| match e {
                Entry::Failed { id, error } => Some((id.as_str(), error.as_str())),
                _ => None,
            })
            .collect()
    }
}

/// Why `reproduce all` stopped before the last experiment.
#[derive(Debug, Error)]
pub enum ReproduceError<E> {
    /// Another run holds an experiment's folder: it (and its report) is left alone.
    #[error("{0}")]
    Locked(E),
    /// The results root or the report could not be written.
    #[error(transparent)]
    Report(#[from] ExperimentError),
}

/// Runs every shipped experiment with `run_one(spec, file)` (which runs, or merges, and
/// plots one experiment; `file` is `experiments/<id>.toml`), writing
/// `<opts.out>/REPORT.md` after each. A failed experiment is recorded (its error as
/// `{e:#}`) and the others run; an error for which `locked` holds stops the loop. The
/// total run time is this process's, or with `merge` the sum of the experiments' (their
/// trials' time).
pub fn reproduce_all<E: std::fmt::Display>(
    opts: &RunOptions,
    merge: bool,
    mut run_one: impl FnMut(&ExperimentSpec, &str) -> Result<Summary, E>,
    locked: impl Fn(&E) -> bool,
    from_spec: impl Fn(ExperimentError) -> E,
) -> Result<ReproducedAll, ReproduceError<E>> {
    let started = Instant::now();
    let ids = spec::all_ids();
    let mut entries = Vec::new();
    std::fs::create_dir_all(&opts.out).map_err(|e| ExperimentError::io(&opts.out, e))?;
    for (i, id) in ids.iter().enumerate() {
        let file = format!("experiments/{id}.toml");
        let result = spec::shipped_spec(id)
            .map_err(&from_spec)
            .and_then(|spec| run_one(&spec, &file));
        match result {
            Ok(s) => entries.push(Entry::Done(Box::new(s))),
            Err(e) if locked(&e) => return Err(ReproduceError::Locked(e)),
            Err(e) => entries.push(Entry::Failed {
                id: id.to_string(),
                error: format!("{e:#}"),
            }),
        }
        let mut shown: Vec<Entry> = entries.iter().map(Entry::clone_entry).collect();
        shown.extend(
            ids[i + 1..]
                .iter()
                .map(|id| Entry::Pending { id: id.to_string() }),
        );
        report::write(
            &opts.out,
            &shown,
            total_time(&entries, started, merge),
            opts.quick,
        )?;
    }
    let total_wall_s = total_time(&entries, started, merge);
    report::write(&opts.out, &entries, total_wall_s, opts.quick)?;
    Ok(ReproducedAll {
        entries,
        total_wall_s,
    })
}

/// The report's total run time: this process's, or for a merge the experiments' (their
/// trials' time).
fn total_time(entries: &[Entry], started: Instant, merge: bool) -> f64 {
    if !merge {
        return started.elapsed().as_secs_f64();
    }
    entries
        .iter()
        .filter_map(|e| match e {
            Entry::Done(s) => Some(s.wall_s),
            _ => None,
        })
        .sum()
}
