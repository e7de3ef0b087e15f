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
//! offsets are distinct in every dimension.
//!
//! **Sizes.** A displaced tiling needs one tile more per dimension to cover the box, so a
//! tiling has `(n_1 + 1) × … × (n_d + 1)` tiles when `T > 1` (`n_1 × … × n_d` when `T = 1`,
//! where the last tile is closed at `high`). States outside the box are clamped to it
//! (they share the edge tiles); no hashing is needed at these sizes.
//!
//! **Layout.** Feature `a · block_len + t · tiling_len + Σ_d i_d · stride_d` is tile
//! `(i_1, …, i_d)` (row-major, dimension 0 slowest) of tiling `t` for action `a`;
//! `tiling_len = Π_d (tiles per dimension)`, `block_len = T · tiling_len`. A state has
//! exactly `T` active features per action, one per tiling, all of value 1.

use crate::env::Bounds;
use crate::params::{check_at_least, ParamError};
use serde::{Deserialize, Serialize};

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
    /// `T`, the number of tilings (default 8).
    #[serde(default = "default_tilings")]
    pub tilings: usize,
    /// Tiles per dimension `n_d` of one tiling: one value for every dimension, or one per
    /// dimension (default 8).
    #[serde(default = "default_tiles")]
    pub tiles: Vec<usize>,
    /// Lower corner of the tiled box; by default the domain's bounds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub low: Option<Vec<f64>>,
    /// Upper corner of the tiled box; by default the domain's bounds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub high: Option<Vec<f64>>,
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
        }
    }
}

/// A validated tile coding over `num_actions` blocks.
#[derive(Debug, Clone, PartialEq)]
pub struct TileCoding {
    tilings: usize,
    /// `n_d`.
    tiles: Vec<usize>,
    /// Tiles per dimension in one tiling (`n_d + 1` when `T > 1`).
    sizes: Vec<usize>,
    strides: Vec<usize>,
    low: Vec<f64>,
    high: Vec<f64>,
    /// `n_d · T / (high_d − low_d)`: state → units of `1/T` tile.
    scale: Vec<f64>,
    /// `n_d · T`, the largest `q_d`.
    qmax: Vec<f64>,
    /// `k_{t,d}`, row-major `T × d`.
    offsets: Vec<usize>,
    tiling_len: usize,
    num_actions: usize,
}

impl TileCoding {
    /// Validates `params` against the domain's `bounds` (the default box) for `num_actions`
    /// blocks. Errors name the field (`tilings`, `tiles`, `tiles[d]`, `low`, `high`).
    pub fn new(
        params: &TileCodingParams,
        bounds: &Bounds,
        num_actions: usize,
    ) -> Result<TileCoding, ParamError> {
        let dim = bounds.dim();
        if dim == 0 || dim > MAX_DIM {
            return Err(ParamError::new(
                "bounds",
                format!("{dim} dimensions"),
                format!("1 to {MAX_DIM} dimensions"),
            ));
        }
        check_at_least("num_actions", num_actions, 1)?;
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
                    format!("one value, or one per state dimension ({dim})"),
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
        let corner = |name: &str, given: &Option<Vec<f64>>, default: &[f64]| {
            let v = given.clone().unwrap_or_else(|| default.to_vec());
            if v.len() != dim {
                return Err(ParamError::new(
                    name,
                    format!("{} values", v.len()),
                    format!("one value per state dimension ({dim})"),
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
        let low = corner("low", &params.low, &bounds.low)?;
        let high = corner("high", &params.high, &bounds.high)?;
        for d in 0..dim {
            if !(high[d] > low[d]) {
                return Err(ParamError::new(
                    "high",
                    format!("{:?} (low {:?})", high, low),
                    "high > low in every dimension",
                ));
            }
        }
        let sizes: Vec<usize> = tiles
            .iter()
            .map(|&n| if tilings > 1 { n + 1 } else { n })
            .collect();
        let too_many = || {
            ParamError::new(
                "tiles",
                format!("{tiles:?} × {tilings} tilings × {num_actions} actions"),
                format!("at most {MAX_FEATURES} features in all (fewer tiles or tilings)"),
            )
        };
        let mut tiling_len = 1usize;
        for &s in &sizes {
            tiling_len = tiling_len.checked_mul(s).ok_or_else(too_many)?;
        }
        let total = tiling_len
            .checked_mul(tilings)
            .and_then(|b| b.checked_mul(num_actions))
            .ok_or_else(too_many)?;
        if total > MAX_FEATURES {
            return Err(too_many());
        }
        let mut strides = vec![1usize; dim];
        for d in (0..dim.saturating_sub(1)).rev() {
            strides[d] = strides[d + 1] * sizes[d + 1];
        }
        let scale = (0..dim)
            .map(|d| (tiles[d] * tilings) as f64 / (high[d] - low[d]))
            .collect();
        let qmax = (0..dim).map(|d| (tiles[d] * tilings) as f64).collect();
        let mut offsets = Vec::with_capacity(tilings * dim);
        for t in 0..tilings {
            for d in 0..dim {
                offsets.push((t * (2 * d + 1)) % tilings);
            }
        }
        Ok(TileCoding {
            tilings,
            tiles,
            sizes,
            strides,
            low,
            high,
            scale,
            qmax,
            offsets,
            tiling_len,
            num_actions,
        })
    }

    /// State dimensions.
    pub fn dim(&self) -> usize {
        self.tiles.len()
    }
    /// `T`.
    pub fn tilings(&self) -> usize {
        self.tilings
    }
    /// `n_d` per dimension.
    pub fn tiles(&self) -> &[usize] {
        &self.tiles
    }
    /// Tiles per dimension of one tiling (`n_d + 1` when `T > 1`).
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }
    /// The tiled box's lower corner.
    pub fn low(&self) -> &[f64] {
        &self.low
    }
    /// The tiled box's upper corner.
    pub fn high(&self) -> &[f64] {
        &self.high
    }
    /// Features per tiling.
    pub fn tiling_len(&self) -> usize {
        self.tiling_len
    }
    /// Features per action block (`T · tiling_len`).
    pub fn block_len(&self) -> usize {
        self.tilings * self.tiling_len
    }
    /// Number of action blocks.
    pub fn num_actions(&self) -> usize {
        self.num_actions
    }
    /// All features: `num_actions · block_len`.
    pub fn num_features(&self) -> usize {
        self.num_actions * self.block_len()
    }
    /// The displacement of tiling `t` in dimension `d`, in tile widths: `k_{t,d}/T`.
    pub fn offset(&self, t: usize, d: usize) -> f64 {
        self.offsets[t * self.dim() + d] as f64 / self.tilings as f64
    }

    /// Calls `f(index)` for the `T` active features of `φ(s, action)`, tiling by tiling
    /// (indices increasing). Does not allocate. `s` must have `dim()` finite entries
    /// (checked by the callers); entries outside the box are clamped to it.
    #[inline]
    pub fn for_each_active(&self, s: &[f64], action: usize, mut f: impl FnMut(usize)) {
        debug_assert_eq!(s.len(), self.dim());
        debug_assert!(action < self.num_actions);
        let dim = self.dim();
        let t_count = self.tilings;
        // q_d = ⌊(s_d − low_d) · n_d T / range_d⌋ = base_d · T + rem_d.
        let mut base = [0usize; MAX_DIM];
        let mut rem = [0usize; MAX_DIM];
        for d in 0..dim {
            let x = ((s[d] - self.low[d]) * self.scale[d]).clamp(0.0, self.qmax[d]);
            let q = x as usize; // x ≥ 0: truncation is the floor
            base[d] = q / t_count;
            rem[d] = q % t_count;
        }
        let mut start = action * self.block_len();
        for t in 0..t_count {
            let k = &self.offsets[t * dim..(t + 1) * dim];
            let mut idx = start;
            for d in 0..dim {
                // ⌊(q_d + k)/T⌋ = base_d + [rem_d + k ≥ T], k < T.
                let i = base[d] + usize::from(rem[d] + k[d] >= t_count);
                idx += i.min(self.sizes[d] - 1) * self.strides[d];
            }
            f(idx);
            start += self.tiling_len;
        }
    }

    /// The `T` active features of `φ(s, action)` written to `out[..T]` (see
    /// [`TileCoding::for_each_active`]). `out` must hold at least `tilings()` entries.
    #[inline]
    pub fn active(&self, s: &[f64], action: usize, out: &mut [usize]) {
        let mut k = 0;
        self.for_each_active(s, action, |i| {
            out[k] = i;
            k += 1;
        });
    }

    /// The tile coordinates `(i_1, …, i_d)` of feature `index` (in its tiling), its
    /// tiling and its action block.
    pub fn decode(&self, index: usize) -> (usize, usize, Vec<usize>) {
        let action = index / self.block_len();
        let r = index % self.block_len();
        let tiling = r / self.tiling_len;
        let r = r % self.tiling_len;
        let coords = (0..self.dim())
            .map(|d| (r / self.strides[d]) % self.sizes[d])
            .collect();
        (action, tiling, coords)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mc() -> TileCoding {
        // The canonical Mountain Car coding: 8 tilings of 8 × 8 over x ∈ [−1.2, 0.5],
        // v ∈ [−0.07, 0.07], three actions.
        let p = TileCodingParams {
            low: Some(vec![-1.2, -0.07]),
            high: Some(vec![0.5, 0.07]),
            ..Default::default()
        };
        TileCoding::new(&p, &Bounds::new(vec![-1.2, -0.07], vec![0.6, 0.07]), 3).unwrap()
    }

    fn active(c: &TileCoding, s: &[f64], a: usize) -> Vec<usize> {
        let mut out = vec![0; c.tilings()];
        c.active(s, a, &mut out);
        out
    }

    #[test]
    fn sizes_and_layout() {
        let c = mc();
        assert_eq!(c.sizes(), &[9, 9]);
        assert_eq!(c.tiling_len(), 81);
        assert_eq!(c.block_len(), 648);
        assert_eq!(c.num_features(), 1944);
        // The same state under the three actions: T distinct indices per action, one per
        // tiling in increasing order, the blocks disjoint and `block_len` apart.
        let s = [-0.5, 0.01];
        let a0 = active(&c, &s, 0);
        for a in 0..3 {
            let ia = active(&c, &s, a);
            for (t, (&i, &i0)) in ia.iter().zip(&a0).enumerate() {
                assert_eq!(i, i0 + a * 648);
                let (act, tiling, coords) = c.decode(i);
                assert_eq!((act, tiling), (a, t));
                assert_eq!(i, a * 648 + t * 81 + coords[0] * 9 + coords[1]);
            }
        }
        // One tile per state of the chain: T = 1, n + 1 tiles over [−0.5, n + 0.5].
        let chain = TileCoding::new(
            &TileCodingParams {
                tilings: 1,
                tiles: vec![14],
                low: Some(vec![-0.5]),
                high: Some(vec![13.5]),
            },
            &Bounds::new(vec![0.0], vec![13.0]),
            2,
        )
        .unwrap();
        assert_eq!(chain.num_features(), 28);
        for s in 0..=13 {
            assert_eq!(active(&chain, &[s as f64], 0), vec![s]);
            assert_eq!(active(&chain, &[s as f64], 1), vec![14 + s]);
        }
    }

    #[test]
    fn active_tiles_of_known_points() {
        let c = mc();
        // The lower corner: q = (0, 0); tiling t has k = (t, 3t mod 8), so tile
        // (⌊t/8⌋, ⌊(3t mod 8)/8⌋) = (0, 0) in every tiling.
        let a = active(&c, &[-1.2, -0.07], 0);
        assert_eq!(a, (0..8).map(|t| t * 81).collect::<Vec<_>>());
        // Beyond the upper corner (clamped): q = (64, 64) → tile 8 = n in both dimensions
        // in every tiling.
        let a = active(&c, &[0.55, 0.08], 0);
        assert_eq!(a, (0..8).map(|t| t * 81 + 8 * 9 + 8).collect::<Vec<_>>());
        // A point in tile (3, 5) of tiling 0: x = low + (3.5 + 1/16) w_x, v = low + (5.5 +
        // 1/16) w_v. In units of 1/8 tile, q = (28, 44) (each in the middle of its eighth);
        // tiling t's tile is ⌊(q + k)/8⌋ per dimension.
        let wx = 1.7 / 8.0;
        let wv = 0.14 / 8.0;
        let s = [-1.2 + 3.5625 * wx, -0.07 + 5.5625 * wv];
        let got = active(&c, &s, 2);
        for t in 0..8 {
            let (kx, kv) = (t % 8, (3 * t) % 8);
            let (ix, iv) = ((28 + kx) / 8, (44 + kv) / 8);
            assert_eq!(got[t], 2 * 648 + t * 81 + ix * 9 + iv, "tiling {t}");
        }
        // Concretely: tiling 0 → (3, 5); tiling 4 (k = (4, 4)) → (4, 6); tiling 7 (k = (7, 5)) → (4, 6).
        assert_eq!(c.decode(got[0]).2, vec![3, 5]);
        assert_eq!(c.decode(got[4]).2, vec![4, 6]);
        assert_eq!(c.decode(got[7]).2, vec![4, 6]);
        // Outside the box: clamped to the edge tiles (the goal side x > 0.5).
        assert_eq!(
            active(&c, &[0.6, 0.0], 1),
            active(&c, &[0.5, 0.0], 1),
            "x beyond high shares the edge tiles"
        );
        assert_eq!(active(&c, &[-5.0, -1.0], 0), active(&c, &[-1.2, -0.07], 0));
    }

    #[test]
    fn offsets_are_tiles3_asymmetric_and_move_the_boundaries() {
        let c = mc();
        for t in 0..8 {
            assert_eq!(c.offset(t, 0), (t % 8) as f64 / 8.0);
            assert_eq!(c.offset(t, 1), ((3 * t) % 8) as f64 / 8.0);
        }
        // Tiling t's boundaries in dimension d lie at low + (j − k_{t,d}/T) · w: just
        // below the boundary is tile j − 1, just above it tile j.
        let w = [1.7 / 8.0, 0.14 / 8.0];
        let mid = [-0.35, 0.0];
        for t in 0..8 {
            for d in 0..2 {
                let j = 4.0;
                let edge = c.low()[d] + (j - c.offset(t, d)) * w[d];
                for (eps, want) in [(-1e-9, 3), (1e-9, 4)] {
                    let mut s = mid;
                    s[d] = edge + eps * w[d];
                    let (_, tiling, coords) = c.decode(active(&c, &s, 0)[t]);
                    assert_eq!(tiling, t);
                    assert_eq!(coords[d], want, "tiling {t}, dimension {d}, {eps:+}");
                }
            }
        }
        // The displacements of the 8 tilings are distinct in each dimension (T = 8 ≥ 4d).
        for d in 0..2 {
            let mut k: Vec<usize> = (0..8).map(|t| (c.offset(t, d) * 8.0) as usize).collect();
            k.sort_unstable();
            assert_eq!(k, (0..8).collect::<Vec<_>>());
        }
        // Two points a sixteenth of a tile apart in x share 7 of the 8 tiles or all 8.
        let (p, q) = ([-0.5, 0.0], [-0.5 + w[0] / 16.0, 0.0]);
        let (ap, aq) = (active(&c, &p, 0), active(&c, &q, 0));
        let shared = ap.iter().zip(&aq).filter(|(x, y)| x == y).count();
        assert!(shared >= 7, "{shared}");
    }

    #[test]
    fn parameters_are_checked_and_named() {
        let b = Bounds::new(vec![0.0, 0.0], vec![1.0, 1.0]);
        let err = |p: TileCodingParams| TileCoding::new(&p, &b, 4).unwrap_err().field;
        let ok = TileCodingParams::default();
        assert!(TileCoding::new(&ok, &b, 4).is_ok());
        assert_eq!(
            err(TileCodingParams {
                tilings: 0,
                ..ok.clone()
            }),
            "tilings"
        );
        assert_eq!(
            err(TileCodingParams {
                tiles: vec![3, 3, 3],
                ..ok.clone()
            }),
            "tiles"
        );
        assert_eq!(
            err(TileCodingParams {
                tiles: vec![3, 0],
                ..ok.clone()
            }),
            "tiles[1]"
        );
        assert_eq!(
            err(TileCodingParams {
                low: Some(vec![0.0]),
                ..ok.clone()
            }),
            "low"
        );
        assert_eq!(
            err(TileCodingParams {
                high: Some(vec![1.0, f64::NAN]),
                ..ok.clone()
            }),
            "high"
        );
        assert_eq!(
            err(TileCodingParams {
                low: Some(vec![0.0, 2.0]),
                ..ok.clone()
            }),
            "high"
        );
        assert_eq!(
            err(TileCodingParams {
                tiles: vec![5000],
                ..ok.clone()
            }),
            "tiles"
        );
        assert_eq!(
            TileCoding::new(&ok, &b, 0).unwrap_err().field,
            "num_actions"
        );
        let p: TileCodingParams = toml::from_str("tiles = [10, 5]").unwrap();
        assert_eq!((p.tilings, p.tiles.clone()), (8, vec![10, 5]));
        assert!(toml::from_str::<TileCodingParams>("tilngs = 4").is_err());
    }
}
