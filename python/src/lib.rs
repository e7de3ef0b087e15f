//! `emrl._emrl`: the Python binding of emrl, a thin shell over the library.
//!
//! * `agent::PyAgent` — one of emrl's agents (built through the experiments' method
//!   registry, [`emrl::experiment::build_agent`], so parameters get the same checks
//!   and messages as an experiment file's `[methods.params]`), or a loaded one;
//! * `env::PyEnv` — one of emrl's domains (built through [`emrl::env::DomainSpec`]);
//! * `experiment::reproduce` — a shipped experiment, through the library's runner.
//!
//! The Gymnasium-facing parts (spaces, `gymnasium.Env` subclasses, `train`) are
//! Python, in `emrl/`. Every Rust error is a value here and becomes a Python
//! exception carrying the Rust message (`convert`): `ValueError` for bad input,
//! `RuntimeError` for a call out of order, `OSError` for files.

use pyo3::prelude::*;

mod agent;
mod convert;
mod env;
mod experiment;

#[pymodule]
fn _emrl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<agent::PyAgent>()?;
    m.add_class::<env::PyEnv>()?;
    m.add_function(wrap_pyfunction!(agent::load, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::derive_seed, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::reproduce, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::experiment_ids, m)?)?;
    m.add_function(wrap_pyfunction!(agent::bench_agent_steps, m)?)?;
    m.add_function(wrap_pyfunction!(env::env_names, m)?)?;
    m.add_function(wrap_pyfunction!(env::env_keys, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("saved_format_version", emrl::agent::saved::FORMAT_VERSION)?;
    Ok(())
}
