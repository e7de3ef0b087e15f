//! Cart-pole (Barto, Sutton & Anderson 1983), as Gymnasium's CartPole-v1.
//!
//! State `(x, ẋ, θ, θ̇)`: the cart's position and velocity, the pole's angle from
//! upright and its angular velocity. Action 0 pushes the cart left with 10 N, 1
//! right. One step is one explicit Euler step of 0.02 s of Florian's corrected
//! equations; the episode ends when `|x| > 2.4` or `|θ| > 12°`, the reward is +1 on
//! every step (the failing one included), and the time limit is 500 steps. The
//! arithmetic follows Gymnasium's `step` operation for operation, so trajectories
//! from the same state agree bit for bit. Starts are `U[−0.05, 0.05]⁴` from emrl's
//! stream.
//!
//! The velocities have no limit. The box the agents scale by
//! ([`Environment::bounds`]) is `x ∈ ±2.4`, `θ ∈ ±12°` (the live region) and
//! `ẋ ∈ ±3`, `θ̇ ∈ ±3.5`: the largest speeds seen in 1 200 episodes of Gymnasium's
//! CartPole-v1 (300 each under a random policy, two balancing policies and a
//! balancing policy with 30% random actions) were `|ẋ| = 2.80` and `|θ̇| = 3.07`,
//! rounded up (`docs/domains.md`). An observation may leave that box; it is a scale,
//! not a limit.

use super::domain::{DomainInfo, DomainParams, Goal, LoadedDomain};
use super::render::{Canvas, AGENT, GROUND, OBSTACLE};
use super::{Bounds, EnvError, Environment, Outcome};
use crate::params::{check_at_least, ParamError};
use crate::seed::{rng_from_seed, Rng};
use rand::Rng as _;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

const GRAVITY: f64 = 9.8;
const MASS_CART: f64 = 1.0;
const MASS_POLE: f64 = 0.1;
/// Half the pole's length (m).
const LENGTH: f64 = 0.5;
const FORCE_MAG: f64 = 10.0;
/// Seconds between state updates.
pub const TAU: f64 = 0.02;
/// `|x|` beyond which the episode fails (m).
pub const X_THRESHOLD: f64 = 2.4;
/// `|θ|` beyond which the episode fails: 12° (Gymnasium's `12 * 2 * π / 360`).
pub const THETA_THRESHOLD: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
/// The scaling bounds of the two velocities (see the module doc).
pub const SCALE_X_DOT: f64 = 3.0;
pub const SCALE_THETA_DOT: f64 = 3.5;

/// Parameters of cart-pole (the `[domain]` table with `env = "cart-pole"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CartPoleParams {
    /// Steps after which an episode is truncated, default 500 (CartPole-v1's).
    pub time_limit: usize,
}

impl Default for CartPoleParams {
    fn default() -> Self {
        CartPoleParams { time_limit: 500 }
    }
}

impl CartPoleParams {
    /// Validates: `time_limit ≥ 1`.
    pub fn check(&self) -> Result<CartPoleParams, ParamError> {
        check_at_least("time_limit", self.time_limit, 1)?;
        Ok(self.clone())
    }
}

/// One Euler step of the physics from `(x, ẋ, θ, θ̇)` with `action` in 0..2 (no
/// termination logic), in Gymnasium's expression order.
pub fn physics(s: &[f64; 4], action: usize) -> [f64; 4] {
    let total_mass = MASS_POLE + MASS_CART;
    let polemass_length = MASS_POLE * LENGTH;
    let [x, x_dot, theta, theta_dot] = *s;
    let force = if action == 1 { FORCE_MAG } else { -FORCE_MAG };
    let costheta = theta.cos();
    let sintheta = theta.sin();
    let temp = (force + polemass_length * (theta_dot * theta_dot) * sintheta) / total_mass;
    let thetaacc = (GRAVITY * sintheta - costheta * temp)
        / (LENGTH * (4.0 / 3.0 - MASS_POLE * (costheta * costheta) / total_mass));
    let xacc = temp - polemass_length * thetaacc * costheta / total_mass;
    [
        x + TAU * x_dot,
        x_dot + TAU * xacc,
        theta + TAU * theta_dot,
        theta_dot + TAU * thetaacc,
    ]
}

fn has_failed(s: &[f64; 4]) -> bool {
    s[0] < -X_THRESHOLD || s[0] > X_THRESHOLD || s[2] < -THETA_THRESHOLD || s[2] > THETA_THRESHOLD
}

/// Cart-pole, two actions, 4-d state.
#[derive(Debug, Clone)]
pub struct CartPole {
    config: CartPoleParams,
    bounds: Bounds,
    rng: Rng,
    state: [f64; 4],
    steps: usize,
    done: bool,
}

impl CartPole {
    /// Builds the domain from parameters (validated here); its stream starts at seed 0.
    pub fn new(params: &CartPoleParams) -> Result<Self, ParamError> {
        let config = params.check()?;
        let mut env = CartPole {
            config,
            bounds: Bounds::new(
                vec![
                    -X_THRESHOLD,
                    -SCALE_X_DOT,
                    -THETA_THRESHOLD,
                    -SCALE_THETA_DOT,
                ],
                vec![X_THRESHOLD, SCALE_X_DOT, THETA_THRESHOLD, SCALE_THETA_DOT],
            ),
            rng: rng_from_seed(0),
            state: [0.0; 4],
            steps: 0,
            done: true,
        };
        env.reset(Some(0));
        Ok(env)
    }
}

impl Environment for CartPole {
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = rng_from_seed(seed);
        }
        self.state = std::array::from_fn(|_| self.rng.gen_range(-0.05..0.05));
        self.steps = 0;
        self.done = false;
        self.state.to_vec()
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
        self.state = physics(&self.state, action);
        self.steps += 1;
        let terminated = has_failed(&self.state);
        let truncated = !terminated && self.steps >= self.config.time_limit;
        self.done = terminated || truncated;
        Ok(Outcome {
            observation: self.state.to_vec(),
            reward: 1.0,
            terminated,
            truncated,
            // Falling is the end of a cart-pole episode, never its goal.
            success: false,
        })
    }

    fn num_actions(&self) -> usize {
        2
    }

    /// The scaling box (module doc): the velocities may leave it.
    fn bounds(&self) -> &Bounds {
        &self.bounds
    }

    fn time_limit(&self) -> Option<usize> {
        Some(self.config.time_limit)
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    /// Accepts `(x, ẋ, θ, θ̇)`, finite, with `|x| ≤ 2.4` and `|θ| ≤ 12°` (not failed);
    /// the step count restarts at 0.
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        let invalid = |reason: &str| EnvError::InvalidState {
            state: state.to_vec(),
            reason: reason.into(),
        };
        let s: [f64; 4] = state
            .try_into()
            .map_err(|_| invalid("a cart-pole state is [x, dx, θ, dθ]: four numbers"))?;
        if !s.iter().all(|x| x.is_finite()) {
            return Err(invalid("the numbers must be finite"));
        }
        if has_failed(&s) {
            return Err(invalid(
                "the pole has already fallen (|x| > 2.4 or |θ| > 12°), which is terminal",
            ));
        }
        self.state = s;
        self.done = false;
        self.steps = 0;
        Ok(())
    }

    fn name(&self) -> &str {
        "cart-pole"
    }
}

/// Cart-pole's facts: 4 dimensions, push left or right (arrows along x), reward +1
/// on every step; a random policy falls in about 22 steps, a balancing one lasts
/// the 500: 200 expected.
impl DomainParams for CartPoleParams {
    type Error = ParamError;

    fn info(&self) -> DomainInfo {
        DomainInfo {
            obs_dim: 4,
            n_actions: 2,
            action_directions: Some(vec![Some([-1.0, 0.0]), Some([1.0, 0.0])]),
            reward_range: [1.0, 1.0],
            goal: Goal::Survive,
            expected_steps: 200f64.min(self.time_limit.max(1) as f64),
        }
    }

    fn load(&self, _base: Option<&Path>) -> Result<Arc<dyn LoadedDomain>, ParamError> {
        Ok(Arc::new(CartPole::new(self)?))
    }
}

impl LoadedDomain for CartPole {
    fn build(&self, _seed: u64) -> Box<dyn Environment> {
        Box::new(self.clone())
    }

    /// The track, the cart and the pole.
    fn frame(&self, state: &[f64], w: usize, h: usize) -> Option<Vec<u8>> {
        if state.len() != 4 {
            return None;
        }
        let mut c = Canvas::new(w, h);
        let scale = w as f64 / (4.0 * X_THRESHOLD);
        let track = h as f64 * 0.7;
        for x in 0..w as i64 {
            c.put(x, track as i64, GROUND);
        }
        let cart_x = w as f64 / 2.0 + state[0] * scale;
        let (cw, ch) = (0.5 * scale, 0.3 * scale);
        for y in (track - ch) as i64..track as i64 {
            for x in (cart_x - cw / 2.0) as i64..(cart_x + cw / 2.0) as i64 {
                c.put(x, y, OBSTACLE);
            }
        }
        let top = (cart_x, track - ch);
        let pole = 2.0 * LENGTH * scale;
        let tip = (top.0 + pole * state[2].sin(), top.1 - pole * state[2].cos());
        c.segment(top, tip, (0.05 * scale).max(1.0), AGENT);
        Some(c.into_pixels())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cart() -> CartPole {
        CartPole::new(&CartPoleParams::default()).unwrap()
    }

    #[test]
    fn hand_computed_step() {
        // Upright at rest, push right: temp = 10/1.1, θ̈ = −cos·temp / (0.5 (4/3 − 0.1/1.1)).
        let s = physics(&[0.0, 0.0, 0.0, 0.0], 1);
        let temp = 10.0 / 1.1;
        let thetaacc = -temp / (0.5 * (4.0 / 3.0 - 0.1 / 1.1));
        let xacc = temp - 0.05 * thetaacc / 1.1;
        assert_eq!(s[0], 0.0);
        assert_eq!(s[2], 0.0);
        assert!((s[1] - 0.02 * xacc).abs() < 1e-15, "{s:?}");
        assert!((s[3] - 0.02 * thetaacc).abs() < 1e-15, "{s:?}");
        assert!(s[1] > 0.0 && s[3] < 0.0);
    }

    #[test]
    fn falling_terminates_with_reward_one() {
        let mut env = cart();
        env.reset(Some(0));
        env.set_state(&[0.0, 0.0, THETA_THRESHOLD, 1.0]).unwrap();
        let o = env.step(1).unwrap();
        assert_eq!(
            (o.reward, o.terminated, o.truncated, o.success),
            (1.0, true, false, false)
        );
        assert_eq!(env.step(0), Err(EnvError::NeedsReset));
        let e = env.set_state(&[2.5, 0.0, 0.0, 0.0]).unwrap_err();
        assert!(e.to_string().contains("fallen"), "{e}");
        let e = env.set_state(&[0.0, 0.0, 0.0]).unwrap_err();
        assert!(e.to_string().contains("four numbers"), "{e}");
        // Velocities beyond the scaling box are states like any other.
        env.set_state(&[0.0, 10.0, 0.0, -10.0]).unwrap();
        assert!(!env.bounds().contains(env.state()));
    }

    #[test]
    fn starts_and_limits() {
        let mut env = CartPole::new(&CartPoleParams { time_limit: 2 }).unwrap();
        for seed in 0..20 {
            let s = env.reset(Some(seed));
            assert!(s.iter().all(|x| x.abs() <= 0.05), "{s:?}");
        }
        env.reset(Some(1));
        env.set_state(&[0.0; 4]).unwrap();
        assert!(!env.step(0).unwrap().truncated);
        assert!(env.step(1).unwrap().truncated);
        assert_eq!(env.step(0), Err(EnvError::NeedsReset));
        env.reset(None);
        assert_eq!(
            env.step(2),
            Err(EnvError::InvalidAction {
                action: 2,
                num_actions: 2
            })
        );
        assert!(CartPoleParams { time_limit: 0 }.check().is_err());
    }
}
