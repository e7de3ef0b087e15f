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
//! kept incrementally: a changed row is recorded in D, and the next solve computes
//! its column of Z (one sparse triangular solve pair). R̄ changes only in the rows
//! that change, so y is solved only after a factorisation and then kept through
//! Z: `y += ΔR̄_p z_s` (`H₀ z_s = e_p`), one pass of k instead of a solve pair. A
//! solve is then `O(k m + m³)` besides its new columns.
//! When m reaches `max_updates` the current H is factorised afresh (faer's sparse
//! LU with partial pivoting, of `Hᵀ`, whose columns are the rows the parent keeps);
//! its fill-reducing column ordering (COLAMD) is kept across factorisations until
//! the clusters grow by a quarter or the fill by a quarter. The parent checks the
//! residual `R̄ − Hv` exactly every `check_every` solves and sweeps away whatever
//! exceeds τ, so the bound `‖v − H⁻¹R̄‖_∞ ≤ τ / (1 − γ)` is checked as with sweeping.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::perm::PermRef;
use faer::sparse::linalg::colamd;
use faer::sparse::linalg::lu::simplicial::{
    factorize_simplicial_numeric_lu, factorize_simplicial_numeric_lu_scratch,
    solve_transpose_in_place_scratch, SimplicialLu,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par};

/// A fill-reducing column ordering (COLAMD) of `Bᵀ`, kept across factorisations:
/// the rows of H change a few entries at a time, so an ordering stays good for
/// many of them and computing it afresh each time cost as much as the numeric
/// factorisation itself.
#[derive(Debug, Clone)]
struct Ordering {
    fwd: Vec<usize>,
    inv: Vec<usize>,
    /// Clusters when it was computed (later ones are ordered last) and the fill
    /// `nnz(L + U)` per cluster then.
    k: usize,
    fill_per_row: f64,
}

/// A sparse LU of `Bᵀ` (`P Bᵀ Q = L U`, partial pivoting; faer's simplicial
/// Gilbert–Peierls factorisation), so that `B x = b` is its transpose solve. The
/// columns of `Bᵀ` are the rows of H as the parent keeps them, so no sort of the
/// whole matrix is needed.
#[derive(Debug, Clone)]
struct BaseLu {
    lu: SimplicialLu<usize, f64>,
    row_fwd: Vec<usize>,
    row_inv: Vec<usize>,
    col_fwd: Vec<usize>,
    col_inv: Vec<usize>,
}

impl BaseLu {
    /// Solves `B x = b` in place (`b` of length k0).
    fn solve_in_place(&self, b: &mut [f64], mem: &mut Scratch) {
        let k = b.len();
        self.lu.solve_transpose_in_place_with_conj(
            PermRef::new_checked(&self.row_fwd, &self.row_inv, k),
            PermRef::new_checked(&self.col_fwd, &self.col_inv, k),
            Conj::No,
            MatMut::from_column_major_slice_mut(b, k, 1),
            Par::Seq,
            MemStack::new(&mut mem.buf),
        );
    }
}

/// The Woodbury state over a sparse LU of `H₀`.
#[derive(Debug, Clone)]
pub(super) struct Factored {
    max_updates: usize,
    /// LU of B, the first `k0` rows and columns of `H₀` (`None`: none yet, or H
    /// was singular at the last try).
    lu: Option<BaseLu>,
    order: Option<Ordering>,
    k0: usize,
    /// Row j of B, the diagonal included (`j < k0`).
    base_rows: Vec<Vec<(usize, f64)>>,
    /// The rows changed since the factorisation, in order; `slot[p]` is p's index.
    changed: Vec<usize>,
    slot: Vec<Option<usize>>,
    /// `Z`, row-major with stride `max_updates`: `z[i · max_updates + s]` is entry
    /// i of `z_s = H₀⁻¹ e_{p_s}` (rows added as clusters join), so that both `D Z`
    /// and `Z u` read contiguous memory.
    z: Vec<f64>,
    /// `d_s`: row `p_s` of H minus row `p_s` of H₀.
    d: Vec<Vec<(usize, f64)>>,
    /// Columns of Z computed so far (`z_s` for `s < z_done`): they are computed at
    /// the next solve, so rows that change while sweeping suffices
    /// (`value_method = "hybrid"`) cost only their record in D.
    z_done: usize,
    /// `y = H₀⁻¹ R̄_y`: solved after a factorisation, then kept for the current R̄
    /// through the columns of Z (R̄ changes only in rows that changed).
    y: Vec<f64>,
    /// The R̄ that `y` is for.
    rbar_y: Vec<f64>,
    /// `y` must be solved afresh (after a factorisation).
    y_stale: bool,
    /// `(slot, ΔR̄)` of the rows whose R̄ changed since `y` was brought up to date.
    dy: Vec<(usize, f64)>,
    /// The current H and R̄ must be factorised afresh before the next solve.
    stale: bool,
    /// After a failed factorisation, solves to skip before the next try.
    retry_in: usize,
    /// Factorisations so far, and those that failed (a singular H).
    pub(super) factorisations: u64,
    pub(super) failed: u64,
    buf: Vec<f64>,
    col: Vec<f64>,
    u: Vec<f64>,
    mem: Scratch,
}

/// faer's scratch memory for the factorisations and the solves of up to `k`
/// clusters (a clone allocates its own of the same size).
struct Scratch {
    buf: MemBuffer,
    k: usize,
    req: StackReq,
}

impl Scratch {
    fn empty() -> Self {
        Scratch::new(0, StackReq::EMPTY)
    }
    fn new(k: usize, req: StackReq) -> Self {
        Scratch {
            buf: MemBuffer::new(req),
            k,
            req,
        }
    }
}

impl Clone for Scratch {
    fn clone(&self) -> Self {
        Scratch::new(self.k, self.req)
    }
}

impl std::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Scratch {{ k: {} }}", self.k)
    }
}

impl Factored {
    /// The state for `k` clusters (identity rows until the first solve factorises H).
    pub(super) fn new(max_updates: usize, k: usize) -> Self {
        let max_updates = max_updates.max(1);
        Factored {
            max_updates,
            lu: None,
            order: None,
            k0: 0,
            base_rows: Vec::new(),
            changed: Vec::new(),
            slot: vec![None; k],
            z: vec![0.0; k * max_updates],
            d: Vec::new(),
            z_done: 0,
            y: vec![0.0; k],
            rbar_y: vec![0.0; k],
            y_stale: true,
            dy: Vec::new(),
            stale: true,
            retry_in: 0,
            factorisations: 0,
            failed: 0,
            buf: Vec::new(),
            col: Vec::new(),
            u: Vec::new(),
            mem: Scratch::empty(),
        }
    }

    /// A new cluster: an identity row and column of `H₀`, `R̄ = 0`.
    pub(super) fn grow(&mut self) {
        self.slot.push(None);
        self.y.push(0.0);
        self.rbar_y.push(0.0);
        self.z.extend(std::iter::repeat_n(0.0, self.max_updates));
    }

    /// Row p of H is now `diag` at p plus `offdiag` (recorded; the work is done at
    /// the next solve).
    pub(super) fn row_changed(&mut self, p: usize, diag: f64, offdiag: &[(usize, f64)]) {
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
                self.slot[p] = Some(self.changed.len());
                self.changed.push(p);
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
    }

    /// The columns of Z for the rows changed since the last solve, and
    /// `y = H₀⁻¹ R̄` for the current R̄ (solved after a factorisation, else kept
    /// through the columns of the rows whose R̄ changed).
    fn catch_up(&mut self, rbar: &[f64]) {
        let w = self.max_updates;
        let mut col = std::mem::take(&mut self.col);
        for s in self.z_done..self.changed.len() {
            let p = self.changed[s];
            col.clear();
            col.resize(self.k0, 0.0);
            if p < self.k0 {
                col[p] = 1.0;
                let lu = self.lu.as_ref().expect("a base exists when not stale");
                lu.solve_in_place(&mut col, &mut self.mem);
            }
            for (i, &x) in col.iter().enumerate() {
                self.z[i * w + s] = x;
            }
            for i in self.k0..self.y.len() {
                self.z[i * w + s] = if i == p { 1.0 } else { 0.0 };
            }
        }
        self.z_done = self.changed.len();
        self.col = col;
        if self.y_stale {
            self.y_stale = false;
            self.y.copy_from_slice(rbar);
            self.rbar_y.copy_from_slice(rbar);
            if let Some(lu) = &self.lu {
                lu.solve_in_place(&mut self.y[..self.k0], &mut self.mem);
            }
            return;
        }
        // R̄ changes only in rows that changed, whose columns of Z are H₀⁻¹ e_p:
        // y += ΔR̄_p z_s (one pass over Z instead of a triangular solve pair)
        self.dy.clear();
        for (s, &p) in self.changed.iter().enumerate() {
            let delta = rbar[p] - self.rbar_y[p];
            if delta != 0.0 {
                self.dy.push((s, delta));
                self.rbar_y[p] = rbar[p];
            }
        }
        debug_assert!(
            (0..rbar.len()).all(|i| rbar[i] == self.rbar_y[i]),
            "R̄ changed in a row not recorded"
        );
        if !self.dy.is_empty() {
            for (yi, zrow) in self.y.iter_mut().zip(self.z.chunks_exact(w)) {
                *yi += self.dy.iter().map(|&(s, d)| d * zrow[s]).sum::<f64>();
            }
        }
    }

    /// The entries a direct solve would touch now, with `nnz` off-diagonal entries
    /// in H: the triangular solves for the pending columns of Z and for y after a
    /// factorisation (twice the fill `nnz(L + U)` each), y kept through Z (k), the
    /// Woodbury update `v = y − Z u` (k(m + 1)), and the residual after it (k + nnz;
    /// exact every `check_every` solves). A refactorisation that is due adds the
    /// last LU's fill, a lower bound of its work (4 per cluster before the first).
    pub(super) fn direct_cost(&self, nnz: usize) -> usize {
        let k = self.y.len();
        let fill = self.lu.as_ref().map_or(4 * k, |b| {
            b.lu.l_factor_unsorted().compute_nnz() + b.lu.u_factor_unsorted().compute_nnz()
        });
        // triangular solve pairs: the pending columns of Z, and y when it is solved
        // afresh (else it is kept through Z: k per changed R̄, counted as one)
        let pending = if self.stale {
            1
        } else {
            self.changed.len() - self.z_done + self.y_stale as usize
        };
        let m = if self.stale { 1 } else { self.changed.len() };
        let refactor = if self.stale { fill } else { 0 };
        2 * fill * pending + k * (m + 2) + k + nnz + refactor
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
        let fresh = self.stale;
        if fresh {
            if self.retry_in > 0 {
                self.retry_in -= 1;
                return false;
            }
            if !self.factorise(diag, rows) {
                return false;
            }
        }
        self.catch_up(rbar);
        if fresh && !self.y.iter().all(|x| x.is_finite()) {
            return self.fail(); // H singular to working precision
        }
        let m = self.changed.len();
        v.copy_from_slice(&self.y);
        if m == 0 {
            return true;
        }
        let w = self.max_updates;
        // C = I + D Z and t = D y, then u = C⁻¹ t by Gaussian elimination
        let mut c = std::mem::take(&mut self.buf);
        c.clear();
        c.resize(m * (m + 1), 0.0);
        for (s, d) in self.d.iter().enumerate() {
            let row = &mut c[s * (m + 1)..(s + 1) * (m + 1)];
            row[s] = 1.0;
            for &(col, x) in d {
                let zrow = &self.z[col * w..col * w + m];
                for (r, z) in row[..m].iter_mut().zip(zrow) {
                    *r += x * z;
                }
                row[m] += x * self.y[col];
            }
        }
        let ok = gauss_solve(&mut c, m);
        if ok {
            let u = &mut self.u;
            u.clear();
            u.extend((0..m).map(|s| c[s * (m + 1) + m]));
            for (vi, zrow) in v.iter_mut().zip(self.z.chunks_exact(w)) {
                let dot: f64 = zrow[..m].iter().zip(u.iter()).map(|(z, u)| z * u).sum();
                *vi -= dot;
            }
        }
        self.buf = c;
        if ok {
            return true;
        }
        // C is singular to working precision: factorise the current H afresh
        if !self.factorise(diag, rows) {
            return false;
        }
        self.catch_up(rbar);
        if !self.y.iter().all(|x| x.is_finite()) {
            return self.fail();
        }
        v.copy_from_slice(&self.y);
        true
    }

    /// Factorises the current H (B = H, no changed rows); the solve that follows
    /// computes `y = H⁻¹ R̄` (`catch_up`).
    fn factorise(&mut self, diag: &[f64], rows: &[Vec<(usize, f64)>]) -> bool {
        let k = diag.len();
        self.factorisations += 1;
        self.y_stale = true;
        self.changed.clear();
        self.d.clear();
        self.z_done = 0;
        self.slot.iter_mut().for_each(|s| *s = None);
        self.base_rows.clear();
        // Bᵀ in compressed columns: column j is row j of H, its indices sorted
        let nnz = k + rows.iter().map(Vec::len).sum::<usize>();
        let (mut col_ptr, mut row_idx, mut vals) = (
            Vec::with_capacity(k + 1),
            Vec::with_capacity(nnz),
            Vec::with_capacity(nnz),
        );
        col_ptr.push(0usize);
        for j in 0..k {
            let mut row = Vec::with_capacity(rows[j].len() + 1);
            row.push((j, diag[j]));
            row.extend_from_slice(&rows[j]);
            row.sort_unstable_by_key(|e| e.0);
            for &(c, h) in &row {
                row_idx.push(c);
                vals.push(h);
            }
            col_ptr.push(row_idx.len());
            self.base_rows.push(row);
        }
        self.y.resize(k, 0.0);
        self.rbar_y.resize(k, 0.0);
        if k == 0 {
            self.lu = None;
            self.k0 = 0;
            self.stale = false;
            return true;
        }
        let pattern = SymbolicSparseColMatRef::new_checked(k, k, &col_ptr, None, &row_idx);
        if self.mem.k < k {
            // room for the factorisation and the solves up to 2k clusters
            let cap = 2 * k;
            self.mem = Scratch::new(
                cap,
                StackReq::any_of(&[
                    factorize_simplicial_numeric_lu_scratch::<usize, f64>(cap, cap),
                    solve_transpose_in_place_scratch::<usize, f64>(cap, 1, Par::Seq),
                ]),
            );
        }
        let reuse = matches!(&self.order, Some(o) if o.k <= k && k <= o.k + o.k / 4);
        if reuse {
            // clusters that joined since the ordering go last
            let o = self.order.as_mut().expect("checked");
            for j in o.fwd.len()..k {
                o.fwd.push(j);
                o.inv.push(j);
            }
        } else {
            let (mut fwd, mut inv) = (vec![0usize; k], vec![0usize; k]);
            let mut scratch = MemBuffer::new(colamd::order_scratch::<usize>(k, k, nnz));
            let ordered = colamd::order(
                &mut fwd,
                &mut inv,
                pattern,
                colamd::Control::default(),
                MemStack::new(&mut scratch),
            );
            if ordered.is_err() {
                return self.fail();
            }
            self.order = Some(Ordering {
                fwd,
                inv,
                k,
                fill_per_row: 0.0,
            });
        }
        let o = self.order.as_mut().expect("set above");
        let mut base = match self.lu.take() {
            Some(b) => b,
            None => BaseLu {
                lu: SimplicialLu::new(),
                row_fwd: Vec::new(),
                row_inv: Vec::new(),
                col_fwd: Vec::new(),
                col_inv: Vec::new(),
            },
        };
        base.row_fwd.resize(k, 0);
        base.row_inv.resize(k, 0);
        base.col_fwd.clear();
        base.col_fwd.extend_from_slice(&o.fwd[..k]);
        base.col_inv.clear();
        base.col_inv.extend_from_slice(&o.inv[..k]);
        let factorised = factorize_simplicial_numeric_lu(
            &mut base.row_fwd,
            &mut base.row_inv,
            &mut base.lu,
            SparseColMatRef::new(pattern, &vals),
            PermRef::new_checked(&base.col_fwd, &base.col_inv, k),
            MemStack::new(&mut self.mem.buf),
        );
        if factorised.is_err() {
            return self.fail();
        }
        // an ordering kept while the fill grows by a quarter is computed afresh next time
        let fill = (base.lu.l_factor_unsorted().compute_nnz()
            + base.lu.u_factor_unsorted().compute_nnz()) as f64
            / k as f64;
        if !reuse {
            o.fill_per_row = fill;
        } else if fill > 1.25 * o.fill_per_row {
            self.order = None;
        }
        self.lu = Some(base);
        self.k0 = k;
        self.stale = false;
        true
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
