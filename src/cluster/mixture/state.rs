//! Saving and restoring a [`Mixture`]: every stored number, checked on the way in.

use super::{Mixture, MixtureConfig};
use crate::params::ParamError;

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
            pi: self.pi(),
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
        let mut mix = Mixture::new(cfg);
        let (k, d, m) = (state.k, mix.cfg.dim(), mix.cfg.num_actions());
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
        mix.log_rho = state.rho.iter().map(|r| r.ln()).collect();
        mix.rho = state.rho;
        mix.s0 = state.s0;
        mix.s1 = state.s1;
        mix.s2 = state.s2;
        mix.stat_scale = state.stat_scale;
        mix.pi_scale = 1.0;
        if mix.index.is_some() {
            mix.index = Some(mix.build_index());
        }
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
    // The stepwise statistics: S0 is a sum of responsibilities, and the common scale
    // only ever shrinks from 1 (by 1 − λ, λ in [0, 1]) and is reset to 1 before it
    // underflows, so 1 / stat_scale is finite.
    if let Some(x) = state.s0.iter().find(|x| **x < 0.0) {
        return Err(ParamError::new(
            "s0",
            x,
            "numbers >= 0 (sums of responsibilities)",
        ));
    }
    if !(state.stat_scale > 0.0 && state.stat_scale <= 1.0) {
        return Err(ParamError::new(
            "stat_scale",
            state.stat_scale,
            "a number in (0, 1] (the statistics' common scale)",
        ));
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
