//! The synthetic stream of `benches/online_em_step.rs` through the default agent
//! at the cap k; prints the thread's CPU time per step and the backups per solve.
//! `cargo run --release --example synthetic_profile -- [k] [steps] [max_backups] [max_stay] [index|full] [sweep|factored|hybrid] [dim]`
//! (dim 2 by default; in d dimensions the walk of `synthetic_stream_in`, `w = k^(−1/d)`).
use emrl::agent::online_em::{OnlineEmAgent, OnlineEmParams, PerDim};
use emrl::agent::Agent;
use emrl::cluster::index::INDEX_TOLERANCE;
use emrl::cluster::mixture::Search;
use emrl::cluster::values::ValueMethod;
use emrl::env::Bounds;
use emrl::seed::rng_from_seed;
use rand::Rng;

#[path = "../benches/common/synthetic_walk.rs"]
mod synthetic_walk;
use synthetic_walk::walk_step_in;

fn thread_cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").unwrap();
    s.split_whitespace().next().unwrap().parse::<f64>().unwrap() * 1e-9
}

/// The readout's CPU time per query over a fixed grid of states (outside the
/// measured steps): it grows if the index's radius does.
fn readout_time(agent: &OnlineEmAgent, dim: usize, when: &str) {
    let point = |i: usize| -> Vec<f64> {
        const MULT: [usize; 6] = [37, 61, 17, 83, 29, 53];
        (0..dim)
            .map(|d| ((i * MULT[d % 6]) % 100) as f64 / 100.0)
            .collect()
    };
    let t0 = thread_cpu_seconds();
    let mut q = vec![0.0; 8];
    for i in 0..2000 {
        agent.q_values(&point(i), &mut q);
    }
    let dt = thread_cpu_seconds() - t0;
    // the kernels a query visits: those the index cannot prove below its tolerance
    let mix = agent.learner().mixture();
    let g_out = INDEX_TOLERANCE / mix.len().max(1) as f64;
    let visited: usize = (0..2000)
        .map(|i| mix.len() - mix.for_each_kernel(&point(i), g_out, |_, _| {}))
        .sum();
    // the kernels any readout exact to the tolerance must compute: those at or above
    // g_out (a full scan counts them)
    let above: usize = (0..2000)
        .map(|i| {
            let mut n = 0;
            mix.for_each_kernel(&point(i), 0.0, |_, g| n += usize::from(g >= g_out));
            n
        })
        .sum();
    eprintln!(
        "readout {when}: {:.1} us per query, {:.0} of {} kernels visited, {:.0} at or above the tolerance's {g_out:.1e}",
        dt / 2000.0 * 1e6,
        visited as f64 / 2000.0,
        mix.len(),
        above as f64 / 2000.0
    );
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let k: usize = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(400);
    let steps: usize = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(20000);
    let mb: usize = a.get(3).and_then(|s| s.parse().ok()).unwrap_or(100_000);
    let ms: u32 = a.get(4).and_then(|s| s.parse().ok()).unwrap_or(50);
    let index = a.get(5).is_some_and(|s| s == "index");
    let method = a.get(6).map(String::as_str).unwrap_or("sweep");
    let dim: usize = match a.get(7) {
        Some(s) => s.parse().expect("dim: a whole number of dimensions"),
        None => 2,
    };
    let w = (k as f64).powf(-1.0 / dim as f64);
    let p = OnlineEmParams {
        sigma0: PerDim::All(w),
        floor: PerDim::All(w),
        max_clusters: Some(k),
        max_backups: mb,
        max_stay: ms,
        search: if index {
            Search::Index
        } else {
            Search::FullScan
        },
        value_method: match method {
            "factored" => ValueMethod::Factored,
            "hybrid" => ValueMethod::Hybrid,
            _ => ValueMethod::Sweep,
        },
        ..OnlineEmParams::default()
    };
    let bounds = Bounds::new(vec![0.0; dim], vec![1.0; dim]);
    let mut agent = OnlineEmAgent::new(&p, &bounds, 8, 1).unwrap();
    let mut rng = rng_from_seed(k as u64);
    let limit = (4.0 * (dim as f64).sqrt() / w) as usize;
    let (mut measured, mut warm) = (0usize, 0usize);
    let (mut cpu0, mut b0, mut s0) = (0.0, 0u64, 0u64);
    while measured < steps {
        let mut s: Vec<f64> = (0..dim).map(|_| rng.gen::<f64>()).collect();
        agent.begin_episode(&s).unwrap();
        for t in 1..=limit {
            let goal = walk_step_in(&mut s, w, &mut rng);
            agent.step(-1.0, &s, goal, !goal && t == limit).unwrap();
            if agent.num_clusters() >= k {
                warm += 1;
                if warm == 2000 {
                    readout_time(&agent, dim, "before the measured steps");
                }
                if warm == 2000 {
                    cpu0 = thread_cpu_seconds();
                    let st = agent.learner().values().unwrap().stats();
                    b0 = st.backups;
                    s0 = st.solves;
                } else if warm > 2000 {
                    measured += 1;
                }
            }
            if goal {
                break;
            }
        }
    }
    let dt = thread_cpu_seconds() - cpu0;
    readout_time(&agent, dim, "after them");
    let st = agent.learner().values().unwrap().stats();
    println!(
        "dim {dim} k {k} max_backups {mb} max_stay {ms} index {index} {method}: {:.1} us/step, {:.0} backups/solve, capped {}, residual {:.2e}",
        dt / measured as f64 * 1e6,
        (st.backups - b0) as f64 / (st.solves - s0) as f64,
        st.capped, st.residual
    );
}
