//! Online LSPI's Woodbury solver: `M⁻¹` kept as the inverse at the last refresh
//! plus low-rank columns, with residual probes, refinement, ridge raising and a
//! dense rebuild when the checks say so.

use super::*;

/// The Woodbury state: `B = M_ref⁻¹`, `W = B U`, `C = I + Vᵀ W`, `g = B z`.
#[derive(Debug, Clone)]
pub(super) struct Woodbury {
    pub(super) b: Mat<f64>,
    pub(super) w: Mat<f64>,
    /// `C`, row-major with stride `cap`.
    pub(super) c: Vec<f64>,
    pub(super) cap: usize,
    pub(super) us: Vec<SparseVec>,
    pub(super) vs: Vec<SparseVec>,
    pub(super) rank: usize,
    pub(super) g: Vec<f64>,
    pub(super) lu: DenseLu,
    pub(super) ccompact: Vec<f64>,
    pub(super) y: Vec<f64>,
    // Refresh buffers (grow-only).
    pub(super) h: Mat<f64>,
    pub(super) mark: Vec<usize>,
    pub(super) stamp: usize,
    pub(super) support: Vec<usize>,
    pub(super) vc: Vec<f64>,
    pub(super) bs: Vec<f64>,
    pub(super) resid: Mat<f64>,
    pub(super) tmp: Vec<f64>,
    /// Residual probes: `PROBES` Rademacher vectors `w_p` (row-major n × PROBES),
    /// `pm = Mᵀ W` (row-major n × PROBES) and `pz = Wᵀ z`, kept current per step.
    pub(super) probes: Vec<f64>,
    pub(super) pm: Vec<f64>,
    pub(super) pz: [f64; PROBES],
    pub(super) refreshes: u64,
}

/// A dense solve with a relative residual above this is treated as singular.
pub(super) const SINGULAR_RESIDUAL: f64 = 1e-4;

/// Random probes of the residual per solve.
pub(super) const PROBES: usize = 8;
/// A probe estimate below this fraction of the tolerance confirms a refinement
/// without an exact residual (8 probes estimate ‖r‖ within a factor of ~2).
pub(super) const PROBE_ACCEPT: f64 = 0.25;

/// The solver of `M θ = z` and its state.
#[derive(Debug, Clone)]
pub(super) enum SolverState {
    /// A dense LU solve of `M` at every update.
    Dense,
    /// The Woodbury inverse of `M`, updated at every transition.
    Woodbury(Box<Woodbury>),
}

impl Woodbury {
    /// `θ = g − W C⁻¹ (Vᵀ g)`. Returns `false` if `C` is singular.
    pub(super) fn solve(&mut self, theta: &mut [f64]) -> bool {
        let wb = self;
        let r = wb.rank;
        theta.copy_from_slice(&wb.g);
        if r == 0 {
            return true;
        }
        wb.ccompact.clear();
        for i in 0..r {
            wb.ccompact
                .extend_from_slice(&wb.c[i * wb.cap..i * wb.cap + r]);
        }
        if !wb.lu.factor(&wb.ccompact, r) {
            return false;
        }
        wb.y.clear();
        wb.y.extend((0..r).map(|l| wb.vs[l].dot(&wb.g)));
        wb.lu.solve(&mut wb.y);
        for l in 0..r {
            let yl = wb.y[l];
            for (t, w) in theta.iter_mut().zip(wb.w.col_as_slice(l)) {
                *t -= yl * w;
            }
        }
        true
    }

    /// Folds the rank-`r` correction into the inverse: `B ← B − W C⁻¹ (Vᵀ B)`; `θ` is
    /// the current solve of `M θ = z`.
    pub(super) fn refresh(&mut self, theta: &[f64], m: &Mat<f64>, z: &[f64]) {
        let n = theta.len();
        let wb = self;
        let r = wb.rank;
        // The rows of B that Vᵀ touches: S = ∪ supp(v_l).
        wb.stamp = wb.stamp.wrapping_add(1);
        wb.support.clear();
        for l in 0..r {
            for &j in &wb.vs[l].idx {
                if wb.mark[j] != wb.stamp {
                    wb.mark[j] = wb.stamp;
                    wb.support.push(j);
                }
            }
        }
        wb.support.sort_unstable();
        let s = wb.support.len();
        // Vᵀ restricted to the columns S (positions by binary search in the sorted S).
        wb.vc.clear();
        wb.vc.resize(r * s, 0.0); // r × s, column-major
        for l in 0..r {
            for (j, val) in wb.vs[l].iter() {
                let t = wb.support.binary_search(&j).expect("in support");
                wb.vc[t * r + l] = val;
            }
        }
        wb.bs.clear();
        wb.bs.resize(s * n, 0.0); // s × n, column-major: rows S of B
        for k in 0..n {
            let col = wb.b.col_as_slice(k);
            let dst = &mut wb.bs[k * s..k * s + s];
            for (d, &j) in dst.iter_mut().zip(&wb.support) {
                *d = col[j];
            }
        }
        let vc = MatRef::from_column_major_slice(&wb.vc, r, s);
        let bs = MatRef::from_column_major_slice(&wb.bs, s, n);
        let mut h = wb.h.as_mut().submatrix_mut(0, 0, r, n);
        matmul(h.as_mut(), Accum::Replace, vc, bs, 1.0, Par::Seq);
        // X = C⁻¹ H (in place in H).
        let cmat = Mat::from_fn(r, r, |i, j| wb.c[i * wb.cap + j]);
        let lu = cmat.partial_piv_lu();
        lu.solve_in_place(h.as_mut());
        let w = wb.w.as_ref().submatrix(0, 0, n, r);
        matmul(wb.b.as_mut(), Accum::Add, w, h.as_ref(), -1.0, Par::Seq);
        // g = B_new z = θ.
        wb.g.copy_from_slice(theta);
        wb.rank = 0;
        wb.refreshes += 1;
        if wb.refreshes % 10 == 0 {
            wb.reset_probes(m, z);
        }
    }

    /// `sqrt(mean_p (w_pᵀ z − (Mᵀ w_p)ᵀ θ)²) / ‖z‖`: an unbiased estimate of the relative
    /// residual's square (`E[(wᵀr)²] = ‖r‖²` for Rademacher `w`) from `PROBES` probes.
    pub(super) fn probe_residual(&self, theta: &[f64], z: &[f64]) -> f64 {
        let wb = self;
        let mut acc = [0.0; PROBES];
        for (j, t) in theta.iter().enumerate() {
            let row = &wb.pm[j * PROBES..(j + 1) * PROBES];
            for p in 0..PROBES {
                acc[p] += row[p] * t;
            }
        }
        let ms: f64 = (0..PROBES)
            .map(|p| (wb.pz[p] - acc[p]).powi(2))
            .sum::<f64>()
            / PROBES as f64;
        let z2: f64 = z.iter().map(|v| v * v).sum();
        if z2 > 0.0 {
            (ms / z2).sqrt()
        } else {
            ms.sqrt()
        }
    }

    /// Recomputes the probes' `Mᵀ W` and `Wᵀ z` exactly (removes accumulated rounding).
    pub(super) fn reset_probes(&mut self, m: &Mat<f64>, z: &[f64]) {
        let n = z.len();
        let wb = self;
        let w = MatRef::from_row_major_slice(&wb.probes, n, PROBES);
        let pm = faer::MatMut::from_row_major_slice_mut(&mut wb.pm, n, PROBES);
        matmul(pm, Accum::Replace, m.as_ref().transpose(), w, 1.0, Par::Seq);
        for p in 0..PROBES {
            wb.pz[p] = (0..n).map(|i| wb.probes[i * PROBES + p] * z[i]).sum();
        }
    }

    /// `θ += M_W⁻¹ (z − M θ)` with the current Woodbury inverse
    /// `M_W⁻¹ = B − W C⁻¹ Vᵀ B` (C's factors are those of the last solve), `M θ`
    /// being already in the residual buffer.
    pub(super) fn refine(&mut self, theta: &mut [f64], z: &[f64]) {
        let n = z.len();
        let wb = self;
        {
            let r = wb.resid.col_as_slice_mut(0);
            for (ri, zi) in r.iter_mut().zip(z) {
                *ri = zi - *ri;
            }
        }
        let r = MatRef::from_column_major_slice(wb.resid.col_as_slice(0), n, 1);
        let t = faer::MatMut::from_column_major_slice_mut(&mut wb.tmp, n, 1);
        matmul(t, Accum::Replace, wb.b.as_ref(), r, 1.0, Par::Seq);
        let rank = wb.rank;
        if rank > 0 {
            wb.y.clear();
            wb.y.extend((0..rank).map(|l| wb.vs[l].dot(&wb.tmp)));
            wb.lu.solve(&mut wb.y);
            for l in 0..rank {
                let yl = wb.y[l];
                for (t, w) in wb.tmp.iter_mut().zip(wb.w.col_as_slice(l)) {
                    *t -= yl * w;
                }
            }
        }
        for (t, c) in theta.iter_mut().zip(&wb.tmp) {
            *t += c;
        }
        // Carry the correction δ into g, so that the next Woodbury solves start
        // from it instead of repeating the error of B: θ = P g with
        // P = I − W C⁻¹ Vᵀ, whose inverse is I + W Vᵀ (C = I + VᵀW), so
        // g += δ + W (Vᵀ δ) gives P g = θ + δ.
        for (g, c) in wb.g.iter_mut().zip(&wb.tmp) {
            *g += c;
        }
        for l in 0..rank {
            let vd = wb.vs[l].dot(&wb.tmp);
            if vd != 0.0 {
                for (g, w) in wb.g.iter_mut().zip(wb.w.col_as_slice(l)) {
                    *g += vd * w;
                }
            }
        }
    }

    /// `‖M θ − z‖ / ‖z‖` (‖M θ − z‖ when z = 0), computed in the residual buffer.
    pub(super) fn relative_residual(&mut self, m: &Mat<f64>, theta: &[f64], z: &[f64]) -> f64 {
        let theta = MatRef::from_column_major_slice(theta, theta.len(), 1);
        matmul(
            self.resid.as_mut(),
            Accum::Replace,
            m.as_ref(),
            theta,
            1.0,
            Par::Seq,
        );
        rel(self.resid.col_as_slice(0), z)
    }
}

impl OnlineLspiAgent {
    /// Raises the ridge of `M` for good until a dense solve is sound (finite θ,
    /// relative residual at most [`SINGULAR_RESIDUAL`]); θ is that solve. Tries
    /// `δ' = max(δ, 1e-12 s) · 10^k`, `k = 0..=12`, and keeps the last if none is sound.
    pub(super) fn raise_ridge(&mut self) {
        let n = self.n;
        let mut s = (0..n)
            .map(|i| (self.m[(i, i)] - self.ridge).abs())
            .sum::<f64>()
            / n.max(1) as f64;
        if !(s.is_finite() && s > 0.0) {
            s = 1.0;
        }
        let base = self.ridge.max(1e-12 * s);
        for k in 0..=12 {
            let ridge = base * 10f64.powi(k);
            if ridge <= self.ridge {
                continue;
            }
            let extra = ridge - self.ridge;
            for i in 0..n {
                self.m[(i, i)] += extra;
            }
            if let SolverState::Woodbury(wb) = &mut self.solver {
                // Mᵀ W of the probes gains extra · W.
                for (pm, w) in wb.pm.iter_mut().zip(&wb.probes) {
                    *pm += extra * w;
                }
            }
            self.ridge = ridge;
            let lu = self.m.partial_piv_lu();
            let mut rhs = Mat::from_fn(n, 1, |i, _| self.z[i]);
            lu.solve_in_place(rhs.as_mut());
            self.theta.copy_from_slice(rhs.col_as_slice(0));
            let res = self.relative_residual_alloc();
            self.residual = Some(res);
            if res <= SINGULAR_RESIDUAL && self.theta.iter().all(|t| t.is_finite()) {
                break;
            }
        }
    }

    /// Rebuilds `B = M⁻¹` densely (the fallback), re-solves θ, counts the event.
    pub(super) fn rebuild_inverse(&mut self) {
        self.ill_conditioned += 1;
        let mut lu = self.m.partial_piv_lu();
        let mut rhs = Mat::from_fn(self.n, 1, |i, _| self.z[i]);
        lu.solve_in_place(rhs.as_mut());
        self.theta.copy_from_slice(rhs.col_as_slice(0));
        let res = self.relative_residual_alloc();
        if !(res <= SINGULAR_RESIDUAL) || self.theta.iter().any(|t| !t.is_finite()) {
            self.raise_ridge();
            lu = self.m.partial_piv_lu();
        }
        if let SolverState::Woodbury(wb) = &mut self.solver {
            wb.b = lu.inverse();
            wb.g.copy_from_slice(&self.theta);
            wb.rank = 0;
            wb.reset_probes(&self.m, &self.z);
        }
        self.residual = Some(self.relative_residual());
    }

    /// `‖M θ − z‖ / ‖z‖` (‖M θ − z‖ when z = 0), using the Woodbury buffer.
    pub(super) fn relative_residual(&mut self) -> f64 {
        match &mut self.solver {
            SolverState::Woodbury(wb) => wb.relative_residual(&self.m, &self.theta, &self.z),
            SolverState::Dense => self.relative_residual_alloc(),
        }
    }

    pub(super) fn relative_residual_alloc(&self) -> f64 {
        let theta = MatRef::from_column_major_slice(&self.theta, self.n, 1);
        let mt = &self.m * theta;
        rel(mt.col_as_slice(0), &self.z)
    }
}

pub(super) fn rel(mt: &[f64], z: &[f64]) -> f64 {
    let (mut r2, mut z2) = (0.0, 0.0);
    for (a, b) in mt.iter().zip(z) {
        r2 += (a - b) * (a - b);
        z2 += b * b;
    }
    if z2 > 0.0 {
        (r2 / z2).sqrt()
    } else {
        r2.sqrt()
    }
}
