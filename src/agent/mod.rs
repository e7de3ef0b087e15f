//! One interface, four methods: the paper's on-line EM agent and its baselines (LSTD,
//! online LSPI, Sarsa(λ) with tile coding).
//!
//! Every agent follows the SARSA-shaped loop of Algorithm 1: [`Agent::begin_episode`]
//! sees the first observation and returns the first action; each
//! [`Agent::step`] sees the reward and the next observation (with the episode's
//! `terminated` / `truncated` flags), learns, and returns the next action, or
//! `None` when the episode has ended. Agents own their random stream (seeded at
//! construction) and are `Send`, so trials run in parallel.
//!
//! Policy evaluation uses the same interface: the evaluated policy is folded into
//! the environment, which then has a single action, and `V(s) = Q(s, 0)`.

pub mod cluster_rmax;
pub mod episode;
pub mod learned;
pub mod online_em;
pub mod random;
pub mod saved;

use thiserror::Error;

mod clock;
mod linalg;
pub mod lstd;
pub mod online_lspi;
pub mod sarsa_lambda;

pub use cluster_rmax::{ClusterRmaxAgent, ClusterRmaxParams};
pub use episode::{run_episode, EpisodeError, EpisodeResult};
pub use learned::LearnedState;
pub use lstd::{LstdAgent, LstdParams};
pub use online_em::{OnlineEmAgent, OnlineEmParams};
pub use online_lspi::{LspiSolver, OnlineLspiAgent, OnlineLspiParams};
pub use random::RandomAgent;
pub use sarsa_lambda::{SarsaLambdaAgent, SarsaLambdaParams};

/// Errors raised while an agent runs.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AgentError {
    /// A NaN or infinity appeared: the trial stops instead of propagating it.
    #[error("non-finite {quantity} at episode {episode}, step {step}")]
    NonFinite {
        quantity: String,
        episode: usize,
        step: usize,
    },
    /// The observation does not have the dimension the agent was built for.
    #[error("observation has {found} dimensions, the agent expects {expected}")]
    ObservationDim { found: usize, expected: usize },
    /// `step` was called before `begin_episode`, or after the episode ended.
    #[error("step called outside an episode; call begin_episode first")]
    NotInEpisode,
}

impl AgentError {
    /// [`AgentError::NonFinite`] for `quantity` at `episode` / `step`.
    pub fn non_finite(quantity: &str, episode: usize, step: usize) -> AgentError {
        AgentError::NonFinite {
            quantity: quantity.to_string(),
            episode,
            step,
        }
    }
}

/// What an agent reports about itself for the experiment records.
#[derive(Debug, Clone, Default, PartialEq)]
#[non_exhaustive]
pub struct Diagnostics {
    /// Clusters (online-EM) or features (the baselines) in use.
    pub basis_size: usize,
    /// Relative residual of the last solve, if the method solves a system.
    pub residual: Option<f64>,
    /// The largest |Q| seen at a greedy choice so far, if recorded.
    pub max_abs_q: Option<f64>,
    /// Solves that were singular or ill-conditioned and rescued by the ridge.
    pub ill_conditioned_solves: u64,
    /// Steps taken in all.
    pub total_steps: u64,
    /// 10th / 90th percentiles of the clusters' values (online-EM).
    pub value_p10: Option<f64>,
    pub value_p90: Option<f64>,
    /// Share of this episode's greedy choices that took an unknown action
    /// (online-EM's optimistic readout).
    pub unknown_share: Option<f64>,
}

/// The agent contract shared by `online-em`, `lstd`, `online-lspi` and `sarsa-lambda`.
pub trait Agent: Send {
    /// The method's name as experiment files spell it (`online-em`, `lstd`, `online-lspi`,
    /// `sarsa-lambda`).
    fn method(&self) -> &str;

    /// Starts an episode at `observation` and returns the first action.
    fn begin_episode(&mut self, observation: &[f64]) -> Result<usize, AgentError>;

    /// Learns from the reward of the last action and the next observation.
    /// Returns the next action, or `None` when `terminated || truncated`.
    fn step(
        &mut self,
        reward: f64,
        observation: &[f64],
        terminated: bool,
        truncated: bool,
    ) -> Result<Option<usize>, AgentError>;

    /// `Q(s, a)` for every action, written to `out` (length `num_actions()`).
    fn q_values(&self, observation: &[f64], out: &mut [f64]);

    /// The number of actions.
    fn num_actions(&self) -> usize;

    /// The greedy action at `observation` (ties to the lowest index; deterministic).
    fn greedy_action(&self, observation: &[f64]) -> usize {
        let mut q = vec![0.0; self.num_actions()];
        self.q_values(observation, &mut q);
        argmax_first(&q)
    }

    /// Diagnostics for the records.
    fn diagnostics(&self) -> Diagnostics;

    /// What the agent learned, for a saved-agent file ([`saved::SavedAgent`]);
    /// `None` for a method that cannot be saved.
    fn saved_state(&self) -> Option<LearnedState> {
        None
    }

    /// The value the agent gives an action it does not know yet, for a method that
    /// explores by optimism (R-MAX): the experiment layer checks it against the
    /// domain's largest reward. `None` for the other methods.
    fn optimism(&self) -> Option<Optimism> {
        None
    }
}

/// An optimistic agent's value of an unknown action, `value`, under its discount
/// `gamma`; `key` is the parameter that sets it (named in the error when it is too low).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Optimism {
    pub value: f64,
    pub gamma: f64,
    pub key: &'static str,
}

impl Optimism {
    /// `None` if `value ≥ r_max / (1 − γ)` for the domain's largest reward `r_max`
    /// (an upper bound of every return, so unknown actions are tried); else what to set.
    pub fn shortfall(&self, r_max: f64) -> Option<String> {
        // (the message's numbers are rounded to 6 decimals)
        let needed = r_max / (1.0 - self.gamma);
        // a relative slack, so that the rounded figure the message gives is enough
        (self.value < needed - 1e-9 * needed.abs().max(1.0)).then(|| {
            let round = |x: f64| {
                format!("{:.6}", x)
                    .trim_end_matches('0')
                    .trim_end_matches('.')
                    .to_string()
            };
            let at_least = round(if self.key == "r_max" { r_max } else { needed });
            let needed = round(needed);
            format!(
                "an unknown action is worth {}, below what the domain's rewards (up to {r_max}) \
                 can give, {r_max} / (1 − {}) = {needed}; the optimism that makes the agent \
                 explore needs {} ≥ {at_least}: set {} = {at_least}",
                self.value, self.gamma, self.key, self.key
            )
        })
    }
}

/// Index of the largest value, ties broken uniformly at random from `rng` (one draw,
/// only when there is a tie). The greedy choice of every learning agent.
pub(crate) fn argmax_random_ties(values: &[f64], rng: &mut crate::seed::Rng) -> usize {
    use rand::Rng as _;
    let best = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let ties = values.iter().filter(|&&v| v == best).count();
    let mut pick = if ties > 1 { rng.gen_range(0..ties) } else { 0 };
    for (a, &v) in values.iter().enumerate() {
        if v == best {
            if pick == 0 {
                return a;
            }
            pick -= 1;
        }
    }
    argmax_first(values)
}

/// One ε-greedy decision ([`epsilon_greedy`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Choice {
    /// The action taken.
    pub action: usize,
    /// Drawn uniformly at random (the ε branch) rather than the greedy argmax. The
    /// agents record greedy choices only (online-EM's `max_abs_q`, unknown share).
    pub explored: bool,
}

/// ε-greedy over `q`, the behaviour policy of every learning agent.
///
/// With more than one action, **exactly one** uniform draw `u` decides at every
/// decision, whatever `eps` (also at `eps = 0`): `u < eps` explores with a uniformly
/// random action (one more draw); otherwise the greedy argmax is taken, ties broken
/// at random ([`argmax_random_ties`]: one more draw, only on a tie). With one action
/// the result is action 0 (greedy) and nothing is drawn.
///
/// Why the draw at `eps = 0`: the draws a decision takes do not depend on the value
/// of `eps`, only on what is decided. Variants that differ only in their ε schedule
/// (ε = 0 against a small ε, two decay rates) therefore consume the same random
/// stream, and see the same `u` at each decision, until the first decision at which
/// one explores and the other does not (common random numbers): their comparison is
/// not blurred by streams that drift apart merely because one of them skipped the
/// draw.
pub(crate) fn epsilon_greedy(q: &[f64], eps: f64, rng: &mut crate::seed::Rng) -> Choice {
    use rand::Rng as _;
    if q.len() <= 1 {
        return Choice {
            action: 0,
            explored: false,
        };
    }
    if rng.gen::<f64>() < eps {
        Choice {
            action: rng.gen_range(0..q.len()),
            explored: true,
        }
    } else {
        Choice {
            action: argmax_random_ties(q, rng),
            explored: false,
        }
    }
}

/// Index of the largest value, the first on ties; NaN values are never chosen.
pub fn argmax_first(values: &[f64]) -> usize {
    let mut best = 0;
    for (i, v) in values.iter().enumerate() {
        if *v > values[best] || values[best].is_nan() {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn optimism_must_reach_the_largest_return() {
        let o = |value, key| Optimism {
            value,
            gamma: 0.99,
            key,
        };
        // rewards ≤ 0: 0 bounds every return
        assert_eq!(o(0.0, "r_max").shortfall(0.0), None);
        assert_eq!(o(0.0, "r_max").shortfall(-1.0), None);
        // reward +1: an unknown action must be worth 1 / (1 − γ) = 100
        let m = o(0.0, "r_max").shortfall(1.0).unwrap();
        assert!(m.contains("set r_max = 1") && m.contains("= 100;"), "{m}");
        let m = o(99.0, "optimistic_value").shortfall(1.0).unwrap();
        assert!(m.contains("set optimistic_value = 100"), "{m}");
        // the rounded figure the message gives is enough
        assert_eq!(o(100.0, "optimistic_value").shortfall(1.0), None);
        assert_eq!(o(1.0 / (1.0 - 0.99), "r_max").shortfall(1.0), None);
    }

    #[test]
    fn argmax_first_breaks_ties_low_and_skips_nan() {
        assert_eq!(argmax_first(&[1.0, 3.0, 3.0]), 1);
        assert_eq!(argmax_first(&[f64::NAN, -1.0]), 1);
        assert_eq!(argmax_first(&[-2.0]), 0);
    }

    /// The helper's draws, replayed by hand: one uniform per decision, one more
    /// when it explores (q has no ties, so the argmax draws nothing).
    fn replay(rng: &mut crate::seed::Rng, eps: f64, n: usize) -> usize {
        use rand::Rng as _;
        let mut explored = 0;
        for _ in 0..n {
            if rng.gen::<f64>() < eps {
                rng.gen_range(0..3usize);
                explored += 1;
            }
        }
        explored
    }

    #[test]
    fn epsilon_greedy_draws_once_per_decision_whatever_epsilon() {
        use crate::seed::rng_from_seed;
        use rand::Rng as _;
        let q = [0.1, 0.5, -0.3];
        let n = 1000;
        for eps in [0.0, 1e-300, 0.5] {
            let mut rng = rng_from_seed(7);
            let mut reference = rng_from_seed(7);
            let mut explored = 0;
            for _ in 0..n {
                let c = epsilon_greedy(&q, eps, &mut rng);
                if c.explored {
                    explored += 1;
                } else {
                    assert_eq!(c.action, 1, "eps {eps}: a greedy choice is the argmax");
                }
            }
            assert_eq!(replay(&mut reference, eps, n), explored, "eps {eps}");
            assert_eq!(rng.get_word_pos(), reference.get_word_pos(), "eps {eps}");
            assert_eq!(rng.gen::<u64>(), reference.gen::<u64>(), "eps {eps}");
            if eps == 0.5 {
                assert!((400..600).contains(&explored), "{explored} explorations");
            } else {
                assert_eq!(explored, 0);
            }
        }
        // ε = 0 and a tiny ε leave the stream in the same place: the draw is there
        // at ε = 0 too (n decisions, n uniforms).
        let (mut a, mut b, mut c) = (rng_from_seed(3), rng_from_seed(3), rng_from_seed(3));
        for _ in 0..n {
            assert_eq!(epsilon_greedy(&q, 0.0, &mut a).action, 1);
            assert_eq!(epsilon_greedy(&q, 1e-300, &mut b).action, 1);
            c.gen::<f64>();
        }
        assert_eq!(a.get_word_pos(), c.get_word_pos());
        assert_eq!(b.get_word_pos(), c.get_word_pos());
    }

    #[test]
    fn epsilon_greedy_with_one_action_draws_nothing() {
        let mut rng = crate::seed::rng_from_seed(5);
        let before = rng.get_word_pos();
        for eps in [0.0, 0.5, 1.0] {
            let c = epsilon_greedy(&[2.0], eps, &mut rng);
            assert_eq!((c.action, c.explored), (0, false));
        }
        assert_eq!(rng.get_word_pos(), before);
    }

    #[test]
    fn epsilon_greedy_at_zero_breaks_ties_at_random() {
        let mut rng = crate::seed::rng_from_seed(11);
        let mut seen = [0usize; 3];
        for _ in 0..300 {
            let c = epsilon_greedy(&[1.0, 0.0, 1.0], 0.0, &mut rng);
            assert!(!c.explored);
            seen[c.action] += 1;
        }
        assert_eq!(seen[1], 0);
        assert!(seen[0] > 100 && seen[2] > 100, "{seen:?}");
    }
}
