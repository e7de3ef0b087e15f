//! `robot-nav`: a disc robot navigating an occupancy-grid map to a target
//! rectangle (paper Section IV-B, worlds S1 and S2; the Pioneer robot in
//! MobileSim, reproduced as the paper states the task).
//!
//! * State `(x, y)` in metres. 8 actions, the compass directions
//!   `N, NE, E, SE, S, SW, W, NW` (actions 0..8 in that order); each moves the
//!   robot 1 m (diagonals too). Optional actuation noise: the length is
//!   `max(0, 1 + N(0, length_noise²))` and the heading is the action's plus
//!   `N(0, heading_noise²)` radians (off by default).
//! * Reward −1 per step. A move whose swept disc touches an obstacle cell or the
//!   map's edge ([`collision::sweep_hits`], exact) ends the episode with −100 and
//!   **the robot stays where it was** (the observation is the move's start). A
//!   move whose **end point** lies in the (closed) target rectangle ends it with
//!   −1 and the observation is that end point; crossing the target mid-move
//!   does not count (the robot stops only at the end of a move). A hit takes
//!   precedence over reaching the target. After `time_limit` (100) steps
//!   without either, the episode is truncated (`truncated` is false on a step
//!   that terminates).
//! * Start: uniform over the positions where the disc fits (no obstacle cell or
//!   map edge within the radius) outside the target: a uniform free cell, a
//!   uniform point in it, rejected until valid.
//! * Maps: [`map`] (ROS map_server format; PGM images read by [`pgm`], PNG with
//!   the `png` feature); `s1` and `s2` are built in.
//!
//! Each environment owns its ChaCha8 stream ([`crate::seed::Rng`]).

pub mod collision;
pub mod map;
pub mod pgm;

use std::f64::consts::FRAC_1_SQRT_2;
use std::path::Path;
use std::sync::Arc;

use rand::Rng as _;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::env::domain::{DomainInfo, DomainParams, Goal, InputFile, LoadedDomain, MapRaster};
use crate::env::render::{Canvas, AGENT, GOAL, OBSTACLE, WHITE};
use crate::env::{Bounds, EnvError, Environment, Outcome};
use crate::params::{check_at_least, check_non_negative, ParamError};
use crate::seed::{rng_from_seed, Rng};

pub use map::{load_map, resolve_map, Map, MapError, MapMode, OccupancyGrid, Rect, BUILTIN_MAPS};

/// The action names, in action order.
pub const ACTION_NAMES: [&str; 8] = ["N", "NE", "E", "SE", "S", "SW", "W", "NW"];

/// Unit move of each action (exact, so noiseless moves are reproducible to the bit).
const DIRECTIONS: [[f64; 2]; 8] = [
    [0.0, 1.0],
    [FRAC_1_SQRT_2, FRAC_1_SQRT_2],
    [1.0, 0.0],
    [FRAC_1_SQRT_2, -FRAC_1_SQRT_2],
    [0.0, -1.0],
    [-FRAC_1_SQRT_2, -FRAC_1_SQRT_2],
    [-1.0, 0.0],
    [-FRAC_1_SQRT_2, FRAC_1_SQRT_2],
];

/// Heading of action `a` in radians (E = 0, counter-clockwise).
pub fn action_heading(a: usize) -> f64 {
    std::f64::consts::FRAC_PI_2 - a as f64 * std::f64::consts::FRAC_PI_4
}

/// Reward of every step that does not hit.
pub const STEP_REWARD: f64 = -1.0;
/// Reward of a step that hits an obstacle or the map's edge.
pub const HIT_REWARD: f64 = -100.0;
/// Length of a move in metres.
pub const STEP_LENGTH: f64 = 1.0;

/// Parameters of `robot-nav` (what a TOML file or `--set` holds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotNavParams {
    /// `s1`, `s2` (built in), or the path of a map YAML file.
    pub map: String,
    /// `[xmin, ymin, xmax, ymax]` in metres; overrides the map's `target` key.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target: Option<[f64; 4]>,
    /// Robot radius in metres.
    pub radius: f64,
    /// Standard deviation of the move's length in metres (0 = noiseless).
    pub length_noise: f64,
    /// Standard deviation of the move's heading in radians (0 = noiseless).
    pub heading_noise: f64,
    /// Steps after which an episode is truncated.
    pub time_limit: usize,
}

impl Default for RobotNavParams {
    fn default() -> Self {
        RobotNavParams {
            map: "s1".into(),
            target: None,
            radius: 0.2,
            length_noise: 0.0,
            heading_noise: 0.0,
            time_limit: 100,
        }
    }
}

/// Errors of `robot-nav` configuration.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RobotNavError {
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error(transparent)]
    Map(#[from] MapError),
}

impl RobotNavParams {
    /// Validates the parameters and loads the map (a relative path is relative
    /// to the working directory).
    pub fn check(&self) -> Result<RobotNavConfig, RobotNavError> {
        self.check_relative_to(None)
    }

    /// As [`check`](Self::check), a relative map path being relative to `base`
    /// (e.g. the folder of the experiment file).
    pub fn check_relative_to(&self, base: Option<&Path>) -> Result<RobotNavConfig, RobotNavError> {
        check_non_negative("radius", self.radius)?;
        check_non_negative("length_noise", self.length_noise)?;
        check_non_negative("heading_noise", self.heading_noise)?;
        check_at_least("time_limit", self.time_limit, 1)?;
        if self.map.trim().is_empty() {
            return Err(ParamError::new(
                "map",
                "an empty string",
                "s1, s2 or the path of a map YAML file",
            )
            .into());
        }
        let map = resolve_map(&self.map, base)?;
        let grid = &map.grid;
        let extent = grid.extent();
        let radius = self.radius;

        // Where the robot fits: every free cell may hold a valid position (the
        // start sampler draws from them); the valid cell centres show that the
        // robot fits at all, and are a fallback should rejection sampling fail.
        let mut free_cells = Vec::new();
        let mut valid_centres = Vec::new();
        for iy in 0..grid.height() {
            for ix in 0..grid.width() {
                if grid.is_occupied(ix, iy) {
                    continue;
                }
                free_cells.push((ix as u32, iy as u32));
                let c = grid.cell_rect(ix, iy);
                let (x, y) = ((c.xmin + c.xmax) / 2.0, (c.ymin + c.ymax) / 2.0);
                if !collision::sweep_hits(grid, [x, y], [x, y], radius) {
                    valid_centres.push([x, y]);
                }
            }
        }
        if valid_centres.is_empty() {
            return Err(ParamError::new(
                "radius",
                radius,
                format!(
                    "a radius for which the robot fits somewhere on map {}",
                    map.source
                ),
            )
            .into());
        }

        // The target: the parameter overrides the map's key.
        let (target, from_param) = match (self.target, map.target) {
            (Some(t), _) => (Rect::from_array(t), true),
            (None, Some(t)) => (t, false),
            (None, None) => {
                return Err(ParamError::new(
                    "target",
                    format!("none (map {} has no `target` key)", map.source),
                    "[xmin, ymin, xmax, ymax] in metres, in the parameters or the map YAML",
                )
                .into())
            }
        };
        let target_err = |found: String, allowed: String| -> RobotNavError {
            if from_param {
                ParamError::new("target", found, allowed).into()
            } else {
                MapError::Field {
                    file: map.source.clone(),
                    field: "target".into(),
                    found,
                    allowed,
                }
                .into()
            }
        };
        if !target.is_proper() {
            return Err(target_err(
                format!("{:?}", target.to_array()),
                "finite [xmin, ymin, xmax, ymax] with xmin < xmax, ymin < ymax".into(),
            ));
        }
        if !extent.contains_rect(&target) {
            return Err(target_err(
                format!("{:?} (off the map)", target.to_array()),
                format!(
                    "a rectangle inside the map's extent {:?}",
                    extent.to_array()
                ),
            ));
        }
        // Somewhere in the target the robot must fit, or the target lies in an
        // obstacle (probed on a lattice of a quarter cell).
        let step = grid.resolution() / 4.0;
        // (The target lies in the map, so at most 4 probes per cell; the cap
        // only guards against rounding.)
        let nx = ((target.xmax - target.xmin) / step)
            .ceil()
            .min(4.0 * grid.width() as f64 + 4.0) as usize;
        let ny = ((target.ymax - target.ymin) / step)
            .ceil()
            .min(4.0 * grid.height() as f64 + 4.0) as usize;
        let fits_in_target = (0..=ny).any(|j| {
            (0..=nx).any(|i| {
                let x = (target.xmin + i as f64 * step).min(target.xmax);
                let y = (target.ymin + j as f64 * step).min(target.ymax);
                !collision::sweep_hits(grid, [x, y], [x, y], radius)
            })
        });
        if !fits_in_target {
            return Err(target_err(
                format!("{:?} (inside an obstacle)", target.to_array()),
                format!("a rectangle with room for the robot (radius {radius} m) away from obstacles and the map's edge"),
            ));
        }
        valid_centres.retain(|&[x, y]| !target.contains(x, y));
        if valid_centres.is_empty() {
            return Err(target_err(
                format!(
                    "{:?} (covers every position where the robot fits)",
                    target.to_array()
                ),
                "a rectangle that leaves room for starts outside it".into(),
            ));
        }
        let bounds = Bounds::new(
            vec![extent.xmin, extent.ymin],
            vec![extent.xmax, extent.ymax],
        );
        Ok(RobotNavConfig {
            inner: Arc::new(ConfigInner {
                map,
                target,
                radius,
                length_noise: self.length_noise,
                heading_noise: self.heading_noise,
                time_limit: self.time_limit,
                bounds,
                free_cells,
                valid_centres,
            }),
        })
    }

    /// Validates and builds an environment whose stream is seeded with `seed`.
    pub fn build(&self, seed: u64) -> Result<RobotNav, RobotNavError> {
        Ok(RobotNav::new(self.check()?, seed))
    }
}

/// Robot navigation's facts: 2 dimensions, the 8 compass moves, rewards −1 a step and
/// −100 on a hit; about 40 steps an episode.
impl DomainParams for RobotNavParams {
    type Error = RobotNavError;

    fn info(&self) -> DomainInfo {
        DomainInfo {
            obs_dim: 2,
            n_actions: ACTION_NAMES.len(),
            action_directions: Some(
                (0..ACTION_NAMES.len())
                    .map(|a| Some([action_heading(a).cos(), action_heading(a).sin()]))
                    .collect(),
            ),
            reward_range: [HIT_REWARD, STEP_REWARD],
            goal: Goal::Reach,
            expected_steps: 40f64.min(self.time_limit.max(1) as f64),
        }
    }

    /// A map file's path made absolute (a built-in map's name is kept).
    fn make_paths_absolute(&mut self) {
        if BUILTIN_MAPS.contains(&self.map.as_str()) || self.map.trim().is_empty() {
            return;
        }
        if let Some(abs) = std::path::absolute(&self.map)
            .ok()
            .and_then(|p| p.to_str().map(str::to_owned))
        {
            self.map = abs;
        }
    }

    fn load(&self, base: Option<&Path>) -> Result<Arc<dyn LoadedDomain>, RobotNavError> {
        Ok(Arc::new(self.check_relative_to(base)?))
    }
}

/// The loaded map builds the environments: each one's stream starts at its seed.
impl LoadedDomain for RobotNavConfig {
    fn build(&self, seed: u64) -> Box<dyn Environment> {
        Box::new(RobotNav::new(self.clone(), seed))
    }

    /// The occupancy grid over the map's extent, and the target.
    fn map_raster(&self) -> Option<MapRaster> {
        let g = self.grid();
        let ext = g.extent();
        let blocked = (0..g.height())
            .map(|iy| (0..g.width()).map(|ix| g.is_occupied(ix, iy)).collect())
            .collect();
        Some(MapRaster {
            bounds: Bounds::new(vec![ext.xmin, ext.ymin], vec![ext.xmax, ext.ymax]),
            blocked,
            target: Some(self.target().to_array()),
        })
    }

    fn inputs(&self) -> Vec<(&'static str, String)> {
        vec![("map", self.map().digest.clone())]
    }

    fn input_files(&self) -> Vec<InputFile> {
        self.map().files.clone()
    }

    /// The map's obstacles, the target and the robot's disc.
    fn frame(&self, state: &[f64], w: usize, h: usize) -> Option<Vec<u8>> {
        let mut c = Canvas::new(w, h);
        let ext = self.map_bounds();
        let (ew, eh) = (ext.xmax - ext.xmin, ext.ymax - ext.ymin);
        let grid = self.grid();
        let target = self.target();
        c.fill(|x, y| {
            let (mx, my) = (ext.xmin + x * ew, ext.ymin + y * eh);
            match grid.cell_of(mx, my) {
                Some((ix, iy)) if grid.is_occupied(ix, iy) => OBSTACLE,
                None => OBSTACLE,
                _ if target.contains(mx, my) => GOAL,
                _ => WHITE,
            }
        });
        let (x, y) = (state[0], state[1]);
        let r = self.radius() / ew * w as f64;
        c.disc(
            (x - ext.xmin) / ew * w as f64,
            (1.0 - (y - ext.ymin) / eh) * h as f64,
            r,
            AGENT,
        );
        Some(c.into_pixels())
    }
}

#[derive(Debug)]
struct ConfigInner {
    map: Map,
    target: Rect,
    radius: f64,
    length_noise: f64,
    heading_noise: f64,
    time_limit: usize,
    bounds: Bounds,
    free_cells: Vec<(u32, u32)>,
    valid_centres: Vec<[f64; 2]>,
}

/// A checked `robot-nav` configuration (the map is shared, cloning is cheap).
#[derive(Debug, Clone)]
pub struct RobotNavConfig {
    inner: Arc<ConfigInner>,
}

impl RobotNavConfig {
    /// The loaded map.
    pub fn map(&self) -> &Map {
        &self.inner.map
    }
    /// The occupancy grid.
    pub fn grid(&self) -> &OccupancyGrid {
        &self.inner.map.grid
    }
    /// The target rectangle in effect.
    pub fn target(&self) -> Rect {
        self.inner.target
    }
    /// Robot radius in metres.
    pub fn radius(&self) -> f64 {
        self.inner.radius
    }
    /// `(length_noise, heading_noise)`.
    pub fn noise(&self) -> (f64, f64) {
        (self.inner.length_noise, self.inner.heading_noise)
    }
    /// Steps after which an episode is truncated.
    pub fn time_limit(&self) -> usize {
        self.inner.time_limit
    }
    /// The map's extent in metres.
    pub fn map_bounds(&self) -> Rect {
        self.grid().extent()
    }
    /// Whether the robot fits at `(x, y)` (no obstacle or map edge within its radius).
    pub fn fits(&self, x: f64, y: f64) -> bool {
        !collision::sweep_hits(self.grid(), [x, y], [x, y], self.inner.radius)
    }
    /// Whether the robot's disc swept from `a` to `b` touches an obstacle or the edge.
    pub fn move_hits(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        collision::sweep_hits(self.grid(), a, b, self.inner.radius)
    }
    /// A valid start (uniform over the positions where the robot fits, outside the target).
    pub fn sample_start(&self, rng: &mut Rng) -> [f64; 2] {
        let c = &*self.inner;
        let res = c.map.grid.resolution();
        let [ox, oy] = c.map.grid.origin();
        for _ in 0..1_000_000 {
            let (ix, iy) = c.free_cells[rng.gen_range(0..c.free_cells.len())];
            let x = ox + (f64::from(ix) + rng.gen::<f64>()) * res;
            let y = oy + (f64::from(iy) + rng.gen::<f64>()) * res;
            if self.fits(x, y) && !c.target.contains(x, y) {
                return [x, y];
            }
        }
        c.valid_centres[rng.gen_range(0..c.valid_centres.len())]
    }
}

/// The `robot-nav` environment.
#[derive(Debug, Clone)]
pub struct RobotNav {
    config: RobotNavConfig,
    rng: Rng,
    state: Vec<f64>,
    steps: usize,
    active: bool,
}

impl RobotNav {
    /// An environment over a checked configuration, its stream seeded with `seed`.
    /// The state is a valid start; call [`Environment::reset`] before stepping.
    pub fn new(config: RobotNavConfig, seed: u64) -> Self {
        let mut rng = rng_from_seed(seed);
        let s = config.sample_start(&mut rng);
        RobotNav {
            config,
            rng: rng_from_seed(seed),
            state: s.to_vec(),
            steps: 0,
            active: false,
        }
    }
    /// The configuration (map, target, radius, noise).
    pub fn config(&self) -> &RobotNavConfig {
        &self.config
    }
    /// The occupancy grid (for plotting).
    pub fn grid(&self) -> &OccupancyGrid {
        self.config.grid()
    }
    /// The target rectangle.
    pub fn target(&self) -> Rect {
        self.config.target()
    }
    /// The map's extent in metres (the same box as [`Environment::bounds`]).
    pub fn map_bounds(&self) -> Rect {
        self.config.map_bounds()
    }
    /// Steps taken in the current episode.
    pub fn steps(&self) -> usize {
        self.steps
    }
}

impl Environment for RobotNav {
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(s) = seed {
            self.rng = rng_from_seed(s);
        }
        let s = self.config.sample_start(&mut self.rng);
        self.state.clear();
        self.state.extend_from_slice(&s);
        self.steps = 0;
        self.active = true;
        self.state.clone()
    }

    fn step(&mut self, action: usize) -> Result<Outcome, EnvError> {
        if action >= DIRECTIONS.len() {
            return Err(EnvError::InvalidAction {
                action,
                num_actions: DIRECTIONS.len(),
            });
        }
        if !self.active {
            return Err(EnvError::NeedsReset);
        }
        let c = &*self.config.inner;
        let a = [self.state[0], self.state[1]];
        let d = if c.length_noise > 0.0 || c.heading_noise > 0.0 {
            let zl: f64 = self.rng.sample(StandardNormal);
            let zh: f64 = self.rng.sample(StandardNormal);
            let len = (STEP_LENGTH + c.length_noise * zl).max(0.0);
            let th = action_heading(action) + c.heading_noise * zh;
            [len * th.cos(), len * th.sin()]
        } else {
            DIRECTIONS[action]
        };
        let b = [a[0] + d[0], a[1] + d[1]];
        self.steps += 1;
        let (reward, terminated, success) = if collision::sweep_hits(&c.map.grid, a, b, c.radius) {
            (HIT_REWARD, true, false) // the robot stays where it was
        } else {
            self.state[0] = b[0];
            self.state[1] = b[1];
            let at_target = c.target.contains(b[0], b[1]);
            (STEP_REWARD, at_target, at_target)
        };
        let truncated = !terminated && self.steps >= c.time_limit;
        self.active = !(terminated || truncated);
        Ok(Outcome {
            observation: self.state.clone(),
            reward,
            terminated,
            truncated,
            success,
        })
    }

    fn num_actions(&self) -> usize {
        DIRECTIONS.len()
    }

    fn bounds(&self) -> &Bounds {
        &self.config.inner.bounds
    }

    fn time_limit(&self) -> Option<usize> {
        Some(self.config.inner.time_limit)
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        let bad = |reason: &str| EnvError::InvalidState {
            state: state.to_vec(),
            reason: reason.to_string(),
        };
        if !self.bounds().contains(state) {
            return Err(bad("outside the map's bounds"));
        }
        if !self.config.fits(state[0], state[1]) {
            return Err(bad(
                "the robot's disc touches an obstacle or the map's edge there",
            ));
        }
        if self.config.target().contains(state[0], state[1]) {
            return Err(bad("inside the target (already terminal)"));
        }
        self.state.clear();
        self.state.extend_from_slice(state);
        if !self.active {
            self.steps = 0;
            self.active = true;
        }
        Ok(())
    }

    fn name(&self) -> &str {
        "robot-nav"
    }
}
