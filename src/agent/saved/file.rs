//! A saved agent's file: its JSON text written and read back, and the checks on
//! reading it. The header (format, version, method) is checked first so another
//! format or version is named as such; a file that does not deserialize has the
//! field at fault found part by part, so the error names the field.

use super::{field, DomainSpec, InputFile, LearnedState, SavedAgent, SavedError, TrainingInfo};
use super::{FORMAT, FORMAT_VERSION, SAVEABLE};
use crate::cluster::mixture::MixtureState;
use crate::features::{RbfGridParams, TileCodingParams};
use std::path::Path;

impl SavedAgent {
    /// The JSON text (pretty-printed).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a saved agent serialises")
    }

    /// Writes the file (via a temporary file in the same folder and a rename). A
    /// destination that is a symbolic link, a FIFO, a device or a folder is refused:
    /// only a regular file or a new name is written.
    pub fn save(&self, path: &Path) -> Result<(), SavedError> {
        let file = path.display().to_string();
        crate::experiment::files::replace(path, (self.to_json() + "\n").as_bytes()).map_err(|e| {
            match e {
                crate::experiment::ExperimentError::NotRegular { kind, .. } => SavedError::Io {
                    file,
                    message: format!(
                        "is {kind}; a saved agent is written only to a regular file or a new \
                         name, never through a link or into a special file: remove it, or \
                         choose another name"
                    ),
                },
                crate::experiment::ExperimentError::Io { cause, .. } => SavedError::Io {
                    file,
                    message: cause.to_string(),
                },
                e => SavedError::Io {
                    file,
                    message: e.to_string(),
                },
            }
        })
    }

    /// Reads and checks a file.
    pub fn load(path: &Path) -> Result<SavedAgent, SavedError> {
        let file = path.display().to_string();
        let text = read_capped(path, MAX_SAVED_BYTES).map_err(|message| SavedError::Io {
            file: file.clone(),
            message: format!("cannot read the saved agent: {message}"),
        })?;
        SavedAgent::from_json(&file, &text)
    }

    /// Parses and checks JSON text; `file` names the source in errors.
    pub fn from_json(file: &str, text: &str) -> Result<SavedAgent, SavedError> {
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| SavedError::Corrupt {
                file: file.into(),
                message: e.to_string(),
            })?;
        let obj = value
            .as_object()
            .ok_or_else(|| field(file, "(top level)", json_kind(&value), "a JSON object"))?;
        // The header first: a file of another format or version is named as such,
        // whatever the rest of its layout.
        match obj.get("format") {
            Some(serde_json::Value::String(s)) if s == FORMAT => {}
            Some(v) => {
                return Err(field(
                    file,
                    "format",
                    v,
                    format!("\"{FORMAT}\" (a file written by emrl train --save)"),
                ))
            }
            None => {
                return Err(field(
                    file,
                    "format",
                    "nothing",
                    format!("\"{FORMAT}\" (a file written by emrl train --save)"),
                ))
            }
        }
        match obj.get("format_version") {
            Some(v) if v.as_u64() == Some(FORMAT_VERSION) => {}
            Some(v) => {
                let ver = obj
                    .get("emrl_version")
                    .and_then(|v| v.as_str())
                    .unwrap_or("unknown");
                return Err(field(
                    file,
                    "format_version",
                    format!("{v} (written by emrl {ver})"),
                    format!("{FORMAT_VERSION} (this is emrl {}); re-train and save the agent with this version", env!("CARGO_PKG_VERSION")),
                ));
            }
            None => {
                return Err(field(
                    file,
                    "format_version",
                    "nothing",
                    FORMAT_VERSION.to_string(),
                ))
            }
        }
        let method = obj
            .get("method")
            .and_then(|m| m.as_str())
            .unwrap_or_default()
            .to_string();
        let Some(&(_, kind)) = SAVEABLE.iter().find(|(m, _)| *m == method) else {
            let found = obj
                .get("method")
                .map_or("nothing".to_string(), |v| v.to_string());
            let names: Vec<&str> = SAVEABLE.iter().map(|(m, _)| *m).collect();
            return Err(field(
                file,
                "method",
                found,
                format!("one of: {}", names.join(", ")),
            ));
        };
        // A key missing or unknown at the top level is the file's own error (serde's
        // path is then the root): name the key.
        let top = FIELDS
            .iter()
            .find(|k| !obj.contains_key(**k) && !OPTIONAL.contains(k))
            .map(|k| (k.to_string(), format!("missing field `{k}`")))
            .or_else(|| {
                obj.keys().find(|k| !FIELDS.contains(&k.as_str())).map(|k| {
                    let known: Vec<String> = FIELDS.iter().map(|f| format!("`{f}`")).collect();
                    let found =
                        format!("unknown field `{k}`, expected one of {}", known.join(", "));
                    (k.clone(), found)
                })
            });
        let located = top.or_else(|| locate_error(obj));
        let mut saved: SavedAgent = serde_path_to_error::deserialize(value).map_err(|e| {
            let (f, msg) = located.unwrap_or_else(|| {
                let path = e.path().to_string();
                let f = if path == "." { "(layout)".into() } else { path };
                (f, e.into_inner().to_string())
            });
            field(file, &f, msg, "the layout of format version 1")
        })?;
        if saved.state.kind() != kind {
            return Err(field(
                file,
                "state.kind",
                saved.state.kind(),
                format!("\"{kind}\" (the state of method '{method}')"),
            ));
        }
        saved.source = file.to_string();
        // Rebuilding checks every length and number.
        let policy = saved.policy_agent()?;
        saved.check_domain(&policy)?;
        Ok(saved)
    }
}

/// The keys of a saved-agent file, and those of them that may be left out.
const FIELDS: &[&str] = &[
    "format",
    "format_version",
    "emrl_version",
    "method",
    "params",
    "domain",
    "policy",
    "training",
    "state",
    "inputs",
];
const OPTIONAL: &[&str] = &["policy", "inputs"];

/// The largest saved-agent file read (bytes): a device such as `/dev/zero` is refused.
pub const MAX_SAVED_BYTES: u64 = 256 << 20;

/// Reads a UTF-8 text file of at most `max` bytes ([`crate::input::read_regular`]).
fn read_capped(path: &Path, max: u64) -> Result<String, String> {
    let bytes = crate::input::read_regular(path, max).map_err(|e| e.to_string())?;
    String::from_utf8(bytes).map_err(|e| format!("not UTF-8 text: {e}"))
}

/// The field at fault when the file does not deserialize: each part is tried on
/// its own (the state's main parts too), so a wrong type is named by its field.
fn locate_error(obj: &serde_json::Map<String, serde_json::Value>) -> Option<(String, String)> {
    fn try_as<T: serde::de::DeserializeOwned>(
        name: &str,
        v: Option<&serde_json::Value>,
    ) -> Option<(String, String)> {
        let v = v?;
        serde_json::from_value::<T>(v.clone())
            .err()
            .map(|e| (name.to_string(), e.to_string()))
    }
    let state = obj.get("state");
    let part = |k: &str| state.and_then(|s| s.get(k));
    try_as::<toml::Table>("params", obj.get("params"))
        .or_else(|| try_as::<DomainSpec>("domain", obj.get("domain")))
        .or_else(|| try_as::<Option<String>>("policy", obj.get("policy")))
        .or_else(|| try_as::<TrainingInfo>("training", obj.get("training")))
        .or_else(|| try_as::<Vec<InputFile>>("inputs", obj.get("inputs")))
        .or_else(|| try_as::<MixtureState>("state.mixture", part("mixture")))
        .or_else(|| try_as::<Vec<f64>>("state.weights", part("weights")))
        .or_else(|| try_as::<Vec<u64>>("state.departures", part("departures")))
        .or_else(|| try_as::<Vec<f64>>("state.theta", part("theta")))
        .or_else(|| try_as::<RbfGridParams>("state.rbf", part("rbf")))
        .or_else(|| try_as::<TileCodingParams>("state.tiles", part("tiles")))
        .or_else(|| try_as::<Vec<f64>>("state.centres", part("centres")))
        .or_else(|| try_as::<Vec<f64>>("state.q", part("q")))
        .or_else(|| try_as::<Vec<bool>>("state.known", part("known")))
        .or_else(|| try_as::<Vec<f64>>("state.bounds_low", part("bounds_low")))
        .or_else(|| try_as::<Vec<f64>>("state.bounds_high", part("bounds_high")))
        .or_else(|| try_as::<usize>("state.num_actions", part("num_actions")))
        .or_else(|| try_as::<LearnedState>("state", state))
}

fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}
