//! One episode of an agent on an environment: the loop shared by experiment trials,
//! `emrl train` and `emrl evaluate`.

use super::{Agent, AgentError};
use crate::env::{EnvError, Environment};
use thiserror::Error;

/// What one episode gave.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct EpisodeResult {
    pub ret: f64,
    pub steps: usize,
    pub terminated: bool,
    /// The episode reached its goal (the last step's `Outcome::success`).
    pub success: bool,
}

/// Why an episode could not be run to its end.
#[derive(Debug, Error)]
pub enum EpisodeError {
    /// The agent failed (a non-finite value, a wrong observation).
    #[error(transparent)]
    Agent(#[from] AgentError),
    /// The environment refused the step taken after `step` completed steps.
    #[error("{source}")]
    Env {
        /// Steps completed before the failing one.
        step: usize,
        source: EnvError,
    },
}

/// `episode 3, step 7: non-finite Q`: an agent's failure in the caller's `episode`
/// (counted from 1, as records are), without the agent's own count from 0.
pub fn agent_failure(episode: usize, error: &AgentError) -> String {
    match error {
        AgentError::NonFinite { quantity, step, .. } => {
            format!("episode {episode}, step {step}: non-finite {quantity}")
        }
        other => format!("episode {episode}: {other}"),
    }
}

impl EpisodeError {
    /// One sentence for this failure in the caller's `episode` (from 1).
    pub fn describe(&self, episode: usize) -> String {
        match self {
            EpisodeError::Agent(e) => agent_failure(episode, e),
            EpisodeError::Env { step, source } => {
                format!("episode {episode}, step {step}: {source}")
            }
        }
    }
}

/// Runs one episode of `agent` on `env` (reset with `seed`, or continuing the
/// stream with `None`) until the environment terminates or truncates it. An
/// environment without a time limit of its own runs as long as the agent does:
/// wrap it in [`TimeLimit`](crate::env::TimeLimit) to cap it.
pub fn run_episode(
    agent: &mut dyn Agent,
    env: &mut dyn Environment,
    seed: Option<u64>,
) -> Result<EpisodeResult, EpisodeError> {
    let obs = env.reset(seed);
    let mut a = agent.begin_episode(&obs)?;
    let mut res = EpisodeResult {
        ret: 0.0,
        steps: 0,
        terminated: false,
        success: false,
    };
    loop {
        let o = env.step(a).map_err(|source| EpisodeError::Env {
            step: res.steps,
            source,
        })?;
        res.ret += o.reward;
        res.steps += 1;
        let next = agent.step(o.reward, &o.observation, o.terminated, o.truncated)?;
        match next {
            Some(next) if !(o.terminated || o.truncated) => a = next,
            _ => {
                res.terminated = o.terminated;
                res.success = o.success;
                return Ok(res);
            }
        }
    }
}

#[cfg(test)]
mod describe_tests {
    use super::*;

    /// #26: `training episode 0: non-finite Q at episode 0, step 3` gave two
    /// episode numbers; the caller's (from 1) is the one said.
    #[test]
    fn a_failure_names_the_callers_episode_once() {
        let e = EpisodeError::Agent(AgentError::non_finite("Q", 0, 3));
        assert_eq!(e.describe(1), "episode 1, step 3: non-finite Q");
        let e = EpisodeError::Agent(AgentError::NotInEpisode);
        assert!(e.describe(2).starts_with("episode 2: step called outside"));
    }
}
