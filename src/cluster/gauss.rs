//! The Gaussian part of a cluster (`docs/method.md` §1–2): the squared
//! Mahalanobis distance by the Cholesky factor, the covariance floor in Loewner
//! order with the refreshed factor, an upper bound on the floor-whitened
//! spectrum (for the spatial index, [`super::index`]) and a small symmetric
//! eigen-solver.

/// The largest state dimension supported (the stack buffer of `mahalanobis`).
pub const MAX_DIM: usize = 16;

/// `exp(x)`, bit for bit, without libm's slow path for results that underflow:
/// below −746 the exact result is less than half the smallest subnormal
/// (`exp(−744.4)`) and rounds to 0; far clusters' kernels are mostly there.
#[inline(always)]
pub(crate) fn exp_kernel(x: f64) -> f64 {
    if x < -746.0 {
        0.0
    } else {
        x.exp()
    }
}

/// Squared Mahalanobis distance `(s−μ)ᵀ Σ⁻¹ (s−μ)` with `l` the lower Cholesky
/// factor of Σ (row-major d×d), `d = mu.len() ≤ MAX_DIM` (checked by the config).
#[inline]
pub(crate) fn mahalanobis(s: &[f64], mu: &[f64], l: &[f64]) -> f64 {
    let d = mu.len();
    if d == 1 {
        let y = (s[0] - mu[0]) / l[0];
        return y * y;
    }
    if d == 2 {
        let y0 = (s[0] - mu[0]) / l[0];
        let y1 = (s[1] - mu[1] - l[2] * y0) / l[3];
        return y0 * y0 + y1 * y1;
    }
    // forward substitution L y = δ, without scratch (d small)
    let mut acc = 0.0;
    let mut y = [0.0f64; MAX_DIM];
    for a in 0..d {
        let mut v = s[a] - mu[a];
        for b in 0..a {
            v -= l[a * d + b] * y[b];
        }
        y[a] = v / l[a * d + a];
        acc += y[a] * y[a];
    }
    acc
}

/// Scratch of [`floor_and_factor`].
#[derive(Debug, Clone)]
pub(crate) struct FloorScratch {
    dd: Vec<f64>,
    eig: Vec<f64>,
}

impl FloorScratch {
    pub(crate) fn new(d: usize) -> Self {
        FloorScratch {
            dd: vec![0.0; d * d],
            eig: vec![0.0; d * d + d],
        }
    }
}

/// Applies the floor `F = diag(floor)` to `sigma` in Loewner order (whiten by
/// the floor, clip the eigenvalues at 1, transform back), writes the lower
/// Cholesky factor into `chol` and returns `ln det Σ`. `inv_sqrt_floor[p] =
/// 1/√floor[p]`.
pub(crate) fn floor_and_factor(
    sigma: &mut [f64],
    chol: &mut [f64],
    floor: &[f64],
    inv_sqrt_floor: &[f64],
    scratch: &mut FloorScratch,
) -> f64 {
    let d = floor.len();
    if d == 1 {
        let v = sigma[0];
        let f = floor[0];
        let v = if v >= f { v } else { f }; // NaN -> floor
        sigma[0] = v;
        chol[0] = v.sqrt();
        return v.ln();
    }
    // exact symmetry (rounding of the updates can break it in the last bit)
    for p in 0..d {
        for q in 0..p {
            let v = 0.5 * (sigma[p * d + q] + sigma[q * d + p]);
            sigma[p * d + q] = v;
            sigma[q * d + p] = v;
        }
    }
    // whitened W = F^{-1/2} Σ F^{-1/2}
    let w = &mut scratch.dd;
    for p in 0..d {
        for q in 0..d {
            let v = sigma[p * d + q] * (inv_sqrt_floor[p] * inv_sqrt_floor[q]);
            w[p * d + q] = if v.is_finite() {
                v
            } else if p == q {
                1.0
            } else {
                0.0
            };
        }
    }
    let (vecs, vals) = scratch.eig.split_at_mut(d * d);
    jacobi_eigen(w, vecs, vals, d);
    if vals.iter().any(|&l| l < 1.0) {
        for l in vals.iter_mut() {
            if *l < 1.0 {
                *l = 1.0;
            }
        }
        // Σ = F^{1/2} V diag(λ) Vᵀ F^{1/2}
        for p in 0..d {
            for q in 0..=p {
                let mut acc = 0.0;
                for r in 0..d {
                    acc += vecs[p * d + r] * vals[r] * vecs[q * d + r];
                }
                let v = acc / (inv_sqrt_floor[p] * inv_sqrt_floor[q]);
                sigma[p * d + q] = v;
                sigma[q * d + p] = v;
            }
        }
    }
    // Cholesky; the floor guarantees positive definiteness up to rounding.
    let l = chol;
    let sgm = sigma;
    let mut log_det = 0.0;
    for p in 0..d {
        for q in 0..=p {
            let mut acc = sgm[p * d + q];
            for r in 0..q {
                acc -= l[p * d + r] * l[q * d + r];
            }
            if p == q {
                let dia = acc.max(floor[p] * 1e-12).sqrt();
                l[p * d + p] = dia;
                log_det += 2.0 * dia.ln();
            } else {
                l[p * d + q] = acc / l[q * d + q];
            }
        }
        for q in p + 1..d {
            l[p * d + q] = 0.0;
        }
    }
    log_det
}

/// An upper bound on the largest eigenvalue of the floor-whitened covariance
/// `F^{-1/2} Σ F^{-1/2}` (≥ 1 after the floor), a deterministic function of the
/// stored Σ: exact (the closed form) for d ≤ 2, Gershgorin's row-sum bound for
/// d ≥ 3, each times `1 + 1e-9` against rounding. A cluster's squared
/// Mahalanobis distance is at least its squared floor-whitened Euclidean
/// distance divided by this bound.
pub(crate) fn whitened_spectral_bound(sigma: &[f64], inv_sqrt_floor: &[f64]) -> f64 {
    let d = inv_sqrt_floor.len();
    let w = |p: usize, q: usize| sigma[p * d + q] * (inv_sqrt_floor[p] * inv_sqrt_floor[q]);
    let lam = match d {
        1 => w(0, 0),
        2 => {
            let (a, b, c) = (w(0, 0), 0.5 * (w(0, 1) + w(1, 0)), w(1, 1));
            let h = 0.5 * (a - c);
            0.5 * (a + c) + (h * h + b * b).sqrt()
        }
        _ => (0..d)
            .map(|p| (0..d).map(|q| w(p, q).abs()).sum::<f64>())
            .fold(0.0, f64::max),
    };
    let lam = lam * (1.0 + 1e-9);
    if lam.is_finite() {
        lam.max(1.0)
    } else {
        f64::INFINITY
    }
}

/// Symmetric eigen-decomposition by cyclic Jacobi rotations (small d).
/// `a` (row-major d×d) is destroyed; `vecs` gets the eigenvectors as columns.
pub(crate) fn jacobi_eigen(a: &mut [f64], vecs: &mut [f64], vals: &mut [f64], d: usize) {
    for p in 0..d {
        for q in 0..d {
            vecs[p * d + q] = if p == q { 1.0 } else { 0.0 };
        }
    }
    for _sweep in 0..50 {
        let mut off = 0.0;
        let mut diag = 0.0;
        for p in 0..d {
            diag += a[p * d + p] * a[p * d + p];
            for q in p + 1..d {
                off += a[p * d + q] * a[p * d + q];
            }
        }
        if off <= 1e-30 * diag || off == 0.0 {
            break;
        }
        for p in 0..d {
            for q in p + 1..d {
                let apq = a[p * d + q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[q * d + q] - a[p * d + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for r in 0..d {
                    let arp = a[r * d + p];
                    let arq = a[r * d + q];
                    a[r * d + p] = c * arp - s * arq;
                    a[r * d + q] = s * arp + c * arq;
                }
                for r in 0..d {
                    let apr = a[p * d + r];
                    let aqr = a[q * d + r];
                    a[p * d + r] = c * apr - s * aqr;
                    a[q * d + r] = s * apr + c * aqr;
                }
                for r in 0..d {
                    let vrp = vecs[r * d + p];
                    let vrq = vecs[r * d + q];
                    vecs[r * d + p] = c * vrp - s * vrq;
                    vecs[r * d + q] = s * vrp + c * vrq;
                }
            }
        }
    }
    for p in 0..d {
        vals[p] = a[p * d + p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_recovers_a_known_spectrum() {
        let mut a = vec![2.0, 1.0, 1.0, 2.0];
        let mut v = vec![0.0; 4];
        let mut l = vec![0.0; 2];
        jacobi_eigen(&mut a, &mut v, &mut l, 2);
        let mut l2 = l.clone();
        l2.sort_by(f64::total_cmp);
        assert!((l2[0] - 1.0).abs() < 1e-14 && (l2[1] - 3.0).abs() < 1e-14);
    }

    #[test]
    fn spectral_bound_is_an_upper_bound() {
        // 2-D: exact; 3-D: Gershgorin
        let isf = [10.0, 5.0];
        let s = [0.05, 0.01, 0.01, 0.2];
        let lam = whitened_spectral_bound(&s, &isf);
        let mut w = [5.0, 0.5, 0.5, 5.0];
        let (mut v, mut l) = ([0.0; 4], [0.0; 2]);
        jacobi_eigen(&mut w, &mut v, &mut l, 2);
        let want = l[0].max(l[1]);
        assert!(lam >= want && lam <= want * (1.0 + 1e-8), "{lam} vs {want}");
        let isf3 = [1.0, 1.0, 1.0];
        let s3 = [2.0, 0.5, 0.0, 0.5, 2.0, 0.5, 0.0, 0.5, 2.0];
        let mut w3 = s3;
        let (mut v3, mut l3) = ([0.0; 9], [0.0; 3]);
        jacobi_eigen(&mut w3, &mut v3, &mut l3, 3);
        let top = l3.iter().cloned().fold(0.0, f64::max);
        assert!(whitened_spectral_bound(&s3, &isf3) >= top);
    }
}
