//! `emrl evaluate --agent agent.json --episodes N [--seed S]`: runs the saved
//! agent's greedy policy (learning disabled) on the domain it was trained on and
//! prints the mean return with its 95% CI, the mean steps and the goal rate (one
//! JSON line, or a short table with `--table`). An episode reaches the goal when
//! its last step says so (`Outcome::success`: a robot-nav crash terminates without it).

use anyhow::Result;
use emrl::agent::run_episode;
use emrl::agent::saved::SavedAgent;
use emrl::env::TimeLimit;
use emrl::experiment::results::stat;
use emrl::seed::derive_seed;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct EvaluateArgs {
    /// A file written by `emrl train --save`.
    #[arg(long)]
    pub agent: PathBuf,
    /// Evaluation episodes.
    #[arg(long)]
    pub episodes: usize,
    /// Seed of the environment's stream (set once, at the first reset).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print a short table instead of one JSON line.
    #[arg(long)]
    pub table: bool,
}

pub fn run(args: EvaluateArgs) -> Result<()> {
    super::train::check_episodes(args.episodes)?;
    let saved = SavedAgent::load(&args.agent)?;
    note_unchecked(&saved);
    let env_seed = derive_seed(args.seed, &["evaluate".into(), "env".into()]);
    let mut env = TimeLimit::or_cap(saved.build_env(env_seed)?, super::STEP_CAP);
    let mut agent = saved.policy_agent()?;
    let (mut returns, mut steps, mut goals) = (Vec::new(), Vec::new(), 0usize);
    for ep in 0..args.episodes {
        let r = run_episode(&mut agent, &mut env, (ep == 0).then_some(env_seed)).map_err(|e| {
            anyhow::anyhow!(
                "{}: evaluation: {}",
                args.agent.display(),
                e.describe(ep + 1)
            )
        })?;
        returns.push(r.ret);
        steps.push(r.steps as f64);
        if r.success {
            goals += 1;
        }
    }
    let ret = stat(&returns);
    let st = stat(&steps);
    let goal_rate = goals as f64 / args.episodes as f64;
    if args.table {
        let ci = ret.ci95.map_or("-".to_string(), |[lo, hi]| {
            format!("± {:.4}", 0.5 * (hi - lo))
        });
        println!("agent      {}", args.agent.display());
        println!("method     {} on {}", saved.method, saved.domain.env_name());
        println!("episodes   {}", args.episodes);
        println!("return     {:.4} {ci} (95% CI)", ret.mean);
        println!("steps      {:.2}", st.mean);
        println!("goal rate  {:.4}", goal_rate);
    } else {
        let line = serde_json::json!({
            "agent": args.agent.display().to_string(),
            "method": saved.method,
            "env": saved.domain.env_name(),
            "episodes": args.episodes,
            "seed": args.seed,
            "mean_return": ret.mean,
            "return_ci95": ret.ci95,
            "mean_steps": st.mean,
            "goal_rate": goal_rate,
        });
        println!("{line}");
    }
    Ok(())
}

/// A note on stderr when the saved agent has no digests of the files its domain
/// reads (saved before emrl recorded them): they are used unchecked.
pub fn note_unchecked(saved: &SavedAgent) {
    if saved.inputs_unchecked() {
        eprintln!(
            "emrl: note: {} records no digests of its map files (saved by an earlier emrl): \
             the map is not checked against the one the agent was trained on",
            saved.source.escape_debug()
        );
    }
}
