//! `emrl rollout`: step one domain with a given action sequence and print the
//! trajectory as JSON Lines (one [`StepRecord`](emrl::env::StepRecord) per line).

use anyhow::{bail, Context, Result};
use emrl::env::{rollout, DomainSpec};
use std::io::Write;

#[derive(clap::Args)]
pub struct RolloutArgs {
    /// The domain: boyan-chain, puddle-world, mountain-car or robot-nav.
    #[arg(long)]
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

/// Builds the parameter table from `KEY=VALUE` pairs.
pub fn settings_table(settings: &[String]) -> Result<toml::Table> {
    let mut table = toml::Table::new();
    for item in settings {
        let Some((key, raw)) = item.split_once('=') else {
            bail!("--set {item}: expected KEY=VALUE");
        };
        let key = key.trim();
        if key.is_empty() {
            bail!("--set {item}: the key is empty");
        }
        if table.insert(key.to_owned(), toml_value(raw.trim())).is_some() {
            bail!("--set {key} is given twice");
        }
    }
    Ok(table)
}

/// A TOML value (number, bool, array, quoted string…), or the raw text as a string.
fn toml_value(raw: &str) -> toml::Value {
    format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_owned()))
}

/// Parses a comma-separated list, naming the option and the item at fault.
fn parse_list<T: std::str::FromStr>(option: &str, text: &str, what: &str) -> Result<Vec<T>> {
    text.split(',')
        .map(|item| {
            let item = item.trim();
            item.parse().map_err(|_| anyhow::anyhow!("--{option}: '{item}' is not {what}"))
        })
        .collect()
}

pub fn run(args: RolloutArgs) -> Result<()> {
    let actions: Vec<usize> = parse_list("actions", &args.actions, "an action number (an integer >= 0)")?;
    let start: Option<Vec<f64>> =
        args.start.as_deref().map(|s| parse_list("start", s, "a number")).transpose()?;
    let table = settings_table(&args.set)?;
    let spec = DomainSpec::from_table(&args.env, &table)?;
    let mut env = spec.build()?;
    let records = rollout(env.as_mut(), args.seed, start.as_deref(), &actions)?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    for r in &records {
        serde_json::to_writer(&mut out, r).context("writing the trajectory")?;
        out.write_all(b"\n").context("writing the trajectory")?;
    }
    out.flush().context("writing the trajectory")?;
    Ok(())
}
