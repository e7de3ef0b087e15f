//! Least-squares evaluation over the clusters (Eqs. 21–25, `method.md` §4).
//!
//! The weights of Eq. 24, `w = (ΦᵀHΦ + βI)⁻¹ ΦᵀR̄`, are recomputed at every
//! step. Per step only a few things change — the winner's row and column of Φ
//! (Eq. 23), the departing cluster's row of H and its R̄, and sometimes a new
//! cluster that borders the system — so the change of `A = ΦᵀHΦ + βI` has rank
//! ≤ 6. [`Evaluation`] keeps an explicit `A_0⁻¹` of the system as it was at the
//! last *flush*, and all the changes since as Woodbury columns, `A = A_0 + UVᵀ`:
//! a solve needs `A_0⁻¹` only for the new columns of `X = A_0⁻¹U` and for
//! `A_0⁻¹r` (one read-only pass), the capacitance `S = I + VᵀX` grows by a
//! border whose inverse is extended blockwise, and every few steps `A_0⁻¹` is
//! brought up to date in one blocked product (faer matmul). Each solve
//! warm-starts from the previous weights. The residual of the **true** current
//! system (A applied through Φ and the sparse H, never from a drifting copy) is
//! checked after every solve while the Woodbury solves need refining, after a
//! new cluster joins, and otherwise every 2nd, then every 4th, … up to every
//! `check_every`-th solve (default 4); a check refines iteratively when needed, and the next
//! solve's right-hand side starts from the checked residual, so an unchecked
//! solve's rounding is taken back in at the next check. A dense refactorisation
//! (faer LU) happens when the residual, a counter, the size of the pending
//! update or the ridge scale says so.
//!
//! **The ridge.** β = `beta` × the mean absolute diagonal of ΦᵀHΦ *measured at
//! the last dense refactorisation* ([`Evaluation::beta_in_use`]); a refactor is
//! forced whenever the current mean diagonal (tracked incrementally) leaves
//! [½, 2]× the scale in use. Recomputing the scale at every step would be a
//! full-rank change of A at every step. The dense reference solve must use the
//! same β, which is why it is exposed.
//!
//! [`dense_reference`] is an honest fresh solve of the same system: Φ from the
//! clusters, H and R̄ from the model, ΦᵀHΦ formed by a dense product, faer LU.
//!
//! **Cost per step** (k clusters, m ≈ 5 new columns, p ≤ 64 accumulated): one
//! pass over Φ for the products of the Φ change; one read-only pass over `A_0⁻¹`
//! (the non-unit new columns of X and `A_0⁻¹r`; a unit column `a e_c` is a
//! column read); O(k·p·m) for the border of S and O(p²m) for its inverse; two
//! passes over Φ for the residual of the true system when it is checked; and,
//! amortised, `2 m k²`
//! multiply-adds of blocked products for the flush (`Ỹ = A_0⁻ᵀV`, then
//! `A_0⁻ᵀ −= Ỹ S⁻ᵀ Xᵀ`) every `clamp(k/5, 16, 64)` columns. At k = 400 the
//! matrices (1.3 MB each) do not fit together in L2 and the passes are bound by
//! memory bandwidth; the kernels work on register blocks of 4 rows × up to 3
//! vectors so that every loaded chunk serves several multiply-adds. AVX2 + FMA
//! kernels are chosen at run time (`EMRL_NO_SIMD`
//! forces the portable ones). A dense refactorisation (O(k³)) happens every
//! `refactor_every` solves, when the ridge scale drifts, when a solve brings more
//! than 48 new columns or 112 are pending, when a refined residual stays above
//! 1e-12, and for k ≤ 12; it allocates, as may the flush's blocked products
//! (faer's packing buffers); the rest of the per-step path does not.

use super::mixture::Mixture;
use super::model::ClusterModel;
use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Accum, Mat, Par};

/// How the weights are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Solver {
    /// Woodbury updates of an explicit inverse, with residual checks (default).
    Incremental,
    /// A dense refactorisation at every solve (the reference; O(k³) per step).
    Dense,
    /// No weights: the cluster values of Eq. 21 by prioritized sweeping on the
    /// sparse H ([`super::values::ClusterValues`]), read out on `v`.
    Values,
}

/// Checked configuration of the evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalConfig {
    /// Ridge β relative to the mean absolute diagonal of ΦᵀHΦ (default 1e-6).
    pub beta: f64,
    pub solver: Solver,
    /// Incremental solves between forced dense refactorisations.
    pub refactor_every: usize,
    /// Normwise backward error `‖b−Aw‖/(‖A‖_F‖w‖+‖b‖)` above which a solve is refined.
    pub tolerance: f64,
    /// At most this many incremental solves between residual checks against the
    /// true system (every solve is checked while solves need refining).
    pub check_every: usize,
    /// `values` only: backups per solve at most.
    pub max_backups: usize,
    /// `values` only: the exploration bonus b (0: none).
    pub bonus: f64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            beta: 1e-6,
            solver: Solver::Incremental,
            refactor_every: 2000,
            tolerance: 1e-15,
            check_every: 4,
            max_backups: 100_000,
            bonus: 0.0,
        }
    }
}

/// Up to this many clusters every solve is dense (cheap, and robust while k is tiny).
const SMALL_K: usize = 12;
/// Capacity of the accumulated Woodbury columns (a solve that would exceed it
/// refactorises densely).
const MAX_PEND: usize = 112;
/// Columns pushed in one solve above which a dense refactorisation is preferred.
const MAX_RANK: usize = 48;
/// Refinement sweeps before giving up and refactorising.
const MAX_REFINE: usize = 3;
/// Backward error above which a refined incremental solve is rejected.
const REJECT: f64 = 1e-12;

/// Counters and the last solve's quality.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolveStats {
    /// `‖b − Aw‖ / ‖b‖` of the last checked solve (0 when b = 0); see
    /// [`EvalConfig::check_every`].
    pub residual: f64,
    /// `‖b − Aw‖ / (‖A‖_F ‖w‖ + ‖b‖)` of the last checked solve.
    pub backward_error: f64,
    pub solves: u64,
    pub refactors: u64,
    pub refinements: u64,
    /// Incremental solves rejected (residual or singular capacitance) and redone densely.
    pub rejected: u64,
    /// Dense solves that the ridge decided (the smallest LU pivot of `A + βI` at
    /// most `10 β`: `ΦᵀHΦ` singular or nearly so), or whose result was not finite.
    pub ill_conditioned: u64,
}

/// Error of a solve that produced non-finite weights.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the weights of Eq. 24 are not finite (k = {k})")]
pub struct NonFiniteWeights {
    pub k: usize,
}

/// `pub fn $name(&mut self, args) -> ret` running `$imp::<Fused>` through the
/// AVX2 + FMA entry point `$fma` when the CPU has the features (detected once,
/// in `Evaluation::simd`), and `$imp::<Plain>` otherwise.
macro_rules! simd_dispatch {
    ($(#[$doc:meta])* $name:ident / $fma:ident => $imp:ident ($($arg:ident: $ty:ty),*) $(-> $ret:ty)?) => {
        $(#[$doc])*
        pub fn $name(&mut self, $($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            match self.simd {
                // SAFETY: `simd` is set only when the CPU has the features.
                Simd::Avx2 => return unsafe { self.$fma($($arg),*) },
                Simd::None => {}
            }
            self.$imp::<Plain>($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn $fma(&mut self, $($arg: $ty),*) $(-> $ret)? {
            self.$imp::<Fused>($($arg),*)
        }
    };
}

/// Φ, H, R̄ and the weights of Eq. 24, kept up to date incrementally.
#[derive(Debug, Clone)]
pub struct Evaluation {
    cfg: EvalConfig,
    k: usize,
    cap: usize,
    /// Φ, row-major with stride `cap`: `phi[j*cap + j'] = [Φ]_{j j'}`.
    phi: Vec<f64>,
    hrows: Vec<Vec<(usize, f64)>>,
    rbar: Vec<f64>,
    /// Approximate A⁻¹, row-major with stride `cap`.
    ainv: Vec<f64>,
    w: Vec<f64>,
    /// `A w` of the last solve.
    q: Vec<f64>,
    b: Vec<f64>,
    /// Diagonal of A as represented (updated with the pending columns at solve time).
    diag_a: Vec<f64>,
    beta_in_use: f64,
    scale_in_use: f64,
    anorm: f64,
    /// Accumulated Woodbury columns: `A_now = A_0 + Σ_l U_l V_lᵀ`, column l at
    /// `l*cap`, where `ainv` holds `A_0⁻¹` (as of the last flush or refactorisation).
    ucol: Vec<f64>,
    vcol: Vec<f64>,
    /// Columns pushed in all; the first `macc` have `X = A_0⁻¹U` and `S⁻¹` computed.
    m: usize,
    macc: usize,
    /// `X = A_0⁻¹ U`, column l at `l*cap`.
    xcol: Vec<f64>,
    /// Pending columns that are multiples of a unit vector (`U_l = a e_c`, `V_l = e_c`):
    /// their products with A⁻¹ are a column or a row of it, no multiply-adds.
    uunit: [Option<(usize, f64)>; MAX_PEND],
    vunit: [Option<usize>; MAX_PEND],
    need_refactor: bool,
    b_fresh: bool,
    dirty: bool,
    since_refactor: usize,
    /// Incremental solves since the last residual check against the true system.
    since_check: usize,
    /// Current interval between checks (1 after a check that needed refinement).
    check_interval: usize,
    /// The next solve is checked whatever the interval: a new cluster borders the
    /// system with a capacitance pivot of about β/scale, whose solve loses accuracy.
    force_check: bool,
    stats: SolveStats,
    /// Vector kernels detected at run time.
    simd: Simd,
    // scratch
    old_row: Vec<f64>,
    old_col: Vec<f64>,
    su: Vec<f64>,
    sv: Vec<f64>,
    hv: Vec<f64>,
    htv: Vec<f64>,
    t1: Vec<f64>,
    t2: Vec<f64>,
    t3: Vec<f64>,
    hbuf: Vec<(usize, f64)>,
    /// Flush scratch: `Ỹ = A_0⁻ᵀ V` and `Ỹ S⁻ᵀ`, column l at `l*cap`.
    ytil: Vec<f64>,
    wt: Vec<f64>,
    /// The capacitance `S = I + VᵀX` and its inverse (row-major, stride `MAX_PEND`),
    /// extended by bordering as columns are added.
    smat: Vec<f64>,
    sinv: Vec<f64>,
    /// Bordering scratch.
    ebuf: Vec<f64>,
    gbuf: Vec<f64>,
    sig: Vec<f64>,
    sigi: Vec<f64>,
    small_f: Vec<f64>,
    small: Vec<f64>,
}

impl Evaluation {
    pub fn new(cfg: EvalConfig) -> Self {
        Evaluation {
            cfg,
            k: 0,
            cap: 0,
            phi: Vec::new(),
            hrows: Vec::new(),
            rbar: Vec::new(),
            ainv: Vec::new(),
            w: Vec::new(),
            q: Vec::new(),
            b: Vec::new(),
            diag_a: Vec::new(),
            beta_in_use: cfg.beta,
            scale_in_use: 1.0,
            anorm: 1.0,
            ucol: Vec::new(),
            vcol: Vec::new(),
            m: 0,
            macc: 0,
            xcol: Vec::new(),
            uunit: [None; MAX_PEND],
            vunit: [None; MAX_PEND],
            need_refactor: true,
            b_fresh: false,
            dirty: false,
            since_refactor: 0,
            since_check: 0,
            check_interval: 1,
            force_check: false,
            stats: SolveStats::default(),
            simd: simd_available(),
            old_row: Vec::new(),
            old_col: Vec::new(),
            su: Vec::new(),
            sv: Vec::new(),
            hv: Vec::new(),
            htv: Vec::new(),
            t1: Vec::new(),
            t2: Vec::new(),
            t3: Vec::new(),
            hbuf: Vec::new(),
            ytil: Vec::new(),
            wt: Vec::new(),
            smat: vec![0.0; MAX_PEND * MAX_PEND],
            sinv: vec![0.0; MAX_PEND * MAX_PEND],
            ebuf: vec![0.0; MAX_PEND * MAX_PEND],
            gbuf: vec![0.0; MAX_PEND * MAX_PEND],
            sig: vec![0.0; MAX_PEND * MAX_PEND],
            sigi: vec![0.0; MAX_PEND * MAX_PEND],
            small_f: vec![0.0; MAX_PEND * MAX_PEND],
            small: vec![0.0; 2 * MAX_PEND],
        }
    }

    pub fn config(&self) -> &EvalConfig {
        &self.cfg
    }
    /// Switches the solver (the next solve refactorises densely).
    pub fn set_solver(&mut self, solver: Solver) {
        if solver != self.cfg.solver {
            self.cfg.solver = solver;
            self.need_refactor = true;
        }
    }
    /// Number of clusters k.
    pub fn len(&self) -> usize {
        self.k
    }
    pub fn is_empty(&self) -> bool {
        self.k == 0
    }
    /// The weights w of Eq. 24 (as of the last [`Evaluation::solve`]).
    pub fn weights(&self) -> &[f64] {
        &self.w[..self.k]
    }
    /// The clusters' values `(Φw)_j` — the cluster-level Q of Eq. 21 as the
    /// weights represent it — into `out` (resized to k).
    pub fn cluster_values(&self, out: &mut Vec<f64>) {
        let (k, cap) = (self.k, self.cap);
        out.clear();
        out.extend((0..k).map(|j| {
            self.phi[j * cap..j * cap + k]
                .iter()
                .zip(&self.w[..k])
                .map(|(p, w)| p * w)
                .sum::<f64>()
        }));
    }
    /// The ridge β actually added to the diagonal (see the module docs).
    pub fn beta_in_use(&self) -> f64 {
        self.beta_in_use
    }
    pub fn stats(&self) -> &SolveStats {
        &self.stats
    }
    /// `[Φ]_{j j'}` as maintained.
    pub fn phi(&self, j: usize, jp: usize) -> f64 {
        self.phi[j * self.cap + jp]
    }
    /// Row j of H as maintained.
    pub fn h_row(&self, j: usize) -> &[(usize, f64)] {
        &self.hrows[j]
    }
    pub fn rbar(&self) -> &[f64] {
        &self.rbar[..self.k]
    }

    /// The Bellman residual of the cluster model, `‖HΦw − R̄‖ / ‖R̄‖` (O(k²), on demand).
    pub fn bellman_residual(&self) -> f64 {
        let k = self.k;
        let mut y = vec![0.0; k];
        for (i, yi) in y.iter_mut().enumerate() {
            *yi = dot::<Plain>(&self.phi[i * self.cap..i * self.cap + k], &self.w[..k]);
        }
        let mut num = 0.0;
        let mut den = 0.0;
        for i in 0..k {
            let hy: f64 = self.hrows[i].iter().map(|&(c, h)| h * y[c]).sum();
            num += (hy - self.rbar[i]).powi(2);
            den += self.rbar[i].powi(2);
        }
        if den == 0.0 {
            num.sqrt()
        } else {
            (num / den).sqrt()
        }
    }

    fn ensure_capacity(&mut self, need: usize) {
        if need <= self.cap {
            return;
        }
        // the row stride is kept off multiples of 4 KiB (4K aliasing between rows)
        let new_cap = need.max(2 * self.cap).max(16) + 12;
        let old = self.cap;
        let k = self.k;
        let relayout = |v: &Vec<f64>, rows: usize| {
            let mut out = vec![0.0; new_cap * new_cap.max(rows)];
            for i in 0..rows {
                out[i * new_cap..i * new_cap + k].copy_from_slice(&v[i * old..i * old + k]);
            }
            out
        };
        self.phi = relayout(&self.phi, k);
        self.ainv = relayout(&self.ainv, k);
        let mut u = vec![0.0; MAX_PEND * new_cap];
        let mut v = vec![0.0; MAX_PEND * new_cap];
        let mut x = vec![0.0; MAX_PEND * new_cap];
        for l in 0..self.m {
            u[l * new_cap..l * new_cap + k].copy_from_slice(&self.ucol[l * old..l * old + k]);
            v[l * new_cap..l * new_cap + k].copy_from_slice(&self.vcol[l * old..l * old + k]);
        }
        for l in 0..self.macc {
            x[l * new_cap..l * new_cap + k].copy_from_slice(&self.xcol[l * old..l * old + k]);
        }
        self.ucol = u;
        self.vcol = v;
        self.xcol = x;
        self.ytil = vec![0.0; MAX_PEND * new_cap];
        for buf in [
            &mut self.w,
            &mut self.q,
            &mut self.b,
            &mut self.diag_a,
            &mut self.rbar,
            &mut self.old_row,
            &mut self.old_col,
            &mut self.su,
            &mut self.sv,
            &mut self.hv,
            &mut self.htv,
            &mut self.t1,
            &mut self.t2,
            &mut self.t3,
        ] {
            buf.resize(new_cap, 0.0);
        }
        self.wt = vec![0.0; MAX_PEND * new_cap];
        self.cap = new_cap;
    }

    fn pairs_enabled(&self) -> bool {
        self.cfg.solver == Solver::Incremental && !self.need_refactor
    }

    /// Appends a Woodbury pair from the scratch buffers `u`, `v` (length k).
    fn push_pair(&mut self, u: &[f64], v: &[f64]) {
        if self.m >= MAX_PEND || self.m - self.macc >= MAX_RANK {
            self.need_refactor = true;
            return;
        }
        let (k, cap, l) = (self.k, self.cap, self.m);
        self.ucol[l * cap..l * cap + k].copy_from_slice(&u[..k]);
        self.vcol[l * cap..l * cap + k].copy_from_slice(&v[..k]);
        self.uunit[l] = None;
        self.vunit[l] = None;
        self.m += 1;
    }

    fn push_unit_pair(&mut self, c: usize, alpha: f64, v_is_unit: bool, other: &[f64]) {
        // helper for pairs with one unit side; `other` has length k
        let k = self.k;
        let mut e = std::mem::take(&mut self.t3);
        e[..k].iter_mut().for_each(|x| *x = 0.0);
        e[c] = alpha;
        let l = self.m;
        if v_is_unit {
            self.push_pair(other, &e);
        } else {
            self.push_pair(&e, other);
        }
        if self.m > l {
            if v_is_unit {
                self.vunit[l] = Some(c);
            } else {
                self.uunit[l] = Some((c, alpha));
            }
        }
        self.t3 = e;
    }

    /// A new cluster (index k) joins the system with a zero row and column of Φ,
    /// the row `e_k` of H and R̄ = 0; call [`Evaluation::cluster_changed`] for it
    /// next (after any [`Evaluation::h_row_changed`] of the same step).
    pub fn grow(&mut self) {
        let c = self.k;
        self.ensure_capacity(c + 1);
        self.k += 1;
        let (k, cap) = (self.k, self.cap);
        for j in 0..k {
            self.phi[c * cap + j] = 0.0;
            self.phi[j * cap + c] = 0.0;
            self.ainv[c * cap + j] = 0.0;
            self.ainv[j * cap + c] = 0.0;
        }
        if self.hrows.len() < k {
            self.hrows.push(Vec::with_capacity(8));
        }
        self.hrows[c].clear();
        self.hrows[c].push((c, 1.0));
        self.rbar[c] = 0.0;
        self.w[c] = 0.0;
        self.q[c] = 0.0;
        self.b[c] = 0.0;
        for l in 0..self.m {
            self.ucol[l * cap + c] = 0.0;
            self.vcol[l * cap + c] = 0.0;
        }
        // A_0 is bordered by diag(s): the new row of X = A_0⁻¹U is (1/s)·U[c,:] = 0
        for l in 0..self.macc {
            self.xcol[l * cap + c] = 0.0;
        }
        self.dirty = true;
        self.force_check = true;
        // Represented: diag(A, s) with inverse diag(A⁻¹, 1/s); the true new diagonal
        // (zero Φ row and column) is β, so push the pair ((β − s) e_c, e_c).
        let s = self.scale_in_use.max(f64::MIN_POSITIVE);
        self.ainv[c * cap + c] = 1.0 / s;
        self.diag_a[c] = s;
        if self.pairs_enabled() {
            let mut e = std::mem::take(&mut self.t2);
            e[..k].iter_mut().for_each(|x| *x = 0.0);
            e[c] = 1.0;
            let mut f = std::mem::take(&mut self.t1);
            f[..k].iter_mut().for_each(|x| *x = 0.0);
            f[c] = self.beta_in_use - s;
            let l = self.m;
            self.push_pair(&f, &e);
            if self.m > l {
                self.uunit[l] = Some((c, self.beta_in_use - s));
                self.vunit[l] = Some(c);
            }
            self.t1 = f;
            self.t2 = e;
        }
    }

    simd_dispatch! {
        /// Cluster `p`'s departures changed in the model: refresh its row of H and R̄(p).
        h_row_changed / h_row_changed_fma => h_row_changed_impl(p: usize, model: &ClusterModel)
    }

    #[inline(always)]
    fn h_row_changed_impl<M: Madd>(&mut self, p: usize, model: &ClusterModel) {
        let k = self.k;
        let cap = self.cap;
        let mut buf = std::mem::take(&mut self.hbuf);
        model.h_row(p, &mut buf);
        if self.pairs_enabled() {
            // ΔA = Φᵀ e_p hᵀ Φ with h = new row − old row: the pair (Φ[p,:], Φᵀh).
            let t = &mut self.t1;
            t[..k].iter_mut().for_each(|x| *x = 0.0);
            for &(col, coef) in &buf {
                axpy::<M>(coef, &self.phi[col * cap..col * cap + k], &mut t[..k]);
            }
            for &(col, coef) in &self.hrows[p] {
                axpy::<M>(-coef, &self.phi[col * cap..col * cap + k], &mut t[..k]);
            }
            self.su[..k].copy_from_slice(&self.phi[p * cap..p * cap + k]);
            let (su, t1) = (std::mem::take(&mut self.su), std::mem::take(&mut self.t1));
            self.push_pair(&su, &t1);
            self.su = su;
            self.t1 = t1;
        }
        std::mem::swap(&mut self.hrows[p], &mut buf);
        self.hbuf = buf;
        self.rbar[p] = model.rbar(p);
        self.b_fresh = false;
        self.dirty = true;
    }

    simd_dispatch! {
        /// Cluster `c`'s μ, Σ or ρ changed: recompute its row and column of Φ (Eq. 23)
        /// and push the rank-4 change of A.
        cluster_changed / cluster_changed_fma => cluster_changed_impl(c: usize, mix: &Mixture)
    }

    #[inline(always)]
    fn cluster_changed_impl<M: Madd>(&mut self, c: usize, mix: &Mixture) {
        let k = self.k;
        let cap = self.cap;
        debug_assert_eq!(mix.len(), k);
        for j in 0..k {
            self.old_row[j] = self.phi[c * cap + j];
            self.old_col[j] = self.phi[j * cap + c];
        }
        for j in 0..k {
            self.phi[c * cap + j] = mix.phi_entry(c, j);
        }
        for j in 0..k {
            self.phi[j * cap + c] = mix.phi_entry(j, c);
        }
        self.dirty = true;
        if !self.pairs_enabled() {
            self.b_fresh = false;
            return;
        }
        // Φ_new = Φ_old + e_c uᵀ + v e_cᵀ (v_c = 0).
        for j in 0..k {
            self.su[j] = self.phi[c * cap + j] - self.old_row[j];
            self.sv[j] = self.phi[j * cap + c] - self.old_col[j];
        }
        self.sv[c] = 0.0;
        // hv = H v, htv = Hᵀ v
        self.htv[..k].iter_mut().for_each(|x| *x = 0.0);
        for i in 0..k {
            let mut acc = 0.0;
            let vi = self.sv[i];
            for &(col, coef) in &self.hrows[i] {
                acc += coef * self.sv[col];
                self.htv[col] += coef * vi;
            }
            self.hv[i] = acc;
        }
        // One pass over Φ_new: t1 = Φᵀ htv, t2 = Φᵀ hv, b = Φᵀ R̄.
        {
            let (t1, t2, b) = (&mut self.t1[..k], &mut self.t2[..k], &mut self.b[..k]);
            t1.iter_mut()
                .chain(t2.iter_mut())
                .chain(b.iter_mut())
                .for_each(|x| *x = 0.0);
            let (phi, htv, hv, rbar) = (&self.phi, &self.htv, &self.hv, &self.rbar);
            rows_axpy::<M, 3>(
                k,
                |i| &phi[i * cap..i * cap + k],
                |i| [htv[i], hv[i], rbar[i]],
                [t1, t2, b],
            );
        }
        self.b_fresh = true;
        let hvc = self.hv[c];
        let vhv = dot::<M>(&self.sv[..k], &self.hv[..k]);
        let htvc = self.htv[c];
        // p2 = Φ_oldᵀ H v = Φ_newᵀ hv − u hv_c − e_c (v·hv)   (into t2)
        for j in 0..k {
            self.t2[j] -= self.su[j] * hvc;
        }
        self.t2[c] -= vhv;
        // rowc = Φ_newᵀ Hᵀ e_c = Σ_{j'} H[c,j'] Φ_new[j',:]   (into hv, no longer needed)
        self.hv[..k].iter_mut().for_each(|x| *x = 0.0);
        for &(col, coef) in &self.hrows[c] {
            axpy::<M>(coef, &self.phi[col * cap..col * cap + k], &mut self.hv[..k]);
        }
        // colc = Φ_oldᵀ H e_c = Σ_j H[j,c] Φ_new[j,:] − H[c,c] u − (Hᵀv)_c e_c   (into htv)
        self.htv[..k].iter_mut().for_each(|x| *x = 0.0);
        let mut hcc = 0.0;
        for i in 0..k {
            for &(col, coef) in &self.hrows[i] {
                if col == c {
                    axpy::<M>(coef, &self.phi[i * cap..i * cap + k], &mut self.htv[..k]);
                    if i == c {
                        hcc += coef;
                    }
                }
            }
        }
        for j in 0..k {
            self.htv[j] -= hcc * self.su[j];
        }
        self.htv[c] -= htvc;
        // ΔA = u rowcᵀ + e_c p1ᵀ + colc uᵀ + p2 e_cᵀ
        let (su, hv, t1, t2, htv) = (
            std::mem::take(&mut self.su),
            std::mem::take(&mut self.hv),
            std::mem::take(&mut self.t1),
            std::mem::take(&mut self.t2),
            std::mem::take(&mut self.htv),
        );
        self.push_pair(&su, &hv);
        self.push_unit_pair(c, 1.0, false, &t1);
        self.push_pair(&htv, &su);
        self.push_unit_pair(c, 1.0, true, &t2);
        self.su = su;
        self.hv = hv;
        self.t1 = t1;
        self.t2 = t2;
        self.htv = htv;
    }

    simd_dispatch! {
        /// Recomputes the weights of Eq. 24 for the current Φ, H and R̄.
        solve / solve_fma => solve_impl() -> Result<(), NonFiniteWeights>
    }

    #[inline(always)]
    fn solve_impl<M: Madd>(&mut self) -> Result<(), NonFiniteWeights> {
        if !self.dirty {
            return Ok(());
        }
        self.stats.solves += 1;
        let forced = self.cfg.solver == Solver::Dense
            || self.need_refactor
            || self.k <= SMALL_K
            || self.since_refactor >= self.cfg.refactor_every;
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
    fn incremental<M: Madd>(&mut self) -> bool {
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
            while bwd > self.cfg.tolerance && sweeps < MAX_REFINE {
                self.refine::<M>();
                bwd = self.residual::<M>();
                sweeps += 1;
                self.stats.refinements += 1;
            }
            // Checks grow sparser (up to `check_every`) while the Woodbury solves
            // meet the tolerance unrefined, and return to every solve when they do not.
            self.check_interval = if sweeps == 0 {
                (2 * self.check_interval).min(self.cfg.check_every)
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
    fn flush_at(&self) -> usize {
        (self.k / 5).clamp(16, 64)
    }

    /// `A_0⁻¹ ← A_0⁻¹ − X S⁻¹ (Vᵀ A_0⁻¹)`, as blocked products (faer matmul) on the
    /// transposed views: `A_0⁻ᵀ −= (A_0⁻ᵀ V) S⁻ᵀ Xᵀ`. Then no column is pending.
    fn flush(&mut self) {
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
    fn border_inverse(&mut self, m0: usize, m: usize) -> bool {
        use faer::linalg::matmul::matmul;
        use faer::{MatMut, MatRef};
        const P: usize = MAX_PEND;
        let n = m - m0;
        if n == 0 {
            return true;
        }
        // Row-major views with row stride P (faer's small-matrix kernels).
        fn view(v: &[f64], r: usize, c: usize) -> MatRef<'_, f64> {
            MatRef::from_row_major_slice_with_stride(v, r, c, P)
        }
        // (faer 0.24's `MatMut::from_row_major_slice_with_stride_mut` lays the
        // slice out column-major, so the mutable views are built transposed.)
        fn rm_mut(v: &mut [f64], r: usize, c: usize, stride: usize) -> MatMut<'_, f64> {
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
    fn lowrank_correct<M: Madd>(&mut self) {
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
    fn refresh_b<M: Madd>(&mut self) {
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
    fn residual<M: Madd>(&mut self) -> f64 {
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
    fn refine<M: Madd>(&mut self) {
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
    fn refactor(&mut self) -> Result<(), NonFiniteWeights> {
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
        self.beta_in_use = self.cfg.beta * scale;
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
        if self.cfg.solver == Solver::Incremental {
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
        while self.cfg.solver == Solver::Incremental
            && bwd > self.cfg.tolerance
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

/// The dense system `A = ΦᵀHΦ + βI`, `b = ΦᵀR̄` built afresh from the clusters and the model.
pub fn dense_system(mix: &Mixture, model: &ClusterModel, beta: f64) -> (Mat<f64>, Vec<f64>) {
    let k = mix.len();
    let phi = Mat::from_fn(k, k, |i, j| mix.phi_entry(i, j));
    let mut h = Mat::<f64>::zeros(k, k);
    let mut row = Vec::new();
    let mut rbar = vec![0.0; k];
    for i in 0..k {
        model.h_row(i, &mut row);
        for &(c, v) in &row {
            h[(i, c)] += v;
        }
        rbar[i] = model.rbar(i);
    }
    let mut hphi = Mat::<f64>::zeros(k, k);
    faer::linalg::matmul::matmul(&mut hphi, Accum::Replace, &h, &phi, 1.0, Par::Seq);
    let mut a = Mat::<f64>::zeros(k, k);
    faer::linalg::matmul::matmul(
        &mut a,
        Accum::Replace,
        phi.transpose(),
        &hphi,
        1.0,
        Par::Seq,
    );
    for i in 0..k {
        a[(i, i)] += beta;
    }
    let b = (0..k)
        .map(|j| (0..k).map(|i| phi[(i, j)] * rbar[i]).sum())
        .collect();
    (a, b)
}

/// The weights of Eq. 24 by a fresh dense solve (faer LU) of [`dense_system`].
pub fn dense_reference(mix: &Mixture, model: &ClusterModel, beta: f64) -> Vec<f64> {
    let (a, b) = dense_system(mix, model, beta);
    let k = b.len();
    let mut rhs = Mat::from_fn(k, 1, |i, _| b[i]);
    a.partial_piv_lu().solve_in_place(&mut rhs);
    (0..k).map(|i| rhs[(i, 0)]).collect()
}

/// Inverts a small m×m matrix by Gauss–Jordan with partial pivoting; false if singular.
fn invert_small(a: &mut [f64], inv: &mut [f64], m: usize) -> bool {
    let amax = a.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
    if !(amax.is_finite() && amax > 0.0) {
        return false;
    }
    for i in 0..m {
        for j in 0..m {
            inv[i * m + j] = if i == j { 1.0 } else { 0.0 };
        }
    }
    for col in 0..m {
        let mut piv = col;
        for r in col + 1..m {
            if a[r * m + col].abs() > a[piv * m + col].abs() {
                piv = r;
            }
        }
        let p = a[piv * m + col];
        if !(p.abs() > 1e-13 * amax) {
            return false;
        }
        if piv != col {
            for j in 0..m {
                a.swap(piv * m + j, col * m + j);
                inv.swap(piv * m + j, col * m + j);
            }
        }
        let ip = 1.0 / p;
        for j in 0..m {
            a[col * m + j] *= ip;
            inv[col * m + j] *= ip;
        }
        for r in 0..m {
            if r != col {
                let f = a[r * m + col];
                if f != 0.0 {
                    for j in 0..m {
                        a[r * m + j] -= f * a[col * m + j];
                        inv[r * m + j] -= f * inv[col * m + j];
                    }
                }
            }
        }
    }
    true
}

/// The vector kernels, in two instantiations: portable scalar loops, and AVX2 +
/// FMA intrinsics (chosen at run time; the callers are compiled with the features).
pub(crate) trait Madd {
    fn dot(a: &[f64], b: &[f64]) -> f64;
    fn axpy(alpha: f64, x: &[f64], y: &mut [f64]);
    /// The dot products of `R` rows with `V` vectors (all of one length), so that
    /// each loaded chunk serves several multiply-adds.
    #[inline(always)]
    fn dot_block<const R: usize, const V: usize>(
        rows: [&[f64]; R],
        vs: [&[f64]; V],
    ) -> [[f64; V]; R] {
        let mut out = [[0.0; V]; R];
        for r in 0..R {
            for v in 0..V {
                out[r][v] = Self::dot(rows[r], vs[v]);
            }
        }
        out
    }
    /// `outs[v] += Σ_r coef[v][r] · rows[r]` (all of one length).
    #[inline(always)]
    fn axpy_block<const R: usize, const V: usize>(
        rows: [&[f64]; R],
        coef: [[f64; R]; V],
        outs: [&mut [f64]; V],
    ) {
        for (v, out) in outs.into_iter().enumerate() {
            for r in 0..R {
                Self::axpy(coef[v][r], rows[r], out);
            }
        }
    }
    /// `row −= Σ_l coef_l ys[l·stride ..]`.
    #[inline(always)]
    fn sub_combination(row: &mut [f64], coef: &[f64], ys: &[f64], stride: usize) {
        let k = row.len();
        for (l, &c) in coef.iter().enumerate() {
            if c != 0.0 {
                Self::axpy(-c, &ys[l * stride..l * stride + k], row);
            }
        }
    }
}
pub(crate) struct Plain;
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(crate) struct Fused;
impl Madd for Plain {
    #[inline(always)]
    fn dot(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len().min(b.len());
        let (a, b) = (&a[..n], &b[..n]);
        let mut acc = [0.0f64; 4];
        let ca = a.chunks_exact(4);
        let cb = b.chunks_exact(4);
        let (ra, rb) = (ca.remainder(), cb.remainder());
        for (x, y) in ca.zip(cb) {
            for l in 0..4 {
                acc[l] += x[l] * y[l];
            }
        }
        let mut s = (acc[0] + acc[2]) + (acc[1] + acc[3]);
        for (x, y) in ra.iter().zip(rb) {
            s += x * y;
        }
        s
    }
    #[inline(always)]
    fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
        for (yi, xi) in y.iter_mut().zip(x) {
            *yi += alpha * xi;
        }
    }
}
#[cfg(target_arch = "x86_64")]
impl Madd for Fused {
    #[inline(always)]
    fn dot(a: &[f64], b: &[f64]) -> f64 {
        // SAFETY: only reached from functions compiled with AVX2 + FMA, which
        // are called only after run-time detection.
        unsafe { simd::dot(a, b) }
    }
    #[inline(always)]
    fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
        // SAFETY: as above.
        unsafe { simd::axpy(alpha, x, y) }
    }
    #[inline(always)]
    fn sub_combination(row: &mut [f64], coef: &[f64], ys: &[f64], stride: usize) {
        // SAFETY: as above.
        unsafe { simd::sub_combination(row, coef, ys, stride) }
    }
    #[inline(always)]
    fn dot_block<const R: usize, const V: usize>(
        rows: [&[f64]; R],
        vs: [&[f64]; V],
    ) -> [[f64; V]; R] {
        // SAFETY: as above.
        unsafe { simd::dot_block(rows, vs) }
    }
    #[inline(always)]
    fn axpy_block<const R: usize, const V: usize>(
        rows: [&[f64]; R],
        coef: [[f64; R]; V],
        outs: [&mut [f64]; V],
    ) {
        // SAFETY: as above.
        unsafe { simd::axpy_block(rows, coef, outs) }
    }
}

#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn dot(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len().min(b.len());
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        let mut acc0 = _mm256_setzero_pd();
        let mut acc1 = _mm256_setzero_pd();
        let mut acc2 = _mm256_setzero_pd();
        let mut acc3 = _mm256_setzero_pd();
        let mut i = 0;
        while i + 16 <= n {
            acc0 = _mm256_fmadd_pd(_mm256_loadu_pd(pa.add(i)), _mm256_loadu_pd(pb.add(i)), acc0);
            acc1 = _mm256_fmadd_pd(
                _mm256_loadu_pd(pa.add(i + 4)),
                _mm256_loadu_pd(pb.add(i + 4)),
                acc1,
            );
            acc2 = _mm256_fmadd_pd(
                _mm256_loadu_pd(pa.add(i + 8)),
                _mm256_loadu_pd(pb.add(i + 8)),
                acc2,
            );
            acc3 = _mm256_fmadd_pd(
                _mm256_loadu_pd(pa.add(i + 12)),
                _mm256_loadu_pd(pb.add(i + 12)),
                acc3,
            );
            i += 16;
        }
        while i + 4 <= n {
            acc0 = _mm256_fmadd_pd(_mm256_loadu_pd(pa.add(i)), _mm256_loadu_pd(pb.add(i)), acc0);
            i += 4;
        }
        let acc = _mm256_add_pd(_mm256_add_pd(acc0, acc1), _mm256_add_pd(acc2, acc3));
        let mut lanes = [0.0f64; 4];
        _mm256_storeu_pd(lanes.as_mut_ptr(), acc);
        let mut s = (lanes[0] + lanes[2]) + (lanes[1] + lanes[3]);
        while i < n {
            s = (*pa.add(i)).mul_add(*pb.add(i), s);
            i += 1;
        }
        s
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn dot_block<const R: usize, const V: usize>(
        rows: [&[f64]; R],
        vs: [&[f64]; V],
    ) -> [[f64; V]; R] {
        let mut n = usize::MAX;
        for r in rows.iter() {
            n = n.min(r.len());
        }
        for v in vs.iter() {
            n = n.min(v.len());
        }
        if R == 0 || V == 0 {
            return [[0.0; V]; R];
        }
        let pr = rows.map(|r| r.as_ptr());
        let pv = vs.map(|v| v.as_ptr());
        let mut acc = [[_mm256_setzero_pd(); V]; R];
        let mut i = 0;
        while i + 4 <= n {
            let x = pv.map(|p| _mm256_loadu_pd(p.add(i)));
            for r in 0..R {
                let a = _mm256_loadu_pd(pr[r].add(i));
                for v in 0..V {
                    acc[r][v] = _mm256_fmadd_pd(a, x[v], acc[r][v]);
                }
            }
            i += 4;
        }
        let mut out = [[0.0f64; V]; R];
        for r in 0..R {
            for v in 0..V {
                let mut lanes = [0.0f64; 4];
                _mm256_storeu_pd(lanes.as_mut_ptr(), acc[r][v]);
                let mut t = (lanes[0] + lanes[2]) + (lanes[1] + lanes[3]);
                for j in i..n {
                    t = (*pr[r].add(j)).mul_add(*pv[v].add(j), t);
                }
                out[r][v] = t;
            }
        }
        out
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn axpy_block<const R: usize, const V: usize>(
        rows: [&[f64]; R],
        coef: [[f64; R]; V],
        outs: [&mut [f64]; V],
    ) {
        let mut n = usize::MAX;
        for r in rows.iter() {
            n = n.min(r.len());
        }
        for o in outs.iter() {
            n = n.min(o.len());
        }
        if R == 0 || V == 0 {
            return;
        }
        let pr = rows.map(|r| r.as_ptr());
        let po = outs.map(|o| o.as_mut_ptr());
        let c = coef.map(|cv| cv.map(|x| _mm256_set1_pd(x)));
        let mut i = 0;
        while i + 4 <= n {
            let a = pr.map(|p| _mm256_loadu_pd(p.add(i)));
            for v in 0..V {
                let mut y = _mm256_loadu_pd(po[v].add(i));
                for r in 0..R {
                    y = _mm256_fmadd_pd(c[v][r], a[r], y);
                }
                _mm256_storeu_pd(po[v].add(i), y);
            }
            i += 4;
        }
        while i < n {
            for v in 0..V {
                let mut y = *po[v].add(i);
                for r in 0..R {
                    y = coef[v][r].mul_add(*pr[r].add(i), y);
                }
                *po[v].add(i) = y;
            }
            i += 1;
        }
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn sub_combination(row: &mut [f64], coef: &[f64], ys: &[f64], stride: usize) {
        let n = row.len();
        let m = coef.len();
        assert!(m == 0 || ys.len() >= (m - 1) * stride + n);
        let pr = row.as_mut_ptr();
        let py = ys.as_ptr();
        let mut i = 0;
        while i + 8 <= n {
            let mut acc0 = _mm256_loadu_pd(pr.add(i));
            let mut acc1 = _mm256_loadu_pd(pr.add(i + 4));
            for l in 0..m {
                let c = _mm256_set1_pd(coef[l]);
                acc0 = _mm256_fnmadd_pd(c, _mm256_loadu_pd(py.add(l * stride + i)), acc0);
                acc1 = _mm256_fnmadd_pd(c, _mm256_loadu_pd(py.add(l * stride + i + 4)), acc1);
            }
            _mm256_storeu_pd(pr.add(i), acc0);
            _mm256_storeu_pd(pr.add(i + 4), acc1);
            i += 8;
        }
        while i < n {
            let mut t = *pr.add(i);
            for l in 0..m {
                t = (-coef[l]).mul_add(*py.add(l * stride + i), t);
            }
            *pr.add(i) = t;
            i += 1;
        }
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
        let n = x.len().min(y.len());
        let (px, py) = (x.as_ptr(), y.as_mut_ptr());
        let va = _mm256_set1_pd(alpha);
        let mut i = 0;
        while i + 8 <= n {
            let y0 = _mm256_fmadd_pd(va, _mm256_loadu_pd(px.add(i)), _mm256_loadu_pd(py.add(i)));
            let y1 = _mm256_fmadd_pd(
                va,
                _mm256_loadu_pd(px.add(i + 4)),
                _mm256_loadu_pd(py.add(i + 4)),
            );
            _mm256_storeu_pd(py.add(i), y0);
            _mm256_storeu_pd(py.add(i + 4), y1);
            i += 8;
        }
        while i < n {
            *py.add(i) = alpha.mul_add(*px.add(i), *py.add(i));
            i += 1;
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
enum Simd {
    None,
    Avx2,
}

fn simd_available() -> Simd {
    // EMRL_NO_SIMD forces the portable kernels (for testing them).
    if std::env::var_os("EMRL_NO_SIMD").is_some() {
        return Simd::None;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return Simd::Avx2;
        }
        Simd::None
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        Simd::None
    }
}

#[inline(always)]
pub(crate) fn dot<M: Madd>(a: &[f64], b: &[f64]) -> f64 {
    M::dot(a, b)
}

/// `y += alpha x`.
#[inline(always)]
pub(crate) fn axpy<M: Madd>(alpha: f64, x: &[f64], y: &mut [f64]) {
    if alpha == 0.0 {
        return;
    }
    M::axpy(alpha, x, y)
}

/// `out(i, j, a_i · b_j)` for all `i < na`, `j < nb`, in register blocks of
/// 4 rows × 3 vectors (every loaded chunk serves several multiply-adds).
#[inline(always)]
fn cross<'a, M: Madd>(
    na: usize,
    a: impl Fn(usize) -> &'a [f64],
    nb: usize,
    b: impl Fn(usize) -> &'a [f64],
    mut out: impl FnMut(usize, usize, f64),
) {
    let mut i = 0;
    while i + 4 <= na {
        cross_rows::<M, 4>([a(i), a(i + 1), a(i + 2), a(i + 3)], i, nb, &b, &mut out);
        i += 4;
    }
    while i < na {
        cross_rows::<M, 1>([a(i)], i, nb, &b, &mut out);
        i += 1;
    }
}

#[inline(always)]
fn cross_rows<'a, M: Madd, const R: usize>(
    rows: [&[f64]; R],
    i0: usize,
    nb: usize,
    b: &impl Fn(usize) -> &'a [f64],
    out: &mut impl FnMut(usize, usize, f64),
) {
    let mut j = 0;
    while j + 3 <= nb {
        let d = M::dot_block(rows, [b(j), b(j + 1), b(j + 2)]);
        for (r, dr) in d.iter().enumerate() {
            for (v, &x) in dr.iter().enumerate() {
                out(i0 + r, j + v, x);
            }
        }
        j += 3;
    }
    if nb - j == 2 {
        let d = M::dot_block(rows, [b(j), b(j + 1)]);
        for (r, dr) in d.iter().enumerate() {
            out(i0 + r, j, dr[0]);
            out(i0 + r, j + 1, dr[1]);
        }
    } else if nb - j == 1 {
        let d = M::dot_block(rows, [b(j)]);
        for (r, dr) in d.iter().enumerate() {
            out(i0 + r, j, dr[0]);
        }
    }
}

/// `outs[v] += Σ_i coef(i)[v] · a_i` over `i < na`, four rows at a time (one
/// load and store of each output chunk per four rows).
#[inline(always)]
fn rows_axpy<'a, M: Madd, const V: usize>(
    na: usize,
    a: impl Fn(usize) -> &'a [f64],
    coef: impl Fn(usize) -> [f64; V],
    mut outs: [&mut [f64]; V],
) {
    let mut i = 0;
    while i + 4 <= na {
        let c = [coef(i), coef(i + 1), coef(i + 2), coef(i + 3)];
        if c.iter().any(|cv| cv.iter().any(|&x| x != 0.0)) {
            let ct: [[f64; 4]; V] = std::array::from_fn(|v| [c[0][v], c[1][v], c[2][v], c[3][v]]);
            M::axpy_block(
                [a(i), a(i + 1), a(i + 2), a(i + 3)],
                ct,
                outs.each_mut().map(|o| &mut o[..]),
            );
        }
        i += 4;
    }
    while i < na {
        let c = coef(i);
        if c.iter().any(|&x| x != 0.0) {
            let ct: [[f64; 1]; V] = std::array::from_fn(|v| [c[v]]);
            M::axpy_block([a(i)], ct, outs.each_mut().map(|o| &mut o[..]));
        }
        i += 1;
    }
}
