//! Seeded parallel trials.
//!
//! Each (method, trial) pair is one job. Its agent and environment streams derive
//! from `(seed, experiment, trial)` with [`derive_seed`] (roles `"agent"` and
//! `"env"`): common random numbers, so trial t of every method meets the same
//! starts and noise and methods compare pairwise; results do not depend on the
//! number of threads.
//! Jobs run on a local rayon pool of `jobs` threads; each writes its records to
//! `trials/<label>/<trial>.csv` (and its policy grid, where it records one, to
//! `trials/<label>/policy.<trial>.csv`) as it finishes, then their SHA-256 digests to
//! `manifest.json`; `episodes.csv` is assembled in (method order, trial, episode)
//! order at the end. Every file is written to a temporary name and renamed
//! ([`super::files`]), and a run holds an advisory lock on its folder (`run.lock`).
//!
//! **Resuming.** `run.json` records what the trial files depend on (the layout,
//! version, seed, episodes, domain, policy, methods, policy grid and the digests of
//! the files the domain reads). A rerun with the same `--out` and the same settings
//! skips every trial whose files match their digests in the manifest and hold
//! exactly the trial (its keys, every episode, finite values, the whole policy
//! grid); any other trial file is reported and its trial rerun. So a killed run
//! loses at most the trials that were running; the final files equal an unbroken
//! run's apart from `wall_s` of the rerun trials. Different settings are refused
//! rather than mixed: nothing written is overwritten by a different run.
//!
//! **Shards** ([`run_shard`], [`merge_experiment`]; the split is in [`super::shard`]).
//! A shard runs only its units, takes `run.lock` shared (so shards run together, but
//! not beside a whole run or a merge, which take it exclusively) and its own
//! `shard-K-of-N.lock`, and reads and writes what the shards share — `run.json`,
//! `shards.json` (their settings, which every later shard, merge or whole run must
//! match) and `manifest.json` (read-modify-write, with each trial file) — only under
//! `manifest.lock`. It assembles nothing. The merge runs no trial: it takes every
//! trial from its files by the resume rules, names any that are missing, and writes
//! what [`run_experiment`] writes.

use super::files;
use super::results::{self, EpisodeRecord, Summary};
use super::shard::ShardRun;
use super::spec::{ExperimentError, ExperimentSpec, MethodEntry};
use crate::agent::Agent;
use crate::env::{Bounds, Environment};
use crate::seed::derive_seed;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The true values at reference states, for the RMSE measure.
#[derive(Debug, Clone, PartialEq)]
pub struct ValueReference {
    pub states: Vec<Vec<f64>>,
    pub values: Vec<f64>,
}

impl ValueReference {
    /// RMSE of `V(s) = Q(s, 0)` against the reference.
    pub fn rmse(&self, agent: &dyn Agent, q: &mut [f64]) -> f64 {
        let mut sum = 0.0;
        for (s, v) in self.states.iter().zip(&self.values) {
            agent.q_values(s, q);
            sum += (q[0] - v).powi(2);
        }
        (sum / self.states.len().max(1) as f64).sqrt()
    }
}

/// Raster of a 2-d map for policy plots: `blocked[iy][ix]` over `bounds`, plus an
/// optional target rectangle `[x0, y0, x1, y1]`.
#[derive(Debug, Clone, PartialEq)]
pub struct MapRaster {
    pub bounds: Bounds,
    pub blocked: Vec<Vec<bool>>,
    pub target: Option<[f64; 4]>,
}

pub type EnvFactory = Box<dyn Fn(u64) -> Result<Box<dyn Environment>, String> + Send + Sync>;
pub type AgentFactory =
    Box<dyn Fn(&MethodEntry, &Bounds, usize, u64) -> Result<Box<dyn Agent>, String> + Send + Sync>;

/// What the runner needs to run an experiment: factories and per-domain extras.
pub struct Setup {
    /// Builds a fresh environment for a trial (the argument is the trial's env seed).
    pub make_env: EnvFactory,
    /// Builds a fresh agent for a trial.
    pub make_agent: AgentFactory,
    /// True values for the RMSE measure, if the domain has them.
    pub reference: Option<ValueReference>,
    /// The direction `(dx, dy)` of each action, for policy arrows.
    pub directions: Option<Vec<[f64; 2]>>,
    /// The map for policy plots.
    pub map: Option<MapRaster>,
    /// Digests of the content the domain reads from files (e.g. `domain.map`: its
    /// YAML and image), recorded in `run.json` so that a changed file is not resumed.
    pub inputs: BTreeMap<String, String>,
}

/// Options of a run (the CLI's flags).
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub trials: Option<usize>,
    pub episodes: Option<usize>,
    pub seed: Option<u64>,
    /// Threads; `None` = all cores.
    pub jobs: Option<usize>,
    pub quick: bool,
    /// The results root; the experiment writes to `<out>/<id>/`.
    pub out: PathBuf,
    /// Show a progress bar (only drawn when stderr is a terminal).
    pub progress: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            trials: None,
            episodes: None,
            seed: None,
            jobs: None,
            quick: false,
            out: PathBuf::from("results"),
            progress: false,
        }
    }
}

/// The greedy action at one grid point (`action = None` where the position is not free).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PolicyPoint {
    pub x: f64,
    pub y: f64,
    pub action: Option<usize>,
    pub dx: Option<f64>,
    pub dy: Option<f64>,
}

/// What one trial gives.
struct TrialOutput {
    records: Vec<EpisodeRecord>,
    policy: Option<Vec<PolicyPoint>>,
}

/// Runs one trial of `entry`: `episodes` episodes of a fresh agent on a fresh environment.
#[allow(clippy::too_many_arguments)]
fn run_trial(
    setup: &Setup,
    exp_id: &str,
    entry: &MethodEntry,
    trial: usize,
    episodes: usize,
    seed: u64,
    policy_grid: Option<[usize; 2]>,
    tick: &(dyn Fn() + Sync),
) -> Result<TrialOutput, String> {
    let label = entry.label();
    // Common random numbers: trial t of every method sees the same environment
    // stream (starts, noise) and the same agent stream, so methods are compared
    // pairwise on equal terms (the label is not part of the seed).
    let env_seed = derive_seed(seed, &[exp_id.into(), trial.into(), "env".into()]);
    let agent_seed = derive_seed(seed, &[exp_id.into(), trial.into(), "agent".into()]);
    let mut env = (setup.make_env)(env_seed)?;
    if policy_grid.is_some() && env.bounds().dim() < 2 {
        return Err(format!(
            "a policy map needs 2 or more state dimensions; {} has {}",
            env.name(),
            env.bounds().dim()
        ));
    }
    let mut agent = (setup.make_agent)(entry, env.bounds(), env.num_actions(), agent_seed)?;
    let cap = env.time_limit().unwrap_or(100_000);
    let mut q = vec![0.0; agent.num_actions().max(1)];
    let mut records = Vec::with_capacity(episodes);
    for episode in 1..=episodes {
        let t0 = Instant::now();
        let obs = env.reset(if episode == 1 { Some(env_seed) } else { None });
        let mut action = agent
            .begin_episode(&obs)
            .map_err(|e| format!("episode {episode}: {e}"))?;
        let (mut ret, mut steps) = (0.0, 0usize);
        let terminated = loop {
            let out = env
                .step(action)
                .map_err(|e| format!("episode {episode}, step {steps}: {e}"))?;
            steps += 1;
            ret += out.reward;
            // A cap for environments without a time limit of their own.
            let truncated = out.truncated || (!out.terminated && steps >= cap);
            match agent
                .step(out.reward, &out.observation, out.terminated, truncated)
                .map_err(|e| format!("episode {episode}: {e}"))?
            {
                Some(a) if !(out.terminated || truncated) => action = a,
                _ => break out.terminated,
            }
        };
        if !ret.is_finite() {
            return Err(format!("episode {episode}: non-finite return {ret}"));
        }
        let rmse = setup
            .reference
            .as_ref()
            .map(|r| r.rmse(agent.as_ref(), &mut q));
        if let Some(v) = rmse {
            if !v.is_finite() {
                return Err(format!(
                    "episode {episode}: non-finite value estimate (RMSE {v})"
                ));
            }
        }
        let diag = agent.diagnostics();
        records.push(EpisodeRecord {
            method: label.to_string(),
            trial,
            episode,
            ret,
            steps,
            terminated,
            basis_size: diag.basis_size,
            rmse,
            wall_s: t0.elapsed().as_secs_f64(),
            value_p10: diag.value_p10,
            value_p90: diag.value_p90,
            unknown_share: diag.unknown_share,
        });
        tick();
    }
    let policy = policy_grid
        .map(|g| greedy_grid(env.as_mut(), agent.as_ref(), g, setup.directions.as_deref()));
    Ok(TrialOutput { records, policy })
}

/// The greedy action at the centres of a `g[0] × g[1]` grid over the first two
/// dimensions of the bounds; a position is free when `set_state` accepts it.
fn greedy_grid(
    env: &mut dyn Environment,
    agent: &dyn Agent,
    g: [usize; 2],
    dirs: Option<&[[f64; 2]]>,
) -> Vec<PolicyPoint> {
    let b = env.bounds().clone();
    let mut out = Vec::with_capacity(g[0] * g[1]);
    for iy in 0..g[1] {
        for ix in 0..g[0] {
            let x = b.low[0] + (ix as f64 + 0.5) * b.range(0) / g[0] as f64;
            let y = b.low[1] + (iy as f64 + 0.5) * b.range(1) / g[1] as f64;
            let mut s = b
                .low
                .iter()
                .zip(&b.high)
                .map(|(l, h)| 0.5 * (l + h))
                .collect::<Vec<_>>();
            s[0] = x;
            s[1] = y;
            env.reset(None);
            let free = env.set_state(&s).is_ok();
            let action = free.then(|| agent.greedy_action(&s));
            let d = action.and_then(|a| dirs.and_then(|d| d.get(a)).copied());
            out.push(PolicyPoint {
                x,
                y,
                action,
                dx: d.map(|d| d[0]),
                dy: d.map(|d| d[1]),
            });
        }
    }
    out
}

/// Writes a policy grid as CSV (`x,y,action,dx,dy`; empty where not free), via a
/// temporary file and a rename.
pub fn write_policy(path: &Path, points: &[PolicyPoint]) -> Result<(), ExperimentError> {
    files::replace(path, &policy_bytes(path, points)?)
}

/// A policy grid as the bytes of its CSV file.
fn policy_bytes(path: &Path, points: &[PolicyPoint]) -> Result<Vec<u8>, ExperimentError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for p in points {
        w.serialize(p)
            .map_err(|e| ExperimentError::Other(format!("{}: {e}", path.display())))?;
    }
    w.into_inner()
        .map_err(|e| ExperimentError::Other(format!("{}: {e}", path.display())))
}

/// Reads a policy grid written by [`write_policy`]; refuses an empty grid and
/// non-finite coordinates.
pub fn read_policy(path: &Path) -> Result<Vec<PolicyPoint>, ExperimentError> {
    let bytes = std::fs::read(path).map_err(|e| ExperimentError::io(path, e))?;
    parse_policy(&bytes).map_err(|e| ExperimentError::Other(format!("{}: {e}", path.display())))
}

/// Parses and checks the bytes of a policy-grid file.
fn parse_policy(bytes: &[u8]) -> Result<Vec<PolicyPoint>, String> {
    let mut r = csv::Reader::from_reader(bytes);
    let header = r.headers().map_err(|e| e.to_string())?.clone();
    if header.iter().collect::<Vec<_>>() != ["x", "y", "action", "dx", "dy"] {
        return Err(
            "not a policy grid written by emrl (expected the header x,y,action,dx,dy)".into(),
        );
    }
    let points: Vec<PolicyPoint> = r
        .deserialize()
        .collect::<Result<_, _>>()
        .map_err(|e| e.to_string())?;
    if points.is_empty() {
        return Err("no grid points".into());
    }
    for (i, p) in points.iter().enumerate() {
        let finite = p.x.is_finite()
            && p.y.is_finite()
            && p.dx.is_none_or(f64::is_finite)
            && p.dy.is_none_or(f64::is_finite);
        if !finite {
            return Err(format!("row {}: non-finite value", i + 2));
        }
    }
    Ok(points)
}

/// Writes a map raster as CSV: a header `x0,y0,x1,y1,nx,ny,target_x0,target_y0,target_x1,target_y1`
/// line, then one line of `0`/`1` per row from the bottom (`1` = blocked).
pub fn write_map(path: &Path, map: &MapRaster) -> Result<(), ExperimentError> {
    let mut s = String::from("x0,y0,x1,y1,nx,ny,target_x0,target_y0,target_x1,target_y1\n");
    let ny = map.blocked.len();
    let nx = map.blocked.first().map_or(0, |r| r.len());
    let t = map
        .target
        .map(|t| t.map(|v| v.to_string()))
        .unwrap_or_else(|| std::array::from_fn(|_| String::new()));
    s += &format!(
        "{},{},{},{},{nx},{ny},{}\n",
        map.bounds.low[0],
        map.bounds.low[1],
        map.bounds.high[0],
        map.bounds.high[1],
        t.join(",")
    );
    for row in &map.blocked {
        s += &row
            .iter()
            .map(|b| if *b { "1" } else { "0" })
            .collect::<Vec<_>>()
            .join("");
        s.push('\n');
    }
    files::replace(path, s.as_bytes())
}

/// Reads a map written by [`write_map`].
pub fn read_map(path: &Path) -> Result<MapRaster, ExperimentError> {
    let text = std::fs::read_to_string(path).map_err(|e| ExperimentError::io(path, e))?;
    let bad = || {
        ExperimentError::Other(format!(
            "{}: not a map file written by emrl",
            path.display()
        ))
    };
    let mut lines = text.lines().skip(1);
    let head: Vec<&str> = lines.next().ok_or_else(bad)?.split(',').collect();
    if head.len() != 10 {
        return Err(bad());
    }
    let f = |i: usize| head[i].parse::<f64>().map_err(|_| bad());
    let bounds = Bounds::new(vec![f(0)?, f(1)?], vec![f(2)?, f(3)?]);
    let target = if head[6].is_empty() {
        None
    } else {
        Some([f(6)?, f(7)?, f(8)?, f(9)?])
    };
    let blocked: Vec<Vec<bool>> = lines
        .map(|l| l.chars().map(|c| c == '1').collect())
        .collect();
    Ok(MapRaster {
        bounds,
        blocked,
        target,
    })
}

/// The outcome of a run.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub dir: PathBuf,
    pub summary: Summary,
    /// Trials read back from an earlier, interrupted run instead of being rerun.
    pub resumed: usize,
}

/// The layout of a results folder: `run.json`, `manifest.json`, `run.lock` and
/// `trials/<label>/<trial>.csv`, `trials/<label>/policy.<trial>.csv`. (Layout 1,
/// before it, had `trials/run.json` and `trials/<label>.<trial>.csv`; it is not resumed.)
const LAYOUT: u32 = 2;

/// The trial files of `label`, trial `t`, under `tdir`: (records, policy grid). A
/// label is a folder name, so no two labels can share a file.
fn trial_paths(tdir: &Path, label: &str, t: usize) -> (PathBuf, PathBuf) {
    let d = tdir.join(label);
    (
        d.join(format!("{t}.csv")),
        d.join(format!("policy.{t}.csv")),
    )
}

/// What the trial files of a run depend on; a resumed run must match it exactly.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct RunFingerprint {
    /// The layout of the results folder ([`LAYOUT`]); 0 in records of versions before it.
    #[serde(default)]
    layout: u32,
    version: String,
    experiment: String,
    seed: u64,
    episodes: usize,
    domain: serde_json::Value,
    policy: Option<String>,
    methods: serde_json::Value,
    policy_map: serde_json::Value,
    /// Digests of the files the domain reads ([`Setup::inputs`]).
    #[serde(default)]
    inputs: BTreeMap<String, String>,
}

impl RunFingerprint {
    fn of(spec: &ExperimentSpec, setup: &Setup, seed: u64, episodes: usize) -> Self {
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
    fn digest(&self) -> String {
        files::digest(&serde_json::to_vec(self).unwrap_or_default())
    }

    /// The first field that differs from `other`, for the error message.
    fn first_difference(&self, other: &RunFingerprint) -> Option<&'static str> {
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
fn inputs_difference(old: &BTreeMap<String, String>, new: &BTreeMap<String, String>) -> String {
    let keys: std::collections::BTreeSet<&String> = old.keys().chain(new.keys()).collect();
    let changed: Vec<&str> = keys
        .into_iter()
        .filter(|k| old.get(*k) != new.get(*k))
        .map(|k| k.as_str())
        .collect();
    format!(" (the content of {} changed)", changed.join(", "))
}

/// Checks `<dir>/run.json` against this run (writing it for a fresh run).
fn check_fingerprint(dir: &Path, fp: &RunFingerprint) -> Result<(), ExperimentError> {
    let path = dir.join("run.json");
    let older = |found: &Path| {
        ExperimentError::Other(format!(
            "{}: these results were written by an older version of emrl (results layout 1, \
             trials/<label>.<trial>.csv), which this version ({}, layout {LAYOUT}) cannot resume; \
             to keep them, use another --out; to discard them, remove {}",
            found.display(),
            env!("CARGO_PKG_VERSION"),
            dir.display()
        ))
    };
    let old_record = dir.join("trials").join("run.json");
    if old_record.is_file() {
        return Err(older(&old_record));
    }
    match std::fs::read_to_string(&path) {
        Ok(text) => {
            let old: RunFingerprint = serde_json::from_str(&text).map_err(|e| {
                ExperimentError::Other(format!(
                    "{}: not a run record written by emrl ({e}); remove {} or use another --out",
                    path.display(),
                    dir.display()
                ))
            })?;
            if old.layout < LAYOUT {
                return Err(older(&path));
            }
            match old.first_difference(fp) {
                None => Ok(()),
                Some(field) => Err(ExperimentError::Other(format!(
                    "{}: these trial results were written with a different `{field}`{}; \
                     to keep them, use another --out; to discard them, remove {}",
                    path.display(),
                    if field == "inputs" {
                        inputs_difference(&old.inputs, &fp.inputs)
                    } else {
                        String::new()
                    },
                    dir.display()
                ))),
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let text = serde_json::to_string_pretty(fp)
                .map_err(|e| ExperimentError::Other(e.to_string()))?;
            files::replace(&path, (text + "\n").as_bytes())
        }
        Err(e) => Err(ExperimentError::io(&path, e)),
    }
}

/// The digests of the finished trial files (`manifest.json`), by `<label>/<trial>`.
/// A trial is taken from an earlier run only when its files still have the digests
/// recorded when they were written.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
struct Manifest {
    /// The digest of the run record the trials belong to (see [`RunFingerprint::digest`]).
    run: String,
    trials: BTreeMap<String, TrialDigest>,
}

/// The SHA-256 digests of one trial's files.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct TrialDigest {
    records: String,
    policy: Option<String>,
}

fn manifest_key(label: &str, trial: usize) -> String {
    format!("{label}/{trial}")
}

/// Reads the manifest of an earlier run (an empty one for a fresh run; an
/// unreadable one is reported, and every trial is then rerun).
fn read_manifest(path: &Path, id: &str, run: &str) -> Result<Manifest, ExperimentError> {
    let fresh = Manifest {
        run: run.to_string(),
        trials: BTreeMap::new(),
    };
    match std::fs::read(path) {
        Ok(bytes) => Ok(match serde_json::from_slice::<Manifest>(&bytes) {
            Ok(m) if m.run == run => m,
            Ok(_) => {
                eprintln!(
                    "{id}: {}: written for another run record than run.json; every trial is rerun",
                    path.display()
                );
                fresh
            }
            Err(e) => {
                eprintln!(
                    "{id}: {}: not a manifest written by emrl ({e}); every trial is rerun",
                    path.display()
                );
                fresh
            }
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(fresh),
        Err(e) => Err(ExperimentError::io(path, e)),
    }
}

fn write_manifest(path: &Path, m: &Manifest) -> Result<(), ExperimentError> {
    let text =
        serde_json::to_string_pretty(m).map_err(|e| ExperimentError::Other(e.to_string()))?;
    files::replace(path, (text + "\n").as_bytes())
}

/// What one trial's records must be: its keys, and whether it measures the RMSE.
struct Expected<'a> {
    label: &'a str,
    trial: usize,
    episodes: usize,
    rmse: bool,
}

/// Checks the records of one trial read back from its file: the keys
/// (method, trial, every episode once), and finite values.
fn check_records(records: &[EpisodeRecord], x: &Expected) -> Result<(), String> {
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
enum Earlier {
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
fn earlier_trial(
    records_path: &Path,
    policy: Option<(&Path, [usize; 2])>,
    expected: &Expected,
    recorded: Option<&TrialDigest>,
) -> Earlier {
    let bytes = match std::fs::read(records_path) {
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
            let bytes = match std::fs::read(path) {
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

/// Runs an experiment and writes `episodes.csv`, `curve.csv`, `summary.json` (and
/// policy grids) under `<out>/<id>/`. Plots are drawn from these files by
/// [`crate::plot`]; the CLI does both.
pub fn run_experiment(
    spec: &ExperimentSpec,
    setup: &Setup,
    opts: &RunOptions,
) -> Result<RunOutcome, ExperimentError> {
    match execute(spec, setup, opts, &Mode::Whole)? {
        Executed::Assembled(o) => Ok(*o),
        Executed::Shard(_) => Err(ExperimentError::Other(
            "internal: a whole run returned a shard's outcome".into(),
        )),
    }
}

/// Runs shard `run.shard` of an experiment: only its units (`run.units`), each into
/// its own trial files, with the manifest updated under `manifest.lock`; nothing is
/// assembled (see [`merge_experiment`]). Any number of shards may run into one
/// folder at once; each refuses settings that differ from those the folder's other
/// shards recorded in `shards.json`.
pub fn run_shard(
    spec: &ExperimentSpec,
    setup: &Setup,
    opts: &RunOptions,
    run: &ShardRun,
) -> Result<ShardOutcome, ExperimentError> {
    match execute(spec, setup, opts, &Mode::Shard(run))? {
        Executed::Shard(o) => Ok(o),
        Executed::Assembled(_) => Err(ExperimentError::Other(
            "internal: a shard returned an assembled outcome".into(),
        )),
    }
}

/// Assembles an experiment whose trials were run by shards: the same files as
/// [`run_experiment`] (equal but for `wall_s`; the summary's `wall_s` is then the
/// sum of the trials' times), from the trial files alone — no trial is run. If any
/// trial is not finished (or its file does not match the manifest), nothing is
/// written and the error ([`ExperimentError::MissingTrials`]) names them.
pub fn merge_experiment(
    spec: &ExperimentSpec,
    setup: &Setup,
    opts: &RunOptions,
) -> Result<RunOutcome, ExperimentError> {
    match execute(spec, setup, opts, &Mode::Merge)? {
        Executed::Assembled(o) => Ok(*o),
        Executed::Shard(_) => Err(ExperimentError::Other(
            "internal: a merge returned a shard's outcome".into(),
        )),
    }
}

/// What one shard did in one experiment.
#[derive(Debug, Clone)]
pub struct ShardOutcome {
    pub dir: PathBuf,
    /// Trials this shard ran.
    pub ran: usize,
    /// Trials of this shard read back from an earlier run of it.
    pub resumed: usize,
}

enum Mode<'a> {
    Whole,
    Shard(&'a ShardRun),
    Merge,
}

enum Executed {
    Assembled(Box<RunOutcome>),
    Shard(ShardOutcome),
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
    match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text).map(Some).map_err(|e| {
            ExperimentError::Other(format!(
                "{}: not a shard plan written by emrl ({e})",
                path.display()
            ))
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
fn check_plan(dir: &Path, plan: &ShardPlan, sharded: bool) -> Result<(), ExperimentError> {
    let path = dir.join(SHARD_PLAN_FILE);
    match std::fs::read_to_string(&path) {
        Ok(text) => {
            let old: ShardPlan = serde_json::from_str(&text).map_err(|e| {
                ExperimentError::Other(format!(
                    "{}: not a shard plan written by emrl ({e}); remove {} or use another --out",
                    path.display(),
                    dir.display()
                ))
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
                Some((field, was, now)) => Err(ExperimentError::Other(format!(
                    "{}: the shards of this folder were run with `{field}` = {was}, this run has \
                     {now}; run every shard and the merge with the same settings (--trials, \
                     --episodes, --seed, --quick, the N of --shard K/N and the same experiments), \
                     or use another --out",
                    path.display()
                ))),
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if !sharded {
                return Ok(());
            }
            let text = serde_json::to_string_pretty(plan)
                .map_err(|e| ExperimentError::Other(e.to_string()))?;
            files::replace(&path, (text + "\n").as_bytes())
        }
        Err(e) => Err(ExperimentError::io(&path, e)),
    }
}

/// What one job gives: its trial, or (in a merge) why it is not there.
enum JobOut {
    Done(Vec<EpisodeRecord>, Option<Vec<PolicyPoint>>),
    Skipped,
    Missing(String),
}

fn execute(
    spec: &ExperimentSpec,
    setup: &Setup,
    opts: &RunOptions,
    mode: &Mode,
) -> Result<Executed, ExperimentError> {
    let started = Instant::now();
    // Labels name folders and files: check them (and the rest) for a spec built in code.
    spec.check_fields(&format!("experiment {}", spec.id))?;
    let (trials, episodes) = spec.checked_scale(
        &format!("experiment {}", spec.id),
        opts.quick,
        opts.trials,
        opts.episodes,
    )?;
    let seed = opts.seed.unwrap_or(spec.seed);
    let dir = opts.out.join(&spec.id);
    let tdir = dir.join("trials");
    std::fs::create_dir_all(&dir).map_err(|e| ExperimentError::io(&dir, e))?;
    // One whole run (or merge) at a time per folder, or any number of shards: a run
    // that meets the other kind fails here, before it writes anything.
    let _locks = match mode {
        Mode::Whole | Mode::Merge => vec![files::lock_folder(&dir)?],
        Mode::Shard(r) => {
            let shared = files::lock_folder_shared(&dir)?;
            let own = files::try_lock_file(
                &dir.join(format!("shard-{}-of-{}.lock", r.shard.index, r.shard.count)),
                &format!("shard {}", r.shard),
            )?;
            vec![shared, own]
        }
    };
    let sharded = matches!(mode, Mode::Shard(_));
    let manifest_lock = dir.join(files::MANIFEST_LOCK_FILE);
    // Shards share run.json, shards.json and manifest.json: they read and write them
    // under manifest.lock only (a whole run or a merge holds the folder alone).
    let shared_files = || -> Result<Option<files::FolderLock>, ExperimentError> {
        if sharded {
            files::lock_file_waiting(&manifest_lock).map(Some)
        } else {
            Ok(None)
        }
    };
    std::fs::create_dir_all(&tdir).map_err(|e| ExperimentError::io(&tdir, e))?;
    let policy_trial = spec.policy_map.as_ref().map(|p| p.trial.min(trials - 1));
    let fingerprint = RunFingerprint::of(spec, setup, seed, episodes);
    let plan = ShardPlan {
        shards: match mode {
            Mode::Shard(r) => r.shard.count,
            _ => 1,
        },
        scope: match mode {
            Mode::Shard(r) => r.scope.clone(),
            _ => Vec::new(),
        },
        trials,
        episodes,
        seed,
        quick: opts.quick,
    };
    let manifest_path = dir.join("manifest.json");
    let earlier = {
        let _g = shared_files()?;
        check_fingerprint(&dir, &fingerprint)?;
        check_plan(&dir, &plan, sharded)?;
        read_manifest(&manifest_path, &spec.id, &fingerprint.digest())?
    };
    for entry in &spec.methods {
        let d = tdir.join(entry.label());
        std::fs::create_dir_all(&d).map_err(|e| ExperimentError::io(&d, e))?;
    }
    let resumed = std::sync::atomic::AtomicUsize::new(0);
    let ran = std::sync::atomic::AtomicUsize::new(0);
    // The manifest of this run: the earlier one, and each trial as it finishes. An
    // earlier entry whose file no longer matches is harmless: it is replaced when
    // that trial has been rerun. A shard writes its trial files and their digests
    // under manifest.lock, into the manifest as it is on disk then (other shards
    // add theirs), so a trial file always matches its recorded digest.
    let manifest = std::sync::Mutex::new(earlier.clone());
    let fp_digest = fingerprint.digest();
    let commit = |key: String,
                  policy: Option<(&Path, Vec<u8>)>,
                  records: (&Path, Vec<u8>)|
     -> Result<(), ExperimentError> {
        let _g = shared_files()?;
        let mut digest = TrialDigest {
            records: String::new(),
            policy: None,
        };
        // The files first, then their digests: a trial counts as finished once
        // the manifest records them.
        if let Some((path, bytes)) = &policy {
            files::replace(path, bytes)?;
            digest.policy = Some(files::digest(bytes));
        }
        files::replace(records.0, &records.1)?;
        digest.records = files::digest(&records.1);
        let mut m = manifest.lock().unwrap_or_else(|p| p.into_inner());
        if sharded {
            *m = read_manifest(&manifest_path, &spec.id, &fp_digest)?;
        }
        m.trials.insert(key, digest);
        write_manifest(&manifest_path, &m)
    };

    let bar = progress_bar(
        opts.progress,
        (spec.methods.len() * trials * episodes) as u64,
        &spec.id,
    );
    let tick = || bar.inc(1);
    let jobs: Vec<(usize, usize)> = (0..spec.methods.len())
        .flat_map(|m| (0..trials).map(move |t| (m, t)))
        .collect();
    let threads = opts.jobs.unwrap_or(0);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| ExperimentError::Other(format!("cannot start {threads} threads: {e}")))?;
    let outputs: Vec<Result<JobOut, ExperimentError>> = pool.install(|| {
        jobs.par_iter()
            .map(|&(m, t)| {
                let entry = &spec.methods[m];
                if let Mode::Shard(r) = mode {
                    if !r.units.contains(&(entry.label().to_string(), t)) {
                        bar.inc(episodes as u64);
                        return Ok(JobOut::Skipped);
                    }
                }
                let grid = if Some(t) == policy_trial {
                    spec.policy_map.as_ref().map(|p| p.grid)
                } else {
                    None
                };
                let (records_path, policy_path) = trial_paths(&tdir, entry.label(), t);
                let policy_path = grid.map(|_| policy_path);
                let policy = policy_path.as_deref().zip(grid);
                let key = manifest_key(entry.label(), t);
                let expected = Expected {
                    label: entry.label(),
                    trial: t,
                    episodes,
                    rmse: setup.reference.is_some(),
                };
                match earlier_trial(&records_path, policy, &expected, earlier.trials.get(&key)) {
                    Earlier::Complete(records, policy) => {
                        resumed.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        bar.inc(episodes as u64);
                        return Ok(JobOut::Done(records, policy));
                    }
                    Earlier::Damaged(why) if matches!(mode, Mode::Merge) => {
                        return Ok(JobOut::Missing(why))
                    }
                    Earlier::Missing if matches!(mode, Mode::Merge) => {
                        return Ok(JobOut::Missing(format!(
                            "{}: no such file",
                            records_path.display()
                        )))
                    }
                    Earlier::Damaged(why) => bar.suspend(|| {
                        eprintln!(
                            "{}: {why}; rerunning trial {t} of {}",
                            spec.id,
                            entry.label()
                        )
                    }),
                    Earlier::Missing => {}
                }
                let out = run_trial(setup, &spec.id, entry, t, episodes, seed, grid, &tick)
                    .map_err(|message| ExperimentError::Trial {
                        experiment: spec.id.clone(),
                        label: entry.label().to_string(),
                        trial: t,
                        message,
                    })?;
                let policy_file = match (&out.policy, &policy_path) {
                    (Some(p), Some(path)) => Some((path.as_path(), policy_bytes(path, p)?)),
                    _ => None,
                };
                let bytes = results::records_bytes(&records_path, &out.records)?;
                commit(key, policy_file, (&records_path, bytes))?;
                ran.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                Ok(JobOut::Done(out.records, out.policy))
            })
            .collect()
    });
    bar.finish_and_clear();
    let mut per_job = Vec::with_capacity(outputs.len());
    for o in outputs {
        per_job.push(o?);
    }
    if sharded {
        return Ok(Executed::Shard(ShardOutcome {
            dir,
            ran: ran.into_inner(),
            resumed: resumed.into_inner(),
        }));
    }
    // A merge needs every trial.
    let mut missing: Vec<(String, Vec<usize>)> = Vec::new();
    let mut first_why = None;
    for (&(m, t), o) in jobs.iter().zip(&per_job) {
        if let JobOut::Missing(why) = o {
            let label = spec.methods[m].label();
            match missing.last_mut() {
                Some((l, ts)) if l == label => ts.push(t),
                _ => missing.push((label.to_string(), vec![t])),
            }
            first_why.get_or_insert_with(|| why.clone());
        }
    }
    if !missing.is_empty() {
        return Err(ExperimentError::MissingTrials {
            experiment: spec.id.clone(),
            missing,
            why: first_why.unwrap_or_default(),
        });
    }

    // Assemble episodes.csv from the trials (as written to their files), in
    // (method order, trial, episode).
    let mut all = Vec::with_capacity(spec.methods.len() * trials * episodes);
    let mut methods = BTreeMap::new();
    let mut policies = Vec::new();
    let mut per_job = per_job.into_iter();
    for (m, entry) in spec.methods.iter().enumerate() {
        let mut per_trial = Vec::with_capacity(trials);
        for _ in 0..trials {
            let Some(JobOut::Done(r, p)) = per_job.next() else {
                return Err(ExperimentError::Other(
                    "internal: a (method, trial) job without its trial".into(),
                ));
            };
            if let Some(p) = p {
                policies.push((m, p));
            }
            per_trial.push(r);
        }
        let params = serde_json::to_value(&entry.params).unwrap_or(serde_json::Value::Null);
        methods.insert(
            entry.label().to_string(),
            results::summarise_method(&entry.method, params, &per_trial, &spec.measure),
        );
        all.extend(per_trial.into_iter().flatten());
    }
    results::write_records(&dir.join("episodes.csv"), &all)?;
    let order: Vec<String> = spec.methods.iter().map(|m| m.label().to_string()).collect();
    results::write_curves(
        &dir.join("curve.csv"),
        &results::curves(&all, &order, &spec.measure),
    )?;
    for (m, p) in &policies {
        write_policy(
            &dir.join(format!("policy-{}.csv", spec.methods[*m].label())),
            p,
        )?;
    }
    if let (Some(map), false) = (&setup.map, policies.is_empty()) {
        write_map(&dir.join("map.csv"), map)?;
    }
    let check = spec
        .check
        .as_ref()
        .and_then(|c| results::check_claim(c, &methods, &spec.measure));
    let wall_s = match mode {
        // The shards ran elsewhere: their trials' summed time (on one core).
        Mode::Merge => all.iter().map(|r| r.wall_s).sum(),
        _ => started.elapsed().as_secs_f64(),
    };
    let summary = Summary {
        experiment: spec.id.clone(),
        title: spec.title.clone(),
        claim: spec.claim.clone(),
        notes: spec.notes.clone(),
        measure: spec.measure.clone(),
        trials,
        episodes,
        seed,
        quick: opts.quick,
        version: env!("CARGO_PKG_VERSION").to_string(),
        domain: serde_json::to_value(&spec.domain).unwrap_or(serde_json::Value::Null),
        policy: spec.policy.clone(),
        method_order: order,
        methods,
        check,
        wall_s,
    };
    summary.write(&dir.join("summary.json"))?;
    Ok(Executed::Assembled(Box::new(RunOutcome {
        dir,
        summary,
        resumed: resumed.into_inner(),
    })))
}

fn progress_bar(show: bool, total: u64, id: &str) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !show || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total);
    let style = indicatif::ProgressStyle::with_template(
        "{prefix:>24} [{bar:40}] {pos}/{len} episodes, {elapsed} elapsed, ETA {eta}",
    )
    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
    .progress_chars("=> ");
    bar.set_style(style);
    bar.set_prefix(id.to_string());
    bar
}
