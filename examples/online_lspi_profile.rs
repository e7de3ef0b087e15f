//! Runs online LSPI on Puddle World (20×20 RBFs × 4 actions = 1600 features) for a
//! number of steps and prints the time per step (for profiling with `perf`).
//! `cargo run --release --example online_lspi_profile -- [steps] [grid]`

use emrl::agent::{Agent, OnlineLspiAgent, OnlineLspiParams};
use emrl::env::{Environment, PuddleWorld, PuddleWorldParams};
use emrl::features::RbfGridParams;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let steps: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20_000);
    let grid: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20);
    let params = OnlineLspiParams {
        rbf: RbfGridParams::grid(grid, 1.0),
        ..Default::default()
    };
    let mut env = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
    let mut agent = OnlineLspiAgent::new(&params, env.bounds(), env.num_actions(), 7).unwrap();
    let s = env.reset(Some(7));
    let mut action = agent.begin_episode(&s).unwrap();
    let mut run = |n: u64, agent: &mut OnlineLspiAgent| {
        for _ in 0..n {
            let out = env.step(action).unwrap();
            action = match agent
                .step(out.reward, &out.observation, out.terminated, out.truncated)
                .unwrap()
            {
                Some(a) => a,
                None => {
                    let s = env.reset(None);
                    agent.begin_episode(&s).unwrap()
                }
            };
        }
    };
    run(3000, &mut agent);
    let t = Instant::now();
    run(steps, &mut agent);
    let dt = t.elapsed().as_secs_f64();
    let d = agent.diagnostics();
    println!(
        "{} features: {:.1} µs per step over {steps} steps; {} dense rebuilds, {} refinements",
        agent.theta().len(),
        dt / steps as f64 * 1e6,
        d.ill_conditioned_solves,
        agent.refinements()
    );
}
