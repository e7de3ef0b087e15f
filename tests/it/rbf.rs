//! RBF grids: kernel values, the sparse map against the dense one, the per-action blocks.

use emrl::env::Bounds;
use emrl::features::{RbfGrid, RbfGridParams, SparseVec};
use rand::Rng;

fn dense(g: &RbfGrid, s: &[f64], a: usize) -> Vec<f64> {
    let mut out = vec![0.0; g.num_features()];
    g.eval_dense(s, a, &mut out);
    out
}

#[test]
fn kernel_values_follow_the_gaussian_formula() {
    // 3 × 4 grid on [0, 2] × [−1, 2]: spacings 1 and 1; width 0.5 → σ = (0.5, 0.5).
    let b = Bounds::new(vec![0.0, -1.0], vec![2.0, 2.0]);
    let p = RbfGridParams {
        counts: Some(vec![3, 4]),
        width: 0.5,
        threshold: 0.0,
        ..Default::default()
    };
    let g = RbfGrid::new(&p, &b, 1).unwrap();
    assert_eq!(g.sigma(), &[0.5, 0.5]);
    let s = [0.3, 0.9];
    let phi = dense(&g, &s, 0);
    for i in 0..3 {
        for j in 0..4 {
            let (cx, cy) = (i as f64, -1.0 + j as f64);
            let want = (-0.5 * (((s[0] - cx) / 0.5).powi(2) + ((s[1] - cy) / 0.5).powi(2))).exp();
            assert!((phi[i * 4 + j] - want).abs() < 1e-15, "kernel ({i},{j})");
        }
    }
    // At a centre the kernel is exactly 1.
    assert_eq!(dense(&g, &[1.0, 0.0], 0)[4 + 1], 1.0);
}

#[test]
fn chain_rbfs_are_one_per_state_with_width_one() {
    let n = 13;
    let b = Bounds::new(vec![0.0], vec![n as f64]);
    let p = RbfGridParams {
        threshold: 0.0,
        ..RbfGridParams::explicit_1d((1..=n).map(|s| s as f64).collect(), 1.0)
    };
    let g = RbfGrid::new(&p, &b, 2).unwrap();
    assert_eq!((g.num_kernels(), g.num_features()), (13, 26));
    assert_eq!(g.sigma(), &[1.0]);
    for s in 0..=n {
        let phi = dense(&g, &[s as f64], 1);
        for c in 1..=n {
            let want = (-((s as f64 - c as f64).powi(2)) / 2.0).exp();
            assert_eq!(phi[13 + c - 1], want, "state {s}, centre {c}");
            assert_eq!(phi[c - 1], 0.0);
        }
    }
}

#[test]
fn sparse_map_keeps_exactly_the_kernels_above_the_threshold() {
    let mut rng = emrl::seed::rng_from_seed(3);
    let b = Bounds::new(vec![-1.2, -0.07], vec![0.6, 0.07]);
    for (width, threshold, bias) in [
        (1.0, 1e-4, false),
        (0.5, 1e-6, true),
        (2.0, 1e-2, false),
        (1.3, 0.0, true),
    ] {
        let p = RbfGridParams {
            counts: Some(vec![20, 15]),
            width,
            threshold,
            bias,
            centres: None,
        };
        let g = RbfGrid::new(&p, &b, 3).unwrap();
        let mut sp = SparseVec::default();
        for _ in 0..300 {
            // Include states a little outside the bounds.
            let s = [rng.gen_range(-1.4..0.8), rng.gen_range(-0.09..0.09)];
            let a = rng.gen_range(0..3);
            let d = dense(&g, &s, a);
            g.eval_sparse(&s, a, &mut sp);
            assert!(sp.idx.windows(2).all(|w| w[0] < w[1]), "indices increase");
            let mut rebuilt = vec![0.0; d.len()];
            for (i, v) in sp.iter() {
                rebuilt[i] = v;
            }
            for i in 0..d.len() {
                if rebuilt[i] != 0.0 {
                    assert!(
                        (rebuilt[i] - d[i]).abs() <= 1e-15 * d[i].max(1.0),
                        "kept entry {i} differs"
                    );
                    assert!(d[i] >= threshold);
                } else {
                    assert!(
                        d[i] < threshold || (threshold == 0.0 && d[i] == 0.0),
                        "dropped entry {i} = {} ≥ {threshold}",
                        d[i]
                    );
                }
            }
        }
    }
}

#[test]
fn blocks_are_laid_out_per_action() {
    let b = Bounds::new(vec![0.0, 0.0], vec![1.0, 1.0]);
    let p = RbfGridParams {
        counts: Some(vec![4]),
        bias: true,
        width: 1.0,
        threshold: 0.0,
        centres: None,
    };
    let g = RbfGrid::new(&p, &b, 4).unwrap();
    assert_eq!(
        (g.num_kernels(), g.block_len(), g.num_features()),
        (16, 17, 68)
    );
    let s = [0.37, 0.81];
    let base = dense(&g, &s, 0);
    for a in 0..4 {
        let phi = dense(&g, &s, a);
        for (i, v) in phi.iter().enumerate() {
            if i / 17 == a {
                assert_eq!(*v, base[i % 17], "block {a} replicates block 0");
            } else {
                assert_eq!(*v, 0.0, "entry {i} outside block {a}");
            }
        }
        assert_eq!(phi[a * 17 + 16], 1.0, "bias ends the block");
    }
}

#[test]
fn default_threshold_keeps_a_local_window() {
    // 20 × 20 on the unit square, width 1 spacing: about π·4.29² ≈ 58 kernels inside.
    let g = RbfGrid::new(
        &RbfGridParams::grid(20, 1.0),
        &Bounds::new(vec![0.0, 0.0], vec![1.0, 1.0]),
        4,
    )
    .unwrap();
    let mut sp = SparseVec::default();
    g.eval_sparse(&[0.5, 0.5], 2, &mut sp);
    assert!((45..=70).contains(&sp.len()), "{} active kernels", sp.len());
    assert!(sp.idx.iter().all(|i| (800..1200).contains(i)));
}
