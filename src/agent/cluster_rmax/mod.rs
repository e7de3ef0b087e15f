//! `cluster-rmax`: a model-based planner over on-line state clusters with R-MAX
//! optimism — Fitted R-MAX (Jong & Stone 2007) with both the model and the planning
//! support compressed into the clusters, in the spirit of on-line kernel-based
//! stochastic factorisation (Barreto, Precup & Pineau 2012).
//!
//! Where the paper's agent evaluates the behaviour that produced its data (Eq. 21 over
//! state-action clusters), this one plans: it clusters states, learns per (cluster,
//! action) the mean reward, the termination rate and the mean displacement, spreads
//! each predicted successor onto nearby centres by least-spread weights, and keeps
//! `V(c) = max_a Q(c, a)` solved to a residual bound ([`model`]). An unknown pair is
//! worth `R_max / (1 − γ)`, so the greedy agent explores what it has not tried.
//!
//! One step: the observation is normalised by the domain's bounds; a cluster is
//! created there if none is close; the transition is added to the model; every
//! `plan_every` steps and at the end of an episode the planner backs up what changed;
//! the next action is greedy (random ties) in the sharper blend of Q over the clusters
//! in reach, with the nearest cluster's known-ness deciding ([`ClusterMdp::q_at`]).
//! `docs/method.md` §7 has the method and the measurements behind its defaults.

pub mod model;
pub mod params;
pub mod spread;

pub use model::{blend_q, near_by_scan, ClusterMdp};
pub use params::{CheckedClusterRmax, ClusterRmaxParams, GreedyPoint, RespreadNew};

use crate::agent::clock::EpisodeClock;
use crate::agent::{Agent, AgentError, Diagnostics};
use crate::env::Bounds;
use crate::params::ParamError;
use crate::seed::{rng_from_seed, Rng};

/// The acting Q of a saved `cluster-rmax` agent: its centres, Q table and known pairs,
/// read by the same rule as the trained agent ([`blend_q`]), so both agree bit for bit.
#[derive(Debug, Clone)]
pub struct PlannerReadout {
    cfg: CheckedClusterRmax,
    dim: usize,
    mu: Vec<f64>,
    q: Vec<f64>,
    known: Vec<bool>,
}

impl PlannerReadout {
    /// Checks the lengths (`mu`: `k × d`, `q` and `known`: `k × actions`) and that
    /// every number is finite; the error names the field and what it expected.
    pub fn new(
        cfg: CheckedClusterRmax,
        mu: Vec<f64>,
        q: Vec<f64>,
        known: Vec<bool>,
    ) -> Result<PlannerReadout, ParamError> {
        let dim = cfg.low.len();
        let na = cfg.num_actions;
        if dim == 0 || mu.len() % dim != 0 {
            return Err(ParamError::new(
                "centres",
                format!("{} numbers", mu.len()),
                format!("a multiple of the state dimension {dim}"),
            ));
        }
        let k = mu.len() / dim;
        for (name, len) in [("q", q.len()), ("known", known.len())] {
            if len != k * na {
                return Err(ParamError::new(
                    name,
                    format!("{len} entries"),
                    format!("{} ({k} clusters × {na} actions)", k * na),
                ));
            }
        }
        if let Some(x) = mu.iter().chain(&q).find(|x| !x.is_finite()) {
            return Err(ParamError::new("centres/q", x, "finite numbers"));
        }
        Ok(PlannerReadout {
            cfg,
            dim,
            mu,
            q,
            known,
        })
    }

    /// The state dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The number of actions.
    pub fn num_actions(&self) -> usize {
        self.cfg.num_actions
    }

    /// The number of clusters.
    pub fn len(&self) -> usize {
        self.mu.len() / self.dim
    }

    /// Whether there is no cluster.
    pub fn is_empty(&self) -> bool {
        self.mu.is_empty()
    }

    /// Q at the (unnormalised) observation, as the trained agent gives it.
    pub fn q_values(&self, observation: &[f64], out: &mut [f64]) {
        let mut x = Vec::with_capacity(self.dim);
        self.cfg.normalise(observation, &mut x);
        let mut near = Vec::new();
        near_by_scan(
            &self.mu,
            &x,
            self.cfg.params.width,
            self.cfg.reach2,
            &mut near,
        );
        blend_q(
            &self.mu,
            &self.q,
            |ca| self.known[ca],
            self.cfg.params.act_width,
            self.cfg.v_max,
            &x,
            &near,
            out,
        );
    }
}

/// With `revisit` on, a state is split off when the episode has been within
/// `revisit · b` of it this many times before: a loop, not a single step back (which
/// exploration takes often). On S2 (`examples/robot_loops.rs`, its own seeds) splitting at the second
/// visit made 2.3–2.4× the splits of the third for no fewer failed episodes
/// (`evidence/cluster-rmax.md`, "Loops").
const REVISIT_VISITS: usize = 2;

/// Whether x is a third visit: it lies within `r` of at least [`REVISIT_VISITS`] of the
/// episode's states so far (`path`, `t × dim`).
fn passes_again(path: &[f64], dim: usize, x: &[f64], r: f64) -> bool {
    path.chunks_exact(dim)
        .filter(|p| p.iter().zip(x).map(|(a, b)| (a - b) * (a - b)).sum::<f64>() <= r * r)
        .take(REVISIT_VISITS)
        .count()
        >= REVISIT_VISITS
}

/// The cluster planner; method name `cluster-rmax`.
#[derive(Debug, Clone)]
pub struct ClusterRmaxAgent {
    mdp: ClusterMdp,
    params: ClusterRmaxParams,
    bounds: Bounds,
    dim: usize,
    rng: Rng,
    /// The current state (normalised), its clusters in reach, and the action taken.
    x: Vec<f64>,
    near: Vec<(u32, f64)>,
    x_next: Vec<f64>,
    near_next: Vec<(u32, f64)>,
    action: usize,
    q: Vec<f64>,
    clock: EpisodeClock,
    max_abs_q: f64,
    greedy_choices: u64,
    unknown_choices: u64,
    /// The episode's states so far (normalised, `t × d`), with `revisit` on.
    path: Vec<f64>,
    /// Clusters created at a revisited state.
    revisit_splits: u64,
}

impl ClusterRmaxAgent {
    /// Validates the parameters and builds the agent; `seed` drives tie-breaking.
    pub fn new(
        params: &ClusterRmaxParams,
        bounds: &Bounds,
        num_actions: usize,
        seed: u64,
    ) -> Result<ClusterRmaxAgent, ParamError> {
        let checked = params.check(bounds, num_actions)?;
        Ok(ClusterRmaxAgent {
            mdp: ClusterMdp::new(checked),
            params: params.clone(),
            bounds: bounds.clone(),
            dim: bounds.dim(),
            rng: rng_from_seed(seed),
            x: Vec::new(),
            near: Vec::new(),
            x_next: Vec::new(),
            near_next: Vec::new(),
            action: 0,
            q: vec![0.0; num_actions],
            clock: EpisodeClock::default(),
            max_abs_q: 0.0,
            greedy_choices: 0,
            unknown_choices: 0,
            path: Vec::new(),
            revisit_splits: 0,
        })
    }

    /// The clusters, model and plan.
    pub fn mdp(&self) -> &ClusterMdp {
        &self.mdp
    }

    /// The parameters the agent was built with.
    pub fn params(&self) -> &ClusterRmaxParams {
        &self.params
    }

    /// The bounds the states are normalised by.
    pub fn bounds(&self) -> &Bounds {
        &self.bounds
    }

    /// Greedy in Q at the state held in `x_next`/`near_next` (`next`) or `x`/`near`.
    fn choose(&mut self, next: bool) -> Result<usize, AgentError> {
        let (x, near) = if next {
            (&self.x_next, &self.near_next)
        } else {
            (&self.x, &self.near)
        };
        self.mdp.q_at(x, near, &mut self.q);
        if self.q.iter().any(|q| !q.is_finite()) {
            return Err(self.clock.non_finite("Q"));
        }
        let a = crate::agent::argmax_random_ties(&self.q, &mut self.rng);
        self.greedy_choices += 1;
        let nearest = near
            .iter()
            .fold(None::<(u32, f64)>, |b, &e| match b {
                Some(b) if b.1 >= e.1 => Some(b),
                _ => Some(e),
            })
            .map(|(c, _)| c as usize);
        match nearest {
            Some(c) if self.mdp.known(c, a) => {
                self.max_abs_q = self.max_abs_q.max(self.q[a].abs());
            }
            _ => self.unknown_choices += 1,
        }
        Ok(a)
    }

    /// Clusters created at a revisited state (`revisit`), over the agent's life.
    pub fn revisit_splits(&self) -> u64 {
        self.revisit_splits
    }

    fn end_episode(&mut self) {
        self.mdp.plan();
        self.clock.end();
    }
}

impl Agent for ClusterRmaxAgent {
    fn method(&self) -> &str {
        "cluster-rmax"
    }

    fn begin_episode(&mut self, observation: &[f64]) -> Result<usize, AgentError> {
        self.greedy_choices = 0;
        self.unknown_choices = 0;
        self.clock.begin(observation, self.dim)?;
        let mut x = std::mem::take(&mut self.x);
        self.mdp.normalise(observation, &mut x);
        self.mdp.observe(&x, &mut self.near);
        self.path.clear();
        if self.params.revisit > 0.0 {
            self.path.extend_from_slice(&x);
        }
        self.x = x;
        self.action = self.choose(false)?;
        Ok(self.action)
    }

    fn step(
        &mut self,
        reward: f64,
        observation: &[f64],
        terminated: bool,
        truncated: bool,
    ) -> Result<Option<usize>, AgentError> {
        self.clock.step(reward, observation, self.dim)?;
        let mut x2 = std::mem::take(&mut self.x_next);
        self.mdp.normalise(observation, &mut x2);
        if !terminated {
            self.mdp.observe(&x2, &mut self.near_next);
            if self.params.revisit > 0.0 {
                let r = self.params.revisit * self.params.width;
                let (path, dim) = (&self.path, self.dim);
                let again = || passes_again(path, dim, &x2, r);
                if self.mdp.split_revisit(&x2, &mut self.near_next, again) {
                    self.revisit_splits += 1;
                }
                self.path.extend_from_slice(&x2);
            }
        }
        self.mdp
            .record(&self.near, &self.x, self.action, reward, &x2, terminated);
        self.x_next = x2;
        self.clock.count_step();
        if terminated || truncated {
            self.end_episode();
            return Ok(None);
        }
        if self.clock.step_in_episode() % self.params.plan_every == 0 {
            self.mdp.plan();
        }
        let a = self.choose(true)?;
        std::mem::swap(&mut self.x, &mut self.x_next);
        std::mem::swap(&mut self.near, &mut self.near_next);
        self.action = a;
        Ok(Some(a))
    }

    fn q_values(&self, observation: &[f64], out: &mut [f64]) {
        if observation.len() != self.dim {
            out.fill(f64::NAN);
            return;
        }
        let mut x = Vec::with_capacity(self.dim);
        self.mdp.normalise(observation, &mut x);
        let mut near = Vec::new();
        self.mdp.near_with(&x, &mut Vec::new(), &mut near);
        self.mdp.q_at(&x, &near, out);
    }

    fn num_actions(&self) -> usize {
        self.mdp.num_actions()
    }

    fn optimism(&self) -> Option<crate::agent::Optimism> {
        Some(crate::agent::Optimism {
            value: self.params.r_max / (1.0 - self.params.gamma),
            gamma: self.params.gamma,
            key: "r_max",
        })
    }

    fn diagnostics(&self) -> Diagnostics {
        let mut v: Vec<f64> = self.mdp.values().to_vec();
        v.sort_by(f64::total_cmp);
        let pct = |p: f64| (!v.is_empty()).then(|| v[((v.len() - 1) as f64 * p).round() as usize]);
        Diagnostics {
            basis_size: self.mdp.len(),
            residual: None,
            max_abs_q: Some(self.max_abs_q),
            ill_conditioned_solves: 0,
            total_steps: self.clock.total_steps(),
            value_p10: pct(0.1),
            value_p90: pct(0.9),
            unknown_share: (self.greedy_choices > 0)
                .then(|| self.unknown_choices as f64 / self.greedy_choices as f64),
        }
    }

    fn saved_state(&self) -> Option<crate::agent::learned::LearnedState> {
        // a saved agent acts by the blend; the interpolation (greedy_point act) it lacks
        if self.params.greedy_point.acts() {
            return None;
        }
        let (centres, q, known) = self.mdp.readout();
        Some(crate::agent::learned::LearnedState::Planner(
            crate::agent::learned::PlannerState {
                bounds_low: self.bounds.low.clone(),
                bounds_high: self.bounds.high.clone(),
                num_actions: self.mdp.num_actions(),
                centres,
                q,
                known,
            },
        ))
    }
}
