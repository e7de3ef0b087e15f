//! Steps per second of each domain: uniformly random actions (from a seeded
//! stream), resetting at every episode end. Criterion reports the throughput in
//! steps (elements) per second.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use emrl::env::{DomainSpec, Environment};
use emrl::seed::rng_from_seed;
use rand::Rng as _;

const STEPS: u64 = 10_000;

fn bench_domains(c: &mut Criterion) {
    let domains: &[(&str, &str, &str)] = &[
        ("boyan-chain n=13", "boyan-chain", ""),
        ("boyan-chain n=98", "boyan-chain", "n = 98"),
        ("puddle-world", "puddle-world", ""),
        ("puddle-world noise=0", "puddle-world", "noise = 0"),
        ("mountain-car rl-glue", "mountain-car", ""),
        (
            "mountain-car gymnasium",
            "mountain-car",
            "variant = 'gymnasium'",
        ),
    ];
    let mut group = c.benchmark_group("env_step");
    group.throughput(Throughput::Elements(STEPS));
    for &(label, env, set) in domains {
        let table: toml::Table = set.parse().unwrap();
        let mut domain = DomainSpec::from_table(env, &table)
            .unwrap()
            .build()
            .unwrap();
        let mut actions = rng_from_seed(1);
        domain.reset(Some(1));
        let n = domain.num_actions();
        group.bench_function(label, |b| {
            b.iter(|| {
                let mut total = 0.0;
                for _ in 0..STEPS {
                    let o = domain.step(actions.gen_range(0..n)).unwrap();
                    total += o.reward;
                    if o.terminated || o.truncated {
                        domain.reset(None);
                    }
                }
                black_box(total)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_domains);
criterion_main!(benches);
