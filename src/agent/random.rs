//! The `random` method: uniformly random actions, `Q ≡ 0`.
//!
//! The reference "random policy" the experiments compare against: it learns
//! nothing, so its curves show what a domain gives without learning (and, on a
//! single-action environment, it simply follows the folded-in policy). Its only
//! parameter set is empty; its stream is seeded at construction.

use super::clock::{check_dim, EpisodeClock};
use super::{Agent, AgentError, Diagnostics};
use crate::env::Bounds;
use crate::seed::{rng_from_seed, Rng};
use rand::Rng as _;
use serde::{Deserialize, Serialize};

/// Parameters of the random agent (none: the table must be empty).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomParams {}

/// Uniformly random actions; `Q(s, a) = 0` for every `(s, a)`.
#[derive(Debug, Clone)]
pub struct RandomAgent {
    num_actions: usize,
    dim: usize,
    rng: Rng,
    clock: EpisodeClock,
}

impl RandomAgent {
    /// A random agent over `num_actions` actions (at least 1; 0 is treated as 1)
    /// for observations inside `bounds`.
    pub fn new(_params: &RandomParams, bounds: &Bounds, num_actions: usize, seed: u64) -> Self {
        RandomAgent {
            num_actions: num_actions.max(1),
            dim: bounds.dim(),
            rng: rng_from_seed(seed),
            clock: EpisodeClock::default(),
        }
    }

    fn draw(&mut self) -> usize {
        self.rng.gen_range(0..self.num_actions)
    }
}

impl Agent for RandomAgent {
    fn method(&self) -> &str {
        "random"
    }

    fn begin_episode(&mut self, observation: &[f64]) -> Result<usize, AgentError> {
        // the dimension only (a random policy acts on any values), checked before the
        // clock moves: a refused observation leaves an open episode open
        check_dim(observation, self.dim)?;
        self.clock.restart();
        self.clock.open();
        Ok(self.draw())
    }

    fn step(
        &mut self,
        _reward: f64,
        observation: &[f64],
        terminated: bool,
        truncated: bool,
    ) -> Result<Option<usize>, AgentError> {
        self.clock.next_step()?;
        check_dim(observation, self.dim)?;
        self.clock.count_step();
        if terminated || truncated {
            self.clock.end();
            return Ok(None);
        }
        Ok(Some(self.draw()))
    }

    fn q_values(&self, _observation: &[f64], out: &mut [f64]) {
        out.fill(0.0);
    }

    fn num_actions(&self) -> usize {
        self.num_actions
    }

    fn diagnostics(&self) -> Diagnostics {
        Diagnostics {
            basis_size: 0,
            total_steps: self.clock.total_steps(),
            ..Diagnostics::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_agent_is_uniform_seeded_and_ends_episodes() {
        let mut a = RandomAgent::new(
            &RandomParams::default(),
            &Bounds::new(vec![0.0], vec![1.0]),
            3,
            5,
        );
        let mut b = RandomAgent::new(
            &RandomParams::default(),
            &Bounds::new(vec![0.0], vec![1.0]),
            3,
            5,
        );
        let mut counts = [0usize; 3];
        let first = a.begin_episode(&[0.0]).unwrap();
        assert_eq!(first, b.begin_episode(&[0.0]).unwrap());
        for _ in 0..3000 {
            let x = a.step(-1.0, &[0.0], false, false).unwrap().unwrap();
            assert_eq!(Some(x), b.step(-1.0, &[0.0], false, false).unwrap());
            counts[x] += 1;
        }
        // Each action within ±5 standard deviations of 1000.
        for c in counts {
            assert!(
                (c as f64 - 1000.0).abs() < 5.0 * (3000.0f64 * (1.0 / 3.0) * (2.0 / 3.0)).sqrt(),
                "{counts:?}"
            );
        }
        assert_eq!(a.step(0.0, &[0.0], true, false).unwrap(), None);
        assert_eq!(
            a.step(0.0, &[0.0], false, false),
            Err(AgentError::NotInEpisode)
        );
        assert!(matches!(
            a.begin_episode(&[0.0, 1.0]),
            Err(AgentError::ObservationDim {
                found: 2,
                expected: 1
            })
        ));
        let mut q = [1.0; 3];
        a.q_values(&[0.0], &mut q);
        assert_eq!(q, [0.0; 3]);
        assert_eq!(a.diagnostics().total_steps, 3001);
    }

    #[test]
    fn a_refused_begin_leaves_the_open_episode_open() {
        let bounds = Bounds::new(vec![0.0], vec![1.0]);
        let mut a = RandomAgent::new(&RandomParams::default(), &bounds, 2, 1);
        a.begin_episode(&[0.0]).unwrap();
        assert!(a.begin_episode(&[0.0, 1.0]).is_err());
        assert!(a.step(0.0, &[f64::NAN], false, false).unwrap().is_some());
    }
}
