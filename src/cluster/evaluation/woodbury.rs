//! The Woodbury solve of Eq. 24 (the `incremental` solver) and its dense
//! refactorisation: the part of [`Evaluation`] that runs at every solve.

use super::*;

impl Evaluation {
    #[inline(always)]
    pub(super) fn solve_impl<M: Madd>(&mut self) -> Result<(), NonFiniteWeights> {
        if !self.dirty {
            return Ok(());
        }
        self.stats.solves += 1;
        let forced = self.cfg.solver() == WeightsSolver::Dense
            || self.need_refactor
            || self.k <= SMALL_K
            || self.since_refactor >= self.cfg.refactor_every();
        if forced || !self.incremental::<M>() {
            if !forced {
                self.stats.rejected += 1;
            }
            self.refactor()?;
        }
        self.dirty = false;
        Ok(())
    }

    /// The Woodbury update; false when it must be redone densely.
    ///
    /// `A_now = A_0 + U Vᵀ` with all columns since the last flush, so that
    /// `A_now⁻¹ y = A_0⁻¹ y − X S⁻¹ Vᵀ A_0⁻¹ y` with `X = A_0⁻¹U`, `S = I + VᵀX`.
    /// Per step only the new columns of X (one read-only pass over A_0⁻¹, which
    /// also gives `A_0⁻¹ r`), the new border of S and its bordered inverse are
    /// computed; `A_0⁻¹` itself is updated every few steps in one blocked
    /// product ([`Evaluation::flush`]).
    #[inline(always)]
    pub(super) fn incremental<M: Madd>(&mut self) -> bool {
        let (k, cap, m, m0) = (self.k, self.cap, self.m, self.macc);
        if !self.b_fresh {
            self.refresh_b::<M>();
        }
        // diagonal of A as now, and the ridge-scale check
        for l in m0..m {
            let (u, v) = (
                &self.ucol[l * cap..l * cap + k],
                &self.vcol[l * cap..l * cap + k],
            );
            for j in 0..k {
                self.diag_a[j] += u[j] * v[j];
            }
        }
        let scale = self.diag_a[..k]
            .iter()
            .map(|d| (d - self.beta_in_use).abs())
            .sum::<f64>()
            / k as f64;
        if !(scale <= 2.0 * self.scale_in_use && scale >= 0.5 * self.scale_in_use) {
            return false;
        }
        // r0 = b − A_now w = b − q − U_new (V_newᵀ w)   (q = A_prev w from the last residual)
        let r0 = &mut self.t1;
        r0[..k].copy_from_slice(&self.b[..k]);
        for j in 0..k {
            r0[j] -= self.q[j];
        }
        for l in m0..m {
            let vw = dot::<M>(&self.vcol[l * cap..l * cap + k], &self.w[..k]);
            axpy::<M>(-vw, &self.ucol[l * cap..l * cap + k], &mut r0[..k]);
        }
        // Read-only pass over A_0⁻¹ (register blocks of rows × vectors): the new
        // non-unit columns of X, and z = A_0⁻¹ r0 (into t2).
        {
            let mut nu = [0usize; MAX_PEND];
            let mut nn = 0;
            for l in m0..m {
                if self.uunit[l].is_none() {
                    nu[nn] = l;
                    nn += 1;
                }
            }
            let (ainv, ucol, r0) = (&self.ainv, &self.ucol, &self.t1);
            let (xcol, z) = (&mut self.xcol, &mut self.t2);
            cross::<M>(
                k,
                |i| &ainv[i * cap..i * cap + k],
                nn + 1,
                |j| {
                    if j < nn {
                        &ucol[nu[j] * cap..nu[j] * cap + k]
                    } else {
                        &r0[..k]
                    }
                },
                |i, j, val| {
                    if j < nn {
                        xcol[nu[j] * cap + i] = val;
                    } else {
                        z[i] = val;
                    }
                },
            );
            // a unit column `a e_c` of U gives `a` times column c of A_0⁻¹
            for l in m0..m {
                if let Some((c, a)) = self.uunit[l] {
                    for i in 0..k {
                        xcol[l * cap + i] = a * ainv[i * cap + c];
                    }
                }
            }
        }
        // the new border of S = I + VᵀX: rows l < m0 against the new columns,
        // and the new rows against all columns
        {
            let (vcol, xcol, smat) = (&self.vcol, &self.xcol, &mut self.smat);
            for (rows_lo, rows_hi, cols_lo) in [(0, m0, m0), (m0, m, 0)] {
                let mut nu = [0usize; MAX_PEND];
                let mut nn = 0;
                for l in rows_lo..rows_hi {
                    match self.vunit[l] {
                        Some(c) => {
                            for l2 in cols_lo..m {
                                smat[l * MAX_PEND + l2] = xcol[l2 * cap + c];
                            }
                        }
                        None => {
                            nu[nn] = l;
                            nn += 1;
                        }
                    }
                }
                cross::<M>(
                    nn,
                    |i| &vcol[nu[i] * cap..nu[i] * cap + k],
                    m - cols_lo,
                    |j| &xcol[(cols_lo + j) * cap..(cols_lo + j) * cap + k],
                    |i, j, val| smat[nu[i] * MAX_PEND + cols_lo + j] = val,
                );
            }
            for l in m0..m {
                smat[l * MAX_PEND + l] += 1.0;
            }
        }
        if !self.border_inverse(m0, m) {
            return false;
        }
        self.macc = m;
        // w += A_now⁻¹ r0
        self.lowrank_correct::<M>();
        for j in 0..k {
            self.w[j] += self.t2[j];
        }
        self.since_refactor += 1;
        self.since_check += 1;
        let finite = self.w[..k].iter().all(|x| x.is_finite());
        let ok = if self.since_check >= self.check_interval || self.force_check || !finite {
            // residual of the true system, refinement
            self.since_check = 0;
            self.force_check = false;
            let mut bwd = self.residual::<M>();
            let mut sweeps = 0;
            while bwd > self.cfg.tolerance() && sweeps < MAX_REFINE {
                self.refine::<M>();
                bwd = self.residual::<M>();
                sweeps += 1;
                self.stats.refinements += 1;
            }
            // Checks grow sparser (up to `check_every`) while the Woodbury solves
            // meet the tolerance unrefined, and return to every solve when they do not.
            self.check_interval = if sweeps == 0 {
                (2 * self.check_interval).min(self.cfg.check_every())
            } else {
                1
            };
            bwd.is_finite() && bwd <= REJECT && self.w[..k].iter().all(|x| x.is_finite())
        } else {
            // w solves the represented system: `A_rep w = b` up to rounding, which
            // the next check's true residual (the next r0 builds on q) takes back in.
            self.q[..k].copy_from_slice(&self.b[..k]);
            true
        };
        if ok && self.m >= self.flush_at() {
            self.flush();
        }
        ok
    }

    /// Accumulated columns at which `A_0⁻¹` is brought up to date: the per-step
    /// cost of the border grows with the count, the flush costs `2 m k²` in a
    /// blocked product.
    pub(super) fn flush_at(&self) -> usize {
        (self.k / 5).clamp(16, 64)
    }

    /// `A_0⁻¹ ← A_0⁻¹ − X S⁻¹ (Vᵀ A_0⁻¹)`, as blocked products (faer matmul) on the
    /// transposed views: `A_0⁻ᵀ −= (A_0⁻ᵀ V) S⁻ᵀ Xᵀ`. Then no column is pending.
    pub(super) fn flush(&mut self) {
        use faer::{MatMut, MatRef};
        let (k, cap, p) = (self.k, self.cap, self.macc);
        debug_assert_eq!(self.m, self.macc);
        if p > 0 {
            {
                let at = MatRef::from_column_major_slice_with_stride(&self.ainv[..], k, k, cap);
                let v = MatRef::from_column_major_slice_with_stride(&self.vcol[..], k, p, cap);
                let y =
                    MatMut::from_column_major_slice_with_stride_mut(&mut self.ytil[..], k, p, cap);
                faer::linalg::matmul::matmul(y, Accum::Replace, at, v, 1.0, Par::Seq);
            }
            {
                let y = MatRef::from_column_major_slice_with_stride(&self.ytil[..], k, p, cap);
                let sit =
                    MatRef::from_column_major_slice_with_stride(&self.sinv[..], p, p, MAX_PEND);
                let wt =
                    MatMut::from_column_major_slice_with_stride_mut(&mut self.wt[..], k, p, cap);
                faer::linalg::matmul::matmul(wt, Accum::Replace, y, sit, 1.0, Par::Seq);
            }
            {
                let wt = MatRef::from_column_major_slice_with_stride(&self.wt[..], k, p, cap);
                let x = MatRef::from_column_major_slice_with_stride(&self.xcol[..], k, p, cap);
                let at =
                    MatMut::from_column_major_slice_with_stride_mut(&mut self.ainv[..], k, k, cap);
                faer::linalg::matmul::matmul(at, Accum::Add, wt, x.transpose(), -1.0, Par::Seq);
            }
        }
        self.m = 0;
        self.macc = 0;
    }

    /// Extends `S⁻¹` from the leading `m0×m0` block to `m×m` (block inverse with
    /// the Schur complement of the new border); false if the complement is singular.
    pub(super) fn border_inverse(&mut self, m0: usize, m: usize) -> bool {
        use faer::linalg::matmul::matmul;
        use faer::{MatMut, MatRef};
        const P: usize = MAX_PEND;
        let n = m - m0;
        if n == 0 {
            return true;
        }
        // Row-major views with row stride P (faer's small-matrix kernels).
        pub(super) fn view(v: &[f64], r: usize, c: usize) -> MatRef<'_, f64> {
            MatRef::from_row_major_slice_with_stride(v, r, c, P)
        }
        // (faer 0.24's `MatMut::from_row_major_slice_with_stride_mut` lays the
        // slice out column-major, so the mutable views are built transposed.)
        pub(super) fn rm_mut(v: &mut [f64], r: usize, c: usize, stride: usize) -> MatMut<'_, f64> {
            MatMut::from_column_major_slice_with_stride_mut(v, c, r, stride).transpose_mut()
        }
        let s_all = view(&self.smat[..], m, m);
        let b_blk = s_all.submatrix(0, m0, m0, n); // S[0..m0, m0..m]
        let c_blk = s_all.submatrix(m0, 0, n, m0); // S[m0..m, 0..m0]
        let d_blk = s_all.submatrix(m0, m0, n, n);
        // Σ = D − C S₀⁻¹ B, computed as E = S₀⁻¹ B (m0×n) first.
        {
            let s0i = view(&self.sinv[..], m0.max(1), m0.max(1)).submatrix(0, 0, m0, m0);
            let e = rm_mut(&mut self.ebuf[..], m0, n, P);
            matmul(e, Accum::Replace, s0i, b_blk, 1.0, Par::Seq);
            // F = C S₀⁻¹ (n×m0), into gbuf for now
            let f = rm_mut(&mut self.gbuf[..], n, m0, P);
            matmul(f, Accum::Replace, c_blk, s0i, 1.0, Par::Seq);
        }
        {
            let e = view(&self.ebuf[..], m0.max(1), n).submatrix(0, 0, m0, n);
            for r in 0..n {
                for c in 0..n {
                    self.sig[r * n + c] = d_blk[(r, c)];
                }
            }
            let sig = MatMut::from_row_major_slice_mut(&mut self.sig[..n * n], n, n);
            matmul(sig, Accum::Add, c_blk, e, -1.0, Par::Seq);
        }
        if !invert_small(&mut self.sig[..n * n], &mut self.sigi[..n * n], n) {
            return false;
        }
        // G = Σ⁻¹ F (n×m0), from a copy of F.
        {
            for r in 0..n {
                self.small_f[r * P..r * P + m0].copy_from_slice(&self.gbuf[r * P..r * P + m0]);
            }
        }
        {
            let sigi = MatRef::from_row_major_slice(&self.sigi[..n * n], n, n);
            let f = view(&self.small_f[..], n, m0.max(1)).submatrix(0, 0, n, m0);
            let g = rm_mut(&mut self.gbuf[..], n, m0, P);
            matmul(g, Accum::Replace, sigi, f, 1.0, Par::Seq);
        }
        // S⁻¹ = [[S₀⁻¹ + E G, −E Σ⁻¹], [−G, Σ⁻¹]]
        {
            let e = view(&self.ebuf[..], m0.max(1), n).submatrix(0, 0, m0, n);
            let g = view(&self.gbuf[..], n, m0.max(1)).submatrix(0, 0, n, m0);
            let sigi = MatRef::from_row_major_slice(&self.sigi[..n * n], n, n);
            let mut sinv = rm_mut(&mut self.sinv[..], m, m, P);
            matmul(
                sinv.as_mut().submatrix_mut(0, 0, m0, m0),
                Accum::Add,
                e,
                g,
                1.0,
                Par::Seq,
            );
            matmul(
                sinv.as_mut().submatrix_mut(0, m0, m0, n),
                Accum::Replace,
                e,
                sigi,
                -1.0,
                Par::Seq,
            );
            let mut lo = sinv.as_mut().submatrix_mut(m0, 0, n, m0);
            for r in 0..n {
                for c in 0..m0 {
                    lo[(r, c)] = -g[(r, c)];
                }
            }
            let mut br = sinv.as_mut().submatrix_mut(m0, m0, n, n);
            for r in 0..n {
                for c in 0..n {
                    br[(r, c)] = sigi[(r, c)];
                }
            }
        }
        let ok = self.sinv[..m * P].iter().all(|x| x.is_finite());
        ok
    }

    /// `t2 ← t2 − X S⁻¹ Vᵀ t2` (with `t2 = A_0⁻¹ y` on entry, `A_now⁻¹ y` on exit).
    #[inline(always)]
    pub(super) fn lowrank_correct<M: Madd>(&mut self) {
        let (k, cap, p) = (self.k, self.cap, self.macc);
        if p == 0 {
            return;
        }
        for l in 0..p {
            self.small[l] = match self.vunit[l] {
                Some(c) => self.t2[c],
                None => dot::<M>(&self.vcol[l * cap..l * cap + k], &self.t2[..k]),
            };
        }
        for l in 0..p {
            let row = &self.sinv[l * MAX_PEND..l * MAX_PEND + p];
            self.small[MAX_PEND + l] = row.iter().zip(&self.small[..p]).map(|(a, b)| a * b).sum();
        }
        M::sub_combination(
            &mut self.t2[..k],
            &self.small[MAX_PEND..MAX_PEND + p],
            &self.xcol,
            cap,
        );
    }
    #[inline(always)]
    pub(super) fn refresh_b<M: Madd>(&mut self) {
        let (k, cap) = (self.k, self.cap);
        let b = &mut self.b[..k];
        b.iter_mut().for_each(|x| *x = 0.0);
        let (phi, rbar) = (&self.phi, &self.rbar);
        rows_axpy::<M, 1>(k, |i| &phi[i * cap..i * cap + k], |i| [rbar[i]], [b]);
        self.b_fresh = true;
    }

    /// q = A w through Φ and H, r = b − q (in t1); returns the backward error and
    /// records the residuals.
    #[inline(always)]
    pub(super) fn residual<M: Madd>(&mut self) -> f64 {
        let (k, cap) = (self.k, self.cap);
        {
            let (phi, w, t3) = (&self.phi, &self.w, &mut self.t3);
            cross::<M>(
                k,
                |i| &phi[i * cap..i * cap + k],
                1,
                |_| &w[..k],
                |i, _, v| t3[i] = v,
            );
        }
        for i in 0..k {
            let hy: f64 = self.hrows[i].iter().map(|&(c, h)| h * self.t3[c]).sum();
            self.t2[i] = hy;
        }
        let q = &mut self.q[..k];
        for j in 0..k {
            q[j] = self.beta_in_use * self.w[j];
        }
        {
            let (phi, t2) = (&self.phi, &self.t2);
            rows_axpy::<M, 1>(k, |i| &phi[i * cap..i * cap + k], |i| [t2[i]], [q]);
        }
        let mut rr = 0.0;
        let mut bb = 0.0;
        let mut ww = 0.0;
        for j in 0..k {
            let r = self.b[j] - q[j];
            self.t1[j] = r;
            rr += r * r;
            bb += self.b[j] * self.b[j];
            ww += self.w[j] * self.w[j];
        }
        let (rn, bn, wn) = (rr.sqrt(), bb.sqrt(), ww.sqrt());
        self.stats.residual = if bn > 0.0 { rn / bn } else { rn };
        let den = self.anorm * wn + bn;
        self.stats.backward_error = if den > 0.0 { rn / den } else { rn };
        if !rn.is_finite() {
            self.stats.backward_error = f64::INFINITY;
        }
        self.stats.backward_error
    }

    /// w += A_now⁻¹ r with r in t1.
    #[inline(always)]
    pub(super) fn refine<M: Madd>(&mut self) {
        let (k, cap) = (self.k, self.cap);
        {
            let (ainv, t1, t2) = (&self.ainv, &self.t1, &mut self.t2);
            cross::<M>(
                k,
                |i| &ainv[i * cap..i * cap + k],
                1,
                |_| &t1[..k],
                |i, _, v| t2[i] = v,
            );
        }
        self.lowrank_correct::<M>();
        for i in 0..k {
            self.w[i] += self.t2[i];
        }
    }

    /// Dense refactorisation: A formed from Φ and H, faer LU, explicit inverse.
    pub(super) fn refactor(&mut self) -> Result<(), NonFiniteWeights> {
        let (k, cap) = (self.k, self.cap);
        self.stats.refactors += 1;
        self.since_refactor = 0;
        self.since_check = 0;
        self.check_interval = 1;
        self.need_refactor = false;
        self.m = 0;
        self.macc = 0;
        let phi = Mat::from_fn(k, k, |i, j| self.phi[i * cap + j]);
        let hphi = Mat::from_fn(k, k, |i, j| {
            self.hrows[i]
                .iter()
                .map(|&(c, h)| h * self.phi[c * cap + j])
                .sum::<f64>()
        });
        let mut a = Mat::<f64>::zeros(k, k);
        faer::linalg::matmul::matmul(
            &mut a,
            Accum::Replace,
            phi.transpose(),
            &hphi,
            1.0,
            Par::Seq,
        );
        let mut scale = (0..k).map(|i| a[(i, i)].abs()).sum::<f64>() / k as f64;
        if !(scale.is_finite() && scale > 0.0) {
            scale = 1.0;
        }
        self.scale_in_use = scale;
        self.beta_in_use = self.cfg.beta() * scale;
        for i in 0..k {
            a[(i, i)] += self.beta_in_use;
            self.diag_a[i] = a[(i, i)];
        }
        self.anorm = a.norm_l2().max(f64::MIN_POSITIVE);
        self.refresh_b::<Plain>();
        let lu = a.partial_piv_lu();
        let ridge_decides = {
            let u = lu.U();
            (0..k)
                .map(|i| u[(i, i)].abs())
                .fold(f64::INFINITY, f64::min)
                <= 10.0 * self.beta_in_use
        };
        if self.cfg.solver() == WeightsSolver::Incremental {
            let inv = lu.inverse();
            for i in 0..k {
                for j in 0..k {
                    self.ainv[i * cap + j] = inv[(i, j)];
                }
            }
        }
        let mut rhs = Mat::from_fn(k, 1, |i, _| self.b[i]);
        lu.solve_in_place(&mut rhs);
        for i in 0..k {
            self.w[i] = rhs[(i, 0)];
        }
        let mut bwd = self.residual::<Plain>();
        let mut sweeps = 0;
        while self.cfg.solver() == WeightsSolver::Incremental
            && bwd > self.cfg.tolerance()
            && sweeps < 1
            && bwd.is_finite()
        {
            self.refine::<Plain>();
            bwd = self.residual::<Plain>();
            sweeps += 1;
        }
        if !(bwd.is_finite() && self.w[..k].iter().all(|x| x.is_finite())) {
            self.stats.ill_conditioned += 1;
            self.need_refactor = true;
            return Err(NonFiniteWeights { k });
        }
        if ridge_decides {
            self.stats.ill_conditioned += 1;
        }
        Ok(())
    }
}
