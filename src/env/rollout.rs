//! Stepping a domain with a given action sequence (the library side of `emrl rollout`).
//!
//! [`rollout`] resets the environment (optionally with a seed), optionally
//! overrides the start state, checks every action against the action count, and
//! steps until an episode end or the end of the actions, returning one
//! [`StepRecord`] per step — the JSON Lines records the CLI prints.

use super::{EnvError, Environment};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// One step of a rollout: `(t, s, a, r, s', terminated, truncated)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Step index, from 0.
    pub t: usize,
    pub state: Vec<f64>,
    pub action: usize,
    pub reward: f64,
    pub next_state: Vec<f64>,
    pub terminated: bool,
    pub truncated: bool,
}

/// Why a rollout could not run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RolloutError {
    #[error("action {action} (number {index} in the list, from 1) is out of range: {env} has {num_actions} actions (0..{num_actions})")]
    InvalidAction {
        index: usize,
        action: usize,
        env: String,
        num_actions: usize,
    },
    #[error("start {start:?} is not allowed for {env}: {reason}")]
    InvalidStart {
        start: Vec<f64>,
        env: String,
        reason: String,
    },
    #[error("{env}: {error}")]
    Env { env: String, error: EnvError },
}

/// Resets `env` (with `seed` if given), sets the state to `start` if given, and
/// applies `actions` in order, stopping after a step that terminates or truncates.
/// Every action is checked before the first step.
pub fn rollout(
    env: &mut dyn Environment,
    seed: Option<u64>,
    start: Option<&[f64]>,
    actions: &[usize],
) -> Result<Vec<StepRecord>, RolloutError> {
    let num_actions = env.num_actions();
    if let Some((index, &action)) = actions.iter().enumerate().find(|(_, &a)| a >= num_actions) {
        return Err(RolloutError::InvalidAction {
            index: index + 1,
            action,
            env: env.name().into(),
            num_actions,
        });
    }
    let mut state = env.reset(seed);
    if let Some(start) = start {
        env.set_state(start).map_err(|e| match e {
            EnvError::InvalidState { reason, .. } => RolloutError::InvalidStart {
                start: start.to_vec(),
                env: env.name().into(),
                reason,
            },
            other => RolloutError::Env {
                env: env.name().into(),
                error: other,
            },
        })?;
        state = env.state().to_vec();
    }
    let mut records = Vec::with_capacity(actions.len());
    for (t, &action) in actions.iter().enumerate() {
        let o = env.step(action).map_err(|error| RolloutError::Env {
            env: env.name().into(),
            error,
        })?;
        let done = o.terminated || o.truncated;
        records.push(StepRecord {
            t,
            state: std::mem::replace(&mut state, o.observation.clone()),
            action,
            reward: o.reward,
            next_state: o.observation,
            terminated: o.terminated,
            truncated: o.truncated,
        });
        if done {
            break;
        }
    }
    Ok(records)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{MountainCar, MountainCarParams, PuddleWorld, PuddleWorldParams};

    #[test]
    fn records_chain_states_and_stop_at_the_end() {
        let mut env = MountainCar::new(&MountainCarParams::default()).unwrap();
        let r = rollout(&mut env, Some(1), Some(&[0.45, 0.03]), &[2, 2, 2, 2, 2]).unwrap();
        // 0.45 + 0.03… reaches 0.5 on the second step: the rollout stops there.
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].state, vec![0.45, 0.03]);
        assert_eq!(r[0].next_state, r[1].state);
        assert!(r[1].terminated && r[1].reward == 0.0);
        assert_eq!((r[0].t, r[1].t), (0, 1));
    }

    #[test]
    fn seeded_rollouts_repeat_and_actions_are_checked() {
        let mut env = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
        let a = rollout(&mut env, Some(4), None, &[0, 2, 1, 3]).unwrap();
        let b = rollout(&mut env, Some(4), None, &[0, 2, 1, 3]).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.len(), 4);
        let e = rollout(&mut env, Some(4), None, &[0, 4]).unwrap_err();
        assert!(matches!(
            e,
            RolloutError::InvalidAction {
                index: 2,
                action: 4,
                num_actions: 4,
                ..
            }
        ));
        let e = rollout(&mut env, None, Some(&[1.5, 0.5]), &[0]).unwrap_err();
        assert!(matches!(e, RolloutError::InvalidStart { .. }), "{e}");
    }
}
