//! Experiments from Python: a shipped experiment (or `all` of them) run through
//! the library's runner as `emrl reproduce` runs it, the ids of the shipped ones,
//! and emrl's seed derivation.

use crate::convert::json_to_py;
use emrl::seed::{derive_seed as emrl_derive_seed, SeedPart};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyList;

/// `derive_seed(base, parts)`: emrl's seed derivation (parts are str or int).
#[pyfunction]
pub(crate) fn derive_seed(base: u64, parts: &Bound<'_, PyList>) -> PyResult<u64> {
    let mut strings = Vec::new();
    let mut ints = Vec::new();
    for p in parts.iter() {
        if let Ok(s) = p.extract::<String>() {
            strings.push(Some(s));
            ints.push(0);
        } else {
            let i: u64 = p.extract().map_err(|_| {
                PyTypeError::new_err("derive_seed: parts are str or non-negative int")
            })?;
            strings.push(None);
            ints.push(i);
        }
    }
    let parts: Vec<SeedPart<'_>> = strings
        .iter()
        .zip(&ints)
        .map(|(s, &i)| match s {
            Some(s) => SeedPart::Str(s),
            None => SeedPart::Int(i),
        })
        .collect();
    Ok(emrl_derive_seed(base, &parts))
}

/// Runs the shipped experiment `id` as `emrl reproduce ID` does (the same files under
/// `<out>/<id>/`, plots included) and returns its summary (`summary.json`) as a dict;
/// `id = "all"` runs every figure and writes `<out>/REPORT.md` too, and returns the
/// summaries by id.
#[pyfunction]
#[pyo3(signature = (id, trials = None, episodes = None, seed = None, jobs = None, out = "results".into(), quick = false))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn reproduce<'py>(
    py: Python<'py>,
    id: &str,
    trials: Option<usize>,
    episodes: Option<usize>,
    seed: Option<u64>,
    jobs: Option<usize>,
    out: std::path::PathBuf,
    quick: bool,
) -> PyResult<Bound<'py, PyAny>> {
    if jobs == Some(0) {
        return Err(PyValueError::new_err(
            "jobs: found 0, allowed an integer >= 1",
        ));
    }
    if trials == Some(0) || episodes == Some(0) {
        return Err(PyValueError::new_err("trials and episodes must be >= 1"));
    }
    let opts = emrl::experiment::RunOptions {
        trials,
        episodes,
        seed,
        jobs,
        quick,
        out,
        progress: false,
    };
    let id = id.to_string();
    let text = py
        .allow_threads(move || -> Result<String, String> {
            if id == "all" {
                return reproduce_all(&opts);
            }
            let summary = reproduce_one(&id, &opts).map_err(|e| e.to_string())?;
            serde_json::to_string(&summary).map_err(|e| e.to_string())
        })
        .map_err(PyValueError::new_err)?;
    json_to_py(py, &text)
}

/// One shipped experiment, run and plotted as `emrl reproduce ID` does.
fn reproduce_one(
    id: &str,
    opts: &emrl::experiment::RunOptions,
) -> Result<emrl::experiment::Summary, emrl::experiment::ExperimentError> {
    let spec = emrl::experiment::spec::shipped_spec(id)?;
    let file = format!("experiments/{id}.toml");
    let setup = emrl::experiment::validate(&spec, &file)?;
    let outcome = emrl::experiment::run_experiment(&spec, &setup, opts)?;
    emrl::plot::plot_results(&outcome.dir)?;
    Ok(outcome.summary)
}

/// `reproduce all`: every figure in turn, `REPORT.md` rewritten after each (the
/// library's [`emrl::experiment::reproduce_all`], as the CLI); the summaries as one JSON
/// object by id. A failed experiment is listed in the report and, after the others have
/// run, is the error.
fn reproduce_all(opts: &emrl::experiment::RunOptions) -> Result<String, String> {
    use emrl::experiment::report::Entry;
    use emrl::experiment::{ExperimentError, ReproduceError};
    let all = emrl::experiment::reproduce_all(
        opts,
        false,
        |spec, _file| reproduce_one(&spec.id, opts),
        // another run is writing into the same folder: leave it alone
        |e| matches!(e, ExperimentError::Locked { .. }),
        |e| e,
    )
    .map_err(|e: ReproduceError<ExperimentError>| e.to_string())?;
    let failures: Vec<String> = all
        .failures()
        .iter()
        .map(|(id, e)| format!("{id}: {e}"))
        .collect();
    if !failures.is_empty() {
        return Err(format!(
            "{} experiment(s) failed (see {}): {}",
            failures.len(),
            opts.out.join("REPORT.md").display(),
            failures.join("; ")
        ));
    }
    let mut summaries = serde_json::Map::new();
    for e in &all.entries {
        if let Entry::Done(s) = e {
            summaries.insert(
                s.experiment.clone(),
                serde_json::to_value(s).map_err(|e| e.to_string())?,
            );
        }
    }
    serde_json::to_string(&summaries).map_err(|e| e.to_string())
}

/// The ids of the shipped experiments (`reproduce` runs any of them).
#[pyfunction]
pub(crate) fn experiment_ids() -> Vec<String> {
    emrl::experiment::spec::shipped()
        .iter()
        .map(|(id, _)| id.to_string())
        .collect()
}
