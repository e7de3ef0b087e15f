//! Tile coding (Sutton & Barto, 2nd ed., §9.5.4; Sutton's `tiles3` without hashing),
//! replicated per action: the features of Sarsa(λ).
//!
//! **Tilings.** `T` tilings each cut the box `[low, high]` into `n_1 × … × n_d` tiles
//! of width `w_d = (high_d − low_d)/n_d`. Tiling `t` is displaced by `t · (1, 3, 5, …)/T`
//! of a tile width — dimension `d` (0-based) by `t(2d+1)/T` — the asymmetric offsets of
//! `tiles3`: with `q_d = ⌊(s_d − low_d)/w_d · T⌋`, the tile of tiling `t` in dimension
//! `d` is `⌊(q_d + k_{t,d})/T⌋` with `k_{t,d} = t(2d+1) mod T`. (`tiles3` adds `t(2d+1)`
//! without the `mod T`; that only relabels tiles by whole tile widths, so the partition
//! of the state space — and hence learning — is the same, and here every index stays in
//! a small dense range.) Sutton recommends `T` a power of two and `T ≥ 4d`; then the
//! offsets are distinct in every dimension (when `T` shares a factor with `2d+1`,
//! dimension `d` takes fewer distinct displacements).
//!
//! **Tilings of subsets** (Sutton 1996, the Acrobot learner). Besides the `T` tilings of
//! every input dimension, `groups` adds tilings of subsets of the dimensions — `dims =
//! [0, 2]` one subset, `subsets = 2` every 2-element subset in lexicographic order — each
//! with its own count, offsets as above over the subset's own dimensions (`d` counted
//! within the subset) and the same `n_d`, `low_d`, `high_d`. A state has one active tile
//! per tiling, in all `T + Σ groups` of them.
//!
//! **Angles.** `angles = [[c, s], …]` reads observation dimensions `c`, `s` as `cos θ`,
//! `sin θ` and tiles `θ = atan2(s, c) ∈ [−π, π]` in their place (at `c`'s position; `s` is
//! dropped), so Acrobot's `(cos θ₁, sin θ₁, cos θ₂, sin θ₂, θ̇₁, θ̇₂)` is tiled as
//! `(θ₁, θ₂, θ̇₁, θ̇₂)`, the variables Sutton tiled. `tiles`, `low`, `high` and the
//! dimensions of `groups` count these *input* dimensions; an angle's default box is
//! `[−π, π]`.
//!
//! **Sizes.** A displaced tiling needs one tile more per dimension to cover the box, so a
//! tiling has `(n_1 + 1) × … × (n_d + 1)` tiles when its group has more than one tiling
//! (`n_1 × … × n_d` otherwise, where the last tile is closed at `high`). States outside
//! the box are clamped to it (they share the edge tiles); no hashing is needed at these
//! sizes.
//!
//! **Layout.** An action block holds the `T` tilings of every dimension first, then each
//! group's in order. Feature `a · block_len + start_t + Σ_d i_d · stride_d` is tile
//! `(i_1, …, i_d)` (row-major over the tiling's dimensions, the first slowest) of tiling
//! `t` for action `a`; `block_len` is the sum of the tilings' lengths. A state has exactly
//! `tilings()` active features per action, one per tiling, all of value 1.

use crate::env::Bounds;
use crate::params::{check_at_least, ParamError};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The largest number of state dimensions a tile coding supports.
pub const MAX_DIM: usize = 8;
/// The largest number of tilings.
pub const MAX_TILINGS: usize = 1024;
/// The largest number of features (weights) over all action blocks (2²⁴: the weights
/// and traces then take at most 256 MiB).
pub const MAX_FEATURES: usize = 1 << 24;

/// Parameters of a tile coding (serde; validated by [`TileCoding::new`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TileCodingParams {
    /// `T`, the number of tilings of every input dimension (default 8).
    #[serde(default = "default_tilings")]
    pub tilings: usize,
    /// Tiles per input dimension `n_d` of one tiling: one value for every dimension, or
    /// one per dimension (default 8).
    #[serde(default = "default_tiles")]
    pub tiles: Vec<usize>,
    /// Lower corner of the tiled box; by default the domain's bounds (`−π` for an angle).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub low: Option<Vec<f64>>,
    /// Upper corner of the tiled box; by default the domain's bounds (`π` for an angle).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub high: Option<Vec<f64>>,
    /// Observation dimensions `[cos, sin]` tiled as one angle (default none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub angles: Vec<[usize; 2]>,
    /// Further tilings over subsets of the input dimensions (default none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub groups: Vec<TilingGroupParams>,
}

/// Tilings over a subset of the input dimensions: exactly one of `dims` (one subset) and
/// `subsets` (every subset of that many dimensions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TilingGroupParams {
    /// The input dimensions of the subset, increasing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dims: Option<Vec<usize>>,
    /// One group for every subset of this many input dimensions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub subsets: Option<usize>,
    /// Tilings of each subset.
    pub tilings: usize,
}

fn default_tilings() -> usize {
    8
}
fn default_tiles() -> Vec<usize> {
    vec![8]
}

impl Default for TileCodingParams {
    fn default() -> Self {
        TileCodingParams {
            tilings: default_tilings(),
            tiles: default_tiles(),
            low: None,
            high: None,
            angles: Vec::new(),
            groups: Vec::new(),
        }
    }
}

/// The tilings of one subset of the input dimensions (all of them for the first).
#[derive(Debug, Clone, PartialEq)]
struct Group {
    /// Input dimensions, increasing.
    dims: Vec<usize>,
    tilings: usize,
    /// Tiles per dimension in one tiling (`n_d + 1` when `tilings > 1`).
    sizes: Vec<usize>,
    strides: Vec<usize>,
    /// `n_d · T_g / (high_d − low_d)`: state → units of `1/T_g` tile.
    scale: Vec<f64>,
    /// `n_d · T_g`, the largest `q_d`.
    qmax: Vec<f64>,
    /// `k_{t,d}`, row-major `T_g × d`.
    offsets: Vec<usize>,
    tiling_len: usize,
    /// Index of the group's first feature in an action block.
    start: usize,
    /// Index of the group's first tiling among all tilings.
    first_tiling: usize,
}

/// A validated tile coding over `num_actions` blocks.
#[derive(Debug, Clone, PartialEq)]
pub struct TileCoding {
    /// Observation dimensions.
    obs_dim: usize,
    /// `(cos, sin)` observation dimensions read as one angle, by input dimension.
    inputs: Vec<Input>,
    /// `n_d` per input dimension.
    tiles: Vec<usize>,
    low: Vec<f64>,
    high: Vec<f64>,
    groups: Vec<Group>,
    tilings: usize,
    block_len: usize,
    num_actions: usize,
}

/// Where an input dimension comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Input {
    Observation(usize),
    Angle { cos: usize, sin: usize },
}

impl TileCoding {
    /// Validates `params` against the domain's `bounds` (the default box) for `num_actions`
    /// blocks. Errors name the field (`tilings`, `tiles`, `tiles[d]`, `low`, `high`,
    /// `angles`, `groups[i]`).
    pub fn new(
        params: &TileCodingParams,
        bounds: &Bounds,
        num_actions: usize,
    ) -> Result<TileCoding, ParamError> {
        let obs_dim = bounds.dim();
        if obs_dim == 0 || obs_dim > MAX_DIM {
            return Err(ParamError::new(
                "bounds",
                format!("{obs_dim} dimensions"),
                format!("1 to {MAX_DIM} dimensions"),
            ));
        }
        check_at_least("num_actions", num_actions, 1)?;
        let inputs = check_angles(&params.angles, obs_dim)?;
        let dim = inputs.len();
        let tilings = check_at_least("tilings", params.tilings, 1)?;
        if tilings > MAX_TILINGS {
            return Err(ParamError::new(
                "tilings",
                tilings,
                format!("an integer in [1, {MAX_TILINGS}]"),
            ));
        }
        let tiles = match params.tiles.len() {
            1 => vec![params.tiles[0]; dim],
            n if n == dim => params.tiles.clone(),
            n => {
                return Err(ParamError::new(
                    "tiles",
                    format!("{n} values"),
                    format!("one value, or one per input dimension ({dim})"),
                ))
            }
        };
        for (d, &n) in tiles.iter().enumerate() {
            if n == 0 || n > MAX_FEATURES {
                return Err(ParamError::new(
                    format!("tiles[{d}]"),
                    n,
                    format!("an integer in [1, {MAX_FEATURES}]"),
                ));
            }
        }
        let corner = |name: &str, given: &Option<Vec<f64>>, angle: f64, domain: &[f64]| {
            let v = given.clone().unwrap_or_else(|| {
                inputs
                    .iter()
                    .map(|i| match *i {
                        Input::Observation(o) => domain[o],
                        Input::Angle { .. } => angle,
                    })
                    .collect()
            });
            if v.len() != dim {
                return Err(ParamError::new(
                    name,
                    format!("{} values", v.len()),
                    format!("one value per input dimension ({dim})"),
                ));
            }
            if let Some(x) = v.iter().find(|x| !x.is_finite()) {
                return Err(ParamError::new(
                    name,
                    x,
                    "finite numbers (the domain's bounds are not finite: give the tiled box)",
                ));
            }
            Ok(v)
        };
        let low = corner("low", &params.low, -PI, &bounds.low)?;
        let high = corner("high", &params.high, PI, &bounds.high)?;
        for d in 0..dim {
            if !(high[d] > low[d]) {
                return Err(ParamError::new(
                    "high",
                    format!("{:?} (low {:?})", high, low),
                    "high > low in every dimension",
                ));
            }
        }
        let mut subsets = vec![((0..dim).collect::<Vec<_>>(), tilings)];
        for (g, group) in params.groups.iter().enumerate() {
            subsets
                .extend(expand_group(group, dim).map_err(|e| e.within(&format!("groups[{g}]")))?);
        }
        let too_many = || {
            ParamError::new(
                "tiles",
                format!(
                    "{tiles:?} × {} tilings × {num_actions} actions",
                    subsets.iter().map(|s| s.1).sum::<usize>()
                ),
                format!("at most {MAX_FEATURES} features in all (fewer tiles or tilings)"),
            )
        };
        let mut groups = Vec::with_capacity(subsets.len());
        let (mut block_len, mut first_tiling) = (0usize, 0usize);
        for (dims, t_g) in &subsets {
            let group = Group::new(dims, *t_g, &tiles, &low, &high, block_len, first_tiling)
                .ok_or_else(too_many)?;
            block_len = group
                .tiling_len
                .checked_mul(group.tilings)
                .and_then(|n| n.checked_add(block_len))
                .ok_or_else(too_many)?;
            first_tiling += t_g;
            groups.push(group);
        }
        if first_tiling > MAX_TILINGS {
            return Err(ParamError::new(
                "groups",
                format!("{first_tiling} tilings in all"),
                format!("at most {MAX_TILINGS}"),
            ));
        }
        let total = block_len.checked_mul(num_actions).ok_or_else(too_many)?;
        if total > MAX_FEATURES {
            return Err(too_many());
        }
        Ok(TileCoding {
            obs_dim,
            inputs,
            tiles,
            low,
            high,
            groups,
            tilings: first_tiling,
            block_len,
            num_actions,
        })
    }

    /// Observation dimensions.
    pub fn dim(&self) -> usize {
        self.obs_dim
    }
    /// Input dimensions (the observation's, with each angle pair as one).
    pub fn input_dim(&self) -> usize {
        self.inputs.len()
    }
    /// All tilings: `T` plus the groups'.
    pub fn tilings(&self) -> usize {
        self.tilings
    }
    /// `n_d` per input dimension.
    pub fn tiles(&self) -> &[usize] {
        &self.tiles
    }
    /// Tiles per dimension of one tiling of every dimension (`n_d + 1` when `T > 1`).
    pub fn sizes(&self) -> &[usize] {
        &self.groups[0].sizes
    }
    /// The tiled box's lower corner.
    pub fn low(&self) -> &[f64] {
        &self.low
    }
    /// The tiled box's upper corner.
    pub fn high(&self) -> &[f64] {
        &self.high
    }
    /// Features per tiling of every dimension.
    pub fn tiling_len(&self) -> usize {
        self.groups[0].tiling_len
    }
    /// Features per action block (the sum over all tilings).
    pub fn block_len(&self) -> usize {
        self.block_len
    }
    /// Number of action blocks.
    pub fn num_actions(&self) -> usize {
        self.num_actions
    }
    /// All features: `num_actions · block_len`.
    pub fn num_features(&self) -> usize {
        self.num_actions * self.block_len()
    }
    /// The displacement of tiling `t` (of every dimension, `t < T`) in dimension `d`, in
    /// tile widths: `k_{t,d}/T`.
    pub fn offset(&self, t: usize, d: usize) -> f64 {
        let g = &self.groups[0];
        g.offsets[t * g.dims.len() + d] as f64 / g.tilings as f64
    }

    /// Calls `f(index)` for the `tilings()` active features of `φ(s, action)`, tiling by
    /// tiling (indices increasing). Does not allocate. `s` must have `dim()` finite
    /// entries (checked by the callers); entries outside the box are clamped to it.
    #[inline]
    pub fn for_each_active(&self, s: &[f64], action: usize, mut f: impl FnMut(usize)) {
        debug_assert_eq!(s.len(), self.dim());
        debug_assert!(action < self.num_actions);
        let mut x = [0.0f64; MAX_DIM];
        for (xd, input) in x.iter_mut().zip(&self.inputs) {
            *xd = match *input {
                Input::Observation(o) => s[o],
                Input::Angle { cos, sin } => s[sin].atan2(s[cos]),
            };
        }
        let block = action * self.block_len;
        for g in &self.groups {
            g.for_each_active(&x, &self.low, block, &mut f);
        }
    }

    /// The active features of `φ(s, action)` written to `out[..tilings()]` (see
    /// [`TileCoding::for_each_active`]). `out` must hold at least `tilings()` entries.
    #[inline]
    pub fn active(&self, s: &[f64], action: usize, out: &mut [usize]) {
        let mut k = 0;
        self.for_each_active(s, action, |i| {
            out[k] = i;
            k += 1;
        });
    }

    /// The tile coordinates of feature `index` over its tiling's input dimensions, its
    /// tiling (counted over all tilings) and its action block.
    pub fn decode(&self, index: usize) -> (usize, usize, Vec<usize>) {
        let action = index / self.block_len;
        let r = index % self.block_len;
        let g = self
            .groups
            .iter()
            .rev()
            .find(|g| g.start <= r)
            .expect("the first group starts at 0");
        let r = r - g.start;
        let tiling = g.first_tiling + r / g.tiling_len;
        let r = r % g.tiling_len;
        let coords = (0..g.dims.len())
            .map(|d| (r / g.strides[d]) % g.sizes[d])
            .collect();
        (action, tiling, coords)
    }
}

impl Group {
    /// `None` when the tiling's length overflows.
    fn new(
        dims: &[usize],
        tilings: usize,
        tiles: &[usize],
        low: &[f64],
        high: &[f64],
        start: usize,
        first_tiling: usize,
    ) -> Option<Group> {
        let sizes: Vec<usize> = dims
            .iter()
            .map(|&d| if tilings > 1 { tiles[d] + 1 } else { tiles[d] })
            .collect();
        let mut tiling_len = 1usize;
        for &s in &sizes {
            tiling_len = tiling_len.checked_mul(s)?;
        }
        let n = dims.len();
        let mut strides = vec![1usize; n];
        for d in (0..n.saturating_sub(1)).rev() {
            strides[d] = strides[d + 1] * sizes[d + 1];
        }
        let scale = dims
            .iter()
            .map(|&d| (tiles[d] * tilings) as f64 / (high[d] - low[d]))
            .collect();
        let qmax = dims.iter().map(|&d| (tiles[d] * tilings) as f64).collect();
        let mut offsets = Vec::with_capacity(tilings * n);
        for t in 0..tilings {
            for d in 0..n {
                offsets.push((t * (2 * d + 1)) % tilings);
            }
        }
        Some(Group {
            dims: dims.to_vec(),
            tilings,
            sizes,
            strides,
            scale,
            qmax,
            offsets,
            tiling_len,
            start,
            first_tiling,
        })
    }

    #[inline]
    fn for_each_active(&self, x: &[f64], low: &[f64], block: usize, f: &mut impl FnMut(usize)) {
        let n = self.dims.len();
        let t_count = self.tilings;
        // q_d = ⌊(x_d − low_d) · n_d T / range_d⌋ = base_d · T + rem_d.
        let mut base = [0usize; MAX_DIM];
        let mut rem = [0usize; MAX_DIM];
        for (j, &d) in self.dims.iter().enumerate() {
            let v = ((x[d] - low[d]) * self.scale[j]).clamp(0.0, self.qmax[j]);
            let q = v as usize; // v ≥ 0: truncation is the floor
            base[j] = q / t_count;
            rem[j] = q % t_count;
        }
        let mut start = block + self.start;
        for t in 0..t_count {
            let k = &self.offsets[t * n..(t + 1) * n];
            let mut idx = start;
            for j in 0..n {
                // ⌊(q_j + k)/T⌋ = base_j + [rem_j + k ≥ T], k < T.
                let i = base[j] + usize::from(rem[j] + k[j] >= t_count);
                idx += i.min(self.sizes[j] - 1) * self.strides[j];
            }
            f(idx);
            start += self.tiling_len;
        }
    }
}

/// The input dimensions: the observation's in order, each `[cos, sin]` pair as one angle
/// at `cos`'s position.
fn check_angles(angles: &[[usize; 2]], obs_dim: usize) -> Result<Vec<Input>, ParamError> {
    let mut used = vec![false; obs_dim];
    let mut sin_of = vec![None; obs_dim];
    for (i, &[c, s]) in angles.iter().enumerate() {
        for o in [c, s] {
            if o >= obs_dim {
                return Err(ParamError::new(
                    format!("angles[{i}]"),
                    format!("[{c}, {s}]"),
                    format!("observation dimensions below {obs_dim}"),
                ));
            }
            if used[o] {
                return Err(ParamError::new(
                    format!("angles[{i}]"),
                    format!("[{c}, {s}]"),
                    format!("two distinct dimensions in no other pair (dimension {o} repeats)"),
                ));
            }
            used[o] = true;
        }
        sin_of[c] = Some(s);
    }
    let sines: Vec<usize> = angles.iter().map(|p| p[1]).collect();
    Ok((0..obs_dim)
        .filter(|o| !sines.contains(o))
        .map(|o| match sin_of[o] {
            Some(sin) => Input::Angle { cos: o, sin },
            None => Input::Observation(o),
        })
        .collect())
}

/// The subsets of one `groups` entry, each with its tilings.
fn expand_group(
    group: &TilingGroupParams,
    dim: usize,
) -> Result<Vec<(Vec<usize>, usize)>, ParamError> {
    let tilings = check_at_least("tilings", group.tilings, 1)?;
    let subsets = match (&group.dims, group.subsets) {
        (Some(dims), None) => {
            let increasing = dims.windows(2).all(|w| w[0] < w[1]);
            if dims.is_empty() || !increasing || dims.iter().any(|&d| d >= dim) {
                return Err(ParamError::new(
                    "dims",
                    format!("{dims:?}"),
                    format!("input dimensions below {dim}, increasing, at least one"),
                ));
            }
            vec![dims.clone()]
        }
        (None, Some(n)) => {
            if n == 0 || n > dim {
                return Err(ParamError::new(
                    "subsets",
                    n,
                    format!("a subset size in [1, {dim}] (the input dimensions)"),
                ));
            }
            combinations(dim, n)
        }
        _ => {
            return Err(ParamError::new(
                "dims",
                "both or neither of dims and subsets",
                "exactly one of dims = [..] (one subset) and subsets = n (every n-subset)",
            ))
        }
    };
    Ok(subsets.into_iter().map(|s| (s, tilings)).collect())
}

/// Every `k`-element subset of `0..n`, increasing, in lexicographic order.
fn combinations(n: usize, k: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    let mut c: Vec<usize> = (0..k).collect();
    loop {
        out.push(c.clone());
        // The rightmost entry that can still move right.
        let Some(i) = (0..k).rev().find(|&i| c[i] < n - k + i) else {
            return out;
        };
        c[i] += 1;
        for j in i + 1..k {
            c[j] = c[j - 1] + 1;
        }
    }
}

#[cfg(test)]
mod tests;
