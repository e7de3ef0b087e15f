//! Seeded parallel trials.
//!
//! Each (method, trial) pair is one job. Its agent and environment streams derive
//! from `(seed, experiment, trial)` with [`derive_seed`] (roles `"agent"` and
//! `"env"`): common random numbers, so trial t of every method meets the same
//! starts and noise and methods compare pairwise; results do not depend on the
//! number of threads.
//! Jobs run on a local rayon pool of `jobs` threads; each writes its records to
//! `trials/<label>.<trial>.csv` (temporary name, then rename) as it finishes, and
//! `episodes.csv` is assembled from those files in (method order, trial, episode)
//! order at the end.
//!
//! **Resuming.** `trials/run.json` records what the trial files depend on (the
//! version, seed, episodes, domain, policy, methods and policy grid). A rerun with
//! the same `--out` and the same settings skips every trial whose file is complete
//! (all its episodes, and its policy grid where one is recorded), so a killed run
//! loses at most the trials that were running; the final files equal an unbroken
//! run's apart from `wall_s` of the rerun trials. Different settings are refused
//! rather than mixed: nothing written is overwritten by a different run.

use super::results::{self, EpisodeRecord, Summary};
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

/// Writes a policy grid as CSV (`x,y,action,dx,dy`; empty where not free).
pub fn write_policy(path: &Path, points: &[PolicyPoint]) -> Result<(), ExperimentError> {
    let tmp = path.with_extension("csv.tmp");
    {
        let mut w = csv::Writer::from_path(&tmp)
            .map_err(|e| ExperimentError::Other(format!("{}: {e}", tmp.display())))?;
        for p in points {
            w.serialize(p)
                .map_err(|e| ExperimentError::Other(format!("{}: {e}", tmp.display())))?;
        }
        w.flush().map_err(|e| ExperimentError::io(&tmp, e))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| ExperimentError::io(path, e))
}

/// Reads a policy grid written by [`write_policy`].
pub fn read_policy(path: &Path) -> Result<Vec<PolicyPoint>, ExperimentError> {
    let mut r = csv::Reader::from_path(path)
        .map_err(|e| ExperimentError::Other(format!("{}: {e}", path.display())))?;
    r.deserialize()
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| ExperimentError::Other(format!("{}: {e}", path.display())))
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
    std::fs::write(path, s).map_err(|e| ExperimentError::io(path, e))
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

/// What the trial files of a run depend on; a resumed run must match it exactly.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct RunFingerprint {
    version: String,
    experiment: String,
    seed: u64,
    episodes: usize,
    domain: serde_json::Value,
    policy: Option<String>,
    methods: serde_json::Value,
    policy_map: serde_json::Value,
}

impl RunFingerprint {
    fn of(spec: &ExperimentSpec, seed: u64, episodes: usize) -> Self {
        let json =
            |v: Result<serde_json::Value, serde_json::Error>| v.unwrap_or(serde_json::Value::Null);
        RunFingerprint {
            version: env!("CARGO_PKG_VERSION").to_string(),
            experiment: spec.id.clone(),
            seed,
            episodes,
            domain: json(serde_json::to_value(&spec.domain)),
            policy: spec.policy.clone(),
            methods: json(serde_json::to_value(&spec.methods)),
            policy_map: json(serde_json::to_value(&spec.policy_map)),
        }
    }

    /// The first field that differs from `other`, for the error message.
    fn first_difference(&self, other: &RunFingerprint) -> Option<&'static str> {
        [
            ("version", self.version != other.version),
            ("experiment", self.experiment != other.experiment),
            ("seed", self.seed != other.seed),
            ("episodes", self.episodes != other.episodes),
            ("domain", self.domain != other.domain),
            ("policy", self.policy != other.policy),
            ("methods", self.methods != other.methods),
            ("policy_map", self.policy_map != other.policy_map),
        ]
        .into_iter()
        .find(|(_, differs)| *differs)
        .map(|(name, _)| name)
    }
}

/// Checks `trials/run.json` against this run (writing it for a fresh run).
fn check_fingerprint(tdir: &Path, fp: &RunFingerprint) -> Result<(), ExperimentError> {
    let path = tdir.join("run.json");
    match std::fs::read_to_string(&path) {
        Ok(text) => {
            let old: RunFingerprint = serde_json::from_str(&text).map_err(|e| {
                ExperimentError::Other(format!("{}: not a run record written by emrl ({e}); remove the folder or use another --out", path.display()))
            })?;
            match old.first_difference(fp) {
                None => Ok(()),
                Some(field) => Err(ExperimentError::Other(format!(
                    "{}: these trial results were written with a different `{field}`; \
                     to keep them, use another --out; to discard them, remove {}",
                    path.display(),
                    tdir.display()
                ))),
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let tmp = path.with_extension("json.tmp");
            let text = serde_json::to_string_pretty(fp)
                .map_err(|e| ExperimentError::Other(e.to_string()))?;
            std::fs::write(&tmp, text).map_err(|e| ExperimentError::io(&tmp, e))?;
            std::fs::rename(&tmp, &path).map_err(|e| ExperimentError::io(&path, e))
        }
        Err(e) => Err(ExperimentError::io(&path, e)),
    }
}

/// A finished trial's records (and policy grid) from an earlier run, if complete.
fn completed_trial(
    records_path: &Path,
    policy_path: Option<&Path>,
    episodes: usize,
) -> Option<Option<Vec<PolicyPoint>>> {
    let records = results::read_records(records_path).ok()?;
    let mut seen: Vec<usize> = records.iter().map(|r| r.episode).collect();
    seen.sort_unstable();
    if seen != (1..=episodes).collect::<Vec<_>>() {
        return None;
    }
    match policy_path {
        None => Some(None),
        Some(p) => read_policy(p).ok().map(Some),
    }
}

fn label_file(label: &str) -> String {
    label.replace(['/', '\\'], "_")
}

/// Runs an experiment and writes `episodes.csv`, `curve.csv`, `summary.json` (and
/// policy grids) under `<out>/<id>/`. Plots are drawn from these files by
/// [`crate::plot`]; the CLI does both.
pub fn run_experiment(
    spec: &ExperimentSpec,
    setup: &Setup,
    opts: &RunOptions,
) -> Result<RunOutcome, ExperimentError> {
    let started = Instant::now();
    let (trials, episodes) = spec.scale(opts.quick, opts.trials, opts.episodes);
    let seed = opts.seed.unwrap_or(spec.seed);
    let dir = opts.out.join(&spec.id);
    let tdir = dir.join("trials");
    std::fs::create_dir_all(&tdir).map_err(|e| ExperimentError::io(&tdir, e))?;
    let policy_trial = spec.policy_map.as_ref().map(|p| p.trial.min(trials - 1));
    check_fingerprint(&tdir, &RunFingerprint::of(spec, seed, episodes))?;
    let resumed = std::sync::atomic::AtomicUsize::new(0);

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
    type JobResult = Result<(usize, Option<Vec<PolicyPoint>>), ExperimentError>;
    let outputs: Vec<JobResult> = pool.install(|| {
        jobs.par_iter()
            .map(|&(m, t)| {
                let entry = &spec.methods[m];
                let grid = if Some(t) == policy_trial {
                    spec.policy_map.as_ref().map(|p| p.grid)
                } else {
                    None
                };
                let records_path = tdir.join(format!("{}.{t}.csv", label_file(entry.label())));
                let policy_path = grid
                    .map(|_| tdir.join(format!("policy-{}.{t}.csv", label_file(entry.label()))));
                if let Some(policy) =
                    completed_trial(&records_path, policy_path.as_deref(), episodes)
                {
                    resumed.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    bar.inc(episodes as u64);
                    return Ok((m, policy));
                }
                let out = run_trial(setup, &spec.id, entry, t, episodes, seed, grid, &tick)
                    .map_err(|message| ExperimentError::Trial {
                        experiment: spec.id.clone(),
                        label: entry.label().to_string(),
                        trial: t,
                        message,
                    })?;
                // The policy grid first: a trial counts as complete once its records exist.
                if let (Some(p), Some(path)) = (&out.policy, &policy_path) {
                    write_policy(path, p)?;
                }
                results::write_records(&records_path, &out.records)?;
                Ok((m, out.policy))
            })
            .collect()
    });
    bar.finish_and_clear();
    let mut policies = Vec::new();
    for o in outputs {
        let (m, p) = o?;
        if let Some(p) = p {
            policies.push((m, p));
        }
    }

    // Assemble episodes.csv from the per-trial files, in (method order, trial, episode).
    let mut all = Vec::with_capacity(spec.methods.len() * trials * episodes);
    let mut methods = BTreeMap::new();
    for entry in &spec.methods {
        let mut per_trial = Vec::with_capacity(trials);
        for t in 0..trials {
            let mut r = results::read_records(
                &tdir.join(format!("{}.{t}.csv", label_file(entry.label()))),
            )?;
            r.sort_by_key(|r| r.episode);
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
            &dir.join(format!(
                "policy-{}.csv",
                label_file(spec.methods[*m].label())
            )),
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
        wall_s: started.elapsed().as_secs_f64(),
    };
    summary.write(&dir.join("summary.json"))?;
    Ok(RunOutcome {
        dir,
        summary,
        resumed: resumed.into_inner(),
    })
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
