//! Replays a random-policy Puddle World stream through the online-EM agent at a
//! cluster cap and prints the distribution of the time per step (for profiling).
//! `cargo run --release --example online_em_profile -- [k] [actions] [steps]`

use emrl::agent::online_em::{OnlineEmAgent, OnlineEmParams, PerDim};
use emrl::agent::Agent;
use emrl::env::puddle_world::{PuddleWorld, PuddleWorldParams};
use emrl::env::Environment;
use emrl::seed::rng_from_seed;
use rand::Rng;
use std::time::Instant;

/// CPU time this thread has run, in seconds (Linux `/proc/thread-self/schedstat`).
fn thread_cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(s.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let k: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(400);
    let actions: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(4);
    let steps: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(5000);
    let floor = if k <= 100 { 0.1 } else { 0.05 };
    let p = OnlineEmParams {
        sigma0: PerDim::All(floor),
        floor: PerDim::All(floor),
        max_clusters: Some(k),
        ..OnlineEmParams::paper()
    };
    let mut env = PuddleWorld::new(&PuddleWorldParams {
        time_limit: 400,
        ..PuddleWorldParams::default()
    })
    .unwrap();
    let mut agent = OnlineEmAgent::new(&p, env.bounds(), actions, 1).unwrap();
    let mut rng = rng_from_seed(2024);
    let mut times = Vec::new();
    let mut measured = 0;
    let mut ep = 0;
    let mut stats0 = None;
    let mut cpu0 = None;
    let mut wall0: Option<Instant> = None;
    while measured < steps {
        let obs = env.reset(Some(ep));
        ep += 1;
        agent.begin_episode(&obs).unwrap();
        loop {
            let o = env.step(rng.gen_range(0..4)).unwrap();
            let t = Instant::now();
            let r = agent
                .step(o.reward, &o.observation, o.terminated, o.truncated)
                .unwrap();
            let dt = t.elapsed().as_secs_f64();
            if agent.num_clusters() >= k {
                if stats0.is_none() {
                    stats0 = Some(
                        *agent
                            .learner()
                            .eval()
                            .expect("the paper preset solves Eq. 24")
                            .stats(),
                    );
                    cpu0 = thread_cpu_seconds();
                    wall0 = Some(Instant::now());
                }
                times.push(dt);
                measured += 1;
            }
            if r.is_none() {
                break;
            }
        }
    }
    let cpu = match (cpu0, thread_cpu_seconds()) {
        (Some(a), Some(b)) => (b - a) / times.len() as f64 * 1e6,
        _ => f64::NAN,
    };
    let wall = wall0.map_or(f64::NAN, |w| {
        w.elapsed().as_secs_f64() / times.len() as f64 * 1e6
    });
    println!(
        "window: {:.1} µs of CPU per step (env step included), {:.1} µs of wall time per step",
        cpu, wall
    );
    times.sort_by(f64::total_cmp);
    let q = |f: f64| times[((times.len() - 1) as f64 * f) as usize] * 1e6;
    let s0 = stats0.unwrap();
    let s1 = agent
        .learner()
        .eval()
        .expect("the paper preset solves Eq. 24")
        .stats();
    println!(
        "k = {k}, actions = {actions}: per step median {:.1} µs, p10 {:.1}, p90 {:.1}, p99 {:.1}, max {:.1}, mean {:.1}; in the window: solves {}, refactors {}, refinements {}, rejected {}",
        q(0.5), q(0.1), q(0.9), q(0.99), q(1.0),
        times.iter().sum::<f64>() / times.len() as f64 * 1e6,
        s1.solves - s0.solves, s1.refactors - s0.refactors, s1.refinements - s0.refinements, s1.rejected - s0.rejected
    );
}
