//! A spatial index over the cluster centres μ_j (`docs/method.md` §2.6): grid
//! hashing in floor-whitened coordinates, for an E-step and readouts that visit
//! only the clusters near the query state.
//!
//! **Coordinates.** With the covariance floor `F = diag(f)`, a state s has the
//! whitened coordinates `u_p = s_p / √f_p`. Every Σ_j is at or above F in Loewner
//! order, so its whitened form `W_j = F^{-1/2} Σ_j F^{-1/2}` has eigenvalues in
//! `[1, λ_j]`, and the squared Mahalanobis distance of s to cluster j obeys
//!
//! `‖u − ν_j‖² / Λ ≤ (s−μ_j)ᵀ Σ_j⁻¹ (s−μ_j) ≤ ‖u − ν_j‖²`,   `Λ ≥ max_j λ_j`,
//!
//! (ν_j the whitened μ_j). The index keeps Λ as a function of the current Σ's
//! (each `λ_j` bounded by `gauss::whitened_spectral_bound`,
//! rounded up to a ladder of `2^{b/16}` and counted per rung), so it falls again
//! when a wide cluster narrows. With the default `Σ₀ = floor` the clusters keep
//! the floor's shape and `Λ = 2^{1/16}`.
//!
//! **Grid.** The first `min(d, 3)` whitened coordinates are hashed to cells of
//! width [`CELL_WIDTH`]; a cluster is filed under the cell of its centre and moved
//! when its centre crosses a cell border. Dropping coordinates only shrinks the
//! distance, so the bound above holds with the projected distance too. A query
//! visits, in a fixed order (cells lexicographically, clusters by index within a
//! cell), every cluster whose cell meets the whitened ball of radius r around
//! the query — so the result is a function of the mixture's state, and a
//! restored mixture reads exactly what the original did. Every cluster not
//! visited has a squared Mahalanobis distance above `r² / Λ`.
//!
//! **Wide clusters.** One cluster that grew wide (a winner far from its centre at
//! the cap, Σ pulled out by its samples) would raise Λ, and with it the radius of
//! every query, for all clusters. So Λ is taken over all but the widest
//! [`WIDE_MAX`] clusters: with `b` the lowest rung above which at most `WIDE_MAX`
//! clusters lie, Λ = `2^{b/16}`, and the clusters above rung b are kept apart, in
//! a list by index, and visited by every query after the cells. (b is a function
//! of the rungs alone, so a rebuilt index makes the same choice.)
//!
//! When the ball would cover more cells than half the clusters, the caller does
//! the full scan instead (it is then the cheaper one).

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hash, Hasher};

/// Width of a grid cell in floor-whitened units (floor standard deviations).
pub const CELL_WIDTH: f64 = 2.0;

/// How much the skipped kernels may add up to: [`Mixture`](super::mixture::Mixture)'s
/// indexed E-step and the readouts choose their radius so that the clusters they
/// skip contribute less than `INDEX_TOLERANCE` (relative to the winner's posterior
/// term in the E-step, absolutely to the optimistic readout's known-ness, relative
/// to the kernel mass in the normalised readout). See `docs/method.md` §2.6.
pub const INDEX_TOLERANCE: f64 = 1e-9;

/// At most this many of the widest clusters are visited by every query instead of
/// setting the spectral bound Λ of the grid (see the module docs).
pub const WIDE_MAX: usize = 32;

/// Coordinates hashed (the rest are dropped from the distance bound).
const INDEXED_DIMS: usize = 3;
/// Rungs of the spectral ladder: `λ ≤ 2^{b / RUNGS_PER_OCTAVE}`.
const RUNGS_PER_OCTAVE: f64 = 16.0;
const MAX_RUNG: usize = 64 * 16;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Cell([i64; INDEXED_DIMS]);

impl Hash for Cell {
    fn hash<H: Hasher>(&self, h: &mut H) {
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for &c in &self.0 {
            x = (x ^ c as u64).wrapping_mul(0xff51_afd7_ed55_8ccd);
            x ^= x >> 29;
        }
        h.write_u64(x);
    }
}

/// The cell's own hash is already mixed: pass it through.
#[derive(Debug, Default, Clone, Copy)]
struct PassThrough(u64);

impl Hasher for PassThrough {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }
    fn write_u64(&mut self, x: u64) {
        self.0 = x;
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

/// Grid hashing of the whitened cluster centres, with the spectral bound Λ.
#[derive(Debug, Clone)]
pub(crate) struct GridIndex {
    /// Hashed coordinates, `min(d, 3)`.
    p: usize,
    /// `1/√f_p / CELL_WIDTH` for the hashed coordinates.
    to_cell: Vec<f64>,
    /// `1/√f_p` for the hashed coordinates.
    to_white: Vec<f64>,
    /// The clusters at or below rung `base`, by cell (each cell's list by index).
    cells: HashMap<Cell, Vec<u32>, BuildHasherDefault<PassThrough>>,
    cell_of: Vec<Cell>,
    rung_of: Vec<u16>,
    /// The clusters at each rung (any order) and j's place in its rung's list.
    rung_members: Vec<Vec<u32>>,
    place_in_rung: Vec<u32>,
    /// Λ = `2^{base/16}`: the lowest rung with at most `WIDE_MAX` clusters above it.
    base: usize,
    /// Clusters above rung `base`, by index: visited by every query.
    wide: Vec<u32>,
}

impl GridIndex {
    pub(crate) fn new(inv_sqrt_floor: &[f64]) -> Self {
        let p = inv_sqrt_floor.len().min(INDEXED_DIMS);
        GridIndex {
            p,
            to_cell: inv_sqrt_floor[..p].iter().map(|x| x / CELL_WIDTH).collect(),
            to_white: inv_sqrt_floor[..p].to_vec(),
            cells: HashMap::default(),
            cell_of: Vec::new(),
            rung_of: Vec::new(),
            rung_members: vec![Vec::new(); MAX_RUNG + 1],
            place_in_rung: Vec::new(),
            base: 0,
            wide: Vec::new(),
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.cell_of.len()
    }

    fn cell(&self, mu: &[f64]) -> Cell {
        let mut c = [0i64; INDEXED_DIMS];
        for (q, x) in c.iter_mut().enumerate().take(self.p) {
            // `as` saturates (and maps NaN to 0); centres are finite
            *x = (mu[q] * self.to_cell[q]).floor() as i64;
        }
        Cell(c)
    }

    fn rung(lambda: f64) -> usize {
        if !(lambda < f64::INFINITY) {
            return MAX_RUNG;
        }
        let b = (lambda.max(1.0).log2() * RUNGS_PER_OCTAVE).ceil();
        if b >= MAX_RUNG as f64 {
            MAX_RUNG
        } else {
            b as usize
        }
    }

    /// `Λ`: an upper bound on the whitened spectral bound of every cluster filed in
    /// the cells (the wide ones, visited by every query, may exceed it).
    pub(crate) fn spectral_bound(&self) -> f64 {
        if self.base >= MAX_RUNG {
            f64::INFINITY
        } else {
            (self.base as f64 / RUNGS_PER_OCTAVE).exp2()
        }
    }

    /// The clusters visited by every query, by index.
    #[cfg(test)]
    pub(crate) fn wide(&self) -> &[u32] {
        &self.wide
    }

    /// Files j in its cell's list (by index).
    fn file_in_cell(&mut self, j: usize) {
        let ju = j as u32;
        let v = self.cells.entry(self.cell_of[j]).or_default();
        if let Err(i) = v.binary_search(&ju) {
            v.insert(i, ju);
        }
    }

    /// Takes j out of its cell's list.
    fn unfile_from_cell(&mut self, j: usize) {
        let (ju, c) = (j as u32, self.cell_of[j]);
        if let Some(v) = self.cells.get_mut(&c) {
            if let Ok(i) = v.binary_search(&ju) {
                v.remove(i);
            }
            if v.is_empty() {
                self.cells.remove(&c);
            }
        }
    }

    fn set_wide(&mut self, j: usize, wide: bool) {
        let ju = j as u32;
        match (self.wide.binary_search(&ju), wide) {
            (Err(i), true) => {
                self.wide.insert(i, ju);
                self.unfile_from_cell(j);
            }
            (Ok(i), false) => {
                self.wide.remove(i);
                self.file_in_cell(j);
            }
            _ => {}
        }
    }

    fn join_rung(&mut self, j: usize, r: usize) {
        self.rung_of[j] = r as u16;
        self.place_in_rung[j] = self.rung_members[r].len() as u32;
        self.rung_members[r].push(j as u32);
    }

    fn leave_rung(&mut self, j: usize) {
        let r = self.rung_of[j] as usize;
        let at = self.place_in_rung[j] as usize;
        self.rung_members[r].swap_remove(at);
        if let Some(&moved) = self.rung_members[r].get(at) {
            self.place_in_rung[moved as usize] = at as u32;
        }
    }

    /// Moves `base` to the lowest rung with at most `WIDE_MAX` clusters above it,
    /// moving the clusters of the rungs it passes between the cells and `wide`.
    fn rebalance(&mut self) {
        while self.wide.len() > WIDE_MAX && self.base < MAX_RUNG {
            self.base += 1;
            for at in 0..self.rung_members[self.base].len() {
                let j = self.rung_members[self.base][at] as usize;
                self.set_wide(j, false);
            }
        }
        while self.base > 0 && self.wide.len() + self.rung_members[self.base].len() <= WIDE_MAX {
            for at in 0..self.rung_members[self.base].len() {
                let j = self.rung_members[self.base][at] as usize;
                self.set_wide(j, true);
            }
            self.base -= 1;
        }
    }

    /// Files the next cluster (index `len()`) with centre `mu` and spectral bound `lambda`.
    pub(crate) fn push(&mut self, mu: &[f64], lambda: f64) {
        let j = self.cell_of.len();
        self.cell_of.push(self.cell(mu));
        self.rung_of.push(0);
        self.place_in_rung.push(0);
        let r = Self::rung(lambda);
        self.join_rung(j, r);
        if r > self.base {
            self.wide.push(j as u32); // j is the largest index so far: it goes last
        } else {
            self.file_in_cell(j);
        }
        self.rebalance();
    }

    /// Cluster j moved to `mu` and/or changed its spectral bound to `lambda`.
    pub(crate) fn update(&mut self, j: usize, mu: &[f64], lambda: f64) {
        let c = self.cell(mu);
        let was_wide = self.rung_of[j] as usize > self.base;
        if c != self.cell_of[j] {
            if !was_wide {
                self.unfile_from_cell(j);
            }
            self.cell_of[j] = c;
            if !was_wide {
                self.file_in_cell(j);
            }
        }
        let r = Self::rung(lambda);
        if r != self.rung_of[j] as usize {
            self.leave_rung(j);
            self.join_rung(j, r);
            self.set_wide(j, r > self.base);
            self.rebalance();
        }
    }

    /// Calls `f(j)` for every cluster whose cell meets the whitened ball of radius
    /// `r` around `s` (at least every cluster with `‖u − ν_j‖ ≤ r` in the hashed
    /// coordinates), in the fixed order described in the module docs. Returns the
    /// number of clusters visited, or `None` (without calling `f`) when the ball
    /// covers more than `max(16, len/2)` cells or `s` or `r` is not finite — the
    /// caller then scans every cluster.
    pub(crate) fn for_each_near(
        &self,
        s: &[f64],
        r: f64,
        mut f: impl FnMut(usize),
    ) -> Option<usize> {
        if !(r.is_finite() && r >= 0.0) {
            return None;
        }
        let p = self.p;
        let mut lo = [0i64; INDEXED_DIMS];
        let mut hi = [0i64; INDEXED_DIMS];
        let mut u = [0.0f64; INDEXED_DIMS];
        let mut cells = 1.0f64;
        for q in 0..p {
            u[q] = s[q] * self.to_white[q];
            if !u[q].is_finite() {
                return None;
            }
            let a = ((u[q] - r) / CELL_WIDTH).floor();
            let b = ((u[q] + r) / CELL_WIDTH).floor();
            if !(a.abs() < 4e18 && b.abs() < 4e18) {
                return None;
            }
            lo[q] = a as i64;
            hi[q] = b as i64;
            cells *= b - a + 1.0;
        }
        if cells > (self.len() / 2).max(16) as f64 {
            return None;
        }
        let r2 = r * r;
        let gap = |q: usize, i: i64| {
            let (a, b) = (i as f64 * CELL_WIDTH, (i + 1) as f64 * CELL_WIDTH);
            if u[q] < a {
                a - u[q]
            } else if u[q] > b {
                u[q] - b
            } else {
                0.0
            }
        };
        let mut visited = 0usize;
        let mut visit = |c: [i64; INDEXED_DIMS], d2: f64, visited: &mut usize| {
            if d2 > r2 {
                return;
            }
            if let Some(v) = self.cells.get(&Cell(c)) {
                *visited += v.len();
                for &j in v {
                    f(j as usize);
                }
            }
        };
        let (hi1, hi2) = (if p > 1 { hi[1] } else { 0 }, if p > 2 { hi[2] } else { 0 });
        let (lo1, lo2) = (if p > 1 { lo[1] } else { 0 }, if p > 2 { lo[2] } else { 0 });
        for i0 in lo[0]..=hi[0] {
            let g0 = gap(0, i0);
            let d0 = g0 * g0;
            for i1 in lo1..=hi1 {
                let d1 = if p > 1 {
                    let g = gap(1, i1);
                    d0 + g * g
                } else {
                    d0
                };
                if d1 > r2 {
                    continue;
                }
                for i2 in lo2..=hi2 {
                    let d2 = if p > 2 {
                        let g = gap(2, i2);
                        d1 + g * g
                    } else {
                        d1
                    };
                    visit([i0, i1, i2], d2, &mut visited);
                }
            }
        }
        // the wide clusters, wherever they are
        for &j in &self.wide {
            f(j as usize);
        }
        Some(visited + self.wide.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seed::rng_from_seed;
    use rand::Rng;

    /// Every centre within the radius is visited, each once, in cell order and by
    /// index within a cell, also after moves.
    #[test]
    fn queries_visit_every_centre_in_the_ball() {
        for dim in 1..=4usize {
            let isf = vec![10.0; dim];
            let mut idx = GridIndex::new(&isf);
            let mut rng = rng_from_seed(dim as u64);
            let mut mus: Vec<Vec<f64>> = Vec::new();
            for _ in 0..400 {
                let mu: Vec<f64> = (0..dim).map(|_| rng.gen::<f64>() * 4.0).collect();
                idx.push(&mu, 1.0);
                mus.push(mu);
            }
            for _ in 0..300 {
                let j = rng.gen_range(0..mus.len());
                for x in mus[j].iter_mut() {
                    *x += rng.gen_range(-0.3..0.3);
                }
                idx.update(j, &mus[j], 1.0);
            }
            for _ in 0..50 {
                let s: Vec<f64> = (0..dim).map(|_| rng.gen::<f64>() * 4.0).collect();
                let r = rng.gen_range(0.5..4.0);
                let mut seen = Vec::new();
                let Some(n) = idx.for_each_near(&s, r, |j| seen.push(j)) else {
                    continue;
                };
                assert_eq!(n, seen.len());
                let mut sorted = seen.clone();
                sorted.sort();
                sorted.dedup();
                assert_eq!(sorted.len(), seen.len(), "a cluster visited twice");
                for (j, mu) in mus.iter().enumerate() {
                    let d2: f64 = (0..dim.min(3))
                        .map(|q| ((s[q] - mu[q]) * 10.0).powi(2))
                        .sum();
                    if d2 <= r * r {
                        assert!(
                            seen.contains(&j),
                            "dim {dim}: cluster {j} at {d2} missed (r² {})",
                            r * r
                        );
                    }
                }
            }
        }
    }

    /// Λ bounds every cluster but the widest `WIDE_MAX`, which every query visits;
    /// it follows the current clusters up and down, and a rebuilt index agrees.
    #[test]
    fn the_spectral_bound_leaves_the_widest_clusters_apart() {
        let mut idx = GridIndex::new(&[1.0, 1.0]);
        for i in 0..40 {
            idx.push(&[i as f64, 0.0], 1.0);
        }
        assert_eq!(idx.spectral_bound(), 1.0);
        for i in 0..5 {
            idx.push(&[i as f64, 5.0], 3.0);
        }
        // five wide clusters: apart, Λ unchanged, and every query visits them
        assert_eq!(idx.spectral_bound(), 1.0);
        assert_eq!(idx.wide(), &[40, 41, 42, 43, 44]);
        let mut seen = Vec::new();
        let n = idx
            .for_each_near(&[0.0, 0.0], 1.0, |j| seen.push(j))
            .unwrap();
        assert_eq!(n, seen.len());
        assert!((40..45).all(|j| seen.contains(&j)), "{seen:?}");
        assert!(seen.contains(&0) && !seen.contains(&30));
        // more than WIDE_MAX wide: Λ rises to cover them
        for i in 0..30 {
            idx.push(&[i as f64, 9.0], 3.0);
        }
        assert!(idx.spectral_bound() >= 3.0 && idx.spectral_bound() < 3.0 * 1.05);
        assert!(idx.wide().is_empty());
        // most narrow again: Λ falls back, the rest are apart
        for j in 40..60 {
            idx.update(j, &[(j - 40) as f64, 5.0], 1.0);
        }
        assert_eq!(idx.spectral_bound(), 1.0);
        assert_eq!(idx.wide().len(), 15);
        idx.update(3, &[3.0, 0.0], f64::INFINITY);
        assert_eq!(idx.spectral_bound(), 1.0);
        assert_eq!(idx.wide()[0], 3);
        // the same index when rebuilt from the clusters as they are now
        let lambda = |j: usize| match j {
            3 => f64::INFINITY,
            60.. => 3.0,
            _ => 1.0,
        };
        let mu = |j: usize| match j {
            0..=39 => [j as f64, 0.0],
            40..=59 => [(j - 40) as f64, 5.0],
            _ => [(j - 45) as f64, 9.0],
        };
        let mut rebuilt = GridIndex::new(&[1.0, 1.0]);
        for j in 0..75 {
            rebuilt.push(&mu(j), lambda(j));
        }
        assert_eq!(rebuilt.wide(), idx.wide());
        assert_eq!(rebuilt.spectral_bound(), idx.spectral_bound());
        for s in [[0.0, 0.0], [10.0, 5.0], [20.0, 9.0]] {
            let (mut a, mut b) = (Vec::new(), Vec::new());
            idx.for_each_near(&s, 3.0, |j| a.push(j));
            rebuilt.for_each_near(&s, 3.0, |j| b.push(j));
            assert_eq!(a, b);
        }
    }
}
