//! Acrobot (Sutton 1996; Sutton & Barto's book dynamics), as Gymnasium's Acrobot-v1.
//!
//! Two links hang from a pivot; the torque `−1, 0, +1` (actions 0, 1, 2) acts at the
//! joint between them. The physical state is `(θ₁, θ₂, θ̇₁, θ̇₂)`; the observation is
//! Gymnasium's six numbers `(cos θ₁, sin θ₁, cos θ₂, sin θ₂, θ̇₁, θ̇₂)`. One step
//! integrates the book's equations of motion over `dt = 0.2` s by one fourth-order
//! Runge–Kutta step, wraps the angles into `[−π, π]` and clips the velocities to
//! `±4π`, `±9π`. The episode ends when the tip is more than one link above the pivot
//! (`−cos θ₁ − cos(θ₁ + θ₂) > 1`), reward −1 per step and 0 on that step; the time
//! limit is 500 steps. The arithmetic follows Gymnasium's `step`, `_dsdt` and `rk4`
//! operation for operation, so trajectories from the same state agree bit for bit.
//!
//! Starts are `U[−0.1, 0.1]⁴` rounded to `f32` (as Gymnasium's are), drawn from
//! emrl's stream: the same seed does not give Gymnasium's start.

use super::domain::{DomainInfo, DomainParams, Goal, LoadedDomain};
use super::render::{Canvas, AGENT, GOAL, OBSTACLE};
use super::{Bounds, EnvError, Environment, Outcome};
use crate::params::{check_at_least, ParamError};
use crate::seed::{rng_from_seed, Rng};
use rand::Rng as _;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::Path;
use std::sync::Arc;

/// Integration time step (s).
pub const DT: f64 = 0.2;
/// Velocity limits of the two joints (rad/s).
pub const MAX_VEL_1: f64 = 4.0 * PI;
pub const MAX_VEL_2: f64 = 9.0 * PI;
/// The torque of each action.
pub const TORQUES: [f64; 3] = [-1.0, 0.0, 1.0];
const LINK_LENGTH_1: f64 = 1.0;
const LINK_MASS_1: f64 = 1.0;
const LINK_MASS_2: f64 = 1.0;
const LINK_COM_POS_1: f64 = 0.5;
const LINK_COM_POS_2: f64 = 0.5;
const LINK_MOI: f64 = 1.0;
const G: f64 = 9.8;

/// Parameters of Acrobot (the `[domain]` table with `env = "acrobot"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AcrobotParams {
    /// Steps after which an episode is truncated, default 500 (Acrobot-v1's).
    pub time_limit: usize,
}

impl Default for AcrobotParams {
    fn default() -> Self {
        AcrobotParams { time_limit: 500 }
    }
}

impl AcrobotParams {
    /// Validates: `time_limit ≥ 1`.
    pub fn check(&self) -> Result<AcrobotParams, ParamError> {
        check_at_least("time_limit", self.time_limit, 1)?;
        Ok(self.clone())
    }
}

/// `x**2` as Python computes it for a float: the C library's `pow(x, 2)`, which is
/// not always `x · x` (it differs in the last bit for about 1 value in 1 200 here).
/// The exponent is hidden from the optimiser, which would otherwise turn the call
/// into `x · x`.
#[inline]
fn py_square(x: f64) -> f64 {
    x.powf(std::hint::black_box(2.0))
}

/// The book's equations of motion (Gymnasium's `_dsdt` with `book_or_nips = "book"`):
/// the derivative of `(θ₁, θ₂, θ̇₁, θ̇₂)` under torque `a`. The expression order is
/// Gymnasium's, term for term.
#[inline]
fn dsdt(s: &[f64; 4], a: f64) -> [f64; 4] {
    let (m1, m2, l1, lc1, lc2) = (
        LINK_MASS_1,
        LINK_MASS_2,
        LINK_LENGTH_1,
        LINK_COM_POS_1,
        LINK_COM_POS_2,
    );
    let (i1, i2) = (LINK_MOI, LINK_MOI);
    let [theta1, theta2, dtheta1, dtheta2] = *s;
    let d1 =
        m1 * (lc1 * lc1) + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * theta2.cos()) + i1 + i2;
    let d2 = m2 * (lc2 * lc2 + l1 * lc2 * theta2.cos()) + i2;
    let phi2 = m2 * lc2 * G * (theta1 + theta2 - PI / 2.0).cos();
    let phi1 = -m2 * l1 * lc2 * py_square(dtheta2) * theta2.sin()
        - 2.0 * m2 * l1 * lc2 * dtheta2 * dtheta1 * theta2.sin()
        + (m1 * lc1 + m2 * l1) * G * (theta1 - PI / 2.0).cos()
        + phi2;
    let ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * py_square(dtheta1) * theta2.sin() - phi2)
        / (m2 * (lc2 * lc2) + i2 - py_square(d2) / d1);
    let ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
    [dtheta1, dtheta2, ddtheta1, ddtheta2]
}

/// Gymnasium's `wrap`: `x` shifted by whole turns into `[m, M]`.
fn wrap(mut x: f64, m: f64, big_m: f64) -> f64 {
    let diff = big_m - m;
    while x > big_m {
        x -= diff;
    }
    while x < m {
        x += diff;
    }
    x
}

/// One step of the physics from `s` under `torque` (no termination logic): one RK4
/// step over `[0, DT]` (Gymnasium's `rk4` with `t = [0, dt]`), then the angles
/// wrapped and the velocities clipped.
pub fn physics(s: &[f64; 4], torque: f64) -> [f64; 4] {
    let dt = DT;
    let dt2 = dt / 2.0;
    let add = |y: &[f64; 4], h: f64, k: &[f64; 4]| -> [f64; 4] {
        std::array::from_fn(|i| y[i] + h * k[i])
    };
    let k1 = dsdt(s, torque);
    let k2 = dsdt(&add(s, dt2, &k1), torque);
    let k3 = dsdt(&add(s, dt2, &k2), torque);
    let k4 = dsdt(&add(s, dt, &k3), torque);
    let mut ns: [f64; 4] =
        std::array::from_fn(|i| s[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
    ns[0] = wrap(ns[0], -PI, PI);
    ns[1] = wrap(ns[1], -PI, PI);
    ns[2] = bound(ns[2], -MAX_VEL_1, MAX_VEL_1);
    ns[3] = bound(ns[3], -MAX_VEL_2, MAX_VEL_2);
    ns
}

/// Gymnasium's `bound`: `min(max(x, m), M)`.
fn bound(x: f64, m: f64, big_m: f64) -> f64 {
    let x = if m > x { m } else { x };
    if big_m < x {
        big_m
    } else {
        x
    }
}

/// Whether the tip is more than one link length above the pivot.
fn is_terminal(s: &[f64; 4]) -> bool {
    -s[0].cos() - (s[1] + s[0]).cos() > 1.0
}

/// The observation of a physical state.
fn observe(s: &[f64; 4]) -> [f64; 6] {
    [s[0].cos(), s[0].sin(), s[1].cos(), s[1].sin(), s[2], s[3]]
}

/// Acrobot, three actions, 6-d observation.
#[derive(Debug, Clone)]
pub struct Acrobot {
    config: AcrobotParams,
    bounds: Bounds,
    rng: Rng,
    physical: [f64; 4],
    observation: [f64; 6],
    steps: usize,
    done: bool,
}

impl Acrobot {
    /// Builds the domain from parameters (validated here); its stream starts at seed 0.
    pub fn new(params: &AcrobotParams) -> Result<Self, ParamError> {
        let config = params.check()?;
        let mut env = Acrobot {
            config,
            bounds: Bounds::new(
                vec![-1.0, -1.0, -1.0, -1.0, -MAX_VEL_1, -MAX_VEL_2],
                vec![1.0, 1.0, 1.0, 1.0, MAX_VEL_1, MAX_VEL_2],
            ),
            rng: rng_from_seed(0),
            physical: [0.0; 4],
            observation: observe(&[0.0; 4]),
            steps: 0,
            done: true,
        };
        env.reset(Some(0));
        Ok(env)
    }

    /// The physical state `(θ₁, θ₂, θ̇₁, θ̇₂)` (Gymnasium's `env.unwrapped.state`).
    pub fn physical_state(&self) -> [f64; 4] {
        self.physical
    }

    fn set_physical(&mut self, s: [f64; 4]) {
        self.physical = s;
        self.observation = observe(&s);
    }
}

impl Environment for Acrobot {
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = rng_from_seed(seed);
        }
        // Gymnasium draws the start in float64 and stores it as float32.
        let s = std::array::from_fn(|_| self.rng.gen_range(-0.1..0.1f64) as f32 as f64);
        self.set_physical(s);
        self.steps = 0;
        self.done = false;
        self.observation.to_vec()
    }

    fn step(&mut self, action: usize) -> Result<Outcome, EnvError> {
        if action >= 3 {
            return Err(EnvError::InvalidAction {
                action,
                num_actions: 3,
            });
        }
        if self.done {
            return Err(EnvError::NeedsReset);
        }
        let ns = physics(&self.physical, TORQUES[action]);
        self.set_physical(ns);
        self.steps += 1;
        let terminated = is_terminal(&ns);
        let truncated = !terminated && self.steps >= self.config.time_limit;
        self.done = terminated || truncated;
        Ok(Outcome {
            observation: self.observation.to_vec(),
            reward: if terminated { 0.0 } else { -1.0 },
            terminated,
            truncated,
            success: terminated,
        })
    }

    fn num_actions(&self) -> usize {
        3
    }

    fn bounds(&self) -> &Bounds {
        &self.bounds
    }

    fn time_limit(&self) -> Option<usize> {
        Some(self.config.time_limit)
    }

    fn state(&self) -> &[f64] {
        &self.observation
    }

    /// Accepts the physical state `(θ₁, θ₂, θ̇₁, θ̇₂)` (4 numbers, Gymnasium's
    /// `env.unwrapped.state`: exact) or an observation (6 numbers: the angles are
    /// recovered by `atan2`, to rounding), with the velocities inside their limits and
    /// the tip not already above the line. The step count restarts at 0.
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        let invalid = |reason: String| EnvError::InvalidState {
            state: state.to_vec(),
            reason,
        };
        let s = match state.len() {
            4 => [state[0], state[1], state[2], state[3]],
            6 => [
                state[1].atan2(state[0]),
                state[3].atan2(state[2]),
                state[4],
                state[5],
            ],
            n => {
                return Err(invalid(format!(
                    "an acrobot state is [θ1, θ2, dθ1, dθ2] or the observation \
                     [cos θ1, sin θ1, cos θ2, sin θ2, dθ1, dθ2]; found {n} numbers"
                )))
            }
        };
        if !s.iter().all(|x| x.is_finite()) || s[2].abs() > MAX_VEL_1 || s[3].abs() > MAX_VEL_2 {
            return Err(invalid(
                "the numbers must be finite, with |dθ1| <= 4π and |dθ2| <= 9π".into(),
            ));
        }
        if is_terminal(&s) {
            return Err(invalid(
                "the tip is already above the line, which is terminal".into(),
            ));
        }
        self.set_physical(s);
        self.done = false;
        self.steps = 0;
        Ok(())
    }

    fn name(&self) -> &str {
        "acrobot"
    }
}

/// Acrobot's facts: 6 dimensions, 3 torques (no arrows in the plane), rewards −1 a
/// step and 0 on reaching the line; a random policy rarely swings up within 500
/// steps, a learned one in about 100: 250 expected.
impl DomainParams for AcrobotParams {
    type Error = ParamError;

    fn info(&self) -> DomainInfo {
        DomainInfo {
            obs_dim: 6,
            n_actions: 3,
            action_directions: None,
            reward_range: [-1.0, 0.0],
            goal: Goal::Reach,
            expected_steps: 250f64.min(self.time_limit.max(1) as f64),
        }
    }

    fn load(&self, _base: Option<&Path>) -> Result<Arc<dyn LoadedDomain>, ParamError> {
        Ok(Arc::new(Acrobot::new(self)?))
    }
}

impl LoadedDomain for Acrobot {
    fn build(&self, _seed: u64) -> Box<dyn Environment> {
        Box::new(self.clone())
    }

    /// The two links from the pivot, and the line the tip must pass.
    fn frame(&self, state: &[f64], w: usize, h: usize) -> Option<Vec<u8>> {
        if state.len() != 6 {
            return None;
        }
        let mut c = Canvas::new(w, h);
        let scale = w.min(h) as f64 / 4.4;
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        // the line one link above the pivot
        for x in 0..w as i64 {
            c.put(x, (cy - scale) as i64, GOAL);
        }
        // sin θ is along x, −cos θ along y (θ = 0 hangs down); y grows downwards
        let (c1, s1, c2, s2) = (state[0], state[1], state[2], state[3]);
        let (c12, s12) = (c1 * c2 - s1 * s2, s1 * c2 + c1 * s2);
        let p1 = (cx + scale * s1, cy + scale * c1);
        let p2 = (p1.0 + scale * s12, p1.1 + scale * c12);
        let r = (w.min(h) as f64 / 60.0).max(1.0);
        c.segment((cx, cy), p1, r, OBSTACLE);
        c.segment(p1, p2, r, OBSTACLE);
        c.disc(p2.0, p2.1, 2.0 * r, AGENT);
        Some(c.into_pixels())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn acrobot() -> Acrobot {
        Acrobot::new(&AcrobotParams::default()).unwrap()
    }

    #[test]
    fn hanging_at_rest_stays_at_rest_without_torque() {
        // At rest only to rounding: cos(0 − π/2) is 6e-17, not 0 (in Gymnasium too).
        let mut env = acrobot();
        env.set_state(&[0.0, 0.0, 0.0, 0.0]).unwrap();
        let o = env.step(1).unwrap();
        let rest = [1.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        assert!(
            o.observation
                .iter()
                .zip(rest)
                .all(|(x, r)| (x - r).abs() < 1e-15),
            "{:?}",
            o.observation
        );
        assert_eq!((o.reward, o.terminated, o.truncated), (-1.0, false, false));
    }

    #[test]
    fn torque_turns_the_joints_opposite_ways() {
        // +1 at the joint accelerates link 2 forwards and link 1 backwards.
        let mut env = acrobot();
        env.set_state(&[0.0, 0.0, 0.0, 0.0]).unwrap();
        env.step(2).unwrap();
        let [_, _, d1, d2] = env.physical_state();
        assert!(d2 > 0.0 && d1 < 0.0, "{d1} {d2}");
    }

    #[test]
    fn wrap_and_bound_follow_gymnasium() {
        assert_eq!(wrap(PI + 0.5, -PI, PI), PI + 0.5 - 2.0 * PI);
        assert_eq!(wrap(-PI - 0.5, -PI, PI), -PI - 0.5 + 2.0 * PI);
        assert_eq!(wrap(PI, -PI, PI), PI);
        assert_eq!(bound(50.0, -MAX_VEL_1, MAX_VEL_1), MAX_VEL_1);
        assert_eq!(bound(-50.0, -MAX_VEL_2, MAX_VEL_2), -MAX_VEL_2);
        assert_eq!(bound(0.5, -1.0, 1.0), 0.5);
    }

    #[test]
    fn upright_is_terminal_and_refused_as_a_start() {
        let mut env = acrobot();
        let e = env.set_state(&[PI, 0.0, 0.0, 0.0]).unwrap_err();
        assert!(e.to_string().contains("terminal"), "{e}");
        let e = env.set_state(&[0.0, 0.0, 20.0, 0.0]).unwrap_err();
        assert!(e.to_string().contains("4π"), "{e}");
        let e = env.set_state(&[0.0, 0.0, 0.0]).unwrap_err();
        assert!(e.to_string().contains("found 3 numbers"), "{e}");
        // An observation is accepted too, its angles recovered.
        env.set_state(&[0.0, 1.0, 1.0, 0.0, 0.5, -0.5]).unwrap();
        let s = env.physical_state();
        assert!((s[0] - PI / 2.0).abs() < 1e-15 && s[1] == 0.0, "{s:?}");
    }

    #[test]
    fn starts_are_small_float32_angles_and_the_limit_truncates() {
        let mut env = Acrobot::new(&AcrobotParams { time_limit: 3 }).unwrap();
        for seed in 0..20 {
            let o = env.reset(Some(seed));
            let s = env.physical_state();
            assert!(s.iter().all(|x| x.abs() <= 0.1 && (*x as f32 as f64) == *x));
            assert_eq!(o, observe(&s).to_vec());
        }
        env.reset(Some(1));
        let flags: Vec<_> = (0..3).map(|_| env.step(1).unwrap().truncated).collect();
        assert_eq!(flags, [false, false, true]);
        assert_eq!(env.step(1), Err(EnvError::NeedsReset));
        assert_eq!(
            env.step(3),
            Err(EnvError::InvalidAction {
                action: 3,
                num_actions: 3
            })
        );
        assert!(AcrobotParams { time_limit: 0 }.check().is_err());
    }
}
