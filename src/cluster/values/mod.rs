//! Cluster values by a sparse solve of the cluster Bellman equation (Eq. 21):
//! `solver = "values"`.
//!
//! Eq. 21 over the clusters is `H v = R̄` (Eq. 22's H, `v_j = Q(j)`); the weights of
//! Eq. 24 only serve to read `v` out through the kernels. This solver keeps `v`
//! itself, and a readout on `v` (`docs/method.md` §4.3) replaces Eq. 25. H is very
//! sparse (a row has as many entries as observed successors, 1–2 on the paper's
//! domains) and per step only one row of H and one entry of R̄ change (the
//! departing cluster's), or a new cluster joins with an empty row. So `v` is kept
//! by **prioritized sweeping** (Moore & Atkeson 1993) on the residual:
//!
//! - the residual `r = R̄ − H v` is kept explicitly; a backup of cluster j sets
//!   `v_j += r_j / H_jj` (a Gauss–Seidel step), zeroes `r_j` and adds
//!   `−H_ij · Δ` to the residual of every predecessor i of j (clusters with an
//!   observed transition i → j);
//! - clusters whose `|r_j|` exceeds `τ = tolerance · max_j |R̄_j|` wait in a
//!   first-in first-out work list (each at most once), and are backed up until
//!   every `|r_j| ≤ τ`. (A priority heap — largest residual first — needed fewer
//!   backups but cost ~10× more per backup; measured on Mountain Car, the work
//!   list is faster per step.)
//! - every `check_every` solves the residual is recomputed from H, R̄ and v
//!   (O(k + nnz)), so the rounding of the incremental updates does not pile up.
//!
//! **Exploration bonus** (optional, `bonus = b > 0`): R̄ is replaced by
//! `R̄_j + b · t̄_j / √n_j` (t̄_j the mean segment length, n_j the departures), the
//! MBIE-EB bonus of Strehl & Littman (2008) per step of a segment. A cluster left
//! rarely looks better than its data says; in a set of clusters the agent keeps
//! circling, n_j grows and the values sink below those of the clusters at the
//! edge of what was visited, so the greedy policy heads there. `b = 0` is Eq. 21.
//!
//! **Error bound.** With γ < 1 every segment lasts ≥ 1 step, so the off-diagonal
//! row sums of `I − H` are ≤ γ: H is strictly row diagonally dominant and
//! `‖v − H⁻¹R̄‖_∞ ≤ ‖r‖_∞ / (1 − γ)`. At convergence that is `τ / (1 − γ)`,
//! i.e. a relative error of `tolerance` against the value scale `‖R̄‖_∞/(1−γ)`.
//!
//! **γ = 1.** A set of clusters seen only in episodes that timed out never
//! reaches ⊥: H is singular on it and `H v = R̄` has no solution when its rewards
//! are negative. Sweeping then never converges; each solve stops after
//! `max_backups` backups (counted in [`ValueStats::capped`]) and the values of such
//! a set keep falling from step to step, as value iteration's would. The residual
//! in the diagnostics says so. γ < 1 (the control default, 0.99) has no such set.
//!
//! **`value_method = "factored"`** (`src/cluster/values/factored.rs`) solves the
//! same system directly instead: a sparse LU of an earlier H and the Woodbury
//! identity for the rows that changed since. Its solution is exact to rounding, far
//! below τ, so the residual is then taken as zero; every `check_every` solves it is
//! recomputed exactly and whatever exceeds τ is swept away as above, so the bound is
//! checked the same way.
//!
//! **`value_method = "hybrid"`** (the online-EM default) sweeps first and, once a
//! sweep's backups have cost what a direct solve would cost now (a ski rental:
//! at most about twice the cheaper of the two), stops it and solves directly.
//! Sweeps are short on the robot maps and long on Mountain Car and Puddle World
//! (a change reaches most ancestors at γ = 0.99), so it pays for whichever is
//! cheaper there (`docs/method.md` §4.3).
//!
//! [`dense_values`] is an honest dense solve of the same system (faer LU), for tests.

mod factored;

use super::model::ClusterModel;
use factored::Factored;
use faer::linalg::solvers::Solve;
use faer::Mat;

/// How the values solver keeps `v` (`value_method`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ValueMethod {
    /// Prioritized sweeping on the residual (warm-started each step).
    Sweep,
    /// A sparse LU of H and the Woodbury identity for the rows changed since
    /// (refactorised every [`FACTORED_UPDATES`] changed rows), then sweeping of
    /// what rounding leaves above τ.
    Factored,
    /// Sweeping first; a solve whose sweep has cost what a direct solve would
    /// (an estimate of its work) stops it and solves directly as
    /// `Factored` does (whose factorisation is brought up to date only then). The
    /// online-EM default.
    #[default]
    Hybrid,
}

/// Checked configuration of the values solver (Eq. 21 by a sparse solve), built by
/// the online-EM parameters' check; read through the accessors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValuesConfig {
    tolerance: f64,
    max_backups: usize,
    check_every: usize,
    bonus: f64,
    method: ValueMethod,
}

impl ValuesConfig {
    /// The caller has checked `tolerance` > 0, `max_backups` and `check_every` ≥ 1
    /// and `bonus` finite and ≥ 0.
    pub(crate) fn new(
        tolerance: f64,
        max_backups: usize,
        check_every: usize,
        bonus: f64,
        method: ValueMethod,
    ) -> Self {
        ValuesConfig {
            tolerance,
            max_backups,
            check_every,
            bonus,
            method,
        }
    }
    /// The sweeps' tolerance, relative to `max |R̄|` (`value_tolerance`).
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }
    /// Backups per solve at most.
    pub fn max_backups(&self) -> usize {
        self.max_backups
    }
    /// At most this many solves between exact residuals.
    pub fn check_every(&self) -> usize {
        self.check_every
    }
    /// The exploration bonus b (0: none).
    pub fn bonus(&self) -> f64 {
        self.bonus
    }
    /// How `v` is kept.
    pub fn method(&self) -> ValueMethod {
        self.method
    }
}

/// Changed rows of H between two factorisations (`value_method = "factored"`).
pub const FACTORED_UPDATES: usize = 32;

/// `value_method = "hybrid"`: a backup counts as this many entries of the direct
/// solve's estimated work (`Factored::direct_cost`) per entry it touches. 4 and 16
/// were measured too, in single runs: 16 was cheaper on Mountain Car, 4 on S1.
const HYBRID_BACKUP_COST: usize = 8;

/// `H_jj` at or below which a row is singular (a pure self-loop at γ = 1).
const SINGULAR_DIAGONAL: f64 = 1e-12;

/// Counters and the quality of the last solve.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ValueStats {
    pub solves: u64,
    /// Backups in all.
    pub backups: u64,
    /// Backups of the last solve.
    pub last_backups: u64,
    /// Solves stopped by `max_backups` with work left.
    pub capped: u64,
    /// Backups skipped because `H_jj ≈ 0` (γ = 1, a cluster that only loops on itself).
    pub singular_rows: u64,
    /// `‖R̄ − Hv‖_∞ / ‖R̄‖_∞` after the last solve (as kept; exact after a check).
    pub residual: f64,
    /// `value_method = "factored"` or `"hybrid"`: sparse LU factorisations of H,
    /// and those that failed (H singular: the solve fell back to sweeping).
    pub factorisations: u64,
    pub failed_factorisations: u64,
    /// Solves made directly (every solve with `"factored"`; the long ones with
    /// `"hybrid"`).
    pub direct_solves: u64,
}

/// The cluster values `v` with `H v = R̄`, kept by prioritized sweeping.
#[derive(Debug, Clone)]
pub struct ClusterValues {
    tolerance: f64,
    max_backups: usize,
    check_every: usize,
    v: Vec<f64>,
    /// `r = R̄ − H v`.
    r: Vec<f64>,
    rbar: Vec<f64>,
    /// `H_jj` (1 minus the self-loop's `P γ^t̄`).
    diag: Vec<f64>,
    /// Off-diagonal entries of row j of H, `(column, H_j,col)` (negative).
    rows: Vec<Vec<(usize, f64)>>,
    /// Predecessors of j: `(i, H_ij)` for the rows i with an entry in column j.
    preds: Vec<Vec<(usize, f64)>>,
    /// Clusters whose residual may exceed τ, each at most once.
    work: WorkList,
    queued: Vec<bool>,
    /// Off-diagonal entries of H in all (the cost of a refresh is `k + nnz`).
    nnz: usize,
    /// Largest |R̄_j| seen (the scale of τ).
    rbar_scale: f64,
    bonus: f64,
    since_check: usize,
    stats: ValueStats,
    hbuf: Vec<(usize, f64)>,
    /// The direct solve (`value_method = "factored"` or `"hybrid"`), or sweeping alone.
    factored: Option<Factored>,
    /// `value_method = "hybrid"`: sweep first, solve directly only when the sweep
    /// is long.
    hybrid: bool,
}

impl ClusterValues {
    /// `tolerance` relative to `max |R̄|`; at most `max_backups` backups per solve;
    /// an exact residual every `check_every` solves; the exploration `bonus` b (0: none).
    pub fn new(tolerance: f64, max_backups: usize, check_every: usize, bonus: f64) -> Self {
        ClusterValues {
            tolerance,
            max_backups: max_backups.max(1),
            check_every: check_every.max(1),
            v: Vec::new(),
            r: Vec::new(),
            rbar: Vec::new(),
            diag: Vec::new(),
            rows: Vec::new(),
            preds: Vec::new(),
            work: WorkList::default(),
            queued: Vec::new(),
            nnz: 0,
            rbar_scale: 0.0,
            bonus,
            since_check: 0,
            stats: ValueStats::default(),
            hbuf: Vec::new(),
            factored: None,
            hybrid: false,
        }
    }

    /// The solver `cfg` describes.
    pub fn from_config(cfg: &ValuesConfig) -> Self {
        let mut v = ClusterValues::new(cfg.tolerance, cfg.max_backups, cfg.check_every, cfg.bonus);
        v.set_method(cfg.method);
        v
    }

    /// Solves directly (`value_method = "factored"`): a sparse LU of H, refactorised
    /// once `max_updates` rows have changed since, and the Woodbury identity between.
    pub fn with_factored(mut self, max_updates: usize) -> Self {
        self.factored = Some(Factored::new(max_updates, self.v.len()));
        self
    }

    /// Sets the cap of backups per solve (`max_backups`).
    pub fn set_max_backups(&mut self, max_backups: usize) {
        self.max_backups = max_backups.max(1);
    }

    /// Switches between sweeping and the factored solve (which factorises the
    /// current H at its next solve).
    pub fn set_method(&mut self, method: ValueMethod) {
        if method == self.method() {
            return;
        }
        self.hybrid = method == ValueMethod::Hybrid;
        // the residual the sweeps keep is made exact at the next solve (a direct
        // solve leaves it exact only until the next row change)
        self.since_check = self.check_every;
        match method {
            ValueMethod::Sweep => self.factored = None,
            ValueMethod::Factored | ValueMethod::Hybrid if self.factored.is_none() => {
                self.factored = Some(Factored::new(FACTORED_UPDATES, self.v.len()));
            }
            ValueMethod::Factored | ValueMethod::Hybrid => {}
        }
    }

    /// How `v` is kept.
    pub fn method(&self) -> ValueMethod {
        match (&self.factored, self.hybrid) {
            (None, _) => ValueMethod::Sweep,
            (Some(_), false) => ValueMethod::Factored,
            (Some(_), true) => ValueMethod::Hybrid,
        }
    }

    /// Number of clusters.
    pub fn len(&self) -> usize {
        self.v.len()
    }
    pub fn is_empty(&self) -> bool {
        self.v.is_empty()
    }
    /// `R̄` as solved (with the exploration bonus, if any).
    pub fn rbar(&self) -> &[f64] {
        &self.rbar
    }
    /// The cluster values `v` (Eq. 21) as of the last solve.
    pub fn values(&self) -> &[f64] {
        &self.v
    }
    pub fn stats(&self) -> &ValueStats {
        &self.stats
    }
    /// The threshold τ on every `|r_j|` at which a solve stops.
    pub fn threshold(&self) -> f64 {
        self.tolerance * self.rbar_scale
    }

    /// A new cluster: an empty row (`H_jj = 1`), `R̄ = 0`, value 0.
    pub fn grow(&mut self) {
        self.v.push(0.0);
        self.r.push(0.0);
        self.rbar.push(0.0);
        self.diag.push(1.0);
        self.rows.push(Vec::new());
        self.preds.push(Vec::new());
        self.queued.push(false);
        if let Some(f) = &mut self.factored {
            f.grow();
        }
    }

    /// Cluster `p`'s departures changed: its row of H and R̄(p) from the model.
    pub fn h_row_changed(&mut self, p: usize, model: &ClusterModel) {
        let mut buf = std::mem::take(&mut self.hbuf);
        model.h_row(p, &mut buf);
        debug_assert_eq!(buf[0].0, p);
        // predecessor lists: p's coefficient in every column of its new row,
        // dropped from columns that left the row
        for &(c, h) in &buf[1..] {
            match self.preds[c].iter_mut().find(|e| e.0 == p) {
                Some(e) => e.1 = h,
                None => self.preds[c].push((p, h)),
            }
        }
        for &(o, _) in &self.rows[p] {
            if !buf[1..].iter().any(|&(c, _)| c == o) {
                self.preds[o].retain(|e| e.0 != p);
            }
        }
        self.diag[p] = buf[0].1;
        self.nnz = self.nnz + (buf.len() - 1) - self.rows[p].len();
        self.rows[p].clear();
        self.rows[p].extend_from_slice(&buf[1..]);
        self.hbuf = buf;
        self.rbar[p] = model.rbar(p);
        if self.bonus > 0.0 && model.n(p) > 0 {
            self.rbar[p] += self.bonus * model.mean_duration(p) / (model.n(p) as f64).sqrt();
        }
        self.rbar_scale = self.rbar_scale.max(self.rbar[p].abs());
        if let Some(f) = &mut self.factored {
            f.row_changed(p, self.diag[p], &self.rows[p]);
            if !self.hybrid {
                return; // the direct solve leaves the residual zero (or recomputes it)
            }
        }
        self.r[p] = self.row_residual(p);
        self.push(p);
    }

    fn row_residual(&self, j: usize) -> f64 {
        let hv: f64 = self.rows[j].iter().map(|&(c, h)| h * self.v[c]).sum();
        self.rbar[j] - self.diag[j] * self.v[j] - hv
    }

    /// Queues `j` if its residual exceeds τ.
    fn push(&mut self, j: usize) {
        if self.r[j].abs() > self.threshold() {
            self.queue(j);
        }
    }

    /// Takes the next cluster off the work list.
    fn pop_work(&mut self) -> Option<usize> {
        let j = self.work.pop_front()?;
        self.queued[j] = false;
        Some(j)
    }

    /// Queues `j` (once).
    fn queue(&mut self, j: usize) {
        if !self.queued[j] {
            self.queued[j] = true;
            self.work.push_back(j);
        }
    }

    /// Backs up until every `|r_j| ≤ τ` (or `max_backups`) for Eq. 21. Returns
    /// false if a value is not finite.
    pub fn solve(&mut self) -> bool {
        self.stats.solves += 1;
        self.since_check += 1;
        let mut backups = 0;
        // the exact residual every `check_every` solves: before the sweeps, or with
        // `factored` (no sweeps) after its direct solve
        let direct_only = self.factored.is_some() && !self.hybrid;
        let check_due = self.since_check >= self.check_every;
        if !direct_only && check_due {
            self.since_check = 0;
            self.refresh_residual();
        }
        if self.hybrid {
            // ski rental: sweep until the backups have cost what the direct solve
            // would, then solve directly (at most twice the cheaper of the two). A
            // backup touches its row and its predecessors' residuals through the
            // work list, about HYBRID_BACKUP_COST times an entry of the direct
            // solve's passes over dense vectors (measured, docs/method.md §4.3)
            let direct = self
                .factored
                .as_ref()
                .map_or(0, |f| f.direct_cost(self.nnz));
            let per_backup = HYBRID_BACKUP_COST * (2 + self.nnz / self.v.len().max(1));
            let budget = (direct / per_backup).max(1).min(self.max_backups);
            let (b, stopped) = self.sweep(self.threshold(), budget);
            backups += b;
            if !stopped {
                return self.finish(backups);
            }
            if budget == self.max_backups {
                self.stats.capped += 1;
                return self.finish(backups);
            }
        }
        if let Some(mut f) = self.factored.take() {
            let solved = f.solve(&self.diag, &self.rows, &self.rbar, &mut self.v);
            if solved {
                self.stats.direct_solves += 1;
            }
            self.stats.factorisations = f.factorisations;
            self.stats.failed_factorisations = f.failed;
            self.factored = Some(f);
            while self.pop_work().is_some() {}
            if solved && !(direct_only && check_due) {
                // exact to rounding, far below τ: the residual is checked exactly
                // every `check_every` solves (before the sweeps, or here with
                // `factored`), as the sweeps' own kept residual is
                self.r.iter_mut().for_each(|x| *x = 0.0);
            } else {
                // the exact residual of the direct solution (or, if H was singular,
                // of the values as they were); sweeping below removes whatever
                // exceeds τ (rounding, normally nothing)
                self.since_check = 0;
                self.refresh_residual();
            }
        }
        let (b, capped) = self.sweep(self.threshold(), self.max_backups);
        if capped {
            self.stats.capped += 1;
        }
        self.finish(backups + b)
    }

    /// Records a solve's backups and its residual; false if a value is not finite.
    fn finish(&mut self, backups: usize) -> bool {
        self.stats.backups += backups as u64;
        self.stats.last_backups = backups as u64;
        let rmax = self.r.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        self.stats.residual = if self.rbar_scale > 0.0 {
            rmax / self.rbar_scale
        } else {
            rmax
        };
        self.v.iter().all(|x| x.is_finite())
    }

    /// Backs up the queued clusters in first-in first-out order until every
    /// `|r_j| ≤ τ` or `max_backups`; returns the number of backups.
    fn sweep(&mut self, tau: f64, cap: usize) -> (usize, bool) {
        // the fields apart, so that the loop keeps them in registers
        let ClusterValues {
            v,
            r,
            diag,
            preds,
            work,
            queued,
            stats,
            ..
        } = self;
        let (v, r, diag, preds, queued) = (
            &mut v[..],
            &mut r[..],
            &diag[..],
            &preds[..],
            &mut queued[..],
        );
        let mut backups = 0usize;
        while let Some(&j) = work.front() {
            if backups >= cap {
                return (backups, true); // j stays queued for the next solve
            }
            work.pop_front();
            queued[j] = false;
            let rj = r[j];
            if rj.abs() <= tau {
                continue;
            }
            let dj = diag[j];
            if dj <= SINGULAR_DIAGONAL {
                // γ = 1 and j only loops on itself: `v_j = R̄_j + v_j` has no
                // solution. Leave v_j, count it, and keep the rest of the solve.
                stats.singular_rows += 1;
                continue;
            }
            backups += 1;
            let delta = rj / dj;
            v[j] += delta;
            r[j] = 0.0;
            for &(i, h) in &preds[j] {
                let ri = r[i] - h * delta;
                r[i] = ri;
                if !queued[i] && ri.abs() > tau {
                    queued[i] = true;
                    work.push_back(i);
                }
            }
        }
        (backups, false)
    }

    /// Recomputes `r = R̄ − H v` exactly and requeues what exceeds τ.
    fn refresh_residual(&mut self) {
        for j in 0..self.v.len() {
            self.r[j] = self.row_residual(j);
            self.push(j);
        }
    }

    /// `‖R̄ − Hv‖_∞ / ‖R̄‖_∞` recomputed from H, R̄ and v (O(k + nnz), on demand).
    pub fn exact_residual(&self) -> f64 {
        let rmax = (0..self.v.len()).fold(0.0f64, |a, j| a.max(self.row_residual(j).abs()));
        if self.rbar_scale > 0.0 {
            rmax / self.rbar_scale
        } else {
            rmax
        }
    }
}

/// The first-in first-out work list of the sweeps. A cluster is in it at most
/// once (the `queued` flags), so it never holds more than k entries: a ring of a
/// power-of-two capacity ≥ k, grown (in order) when k passes it, with no check
/// per push beyond that (a `VecDeque` cost a sixth of a backup).
#[derive(Debug, Clone, Default)]
struct WorkList {
    buf: Vec<usize>,
    head: usize,
    len: usize,
}

impl WorkList {
    #[inline]
    fn front(&self) -> Option<&usize> {
        (self.len > 0).then(|| &self.buf[self.head])
    }

    #[inline]
    fn pop_front(&mut self) -> Option<usize> {
        if self.len == 0 {
            return None;
        }
        let j = self.buf[self.head];
        self.head = (self.head + 1) & (self.buf.len() - 1);
        self.len -= 1;
        Some(j)
    }

    #[inline]
    fn push_back(&mut self, j: usize) {
        if self.len == self.buf.len() {
            self.grow();
        }
        let at = (self.head + self.len) & (self.buf.len() - 1);
        self.buf[at] = j;
        self.len += 1;
    }

    #[cold]
    fn grow(&mut self) {
        let cap = (self.buf.len() * 2).max(64);
        let mut buf = Vec::with_capacity(cap);
        while let Some(j) = self.pop_front() {
            buf.push(j);
        }
        self.len = buf.len();
        buf.resize(cap, 0);
        self.buf = buf;
        self.head = 0;
    }
}

/// `v = H⁻¹ R̄` by a fresh dense solve (faer LU) from the model alone.
pub fn dense_values(model: &ClusterModel) -> Vec<f64> {
    let k = model.len();
    let mut h = Mat::<f64>::zeros(k, k);
    let mut rhs = Mat::<f64>::zeros(k, 1);
    let mut row = Vec::new();
    for i in 0..k {
        model.h_row(i, &mut row);
        for &(c, x) in &row {
            h[(i, c)] += x;
        }
        rhs[(i, 0)] = model.rbar(i);
    }
    h.partial_piv_lu().solve_in_place(&mut rhs);
    (0..k).map(|i| rhs[(i, 0)]).collect()
}

/// Tests: one episode of the chain 0 → 1 → 2 → ⊥ (reward −1 per step, one step per
/// segment), solving by `solve` after every departure and calling `check` on the result.
#[cfg(test)]
fn chain_episode(
    m: &mut ClusterModel,
    cv: &mut ClusterValues,
    mut solve: impl FnMut(&mut ClusterValues) -> bool,
    mut check: impl FnMut(&ClusterValues, &ClusterModel),
) {
    use super::model::Next;
    m.begin_episode(0);
    for (next, from) in [
        (Next::Cluster(1), 0),
        (Next::Cluster(2), 1),
        (Next::Terminal, 2),
    ] {
        assert_eq!(m.step(-1.0, next), Some(from));
        cv.h_row_changed(from, m);
        assert!(solve(cv));
        check(cv, m);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cluster::model::Next;

    /// Three episodes of the chain 0 → 1 → 2 → ⊥ (reward −1 per step, one step per
    /// segment), solving after every departure and calling `check` on the result.
    fn run_chain(
        gamma: f64,
        mut cv: ClusterValues,
        mut check: impl FnMut(&ClusterValues, &ClusterModel),
    ) -> ClusterValues {
        let mut m = ClusterModel::new(gamma, false);
        for _ in 0..3 {
            m.add_cluster();
            cv.grow();
        }
        for _ in 0..3 {
            chain_episode(&mut m, &mut cv, |cv| cv.solve(), &mut check);
        }
        cv
    }

    /// The work list is first in, first out across wrap-arounds and growth.
    #[test]
    fn work_list_is_fifo_through_wraps_and_growth() {
        let mut w = WorkList::default();
        let mut want = std::collections::VecDeque::new();
        let mut next = 0usize;
        for round in 0..50 {
            for _ in 0..(round * 7 % 53) {
                w.push_back(next);
                want.push_back(next);
                next += 1;
            }
            for _ in 0..(round * 5 % 41) {
                assert_eq!(w.front().copied(), want.front().copied());
                assert_eq!(w.pop_front(), want.pop_front());
            }
        }
        while let Some(j) = want.pop_front() {
            assert_eq!(w.pop_front(), Some(j));
        }
        assert_eq!(w.pop_front(), None);
        assert!(w.front().is_none());
    }

    /// A cap of one backup per solve: the chain's values reach the closed form over
    /// later solves (what is left waits in the work list, nothing is lost).
    #[test]
    fn capped_sweeps_carry_the_work_over() {
        let gamma = 0.9;
        let mut cv = run_chain(gamma, ClusterValues::new(1e-12, 1, 4, 0.0), |cv, _| {
            assert!(cv.stats().last_backups <= 1)
        });
        assert!(cv.stats().capped > 0, "{:?}", cv.stats());
        for _ in 0..20 {
            cv.solve();
        }
        let want = [-(1.0 + gamma + gamma * gamma), -(1.0 + gamma), -1.0];
        for j in 0..3 {
            assert!(
                (cv.values()[j] - want[j]).abs() < 1e-11,
                "{:?}",
                cv.values()
            );
        }
    }

    /// The chain's values: v = (−(1+γ+γ²), −(1+γ), −1).
    #[test]
    fn chain_values_match_the_closed_form() {
        let gamma = 0.9;
        let cv = run_chain(gamma, ClusterValues::new(1e-12, 10_000, 4, 0.0), |_, _| {});
        let v = cv.values();
        let want = [-(1.0 + gamma + gamma * gamma), -(1.0 + gamma), -1.0];
        for j in 0..3 {
            assert!((v[j] - want[j]).abs() < 1e-11, "{v:?} vs {want:?}");
        }
        assert!(cv.exact_residual() < 1e-11);
    }

    /// A self-loop (every-step transitions) is folded into the diagonal:
    /// v = r / (1 − γ p) for a cluster that stays with probability p.
    #[test]
    fn self_loops_fold_into_the_diagonal() {
        let gamma = 0.95;
        let mut m = ClusterModel::new(gamma, true);
        let mut cv = ClusterValues::new(1e-13, 10_000, 1, 0.0);
        m.add_cluster();
        cv.grow();
        m.begin_episode(0);
        // 3 self-loops, then the end: P(stay) = 3/4
        for _ in 0..3 {
            m.step(-2.0, Next::Cluster(0));
            cv.h_row_changed(0, &m);
            cv.solve();
        }
        m.step(-2.0, Next::Terminal);
        cv.h_row_changed(0, &m);
        cv.solve();
        let want = -2.0 / (1.0 - gamma * 0.75);
        assert!((cv.values()[0] - want).abs() < 1e-12, "{}", cv.values()[0]);
        assert!((dense_values(&m)[0] - want).abs() < 1e-12);
    }

    /// The factored solve of the chain: exact, with no backup left for sweeping,
    /// also when the rows change after the factorisation (Woodbury updates) and when
    /// more rows change than `max_updates` (a refactorisation).
    #[test]
    fn factored_chain_values_match_the_closed_form() {
        let gamma = 0.9;
        for max_updates in [1, 2, 32] {
            let cv = ClusterValues::new(1e-12, 10_000, 4, 0.0).with_factored(max_updates);
            let cv = run_chain(gamma, cv, |cv, m| {
                let dense = dense_values(m);
                for (x, y) in cv.values().iter().zip(&dense) {
                    assert!((x - y).abs() < 1e-13, "{:?} vs {dense:?}", cv.values());
                }
            });
            let want = [-(1.0 + gamma + gamma * gamma), -(1.0 + gamma), -1.0];
            for j in 0..3 {
                assert!((cv.values()[j] - want[j]).abs() < 1e-13);
            }
            assert_eq!(
                cv.stats().backups,
                0,
                "max_updates {max_updates}: {:?}",
                cv.stats()
            );
            assert!(cv.stats().factorisations >= 1);
        }
    }

    /// γ = 1 and two clusters that leave each other for ever (never ⊥): 10 solves.
    fn run_closed_pair(mut cv: ClusterValues) -> ClusterValues {
        let mut m = ClusterModel::new(1.0, false);
        for _ in 0..2 {
            m.add_cluster();
            cv.grow();
        }
        m.begin_episode(0);
        for t in 0..10 {
            let (from, to) = if t % 2 == 0 { (0, 1) } else { (1, 0) };
            assert_eq!(m.step(-1.0, Next::Cluster(to)), Some(from));
            cv.h_row_changed(from, &m);
            assert!(cv.solve());
        }
        cv
    }

    /// γ = 1 with a closed set that never ends: H is singular, the factorisation
    /// fails and the solve falls back to sweeping, which stops at the cap.
    #[test]
    fn factored_falls_back_to_sweeping_on_a_singular_h() {
        let cv = run_closed_pair(ClusterValues::new(1e-10, 50, 4, 0.0).with_factored(4));
        assert!(cv.stats().failed_factorisations > 0, "{:?}", cv.stats());
        assert!(cv.stats().capped > 0);
        assert!(cv.values()[0] < -20.0, "{:?}", cv.values());
    }

    /// γ = 1 with a closed set that never ends: the solve stops at the cap.
    #[test]
    fn singular_sets_at_gamma_one_hit_the_backup_cap() {
        let cv = run_closed_pair(ClusterValues::new(1e-10, 50, 4, 0.0));
        assert!(cv.stats().capped > 0);
        assert!(cv.values()[0] < -20.0, "{:?}", cv.values());
    }
}
