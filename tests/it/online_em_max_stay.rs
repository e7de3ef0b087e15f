//! `max_stay` (`docs/method.md` §3): an agent that never leaves its cluster. Without the
//! cut nothing is recorded and the cluster's value never moves; with `max_stay = L`
//! every L steps are one self-transition, so after `n` cuts the value is the closed form
//! of a self-loop with the bonus: `v = (R̄ + b L/√n) / (1 − γ^L)`,
//! `R̄ = −(1 − γ^L)/(1 − γ)` for reward −1 per step.

use emrl::agent::online_em::{OnlineEmAgent, OnlineEmParams};
use emrl::agent::Agent;
use emrl::env::Bounds;

/// One action, a state that never changes, reward −1 per step for `steps` steps.
fn stay(max_stay: u32, steps: usize) -> OnlineEmAgent {
    let p = OnlineEmParams {
        max_stay,
        ..OnlineEmParams::default()
    };
    let bounds = Bounds::new(vec![0.0], vec![1.0]);
    let mut agent = OnlineEmAgent::new(&p, &bounds, 1, 7).unwrap();
    let s = [0.5];
    agent.begin_episode(&s).unwrap();
    for _ in 0..steps {
        agent.step(-1.0, &s, false, false).unwrap();
    }
    agent
}

#[test]
fn a_stay_in_one_cluster_is_seen_by_the_values_only_when_cut() {
    let (gamma, b) = (0.99_f64, 1.0);
    assert_eq!(OnlineEmParams::default().gamma, gamma);
    assert_eq!(OnlineEmParams::default().bonus, b);
    assert_eq!(OnlineEmParams::default().max_stay, 50);
    assert_eq!(
        OnlineEmParams::paper().max_stay,
        0,
        "the paper preset never cuts"
    );

    // never cut: 1000 steps in one cluster leave no departure, and its value is 0
    let agent = stay(0, 1000);
    assert_eq!(agent.num_clusters(), 1);
    assert_eq!(agent.learner().model().n(0), 0);
    assert_eq!(agent.cluster_values(), vec![0.0]);

    // cut at L: 4 self-transitions of L steps, and the value of a self-loop
    for l in [10u32, 50] {
        let agent = stay(l, 4 * l as usize + 3);
        assert_eq!(agent.num_clusters(), 1);
        assert_eq!(agent.learner().model().n(0), 4);
        let gl = gamma.powi(l as i32);
        let rbar = -(1.0 - gl) / (1.0 - gamma);
        let want = (rbar + b * f64::from(l) / 2.0) / (1.0 - gl);
        let v = agent.cluster_values()[0];
        // the sweep stops at τ = 1e-5 · max|R̄|, within τ / (1 − γ) of the solve
        let bound = 1e-5 * rbar.abs() / (1.0 - gamma);
        assert!(
            (v - want).abs() <= bound,
            "L {l}: v {v}, closed form {want}"
        );
        assert!(v < -30.0, "L {l}: the loop's value sinks well below 0: {v}");
    }
}
