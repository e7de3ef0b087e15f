//! The clustering, the transition model and the evaluation wired together in
//! the order of Algorithm 1 (lines 6–15): cluster the sample, update the
//! transition statistics, recompute the weights. The agent adds action selection.
//!
//! The evaluation is either Eq. 24's weights ([`Evaluation`], `solver =
//! "incremental"` or `"dense"`) or the cluster values of Eq. 21 by a sparse solve
//! ([`ClusterValues`], `solver = "values"`); the other one stays empty.

use super::evaluation::{EvalConfig, Evaluation, NonFiniteWeights, Solver};
use super::mixture::{ClusterStep, Mixture, MixtureConfig, Search};
use super::model::{ClusterModel, Next};
use super::values::ClusterValues;

/// Mixture + cluster model + evaluation.
#[derive(Debug, Clone)]
pub struct ClusterLearner {
    mixture: Mixture,
    model: ClusterModel,
    /// Eq. 24's weights (empty when `values` is in use).
    eval: Evaluation,
    /// The cluster values by a sparse solve, with `solver = "values"`.
    values: Option<ClusterValues>,
    solve_every: usize,
    since_solve: usize,
}

impl ClusterLearner {
    pub fn new(
        mix: MixtureConfig,
        gamma: f64,
        every_step: bool,
        eval: EvalConfig,
        solve_every: usize,
    ) -> Self {
        ClusterLearner {
            mixture: Mixture::new(mix),
            model: ClusterModel::new(gamma, every_step),
            values: (eval.solver() == Solver::Values).then(|| {
                ClusterValues::new(
                    eval.tolerance(),
                    eval.max_backups(),
                    eval.check_every(),
                    eval.bonus(),
                )
            }),
            eval: Evaluation::new(eval),
            solve_every: solve_every.max(1),
            since_solve: 0,
        }
    }

    /// The transition model's cut of long stays (`ClusterModel::with_max_stay`).
    pub fn with_max_stay(mut self, max_stay: u32) -> Self {
        self.model = self.model.with_max_stay(max_stay);
        self
    }

    /// How the values solver keeps `v` (no effect with Eq. 24's solvers).
    pub fn with_value_method(mut self, method: crate::cluster::values::ValueMethod) -> Self {
        self.set_value_method(method);
        self
    }
    /// Switches how the values solver keeps `v`; a factored solve factorises the
    /// current H at its first solve.
    pub fn set_value_method(&mut self, method: crate::cluster::values::ValueMethod) {
        if let Some(v) = &mut self.values {
            v.set_method(method);
        }
    }

    /// Sets the values solver's cap of backups per solve.
    pub fn set_max_backups(&mut self, max_backups: usize) {
        if let Some(v) = &mut self.values {
            v.set_max_backups(max_backups);
        }
    }

    /// The on-line mixture.
    pub fn mixture(&self) -> &Mixture {
        &self.mixture
    }
    /// The cluster transition model.
    pub fn model(&self) -> &ClusterModel {
        &self.model
    }
    /// Eq. 24's weights and their solver (empty with `solver = "values"`).
    pub fn eval(&self) -> &Evaluation {
        &self.eval
    }
    /// The cluster values by the sparse solve (`solver = "values"`), else `None`.
    pub fn values(&self) -> Option<&ClusterValues> {
        self.values.as_ref()
    }
    /// Makes the Eq. 24 evaluation use the portable kernels (tests compare them
    /// with the fused ones).
    pub fn use_portable_kernels(&mut self) {
        self.eval.use_portable_kernels();
    }
    /// Switches the mixture's search (full scan or index, `docs/method.md` §2.6).
    pub fn set_search(&mut self, search: Search) {
        self.mixture.set_search(search);
    }

    /// Prepares the distances of `s` to every cluster for the readout that
    /// chooses the action at `s` and the E-step of the sample that follows
    /// ([`Mixture::prepare_query`]; the same numbers, computed once).
    pub fn prepare_query(&mut self, s: &[f64]) {
        self.mixture.prepare_query(s);
    }

    /// Clusters `(s, a)` and propagates the change to the model and the evaluation.
    /// `reward` is the reward gathered since the previous sample of the episode
    /// (`None` for an episode's first sample).
    fn cluster(&mut self, s: &[f64], a: usize, lambda: f64, reward: Option<f64>) -> ClusterStep {
        let step = self.mixture.observe(s, a, lambda);
        if step.created {
            self.model.add_cluster();
            match &mut self.values {
                Some(v) => v.grow(),
                None => self.eval.grow(),
            }
        }
        match reward {
            None => self.model.begin_episode(step.winner),
            Some(r) => {
                if let Some(p) = self.model.step(r, Next::Cluster(step.winner)) {
                    self.row_changed(p);
                }
            }
        }
        // the values of Eq. 21 do not depend on μ, Σ, ρ; Φ (Eq. 23) does
        if self.values.is_none() {
            for &c in self.mixture.changed() {
                self.eval.cluster_changed(c, &self.mixture);
            }
        }
        step
    }

    fn row_changed(&mut self, p: usize) {
        match &mut self.values {
            Some(v) => v.h_row_changed(p, &self.model),
            None => self.eval.h_row_changed(p, &self.model),
        }
    }

    /// The clusters' values: `v` of Eq. 21 (`solver = "values"`) or `(Φw)_j` (Eq. 24).
    pub fn cluster_values(&self, out: &mut Vec<f64>) {
        match &self.values {
            Some(v) => {
                out.clear();
                out.extend_from_slice(v.values());
            }
            None => self.eval.cluster_values(out),
        }
    }

    /// An episode's first sample.
    pub fn begin(
        &mut self,
        s: &[f64],
        a: usize,
        lambda: f64,
    ) -> Result<ClusterStep, NonFiniteWeights> {
        let step = self.cluster(s, a, lambda, None);
        self.maybe_solve()?;
        Ok(step)
    }

    /// The reward of the last action and the next sample.
    pub fn next(
        &mut self,
        reward: f64,
        s: &[f64],
        a: usize,
        lambda: f64,
    ) -> Result<ClusterStep, NonFiniteWeights> {
        let step = self.cluster(s, a, lambda, Some(reward));
        self.maybe_solve()?;
        Ok(step)
    }

    /// The reward of the last action, and the episode ends (terminated: a
    /// departure to ⊥; truncated: the open segment is dropped).
    pub fn end(&mut self, reward: f64, terminated: bool) -> Result<(), NonFiniteWeights> {
        let next = if terminated {
            Next::Terminal
        } else {
            Next::Truncated
        };
        if let Some(p) = self.model.step(reward, next) {
            self.row_changed(p);
        }
        self.maybe_solve()
    }

    fn maybe_solve(&mut self) -> Result<(), NonFiniteWeights> {
        self.since_solve += 1;
        if self.since_solve >= self.solve_every {
            self.since_solve = 0;
            self.solve()?;
        }
        Ok(())
    }

    fn solve(&mut self) -> Result<(), NonFiniteWeights> {
        match &mut self.values {
            Some(v) => {
                if v.solve() {
                    Ok(())
                } else {
                    Err(NonFiniteWeights { k: v.len() })
                }
            }
            None => self.eval.solve(),
        }
    }

    /// Switches between Eq. 24's solvers (`incremental` / `dense`, e.g. to compare
    /// with a dense re-solve). A learner built with `values` keeps it: the Eq. 24
    /// system was never formed.
    pub fn set_solver(&mut self, solver: Solver) {
        if self.values.is_none() && solver != Solver::Values {
            self.eval.set_solver(solver);
        }
    }

    /// Forces a solve of everything pending.
    pub fn solve_now(&mut self) -> Result<(), NonFiniteWeights> {
        self.since_solve = 0;
        self.solve()
    }
}
