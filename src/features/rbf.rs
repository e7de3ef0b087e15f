//! Gaussian RBF grids over a box of states, replicated per action (the baselines' features).
//!
//! **Centres.** In grid mode (`counts`), dimension `d` has `c_d` centres placed on the
//! bounds' corners and evenly between: `low_d + i · spacing_d`, `i = 0..c_d`, with
//! `spacing_d = (high_d − low_d)/(c_d − 1)`; a single centre sits at the midpoint and its
//! spacing is the whole range. In explicit mode (`centres`), each dimension lists its centre
//! coordinates (strictly increasing) and `spacing_d = (last − first)/(c_d − 1)` (the mean
//! gap; 1 for a single centre). The kernels are the tensor product of the per-dimension
//! centres, indexed row-major (dimension 0 varies slowest).
//!
//! **Kernel.** `φ_k(s) = exp(−½ Σ_d ((s_d − c_{k,d}) / σ_d)²)` with `σ_d = width · spacing_d`.
//! The chain's "one RBF per state, width 1" is `centres = [[1, 2, …, N]]`, `width = 1`,
//! which gives exactly `exp(−(s − c)²/2)`.
//!
//! **Blocks.** `φ(s, a)` is zero except in block `a` (`a · block_len .. (a+1) · block_len`),
//! which holds the kernels and, with `bias`, a constant 1 as the block's last entry.
//!
//! **Sparsity.** [`RbfGrid::for_each_active`] visits exactly the entries with value
//! `≥ threshold` (the bias always). A kernel has value `≥ threshold` only within
//! `σ_d · √(2 ln(1/threshold))` of the state in every dimension: 4.29 σ for the default
//! `1e-4`, 5.26 σ for `1e-6`. In 2-d that is about `π (4.29 · width)²` ≈ 58 kernels per state
//! at width 1 (of 400 on a 20×20 grid); each dropped entry changes `φ` by less than the
//! threshold. `threshold = 0` keeps every kernel (the exact, dense map).

use crate::env::Bounds;
use crate::params::{check_positive, ParamError};
use serde::{Deserialize, Serialize};

/// The largest number of state dimensions a grid supports.
pub const MAX_DIM: usize = 8;

/// The most kernels (the product of the counts over the dimensions) a grid may have.
pub const MAX_KERNELS: usize = 100_000;

/// Parameters of an RBF grid (serde; validated by [`RbfGrid::new`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RbfGridParams {
    /// Centres per dimension: one value for every dimension, or one per dimension.
    /// Default (when neither this nor `centres` is given): 20 per dimension.
    #[serde(default)]
    pub counts: Option<Vec<usize>>,
    /// Explicit centre coordinates per dimension (strictly increasing), instead of `counts`.
    #[serde(default)]
    pub centres: Option<Vec<Vec<f64>>>,
    /// Kernel width σ in units of the grid spacing (per dimension).
    #[serde(default = "default_width")]
    pub width: f64,
    /// Append a constant-1 feature to every action block.
    #[serde(default)]
    pub bias: bool,
    /// Sparse output drops kernels whose value is below this (0 keeps all).
    #[serde(default = "default_threshold")]
    pub threshold: f64,
}

fn default_width() -> f64 {
    1.0
}
fn default_threshold() -> f64 {
    1e-4
}

impl Default for RbfGridParams {
    fn default() -> Self {
        RbfGridParams {
            counts: None,
            centres: None,
            width: default_width(),
            bias: false,
            threshold: default_threshold(),
        }
    }
}

impl RbfGridParams {
    /// A grid of `count` centres per dimension with the given width (spacing units).
    pub fn grid(count: usize, width: f64) -> Self {
        RbfGridParams {
            counts: Some(vec![count]),
            width,
            ..Default::default()
        }
    }
    /// Explicit centres in one dimension (e.g. the chain's states 1..N), width in spacing units.
    pub fn explicit_1d(centres: Vec<f64>, width: f64) -> Self {
        RbfGridParams {
            centres: Some(vec![centres]),
            width,
            ..Default::default()
        }
    }
}

/// A validated Gaussian RBF grid, replicated over `num_actions` blocks.
#[derive(Debug, Clone, PartialEq)]
pub struct RbfGrid {
    /// Centre coordinates per dimension (ascending).
    centres: Vec<Vec<f64>>,
    /// σ per dimension.
    sigma: Vec<f64>,
    /// `1/σ_d`.
    inv_sigma: Vec<f64>,
    /// Half-width of the support above the threshold, per dimension (∞ when threshold is 0).
    radius: Vec<f64>,
    /// Row-major strides of the kernel index.
    strides: Vec<usize>,
    num_kernels: usize,
    bias: bool,
    threshold: f64,
    num_actions: usize,
}

/// The most features (kernels × actions, + bias) of a learner that keeps dense
/// `n × n` matrices (LSTD, online LSPI): 4096 features take 128 MiB per matrix.
pub const MAX_DENSE_FEATURES: usize = 4096;

/// Refuses a grid too large for a learner with dense `n × n` matrices (the error
/// names `counts`/`centres`, found the features, allowed [`MAX_DENSE_FEATURES`]).
pub fn check_dense_features(grid: &RbfGrid) -> Result<(), ParamError> {
    let n = grid.num_features();
    if n <= MAX_DENSE_FEATURES {
        return Ok(());
    }
    Err(ParamError::new(
        "rbf.counts",
        format!(
            "{n} features ({} kernels x {} actions{})",
            grid.num_kernels(),
            grid.num_actions(),
            if grid.has_bias() { ", with bias" } else { "" }
        ),
        format!("at most {MAX_DENSE_FEATURES} features (this learner keeps dense n x n matrices)"),
    ))
}

/// Refuses a grid of more than [`MAX_KERNELS`] kernels (`per_dim` centres per dimension).
fn check_kernels(field: &str, per_dim: &[usize]) -> Result<(), ParamError> {
    let n = per_dim.iter().try_fold(1usize, |n, &c| n.checked_mul(c));
    match n {
        Some(n) if n <= MAX_KERNELS => Ok(()),
        _ => Err(ParamError::new(
            field,
            format!(
                "{per_dim:?} per dimension = {:e} kernels",
                per_dim.iter().map(|&c| c as f64).product::<f64>()
            ),
            format!(
                "at most {MAX_KERNELS} kernels (the product over the {} dimensions)",
                per_dim.len()
            ),
        )),
    }
}

impl RbfGrid {
    /// Validates `params` against the state `bounds` and builds the grid for `num_actions` blocks.
    pub fn new(
        params: &RbfGridParams,
        bounds: &Bounds,
        num_actions: usize,
    ) -> Result<RbfGrid, ParamError> {
        let dim = bounds.dim();
        if dim == 0 || dim > MAX_DIM {
            return Err(ParamError::new(
                "bounds",
                format!("{dim} dimensions"),
                format!("1 to {MAX_DIM} dimensions"),
            ));
        }
        if num_actions == 0 {
            return Err(ParamError::new("num_actions", 0, "an integer >= 1"));
        }
        check_positive("width", params.width)?;
        if !(params.threshold.is_finite() && params.threshold >= 0.0 && params.threshold < 1.0) {
            return Err(ParamError::new(
                "threshold",
                params.threshold,
                "a finite number in [0, 1)",
            ));
        }
        let centres: Vec<Vec<f64>> = match (&params.counts, &params.centres) {
            (Some(_), Some(_)) => {
                return Err(ParamError::new(
                    "centres",
                    "both counts and centres",
                    "either counts or centres, not both",
                ))
            }
            (_, Some(c)) => {
                if c.len() != dim {
                    return Err(ParamError::new(
                        "centres",
                        format!("{} dimensions", c.len()),
                        format!("one list of centres per state dimension ({dim})"),
                    ));
                }
                for (d, axis) in c.iter().enumerate() {
                    if axis.is_empty()
                        || axis.iter().any(|v| !v.is_finite())
                        || axis.windows(2).any(|w| w[1] <= w[0])
                    {
                        return Err(ParamError::new(
                            format!("centres[{d}]"),
                            format!("{axis:?}"),
                            "a non-empty, strictly increasing list of finite numbers",
                        ));
                    }
                }
                c.clone()
            }
            (counts, None) => {
                let counts = counts.clone().unwrap_or_else(|| vec![20]);
                let counts = match counts.len() {
                    1 => vec![counts[0]; dim],
                    n if n == dim => counts,
                    n => {
                        return Err(ParamError::new(
                            "counts",
                            format!("{n} values"),
                            format!("one value, or one per state dimension ({dim})"),
                        ))
                    }
                };
                if !counts.contains(&0) {
                    check_kernels("counts", &counts)?;
                }
                let mut out = Vec::with_capacity(dim);
                for d in 0..dim {
                    let (lo, hi) = (bounds.low[d], bounds.high[d]);
                    if !(lo.is_finite() && hi.is_finite() && hi > lo) {
                        return Err(ParamError::new(
                            format!("bounds[{d}]"),
                            format!("[{lo}, {hi}]"),
                            "finite bounds with high > low (a grid spans the bounds)",
                        ));
                    }
                    let c = counts[d];
                    if c == 0 {
                        return Err(ParamError::new(
                            format!("counts[{d}]"),
                            0,
                            "an integer >= 1",
                        ));
                    }
                    if c == 1 {
                        out.push(vec![0.5 * (lo + hi)]);
                    } else {
                        let h = (hi - lo) / (c - 1) as f64;
                        out.push(
                            (0..c)
                                .map(|i| if i + 1 == c { hi } else { lo + i as f64 * h })
                                .collect(),
                        );
                    }
                }
                out
            }
        };
        let per_dim: Vec<usize> = centres.iter().map(Vec::len).collect();
        check_kernels("centres", &per_dim)?;
        let mut sigma = Vec::with_capacity(dim);
        for (d, axis) in centres.iter().enumerate() {
            let spacing = if axis.len() >= 2 {
                (axis[axis.len() - 1] - axis[0]) / (axis.len() - 1) as f64
            } else if params.centres.is_some() {
                1.0
            } else {
                bounds.range(d)
            };
            sigma.push(params.width * spacing);
        }
        let reach = if params.threshold > 0.0 {
            (2.0 * (1.0 / params.threshold).ln()).sqrt()
        } else {
            f64::INFINITY
        };
        let radius: Vec<f64> = sigma.iter().map(|s| s * reach).collect();
        let mut strides = vec![1usize; dim];
        for d in (0..dim.saturating_sub(1)).rev() {
            strides[d] = strides[d + 1] * centres[d + 1].len();
        }
        let num_kernels = centres.iter().map(Vec::len).product::<usize>();
        Ok(RbfGrid {
            inv_sigma: sigma.iter().map(|s| 1.0 / s).collect(),
            sigma,
            radius,
            strides,
            num_kernels,
            bias: params.bias,
            threshold: params.threshold,
            num_actions,
            centres,
        })
    }

    /// State dimensions.
    pub fn dim(&self) -> usize {
        self.centres.len()
    }
    /// Kernels per block (without the bias).
    pub fn num_kernels(&self) -> usize {
        self.num_kernels
    }
    /// Entries per action block (kernels plus the bias, if any).
    pub fn block_len(&self) -> usize {
        self.num_kernels + usize::from(self.bias)
    }
    /// Number of action blocks.
    pub fn num_actions(&self) -> usize {
        self.num_actions
    }
    /// Total length of `φ(s, a)`: `num_actions · block_len`.
    pub fn num_features(&self) -> usize {
        self.num_actions * self.block_len()
    }
    /// σ per dimension.
    pub fn sigma(&self) -> &[f64] {
        &self.sigma
    }
    /// Centre coordinates per dimension.
    pub fn centres(&self) -> &[Vec<f64>] {
        &self.centres
    }
    /// The sparse threshold.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }
    /// Whether a bias entry ends each block.
    pub fn has_bias(&self) -> bool {
        self.bias
    }

    /// The centre of kernel `k` (row-major index), written to `out`.
    pub fn centre_of(&self, k: usize, out: &mut [f64]) {
        for d in 0..self.dim() {
            out[d] = self.centres[d][(k / self.strides[d]) % self.centres[d].len()];
        }
    }

    /// Calls `f(index, value)` for every entry of `φ(s, action)` with value `≥ threshold`
    /// (the bias always), indices in the full feature vector, in increasing order.
    /// Does not allocate. `s` must have `dim()` entries (checked by the callers).
    #[inline]
    pub fn for_each_active(&self, s: &[f64], action: usize, mut f: impl FnMut(usize, f64)) {
        debug_assert_eq!(s.len(), self.dim());
        debug_assert!(action < self.num_actions);
        let offset = action * self.block_len();
        let dim = self.dim();
        let mut lo = [0usize; MAX_DIM];
        let mut hi = [0usize; MAX_DIM];
        for d in 0..dim {
            let axis = &self.centres[d];
            let (a, b) = (s[d] - self.radius[d], s[d] + self.radius[d]);
            lo[d] = axis.partition_point(|c| *c < a);
            hi[d] = axis.partition_point(|c| *c <= b);
            if lo[d] >= hi[d] {
                if self.bias {
                    f(offset + self.num_kernels, 1.0);
                }
                return;
            }
        }
        // Lexicographic walk over the box of candidate centres, with partial products
        // per level; a subtree whose partial product is already below the threshold is
        // skipped (the remaining factors are ≤ 1).
        let mut idx = lo;
        let mut prod = [1.0f64; MAX_DIM + 1];
        let mut d = 0usize;
        loop {
            // Descend from level d with idx[d..] at their current values.
            let mut pruned = false;
            while d < dim {
                let z = (s[d] - self.centres[d][idx[d]]) * self.inv_sigma[d];
                prod[d + 1] = prod[d] * (-0.5 * z * z).exp();
                if prod[d + 1] < self.threshold {
                    pruned = true;
                    break;
                }
                d += 1;
            }
            if !pruned {
                let mut k = 0;
                for e in 0..dim {
                    k += idx[e] * self.strides[e];
                }
                f(offset + k, prod[dim]);
                d = dim - 1;
            }
            // Advance the multi-index at level d (carrying upwards).
            loop {
                idx[d] += 1;
                if idx[d] < hi[d] {
                    break;
                }
                idx[d] = lo[d];
                if d == 0 {
                    if self.bias {
                        f(offset + self.num_kernels, 1.0);
                    }
                    return;
                }
                d -= 1;
            }
        }
    }

    /// Writes the sparse `φ(s, action)` (entries `≥ threshold`) into `out`, reusing its buffers.
    pub fn eval_sparse(&self, s: &[f64], action: usize, out: &mut SparseVec) {
        out.clear();
        self.for_each_active(s, action, |i, v| out.push(i, v));
    }

    /// Writes the dense `φ(s, action)` (every kernel, no threshold) into `out`
    /// (length `num_features()`).
    pub fn eval_dense(&self, s: &[f64], action: usize, out: &mut [f64]) {
        assert_eq!(out.len(), self.num_features(), "eval_dense: output length");
        out.fill(0.0);
        let offset = action * self.block_len();
        for k in 0..self.num_kernels {
            let mut q = 0.0;
            for d in 0..self.dim() {
                let c = self.centres[d][(k / self.strides[d]) % self.centres[d].len()];
                let z = (s[d] - c) * self.inv_sigma[d];
                q += z * z;
            }
            out[offset + k] = (-0.5 * q).exp();
        }
        if self.bias {
            out[offset + self.num_kernels] = 1.0;
        }
    }
}

/// A sparse vector: parallel index and value lists (indices increasing when produced by
/// [`RbfGrid::eval_sparse`]). Buffers are reused across calls.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SparseVec {
    pub idx: Vec<usize>,
    pub val: Vec<f64>,
}

impl SparseVec {
    /// An empty vector with room for `cap` entries.
    pub fn with_capacity(cap: usize) -> Self {
        SparseVec {
            idx: Vec::with_capacity(cap),
            val: Vec::with_capacity(cap),
        }
    }
    pub fn clear(&mut self) {
        self.idx.clear();
        self.val.clear();
    }
    pub fn push(&mut self, i: usize, v: f64) {
        self.idx.push(i);
        self.val.push(v);
    }
    pub fn len(&self) -> usize {
        self.idx.len()
    }
    pub fn is_empty(&self) -> bool {
        self.idx.is_empty()
    }
    /// `Σ v_i x[i]`.
    #[inline]
    pub fn dot(&self, x: &[f64]) -> f64 {
        self.idx.iter().zip(&self.val).map(|(i, v)| v * x[*i]).sum()
    }
    pub fn iter(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.idx.iter().copied().zip(self.val.iter().copied())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_square() -> Bounds {
        Bounds::new(vec![0.0, 0.0], vec![1.0, 1.0])
    }

    #[test]
    fn grid_centres_sit_on_the_corners_and_evenly_between() {
        let g = RbfGrid::new(
            &RbfGridParams::grid(5, 1.0),
            &Bounds::new(vec![-1.2, -0.07], vec![0.6, 0.07]),
            3,
        )
        .unwrap();
        let want = [-1.2, -0.75, -0.3, 0.15, 0.6];
        assert!(
            g.centres()[0]
                .iter()
                .zip(want)
                .all(|(a, b)| (a - b).abs() < 1e-14),
            "{:?}",
            g.centres()[0]
        );
        assert_eq!(g.centres()[0][4], 0.6);
        assert_eq!(g.centres()[1].first(), Some(&-0.07));
        assert_eq!(g.centres()[1].last(), Some(&0.07));
        assert!((g.sigma()[0] - 0.45).abs() < 1e-15 && (g.sigma()[1] - 0.035).abs() < 1e-15);
        assert_eq!(
            (g.num_kernels(), g.block_len(), g.num_features()),
            (25, 25, 75)
        );
        let mut c = [0.0; 2];
        g.centre_of(7, &mut c); // row-major: (1, 2)
        assert_eq!(c, [g.centres()[0][1], g.centres()[1][2]]);
    }

    #[test]
    fn single_centre_sits_at_the_midpoint() {
        let g = RbfGrid::new(
            &RbfGridParams::grid(1, 0.5),
            &Bounds::new(vec![2.0], vec![4.0]),
            1,
        )
        .unwrap();
        assert_eq!(g.centres()[0], vec![3.0]);
        assert_eq!(g.sigma(), &[1.0]);
    }

    #[test]
    fn bad_parameters_name_the_field() {
        let b = unit_square();
        let e = RbfGrid::new(&RbfGridParams::grid(5, 0.0), &b, 1).unwrap_err();
        assert_eq!(e.field, "width");
        let e = RbfGrid::new(
            &RbfGridParams {
                counts: Some(vec![3, 4, 5]),
                ..Default::default()
            },
            &b,
            1,
        )
        .unwrap_err();
        assert_eq!(e.field, "counts");
        let e = RbfGrid::new(
            &RbfGridParams {
                threshold: 1.0,
                ..Default::default()
            },
            &b,
            1,
        )
        .unwrap_err();
        assert_eq!(e.field, "threshold");
        let p = RbfGridParams {
            counts: Some(vec![3]),
            centres: Some(vec![vec![0.0], vec![0.0]]),
            ..Default::default()
        };
        assert_eq!(RbfGrid::new(&p, &b, 1).unwrap_err().field, "centres");
        let p = RbfGridParams {
            centres: Some(vec![vec![0.0, 0.0], vec![1.0]]),
            ..Default::default()
        };
        assert_eq!(RbfGrid::new(&p, &b, 1).unwrap_err().field, "centres[0]");
        let e = RbfGrid::new(&RbfGridParams::grid(0, 1.0), &b, 1).unwrap_err();
        assert_eq!(e.field, "counts[0]");
        let e = RbfGrid::new(
            &RbfGridParams::grid(3, 1.0),
            &Bounds::new(vec![0.0], vec![f64::INFINITY]),
            1,
        )
        .unwrap_err();
        assert_eq!(e.field, "bounds[0]");
        assert!(toml::from_str::<RbfGridParams>("widht = 2.0").is_err());
        let p: RbfGridParams = toml::from_str("counts = [20]\nwidth = 0.7").unwrap();
        assert_eq!(p.threshold, 1e-4);
    }
}
