//! On-line EM over state-action pairs (Eqs. 11–20, `docs/method.md` §1–2).
//!
//! Each cluster is a Gaussian over the state times a multinomial over the
//! action (Eq. 12). A sample is assigned by the E-step (Eq. 14, in log space,
//! without π by default), the winner is the largest posterior (Eq. 15), and a
//! new cluster is created when the winner's kernel (Eq. 16) falls below `K_min`;
//! otherwise the winner is moved by the λ-weighted updates (Eqs. 17–20, read as
//! an exponentially weighted mean and covariance, `docs/method.md` §2.4). Every
//! covariance is kept at or above a floor in Loewner order, which sets the
//! cluster size.
//!
//! [`Mixture::observe`] reports the winner, whether it was created, and which
//! clusters changed their (μ, Σ, ρ) — the evaluation uses that to update the
//! kernel design matrix incrementally.

use crate::params::ParamError;

/// How the Gaussian and action parts are updated on an accepted sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UpdateMode {
    /// Only the winner (Alg. 1 line 11). The default.
    Winner,
    /// Every cluster whose posterior exceeds the threshold (soft EM).
    Soft,
    /// Cappé & Moulines' stepwise EM on sufficient statistics `S0, S1, S2`
    /// decayed by `1 − λ`, for the clusters above the threshold.
    Stepwise,
}

/// Checked parameters of the mixture.
#[derive(Debug, Clone, PartialEq)]
pub struct MixtureConfig {
    /// State dimension d.
    pub dim: usize,
    /// Number of actions M.
    pub num_actions: usize,
    /// Kernel threshold below which a cluster is created (default 0.7).
    pub k_min: f64,
    /// Probability of the sample's action in a new cluster's ρ (default 0.9).
    pub xi: f64,
    /// Pseudo-count mass `c₀` of a new cluster's action counts (default 1).
    pub pseudo_count: f64,
    /// The first cluster's covariance, diagonal variances per dimension.
    pub sigma0: Vec<f64>,
    /// The covariance floor, diagonal variances per dimension.
    pub floor: Vec<f64>,
    /// Cap on the number of clusters.
    pub max_clusters: Option<usize>,
    /// Update mode.
    pub update: UpdateMode,
    /// Posterior threshold of the soft and stepwise modes.
    pub soft_threshold: f64,
    /// Whether the E-step includes π (off by default, `docs/method.md` §2.1).
    pub estep_uses_pi: bool,
}

impl MixtureConfig {
    /// Validates the configuration (field names as in `OnlineEmParams`).
    pub fn check(self) -> Result<Self, ParamError> {
        if self.dim == 0 {
            return Err(ParamError::new("dim", 0, "at least one state dimension"));
        }
        if self.num_actions == 0 {
            return Err(ParamError::new("num_actions", 0, "at least one action"));
        }
        if !(self.k_min.is_finite() && self.k_min > 0.0 && self.k_min < 1.0) {
            return Err(ParamError::new("k_min", self.k_min, "a number in (0, 1)"));
        }
        let xi_lo = 1.0 / self.num_actions as f64;
        if self.num_actions > 1 && !(self.xi.is_finite() && self.xi >= xi_lo && self.xi < 1.0) {
            return Err(ParamError::new(
                "xi",
                self.xi,
                format!("a number in [1/M, 1) = [{xi_lo}, 1)"),
            ));
        }
        if !(self.pseudo_count.is_finite() && self.pseudo_count > 0.0) {
            return Err(ParamError::new(
                "pseudo_count",
                self.pseudo_count,
                "a finite number > 0",
            ));
        }
        for (name, v) in [("sigma0", &self.sigma0), ("floor", &self.floor)] {
            if v.len() != self.dim {
                return Err(ParamError::new(
                    name,
                    format!("{} values", v.len()),
                    format!("{} values (one per state dimension)", self.dim),
                ));
            }
            if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
                return Err(ParamError::new(name, x, "finite variances > 0"));
            }
        }
        if let Some(0) = self.max_clusters {
            return Err(ParamError::new(
                "max_clusters",
                0,
                "an integer >= 1 (or absent: no cap)",
            ));
        }
        if !(self.soft_threshold.is_finite()
            && self.soft_threshold >= 0.0
            && self.soft_threshold < 1.0)
        {
            return Err(ParamError::new(
                "soft_threshold",
                self.soft_threshold,
                "a number in [0, 1)",
            ));
        }
        Ok(self)
    }
}

/// What one sample did to the mixture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClusterStep {
    /// The cluster the sample belongs to (Eq. 15, or the new cluster).
    pub winner: usize,
    /// Whether the sample created the winner.
    pub created: bool,
}

/// A read-only view of one cluster (for plots and tests).
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterView {
    pub pi: f64,
    pub mu: Vec<f64>,
    /// Row-major d×d.
    pub sigma: Vec<f64>,
    pub rho: Vec<f64>,
    /// Action counts `n_j·` (Eq. 20, including the creation pseudo-counts).
    pub counts: Vec<f64>,
}

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The on-line mixture of Gaussian × multinomial clusters.
#[derive(Debug, Clone)]
pub struct Mixture {
    cfg: MixtureConfig,
    k: usize,
    pi: Vec<f64>,
    mu: Vec<f64>,
    sigma: Vec<f64>,
    chol: Vec<f64>,
    log_det: Vec<f64>,
    counts: Vec<f64>,
    rho: Vec<f64>,
    // stepwise statistics, stored divided by `stat_scale`
    s0: Vec<f64>,
    s1: Vec<f64>,
    s2: Vec<f64>,
    stat_scale: f64,
    // scratch
    logp: Vec<f64>,
    z: Vec<f64>,
    changed: Vec<usize>,
    tmp_d: Vec<f64>,
    tmp_dd: Vec<f64>,
    tmp_eig: Vec<f64>,
    tmp_new: Vec<f64>,
    inv_sqrt_floor: Vec<f64>,
}

impl Mixture {
    /// An empty mixture; the first sample creates cluster 0 with `Σ₀`.
    pub fn new(cfg: MixtureConfig) -> Result<Self, ParamError> {
        let cfg = cfg.check()?;
        let d = cfg.dim;
        let inv_sqrt_floor = cfg.floor.iter().map(|f| 1.0 / f.sqrt()).collect();
        Ok(Mixture {
            k: 0,
            pi: Vec::new(),
            mu: Vec::new(),
            sigma: Vec::new(),
            chol: Vec::new(),
            log_det: Vec::new(),
            counts: Vec::new(),
            rho: Vec::new(),
            s0: Vec::new(),
            s1: Vec::new(),
            s2: Vec::new(),
            stat_scale: 1.0,
            logp: Vec::new(),
            z: Vec::new(),
            changed: Vec::new(),
            tmp_d: vec![0.0; d],
            tmp_dd: vec![0.0; d * d],
            tmp_eig: vec![0.0; d * d + d],
            tmp_new: Vec::with_capacity(d * d),
            inv_sqrt_floor,
            cfg,
        })
    }

    pub fn config(&self) -> &MixtureConfig {
        &self.cfg
    }
    /// Number of clusters k.
    pub fn len(&self) -> usize {
        self.k
    }
    pub fn is_empty(&self) -> bool {
        self.k == 0
    }
    pub fn dim(&self) -> usize {
        self.cfg.dim
    }
    pub fn num_actions(&self) -> usize {
        self.cfg.num_actions
    }
    pub fn pi(&self) -> &[f64] {
        &self.pi
    }
    pub fn mu(&self, j: usize) -> &[f64] {
        let d = self.cfg.dim;
        &self.mu[j * d..(j + 1) * d]
    }
    /// Row-major d×d covariance of cluster j.
    pub fn sigma(&self, j: usize) -> &[f64] {
        let dd = self.cfg.dim * self.cfg.dim;
        &self.sigma[j * dd..(j + 1) * dd]
    }
    pub fn rho(&self, j: usize) -> &[f64] {
        let m = self.cfg.num_actions;
        &self.rho[j * m..(j + 1) * m]
    }
    pub fn counts(&self, j: usize) -> &[f64] {
        let m = self.cfg.num_actions;
        &self.counts[j * m..(j + 1) * m]
    }
    /// The posteriors z of the last sample (Eq. 14), over the clusters that
    /// existed before it.
    pub fn posteriors(&self) -> &[f64] {
        &self.z
    }
    /// Clusters whose μ, Σ or ρ changed with the last sample (the new cluster included).
    pub fn changed(&self) -> &[usize] {
        &self.changed
    }
    pub fn cluster(&self, j: usize) -> ClusterView {
        ClusterView {
            pi: self.pi[j],
            mu: self.mu(j).to_vec(),
            sigma: self.sigma(j).to_vec(),
            rho: self.rho(j).to_vec(),
            counts: self.counts(j).to_vec(),
        }
    }

    /// Squared Mahalanobis distance `(s−μ_j)ᵀ Σ_j⁻¹ (s−μ_j)`, via the Cholesky factor.
    #[inline]
    pub fn mahalanobis(&self, s: &[f64], j: usize) -> f64 {
        let d = self.cfg.dim;
        let mu = &self.mu[j * d..(j + 1) * d];
        let l = &self.chol[j * d * d..(j + 1) * d * d];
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
        let mut y = [0.0f64; 16];
        assert!(d <= 16, "state dimension above 16 is not supported");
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

    /// The state part of the kernel, `exp(−½ (s−μ_j)ᵀ Σ_j⁻¹ (s−μ_j))`.
    #[inline]
    pub fn gauss_kernel(&self, s: &[f64], j: usize) -> f64 {
        (-0.5 * self.mahalanobis(s, j)).exp()
    }

    /// Eq. 16: `K(x, j) = exp(−½ (s−μ_j)ᵀ Σ_j⁻¹ (s−μ_j)) · ρ_{j,a}`, also the basis φ_j(s, a).
    #[inline]
    pub fn kernel(&self, s: &[f64], a: usize, j: usize) -> f64 {
        self.gauss_kernel(s, j) * self.rho[j * self.cfg.num_actions + a]
    }

    /// Eq. 23: `[Φ]_{j j'} = exp(−½ (μ_j−μ_j')ᵀ Σ_j'⁻¹ (μ_j−μ_j')) · ρ_jᵀ ρ_j'`.
    #[inline]
    pub fn phi_entry(&self, j: usize, jp: usize) -> f64 {
        let m = self.cfg.num_actions;
        let rj = &self.rho[j * m..(j + 1) * m];
        let rp = &self.rho[jp * m..(jp + 1) * m];
        let dot: f64 = rj.iter().zip(rp).map(|(a, b)| a * b).sum();
        if j == jp {
            return dot;
        }
        (-0.5 * self.mahalanobis(self.mu(j), jp)).exp() * dot
    }

    /// Log density `ln N(s; μ_j, Σ_j)`.
    pub fn log_gauss(&self, s: &[f64], j: usize) -> f64 {
        -0.5 * (self.mahalanobis(s, j) + self.log_det[j] + self.cfg.dim as f64 * LN_2PI)
    }

    /// One step of on-line clustering (`docs/method.md` §2) for the sample `(s, a)`
    /// with step size `lambda`. `s` must be finite and have `dim` entries and
    /// `a < num_actions` (the agent checks both).
    pub fn observe(&mut self, s: &[f64], a: usize, lambda: f64) -> ClusterStep {
        debug_assert_eq!(s.len(), self.cfg.dim);
        debug_assert!(a < self.cfg.num_actions);
        self.changed.clear();
        if self.k == 0 {
            let sigma0 = self.cfg.sigma0.clone();
            let mut sig = vec![0.0; self.cfg.dim * self.cfg.dim];
            for (i, v) in sigma0.iter().enumerate() {
                sig[i * self.cfg.dim + i] = *v;
            }
            self.z.clear();
            self.push_cluster(s, a, &sig, 1.0);
            self.pi[0] = 1.0;
            self.changed.push(0);
            return ClusterStep {
                winner: 0,
                created: true,
            };
        }
        let k = self.k;
        let m = self.cfg.num_actions;
        // E-step (Eq. 14) in log space.
        self.logp.resize(k, 0.0);
        self.z.resize(k, 0.0);
        let mut best = 0;
        let mut best_lp = f64::NEG_INFINITY;
        let mut best_gauss = 0;
        let mut best_g = f64::NEG_INFINITY;
        for j in 0..k {
            let lg = self.log_gauss(s, j);
            let mut lp = lg + self.rho[j * m + a].ln();
            if self.cfg.estep_uses_pi {
                lp += self.pi[j].ln();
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
                let e = (self.logp[j] - best_lp).exp();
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
        let winner = best;
        // Creation rule (Eq. 16 against K_min), subject to the cap.
        let kern = self.kernel(s, a, winner);
        let capped = self.cfg.max_clusters.is_some_and(|c| k >= c);
        if !(kern >= self.cfg.k_min) && !capped {
            let dd = self.cfg.dim * self.cfg.dim;
            let mut sig = std::mem::take(&mut self.tmp_new);
            sig.clear();
            sig.extend(
                self.sigma[winner * dd..(winner + 1) * dd]
                    .iter()
                    .map(|v| 0.5 * v),
            );
            // weights: the new one starts at λ, then renormalise
            let total = 1.0 + lambda;
            self.pi.iter_mut().for_each(|p| *p /= total);
            self.push_cluster(s, a, &sig, lambda / total);
            self.tmp_new = sig;
            self.changed.push(k);
            return ClusterStep {
                winner: k,
                created: true,
            };
        }
        // M-step (Eqs. 17–20).
        for j in 0..k {
            self.pi[j] = (1.0 - lambda) * self.pi[j] + lambda * self.z[j];
        }
        match self.cfg.update {
            UpdateMode::Winner => {
                self.update_cluster(winner, s, a, lambda * self.z[winner], self.z[winner]);
                self.changed.push(winner);
            }
            UpdateMode::Soft => {
                for j in 0..k {
                    let zj = self.z[j];
                    if j == winner || zj > self.cfg.soft_threshold {
                        self.update_cluster(j, s, a, lambda * zj, zj);
                        self.changed.push(j);
                    }
                }
            }
            UpdateMode::Stepwise => {
                self.stepwise(s, a, lambda, winner);
            }
        }
        ClusterStep {
            winner,
            created: false,
        }
    }

    fn push_cluster(&mut self, s: &[f64], a: usize, sigma: &[f64], weight: f64) {
        let d = self.cfg.dim;
        let m = self.cfg.num_actions;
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
                self.cfg.xi
            } else {
                (1.0 - self.cfg.xi) / (m - 1) as f64
            };
            self.rho.push(r);
            self.counts.push(self.cfg.pseudo_count * r);
        }
        // stepwise statistics start from the cluster itself with mass `weight`
        let w0 = weight.max(1e-12);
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
    }

    /// Eqs. 18–20 as exponentially weighted moments with step `eta = λ z` (`docs/method.md` §2.4).
    fn update_cluster(&mut self, j: usize, s: &[f64], a: usize, eta: f64, zj: f64) {
        let d = self.cfg.dim;
        let m = self.cfg.num_actions;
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
    }

    fn add_action(&mut self, j: usize, a: usize, zj: f64, m: usize) {
        self.counts[j * m + a] += zj;
        let total: f64 = self.counts[j * m..(j + 1) * m].iter().sum();
        for i in 0..m {
            self.rho[j * m + i] = self.counts[j * m + i] / total;
        }
    }

    /// Stepwise EM (Cappé & Moulines): `S ← (1−λ) S + λ z T(x)`, `μ = S1/S0`,
    /// `Σ = S2/S0 − μμᵀ`. The common decay is kept in a global scale so that
    /// clusters below the threshold cost nothing (their μ, Σ do not change).
    fn stepwise(&mut self, s: &[f64], a: usize, lambda: f64, winner: usize) {
        let d = self.cfg.dim;
        let m = self.cfg.num_actions;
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
        for j in 0..self.k {
            let zj = self.z[j];
            if !(j == winner || zj > self.cfg.soft_threshold) {
                continue;
            }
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
            self.changed.push(j);
        }
    }

    /// Applies the floor in Loewner order (whiten by the floor, clip the
    /// eigenvalues at 1, transform back) and refreshes the Cholesky factor.
    fn floor_and_factor(&mut self, j: usize) {
        let d = self.cfg.dim;
        let off = j * d * d;
        if d == 1 {
            let v = self.sigma[off];
            let f = self.cfg.floor[0];
            let v = if v >= f { v } else { f }; // NaN -> floor
            self.sigma[off] = v;
            self.chol[off] = v.sqrt();
            self.log_det[j] = v.ln();
            return;
        }
        // exact symmetry (rounding of the updates can break it in the last bit)
        for p in 0..d {
            for q in 0..p {
                let v = 0.5 * (self.sigma[off + p * d + q] + self.sigma[off + q * d + p]);
                self.sigma[off + p * d + q] = v;
                self.sigma[off + q * d + p] = v;
            }
        }
        // whitened W = F^{-1/2} Σ F^{-1/2}
        let w = &mut self.tmp_dd;
        for p in 0..d {
            for q in 0..d {
                let v =
                    self.sigma[off + p * d + q] * (self.inv_sqrt_floor[p] * self.inv_sqrt_floor[q]);
                w[p * d + q] = if v.is_finite() {
                    v
                } else if p == q {
                    1.0
                } else {
                    0.0
                };
            }
        }
        let (vecs, vals) = self.tmp_eig.split_at_mut(d * d);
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
                    let v = acc / (self.inv_sqrt_floor[p] * self.inv_sqrt_floor[q]);
                    self.sigma[off + p * d + q] = v;
                    self.sigma[off + q * d + p] = v;
                }
            }
        }
        // Cholesky; the floor guarantees positive definiteness up to rounding.
        let l = &mut self.chol[off..off + d * d];
        let sgm = &self.sigma[off..off + d * d];
        let mut log_det = 0.0;
        for p in 0..d {
            for q in 0..=p {
                let mut acc = sgm[p * d + q];
                for r in 0..q {
                    acc -= l[p * d + r] * l[q * d + r];
                }
                if p == q {
                    let dia = acc.max(self.cfg.floor[p] * 1e-12).sqrt();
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
        self.log_det[j] = log_det;
    }
}

/// The learned state of a [`Mixture`], for saving an agent: every stored number
/// (the Cholesky factors and log-determinants included), so that a restored
/// mixture evaluates its kernels bit for bit as the original did.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MixtureState {
    /// Number of clusters k.
    pub k: usize,
    pub pi: Vec<f64>,
    /// k·d, cluster-major.
    pub mu: Vec<f64>,
    /// k·d², row-major per cluster.
    pub sigma: Vec<f64>,
    /// The lower Cholesky factors of Σ, k·d².
    pub chol: Vec<f64>,
    pub log_det: Vec<f64>,
    /// k·M action counts (Eq. 20).
    pub counts: Vec<f64>,
    /// k·M action probabilities ρ.
    pub rho: Vec<f64>,
    /// Stepwise sufficient statistics (divided by `stat_scale`).
    pub s0: Vec<f64>,
    pub s1: Vec<f64>,
    pub s2: Vec<f64>,
    pub stat_scale: f64,
}

impl Mixture {
    /// The learned state (see [`MixtureState`]).
    pub fn state(&self) -> MixtureState {
        MixtureState {
            k: self.k,
            pi: self.pi.clone(),
            mu: self.mu.clone(),
            sigma: self.sigma.clone(),
            chol: self.chol.clone(),
            log_det: self.log_det.clone(),
            counts: self.counts.clone(),
            rho: self.rho.clone(),
            s0: self.s0.clone(),
            s1: self.s1.clone(),
            s2: self.s2.clone(),
            stat_scale: self.stat_scale,
        }
    }

    /// Rebuilds a mixture from `cfg` and a saved state. Every vector must have
    /// the length `k`, `d` and `M` imply and hold finite numbers; the error
    /// names the field, what was found and what is expected.
    pub fn from_state(cfg: MixtureConfig, state: MixtureState) -> Result<Self, ParamError> {
        let mut mix = Mixture::new(cfg)?;
        let (k, d, m) = (state.k, mix.cfg.dim, mix.cfg.num_actions);
        let fields: [(&str, &Vec<f64>, usize); 11] = [
            ("pi", &state.pi, k),
            ("mu", &state.mu, k * d),
            ("sigma", &state.sigma, k * d * d),
            ("chol", &state.chol, k * d * d),
            ("log_det", &state.log_det, k),
            ("counts", &state.counts, k * m),
            ("rho", &state.rho, k * m),
            ("s0", &state.s0, k),
            ("s1", &state.s1, k * d),
            ("s2", &state.s2, k * d * d),
            ("stat_scale", &vec![state.stat_scale], 1),
        ];
        for (name, v, len) in fields {
            if v.len() != len {
                return Err(ParamError::new(
                    name,
                    format!("{} numbers", v.len()),
                    format!("{len} numbers (k = {k} clusters, d = {d}, M = {m})"),
                ));
            }
            if let Some(x) = v.iter().find(|x| !x.is_finite()) {
                return Err(ParamError::new(name, x, "finite numbers"));
            }
        }
        for j in 0..k {
            for p in 0..d {
                let l = state.chol[j * d * d + p * d + p];
                if l <= 0.0 {
                    return Err(ParamError::new(
                        "chol",
                        format!("diagonal {l} in cluster {j}"),
                        "positive diagonals (a Cholesky factor)",
                    ));
                }
            }
        }
        check_meaning(&state, d)?;
        mix.k = k;
        mix.pi = state.pi;
        mix.mu = state.mu;
        mix.sigma = state.sigma;
        mix.chol = state.chol;
        mix.log_det = state.log_det;
        mix.counts = state.counts;
        mix.rho = state.rho;
        mix.s0 = state.s0;
        mix.s1 = state.s1;
        mix.s2 = state.s2;
        mix.stat_scale = state.stat_scale;
        Ok(mix)
    }
}

/// Checks what a saved mixture's numbers mean, beyond their count and finiteness:
/// π on the simplex, each Σ symmetric positive definite with the stored Cholesky
/// factor and log-determinant its own, counts ≥ 0 and ρ in [0, 1].
fn check_meaning(state: &MixtureState, d: usize) -> Result<(), ParamError> {
    let k = state.k;
    if k > 0 {
        if let Some((j, p)) = state.pi.iter().enumerate().find(|(_, p)| **p < 0.0) {
            return Err(ParamError::new(
                "pi",
                format!("{p} for cluster {j}"),
                "mixing weights >= 0 that sum to 1",
            ));
        }
        let sum: f64 = state.pi.iter().sum();
        if (sum - 1.0).abs() > 1e-6 {
            return Err(ParamError::new(
                "pi",
                format!("weights summing to {sum:.9}"),
                "mixing weights >= 0 that sum to 1",
            ));
        }
    }
    if let Some(x) = state.counts.iter().find(|x| **x < 0.0) {
        return Err(ParamError::new("counts", x, "numbers >= 0 (action counts)"));
    }
    if let Some(x) = state.rho.iter().find(|x| !(0.0..=1.0).contains(*x)) {
        return Err(ParamError::new("rho", x, "probabilities in [0, 1]"));
    }
    let mut l = vec![0.0; d * d];
    for j in 0..k {
        let sg = &state.sigma[j * d * d..(j + 1) * d * d];
        let scale = (0..d).map(|p| sg[p * d + p].abs()).fold(0.0, f64::max);
        for p in 0..d {
            for q in 0..p {
                if (sg[p * d + q] - sg[q * d + p]).abs() > 1e-9 * scale {
                    return Err(ParamError::new(
                        "sigma",
                        format!("cluster {j}: entries ({p},{q}) and ({q},{p}) differ"),
                        "symmetric positive-definite covariances",
                    ));
                }
            }
        }
        // Cholesky of Σ_j: a pivot <= 0 means Σ_j is not positive definite.
        let mut log_det = 0.0;
        for p in 0..d {
            for q in 0..=p {
                let mut acc = sg[p * d + q];
                for r in 0..q {
                    acc -= l[p * d + r] * l[q * d + r];
                }
                if p == q {
                    if !(acc > 0.0) {
                        return Err(ParamError::new(
                            "sigma",
                            format!("cluster {j}: not positive definite (pivot {acc} at {p})"),
                            "symmetric positive-definite covariances",
                        ));
                    }
                    l[p * d + p] = acc.sqrt();
                    log_det += acc.ln();
                } else {
                    l[p * d + q] = acc / l[q * d + q];
                }
            }
            for q in p + 1..d {
                l[p * d + q] = 0.0;
            }
        }
        let stored = &state.chol[j * d * d..(j + 1) * d * d];
        let lmax = l.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if l.iter()
            .zip(stored)
            .any(|(a, b)| (a - b).abs() > 1e-9 * lmax)
        {
            return Err(ParamError::new(
                "chol",
                format!("cluster {j}: not the Cholesky factor of its sigma"),
                "the lower Cholesky factor of sigma",
            ));
        }
        if (state.log_det[j] - log_det).abs() > 1e-9 * (1.0 + log_det.abs()) {
            return Err(ParamError::new(
                "log_det",
                format!("{} for cluster {j}", state.log_det[j]),
                format!("ln det sigma = {log_det}"),
            ));
        }
    }
    Ok(())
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

    fn cfg(dim: usize, m: usize) -> MixtureConfig {
        MixtureConfig {
            dim,
            num_actions: m,
            k_min: 0.7,
            xi: 0.9,
            pseudo_count: 1.0,
            sigma0: vec![0.01; dim],
            floor: vec![0.01; dim],
            max_clusters: None,
            update: UpdateMode::Winner,
            soft_threshold: 1e-3,
            estep_uses_pi: false,
        }
    }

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
    fn floor_clips_in_loewner_order() {
        let mut mix = Mixture::new(cfg(2, 2)).unwrap();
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

    #[test]
    fn invalid_config_names_the_field() {
        let mut c = cfg(2, 4);
        c.xi = 0.1;
        assert_eq!(Mixture::new(c).unwrap_err().field, "xi");
        let mut c = cfg(2, 4);
        c.floor = vec![0.01];
        assert_eq!(Mixture::new(c).unwrap_err().field, "floor");
        let mut c = cfg(2, 4);
        c.k_min = 1.5;
        assert_eq!(Mixture::new(c).unwrap_err().field, "k_min");
    }
}
