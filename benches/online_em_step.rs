//! Time per step of the online-EM agent (`OnlineEmAgent::step`) on a recorded
//! Puddle World stream, at k ≈ 100 and k ≈ 400 clusters, with 4 and 8 actions,
//! for the incremental solve of Eq. 24 (exact, every step), for a dense
//! re-solve at every step, and for the values solver of Eq. 21 (`solver =
//! "values"`: the default, with the optimistic readout and the bonus, and
//! without the bonus; `values-factored` is the default with `value_method =
//! "factored"` from the same warmed state), so that the ratios are measured in one run.
//!
//! The stream (observations, rewards, ends) is recorded once from the uniformly
//! random policy; the agent's own action choices are clustered but do not steer
//! the replay. The agent is warmed up on the stream until it holds `k` clusters
//! (the cap), then each measured iteration is one further step.
//!
//! `synthetic_*` (the cost curve, `docs/method.md` §2.6): the default agent
//! (`solver = "values"`, the optimistic readout) on a synthetic 2-D stream —
//! episodes of a noisy walk towards a goal corner of the unit square, reward −1
//! per step — with Σ₀ = floor = `(1/√k)²` and the cap `max_clusters = k`, for
//! k = 100 … 10⁴, with the index and with the full scan, with the index and
//! `value_method = "factored"`, and with the index and a budget of 100 backups per
//! step (`value_method = "sweep"`, `max_backups = 100`; all from the same warmed state). Per step it reports the whole step (`synthetic_step`)
//! and its parts apart: the readout of Q(s, ·) at the stream's states
//! (`synthetic_readout`) and the E-step with the winner and the creation test
//! (`synthetic_estep`, `Mixture::assign` on a copy of the mixture); the rest of a
//! step (the M-step, the model, the value update) is printed as the difference.
//!
//! The time reported is the measuring thread's CPU time (Linux
//! `/proc/thread-self/schedstat`; wall time where that is unavailable), so that
//! other processes on a shared machine do not inflate it; set
//! `EMRL_BENCH_WALL=1` for wall time.
//!
//! `synthetic_step_dims`: the default agent's whole step on the same walk in the 4-D
//! unit cube at k = 10⁴ (issue #28: ≤ 100 µs), with the full scan, the index and
//! the index's kernel cut (`EMRL_BENCH_CUT`, default 1e-3); `EMRL_BENCH_DIMS=4,6` and
//! `EMRL_BENCH_KS` choose, `EMRL_BENCH_DIMS_ONLY=1` runs only these.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use emrl::agent::online_em::{OnlineEmAgent, OnlineEmParams, PerDim};
use emrl::agent::Agent;
use emrl::cluster::evaluation::WeightsSolver;
use emrl::cluster::mixture::Search;
use emrl::cluster::values::ValueMethod;
use emrl::env::puddle_world::{PuddleWorld, PuddleWorldParams};
use emrl::env::Bounds;
use emrl::env::Environment;
use emrl::seed::rng_from_seed;
use rand::Rng;
use std::time::{Duration, Instant};

#[path = "common/synthetic_walk.rs"]
mod synthetic_walk;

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
    if std::env::var_os("EMRL_BENCH_SYNTHETIC_ONLY").is_some()
        || std::env::var_os("EMRL_BENCH_DIMS_ONLY").is_some()
    {
        return;
    }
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
        for name in [
            "incremental",
            "dense",
            "values",
            "values-sweep",
            "values-factored",
            "values-nobonus",
        ] {
            let (mut agent, pos) = match name {
                "values" => (warm_values.clone(), pos_values),
                "values-sweep" | "values-factored" => {
                    let mut a = warm_values.clone();
                    a.set_value_method(if name == "values-sweep" {
                        ValueMethod::Sweep
                    } else {
                        ValueMethod::Factored
                    })
                    .expect("a values agent");
                    (a, pos_values)
                }
                "values-nobonus" => (warm_values0.clone(), pos_values0),
                _ => (warm.clone(), pos),
            };
            if name == "dense" {
                agent
                    .set_solver(WeightsSolver::Dense)
                    .expect("an Eq. 24 agent");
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
            let before = agent
                .learner()
                .eval()
                .map(|e| *e.stats())
                .unwrap_or_default();
            let vbefore = agent
                .learner()
                .values()
                .map(|v| *v.stats())
                .unwrap_or_default();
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
            if let Some(v) = agent.learner().values() {
                let (a, b) = (v.stats(), vbefore);
                eprintln!(
                    "  [{name} k{k}_a{actions}] measured {steps} steps: {:.1} backups per solve, {} capped, {} direct solves, {} factorisations ({} failed)",
                    (a.backups - b.backups) as f64 / (a.solves - b.solves).max(1) as f64,
                    a.capped - b.capped,
                    a.direct_solves - b.direct_solves,
                    a.factorisations - b.factorisations,
                    a.failed_factorisations - b.failed_factorisations
                );
                continue;
            }
            let after = *agent.learner().eval().expect("an Eq. 24 agent").stats();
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

/// The synthetic stream ([`synthetic_walk::synthetic_stream`]).
fn synthetic(k: usize, n: usize) -> Stream {
    Stream {
        steps: synthetic_walk::synthetic_stream(k, n),
    }
}

fn synthetic_warmed(stream: &Stream, k: usize, actions: usize) -> (OnlineEmAgent, usize) {
    synthetic_warmed_in(stream, k, actions, 2, Search::FullScan, None)
}

/// A default agent (σ₀ = floor = the spacing `k^{−1/dim}` of k centres filling the
/// cube, at most k clusters) fed the stream until it has held k clusters for 2 000
/// steps, then to the next episode start.
fn synthetic_warmed_in(
    stream: &Stream,
    k: usize,
    actions: usize,
    dim: usize,
    search: Search,
    kernel_cut: Option<f64>,
) -> (OnlineEmAgent, usize) {
    let w = (k as f64).powf(-1.0 / dim as f64);
    let p = OnlineEmParams {
        sigma0: PerDim::All(w),
        floor: PerDim::All(w),
        max_clusters: Some(k),
        search,
        kernel_cut,
        ..OnlineEmParams::default()
    };
    let bounds = Bounds::new(vec![0.0; dim], vec![1.0; dim]);
    let mut agent = OnlineEmAgent::new(&p, &bounds, actions, 1).unwrap();
    let mut replay = Replay { stream, pos: 0 };
    let mut extra = 0;
    while extra < 2000 {
        replay.step(&mut agent);
        if agent.num_clusters() >= k {
            extra += 1;
        }
        assert!(
            replay.pos != 0,
            "synthetic stream too short to reach k = {k}"
        );
    }
    while !stream.steps[replay.pos].4 {
        replay.step(&mut agent);
    }
    (agent, replay.pos)
}

/// Times `f` per iteration in the thread's CPU time.
fn cpu_timed(iters: u64, mut f: impl FnMut()) -> Duration {
    let cpu0 = thread_cpu();
    let start = Instant::now();
    for _ in 0..iters {
        f();
    }
    match (cpu0, thread_cpu()) {
        (Some(a), Some(b)) => b.saturating_sub(a),
        _ => start.elapsed(),
    }
}

fn bench_synthetic(c: &mut Criterion) {
    if std::env::var_os("EMRL_BENCH_DIMS_ONLY").is_some() {
        return;
    }
    let actions = 8;
    let ks: Vec<usize> = match std::env::var("EMRL_BENCH_KS") {
        Ok(v) => v.split(',').filter_map(|x| x.trim().parse().ok()).collect(),
        Err(_) => vec![100, 400, 1000, 3000, 10_000],
    };
    for &k in &ks {
        let stream = synthetic(k, 100 * k + 100_000);
        let (warm, pos) = synthetic_warmed(&stream, k, actions);
        for (name, search, method, budget) in [
            ("index", Search::Index, ValueMethod::Sweep, None),
            ("full-scan", Search::FullScan, ValueMethod::Sweep, None),
            ("index-factored", Search::Index, ValueMethod::Factored, None),
            ("index-hybrid", Search::Index, ValueMethod::Hybrid, None),
            (
                "index-budget100",
                Search::Index,
                ValueMethod::Sweep,
                Some(100),
            ),
        ] {
            let id = BenchmarkId::new(name, format!("k{k}_a{actions}"));
            let mut agent = warm.clone();
            agent.set_search(search);
            agent.set_value_method(method).expect("a values agent");
            if let Some(b) = budget {
                // prioritized sweeping with a budget: at most b backups per step,
                // the rest left for later steps
                agent.set_max_backups(b).expect("a values agent");
            }
            // readout: Q(s, ·) at the stream's next states (no learning)
            let mut group = c.benchmark_group("synthetic_readout");
            group
                .sample_size(20)
                .warm_up_time(Duration::from_millis(500))
                .measurement_time(Duration::from_secs(2));
            let mut q = vec![0.0; actions];
            let mut at = pos;
            group.bench_function(id.clone(), |b| {
                b.iter_custom(|iters| {
                    cpu_timed(iters, || {
                        agent.q_values(&stream.steps[at].0, &mut q);
                        at = (at + 1) % stream.steps.len();
                    })
                })
            });
            group.finish();
            // E-step, winner and creation test on a copy of the mixture
            let mut group = c.benchmark_group("synthetic_estep");
            group
                .sample_size(20)
                .warm_up_time(Duration::from_millis(500))
                .measurement_time(Duration::from_secs(2));
            let mut mix = agent.learner().mixture().clone();
            let mut at = pos;
            group.bench_function(id.clone(), |b| {
                b.iter_custom(|iters| {
                    cpu_timed(iters, || {
                        let s = &stream.steps[at].0;
                        std::hint::black_box(mix.assign(s, at % actions));
                        at = (at + 1) % stream.steps.len();
                    })
                })
            });
            group.finish();
            // the whole step (readout, clustering, model, values)
            let mut group = c.benchmark_group("synthetic_step");
            group
                .sample_size(20)
                .warm_up_time(Duration::from_millis(500))
                .measurement_time(Duration::from_secs(if k >= 3000 { 6 } else { 3 }));
            let mut replay = Replay {
                stream: &stream,
                pos,
            };
            let mut steps = 0u64;
            let vbefore = agent
                .learner()
                .values()
                .map(|v| *v.stats())
                .unwrap_or_default();
            group.bench_function(id, |b| {
                b.iter_custom(|iters| {
                    let dt = cpu_timed(iters, || replay.step(&mut agent));
                    steps += iters;
                    assert_eq!(agent.num_clusters(), k);
                    dt
                })
            });
            group.finish();
            if let Some(v) = agent.learner().values() {
                let (a, b) = (v.stats(), vbefore);
                eprintln!(
                    "  [synthetic {name} k{k}_a{actions}] measured {steps} steps: {:.1} backups per solve, {} capped, {} direct solves, {} factorisations ({} failed)",
                    (a.backups - b.backups) as f64 / (a.solves - b.solves).max(1) as f64,
                    a.capped - b.capped,
                    a.direct_solves - b.direct_solves,
                    a.factorisations - b.factorisations,
                    a.failed_factorisations - b.failed_factorisations
                );
            }
        }
    }
}

/// The default agent's whole step on the synthetic walk in more dimensions
/// (`EMRL_BENCH_DIMS`, default 4; `EMRL_BENCH_KS`, default 10⁴): issue #28 asks
/// ≤ 100 µs per step at k = 10⁴ in 4-D.
fn bench_synthetic_dims(c: &mut Criterion) {
    let list = |var: &str, default: Vec<usize>| match std::env::var(var) {
        Ok(v) => v.split(',').filter_map(|x| x.trim().parse().ok()).collect(),
        Err(_) => default,
    };
    let actions = 8;
    // the default (full scan), the index with its exact bound, the index with the
    // kernel cut of `evidence/kernel-cut.md` (`EMRL_BENCH_CUT`, default 1e-3)
    let cut: f64 = std::env::var("EMRL_BENCH_CUT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1e-3);
    let rows = [
        ("", Search::FullScan, None),
        ("-index", Search::Index, None),
        ("-cut", Search::Index, Some(cut)),
    ];
    for dim in list("EMRL_BENCH_DIMS", vec![4]) {
        for k in list("EMRL_BENCH_KS", vec![10_000]) {
            let stream = Stream {
                steps: synthetic_walk::synthetic_stream_in(k, 100 * k + 100_000, dim),
            };
            for (suffix, search, kernel_cut) in rows {
                let (mut agent, pos) =
                    synthetic_warmed_in(&stream, k, actions, dim, search, kernel_cut);
                let mut group = c.benchmark_group("synthetic_step_dims");
                group
                    .sample_size(20)
                    .warm_up_time(Duration::from_millis(500))
                    .measurement_time(Duration::from_secs(6));
                let mut replay = Replay {
                    stream: &stream,
                    pos,
                };
                group.bench_function(
                    BenchmarkId::new(format!("{dim}d{suffix}"), format!("k{k}_a{actions}")),
                    |b| b.iter_custom(|iters| cpu_timed(iters, || replay.step(&mut agent))),
                );
                group.finish();
                eprintln!(
                    "  [synthetic {dim}-D{suffix} k{k}_a{actions}] {} clusters",
                    agent.num_clusters()
                );
            }
        }
    }
}

criterion_group!(benches, bench, bench_synthetic, bench_synthetic_dims);
criterion_main!(benches);
