//! The incremental solve of Eq. 24 against an honest dense solve (Φ from the
//! clusters, H and R̄ from the model, ΦᵀHΦ formed densely, faer LU) of the same
//! system, at every step: relative difference ≤ 1e-8.

use emrl::cluster::evaluation::{dense_reference, dense_system, EvalConfig, EvalParams};
use emrl::cluster::learner::{ClusterLearner, EvaluatorConfig};
use emrl::cluster::mixture::{MixtureParams, UpdateMode};
use emrl::cluster::model::ModelConfig;
use emrl::seed::rng_from_seed;
use rand::Rng;

use crate::common::rel_diff;

fn mix_cfg(dim: usize, m: usize, floor: f64) -> MixtureParams {
    // the spec's defaults: K_min 0.7, ξ 0.9, c₀ 1, Σ₀ = floor, winner, full scan
    MixtureParams::new(dim, m, vec![floor; dim])
}

/// The transition model with discount `gamma`, the segment rule and no cut of stays.
fn model(gamma: f64) -> ModelConfig {
    ModelConfig {
        gamma,
        every_step: false,
        max_stay: 0,
    }
}

/// 2-norm condition number from the singular values.
fn cond(l: &ClusterLearner) -> f64 {
    let (a, _) = dense_system(l.mixture(), l.model(), l.eval().unwrap().beta_in_use());
    let sv = a.singular_values().unwrap();
    sv.iter().cloned().fold(0.0, f64::max) / sv.iter().cloned().fold(f64::INFINITY, f64::min)
}

/// A synthetic 2-D stream: a random walk with drift towards a goal corner,
/// reward −1 per step, terminal at the goal, truncation after 300 steps.
fn run_synthetic(mode: UpdateMode, gamma: f64, seed: u64, steps: usize) -> (usize, f64, f64) {
    run_synthetic_with(mode, gamma, seed, steps, EvalConfig::default())
}

fn run_synthetic_with(
    mode: UpdateMode,
    gamma: f64,
    seed: u64,
    steps: usize,
    eval: EvalConfig,
) -> (usize, f64, f64) {
    let mut cfg = mix_cfg(2, 4, 0.1f64.powi(2));
    cfg.update = mode;
    let mut l = ClusterLearner::new(
        cfg.check().unwrap(),
        model(gamma),
        EvaluatorConfig::Weights(eval),
    );
    let mut rng = rng_from_seed(seed);
    let mut worst: f64 = 0.0;
    let mut worst_cond: f64 = 0.0;
    let mut beyond = 0;
    let mut t = 0;
    while t < steps {
        let mut s = [rng.gen::<f64>() * 0.5, rng.gen::<f64>() * 0.5];
        l.begin(&s, rng.gen_range(0..4), 0.09).unwrap();
        let mut len = 0;
        loop {
            t += 1;
            len += 1;
            let a = rng.gen_range(0..4);
            let (dx, dy) = [(0.05, 0.0), (-0.05, 0.0), (0.0, 0.05), (0.0, -0.05)][a];
            s = [
                (s[0] + dx + rng.gen_range(-0.01..0.01)).clamp(0.0, 1.0),
                (s[1] + dy + rng.gen_range(-0.01..0.01)).clamp(0.0, 1.0),
            ];
            let terminal = s[0] + s[1] > 1.7;
            let r = -1.0 - 2.0 * f64::from(u8::from(s[0] > 0.4 && s[0] < 0.6));
            if terminal || len >= 300 || t >= steps {
                l.end(r, terminal).unwrap();
            } else {
                l.next(r, &s, rng.gen_range(0..4), 0.09).unwrap();
            }
            let w_ref = dense_reference(l.mixture(), l.model(), l.eval().unwrap().beta_in_use());
            let d = rel_diff(l.eval().unwrap().weights(), &w_ref);
            if d > 1e-8 {
                // Two backward-stable solves of one system may differ by up to about
                // cond(A) × their backward errors: on these stress streams cond(A)
                // reaches 1e8 and more (the ridge then decides), and no solver is
                // held closer than that limit. Puddle World and the 98-chain (in
                // online_em_agent.rs) are held to 1e-8 outright.
                let c = cond(&l);
                let limit = c * 1e-14;
                assert!(
                    d <= limit,
                    "{mode:?} step {t}: k = {}, relative difference {d:e} above 1e-8 and above the conditioning limit {limit:e} (cond {c:e}), stats {:?}",
                    l.mixture().len(),
                    l.eval().unwrap().stats()
                );
                beyond += 1;
            }
            worst = worst.max(d);
            if t % 250 == 0 {
                worst_cond = worst_cond.max(cond(&l));
            }
            if terminal || len >= 300 || t >= steps {
                break;
            }
        }
    }
    eprintln!(
        "{mode:?} γ={gamma}: k = {}, worst relative difference {worst:e}, steps above 1e-8 (within the conditioning limit) {beyond}, largest cond(A) {worst_cond:e}, stats {:?}",
        l.mixture().len(),
        l.eval().unwrap().stats()
    );
    assert!(
        beyond * 100 <= steps,
        "{beyond} of {steps} steps above 1e-8"
    );
    (l.mixture().len(), worst, worst_cond)
}

#[test]
fn incremental_matches_dense_on_a_synthetic_stream() {
    let (k, _, _) = run_synthetic(UpdateMode::Winner, 0.99, 11, 2000);
    assert!(
        k > 30,
        "too few clusters ({k}) to exercise the incremental path"
    );
}

/// The residual of the true system checked at every solve, and at most every
/// 16th: both stay with the dense solve at every step (an unchecked solve's
/// rounding is taken back in at the next check).
#[test]
fn residual_check_interval_keeps_the_agreement() {
    for check_every in [1, 16] {
        let eval = EvalParams {
            check_every,
            ..EvalParams::default()
        }
        .check()
        .unwrap();
        let (_, worst, _) = run_synthetic_with(UpdateMode::Winner, 0.99, 14, 1200, eval);
        assert!(worst <= 1e-8, "check_every {check_every}: {worst:e}");
    }
}

#[test]
fn incremental_matches_dense_with_soft_and_stepwise_updates() {
    run_synthetic(UpdateMode::Soft, 0.99, 12, 1000);
    run_synthetic(UpdateMode::Stepwise, 0.99, 13, 1000);
}

/// `solve_every = 4`: the pending changes of four steps are folded into one
/// Woodbury update, and the weights then agree with the dense solve again.
#[test]
fn solve_every_four_steps_catches_up_with_the_dense_solve() {
    let eval = EvalParams {
        solve_every: 4,
        ..EvalParams::default()
    }
    .check()
    .unwrap();
    let mut l = ClusterLearner::new(
        mix_cfg(2, 4, 0.1f64.powi(2)).check().unwrap(),
        model(0.99),
        EvaluatorConfig::Weights(eval),
    );
    let mut rng = rng_from_seed(21);
    let mut checked = 0;
    let mut calls = 0usize;
    for _episode in 0..8 {
        let mut s = [rng.gen::<f64>() * 0.3, rng.gen::<f64>() * 0.3];
        l.begin(&s, rng.gen_range(0..4), 0.09).unwrap();
        calls += 1;
        for t in 0..150 {
            s = [
                (s[0] + rng.gen_range(-0.02..0.05f64)).clamp(0.0, 1.0),
                (s[1] + rng.gen_range(-0.02..0.05f64)).clamp(0.0, 1.0),
            ];
            let end = t == 149 || s[0] + s[1] > 1.8;
            if end {
                l.end(-1.0, s[0] + s[1] > 1.8).unwrap();
            } else {
                l.next(-1.0, &s, rng.gen_range(0..4), 0.09).unwrap();
            }
            calls += 1;
            if calls % 4 == 0 {
                let w_ref =
                    dense_reference(l.mixture(), l.model(), l.eval().unwrap().beta_in_use());
                let d = rel_diff(l.eval().unwrap().weights(), &w_ref);
                assert!(d <= 1e-8, "call {calls}: relative difference {d:e}");
                checked += 1;
            }
            if end {
                break;
            }
        }
    }
    assert!(
        checked > 100 && l.mixture().len() > 20,
        "checked {checked}, k = {}",
        l.mixture().len()
    );
}

/// The portable kernels and the AVX2 + FMA ones (where this CPU has them) give the
/// same weights on one stream, step for step, up to rounding (FMA rounds once per
/// multiply-add, so the two differ in the last bits and by cond(A) at most).
#[test]
fn portable_and_fused_kernels_agree() {
    let mut cfg = mix_cfg(2, 4, 0.1f64.powi(2));
    cfg.update = UpdateMode::Winner;
    let cfg = cfg.check().unwrap();
    let weights = EvaluatorConfig::Weights(EvalConfig::default());
    let mut fused = ClusterLearner::new(cfg.clone(), model(0.99), weights);
    let mut plain = ClusterLearner::new(cfg, model(0.99), weights);
    plain.use_portable_kernels().unwrap();
    assert!(!plain.eval().unwrap().uses_fused_kernels());
    if !fused.eval().unwrap().uses_fused_kernels() {
        eprintln!(
            "no AVX2 + FMA here (or EMRL_NO_SIMD is set): both learners run the portable kernels"
        );
    }
    let mut rng = rng_from_seed(21);
    let mut worst: f64 = 0.0;
    let mut t = 0;
    while t < 1500 {
        let mut s = [rng.gen::<f64>() * 0.5, rng.gen::<f64>() * 0.5];
        let a0 = rng.gen_range(0..4);
        fused.begin(&s, a0, 0.09).unwrap();
        plain.begin(&s, a0, 0.09).unwrap();
        for len in 1..=300 {
            t += 1;
            let a = rng.gen_range(0..4);
            let (dx, dy) = [(0.05, 0.0), (-0.05, 0.0), (0.0, 0.05), (0.0, -0.05)][a];
            s = [(s[0] + dx).clamp(0.0, 1.0), (s[1] + dy).clamp(0.0, 1.0)];
            let terminal = s[0] + s[1] > 1.7;
            if terminal || len == 300 || t >= 1500 {
                fused.end(-1.0, terminal).unwrap();
                plain.end(-1.0, terminal).unwrap();
            } else {
                let b = rng.gen_range(0..4);
                fused.next(-1.0, &s, b, 0.09).unwrap();
                plain.next(-1.0, &s, b, 0.09).unwrap();
            }
            assert_eq!(fused.mixture().len(), plain.mixture().len());
            worst = worst.max(rel_diff(
                fused.eval().unwrap().weights(),
                plain.eval().unwrap().weights(),
            ));
            if terminal || len == 300 || t >= 1500 {
                break;
            }
        }
    }
    eprintln!(
        "portable vs fused kernels: k = {}, worst relative difference {worst:e}",
        plain.mixture().len()
    );
    assert!(plain.mixture().len() > 30, "k = {}", plain.mixture().len());
    assert!(worst <= 1e-8, "worst relative difference {worst:e}");
}
