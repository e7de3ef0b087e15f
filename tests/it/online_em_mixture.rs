//! The on-line mixture (`docs/method.md` §1–2): invariants after thousands of random
//! samples, the creation rule at the K_min boundary, the new cluster's Σ and ρ,
//! M = 1, and kernels / Φ entries against hand-computed values.

use emrl::cluster::mixture::{Mixture, MixtureParams, UpdateMode};
use emrl::seed::rng_from_seed;
use rand::Rng;

fn cfg(dim: usize, m: usize, floor: f64) -> MixtureParams {
    // the spec's defaults: K_min 0.7, ξ 0.9, c₀ 1, Σ₀ = floor, winner, full scan
    MixtureParams::new(dim, m, vec![floor; dim])
}

/// Σ − F is positive semi-definite (2×2), Σ symmetric positive definite.
fn check_cluster_2d(mix: &Mixture, j: usize, floor: f64) {
    let s = mix.sigma(j);
    assert!(
        s.iter().all(|x| x.is_finite()),
        "cluster {j}: Σ not finite {s:?}"
    );
    assert_eq!(s[1], s[2], "cluster {j}: Σ not symmetric");
    let (a, b, c) = (s[0] - floor, s[1], s[3] - floor);
    let tol = 1e-12 * floor;
    assert!(
        a >= -tol && c >= -tol && a * c - b * b >= -tol * floor,
        "cluster {j}: Σ below the floor: {s:?}"
    );
    assert!(
        s[0] > 0.0 && s[0] * s[3] - s[1] * s[1] > 0.0,
        "cluster {j}: Σ not positive definite"
    );
    let rho = mix.rho(j);
    assert!(rho.iter().all(|r| *r >= 0.0 && r.is_finite()));
    assert!(
        (rho.iter().sum::<f64>() - 1.0).abs() < 1e-12,
        "cluster {j}: ρ does not sum to 1"
    );
}

#[test]
fn invariants_hold_after_thousands_of_random_samples() {
    for (mode, seed) in [
        (UpdateMode::Winner, 1u64),
        (UpdateMode::Soft, 2),
        (UpdateMode::Stepwise, 3),
    ] {
        let floor = 0.05f64.powi(2);
        let mut c = cfg(2, 4, floor);
        c.update = mode;
        let mut mix = Mixture::new(c.check().unwrap());
        let mut rng = rng_from_seed(seed);
        // a random walk with jumps, so that both creation and updates happen
        let mut s = [0.5, 0.5];
        for t in 0..5000 {
            if t % 97 == 0 {
                s = [rng.gen::<f64>(), rng.gen::<f64>()];
            }
            s[0] = (s[0] + rng.gen_range(-0.02..0.02f64)).clamp(0.0, 1.0);
            s[1] = (s[1] + rng.gen_range(-0.02..0.02f64)).clamp(0.0, 1.0);
            let a = rng.gen_range(0..4);
            let step = mix.observe(&s, a, 0.09);
            assert!(step.winner < mix.len());
            if t % 500 == 499 {
                let total: f64 = mix.pi().iter().sum();
                assert!((total - 1.0).abs() < 1e-9, "{mode:?}: Σπ = {total}");
                assert!(mix.pi().iter().all(|p| *p > 0.0 && p.is_finite()));
                for j in 0..mix.len() {
                    check_cluster_2d(&mix, j, floor);
                }
            }
        }
        assert!(mix.len() > 10, "{mode:?}: only {} clusters", mix.len());
        // a sample far from every cluster: no NaN, it creates a cluster
        let k = mix.len();
        let step = mix.observe(&[1e6, -1e6], 2, 0.09);
        assert!(step.created && mix.len() == k + 1);
        assert!(mix.posteriors().iter().all(|z| z.is_finite()));
        assert!((mix.posteriors().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        check_cluster_2d(&mix, k, floor);
        assert!(mix.pi().iter().all(|p| p.is_finite()));
    }
}

#[test]
fn creation_rule_at_the_k_min_boundary() {
    // d = 1, Σ₀ = floor = σ² = 0.01, ρ_a = ξ = 0.9 for the first action.
    // K = exp(−δ²/(2σ²)) · 0.9; K = K_min at δ* = σ sqrt(−2 ln(0.7/0.9)).
    let sigma2 = 0.01f64;
    let delta_star = (sigma2 * -2.0 * (0.7f64 / 0.9).ln()).sqrt();
    for (offset, expect_create) in [(-1e-9, false), (1e-9, true)] {
        let mut mix = Mixture::new(cfg(1, 3, sigma2).check().unwrap());
        let first = mix.observe(&[0.0], 1, 0.09);
        assert!(first.created);
        assert_eq!(mix.sigma(0), &[sigma2]);
        let s = delta_star + offset;
        let k = mix.kernel(&[s], 1, 0);
        assert_eq!(k < 0.7, expect_create, "K = {k}");
        let step = mix.observe(&[s], 1, 0.09);
        assert_eq!(step.created, expect_create);
        assert_eq!(mix.len(), if expect_create { 2 } else { 1 });
        let total: f64 = mix.pi().iter().sum();
        assert!((total - 1.0).abs() < 1e-15);
    }
}

#[test]
fn new_cluster_gets_half_the_winner_sigma_floored_and_xi_rho() {
    // Σ₀ = 0.04 above a floor 0.01: the new cluster gets ½ Σ_{j*} = 0.02 (above the floor).
    let mut c = cfg(1, 4, 0.01);
    c.sigma0 = vec![0.04];
    let mut mix = Mixture::new(c.check().unwrap());
    mix.observe(&[0.0], 0, 0.09);
    let step = mix.observe(&[1.0], 2, 0.09);
    assert!(step.created && step.winner == 1);
    assert_eq!(mix.mu(1), &[1.0]);
    assert!((mix.sigma(1)[0] - 0.02).abs() < 1e-15);
    let x = 0.1 / 3.0;
    for (i, r) in mix.rho(1).iter().enumerate() {
        let want = if i == 2 { 0.9 } else { x };
        assert!((r - want).abs() < 1e-15, "ρ = {:?}", mix.rho(1));
    }
    // pseudo-counts c₀ ρ, weights: λ for the new one, renormalised
    assert!((mix.counts(1).iter().sum::<f64>() - 1.0).abs() < 1e-15);
    assert!((mix.pi()[1] - 0.09 / 1.09).abs() < 1e-15 && (mix.pi()[0] - 1.0 / 1.09).abs() < 1e-15);
    // a third, created from cluster 1: ½·0.02 = 0.01 = floor; from it, ½·0.01 is clipped to 0.01
    mix.observe(&[2.0], 2, 0.09);
    assert!((mix.sigma(2)[0] - 0.01).abs() < 1e-15);
    mix.observe(&[3.0], 2, 0.09);
    assert!((mix.sigma(3)[0] - 0.01).abs() < 1e-15);
}

#[test]
fn one_action_gives_rho_one_and_state_only_clusters() {
    let mut mix = Mixture::new(cfg(1, 1, 0.25).check().unwrap());
    mix.observe(&[3.0], 0, 0.09);
    mix.observe(&[9.0], 0, 0.09);
    assert_eq!(mix.rho(0), &[1.0]);
    assert_eq!(mix.rho(1), &[1.0]);
    // K = exp(−½ δ²/σ²) · 1
    let k = mix.kernel(&[3.5], 0, 0);
    assert!((k - (-0.5f64 * 0.25 / 0.25).exp()).abs() < 1e-15);
}

#[test]
fn kernel_and_phi_match_hand_computed_values() {
    // Two clusters in 2-D with known μ, Σ, ρ (created from Σ₀ = diag(0.04, 0.09), no updates).
    let mut c = cfg(2, 2, 0.01);
    c.sigma0 = vec![0.04, 0.09];
    let mut mix = Mixture::new(c.check().unwrap());
    mix.observe(&[0.0, 0.0], 0, 0.09);
    mix.observe(&[1.0, 1.0], 1, 0.09); // far away: created, Σ = ½ Σ₀ = diag(0.02, 0.045)
    assert_eq!(mix.len(), 2);
    // K((s,a), 0) at s = (0.1, −0.2), a = 0: exp(−½(0.01/0.04 + 0.04/0.09)) · 0.9
    let want = (-0.5f64 * (0.01 / 0.04 + 0.04 / 0.09)).exp() * 0.9;
    assert!((mix.kernel(&[0.1, -0.2], 0, 0) - want).abs() < 1e-15);
    assert!((mix.kernel(&[0.1, -0.2], 1, 0) - want / 0.9 * 0.1).abs() < 1e-15);
    // Φ_{01} = exp(−½ (μ0−μ1)ᵀ Σ1⁻¹ (μ0−μ1)) ρ0ᵀρ1 with Σ1 = diag(0.02, 0.045)
    let rho_dot = 0.9 * 0.1 + 0.1 * 0.9;
    let want01 = (-0.5f64 * (1.0 / 0.02 + 1.0 / 0.045)).exp() * rho_dot;
    let want10 = (-0.5f64 * (1.0 / 0.04 + 1.0 / 0.09)).exp() * rho_dot;
    assert!((mix.phi_entry(0, 1) - want01).abs() <= 1e-15 * want01.max(1e-300) + 1e-300);
    assert!(((mix.phi_entry(1, 0) - want10) / want10).abs() < 1e-13);
    assert!((mix.phi_entry(0, 0) - (0.81 + 0.01)).abs() < 1e-15);
    // correlated Σ: Mahalanobis distance by hand
    let mut c = cfg(2, 1, 0.001);
    c.sigma0 = vec![0.04, 0.04];
    let mut mix = Mixture::new(c.check().unwrap());
    mix.observe(&[0.0, 0.0], 0, 0.5);
    // accept a sample along (1,1): Σ ← (1−η)(Σ + η δδᵀ), η = λ z = 0.5
    let s = [0.05, 0.05];
    let step = mix.observe(&s, 0, 0.5);
    assert!(!step.created);
    let eta = 0.5;
    let mu = [eta * 0.05, eta * 0.05];
    assert!((mix.mu(0)[0] - mu[0]).abs() < 1e-15);
    let sig = [
        (1.0 - eta) * (0.04 + eta * 0.0025),
        (1.0 - eta) * eta * 0.0025,
    ];
    assert!((mix.sigma(0)[0] - sig[0]).abs() < 1e-15 && (mix.sigma(0)[1] - sig[1]).abs() < 1e-15);
    let x = [0.2 - mu[0], -0.1 - mu[1]];
    let det = sig[0] * sig[0] - sig[1] * sig[1];
    let maha = (sig[0] * x[0] * x[0] - 2.0 * sig[1] * x[0] * x[1] + sig[0] * x[1] * x[1]) / det;
    assert!((mix.mahalanobis(&[0.2, -0.1], 0) - maha).abs() < 1e-12 * maha);
}

#[test]
fn cap_stops_creation_and_updates_the_winner() {
    let mut c = cfg(1, 1, 0.01);
    c.max_clusters = Some(2);
    let mut mix = Mixture::new(c.check().unwrap());
    mix.observe(&[0.0], 0, 0.09);
    mix.observe(&[5.0], 0, 0.09);
    let step = mix.observe(&[10.0], 0, 0.09);
    assert!(!step.created && mix.len() == 2 && step.winner == 1);
    assert!(mix.mu(1)[0] > 5.0);
}

/// The distances a readout prepares for the E-step of the same state
/// (`Mixture::prepare_query`) change nothing: the readouts (Eq. 25, normalised,
/// optimistic), the posteriors and the clusters are bit for bit those of a mixture
/// that never prepared one, in every update mode and with 1–5 and 9 actions (the
/// specialised and the general sums). A query prepared for one state is not
/// used for another, nor after the clusters moved.
#[test]
fn prepared_query_distances_change_nothing() {
    use emrl::cluster::readout::{cluster_q, cluster_q_normalised, cluster_q_optimistic};
    for (mode, m, seed) in [
        (UpdateMode::Winner, 4, 11u64),
        (UpdateMode::Soft, 3, 12),
        (UpdateMode::Stepwise, 2, 13),
        (UpdateMode::Winner, 1, 14),
        (UpdateMode::Winner, 5, 15),
        (UpdateMode::Winner, 9, 16),
    ] {
        let mut c = cfg(2, m, 0.05f64.powi(2));
        c.update = mode;
        let mut plain = Mixture::new(c.check().unwrap());
        let mut prepared = plain.clone();
        let mut rng = rng_from_seed(seed);
        let mut s = [0.5, 0.5];
        let v: Vec<f64> = (0..2000).map(|j| -((j % 17) as f64)).collect();
        let (mut qa, mut qb) = (vec![0.0; m], vec![0.0; m]);
        let (mut wa, mut wb) = (vec![0.0; m], vec![0.0; m]);
        for t in 0..1500 {
            if t % 97 == 0 {
                s = [rng.gen::<f64>(), rng.gen::<f64>()];
            }
            s[0] = (s[0] + rng.gen_range(-0.02..0.02f64)).clamp(0.0, 1.0);
            s[1] = (s[1] + rng.gen_range(-0.02..0.02f64)).clamp(0.0, 1.0);
            let a = rng.gen_range(0..m);
            if t % 5 == 0 {
                // prepared for another state: must not be used for s
                prepared.prepare_query(&[s[1], s[0]]);
            } else {
                prepared.prepare_query(&s);
            }
            assert_eq!(
                prepared.cached_distances(&s).is_some(),
                t % 5 != 0 && !plain.is_empty()
            );
            let k = plain.len();
            cluster_q(&plain, &v[..k], m, &s, &mut qa);
            cluster_q(&prepared, &v[..k], m, &s, &mut qb);
            assert_eq!(qa, qb, "Eq. 25, step {t}");
            cluster_q_normalised(&plain, &v[..k], m, &s, &mut qa);
            cluster_q_normalised(&prepared, &v[..k], m, &s, &mut qb);
            assert_eq!(qa, qb, "normalised, step {t}");
            cluster_q_optimistic(&plain, &v[..k], m, 5.0, 0.0, &s, &mut qa, Some(&mut wa));
            cluster_q_optimistic(&prepared, &v[..k], m, 5.0, 0.0, &s, &mut qb, Some(&mut wb));
            assert_eq!((&qa, &wa), (&qb, &wb), "optimistic, step {t}");
            let (x, y) = (plain.observe(&s, a, 0.09), prepared.observe(&s, a, 0.09));
            assert_eq!((x.winner, x.created), (y.winner, y.created), "step {t}");
            assert_eq!(plain.posteriors(), prepared.posteriors(), "step {t}");
            // the clusters moved: the prepared distances are gone
            assert!(prepared.cached_distances(&s).is_none());
        }
        for j in 0..plain.len() {
            assert_eq!(plain.cluster(j), prepared.cluster(j), "cluster {j}");
        }
    }
}
