//! How cluster-rmax's late episodes end on a robot map, with the figures' setting
//! (fig5: width 0.08, act_width 0.025, known 0.25, create_outside 0, greedy_point
//! plan, 4 neighbours) and a given `revisit`: per trial, of the last 100 of 500
//! episodes, how many ran into the time limit (loops) and how many crashed, the
//! clusters and the revisit splits; with `paths`, the last steps of the last episode
//! that looped. The trials' seeds are this example's own (no figure's).
//! `cargo run --release --example robot_loops -- [s1|s2] [trials] [revisit] [paths]`

use emrl::agent::cluster_rmax::{ClusterRmaxAgent, ClusterRmaxParams, GreedyPoint};
use emrl::agent::Agent;
use emrl::env::{DomainSpec, Environment};

const EPISODES: u64 = 500;
const LATE: u64 = 400;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let map = args.get(1).map_or("s2", |s| s.as_str()).to_string();
    let trials: u64 = match args.get(2) {
        Some(s) => s
            .parse()
            .map_err(|_| format!("trials: {s:?}, expected a whole number"))?,
        None => 30,
    };
    let revisit: f64 = match args.get(3) {
        Some(s) => s
            .parse()
            .map_err(|_| format!("revisit: {s:?}, expected a number"))?,
        None => 0.0,
    };
    let paths = match args.get(4).map(String::as_str) {
        None => false,
        Some("paths") => true,
        Some(other) => return Err(format!("{other:?}: expected `paths` or nothing").into()),
    };
    let params = ClusterRmaxParams {
        width: 0.08,
        act_width: 0.025,
        known: 0.25,
        create_outside: 0.0,
        greedy_point: GreedyPoint::Plan,
        neighbours: 4,
        revisit,
        ..ClusterRmaxParams::default()
    };
    let mut table = toml::Table::new();
    table.insert("env".into(), toml::Value::String("robot-nav".into()));
    table.insert("map".into(), toml::Value::String(map.clone()));
    table.insert("time_limit".into(), toml::Value::Integer(100));
    let spec = DomainSpec::from_domain_table(&table)?;
    let (mut all_loops, mut all_crashes) = (0usize, 0usize);
    for trial in 0..trials {
        let mut env = spec.build()?;
        let mut agent =
            ClusterRmaxAgent::new(&params, env.bounds(), env.num_actions(), 5000 + trial)?;
        let (mut loops, mut crashes) = (0usize, 0usize);
        let mut last_loop: Vec<(Vec<f64>, usize)> = Vec::new();
        for ep in 0..EPISODES {
            let mut s = env.reset(Some(trial * 100_000 + ep));
            let mut a = agent.begin_episode(&s)?;
            let mut path = Vec::new();
            loop {
                path.push((s.clone(), a));
                let o = env.step(a)?;
                s = o.observation.clone();
                let next = agent.step(o.reward, &o.observation, o.terminated, o.truncated)?;
                let Some(n) = next else {
                    if ep >= LATE {
                        if o.truncated {
                            loops += 1;
                            last_loop = std::mem::take(&mut path);
                        } else if o.reward < -50.0 {
                            crashes += 1;
                        }
                    }
                    break;
                };
                a = n;
            }
        }
        all_loops += loops;
        all_crashes += crashes;
        println!(
            "trial {trial}: loops {loops} crashes {crashes} clusters {} splits {}",
            agent.mdp().len(),
            agent.revisit_splits()
        );
        if paths && !last_loop.is_empty() {
            let tail: Vec<String> = last_loop[last_loop.len().saturating_sub(6)..]
                .iter()
                .map(|(s, a)| format!("({:.2}, {:.2}) a{a}", s[0], s[1]))
                .collect();
            println!("  last loop ends: {}", tail.join(" "));
        }
    }
    let late = (trials * (EPISODES - LATE)) as f64;
    println!(
        "{map}, revisit {revisit}: {:.1}% of the late episodes looped, {:.1}% crashed",
        100.0 * all_loops as f64 / late,
        100.0 * all_crashes as f64 / late
    );
    Ok(())
}
