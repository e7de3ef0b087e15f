//! Sarsa(λ), cost of one agent step on Mountain Car's canonical tiling (8 tilings of
//! 8×8 tiles over x ∈ [−1.2, 0.5], v ∈ [−0.07, 0.07], × 3 actions = 1944 features; the
//! defaults α = 0.5/8, λ = 0.9, γ = 1, ε = 0, trace_min = 1e-4): the active tiles, the Q
//! values of the next state, the greedy choice with random ties and the update of the live
//! traces. Two measures, each over `STEPS` consecutive steps per iteration (criterion's
//! throughput is per step):
//!
//! * `agent+env` — the agent learning on-line on the environment (the environment's step,
//!   a few ns, included);
//! * `agent` — the agent alone, replaying a recorded stream of its own on-line
//!   transitions (the actions it returns are not taken, the cost per step is the same).
//!
//! The agent is warmed up first (`WARMUP` episodes), so the traces are those of a
//! running learner (the episodes then last about 100–150 steps).

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use emrl::agent::{Agent, SarsaLambdaAgent, SarsaLambdaParams};
use emrl::env::{Environment, MountainCar, MountainCarParams};
use emrl::features::TileCodingParams;

const STEPS: u64 = 1000;
const WARMUP: usize = 50;

fn params() -> SarsaLambdaParams {
    SarsaLambdaParams {
        tiles: TileCodingParams {
            low: Some(vec![-1.2, -0.07]),
            high: Some(vec![0.5, 0.07]),
            ..Default::default()
        },
        ..Default::default()
    }
}

struct Runner {
    env: MountainCar,
    agent: SarsaLambdaAgent,
    action: usize,
}

impl Runner {
    fn new() -> Self {
        let mut env = MountainCar::new(&MountainCarParams::default()).unwrap();
        let mut agent = SarsaLambdaAgent::new(&params(), env.bounds(), 3, 7).unwrap();
        let s = env.reset(Some(7));
        let action = agent.begin_episode(&s).unwrap();
        let mut r = Runner { env, agent, action };
        let mut episodes = 0;
        while episodes < WARMUP {
            episodes += r.run(1).1;
        }
        r
    }

    /// `steps` agent + environment steps; the return and the episodes finished.
    fn run(&mut self, steps: u64) -> (f64, usize) {
        let (mut total, mut ends) = (0.0, 0);
        for _ in 0..steps {
            let out = self.env.step(self.action).unwrap();
            total += out.reward;
            self.action = match self
                .agent
                .step(out.reward, &out.observation, out.terminated, out.truncated)
                .unwrap()
            {
                Some(a) => a,
                None => {
                    ends += 1;
                    let s = self.env.reset(None);
                    self.agent.begin_episode(&s).unwrap()
                }
            };
        }
        (total, ends)
    }
}

/// A recorded event of the on-line learner: an episode start, or a step.
enum Event {
    Begin([f64; 2]),
    Step {
        reward: f64,
        obs: [f64; 2],
        terminated: bool,
        truncated: bool,
    },
}

/// `steps` steps of the learner from an episode start, with the starts in between.
fn record(r: &mut Runner, steps: usize) -> Vec<Event> {
    let s = r.env.reset(None);
    r.action = r.agent.begin_episode(&s).unwrap();
    let mut out = vec![Event::Begin([s[0], s[1]])];
    for _ in 0..steps {
        let o = r.env.step(r.action).unwrap();
        out.push(Event::Step {
            reward: o.reward,
            obs: [o.observation[0], o.observation[1]],
            terminated: o.terminated,
            truncated: o.truncated,
        });
        match r
            .agent
            .step(o.reward, &o.observation, o.terminated, o.truncated)
            .unwrap()
        {
            Some(a) => r.action = a,
            None => {
                let s = r.env.reset(None);
                r.action = r.agent.begin_episode(&s).unwrap();
                out.push(Event::Begin([s[0], s[1]]));
            }
        }
    }
    out
}

fn bench_sarsa(c: &mut Criterion) {
    let mut group = c.benchmark_group("sarsa_step");
    group.throughput(Throughput::Elements(STEPS));
    let mut live = Runner::new();
    group.bench_function("mountain-car 8x(9x9)x3 (1944) agent+env", |b| {
        b.iter(|| black_box(live.run(STEPS)))
    });
    let d = live.agent.diagnostics();
    eprintln!(
        "agent+env: {} steps in all, {} live traces at the end",
        d.total_steps,
        live.agent.live_traces()
    );
    // Replay: a second warmed-up agent steps through a recorded stream of the learner's
    // events, cyclically (a replayed step ends the episode exactly where the recorded one
    // did, so the stream stays consistent).
    let mut rec = Runner::new();
    let events = record(&mut rec, 20_000);
    let mut agent = Runner::new().agent;
    let mut i = 0;
    let (mut live_sum, mut live_n) = (0usize, 0usize);
    group.bench_function("mountain-car 8x(9x9)x3 (1944) agent", |b| {
        b.iter(|| {
            let mut steps = 0;
            while steps < STEPS {
                match &events[i] {
                    Event::Begin(s) => {
                        black_box(agent.begin_episode(s).unwrap());
                    }
                    Event::Step {
                        reward,
                        obs,
                        terminated,
                        truncated,
                    } => {
                        black_box(agent.step(*reward, obs, *terminated, *truncated).unwrap());
                        live_sum += agent.live_traces();
                        live_n += 1;
                        steps += 1;
                    }
                }
                i = (i + 1) % events.len();
            }
        })
    });
    eprintln!(
        "agent: {:.1} live traces per step on average",
        live_sum as f64 / live_n.max(1) as f64
    );
    group.finish();
}

criterion_group!(benches, bench_sarsa);
criterion_main!(benches);
