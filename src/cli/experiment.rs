//! `emrl reproduce <ID>|all` and `emrl run FILE.toml`: run experiments, write
//! results and plots, and (for `reproduce all`) `REPORT.md`.

use anyhow::{Context, Result};
use emrl::experiment::report::{self, Entry};
use emrl::experiment::{registry, run_experiment, ExperimentSpec, RunOptions};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options shared by `reproduce` and `run`.
#[derive(clap::Args, Debug, Clone)]
pub struct CommonArgs {
    /// Trials per method (overrides the file and --quick).
    #[arg(long)]
    pub trials: Option<usize>,
    /// Episodes per trial (overrides the file and --quick).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Base seed (overrides the file).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Results root; each experiment writes to <out>/<id>/.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Smoke scale: the files' [quick] trials and episodes (all experiments in about a minute).
    #[arg(long)]
    pub quick: bool,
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
    if c.trials == Some(0) || c.episodes == Some(0) {
        anyhow::bail!("--trials and --episodes must be >= 1");
    }
    Ok(RunOptions {
        trials: c.trials,
        episodes: c.episodes,
        seed: c.seed,
        jobs: c.jobs,
        quick: c.quick,
        out: c.out.clone(),
        progress: true,
    })
}

/// Runs one experiment, plots it and prints its one-line summary.
fn run_one(
    spec: &ExperimentSpec,
    file: &str,
    opts: &RunOptions,
) -> Result<emrl::experiment::Summary> {
    let (trials, episodes) = spec.checked_scale(file, opts.quick, opts.trials, opts.episodes)?;
    if opts.quick && spec.quick.is_none() {
        eprintln!(
            "{file}: no [quick] table; --quick runs {trials} trials x {episodes} episodes (the file's, at most 2 x 10)"
        );
    }
    let setup = registry::validate(spec, file)?;
    let out = run_experiment(spec, &setup, opts)?;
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
    let resumed = if out.resumed > 0 {
        format!(" ({} trials resumed from an earlier run)", out.resumed)
    } else {
        String::new()
    };
    eprintln!(
        "{}: {} trials x {} episodes in {:.1} s{resumed}; final {}: {}{verdict} -> {}",
        s.experiment,
        s.trials,
        s.episodes,
        s.wall_s,
        s.measure.label(),
        parts.join(", "),
        out.dir.display()
    );
    Ok(out.summary)
}

pub fn reproduce(args: ReproduceArgs) -> Result<()> {
    let opts = options(&args.common)?;
    if args.id != "all" {
        let spec = emrl::experiment::spec::shipped_spec(&args.id)?;
        run_one(&spec, &format!("experiments/{}.toml", args.id), &opts)?;
        return Ok(());
    }
    let started = Instant::now();
    let ids = emrl::experiment::spec::all_ids();
    let mut entries = Vec::new();
    let mut failures = 0;
    std::fs::create_dir_all(&opts.out).with_context(|| opts.out.display().to_string())?;
    for (i, id) in ids.iter().enumerate() {
        let file = format!("experiments/{id}.toml");
        let result = emrl::experiment::spec::shipped_spec(id)
            .map_err(anyhow::Error::from)
            .and_then(|spec| run_one(&spec, &file, &opts));
        match result {
            Ok(s) => entries.push(Entry::Done(Box::new(s))),
            // Another run is writing into the same --out: leave it (and its report) alone.
            Err(e)
                if matches!(
                    e.downcast_ref::<emrl::experiment::ExperimentError>(),
                    Some(emrl::experiment::ExperimentError::Locked { .. })
                ) =>
            {
                return Err(e)
            }
            Err(e) => {
                failures += 1;
                eprintln!("{id}: failed: {e:#}");
                entries.push(Entry::Failed {
                    id: id.to_string(),
                    error: format!("{e:#}"),
                });
            }
        }
        // The report is rewritten after every experiment, so an interrupted run still has one.
        let mut shown: Vec<Entry> = entries.iter().map(Entry::clone_entry).collect();
        shown.extend(
            ids[i + 1..]
                .iter()
                .map(|id| Entry::Pending { id: id.to_string() }),
        );
        report::write(
            &opts.out,
            &shown,
            started.elapsed().as_secs_f64(),
            opts.quick,
        )?;
    }
    let total = started.elapsed().as_secs_f64();
    let path = opts.out.join("REPORT.md");
    report::write(&opts.out, &entries, total, opts.quick)?;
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

#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// Results root holding <id>/summary.json of the shipped experiments.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
}

/// Rewrites `<out>/REPORT.md` and every plot from the results already on disk
/// (experiments run one by one, or an interrupted `reproduce all`); missing experiments
/// are listed as not run.
pub fn report(args: ReportArgs) -> Result<()> {
    let mut entries = Vec::new();
    let mut total = 0.0;
    let mut quick = false;
    for id in emrl::experiment::spec::all_ids() {
        let p = args.out.join(id).join("summary.json");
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
    run_one(&spec, &file, &opts)?;
    Ok(())
}
