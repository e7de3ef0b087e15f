//! On-line EM over state-action pairs (Eqs. 11–20, `docs/method.md` §1–2).
//!
//! Each cluster is a Gaussian over the state times a multinomial over the
//! action (Eq. 12). A sample is assigned by the E-step (Eq. 14, in log space,
//! without π by default), the winner is the largest posterior (Eq. 15), and a
//! new cluster is created when the winner's kernel (Eq. 16) falls below `K_min`;
//! otherwise the winner is moved by the λ-weighted updates (Eqs. 17–20, read as
//! an exponentially weighted mean and covariance, `docs/method.md` §2.4). Every
//! covariance is kept at or above a floor in Loewner order, which sets the
//! cluster size (the math is in [`super::gauss`]).
//!
//! The E-step either scans every cluster ([`Search::FullScan`]) or visits the
//! clusters a spatial index ([`super::index`]) finds near the sample
//! ([`Search::Index`], `docs/method.md` §2.6): the winner and the creation test
//! are exact, the posteriors of the clusters it skips (below a documented
//! threshold) are 0.
//!
//! [`Mixture::observe`] reports the winner, whether it was created, and which
//! clusters changed their (μ, Σ, ρ) — the evaluation uses that to update the
//! kernel design matrix incrementally.

use super::gauss::{self, FloorScratch, MAX_DIM};
use super::index::GridIndex;
use crate::params::ParamError;

mod estep;
mod state;
pub use state::MixtureState;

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

/// How the E-step and the readouts on values find the clusters near a state
/// (`docs/method.md` §2.6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Search {
    /// Every cluster, in index order: the posteriors of Eq. 14 over all of them.
    /// Eq. 24's solvers use it (their numbers are those of the full scan).
    FullScan,
    /// A grid over the floor-whitened centres: the winner and the creation test
    /// are those of the full scan; clusters whose kernels are provably below
    /// [`INDEX_TOLERANCE`](crate::cluster::index::INDEX_TOLERANCE)` / k` (relative to the winner's) are skipped. An
    /// option of the values solver (`search = "index"`): at the few hundred
    /// clusters of the figures it is no faster than the full scan.
    Index,
}

/// The parameters of a mixture as given (unchecked); [`MixtureParams::check`]
/// turns them into a [`MixtureConfig`].
#[derive(Debug, Clone, PartialEq)]
pub struct MixtureParams {
    /// State dimension d (1 to [`MAX_DIM`] = 16).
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
    /// Full scan or spatial index.
    pub search: Search,
}

impl MixtureParams {
    /// The spec's defaults for a `dim`-dimensional state and `num_actions` actions
    /// with `Σ₀ = floor` (diagonal variances), the full scan.
    pub fn new(dim: usize, num_actions: usize, floor: Vec<f64>) -> Self {
        MixtureParams {
            dim,
            num_actions,
            k_min: 0.7,
            xi: 0.9,
            pseudo_count: 1.0,
            sigma0: floor.clone(),
            floor,
            max_clusters: None,
            update: UpdateMode::Winner,
            soft_threshold: 1e-3,
            estep_uses_pi: false,
            search: Search::FullScan,
        }
    }

    /// Validates the parameters (field names as in `OnlineEmParams`).
    pub fn check(self) -> Result<MixtureConfig, ParamError> {
        if self.dim == 0 || self.dim > MAX_DIM {
            return Err(ParamError::new(
                "dim",
                format!("{} state dimensions", self.dim),
                format!("1 to {MAX_DIM} state dimensions"),
            ));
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
        Ok(MixtureConfig(self))
    }
}

/// Checked parameters of the mixture (built by [`MixtureParams::check`]).
#[derive(Debug, Clone, PartialEq)]
pub struct MixtureConfig(MixtureParams);

impl MixtureConfig {
    /// The parameters as checked.
    pub fn params(&self) -> &MixtureParams {
        &self.0
    }
    /// State dimension d.
    pub fn dim(&self) -> usize {
        self.0.dim
    }
    /// Number of actions M.
    pub fn num_actions(&self) -> usize {
        self.0.num_actions
    }
    pub fn k_min(&self) -> f64 {
        self.0.k_min
    }
    pub fn xi(&self) -> f64 {
        self.0.xi
    }
    pub fn pseudo_count(&self) -> f64 {
        self.0.pseudo_count
    }
    pub fn sigma0(&self) -> &[f64] {
        &self.0.sigma0
    }
    pub fn floor(&self) -> &[f64] {
        &self.0.floor
    }
    pub fn max_clusters(&self) -> Option<usize> {
        self.0.max_clusters
    }
    pub fn update(&self) -> UpdateMode {
        self.0.update
    }
    pub fn soft_threshold(&self) -> f64 {
        self.0.soft_threshold
    }
    pub fn estep_uses_pi(&self) -> bool {
        self.0.estep_uses_pi
    }
    pub fn search(&self) -> Search {
        self.0.search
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

/// `π_j` is stored as `pi[j] · pi_scale` with the index; below this the scale is
/// folded back into the weights.
const MIN_PI_SCALE: f64 = 1e-150;

/// Added to the first radius of an indexed E-step, in units of the squared
/// whitened distance, so that one pass usually suffices: it covers a winner
/// at squared distance ~1 with `ρ_{j,a}` down to ~e^{-3.5}.
const FIRST_PASS_MARGIN: f64 = 8.0;

/// The squared distances of one query state to every cluster (see
/// [`Mixture::prepare_query`]).
#[derive(Debug, Clone, Default)]
struct QueryCache {
    valid: bool,
    s: Vec<f64>,
    d2: Vec<f64>,
}

/// The on-line mixture of Gaussian × multinomial clusters.
#[derive(Debug, Clone)]
pub struct Mixture {
    cfg: MixtureConfig,
    k: usize,
    /// With the index, `π_j = pi[j] · pi_scale`; with the full scan `pi_scale = 1`.
    pi: Vec<f64>,
    pi_scale: f64,
    mu: Vec<f64>,
    sigma: Vec<f64>,
    chol: Vec<f64>,
    log_det: Vec<f64>,
    counts: Vec<f64>,
    rho: Vec<f64>,
    /// `ln ρ_{j,a}`, kept with ρ (the E-step's term, one `ln` per change instead
    /// of one per cluster and sample).
    log_rho: Vec<f64>,
    /// The squared distances of the last prepared query state to every cluster
    /// ([`Mixture::prepare_query`]), so that the readout that chooses the action
    /// and the E-step of the same state compute them once; valid until the
    /// clusters move (the next [`Mixture::observe`]).
    query: QueryCache,
    // stepwise statistics, stored divided by `stat_scale`
    s0: Vec<f64>,
    s1: Vec<f64>,
    s2: Vec<f64>,
    stat_scale: f64,
    index: Option<GridIndex>,
    /// `Σ_p ln f_p`, the smallest `ln det Σ_j` the floor allows.
    log_det_floor: f64,
    // scratch
    logp: Vec<f64>,
    z: Vec<f64>,
    /// With the index: the clusters whose entry of `z` may be nonzero (in the
    /// order visited), or `None` after a full scan (every entry).
    support: Option<Vec<usize>>,
    /// The winner of the last E-step.
    estep_winner: usize,
    cand: Vec<(usize, f64)>,
    changed: Vec<usize>,
    tmp_d: Vec<f64>,
    floor_scratch: FloorScratch,
    tmp_new: Vec<f64>,
    inv_sqrt_floor: Vec<f64>,
}

impl Mixture {
    /// An empty mixture; the first sample creates cluster 0 with `Σ₀`.
    pub fn new(cfg: MixtureConfig) -> Self {
        let d = cfg.dim();
        let inv_sqrt_floor: Vec<f64> = cfg.floor().iter().map(|f| 1.0 / f.sqrt()).collect();
        Mixture {
            k: 0,
            pi: Vec::new(),
            pi_scale: 1.0,
            mu: Vec::new(),
            sigma: Vec::new(),
            chol: Vec::new(),
            log_det: Vec::new(),
            counts: Vec::new(),
            rho: Vec::new(),
            log_rho: Vec::new(),
            query: QueryCache::default(),
            s0: Vec::new(),
            s1: Vec::new(),
            s2: Vec::new(),
            stat_scale: 1.0,
            index: (cfg.search() == Search::Index).then(|| GridIndex::new(&inv_sqrt_floor)),
            log_det_floor: cfg.floor().iter().map(|f| f.ln()).sum(),
            logp: Vec::new(),
            z: Vec::new(),
            support: None,
            estep_winner: 0,
            cand: Vec::new(),
            changed: Vec::new(),
            tmp_d: vec![0.0; d],
            floor_scratch: FloorScratch::new(d),
            tmp_new: Vec::with_capacity(d * d),
            inv_sqrt_floor,
            cfg,
        }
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
        self.cfg.dim()
    }
    pub fn num_actions(&self) -> usize {
        self.cfg.num_actions()
    }
    /// The mixing weights π (Eq. 17).
    pub fn pi(&self) -> Vec<f64> {
        if self.pi_scale == 1.0 {
            return self.pi.clone();
        }
        self.pi.iter().map(|p| p * self.pi_scale).collect()
    }
    /// The search in use.
    pub fn search(&self) -> Search {
        if self.index.is_some() {
            Search::Index
        } else {
            Search::FullScan
        }
    }
    /// Switches between the full scan and the index (e.g. to compare them on one
    /// state); the clusters are unchanged.
    pub fn set_search(&mut self, search: Search) {
        if search == self.search() {
            return;
        }
        self.fold_pi_scale();
        self.support = None;
        self.index = match search {
            Search::FullScan => None,
            Search::Index => Some(self.build_index()),
        };
    }
    fn build_index(&self) -> GridIndex {
        let mut idx = GridIndex::new(&self.inv_sqrt_floor);
        for j in 0..self.k {
            idx.push(self.mu(j), self.spectral(j));
        }
        idx
    }
    fn spectral(&self, j: usize) -> f64 {
        gauss::whitened_spectral_bound(self.sigma(j), &self.inv_sqrt_floor)
    }
    fn fold_pi_scale(&mut self) {
        if self.pi_scale != 1.0 {
            let c = self.pi_scale;
            self.pi.iter_mut().for_each(|p| *p *= c);
            self.pi_scale = 1.0;
        }
    }
    pub fn mu(&self, j: usize) -> &[f64] {
        let d = self.cfg.dim();
        &self.mu[j * d..(j + 1) * d]
    }
    /// Row-major d×d covariance of cluster j.
    pub fn sigma(&self, j: usize) -> &[f64] {
        let dd = self.cfg.dim() * self.cfg.dim();
        &self.sigma[j * dd..(j + 1) * dd]
    }
    pub fn rho(&self, j: usize) -> &[f64] {
        let m = self.cfg.num_actions();
        &self.rho[j * m..(j + 1) * m]
    }
    pub fn counts(&self, j: usize) -> &[f64] {
        let m = self.cfg.num_actions();
        &self.counts[j * m..(j + 1) * m]
    }
    /// The posteriors z of the last sample (Eq. 14), over the clusters that
    /// existed before it (0 for the clusters the index skipped).
    pub fn posteriors(&self) -> &[f64] {
        &self.z
    }
    /// Clusters whose μ, Σ or ρ changed with the last sample (the new cluster included).
    pub fn changed(&self) -> &[usize] {
        &self.changed
    }
    pub fn cluster(&self, j: usize) -> ClusterView {
        ClusterView {
            pi: self.pi[j] * self.pi_scale,
            mu: self.mu(j).to_vec(),
            sigma: self.sigma(j).to_vec(),
            rho: self.rho(j).to_vec(),
            counts: self.counts(j).to_vec(),
        }
    }

    /// Squared Mahalanobis distance `(s−μ_j)ᵀ Σ_j⁻¹ (s−μ_j)`, via the Cholesky factor.
    #[inline]
    pub fn mahalanobis(&self, s: &[f64], j: usize) -> f64 {
        let d = self.cfg.dim();
        gauss::mahalanobis(
            s,
            &self.mu[j * d..(j + 1) * d],
            &self.chol[j * d * d..(j + 1) * d * d],
        )
    }

    /// The state part of the kernel, `exp(−½ (s−μ_j)ᵀ Σ_j⁻¹ (s−μ_j))`.
    #[inline]
    pub fn gauss_kernel(&self, s: &[f64], j: usize) -> f64 {
        gauss::exp_kernel(-0.5 * self.mahalanobis(s, j))
    }

    /// Computes the squared distances of `s` to every cluster and keeps them for
    /// the readouts and the E-step of the same state until the clusters move
    /// (the full scan only: with the index each query visits its own clusters,
    /// and nothing is kept). The results are bit for bit those without it.
    pub fn prepare_query(&mut self, s: &[f64]) {
        if self.index.is_some() {
            self.query.valid = false;
            return;
        }
        let mut q = std::mem::take(&mut self.query);
        q.s.clear();
        q.s.extend_from_slice(s);
        q.d2.clear();
        q.d2.extend((0..self.k).map(|j| self.mahalanobis(s, j)));
        q.valid = true;
        self.query = q;
    }

    /// The squared distances of `s` to every cluster if [`Mixture::prepare_query`]
    /// computed them for this state and the clusters have not moved since.
    #[inline]
    pub fn cached_distances(&self, s: &[f64]) -> Option<&[f64]> {
        let q = &self.query;
        (q.valid && q.d2.len() == self.k && q.s == s).then_some(&q.d2[..])
    }

    /// Eq. 16: `K(x, j) = exp(−½ (s−μ_j)ᵀ Σ_j⁻¹ (s−μ_j)) · ρ_{j,a}`, also the basis φ_j(s, a).
    #[inline]
    pub fn kernel(&self, s: &[f64], a: usize, j: usize) -> f64 {
        self.gauss_kernel(s, j) * self.rho[j * self.cfg.num_actions() + a]
    }

    /// Eq. 23: `[Φ]_{j j'} = exp(−½ (μ_j−μ_j')ᵀ Σ_j'⁻¹ (μ_j−μ_j')) · ρ_jᵀ ρ_j'`.
    #[inline]
    pub fn phi_entry(&self, j: usize, jp: usize) -> f64 {
        let m = self.cfg.num_actions();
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
        -0.5 * (self.mahalanobis(s, j) + self.log_det[j] + self.cfg.dim() as f64 * LN_2PI)
    }

    /// One step of on-line clustering (`docs/method.md` §2) for the sample `(s, a)`
    /// with step size `lambda`. `s` must be finite and have `dim` entries and
    /// `a < num_actions` (the agent checks both).
    pub fn observe(&mut self, s: &[f64], a: usize, lambda: f64) -> ClusterStep {
        debug_assert_eq!(s.len(), self.cfg.dim());
        debug_assert!(a < self.cfg.num_actions());
        self.changed.clear();
        if self.k == 0 {
            self.query.valid = false;
            let d = self.cfg.dim();
            let mut sig = vec![0.0; d * d];
            for (i, v) in self.cfg.sigma0().iter().enumerate() {
                sig[i * d + i] = *v;
            }
            self.z.clear();
            self.support = None;
            self.push_cluster(s, a, &sig, 1.0);
            self.pi[0] = 1.0;
            self.pi_scale = 1.0;
            self.changed.push(0);
            return ClusterStep {
                winner: 0,
                created: true,
            };
        }
        let k = self.k;
        let step = self.assign(s, a);
        // everything below moves the clusters
        self.query.valid = false;
        if step.created {
            // Σ = ½ Σ_{j*} of the E-step's winner (`assign` reports the new index)
            let winner = self.estep_winner;
            let dd = self.cfg.dim() * self.cfg.dim();
            let mut sig = std::mem::take(&mut self.tmp_new);
            sig.clear();
            sig.extend(
                self.sigma[winner * dd..(winner + 1) * dd]
                    .iter()
                    .map(|v| 0.5 * v),
            );
            // weights: the new one starts at λ, then renormalise
            let total = 1.0 + lambda;
            if self.index.is_some() {
                self.pi_scale /= total;
                let w = (lambda / total) / self.pi_scale;
                self.push_cluster(s, a, &sig, w);
                if self.pi_scale < MIN_PI_SCALE {
                    self.fold_pi_scale();
                }
            } else {
                self.pi.iter_mut().for_each(|p| *p /= total);
                self.push_cluster(s, a, &sig, lambda / total);
            }
            self.tmp_new = sig;
            self.changed.push(k);
            return step;
        }
        let winner = step.winner;
        // M-step (Eqs. 17–20).
        self.update_pi(lambda);
        match self.cfg.update() {
            UpdateMode::Winner => {
                self.update_cluster(winner, s, a, lambda * self.z[winner], self.z[winner]);
                self.changed.push(winner);
            }
            UpdateMode::Soft => {
                let thr = self.cfg.soft_threshold();
                for j in self.above_threshold(winner, thr) {
                    let zj = self.z[j];
                    self.update_cluster(j, s, a, lambda * zj, zj);
                    self.changed.push(j);
                }
            }
            UpdateMode::Stepwise => {
                self.stepwise(s, a, lambda, winner);
            }
        }
        step
    }

    /// The clusters the soft and stepwise modes update: the winner and every
    /// cluster with `z_j > thr`, in index order.
    fn above_threshold(&self, winner: usize, thr: f64) -> Vec<usize> {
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
    fn update_pi(&mut self, lambda: f64) {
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

    fn push_cluster(&mut self, s: &[f64], a: usize, sigma: &[f64], weight: f64) {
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
    fn update_cluster(&mut self, j: usize, s: &[f64], a: usize, eta: f64, zj: f64) {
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
    fn stepwise(&mut self, s: &[f64], a: usize, lambda: f64, winner: usize) {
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
    fn floor_and_factor(&mut self, j: usize) {
        let dd = self.cfg.dim() * self.cfg.dim();
        let off = j * dd;
        self.log_det[j] = gauss::floor_and_factor(
            &mut self.sigma[off..off + dd],
            &mut self.chol[off..off + dd],
            &self.cfg.0.floor,
            &self.inv_sqrt_floor,
            &mut self.floor_scratch,
        );
    }
}

#[cfg(test)]
mod tests {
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

    #[test]
    fn invalid_config_names_the_field() {
        let p = || MixtureParams::new(2, 4, vec![0.01; 2]);
        let mut c = p();
        c.xi = 0.1;
        assert_eq!(c.check().unwrap_err().field, "xi");
        let mut c = p();
        c.floor = vec![0.01];
        assert_eq!(c.check().unwrap_err().field, "floor");
        let mut c = p();
        c.k_min = 1.5;
        assert_eq!(c.check().unwrap_err().field, "k_min");
        let e = MixtureParams::new(17, 4, vec![0.01; 17])
            .check()
            .unwrap_err();
        assert_eq!(e.field, "dim");
        assert!(e.allowed.contains("1 to 16"), "{e}");
    }
}
