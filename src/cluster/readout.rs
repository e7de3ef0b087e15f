//! Readouts: Q(s, a) from the clusters (`docs/method.md` §4, §4.3).
//!
//! Eq. 25 reads Q through the kernels and the weights of Eq. 24; the readouts on
//! the clusters' values (normalised, optimistic) read it from `v`. The trained
//! agent and a loaded saved policy call the same functions, so their Q values
//! agree exactly.

use super::index::INDEX_TOLERANCE;
use super::mixture::Mixture;
use serde::{Deserialize, Serialize};

/// How Q(s, a) is read out of the clusters (`docs/method.md` §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Readout {
    /// Eq. 25: `Q(s, a) = Σ_j K_j(s, a) w_j` (default; ≈ 0 far from every cluster).
    Kernel,
    /// `Q(s, a) = Σ_j K_j(s, a) v_j / Σ_j K_j(s, a)`: a kernel-weighted average
    /// of the clusters' values (`v` of Eq. 21, or `(Φw)_j` with Eq. 24's solvers),
    /// so Q stays within their range (0 where every kernel vanishes).
    Normalised,
    /// Optimism where the model knows too little, decided per action at the query
    /// state (after Fitted R-MAX, Jong & Stone 2007): with the known-ness
    /// `W_a(s) = Σ_j g_j(s) min(n_{j,a}, m)` (state kernels times the clusters'
    /// action counts of Eq. 20, each saturating at m), `Q(s, a) = (Σ_j g_j(s)
    /// min(n_{j,a}, m) v_j + max(0, m − W_a) V_opt) / max(W_a, m)`, `m = known_count`,
    /// `V_opt = optimistic_value`. Known
    /// actions (`W_a ≥ m`) read the count-weighted average of the values; an
    /// action tried little near s reads closer to `V_opt`.
    Optimistic,
}

/// How the readout turns cluster values into Q (checked), each variant with the
/// fields it reads.
///
/// Built by the online-EM parameters' check
/// ([`OnlineEmParams::check`](crate::agent::online_em::OnlineEmParams::check)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReadoutConfig {
    /// Eq. 25 on the weights of Eq. 24.
    Kernel,
    /// The kernel-weighted average of the clusters' values.
    Normalised,
    /// Optimism where the model knows too little.
    Optimistic(Optimism),
}

/// The optimistic readout's `m` and `V_opt` (checked: `m > 0`, `V_opt` finite).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Optimism {
    known_count: f64,
    optimistic_value: f64,
}

impl Optimism {
    /// The caller has checked `known_count > 0` and `optimistic_value` finite.
    pub(crate) fn new(known_count: f64, optimistic_value: f64) -> Self {
        Optimism {
            known_count,
            optimistic_value,
        }
    }
    /// `m`: the known-ness at which an action counts as known.
    pub fn known_count(&self) -> f64 {
        self.known_count
    }
    /// `V_opt`: the value of an unknown action.
    pub fn optimistic_value(&self) -> f64 {
        self.optimistic_value
    }
}

impl ReadoutConfig {
    /// Which readout this is.
    pub fn readout(&self) -> Readout {
        match self {
            ReadoutConfig::Kernel => Readout::Kernel,
            ReadoutConfig::Normalised => Readout::Normalised,
            ReadoutConfig::Optimistic(_) => Readout::Optimistic,
        }
    }
}

/// Eq. 25 over a mixture and weights: `out[a] = Σ_j exp(−½ (s−μ_j)ᵀΣ_j⁻¹(s−μ_j)) ρ_{j,a} w_j`
/// for `a < min(num_actions, out.len())`. The trained agent and a loaded
/// [`SavedPolicy`](crate::agent::saved::SavedPolicy) both call this, so their Q values agree exactly.
pub fn cluster_q(mix: &Mixture, w: &[f64], num_actions: usize, s: &[f64], out: &mut [f64]) {
    out.iter_mut().for_each(|x| *x = 0.0);
    let m = num_actions.min(out.len());
    let d2 = mix.cached_distances(s);
    for (j, &wj) in w.iter().enumerate().take(mix.len()) {
        if wj == 0.0 {
            continue;
        }
        let g = match d2 {
            // `gauss_kernel` from the prepared distances (the same numbers)
            Some(d2) => super::gauss::exp_kernel(-0.5 * d2[j]) * wj,
            None => mix.gauss_kernel(s, j) * wj,
        };
        if g == 0.0 {
            continue;
        }
        let rho = mix.rho(j);
        for a in 0..m {
            out[a] += g * rho[a];
        }
    }
}

/// The normalised readout (`docs/method.md` §4): `out[a] = Σ_j K_j c_j / Σ_j K_j` with
/// `K_j = exp(−½ (s−μ_j)ᵀΣ_j⁻¹(s−μ_j)) ρ_{j,a}` and `c_j = (Φw)_j`; 0 where every
/// `K_j` vanishes. Shared with [`SavedPolicy`](crate::agent::saved::SavedPolicy).
///
/// With the mixture's index (`docs/method.md` §2.6) the clusters skipped have
/// `Σ_skipped g_j ≤ INDEX_TOLERANCE · min_a Σ_j K_j` (the radius is enlarged
/// once if needed, else the full scan), so `|Q − Q_full| ≤ 2 · INDEX_TOLERANCE ·
/// max_j |c_j|`. With a kernel cut κ the kernels below κ count as 0
/// ([`Mixture::for_each_kernel`]).
pub fn cluster_q_normalised(
    mix: &Mixture,
    c: &[f64],
    num_actions: usize,
    s: &[f64],
    out: &mut [f64],
) {
    let m = num_actions.min(out.len()).min(MAX_READOUT_ACTIONS);
    let mut den = [0.0f64; MAX_READOUT_ACTIONS];
    let mut g_out = INDEX_TOLERANCE / mix.len().max(1) as f64;
    for _pass in 0..3 {
        out.iter_mut().for_each(|x| *x = 0.0);
        den[..m].iter_mut().for_each(|x| *x = 0.0);
        let skipped = mix.for_each_kernel(s, g_out, |j, g| {
            let Some(&cj) = c.get(j) else { return };
            let rho = mix.rho(j);
            for a in 0..m {
                let k = g * rho[a];
                out[a] += k * cj;
                den[a] += k;
            }
        });
        if skipped == 0 {
            break;
        }
        let min_den = den[..m].iter().cloned().fold(f64::INFINITY, f64::min);
        if skipped as f64 * g_out <= INDEX_TOLERANCE * min_den {
            break;
        }
        // the radius the found kernel mass needs; none found: the full scan
        g_out = if min_den > 0.0 {
            INDEX_TOLERANCE * min_den / skipped as f64
        } else {
            0.0
        };
    }
    for a in 0..m {
        out[a] = if den[a] > 0.0 { out[a] / den[a] } else { 0.0 };
    }
}

/// The optimistic readout (`Readout::Optimistic`): with `c_{j,a} = g_j(s) min(n_{j,a}, m)`
/// and `W_a = Σ_j c_{j,a}`, `out[a] = (Σ_j c_{j,a} v_j + max(0, m − W_a) V_opt) / max(W_a, m)`;
/// `known[a] = W_a` when given. Shared with saved policies.
///
/// With the mixture's index (`docs/method.md` §2.6) the clusters skipped have
/// `g_j < INDEX_TOLERANCE / k` each, so their known-ness sums to less than
/// `INDEX_TOLERANCE · m` and `|Q − Q_full| ≤ 2 · INDEX_TOLERANCE · max(max_j |v_j|, |V_opt|)`,
/// `|W_a − W_a,full| ≤ INDEX_TOLERANCE · m`. With a kernel cut κ the kernels below
/// κ count as 0 ([`Mixture::for_each_kernel`]).
#[allow(clippy::too_many_arguments)]
pub fn cluster_q_optimistic(
    mix: &Mixture,
    v: &[f64],
    num_actions: usize,
    known_count: f64,
    optimistic_value: f64,
    s: &[f64],
    out: &mut [f64],
    known: Option<&mut [f64]>,
) {
    let m = num_actions.min(out.len()).min(MAX_READOUT_ACTIONS);
    let mut w = [0.0f64; MAX_READOUT_ACTIONS];
    out.iter_mut().for_each(|x| *x = 0.0);
    // the sums, with the action count a constant where it is small (the same
    // operations in the same order, unrolled)
    match m {
        1 => optimistic_sums::<1>(mix, v, known_count, s, out, &mut w),
        2 => optimistic_sums::<2>(mix, v, known_count, s, out, &mut w),
        3 => optimistic_sums::<3>(mix, v, known_count, s, out, &mut w),
        4 => optimistic_sums::<4>(mix, v, known_count, s, out, &mut w),
        5 => optimistic_sums::<5>(mix, v, known_count, s, out, &mut w),
        8 => optimistic_sums::<8>(mix, v, known_count, s, out, &mut w),
        _ => {
            let g_out = INDEX_TOLERANCE / mix.len().max(1) as f64;
            mix.for_each_kernel(s, g_out, |j, g| {
                let Some(&vj) = v.get(j) else { return };
                let n = mix.counts(j);
                for a in 0..m {
                    // a cluster's evidence saturates at m: one cluster visited
                    // thousands of times must not make the states far out in
                    // its tails known
                    let k = g * n[a].min(known_count);
                    out[a] += k * vj;
                    w[a] += k;
                }
            });
        }
    }
    for a in 0..m {
        let missing = (known_count - w[a]).max(0.0);
        out[a] = (out[a] + missing * optimistic_value) / w[a].max(known_count);
    }
    if let Some(kn) = known {
        let n = kn.len().min(m);
        kn[..n].copy_from_slice(&w[..n]);
    }
}

/// The optimistic readout's sums `out[a] = Σ_j c_{j,a} v_j`, `w[a] = Σ_j c_{j,a}`
/// for `M` actions (`out.len() ≥ M`, `w.len() ≥ M`).
#[inline]
fn optimistic_sums<const M: usize>(
    mix: &Mixture,
    v: &[f64],
    known_count: f64,
    s: &[f64],
    out: &mut [f64],
    w: &mut [f64],
) {
    let mut o = [0.0f64; M];
    let mut ws = [0.0f64; M];
    let g_out = INDEX_TOLERANCE / mix.len().max(1) as f64;
    mix.for_each_kernel(s, g_out, |j, g| {
        let Some(&vj) = v.get(j) else { return };
        let n: &[f64; M] = mix.counts(j).try_into().expect("M counts per cluster");
        for a in 0..M {
            // a cluster's evidence saturates at m: one cluster visited thousands
            // of times must not make the states far out in its tails known
            let k = g * n[a].min(known_count);
            o[a] += k * vj;
            ws[a] += k;
        }
    });
    out[..M].copy_from_slice(&o);
    w[..M].copy_from_slice(&ws);
}

/// Q(s, ·) by any readout: Eq. 25 on the weights `w`, or a readout on the
/// clusters' values `v`. `known` receives the optimistic readout's `W_a(s)`.
#[allow(clippy::too_many_arguments)]
pub fn cluster_readout(
    mix: &Mixture,
    w: &[f64],
    v: &[f64],
    cfg: &ReadoutConfig,
    num_actions: usize,
    s: &[f64],
    out: &mut [f64],
    known: Option<&mut [f64]>,
) {
    match cfg {
        ReadoutConfig::Kernel => cluster_q(mix, w, num_actions, s, out),
        ReadoutConfig::Normalised => cluster_q_normalised(mix, v, num_actions, s, out),
        ReadoutConfig::Optimistic(o) => cluster_q_optimistic(
            mix,
            v,
            num_actions,
            o.known_count,
            o.optimistic_value,
            s,
            out,
            known,
        ),
    }
}

/// Actions the normalised readout supports (its denominators live on the stack).
pub const MAX_READOUT_ACTIONS: usize = 64;
