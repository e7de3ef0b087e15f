//! `solver = "values"`: the cluster values of Eq. 21 by prioritized sweeping,
//! against a dense solve of the same `H v = R̄` at every step of real runs; and the
//! readouts on the values (normalised, optimistic).

use emrl::agent::online_em::Solver;
use emrl::agent::online_em::{OnlineEmAgent, OnlineEmParams, Readout};
use emrl::agent::Agent;
use emrl::cluster::values::{dense_values, ValueMethod, ValueStats};
use emrl::env::mountain_car::{MountainCar, MountainCarParams};
use emrl::env::puddle_world::{PuddleWorld, PuddleWorldParams};
use emrl::env::{Bounds, Environment};

fn values_params(readout: Readout, tol: f64) -> OnlineEmParams {
    OnlineEmParams {
        solver: Solver::Values,
        readout,
        value_tolerance: tol,
        bonus: 0.0,
        // the paper's ε-greedy, as when the tolerances below were measured (the
        // default is now greedy): these runs test the solver, not the explorer
        epsilon: emrl::schedule::Geometric {
            initial: 0.1,
            decay: 0.999,
            min: 0.001,
        },
        // the tests' tolerances are 100–1000× tighter than the default 1e-6, and a
        // few solves then need more backups than the default cap
        max_backups: 10_000_000,
        // these tests hold sweeping to its bound (the hybrid and the factored
        // solves have their own below)
        value_method: ValueMethod::Sweep,
        ..OnlineEmParams::default()
    }
}

/// Runs `steps` steps of Puddle World from `reset(Some(start))`, an episode cut every
/// 300 steps, and calls `check(t, agent)` after every one.
fn run_puddle(
    agent: &mut OnlineEmAgent,
    start: u64,
    steps: usize,
    mut check: impl FnMut(usize, &OnlineEmAgent),
) {
    let mut env = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
    let mut a = agent.begin_episode(&env.reset(Some(start))).unwrap();
    for t in 0..steps {
        let o = env.step(a).unwrap();
        let end = o.terminated || o.truncated || t % 300 == 299;
        let next = agent
            .step(o.reward, &o.observation, o.terminated, end && !o.terminated)
            .unwrap();
        check(t, agent);
        match next {
            Some(n) if !end => a = n,
            _ => a = agent.begin_episode(&env.reset(None)).unwrap(),
        }
    }
}

/// Runs `steps` steps and, after every one, compares v with a dense LU solve of the
/// model's H and R̄. Returns the worst relative difference, the clusters and the
/// solver's counters.
fn check_against_dense(
    env: &mut dyn Environment,
    p: &OnlineEmParams,
    steps: usize,
) -> (f64, usize, ValueStats) {
    let mut agent = OnlineEmAgent::new(p, env.bounds(), env.num_actions(), 3).unwrap();
    let gamma = p.gamma;
    let mut worst: f64 = 0.0;
    let mut t = 0;
    let mut episode = 0;
    while t < steps {
        let obs = env.reset(Some(episode));
        episode += 1;
        let mut a = agent.begin_episode(&obs).unwrap();
        loop {
            let o = env.step(a).unwrap();
            t += 1;
            let trunc = o.truncated || t % 400 == 0;
            let next = agent
                .step(o.reward, &o.observation, o.terminated, trunc)
                .unwrap();
            let l = agent.learner();
            let v = l.values().unwrap();
            assert_eq!(v.stats().capped, 0, "step {t}: a solve hit max_backups");
            let dense = dense_values(l.model());
            // the documented bound: ‖v − H⁻¹R̄‖_∞ ≤ τ / (1 − γ), τ = tolerance · max|R̄|
            let bound = v.threshold() / (1.0 - gamma);
            let vscale = dense.iter().fold(1e-300f64, |m, x| m.max(x.abs()));
            for (x, y) in v.values().iter().zip(&dense) {
                assert!(
                    (x - y).abs() <= bound * 1.0001 + 1e-12 * vscale,
                    "step {t}: |{x} − {y}| above the bound {bound}; exact residual {} tau {}",
                    v.exact_residual() * v.threshold() / p.value_tolerance,
                    v.threshold()
                );
                worst = worst.max((x - y).abs() / vscale);
            }
            match next {
                Some(n) if !trunc => a = n,
                _ => break,
            }
            if t >= steps {
                break;
            }
        }
    }
    let stats = *agent.learner().values().unwrap().stats();
    (worst, agent.num_clusters(), stats)
}

#[test]
fn values_agree_with_a_dense_solve_at_every_step_on_mountain_car() {
    let mut env = MountainCar::new(&MountainCarParams::default()).unwrap();
    let (worst, k, _) =
        check_against_dense(&mut env, &values_params(Readout::Normalised, 1e-9), 1500);
    assert!(k > 30, "{k} clusters");
    assert!(worst <= 2e-8, "worst relative difference {worst:e}");
}

/// A cap of backups per step leaves work for later steps; the values then obey
/// the bound of what is left, `‖v − H⁻¹R̄‖_∞ ≤ ‖R̄ − Hv‖_∞ / (1 − γ)`, and the
/// residual the solver reports is the exact one. The hybrid solve under a cap below
/// its own budget sweeps as capped sweeping does.
#[test]
fn capped_sweeps_obey_the_bound_of_the_residual_left() {
    for method in [ValueMethod::Sweep, ValueMethod::Hybrid] {
        let env = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
        let p = OnlineEmParams {
            max_backups: 20,
            value_method: method,
            ..OnlineEmParams::default()
        };
        let mut agent = OnlineEmAgent::new(&p, env.bounds(), env.num_actions(), 5).unwrap();
        let mut left = 0;
        run_puddle(&mut agent, 2, 1500, |t, agent| {
            let l = agent.learner();
            let v = l.values().unwrap();
            assert!(v.stats().last_backups <= 20);
            let scale = v.threshold() / p.value_tolerance; // max |R̄|
            let exact = v.exact_residual() * scale;
            let kept = v.stats().residual * scale;
            assert!(
                (exact - kept).abs() <= 1e-9 * scale.max(1.0),
                "{method:?} step {t}: kept residual {kept} vs exact {exact}"
            );
            if exact > v.threshold() {
                left += 1;
            }
            // H v = R̄ + bonus: the dense solve of the bonus system
            let m = l.model();
            let k = m.len();
            let mut h = vec![vec![0.0; k]; k];
            let mut row = Vec::new();
            for (i, hi) in h.iter_mut().enumerate() {
                m.h_row(i, &mut row);
                for &(c, x) in &row {
                    hi[c] += x;
                }
            }
            let want = solve_dense(h, v.rbar().to_vec());
            let bound = exact / (1.0 - p.gamma);
            for (x, y) in v.values().iter().zip(&want) {
                assert!(
                    (x - y).abs() <= bound * (1.0 + 1e-6) + 1e-9,
                    "{method:?} step {t}: |{x} − {y}| above {bound}"
                );
            }
        });
        // the cap binds (else this test shows nothing)
        assert!(left > 50, "{method:?}: {left} steps with work left");
        let v = agent.learner().values().unwrap();
        assert!(v.stats().capped > 50, "{method:?}: {:?}", v.stats());
    }
}

/// `x = A⁻¹ b` by a dense LU (faer), the reference.
fn solve_dense(a: Vec<Vec<f64>>, b: Vec<f64>) -> Vec<f64> {
    use faer::linalg::solvers::Solve;
    let n = b.len();
    let m = faer::Mat::<f64>::from_fn(n, n, |i, j| a[i][j]);
    let mut rhs = faer::Mat::<f64>::from_fn(n, 1, |i, _| b[i]);
    m.partial_piv_lu().solve_in_place(&mut rhs);
    (0..n).map(|i| rhs[(i, 0)]).collect()
}

#[test]
fn values_agree_with_a_dense_solve_at_every_step_on_puddle_world() {
    let env = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
    let p = OnlineEmParams {
        bonus: 0.5,
        ..values_params(Readout::Optimistic, 1e-9)
    };
    // with the bonus, the dense solve is of H v = R̄ + bonus: checked through rbar()
    let mut agent = OnlineEmAgent::new(&p, env.bounds(), env.num_actions(), 4).unwrap();
    run_puddle(&mut agent, 1, 1200, |t, agent| {
        let l = agent.learner();
        let v = l.values().unwrap();
        for j in 0..l.model().len() {
            let n = l.model().n(j);
            let want = if n == 0 {
                0.0
            } else {
                l.model().rbar(j) + 0.5 * l.model().mean_duration(j) / (n as f64).sqrt()
            };
            assert!((v.rbar()[j] - want).abs() <= 1e-12 * want.abs().max(1.0));
        }
        // residual of the bonus system, from the model's rows
        let mut row = Vec::new();
        for j in 0..l.model().len() {
            l.model().h_row(j, &mut row);
            let hv: f64 = row.iter().map(|&(c, h)| h * v.values()[c]).sum();
            assert!(
                (v.rbar()[j] - hv).abs() <= 1.0001 * v.threshold() + 1e-13,
                "step {t}, row {j}: residual {}",
                v.rbar()[j] - hv
            );
        }
    });
    // and without the bonus, the dense comparison
    let mut env = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
    let (worst, k, _) =
        check_against_dense(&mut env, &values_params(Readout::Optimistic, 1e-8), 1200);
    assert!(k > 30, "{k} clusters");
    assert!(worst <= 2e-7, "worst relative difference {worst:e}");
}

/// `value_method = "factored"`: the sparse LU and Woodbury updates solve H v = R̄
/// directly, so at the default tolerance (1e-6) v agrees with a dense solve far
/// inside the bound, and sweeping is left almost nothing to do.
fn check_on(domain: &str, p: &OnlineEmParams, steps: usize) -> (f64, usize, ValueStats) {
    if domain == "mountain-car" {
        let mut env = MountainCar::new(&MountainCarParams::default()).unwrap();
        check_against_dense(&mut env, p, steps)
    } else {
        let mut env = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
        check_against_dense(&mut env, p, steps)
    }
}

/// Runs `method` at tolerance `tol` on Mountain Car (1500 steps) and Puddle World
/// (1200), each step held to a dense solve within `worst` (relative); the counters.
fn check_method_on_both(
    method: ValueMethod,
    tol: f64,
    worst: f64,
) -> Vec<(&'static str, ValueStats)> {
    let mut out = Vec::new();
    for (domain, steps) in [("mountain-car", 1500), ("puddle-world", 1200)] {
        let p = OnlineEmParams {
            value_method: method,
            ..values_params(Readout::Optimistic, tol)
        };
        let (w, k, stats) = check_on(domain, &p, steps);
        assert!(k > 30, "{domain}: {k} clusters");
        assert!(w <= worst, "{domain}: worst relative difference {w:e}");
        out.push((domain, stats));
    }
    out
}

/// `value_method = "hybrid"` sweeps short solves and solves long ones directly:
/// both kinds occur, and every step obeys the sweeps' bound.
#[test]
fn hybrid_values_agree_with_a_dense_solve_at_every_step() {
    for (domain, stats) in check_method_on_both(ValueMethod::Hybrid, 1e-9, 2e-8) {
        assert!(
            stats.direct_solves > 0 && stats.direct_solves < stats.solves,
            "{domain}: {} direct solves of {}",
            stats.direct_solves,
            stats.solves
        );
        assert!(stats.factorisations > 0 && stats.factorisations <= stats.direct_solves);
    }
}

#[test]
fn factored_values_agree_with_a_dense_solve_at_every_step() {
    check_method_on_both(ValueMethod::Factored, 1e-6, 1e-10);
    // the direct solve leaves nothing above τ: (almost) no backups, and H was
    // refactorised as rows changed
    let mut env = MountainCar::new(&MountainCarParams::default()).unwrap();
    let p = OnlineEmParams {
        value_method: ValueMethod::Factored,
        ..OnlineEmParams::default()
    };
    let mut agent = OnlineEmAgent::new(&p, env.bounds(), env.num_actions(), 3).unwrap();
    let mut t = 0;
    for episode in 0.. {
        let obs = env.reset(Some(episode));
        let mut a = agent.begin_episode(&obs).unwrap();
        loop {
            let o = env.step(a).unwrap();
            t += 1;
            let next = agent
                .step(o.reward, &o.observation, o.terminated, o.truncated)
                .unwrap();
            match next {
                Some(n) if t < 3000 => a = n,
                _ => break,
            }
        }
        if t >= 3000 {
            break;
        }
    }
    let st = *agent.learner().values().unwrap().stats();
    assert!(st.factorisations >= 5, "{st:?}");
    assert_eq!(st.failed_factorisations, 0, "{st:?}");
    assert!(
        (st.backups as f64) < 0.01 * st.solves as f64,
        "sweeping after the direct solve: {st:?}"
    );
}

/// A 1-D toy: states in [0, 10], 2 actions; every episode walks right from 0 with
/// action 0 and ends at the goal, reward −1 per step.
fn toy_agent(readout: Readout, known: f64, v_opt: f64) -> OnlineEmAgent {
    let p = OnlineEmParams {
        known_count: known,
        optimistic_value: v_opt,
        epsilon: emrl::schedule::Geometric::constant(0.0),
        ..values_params(readout, 1e-12)
    };
    let mut agent = OnlineEmAgent::new(&p, &Bounds::new(vec![0.0], vec![10.0]), 2, 0).unwrap();
    for _ in 0..3 {
        agent.begin_episode(&[0.0]).unwrap();
        for i in 1..=6 {
            let s = [f64::from(i)];
            agent.step(-1.0, &s, i == 6, false).unwrap();
        }
    }
    agent
}

/// The optimistic readout's closed form: `Q(s, a) = (Σ_j c_ja v_j + max(0, m − W_a) V_opt)
/// / max(W_a, m)` with `c_ja = g_j(s) min(n_ja, m)`, `W_a = Σ_j c_ja`.
#[allow(clippy::needless_range_loop)] // the sums are written as the formula reads
#[test]
fn optimistic_readout_has_its_closed_form() {
    let (m, v_opt) = (4.0, -2.5);
    let agent = toy_agent(Readout::Optimistic, m, v_opt);
    let mix = agent.learner().mixture();
    let v = agent.cluster_values();
    assert!(mix.len() >= 3, "{} clusters", mix.len());
    let mut q = [0.0; 2];
    for s in [0.0, 1.5, 3.0, 5.5, 9.0] {
        agent.q_values(&[s], &mut q);
        for a in 0..2 {
            let (mut num, mut w) = (0.0, 0.0);
            for j in 0..mix.len() {
                let c = mix.gauss_kernel(&[s], j) * mix.counts(j)[a].min(m);
                num += c * v[j];
                w += c;
            }
            let want = (num + (m - w).max(0.0) * v_opt) / w.max(m);
            assert!(
                (q[a] - want).abs() <= 1e-12 * want.abs().max(1.0),
                "s {s}, a {a}"
            );
        }
    }
    // far from every cluster: exactly V_opt
    agent.q_values(&[1e6], &mut q);
    assert_eq!(q, [v_opt, v_opt]);
}

/// Both readouts on values stay within the range of the values (and V_opt).
#[test]
fn readouts_on_values_are_bounded_by_the_cluster_values() {
    for (readout, v_opt) in [
        (Readout::Normalised, 0.0),
        (Readout::Optimistic, 0.0),
        (Readout::Optimistic, -7.0),
    ] {
        let agent = toy_agent(readout, 3.0, v_opt);
        let v = agent.cluster_values();
        let lo = v.iter().cloned().fold(f64::INFINITY, f64::min).min(v_opt);
        let hi = v
            .iter()
            .cloned()
            .fold(f64::NEG_INFINITY, f64::max)
            .max(v_opt);
        let hi = if readout == Readout::Normalised {
            hi.max(0.0)
        } else {
            hi
        };
        let mut q = [0.0; 2];
        for i in 0..=100 {
            let s = f64::from(i) * 0.1;
            agent.q_values(&[s], &mut q);
            for x in q {
                assert!(
                    x >= lo - 1e-9 && x <= hi + 1e-9,
                    "{readout:?}: Q {x} outside [{lo}, {hi}]"
                );
            }
        }
    }
}

#[test]
fn the_kernel_readout_needs_the_weights_of_eq_24() {
    let p = values_params(Readout::Kernel, 1e-6);
    let e = OnlineEmAgent::new(&p, &Bounds::new(vec![0.0], vec![1.0]), 2, 0).unwrap_err();
    assert_eq!(e.field, "readout");
    // the bonus enters Eq. 21's values only: a file that sets it with Eq. 24's
    // solvers is refused, naming the key and the solver that reads it
    let table: toml::Table =
        toml::from_str("solver = \"incremental\"\nreadout = \"kernel\"\nbonus = 1.0").unwrap();
    let e = OnlineEmParams::from_table(&table).unwrap_err();
    assert_eq!(e.path, "bonus");
    assert!(e.message.contains("solver = \"values\""), "{e}");
    // the kernel cut belongs to the index's queries
    let table: toml::Table = toml::from_str("kernel_cut = 1e-3").unwrap();
    let e = OnlineEmParams::from_table(&table).unwrap_err();
    assert_eq!(e.path, "kernel_cut");
    assert!(e.message.contains("search = \"index\""), "{e}");
    let table: toml::Table = toml::from_str("search = \"index\"\nkernel_cut = 1e-3").unwrap();
    assert_eq!(
        OnlineEmParams::from_table(&table).unwrap().kernel_cut,
        Some(1e-3)
    );
}

/// The exploration bonus in closed form on a tiny chain (docs/method.md §5.1):
/// R̄_j ← R̄_j + b · t̄_j / √n_j. Cluster 0 is left after 2 steps for cluster 1,
/// cluster 1 after 1 step for ⊥, every step costs −1, and the chain was run `n`
/// times, so v₁ = −1 + b/√n and v₀ = −(1 + γ) + 2b/√n + γ² v₁. The bonus decays
/// as the chain is repeated: a path taken often is worth less than a new one.
#[test]
fn the_exploration_bonus_has_its_closed_form_on_a_tiny_chain() {
    use emrl::cluster::model::{ClusterModel, Next};
    use emrl::cluster::values::ClusterValues;
    let (gamma, b) = (0.95, 3.0);
    let mut m = ClusterModel::new(gamma, false);
    let mut cv = ClusterValues::new(1e-13, 1_000_000, 8, b);
    for _ in 0..2 {
        m.add_cluster();
        cv.grow();
    }
    let mut last_v0 = f64::INFINITY;
    for n in 1..=50u32 {
        m.begin_episode(0);
        assert_eq!(m.step(-1.0, Next::Cluster(0)), None); // still in cluster 0
        assert_eq!(m.step(-1.0, Next::Cluster(1)), Some(0));
        cv.h_row_changed(0, &m);
        assert!(cv.solve());
        assert_eq!(m.step(-1.0, Next::Terminal), Some(1));
        cv.h_row_changed(1, &m);
        assert!(cv.solve());
        let root_n = f64::from(n).sqrt();
        let v1 = -1.0 + b / root_n;
        let v0 = -(1.0 + gamma) + 2.0 * b / root_n + gamma * gamma * v1;
        let v = cv.values();
        assert!((v[1] - v1).abs() < 1e-9, "n {n}: v₁ {} vs {v1}", v[1]);
        assert!((v[0] - v0).abs() < 1e-9, "n {n}: v₀ {} vs {v0}", v[0]);
        assert!(v[0] < last_v0, "n {n}: the bonus must decay with visits");
        last_v0 = v[0];
    }
    // without the bonus, the plain discounted cost
    let v0_plain = -(1.0 + gamma) - gamma * gamma;
    assert!(last_v0 > v0_plain && last_v0 - v0_plain < 3.0 * b / 50f64.sqrt());
}

/// A clone taken mid-run, with a factorisation in hand, goes on exactly as the
/// original does (it brings its own scratch memory for the solves).
#[test]
fn a_clone_taken_mid_run_goes_on_as_the_original() {
    for method in [ValueMethod::Hybrid, ValueMethod::Factored] {
        let p = OnlineEmParams {
            value_method: method,
            ..OnlineEmParams::default()
        };
        let env = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
        let mut agent = OnlineEmAgent::new(&p, env.bounds(), env.num_actions(), 5).unwrap();
        run_puddle(&mut agent, 0, 800, |_, _| {});
        let f = agent.learner().values().unwrap().stats().factorisations;
        assert!(f > 0, "{method:?}: no factorisation before the clone");
        let mut twin = agent.clone();
        let mut seen = Vec::new();
        run_puddle(&mut agent, 7, 1200, |_, a| {
            seen.push(a.learner().values().unwrap().values().to_vec())
        });
        run_puddle(&mut twin, 7, 1200, |t, a| {
            let v = a.learner().values().unwrap().values();
            assert_eq!(v, &seen[t][..], "{method:?} step {t} after the clone");
        });
        assert_eq!(seen.len(), 1200);
    }
}
