//! One trial: a fresh agent on a fresh environment for a number of episodes, its
//! records and (for a policy map) the greedy actions over a grid.

use super::errors::TrialError;
use super::results::EpisodeRecord;
use super::setup::Setup;
use super::spec::MethodEntry;
use crate::agent::{run_episode, Agent, EpisodeError, EpisodeResult};
use crate::env::{Environment, TimeLimit};
use crate::seed::derive_seed;
use std::time::Instant;

/// The greedy action at one grid point (`action = None` where the position is not free).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PolicyPoint {
    pub x: f64,
    pub y: f64,
    pub action: Option<usize>,
    pub dx: Option<f64>,
    pub dy: Option<f64>,
}

/// What one trial gives.
pub(super) struct TrialOutput {
    pub(super) records: Vec<EpisodeRecord>,
    pub(super) policy: Option<Vec<PolicyPoint>>,
}

/// The step cap of a trial on a domain without a time limit of its own (a
/// [`TimeLimit`]).
pub const TRIAL_STEP_CAP: usize = 100_000;

/// Runs one trial of `entry`: `episodes` episodes of a fresh agent on a fresh environment.
#[allow(clippy::too_many_arguments)]
pub(super) fn run_trial(
    setup: &Setup,
    exp_id: &str,
    entry: &MethodEntry,
    trial: usize,
    episodes: usize,
    seed: u64,
    policy_grid: Option<[usize; 2]>,
    tick: &(dyn Fn() + Sync),
) -> Result<TrialOutput, TrialError> {
    let label = entry.label();
    // Common random numbers: trial t of every method sees the same environment
    // stream (starts, noise) and the same agent stream, so methods are compared
    // pairwise on equal terms (the label is not part of the seed).
    let env_seed = derive_seed(seed, &[exp_id.into(), trial.into(), "env".into()]);
    let agent_seed = derive_seed(seed, &[exp_id.into(), trial.into(), "agent".into()]);
    let env = (setup.make_env)(env_seed).map_err(TrialError::Domain)?;
    if policy_grid.is_some() && env.bounds().dim() < 2 {
        return Err(TrialError::PolicyMapDims {
            env: env.name().to_string(),
            dim: env.bounds().dim(),
        });
    }
    let mut agent = (setup.make_agent)(entry, env.bounds(), env.num_actions(), agent_seed)
        .map_err(TrialError::Method)?;
    // A cap for environments without a time limit of their own.
    let mut env = TimeLimit::or_cap(env, TRIAL_STEP_CAP);
    let mut q = vec![0.0; agent.num_actions().max(1)];
    let mut records = Vec::with_capacity(episodes);
    for episode in 1..=episodes {
        let t0 = Instant::now();
        let seed = if episode == 1 { Some(env_seed) } else { None };
        let EpisodeResult {
            ret,
            steps,
            terminated,
            ..
        } = run_episode(agent.as_mut(), &mut env, seed).map_err(|e| match e {
            EpisodeError::Env { step, source } => TrialError::Env {
                episode,
                step,
                error: source,
            },
            EpisodeError::Agent(error) => TrialError::Agent { episode, error },
        })?;
        if !ret.is_finite() {
            return Err(TrialError::NonFiniteReturn { episode, ret });
        }
        let rmse = setup
            .reference
            .as_ref()
            .map(|r| r.rmse(agent.as_ref(), &mut q));
        if let Some(v) = rmse {
            if !v.is_finite() {
                return Err(TrialError::NonFiniteRmse { episode, rmse: v });
            }
        }
        let diag = agent.diagnostics();
        records.push(EpisodeRecord {
            method: label.to_string(),
            trial,
            episode,
            ret,
            steps,
            terminated,
            basis_size: diag.basis_size,
            rmse,
            wall_s: t0.elapsed().as_secs_f64(),
            value_p10: diag.value_p10,
            value_p90: diag.value_p90,
            unknown_share: diag.unknown_share,
        });
        tick();
    }
    let policy =
        policy_grid.map(|g| greedy_grid(&mut env, agent.as_ref(), g, setup.directions.as_deref()));
    Ok(TrialOutput { records, policy })
}

/// The greedy action at the centres of a `g[0] × g[1]` grid over the first two
/// dimensions of the bounds; a position is free when `set_state` accepts it.
fn greedy_grid(
    env: &mut dyn Environment,
    agent: &dyn Agent,
    g: [usize; 2],
    dirs: Option<&[Option<[f64; 2]>]>,
) -> Vec<PolicyPoint> {
    let b = env.bounds().clone();
    let mut out = Vec::with_capacity(g[0] * g[1]);
    for iy in 0..g[1] {
        for ix in 0..g[0] {
            let x = b.low[0] + (ix as f64 + 0.5) * b.range(0) / g[0] as f64;
            let y = b.low[1] + (iy as f64 + 0.5) * b.range(1) / g[1] as f64;
            let mut s = b
                .low
                .iter()
                .zip(&b.high)
                .map(|(l, h)| 0.5 * (l + h))
                .collect::<Vec<_>>();
            s[0] = x;
            s[1] = y;
            env.reset(None);
            let free = env.set_state(&s).is_ok();
            let action = free.then(|| agent.greedy_action(&s));
            let d = action.and_then(|a| dirs.and_then(|d| d.get(a).copied().flatten()));
            out.push(PolicyPoint {
                x,
                y,
                action,
                dx: d.map(|d| d[0]),
                dy: d.map(|d| d[1]),
            });
        }
    }
    out
}
