//! The M-step: a new cluster (its ρ, counts and stepwise statistics), the
//! λ-weighted updates of π, μ, Σ and ρ (Eqs. 17–20) in the winner, soft and
//! stepwise modes, and the covariance floor applied after every change.

use super::{Mixture, MIN_PI_SCALE};
use crate::cluster::gauss;

impl Mixture {
    /// The clusters the soft and stepwise modes update: the winner and every
    /// cluster with `z_j > thr`, in index order.
    pub(super) fn above_threshold(&self, winner: usize, thr: f64) -> Vec<usize> {
        let mut out: Vec<usize> = match &self.support {
            Some(sup) => sup
                .iter()
                .copied()
                .filter(|&j| j == winner || self.z[j] > thr)
                .collect(),
            None => (0..self.k)
                .filter(|&j| j == winner || self.z[j] > thr)
                .collect(),
        };
        out.sort_unstable();
        out
    }

    /// Eq. 17, `π_j ← (1−λ) π_j + λ z_j`: for every j with the full scan, by the
    /// common scale and the nonzero posteriors with the index.
    pub(super) fn update_pi(&mut self, lambda: f64) {
        match &self.support {
            None if self.index.is_none() => {
                for j in 0..self.k {
                    self.pi[j] = (1.0 - lambda) * self.pi[j] + lambda * self.z[j];
                }
            }
            _ => {
                let next = self.pi_scale * (1.0 - lambda);
                if next >= MIN_PI_SCALE {
                    self.pi_scale = next;
                } else {
                    self.fold_pi_scale();
                    self.pi.iter_mut().for_each(|p| *p *= 1.0 - lambda);
                }
                let g = lambda / self.pi_scale;
                match &self.support {
                    Some(sup) => {
                        for &j in sup {
                            self.pi[j] += g * self.z[j];
                        }
                    }
                    None => {
                        for j in 0..self.k {
                            self.pi[j] += g * self.z[j];
                        }
                    }
                }
            }
        }
    }

    pub(super) fn push_cluster(&mut self, s: &[f64], a: usize, sigma: &[f64], weight: f64) {
        let d = self.cfg.dim();
        let m = self.cfg.num_actions();
        self.pi.push(weight);
        self.mu.extend_from_slice(s);
        self.sigma.extend_from_slice(sigma);
        self.chol.extend(std::iter::repeat_n(0.0, d * d));
        self.log_det.push(0.0);
        let j = self.k;
        self.k += 1;
        self.floor_and_factor(j);
        // ρ: ξ for the sample's action, (1−ξ)/(M−1) for the others; M = 1 gives [1].
        for i in 0..m {
            let r = if m == 1 {
                1.0
            } else if i == a {
                self.cfg.xi()
            } else {
                (1.0 - self.cfg.xi()) / (m - 1) as f64
            };
            self.rho.push(r);
            self.log_rho.push(r.ln());
            self.counts.push(self.cfg.pseudo_count() * r);
        }
        // stepwise statistics start from the cluster itself with mass `weight`
        let w0 = (weight * self.pi_scale).max(1e-12);
        self.s0.push(w0 / self.stat_scale);
        for p in 0..d {
            let x = self.mu[j * d + p];
            self.s1.push(w0 * x / self.stat_scale);
        }
        for p in 0..d {
            for q in 0..d {
                let v = self.sigma[j * d * d + p * d + q] + self.mu[j * d + p] * self.mu[j * d + q];
                self.s2.push(w0 * v / self.stat_scale);
            }
        }
        if self.index.is_some() {
            let lam = self.spectral(j);
            let mu = self.mu[j * d..(j + 1) * d].to_vec();
            if let Some(idx) = &mut self.index {
                idx.push(&mu, lam);
            }
        }
    }

    /// Eqs. 18–20 as exponentially weighted moments with step `eta = λ z` (`docs/method.md` §2.4).
    pub(super) fn update_cluster(&mut self, j: usize, s: &[f64], a: usize, eta: f64, zj: f64) {
        let d = self.cfg.dim();
        let m = self.cfg.num_actions();
        for p in 0..d {
            self.tmp_d[p] = s[p] - self.mu[j * d + p];
        }
        for p in 0..d {
            self.mu[j * d + p] += eta * self.tmp_d[p];
        }
        let sig = &mut self.sigma[j * d * d..(j + 1) * d * d];
        for p in 0..d {
            for q in 0..d {
                let v = sig[p * d + q] + eta * self.tmp_d[p] * self.tmp_d[q];
                sig[p * d + q] = (1.0 - eta) * v;
            }
        }
        self.floor_and_factor(j);
        self.add_action(j, a, zj, m);
        self.reindex(j);
    }

    /// Refiles cluster j after its μ or Σ changed.
    fn reindex(&mut self, j: usize) {
        if self.index.is_none() {
            return;
        }
        let d = self.cfg.dim();
        let lam = self.spectral(j);
        let (mu, idx) = (&self.mu[j * d..(j + 1) * d], self.index.as_mut());
        if let Some(idx) = idx {
            idx.update(j, mu, lam);
        }
    }

    fn add_action(&mut self, j: usize, a: usize, zj: f64, m: usize) {
        self.counts[j * m + a] += zj;
        let total: f64 = self.counts[j * m..(j + 1) * m].iter().sum();
        for i in 0..m {
            let r = self.counts[j * m + i] / total;
            self.rho[j * m + i] = r;
            self.log_rho[j * m + i] = r.ln();
        }
    }

    /// Stepwise EM (Cappé & Moulines): `S ← (1−λ) S + λ z T(x)`, `μ = S1/S0`,
    /// `Σ = S2/S0 − μμᵀ`. The common decay is kept in a global scale so that
    /// clusters below the threshold cost nothing (their μ, Σ do not change).
    pub(super) fn stepwise(&mut self, s: &[f64], a: usize, lambda: f64, winner: usize) {
        let d = self.cfg.dim();
        let m = self.cfg.num_actions();
        self.stat_scale *= 1.0 - lambda;
        if self.stat_scale < 1e-200 {
            let c = self.stat_scale;
            self.s0
                .iter_mut()
                .chain(self.s1.iter_mut())
                .chain(self.s2.iter_mut())
                .for_each(|v| *v *= c);
            self.stat_scale = 1.0;
        }
        let inv = 1.0 / self.stat_scale;
        for j in self.above_threshold(winner, self.cfg.soft_threshold()) {
            let zj = self.z[j];
            let g = lambda * zj * inv;
            self.s0[j] += g;
            for p in 0..d {
                self.s1[j * d + p] += g * s[p];
                for q in 0..d {
                    self.s2[j * d * d + p * d + q] += g * s[p] * s[q];
                }
            }
            let s0 = self.s0[j];
            for p in 0..d {
                self.mu[j * d + p] = self.s1[j * d + p] / s0;
            }
            for p in 0..d {
                for q in 0..d {
                    let v = self.s2[j * d * d + p * d + q] / s0
                        - self.mu[j * d + p] * self.mu[j * d + q];
                    self.sigma[j * d * d + p * d + q] = v;
                }
            }
            // symmetrise against rounding
            for p in 0..d {
                for q in 0..p {
                    let v = 0.5
                        * (self.sigma[j * d * d + p * d + q] + self.sigma[j * d * d + q * d + p]);
                    self.sigma[j * d * d + p * d + q] = v;
                    self.sigma[j * d * d + q * d + p] = v;
                }
            }
            self.floor_and_factor(j);
            self.add_action(j, a, zj, m);
            self.reindex(j);
            self.changed.push(j);
        }
    }

    /// Applies the floor in Loewner order (whiten by the floor, clip the
    /// eigenvalues at 1, transform back) and refreshes the Cholesky factor.
    pub(super) fn floor_and_factor(&mut self, j: usize) {
        let dd = self.cfg.dim() * self.cfg.dim();
        let off = j * dd;
        self.log_det[j] = gauss::floor_and_factor(
            &mut self.sigma[off..off + dd],
            &mut self.chol[off..off + dd],
            self.cfg.floor(),
            &self.inv_sqrt_floor,
            &mut self.floor_scratch,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::super::{MixtureConfig, MixtureParams};
    use super::*;

    fn cfg(dim: usize, m: usize) -> MixtureConfig {
        MixtureParams::new(dim, m, vec![0.01; dim]).check().unwrap()
    }

    #[test]
    fn floor_clips_in_loewner_order() {
        let mut mix = Mixture::new(cfg(2, 2));
        mix.observe(&[0.0, 0.0], 0, 0.09);
        // an elongated covariance: large along (1,1), tiny along (1,−1)
        let s = [0.05, 0.049, 0.049, 0.05];
        mix.sigma[..4].copy_from_slice(&s);
        mix.floor_and_factor(0);
        let sg = mix.sigma(0).to_vec();
        // Σ − F must be PSD: both eigenvalues of Σ − 0.01 I ≥ 0 (up to rounding)
        let (a, b, c) = (sg[0] - 0.01, sg[1], sg[3] - 0.01);
        let tr = a + c;
        let det = a * c - b * b;
        assert!(tr >= -1e-15 && det >= -1e-15, "Σ − F not PSD: {sg:?}");
        // the large direction is kept: eigenvalue 0.099 along (1,1)
        assert!((sg[0] + sg[1] - 0.099).abs() < 1e-12);
    }
}
