//! `emrl rollout`: step one domain with a given action sequence and print the
//! trajectory as JSON Lines (one [`StepRecord`](emrl::env::StepRecord) per line).

use anyhow::{Context, Result};
use emrl::env::{rollout, DomainSpec};
use std::io::Write;

#[derive(clap::Args)]
pub struct RolloutArgs {
    /// The domain (its env name).
    #[arg(long, help = env_help())]
    pub env: String,
    /// A domain parameter, KEY=VALUE (VALUE read as TOML: number, bool, array; else a string).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Seed of the domain's random stream for the reset.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Overrides the state after the reset (write negative values as --start=-0.5,0).
    #[arg(long, value_name = "V1,V2,...")]
    pub start: Option<String>,
    /// The actions, in order (action numbers from 0).
    #[arg(long, value_name = "A1,A2,...")]
    pub actions: String,
}

/// Builds the parameter table from `KEY=VALUE` pairs ([`emrl::settings::settings_table`]).
pub fn settings_table(settings: &[String]) -> Result<toml::Table> {
    Ok(emrl::settings::settings_table(settings)?)
}

/// Parses a comma-separated list, naming the option and the item at fault.
fn parse_list<T: std::str::FromStr>(option: &str, text: &str, what: &str) -> Result<Vec<T>> {
    text.split(',')
        .map(|item| {
            let item = item.trim();
            item.parse()
                .map_err(|_| anyhow::anyhow!("--{option}: '{item}' is not {what}"))
        })
        .collect()
}

pub fn run(args: RolloutArgs) -> Result<()> {
    if args.actions.trim().is_empty() {
        anyhow::bail!(
            "--actions: the list is empty; give at least one action number (e.g. --actions 0,1)"
        );
    }
    let actions: Vec<usize> = parse_list(
        "actions",
        &args.actions,
        "an action number (an integer >= 0)",
    )?;
    let start: Option<Vec<f64>> = args
        .start
        .as_deref()
        .map(|s| parse_list("start", s, "a number"))
        .transpose()?;
    let table = settings_table(&args.set)?;
    let spec = DomainSpec::from_table(&args.env, &table)?;
    let mut env = spec.build()?;
    let records = rollout(env.as_mut(), args.seed, start.as_deref(), &actions)?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let written = (|| -> std::io::Result<()> {
        for r in &records {
            serde_json::to_writer(&mut out, r)?;
            out.write_all(b"\n")?;
        }
        out.flush()
    })();
    // The episode ended before the list did: the rest is not run, and said so
    // (a warning, not an error: the trajectory up to the end is the answer), once
    // the trajectory is written (not when the reader stopped reading it).
    if written.is_ok() && records.len() < actions.len() {
        let last = records.last().map_or(0, |r| r.t + 1);
        let how = if records.last().is_some_and(|r| r.terminated) {
            "terminated"
        } else {
            "was truncated"
        };
        eprintln!(
            "emrl: warning: --actions: the episode {how} after action {last} of {}; the {} \
             action(s) after it were not run",
            actions.len(),
            actions.len() - records.len()
        );
    }
    match written {
        // The reader stopped reading (e.g. `| head`): that is not an error.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => r.context("writing the trajectory"),
    }
}

/// `--env`'s help, listing the registry's names (so it cannot drift from them).
pub fn env_help() -> String {
    format!("The domain: {}", emrl::env::ENV_NAMES.join(", "))
}
