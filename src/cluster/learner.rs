//! The clustering, the transition model and the evaluation wired together in
//! the order of Algorithm 1 (lines 6–15): cluster the sample, update the
//! transition statistics, recompute the weights. The agent adds action selection.
//!
//! The evaluation is an [`Evaluator`]: Eq. 24's weights ([`Evaluation`], `solver =
//! "incremental"` or `"dense"`) or the cluster values of Eq. 21 by a sparse solve
//! ([`ClusterValues`], `solver = "values"`).

use super::evaluation::{EvalConfig, Evaluation, NonFiniteWeights, WeightsSolver};
use super::mixture::{ClusterStep, Mixture, MixtureConfig, Search};
use super::model::{ClusterModel, ModelConfig, Next};
use super::values::{ClusterValues, ValueMethod, ValuesConfig};

/// How the learner evaluates the clusters (checked).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EvaluatorConfig {
    /// Eq. 24's weights.
    Weights(EvalConfig),
    /// The cluster values of Eq. 21 by a sparse solve.
    Values(ValuesConfig),
}

impl EvaluatorConfig {
    /// The name of the variant as the `solver` key spells it.
    pub fn name(&self) -> &'static str {
        match self {
            EvaluatorConfig::Weights(e) => match e.solver() {
                WeightsSolver::Incremental => "incremental",
                WeightsSolver::Dense => "dense",
            },
            EvaluatorConfig::Values(_) => "values",
        }
    }
}

/// The evaluation a learner keeps.
#[derive(Debug, Clone)]
pub enum Evaluator {
    /// Eq. 24's weights and their solver (boxed, as the other: its scratch is
    /// about 5 KB).
    Weights(Box<Evaluation>),
    /// The cluster values of Eq. 21 and their sparse solver.
    Values(Box<ClusterValues>),
}

/// A setting asked of a learner whose evaluator does not have it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{setting}` is a setting of the {has_it} evaluator; this learner evaluates by {this}")]
pub struct NotThisEvaluator {
    pub setting: &'static str,
    pub has_it: &'static str,
    pub this: &'static str,
}

/// Mixture + cluster model + evaluation.
#[derive(Debug, Clone)]
pub struct ClusterLearner {
    mixture: Mixture,
    model: ClusterModel,
    evaluator: Evaluator,
    /// Solve every this many steps (Eq. 24's `solve_every`; the values solver: 1).
    solve_every: usize,
    since_solve: usize,
}

impl ClusterLearner {
    pub fn new(mix: MixtureConfig, model: ModelConfig, evaluator: EvaluatorConfig) -> Self {
        let (evaluator, solve_every) = match evaluator {
            EvaluatorConfig::Weights(e) => (
                Evaluator::Weights(Box::new(Evaluation::new(e))),
                e.solve_every(),
            ),
            EvaluatorConfig::Values(v) => (
                Evaluator::Values(Box::new(ClusterValues::from_config(&v))),
                1,
            ),
        };
        ClusterLearner {
            mixture: Mixture::new(mix),
            model: ClusterModel::from_config(&model),
            evaluator,
            solve_every: solve_every.max(1),
            since_solve: 0,
        }
    }

    fn this(&self) -> &'static str {
        match self.evaluator {
            Evaluator::Weights(_) => "weights (Eq. 24)",
            Evaluator::Values(_) => "values (Eq. 21)",
        }
    }

    fn values_mut(
        &mut self,
        setting: &'static str,
    ) -> Result<&mut ClusterValues, NotThisEvaluator> {
        let this = self.this();
        match &mut self.evaluator {
            Evaluator::Values(v) => Ok(&mut **v),
            Evaluator::Weights(_) => Err(NotThisEvaluator {
                setting,
                has_it: "values (Eq. 21)",
                this,
            }),
        }
    }

    fn eval_mut(&mut self, setting: &'static str) -> Result<&mut Evaluation, NotThisEvaluator> {
        let this = self.this();
        match &mut self.evaluator {
            Evaluator::Weights(e) => Ok(&mut **e),
            Evaluator::Values(_) => Err(NotThisEvaluator {
                setting,
                has_it: "weights (Eq. 24)",
                this,
            }),
        }
    }

    /// Switches how the values solver keeps `v`; a factored solve factorises the
    /// current H at its first solve.
    pub fn set_value_method(&mut self, method: ValueMethod) -> Result<(), NotThisEvaluator> {
        self.values_mut("value_method")?.set_method(method);
        Ok(())
    }

    /// Sets the values solver's cap of backups per solve.
    pub fn set_max_backups(&mut self, max_backups: usize) -> Result<(), NotThisEvaluator> {
        self.values_mut("max_backups")?.set_max_backups(max_backups);
        Ok(())
    }

    /// Switches between Eq. 24's solvers (`incremental` / `dense`, e.g. to compare
    /// with a dense re-solve).
    pub fn set_solver(&mut self, solver: WeightsSolver) -> Result<(), NotThisEvaluator> {
        self.eval_mut("solver")?.set_solver(solver);
        Ok(())
    }

    /// Makes the Eq. 24 evaluation use the portable kernels (tests compare them
    /// with the fused ones).
    pub fn use_portable_kernels(&mut self) -> Result<(), NotThisEvaluator> {
        self.eval_mut("portable kernels")?.use_portable_kernels();
        Ok(())
    }

    /// The on-line mixture.
    pub fn mixture(&self) -> &Mixture {
        &self.mixture
    }
    /// The cluster transition model.
    pub fn model(&self) -> &ClusterModel {
        &self.model
    }
    /// The evaluation.
    pub fn evaluator(&self) -> &Evaluator {
        &self.evaluator
    }
    /// Eq. 24's weights and their solver, `None` with `solver = "values"`.
    pub fn eval(&self) -> Option<&Evaluation> {
        match &self.evaluator {
            Evaluator::Weights(e) => Some(&**e),
            Evaluator::Values(_) => None,
        }
    }
    /// The cluster values by the sparse solve (`solver = "values"`), else `None`.
    pub fn values(&self) -> Option<&ClusterValues> {
        match &self.evaluator {
            Evaluator::Values(v) => Some(&**v),
            Evaluator::Weights(_) => None,
        }
    }
    /// The weights of Eq. 24 (empty with `solver = "values"`).
    pub fn weights(&self) -> &[f64] {
        match &self.evaluator {
            Evaluator::Weights(e) => e.weights(),
            Evaluator::Values(_) => &[],
        }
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
            match &mut self.evaluator {
                Evaluator::Values(v) => v.grow(),
                Evaluator::Weights(e) => e.grow(),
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
        if let Evaluator::Weights(e) = &mut self.evaluator {
            for &c in self.mixture.changed() {
                e.cluster_changed(c, &self.mixture);
            }
        }
        step
    }

    fn row_changed(&mut self, p: usize) {
        match &mut self.evaluator {
            Evaluator::Values(v) => v.h_row_changed(p, &self.model),
            Evaluator::Weights(e) => e.h_row_changed(p, &self.model),
        }
    }

    /// The clusters' values: `v` of Eq. 21 (`solver = "values"`) or `(Φw)_j` (Eq. 24).
    pub fn cluster_values(&self, out: &mut Vec<f64>) {
        match &self.evaluator {
            Evaluator::Values(v) => {
                out.clear();
                out.extend_from_slice(v.values());
            }
            Evaluator::Weights(e) => e.cluster_values(out),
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
        match &mut self.evaluator {
            Evaluator::Values(v) => {
                if v.solve() {
                    Ok(())
                } else {
                    Err(NonFiniteWeights { k: v.len() })
                }
            }
            Evaluator::Weights(e) => e.solve(),
        }
    }

    /// Forces a solve of everything pending.
    pub fn solve_now(&mut self) -> Result<(), NonFiniteWeights> {
        self.since_solve = 0;
        self.solve()
    }
}
