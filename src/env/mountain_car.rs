//! Mountain Car (Sutton & Barto; the RL-Glue library version, and Gymnasium's MountainCar-v0).
//!
//! State `(x, v)`, `x ∈ [−1.2, 0.6]`, `v ∈ [−0.07, 0.07]`; actions 0: reverse,
//! 1: zero, 2: forward throttle. One step is
//! `v ← clip(v + (a−1)·0.001 + cos(3x)·(−0.0025), ±0.07)`, `x ← clip(x + v, −1.2, 0.6)`,
//! and `v ← 0` if `x = −1.2` and `v < 0` (the left wall). The arithmetic follows
//! Gymnasium's `step` operation for operation, so trajectories agree bit for bit.
//!
//! Two variants ([`Variant`]): `rl-glue` (the paper's) starts motionless at
//! `x ~ U[−1.2, 0.5)`, ends at `x ≥ 0.5` with reward 0 on that step (−1 before),
//! time limit 1000; `gymnasium` starts at `x ~ U[−0.6, −0.4]`, `v = 0`, ends at
//! `x ≥ 0.5 ∧ v ≥ 0`, reward −1 on every step, time limit 200.

use super::domain::{DomainInfo, DomainParams, Goal, LoadedDomain};
use super::render::{Canvas, AGENT, GOAL, GROUND, OBSTACLE, WHITE};
use super::{Bounds, EnvError, Environment, Outcome};
use crate::params::{check_at_least, ParamError};
use crate::seed::{rng_from_seed, Rng};
use rand::Rng as _;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

pub const MIN_POSITION: f64 = -1.2;
pub const MAX_POSITION: f64 = 0.6;
pub const MAX_SPEED: f64 = 0.07;
pub const GOAL_POSITION: f64 = 0.5;
pub const FORCE: f64 = 0.001;
pub const GRAVITY: f64 = 0.0025;

/// Which version of the task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// The RL-Glue library version the paper used.
    #[default]
    RlGlue,
    /// Gymnasium's MountainCar-v0.
    Gymnasium,
}

impl Variant {
    /// The default time limit of the variant (1000 or 200).
    pub fn default_time_limit(self) -> usize {
        match self {
            Variant::RlGlue => 1000,
            Variant::Gymnasium => 200,
        }
    }
}

/// Parameters of Mountain Car (the `[domain]` table with `env = "mountain-car"`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MountainCarParams {
    /// `"rl-glue"` (default) or `"gymnasium"`.
    pub variant: Variant,
    /// Steps after which an episode is truncated; by default the variant's (1000 or 200).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_limit: Option<usize>,
}

/// Validated Mountain Car parameters.
///
/// Built only by [`MountainCarParams::check`]; the fields are read through the accessors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MountainCarConfig {
    variant: Variant,
    time_limit: usize,
}

impl MountainCarConfig {
    pub fn variant(&self) -> Variant {
        self.variant
    }

    /// Steps after which an episode is truncated (`>= 1`).
    pub fn time_limit(&self) -> usize {
        self.time_limit
    }
}

impl MountainCarParams {
    /// Validates: `time_limit ≥ 1`; fills in the variant's default limit.
    pub fn check(&self) -> Result<MountainCarConfig, ParamError> {
        let time_limit = match self.time_limit {
            Some(t) => check_at_least("time_limit", t, 1)?,
            None => self.variant.default_time_limit(),
        };
        Ok(MountainCarConfig {
            variant: self.variant,
            time_limit,
        })
    }
}

/// One step of the physics from `(x, v)` with `action` in 0..3 (no termination logic).
/// The expression order is Gymnasium's:
/// `velocity += (action - 1) * force + math.cos(3 * position) * (-gravity)`.
#[inline]
pub fn physics(x: f64, v: f64, action: usize) -> (f64, f64) {
    let mut v = v + ((action as f64 - 1.0) * FORCE + (3.0 * x).cos() * (-GRAVITY));
    v = v.clamp(-MAX_SPEED, MAX_SPEED);
    let x = (x + v).clamp(MIN_POSITION, MAX_POSITION);
    if x == MIN_POSITION && v < 0.0 {
        v = 0.0;
    }
    (x, v)
}

/// Mountain Car, three actions, 2-d continuous state.
#[derive(Debug, Clone)]
pub struct MountainCar {
    config: MountainCarConfig,
    bounds: Bounds,
    rng: Rng,
    state: [f64; 2],
    steps: usize,
    done: bool,
}

impl MountainCar {
    /// Builds the domain from parameters (validated here); its stream starts at seed 0.
    pub fn new(params: &MountainCarParams) -> Result<Self, ParamError> {
        let config = params.check()?;
        let mut env = MountainCar {
            config,
            bounds: Bounds::new(
                vec![MIN_POSITION, -MAX_SPEED],
                vec![MAX_POSITION, MAX_SPEED],
            ),
            rng: rng_from_seed(0),
            state: [0.0, 0.0],
            steps: 0,
            done: true,
        };
        env.reset(Some(0));
        Ok(env)
    }

    /// The validated configuration.
    pub fn config(&self) -> &MountainCarConfig {
        &self.config
    }

    fn is_goal(&self, x: f64, v: f64) -> bool {
        match self.config.variant {
            Variant::RlGlue => x >= GOAL_POSITION,
            Variant::Gymnasium => x >= GOAL_POSITION && v >= 0.0,
        }
    }
}

impl Environment for MountainCar {
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = rng_from_seed(seed);
        }
        let x = match self.config.variant {
            Variant::RlGlue => self.rng.gen_range(MIN_POSITION..GOAL_POSITION),
            Variant::Gymnasium => self.rng.gen_range(-0.6..=-0.4),
        };
        self.state = [x, 0.0];
        self.steps = 0;
        self.done = false;
        self.state.to_vec()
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
        let (x, v) = physics(self.state[0], self.state[1], action);
        self.state = [x, v];
        self.steps += 1;
        let terminated = self.is_goal(x, v);
        let reward = match self.config.variant {
            Variant::RlGlue if terminated => 0.0,
            _ => -1.0,
        };
        let truncated = !terminated && self.steps >= self.config.time_limit;
        self.done = terminated || truncated;
        Ok(Outcome {
            observation: self.state.to_vec(),
            reward,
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
        &self.state
    }

    /// Accepts `(x, v)` inside the bounds and not already at the goal. Makes the
    /// domain steppable again, as at the start of an episode (the step count restarts at 0).
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        if !self.bounds.contains(state) {
            return Err(EnvError::InvalidState {
                state: state.to_vec(),
                reason:
                    "a mountain-car state is [x, v] with x in [-1.2, 0.6] and v in [-0.07, 0.07]"
                        .into(),
            });
        }
        if self.is_goal(state[0], state[1]) {
            return Err(EnvError::InvalidState {
                state: state.to_vec(),
                reason: "the state is already at the goal, which is terminal".into(),
            });
        }
        self.state = [state[0], state[1]];
        self.done = false;
        self.steps = 0;
        Ok(())
    }

    fn name(&self) -> &str {
        "mountain-car"
    }
}

/// Mountain Car's facts: 2 dimensions; push left, coast, push right (arrows along
/// the position axis, coast none); rewards −1 a step, 0 on reaching the goal in
/// `rl-glue`; about 300 steps an episode (at most the time limit: 200 in `gymnasium`).
impl DomainParams for MountainCarParams {
    type Error = ParamError;

    fn info(&self) -> DomainInfo {
        let goal_reward = match self.variant {
            Variant::RlGlue => 0.0,
            Variant::Gymnasium => -1.0,
        };
        DomainInfo {
            obs_dim: 2,
            n_actions: 3,
            action_directions: Some(vec![Some([-1.0, 0.0]), None, Some([1.0, 0.0])]),
            reward_range: [-1.0, goal_reward],
            goal: Goal::Reach,
            expected_steps: 300f64.min(
                self.time_limit
                    .unwrap_or(self.variant.default_time_limit())
                    .max(1) as f64,
            ),
        }
    }

    fn load(&self, _base: Option<&Path>) -> Result<Arc<dyn LoadedDomain>, ParamError> {
        Ok(Arc::new(MountainCar::new(self)?))
    }
}

impl LoadedDomain for MountainCar {
    fn build(&self, _seed: u64) -> Box<dyn Environment> {
        Box::new(self.clone())
    }

    /// The hill, the flag at the goal and the car.
    fn frame(&self, state: &[f64], w: usize, h: usize) -> Option<Vec<u8>> {
        let mut c = Canvas::new(w, h);
        let span = MAX_POSITION - MIN_POSITION;
        // the track y = sin(3x) / 3 (Gymnasium's drawing), mapped to 10%..80% of the height
        let height_of = |pos: f64| (3.0 * pos).sin() * 0.45 + 0.55;
        let to_px = |pos: f64| (pos - MIN_POSITION) / span * w as f64;
        let to_py = |v: f64| (1.0 - (0.1 + 0.7 * v)) * h as f64;
        c.fill(|x, y| {
            let pos = MIN_POSITION + x * span;
            if (y - 0.1) / 0.7 < height_of(pos) {
                GROUND
            } else {
                WHITE
            }
        });
        // the flag at the goal
        let gx = to_px(GOAL_POSITION) as i64;
        let gy = to_py(height_of(GOAL_POSITION)) as i64;
        let pole = (h / 10).max(4) as i64;
        for dy in 0..pole {
            c.put(gx, gy - dy, OBSTACLE);
        }
        for dy in 0..pole / 3 {
            for dx in 1..=pole / 2 {
                c.put(gx + dx, gy - pole + dy, GOAL);
            }
        }
        let pos = state[0];
        c.disc(
            to_px(pos),
            to_py(height_of(pos)) - w.min(h) as f64 / 50.0,
            w.min(h) as f64 / 40.0,
            AGENT,
        );
        Some(c.into_pixels())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(variant: Variant) -> MountainCar {
        MountainCar::new(&MountainCarParams {
            variant,
            time_limit: None,
        })
        .unwrap()
    }

    fn from(env: &mut MountainCar, s: [f64; 2]) {
        env.reset(None);
        env.set_state(&s).unwrap();
    }

    #[test]
    fn hand_computed_steps() {
        let mut env = car(Variant::RlGlue);
        // From (−0.5, 0) with throttle forward: v = 0.001 − 0.0025·cos(−1.5).
        from(&mut env, [-0.5, 0.0]);
        let o = env.step(2).unwrap();
        let v = 0.001 - 0.0025 * (-1.5f64).cos();
        assert!((o.observation[1] - v).abs() < 1e-15);
        assert!((o.observation[0] - (-0.5 + v)).abs() < 1e-15);
        assert_eq!(o.reward, -1.0);
        // At the valley's bottom x = −π/6 (cos(3x) = 0) with zero throttle nothing changes
        // but position by v.
        from(&mut env, [-std::f64::consts::PI / 6.0, 0.01]);
        let o = env.step(1).unwrap();
        assert!((o.observation[1] - 0.01).abs() < 1e-15);
        assert!((o.observation[0] - (-std::f64::consts::PI / 6.0 + 0.01)).abs() < 1e-15);
        // Reverse at x = 0 (cos 0 = 1): v = 0.02 − 0.001 − 0.0025 = 0.0165.
        from(&mut env, [0.0, 0.02]);
        let o = env.step(0).unwrap();
        assert!((o.observation[1] - 0.0165).abs() < 1e-15);
        assert!((o.observation[0] - 0.0165).abs() < 1e-15);
        // The speed is clipped at ±0.07.
        from(&mut env, [-0.5, 0.0699]);
        let o = env.step(2).unwrap();
        assert_eq!(o.observation[1], 0.07);
        from(&mut env, [0.3, -0.0699]);
        let o = env.step(0).unwrap();
        assert_eq!(o.observation[1], -0.07);
    }

    #[test]
    fn left_wall_stops_the_car() {
        for variant in [Variant::RlGlue, Variant::Gymnasium] {
            let mut env = car(variant);
            from(&mut env, [-1.15, -0.07]);
            let o = env.step(0).unwrap();
            assert_eq!(o.observation, vec![-1.2, 0.0], "{variant:?}");
            assert!(!o.terminated);
            // Pushing forward from the wall: v > 0 is kept.
            from(&mut env, [-1.2, 0.0]);
            let o = env.step(2).unwrap();
            assert!(o.observation[1] > 0.0);
        }
    }

    #[test]
    fn goal_terminates_with_each_variants_reward() {
        // rl-glue: x ≥ 0.5 is enough; reward 0 on the step that reaches it.
        let mut env = car(Variant::RlGlue);
        from(&mut env, [0.49, 0.02]);
        let o = env.step(1).unwrap();
        assert!(o.observation[0] >= 0.5 && o.terminated && !o.truncated);
        assert_eq!(o.reward, 0.0);
        assert_eq!(env.step(1), Err(EnvError::NeedsReset));
        // gymnasium: same step, reward −1.
        let mut env = car(Variant::Gymnasium);
        from(&mut env, [0.49, 0.02]);
        let o = env.step(1).unwrap();
        assert!(o.terminated);
        assert_eq!(o.reward, -1.0);
        // gymnasium needs v ≥ 0 as well: x ≥ 0.5 moving left is not terminal,
        // while rl-glue ends there.
        let s = [0.55, -0.001];
        let (x, v) = physics(s[0], s[1], 0);
        assert!(x >= 0.5 && v < 0.0);
        let mut g = car(Variant::Gymnasium);
        from(&mut g, s);
        let o = g.step(0).unwrap();
        assert!(!o.terminated);
        assert_eq!(o.reward, -1.0);
        let mut r = car(Variant::RlGlue);
        r.reset(None);
        assert!(r.set_state(&s).is_err(), "x ≥ 0.5 is terminal in rl-glue");
        // Ordinary steps cost −1 in both.
        from(&mut r, [-0.5, 0.0]);
        assert_eq!(r.step(1).unwrap().reward, -1.0);
    }

    /// Gymnasium MountainCar-v0 trajectories, computed with gymnasium 1.4.0
    /// (pip-installed, `gym.make("MountainCar-v0")`, `env.reset(seed=0)`, then
    /// `env.unwrapped.state = np.array([-0.5, 0.0])`), recording `env.unwrapped.state`
    /// (float64, not the float32 observation) after step `t`, printed with `repr`.
    /// Trajectory A: actions `[2]*30 + [0]*30 + [2]*40 + [1]*20`; it terminates at
    /// step 110 (the last entry).
    const GYM_A: &[(usize, f64, f64)] = &[
        (1, -0.49917684300416926, 0.0008231569958307428),
        (2, -0.49753668667935325, 0.0016401563248160246),
        (3, -0.4950917969323474, 0.002444889747005863),
        (10, -0.4576895848965753, 0.007254692062725155),
        (20, -0.3672876486027321, 0.009535864306450342),
        (30, -0.28850218185048093, 0.005756463978899964),
        (40, -0.3729866264844017, -0.01941024708104915),
        (50, -0.652684825198082, -0.031918956380544566),
        (60, -0.9439786620122841, -0.024543353106415672),
        (70, -0.9996068476260734, 0.010115189621563332),
        (80, -0.715291605501534, 0.042041295969896635),
        (90, -0.22035854140997374, 0.05030934727985652),
        (100, 0.2114659302161751, 0.03708211601623574),
        (110, 0.5010864059540576, 0.025101614284977508),
    ];
    /// Trajectory B (same start): for t ≤ 100 push in the direction of the
    /// velocity (`2 if v >= 0 else 0`, from the state before the step), then 0;
    /// 160 steps. It hits the left wall at step 154 (x = −1.2, v zeroed).
    const GYM_B: &[(usize, f64, f64)] = &[
        (20, -0.3672876486027321, 0.009535864306450342),
        (40, -0.2705558767682139, -0.003279587377326535),
        (60, -0.7626303278137055, -0.032744643802856896),
        (80, -1.1614929282046735, -0.0064710404816384695),
        (100, -0.7639775069315924, 0.050535671171945094),
        (120, -0.035194850962330104, 0.00926382605941314),
        (140, -0.5428114509311026, -0.050127986319479),
        (152, -1.1213270922835359, -0.04177054555496584),
        (153, -1.1616592043448217, -0.040332112061285876),
        (154, -1.2, 0.0),
        (155, -1.1987581039591646, 0.0012418960408353682),
        (156, -1.196270205713714, 0.002487898245450696),
        (157, -1.192528173202872, 0.0037420325108419024),
        (160, -1.173639613080305, 0.007590501899632274),
    ];

    fn check_against(states: &[(f64, f64)], reference: &[(usize, f64, f64)]) {
        for &(t, x, v) in reference {
            let (ox, ov) = states[t - 1];
            assert!(
                (ox - x).abs() <= 1e-12 && (ov - v).abs() <= 1e-12,
                "step {t}: ours ({ox:?}, {ov:?}), gymnasium ({x:?}, {v:?})"
            );
        }
    }

    #[test]
    fn gymnasium_trajectories_match() {
        // A: a fixed action sequence, ending at the goal on step 110.
        let mut env = MountainCar::new(&MountainCarParams {
            variant: Variant::Gymnasium,
            time_limit: Some(1000),
        })
        .unwrap();
        from(&mut env, [-0.5, 0.0]);
        let actions: Vec<usize> = [vec![2; 30], vec![0; 30], vec![2; 40], vec![1; 20]].concat();
        let mut states = Vec::new();
        let mut end = None;
        for (t, &a) in actions.iter().enumerate() {
            let o = env.step(a).unwrap();
            assert_eq!(o.reward, -1.0);
            states.push((o.observation[0], o.observation[1]));
            if o.terminated {
                end = Some(t + 1);
                break;
            }
        }
        assert_eq!(end, Some(110));
        check_against(&states, GYM_A);
        // B: through the left wall.
        from(&mut env, [-0.5, 0.0]);
        let mut states = Vec::new();
        for t in 1..=160 {
            let a = if t <= 100 {
                if env.state()[1] >= 0.0 {
                    2
                } else {
                    0
                }
            } else {
                0
            };
            let o = env.step(a).unwrap();
            assert!(!o.terminated && !o.truncated);
            states.push((o.observation[0], o.observation[1]));
        }
        check_against(&states, GYM_B);
        assert_eq!(states[153], (-1.2, 0.0));
    }

    /// Steps to the goal from (−0.5, 0) pushing in the direction of the velocity
    /// (forward when v = 0); docs/domains.md gives about 124, and Gymnasium 1.4.0 takes
    /// exactly 124 (same script as above, `a = 2 if v >= 0 else 0`).
    #[test]
    fn velocity_policy_reaches_goal_in_about_124_steps() {
        for variant in [Variant::RlGlue, Variant::Gymnasium] {
            let mut env = car(variant);
            from(&mut env, [-0.5, 0.0]);
            let mut steps = 0;
            loop {
                let a = if env.state()[1] >= 0.0 { 2 } else { 0 };
                let o = env.step(a).unwrap();
                steps += 1;
                if o.terminated || o.truncated {
                    assert!(o.terminated);
                    break;
                }
            }
            assert_eq!(steps, 124, "{variant:?}");
        }
    }

    #[test]
    fn starts_follow_the_variant() {
        let mut env = car(Variant::RlGlue);
        let mut lo: f64 = 1.0;
        let mut hi: f64 = -2.0;
        for i in 0..5000 {
            let s = env.reset(if i == 0 { Some(11) } else { None });
            assert_eq!(s[1], 0.0);
            assert!((-1.2..0.5).contains(&s[0]));
            lo = lo.min(s[0]);
            hi = hi.max(s[0]);
        }
        assert!(
            lo < -1.15 && hi > 0.45,
            "rl-glue starts span [-1.2, 0.5): {lo} {hi}"
        );
        let mut env = car(Variant::Gymnasium);
        let (mut lo, mut hi) = (1.0f64, -2.0f64);
        for _ in 0..5000 {
            let s = env.reset(None);
            assert_eq!(s[1], 0.0);
            assert!((-0.6..=-0.4).contains(&s[0]));
            lo = lo.min(s[0]);
            hi = hi.max(s[0]);
        }
        assert!(lo < -0.59 && hi > -0.41);
        // Same seed, same start.
        let a = car(Variant::RlGlue).reset(Some(5));
        assert_eq!(car(Variant::RlGlue).reset(Some(5)), a);
    }

    #[test]
    fn time_limits_and_params() {
        assert_eq!(car(Variant::RlGlue).time_limit(), Some(1000));
        assert_eq!(car(Variant::Gymnasium).time_limit(), Some(200));
        let mut env = car(Variant::Gymnasium);
        env.reset(Some(1));
        let mut n = 0;
        loop {
            let o = env.step(1).unwrap();
            n += 1;
            if o.truncated {
                assert!(!o.terminated);
                break;
            }
        }
        assert_eq!(n, 200);
        let e = MountainCar::new(&MountainCarParams {
            variant: Variant::RlGlue,
            time_limit: Some(0),
        })
        .unwrap_err();
        assert_eq!(e.field, "time_limit");
        let mut env = car(Variant::RlGlue);
        assert!(env.set_state(&[-1.3, 0.0]).is_err());
        assert!(env.set_state(&[0.0, 0.08]).is_err());
        assert!(matches!(
            env.step(3),
            Err(EnvError::InvalidAction {
                action: 3,
                num_actions: 3
            })
        ));
    }
}
