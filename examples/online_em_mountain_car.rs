//! Online-EM on Mountain Car (rl-glue): returns per episode, clusters, time per step.
//! `cargo run --release --example online_em_mountain_car -- [episodes] [seed] [puddle]`

use emrl::agent::online_em::{OnlineEmAgent, OnlineEmParams};
use emrl::agent::Agent;
use emrl::env::mountain_car::{MountainCar, MountainCarParams};
use emrl::env::puddle_world::{PuddleWorld, PuddleWorldParams};
use emrl::env::Environment;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let episodes: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(150);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let mut env: Box<dyn Environment> = if args.get(3).map(String::as_str) == Some("puddle") {
        Box::new(PuddleWorld::new(&PuddleWorldParams::default()).unwrap())
    } else {
        Box::new(MountainCar::new(&MountainCarParams::default()).unwrap())
    };
    let mut agent = OnlineEmAgent::new(
        &OnlineEmParams::paper(),
        env.bounds(),
        env.num_actions(),
        seed,
    )
    .unwrap();
    let mut returns = Vec::new();
    for e in 0..episodes {
        let obs = env.reset(Some(seed * 100_000 + e as u64));
        let mut a = agent.begin_episode(&obs).unwrap();
        let mut ret = 0.0;
        loop {
            let o = env.step(a).unwrap();
            ret += o.reward;
            match agent
                .step(o.reward, &o.observation, o.terminated, o.truncated)
                .unwrap()
            {
                Some(n) => a = n,
                None => break,
            }
        }
        returns.push(ret);
        if e % 10 == 9 || e + 1 == episodes {
            let d = agent.diagnostics();
            let t = agent.timing();
            let st = agent
                .learner()
                .eval()
                .expect("the paper preset solves Eq. 24")
                .stats();
            println!(
                "episode {:4}: return {ret:7.1}, mean of last 10 {:7.1}, k = {}, max|Q| {:.1}, residual {:.1e}, mean step {:.1} µs, refactors {}, bellman residual {:.3}",
                e + 1,
                returns.iter().rev().take(10).sum::<f64>() / returns.len().min(10) as f64,
                d.basis_size,
                d.max_abs_q.unwrap_or(0.0),
                d.residual.unwrap_or(0.0),
                t.mean_seconds() * 1e6,
                st.refactors,
                agent.learner().eval().expect("the paper preset solves Eq. 24").bellman_residual()
            );
        }
    }
    // the greedy Q over a grid of the state box: its range (positive values are spurious)
    let b = env.bounds().clone();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut q = vec![0.0; env.num_actions()];
    for i in 0..=40 {
        for j in 0..=40 {
            let s = [
                b.low[0] + b.range(0) * i as f64 / 40.0,
                b.low[1] + b.range(1) * j as f64 / 40.0,
            ];
            agent.q_values(&s, &mut q);
            let m = q.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            lo = lo.min(m);
            hi = hi.max(m);
        }
    }
    println!("greedy Q over a 41×41 grid: from {lo:.1} to {hi:.1}");
    let n = returns.len().min(30);
    println!(
        "mean return of the last {n}: {:.1}, clusters {}",
        returns.iter().rev().take(n).sum::<f64>() / n as f64,
        agent.num_clusters()
    );
}
