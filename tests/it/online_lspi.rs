//! Online LSPI: the fast (Woodbury) solve against a dense direct solve of the same
//! accumulated system, the system against an independent re-accumulation of the
//! recorded transitions (terminal φ' = 0, truncation bootstraps), and learning on
//! the chain's control task and on Mountain Car.

use emrl::agent::{Agent, LspiSolver, OnlineLspiAgent, OnlineLspiParams};
use emrl::env::boyan_chain::optimal_value;
use emrl::env::{
    BoyanChain, BoyanChainParams, Environment, MountainCar, MountainCarParams, PuddleWorld,
    PuddleWorldParams,
};
use emrl::features::{RbfGridParams, SparseVec};
use emrl::schedule::Geometric;
use faer::linalg::solvers::Solve;
use faer::Mat;

struct Record {
    s: Vec<f64>,
    a: usize,
    r: f64,
    s2: Vec<f64>,
    /// h(s') under θ before the step (what the agent must have used).
    h: usize,
    terminated: bool,
}

fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt();
    let den: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
    num / den.max(1e-300)
}

/// Runs `steps` steps, checking θ against a dense LU solve of (M, z) after every solve;
/// returns the records and the worst relative difference.
fn run_and_check(
    env: &mut dyn Environment,
    agent: &mut OnlineLspiAgent,
    steps: usize,
) -> (Vec<Record>, f64) {
    let mut records = Vec::new();
    let mut worst: f64 = 0.0;
    let mut seed = Some(11);
    let mut s = env.reset(seed.take());
    let mut a = agent.begin_episode(&s).unwrap();
    let mut solves = agent.solves();
    for _ in 0..steps {
        let out = env.step(a).unwrap();
        let h = agent.greedy_action(&out.observation);
        let next = agent
            .step(out.reward, &out.observation, out.terminated, out.truncated)
            .unwrap();
        records.push(Record {
            s: s.clone(),
            a,
            r: out.reward,
            s2: out.observation.clone(),
            h,
            terminated: out.terminated,
        });
        if agent.solves() != solves {
            solves = agent.solves();
            let m = agent.system_matrix().to_owned();
            let z = Mat::from_fn(m.nrows(), 1, |i, _| agent.rhs()[i]);
            let theta = m.partial_piv_lu().solve(&z);
            let d = rel_diff(agent.theta(), theta.col_as_slice(0));
            worst = worst.max(d);
        }
        match next {
            Some(a2) => {
                a = a2;
                s = out.observation;
            }
            None => {
                s = env.reset(None);
                a = agent.begin_episode(&s).unwrap();
            }
        }
    }
    (records, worst)
}

/// Re-accumulates M = δI + Σ φ (φ − γ φ')ᵀ and z = Σ φ r from the records with the dense map.
fn check_system(agent: &OnlineLspiAgent, records: &[Record], gamma: f64) {
    let g = agent.grid();
    let n = g.num_features();
    let mut m = vec![0.0; n * n];
    let mut z = vec![0.0; n];
    let (mut sp, mut sp2) = (SparseVec::default(), SparseVec::default());
    for rec in records {
        g.eval_sparse(&rec.s, rec.a, &mut sp);
        let mut phi2 = vec![0.0; n];
        if !rec.terminated {
            g.eval_sparse(&rec.s2, rec.h, &mut sp2);
            for (i, v) in sp2.iter() {
                phi2[i] = v;
            }
        }
        let mut phi = vec![0.0; n];
        for (i, v) in sp.iter() {
            phi[i] = v;
        }
        for i in 0..n {
            if phi[i] != 0.0 {
                for j in 0..n {
                    m[i * n + j] += phi[i] * (phi[j] - gamma * phi2[j]);
                }
                z[i] += phi[i] * rec.r;
            }
        }
    }
    let am = agent.system_matrix();
    let scale = m.iter().fold(0.0f64, |x, y| x.max(y.abs()));
    for i in 0..n {
        let want = m[i * n + i] + agent.ridge();
        assert!((am[(i, i)] - want).abs() <= 1e-12 * scale, "M[{i},{i}]");
        for j in 0..n {
            if i != j {
                assert!(
                    (am[(i, j)] - m[i * n + j]).abs() <= 1e-12 * scale,
                    "M[{i},{j}]"
                );
            }
        }
    }
    assert!(rel_diff(agent.rhs(), &z) < 1e-12);
}

/// Worst relative θ difference over the solves of 2000 Puddle World steps, and the
/// condition number of the final M (2-norm).
fn puddle_case(bias: bool, refresh_rank: usize, gamma: f64, tol: f64, seed: u64) -> (f64, f64) {
    let mut env = PuddleWorld::new(&PuddleWorldParams {
        time_limit: 60,
        ..Default::default()
    })
    .unwrap();
    let params = OnlineLspiParams {
        rbf: RbfGridParams {
            counts: Some(vec![6]),
            bias,
            ..Default::default()
        },
        gamma,
        refresh_rank,
        residual_tolerance: tol,
        epsilon: Geometric {
            initial: 1.0,
            decay: 0.999,
            min: 0.05,
        },
        ..Default::default()
    };
    let mut agent = OnlineLspiAgent::new(&params, env.bounds(), 4, seed).unwrap();
    let (records, worst) = run_and_check(&mut env, &mut agent, 2000);
    assert_eq!(agent.solves(), 200);
    assert!(records.iter().filter(|r| !r.terminated).count() > 1900);
    check_system(&agent, &records, gamma);
    let sv = agent.system_matrix().to_owned().singular_values().unwrap();
    let cond = sv[0] / sv[sv.len() - 1];
    eprintln!(
        "puddle world 6x6{} x4, refresh {refresh_rank}, gamma {gamma}, tol {tol:e}, seed {seed}: worst relative θ difference {worst:e}, cond(M) {cond:.1e}, fallbacks {}, refinements {}",
        if bias { "+bias" } else { "" },
        agent.diagnostics().ill_conditioned_solves,
        agent.refinements()
    );
    (worst, cond)
}

#[test]
fn theta_matches_a_dense_solve_puddle_world_with_truncations() {
    // Default residual tolerance (1e-10). With a bias and γ = 1, cond(M) reaches 1e8–1e9
    // during learning; a tolerance of 1e-9 then gives only ~1e-8–3e-8 agreement.
    let tol = OnlineLspiParams::default().residual_tolerance;
    for seed in [1, 2, 3] {
        for (bias, refresh_rank, gamma) in [(false, 30, 0.99), (false, 100, 1.0), (true, 100, 1.0)]
        {
            let (worst, _) = puddle_case(bias, refresh_rank, gamma, tol, seed);
            assert!(worst < 1e-8, "θ differs from the dense solve by {worst:e}");
        }
    }
}

#[test]
fn theta_matches_a_dense_solve_chain_with_terminals() {
    // A time limit of 8 on the 13-state chain gives both terminations and truncations.
    let mut env = BoyanChain::new(&BoyanChainParams {
        n: 13,
        time_limit: 8,
    })
    .unwrap();
    let centres = (1..=13).map(|s| s as f64).collect();
    let params = OnlineLspiParams {
        rbf: RbfGridParams {
            threshold: 0.0,
            ..RbfGridParams::explicit_1d(centres, 1.0)
        },
        refresh_rank: 20,
        epsilon: Geometric {
            initial: 1.0,
            decay: 0.999,
            min: 0.1,
        },
        ..Default::default()
    };
    let mut agent = OnlineLspiAgent::new(&params, env.bounds(), 2, 9).unwrap();
    let (records, worst) = run_and_check(&mut env, &mut agent, 1500);
    eprintln!("chain 13 x2: worst relative θ difference {worst:e}");
    assert!(worst < 1e-8, "θ differs from the dense solve by {worst:e}");
    assert!(records.iter().any(|r| r.terminated));
    assert!(records.iter().any(|r| !r.terminated && r.s2[0] > 0.0));
    check_system(&agent, &records, 0.99);
}

#[test]
fn woodbury_and_dense_solvers_agree() {
    // Same seed, same transitions: the two agents choose the same actions as long as
    // their θ agree, so their systems stay identical and their θ must match.
    let mut env = MountainCar::new(&MountainCarParams::default()).unwrap();
    let base = OnlineLspiParams {
        rbf: RbfGridParams::grid(5, 1.0),
        gamma: 1.0,
        ..Default::default()
    };
    let mut fast = OnlineLspiAgent::new(&base, env.bounds(), 3, 1).unwrap();
    let mut dense = OnlineLspiAgent::new(
        &OnlineLspiParams {
            solver: LspiSolver::Dense,
            ..base
        },
        env.bounds(),
        3,
        1,
    )
    .unwrap();
    let s = env.reset(Some(3));
    let mut a = fast.begin_episode(&s).unwrap();
    assert_eq!(dense.begin_episode(&s).unwrap(), a);
    let mut compared = 0;
    for _ in 0..1500 {
        let out = env.step(a).unwrap();
        let next = fast
            .step(out.reward, &out.observation, out.terminated, out.truncated)
            .unwrap();
        let next_dense = dense
            .step(out.reward, &out.observation, out.terminated, out.truncated)
            .unwrap();
        assert_eq!(next, next_dense, "the agents diverged");
        if fast.total_steps() % 10 == 0 {
            let d = rel_diff(fast.theta(), dense.theta());
            assert!(d < 1e-8, "{d:e}");
            compared += 1;
        }
        a = match next {
            Some(x) => x,
            None => {
                let s = env.reset(None);
                let x = fast.begin_episode(&s).unwrap();
                assert_eq!(dense.begin_episode(&s).unwrap(), x);
                x
            }
        };
    }
    assert_eq!(compared, 150);
}

/// Greedy return from the chain's start (`n`), at most `2n` steps.
fn greedy_chain_return(agent: &OnlineLspiAgent, n: usize) -> f64 {
    let mut env = BoyanChain::new(&BoyanChainParams {
        n,
        time_limit: 2 * n,
    })
    .unwrap();
    let mut s = env.reset(None);
    let mut ret = 0.0;
    loop {
        let out = env.step(agent.greedy_action(&s)).unwrap();
        ret += out.reward;
        if out.terminated || out.truncated {
            return ret;
        }
        s = out.observation;
    }
}

fn chain_control(
    n: usize,
    gamma: f64,
    episodes: usize,
    seed: u64,
    decay: f64,
) -> (OnlineLspiAgent, Vec<f64>) {
    let mut env = BoyanChain::new(&BoyanChainParams {
        n,
        time_limit: 1000,
    })
    .unwrap();
    let centres = (1..=n).map(|s| s as f64).collect();
    let params = OnlineLspiParams {
        rbf: RbfGridParams {
            threshold: 0.0,
            ..RbfGridParams::explicit_1d(centres, 1.0)
        },
        gamma,
        epsilon: Geometric {
            initial: 1.0,
            decay,
            min: 0.0,
        },
        ..Default::default()
    };
    let mut agent = OnlineLspiAgent::new(&params, env.bounds(), 2, seed).unwrap();
    let mut returns = Vec::new();
    for _ in 0..episodes {
        let mut s = env.reset(None);
        let mut a = agent.begin_episode(&s).unwrap();
        let mut ret = 0.0;
        loop {
            let out = env.step(a).unwrap();
            ret += out.reward;
            match agent
                .step(out.reward, &out.observation, out.terminated, out.truncated)
                .unwrap()
            {
                Some(x) => {
                    a = x;
                    s = out.observation;
                }
                None => break,
            }
        }
        let _ = s;
        returns.push(ret);
    }
    (agent, returns)
}

// The 98-state chain at full scale is the experiment `fig3-control-98` (online LSPI
// beside online-EM, 30 trials): `emrl reproduce fig3-control-98`.

#[test]
fn chain_control_finds_the_optimal_policy() {
    for (n, episodes) in [(13, 300)] {
        for gamma in [0.99, 1.0] {
            let mut optimal_trials = 0;
            for seed in 0..5 {
                let (agent, _) = chain_control(n, gamma, episodes, seed, 0.9962);
                let ret = greedy_chain_return(&agent, n);
                let best = optimal_value(n)[n];
                // The optimal policy moves two states wherever it can (action 1 for s ≥ 3).
                let all_jump = (3..=n).all(|s| agent.greedy_action(&[s as f64]) == 1);
                if (ret - best).abs() < 1e-9 {
                    optimal_trials += 1;
                }
                eprintln!("chain {n}, gamma {gamma}, seed {seed}: greedy return {ret} (optimal {best}), jumps everywhere: {all_jump}");
            }
            assert_eq!(optimal_trials, 5, "chain {n}, gamma {gamma}");
        }
    }
}

/// Mean return of the greedy policy (or of the uniformly random one) from fixed starts.
fn mountain_car_eval(agent: Option<&OnlineLspiAgent>, starts: &[f64], seed: u64) -> f64 {
    use rand::Rng;
    let mut rng = emrl::seed::rng_from_seed(seed);
    let mut env = MountainCar::new(&MountainCarParams::default()).unwrap();
    let mut total = 0.0;
    for &x in starts {
        env.reset(Some(0));
        env.set_state(&[x, 0.0]).unwrap();
        let mut s = vec![x, 0.0];
        loop {
            let a = match agent {
                Some(ag) => ag.greedy_action(&s),
                None => rng.gen_range(0..3),
            };
            let out = env.step(a).unwrap();
            total += out.reward;
            if out.terminated || out.truncated {
                break;
            }
            s = out.observation;
        }
    }
    total / starts.len() as f64
}

fn mountain_car_train(
    count: usize,
    width: f64,
    episodes: usize,
    seed: u64,
) -> (OnlineLspiAgent, Vec<f64>) {
    let mut env = MountainCar::new(&MountainCarParams::default()).unwrap();
    let params = OnlineLspiParams {
        rbf: RbfGridParams::grid(count, width),
        ..Default::default()
    };
    let mut agent = OnlineLspiAgent::new(&params, env.bounds(), 3, seed).unwrap();
    let mut returns = Vec::with_capacity(episodes);
    let mut first = Some(seed);
    for _ in 0..episodes {
        let mut s = env.reset(first.take());
        let mut a = agent.begin_episode(&s).unwrap();
        let mut ret = 0.0;
        loop {
            let out = env.step(a).unwrap();
            ret += out.reward;
            match agent
                .step(out.reward, &out.observation, out.terminated, out.truncated)
                .unwrap()
            {
                Some(x) => {
                    a = x;
                    s = out.observation;
                }
                None => break,
            }
        }
        let _ = s;
        returns.push(ret);
    }
    (agent, returns)
}

const MC_STARTS: [f64; 8] = [-1.1, -0.9, -0.7, -0.5, -0.4, -0.3, -0.1, 0.1];

#[test]
fn mountain_car_learns_far_beyond_random() {
    let (agent, returns) = mountain_car_train(10, 1.0, 60, 4);
    let learned = mountain_car_eval(Some(&agent), &MC_STARTS, 0);
    let random = mountain_car_eval(None, &MC_STARTS, 0);
    let last: f64 = returns[50..].iter().sum::<f64>() / 10.0;
    eprintln!("mountain car 10x10x3, 60 episodes: greedy mean return {learned} from 8 starts, random {random}; last-10 training mean {last}; {} fallbacks", agent.diagnostics().ill_conditioned_solves);
    assert!(learned > -300.0, "greedy {learned}");
    assert!(
        learned > random + 300.0,
        "greedy {learned} vs random {random}"
    );
}

// Online LSPI on Mountain Car at full scale, across RBF widths, is the experiment
// `sweep-lspi-width-mountain-car` (30 trials per width): `emrl reproduce sweep-lspi-width-mountain-car`.
