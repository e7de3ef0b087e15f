//! A fixed policy folded into an environment: a Markov reward process.
//!
//! Policy evaluation uses the agents' control interface unchanged: the policy
//! being evaluated is applied inside the environment, which then has ONE action,
//! so the learned `Q(s, 0)` is `V^π(s)`. [`UniformPolicy`] picks the inner
//! environment's actions uniformly at random from its own seeded stream; on
//! Boyan's chain it gives Boyan's original chain (each move with probability ½).

use super::{Bounds, EnvError, Environment, Outcome};
use crate::seed::{derive_seed, rng_from_seed, Rng};
use rand::Rng as _;

/// `inner` driven by the uniformly random policy; a 1-action environment.
#[derive(Debug, Clone)]
pub struct UniformPolicy<E> {
    inner: E,
    rng: Rng,
    name: String,
}

impl<E: Environment> UniformPolicy<E> {
    /// Wraps `inner`; the policy's stream is seeded from `seed` (reseeded at
    /// every `reset(Some(seed))`, as the inner environment is).
    pub fn new(inner: E, seed: u64) -> Self {
        let name = format!("{}+uniform-policy", inner.name());
        UniformPolicy {
            inner,
            rng: rng_from_seed(policy_seed(seed)),
            name,
        }
    }

    /// The wrapped environment.
    pub fn inner(&self) -> &E {
        &self.inner
    }
}

/// The policy's stream is derived from the episode seed, so that it differs
/// from the inner environment's stream for the same seed.
fn policy_seed(seed: u64) -> u64 {
    derive_seed(seed, &["uniform-policy".into()])
}

impl<E: Environment> Environment for UniformPolicy<E> {
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = rng_from_seed(policy_seed(seed));
        }
        self.inner.reset(seed)
    }

    /// The only action is 0: "follow the policy".
    fn step(&mut self, action: usize) -> Result<Outcome, EnvError> {
        if action != 0 {
            return Err(EnvError::InvalidAction {
                action,
                num_actions: 1,
            });
        }
        let a = self.rng.gen_range(0..self.inner.num_actions());
        self.inner.step(a)
    }

    fn num_actions(&self) -> usize {
        1
    }

    fn bounds(&self) -> &Bounds {
        self.inner.bounds()
    }

    fn time_limit(&self) -> Option<usize> {
        self.inner.time_limit()
    }

    fn state(&self) -> &[f64] {
        self.inner.state()
    }

    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        self.inner.set_state(state)
    }

    fn name(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{BoyanChain, BoyanChainParams};

    #[test]
    fn thirteen_chain_moves_one_or_two_with_probability_half() {
        let chain = BoyanChain::new(&BoyanChainParams {
            n: 13,
            time_limit: 1000,
        })
        .unwrap();
        let mut mrp = UniformPolicy::new(chain, 3);
        assert_eq!(mrp.num_actions(), 1);
        assert_eq!(mrp.name(), "boyan-chain+uniform-policy");
        mrp.reset(Some(3));
        let m = 20_000;
        for s in [13.0, 7.0, 3.0] {
            let mut one = 0;
            for _ in 0..m {
                mrp.set_state(&[s]).unwrap();
                let o = mrp.step(0).unwrap();
                assert_eq!(o.reward, -3.0);
                match s - o.observation[0] {
                    1.0 => one += 1,
                    2.0 => {}
                    d => panic!("moved by {d}"),
                }
            }
            // Binomial(m, ½): sd of the fraction = 0.5/√m ≈ 0.0035; allow 4 sd.
            let frac = one as f64 / m as f64;
            assert!((frac - 0.5).abs() < 0.015, "s = {s}: P(s-1) = {frac}");
        }
        // States 2 and 1 behave as in the chain.
        mrp.set_state(&[2.0]).unwrap();
        assert_eq!(mrp.step(0).unwrap().observation, vec![1.0]);
        assert!(mrp.step(0).unwrap().terminated);
        assert!(matches!(
            mrp.step(1),
            Err(EnvError::InvalidAction {
                action: 1,
                num_actions: 1
            })
        ));
    }

    #[test]
    fn monte_carlo_return_matches_the_random_policy_value() {
        // Mean return from the start state of the 13-chain: V(13) = −24.
        let chain = BoyanChain::new(&BoyanChainParams::default()).unwrap();
        let mut mrp = UniformPolicy::new(chain, 11);
        mrp.reset(Some(11));
        let episodes = 4000;
        let mut total = 0.0;
        for _ in 0..episodes {
            mrp.reset(None);
            loop {
                let o = mrp.step(0).unwrap();
                total += o.reward;
                if o.terminated || o.truncated {
                    assert!(o.terminated);
                    break;
                }
            }
        }
        let mean = total / episodes as f64;
        // The return's sd is about 3·√(#moves·¼) ≈ 4; sd of the mean ≈ 0.07.
        assert!((mean + 24.0).abs() < 0.4, "mean return {mean}");
    }

    #[test]
    fn seeded_runs_repeat() {
        let run = |seed| {
            let mut mrp =
                UniformPolicy::new(BoyanChain::new(&BoyanChainParams::default()).unwrap(), 0);
            mrp.reset(Some(seed));
            (0..12)
                .map(|_| mrp.step(0).map(|o| o.observation[0]).unwrap_or(-1.0))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }
}
