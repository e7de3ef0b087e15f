//! Fuzzing without cargo-fuzz: seeded random inputs, panics counted.
//!
//! `cargo run --release --example fuzz -- TARGET N [SEED]` runs `N` inputs of
//! `TARGET` (`yaml`, `maps`, `domains`, `set`, `experiments`, `saved`, `slurm`, or `all`); input `i` is drawn from
//! ChaCha8 seeded with `derive_seed(SEED, [TARGET, i])`, so any input is
//! reproduced by its index (`--only I`). Every call runs under
//! `catch_unwind`; the runner prints the inputs run, the panics and the distinct
//! panic messages (with where they happened), and exits 1 if there was any.

#[path = "targets.rs"]
mod targets;

use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Mutex;
use std::time::Instant;

use emrl::seed::{derive_seed, rng_from_seed};

static LAST_PANIC: Mutex<Option<String>> = Mutex::new(None);

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: fuzz TARGET N [SEED] [--only I]   (TARGET: yaml, maps, domains, set, experiments, saved, slurm, all)";
    let (Some(target), Some(n)) = (
        args.first(),
        args.get(1).and_then(|s| s.parse::<u64>().ok()),
    ) else {
        eprintln!("{usage}");
        std::process::exit(2);
    };
    let seed: u64 = args
        .get(2)
        .filter(|s| !s.starts_with("--"))
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let only: Option<u64> = args
        .iter()
        .position(|a| a == "--only")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok());
    let targets: Vec<&str> = if target == "all" {
        targets::TARGETS.to_vec()
    } else {
        vec![target.as_str()]
    };
    if let Some(t) = targets.iter().find(|t| !targets::TARGETS.contains(t)) {
        eprintln!("unknown target {t}; {usage}");
        std::process::exit(2);
    }
    if only.is_none() {
        std::panic::set_hook(Box::new(|info| {
            let msg = match info.payload().downcast_ref::<&str>() {
                Some(s) => s.to_string(),
                None => info
                    .payload()
                    .downcast_ref::<String>()
                    .cloned()
                    .unwrap_or_else(|| "(non-string payload)".into()),
            };
            let loc = info
                .location()
                .map(|l| format!("{}:{}", l.file(), l.line()))
                .unwrap_or_default();
            *LAST_PANIC.lock().unwrap_or_else(|e| e.into_inner()) = Some(format!("{loc}: {msg}"));
        }));
    }
    let mut failed = false;
    for target in targets {
        let mut fuzz = targets::Fuzz::new();
        if let Some(i) = only {
            // Reproduce one input with the default hook (full message and backtrace).
            let mut rng = rng_from_seed(derive_seed(seed, &[target.into(), i.into()]));
            fuzz.run(target, &mut rng);
            println!("{target}: input {i} ran without a panic");
            continue;
        }
        let start = Instant::now();
        let mut panics = 0u64;
        // message → (count, first input index)
        let mut distinct: BTreeMap<String, (u64, u64)> = BTreeMap::new();
        for i in 0..n {
            let mut rng = rng_from_seed(derive_seed(seed, &[target.into(), i.into()]));
            if catch_unwind(AssertUnwindSafe(|| fuzz.run(target, &mut rng))).is_err() {
                panics += 1;
                let msg = LAST_PANIC
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .take()
                    .unwrap_or_default();
                // Group by location and the message's start (values differ per input).
                let key: String = msg.chars().take(160).collect();
                distinct.entry(key).or_insert((0, i)).0 += 1;
            }
        }
        let secs = start.elapsed().as_secs_f64();
        println!(
            "{target}: inputs {n}, panics {panics}, distinct panic messages {} ({secs:.1} s, {:.0} inputs/s, seed {seed}; accepted {}, built {}, steps {})",
            distinct.len(),
            n as f64 / secs,
            fuzz.accepted,
            fuzz.built,
            fuzz.steps
        );
        if !fuzz.rejected.is_empty() {
            println!("  rejected: {:?}", fuzz.rejected);
        }
        for (msg, (count, first)) in &distinct {
            println!("  {count} × (first at input {first}) {msg}");
        }
        failed |= panics > 0;
    }
    std::process::exit(i32::from(failed));
}
