//! A mixture's parameters: as given ([`MixtureParams`], the spec's defaults), and
//! checked ([`MixtureConfig`], each bad value named by its field), with the update
//! modes and the search the E-step uses.

use crate::cluster::gauss::MAX_DIM;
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
    /// With the index: a kernel below this fraction of its peak counts as 0 (in the
    /// E-step, a likelihood below this fraction of the winner's), so a query visits
    /// only the ball where kernels reach it. `None` (default): the skipped clusters
    /// are bounded in sum by [`INDEX_TOLERANCE`](crate::cluster::index::INDEX_TOLERANCE).
    pub kernel_cut: Option<f64>,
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
            kernel_cut: None,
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
        if let Some(cut) = self.kernel_cut {
            if self.search != Search::Index {
                return Err(ParamError::new(
                    "kernel_cut",
                    cut,
                    "no kernel_cut with search = \"full-scan\" (it cuts the index's queries)",
                ));
            }
            if !(cut.is_finite() && cut > 0.0 && cut < 1.0) {
                return Err(ParamError::new("kernel_cut", cut, "a number in (0, 1)"));
            }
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
    /// The index's kernel cut, if any (see [`MixtureParams::kernel_cut`]).
    pub fn kernel_cut(&self) -> Option<f64> {
        self.0.kernel_cut
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let mut c = p();
        c.kernel_cut = Some(1e-3);
        assert_eq!(c.check().unwrap_err().field, "kernel_cut");
        let mut c = p();
        c.search = Search::Index;
        c.kernel_cut = Some(1.0);
        assert_eq!(c.clone().check().unwrap_err().field, "kernel_cut");
        c.kernel_cut = Some(1e-3);
        assert!(c.check().is_ok());
    }
}
