//! The clustering, the transition model and the evaluation wired together in
//! the order of Algorithm 1 (lines 6–15): cluster the sample, update the
//! transition statistics, recompute the weights. The agent adds action selection.

use super::evaluation::{EvalConfig, Evaluation, NonFiniteWeights};
use super::mixture::{ClusterStep, Mixture, MixtureConfig};
use super::model::{ClusterModel, Next};
use crate::params::ParamError;

/// Mixture + cluster model + evaluation.
#[derive(Debug, Clone)]
pub struct ClusterLearner {
    pub mixture: Mixture,
    pub model: ClusterModel,
    pub eval: Evaluation,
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
    ) -> Result<Self, ParamError> {
        Ok(ClusterLearner {
            mixture: Mixture::new(mix)?,
            model: ClusterModel::new(gamma, every_step),
            eval: Evaluation::new(eval),
            solve_every: solve_every.max(1),
            since_solve: 0,
        })
    }

    /// Clusters `(s, a)` and propagates the change to the model and the evaluation.
    /// `reward` is the reward gathered since the previous sample of the episode
    /// (`None` for an episode's first sample).
    fn cluster(&mut self, s: &[f64], a: usize, lambda: f64, reward: Option<f64>) -> ClusterStep {
        let step = self.mixture.observe(s, a, lambda);
        if step.created {
            self.model.add_cluster();
            self.eval.grow();
        }
        match reward {
            None => self.model.begin_episode(step.winner),
            Some(r) => {
                if let Some(p) = self.model.step(r, Next::Cluster(step.winner)) {
                    self.eval.h_row_changed(p, &self.model);
                }
            }
        }
        for &c in self.mixture.changed() {
            self.eval.cluster_changed(c, &self.mixture);
        }
        step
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
            self.eval.h_row_changed(p, &self.model);
        }
        self.maybe_solve()
    }

    fn maybe_solve(&mut self) -> Result<(), NonFiniteWeights> {
        self.since_solve += 1;
        if self.since_solve >= self.solve_every {
            self.since_solve = 0;
            self.eval.solve()?;
        }
        Ok(())
    }

    /// Switches the evaluation's solver (e.g. to compare with a dense re-solve).
    pub fn set_solver(&mut self, solver: super::evaluation::Solver) {
        self.eval.set_solver(solver);
    }

    /// Forces a solve of everything pending.
    pub fn solve_now(&mut self) -> Result<(), NonFiniteWeights> {
        self.since_solve = 0;
        self.eval.solve()
    }
}
