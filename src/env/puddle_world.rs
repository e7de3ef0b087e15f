//! Puddle World (Sutton 1996; the RL-Glue library version the paper used).
//!
//! The agent moves in `[0, 1]²` by steps of 0.05 (actions 0: +x, 1: −x, 2: +y,
//! 3: −y) plus Gaussian noise of σ `noise` on each axis, clamped to the square.
//! Two puddles of radius 0.1 around the segments (0.10, 0.75)–(0.45, 0.75) and
//! (0.45, 0.40)–(0.45, 0.80) cost `−400 · (0.1 − d)` at distance `d < 0.1` from
//! their segment (the two add). The reward at the new position is −1 plus the
//! penalties, or 0 plus the penalties when the goal `x ≥ 0.95 ∧ y ≥ 0.95` is
//! reached (terminated). Starts are uniform on the square outside the goal, or a
//! fixed `start`.

use super::domain::{DomainInfo, DomainParams, Goal, LoadedDomain};
use super::render::{Canvas, AGENT, GOAL as GOAL_COLOUR, WHITE};
use super::{Bounds, EnvError, Environment, Outcome};
use crate::params::{check_at_least, check_non_negative, ParamError};
use crate::seed::{rng_from_seed, Rng};
use rand::Rng as _;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// Length of a move.
pub const STEP: f64 = 0.05;
/// Radius of each puddle.
pub const PUDDLE_RADIUS: f64 = 0.1;
/// Penalty per unit of depth into a puddle.
pub const PUDDLE_COST: f64 = 400.0;
/// The goal is `x ≥ GOAL ∧ y ≥ GOAL`.
pub const GOAL: f64 = 0.95;
/// The puddles' segments, `((x1, y1), (x2, y2))`.
pub const PUDDLES: [((f64, f64), (f64, f64)); 2] =
    [((0.10, 0.75), (0.45, 0.75)), ((0.45, 0.40), (0.45, 0.80))];

/// Parameters of Puddle World (the `[domain]` table with `env = "puddle-world"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PuddleWorldParams {
    /// Standard deviation of the Gaussian noise added to each axis of a move
    /// (0 makes the domain deterministic).
    pub noise: f64,
    /// Steps after which an episode is truncated.
    pub time_limit: usize,
    /// A fixed start `[x, y]` (in the square, outside the goal); by default the
    /// start is uniform on the square outside the goal.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start: Option<[f64; 2]>,
}

impl Default for PuddleWorldParams {
    fn default() -> Self {
        PuddleWorldParams {
            noise: 0.01,
            time_limit: 1000,
            start: None,
        }
    }
}

impl PuddleWorldParams {
    /// Validates: `noise ≥ 0`, `time_limit ≥ 1`, `start` in `[0, 1]²` and not in the goal.
    pub fn check(&self) -> Result<PuddleWorldParams, ParamError> {
        check_non_negative("noise", self.noise)?;
        check_at_least("time_limit", self.time_limit, 1)?;
        if let Some([x, y]) = self.start {
            let inside = [x, y]
                .iter()
                .all(|v| v.is_finite() && (0.0..=1.0).contains(v));
            if !inside || in_goal(x, y) {
                return Err(ParamError::new(
                    "start",
                    format!("[{x}, {y}]"),
                    "a point [x, y] in [0, 1]² outside the goal (not x ≥ 0.95 and y ≥ 0.95)",
                ));
            }
        }
        Ok(self.clone())
    }
}

/// Whether `(x, y)` is in the goal region.
pub fn in_goal(x: f64, y: f64) -> bool {
    x >= GOAL && y >= GOAL
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance((px, py): (f64, f64), (ax, ay): (f64, f64), (bx, by): (f64, f64)) -> f64 {
    let (dx, dy) = (bx - ax, by - ay);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((px - ax) * dx + (py - ay) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (cx, cy) = (ax + t * dx, ay + t * dy);
    ((px - cx).powi(2) + (py - cy).powi(2)).sqrt()
}

/// The sum of both puddles' penalties at `(x, y)` (between 0 and −80).
pub fn puddle_penalty(x: f64, y: f64) -> f64 {
    PUDDLES
        .iter()
        .map(|&(a, b)| {
            let d = segment_distance((x, y), a, b);
            if d < PUDDLE_RADIUS {
                -PUDDLE_COST * (PUDDLE_RADIUS - d)
            } else {
                0.0
            }
        })
        .sum()
}

/// The reward for arriving at `(x, y)`: −1 (0 in the goal) plus the puddle penalties.
pub fn reward_at(x: f64, y: f64) -> f64 {
    let base = if in_goal(x, y) { 0.0 } else { -1.0 };
    base + puddle_penalty(x, y)
}

/// Puddle World, four actions, 2-d continuous state.
#[derive(Debug, Clone)]
pub struct PuddleWorld {
    params: PuddleWorldParams,
    bounds: Bounds,
    rng: Rng,
    pos: [f64; 2],
    steps: usize,
    done: bool,
}

impl PuddleWorld {
    /// Builds the domain from parameters (validated here); its stream starts at seed 0.
    pub fn new(params: &PuddleWorldParams) -> Result<Self, ParamError> {
        let params = params.check()?;
        let mut env = PuddleWorld {
            params,
            bounds: Bounds::new(vec![0.0, 0.0], vec![1.0, 1.0]),
            rng: rng_from_seed(0),
            pos: [0.0, 0.0],
            steps: 0,
            done: true,
        };
        env.reset(Some(0));
        Ok(env)
    }

    /// The validated parameters.
    pub fn params(&self) -> &PuddleWorldParams {
        &self.params
    }
}

impl Environment for PuddleWorld {
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = rng_from_seed(seed);
        }
        self.pos = match self.params.start {
            Some(p) => p,
            None => loop {
                // Uniform on [0, 1]² by rejection of the goal (it covers 0.25% of the square).
                let p = [self.rng.gen::<f64>(), self.rng.gen::<f64>()];
                if !in_goal(p[0], p[1]) {
                    break p;
                }
            },
        };
        self.steps = 0;
        self.done = false;
        self.pos.to_vec()
    }

    fn step(&mut self, action: usize) -> Result<Outcome, EnvError> {
        let (dx, dy) = match action {
            0 => (STEP, 0.0),
            1 => (-STEP, 0.0),
            2 => (0.0, STEP),
            3 => (0.0, -STEP),
            _ => {
                return Err(EnvError::InvalidAction {
                    action,
                    num_actions: 4,
                })
            }
        };
        if self.done {
            return Err(EnvError::NeedsReset);
        }
        let sigma = self.params.noise;
        let (nx, ny) = if sigma > 0.0 {
            let ex: f64 = self.rng.sample(StandardNormal);
            let ey: f64 = self.rng.sample(StandardNormal);
            (sigma * ex, sigma * ey)
        } else {
            (0.0, 0.0)
        };
        let x = (self.pos[0] + dx + nx).clamp(0.0, 1.0);
        let y = (self.pos[1] + dy + ny).clamp(0.0, 1.0);
        self.pos = [x, y];
        self.steps += 1;
        let terminated = in_goal(x, y);
        let truncated = !terminated && self.steps >= self.params.time_limit;
        self.done = terminated || truncated;
        Ok(Outcome {
            observation: self.pos.to_vec(),
            reward: reward_at(x, y),
            terminated,
            truncated,
            success: terminated,
        })
    }

    fn num_actions(&self) -> usize {
        4
    }

    fn bounds(&self) -> &Bounds {
        &self.bounds
    }

    fn time_limit(&self) -> Option<usize> {
        Some(self.params.time_limit)
    }

    fn state(&self) -> &[f64] {
        &self.pos
    }

    /// Accepts a point of `[0, 1]²` outside the goal. Makes the domain steppable
    /// again, as at the start of an episode (the step count restarts at 0).
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        if !self.bounds.contains(state) {
            return Err(EnvError::InvalidState {
                state: state.to_vec(),
                reason: "a puddle-world state is a point [x, y] in [0, 1]²".into(),
            });
        }
        if in_goal(state[0], state[1]) {
            return Err(EnvError::InvalidState {
                state: state.to_vec(),
                reason: "the point is in the goal (x ≥ 0.95 and y ≥ 0.95), which is terminal"
                    .into(),
            });
        }
        self.pos = [state[0], state[1]];
        self.done = false;
        self.steps = 0;
        Ok(())
    }

    fn name(&self) -> &str {
        "puddle-world"
    }
}

/// Puddle World's facts: 2 dimensions, the 4 compass moves, rewards in [−81, 0]
/// (−1 a step, 0 in the goal, both puddles' −40 at most); about 300 steps an episode.
impl DomainParams for PuddleWorldParams {
    type Error = ParamError;

    fn info(&self) -> DomainInfo {
        DomainInfo {
            obs_dim: 2,
            n_actions: 4,
            action_directions: Some(vec![
                Some([1.0, 0.0]),
                Some([-1.0, 0.0]),
                Some([0.0, 1.0]),
                Some([0.0, -1.0]),
            ]),
            reward_range: [-1.0 - 2.0 * PUDDLE_COST * PUDDLE_RADIUS, 0.0],
            goal: Goal::Reach,
            expected_steps: 300f64.min(self.time_limit.max(1) as f64),
        }
    }

    fn load(&self, _base: Option<&Path>) -> Result<Arc<dyn LoadedDomain>, ParamError> {
        Ok(Arc::new(PuddleWorld::new(self)?))
    }
}

impl LoadedDomain for PuddleWorld {
    fn build(&self, _seed: u64) -> Box<dyn Environment> {
        Box::new(self.clone())
    }

    /// The puddles (deeper darker), the goal corner and the agent.
    fn frame(&self, state: &[f64], w: usize, h: usize) -> Option<Vec<u8>> {
        let mut c = Canvas::new(w, h);
        c.fill(|x, y| {
            if in_goal(x, y) {
                GOAL_COLOUR
            } else {
                let p = puddle_penalty(x, y);
                if p < 0.0 {
                    // deeper puddles darker (penalty up to -400 · 0.1 = -40)
                    let t = (p.abs() / 40.0).clamp(0.0, 1.0);
                    let g = (200.0 - 120.0 * t) as u8;
                    [g / 2, g, 255]
                } else {
                    WHITE
                }
            }
        });
        let (x, y) = (state[0], state[1]);
        c.disc(
            x * w as f64,
            (1.0 - y) * h as f64,
            w.min(h) as f64 / 60.0,
            AGENT,
        );
        Some(c.into_pixels())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world(noise: f64) -> PuddleWorld {
        PuddleWorld::new(&PuddleWorldParams {
            noise,
            ..Default::default()
        })
        .unwrap()
    }

    /// Moves deterministically from `from` with `action` and returns the outcome.
    fn step_from(env: &mut PuddleWorld, from: [f64; 2], action: usize) -> Outcome {
        env.reset(None);
        env.set_state(&from).unwrap();
        env.step(action).unwrap()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn rewards_at_hand_picked_points() {
        // Far from both puddles: −1.
        assert!(close(reward_at(0.2, 0.2), -1.0));
        // On the first puddle's axis (d = 0): −1 − 40.
        assert!(close(reward_at(0.3, 0.75), -41.0));
        // Inside the first puddle, d = 0.05 above its segment: −1 − 400·0.05 = −21.
        assert!(close(reward_at(0.2, 0.80), -21.0));
        // Beyond the first segment's end point (0.10, 0.75): d = 0.05 to the left → −21.
        assert!(close(reward_at(0.05, 0.75), -21.0));
        // Inside the second puddle, d = 0.02 to its right: −1 − 400·0.08 = −33.
        assert!(close(reward_at(0.47, 0.5), -33.0));
        // Below the second segment's end (0.45, 0.40): d = 0.03 → −1 − 28 = −29.
        assert!(close(reward_at(0.45, 0.37), -29.0));
        // At the crossing (0.45, 0.75) both are at d = 0 and add: −1 − 40 − 40.
        assert!(close(reward_at(0.45, 0.75), -81.0));
        // Near the crossing: (0.40, 0.70): d1 = 0.05 (−20), d2 = 0.05 (−20) → −41.
        assert!(close(reward_at(0.40, 0.70), -41.0));
        // At the edge: (0.0, 0.75) is exactly 0.1 from the end point (0.10, 0.75)
        // in f64 (sqrt(0.1²) == 0.1), and d < 0.1 is required: no penalty.
        assert_eq!(reward_at(0.0, 0.75), -1.0);
        // Just outside and just inside the edge of the second puddle.
        assert_eq!(reward_at(0.45 + 0.1 + 1e-12, 0.6), -1.0);
        let inside = reward_at(0.45 + 0.0999, 0.6);
        assert!(close(inside, -1.0 - 400.0 * 0.0001), "{inside}");
        // In the goal: 0.
        assert_eq!(reward_at(0.97, 0.97), 0.0);
        assert_eq!(reward_at(1.0, 0.95), 0.0);
        assert_eq!(reward_at(0.949, 1.0), -1.0);
    }

    #[test]
    fn deterministic_moves_and_clamping_at_the_walls() {
        let mut env = world(0.0);
        let o = step_from(&mut env, [0.2, 0.2], 0);
        assert!(close(o.observation[0], 0.25) && o.observation[1] == 0.2);
        let o = step_from(&mut env, [0.2, 0.2], 1);
        assert!(close(o.observation[0], 0.15));
        let o = step_from(&mut env, [0.2, 0.2], 2);
        assert!(close(o.observation[1], 0.25));
        let o = step_from(&mut env, [0.2, 0.2], 3);
        assert!(close(o.observation[1], 0.15));
        assert!(close(o.reward, -1.0));
        // Walls: moves past the edge stop at it.
        assert_eq!(
            step_from(&mut env, [0.02, 0.5], 1).observation,
            vec![0.0, 0.5]
        );
        assert_eq!(
            step_from(&mut env, [0.98, 0.5], 0).observation,
            vec![1.0, 0.5]
        );
        assert_eq!(
            step_from(&mut env, [0.5, 0.01], 3).observation,
            vec![0.5, 0.0]
        );
        assert_eq!(
            step_from(&mut env, [0.5, 0.99], 2).observation,
            vec![0.5, 1.0]
        );
        assert_eq!(
            step_from(&mut env, [0.0, 0.0], 1).observation,
            vec![0.0, 0.0]
        );
        // Into a puddle: the reward is taken at the new position.
        let o = step_from(&mut env, [0.3, 0.70], 2);
        assert!(close(o.reward, -41.0));
        // Reaching the goal terminates with reward 0.
        let o = step_from(&mut env, [0.93, 0.96], 0);
        assert!(o.terminated && !o.truncated && o.reward == 0.0);
        assert_eq!(env.step(0), Err(EnvError::NeedsReset));
    }

    #[test]
    fn noise_statistics() {
        // Steps of +x from the centre: x' − x − 0.05 ~ N(0, σ²), y' − y ~ N(0, σ²).
        let sigma = 0.01;
        let mut env = world(sigma);
        env.reset(Some(7));
        let m = 20_000;
        let (mut sx, mut sxx, mut sy, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for _ in 0..m {
            env.set_state(&[0.5, 0.2]).unwrap();
            let o = env.step(0).unwrap();
            let ex = o.observation[0] - 0.55;
            let ey = o.observation[1] - 0.2;
            sx += ex;
            sxx += ex * ex;
            sy += ey;
            syy += ey * ey;
            sxy += ex * ey;
        }
        let mf = m as f64;
        let (mx, my) = (sx / mf, sy / mf);
        let (vx, vy) = (sxx / mf - mx * mx, syy / mf - my * my);
        // Standard error of the mean: σ/√m ≈ 7e-5; of the σ estimate: σ/√(2m) ≈ 5e-5.
        assert!(mx.abs() < 4e-4, "mean x {mx}");
        assert!(my.abs() < 4e-4, "mean y {my}");
        assert!((vx.sqrt() - sigma).abs() < 3e-4, "sd x {}", vx.sqrt());
        assert!((vy.sqrt() - sigma).abs() < 3e-4, "sd y {}", vy.sqrt());
        // The axes are independent.
        assert!((sxy / mf - mx * my).abs() / (sigma * sigma) < 0.05);
    }

    #[test]
    fn starts_are_uniform_outside_the_goal_and_seeded() {
        let mut env = world(0.01);
        let a = env.reset(Some(3));
        let mut other = world(0.01);
        assert_eq!(other.reset(Some(3)), a);
        let m = 20_000;
        let mut sum = [0.0, 0.0];
        for _ in 0..m {
            let s = env.reset(None);
            assert!(env.bounds().contains(&s) && !in_goal(s[0], s[1]));
            sum[0] += s[0];
            sum[1] += s[1];
        }
        // Mean 0.5 (minus a hair for the excluded goal corner); sd of the mean ≈ 0.002.
        assert!((sum[0] / m as f64 - 0.5).abs() < 0.01);
        assert!((sum[1] / m as f64 - 0.5).abs() < 0.01);
        let fixed = PuddleWorld::new(&PuddleWorldParams {
            start: Some([0.2, 0.5]),
            ..Default::default()
        });
        assert_eq!(fixed.unwrap().reset(Some(9)), vec![0.2, 0.5]);
    }

    #[test]
    fn bad_params_and_states() {
        let e = PuddleWorld::new(&PuddleWorldParams {
            noise: -0.1,
            ..Default::default()
        })
        .unwrap_err();
        assert_eq!(e.field, "noise");
        let e = PuddleWorld::new(&PuddleWorldParams {
            start: Some([0.97, 0.99]),
            ..Default::default()
        })
        .unwrap_err();
        assert_eq!(e.field, "start");
        let e = PuddleWorld::new(&PuddleWorldParams {
            start: Some([1.5, 0.2]),
            ..Default::default()
        })
        .unwrap_err();
        assert_eq!(e.field, "start");
        let mut env = world(0.0);
        assert!(env.set_state(&[1.1, 0.5]).is_err());
        assert!(env.set_state(&[0.96, 0.96]).is_err());
        assert!(env.set_state(&[0.5]).is_err());
        assert!(matches!(
            env.step(4),
            Err(EnvError::InvalidAction {
                action: 4,
                num_actions: 4
            })
        ));
    }

    /// The noise-free optimal return from (0.2, 0.5), by dynamic programming over
    /// the domain's own moves: from (0.2, 0.5) the reachable points are the grid
    /// of spacing 0.05 (clamping lands on the walls, which are grid lines).
    /// docs/domains.md gives about −31 (computed independently).
    #[test]
    fn noise_free_optimal_return_from_the_reference_start() {
        let mut env = world(0.0);
        let k = 21; // grid points per axis: 0, 0.05, …, 1
        let index = |v: f64| {
            let i = (v / STEP).round();
            assert!((v - i * STEP).abs() < 1e-9, "{v} is off the grid");
            i as usize
        };
        // model[i][j][a] = (next i, next j, reward, terminated)
        let mut model = vec![vec![[(0usize, 0usize, 0.0f64, false); 4]; k]; k];
        for (i, col) in model.iter_mut().enumerate() {
            for (j, cell) in col.iter_mut().enumerate() {
                let p = [i as f64 * STEP, j as f64 * STEP];
                if in_goal(p[0], p[1]) {
                    continue;
                }
                for (a, entry) in cell.iter_mut().enumerate() {
                    env.set_state(&p).unwrap();
                    let o = env.step(a).unwrap();
                    *entry = (
                        index(o.observation[0]),
                        index(o.observation[1]),
                        o.reward,
                        o.terminated,
                    );
                }
            }
        }
        let mut v = vec![vec![0.0f64; k]; k];
        for _sweep in 0..10_000 {
            let mut delta: f64 = 0.0;
            for i in 0..k {
                for j in 0..k {
                    if in_goal(i as f64 * STEP, j as f64 * STEP) {
                        continue;
                    }
                    let best = model[i][j]
                        .iter()
                        .map(|&(ni, nj, r, term)| r + if term { 0.0 } else { v[ni][nj] })
                        .fold(f64::NEG_INFINITY, f64::max);
                    delta = delta.max((best - v[i][j]).abs());
                    v[i][j] = best;
                }
            }
            if delta < 1e-12 {
                break;
            }
        }
        let ret = v[4][10];
        // The DP gives exactly −31 (a 32-step detour round the puddles; a plain-Python
        // DP with the spec's formulas gives −31 too).
        assert!(
            (ret + 31.0).abs() < 0.5,
            "optimal return from (0.2, 0.5): {ret}"
        );
    }

    #[test]
    fn time_limit_truncates() {
        let mut env = PuddleWorld::new(&PuddleWorldParams {
            noise: 0.0,
            time_limit: 2,
            start: Some([0.1, 0.1]),
        })
        .unwrap();
        env.reset(None);
        assert!(!env.step(1).unwrap().truncated);
        let o = env.step(1).unwrap();
        assert!(o.truncated && !o.terminated);
    }
}
