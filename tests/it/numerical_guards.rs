//! Numerical guards: a NaN or infinity stops the trial with an error naming the
//! quantity, the episode and the step; singular systems are rescued by the ridge,
//! give finite results and are counted in `Diagnostics::ill_conditioned_solves`.

use emrl::agent::lstd::{LstdAgent, LstdParams};
use emrl::agent::online_em::{OnlineEmAgent, OnlineEmParams, PerDim, Transitions};
use emrl::agent::online_lspi::{LspiSolver, OnlineLspiAgent, OnlineLspiParams};
use emrl::agent::{Agent, AgentError};
use emrl::env::Bounds;
use emrl::features::RbfGridParams;

fn bounds() -> Bounds {
    Bounds::new(vec![0.0], vec![3.0])
}

/// Every saved-capable method on a 1-d box with `num_actions` actions.
fn agents(num_actions: usize) -> Vec<Box<dyn Agent>> {
    let b = bounds();
    let mut v: Vec<Box<dyn Agent>> = vec![
        Box::new(OnlineEmAgent::new(&OnlineEmParams::paper(), &b, num_actions, 1).unwrap()),
        Box::new(
            OnlineLspiAgent::new(
                &OnlineLspiParams {
                    update_every: 1,
                    ..Default::default()
                },
                &b,
                num_actions,
                1,
            )
            .unwrap(),
        ),
        Box::new(
            OnlineLspiAgent::new(
                &OnlineLspiParams {
                    update_every: 1,
                    solver: LspiSolver::Dense,
                    ..Default::default()
                },
                &b,
                num_actions,
                1,
            )
            .unwrap(),
        ),
    ];
    if num_actions == 1 {
        v.push(Box::new(
            LstdAgent::new(
                &LstdParams {
                    solve_every: emrl::agent::lstd::SolveEvery::Step,
                    ..Default::default()
                },
                &b,
                1,
                1,
            )
            .unwrap(),
        ));
    }
    v
}

fn non_finite(quantity: &str, episode: usize, step: usize) -> AgentError {
    AgentError::NonFinite {
        quantity: quantity.into(),
        episode,
        step,
    }
}

/// One full episode 2.0 → 1.0 → 0.5 (terminal), then a second episode started at 2.5.
fn one_episode_then_begin(agent: &mut dyn Agent) {
    agent.begin_episode(&[2.0]).unwrap();
    assert!(agent.step(-1.0, &[1.0], false, false).unwrap().is_some());
    assert_eq!(agent.step(-1.0, &[0.5], true, false).unwrap(), None);
    agent.begin_episode(&[2.5]).unwrap();
    assert!(agent.step(-1.0, &[2.0], false, false).unwrap().is_some());
}

#[test]
fn a_nan_reward_stops_every_agent_naming_episode_and_step() {
    for m in [1, 3] {
        for mut agent in agents(m) {
            let name = agent.method().to_string();
            one_episode_then_begin(agent.as_mut());
            // Episode 1 (the second), its second step.
            let e = agent.step(f64::NAN, &[1.0], false, false).unwrap_err();
            assert_eq!(e, non_finite("reward", 1, 2), "{name}");
            assert_eq!(e.to_string(), "non-finite reward at episode 1, step 2");
            // An infinite reward on an episode's first step.
            agent.begin_episode(&[2.0]).unwrap();
            assert_eq!(
                agent.step(f64::INFINITY, &[1.0], false, false).unwrap_err(),
                non_finite("reward", 2, 1),
                "{name}"
            );
        }
    }
}

#[test]
fn an_infinite_observation_stops_every_agent_naming_episode_and_step() {
    for m in [1, 3] {
        for mut agent in agents(m) {
            let name = agent.method().to_string();
            one_episode_then_begin(agent.as_mut());
            assert_eq!(
                agent
                    .step(-1.0, &[f64::INFINITY], false, false)
                    .unwrap_err(),
                non_finite("observation", 1, 2),
                "{name}"
            );
            // At the start of an episode: step 0.
            let mut fresh = agents(m).into_iter().find(|a| a.method() == name).unwrap();
            assert_eq!(
                fresh.begin_episode(&[f64::NEG_INFINITY]).unwrap_err(),
                non_finite("observation", 0, 0),
                "{name}"
            );
            assert_eq!(
                fresh.begin_episode(&[f64::NAN]).unwrap_err(),
                non_finite("observation", 0, 0),
                "{name}"
            );
        }
    }
}

/// An RBF map whose one kernel is exactly 1 on the whole box (width 10⁹ spacings) next
/// to the bias: two identical features, so the system is singular.
fn repeated_feature() -> RbfGridParams {
    RbfGridParams {
        counts: Some(vec![1]),
        width: 1e9,
        bias: true,
        threshold: 0.0,
        centres: None,
    }
}

#[test]
fn lstd_rescues_a_singular_system_with_the_ridge_and_counts_it() {
    let p = LstdParams {
        rbf: repeated_feature(),
        ridge: 1e-300,
        ..Default::default()
    };
    let mut agent = LstdAgent::new(&p, &bounds(), 1, 0).unwrap();
    for _ in 0..3 {
        agent.begin_episode(&[2.0]).unwrap();
        agent.step(-1.0, &[1.0], false, false).unwrap();
        agent.step(-2.0, &[0.5], true, false).unwrap();
    }
    let d = agent.diagnostics();
    assert!(d.ill_conditioned_solves >= 3, "{d:?}");
    assert!(
        agent.weights().iter().all(|w| w.is_finite()),
        "{:?}",
        agent.weights()
    );
    // With constant features V is one number; LSTD's fixed point is the return −3.
    let v = agent.value(&[2.0]);
    assert!((v + 3.0).abs() < 1e-6, "V = {v}");
    // A well-posed system (tabular features, the default ridge) is not counted.
    let p = LstdParams {
        rbf: RbfGridParams {
            threshold: 0.0,
            ..RbfGridParams::explicit_1d(vec![1.0, 2.0], 0.01)
        },
        ..Default::default()
    };
    let mut agent = LstdAgent::new(&p, &bounds(), 1, 0).unwrap();
    for _ in 0..3 {
        agent.begin_episode(&[2.0]).unwrap();
        agent.step(-1.0, &[1.0], false, false).unwrap();
        agent.step(-2.0, &[0.0], true, false).unwrap();
    }
    assert_eq!(agent.diagnostics().ill_conditioned_solves, 0);
}

#[test]
fn online_lspi_rescues_a_singular_system_with_the_ridge_and_counts_it() {
    for solver in [LspiSolver::Woodbury, LspiSolver::Dense] {
        let p = OnlineLspiParams {
            rbf: repeated_feature(),
            ridge: 1e-300,
            update_every: 1,
            gamma: 0.9,
            solver,
            ..Default::default()
        };
        let mut agent = OnlineLspiAgent::new(&p, &bounds(), 2, 3).unwrap();
        for _ in 0..4 {
            agent.begin_episode(&[2.0]).unwrap();
            agent.step(-1.0, &[1.0], false, false).unwrap();
            agent.step(-1.0, &[1.5], false, false).unwrap();
            agent.step(-2.0, &[0.5], true, false).unwrap();
        }
        let d = agent.diagnostics();
        assert!(d.ill_conditioned_solves > 0, "{solver:?}: {d:?}");
        assert!(
            agent.theta().iter().all(|t| t.is_finite()),
            "{solver:?}: {:?}",
            agent.theta()
        );
        assert!(agent.ridge() > 1e-300, "{solver:?}: the ridge was raised");
        let mut q = [0.0; 2];
        agent.q_values(&[1.0], &mut q);
        assert!(
            q.iter().all(|v| v.is_finite() && v.abs() < 1e3),
            "{solver:?}: {q:?}"
        );
        // The solve after the raise is sound: residual small.
        assert!(d.residual.unwrap() < 1e-4, "{solver:?}: {d:?}");
    }
}

#[test]
fn online_em_counts_a_singular_system_and_stays_finite() {
    // One action, γ = 1, one cluster covering the box, every step a self-loop:
    // H = 1 − P(j|j) γ = 0, so ΦᵀHΦ = 0 and only the ridge β makes the system solvable.
    let p = OnlineEmParams {
        gamma: 1.0,
        transitions: Transitions::EveryStep,
        sigma0: PerDim::All(10.0),
        floor: PerDim::All(10.0),
        k_min: 0.01,
        ..OnlineEmParams::paper()
    };
    let mut agent = OnlineEmAgent::new(&p, &bounds(), 1, 0).unwrap();
    agent.begin_episode(&[1.0]).unwrap();
    for i in 0..20 {
        agent
            .step(-1.0, &[1.0 + 0.05 * i as f64], false, false)
            .unwrap();
    }
    agent.step(-1.0, &[2.0], false, true).unwrap();
    let d = agent.diagnostics();
    assert_eq!(d.basis_size, 1);
    assert!(d.ill_conditioned_solves > 0, "{d:?}");
    assert!(
        agent.weights().iter().all(|w| w.is_finite()),
        "{:?}",
        agent.weights()
    );
    assert!(agent.value(&[1.5]).is_finite());
    // The values solver meets the same singular row (H_jj = 0): it skips the
    // backup, counts it and stays finite.
    let p = OnlineEmParams {
        gamma: 1.0,
        transitions: Transitions::EveryStep,
        sigma0: PerDim::All(10.0),
        floor: PerDim::All(10.0),
        k_min: 0.01,
        ..OnlineEmParams::default()
    };
    let mut agent = OnlineEmAgent::new(&p, &bounds(), 1, 0).unwrap();
    agent.begin_episode(&[1.0]).unwrap();
    for i in 0..20 {
        agent
            .step(-1.0, &[1.0 + 0.05 * i as f64], false, false)
            .unwrap();
    }
    let d = agent.diagnostics();
    assert!(d.ill_conditioned_solves > 0, "{d:?}");
    assert!(agent.cluster_values().iter().all(|v| v.is_finite()));
    assert!(agent.value(&[1.5]).is_finite());
    // A well-posed run (the default parameters, episodes that terminate) is not counted.
    let mut agent = OnlineEmAgent::new(&OnlineEmParams::paper(), &bounds(), 1, 0).unwrap();
    for _ in 0..3 {
        agent.begin_episode(&[2.5]).unwrap();
        agent.step(-1.0, &[1.5], false, false).unwrap();
        agent.step(-1.0, &[0.5], true, false).unwrap();
    }
    assert_eq!(
        agent.diagnostics().ill_conditioned_solves,
        0,
        "{:?}",
        agent.diagnostics()
    );
}

#[test]
fn a_loaded_agent_stops_on_non_finite_input_too() {
    use emrl::agent::run_episode;
    use emrl::agent::saved::{SavedAgent, TrainingInfo};
    use emrl::env::DomainSpec;
    use emrl::env::TimeLimit;
    let domain = DomainSpec::from_table("puddle-world", &toml::Table::new()).unwrap();
    let mut env = domain.build().unwrap();
    let mut agent = OnlineEmAgent::new(&OnlineEmParams::paper(), env.bounds(), 4, 0).unwrap();
    run_episode(&mut agent, &mut TimeLimit::new(env.as_mut(), 200), Some(0)).unwrap();
    let saved = SavedAgent::new(
        &agent,
        toml::from_str("preset = \"paper\"").unwrap(),
        domain,
        None,
        TrainingInfo {
            episodes: 1,
            seed: 0,
            total_steps: 200,
        },
    )
    .unwrap();
    let mut policy = saved.policy_agent().unwrap();
    policy.begin_episode(&[0.5, 0.5]).unwrap();
    assert!(policy
        .step(-1.0, &[0.4, 0.5], false, false)
        .unwrap()
        .is_some());
    assert_eq!(
        policy
            .step(f64::NAN, &[0.4, 0.5], false, false)
            .unwrap_err(),
        non_finite("reward", 0, 2)
    );
    policy.begin_episode(&[0.5, 0.5]).unwrap();
    assert_eq!(
        policy
            .step(-1.0, &[0.4, f64::INFINITY], false, false)
            .unwrap_err(),
        non_finite("observation", 1, 1)
    );
    assert_eq!(
        policy.begin_episode(&[f64::NAN, 0.5]).unwrap_err(),
        non_finite("observation", 2, 0)
    );
}
