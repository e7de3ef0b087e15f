//! LSTD on Boyan's chain (13 and 98 states) with one Gaussian RBF per state, width 1:
//! the RMSE against the true `V(s) = −2(s − 1)` falls with episodes.
//!
//! The chain is simulated here directly (random policy: from s ≥ 3 to s−1 or s−2 with
//! probability ½, reward −3; 2 → 1 with −2; 1 → 0 with 0), independently of `src/env`.

use emrl::agent::{Agent, LstdAgent, LstdParams};
use emrl::env::Bounds;
use emrl::features::RbfGridParams;
use emrl::seed::rng_from_seed;
use rand::Rng;

fn chain_agent(n: usize, seed: u64) -> LstdAgent {
    let params = LstdParams {
        rbf: RbfGridParams {
            threshold: 0.0,
            ..RbfGridParams::explicit_1d((1..=n).map(|s| s as f64).collect(), 1.0)
        },
        gamma: 1.0,
        ..Default::default()
    };
    LstdAgent::new(&params, &Bounds::new(vec![0.0], vec![n as f64]), 1, seed).unwrap()
}

fn run_episode(agent: &mut LstdAgent, n: usize, rng: &mut emrl::seed::Rng) {
    let mut s = n;
    agent.begin_episode(&[s as f64]).unwrap();
    loop {
        let (next, r) = match s {
            1 => (0, 0.0),
            2 => (1, -2.0),
            _ => (if rng.gen_bool(0.5) { s - 1 } else { s - 2 }, -3.0),
        };
        let out = agent.step(r, &[next as f64], next == 0, false).unwrap();
        s = next;
        if out.is_none() {
            assert_eq!(s, 0);
            return;
        }
    }
}

fn rmse(agent: &LstdAgent, n: usize) -> f64 {
    let se: f64 = (1..=n)
        .map(|s| (agent.value(&[s as f64]) + 2.0 * (s as f64 - 1.0)).powi(2))
        .sum();
    (se / n as f64).sqrt()
}

/// Mean RMSE over `trials` after each episode count in `checkpoints`.
fn mean_rmse_curve(n: usize, trials: u64, checkpoints: &[usize]) -> Vec<f64> {
    let mut sums = vec![0.0; checkpoints.len()];
    for t in 0..trials {
        let mut agent = chain_agent(n, t);
        let mut rng = rng_from_seed(1000 + t);
        let mut done = 0;
        for (k, &c) in checkpoints.iter().enumerate() {
            while done < c {
                run_episode(&mut agent, n, &mut rng);
                done += 1;
            }
            sums[k] += rmse(&agent, n);
        }
    }
    sums.iter().map(|s| s / trials as f64).collect()
}

#[test]
fn lstd_converges_on_the_13_state_chain() {
    let checkpoints = [1, 10, 100, 300];
    let curve = mean_rmse_curve(13, 30, &checkpoints);
    eprintln!("13-state chain, mean RMSE over 30 trials after {checkpoints:?} episodes: {curve:?}");
    assert!(
        curve.windows(2).all(|w| w[1] < w[0]),
        "RMSE falls: {curve:?}"
    );
    assert!(curve[3] < 0.35 * curve[0], "{curve:?}");
    assert!(curve[3] < 1.0, "{curve:?}");
}

#[test]
fn lstd_converges_on_the_98_state_chain() {
    let checkpoints = [1, 10, 100];
    let curve = mean_rmse_curve(98, 10, &checkpoints);
    eprintln!("98-state chain, mean RMSE over 10 trials after {checkpoints:?} episodes: {curve:?}");
    assert!(
        curve.windows(2).all(|w| w[1] < w[0]),
        "RMSE falls: {curve:?}"
    );
    assert!(curve[2] < 0.35 * curve[0], "{curve:?}");
}

/// The full measurement (run with `--ignored`): 30 trials, up to 1000 episodes.
#[test]
#[ignore]
fn lstd_chain_curves_full() {
    let checkpoints = [1, 10, 100, 1000];
    for n in [13, 98] {
        let curve = mean_rmse_curve(n, 30, &checkpoints);
        eprintln!(
            "{n}-state chain, mean RMSE over 30 trials after {checkpoints:?} episodes: {curve:?}"
        );
        assert!(curve.windows(2).all(|w| w[1] < w[0]));
    }
}

/// The same measurement through the project's domain and the uniform-policy wrapper
/// (the path the experiments take): a 1-action environment, V(s) = Q(s, 0).
#[test]
fn lstd_through_the_uniform_policy_wrapper() {
    use emrl::env::boyan_chain::random_policy_value;
    use emrl::env::{BoyanChain, BoyanChainParams, Environment, UniformPolicy};
    let n = 13;
    let mut rmse_at = Vec::new();
    let trials = 20u64;
    let checkpoints = [1usize, 10, 100];
    let mut sums = vec![0.0; checkpoints.len()];
    for t in 0..trials {
        let mut env = UniformPolicy::new(
            BoyanChain::new(&BoyanChainParams {
                n,
                time_limit: 1000,
            })
            .unwrap(),
            t,
        );
        assert_eq!(env.num_actions(), 1);
        let mut agent = chain_agent(n, t);
        let truth = random_policy_value(n);
        let mut first = Some(t);
        let mut done = 0;
        for (k, &c) in checkpoints.iter().enumerate() {
            while done < c {
                let s = env.reset(first.take());
                let mut a = agent.begin_episode(&s).unwrap();
                loop {
                    let out = env.step(a).unwrap();
                    match agent
                        .step(out.reward, &out.observation, out.terminated, out.truncated)
                        .unwrap()
                    {
                        Some(x) => a = x,
                        None => break,
                    }
                }
                done += 1;
            }
            let mut q = [0.0];
            let se: f64 = (1..=n)
                .map(|s| {
                    agent.q_values(&[s as f64], &mut q);
                    (q[0] - truth[s]).powi(2)
                })
                .sum();
            sums[k] += (se / n as f64).sqrt();
        }
    }
    for s in &sums {
        rmse_at.push(s / trials as f64);
    }
    eprintln!("13-state chain via UniformPolicy, mean RMSE over {trials} trials after {checkpoints:?} episodes: {rmse_at:?}");
    assert!(rmse_at.windows(2).all(|w| w[1] < w[0]), "{rmse_at:?}");
    assert!(rmse_at[2] < 0.5, "{rmse_at:?}");
}
