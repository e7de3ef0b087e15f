//! The `emrl` command: a thin shell over the library.

use anyhow::Result;
use clap::{Parser, Subcommand};

mod cli;

/// Model-based reinforcement learning by on-line clustering.
#[derive(Parser)]
#[command(name = "emrl", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Step one domain with a given action sequence and print the trajectory as JSON Lines.
    Rollout(cli::rollout::RolloutArgs),
    /// Run a shipped experiment (a figure of the paper), or `all` of them and write REPORT.md.
    Reproduce(cli::experiment::ReproduceArgs),
    /// Run an experiment file (TOML) of your own.
    Run(cli::experiment::RunArgs),
    /// Rewrite <out>/REPORT.md and the plots from the results files already written.
    Report(cli::experiment::ReportArgs),
    /// Print (or --write) an sbatch script that runs a sharded run as a SLURM job array, then merges it.
    Slurm(cli::experiment::SlurmArgs),
    /// Train one agent on one domain and save it as JSON (--save agent.json).
    Train(cli::train::TrainArgs),
    /// Run a saved agent's greedy policy and print mean return ± CI, steps and goal rate.
    Evaluate(cli::evaluate::EvaluateArgs),
    /// Draw a saved agent's greedy actions over a 2-D domain as arrows (.png and .svg).
    PolicyMap(cli::policy_map::PolicyMapArgs),
}

fn main() {
    let cli = Cli::parse();
    let result: Result<()> = match cli.command {
        Command::Rollout(args) => cli::rollout::run(args),
        Command::Reproduce(args) => cli::experiment::reproduce(args),
        Command::Run(args) => cli::experiment::run(args),
        Command::Report(args) => cli::experiment::report(args),
        Command::Slurm(args) => cli::experiment::slurm(args),
        Command::Train(args) => cli::train::run(args),
        Command::Evaluate(args) => cli::evaluate::run(args),
        Command::PolicyMap(args) => cli::policy_map::run(args),
    };
    if let Err(e) = result {
        eprintln!("emrl: {e:#}");
        std::process::exit(2);
    }
}
