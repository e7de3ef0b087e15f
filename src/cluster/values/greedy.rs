//! Greedy backups of the cluster values (`backup = "greedy"`, `docs/method.md` §4.4).
//!
//! Eq. 21 evaluates the behaviour that produced the data: a cluster's successor j'
//! enters with its own value `v_j'`, the value of the action that was taken there.
//! Fitted R-MAX (Jong & Stone 2007) plans instead: the successor's state enters with
//! the best action the model offers there, and an action the model knows too little
//! about reads the optimistic value. With greedy backups
//!
//! `v_j = R̄_j + Σ_{j'} P(j'|j) γ^{t̄_{j,j'}} V(j')`, `V(j') = max_a Q̂(μ_{j'}, a)`,
//!
//! `Q̂` the optimistic readout (`docs/method.md` §4.3) at the successor's centre
//! (⊥ contributes 0). For fixed kernels `Q̂(x, a)` is affine in `v`: the **stencil**
//! of `j'` holds, for every cluster `i` with `g_i(μ_{j'}) ≥ floor`, the weights
//! `g_i min(n_{i,a}, m) / max(W_a, m)`, and per action the constant
//! `max(0, m − W_a) V_opt / max(W_a, m)`. The weights are ≥ 0 and, with the
//! constant's share, sum to 1, and `max` is 1-Lipschitz, so with γ < 1 the backup is
//! a γ-contraction in the sup norm and asynchronous backups converge to its unique
//! fixed point. Optimism now travels: a cluster from which an unknown action is one
//! segment away is valued as if that action led to `V_opt`, so the greedy policy
//! heads for what the model does not know, also inside a region already covered.
//!
//! **Prioritized backups.** A backup of `p` that changes `v_p` by Δ changes `V(u)`
//! by at most `|Δ| max_a w_{u,p,a}` for every `u` whose stencil holds `p`, and the
//! target of every predecessor `q` of `u` by `P γ^t̄` times that. These bounds are
//! summed per cluster (`slack`); `q` is queued once its slack exceeds τ and its
//! slack is zeroed when it is backed up. So when the queue is empty every Bellman
//! residual is ≤ τ and `‖v − v*‖_∞ ≤ τ / (1 − γ)` for the stencils as they are.
//!
//! **Stencils go stale** as the kernels move and the counts grow with each sample:
//! a new cluster's stencil and those of the clusters near it are computed when it
//! joins, and every stencil every `refresh` solves (then every cluster is backed up
//! again).

use super::{ClusterValues, SweepOrder};
use crate::cluster::mixture::Mixture;
use crate::cluster::readout::MAX_READOUT_ACTIONS;

/// Kernels `g_i(μ_{j'})` below this are left out of a stencil (about 3.7 standard
/// deviations; the default).
pub const STENCIL_FLOOR: f64 = 1e-3;

/// The readout of `V(j')` as an affine function of `v`.
#[derive(Debug, Clone, Default)]
struct Stencil {
    idx: Vec<usize>,
    /// `idx.len() × actions`, row-major.
    w: Vec<f64>,
    /// Per action.
    konst: Vec<f64>,
    /// Per action: `W_a ≥ m` at the centre.
    known: Vec<bool>,
}

/// The state of greedy backups: stencils, their users, the slacks.
#[derive(Debug, Clone)]
pub struct GreedyBackup {
    known_count: f64,
    optimistic_value: f64,
    actions: usize,
    floor: f64,
    /// Max over the known actions only (`backup = "greedy-known"`): no optimism
    /// travels, an unknown action at a successor is left out of its max.
    known_only: bool,
    refresh: usize,
    since_refresh: usize,
    stencils: Vec<Stencil>,
    /// `users[i]`: `(u, max_a w_{u,i,a})` for every stencil `u` that holds `i`.
    users: Vec<Vec<(usize, f64)>>,
    slack: Vec<f64>,
    /// Stencils computed (at creations and refreshes).
    pub(super) stencils_built: u64,
}

impl GreedyBackup {
    /// `m = known_count`, `V_opt = optimistic_value` of the optimistic readout,
    /// `actions` actions, kernels below `floor` dropped, all stencils rebuilt every
    /// `refresh` solves.
    pub fn new(
        known_count: f64,
        optimistic_value: f64,
        actions: usize,
        floor: f64,
        refresh: usize,
    ) -> Self {
        GreedyBackup {
            known_count,
            optimistic_value,
            actions: actions.clamp(1, MAX_READOUT_ACTIONS),
            floor,
            known_only: false,
            refresh: refresh.max(1),
            since_refresh: 0,
            stencils: Vec::new(),
            users: Vec::new(),
            slack: Vec::new(),
            stencils_built: 0,
        }
    }

    /// Takes the max over the known actions only (`W_a ≥ m` at the successor's
    /// centre); a successor with no known action enters with its own value, as in
    /// Eq. 21.
    pub fn known_only(mut self, yes: bool) -> Self {
        self.known_only = yes;
        self
    }

    fn grow_to(&mut self, k: usize) {
        while self.stencils.len() < k {
            self.stencils.push(Stencil::default());
            self.users.push(Vec::new());
            self.slack.push(0.0);
        }
    }

    /// Computes stencil `u` from the mixture (users not updated).
    fn build(&mut self, mix: &Mixture, u: usize) -> Stencil {
        self.stencils_built += 1;
        let a_n = self.actions;
        let m = self.known_count;
        let mut st = std::mem::take(&mut self.stencils[u]);
        st.idx.clear();
        st.w.clear();
        let mut wsum = [0.0f64; MAX_READOUT_ACTIONS];
        let floor = self.floor;
        mix.for_each_kernel(mix.mu(u), floor.max(f64::MIN_POSITIVE), |i, g| {
            if g < floor || i >= self.stencils.len() {
                return;
            }
            let n = mix.counts(i);
            st.idx.push(i);
            for a in 0..a_n {
                let c = g * n[a].min(m);
                st.w.push(c);
                wsum[a] += c;
            }
        });
        st.konst.clear();
        st.known.clear();
        for a in 0..a_n {
            st.known.push(wsum[a] >= m);
            let den = wsum[a].max(m);
            st.konst
                .push((m - wsum[a]).max(0.0) * self.optimistic_value / den);
            for e in 0..st.idx.len() {
                st.w[e * a_n + a] /= den;
            }
        }
        st
    }

    /// Replaces stencil `u`, keeping the users' lists right.
    fn rebuild_one(&mut self, mix: &Mixture, u: usize) {
        for &i in &self.stencils[u].idx {
            self.users[i].retain(|e| e.0 != u);
        }
        // the fallback entry of `known_only` (below)
        self.users[u].retain(|e| e.0 != u);
        let st = self.build(mix, u);
        self.add_users(u, &st);
        self.stencils[u] = st;
    }

    fn add_users(&mut self, u: usize, st: &Stencil) {
        let a_n = self.actions;
        for (e, &i) in st.idx.iter().enumerate() {
            let wmax = st.w[e * a_n..(e + 1) * a_n]
                .iter()
                .fold(0.0f64, |a, &x| a.max(x));
            self.users[i].push((u, wmax));
        }
        if self.known_only && !st.known.iter().any(|&k| k) {
            // no known action: V(u) = v_u, a weight of 1 on u itself
            self.users[u].push((u, 1.0));
        }
    }

    /// Every stencil afresh.
    fn rebuild_all(&mut self, mix: &Mixture) {
        self.grow_to(mix.len());
        self.users.iter_mut().for_each(|u| u.clear());
        for u in 0..self.stencils.len() {
            let st = self.build(mix, u);
            self.add_users(u, &st);
            self.stencils[u] = st;
        }
        self.since_refresh = 0;
    }

    /// `V(u) = max_a Q̂(μ_u, a)` from its stencil (over the known actions only
    /// with `known_only`, and then `v_u` if none is known).
    fn state_value(&self, u: usize, v: &[f64]) -> f64 {
        let st = &self.stencils[u];
        let a_n = self.actions;
        let mut acc = [0.0f64; MAX_READOUT_ACTIONS];
        acc[..a_n].copy_from_slice(&st.konst);
        for (e, &i) in st.idx.iter().enumerate() {
            let x = v[i];
            for (acc, w) in acc[..a_n].iter_mut().zip(&st.w[e * a_n..(e + 1) * a_n]) {
                *acc += w * x;
            }
        }
        if self.known_only {
            let best = acc[..a_n]
                .iter()
                .zip(&st.known)
                .filter(|(_, &k)| k)
                .fold(f64::NEG_INFINITY, |a, (&x, _)| a.max(x));
            if best == f64::NEG_INFINITY {
                v[u]
            } else {
                best
            }
        } else {
            acc[..a_n].iter().fold(f64::NEG_INFINITY, |a, &x| a.max(x))
        }
    }
}

impl ClusterValues {
    /// Switches to greedy backups (replacing Eq. 21's evaluation; γ < 1).
    pub fn with_greedy(mut self, greedy: GreedyBackup) -> Self {
        self.factored = None;
        // greedy backups work through the first-in first-out list
        self.set_order(SweepOrder::Fifo);
        self.greedy = Some(greedy);
        self
    }

    /// Whether backups are greedy.
    pub fn is_greedy(&self) -> bool {
        self.greedy.is_some()
    }

    /// Stencils computed so far (greedy backups), else 0.
    pub fn stencils_built(&self) -> u64 {
        self.greedy.as_ref().map_or(0, |g| g.stencils_built)
    }

    /// The greedy backup's target for `p`: `R̄_p + Σ P γ^t̄ V(successor)`.
    fn greedy_target(&self, g: &GreedyBackup, p: usize) -> f64 {
        let mut t = self.rbar[p];
        for &(c, h) in &self.rows[p] {
            t -= h * g.state_value(c, &self.v);
        }
        let self_loop = 1.0 - self.diag[p];
        if self_loop > 0.0 {
            t += self_loop * g.state_value(p, &self.v);
        }
        t
    }

    /// The largest Bellman residual of the greedy backup, `max_p |target_p − v_p|`
    /// (O(k · stencil), on demand), relative to `max |R̄|` as
    /// [`exact_residual`](Self::exact_residual).
    pub fn greedy_residual(&self) -> f64 {
        let Some(g) = &self.greedy else { return 0.0 };
        let rmax = (0..self.v.len()).fold(0.0f64, |a, p| {
            a.max((self.greedy_target(g, p) - self.v[p]).abs())
        });
        if self.rbar_scale > 0.0 {
            rmax / self.rbar_scale
        } else {
            rmax
        }
    }

    /// A new cluster joined the mixture (after [`grow`](Self::grow)): its stencil,
    /// and those of the clusters near it, which may now hold it.
    pub fn greedy_cluster_created(&mut self, mix: &Mixture, j: usize) {
        let Some(mut g) = self.greedy.take() else {
            return;
        };
        g.grow_to(self.v.len());
        g.rebuild_one(mix, j);
        let near: Vec<usize> = g.stencils[j].idx.clone();
        for u in near {
            if u != j {
                g.rebuild_one(mix, u);
                self.queue_greedy_preds(u);
            }
        }
        self.greedy = Some(g);
    }

    /// Queues every cluster whose target reads `V(u)`.
    fn queue_greedy_preds(&mut self, u: usize) {
        for e in 0..self.preds[u].len() {
            let q = self.preds[u][e].0;
            self.queue(q);
        }
        if self.diag[u] < 1.0 {
            self.queue(u);
        }
    }

    /// Greedy backups until every residual bound is ≤ τ (or `max_backups`); every
    /// `refresh` solves the stencils are rebuilt and every cluster backed up.
    /// Returns false if a value is not finite.
    pub(super) fn solve_greedy(&mut self, mix: &Mixture) -> bool {
        let mut g = self.greedy.take().expect("greedy backups");
        g.grow_to(self.v.len());
        g.since_refresh += 1;
        if g.since_refresh >= g.refresh {
            g.rebuild_all(mix);
            for j in 0..self.v.len() {
                self.queue(j);
            }
        }
        let tau = self.threshold();
        let mut backups = 0usize;
        while let Some(&p) = self.work.front() {
            if backups >= self.max_backups {
                self.stats.capped += 1;
                break;
            }
            self.work.pop_front();
            self.queued[p] = false;
            backups += 1;
            g.slack[p] = 0.0;
            let target = self.greedy_target(&g, p);
            let delta = (target - self.v[p]).abs();
            self.v[p] = target;
            if delta == 0.0 {
                continue;
            }
            for e in 0..g.users[p].len() {
                let (u, wmax) = g.users[p][e];
                let bound = delta * wmax;
                for f in 0..self.preds[u].len() {
                    let (q, h) = self.preds[u][f];
                    g.slack[q] -= h * bound;
                    if g.slack[q] > tau {
                        self.queue(q);
                    }
                }
                let self_loop = 1.0 - self.diag[u];
                if self_loop > 0.0 {
                    g.slack[u] += self_loop * bound;
                    if g.slack[u] > tau {
                        self.queue(u);
                    }
                }
            }
        }
        self.stats.backups += backups as u64;
        self.stats.last_backups = backups as u64;
        let smax = g.slack.iter().fold(0.0f64, |a, &x| a.max(x));
        self.stats.residual = if self.rbar_scale > 0.0 {
            smax / self.rbar_scale
        } else {
            smax
        };
        self.greedy = Some(g);
        self.v.iter().all(|x| x.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cluster::mixture::MixtureParams;
    use crate::cluster::model::ClusterModel;
    use crate::cluster::readout::cluster_q_optimistic;
    use crate::seed::rng_from_seed;
    use rand::Rng;

    /// The chain 0 → 1 → 2 → ⊥ (reward −1 per step) over three clusters far apart
    /// (stencils hold only the cluster itself), each seen once with action 0 of 2:
    /// counts (0.9, 0.1), so with m = 0.5 action 0 is known and action 1 reads
    /// `(0.1 v_j + 0.4 V_opt) / 0.5`.
    fn greedy_chain(gamma: f64, v_opt: f64) -> Vec<f64> {
        let mut mix = Mixture::new(MixtureParams::new(1, 2, vec![1.0]).check().unwrap());
        let mut m = ClusterModel::new(gamma, false);
        let mut cv = ClusterValues::new(1e-13, 100_000, 4, 0.0).with_greedy(GreedyBackup::new(
            0.5,
            v_opt,
            2,
            STENCIL_FLOOR,
            1000,
        ));
        for (j, s) in [0.0, 10.0, 20.0].into_iter().enumerate() {
            let step = mix.observe(&[s], 0, 0.09);
            assert!(step.created && step.winner == j);
            m.add_cluster();
            cv.grow();
            cv.greedy_cluster_created(&mix, j);
        }
        assert!((mix.counts(0)[0] - 0.9).abs() < 1e-15 && (mix.counts(0)[1] - 0.1).abs() < 1e-15);
        super::super::chain_episode(&mut m, &mut cv, |cv| cv.solve_with(&mix), |_, _| {});
        assert!(cv.greedy_residual() < 1e-12);
        cv.values().to_vec()
    }

    /// With `V_opt = 0` the untried action is the better one at every successor:
    /// `V(j) = 0.2 v_j`, so `v_2 = −1`, `v_1 = −1 + 0.2 γ v_2`, `v_0 = −1 + 0.2 γ v_1`
    /// — the optimism of the successor's unknown action enters the value.
    #[test]
    fn greedy_chain_values_carry_the_optimism_of_unknown_actions() {
        let g = 0.9;
        let v = greedy_chain(g, 0.0);
        let v2 = -1.0;
        let v1 = -1.0 + 0.2 * g * v2;
        let v0 = -1.0 + 0.2 * g * v1;
        for (x, y) in v.iter().zip([v0, v1, v2]) {
            assert!((x - y).abs() < 1e-12, "{v:?}");
        }
    }

    /// With a pessimistic `V_opt` the known action wins everywhere and the greedy
    /// values are Eq. 21's: `(−(1+γ+γ²), −(1+γ), −1)`.
    #[test]
    fn greedy_chain_values_with_a_pessimistic_unknown_are_the_policy_values() {
        let g = 0.9;
        let v = greedy_chain(g, -1e3);
        let want = [-(1.0 + g + g * g), -(1.0 + g), -1.0];
        for (x, y) in v.iter().zip(want) {
            assert!((x - y).abs() < 1e-12, "{v:?}");
        }
    }

    /// A stencil (kernel floor 0) reads exactly the optimistic readout's
    /// `max_a Q̂(μ_u, a)` for any values.
    #[test]
    fn stencils_read_the_optimistic_readout_at_the_centres() {
        let mut mix = Mixture::new(MixtureParams::new(2, 3, vec![0.01, 0.02]).check().unwrap());
        let mut rng = rng_from_seed(11);
        for _ in 0..400 {
            let s = [rng.gen::<f64>(), rng.gen::<f64>()];
            mix.observe(&s, rng.gen_range(0..3), 0.09);
        }
        let k = mix.len();
        assert!(k > 20, "{k}");
        let (m, v_opt) = (5.0, -3.0);
        let mut g = GreedyBackup::new(m, v_opt, 3, 0.0, 1);
        g.rebuild_all(&mix);
        let v: Vec<f64> = (0..k).map(|_| -10.0 * rng.gen::<f64>()).collect();
        let mut q = [0.0; 3];
        for u in 0..k {
            cluster_q_optimistic(&mix, &v, 3, m, v_opt, mix.mu(u), &mut q, None);
            let want = q.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let got = g.state_value(u, &v);
            assert!((got - want).abs() < 1e-12, "cluster {u}: {got} vs {want}");
        }
        // the users' lists invert the stencils
        let held: usize = g.stencils.iter().map(|s| s.idx.len()).sum();
        assert_eq!(held, g.users.iter().map(|u| u.len()).sum::<usize>());
    }
}
