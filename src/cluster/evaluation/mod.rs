//! Least-squares evaluation over the clusters (Eqs. 21–25, `docs/method.md` §4).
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

mod dense;
mod kernels;
mod woodbury;

pub use dense::{dense_reference, dense_system};
pub(crate) use kernels::{axpy, dot};
use kernels::{cross, invert_small, rows_axpy, simd_available, Fused, Madd, Plain, Simd};

use super::mixture::Mixture;
use super::model::ClusterModel;
use crate::params::{check_at_least, check_positive, ParamError};
use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Accum, Mat, Par};

/// How the weights of Eq. 24 are solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WeightsSolver {
    /// Woodbury updates of an explicit inverse, with residual checks (default).
    Incremental,
    /// A dense refactorisation at every solve (the reference; O(k³) per step).
    Dense,
}

/// The parameters of Eq. 24's evaluation as given (unchecked); [`EvalParams::check`]
/// turns them into an [`EvalConfig`]. The defaults are the paper preset's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalParams {
    /// Ridge β relative to the mean absolute diagonal of ΦᵀHΦ (default 1e-6).
    pub beta: f64,
    pub solver: WeightsSolver,
    /// Solve every this many steps (1: every step).
    pub solve_every: usize,
    /// Incremental solves between forced dense refactorisations.
    pub refactor_every: usize,
    /// Normwise backward error `‖b−Aw‖/(‖A‖_F‖w‖+‖b‖)` above which a solve is refined.
    pub tolerance: f64,
    /// At most this many incremental solves between residual checks against the
    /// true system (every solve is checked while solves need refining).
    pub check_every: usize,
}

impl Default for EvalParams {
    fn default() -> Self {
        EvalParams {
            beta: 1e-6,
            solver: WeightsSolver::Incremental,
            solve_every: 1,
            refactor_every: 2000,
            tolerance: 1e-15,
            check_every: 4,
        }
    }
}

impl EvalParams {
    /// Validates each field: `beta` and `tolerance` finite and > 0, `solve_every`,
    /// `refactor_every` and `check_every` at least 1. The error names the field as
    /// `OnlineEmParams` does.
    pub fn check(self) -> Result<EvalConfig, ParamError> {
        check_positive("beta", self.beta)?;
        check_positive("tolerance", self.tolerance)?;
        check_at_least("solve_every", self.solve_every, 1)?;
        check_at_least("refactor_every", self.refactor_every, 1)?;
        check_at_least("check_every", self.check_every, 1)?;
        Ok(EvalConfig(self))
    }
}

/// Checked configuration of Eq. 24's evaluation (built by [`EvalParams::check`];
/// the default is [`EvalParams::default`], checked).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EvalConfig(EvalParams);

impl EvalConfig {
    /// The parameters as checked.
    pub fn params(&self) -> &EvalParams {
        &self.0
    }
    /// The same configuration with another solver (every solver is valid).
    pub fn with_solver(mut self, solver: WeightsSolver) -> Self {
        self.0.solver = solver;
        self
    }
    /// Ridge β relative to the mean absolute diagonal of ΦᵀHΦ.
    pub fn beta(&self) -> f64 {
        self.0.beta
    }
    pub fn solver(&self) -> WeightsSolver {
        self.0.solver
    }
    /// Solve every this many steps.
    pub fn solve_every(&self) -> usize {
        self.0.solve_every
    }
    /// Incremental solves between forced dense refactorisations.
    pub fn refactor_every(&self) -> usize {
        self.0.refactor_every
    }
    /// Backward error above which a solve is refined.
    pub fn tolerance(&self) -> f64 {
        self.0.tolerance
    }
    /// At most this many incremental solves between residual checks.
    pub fn check_every(&self) -> usize {
        self.0.check_every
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
                // SAFETY: an `Avx2Fma` exists only when run-time detection found
                // AVX2 and FMA on this CPU (its field is private to `kernels`).
                Simd::Avx2(_) => return unsafe { self.$fma($($arg),*) },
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
            beta_in_use: cfg.beta(),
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
    pub fn set_solver(&mut self, solver: WeightsSolver) {
        if solver != self.cfg.solver() {
            self.cfg = self.cfg.with_solver(solver);
            self.need_refactor = true;
        }
    }
    /// Uses the portable kernels from now on (as `EMRL_NO_SIMD` does at
    /// construction), e.g. to compare them with the fused ones on one stream.
    pub fn use_portable_kernels(&mut self) {
        self.simd = Simd::None;
    }
    /// Whether the AVX2 + FMA kernels are in use (detected on this CPU, not disabled).
    pub fn uses_fused_kernels(&self) -> bool {
        matches!(self.simd, Simd::Avx2(_))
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
        self.cfg.solver() == WeightsSolver::Incremental && !self.need_refactor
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eval_params_check_names_the_bad_field() {
        assert_eq!(
            EvalParams::default().check().unwrap(),
            EvalConfig::default()
        );
        let d = EvalParams::default;
        type Spoil = fn(&mut EvalParams);
        let bad: [(Spoil, &str); 5] = [
            (|p| p.beta = 0.0, "beta"),
            (|p| p.tolerance = f64::NAN, "tolerance"),
            (|p| p.solve_every = 0, "solve_every"),
            (|p| p.refactor_every = 0, "refactor_every"),
            (|p| p.check_every = 0, "check_every"),
        ];
        for (spoil, field) in bad {
            let mut p = d();
            spoil(&mut p);
            assert_eq!(p.check().unwrap_err().field, field);
        }
        let c = EvalConfig::default().with_solver(WeightsSolver::Dense);
        assert_eq!(c.solver(), WeightsSolver::Dense);
        assert_eq!(c.params().beta, EvalParams::default().beta);
    }
}
