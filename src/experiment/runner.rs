//! Seeded parallel trials.
//!
//! Each (method, trial) pair is one job. Its agent and environment streams derive
//! from `(seed, experiment, trial)` with [`derive_seed`](crate::seed::derive_seed) (roles `"agent"` and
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
use super::grids::policy_bytes;
use super::results::{self, EpisodeRecord, Summary};
use super::resume::{
    check_fingerprint, check_plan, earlier_trial, manifest_key, read_manifest, trial_paths,
    write_manifest, Earlier, Expected, Manifest, RunFingerprint, TrialDigest,
};
use super::shard::ShardRun;
use super::spec::{ExperimentError, ExperimentSpec};
use super::trial::run_trial;
use crate::env::{DomainSpec, Goal};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

// The runner's parts, where they were before the split by concern.
pub use super::errors::TrialError;
pub use super::grids::{read_map, read_policy, write_map, write_policy};
pub use super::resume::{read_shard_plan, ShardPlan, SHARD_PLAN_FILE};
pub use super::setup::{AgentFactory, EnvFactory, MapRaster, Setup, ValueReference};
pub use super::trial::{PolicyPoint, TRIAL_STEP_CAP};

/// The most worker threads a run starts, whatever `--jobs` says (a run also never
/// starts more threads than it has trials to run).
pub const MAX_THREADS: usize = 256;

/// Options of a run (the CLI's flags).
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub trials: Option<usize>,
    pub episodes: Option<usize>,
    pub seed: Option<u64>,
    /// Threads; `None` = all cores. Capped at the number of trials to run and at
    /// [`MAX_THREADS`].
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

/// The outcome of a run.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct RunOutcome {
    pub dir: PathBuf,
    pub summary: Summary,
    /// Trials read back from an earlier, interrupted run instead of being rerun.
    pub resumed: usize,
}

/// Runs an experiment and writes `episodes.csv`, `curve.csv`, `summary.json` (and
/// policy grids) under `<out>/<id>/`. Plots are drawn from these files by
/// `crate::plot` (feature `cli`); the CLI does both.
pub fn run_experiment(
    spec: &ExperimentSpec,
    setup: &Setup,
    opts: &RunOptions,
) -> Result<RunOutcome, ExperimentError> {
    match execute(spec, setup, opts, &Mode::Whole)? {
        Executed::Assembled(o) => Ok(*o),
        Executed::Shard(_) => Err(ExperimentError::Internal(
            "a whole run returned a shard's outcome",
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
        Executed::Assembled(_) => Err(ExperimentError::Internal(
            "a shard returned an assembled outcome",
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
        Executed::Shard(_) => Err(ExperimentError::Internal(
            "a merge returned a shard's outcome",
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

/// Which run of an experiment: all of it, one shard of it, or the merge of its shards.
enum Mode<'a> {
    Whole,
    Shard(&'a ShardRun),
    Merge,
}

enum Executed {
    Assembled(Box<RunOutcome>),
    Shard(ShardOutcome),
}

/// A run in three steps: settle what it will do ([`RunPlan::new`]), open its folder
/// ([`open_folder`]) and run (or read back) its trials ([`run_trials`]); then a shard
/// reports what it did, and a whole run or a merge assembles the results
/// ([`assemble`]). The folder's locks are held until the end.
fn execute(
    spec: &ExperimentSpec,
    setup: &Setup,
    opts: &RunOptions,
    mode: &Mode,
) -> Result<Executed, ExperimentError> {
    let started = Instant::now();
    let plan = RunPlan::new(spec, setup, opts, mode)?;
    let folder = open_folder(&plan)?;
    let done = run_trials(&plan, &folder)?;
    let executed = match mode {
        Mode::Shard(_) => Executed::Shard(ShardOutcome {
            dir: plan.dir.clone(),
            ran: done.count(true),
            resumed: done.count(false),
        }),
        Mode::Whole | Mode::Merge => Executed::Assembled(Box::new(assemble(&plan, done, started)?)),
    };
    drop(folder);
    Ok(executed)
}

/// What a run will do, settled before it touches its folder: the checked scale, the
/// seed, the folders, the (method, trial) jobs and which of them it computes, and the
/// records (`run.json`, `shards.json`) its folder must match.
struct RunPlan<'a> {
    spec: &'a ExperimentSpec,
    setup: &'a Setup,
    mode: &'a Mode<'a>,
    trials: usize,
    episodes: usize,
    seed: u64,
    quick: bool,
    /// `<out>/<id>`, and its `trials` folder.
    dir: PathBuf,
    tdir: PathBuf,
    /// The trial whose policy grid is recorded, where the experiment records one.
    policy_trial: Option<usize>,
    fingerprint: RunFingerprint,
    shard_plan: ShardPlan,
    /// Every (method, trial) job, in (method order, trial) order.
    jobs: Vec<Job>,
    /// Worker threads.
    threads: usize,
    progress: bool,
}

/// One (method, trial) pair of a run.
#[derive(Clone, Copy)]
struct Job {
    method: usize,
    trial: usize,
    /// Whether this run is to have the trial: a shard has only its units (it skips
    /// the others); a whole run and a merge have every trial.
    ours: bool,
}

impl<'a> RunPlan<'a> {
    fn new(
        spec: &'a ExperimentSpec,
        setup: &'a Setup,
        opts: &RunOptions,
        mode: &'a Mode<'a>,
    ) -> Result<Self, ExperimentError> {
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
        let shard_plan = ShardPlan {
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
        let jobs: Vec<Job> = spec
            .methods
            .iter()
            .enumerate()
            .flat_map(|(m, entry)| {
                (0..trials).map(move |t| Job {
                    method: m,
                    trial: t,
                    ours: match mode {
                        Mode::Shard(r) => r.units.contains(&(entry.label().to_string(), t)),
                        Mode::Whole | Mode::Merge => true,
                    },
                })
            })
            .collect();
        // Never more threads than jobs to run, nor than MAX_THREADS (#26: `--jobs 100000`
        // started 100000 threads for 2 trials); the default is one per core.
        let wanted = opts.jobs.unwrap_or_else(|| {
            std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
        });
        let threads = wanted.min(jobs.len()).clamp(1, MAX_THREADS);
        Ok(RunPlan {
            spec,
            setup,
            mode,
            trials,
            episodes,
            seed,
            quick: opts.quick,
            dir,
            tdir,
            policy_trial: spec.policy_map.as_ref().map(|p| p.trial.min(trials - 1)),
            fingerprint: RunFingerprint::of(spec, setup, seed, episodes),
            shard_plan,
            jobs,
            threads,
            progress: opts.progress,
        })
    }

    fn sharded(&self) -> bool {
        matches!(self.mode, Mode::Shard(_))
    }

    fn merge(&self) -> bool {
        matches!(self.mode, Mode::Merge)
    }

    fn manifest_path(&self) -> PathBuf {
        self.dir.join("manifest.json")
    }

    /// Shards share run.json, shards.json and manifest.json: they read and write them
    /// under manifest.lock only (a whole run or a merge holds the folder alone).
    fn shared_files(&self) -> Result<Option<files::FolderLock>, ExperimentError> {
        if self.sharded() {
            files::lock_file_waiting(&self.dir.join(files::MANIFEST_LOCK_FILE)).map(Some)
        } else {
            Ok(None)
        }
    }
}

/// A run's folder, open: its locks, and the manifest an earlier run left.
struct Folder {
    _locks: Vec<files::FolderLock>,
    earlier: Manifest,
}

/// Makes the run's folders, takes its locks and checks the folder's records against
/// the plan; returns the manifest of the trials an earlier run finished.
fn open_folder(plan: &RunPlan) -> Result<Folder, ExperimentError> {
    let spec = plan.spec;
    let dir = &plan.dir;
    // `<out>/<id>`, `trials` and `trials/<label>` must be real folders: a link there
    // is refused, never followed out of the results folder.
    files::ensure_folder(dir)?;
    // One whole run (or merge) at a time per folder, or any number of shards: a run
    // that meets the other kind fails here, before it writes anything.
    let locks = match plan.mode {
        Mode::Whole | Mode::Merge => vec![files::lock_folder(dir)?],
        Mode::Shard(r) => {
            let shared = files::lock_folder_shared(dir)?;
            let own = files::try_lock_file(
                &dir.join(format!("shard-{}-of-{}.lock", r.shard.index, r.shard.count)),
                &format!("shard {}", r.shard),
            )?;
            vec![shared, own]
        }
    };
    files::ensure_folder(&plan.tdir)?;
    let earlier = {
        let _g = plan.shared_files()?;
        check_fingerprint(dir, &plan.fingerprint)?;
        check_plan(dir, &plan.shard_plan, plan.sharded())?;
        read_manifest(
            &plan.manifest_path(),
            &spec.id,
            &plan.fingerprint.digest(),
            plan.merge(),
        )?
    };
    for entry in &spec.methods {
        let d = plan.tdir.join(entry.label());
        files::ensure_folder(&d)?;
    }
    Ok(Folder {
        _locks: locks,
        earlier,
    })
}

/// What one job gives: its trial, or (in a merge) why it is not there.
enum JobOut {
    /// The trial: run now (`fresh`), or read back from an earlier run's files.
    Done {
        records: Vec<EpisodeRecord>,
        policy: Option<Vec<PolicyPoint>>,
        fresh: bool,
    },
    /// Not this shard's.
    Skipped,
    Missing(String),
}

/// What each job gave, in the plan's job order.
struct Trials {
    per_job: Vec<JobOut>,
}

impl Trials {
    /// How many trials were run now (`fresh`) or read back from an earlier run.
    fn count(&self, fresh: bool) -> usize {
        let of = |o: &&JobOut| matches!(o, JobOut::Done { fresh: f, .. } if *f == fresh);
        self.per_job.iter().filter(of).count()
    }
}

/// The manifest of a run as its trials finish: the earlier one, and each trial as it
/// finishes. An earlier entry whose file no longer matches is harmless: it is
/// replaced when that trial has been rerun. A shard writes its trial files and their
/// digests under manifest.lock, into the manifest as it is on disk then (other shards
/// add theirs), so a trial file always matches its recorded digest.
struct ManifestWriter<'p> {
    plan: &'p RunPlan<'p>,
    path: PathBuf,
    run: String,
    manifest: Mutex<Manifest>,
}

impl ManifestWriter<'_> {
    /// Writes a finished trial's files, then records their digests under `key`: a
    /// trial counts as finished once the manifest records them.
    fn commit(
        &self,
        key: String,
        policy: Option<(&Path, Vec<u8>)>,
        records: (&Path, Vec<u8>),
    ) -> Result<(), ExperimentError> {
        let _g = self.plan.shared_files()?;
        let mut digest = TrialDigest {
            records: String::new(),
            policy: None,
        };
        if let Some((path, bytes)) = &policy {
            files::replace(path, bytes)?;
            digest.policy = Some(files::digest(bytes));
        }
        files::replace(records.0, &records.1)?;
        digest.records = files::digest(&records.1);
        let mut m = self.manifest.lock().unwrap_or_else(|p| p.into_inner());
        if self.plan.sharded() {
            *m = read_manifest(&self.path, &self.plan.spec.id, &self.run, false)?;
        }
        m.trials.insert(key, digest);
        write_manifest(&self.path, &m)
    }
}

/// Runs the plan's jobs on a pool of its threads: each reads its trial back where an
/// earlier run finished it, and otherwise runs it and commits its files (a merge runs
/// none: it names the missing). The first error, in job order, is the run's.
fn run_trials(plan: &RunPlan, folder: &Folder) -> Result<Trials, ExperimentError> {
    let spec = plan.spec;
    let writer = ManifestWriter {
        plan,
        path: plan.manifest_path(),
        run: plan.fingerprint.digest(),
        manifest: Mutex::new(folder.earlier.clone()),
    };
    let bar = progress_bar(
        plan.progress,
        (spec.methods.len() * plan.trials * plan.episodes) as u64,
        &spec.id,
    );
    let threads = plan.threads;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|cause| ExperimentError::Threads { threads, cause })?;
    let outputs: Vec<Result<JobOut, ExperimentError>> = pool.install(|| {
        plan.jobs
            .par_iter()
            .map(|&job| run_job(plan, &folder.earlier, job, &writer, &bar))
            .collect()
    });
    bar.finish_and_clear();
    let mut per_job = Vec::with_capacity(outputs.len());
    for o in outputs {
        per_job.push(o?);
    }
    Ok(Trials { per_job })
}

/// One job: its trial read back from an earlier run's files, or run and committed.
fn run_job(
    plan: &RunPlan,
    earlier: &Manifest,
    job: Job,
    writer: &ManifestWriter,
    bar: &Progress,
) -> Result<JobOut, ExperimentError> {
    let spec = plan.spec;
    let (episodes, t) = (plan.episodes, job.trial);
    let entry = &spec.methods[job.method];
    if !job.ours {
        bar.inc(episodes as u64);
        return Ok(JobOut::Skipped);
    }
    let grid = if Some(t) == plan.policy_trial {
        spec.policy_map.as_ref().map(|p| p.grid)
    } else {
        None
    };
    let (records_path, policy_path) = trial_paths(&plan.tdir, entry.label(), t);
    let policy_path = grid.map(|_| policy_path);
    let policy = policy_path.as_deref().zip(grid);
    let key = manifest_key(entry.label(), t);
    let expected = Expected {
        label: entry.label(),
        trial: t,
        episodes,
        rmse: plan.setup.reference.is_some(),
    };
    match earlier_trial(&records_path, policy, &expected, earlier.trials.get(&key)) {
        Earlier::Complete(records, policy) => {
            bar.inc(episodes as u64);
            return Ok(JobOut::Done {
                records,
                policy,
                fresh: false,
            });
        }
        Earlier::Damaged(why) if plan.merge() => return Ok(JobOut::Missing(why)),
        Earlier::Missing if plan.merge() => {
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
    let tick = || bar.inc(1);
    let out = run_trial(
        plan.setup, &spec.id, entry, t, episodes, plan.seed, grid, &tick,
    )
    .map_err(|error| ExperimentError::Trial {
        experiment: spec.id.clone(),
        label: entry.label().to_string(),
        trial: t,
        error: Box::new(error),
    })?;
    let policy_file = match (&out.policy, &policy_path) {
        (Some(p), Some(path)) => Some((path.as_path(), policy_bytes(path, p)?)),
        _ => None,
    };
    let bytes = results::records_bytes(&records_path, &out.records)?;
    writer.commit(key, policy_file, (&records_path, bytes))?;
    Ok(JobOut::Done {
        records: out.records,
        policy: out.policy,
        fresh: true,
    })
}

/// A merge needs every trial: the error names those that are missing (by method, in
/// order) and why the first of them is.
fn check_complete(plan: &RunPlan, per_job: &[JobOut]) -> Result<(), ExperimentError> {
    let spec = plan.spec;
    let mut missing: Vec<(String, Vec<usize>)> = Vec::new();
    let mut first_why = None;
    for (job, o) in plan.jobs.iter().zip(per_job) {
        if let JobOut::Missing(why) = o {
            let label = spec.methods[job.method].label();
            match missing.last_mut() {
                Some((l, ts)) if l == label => ts.push(job.trial),
                _ => missing.push((label.to_string(), vec![job.trial])),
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
    Ok(())
}

/// Assembles a whole run's (or a merge's) results from its trials: `episodes.csv`,
/// `curve.csv`, the policy grids (and map), and `summary.json`.
fn assemble(plan: &RunPlan, done: Trials, started: Instant) -> Result<RunOutcome, ExperimentError> {
    let (spec, setup, dir) = (plan.spec, plan.setup, &plan.dir);
    let (trials, episodes) = (plan.trials, plan.episodes);
    check_complete(plan, &done.per_job)?;
    // Assemble episodes.csv from the trials (as written to their files), in
    // (method order, trial, episode).
    let mut all = Vec::with_capacity(spec.methods.len() * trials * episodes);
    let mut methods = BTreeMap::new();
    let mut policies = Vec::new();
    let resumed = done.count(false);
    let mut per_job = done.per_job.into_iter();
    // What the domain's episodes are for decides which trials count as stuck.
    let goal = DomainSpec::info_of_table(&spec.domain).map_or(Goal::Reach, |d| d.goal);
    for (m, entry) in spec.methods.iter().enumerate() {
        let mut per_trial = Vec::with_capacity(trials);
        for _ in 0..trials {
            let Some(JobOut::Done {
                records: r,
                policy: p,
                ..
            }) = per_job.next()
            else {
                return Err(ExperimentError::Internal(
                    "a (method, trial) job without its trial",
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
            results::summarise_method(&entry.method, params, &per_trial, &spec.measure, goal),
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
    let wall_s = match plan.mode {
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
        seed: plan.seed,
        quick: plan.quick,
        version: env!("CARGO_PKG_VERSION").to_string(),
        domain: serde_json::to_value(&spec.domain).unwrap_or(serde_json::Value::Null),
        policy: spec.policy.clone(),
        method_order: order,
        methods,
        check,
        wall_s,
        not_shipped_from: None,
    };
    summary.write(&dir.join("summary.json"))?;
    Ok(RunOutcome {
        dir: dir.clone(),
        summary,
        resumed,
    })
}

/// The run's progress bar on a terminal (the `cli` feature); nothing without it.
#[cfg(feature = "cli")]
type Progress = indicatif::ProgressBar;
#[cfg(not(feature = "cli"))]
type Progress = NoProgress;

#[cfg(feature = "cli")]
fn progress_bar(show: bool, total: u64, id: &str) -> Progress {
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

/// Without the `cli` feature a run shows no progress.
#[cfg(not(feature = "cli"))]
fn progress_bar(_show: bool, _total: u64, _id: &str) -> NoProgress {
    NoProgress
}

#[cfg(not(feature = "cli"))]
struct NoProgress;

#[cfg(not(feature = "cli"))]
impl NoProgress {
    fn inc(&self, _n: u64) {}
    fn finish_and_clear(&self) {}
    fn suspend<R>(&self, f: impl FnOnce() -> R) -> R {
        f()
    }
}
