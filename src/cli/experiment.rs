//! `emrl reproduce <ID>|all` and `emrl run FILE.toml`: run experiments, write
//! results and plots, and (for `reproduce all`) `REPORT.md`.

use anyhow::{Context, Result};
use emrl::experiment::report::{self, Entry};
use emrl::experiment::runner::{merge_experiment, read_shard_plan, run_shard};
use emrl::experiment::shard::{self, Shard, ShardRun};
use emrl::experiment::{registry, run_experiment, ExperimentError, ExperimentSpec, RunOptions};
use std::path::{Path, PathBuf};

/// A run's scale and results root: shared by `reproduce`, `run` and `slurm` (which
/// passes them to every shard and the merge).
#[derive(clap::Args, Debug, Clone)]
pub struct ScaleArgs {
    /// Trials per method (overrides the file and --quick).
    #[arg(long)]
    pub trials: Option<usize>,
    /// Episodes per trial (overrides the file and --quick).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Base seed (overrides the file).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Results root; each experiment writes to <out>/<id>/ (for slurm: the shared root,
    /// made absolute).
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Smoke scale: the files' [quick] trials and episodes (all experiments in about a minute).
    #[arg(long)]
    pub quick: bool,
}

impl ScaleArgs {
    /// `--trials` and `--episodes` are at least 1 (the limits are checked with each
    /// experiment's file: [`ExperimentSpec::checked_scale`]).
    fn check(&self) -> Result<()> {
        if self.trials == Some(0) || self.episodes == Some(0) {
            anyhow::bail!("--trials and --episodes must be >= 1");
        }
        Ok(())
    }
}

/// Options shared by `reproduce` and `run`.
#[derive(clap::Args, Debug, Clone)]
pub struct CommonArgs {
    #[command(flatten)]
    pub scale: ScaleArgs,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Run only shard K of N (0 <= K < N) of the run's trials, into the shared --out
    /// (assemble them afterwards with --merge).
    #[arg(long, value_name = "K/N", conflicts_with = "merge")]
    pub shard: Option<String>,
    /// Assemble a sharded run's results from its trial files (every trial must be
    /// finished; missing ones are named). Runs no trial.
    #[arg(long)]
    pub merge: bool,
}

#[derive(clap::Args, Debug)]
pub struct ReproduceArgs {
    /// An experiment id (e.g. fig4-puddle), or `all`.
    pub id: String,
    #[command(flatten)]
    pub common: CommonArgs,
}

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// An experiment file (TOML).
    pub file: PathBuf,
    #[command(flatten)]
    pub common: CommonArgs,
}

fn options(c: &CommonArgs) -> Result<RunOptions> {
    if c.jobs == Some(0) {
        anyhow::bail!("--jobs: found 0, allowed an integer >= 1");
    }
    c.scale.check()?;
    Ok(RunOptions {
        trials: c.scale.trials,
        episodes: c.scale.episodes,
        seed: c.scale.seed,
        jobs: c.jobs,
        quick: c.scale.quick,
        out: c.scale.out.clone(),
        progress: true,
    })
}

/// Runs (or, with `merge`, assembles) one experiment, plots it and prints its one-line summary.
fn run_one(
    spec: &ExperimentSpec,
    file: &str,
    opts: &RunOptions,
    merge: bool,
) -> Result<emrl::experiment::Summary> {
    let (trials, episodes) = spec.checked_scale(file, opts.quick, opts.trials, opts.episodes)?;
    if opts.quick && spec.quick.is_none() {
        eprintln!(
            "{file}: no [quick] table; --quick runs {trials} trials x {episodes} episodes (the file's, at most 2 x 10)"
        );
    }
    let setup = registry::validate(spec, file)?;
    let out = if merge {
        merge_experiment(spec, &setup, opts).map_err(|e| with_holders(e, spec, opts))?
    } else {
        run_experiment(spec, &setup, opts)?
    };
    let mut out = out;
    // A file of one's own whose id is a shipped experiment's but whose settings
    // differ: its summary says so, and REPORT.md marks the result (not refused: the
    // evidence files reuse the figures' ids for their trials' seeds).
    let differs = emrl::experiment::spec::shipped_spec(&spec.id).is_ok_and(|s| &s != spec);
    if differs {
        out.summary.not_shipped_from = Some(file.to_string());
        out.summary.write(&out.dir.join("summary.json"))?;
    }
    emrl::plot::plot_results(&out.dir)
        .with_context(|| format!("plotting {}", out.dir.display()))?;
    let s = &out.summary;
    let parts: Vec<String> = s
        .method_order
        .iter()
        .filter_map(|l| s.methods.get(l).map(|m| format!("{l} {:.3}", m.final_mean)))
        .collect();
    let verdict = s
        .check
        .as_ref()
        .map(|c| format!("; claim {}", c.verdict.text()))
        .unwrap_or_default();
    let resumed = if out.resumed > 0 && !merge {
        format!(" ({} trials resumed from an earlier run)", out.resumed)
    } else {
        String::new()
    };
    let mark = s
        .not_shipped_note()
        .map(|n| format!(" {n}"))
        .unwrap_or_default();
    eprintln!(
        "{}{mark}: {} trials x {} episodes {} {:.1} s{resumed}; final {}: {}{verdict} -> {}",
        s.experiment,
        s.trials,
        s.episodes,
        if merge { "merged, trials' time" } else { "in" },
        s.wall_s,
        s.measure.label(),
        parts.join(", "),
        out.dir.display()
    );
    Ok(out.summary)
}

/// A merge's missing trials, with the shards that hold them (the array indices to
/// resubmit), from the folder's `shards.json` and the merge's own settings.
fn with_holders(e: ExperimentError, spec: &ExperimentSpec, opts: &RunOptions) -> anyhow::Error {
    let ExperimentError::MissingTrials {
        experiment,
        missing,
        ..
    } = &e
    else {
        return e.into();
    };
    let Ok(Some(plan)) = read_shard_plan(&opts.out.join(experiment)) else {
        return e.into();
    };
    // The experiments the shards were split over: this one, or shipped ones.
    let mut specs = Vec::new();
    for id in &plan.scope {
        if *id == spec.id {
            specs.push(spec.clone());
        } else if let Ok(s) = emrl::experiment::spec::shipped_spec(id) {
            specs.push(s);
        } else {
            return e.into();
        }
    }
    let runs: Vec<(&ExperimentSpec, usize, usize)> = specs
        .iter()
        .map(|s| {
            let (t, e) = s.scale(opts.quick, opts.trials, opts.episodes);
            (s, t, e)
        })
        .collect();
    let held = shard::holders(&runs, plan.shards, experiment, missing);
    if held.is_empty() {
        return e.into();
    }
    let list: Vec<String> = held.iter().map(|k| k.to_string()).collect();
    anyhow::anyhow!(
        "{e}; they belong to shard{} {} of {} (on SLURM: resubmit array index{} {})",
        if held.len() == 1 { "" } else { "s" },
        list.join(", "),
        plan.shards,
        if held.len() == 1 { "" } else { "es" },
        list.join(",")
    )
}

/// Runs shard `shard` of `specs` (each with its file name for messages): the split is
/// over all of them, so one shard index covers a share of every experiment.
fn run_shards(specs: &[(ExperimentSpec, String)], shard: Shard, opts: &RunOptions) -> Result<()> {
    let mut runs = Vec::with_capacity(specs.len());
    for (spec, file) in specs {
        let (t, e) = spec.checked_scale(file, opts.quick, opts.trials, opts.episodes)?;
        runs.push((spec, t, e));
    }
    let assignment = shard::assignment(&runs, shard);
    let scope: Vec<String> = specs.iter().map(|(s, _)| s.id.clone()).collect();
    let mut failures = 0;
    for (spec, file) in specs {
        let Some(units) = assignment.get(&spec.id) else {
            eprintln!("{}: shard {shard}: no trials of this experiment", spec.id);
            continue;
        };
        let run = ShardRun {
            shard,
            scope: scope.clone(),
            units: units.clone(),
        };
        let result =
            registry::validate(spec, file).and_then(|setup| run_shard(spec, &setup, opts, &run));
        match result {
            Ok(o) => eprintln!(
                "{}: shard {shard}: {} trials ({} run, {} resumed) -> {}",
                spec.id,
                units.len(),
                o.ran,
                o.resumed,
                o.dir.display()
            ),
            Err(e @ ExperimentError::Locked { .. }) => return Err(e.into()),
            Err(e) => {
                failures += 1;
                eprintln!(
                    "{}",
                    failed(&spec.id, &format!("shard {shard}: failed"), &e)
                );
            }
        }
    }
    if failures > 0 {
        anyhow::bail!(
            "shard {shard}: {failures} experiment(s) failed; rerun this shard with the same \
             command (finished trials are kept), then merge"
        );
    }
    eprintln!(
        "shard {shard}: done; when every shard is, assemble with the same command and --merge \
         instead of --shard"
    );
    Ok(())
}

pub fn reproduce(args: ReproduceArgs) -> Result<()> {
    let opts = options(&args.common)?;
    let merge = args.common.merge;
    if let Some(text) = &args.common.shard {
        let shard = Shard::parse(text)?;
        let ids: Vec<String> = if args.id == "all" {
            emrl::experiment::spec::all_ids()
                .into_iter()
                .map(String::from)
                .collect()
        } else {
            vec![args.id.clone()]
        };
        let mut specs = Vec::with_capacity(ids.len());
        for id in ids {
            let spec = emrl::experiment::spec::shipped_spec(&id)?;
            specs.push((spec, format!("experiments/{id}.toml")));
        }
        return run_shards(&specs, shard, &opts);
    }
    if args.id != "all" {
        let spec = emrl::experiment::spec::shipped_spec(&args.id)?;
        run_one(
            &spec,
            &format!("experiments/{}.toml", args.id),
            &opts,
            merge,
        )?;
        return Ok(());
    }
    // Every experiment's scale within the limits before any runs (not one failure each).
    for id in emrl::experiment::spec::all_ids() {
        let spec = emrl::experiment::spec::shipped_spec(id)?;
        spec.checked_scale(
            &format!("experiments/{id}.toml"),
            opts.quick,
            opts.trials,
            opts.episodes,
        )?;
    }
    let all = emrl::experiment::reproduce_all(
        &opts,
        merge,
        |spec, file| {
            let r = run_one(spec, file, &opts, merge);
            if let Err(e) = &r {
                if !is_locked(e) {
                    eprintln!("{}", failed(&spec.id, "failed", e));
                }
            }
            r
        },
        // Another run is writing into the same --out: leave it (and its report) alone.
        is_locked,
        anyhow::Error::from,
    )
    .map_err(|e| match e {
        emrl::experiment::ReproduceError::Locked(e) => e,
        emrl::experiment::ReproduceError::Report(e) => e.into(),
    })?;
    let (entries, total) = (&all.entries, all.total_wall_s);
    let failures = all.failures().len();
    let path = opts.out.join("REPORT.md");
    eprintln!(
        "all: {} experiments in {total:.1} s ({failures} failed); report: {}",
        entries.len(),
        path.display()
    );
    if failures > 0 {
        anyhow::bail!("{failures} experiment(s) failed; see {}", path.display());
    }
    Ok(())
}

/// `<id>: <what>: <error>`, the id left out when the error begins by naming the
/// experiment already (`experiment <id>, method …`), so it is not said twice.
fn failed(id: &str, what: &str, e: &dyn std::fmt::Display) -> String {
    let text = format!("{e:#}");
    let named = text
        .strip_prefix("experiment ")
        .and_then(|rest| rest.strip_prefix(id))
        .is_some_and(|rest| rest.starts_with([',', ':']));
    if named {
        format!("{what}: {text}")
    } else {
        format!("{id}: {what}: {text}")
    }
}

/// Another run holds the experiment's folder.
fn is_locked(e: &anyhow::Error) -> bool {
    matches!(
        e.downcast_ref::<emrl::experiment::ExperimentError>(),
        Some(emrl::experiment::ExperimentError::Locked { .. })
    )
}

#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// Results root holding <id>/summary.json of the shipped experiments.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
}

/// Rewrites `<out>/REPORT.md` and every plot from the results already on disk
/// (experiments run one by one, or an interrupted `reproduce all`); missing experiments
/// are listed as not run; the experiments run by id only (`beyond-acrobot`) are added when
/// their results are there. An experiment written by shards (`shards.json`) is merged
/// first, with the shards' settings; if trials are missing they are named and the
/// command fails (after writing the report of the rest).
pub fn report(args: ReportArgs) -> Result<()> {
    if !args.out.is_dir() {
        anyhow::bail!(
            "--out {}: no such folder; give the results folder that `emrl reproduce` or \
             `emrl run` wrote into (default: results)",
            args.out.display()
        );
    }
    let mut entries = Vec::new();
    let mut total = 0.0;
    let mut quick = false;
    let mut failures = Vec::new();
    let by_id = emrl::experiment::spec::by_id_only()
        .iter()
        .copied()
        .filter(|id| args.out.join(id).join("summary.json").exists());
    for id in emrl::experiment::spec::all_ids().into_iter().chain(by_id) {
        let dir = args.out.join(id);
        if let Some(plan) = read_shard_plan(&dir)? {
            let opts = RunOptions {
                trials: Some(plan.trials),
                episodes: Some(plan.episodes),
                seed: Some(plan.seed),
                jobs: None,
                quick: plan.quick,
                out: args.out.clone(),
                progress: false,
            };
            let merged = emrl::experiment::spec::shipped_spec(id)
                .map_err(anyhow::Error::from)
                .and_then(|spec| run_one(&spec, &format!("experiments/{id}.toml"), &opts, true));
            if let Err(e) = merged {
                eprintln!("{}", failed(id, "failed", &e));
                failures.push(id);
                entries.push(Entry::Failed {
                    id: id.to_string(),
                    error: format!("{e:#}"),
                });
                continue;
            }
        }
        let p = dir.join("summary.json");
        if p.exists() {
            let mut s = emrl::experiment::Summary::read(&p)?;
            // Re-derive the check from the methods' statistics (summaries of older versions lack parts of it).
            if let Some(c) = &s.check {
                let spec = emrl::experiment::spec::ClaimCheck {
                    better: c.better.clone(),
                    than: c.than.clone(),
                    on: c.on,
                };
                s.check = emrl::experiment::results::check_claim(&spec, &s.methods, &s.measure);
            }
            emrl::plot::plot_results(&args.out.join(id))
                .with_context(|| format!("plotting {id}"))?;
            total += s.wall_s;
            quick |= s.quick;
            entries.push(Entry::Done(Box::new(s)));
        } else {
            entries.push(Entry::Pending { id: id.to_string() });
        }
    }
    report::write(&args.out, &entries, total, quick)?;
    eprintln!(
        "report: {} (run time = the sum of the experiments' run times)",
        args.out.join("REPORT.md").display()
    );
    if !failures.is_empty() {
        anyhow::bail!(
            "{} sharded experiment(s) could not be merged: {}",
            failures.len(),
            failures.join(", ")
        );
    }
    Ok(())
}

/// The largest experiment file read (bytes): a device such as `/dev/zero` is refused.
const MAX_EXPERIMENT_BYTES: u64 = 1 << 20;

pub fn run(args: RunArgs) -> Result<()> {
    let opts = options(&args.common)?;
    let file = args.file.display().to_string();
    let bytes = emrl::experiment::files::read_capped(Path::new(&args.file), MAX_EXPERIMENT_BYTES)?;
    let text = String::from_utf8(bytes).with_context(|| format!("{file}: not UTF-8 text"))?;
    let spec = ExperimentSpec::parse(&file, &text)?;
    if let Some(text) = &args.common.shard {
        let shard = Shard::parse(text)?;
        return run_shards(&[(spec, file)], shard, &opts);
    }
    run_one(&spec, &file, &opts, args.common.merge)?;
    Ok(())
}

#[derive(clap::Args, Debug)]
pub struct SlurmArgs {
    /// An experiment id, `all`, or an experiment file (.toml) of your own.
    pub target: String,
    /// Number of shards N (the job array's size).
    #[arg(long)]
    pub shards: usize,
    /// SLURM partition (sbatch --partition).
    #[arg(long)]
    pub partition: Option<String>,
    /// Time limit of each job (sbatch --time, e.g. 01:00:00).
    #[arg(long)]
    pub time: Option<String>,
    /// CPUs per shard (sbatch --cpus-per-task; also the shard's --jobs).
    #[arg(long, default_value_t = 1)]
    pub cpus: usize,
    #[command(flatten)]
    pub scale: ScaleArgs,
    /// The emrl binary the nodes run (default: this one), on the shared filesystem.
    #[arg(long)]
    pub emrl: Option<PathBuf>,
    /// Write the script to FILE (executable) instead of printing it.
    #[arg(long, value_name = "FILE")]
    pub write: Option<PathBuf>,
}

/// Prints (or writes) the sbatch submit script of a sharded run.
pub fn slurm(args: SlurmArgs) -> Result<()> {
    if args.shards == 0 || args.shards > shard::MAX_SHARDS {
        anyhow::bail!(
            "--shards: found {}, allowed 1..={}",
            args.shards,
            shard::MAX_SHARDS
        );
    }
    let max_cpus = emrl::experiment::runner::MAX_THREADS;
    if args.cpus == 0 || args.cpus > max_cpus {
        anyhow::bail!(
            "--cpus: found {}, allowed 1..={max_cpus} (a shard runs at most {max_cpus} worker threads)",
            args.cpus
        );
    }
    args.scale.check()?;
    // The runs the script schedules, checked against the same limits as those runs are
    // (the records of methods x trials x episodes too), so that no job fails on them.
    let check_scale = |spec: &ExperimentSpec, file: &str| -> Result<()> {
        let s = &args.scale;
        spec.checked_scale(file, s.quick, s.trials, s.episodes)?;
        Ok(())
    };
    let cwd = std::env::current_dir().context("the current directory")?;
    let absolute = |p: &Path| {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            cwd.join(p)
        }
    };
    let mut command = Vec::new();
    if args.target == "all" || !args.target.ends_with(".toml") {
        let ids: Vec<String> = if args.target == "all" {
            emrl::experiment::spec::all_ids()
                .into_iter()
                .map(String::from)
                .collect()
        } else {
            vec![args.target.clone()]
        };
        for id in ids {
            // An unknown id fails here, with a suggestion, not on the cluster.
            let spec = emrl::experiment::spec::shipped_spec(&id)?;
            check_scale(&spec, &format!("experiments/{id}.toml"))?;
        }
        command.extend(["reproduce".to_string(), args.target.clone()]);
    } else {
        let file = absolute(Path::new(&args.target));
        let bytes = emrl::experiment::files::read_capped(&file, MAX_EXPERIMENT_BYTES)?;
        let text = String::from_utf8(bytes)
            .with_context(|| format!("{}: not UTF-8 text", file.display()))?;
        let spec = ExperimentSpec::parse(&file.display().to_string(), &text)?;
        check_scale(&spec, &file.display().to_string())?;
        command.extend(["run".to_string(), file.display().to_string()]);
    }
    if let Some(t) = args.scale.trials {
        command.extend(["--trials".into(), t.to_string()]);
    }
    if let Some(e) = args.scale.episodes {
        command.extend(["--episodes".into(), e.to_string()]);
    }
    if let Some(s) = args.scale.seed {
        command.extend(["--seed".into(), s.to_string()]);
    }
    if args.scale.quick {
        command.push("--quick".into());
    }
    let emrl = match &args.emrl {
        Some(p) => absolute(p),
        None => std::env::current_exe().context("the path of this emrl binary")?,
    };
    let script = shard::slurm_script(&shard::SlurmJob {
        emrl,
        command,
        out: absolute(&args.scale.out),
        shards: args.shards,
        partition: args.partition.clone(),
        time: args.time.clone(),
        cpus: args.cpus,
    })?;
    match &args.write {
        None => print!("{script}"),
        Some(path) => {
            // Only a regular file or a new name; the mode is set on the temporary file,
            // before the rename, so nothing is changed through a link either.
            if let Some(kind) = emrl::experiment::files::special_kind(path) {
                anyhow::bail!(
                    "--write {}: is {kind}; the script is written only to a regular file or a \
                     new name, never through a link or into a special file: remove it, or \
                     choose another name",
                    path.display()
                );
            }
            emrl::experiment::files::replace_mode(path, script.as_bytes(), Some(0o755))?;
            eprintln!(
                "wrote {}; submit with: bash {} (after a failure: bash {} K to rerun shard K and the merge)",
                path.display(),
                path.display(),
                path.display()
            );
        }
    }
    Ok(())
}
