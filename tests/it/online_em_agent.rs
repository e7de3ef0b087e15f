//! The online-EM agent on the paper's domains: the incremental weights against a
//! dense direct solve at every step (Puddle World, the 98-state chain under the
//! random policy), and learning at small scale (13-state chain control,
//! Mountain Car rl-glue).

use emrl::agent::online_em::{OnlineEmAgent, OnlineEmParams, PerDim};
use emrl::agent::Agent;
use emrl::cluster::evaluation::{dense_reference, dense_system};
use emrl::env::boyan_chain::{optimal_value, random_policy_value, BoyanChain, BoyanChainParams};
use emrl::env::mountain_car::{MountainCar, MountainCarParams};
use emrl::env::policy::UniformPolicy;
use emrl::env::puddle_world::{PuddleWorld, PuddleWorldParams};
use emrl::env::Environment;
use emrl::seed::rng_from_seed;
use rand::Rng;

use crate::common::rel_diff;

/// Runs `steps` steps (whole episodes until then), calling `check` after every step.
fn run<E: Environment>(
    env: &mut E,
    agent: &mut OnlineEmAgent,
    steps: usize,
    seed: u64,
    mut check: impl FnMut(&OnlineEmAgent, usize),
) -> Vec<f64> {
    let mut returns = Vec::new();
    let mut t = 0;
    let mut ep = 0u64;
    while t < steps {
        let obs = env.reset(Some(seed.wrapping_add(ep)));
        ep += 1;
        let mut a = agent.begin_episode(&obs).unwrap();
        check(agent, t);
        let mut ret = 0.0;
        loop {
            let o = env.step(a).unwrap();
            ret += o.reward;
            t += 1;
            let next = agent
                .step(
                    o.reward,
                    &o.observation,
                    o.terminated,
                    o.truncated || t >= steps,
                )
                .unwrap();
            check(agent, t);
            match next {
                Some(n) => a = n,
                None => break,
            }
        }
        returns.push(ret);
    }
    returns
}

fn cond(agent: &OnlineEmAgent) -> f64 {
    let l = agent.learner();
    let (a, _) = dense_system(l.mixture(), l.model(), agent.beta_in_use().unwrap());
    let sv = a.singular_values().unwrap();
    sv.iter().cloned().fold(0.0, f64::max) / sv.iter().cloned().fold(f64::INFINITY, f64::min)
}

fn dense_check<'a>(
    worst: &'a mut f64,
    worst_cond: &'a mut f64,
    every_cond: usize,
) -> impl FnMut(&OnlineEmAgent, usize) + 'a {
    let _ = every_cond;
    move |agent: &OnlineEmAgent, t: usize| {
        let l = agent.learner();
        let w_ref = dense_reference(l.mixture(), l.model(), agent.beta_in_use().unwrap());
        let d = rel_diff(agent.weights(), &w_ref);
        assert!(
            d <= 1e-8,
            "step {t}: k = {}, relative difference {d:e}, {:?}",
            agent.num_clusters(),
            l.eval().unwrap().stats()
        );
        *worst = worst.max(d);
        if t % every_cond == 0 && t > 0 {
            *worst_cond = worst_cond.max(cond(agent));
        }
    }
}

#[test]
fn puddle_world_weights_match_a_dense_solve_at_every_step() {
    let mut env = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
    let mut agent =
        OnlineEmAgent::new(&OnlineEmParams::paper(), env.bounds(), env.num_actions(), 5).unwrap();
    let (mut worst, mut worst_cond) = (0.0, 0.0);
    run(
        &mut env,
        &mut agent,
        2000,
        100,
        dense_check(&mut worst, &mut worst_cond, 200),
    );
    let st = agent.learner().eval().unwrap().stats();
    eprintln!("puddle world: k = {}, worst relative difference {worst:e}, largest cond(A) {worst_cond:e}, {st:?}", agent.num_clusters());
    assert!(
        agent.num_clusters() > 40,
        "k = {}: the incremental path was barely used",
        agent.num_clusters()
    );
    assert!(st.refactors < st.solves / 4, "mostly dense: {st:?}");
}

fn chain_eval_params(n: usize) -> OnlineEmParams {
    OnlineEmParams {
        sigma0: PerDim::All(0.05),
        floor: PerDim::All(0.05),
        max_clusters: Some(n),
        gamma: 1.0,
        ..OnlineEmParams::paper()
    }
}

#[test]
fn chain_98_weights_match_a_dense_solve_at_every_step() {
    let n = 98;
    let mut env = UniformPolicy::new(
        BoyanChain::new(&BoyanChainParams {
            n,
            time_limit: 1000,
        })
        .unwrap(),
        3,
    );
    assert_eq!(env.num_actions(), 1);
    let mut agent = OnlineEmAgent::new(&chain_eval_params(n), env.bounds(), 1, 7).unwrap();
    let (mut worst, mut worst_cond) = (0.0, 0.0);
    run(
        &mut env,
        &mut agent,
        2000,
        200,
        dense_check(&mut worst, &mut worst_cond, 200),
    );
    let st = agent.learner().eval().unwrap().stats();
    eprintln!("chain 98: k = {}, worst relative difference {worst:e}, largest cond(A) {worst_cond:e}, {st:?}", agent.num_clusters());
    // (0.05·N gives clusters of about 4 states here: k ≈ 20, above the always-dense size)
    assert!(agent.num_clusters() > 14, "k = {}", agent.num_clusters());
    assert!(st.refactors < st.solves / 4, "mostly dense: {st:?}");
    // and the values approach the random policy's
    let v = random_policy_value(n);
    let rmse = ((1..=n)
        .map(|s| (agent.value(&[s as f64]) - v[s]).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    let zero_rmse = ((1..=n).map(|s| v[s].powi(2)).sum::<f64>() / n as f64).sqrt();
    eprintln!("chain 98: RMSE of V after 2000 steps {rmse:.3} (V = 0: {zero_rmse:.1})");
    // measured 4.98 against 112 for V = 0 (clusters of ~5 states here, k = 18)
    assert!(
        rmse < 0.1 * zero_rmse,
        "RMSE {rmse} vs {zero_rmse} for V = 0"
    );
}

#[test]
fn chain_13_evaluation_approaches_the_true_value() {
    let n = 13;
    let v = random_policy_value(n);
    for seed in 0..3u64 {
        let mut env = UniformPolicy::new(
            BoyanChain::new(&BoyanChainParams {
                n,
                time_limit: 1000,
            })
            .unwrap(),
            seed,
        );
        let mut agent = OnlineEmAgent::new(&chain_eval_params(n), env.bounds(), 1, seed).unwrap();
        run(&mut env, &mut agent, 100 * 8, 1000 * seed, |_, _| {});
        let rmse = ((1..=n)
            .map(|s| (agent.value(&[s as f64]) - v[s]).powi(2))
            .sum::<f64>()
            / n as f64)
            .sqrt();
        eprintln!(
            "chain 13 seed {seed}: k = {}, RMSE {rmse:.3}",
            agent.num_clusters()
        );
        assert!(rmse < 1.5, "seed {seed}: RMSE {rmse}");
    }
}

#[test]
fn chain_13_control_greedy_policy_becomes_optimal() {
    let n = 13;
    let vstar = optimal_value(n);
    for seed in 0..4u64 {
        let mut env = BoyanChain::new(&BoyanChainParams {
            n,
            time_limit: 1000,
        })
        .unwrap();
        let p = OnlineEmParams {
            sigma0: PerDim::All(0.05),
            floor: PerDim::All(0.05),
            max_clusters: Some(2 * n),
            ..OnlineEmParams::paper()
        };
        let mut agent = OnlineEmAgent::new(&p, env.bounds(), 2, seed).unwrap();
        let returns = run(&mut env, &mut agent, 1500, seed, |_, _| {});
        // the greedy policy from the start state N: every choice on its path optimal
        let mut s = n;
        let mut ret = 0.0;
        let mut path = vec![s];
        while s >= 3 {
            let a = agent.greedy_action(&[s as f64]);
            let q_star = -3.0 + vstar[s - 1 - a];
            assert!(
                q_star >= vstar[s] - 1e-9,
                "seed {seed}: greedy action {a} suboptimal at state {s} (path {path:?})"
            );
            s -= 1 + a;
            ret -= 3.0;
            path.push(s);
        }
        ret += vstar[s];
        // states off the optimal path (rarely visited once ε is small)
        let off: Vec<usize> = (3..=n)
            .filter(|&s| -3.0 + vstar[s - 1 - agent.greedy_action(&[s as f64])] < vstar[s] - 1e-9)
            .collect();
        let last: f64 = returns.iter().rev().skip(1).take(20).sum::<f64>() / 20.0;
        eprintln!("chain 13 control seed {seed}: {} episodes, k = {}, mean return of the last 20 complete {last:.2}, greedy return {ret} (optimal {}), suboptimal greedy choices off the path {off:?}", returns.len(), agent.num_clusters(), vstar[n]);
        assert_eq!(ret, vstar[n]);
    }
}

/// Mean return of the uniformly random policy on Mountain Car (rl-glue) over `episodes`.
fn random_mountain_car(episodes: u64, seed: u64) -> f64 {
    let mut env = MountainCar::new(&MountainCarParams::default()).unwrap();
    let mut rng = rng_from_seed(seed);
    let mut total = 0.0;
    for e in 0..episodes {
        env.reset(Some(seed + e));
        loop {
            let o = env.step(rng.gen_range(0..3)).unwrap();
            total += o.reward;
            if o.terminated || o.truncated {
                break;
            }
        }
    }
    total / episodes as f64
}

fn mountain_car_run(seed: u64, episodes: usize) -> (Vec<f64>, usize) {
    let mut env = MountainCar::new(&MountainCarParams::default()).unwrap();
    let mut agent = OnlineEmAgent::new(
        &OnlineEmParams::paper(),
        env.bounds(),
        env.num_actions(),
        seed,
    )
    .unwrap();
    let mut returns = Vec::new();
    for e in 0..episodes {
        let obs = env.reset(Some(seed * 100_000 + e as u64));
        let mut a = agent.begin_episode(&obs).unwrap();
        let mut ret = 0.0;
        loop {
            let o = env.step(a).unwrap();
            ret += o.reward;
            match agent
                .step(o.reward, &o.observation, o.terminated, o.truncated)
                .unwrap()
            {
                Some(n) => a = n,
                None => break,
            }
        }
        returns.push(ret);
    }
    (returns, agent.num_clusters())
}

/// The smaller claim that fits in a test: within 40 episodes the mean return of
/// episodes 21–40 beats the random policy by 300 on at least 3 of 4 seeds (seed
/// noise is large: in our runs one seed in five never reached the goal).
#[test]
fn mountain_car_improves_over_random_within_a_few_dozen_episodes() {
    let random = random_mountain_car(30, 77);
    let mut good = 0;
    let mut report = Vec::new();
    for seed in 0..4u64 {
        let (returns, k) = mountain_car_run(seed, 40);
        let last: f64 = returns.iter().rev().take(20).sum::<f64>() / 20.0;
        report.push(format!(
            "seed {seed}: k = {k}, mean of episodes 21-40 {last:.1}"
        ));
        if last > random + 300.0 {
            good += 1;
        }
    }
    eprintln!(
        "mountain car (random policy {random:.1}): {}",
        report.join("; ")
    );
    assert!(
        good >= 3,
        "only {good} of 4 seeds improved (random {random:.1}): {report:?}"
    );
}

// The full claim (online-EM against online LSPI on Mountain Car, 30 trials) is the
// experiment `fig4-mountain-car` with its `[check]`: `emrl reproduce fig4-mountain-car`.
