//! Time per step of `cluster-rmax` (`ClusterRmaxAgent::step`, planning included: every
//! residual ≤ τ after each step), the figures (#25): ≤ 10 µs at k = 400 in 2-D,
//! ≤ 50 µs at k = 10⁴.
//!
//! - `cluster_rmax_mountain_car_learning`: whole learning runs of 15 000 steps (about
//!   fig4-mountain-car's 150 episodes) from a fresh agent, per step: what a figure pays.
//! - `cluster_rmax_mountain_car`: the real domain in closed loop (the agent acts, the
//!   default parameters of fig4-mountain-car), warmed up until it holds 400 clusters;
//!   each measured iteration is one more step of learning (an episode restarts at its
//!   end, so `begin_episode` is part of the cost).
//! - `cluster_rmax_synthetic`: the synthetic 2-D walk of `benches/online_em_step.rs`
//!   (episodes of a noisy walk to a goal corner, reward −1 per step), replayed open loop
//!   with the kernel width `b = 0.8 / √k` (fine enough for k centres to fit) and the cap `max_clusters = k`, for
//!   k = 400 … 10⁴ (`EMRL_BENCH_KS=400,10000` chooses), 4 actions; warmed up to the cap;
//!   and the same walk in the 4-D unit cube (`step_4d`, width `0.8 k^{−1/4}`; issue #28:
//!   ≤ 100 µs at k = 10⁴; `EMRL_BENCH_DIMS=2,4` chooses).
//!
//! `EMRL_BENCH_GREEDY_POINT=plan` runs them all with `greedy_point = "plan"` (the robot
//! figures' setting) instead of the default `off`.
//!
//! The time is the measuring thread's CPU time (`clock_gettime(CLOCK_THREAD_CPUTIME_ID)`;
//! wall time elsewhere, or with `EMRL_BENCH_WALL=1`), so that other processes on a shared
//! machine do not inflate it.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use emrl::agent::cluster_rmax::{ClusterRmaxAgent, ClusterRmaxParams, GreedyPoint};
use emrl::agent::Agent;
use emrl::env::mountain_car::{MountainCar, MountainCarParams};
use emrl::env::{Bounds, Environment};
use std::time::{Duration, Instant};

#[path = "common/synthetic_walk.rs"]
mod synthetic_walk;
use synthetic_walk::{synthetic_stream, synthetic_stream_in, Entry};

/// The default parameters, with `greedy_point` from `EMRL_BENCH_GREEDY_POINT` (`off`
/// unless it says `plan`).
fn base_params() -> ClusterRmaxParams {
    let greedy_point = match std::env::var("EMRL_BENCH_GREEDY_POINT").as_deref() {
        Ok("plan") => GreedyPoint::Plan,
        _ => GreedyPoint::Off,
    };
    ClusterRmaxParams {
        greedy_point,
        ..ClusterRmaxParams::default()
    }
}

/// CPU time this thread has run (`CLOCK_THREAD_CPUTIME_ID`, to the nanosecond: a step
/// here is a few µs, finer than `/proc/thread-self/schedstat` updates), or `None`.
fn thread_cpu() -> Option<Duration> {
    if std::env::var_os("EMRL_BENCH_WALL").is_some() {
        return None;
    }
    #[cfg(unix)]
    {
        let mut t = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `t` is a valid timespec for the call to fill.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
        (rc == 0).then(|| Duration::new(t.tv_sec as u64, t.tv_nsec as u32))
    }
    #[cfg(not(unix))]
    {
        None
    }
}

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

/// The agent acting on Mountain Car, one step at a time.
struct ClosedLoop {
    env: MountainCar,
    agent: ClusterRmaxAgent,
    action: Option<usize>,
    episode: u64,
}

impl ClosedLoop {
    fn step(&mut self) {
        match self.action {
            None => {
                let obs = self.env.reset(Some(self.episode));
                self.episode += 1;
                self.action = Some(self.agent.begin_episode(&obs).unwrap());
            }
            Some(a) => {
                let o = self.env.step(a).unwrap();
                // The figures' episodes are at most 1000 steps (the domain's limit).
                self.action = self
                    .agent
                    .step(o.reward, &o.observation, o.terminated, o.truncated)
                    .unwrap();
            }
        }
    }
}

/// Steps of one learning run in `cluster_rmax_mountain_car_learning`: about the 150
/// episodes of fig4-mountain-car.
const LEARNING_STEPS: u64 = 15_000;

/// The whole learning run from a fresh agent, the early episodes (many clusters and
/// values changing at once) included: each iteration is one run of [`LEARNING_STEPS`]
/// steps, and the time reported is per step (the run's CPU time / its steps).
fn bench_mountain_car_learning(c: &mut Criterion) {
    let mut group = c.benchmark_group("cluster_rmax_mountain_car_learning");
    group.sample_size(10);
    let mut k = 0;
    group.bench_function("step", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for i in 0..iters {
                let env = MountainCar::new(&MountainCarParams::default()).unwrap();
                let agent = ClusterRmaxAgent::new(&base_params(), env.bounds(), 3, i).unwrap();
                let mut run = ClosedLoop {
                    env,
                    agent,
                    action: None,
                    episode: 1000 * i,
                };
                total += cpu_timed(LEARNING_STEPS, || run.step());
                k = run.agent.mdp().len();
            }
            total / LEARNING_STEPS as u32
        })
    });
    group.finish();
    println!("cluster_rmax_mountain_car_learning: k = {k} at the end of a run");
}

fn bench_mountain_car(c: &mut Criterion) {
    let env = MountainCar::new(&MountainCarParams::default()).unwrap();
    let agent = ClusterRmaxAgent::new(&base_params(), env.bounds(), 3, 1).unwrap();
    let mut run = ClosedLoop {
        env,
        agent,
        action: None,
        episode: 0,
    };
    let k = 400;
    while run.agent.mdp().len() < k {
        run.step();
    }
    let mut group = c.benchmark_group("cluster_rmax_mountain_car");
    group.bench_function(BenchmarkId::new("step", k), |b| {
        b.iter_custom(|iters| cpu_timed(iters, || run.step()))
    });
    group.finish();
    println!(
        "cluster_rmax_mountain_car: k = {} after {} episodes, {} steps",
        run.agent.mdp().len(),
        run.episode,
        run.agent.diagnostics().total_steps
    );
}

fn replay(stream: &[Entry], pos: &mut usize, agent: &mut ClusterRmaxAgent) {
    let (obs, r, term, trunc, start) = &stream[*pos];
    *pos = (*pos + 1) % stream.len();
    if *start {
        agent.begin_episode(obs).unwrap();
    } else {
        agent.step(*r, obs, *term, *trunc).unwrap();
    }
}

fn bench_synthetic(c: &mut Criterion) {
    let list = |var: &str, default: Vec<usize>| match std::env::var(var) {
        Ok(v) => v.split(',').filter_map(|x| x.trim().parse().ok()).collect(),
        Err(_) => default,
    };
    let ks = list("EMRL_BENCH_KS", vec![400, 10_000]);
    for dim in list("EMRL_BENCH_DIMS", vec![2, 4]) {
        let bounds = Bounds::new(vec![0.0; dim], vec![1.0; dim]);
        for &k in &ks {
            // the spacing of k centres filling the cube, as 0.8/√k in 2-D
            let width = 0.8 * (k as f64).powf(-1.0 / dim as f64);
            let p = ClusterRmaxParams {
                width,
                act_width: width * 2.0 / 3.0,
                max_clusters: k,
                ..base_params()
            };
            let mut agent = ClusterRmaxAgent::new(&p, &bounds, 4, 1).unwrap();
            let stream = if dim == 2 {
                synthetic_stream(k, 60 * k + 100_000)
            } else {
                synthetic_stream_in(k, 60 * k + 100_000, dim)
            };
            let mut pos = 0;
            let mut extra = 0;
            while extra < 2000 {
                replay(&stream, &mut pos, &mut agent);
                if agent.mdp().len() >= k {
                    extra += 1;
                }
                assert!(pos != 0, "stream too short to reach k = {k} in {dim}-D");
            }
            while !stream[pos].4 {
                replay(&stream, &mut pos, &mut agent);
            }
            let mut group = c.benchmark_group("cluster_rmax_synthetic");
            let name = if dim == 2 {
                "step".to_string()
            } else {
                format!("step_{dim}d")
            };
            group.bench_function(BenchmarkId::new(name, k), |b| {
                b.iter_custom(|iters| cpu_timed(iters, || replay(&stream, &mut pos, &mut agent)))
            });
            group.finish();
            println!(
                "cluster_rmax_synthetic: {dim}-D, k = {}, known share {:.2}",
                agent.mdp().len(),
                agent.mdp().known_share()
            );
        }
    }
}

criterion_group!(
    benches,
    bench_mountain_car_learning,
    bench_mountain_car,
    bench_synthetic
);
criterion_main!(benches);
