//! Least-spread successor weights: the predicted successor point `y` of a
//! (cluster, action) pair, spread onto a few nearby cluster centres.
//!
//! Non-negative weights `w` over the neighbours `μ_1 … μ_n` of `y`, with
//! `e_i = (μ_i − y) / b`, minimise
//!
//! ```text
//! ρ² ‖Σ_i w_i e_i‖²  +  ρ² (Σ_i w_i − 1)²  +  Σ_i w_i² ‖e_i‖²,      w ≥ 0,
//! ```
//!
//! and are then divided by their sum: the first two terms make the weights sum to 1 and
//! reproduce `y` as their weighted mean (up to `O(1/ρ²)` when `y` lies inside the
//! neighbours' hull, and as nearly as the hull allows outside it), the third adds the
//! least spread. This is linear interpolation over irregular centres: at a centre the
//! weights are exactly that centre's. Plain kernel weights instead add a spread of the
//! kernel's width at every step, which is larger than one step's motion on Mountain Car,
//! so the model would believe the car diffuses out of the valley
//! (`docs/method.md` §7, the prototype's measurements).
//!
//! The problem is a small non-negative least-squares problem, solved in its normal
//! equations `G w = h` (`G = ρ²(EEᵀ + 11ᵀ) + diag ‖e_i‖²`, `h = ρ² 1`) by the active-set
//! method of Lawson & Hanson (1974), with a Cholesky factorisation of the free block.

/// At most this many neighbours take part in one spreading.
pub const MAX_NEIGHBOURS: usize = 16;

/// At most this many solves on a shrinking support before the active set.
const SHRINKS: usize = 3;

/// Scratch memory of [`least_spread_weights`] (no allocation per call after the first).
#[derive(Debug, Clone, Default)]
pub struct SpreadScratch {
    /// The offsets `e_i`, `n × d`.
    e: Vec<f64>,
    g: Vec<f64>,
    h: Vec<f64>,
    w: Vec<f64>,
    z: Vec<f64>,
    grad: Vec<f64>,
    free: Vec<bool>,
    chol: Vec<f64>,
    sub: Vec<usize>,
    rhs: Vec<f64>,
    /// A guess of which neighbours keep a weight (a pair's previous successors), set by
    /// the caller before a call (empty: none); see [`nnls_normal`].
    pub warm: Vec<bool>,
    /// Which way the last call found its answer (for the tests).
    path: Path,
}

/// The ways [`nnls_normal`] finds its answer.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
enum Path {
    #[default]
    Trivial,
    Warm,
    AllFree,
    Shrunk,
    ActiveSet,
}

/// The least-spread weights of `y` over the neighbour centres `centres` (each a slice of
/// length `d = y.len()`), written to `out` (length `centres.len()`): every weight ≥ 0,
/// the weights sum to 1. `b` scales the offsets, `rho` weighs the two constraints.
/// With no neighbour, `out` is empty; with one, its weight is 1.
pub fn least_spread_weights(
    y: &[f64],
    centres: &[&[f64]],
    b: f64,
    rho: f64,
    scratch: &mut SpreadScratch,
    out: &mut Vec<f64>,
) {
    least_spread_weights_of(y, centres.len(), |i| centres[i], b, rho, scratch, out)
}

/// [`least_spread_weights`] over the `n` centres `centre(0) … centre(n − 1)` (no list of
/// slices to build per call: the planner spreads at most steps).
pub fn least_spread_weights_of<'a>(
    y: &[f64],
    n: usize,
    centre: impl Fn(usize) -> &'a [f64],
    b: f64,
    rho: f64,
    scratch: &mut SpreadScratch,
    out: &mut Vec<f64>,
) {
    out.clear();
    out.resize(n, 0.0);
    scratch.path = Path::Trivial;
    if n == 0 {
        return;
    }
    if n == 1 {
        out[0] = 1.0;
        return;
    }
    let s = scratch;
    let rho2 = rho * rho;
    // Offsets scaled by b, and the normal equations.
    let d = y.len();
    s.e.clear();
    for i in 0..n {
        s.e.extend(centre(i).iter().zip(y).map(|(m, y)| (m - y) / b));
    }
    s.g.clear();
    s.g.resize(n * n, 0.0);
    for i in 0..n {
        let ei = &s.e[i * d..(i + 1) * d];
        for j in 0..=i {
            let ej = &s.e[j * d..(j + 1) * d];
            let mut dot = 0.0;
            for p in 0..d {
                dot += ei[p] * ej[p];
            }
            let mut v = rho2 * (dot + 1.0);
            if i == j {
                v += dot;
            }
            s.g[i * n + j] = v;
            s.g[j * n + i] = v;
        }
    }
    s.h.clear();
    s.h.resize(n, rho2);
    nnls_normal(n, s);
    let sum: f64 = s.w.iter().sum();
    if sum > 0.0 && sum.is_finite() {
        for (o, w) in out.iter_mut().zip(&s.w) {
            *o = w / sum;
        }
    } else {
        // Cannot happen for h > 0 (the first free variable takes a positive value),
        // but a degenerate input falls back to the nearest centre.
        let nearest = (0..n)
            .min_by(|&i, &j| dist2(centre(i), y).total_cmp(&dist2(centre(j), y)))
            .unwrap_or(0);
        out[nearest] = 1.0;
    }
}

fn dist2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Lawson–Hanson active set for `min ½ wᵀGw − hᵀw, w ≥ 0` (G symmetric positive
/// semi-definite, `n × n` row-major in `s.g`); the solution in `s.w`.
fn nnls_normal(n: usize, s: &mut SpreadScratch) {
    s.w.clear();
    s.w.resize(n, 0.0);
    s.z.clear();
    s.z.resize(n, 0.0);
    s.grad.clear();
    s.grad.resize(n, 0.0);
    s.free.clear();
    s.free.resize(n, false);
    let tol = stopping_tolerance(s);
    // A pair spread again mostly keeps the support it had: the solve on that set is
    // the optimum when its weights are positive and no other neighbour would enter (the
    // active set's own stopping test), and it is then the active set's last solve too.
    if s.warm.len() == n && s.warm.iter().any(|&f| f) && !s.warm.iter().all(|&f| f) {
        s.free.copy_from_slice(&s.warm);
        if solve_on_guess(n, s, tol) == Guess::Optimal {
            s.path = Path::Warm;
            return;
        }
    }
    // Most spreads keep every neighbour (the least-spread term spreads the weights):
    // the solve with every variable free is then the optimum, and the one the active
    // set below ends with (its last solve is this one, on the same free set), found
    // without the n smaller solves that lead there. Weights near 0 go the long way, so
    // that the active set decides them (a point at a centre keeps weight exactly 1).
    s.free.iter_mut().for_each(|f| *f = true);
    solve_free(n, s);
    if s.z.iter().all(|&z| z > 1e-9) {
        s.w.copy_from_slice(&s.z);
        s.path = Path::AllFree;
        return;
    }
    // Otherwise the neighbours the solve gave a weight ≤ 1e-9 are mostly the ones the
    // optimum leaves out: drop them and solve again, a few times while the set shrinks
    // (the active set's n growing solves are taken for one point in eight without this,
    // one in a hundred with it, on Puddle World).
    for _ in 0..SHRINKS {
        let mut shrank = false;
        for i in 0..n {
            if s.free[i] && !(s.z[i] > 1e-9) {
                s.free[i] = false;
                shrank = true;
            }
        }
        if !shrank || !s.free.iter().any(|&f| f) {
            break;
        }
        match solve_on_guess(n, s, tol) {
            Guess::Optimal => {
                s.path = Path::Shrunk;
                return;
            }
            Guess::Enters => break,
            Guess::Infeasible => {}
        }
    }
    s.free.iter_mut().for_each(|f| *f = false);
    s.path = Path::ActiveSet;
    active_set(n, s, tol);
}

/// What a solve on a guessed support found.
#[derive(Debug, PartialEq)]
enum Guess {
    /// The optimum: its answer is in `s.w`.
    Optimal,
    /// Some weight on the support is ≤ 1e-9.
    Infeasible,
    /// Feasible, but a neighbour off the support would enter.
    Enters,
}

/// Solves on the free set `s.free` and takes the answer when it is the optimum beyond
/// doubt: every weight on the set above 1e-9 and every other neighbour's gradient below
/// −1e3 of the stopping tolerance. Then the active set cannot end with another support
/// either (its solve would make such a weight negative and drop it), so its last solve
/// is this one and its answer this one, bit for bit.
fn solve_on_guess(n: usize, s: &mut SpreadScratch, tol: f64) -> Guess {
    solve_free(n, s);
    if !(0..n).all(|i| !s.free[i] || s.z[i] > 1e-9) {
        return Guess::Infeasible;
    }
    let enters = (0..n)
        .filter(|&i| !s.free[i])
        .any(|i| neg_gradient(n, &s.g, &s.h, &s.z, i) > -1e3 * tol);
    if enters {
        return Guess::Enters;
    }
    s.w.copy_from_slice(&s.z);
    Guess::Optimal
}

/// The active set stops once no bound variable's negative gradient exceeds this.
fn stopping_tolerance(s: &SpreadScratch) -> f64 {
    1e-12 * s.g.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1.0)
}

/// Component i of the negative gradient `h − G w` (the same sum, in the same order,
/// wherever the active set's stopping test is read).
fn neg_gradient(n: usize, g: &[f64], h: &[f64], w: &[f64], i: usize) -> f64 {
    let mut v = h[i];
    for j in 0..n {
        v -= g[i * n + j] * w[j];
    }
    v
}

/// The active-set iterations of [`nnls_normal`] from `w = 0`, every variable bound,
/// stopping at `tol` ([`stopping_tolerance`]).
fn active_set(n: usize, s: &mut SpreadScratch, tol: f64) {
    let max_outer = 3 * n + 3;
    for _ in 0..max_outer {
        for i in 0..n {
            s.grad[i] = neg_gradient(n, &s.g, &s.h, &s.w, i);
        }
        let enter = (0..n)
            .filter(|&i| !s.free[i])
            .max_by(|&i, &j| s.grad[i].total_cmp(&s.grad[j]));
        match enter {
            Some(j) if s.grad[j] > tol => s.free[j] = true,
            _ => return,
        }
        // Inner loop: solve on the free set, step back to feasibility if needed.
        for _ in 0..=n {
            solve_free(n, s);
            let feasible = (0..n).all(|i| !s.free[i] || s.z[i] > 0.0);
            if feasible {
                s.w.copy_from_slice(&s.z);
                break;
            }
            let mut alpha = f64::INFINITY;
            for i in 0..n {
                if s.free[i] && s.z[i] <= 0.0 {
                    let d = s.w[i] - s.z[i];
                    if d > 0.0 {
                        alpha = alpha.min(s.w[i] / d);
                    }
                }
            }
            if !alpha.is_finite() {
                alpha = 0.0;
            }
            for i in 0..n {
                if s.free[i] {
                    s.w[i] += alpha * (s.z[i] - s.w[i]);
                    // the variable that reached zero leaves (weights are O(1))
                    if s.w[i] <= 1e-14 {
                        s.w[i] = 0.0;
                        s.free[i] = false;
                    }
                }
            }
        }
    }
}

/// `z` on the free set solves `G_FF z_F = h_F` (Cholesky; a tiny ridge for a singular
/// block, which arises only for coincident centres); `z = 0` elsewhere.
fn solve_free(n: usize, s: &mut SpreadScratch) {
    s.sub.clear();
    s.sub.extend((0..n).filter(|&i| s.free[i]));
    let m = s.sub.len();
    s.chol.clear();
    s.chol.resize(m * m, 0.0);
    for (a, &i) in s.sub.iter().enumerate() {
        for (c, &j) in s.sub.iter().enumerate() {
            s.chol[a * m + c] = s.g[i * n + j];
        }
    }
    let ridge = 1e-12 * (0..m).map(|a| s.chol[a * m + a]).fold(1.0f64, f64::max);
    // In-place lower Cholesky.
    for j in 0..m {
        let mut d = s.chol[j * m + j];
        for k in 0..j {
            d -= s.chol[j * m + k] * s.chol[j * m + k];
        }
        let d = if d > ridge { d } else { d.max(0.0) + ridge };
        let l = d.sqrt();
        s.chol[j * m + j] = l;
        for i in j + 1..m {
            let mut v = s.chol[i * m + j];
            for k in 0..j {
                v -= s.chol[i * m + k] * s.chol[j * m + k];
            }
            s.chol[i * m + j] = v / l;
        }
    }
    s.rhs.clear();
    s.rhs.extend(s.sub.iter().map(|&i| s.h[i]));
    for i in 0..m {
        let mut v = s.rhs[i];
        for k in 0..i {
            v -= s.chol[i * m + k] * s.rhs[k];
        }
        s.rhs[i] = v / s.chol[i * m + i];
    }
    for i in (0..m).rev() {
        let mut v = s.rhs[i];
        for k in i + 1..m {
            v -= s.chol[k * m + i] * s.rhs[k];
        }
        s.rhs[i] = v / s.chol[i * m + i];
    }
    s.z.iter_mut().for_each(|z| *z = 0.0);
    for (a, &i) in s.sub.iter().enumerate() {
        s.z[i] = s.rhs[a];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shortcuts (every neighbour free; a guess of the support) give the active
    /// set's own answer bit for bit, on random neighbourhoods and at a centre.
    #[test]
    fn the_shortcuts_give_the_active_sets_answer_bit_for_bit() {
        use rand::Rng as _;
        let mut rng = crate::seed::rng_from_seed(11);
        // how often each shortcut's case came up: every weight positive; some zero
        let (mut all_free, mut some_zero) = (0, 0);
        let mut paths = std::collections::HashMap::new();
        for trial in 0..2000 {
            // centres as the planner has them: about a width apart around the point
            let n = rng.gen_range(2..=8);
            let c: Vec<Vec<f64>> = (0..n)
                .map(|i| {
                    let (gx, gy) = ((i % 3) as f64 - 1.0, (i / 3) as f64 - 1.0);
                    vec![
                        0.5 + 0.06 * gx + rng.gen_range(-0.02..0.02),
                        0.5 + 0.06 * gy + rng.gen_range(-0.02..0.02),
                    ]
                })
                .collect();
            // a point at a centre one time in five (a pair whose mean displacement is 0),
            let y = if trial % 5 == 0 {
                c[rng.gen_range(0..n)].clone()
            } else if trial % 5 == 1 {
                // or all but at one, where the active set keeps tiny weights by its path
                let k = rng.gen_range(0..n);
                vec![c[k][0] + rng.gen_range(-1e-9..1e-9), c[k][1]]
            } else if trial % 5 == 2 {
                // or out to beyond the centres' hull (the hull test's points)
                vec![rng.gen_range(0.35..0.65), rng.gen_range(0.35..0.65)]
            } else {
                vec![rng.gen_range(0.45..0.55), rng.gen_range(0.45..0.55)]
            };
            let refs: Vec<&[f64]> = c.iter().map(|v| v.as_slice()).collect();
            let mut s = SpreadScratch::default();
            let mut out = Vec::new();
            least_spread_weights(&y, &refs, 0.06, 30.0, &mut s, &mut out);
            *paths.entry(format!("{:?}", s.path)).or_insert(0) += 1;
            // the active set alone on the same normal equations (left in the scratch)
            let solve = |s: &mut SpreadScratch| {
                s.w.iter_mut().for_each(|w| *w = 0.0);
                s.z.iter_mut().for_each(|z| *z = 0.0);
                s.free.iter_mut().for_each(|f| *f = false);
                let tol = stopping_tolerance(s);
                active_set(n, s, tol);
                let sum: f64 = s.w.iter().sum();
                s.w.iter().map(|w| w / sum).collect::<Vec<f64>>()
            };
            let reference = solve(&mut s);
            assert_eq!(out, reference, "trial {trial}: y {y:?}, centres {c:?}");
            if reference.iter().all(|&w| w > 1e-9) {
                all_free += 1;
            }
            if reference.contains(&0.0) {
                some_zero += 1;
            }
            // with the support as the guess, the largest weight alone (a pair's support
            // before its point came near a centre), and a wrong guess
            let top = (0..n)
                .max_by(|&i, &j| reference[i].total_cmp(&reference[j]))
                .unwrap();
            for guess in [
                reference.iter().map(|&w| w > 0.0).collect::<Vec<bool>>(),
                (0..n).map(|i| i == top).collect(),
                (0..n).map(|i| i % 2 == 0).collect(),
            ] {
                let mut s = SpreadScratch {
                    warm: guess,
                    ..SpreadScratch::default()
                };
                least_spread_weights(&y, &refs, 0.06, 30.0, &mut s, &mut out);
                assert_eq!(out, reference, "trial {trial} with a guess: y {y:?}");
                *paths.entry(format!("{:?}", s.path)).or_insert(0) += 1;
            }
        }
        assert!(all_free > 100 && some_zero > 100, "{all_free} {some_zero}");
        // every way to the answer was taken often
        for path in ["Warm", "AllFree", "Shrunk", "ActiveSet"] {
            assert!(paths.get(path).copied().unwrap_or(0) > 50, "{paths:?}");
        }
    }

    fn weights(y: &[f64], c: &[Vec<f64>]) -> Vec<f64> {
        let refs: Vec<&[f64]> = c.iter().map(|v| v.as_slice()).collect();
        let mut out = Vec::new();
        least_spread_weights(
            y,
            &refs,
            0.06,
            30.0,
            &mut SpreadScratch::default(),
            &mut out,
        );
        out
    }

    /// The objective the weights minimise (before normalisation).
    fn objective(y: &[f64], c: &[Vec<f64>], w: &[f64]) -> f64 {
        let (b, rho2) = (0.06, 900.0);
        let d = y.len();
        let mut mean = vec![0.0; d];
        let mut spread = 0.0;
        for (ci, wi) in c.iter().zip(w) {
            let mut e2 = 0.0;
            for p in 0..d {
                let e = (ci[p] - y[p]) / b;
                mean[p] += wi * e;
                e2 += e * e;
            }
            spread += wi * wi * e2;
        }
        let s: f64 = w.iter().sum();
        rho2 * mean.iter().map(|m| m * m).sum::<f64>() + rho2 * (s - 1.0).powi(2) + spread
    }

    #[test]
    fn weights_are_non_negative_sum_to_one_and_reproduce_the_point() {
        let c = vec![
            vec![0.50, 0.50],
            vec![0.56, 0.50],
            vec![0.50, 0.56],
            vec![0.56, 0.57],
            vec![0.44, 0.47],
            vec![0.60, 0.40],
        ];
        for y in [[0.52, 0.51], [0.55, 0.55], [0.501, 0.53], [0.47, 0.49]] {
            let w = weights(&y, &c);
            assert!(w.iter().all(|&x| x >= 0.0), "{w:?}");
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            for p in 0..2 {
                let m: f64 = c.iter().zip(&w).map(|(ci, wi)| wi * ci[p]).sum();
                assert!(
                    (m - y[p]).abs() < 1e-3 * 0.06,
                    "mean {m} against {} ({w:?})",
                    y[p]
                );
            }
        }
    }

    #[test]
    fn at_a_centre_the_weight_is_that_centre_alone() {
        let c = vec![
            vec![0.3, 0.3],
            vec![0.36, 0.3],
            vec![0.3, 0.36],
            vec![0.25, 0.25],
        ];
        let w = weights(&[0.36, 0.3], &c);
        assert!((w[1] - 1.0).abs() < 1e-9, "{w:?}");
    }

    #[test]
    fn the_active_set_solution_is_the_constrained_minimum() {
        // Against every support: the best objective over all 2^n free sets (each solved
        // unconstrained, kept when feasible) is what the active-set method finds.
        let c = vec![
            vec![0.10, 0.20],
            vec![0.15, 0.22],
            vec![0.12, 0.26],
            vec![0.05, 0.18],
            vec![0.20, 0.15],
        ];
        let y = [0.13, 0.21];
        let mut s = SpreadScratch::default();
        let refs: Vec<&[f64]> = c.iter().map(|v| v.as_slice()).collect();
        let mut out = Vec::new();
        least_spread_weights(&y, &refs, 0.06, 30.0, &mut s, &mut out);
        let raw = s.w.clone();
        let best_found = objective(&y, &c, &raw);
        let n = c.len();
        let mut best = f64::INFINITY;
        for mask in 1u32..(1 << n) {
            s.free = (0..n).map(|i| mask & (1 << i) != 0).collect();
            solve_free(n, &mut s);
            if (0..n).all(|i| !s.free[i] || s.z[i] >= 0.0) {
                best = best.min(objective(&y, &c, &s.z));
            }
        }
        assert!(
            best_found <= best * (1.0 + 1e-9) + 1e-12,
            "{best_found} against {best}"
        );
    }

    #[test]
    fn outside_the_hull_it_takes_the_nearest_face() {
        let c = vec![vec![0.5, 0.5], vec![0.56, 0.5]];
        let w = weights(&[0.53, 0.52], &c);
        assert!(
            (w[0] - 0.5).abs() < 1e-3 && (w[1] - 0.5).abs() < 1e-3,
            "{w:?}"
        );
        assert!(weights(&[0.5, 0.5], &[]).is_empty());
        assert_eq!(weights(&[0.5, 0.5], &[vec![0.4, 0.4]]), vec![1.0]);
    }
}
