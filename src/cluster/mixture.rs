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
//!
//! The parts: `config` holds the parameters, `estep` the E-step and the
//! kernels, `mstep` the updates and the floor, `state` saving and restoring.

use super::gauss::{self, FloorScratch};
use super::index::GridIndex;

mod config;
mod estep;
mod mstep;
mod state;
pub use config::{MixtureConfig, MixtureParams, Search, UpdateMode};
pub use state::MixtureState;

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
    /// The kernel cut of the index's queries, when the index is in use.
    pub fn kernel_cut(&self) -> Option<f64> {
        self.cfg.kernel_cut().filter(|_| self.index.is_some())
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
}
