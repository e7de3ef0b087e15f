//! `cluster-rmax`, the planner over state clusters: its values against the chain's
//! closed forms and a dense value iteration of its own model, R-MAX optimism, and the
//! stopping bound (every Bellman residual ≤ τ) after every step of a Mountain Car run.

use emrl::agent::cluster_rmax::{ClusterRmaxAgent, ClusterRmaxParams, GreedyPoint};
use emrl::agent::Agent;
use emrl::env::boyan_chain::{BoyanChain, BoyanChainParams};
use emrl::env::mountain_car::{MountainCar, MountainCarParams};
use emrl::env::puddle_world::{PuddleWorld, PuddleWorldParams};
use emrl::env::{Environment, TimeLimit};

/// Runs one episode of `agent` on `env`, calling `after(agent)` after every step.
fn episode(
    agent: &mut ClusterRmaxAgent,
    env: &mut dyn Environment,
    seed: u64,
    mut after: impl FnMut(&ClusterRmaxAgent),
) -> f64 {
    let obs = env.reset(Some(seed));
    let mut a = agent.begin_episode(&obs).unwrap();
    let mut ret = 0.0;
    loop {
        let o = env.step(a).unwrap();
        ret += o.reward;
        let next = agent
            .step(o.reward, &o.observation, o.terminated, o.truncated)
            .unwrap();
        after(agent);
        match next {
            Some(n) => a = n,
            None => return ret,
        }
    }
}

/// `V*_γ` of Boyan's chain (deterministic moves; index = state): `V(1) = 0`,
/// `V(2) = −2 + γ V(1)`, `V(s) = −3 + γ max(V(s − 1), V(s − 2))`.
fn chain_optimal_discounted(n: usize, gamma: f64) -> Vec<f64> {
    let mut v = vec![0.0f64; n + 1];
    v[2] = -2.0 + gamma * v[1];
    for s in 3..=n {
        v[s] = -3.0 + gamma * v[s - 1].max(v[s - 2]);
    }
    v
}

#[test]
fn on_the_chain_the_planned_values_are_the_optimal_values() {
    chain_values_are_optimal(GreedyPoint::Off);
}

/// The same with the successor valued as the greedy value of the interpolated Q (at a
/// centre, the interpolation is that centre's Q, so the fixed point is the same).
#[test]
fn on_the_chain_greedy_point_planning_finds_the_optimal_values_too() {
    chain_values_are_optimal(GreedyPoint::Plan);
}

fn chain_values_are_optimal(greedy_point: GreedyPoint) {
    // Clusters one state wide and out of each other's reach (width 0.02 of the range,
    // states 1/13 apart), so the model is the chain itself: the planner's V must be
    // V*_γ, within the stopping bound τ / (1 − γ) = 1e-6 / 0.01.
    let n = 13;
    let (gamma, tol) = (0.99, 1e-6);
    let mut env = BoyanChain::new(&BoyanChainParams {
        n,
        ..BoyanChainParams::default()
    })
    .unwrap();
    let params = ClusterRmaxParams {
        width: 0.02,
        act_width: 0.01,
        gamma,
        tolerance: tol,
        greedy_point,
        ..ClusterRmaxParams::default()
    };
    let mut agent = ClusterRmaxAgent::new(&params, env.bounds(), 2, 3).unwrap();
    let mut returns = Vec::new();
    for ep in 0..40 {
        returns.push(episode(&mut agent, &mut env, ep, |_| {}));
    }
    let mdp = agent.mdp();
    assert_eq!(mdp.len(), n, "one cluster per non-terminal state");
    let best = chain_optimal_discounted(n, gamma);
    let bound = tol / (1.0 - gamma) + 1e-9;
    for c in 0..mdp.len() {
        let s = (mdp.centre(c)[0] * n as f64).round() as usize;
        assert!((1..=n).contains(&s));
        for a in 0..2 {
            assert!(
                mdp.known(c, a),
                "state {s}, action {a} was tried (optimism)"
            );
        }
        let v = mdp.values()[c];
        assert!(
            (v - best[s]).abs() <= bound,
            "V(state {s}) = {v}, V*_γ = {}",
            best[s]
        );
    }
    // The dense value iteration of the same model agrees, and the residuals are ≤ τ.
    let reference = mdp.reference_values(1e-13);
    for (v, r) in mdp.values().iter().zip(&reference) {
        assert!((v - r).abs() <= bound, "{v} against the dense solve's {r}");
    }
    assert!(mdp.exact_residual() <= tol + 1e-12);
    // Greedy in the optimal values: the last episode's return is the undiscounted
    // optimum of the chain from n (−3 per step down to 2, then −2).
    let undiscounted = emrl::env::boyan_chain::optimal_value(n)[n];
    assert_eq!(*returns.last().unwrap(), undiscounted);
}

#[test]
fn an_untried_action_is_worth_r_max_over_one_minus_gamma() {
    let mut env = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
    let params = ClusterRmaxParams {
        r_max: 1.0,
        gamma: 0.75,
        ..ClusterRmaxParams::default()
    };
    let mut agent = ClusterRmaxAgent::new(&params, env.bounds(), 4, 1).unwrap();
    let obs = env.reset(Some(0));
    let a = agent.begin_episode(&obs).unwrap();
    let mut q = vec![0.0; 4];
    agent.q_values(&obs, &mut q);
    assert!(
        q.iter().all(|&x| x == 4.0),
        "nothing known: all 1 / (1 − 0.75), {q:?}"
    );
    // After one step from the start, the action taken there is known (density 1 at the
    // start's own cluster) and worth its model, the other three stay optimistic.
    let o = env.step(a).unwrap();
    agent
        .step(o.reward, &o.observation, o.terminated, o.truncated)
        .unwrap();
    let mdp = agent.mdp();
    assert!(mdp.known(0, a));
    for b in 0..4 {
        assert_eq!(mdp.known(0, b), b == a);
        let qb = mdp.q_table()[b];
        if b == a {
            assert!(qb < 4.0 && qb >= o.reward - 0.75 * 4.0, "{qb}");
        } else {
            assert_eq!(qb, 4.0);
        }
    }
    assert_eq!(mdp.v_max(), 4.0);
}

#[test]
fn every_residual_is_within_tolerance_after_every_step_on_mountain_car() {
    residuals_within_tolerance_on_mountain_car(GreedyPoint::Off);
}

/// The same for greedy_point's incremental plan: its residuals are per pair, and its Q
/// within τ / (1 − γ) of the Q* that plain sweeps over every pair find.
#[test]
fn greedy_point_planning_keeps_every_residual_within_tolerance_too() {
    residuals_within_tolerance_on_mountain_car(GreedyPoint::Plan);
}

fn residuals_within_tolerance_on_mountain_car(greedy_point: GreedyPoint) {
    let env = MountainCar::new(&MountainCarParams::default()).unwrap();
    let mut env = TimeLimit::new(env, 400);
    let params = ClusterRmaxParams {
        greedy_point,
        ..ClusterRmaxParams::default()
    };
    let tol = params.tolerance;
    let mut agent = ClusterRmaxAgent::new(&params, env.bounds(), 3, 7).unwrap();
    let mut steps = 0;
    let mut worst: f64 = 0.0;
    for ep in 0..4 {
        episode(&mut agent, &mut env, ep, |ag| {
            steps += 1;
            worst = worst.max(ag.mdp().exact_residual());
        });
    }
    assert!(steps > 300, "{steps} steps");
    assert!(
        worst <= tol * (1.0 + 1e-9),
        "largest residual {worst} against τ = {tol}"
    );
    // And the values are within τ / (1 − γ) of the model's own V* (dense iteration).
    let mdp = agent.mdp();
    assert!(mdp.len() > 50, "{} clusters", mdp.len());
    let bound = tol / (1.0 - params.gamma) + 1e-6;
    let (ours, reference) = match greedy_point {
        GreedyPoint::Off => (mdp.values().to_vec(), mdp.reference_values(1e-10)),
        _ => (mdp.q_table().to_vec(), mdp.reference_point_q(1e-10)),
    };
    let gap = ours
        .iter()
        .zip(&reference)
        .map(|(v, r)| (v - r).abs())
        .fold(0.0, f64::max);
    assert!(gap <= bound, "‖V − V*‖ = {gap} against {bound}");
    assert!(mdp.known_share() > 0.1);
}

#[test]
fn a_new_centre_spreads_again_every_successor_it_changes() {
    // respread 0: every stored weight must then be a fresh spreading's at its point
    let params = ClusterRmaxParams {
        respread: 0.0,
        ..ClusterRmaxParams::default()
    };
    let env = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
    let mut env = TimeLimit::new(env, 300);
    let mut agent = ClusterRmaxAgent::new(&params, env.bounds(), 4, 3).unwrap();
    for ep in 0..6 {
        episode(&mut agent, &mut env, ep, |_| {});
        assert_eq!(agent.mdp().stale_successors(), 0, "after episode {ep}");
    }
    let (_, spreads, _) = agent.mdp().work();
    assert!(agent.mdp().len() > 100, "{} clusters", agent.mdp().len());
    assert!(spreads > 1000, "{spreads} spreadings");
}

#[test]
fn bad_parameters_are_refused_with_the_field() {
    let env = MountainCar::new(&MountainCarParams::default()).unwrap();
    for (params, field) in [
        (
            ClusterRmaxParams {
                gamma: 1.0,
                ..ClusterRmaxParams::default()
            },
            "gamma",
        ),
        (
            ClusterRmaxParams {
                width: 0.0,
                ..ClusterRmaxParams::default()
            },
            "width",
        ),
        (
            ClusterRmaxParams {
                tolerance: f64::NAN,
                ..ClusterRmaxParams::default()
            },
            "tolerance",
        ),
        (
            ClusterRmaxParams {
                plan_every: 0,
                ..ClusterRmaxParams::default()
            },
            "plan_every",
        ),
        (
            ClusterRmaxParams {
                revisit: -0.1,
                ..ClusterRmaxParams::default()
            },
            "revisit",
        ),
    ] {
        let e = ClusterRmaxAgent::new(&params, env.bounds(), 3, 0).unwrap_err();
        assert_eq!(e.field, field, "{e}");
    }
}

/// Walks the agent through `path` (unit-square states, reward −1, never terminal) as
/// one episode cut by the time limit at its last state; the cluster count after each.
fn walk(agent: &mut ClusterRmaxAgent, path: &[[f64; 2]]) -> Vec<usize> {
    let mut counts = vec![];
    agent.begin_episode(&path[0]).unwrap();
    counts.push(agent.mdp().len());
    for (t, s) in path.iter().enumerate().skip(1) {
        let truncated = t + 1 == path.len();
        agent.step(-1.0, s, false, truncated).unwrap();
        counts.push(agent.mdp().len());
    }
    counts
}

#[test]
fn a_loop_gets_a_centre_at_its_third_visit_and_only_with_revisit_on() {
    // A = (0.2, 0.5) becomes a centre; B, 0.5 b away, is within κ of it (no centre by
    // `create_below`) but farther than revisit · b = 0.3 b: the third visit of B splits
    // it off, at B exactly, and nothing else does
    let (a, b) = ([0.2, 0.5], [0.25, 0.5]);
    let cycle = [a, b, a, b, a, b, a, b];
    let unit = emrl::env::Bounds::new(vec![0.0, 0.0], vec![1.0, 1.0]);
    let params = |revisit: f64| ClusterRmaxParams {
        width: 0.1,
        create_outside: 0.0,
        revisit,
        ..ClusterRmaxParams::default()
    };
    let mut off = ClusterRmaxAgent::new(&params(0.0), &unit, 4, 1).unwrap();
    assert_eq!(walk(&mut off, &cycle), vec![1; 8]);
    let mut on = ClusterRmaxAgent::new(&params(0.3), &unit, 4, 1).unwrap();
    assert_eq!(walk(&mut on, &cycle), vec![1, 1, 1, 1, 1, 2, 2, 2]);
    assert_eq!(on.revisit_splits(), 1);
    assert_eq!(on.mdp().centre(1), &b[..]);
    // visits do not carry over from one episode to the next: C, farther than 0.3 b
    // from both centres, visited twice in one episode and once in the next, stays
    // without a centre; three times in one episode, it gets one
    let c = [0.2, 0.54];
    assert_eq!(walk(&mut on, &[c, a, c]), vec![2, 2, 2]);
    assert_eq!(walk(&mut on, &[a, c, a]), vec![2, 2, 2]);
    assert_eq!(walk(&mut on, &[c, a, c, a, c]), vec![2, 2, 2, 2, 3]);
    assert_eq!(on.mdp().centre(2), &c[..]);
    // at a radius beyond B's distance to A's centre, A's centre already covers B
    let mut wide = ClusterRmaxAgent::new(&params(0.6), &unit, 4, 1).unwrap();
    assert_eq!(walk(&mut wide, &cycle), vec![1; 8]);
}
