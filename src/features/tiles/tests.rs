//! Tests of the tile coding: the layout, the offsets, subsets and angles against
//! standalone codings, and the parameter errors.
use super::*;

fn mc() -> TileCoding {
    // The canonical Mountain Car coding: 8 tilings of 8 × 8 over x ∈ [−1.2, 0.5],
    // v ∈ [−0.07, 0.07], three actions.
    let p = TileCodingParams {
        low: Some(vec![-1.2, -0.07]),
        high: Some(vec![0.5, 0.07]),
        ..Default::default()
    };
    TileCoding::new(&p, &Bounds::new(vec![-1.2, -0.07], vec![0.6, 0.07]), 3).unwrap()
}

fn active(c: &TileCoding, s: &[f64], a: usize) -> Vec<usize> {
    let mut out = vec![0; c.tilings()];
    c.active(s, a, &mut out);
    out
}

#[test]
fn sizes_and_layout() {
    let c = mc();
    assert_eq!(c.sizes(), &[9, 9]);
    assert_eq!(c.tiling_len(), 81);
    assert_eq!(c.block_len(), 648);
    assert_eq!(c.num_features(), 1944);
    // The same state under the three actions: T distinct indices per action, one per
    // tiling in increasing order, the blocks disjoint and `block_len` apart.
    let s = [-0.5, 0.01];
    let a0 = active(&c, &s, 0);
    for a in 0..3 {
        let ia = active(&c, &s, a);
        for (t, (&i, &i0)) in ia.iter().zip(&a0).enumerate() {
            assert_eq!(i, i0 + a * 648);
            let (act, tiling, coords) = c.decode(i);
            assert_eq!((act, tiling), (a, t));
            assert_eq!(i, a * 648 + t * 81 + coords[0] * 9 + coords[1]);
        }
    }
    // One tile per state of the chain: T = 1, n + 1 tiles over [−0.5, n + 0.5].
    let chain = TileCoding::new(
        &TileCodingParams {
            tilings: 1,
            tiles: vec![14],
            low: Some(vec![-0.5]),
            high: Some(vec![13.5]),
            ..Default::default()
        },
        &Bounds::new(vec![0.0], vec![13.0]),
        2,
    )
    .unwrap();
    assert_eq!(chain.num_features(), 28);
    for s in 0..=13 {
        assert_eq!(active(&chain, &[s as f64], 0), vec![s]);
        assert_eq!(active(&chain, &[s as f64], 1), vec![14 + s]);
    }
}

#[test]
fn active_tiles_of_known_points() {
    let c = mc();
    // The lower corner: q = (0, 0); tiling t has k = (t, 3t mod 8), so tile
    // (⌊t/8⌋, ⌊(3t mod 8)/8⌋) = (0, 0) in every tiling.
    let a = active(&c, &[-1.2, -0.07], 0);
    assert_eq!(a, (0..8).map(|t| t * 81).collect::<Vec<_>>());
    // Beyond the upper corner (clamped): q = (64, 64) → tile 8 = n in both dimensions
    // in every tiling.
    let a = active(&c, &[0.55, 0.08], 0);
    assert_eq!(a, (0..8).map(|t| t * 81 + 8 * 9 + 8).collect::<Vec<_>>());
    // A point in tile (3, 5) of tiling 0: x = low + (3.5 + 1/16) w_x, v = low + (5.5 +
    // 1/16) w_v. In units of 1/8 tile, q = (28, 44) (each in the middle of its eighth);
    // tiling t's tile is ⌊(q + k)/8⌋ per dimension.
    let wx = 1.7 / 8.0;
    let wv = 0.14 / 8.0;
    let s = [-1.2 + 3.5625 * wx, -0.07 + 5.5625 * wv];
    let got = active(&c, &s, 2);
    for t in 0..8 {
        let (kx, kv) = (t % 8, (3 * t) % 8);
        let (ix, iv) = ((28 + kx) / 8, (44 + kv) / 8);
        assert_eq!(got[t], 2 * 648 + t * 81 + ix * 9 + iv, "tiling {t}");
    }
    // Concretely: tiling 0 → (3, 5); tiling 4 (k = (4, 4)) → (4, 6); tiling 7 (k = (7, 5)) → (4, 6).
    assert_eq!(c.decode(got[0]).2, vec![3, 5]);
    assert_eq!(c.decode(got[4]).2, vec![4, 6]);
    assert_eq!(c.decode(got[7]).2, vec![4, 6]);
    // Outside the box: clamped to the edge tiles (the goal side x > 0.5).
    assert_eq!(
        active(&c, &[0.6, 0.0], 1),
        active(&c, &[0.5, 0.0], 1),
        "x beyond high shares the edge tiles"
    );
    assert_eq!(active(&c, &[-5.0, -1.0], 0), active(&c, &[-1.2, -0.07], 0));
}

#[test]
fn offsets_are_tiles3_asymmetric_and_move_the_boundaries() {
    let c = mc();
    for t in 0..8 {
        assert_eq!(c.offset(t, 0), (t % 8) as f64 / 8.0);
        assert_eq!(c.offset(t, 1), ((3 * t) % 8) as f64 / 8.0);
    }
    // Tiling t's boundaries in dimension d lie at low + (j − k_{t,d}/T) · w: just
    // below the boundary is tile j − 1, just above it tile j.
    let w = [1.7 / 8.0, 0.14 / 8.0];
    let mid = [-0.35, 0.0];
    for t in 0..8 {
        for d in 0..2 {
            let j = 4.0;
            let edge = c.low()[d] + (j - c.offset(t, d)) * w[d];
            for (eps, want) in [(-1e-9, 3), (1e-9, 4)] {
                let mut s = mid;
                s[d] = edge + eps * w[d];
                let (_, tiling, coords) = c.decode(active(&c, &s, 0)[t]);
                assert_eq!(tiling, t);
                assert_eq!(coords[d], want, "tiling {t}, dimension {d}, {eps:+}");
            }
        }
    }
    // The displacements of the 8 tilings are distinct in each dimension (T = 8 ≥ 4d).
    for d in 0..2 {
        let mut k: Vec<usize> = (0..8).map(|t| (c.offset(t, d) * 8.0) as usize).collect();
        k.sort_unstable();
        assert_eq!(k, (0..8).collect::<Vec<_>>());
    }
    // Two points a sixteenth of a tile apart in x share 7 of the 8 tiles or all 8.
    let (p, q) = ([-0.5, 0.0], [-0.5 + w[0] / 16.0, 0.0]);
    let (ap, aq) = (active(&c, &p, 0), active(&c, &q, 0));
    let shared = ap.iter().zip(&aq).filter(|(x, y)| x == y).count();
    assert!(shared >= 7, "{shared}");
}

#[test]
fn parameters_are_checked_and_named() {
    let b = Bounds::new(vec![0.0, 0.0], vec![1.0, 1.0]);
    let err = |p: TileCodingParams| TileCoding::new(&p, &b, 4).unwrap_err().field;
    let ok = TileCodingParams::default();
    assert!(TileCoding::new(&ok, &b, 4).is_ok());
    assert_eq!(
        err(TileCodingParams {
            tilings: 0,
            ..ok.clone()
        }),
        "tilings"
    );
    assert_eq!(
        err(TileCodingParams {
            tiles: vec![3, 3, 3],
            ..ok.clone()
        }),
        "tiles"
    );
    assert_eq!(
        err(TileCodingParams {
            tiles: vec![3, 0],
            ..ok.clone()
        }),
        "tiles[1]"
    );
    assert_eq!(
        err(TileCodingParams {
            low: Some(vec![0.0]),
            ..ok.clone()
        }),
        "low"
    );
    assert_eq!(
        err(TileCodingParams {
            high: Some(vec![1.0, f64::NAN]),
            ..ok.clone()
        }),
        "high"
    );
    assert_eq!(
        err(TileCodingParams {
            low: Some(vec![0.0, 2.0]),
            ..ok.clone()
        }),
        "high"
    );
    assert_eq!(
        err(TileCodingParams {
            tiles: vec![5000],
            ..ok.clone()
        }),
        "tiles"
    );
    assert_eq!(
        TileCoding::new(&ok, &b, 0).unwrap_err().field,
        "num_actions"
    );
    let p: TileCodingParams = toml::from_str("tiles = [10, 5]").unwrap();
    assert_eq!((p.tilings, p.tiles.clone()), (8, vec![10, 5]));
    assert!(toml::from_str::<TileCodingParams>("tilngs = 4").is_err());
}

/// Sutton's (1996) Acrobot coding: 6 intervals per variable, 12 tilings of all four,
/// 3 of each triple, 2 of each pair, 3 of each single variable (48 in all).
fn sutton_acrobot() -> TileCoding {
    let p: TileCodingParams = toml::from_str(
        "tilings = 12\ntiles = [6]\nangles = [[0, 1], [2, 3]]\ngroups = [\
         { subsets = 3, tilings = 3 }, { subsets = 2, tilings = 2 }, \
         { subsets = 1, tilings = 3 }]",
    )
    .unwrap();
    let pi = std::f64::consts::PI;
    let b = Bounds::new(
        vec![-1.0, -1.0, -1.0, -1.0, -4.0 * pi, -9.0 * pi],
        vec![1.0, 1.0, 1.0, 1.0, 4.0 * pi, 9.0 * pi],
    );
    TileCoding::new(&p, &b, 3).unwrap()
}

#[test]
fn subsets_are_lexicographic() {
    assert_eq!(
        combinations(4, 2),
        vec![
            vec![0, 1],
            vec![0, 2],
            vec![0, 3],
            vec![1, 2],
            vec![1, 3],
            vec![2, 3]
        ]
    );
    assert_eq!(combinations(3, 3), vec![vec![0, 1, 2]]);
    assert_eq!(combinations(3, 1), vec![vec![0], vec![1], vec![2]]);
}

#[test]
fn sutton_acrobot_coding_has_48_tilings_of_subsets() {
    let c = sutton_acrobot();
    assert_eq!((c.dim(), c.input_dim(), c.tilings()), (6, 4, 48));
    // 12·7⁴ + 4·3·7³ + 6·2·7² + 4·3·7 features per action.
    assert_eq!(c.block_len(), 28_812 + 4_116 + 588 + 84);
    assert_eq!(c.num_features(), 3 * 33_600);
    let pi = std::f64::consts::PI;
    assert_eq!(c.low(), &[-pi, -pi, -4.0 * pi, -9.0 * pi]);
    // One active feature per tiling, increasing, inside the action's block; decode
    // names the tiling and its group's coordinates.
    let (t1, t2) = (2.0f64, -0.7f64);
    let obs = [t1.cos(), t1.sin(), t2.cos(), t2.sin(), 1.0, -3.0];
    let a = active(&c, &obs, 1);
    assert_eq!(a.len(), 48);
    assert!(a.windows(2).all(|w| w[0] < w[1]));
    assert!(a.iter().all(|&i| (33_600..2 * 33_600).contains(&i)));
    let dims_of_tiling = |t: usize| c.decode(a[t]).2.len();
    assert_eq!(
        (0..48).map(|t| c.decode(a[t]).1).collect::<Vec<_>>(),
        (0..48).collect::<Vec<_>>()
    );
    assert_eq!(dims_of_tiling(11), 4);
    assert_eq!(dims_of_tiling(12), 3);
    assert_eq!(dims_of_tiling(24), 2);
    assert_eq!(dims_of_tiling(47), 1);
}

#[test]
fn an_angle_pair_is_tiled_as_its_angle() {
    // (cos θ, sin θ, v) with angles [[0, 1]] tiles exactly as (θ, v) over [−π, π].
    let pi = std::f64::consts::PI;
    let by_angle = TileCoding::new(
        &TileCodingParams {
            angles: vec![[0, 1]],
            tiles: vec![6, 5],
            ..Default::default()
        },
        &Bounds::new(vec![-1.0, -1.0, -2.0], vec![1.0, 1.0, 2.0]),
        2,
    )
    .unwrap();
    let plain = TileCoding::new(
        &TileCodingParams {
            tiles: vec![6, 5],
            ..Default::default()
        },
        &Bounds::new(vec![-pi, -2.0], vec![pi, 2.0]),
        2,
    )
    .unwrap();
    assert_eq!(by_angle.num_features(), plain.num_features());
    for k in 0..200 {
        let theta = -pi + 2.0 * pi * (k as f64 + 0.37) / 200.0;
        let v = -2.0 + 4.0 * ((k * 7) % 200) as f64 / 200.0;
        assert_eq!(
            active(&by_angle, &[theta.cos(), theta.sin(), v], 1),
            active(&plain, &[theta, v], 1),
            "θ = {theta}"
        );
    }
    // The sine may come first in the observation: the angle sits at the cosine's place.
    let swapped = TileCoding::new(
        &TileCodingParams {
            angles: vec![[2, 0]],
            tiles: vec![5, 6],
            ..Default::default()
        },
        &Bounds::new(vec![-1.0, -2.0, -1.0], vec![1.0, 2.0, 1.0]),
        1,
    )
    .unwrap();
    assert_eq!(swapped.low(), &[-2.0, -pi]);
}

#[test]
fn a_group_tiles_its_subset_as_a_coding_of_that_subset_alone() {
    let b = Bounds::new(vec![0.0, -1.0, 2.0], vec![1.0, 1.0, 5.0]);
    let c = TileCoding::new(
        &TileCodingParams {
            tilings: 4,
            tiles: vec![3, 4, 5],
            groups: vec![TilingGroupParams {
                dims: Some(vec![0, 2]),
                subsets: None,
                tilings: 2,
            }],
            ..Default::default()
        },
        &b,
        2,
    )
    .unwrap();
    let full = TileCoding::new(
        &TileCodingParams {
            tilings: 4,
            tiles: vec![3, 4, 5],
            ..Default::default()
        },
        &b,
        2,
    )
    .unwrap();
    let sub = TileCoding::new(
        &TileCodingParams {
            tilings: 2,
            tiles: vec![3, 5],
            ..Default::default()
        },
        &Bounds::new(vec![0.0, 2.0], vec![1.0, 5.0]),
        2,
    )
    .unwrap();
    assert_eq!(c.block_len(), full.block_len() + sub.block_len());
    assert_eq!(c.tilings(), 6);
    for k in 0..100 {
        let s = [
            (k as f64 * 0.013) % 1.0,
            -1.0 + (k as f64 * 0.037) % 2.0,
            2.0 + (k as f64 * 0.071) % 3.0,
        ];
        let got = active(&c, &s, 1);
        // The block of action 1 holds the full tilings, then the group's.
        let want_full: Vec<usize> = active(&full, &s, 1)
            .iter()
            .map(|i| i - full.block_len() + c.block_len())
            .collect();
        let want_sub: Vec<usize> = active(&sub, &[s[0], s[2]], 1)
            .iter()
            .map(|i| i - sub.block_len() + c.block_len() + full.block_len())
            .collect();
        assert_eq!(&got[..4], &want_full[..]);
        assert_eq!(&got[4..], &want_sub[..]);
    }
}

#[test]
fn angles_and_groups_are_checked_and_named() {
    let b = Bounds::new(vec![-1.0; 4], vec![1.0; 4]);
    let err = |toml_text: &str| {
        let p: TileCodingParams = toml::from_str(toml_text).unwrap();
        TileCoding::new(&p, &b, 2).unwrap_err().field
    };
    assert_eq!(err("angles = [[0, 4]]"), "angles[0]");
    assert_eq!(err("angles = [[0, 1], [1, 2]]"), "angles[1]");
    assert_eq!(err("angles = [[0, 0]]"), "angles[0]");
    assert_eq!(
        err("groups = [{ subsets = 5, tilings = 2 }]"),
        "groups[0].subsets"
    );
    assert_eq!(err("groups = [{ tilings = 2 }]"), "groups[0].dims");
    assert_eq!(
        err("groups = [{ dims = [1], subsets = 1, tilings = 2 }]"),
        "groups[0].dims"
    );
    assert_eq!(
        err("groups = [{ dims = [2, 1], tilings = 2 }]"),
        "groups[0].dims"
    );
    assert_eq!(
        err("groups = [{ dims = [0], tilings = 0 }]"),
        "groups[0].tilings"
    );
    // With an angle the input has 3 dimensions: `tiles` counts those.
    assert_eq!(err("angles = [[0, 1]]\ntiles = [2, 2, 2, 2]"), "tiles");
    assert!(toml::from_str::<TileCodingParams>("groups = [{ dim = [0], tilings = 1 }]").is_err());
}
