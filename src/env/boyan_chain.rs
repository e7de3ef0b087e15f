//! Boyan's chain (paper Fig. 1a; the Geramifard et al. 2006 variant of Boyan 2002).
//!
//! States `n, n−1, …, 1` and the terminal `0`; every episode starts at `n`. From
//! `s ≥ 3` action 0 moves to `s−1` and action 1 to `s−2`, reward −3; from 2 the
//! chain moves to 1 (reward −2) and from 1 to the terminal 0 (reward 0) whatever
//! the action. The uniformly random policy over the two actions is Boyan's chain
//! exactly; its value is `V(s) = −2(s−1)` ([`random_policy_value`]). The optimal
//! value obeys `V*(s) = −3 + max(V*(s−1), V*(s−2))` ([`optimal_value`]).
//!
//! The chain is deterministic given the action, so it draws no random numbers;
//! `reset`'s seed is accepted and has no effect.

use super::domain::{DomainInfo, DomainParams, Goal, LoadedDomain, TrueValues};
use super::{Bounds, EnvError, Environment, Outcome};
use crate::params::{check_at_least, ParamError};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// Parameters of Boyan's chain (the `[domain]` table with `env = "boyan-chain"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoyanChainParams {
    /// Number of non-terminal states (the paper uses 13 and 98; any `n ≥ 3`).
    pub n: usize,
    /// Steps after which an episode is truncated. Every policy ends within
    /// `n` steps, so the default (1000) is only a safety cap.
    pub time_limit: usize,
}

impl Default for BoyanChainParams {
    fn default() -> Self {
        BoyanChainParams {
            n: 13,
            time_limit: 1000,
        }
    }
}

/// The longest chain: its true and optimal values are tables of `n + 1` entries.
pub const MAX_STATES: usize = 1_000_000;

impl BoyanChainParams {
    /// Validates the parameters: `3 ≤ n ≤` [`MAX_STATES`], `time_limit ≥ 1`.
    pub fn check(&self) -> Result<BoyanChainParams, ParamError> {
        check_at_least("n", self.n, 3)?;
        if self.n > MAX_STATES {
            return Err(ParamError::new(
                "n",
                self.n,
                format!("at most {MAX_STATES} states (value tables of n + 1 entries are built)"),
            ));
        }
        check_at_least("time_limit", self.time_limit, 1)?;
        Ok(self.clone())
    }
}

/// Boyan's chain with two actions (move one state, move two states).
#[derive(Debug, Clone)]
pub struct BoyanChain {
    n: usize,
    time_limit: usize,
    bounds: Bounds,
    /// The current state as a 1-d observation.
    obs: [f64; 1],
    steps: usize,
    done: bool,
}

impl BoyanChain {
    /// Builds the chain from validated parameters.
    pub fn new(params: &BoyanChainParams) -> Result<Self, ParamError> {
        let p = params.check()?;
        Ok(BoyanChain {
            n: p.n,
            time_limit: p.time_limit,
            bounds: Bounds::new(vec![0.0], vec![p.n as f64]),
            obs: [p.n as f64],
            steps: 0,
            done: false,
        })
    }

    /// The number of non-terminal states.
    pub fn n(&self) -> usize {
        self.n
    }
}

/// The value of the uniformly random policy, `V(s) = −2(s−1)` for `s ≥ 1` and
/// `V(0) = 0`, indexed by the state number (length `n + 1`).
pub fn random_policy_value(n: usize) -> Vec<f64> {
    (0..=n)
        .map(|s| if s == 0 { 0.0 } else { -2.0 * (s as f64 - 1.0) })
        .collect()
}

/// The optimal value, `V*(0) = V*(1) = 0`, `V*(2) = −2`,
/// `V*(s) = −3 + max(V*(s−1), V*(s−2))`, indexed by the state number (length `n + 1`).
pub fn optimal_value(n: usize) -> Vec<f64> {
    let mut v = vec![0.0f64; n + 1];
    if n >= 2 {
        v[2] = -2.0;
    }
    for s in 3..=n {
        v[s] = -3.0 + v[s - 1].max(v[s - 2]);
    }
    v
}

impl Environment for BoyanChain {
    fn reset(&mut self, _seed: Option<u64>) -> Vec<f64> {
        self.obs = [self.n as f64];
        self.steps = 0;
        self.done = false;
        self.obs.to_vec()
    }

    fn step(&mut self, action: usize) -> Result<Outcome, EnvError> {
        if action >= 2 {
            return Err(EnvError::InvalidAction {
                action,
                num_actions: 2,
            });
        }
        if self.done {
            return Err(EnvError::NeedsReset);
        }
        // The state is always an integer in 1..=n here (set_state checks it).
        let s = self.obs[0] as usize;
        let (next, reward) = match s {
            1 => (0, 0.0),
            2 => (1, -2.0),
            _ => (s - 1 - action, -3.0),
        };
        self.obs = [next as f64];
        self.steps += 1;
        let terminated = next == 0;
        let truncated = !terminated && self.steps >= self.time_limit;
        self.done = terminated || truncated;
        Ok(Outcome {
            observation: self.obs.to_vec(),
            reward,
            terminated,
            truncated,
            success: terminated,
        })
    }

    fn num_actions(&self) -> usize {
        2
    }

    fn bounds(&self) -> &Bounds {
        &self.bounds
    }

    fn time_limit(&self) -> Option<usize> {
        Some(self.time_limit)
    }

    fn state(&self) -> &[f64] {
        &self.obs
    }

    /// Accepts an integer state in `1..=n` (0 is terminal). Makes the chain
    /// steppable again, as at the start of an episode (the step count restarts at 0).
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        let bad = |reason: String| EnvError::InvalidState {
            state: state.to_vec(),
            reason,
        };
        if state.len() != 1 {
            return Err(bad(format!(
                "boyan-chain states are 1-d, found {} values",
                state.len()
            )));
        }
        let s = state[0];
        if !(s.is_finite() && s.fract() == 0.0 && s >= 1.0 && s <= self.n as f64) {
            return Err(bad(format!(
                "a boyan-chain state is an integer in 1..={} (0 is terminal)",
                self.n
            )));
        }
        self.obs = [s];
        self.done = false;
        self.steps = 0;
        Ok(())
    }

    fn name(&self) -> &str {
        "boyan-chain"
    }
}

/// The chain's facts: 1 dimension, 2 actions (no arrows), rewards in [−3, 0]; the
/// random policy moves 1.5 states a step, so an episode takes about n / 1.5 steps.
impl DomainParams for BoyanChainParams {
    type Error = ParamError;

    fn info(&self) -> DomainInfo {
        DomainInfo {
            obs_dim: 1,
            n_actions: 2,
            action_directions: None,
            reward_range: [-3.0, 0.0],
            goal: Goal::Reach,
            expected_steps: (self.n as f64 / 1.5).min(self.time_limit.max(1) as f64),
        }
    }

    fn uniform_random_values(&self) -> Option<TrueValues> {
        let v = random_policy_value(self.n);
        Some(TrueValues {
            states: (1..=self.n).map(|s| vec![s as f64]).collect(),
            values: v[1..].to_vec(),
        })
    }

    fn load(&self, _base: Option<&Path>) -> Result<Arc<dyn LoadedDomain>, ParamError> {
        Ok(Arc::new(BoyanChain::new(self)?))
    }
}

impl LoadedDomain for BoyanChain {
    fn build(&self, _seed: u64) -> Box<dyn Environment> {
        Box::new(self.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain(n: usize) -> BoyanChain {
        BoyanChain::new(&BoyanChainParams {
            n,
            ..Default::default()
        })
        .unwrap()
    }

    /// The domain's own transition model, queried through `set_state` / `step`:
    /// `model[s][a] = (s', r, terminated)` for `s` in 1..=n.
    fn model(env: &mut BoyanChain) -> Vec<[(usize, f64, bool); 2]> {
        let n = env.n();
        let mut m = vec![[(0, 0.0, true); 2]; n + 1];
        for (s, row) in m.iter_mut().enumerate().skip(1) {
            for (a, entry) in row.iter_mut().enumerate() {
                env.reset(None);
                env.set_state(&[s as f64]).unwrap();
                let o = env.step(a).unwrap();
                assert!(!o.truncated);
                let next = o.observation[0];
                assert_eq!(next.fract(), 0.0);
                *entry = (next as usize, o.reward, o.terminated);
            }
        }
        m
    }

    /// Iterative evaluation (Bellman backups to convergence, γ = 1) with the
    /// given backup over the two actions' returns.
    fn dp(m: &[[(usize, f64, bool); 2]], backup: impl Fn(f64, f64) -> f64) -> Vec<f64> {
        let n = m.len() - 1;
        let mut v = vec![0.0; n + 1];
        for _sweep in 0..10 * n {
            let mut delta: f64 = 0.0;
            for s in 1..=n {
                let q = |a: usize| {
                    let (next, r, term) = m[s][a];
                    r + if term { 0.0 } else { v[next] }
                };
                let new = backup(q(0), q(1));
                delta = delta.max((new - v[s]).abs());
                v[s] = new;
            }
            if delta == 0.0 {
                return v;
            }
        }
        panic!("dynamic programming did not converge");
    }

    #[test]
    fn dp_over_own_model_gives_random_policy_value() {
        for n in [13, 98] {
            let m = model(&mut chain(n));
            let v = dp(&m, |q0, q1| 0.5 * (q0 + q1));
            let closed = random_policy_value(n);
            assert_eq!(closed.len(), n + 1);
            for s in 0..=n {
                assert!(
                    (v[s] - closed[s]).abs() < 1e-9,
                    "n={n} s={s}: dp {} closed {}",
                    v[s],
                    closed[s]
                );
                assert!(
                    (closed[s] - if s == 0 { 0.0 } else { -2.0 * (s as f64 - 1.0) }).abs() < 1e-12
                );
            }
            // Start state of the 13-chain: −24.
            if n == 13 {
                assert_eq!(v[13], -24.0);
            }
        }
    }

    #[test]
    fn dp_over_own_model_gives_optimal_value() {
        for n in [13, 98] {
            let m = model(&mut chain(n));
            let v = dp(&m, f64::max);
            let closed = optimal_value(n);
            for s in 0..=n {
                assert!(
                    (v[s] - closed[s]).abs() < 1e-9,
                    "n={n} s={s}: dp {} closed {}",
                    v[s],
                    closed[s]
                );
            }
            // The recursion itself, from the spec.
            assert_eq!(closed[1], 0.0);
            assert_eq!(closed[2], -2.0);
            for s in 3..=n {
                assert_eq!(closed[s], -3.0 + closed[s - 1].max(closed[s - 2]));
            }
        }
        // Hand values: V*(3) = −3 + max(−2, 0) = −3, V*(4) = −3 + max(−3, −2) = −5.
        let v = optimal_value(13);
        assert_eq!(&v[..5], &[0.0, 0.0, -2.0, -3.0, -5.0]);
    }

    #[test]
    fn transitions_rewards_and_termination() {
        let mut env = chain(13);
        assert_eq!(env.reset(Some(1)), vec![13.0]);
        assert_eq!(env.bounds(), &Bounds::new(vec![0.0], vec![13.0]));
        let o = env.step(0).unwrap();
        assert_eq!(
            (o.observation[0], o.reward, o.terminated),
            (12.0, -3.0, false)
        );
        let o = env.step(1).unwrap();
        assert_eq!((o.observation[0], o.reward), (10.0, -3.0));
        env.set_state(&[3.0]).unwrap();
        let o = env.step(1).unwrap();
        assert_eq!((o.observation[0], o.reward), (1.0, -3.0));
        env.set_state(&[2.0]).unwrap();
        let o = env.step(1).unwrap();
        assert_eq!(
            (o.observation[0], o.reward, o.terminated),
            (1.0, -2.0, false)
        );
        let o = env.step(0).unwrap();
        assert_eq!(
            (o.observation[0], o.reward, o.terminated, o.truncated),
            (0.0, 0.0, true, false)
        );
        assert_eq!(env.step(0), Err(EnvError::NeedsReset));
        assert!(matches!(
            env.step(2),
            Err(EnvError::InvalidAction {
                action: 2,
                num_actions: 2
            })
        ));
    }

    #[test]
    fn bad_states_and_params_are_rejected() {
        let mut env = chain(13);
        env.reset(None);
        for s in [0.0, 14.0, 2.5, -1.0, f64::NAN] {
            assert!(env.set_state(&[s]).is_err(), "{s}");
        }
        assert!(env.set_state(&[1.0, 2.0]).is_err());
        let e = BoyanChain::new(&BoyanChainParams {
            n: 2,
            ..Default::default()
        })
        .unwrap_err();
        assert_eq!(e.field, "n");
        let e = BoyanChain::new(&BoyanChainParams {
            time_limit: 0,
            ..Default::default()
        })
        .unwrap_err();
        assert_eq!(e.field, "time_limit");
    }

    #[test]
    fn time_limit_truncates() {
        let mut env = BoyanChain::new(&BoyanChainParams {
            n: 13,
            time_limit: 3,
        })
        .unwrap();
        env.reset(None);
        assert!(!env.step(0).unwrap().truncated);
        assert!(!env.step(0).unwrap().truncated);
        let o = env.step(0).unwrap();
        assert!(o.truncated && !o.terminated);
        assert_eq!(env.step(0), Err(EnvError::NeedsReset));
        // set_state starts an episode afresh: three more steps before truncation.
        env.set_state(&[13.0]).unwrap();
        assert!(!env.step(0).unwrap().truncated);
        assert!(!env.step(0).unwrap().truncated);
        assert!(env.step(0).unwrap().truncated);
    }
}
