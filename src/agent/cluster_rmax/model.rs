//! The state clusters, their per-(cluster, action) model, and the planner over them.
//!
//! **Clusters.** Fixed-width prototypes over the state normalised to `[0, 1]^d`:
//! `K(x, μ) = exp(−‖x − μ‖² / b²)`, cut below `cut`; a centre is created at an observed
//! state whose largest kernel value is below κ (or outside its neighbours' hull, or, with
//! `revisit`, passed a third time in its episode), and never moves. A state's soft
//! assignment is `g_c(x) = K(x, μ_c) / Σ_c′ K(x, μ_c′)` over the clusters in reach.
//!
//! **Model** (per (c, a), from a transition (s, a, r, s′, terminal)):
//! `W += g_c(s)`, `ΣR += g_c(s) r`, `ΣT += g_c(s) terminal`, and for a non-terminal
//! s′ `W_nt += g_c(s)`, `ΣD += g_c(s) (s′ − s)`; the known-ness density
//! `n += K(μ_c, s)`. (c, a) is known once `n ≥ m` (R-MAX, Brafman & Tennenholtz 2002;
//! the density at the centre as in Fitted R-MAX, Jong & Stone 2007).
//!
//! **Successor.** The point `y = clip(μ_c + ΣD / W_nt)` spread onto its nearest centres
//! by the least-spread weights ([`super::spread`]); no centre in reach of y is an
//! unexplored successor worth `V_max = R_max / (1 − γ)`.
//!
//! **Planning.** `Q(c, a) = R̄ + γ (1 − T̄) Σ_c′ w_c′ V(c′)` for a known pair, `V_max`
//! otherwise; `V(c) = max_a Q(c, a)`. Q is kept exact for the current V (a change of
//! V(c′) by δ moves every Q(c, a) that leads to c′ by `γ (1 − T̄) w_c′ δ`), and a queue
//! holds every cluster whose Bellman residual `|max_a Q(c, a) − V(c)|` exceeds τ. A
//! plan first recomputes the pairs whose statistics changed, then backs up queued
//! clusters until the queue is empty: every residual is then ≤ τ, so
//! `‖V − V*‖∞ ≤ τ / (1 − γ)` for the current model (γ-contraction). Only what changed
//! is replanned.
//!
//! **greedy_point `plan`** backs up `Q(c, a) = R̄ + γ (1 − T̄) max_a′ Σ_c′ w_c′ Q(c′, a′)`
//! instead: the successor point worth the greedy value of the interpolated Q. The same
//! scheme one level down: per pair the sums `Σ w_c′ Q(c′, a′)` for every a′ are kept
//! exact, a change of Q(c′, a′) moves them, and a queued cluster's pairs are solved
//! together; every pair's residual ≤ τ gives `‖Q − Q*‖∞ ≤ τ / (1 − γ)`.

use super::params::{CheckedClusterRmax, RespreadNew};
use super::spread::{least_spread_weights_of, SpreadScratch};
use crate::agent::linalg::DenseLu;
use crate::cluster::index::GridIndex;
use std::collections::VecDeque;

/// Below this many clusters a query scans them all (cheaper than the grid).
const SCAN_BELOW: usize = 64;

/// A pair (c, a) whose successor weights include a cluster, with the weight (c kept
/// to spare a division in the sweep's inner loop).
#[derive(Debug, Clone, Copy)]
struct Pred {
    ca: u32,
    c: u32,
    w: f64,
}

/// Clusters, model and plan of `cluster-rmax` (plain data; `Clone` and `Send`).
#[derive(Debug, Clone)]
pub struct ClusterMdp {
    pub(super) cfg: CheckedClusterRmax,
    d: usize,
    na: usize,
    /// Centres, `k × d`, normalised coordinates.
    mu: Vec<f64>,
    index: GridIndex,
    // Per (c, a), index c * na + a.
    w: Vec<f64>,
    r_sum: Vec<f64>,
    t_sum: Vec<f64>,
    w_nt: Vec<f64>,
    d_sum: Vec<f64>,
    density: Vec<f64>,
    /// The successor weights, `(cluster, weight)`; empty with `W_nt > 0`: the optimistic sink.
    succ: Vec<Vec<(u32, f64)>>,
    /// The successor point the weights were computed for (`k·na × d`), and whether they were.
    succ_y: Vec<f64>,
    /// The largest ‖y − μ‖² among the centres the spreading kept, `∞` if it kept fewer
    /// than `neighbours`: a new centre farther than this cannot change the weights.
    succ_far2: Vec<f64>,
    spread_done: Vec<bool>,
    /// γ (1 − T̄) for a known pair, 0 otherwise: the coefficient of the successor values.
    cont: Vec<f64>,
    q: Vec<f64>,
    /// Per cluster.
    v: Vec<f64>,
    /// greedy_point planning only, per pair: `pq[ca·na + a′] = Σ_c′ w_c′ Q(c′, a′)` over
    /// (c, a)'s successors, kept exact for the current Q as V's sums are; and `base`,
    /// the part of the backup that does not depend on Q (`R̄`, `V_max` for an unknown
    /// pair, `R̄ + γ (1 − T̄) V_max` for the optimistic sink, whose `cont` is then 0).
    pq: Vec<f64>,
    base: Vec<f64>,
    /// greedy_point scratch: a cluster's Q row during its local solve, and the changes.
    row: Vec<f64>,
    moved: Vec<(usize, f64)>,
    /// `preds[c′]`: the pairs whose successor weights include c′, with the weight.
    preds: Vec<Vec<Pred>>,
    /// Per pair, its successor weight on its own cluster (0 if none).
    self_w: Vec<f64>,
    dirty: Vec<u32>,
    is_dirty: Vec<bool>,
    respread: Vec<bool>,
    /// Clusters to back up, first in first out (a priority queue by residual, as in
    /// prioritized sweeping, did 2× more work here: the self-loop solve below already
    /// takes most of a backup's many small steps); `queued[c]`: c is in the queue.
    queue: VecDeque<u32>,
    queued: Vec<bool>,
    /// The largest ‖y − μ_c‖ seen (for the pairs a new centre may affect).
    max_shift: f64,
    // Scratch.
    cand: Vec<(f64, u32)>,
    spread_scratch: SpreadScratch,
    weights: Vec<f64>,
    simplex_near: Vec<(f64, u32)>,
    simplex_lu: DenseLu,
    simplex_a: Vec<f64>,
    // Counters.
    pub(super) backups: u64,
    pub(super) spreads: u64,
    pub(super) plans: u64,
}

impl ClusterMdp {
    pub fn new(cfg: CheckedClusterRmax) -> ClusterMdp {
        let d = cfg.low.len();
        let na = cfg.num_actions;
        let inv = vec![1.0 / cfg.params.width; d];
        ClusterMdp {
            d,
            na,
            mu: Vec::new(),
            index: GridIndex::new(&inv),
            w: Vec::new(),
            r_sum: Vec::new(),
            t_sum: Vec::new(),
            w_nt: Vec::new(),
            d_sum: Vec::new(),
            density: Vec::new(),
            succ: Vec::new(),
            succ_y: Vec::new(),
            succ_far2: Vec::new(),
            spread_done: Vec::new(),
            cont: Vec::new(),
            q: Vec::new(),
            v: Vec::new(),
            pq: Vec::new(),
            base: Vec::new(),
            row: Vec::new(),
            moved: Vec::new(),
            preds: Vec::new(),
            self_w: Vec::new(),
            dirty: Vec::new(),
            is_dirty: Vec::new(),
            respread: Vec::new(),
            queue: VecDeque::new(),
            queued: Vec::new(),
            max_shift: 0.0,
            cand: Vec::new(),
            spread_scratch: SpreadScratch::default(),
            weights: Vec::new(),
            simplex_near: Vec::new(),
            simplex_lu: DenseLu::default(),
            simplex_a: Vec::new(),
            backups: 0,
            spreads: 0,
            plans: 0,
            cfg,
        }
    }

    /// The number of clusters.
    pub fn len(&self) -> usize {
        self.v.len()
    }

    /// Whether there is no cluster yet.
    pub fn is_empty(&self) -> bool {
        self.v.is_empty()
    }

    /// The number of actions.
    pub fn num_actions(&self) -> usize {
        self.na
    }

    /// Centre of cluster c (normalised coordinates).
    pub fn centre(&self, c: usize) -> &[f64] {
        &self.mu[c * self.d..(c + 1) * self.d]
    }

    /// V(c).
    pub fn values(&self) -> &[f64] {
        &self.v
    }

    /// Q(c, a), `k × na`.
    pub fn q_table(&self) -> &[f64] {
        &self.q
    }

    /// Whether (c, a) is known.
    pub fn known(&self, c: usize, a: usize) -> bool {
        self.density[c * self.na + a] >= self.cfg.params.known
    }

    /// R_max / (1 − γ).
    pub fn v_max(&self) -> f64 {
        self.cfg.v_max
    }

    /// The state normalised to `[0, 1]^d` by the bounds.
    pub fn normalise(&self, s: &[f64], out: &mut Vec<f64>) {
        self.cfg.normalise(s, out)
    }

    fn dist2(&self, c: usize, x: &[f64]) -> f64 {
        self.centre(c)
            .iter()
            .zip(x)
            .map(|(m, y)| (m - y) * (m - y))
            .sum()
    }

    /// The clusters within `radius` of x as `(‖x − μ_c‖², c)`, in increasing order of c.
    fn for_each_within(&self, x: &[f64], radius: f64, out: &mut Vec<(f64, u32)>) {
        if self.within_unsorted(x, radius, out) {
            out.sort_unstable_by_key(|&(_, c)| c);
        }
    }

    /// [`ClusterMdp::for_each_within`] in the order the grid gives them (for a caller
    /// that sorts anyway); returns whether that order may differ from c's.
    fn within_unsorted(&self, x: &[f64], radius: f64, out: &mut Vec<(f64, u32)>) -> bool {
        out.clear();
        let r2 = radius * radius;
        let k = self.len();
        let scanned = if k >= SCAN_BELOW {
            self.index
                .for_each_near(x, radius / self.cfg.params.width, |c| {
                    let d2 = self.dist2(c, x);
                    if d2 <= r2 {
                        out.push((d2, c as u32));
                    }
                })
                .is_some()
        } else {
            false
        };
        if !scanned {
            for c in 0..k {
                let d2 = self.dist2(c, x);
                if d2 <= r2 {
                    out.push((d2, c as u32));
                }
            }
        }
        scanned
    }

    /// The clusters in reach of x with their kernel values `K(x, μ_c)`, by index.
    pub fn near(&mut self, x: &[f64], out: &mut Vec<(u32, f64)>) {
        let mut cand = std::mem::take(&mut self.cand);
        self.near_with(x, &mut cand, out);
        self.cand = cand;
    }

    /// [`ClusterMdp::near`] with the caller's scratch memory.
    pub fn near_with(&self, x: &[f64], cand: &mut Vec<(f64, u32)>, out: &mut Vec<(u32, f64)>) {
        self.for_each_within(x, self.cfg.reach2.sqrt(), cand);
        let b2 = self.cfg.params.width * self.cfg.params.width;
        out.clear();
        out.extend(cand.iter().map(|&(d2, c)| (c, (-d2 / b2).exp())));
    }

    /// The clusters in reach of x, after creating one at x if none has a kernel value
    /// ≥ κ there, or (with `create_outside` > 0) if x lies outside its neighbours' hull
    /// by more than `create_outside · b` (and the cap allows).
    pub fn observe(&mut self, x: &[f64], out: &mut Vec<(u32, f64)>) {
        self.near(x, out);
        if self.len() >= self.cfg.params.max_clusters {
            return;
        }
        let best = out.iter().map(|&(_, k)| k).fold(0.0, f64::max);
        if best < self.cfg.params.create_below || self.outside_hull(x) {
            self.create(x);
            self.near(x, out);
        }
    }

    /// After [`ClusterMdp::observe`] at x (whose answer `out` holds): creates a cluster at
    /// x if no centre lies within `revisit · b`, the cap allows, and `passes_again()` (the
    /// caller's scan of its episode, asked last: it is the costly test). True if it
    /// created one.
    pub fn split_revisit(
        &mut self,
        x: &[f64],
        out: &mut Vec<(u32, f64)>,
        passes_again: impl FnOnce() -> bool,
    ) -> bool {
        let r = self.cfg.params.revisit;
        if !(r > 0.0) || self.len() >= self.cfg.params.max_clusters {
            return false;
        }
        // K = exp(−‖x − μ‖² / b²) > exp(−r²) ⇔ ‖x − μ‖ < r b
        let best = out.iter().map(|&(_, k)| k).fold(0.0, f64::max);
        if best > (-r * r).exp() || !passes_again() {
            return false;
        }
        self.create(x);
        self.near(x, out);
        true
    }

    /// Whether x is farther than `create_outside · b` from the least-spread mean of its
    /// nearest centres, i.e. outside their hull: a state beyond the clusters' edge.
    /// Called right after [`ClusterMdp::near`] at x, whose candidates it reuses.
    fn outside_hull(&mut self, x: &[f64]) -> bool {
        let tol = self.cfg.params.create_outside;
        if !(tol > 0.0) {
            return false;
        }
        let d = self.d;
        // `observe` has just queried x at the reach: `self.cand` holds its answer.
        if d <= 3 {
            let mut near = std::mem::take(&mut self.simplex_near);
            near.clear();
            near.extend_from_slice(&self.cand);
            keep_nearest(&mut near, d + 2);
            let p = &self.cfg.params;
            let inside = inside_a_simplex(
                x,
                &near,
                &self.mu,
                (p.width, p.rho, tol),
                &mut self.simplex_lu,
                &mut self.simplex_a,
            );
            self.simplex_near = near;
            if inside {
                return false;
            }
        }
        let mut cand = std::mem::take(&mut self.cand);
        keep_nearest(&mut cand, self.cfg.params.neighbours);
        self.spread_scratch.warm.clear();
        let mut weights = std::mem::take(&mut self.weights);
        let outside = {
            let mu = &self.mu;
            let centre = |i: usize| {
                let c = cand[i].1 as usize;
                &mu[c * d..(c + 1) * d]
            };
            least_spread_weights_of(
                x,
                cand.len(),
                centre,
                self.cfg.params.width,
                self.cfg.params.rho,
                &mut self.spread_scratch,
                &mut weights,
            );
            let mut e2 = 0.0;
            for p in 0..d {
                let m: f64 = (0..cand.len()).map(|i| weights[i] * centre(i)[p]).sum();
                e2 += (m - x[p]) * (m - x[p]);
            }
            !cand.is_empty() && e2.sqrt() > tol * self.cfg.params.width
        };
        self.weights = weights;
        self.cand = cand;
        outside
    }

    fn create(&mut self, x: &[f64]) {
        let c = self.len();
        let na = self.na;
        self.mu.extend_from_slice(x);
        self.index.push(x, 1.0);
        let vmax = self.cfg.v_max;
        for v in [
            &mut self.w,
            &mut self.r_sum,
            &mut self.t_sum,
            &mut self.w_nt,
            &mut self.density,
            &mut self.cont,
            &mut self.self_w,
        ] {
            v.resize((c + 1) * na, 0.0);
        }
        self.q.resize((c + 1) * na, vmax);
        if self.point_mode() {
            self.pq.resize((c + 1) * na * na, 0.0);
            self.base.resize((c + 1) * na, vmax);
        }
        self.d_sum.resize((c + 1) * na * self.d, 0.0);
        self.succ_y.resize((c + 1) * na * self.d, 0.0);
        self.succ_far2.resize((c + 1) * na, f64::INFINITY);
        self.succ.resize((c + 1) * na, Vec::new());
        for flags in [
            &mut self.spread_done,
            &mut self.is_dirty,
            &mut self.respread,
        ] {
            flags.resize((c + 1) * na, false);
        }
        self.v.push(vmax);
        self.preds.push(Vec::new());
        self.queued.push(false);
        // Pairs whose successor point is within reach of the new centre spread again.
        let mut cand = std::mem::take(&mut self.cand);
        let reach = self.cfg.reach2.sqrt();
        self.for_each_within(x, reach + self.max_shift, &mut cand);
        for &(_, c2) in &cand {
            let c2 = c2 as usize;
            if c2 == c {
                continue;
            }
            for a in 0..na {
                let ca = c2 * na + a;
                if !self.spread_done[ca] {
                    continue;
                }
                let y = &self.succ_y[ca * self.d..(ca + 1) * self.d];
                let d2: f64 = y.iter().zip(x).map(|(p, q)| (p - q) * (p - q)).sum();
                // With `nearest`, only a pair whose nearest centres the new one joins
                // spreads again: the others keep the weights they have, as they do while
                // their point moves by less than `respread`. Each is refreshed either way.
                if d2 <= self.cfg.reach2 {
                    if d2 <= self.succ_far2[ca]
                        || self.cfg.params.respread_new == RespreadNew::Reach
                    {
                        self.respread[ca] = true;
                    }
                    self.mark(ca);
                }
            }
        }
        self.cand = cand;
    }

    fn mark(&mut self, ca: usize) {
        if !self.is_dirty[ca] {
            self.is_dirty[ca] = true;
            self.dirty.push(ca as u32);
        }
    }

    /// Adds the transition (s, a, r, s′, terminal) to the model: `near_s` is s's
    /// assignment (from [`ClusterMdp::observe`]), `x`, `x2` the normalised states.
    pub fn record(
        &mut self,
        near_s: &[(u32, f64)],
        x: &[f64],
        a: usize,
        r: f64,
        x2: &[f64],
        terminal: bool,
    ) {
        let total: f64 = near_s.iter().map(|&(_, k)| k).sum();
        if !(total > 0.0) {
            return;
        }
        let d = self.d;
        for &(c, k) in near_s {
            let ca = c as usize * self.na + a;
            let g = k / total;
            self.density[ca] += k;
            self.w[ca] += g;
            self.r_sum[ca] += g * r;
            if terminal {
                self.t_sum[ca] += g;
            } else {
                self.w_nt[ca] += g;
                for p in 0..d {
                    self.d_sum[ca * d + p] += g * (x2[p] - x[p]);
                }
            }
            self.mark(ca);
        }
    }

    /// Brings every Bellman residual to ≤ τ for the current model (module docs).
    pub fn plan(&mut self) {
        self.plans += 1;
        let dirty = std::mem::take(&mut self.dirty);
        for &ca in &dirty {
            let ca = ca as usize;
            self.is_dirty[ca] = false;
            self.refresh_pair(ca);
        }
        let point = self.point_mode();
        for &ca in &dirty {
            let c = ca as usize / self.na;
            if point {
                self.enqueue_if_stale_point(c);
            } else {
                self.enqueue_if_stale(c);
            }
        }
        self.dirty = dirty;
        self.dirty.clear();
        if point {
            self.sweep_point();
        } else {
            self.sweep();
        }
    }

    /// Whether the plan backs up with the greedy value of the interpolated Q.
    fn point_mode(&self) -> bool {
        self.cfg.params.greedy_point.plans()
    }

    /// Q(c, a) with the successor worth `max_a′ Σ w_c′ Q(c′, a′)` (greedy_point), from
    /// the statistics, the successor weights and `q` (no kept state).
    fn q_point_with(&self, ca: usize, q: &[f64]) -> f64 {
        let na = self.na;
        self.q_from(ca, |succ| {
            (0..na)
                .map(|a| {
                    succ.iter()
                        .map(|&(c2, wt)| wt * q[c2 as usize * na + a])
                        .sum::<f64>()
                })
                .fold(f64::NEG_INFINITY, f64::max)
        })
    }

    /// Q* of the current model under greedy_point's backup, by plain Gauss–Seidel
    /// sweeps over every pair from `V_max` until no Q changes by more than `eps`: the
    /// reference the incremental sweep is tested against. O(k·A·A·n) per sweep.
    pub fn reference_point_q(&self, eps: f64) -> Vec<f64> {
        let mut q = vec![self.cfg.v_max; self.q.len()];
        loop {
            let mut change: f64 = 0.0;
            for ca in 0..q.len() {
                let t = self.q_point_with(ca, &q);
                change = change.max((t - q[ca]).abs());
                q[ca] = t;
            }
            if !(change > eps) {
                return q;
            }
        }
    }

    /// The greedy_point backup of (c, a) from the kept sums: `base + cont · max_a′ pq`.
    fn point_target(&self, ca: usize) -> f64 {
        let na = self.na;
        point_backup(
            self.base[ca],
            self.cont[ca],
            &self.pq[ca * na..(ca + 1) * na],
        )
    }

    /// The largest residual `|target − Q|` over c's pairs (greedy_point).
    fn point_residual(&self, c: usize) -> f64 {
        (c * self.na..(c + 1) * self.na)
            .map(|ca| (self.point_target(ca) - self.q[ca]).abs())
            .fold(0.0, f64::max)
    }

    fn enqueue_if_stale_point(&mut self, c: usize) {
        if !self.queued[c] && self.point_residual(c) > self.cfg.params.tolerance {
            self.queued[c] = true;
            self.queue.push_back(c as u32);
        }
    }

    /// Backs up queued clusters until every pair's residual is ≤ τ (greedy_point): the
    /// backup is a γ-contraction in Q (the weights are ≥ 0 and sum to 1), so then
    /// `‖Q − Q*‖∞ ≤ τ / (1 − γ)`. A cluster's pairs are solved together with the other
    /// clusters' Q held: a pair's weight on its own cluster, `w_cc`, couples its Q to the
    /// cluster's whole row. Then each change δ(c, a) moves `pq[(c″, a″), a]` by `w_c δ`
    /// for every pair (c″, a″) that leads to c, as V's changes move Q in the plain plan.
    fn sweep_point(&mut self) {
        let (na, tol) = (self.na, self.cfg.params.tolerance);
        let mut row = std::mem::take(&mut self.row);
        while let Some(c) = self.queue.pop_front() {
            let c = c as usize;
            self.queued[c] = false;
            if self.point_residual(c) <= tol {
                continue;
            }
            self.backups += 1;
            row.clear();
            row.extend_from_slice(&self.q[c * na..(c + 1) * na]);
            let converged = self.solve_cluster_row(c, &mut row);
            let preds = &self.preds[c];
            let (q, pq, cont, base, queued) = (
                &mut self.q,
                &mut self.pq,
                &self.cont,
                &self.base,
                &mut self.queued,
            );
            // Only the changes beyond τ / 4 are written: a pair left as it was keeps a
            // residual ≤ τ unless c's other changes move it, and then c is queued again.
            let mut moved = std::mem::take(&mut self.moved);
            moved.clear();
            for a in 0..na {
                let delta = row[a] - q[c * na + a];
                if delta.abs() > tol / 4.0 {
                    moved.push((a, delta));
                    q[c * na + a] = row[a];
                }
            }
            self.v[c] = top(&q[c * na..(c + 1) * na]);
            for p in preds {
                if moved.is_empty() {
                    break;
                }
                let (ca, cp) = (p.ca as usize, p.c as usize);
                let prow = &mut pq[ca * na..(ca + 1) * na];
                for &(a, delta) in &moved {
                    prow[a] += p.w * delta;
                }
                // a pair with cont 0 does not read the sums: its target did not move
                if cont[ca] != 0.0
                    && !queued[cp]
                    && (point_backup(base[ca], cont[ca], prow) - q[ca]).abs() > tol
                {
                    queued[cp] = true;
                    self.queue.push_back(cp as u32);
                }
            }
            self.moved = moved;
            // Each of c's pairs is now within τ of its backup: `x_a` is within τ / 16 of
            // its backup at the solved row x, the written row differs from x by ≤ τ / 4
            // (moving a backup by ≤ γ τ / 4), and an unwritten Q by ≤ τ / 4 from x_a.
            // Unless the solve hit its cap.
            if !converged {
                self.enqueue_if_stale_point(c);
            }
        }
        self.row = row;
    }

    /// Solves c's pairs together, the other clusters' Q held: `x` starts as c's Q row
    /// and ends at the row's fixed point within τ / 16 (at most 100 Gauss–Seidel passes).
    /// With `s = w_cc`, `P(a′) = pq[ca, a′] + s (x_a′ − Q(c, a′))` is the sum at the row
    /// x; the pair's own entry is affine in x_a, `P(a) = B + s x_a`, so its backup
    /// `x_a = base + cont · max(M, B + s x_a)`, `M = max_{a′≠a} P(a′)`, has the fixed
    /// point `max(base + cont M, (base + cont B) / (1 − cont s))` (both pieces are
    /// increasing with slope < 1).
    fn solve_cluster_row(&self, c: usize, x: &mut [f64]) -> bool {
        let (na, tol) = (self.na, self.cfg.params.tolerance);
        for _ in 0..100 {
            let mut change: f64 = 0.0;
            for a in 0..na {
                let ca = c * na + a;
                let cont = self.cont[ca];
                let new = if cont == 0.0 {
                    self.base[ca]
                } else {
                    let s = self.self_w[ca];
                    let prow = &self.pq[ca * na..(ca + 1) * na];
                    let qrow = &self.q[c * na..(c + 1) * na];
                    let mut m = f64::NEG_INFINITY;
                    for b in 0..na {
                        let pb = prow[b] + s * (x[b] - qrow[b]);
                        if b != a && pb > m {
                            m = pb;
                        }
                    }
                    let own = prow[a] - s * qrow[a];
                    let x1 = (self.base[ca] + cont * own) / (1.0 - cont * s);
                    let x2 = self.base[ca] + cont * m;
                    if x2 > x1 {
                        x2
                    } else {
                        x1
                    }
                };
                change = change.max((new - x[a]).abs());
                x[a] = new;
            }
            if change <= tol / 16.0 {
                return true;
            }
        }
        false
    }

    /// Recomputes (c, a)'s successor weights if needed, its coefficient and its Q exactly.
    fn refresh_pair(&mut self, ca: usize) {
        let (na, d) = (self.na, self.d);
        let c = ca / na;
        let known = self.density[ca] >= self.cfg.params.known;
        // An unknown pair is worth V_max whatever its successor: it is spread once known
        // (its density only grows, and every change of it marks the pair).
        if known && self.w_nt[ca] > 0.0 {
            let mut y = [0.0f64; 16];
            let mut yv;
            let y: &mut [f64] = if d <= 16 {
                &mut y[..d]
            } else {
                yv = vec![0.0; d];
                &mut yv
            };
            let mut shift2 = 0.0;
            for p in 0..d {
                let mp = self.mu[c * d + p];
                y[p] = (mp + self.d_sum[ca * d + p] / self.w_nt[ca]).clamp(0.0, 1.0);
                shift2 += (y[p] - mp) * (y[p] - mp);
            }
            self.max_shift = self.max_shift.max(shift2.sqrt());
            let old = &self.succ_y[ca * d..(ca + 1) * d];
            let moved = old
                .iter()
                .zip(y.iter())
                .any(|(o, n)| (o - n).abs() > self.cfg.params.respread);
            if !self.spread_done[ca] || self.respread[ca] || moved {
                self.spread_pair(ca, y);
            }
        }
        self.respread[ca] = false;
        if self.point_mode() {
            self.refresh_point(ca, known);
            return;
        }
        let q = if known {
            let w = self.w[ca];
            let t_bar = self.t_sum[ca] / w;
            let cont = if self.w_nt[ca] > 0.0 {
                self.cfg.params.gamma * (1.0 - t_bar).max(0.0)
            } else {
                0.0
            };
            self.cont[ca] = cont;
            let future = if self.w_nt[ca] > 0.0 && self.succ[ca].is_empty() {
                self.cfg.v_max
            } else {
                self.succ[ca]
                    .iter()
                    .map(|&(c2, wt)| wt * self.v[c2 as usize])
                    .sum()
            };
            self.r_sum[ca] / w + cont * future
        } else {
            self.cont[ca] = 0.0;
            self.cfg.v_max
        };
        self.q[ca] = q;
    }

    /// greedy_point: (c, a)'s `cont`, `base` and sums from scratch; Q is left as it is
    /// (the sweep backs it up if its residual now exceeds τ).
    fn refresh_point(&mut self, ca: usize, known: bool) {
        let na = self.na;
        // cont is 0 where the sums are not read: unknown, terminal only, or the sink
        let (cont, base) = if !known {
            (0.0, self.cfg.v_max)
        } else {
            let w = self.w[ca];
            let r_bar = self.r_sum[ca] / w;
            if !(self.w_nt[ca] > 0.0) {
                (0.0, r_bar)
            } else {
                let cont = self.cfg.params.gamma * (1.0 - self.t_sum[ca] / w).max(0.0);
                if self.succ[ca].is_empty() {
                    (0.0, r_bar + cont * self.cfg.v_max)
                } else {
                    (cont, r_bar)
                }
            }
        };
        self.cont[ca] = cont;
        self.base[ca] = base;
        let row = &mut self.pq[ca * na..(ca + 1) * na];
        row.fill(0.0);
        for &(c2, wt) in &self.succ[ca] {
            let qc = &self.q[c2 as usize * na..(c2 as usize + 1) * na];
            for (p, &qa) in row.iter_mut().zip(qc) {
                *p += wt * qa;
            }
        }
    }

    /// The least-spread weights of y over its nearest centres in reach.
    fn spread_pair(&mut self, ca: usize, y: &[f64]) {
        self.spreads += 1;
        let d = self.d;
        self.succ_y[ca * d..(ca + 1) * d].copy_from_slice(y);
        self.spread_done[ca] = true;
        let mut cand = std::mem::take(&mut self.cand);
        // keep_nearest's order does not depend on the candidates' (ties go to the lower c)
        self.within_unsorted(y, self.cfg.reach2.sqrt(), &mut cand);
        keep_nearest(&mut cand, self.cfg.params.neighbours);
        self.succ_far2[ca] = if cand.len() < self.cfg.params.neighbours {
            f64::INFINITY
        } else {
            cand.iter().map(|&(d2, _)| d2).fold(0.0, f64::max)
        };
        // the previous successors as the guess of the support (both sorted by cluster)
        let old = &self.succ[ca];
        self.spread_scratch.warm.clear();
        self.spread_scratch.warm.extend(
            cand.iter()
                .map(|&(_, c)| old.binary_search_by_key(&c, |e| e.0).is_ok()),
        );
        let mut weights = std::mem::take(&mut self.weights);
        let mu = &self.mu;
        least_spread_weights_of(
            y,
            cand.len(),
            |i| {
                let c = cand[i].1 as usize;
                &mu[c * d..(c + 1) * d]
            },
            self.cfg.params.width,
            self.cfg.params.rho,
            &mut self.spread_scratch,
            &mut weights,
        );
        let new: Vec<(u32, f64)> = cand
            .iter()
            .zip(&weights)
            .filter(|(_, &w)| w > 0.0)
            .map(|(&(_, c), &w)| (c, w))
            .collect();
        self.weights = weights;
        self.cand = cand;
        self.set_successors(ca, &new);
    }

    fn set_successors(&mut self, ca: usize, new: &[(u32, f64)]) {
        let old = std::mem::take(&mut self.succ[ca]);
        for &(c2, _) in &old {
            let p = &mut self.preds[c2 as usize];
            if let Some(i) = p.iter().position(|x| x.ca as usize == ca) {
                p.swap_remove(i);
            }
        }
        let c = (ca / self.na) as u32;
        self.self_w[ca] = 0.0;
        for &(c2, w) in new {
            self.preds[c2 as usize].push(Pred {
                ca: ca as u32,
                c,
                w,
            });
            if c2 == c {
                self.self_w[ca] = w;
            }
        }
        let mut old = old;
        old.clear();
        old.extend_from_slice(new);
        self.succ[ca] = old;
    }

    fn residual(&self, c: usize) -> f64 {
        let best = self.q[c * self.na..(c + 1) * self.na]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        (best - self.v[c]).abs()
    }

    fn enqueue_if_stale(&mut self, c: usize) {
        let r = self.residual(c);
        if r > self.cfg.params.tolerance && !self.queued[c] {
            self.queued[c] = true;
            self.queue.push_back(c as u32);
        }
    }

    /// The value of c that is a fixed point of its own backup with every other value
    /// held: a pair's successor weight on c itself, `s = γ (1 − T̄) w_cc`, makes
    /// `Q(c, a) = A_a + s_a V(c)`, whose fixed point under the max is
    /// `max_a A_a / (1 − s_a)` (with `A_a ≤ (1 − s_a) V*` for every a). Solving the
    /// self-loop at once saves the many small backups it would take otherwise (a centre
    /// keeps much of its own successor where one step moves less than the spacing).
    fn local_fixed_point(&self, c: usize) -> f64 {
        let na = self.na;
        let v = self.v[c];
        let mut best = f64::NEG_INFINITY;
        for a in 0..na {
            let ca = c * na + a;
            let s_a = self.cont[ca] * self.self_w[ca];
            let q = if s_a > 0.0 {
                (self.q[ca] - s_a * v) / (1.0 - s_a)
            } else {
                self.q[ca]
            };
            best = best.max(q);
        }
        best
    }

    /// Backs up queued clusters in turn until every residual is ≤ τ.
    fn sweep(&mut self) {
        let (na, tol) = (self.na, self.cfg.params.tolerance);
        while let Some(c) = self.queue.pop_front() {
            let c = c as usize;
            self.queued[c] = false;
            let best = self.local_fixed_point(c);
            let delta = best - self.v[c];
            if delta.abs() <= tol {
                continue;
            }
            self.v[c] = best;
            self.backups += 1;
            // The hot loop of the planner: borrow the fields apart, and test `queued`
            // before the residual (the same clusters are queued either way).
            let preds = &self.preds[c];
            let (q, v, cont, queued) = (&mut self.q, &self.v, &self.cont, &mut self.queued);
            for p in preds {
                let ca = p.ca as usize;
                let coef = cont[ca];
                if coef != 0.0 {
                    q[ca] += coef * p.w * delta;
                    let cp = p.c as usize;
                    if !queued[cp] {
                        let row = &q[cp * na..(cp + 1) * na];
                        let mut top = row[0];
                        for &x in &row[1..] {
                            if x > top {
                                top = x;
                            }
                        }
                        if (top - v[cp]).abs() > tol {
                            queued[cp] = true;
                            self.queue.push_back(cp as u32);
                        }
                    }
                }
            }
        }
    }

    /// The largest Bellman residual `|max_a Q̂(c, a) − V(c)|` with Q̂ recomputed from
    /// scratch for the current model and V (tests check it against τ after a plan); with
    /// greedy_point `plan`, the largest `|Q̂(c, a) − Q(c, a)|`, Q̂ its backup of Q.
    pub fn exact_residual(&self) -> f64 {
        if self.point_mode() {
            return (0..self.q.len())
                .map(|ca| (self.q_point_with(ca, &self.q) - self.q[ca]).abs())
                .fold(0.0, f64::max);
        }
        let mut worst: f64 = 0.0;
        for c in 0..self.len() {
            let mut best = f64::NEG_INFINITY;
            for a in 0..self.na {
                best = best.max(self.exact_q(c * self.na + a));
            }
            worst = worst.max((best - self.v[c]).abs());
        }
        worst
    }

    /// The least-spread weights of y over the candidates' centres (a fresh spreading).
    fn weights_over(
        &self,
        y: &[f64],
        cand: &[(f64, u32)],
        scratch: &mut SpreadScratch,
        out: &mut Vec<f64>,
    ) {
        least_spread_weights_of(
            y,
            cand.len(),
            |i| self.centre(cand[i].1 as usize),
            self.cfg.params.width,
            self.cfg.params.rho,
            scratch,
            out,
        );
    }

    /// The number of pairs whose successor weights are not those a fresh spreading at
    /// their point would give over the current centres (tests check it is 0: a new
    /// centre spreads again every pair it would change).
    pub fn stale_successors(&self) -> usize {
        let d = self.d;
        let (mut cand, mut weights) = (Vec::new(), Vec::new());
        let mut scratch = SpreadScratch::default();
        (0..self.succ.len())
            .filter(|&ca| self.spread_done[ca])
            .filter(|&ca| {
                let y = &self.succ_y[ca * d..(ca + 1) * d];
                self.for_each_within(y, self.cfg.reach2.sqrt(), &mut cand);
                keep_nearest(&mut cand, self.cfg.params.neighbours);
                self.weights_over(y, &cand, &mut scratch, &mut weights);
                let fresh = cand
                    .iter()
                    .zip(&weights)
                    .filter(|(_, &w)| w > 0.0)
                    .map(|(&(_, c), &w)| (c, w));
                !fresh.eq(self.succ[ca].iter().copied())
            })
            .count()
    }

    /// Q(c, a) from the statistics, the successor weights and V (no kept state).
    pub fn exact_q(&self, ca: usize) -> f64 {
        self.q_with(ca, &self.v)
    }

    /// Q(c, a) from the statistics and the successor weights for the values `v`.
    fn q_with(&self, ca: usize, v: &[f64]) -> f64 {
        self.q_from(ca, |succ| {
            succ.iter().map(|&(c2, wt)| wt * v[c2 as usize]).sum()
        })
    }

    /// Q(c, a) from the statistics, with `future(successors)` the successors' value:
    /// `V_max` for an unknown pair or the optimistic sink, `R̄` after a termination.
    fn q_from(&self, ca: usize, future: impl Fn(&[(u32, f64)]) -> f64) -> f64 {
        if self.density[ca] < self.cfg.params.known {
            return self.cfg.v_max;
        }
        let w = self.w[ca];
        if !(self.w_nt[ca] > 0.0) {
            return self.r_sum[ca] / w;
        }
        let cont = self.cfg.params.gamma * (1.0 - self.t_sum[ca] / w).max(0.0);
        let future = if self.succ[ca].is_empty() {
            self.cfg.v_max
        } else {
            future(&self.succ[ca])
        };
        self.r_sum[ca] / w + cont * future
    }

    /// V* of the current model (statistics and successor weights as they are) by plain
    /// value iteration from `V_max` until no value changes by more than `eps`: the
    /// reference the planner's incremental sweep is tested against. O(k·A) per sweep.
    pub fn reference_values(&self, eps: f64) -> Vec<f64> {
        let (k, na) = (self.len(), self.na);
        let mut v = vec![self.cfg.v_max; k];
        loop {
            let mut change: f64 = 0.0;
            for c in 0..k {
                let best = (0..na)
                    .map(|a| self.q_with(c * na + a, &v))
                    .fold(f64::NEG_INFINITY, f64::max);
                change = change.max((best - v[c]).abs());
                v[c] = best;
            }
            if !(change > eps) {
                return v;
            }
        }
    }

    /// The successor weights of (c, a) (empty: none computed, or the optimistic sink).
    pub fn successors(&self, c: usize, a: usize) -> &[(u32, f64)] {
        &self.succ[c * self.na + a]
    }

    /// Q at the normalised state x for every action: a blend of Q(c, a) over the
    /// clusters in reach with the sharper acting kernel, `V_max` for an action the
    /// nearest cluster does not know. Returns whether any cluster was in reach.
    pub fn q_at(&self, x: &[f64], near: &[(u32, f64)], out: &mut [f64]) -> bool {
        let m = self.cfg.params.known;
        if self.cfg.params.greedy_point.acts() {
            return self.q_at_point(x, near, out);
        }
        blend_q(
            &self.mu,
            &self.q,
            |ca| self.density[ca] >= m,
            self.cfg.params.act_width,
            self.cfg.v_max,
            x,
            near,
            out,
        )
    }

    /// Q at x by the least-spread interpolation of Q(c, a) (greedy_point).
    fn q_at_point(&self, x: &[f64], near: &[(u32, f64)], out: &mut [f64]) -> bool {
        let na = out.len();
        out.fill(self.cfg.v_max);
        let Some(&(nearest, _)) = near.iter().fold(None::<&(u32, f64)>, |best, e| match best {
            Some(b) if b.1 >= e.1 => Some(b),
            _ => Some(e),
        }) else {
            return false;
        };
        let mut cand: Vec<(f64, u32)> = near
            .iter()
            .map(|&(c, _)| (self.dist2(c as usize, x), c))
            .collect();
        keep_nearest(&mut cand, self.cfg.params.neighbours);
        let mut w = Vec::new();
        self.weights_over(x, &cand, &mut SpreadScratch::default(), &mut w);
        let m = self.cfg.params.known;
        for a in 0..na {
            if self.density[nearest as usize * na + a] >= m {
                out[a] = cand
                    .iter()
                    .zip(&w)
                    .map(|(&(_, c), &wt)| wt * self.q[c as usize * na + a])
                    .sum();
            }
        }
        true
    }

    /// What a saved agent needs to act as this one: the centres, Q and the known pairs.
    pub fn readout(&self) -> (Vec<f64>, Vec<f64>, Vec<bool>) {
        let m = self.cfg.params.known;
        (
            self.mu.clone(),
            self.q.clone(),
            self.density.iter().map(|&n| n >= m).collect(),
        )
    }

    /// The work done so far: plans, spreadings (successor weights computed) and backups.
    pub fn work(&self) -> (u64, u64, u64) {
        (self.plans, self.spreads, self.backups)
    }

    /// The share of pairs that are known.
    pub fn known_share(&self) -> f64 {
        if self.density.is_empty() {
            return 0.0;
        }
        let m = self.cfg.params.known;
        self.density.iter().filter(|&&n| n >= m).count() as f64 / self.density.len() as f64
    }
}

/// Whether x is certainly not outside the hull by [`ClusterMdp::outside_hull`]'s test,
/// found without its solve: x inside the simplex of `d + 1` of its `d + 2` nearest
/// centres `near` (barycentric weights w′ ≥ 0; d ≤ 3). The least-spread objective J
/// (module docs of [`super::spread`]) at its optimum w* is at most J′ = J(w′), so
/// `ρ‖Σ w*_i e_i‖ ≤ √J′` and `ρ|Σ w*_i − 1| ≤ √J′`, and the normalised weights miss x
/// by at most `t / (1 − t)` widths, `t = √J′ / ρ`. Taken when that is below half the
/// test's tolerance, so the solve would have answered the same. J′ is J evaluated at
/// the w′ the LU gives, so the bound holds however accurate that solve was.
fn inside_a_simplex(
    x: &[f64],
    near: &[(f64, u32)],
    mu: &[f64],
    (width, rho, tol): (f64, f64, f64),
    lu: &mut DenseLu,
    a: &mut Vec<f64>,
) -> bool {
    let d = x.len();
    let n = d + 1;
    if d == 0 || d > 3 || near.len() < n {
        return false;
    }
    let centre = |c: u32| &mu[c as usize * d..(c as usize + 1) * d];
    // leave each one out in turn (none when there are only d + 1)
    let skips = if near.len() > n {
        0..near.len()
    } else {
        near.len()..near.len() + 1
    };
    for skip in skips {
        let mut idx = [0u32; 4];
        let simplex = near.iter().enumerate().filter(|&(i, _)| i != skip);
        for (slot, (_, &(_, c))) in idx.iter_mut().zip(simplex) {
            *slot = c;
        }
        // Σ w_i (μ_i − x) = 0 and Σ w_i = 1: row p < d for coordinate p, row d the sum
        a.clear();
        for p in 0..n {
            a.extend(
                idx[..n]
                    .iter()
                    .map(|&c| if p < d { centre(c)[p] - x[p] } else { 1.0 }),
            );
        }
        if !lu.factor(a, n) {
            continue;
        }
        let mut w = [0.0f64; 4];
        w[d] = 1.0;
        lu.solve(&mut w[..n]);
        if !w[..n].iter().all(|&v| v >= 0.0 && v.is_finite()) {
            continue;
        }
        // J(w′) = ρ²‖Σ w e‖² + ρ²(Σ w − 1)² + Σ w² ‖e‖², e_i = (μ_i − x) / b
        let (mut miss, mut spread) = ([0.0f64; 3], 0.0);
        for (&c, &wi) in idx[..n].iter().zip(&w[..n]) {
            let mut e2 = 0.0;
            for p in 0..d {
                let e = (centre(c)[p] - x[p]) / width;
                miss[p] += wi * e;
                e2 += e * e;
            }
            spread += wi * wi * e2;
        }
        let sum: f64 = w[..n].iter().sum();
        let j = rho * rho * (miss[..d].iter().map(|m| m * m).sum::<f64>() + (sum - 1.0).powi(2))
            + spread;
        let t = j.sqrt() / rho;
        if t < 1.0 && t / (1.0 - t) <= 0.5 * tol {
            return true;
        }
    }
    false
}

/// The largest entry of a non-empty row of finite values (plain comparisons: cheaper
/// than `f64::max`'s NaN handling in the planner's inner loops).
fn top(row: &[f64]) -> f64 {
    let mut t = row[0];
    for &x in &row[1..] {
        if x > t {
            t = x;
        }
    }
    t
}

/// greedy_point's backup of a pair from its kept sums: `base + cont · max_a′ sums`.
fn point_backup(base: f64, cont: f64, sums: &[f64]) -> f64 {
    if cont == 0.0 {
        base
    } else {
        base + cont * top(sums)
    }
}

/// Keeps the `n` nearest of the candidates `(‖x − μ_c‖², c)` (ties to the lower index),
/// in increasing order of c.
fn keep_nearest(cand: &mut Vec<(f64, u32)>, n: usize) {
    if cand.len() > n {
        cand.select_nth_unstable_by(n - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        cand.truncate(n);
    }
    cand.sort_unstable_by_key(|&(_, c)| c);
}

/// The acting rule of [`ClusterMdp::q_at`] over plain data (`mu`: `k × d` centres,
/// `q`: `k × na`, `known(c·na + a)`), shared with saved agents so both give the same Q
/// bit for bit: a blend of Q(c, a) with the kernel of width `act_width` over the
/// clusters in `near` (found at the clusters' width), `v_max` for an action unknown at
/// the nearest cluster (the largest kernel value, ties to the lowest index).
#[allow(clippy::too_many_arguments)]
pub fn blend_q(
    mu: &[f64],
    q: &[f64],
    known: impl Fn(usize) -> bool,
    act_width: f64,
    v_max: f64,
    x: &[f64],
    near: &[(u32, f64)],
    out: &mut [f64],
) -> bool {
    let na = out.len();
    let d = x.len();
    out.fill(v_max);
    let Some(&(nearest, _)) = near.iter().fold(None::<&(u32, f64)>, |best, e| match best {
        Some(b) if b.1 >= e.1 => Some(b),
        _ => Some(e),
    }) else {
        return false;
    };
    let ba2 = act_width * act_width;
    let mut total = 0.0;
    let mut acc = [0.0f64; 32];
    let mut accv;
    let acc: &mut [f64] = if na <= 32 {
        &mut acc[..na]
    } else {
        accv = vec![0.0; na];
        &mut accv
    };
    for &(c, _) in near {
        let c = c as usize;
        let d2: f64 = mu[c * d..(c + 1) * d]
            .iter()
            .zip(x)
            .map(|(m, y)| (m - y) * (m - y))
            .sum();
        let g = (-d2 / ba2).exp();
        total += g;
        for (a, s) in acc.iter_mut().enumerate() {
            *s += g * q[c * na + a];
        }
    }
    for a in 0..na {
        if known(nearest as usize * na + a) {
            out[a] = if total > 0.0 {
                acc[a] / total
            } else {
                q[nearest as usize * na + a]
            };
        }
    }
    true
}

/// The clusters within `reach2` (squared) of x with their kernel values at width
/// `width`, by index: a plain scan (what [`ClusterMdp::near`] finds through its grid).
pub fn near_by_scan(mu: &[f64], x: &[f64], width: f64, reach2: f64, out: &mut Vec<(u32, f64)>) {
    let d = x.len();
    let b2 = width * width;
    out.clear();
    for (c, m) in mu.chunks_exact(d.max(1)).enumerate() {
        let d2: f64 = m.iter().zip(x).map(|(m, y)| (m - y) * (m - y)).sum();
        if d2 <= reach2 {
            out.push((c as u32, (-d2 / b2).exp()));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng as _;

    /// Where the simplex test says "inside", the least-spread solve misses x by at most
    /// half the hull test's tolerance (so the hull test would say the same), and it
    /// says so for most points among the centres.
    #[test]
    fn inside_a_simplex_implies_the_solve_reproduces_the_point() {
        let mut rng = crate::seed::rng_from_seed(5);
        let (width, rho, tol) = (0.06, 30.0, 0.25);
        let mut taken = 0;
        for trial in 0..2000 {
            let n = rng.gen_range(3..=12);
            let mu: Vec<f64> = (0..2 * n).map(|_| rng.gen_range(0.4..0.6)).collect();
            // among the centres, or half the time also beyond them
            let r = if trial % 2 == 0 { 0.08 } else { 0.2 };
            let x = [
                rng.gen_range(0.5 - r..0.5 + r),
                rng.gen_range(0.5 - r..0.5 + r),
            ];
            let cand: Vec<(f64, u32)> = (0..n)
                .map(|c| {
                    let d2 = (mu[2 * c] - x[0]).powi(2) + (mu[2 * c + 1] - x[1]).powi(2);
                    (d2, c as u32)
                })
                .collect();
            let mut near = cand.clone();
            keep_nearest(&mut near, 4);
            let (mut lu, mut a) = (DenseLu::default(), Vec::new());
            if !inside_a_simplex(&x, &near, &mu, (width, rho, tol), &mut lu, &mut a) {
                continue;
            }
            taken += 1;
            let mut kept = cand.clone();
            keep_nearest(&mut kept, 8);
            let mut scratch = SpreadScratch::default();
            let mut w = Vec::new();
            least_spread_weights_of(
                &x,
                kept.len(),
                |i| {
                    let c = kept[i].1 as usize;
                    &mu[2 * c..2 * c + 2]
                },
                width,
                rho,
                &mut scratch,
                &mut w,
            );
            let miss: f64 = (0..2)
                .map(|p| {
                    let m: f64 = (0..kept.len())
                        .map(|i| w[i] * mu[2 * kept[i].1 as usize + p])
                        .sum();
                    (m - x[p]).powi(2)
                })
                .sum::<f64>()
                .sqrt();
            assert!(miss <= 0.5 * tol * width, "miss {miss} at {x:?}");
        }
        assert!(taken > 250, "taken {taken} of 2000");
    }
}
