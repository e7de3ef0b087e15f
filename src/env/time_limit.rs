//! [`TimeLimit`]: an environment wrapper that truncates episodes after a number of
//! steps (Gymnasium's `TimeLimit`).
//!
//! The one step cap of emrl: experiment trials wrap domains that have no time limit
//! of their own at [`TRIAL_STEP_CAP`](crate::experiment::TRIAL_STEP_CAP) steps, `emrl
//! train` / `emrl evaluate` at 1 000 000. Unlike Gymnasium's wrapper, a step that
//! terminates is never also marked truncated (a true end stays a true end for the
//! agents' bootstrapping).

use super::{Bounds, EnvError, Environment, Outcome};

/// `env` whose episodes are truncated after `max_steps` steps (counted from each
/// [`Environment::reset`]).
#[derive(Debug, Clone)]
pub struct TimeLimit<E> {
    env: E,
    max_steps: usize,
    elapsed: usize,
}

impl<E: Environment> TimeLimit<E> {
    /// Truncates `env`'s episodes after `max_steps` steps.
    pub fn new(env: E, max_steps: usize) -> Self {
        TimeLimit {
            env,
            max_steps,
            elapsed: 0,
        }
    }

    /// Truncates `env`'s episodes at its own time limit, or after `cap` steps when it
    /// has none.
    pub fn or_cap(env: E, cap: usize) -> Self {
        let max_steps = env.time_limit().unwrap_or(cap);
        TimeLimit::new(env, max_steps)
    }

    /// The wrapped environment.
    pub fn inner(&self) -> &E {
        &self.env
    }

    /// The wrapped environment, mutably.
    pub fn inner_mut(&mut self) -> &mut E {
        &mut self.env
    }

    /// The wrapped environment, unwrapped.
    pub fn into_inner(self) -> E {
        self.env
    }
}

impl<E: Environment> Environment for TimeLimit<E> {
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        self.elapsed = 0;
        self.env.reset(seed)
    }
    fn step(&mut self, action: usize) -> Result<Outcome, EnvError> {
        let mut out = self.env.step(action)?;
        self.elapsed += 1;
        if !out.terminated && self.elapsed >= self.max_steps {
            out.truncated = true;
        }
        Ok(out)
    }
    fn num_actions(&self) -> usize {
        self.env.num_actions()
    }
    fn bounds(&self) -> &Bounds {
        self.env.bounds()
    }
    fn time_limit(&self) -> Option<usize> {
        Some(
            self.env
                .time_limit()
                .map_or(self.max_steps, |t| t.min(self.max_steps)),
        )
    }
    fn state(&self) -> &[f64] {
        self.env.state()
    }
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        self.env.set_state(state)
    }
    fn name(&self) -> &str {
        self.env.name()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{BoyanChain, BoyanChainParams};

    #[test]
    fn truncates_after_max_steps_and_restarts_the_count_at_reset() {
        let chain = BoyanChain::new(&BoyanChainParams::default()).unwrap();
        let mut env = TimeLimit::new(chain, 2);
        for _ in 0..2 {
            env.reset(Some(0));
            let first = env.step(0).unwrap();
            assert!(!first.truncated);
            let second = env.step(0).unwrap();
            assert!(second.truncated || second.terminated);
        }
        assert_eq!(env.time_limit(), Some(2));
    }
}
