//! Online LSPI, amortised cost of one agent step (features, accumulation, the greedy
//! next action, and the solve every K_θ = 10 steps with its share of the inverse's
//! refresh) on Puddle World (20×20 RBFs × 4 actions = 1600 features) and Mountain Car
//! (20×20 × 3 = 1200). One measured iteration is `STEPS` consecutive agent + environment
//! steps (a multiple of the refresh rank, so every cost is included in proportion);
//! criterion reports the time per iteration and the throughput in steps per second.
//!
//! The agent is warmed up first (`WARMUP` steps) so the statistics are those of a
//! running learner, not of an empty system.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use emrl::agent::{Agent, OnlineLspiAgent, OnlineLspiParams};
use emrl::env::{Environment, MountainCar, MountainCarParams, PuddleWorld, PuddleWorldParams};
use emrl::features::RbfGridParams;

const STEPS: u64 = 200;
const WARMUP: usize = 3000;

struct Runner<E: Environment> {
    env: E,
    agent: OnlineLspiAgent,
    action: usize,
}

impl<E: Environment> Runner<E> {
    fn new(mut env: E, params: &OnlineLspiParams) -> Self {
        let mut agent = OnlineLspiAgent::new(params, env.bounds(), env.num_actions(), 7).unwrap();
        let s = env.reset(Some(7));
        let action = agent.begin_episode(&s).unwrap();
        let mut r = Runner { env, agent, action };
        r.run(WARMUP as u64);
        r
    }

    fn run(&mut self, steps: u64) -> f64 {
        let mut total = 0.0;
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
                    let s = self.env.reset(None);
                    self.agent.begin_episode(&s).unwrap()
                }
            };
        }
        total
    }
}

/// This process's CPU time (user + system) from `/proc/self/stat`, Linux only (ticks of 10 ms).
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Wall and CPU time per step over `steps` steps (the machine is shared: CPU time
/// excludes time spent waiting for a core).
fn report_cpu<E: Environment>(label: &str, r: &mut Runner<E>, steps: u64) {
    let (t0, c0) = (std::time::Instant::now(), cpu_seconds());
    black_box(r.run(steps));
    let wall = t0.elapsed().as_secs_f64();
    let cpu = c0.and_then(|c0| cpu_seconds().map(|c1| c1 - c0));
    eprintln!(
        "{label}: {steps} steps, wall {:.1} µs/step, CPU {} µs/step",
        wall / steps as f64 * 1e6,
        cpu.map_or("n/a".to_string(), |c| format!(
            "{:.1}",
            c / steps as f64 * 1e6
        ))
    );
}

fn bench_lspi(c: &mut Criterion) {
    let mut group = c.benchmark_group("online_lspi_step");
    group.throughput(Throughput::Elements(STEPS));
    group.sample_size(20);
    for check_every_solve in [true, false] {
        let tag = if check_every_solve {
            "checked"
        } else {
            "check-at-refresh"
        };
        let params = OnlineLspiParams {
            rbf: RbfGridParams::grid(20, 1.0),
            check_every_solve,
            ..Default::default()
        };
        let mut pw = Runner::new(
            PuddleWorld::new(&PuddleWorldParams::default()).unwrap(),
            &params,
        );
        group.bench_function(format!("puddle-world 20x20x4 (1600) {tag}"), |b| {
            b.iter(|| black_box(pw.run(STEPS)))
        });
        report_cpu(&format!("puddle-world {tag}"), &mut pw, 20_000);
        let d = pw.agent.diagnostics();
        eprintln!(
            "puddle-world {tag}: {} steps, {} dense rebuilds, {} refinements, last residual {:?}",
            d.total_steps,
            d.ill_conditioned_solves,
            pw.agent.refinements(),
            d.residual
        );
        let mut mc = Runner::new(
            MountainCar::new(&MountainCarParams::default()).unwrap(),
            &params,
        );
        group.bench_function(format!("mountain-car 20x20x3 (1200) {tag}"), |b| {
            b.iter(|| black_box(mc.run(STEPS)))
        });
        report_cpu(&format!("mountain-car {tag}"), &mut mc, 20_000);
        let d = mc.agent.diagnostics();
        eprintln!(
            "mountain-car {tag}: {} steps, {} dense rebuilds, {} refinements, last residual {:?}",
            d.total_steps,
            d.ill_conditioned_solves,
            mc.agent.refinements(),
            d.residual
        );
    }
    group.finish();
}

criterion_group!(benches, bench_lspi);
criterion_main!(benches);
