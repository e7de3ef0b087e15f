//! `value_method = "factored"`: the cluster values `v = H⁻¹ R̄` from a sparse LU
//! factorisation of an earlier H and the Woodbury identity for the rows changed since.
//!
//! Sweeping (the parent module) needs many backups where the cluster graph has
//! tight cycles: a change of one row must travel every ancestor until its effect
//! falls below τ, and around a two-cluster cycle each pass removes only a factor
//! ≈ γ². A direct solve has no such dependence on γ or on the cycles.
//!
//! Per step one row of H changes (the departing cluster's) or a cluster joins with
//! an identity row. With `H₀` the matrix at the last factorisation (joined clusters
//! added as identity rows and columns, so `H₀ = diag(B, I)` with B factorised),
//! `H = H₀ + E D`: E the unit columns of the `m` rows changed since and D those rows'
//! differences from H₀. Then (Woodbury)
//!
//! `v = y − Z C⁻¹ D y`, `y = H₀⁻¹ R̄`, `Z = H₀⁻¹ E`, `C = I + D Z` (m × m),
//!
//! kept incrementally: a new changed row costs one sparse triangular solve pair for
//! its column of Z; a change of R̄_p moves y by `ΔR̄_p · z_p`; a solve is `O(k m + m³)`.
//! When m reaches `max_updates` the current H is factorised afresh (faer's sparse
//! LU with a fill-reducing ordering). The parent checks the residual `R̄ − Hv`
//! exactly after every solve and sweeps away whatever exceeds τ, so the bound
//! `‖v − H⁻¹R̄‖_∞ ≤ τ / (1 − γ)` holds as with sweeping.

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::Lu;
use faer::sparse::{SparseColMat, Triplet};
use faer::MatMut;

/// The Woodbury state over a sparse LU of `H₀`.
#[derive(Debug, Clone)]
pub(super) struct Factored {
    max_updates: usize,
    /// LU of B, the first `k0` rows and columns of `H₀` (`None`: none yet, or H
    /// was singular at the last try).
    lu: Option<Lu<usize, f64>>,
    k0: usize,
    /// Row j of B, the diagonal included (`j < k0`).
    base_rows: Vec<Vec<(usize, f64)>>,
    /// The rows changed since the factorisation, in order; `slot[p]` is p's index.
    changed: Vec<usize>,
    slot: Vec<Option<usize>>,
    /// `z_s = H₀⁻¹ e_{p_s}` (length k, zero-extended as clusters join).
    z: Vec<Vec<f64>>,
    /// `d_s`: row `p_s` of H minus row `p_s` of H₀.
    d: Vec<Vec<(usize, f64)>>,
    /// `y = H₀⁻¹ R̄` and the R̄ it was made from.
    y: Vec<f64>,
    rbar_in_y: Vec<f64>,
    /// The current H and R̄ must be factorised afresh before the next solve.
    stale: bool,
    /// After a failed factorisation, solves to skip before the next try.
    retry_in: usize,
    /// Factorisations so far, and those that failed (a singular H).
    pub(super) factorisations: u64,
    pub(super) failed: u64,
    buf: Vec<f64>,
}

impl Factored {
    /// The state for `k` clusters (identity rows until the first solve factorises H).
    pub(super) fn new(max_updates: usize, k: usize) -> Self {
        Factored {
            max_updates: max_updates.max(1),
            lu: None,
            k0: 0,
            base_rows: Vec::new(),
            changed: Vec::new(),
            slot: vec![None; k],
            z: Vec::new(),
            d: Vec::new(),
            y: vec![0.0; k],
            rbar_in_y: vec![0.0; k],
            stale: true,
            retry_in: 0,
            factorisations: 0,
            failed: 0,
            buf: Vec::new(),
        }
    }

    /// A new cluster: an identity row and column of `H₀`, `R̄ = 0`.
    pub(super) fn grow(&mut self) {
        self.slot.push(None);
        self.y.push(0.0);
        self.rbar_in_y.push(0.0);
        for z in &mut self.z {
            z.push(0.0);
        }
    }

    /// Row p of H is now `diag` at p plus `offdiag`, and `R̄_p = rbar`.
    pub(super) fn row_changed(&mut self, p: usize, diag: f64, offdiag: &[(usize, f64)], rbar: f64) {
        if self.stale {
            return; // the next solve factorises the current H
        }
        let s = match self.slot[p] {
            Some(s) => s,
            None => {
                if self.changed.len() >= self.max_updates {
                    self.stale = true;
                    return;
                }
                let k = self.y.len();
                let mut z = vec![0.0; k];
                z[p] = 1.0;
                if p < self.k0 {
                    let lu = self.lu.as_ref().expect("a base exists when not stale");
                    lu.solve_in_place(MatMut::from_column_major_slice_mut(
                        &mut z[..self.k0],
                        self.k0,
                        1,
                    ));
                }
                self.slot[p] = Some(self.changed.len());
                self.changed.push(p);
                self.z.push(z);
                self.d.push(Vec::new());
                self.changed.len() - 1
            }
        };
        // d_s = new row − base row (the base row of a joined cluster is e_p)
        let d = &mut self.d[s];
        d.clear();
        d.push((p, diag));
        d.extend_from_slice(offdiag);
        if p < self.k0 {
            for &(c, h) in &self.base_rows[p] {
                match d.iter_mut().find(|e| e.0 == c) {
                    Some(e) => e.1 -= h,
                    None => d.push((c, -h)),
                }
            }
        } else {
            d[0].1 -= 1.0;
        }
        // y = H₀⁻¹ R̄ follows the change of R̄_p
        let delta = rbar - self.rbar_in_y[p];
        if delta != 0.0 {
            let z = &self.z[s];
            for (yi, zi) in self.y.iter_mut().zip(z) {
                *yi += delta * zi;
            }
            self.rbar_in_y[p] = rbar;
        }
    }

    /// Writes `v = H⁻¹ R̄` into `v` (rows, diagonals and R̄ as the parent keeps them).
    /// False if H is singular (then `v` is left as it was).
    pub(super) fn solve(
        &mut self,
        diag: &[f64],
        rows: &[Vec<(usize, f64)>],
        rbar: &[f64],
        v: &mut [f64],
    ) -> bool {
        if self.stale {
            if self.retry_in > 0 {
                self.retry_in -= 1;
                return false;
            }
            if !self.factorise(diag, rows, rbar) {
                return false;
            }
        }
        let m = self.changed.len();
        v.copy_from_slice(&self.y);
        if m == 0 {
            return true;
        }
        // C = I + D Z and t = D y, then u = C⁻¹ t by Gaussian elimination
        let mut c = std::mem::take(&mut self.buf);
        c.clear();
        c.resize(m * (m + 1), 0.0);
        for (s, d) in self.d.iter().enumerate() {
            let row = &mut c[s * (m + 1)..(s + 1) * (m + 1)];
            row[s] = 1.0;
            for &(col, x) in d {
                for (t, z) in self.z.iter().enumerate() {
                    row[t] += x * z[col];
                }
                row[m] += x * self.y[col];
            }
        }
        let ok = gauss_solve(&mut c, m);
        if ok {
            for (s, z) in self.z.iter().enumerate() {
                let u = c[s * (m + 1) + m];
                if u != 0.0 {
                    for (vi, zi) in v.iter_mut().zip(z) {
                        *vi -= u * zi;
                    }
                }
            }
        }
        self.buf = c;
        if ok {
            return true;
        }
        // C is singular to working precision: factorise the current H afresh
        if !self.factorise(diag, rows, rbar) {
            return false;
        }
        v.copy_from_slice(&self.y);
        true
    }

    /// Factorises the current H (B = H, no changed rows) and sets `y = H⁻¹ R̄`.
    fn factorise(&mut self, diag: &[f64], rows: &[Vec<(usize, f64)>], rbar: &[f64]) -> bool {
        let k = diag.len();
        self.factorisations += 1;
        self.changed.clear();
        self.z.clear();
        self.d.clear();
        self.slot.iter_mut().for_each(|s| *s = None);
        self.base_rows.clear();
        let mut triplets = Vec::with_capacity(k + rows.iter().map(Vec::len).sum::<usize>());
        for j in 0..k {
            let mut row = Vec::with_capacity(rows[j].len() + 1);
            row.push((j, diag[j]));
            row.extend_from_slice(&rows[j]);
            for &(c, h) in &row {
                triplets.push(Triplet::new(j, c, h));
            }
            self.base_rows.push(row);
        }
        let lu = SparseColMat::<usize, f64>::try_new_from_triplets(k, k, &triplets)
            .ok()
            .and_then(|h| h.sp_lu().ok());
        self.y.clear();
        self.y.extend_from_slice(rbar);
        self.rbar_in_y.clear();
        self.rbar_in_y.extend_from_slice(rbar);
        match lu {
            Some(lu) if k > 0 => {
                lu.solve_in_place(MatMut::from_column_major_slice_mut(&mut self.y, k, 1));
                if self.y.iter().any(|x| !x.is_finite()) {
                    return self.fail();
                }
                self.lu = Some(lu);
                self.k0 = k;
                self.stale = false;
                true
            }
            Some(_) => {
                self.lu = None;
                self.k0 = 0;
                self.stale = false;
                true
            }
            None => self.fail(),
        }
    }

    fn fail(&mut self) -> bool {
        self.failed += 1;
        self.lu = None;
        self.k0 = 0;
        self.base_rows.clear();
        self.stale = true;
        self.retry_in = self.max_updates;
        false
    }
}

/// Solves the m × m system in `a` (row-major, the right-hand side as an (m+1)-th
/// column) in place by Gaussian elimination with partial pivoting; the solution
/// is left in the last column. False if a pivot vanishes.
fn gauss_solve(a: &mut [f64], m: usize) -> bool {
    let w = m + 1;
    for col in 0..m {
        let (piv, best) = (col..m)
            .map(|r| (r, a[r * w + col].abs()))
            .fold((col, -1.0), |acc, x| if x.1 > acc.1 { x } else { acc });
        if !(best > 1e-300) {
            return false;
        }
        if piv != col {
            for j in col..w {
                a.swap(piv * w + j, col * w + j);
            }
        }
        let inv = 1.0 / a[col * w + col];
        for r in col + 1..m {
            let f = a[r * w + col] * inv;
            if f != 0.0 {
                for j in col..w {
                    a[r * w + j] -= f * a[col * w + j];
                }
            }
        }
    }
    for col in (0..m).rev() {
        let mut x = a[col * w + m];
        for j in col + 1..m {
            x -= a[col * w + j] * a[j * w + m];
        }
        a[col * w + m] = x / a[col * w + col];
    }
    a.iter().skip(m).step_by(w).all(|x| x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_elimination_solves_a_small_system() {
        // [[0, 2], [1, 1]] x = [2, 3] → x = [2, 1] (needs the pivot swap)
        let mut a = vec![0.0, 2.0, 2.0, 1.0, 1.0, 3.0];
        assert!(gauss_solve(&mut a, 2));
        assert!(
            (a[2] - 2.0).abs() < 1e-15 && (a[5] - 1.0).abs() < 1e-15,
            "{a:?}"
        );
        let mut singular = vec![1.0, 2.0, 1.0, 2.0, 4.0, 2.0];
        assert!(!gauss_solve(&mut singular, 2));
    }
}
