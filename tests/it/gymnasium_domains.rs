//! Acrobot and cart-pole against Gymnasium's Acrobot-v1 and CartPole-v1, step for
//! step: the reference trajectories in `tests/data/` (written by
//! `tools/gymnasium_reference.py` with gymnasium 1.4.0) are replayed from the same
//! starts with the same actions, and every state must agree in every bit (a hash over
//! all of them, the full states every 25th step and at each episode's end), with the
//! same step count, end (terminated or truncated) and last reward.

use emrl::env::{Acrobot, AcrobotParams, CartPole, CartPoleParams, DomainSpec, Environment};
use std::path::Path;

struct Episode {
    line: usize,
    start: Vec<f64>,
    actions: Vec<usize>,
    marks: Vec<(usize, Vec<f64>)>,
    steps: usize,
    terminated: bool,
    reward: f64,
    hash: u64,
}

fn floats(tokens: &[&str], file: &str, line: usize) -> Vec<f64> {
    tokens
        .iter()
        .map(|t| {
            t.parse()
                .unwrap_or_else(|_| panic!("{file}:{line}: not a number: {t}"))
        })
        .collect()
}

fn read(name: &str) -> Vec<Episode> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name);
    let text = std::fs::read_to_string(&path).unwrap();
    let mut episodes: Vec<Episode> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let n = i + 1;
        let t: Vec<&str> = line.split_whitespace().collect();
        match t.first().copied() {
            Some("episode") => episodes.push(Episode {
                line: n,
                start: floats(&t[3..], name, n),
                actions: Vec::new(),
                marks: Vec::new(),
                steps: 0,
                terminated: false,
                reward: f64::NAN,
                hash: 0,
            }),
            Some("actions") => {
                let e = episodes.last_mut().unwrap();
                e.actions = t[1].bytes().map(|b| (b - b'0') as usize).collect();
            }
            Some("at") => {
                let e = episodes.last_mut().unwrap();
                e.marks
                    .push((t[1].parse().unwrap(), floats(&t[2..], name, n)));
            }
            Some("end") => {
                let e = episodes.last_mut().unwrap();
                e.steps = t[1].parse().unwrap();
                e.terminated = t[2] == "terminated";
                e.reward = t[4].parse().unwrap();
                e.hash = u64::from_str_radix(t[6], 16).unwrap();
            }
            _ => {}
        }
    }
    episodes
}

fn fnv(mut h: u64, values: &[f64]) -> u64 {
    for x in values {
        for b in x.to_le_bytes() {
            h = (h ^ b as u64).wrapping_mul(0x100000001b3);
        }
    }
    h
}

/// Replays every episode of `file` on `env`; `physical` reads the state Gymnasium
/// keeps (`env.unwrapped.state`). Returns (episodes, steps, terminal steps).
fn replay<E: Environment>(
    file: &str,
    mut env: E,
    physical: impl Fn(&E) -> Vec<f64>,
) -> (usize, usize, usize) {
    let episodes = read(file);
    let (mut steps, mut ends) = (0, 0);
    for e in &episodes {
        env.reset(Some(e.line as u64));
        env.set_state(&e.start).unwrap();
        assert_eq!(physical(&env), e.start, "{file}:{}: start", e.line);
        let mut h = 0xcbf29ce484222325;
        let mut marks = e.marks.iter();
        let mut mark = marks.next();
        let mut last = None;
        for (t, &a) in e.actions.iter().enumerate() {
            let o = env.step(a).unwrap();
            let s = physical(&env);
            h = fnv(h, &s);
            if let Some((at, want)) = mark {
                if *at == t + 1 {
                    assert_eq!(&s, want, "{file}:{}: state after step {at}", e.line);
                    mark = marks.next();
                }
            }
            let end = o.terminated || o.truncated;
            assert_eq!(
                end,
                t + 1 == e.steps,
                "{file}:{}: ends after {} steps, Gymnasium's after {}",
                e.line,
                t + 1,
                e.steps
            );
            last = Some(o);
        }
        let o = last.unwrap();
        assert_eq!(o.terminated, e.terminated, "{file}:{}", e.line);
        assert_eq!(o.reward, e.reward, "{file}:{}: last reward", e.line);
        assert_eq!(
            h, e.hash,
            "{file}:{}: some state differs in some bit",
            e.line
        );
        steps += e.steps;
        ends += e.terminated as usize;
    }
    (episodes.len(), steps, ends)
}

#[test]
fn acrobot_is_gymnasium_acrobot_v1_bit_for_bit() {
    let env = Acrobot::new(&AcrobotParams::default()).unwrap();
    let (episodes, steps, ends) = replay("gymnasium-acrobot-v1.txt", env, |e| {
        e.physical_state().to_vec()
    });
    assert!(steps >= 10_000 && ends >= 10, "{episodes} {steps} {ends}");
}

#[test]
fn cart_pole_is_gymnasium_cart_pole_v1_bit_for_bit() {
    let env = CartPole::new(&CartPoleParams::default()).unwrap();
    let (episodes, steps, ends) = replay("gymnasium-cartpole-v1.txt", env, |e| e.state().to_vec());
    assert!(steps >= 10_000 && ends >= 100, "{episodes} {steps} {ends}");
}

/// The registry builds the same domains by name (as experiment files and `--env` do).
#[test]
fn both_are_registered_with_gymnasiums_limits() {
    for (name, dim, actions) in [("acrobot", 6, 3), ("cart-pole", 4, 2)] {
        let spec = DomainSpec::from_table(name, &toml::Table::new()).unwrap();
        let info = spec.info();
        assert_eq!((info.obs_dim, info.n_actions), (dim, actions));
        let env = spec.build().unwrap();
        assert_eq!(env.time_limit(), Some(500));
        assert_eq!(env.name(), name);
    }
}

fn cart_pole_experiment(params: &str) -> emrl::experiment::ExperimentSpec {
    let text = format!(
        "id = \"cart-pole-optimism\"\ntitle = \"t\"\nclaim = \"c\"\ntrials = 2\nepisodes = 2\nseed = 1\n\
         [measure]\nkind = \"return\"\nwindow = 2\n[domain]\nenv = \"cart-pole\"\n\
         [[methods]]\nmethod = \"cluster-rmax\"\n[methods.params]\n{params}\n\
         [[methods]]\nmethod = \"online-em\"\n[methods.params]\noptimistic_value = 100\n"
    );
    emrl::experiment::ExperimentSpec::parse("cp.toml", &text).unwrap()
}

/// Cart-pole's reward is +1: an R-MAX agent whose unknown actions are worth less
/// than 1 / (1 − γ) would not explore, so the run is refused before it starts, naming
/// the key and the value to set; with it, the run is valid.
#[test]
fn optimism_below_the_domains_largest_reward_is_refused() {
    let e = emrl::experiment::validate(&cart_pole_experiment(""), "cp.toml")
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("methods[0]") && e.contains("cluster-rmax"),
        "{e}"
    );
    assert!(e.contains("set r_max = 1"), "{e}");
    emrl::experiment::validate(&cart_pole_experiment("r_max = 1"), "cp.toml").unwrap();
    let e = emrl::experiment::validate(
        &cart_pole_experiment(
            "r_max = 1\n[[methods]]\nmethod = \"online-em\"\nlabel = \"em-default\"",
        ),
        "cp.toml",
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        e.contains("methods[1]") && e.contains("set optimistic_value = 100"),
        "{e}"
    );
    // Domains whose rewards are ≤ 0 are covered by the defaults (0).
    for env in ["mountain-car", "acrobot", "puddle-world"] {
        let text = format!(
            "id = \"o\"\ntitle = \"t\"\nclaim = \"c\"\ntrials = 2\nepisodes = 2\nseed = 1\n[measure]\nkind = \"return\"\n\
             window = 2\n[domain]\nenv = \"{env}\"\n[[methods]]\nmethod = \"cluster-rmax\"\n\
             [[methods]]\nmethod = \"online-em\"\n"
        );
        let spec = emrl::experiment::ExperimentSpec::parse("o.toml", &text).unwrap();
        emrl::experiment::validate(&spec, "o.toml").unwrap();
    }
}
