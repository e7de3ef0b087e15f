//! The cluster transition model (`docs/method.md` §3) on a hand-made trajectory, and
//! Eq. 21's solution through Eq. 24 against dynamic programming on a small
//! known semi-MDP built directly as clusters.

use emrl::cluster::evaluation::{EvalParams, WeightsSolver};
use emrl::cluster::learner::ClusterLearner;
use emrl::cluster::learner::EvaluatorConfig;
use emrl::cluster::mixture::MixtureParams;
use emrl::cluster::model::ModelConfig;
use emrl::cluster::model::{ClusterModel, Next, TERMINAL};

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * (1.0 + b.abs())
}

#[test]
fn hand_made_trajectory_counts_means_terminal_and_truncation() {
    let g = 0.5;
    let mut m = ClusterModel::new(g, false);
    for _ in 0..3 {
        m.add_cluster();
    }
    // episode 1: 0 0 1 2 ⊥ with rewards −1 −2 −3 −4
    m.begin_episode(0);
    assert_eq!(m.step(-1.0, Next::Cluster(0)), None);
    assert_eq!(m.step(-2.0, Next::Cluster(1)), Some(0)); // 0→1: τ = 2, G = −1 + ½(−2) = −2
    assert_eq!(m.step(-3.0, Next::Cluster(2)), Some(1)); // 1→2: τ = 1, G = −3
    assert_eq!(m.step(-4.0, Next::Terminal), Some(2)); // 2→⊥: τ = 1, G = −4
    assert_eq!(m.current(), None);
    // episode 2: 0 1 1 and truncated: 0→1 (τ = 1, G = −1); the open segment in 1 is dropped
    m.begin_episode(0);
    assert_eq!(m.step(-1.0, Next::Cluster(1)), Some(0));
    assert_eq!(m.step(-5.0, Next::Cluster(1)), None);
    assert_eq!(m.step(-6.0, Next::Truncated), None);
    // episode 3: 1 0 ⊥: 1→0 (τ = 1, G = −1), 0→⊥ (τ = 1, G = −2)
    m.begin_episode(1);
    assert_eq!(m.step(-1.0, Next::Cluster(0)), Some(1));
    assert_eq!(m.step(-2.0, Next::Terminal), Some(0));

    assert_eq!((m.n(0), m.n(1), m.n(2)), (3, 2, 1));
    let e01 = m.edges(0).iter().find(|e| e.to == 1).unwrap();
    assert_eq!(e01.n, 2);
    assert!(close(e01.t_mean, 1.5) && close(e01.r_mean, -1.5));
    let e0t = m.edges(0).iter().find(|e| e.to == TERMINAL).unwrap();
    assert!(e0t.n == 1 && close(e0t.t_mean, 1.0) && close(e0t.r_mean, -2.0));
    assert!(close(m.p(0, 1), 2.0 / 3.0) && close(m.p(0, TERMINAL), 1.0 / 3.0));
    assert!(close(m.p(1, 2), 0.5) && close(m.p(1, 0), 0.5) && close(m.p(2, TERMINAL), 1.0));
    // the truncated segment left no trace: cluster 1 has only its two departures
    assert_eq!(m.edges(1).len(), 2);
    assert!(close(m.rbar(0), 2.0 / 3.0 * -1.5 + 1.0 / 3.0 * -2.0));
    assert!(close(m.rbar(1), -(0.5 * 3.0 + 0.5 * 1.0)));
    assert!(close(m.rbar(2), -4.0));
    let mut row = Vec::new();
    m.h_row(0, &mut row);
    assert_eq!(row.len(), 2);
    assert_eq!(row[0], (0, 1.0));
    assert_eq!(row[1].0, 1);
    assert!(close(row[1].1, -2.0 / 3.0 * g.powf(1.5)));
    m.h_row(2, &mut row);
    assert_eq!(row, vec![(2, 1.0)]); // ⊥ has no column
}

#[test]
fn every_step_option_counts_self_loops() {
    let mut m = ClusterModel::new(1.0, true);
    m.add_cluster();
    m.add_cluster();
    m.begin_episode(0);
    assert_eq!(m.step(-1.0, Next::Cluster(0)), Some(0));
    assert_eq!(m.step(-1.0, Next::Cluster(1)), Some(0));
    assert_eq!(m.step(-1.0, Next::Terminal), Some(1));
    assert!(close(m.p(0, 0), 0.5) && close(m.p(0, 1), 0.5));
    let mut row = Vec::new();
    m.h_row(0, &mut row);
    assert_eq!(row, vec![(0, 0.5), (1, -0.5)]);
}

/// A known semi-MDP over three far-apart clusters A (s = 0), B (10), C (20), γ = 0.9:
/// A → B (p ½, τ 2, G = −1 − 0.9), A → C (p ½, τ 1, G = −2), B → ⊥ (τ 1, G = −3),
/// C → A (p ¼, τ 1, G = −1), C → ⊥ (p ¾, τ 3, G = −4·0.9²).
#[test]
fn eq21_solution_equals_dynamic_programming() {
    let gamma: f64 = 0.9;
    let mix = MixtureParams::new(1, 1, vec![0.01]).check().unwrap();
    for solver in [WeightsSolver::Dense, WeightsSolver::Incremental] {
        let eval = EvalParams {
            beta: 1e-13,
            solver,
            ..EvalParams::default()
        }
        .check()
        .unwrap();
        let model = ModelConfig {
            gamma,
            every_step: false,
            max_stay: 0,
        };
        let mut l = ClusterLearner::new(mix.clone(), model, EvaluatorConfig::Weights(eval));
        // (states, rewards after each state); every episode terminates
        let (a, b, c) = (0.0, 10.0, 20.0);
        let episodes: Vec<(Vec<f64>, Vec<f64>)> = vec![
            (vec![a, a, b], vec![-1.0, -1.0, -3.0]),
            (vec![a, c, c, c], vec![-2.0, 0.0, 0.0, -4.0]),
            (vec![a, c, c, c], vec![-2.0, 0.0, 0.0, -4.0]),
            (vec![c, c, c], vec![0.0, 0.0, -4.0]),
            (vec![c, a, a, b], vec![-1.0, -1.0, -1.0, -3.0]),
        ];
        for (states, rewards) in &episodes {
            l.begin(&[states[0]], 0, 0.09).unwrap();
            for i in 1..states.len() {
                l.next(rewards[i - 1], &[states[i]], 0, 0.09).unwrap();
            }
            l.end(*rewards.last().unwrap(), true).unwrap();
        }
        assert_eq!(l.mixture().len(), 3);
        // cluster indices by creation order: A = 0, B = 1, C = 2
        let p = |from: usize, to: usize| l.model().p(from, to);
        assert!(close(p(0, 1), 0.5) && close(p(0, 2), 0.5) && close(p(2, 0), 0.25));
        // dynamic programming on the known semi-MDP
        let mut v = [0.0f64; 3];
        for _ in 0..5000 {
            let va = 0.5 * (-1.9 + gamma.powi(2) * v[1]) + 0.5 * (-2.0 + gamma * v[2]);
            let vb = -3.0;
            let vc = 0.25 * (-1.0 + gamma * v[0]) + 0.75 * (-4.0 * gamma * gamma);
            v = [va, vb, vc];
        }
        // Q at the cluster centres: (Φ w)_j with Φ = I here (far apart, M = 1)
        let w = l.weights();
        for (j, &centre) in [a, b, c].iter().enumerate() {
            let q: f64 = (0..3)
                .map(|i| l.mixture().kernel(&[centre], 0, i) * w[i])
                .sum();
            assert!(
                (q - v[j]).abs() < 1e-9 * v[j].abs(),
                "{solver:?}: Q({j}) = {q}, DP gives {}",
                v[j]
            );
        }
    }
}
