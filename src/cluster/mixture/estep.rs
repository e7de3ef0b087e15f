//! The E-step (Eq. 14), the winner (Eq. 15) and the creation test, by the full
//! scan or through the spatial index (`docs/method.md` §2.6), and the state
//! kernels the readouts sum.

use super::{ClusterStep, Mixture, FIRST_PASS_MARGIN, LN_2PI};
use crate::cluster::gauss::exp_kernel;
use crate::cluster::index::INDEX_TOLERANCE;

impl Mixture {
    /// The state kernels `g_j(s) = exp(−½ (s−μ_j)ᵀ Σ_j⁻¹ (s−μ_j))` a readout sums:
    /// calls `f(j, g_j)` for every cluster with `g_j > 0` (full scan, index order)
    /// or, with the index, for the clusters near s such that every cluster it
    /// skips has `g_j < g_out`. Returns the number of clusters skipped (0 after a
    /// full scan). `g_out ≤ 0` forces the full scan. With a kernel cut κ
    /// ([`Mixture::kernel_cut`]) a kernel below κ counts as 0: `f` sees exactly the
    /// clusters with `g_j ≥ κ`, `g_out` is not read, and nothing that counts is
    /// skipped (0).
    pub fn for_each_kernel(&self, s: &[f64], g_out: f64, mut f: impl FnMut(usize, f64)) -> usize {
        match self.kernel_cut() {
            Some(cut) => {
                self.kernels_above(s, cut, |j, g| {
                    if g >= cut {
                        f(j, g)
                    }
                });
                0
            }
            None => self.kernels_above(s, g_out, f),
        }
    }

    /// [`for_each_kernel`](Self::for_each_kernel) without the cut.
    fn kernels_above(&self, s: &[f64], g_out: f64, mut f: impl FnMut(usize, f64)) -> usize {
        if let (Some(idx), true) = (&self.index, g_out > 0.0 && g_out < 1.0) {
            // g_j ≤ exp(−½ ‖u − ν_j‖² / Λ) < g_out outside the radius
            let r2 = -2.0 * g_out.ln() * idx.spectral_bound();
            let visited = idx.for_each_near(s, r2.sqrt(), |j| {
                let g = self.gauss_kernel(s, j);
                if g != 0.0 {
                    f(j, g);
                }
            });
            if let Some(n) = visited {
                return self.k - n;
            }
        }
        if let Some(d2) = self.cached_distances(s) {
            // the same kernels as `gauss_kernel`, from the prepared distances
            for (j, &d) in d2.iter().enumerate() {
                let g = exp_kernel(-0.5 * d);
                if g != 0.0 {
                    f(j, g);
                }
            }
            return 0;
        }
        for j in 0..self.k {
            let g = self.gauss_kernel(s, j);
            if g != 0.0 {
                f(j, g);
            }
        }
        0
    }

    /// The E-step (Eq. 14), the winner (Eq. 15) and the creation test (Eq. 16
    /// against `K_min`, subject to the cap) for the sample `(s, a)`, without
    /// changing the clusters; the posteriors are left in [`Mixture::posteriors`].
    pub fn assign(&mut self, s: &[f64], a: usize) -> ClusterStep {
        if self.k == 0 {
            self.z.clear();
            return ClusterStep {
                winner: 0,
                created: true,
            };
        }
        let winner = match self.estep_indexed(s, a) {
            Some(w) => w,
            None => self.estep_full(s, a),
        };
        self.estep_winner = winner;
        let kern = self.kernel(s, a, winner);
        let capped = self.cfg.max_clusters().is_some_and(|c| self.k >= c);
        if !(kern >= self.cfg.k_min()) && !capped {
            ClusterStep {
                winner: self.k,
                created: true,
            }
        } else {
            ClusterStep {
                winner,
                created: false,
            }
        }
    }

    /// The E-step over every cluster; returns the winner.
    fn estep_full(&mut self, s: &[f64], a: usize) -> usize {
        let k = self.k;
        let m = self.cfg.num_actions();
        self.logp.resize(k, 0.0);
        self.z.resize(k, 0.0);
        self.support = None;
        let mut best = 0;
        let mut best_lp = f64::NEG_INFINITY;
        let mut best_gauss = 0;
        let mut best_g = f64::NEG_INFINITY;
        let cached = self.cached_distances(s).is_some();
        let norm = self.cfg.dim() as f64 * LN_2PI;
        for j in 0..k {
            // `log_gauss`, from the distances the readout prepared when there are
            let lg = if cached {
                -0.5 * (self.query.d2[j] + self.log_det[j] + norm)
            } else {
                self.log_gauss(s, j)
            };
            let mut lp = lg + self.log_rho[j * m + a];
            if self.cfg.estep_uses_pi() {
                lp += (self.pi[j] * self.pi_scale).ln();
            }
            self.logp[j] = lp;
            if lp > best_lp {
                best_lp = lp;
                best = j;
            }
            if lg > best_g {
                best_g = lg;
                best_gauss = j;
            }
        }
        if best_lp.is_finite() {
            let mut sum = 0.0;
            for j in 0..k {
                let e = exp_kernel(self.logp[j] - best_lp);
                self.z[j] = e;
                sum += e;
            }
            for zj in &mut self.z[..k] {
                *zj /= sum;
            }
        } else {
            // Every cluster gives the action probability 0 (or the sample is
            // unreachable): the nearest Gaussian wins with posterior 1.
            best = best_gauss;
            self.z[..k].iter_mut().for_each(|z| *z = 0.0);
            self.z[best] = 1.0;
        }
        best
    }

    /// The E-step over the clusters the index finds near s (`docs/method.md`
    /// §2.6), or `None` when it must fall back to the full scan. Every skipped
    /// cluster j has `ln N(s; μ_j, Σ_j) + ln ρ_{j,a} (+ ln π_j) < ℓ_out` with
    /// `ℓ_out = −½ (r²/Λ + ln det F + d ln 2π)`; the radius is enlarged until
    /// `(skipped) · exp(ℓ_out − ℓ_best) ≤ INDEX_TOLERANCE`, so the winner is the
    /// full scan's and the skipped posteriors sum to less than the tolerance; with
    /// a kernel cut κ, until `exp(ℓ_out − ℓ_best) ≤ κ` (each skipped posterior
    /// below κ times the winner's, the winner still the full scan's).
    fn estep_indexed(&mut self, s: &[f64], a: usize) -> Option<usize> {
        let idx = self.index.as_ref()?;
        let k = self.k;
        let m = self.cfg.num_actions();
        let lam = idx.spectral_bound();
        // the unvisited bound, less a margin for rounding in ln det Σ_j ≥ ln det F
        let base = self.log_det_floor - 1e-9 * (1.0 + self.log_det_floor.abs())
            + self.cfg.dim() as f64 * LN_2PI;
        // Without a cut the skipped posteriors must sum below INDEX_TOLERANCE; with
        // a cut κ each skipped likelihood must be below κ times the winner's (κ < 1,
        // so the winner is still the full scan's).
        let cut = self.kernel_cut();
        let ln_ratio = |skipped: f64| match cut {
            Some(c) => -c.ln(),
            None => (skipped / INDEX_TOLERANCE).ln(),
        };
        let mut r2 = lam * (2.0 * ln_ratio(k as f64) + FIRST_PASS_MARGIN);
        let mut cand = std::mem::take(&mut self.cand);
        let mut found = None;
        for _pass in 0..2 {
            cand.clear();
            let (mut best, mut best_lp) = (usize::MAX, f64::NEG_INFINITY);
            let uses_pi = self.cfg.estep_uses_pi();
            let Some(visited) = idx.for_each_near(s, r2.sqrt(), |j| {
                let mut lp = self.log_gauss(s, j) + self.log_rho[j * m + a];
                if uses_pi {
                    lp += (self.pi[j] * self.pi_scale).ln();
                }
                if lp > best_lp || (lp == best_lp && j < best) {
                    best_lp = lp;
                    best = j;
                }
                cand.push((j, lp));
            }) else {
                break;
            };
            if !best_lp.is_finite() {
                break; // the full scan's nearest-Gaussian rule
            }
            let skipped = (k - visited) as f64;
            let out = -0.5 * (r2 / lam + base);
            let bounded = match cut {
                Some(c) => (out - best_lp).exp() <= c,
                None => skipped * (out - best_lp).exp() <= INDEX_TOLERANCE,
            };
            if skipped == 0.0 || bounded {
                found = Some((best, best_lp));
                break;
            }
            // the radius at which the bound holds for this best (it can only rise)
            let need = 2.0 * ln_ratio(skipped) - 2.0 * best_lp - base;
            r2 = lam * need * (1.0 + 1e-12) + 1e-12;
        }
        let Some((best, best_lp)) = found else {
            self.cand = cand;
            return None;
        };
        // posteriors over the visited clusters, 0 elsewhere
        self.z.resize(k, 0.0);
        match self.support.take() {
            None => self.z.iter_mut().for_each(|z| *z = 0.0),
            Some(prev) => {
                for j in prev {
                    if j < self.z.len() {
                        self.z[j] = 0.0;
                    }
                }
            }
        }
        let mut sum = 0.0;
        let mut support = Vec::with_capacity(cand.len());
        for &(j, lp) in &cand {
            let e = exp_kernel(lp - best_lp);
            self.z[j] = e;
            sum += e;
            support.push(j);
        }
        for &j in &support {
            self.z[j] /= sum;
        }
        self.support = Some(support);
        self.cand = cand;
        Some(best)
    }
}
