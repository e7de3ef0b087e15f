//! Resuming a run: the run record (`run.json`) a rerun must match, the manifest of the
//! finished trials' digests (`manifest.json`), the checks that a trial file holds
//! exactly its trial, and the shard plan (`shards.json`) the shards of a folder share.
//! See [`super::runner`] for the rules.

use super::files;
use super::grids::parse_policy;
use super::results::EpisodeRecord;
use super::setup::Setup;
use super::spec::ExperimentError;
use super::spec::ExperimentSpec;
use super::trial::PolicyPoint;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The layout of a results folder: `run.json`, `manifest.json`, `run.lock` and
/// `trials/<label>/<trial>.csv`, `trials/<label>/policy.<trial>.csv`. (Layout 1,
/// before it, had `trials/run.json` and `trials/<label>.<trial>.csv`; it is not resumed.)
pub(super) const LAYOUT: u32 = 2;

/// The trial files of `label`, trial `t`, under `tdir`: (records, policy grid). A
/// label is a folder name, so no two labels can share a file.
pub(super) fn trial_paths(tdir: &Path, label: &str, t: usize) -> (PathBuf, PathBuf) {
    let d = tdir.join(label);
    (
        d.join(format!("{t}.csv")),
        d.join(format!("policy.{t}.csv")),
    )
}

/// What the trial files of a run depend on; a resumed run must match it exactly.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub(super) struct RunFingerprint {
    /// The layout of the results folder ([`LAYOUT`]); 0 in records of versions before it.
    #[serde(default)]
    pub(super) layout: u32,
    pub(super) version: String,
    pub(super) experiment: String,
    pub(super) seed: u64,
    pub(super) episodes: usize,
    pub(super) domain: serde_json::Value,
    pub(super) policy: Option<String>,
    pub(super) methods: serde_json::Value,
    pub(super) policy_map: serde_json::Value,
    /// Digests of the files the domain reads ([`Setup::inputs`]).
    #[serde(default)]
    pub(super) inputs: BTreeMap<String, String>,
}

impl RunFingerprint {
    pub(super) fn of(spec: &ExperimentSpec, setup: &Setup, seed: u64, episodes: usize) -> Self {
        let json =
            |v: Result<serde_json::Value, serde_json::Error>| v.unwrap_or(serde_json::Value::Null);
        RunFingerprint {
            layout: LAYOUT,
            version: env!("CARGO_PKG_VERSION").to_string(),
            experiment: spec.id.clone(),
            seed,
            episodes,
            domain: json(serde_json::to_value(&spec.domain)),
            policy: spec.policy.clone(),
            methods: json(serde_json::to_value(&spec.methods)),
            policy_map: json(serde_json::to_value(&spec.policy_map)),
            inputs: setup.inputs.clone(),
        }
    }

    /// A digest of the record, which binds a manifest to its run.
    pub(super) fn digest(&self) -> String {
        files::digest(&serde_json::to_vec(self).unwrap_or_default())
    }

    /// The first field that differs from `other`, for the error message.
    pub(super) fn first_difference(&self, other: &RunFingerprint) -> Option<&'static str> {
        [
            ("layout", self.layout != other.layout),
            ("version", self.version != other.version),
            ("experiment", self.experiment != other.experiment),
            ("seed", self.seed != other.seed),
            ("episodes", self.episodes != other.episodes),
            ("domain", self.domain != other.domain),
            ("policy", self.policy != other.policy),
            ("methods", self.methods != other.methods),
            ("policy_map", self.policy_map != other.policy_map),
            ("inputs", self.inputs != other.inputs),
        ]
        .into_iter()
        .find(|(_, differs)| *differs)
        .map(|(name, _)| name)
    }
}

/// Which input files changed, for the message: ` (the content of domain.map changed)`.
pub(super) fn inputs_difference(
    old: &BTreeMap<String, String>,
    new: &BTreeMap<String, String>,
) -> String {
    let keys: std::collections::BTreeSet<&String> = old.keys().chain(new.keys()).collect();
    let changed: Vec<&str> = keys
        .into_iter()
        .filter(|k| old.get(*k) != new.get(*k))
        .map(|k| k.as_str())
        .collect();
    format!(" (the content of {} changed)", changed.join(", "))
}

/// Checks `<dir>/run.json` against this run (writing it for a fresh run).
pub(super) fn check_fingerprint(dir: &Path, fp: &RunFingerprint) -> Result<(), ExperimentError> {
    let path = dir.join("run.json");
    let older = |found: &Path| ExperimentError::OlderLayout {
        found: found.display().to_string(),
        version: env!("CARGO_PKG_VERSION").to_string(),
        layout: LAYOUT,
        dir: dir.display().to_string(),
    };
    let old_record = dir.join("trials").join("run.json");
    if old_record.is_file() {
        return Err(older(&old_record));
    }
    match crate::input::read_to_string(&path) {
        Ok(text) => {
            let old: RunFingerprint = serde_json::from_str(&text).map_err(|e| {
                ExperimentError::damaged(
                    &path,
                    format!(
                        "not a run record written by emrl ({e}); remove {} or use another --out",
                        dir.display()
                    ),
                )
            })?;
            if old.layout < LAYOUT {
                return Err(older(&path));
            }
            match old.first_difference(fp) {
                None => Ok(()),
                Some(field) => Err(ExperimentError::DifferentRun {
                    path: path.display().to_string(),
                    field: field.to_string(),
                    detail: if field == "inputs" {
                        inputs_difference(&old.inputs, &fp.inputs)
                    } else {
                        String::new()
                    },
                    dir: dir.display().to_string(),
                }),
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let text =
                serde_json::to_string_pretty(fp).map_err(|e| ExperimentError::json(&path, e))?;
            files::replace(&path, (text + "\n").as_bytes())
        }
        Err(e) => Err(ExperimentError::io(&path, e)),
    }
}

/// The digests of the finished trial files (`manifest.json`), by `<label>/<trial>`.
/// A trial is taken from an earlier run only when its files still have the digests
/// recorded when they were written.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub(super) struct Manifest {
    /// The digest of the run record the trials belong to (see [`RunFingerprint::digest`]).
    pub(super) run: String,
    pub(super) trials: BTreeMap<String, TrialDigest>,
}

/// The SHA-256 digests of one trial's files.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub(super) struct TrialDigest {
    pub(super) records: String,
    pub(super) policy: Option<String>,
}

pub(super) fn manifest_key(label: &str, trial: usize) -> String {
    format!("{label}/{trial}")
}

/// Reads the manifest of an earlier run (an empty one for a fresh run; an
/// unreadable one is reported, and every trial is then rerun — or, for a `merge`,
/// which runs none, counted as not finished).
pub(super) fn read_manifest(
    path: &Path,
    id: &str,
    run: &str,
    merge: bool,
) -> Result<Manifest, ExperimentError> {
    let then = if merge {
        "no trial it lists counts as finished (a merge runs no trials: rerun the shards, then merge)"
    } else {
        "every trial is rerun"
    };
    let fresh = Manifest {
        run: run.to_string(),
        trials: BTreeMap::new(),
    };
    match crate::input::read(path) {
        Ok(bytes) => Ok(match serde_json::from_slice::<Manifest>(&bytes) {
            Ok(m) if m.run == run => m,
            Ok(_) => {
                eprintln!(
                    "{id}: {}: written for another run record than run.json; {then}",
                    path.display()
                );
                fresh
            }
            Err(e) => {
                eprintln!(
                    "{id}: {}: not a manifest written by emrl ({e}); {then}",
                    path.display()
                );
                fresh
            }
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(fresh),
        Err(e) => Err(ExperimentError::io(path, e)),
    }
}

pub(super) fn write_manifest(path: &Path, m: &Manifest) -> Result<(), ExperimentError> {
    let text = serde_json::to_string_pretty(m).map_err(|e| ExperimentError::json(path, e))?;
    files::replace(path, (text + "\n").as_bytes())
}

/// What one trial's records must be: its keys, and whether it measures the RMSE.
pub(super) struct Expected<'a> {
    pub(super) label: &'a str,
    pub(super) trial: usize,
    pub(super) episodes: usize,
    pub(super) rmse: bool,
}

/// Checks the records of one trial read back from its file: the keys
/// (method, trial, every episode once), and finite values.
pub(super) fn check_records(records: &[EpisodeRecord], x: &Expected) -> Result<(), String> {
    if records.len() != x.episodes {
        return Err(format!(
            "{} rows, expected one per episode 1..={}",
            records.len(),
            x.episodes
        ));
    }
    for (i, r) in records.iter().enumerate() {
        let row = format!("the row of episode {}", r.episode);
        if r.method != x.label || r.trial != x.trial {
            return Err(format!(
                "{row}: method '{}', trial {}; expected method '{}', trial {}",
                r.method, r.trial, x.label, x.trial
            ));
        }
        if r.episode != i + 1 {
            return Err(format!(
                "episodes not 1..={} each once (found {} where {} was expected)",
                x.episodes,
                r.episode,
                i + 1
            ));
        }
        if !r.ret.is_finite() || !r.wall_s.is_finite() || r.wall_s < 0.0 {
            return Err(format!(
                "{row}: return {}, wall_s {}; expected finite numbers",
                r.ret, r.wall_s
            ));
        }
        match (r.rmse, x.rmse) {
            (Some(v), true) if v.is_finite() && v >= 0.0 => {}
            (None, false) => {}
            (v, want) => {
                return Err(format!(
                    "{row}: rmse {v:?}; expected {}",
                    if want {
                        "a finite number >= 0"
                    } else {
                        "none (this experiment does not measure it)"
                    }
                ))
            }
        }
    }
    Ok(())
}

/// What an earlier run left of one trial.
pub(super) enum Earlier {
    /// No trial file: the trial has not finished.
    Missing,
    /// A file that is not a complete trial of this run (why): the trial is rerun.
    Damaged(String),
    /// A complete trial: its records sorted by episode, and its policy grid where one is recorded.
    Complete(Vec<EpisodeRecord>, Option<Vec<PolicyPoint>>),
}

/// Reads the files of a trial finished by an earlier run and checks that they hold
/// exactly what this run would write: the digests recorded in the manifest when they
/// were written, every episode once with the right keys and finite values, and the
/// whole policy grid.
pub(super) fn earlier_trial(
    records_path: &Path,
    policy: Option<(&Path, [usize; 2])>,
    expected: &Expected,
    recorded: Option<&TrialDigest>,
) -> Earlier {
    let bytes = match crate::input::read(records_path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Earlier::Missing,
        Err(e) => return Earlier::Damaged(format!("{}: {e}", records_path.display())),
    };
    let damaged = |path: &Path, why: String| Earlier::Damaged(format!("{}: {why}", path.display()));
    let mut records: Vec<EpisodeRecord> = match csv::Reader::from_reader(&bytes[..])
        .deserialize()
        .collect::<Result<_, _>>()
    {
        Ok(r) => r,
        Err(e) => return damaged(records_path, e.to_string()),
    };
    records.sort_by_key(|r| r.episode);
    if let Err(why) = check_records(&records, expected) {
        return damaged(records_path, why);
    }
    let records_digest = files::digest(&bytes);
    let Some(recorded) = recorded else {
        return damaged(
            records_path,
            "not recorded as finished in the run's manifest.json".into(),
        );
    };
    if recorded.records != records_digest {
        return damaged(
            records_path,
            "does not match the digest recorded when it was written (edited or damaged)".into(),
        );
    }
    let grid = match policy {
        None => None,
        Some((path, g)) => {
            let bytes = match crate::input::read(path) {
                Ok(b) => b,
                Err(e) => return damaged(path, e.to_string()),
            };
            if recorded.policy.as_deref() != Some(files::digest(&bytes).as_str()) {
                return damaged(
                    path,
                    "does not match the digest recorded when it was written (edited or damaged)"
                        .into(),
                );
            }
            match parse_policy(&bytes) {
                Ok(p) if p.len() == g[0] * g[1] => Some(p),
                Ok(p) => {
                    return damaged(
                        path,
                        format!(
                            "{} grid points, expected {} ({} x {})",
                            p.len(),
                            g[0] * g[1],
                            g[0],
                            g[1]
                        ),
                    )
                }
                Err(e) => return damaged(path, e),
            }
        }
    };
    Earlier::Complete(records, grid)
}

/// The settings of the shards that write into one experiment folder (`shards.json`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShardPlan {
    /// N, the number of shards.
    pub shards: usize,
    /// The experiments the run was split over, in order.
    pub scope: Vec<String>,
    pub trials: usize,
    pub episodes: usize,
    pub seed: u64,
    pub quick: bool,
}

/// The shard plan of an experiment folder (`<dir>/shards.json`), if shards wrote into it.
pub fn read_shard_plan(dir: &Path) -> Result<Option<ShardPlan>, ExperimentError> {
    let path = dir.join(SHARD_PLAN_FILE);
    match crate::input::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text).map(Some).map_err(|e| {
            ExperimentError::damaged(&path, format!("not a shard plan written by emrl ({e})"))
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(ExperimentError::io(&path, e)),
    }
}

/// The name of the shard plan record in an experiment folder.
pub const SHARD_PLAN_FILE: &str = "shards.json";

/// Checks `<dir>/shards.json` against this run: a shard writes it when it is absent and
/// otherwise must match it in every field; an unsharded run or a merge must match its
/// trials, episodes, seed and quick (when there is one).
pub(super) fn check_plan(
    dir: &Path,
    plan: &ShardPlan,
    sharded: bool,
) -> Result<(), ExperimentError> {
    let path = dir.join(SHARD_PLAN_FILE);
    match crate::input::read_to_string(&path) {
        Ok(text) => {
            let old: ShardPlan = serde_json::from_str(&text).map_err(|e| {
                ExperimentError::damaged(
                    &path,
                    format!(
                        "not a shard plan written by emrl ({e}); remove {} or use another --out",
                        dir.display()
                    ),
                )
            })?;
            let show_scope = |s: &[String]| s.join(", ");
            let mut diffs: Vec<(&str, String, String)> = vec![
                ("trials", old.trials.to_string(), plan.trials.to_string()),
                (
                    "episodes",
                    old.episodes.to_string(),
                    plan.episodes.to_string(),
                ),
                ("seed", old.seed.to_string(), plan.seed.to_string()),
                ("quick", old.quick.to_string(), plan.quick.to_string()),
            ];
            if sharded {
                diffs.push(("shards", old.shards.to_string(), plan.shards.to_string()));
                diffs.push(("scope", show_scope(&old.scope), show_scope(&plan.scope)));
            }
            match diffs.into_iter().find(|(_, a, b)| a != b) {
                None => Ok(()),
                Some((field, was, now)) => Err(ExperimentError::DifferentShards {
                    path: path.display().to_string(),
                    field: field.to_string(),
                    was,
                    now,
                }),
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if !sharded {
                return Ok(());
            }
            let text =
                serde_json::to_string_pretty(plan).map_err(|e| ExperimentError::json(&path, e))?;
            files::replace(&path, (text + "\n").as_bytes())
        }
        Err(e) => Err(ExperimentError::io(&path, e)),
    }
}
