//! Parameters of `cluster-rmax` (serde), validated once into [`CheckedClusterRmax`].

use crate::env::Bounds;
use crate::params::{check_at_least, check_positive, check_range, ParamError};
use serde::{Deserialize, Serialize};

/// Parameters of the cluster planner. Every width is in units of the state normalised
/// to `[0, 1]^d` by the domain's bounds. The defaults are the setting fixed before the
/// figures' seeds were run (`docs/method.md` §7; evidence in `evidence/cluster-rmax-*`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClusterRmaxParams {
    /// Kernel width b: `K(x, μ) = exp(−‖x − μ‖² / b²)` (default 0.06).
    #[serde(default = "default_width")]
    pub width: f64,
    /// A new cluster is put at an observed state whose largest kernel value is below
    /// this (κ, default 0.5).
    #[serde(default = "default_create_below")]
    pub create_below: f64,
    /// A new cluster is also put at an observed state that lies outside the hull of its
    /// nearest centres by more than this many widths b (default 0.25; 0: off): the
    /// clusters' edge then follows the states seen, so a successor predicted beyond the
    /// explored region is not folded back onto it.
    #[serde(default = "default_create_outside")]
    pub create_outside: f64,
    /// A new cluster is also put at an observed state that its episode passes a third
    /// time, within this many widths b of two of its earlier states, if no centre is that
    /// close (default 0: off; 0.4 on the robot figures). A loop of a deterministic domain
    /// whose interpolated values hide it (the successors' values borrowed from centres
    /// across a wall) then gets centres of its own, at which the model sees the loop.
    #[serde(default)]
    pub revisit: f64,
    /// Kernel values below this are dropped (default 0.01: a radius of 2.15 b).
    #[serde(default = "default_cut")]
    pub cut: f64,
    /// (c, a) is known once the kernel density of its samples at the centre,
    /// `Σ_i K(μ_c, s_i)`, reaches this (R-MAX's m, default 1).
    #[serde(default = "default_known")]
    pub known: f64,
    /// Width of the acting blend of Q(c, a) over the clusters in reach (default 0.04,
    /// sharper than `width`).
    #[serde(default = "default_act_width")]
    pub act_width: f64,
    /// The discount factor γ (default 0.99; must be < 1 for R_max/(1 − γ)).
    #[serde(default = "default_gamma")]
    pub gamma: f64,
    /// The largest reward of the domain, R_max: an unknown (c, a) is worth
    /// R_max / (1 − γ) (default 0, the largest reward of every paper domain; a run on a
    /// domain with larger rewards, cart-pole's +1, refuses a lower one by name).
    #[serde(default)]
    pub r_max: f64,
    /// At most this many nearest centres share a successor (default 8).
    #[serde(default = "default_neighbours")]
    pub neighbours: usize,
    /// The weight ρ of the spreading's two constraints (default 30).
    #[serde(default = "default_rho")]
    pub rho: f64,
    /// The planner stops once every Bellman residual is ≤ this (τ, default 0.3), so
    /// ‖V − V*‖ ≤ τ / (1 − γ) for the current model (30 steps' reward at γ = 0.99: the
    /// greedy action needs the order of the Q values, not their level; τ = 0.01 and
    /// 1e-3 learned the same on the tuning seeds at 1.3–1.5× and 3× the time).
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
    /// Plan every this many steps and at the end of every episode (default 1).
    #[serde(default = "default_plan_every")]
    pub plan_every: usize,
    /// A successor is spread again when its point moved by more than this in any
    /// coordinate (default 0.002, a thirtieth of the default width; 5e-4 learned the same
    /// on the tuning seeds at 1.2–1.4× the time), or when a new cluster calls for it
    /// (`respread_new`).
    #[serde(default = "default_respread")]
    pub respread: f64,
    /// Which successors a new cluster spreads again: `nearest` (default), those whose
    /// nearest centres it joins (the others would keep their weights), or `reach`, every
    /// one whose point it is in reach of (the rule before 2026-12-25; learning level on
    /// the tuning seeds, 1.1× the time).
    #[serde(default)]
    pub respread_new: RespreadNew,
    /// No cluster is created beyond this many (default 100 000).
    #[serde(default = "default_max_clusters")]
    pub max_clusters: usize,
    /// To measure (evidence/cluster-rmax.md, the eighth try): `plan` values a successor
    /// point as `max_a Σ w_c′ Q(c′, a)` (the greedy value of the interpolated Q) instead
    /// of `Σ w_c′ V(c′)`, planned incrementally as the plain plan is (module docs of
    /// `model`); `act` acts by that interpolation of Q at the state instead of the blend;
    /// `both`; `off` (default).
    #[serde(default)]
    pub greedy_point: GreedyPoint,
}

fn default_width() -> f64 {
    0.06
}
fn default_create_below() -> f64 {
    0.5
}
fn default_cut() -> f64 {
    0.01
}
fn default_known() -> f64 {
    1.0
}
fn default_act_width() -> f64 {
    0.04
}
fn default_gamma() -> f64 {
    0.99
}
fn default_neighbours() -> usize {
    8
}
fn default_rho() -> f64 {
    30.0
}
fn default_tolerance() -> f64 {
    0.3
}
fn default_plan_every() -> usize {
    1
}
fn default_create_outside() -> f64 {
    0.25
}
fn default_respread() -> f64 {
    0.002
}
fn default_max_clusters() -> usize {
    100_000
}

impl Default for ClusterRmaxParams {
    fn default() -> Self {
        ClusterRmaxParams {
            width: default_width(),
            create_below: default_create_below(),
            create_outside: default_create_outside(),
            revisit: 0.0,
            cut: default_cut(),
            known: default_known(),
            act_width: default_act_width(),
            gamma: default_gamma(),
            r_max: 0.0,
            neighbours: default_neighbours(),
            rho: default_rho(),
            tolerance: default_tolerance(),
            plan_every: default_plan_every(),
            respread: default_respread(),
            respread_new: RespreadNew::default(),
            max_clusters: default_max_clusters(),
            greedy_point: GreedyPoint::Off,
        }
    }
}

/// The `greedy_point` key (to measure).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GreedyPoint {
    #[default]
    Off,
    Plan,
    Act,
    Both,
}

impl GreedyPoint {
    /// Whether the plan values a successor point by the interpolated Q (`plan`, `both`).
    pub fn plans(self) -> bool {
        matches!(self, GreedyPoint::Plan | GreedyPoint::Both)
    }

    /// Whether the agent acts by the interpolated Q (`act`, `both`).
    pub fn acts(self) -> bool {
        matches!(self, GreedyPoint::Act | GreedyPoint::Both)
    }
}

/// The `respread_new` key: which successors a new cluster spreads again.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RespreadNew {
    /// Those whose nearest `neighbours` centres the new one joins.
    #[default]
    Nearest,
    /// Every one whose point the new centre is in reach of.
    Reach,
}

/// Validated parameters for one environment. Built only by [`ClusterRmaxParams::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedClusterRmax {
    pub(super) params: ClusterRmaxParams,
    pub(super) low: Vec<f64>,
    pub(super) span: Vec<f64>,
    pub(super) num_actions: usize,
    /// `−ln(cut) · b²`: squared radius of reach.
    pub(super) reach2: f64,
    /// R_max / (1 − γ).
    pub(super) v_max: f64,
}

impl CheckedClusterRmax {
    /// The parameters as given.
    pub fn params(&self) -> &ClusterRmaxParams {
        &self.params
    }
    /// The number of actions.
    pub fn num_actions(&self) -> usize {
        self.num_actions
    }
    /// The squared radius within which a cluster is in reach, `−ln(cut) · b²`.
    pub fn reach2(&self) -> f64 {
        self.reach2
    }
    /// R_max / (1 − γ): the value of an unknown pair.
    pub fn v_max(&self) -> f64 {
        self.v_max
    }
    /// The state normalised to `[0, 1]^d` by the bounds.
    pub fn normalise(&self, s: &[f64], out: &mut Vec<f64>) {
        out.clear();
        out.extend(
            s.iter()
                .zip(self.low.iter().zip(&self.span))
                .map(|(x, (lo, sp))| (x - lo) / sp),
        );
    }
}

impl ClusterRmaxParams {
    /// Validates the parameters against the environment; the error names the field.
    pub fn check(
        &self,
        bounds: &Bounds,
        num_actions: usize,
    ) -> Result<CheckedClusterRmax, ParamError> {
        if num_actions == 0 {
            return Err(ParamError::new("num_actions", 0, "an integer >= 1"));
        }
        let d = bounds.dim();
        let mut span = Vec::with_capacity(d);
        for p in 0..d {
            let r = bounds.range(p);
            if !(r.is_finite() && r > 0.0 && bounds.low[p].is_finite()) {
                return Err(ParamError::new(
                    "bounds",
                    format!("range {r} in dimension {p}"),
                    "finite bounds with high > low in every dimension (the states are normalised by them)",
                ));
            }
            span.push(r);
        }
        let p = self;
        check_positive("width", p.width)?;
        check_range("create_below", p.create_below, 0.0, 1.0)?;
        if !(p.cut > 0.0 && p.cut < p.create_below) {
            return Err(ParamError::new(
                "cut",
                p.cut,
                format!("a number in (0, create_below = {})", p.create_below),
            ));
        }
        crate::params::check_non_negative("create_outside", p.create_outside)?;
        crate::params::check_non_negative("revisit", p.revisit)?;
        check_positive("known", p.known)?;
        check_positive("act_width", p.act_width)?;
        if !(p.gamma.is_finite() && (0.0..1.0).contains(&p.gamma)) {
            return Err(ParamError::new(
                "gamma",
                p.gamma,
                "a number in [0, 1) (an unknown pair is worth r_max / (1 − γ))",
            ));
        }
        if !p.r_max.is_finite() {
            return Err(ParamError::new("r_max", p.r_max, "a finite number"));
        }
        check_at_least("neighbours", p.neighbours, 1)?;
        if p.neighbours > super::spread::MAX_NEIGHBOURS {
            return Err(ParamError::new(
                "neighbours",
                p.neighbours,
                format!("an integer in [1, {}]", super::spread::MAX_NEIGHBOURS),
            ));
        }
        check_positive("rho", p.rho)?;
        check_positive("tolerance", p.tolerance)?;
        check_at_least("plan_every", p.plan_every, 1)?;
        crate::params::check_non_negative("respread", p.respread)?;
        check_at_least("max_clusters", p.max_clusters, 1)?;
        let v_max = p.r_max / (1.0 - p.gamma);
        Ok(CheckedClusterRmax {
            params: p.clone(),
            low: bounds.low.clone(),
            span,
            num_actions,
            reach2: -p.cut.ln() * p.width * p.width,
            v_max,
        })
    }
}
