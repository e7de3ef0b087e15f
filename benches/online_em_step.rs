//! Time per step of the online-EM agent (`OnlineEmAgent::step`) on a recorded
//! Puddle World stream, at k ≈ 100 and k ≈ 400 clusters, with 4 and 8 actions,
//! for the incremental solve of Eq. 24 (exact, every step), for a dense
//! re-solve at every step, and for the values solver of Eq. 21 (`solver =
//! "values"`: the default, with the optimistic readout and the bonus, and
//! without the bonus), so that the ratios are measured in one run.
//!
//! The stream (observations, rewards, ends) is recorded once from the uniformly
//! random policy; the agent's own action choices are clustered but do not steer
//! the replay. The agent is warmed up on the stream until it holds `k` clusters
//! (the cap), then each measured iteration is one further step.
//!
//! The time reported is the measuring thread's CPU time (Linux
//! `/proc/thread-self/schedstat`; wall time where that is unavailable), so that
//! other processes on a shared machine do not inflate it; set
//! `EMRL_BENCH_WALL=1` for wall time.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use emrl::agent::online_em::{OnlineEmAgent, OnlineEmParams, PerDim};
use emrl::agent::Agent;
use emrl::cluster::evaluation::Solver;
use emrl::env::puddle_world::{PuddleWorld, PuddleWorldParams};
use emrl::env::Environment;
use emrl::seed::rng_from_seed;
use rand::Rng;
use std::time::{Duration, Instant};

/// CPU time this thread has run (Linux), or `None`.
fn thread_cpu() -> Option<Duration> {
    if std::env::var_os("EMRL_BENCH_WALL").is_some() {
        return None;
    }
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(Duration::from_nanos(
        s.split_whitespace().next()?.parse().ok()?,
    ))
}

struct Stream {
    /// (observation, reward of the step that led to it, terminated, truncated); an
    /// entry with `start = true` begins an episode.
    steps: Vec<(Vec<f64>, f64, bool, bool, bool)>,
}

fn record(n: usize) -> Stream {
    let mut env = PuddleWorld::new(&PuddleWorldParams {
        time_limit: 400,
        ..PuddleWorldParams::default()
    })
    .unwrap();
    let mut rng = rng_from_seed(2024);
    let mut steps = Vec::with_capacity(n);
    let mut ep = 0;
    while steps.len() < n {
        let obs = env.reset(Some(ep));
        ep += 1;
        steps.push((obs, 0.0, false, false, true));
        loop {
            let o = env.step(rng.gen_range(0..4)).unwrap();
            let end = o.terminated || o.truncated;
            steps.push((o.observation, o.reward, o.terminated, o.truncated, false));
            if end {
                break;
            }
        }
    }
    Stream { steps }
}

struct Replay<'a> {
    stream: &'a Stream,
    pos: usize,
}

impl Replay<'_> {
    /// Feeds one entry of the stream to the agent.
    fn step(&mut self, agent: &mut OnlineEmAgent) {
        let (obs, r, term, trunc, start) = &self.stream.steps[self.pos];
        self.pos = (self.pos + 1) % self.stream.steps.len();
        if *start {
            agent.begin_episode(obs).unwrap();
        } else {
            agent.step(*r, obs, *term, *trunc).unwrap();
        }
    }
}

fn warmed(
    stream: &Stream,
    k: usize,
    actions: usize,
    base: OnlineEmParams,
) -> (OnlineEmAgent, usize) {
    let floor = if k <= 100 { 0.1 } else { 0.05 };
    let p = OnlineEmParams {
        sigma0: PerDim::All(floor),
        floor: PerDim::All(floor),
        max_clusters: Some(k),
        ..base
    };
    let env = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
    let mut agent = OnlineEmAgent::new(&p, env.bounds(), actions, 1).unwrap();
    let mut replay = Replay { stream, pos: 0 };
    // warm up to the cap (and a bit further, so the cluster statistics settle)
    let mut extra = 0;
    while extra < 2000 {
        replay.step(&mut agent);
        if agent.num_clusters() >= k {
            extra += 1;
        }
        assert!(replay.pos != 0, "stream too short to reach k = {k}");
    }
    // continue from an episode start
    while !stream.steps[replay.pos].4 {
        replay.step(&mut agent);
    }
    (agent, replay.pos)
}

fn bench(c: &mut Criterion) {
    let stream = record(200_000);
    let mut group = c.benchmark_group("online_em_step");
    group.warm_up_time(Duration::from_secs(1));
    for &(k, actions) in &[(100usize, 4usize), (100, 8), (400, 4), (400, 8)] {
        let (warm, pos) = warmed(&stream, k, actions, OnlineEmParams::paper());
        let (warm_values, pos_values) = warmed(&stream, k, actions, OnlineEmParams::default());
        let no_bonus = OnlineEmParams {
            bonus: 0.0,
            ..OnlineEmParams::default()
        };
        let (warm_values0, pos_values0) = warmed(&stream, k, actions, no_bonus);
        for name in ["incremental", "dense", "values", "values-nobonus"] {
            let (mut agent, pos) = match name {
                "values" => (warm_values.clone(), pos_values),
                "values-nobonus" => (warm_values0.clone(), pos_values0),
                _ => (warm.clone(), pos),
            };
            if name == "dense" {
                agent.set_solver(Solver::Dense);
            }
            if name == "dense" {
                group
                    .sample_size(10)
                    .measurement_time(Duration::from_secs(8));
            } else {
                group
                    .sample_size(30)
                    .measurement_time(Duration::from_secs(5));
            }
            // One agent runs on through the stream across all samples, so that the
            // periodic dense refactorisations are amortised at their real rate.
            let mut replay = Replay {
                stream: &stream,
                pos,
            };
            let before = *agent.learner().eval.stats();
            let mut steps = 0u64;
            group.bench_function(BenchmarkId::new(name, format!("k{k}_a{actions}")), |b| {
                b.iter_custom(|iters| {
                    let cpu0 = thread_cpu();
                    let start = Instant::now();
                    for _ in 0..iters {
                        replay.step(&mut agent);
                    }
                    let dt = match (cpu0, thread_cpu()) {
                        (Some(a), Some(b)) => b.saturating_sub(a),
                        _ => start.elapsed(),
                    };
                    steps += iters;
                    assert_eq!(agent.num_clusters(), k);
                    dt
                })
            });
            if let Some(v) = &agent.learner().values {
                eprintln!(
                    "  [{name} k{k}_a{actions}] measured {steps} steps: {:.1} backups per solve in all, {} capped",
                    v.stats().backups as f64 / v.stats().solves.max(1) as f64,
                    v.stats().capped
                );
                continue;
            }
            let after = *agent.learner().eval.stats();
            eprintln!(
                "  [{name} k{k}_a{actions}] measured {steps} steps: solves {}, refactors {}, refinements {}, rejected {}",
                after.solves - before.solves,
                after.refactors - before.refactors,
                after.refinements - before.refinements,
                after.rejected - before.rejected
            );
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
