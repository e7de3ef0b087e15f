//! Steps per second of `robot-nav` on the shipped maps S1 and S2 with uniformly
//! random actions (resetting when an episode ends), noiseless and noisy.
//! `cargo bench --bench robot_step`; criterion reports time per 1000 steps and
//! the throughput in steps/s.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use emrl::env::robot_nav::RobotNavParams;
use emrl::env::Environment;
use emrl::seed::rng_from_seed;
use rand::Rng as _;

const STEPS: u64 = 1000;

fn robot_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("robot_step");
    group.throughput(Throughput::Elements(STEPS));
    for map in ["s1", "s2"] {
        for noise in [0.0, 0.1] {
            let p = RobotNavParams {
                map: map.into(),
                length_noise: noise,
                heading_noise: noise,
                ..RobotNavParams::default()
            };
            let mut env = p.build(1).expect("shipped map");
            let mut actions = rng_from_seed(2);
            env.reset(Some(3));
            let id = BenchmarkId::new(map, if noise > 0.0 { "noisy" } else { "noiseless" });
            group.bench_function(id, |b| {
                b.iter(|| {
                    let mut total = 0.0;
                    for _ in 0..STEPS {
                        let o = env.step(actions.gen_range(0..8)).expect("active episode");
                        total += o.reward;
                        if o.terminated || o.truncated {
                            env.reset(None);
                        }
                    }
                    black_box(total)
                })
            });
        }
    }
    group.finish();
}

fn robot_reset(c: &mut Criterion) {
    let mut group = c.benchmark_group("robot_reset");
    for map in ["s1", "s2"] {
        let mut env = RobotNavParams {
            map: map.into(),
            ..RobotNavParams::default()
        }
        .build(1)
        .expect("shipped map");
        group.bench_function(map, |b| b.iter(|| black_box(env.reset(None))));
    }
    group.finish();
}

criterion_group!(benches, robot_step, robot_reset);
criterion_main!(benches);
