//! Runs cluster-rmax's own learning on Puddle World or Mountain Car (the fig4 setting:
//! default parameters, the figures' episode count) and prints the CPU time per step and
//! the planner's work per step (for profiling).
//! `cargo run --release --example cluster_rmax_profile -- [puddle-world|mountain-car] [trials] [episodes] [off|plan]`
//! (the last: `greedy_point`, default `off`).

use emrl::agent::cluster_rmax::{ClusterRmaxAgent, ClusterRmaxParams, GreedyPoint};
use emrl::agent::Agent;
use emrl::env::{DomainSpec, Environment};

/// CPU time this thread has run, in seconds (Linux `/proc/thread-self/schedstat`).
fn thread_cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(f64::NAN, |ns| ns * 1e-9)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let env_name = args.get(1).map_or("puddle-world", |s| s.as_str());
    // a count given must parse: a typo does not silently profile the default
    let count = |i: usize, name: &str, default: u64| -> Result<u64, String> {
        args.get(i).map_or(Ok(default), |s| {
            s.parse()
                .map_err(|_| format!("{name}: {s:?}, expected a whole number"))
        })
    };
    let trials = count(2, "trials", 10)?;
    let episodes = count(
        3,
        "episodes",
        if env_name == "mountain-car" { 150 } else { 100 },
    )?;
    let greedy_point = match args.get(4).map_or("off", |s| s.as_str()) {
        "off" => GreedyPoint::Off,
        "plan" => GreedyPoint::Plan,
        other => return Err(format!("greedy_point: {other:?}, expected off or plan").into()),
    };
    let params = ClusterRmaxParams {
        greedy_point,
        ..ClusterRmaxParams::default()
    };
    let mut table = toml::Table::new();
    table.insert("env".into(), toml::Value::String(env_name.into()));
    let spec = DomainSpec::from_domain_table(&table)?;
    let (mut steps, mut work, mut cpu) = (0u64, (0u64, 0u64, 0u64), 0.0);
    for trial in 0..trials {
        let mut env = spec.build()?;
        let mut agent = ClusterRmaxAgent::new(&params, env.bounds(), env.num_actions(), trial)?;
        let t0 = thread_cpu_seconds();
        for ep in 0..episodes {
            let obs = env.reset(Some(trial * 1000 + ep));
            let mut a = agent.begin_episode(&obs)?;
            loop {
                let o = env.step(a)?;
                steps += 1;
                match agent.step(o.reward, &o.observation, o.terminated, o.truncated)? {
                    Some(next) => a = next,
                    None => break,
                }
            }
        }
        cpu += thread_cpu_seconds() - t0;
        let (p, s, b) = agent.mdp().work();
        work = (work.0 + p, work.1 + s, work.2 + b);
    }
    let per = |x: u64| x as f64 / steps as f64;
    println!(
        "{env_name}, {trials} trials: {steps} steps, {:.2} µs of CPU per step (env included); per step: plans {:.2}, spreadings {:.2}, backups {:.1}",
        cpu / steps as f64 * 1e6,
        per(work.0),
        per(work.1),
        per(work.2)
    );
    Ok(())
}
