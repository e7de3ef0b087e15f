//! Online-EM's parameters: [`OnlineEmParams`] (serde, the presets "default" and
//! "paper") and their checked form [`CheckedOnlineEm`], validated once by
//! [`OnlineEmParams::check`] so that an invalid configuration cannot start running.

use crate::cluster::evaluation::{EvalConfig, EvalParams, Solver};
use crate::cluster::mixture::{MixtureConfig, MixtureParams, Search, UpdateMode};
use crate::cluster::readout::{Readout, ReadoutConfig, MAX_READOUT_ACTIONS};
use crate::cluster::values::{Backup, SweepOrder, ValueMethod};
use crate::env::Bounds;
use crate::params::{check_at_least, check_positive, check_range, ParamError};
use crate::schedule::Geometric;
use serde::{Deserialize, Serialize};

/// A per-dimension value: one number for every dimension, or one per dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PerDim {
    All(f64),
    Each(Vec<f64>),
}

impl PerDim {
    fn resolve(&self, field: &str, dim: usize) -> Result<Vec<f64>, ParamError> {
        let v = match self {
            PerDim::All(x) => vec![*x; dim],
            PerDim::Each(v) if v.len() == dim => v.clone(),
            PerDim::Each(v) => {
                return Err(ParamError::new(
                    field,
                    format!("{} values", v.len()),
                    format!("one number, or {dim} (one per state dimension)"),
                ))
            }
        };
        for x in &v {
            check_positive(field, *x)?;
        }
        Ok(v)
    }
}

/// How transitions between clusters are counted (`docs/method.md` §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transitions {
    /// The semi-MDP rule: a transition when the winner changes (default).
    Segments,
    /// Every step is a transition, self-loops included.
    EveryStep,
}

/// Parameters of the online-EM agent (the `[online_em]` table of an experiment file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnlineEmParams {
    /// Kernel threshold for creating a cluster (Eq. 16), default 0.7.
    pub k_min: f64,
    /// ρ of a new cluster's action, default 0.9.
    pub xi: f64,
    /// Pseudo-count mass of a new cluster's action counts, default 1.
    pub pseudo_count: f64,
    /// Step size λ per episode, `max(min, initial · decay^episode)`; default constant 0.09.
    pub lambda: Geometric,
    /// Σ₀ per dimension as a fraction of the state range (std. dev.), default 0.07
    /// (the paper preset: 0.1).
    pub sigma0: PerDim,
    /// Covariance floor per dimension as a fraction of the state range (std. dev.),
    /// default 0.07 (the paper preset: 0.1).
    pub floor: PerDim,
    /// Cap on the number of clusters, default none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_clusters: Option<usize>,
    /// `winner` (default), `soft` or `stepwise`.
    pub update: UpdateMode,
    /// Posterior threshold of the soft and stepwise updates, default 1e-3.
    pub soft_threshold: f64,
    /// Include π in the E-step (default false, `docs/method.md` §2.1).
    pub estep_uses_pi: bool,
    /// `segments` (default) or `every-step`.
    pub transitions: Transitions,
    /// Ridge β relative to the mean absolute diagonal of ΦᵀHΦ, default 1e-6.
    pub beta: f64,
    /// ε per step, default 0 (greedy; the paper preset: `max(0.001, 0.1 · 0.999^t)`).
    pub epsilon: Geometric,
    /// Discount γ, default 0.99 (control; the chain evaluation sets 1).
    pub gamma: f64,
    /// Solve Eq. 24 every this many steps (default 1: every step).
    pub solve_every: usize,
    /// `incremental` (default) or `dense` (a fresh factorisation each solve).
    pub solver: Solver,
    /// Incremental solves between dense refactorisations, default 2000.
    pub refactor_every: usize,
    /// Backward error above which an incremental solve is refined, default 1e-15.
    pub tolerance: f64,
    /// `kernel` (Eq. 25), `normalised` or `optimistic` (`docs/method.md` §4.3).
    pub readout: Readout,
    /// `m`: the known-ness `Σ_j g_j(s) n_{j,a}` at which an action counts as known
    /// (the optimistic readout), default 5.
    pub known_count: f64,
    /// `V_opt`: the value of an unknown action (the optimistic readout), default 0
    /// (`R_max / (1 − γ)` with `R_max = 0`, the largest reward of every domain here).
    pub optimistic_value: f64,
    /// `values` solver: stop when every `|R̄ − Hv|_j ≤ value_tolerance · max|R̄|`,
    /// default 1e-5 (then `‖v − H⁻¹R̄‖_∞ ≤ value_tolerance · max|R̄| / (1 − γ)`).
    pub value_tolerance: f64,
    /// `values` solver: backups per step at most, default 100 000.
    pub max_backups: usize,
    /// `values` solver: the exploration bonus b, `R̄_j + b t̄_j / √n_j` (MBIE-EB per
    /// step of a segment), default 0 (none).
    pub bonus: f64,
    /// The decay of a cluster's transition counts per departure, in (0, 1]: 1 (the
    /// default) is Eq. 20's counts, every departure weighing the same; `d < 1`
    /// weighs the last ~`1/(1 − d)` departures (`docs/method.md` §3), so `P`, `R̄`
    /// and `t̄` follow the changing greedy policy.
    pub model_decay: f64,
    /// A stay of this many steps in one cluster is recorded as the transition
    /// `c → c` and a new segment starts (`docs/method.md` §3): without it a greedy
    /// agent that never leaves a cluster (Mountain Car's car rocking at the valley
    /// bottom) records nothing, its values never change and it stays until the time
    /// limit. Default 50; 0 never cuts a stay (the semi-MDP rule as printed, and the
    /// paper preset).
    pub max_stay: u32,
    /// `values` solver: how `v` is kept: `hybrid` (the default: prioritized sweeping,
    /// and the factored solve for a solve whose sweep would cost more than the
    /// direct solve), `sweep` (prioritized sweeping alone) or `factored` (a sparse LU
    /// of H updated by the Woodbury identity at every solve; γ < 1).
    pub value_method: ValueMethod,
    /// `values` solver, `value_method = "sweep"`: the order of the backups, `fifo`
    /// (first in, first out) or `largest` (the largest residual first, by bins of
    /// powers of two; `docs/method.md` §4.3), default `fifo`.
    pub sweep_order: SweepOrder,
    /// `sweep_order = "largest"`: after every residual is at most `value_tolerance ·
    /// max|R̄|`, up to this many more backups per step on the largest residuals
    /// above `refine_tolerance · max|R̄|`, the rest left for later steps (a budget
    /// of prioritized sweeping, Moore & Atkeson 1993); default 0 (none).
    pub refine_backups: usize,
    /// The lower tolerance the refinement works toward (below `value_tolerance`),
    /// default 1e-6.
    pub refine_tolerance: f64,
    /// `values` solver: what a successor contributes to a cluster's value: `policy`
    /// (Eq. 21, the default) or `greedy` (the best action of the optimistic readout
    /// at the successor, as Fitted R-MAX plans; `docs/method.md` §4.4; γ < 1).
    pub backup: Backup,
    /// `backup = "greedy"`: solves between rebuilds of every stencil (the readout
    /// of a successor's value as weights on `v`), default 200.
    pub stencil_refresh: usize,
    /// At most this many incremental solves between checks of the residual against
    /// the true system (two passes over Φ); while solves need refining, and after a
    /// new cluster joins, every solve is checked. Default 4; 1 checks every solve.
    pub check_every: usize,
    /// How the E-step and the readouts on values find the clusters near a state:
    /// `full-scan` (default) or `index` (a grid over the centres, values solver
    /// only; `docs/method.md` §2.6). The winner and the creation test are the same.
    pub search: Search,
}

/// The named parameter sets of `preset = "…"` in an experiment file's online-em table.
pub const PRESETS: &[&str] = &["default", "paper"];

impl Default for OnlineEmParams {
    /// The reliable learner (`docs/method.md` §5.1): the cluster values of Eq. 21 by
    /// the sparse solver, the optimistic readout, the exploration bonus b = 1 and no
    /// ε-greedy dithering (ε = 0: exploration comes from the optimism of the readout
    /// and the bonus) — chosen by the 30-trial paired comparisons of
    /// `docs/evidence/default-*.toml` (`docs/evidence/compare-default.md`) after those of
    /// `compare-exploration-*` — and clusters of width Σ₀ = floor = 0.07 of each state
    /// range (0.1 in the paper preset), chosen by `compare-width-mountain-car`,
    /// `-puddle` and the robot maps (`docs/evidence/compare-width.md`).
    fn default() -> Self {
        OnlineEmParams {
            solver: Solver::Values,
            readout: Readout::Optimistic,
            bonus: 1.0,
            model_decay: 1.0,
            // 0 (never cut) before 2026-12-19; 50 ends Mountain Car's whole-episode stays
            // in one cluster and is no worse elsewhere (docs/evidence/max-stay-*.toml)
            max_stay: 50,
            // sweep before 2026-12-20; the hybrid learns the same at about half the
            // time per step on Mountain Car and Puddle World and the same on the
            // robot maps (docs/evidence/value-method-hybrid-*.toml)
            value_method: ValueMethod::Hybrid,
            sweep_order: SweepOrder::Fifo,
            refine_backups: 0,
            refine_tolerance: 1e-6,
            // 1e-6 before 2026-12-18; 1e-5 learns as well on all four figure
            // domains at 1.6–2.6× less time per step (docs/evidence/value-tolerance-*.toml)
            value_tolerance: 1e-5,
            epsilon: Geometric {
                initial: 0.0,
                decay: 1.0,
                min: 0.0,
            },
            sigma0: PerDim::All(0.07),
            floor: PerDim::All(0.07),
            ..OnlineEmParams::paper()
        }
    }
}

impl OnlineEmParams {
    /// The paper as printed (`preset = "paper"`): Eq. 24's weights recomputed every
    /// step (incremental solver), Eq. 25's kernel readout, exploration by ε-greedy
    /// and the optimism of Q ≈ 0 far from the clusters only.
    pub fn paper() -> Self {
        OnlineEmParams {
            k_min: 0.7,
            xi: 0.9,
            pseudo_count: 1.0,
            lambda: Geometric::constant(0.09),
            sigma0: PerDim::All(0.1),
            floor: PerDim::All(0.1),
            max_clusters: None,
            update: UpdateMode::Winner,
            soft_threshold: 1e-3,
            estep_uses_pi: false,
            transitions: Transitions::Segments,
            beta: 1e-6,
            epsilon: Geometric {
                initial: 0.1,
                decay: 0.999,
                min: 0.001,
            },
            gamma: 0.99,
            solve_every: 1,
            solver: Solver::Incremental,
            refactor_every: 2000,
            tolerance: 1e-15,
            readout: Readout::Kernel,
            known_count: 5.0,
            optimistic_value: 0.0,
            value_tolerance: 1e-6,
            max_backups: 100_000,
            bonus: 0.0,
            model_decay: 1.0,
            max_stay: 0,
            value_method: ValueMethod::Sweep,
            sweep_order: SweepOrder::Fifo,
            refine_backups: 0,
            refine_tolerance: 1e-6,
            backup: Backup::Policy,
            stencil_refresh: 200,
            check_every: 4,
            search: Search::FullScan,
        }
    }

    /// Parses an online-em table: `preset = "default" | "paper"` (default: "default")
    /// chooses the base, every other key overrides it. Errors name the key.
    pub fn from_table(table: &toml::Table) -> Result<OnlineEmParams, crate::params::TableError> {
        let mut t = table.clone();
        let base = match t.remove("preset") {
            None => OnlineEmParams::default(),
            Some(toml::Value::String(p)) if p == "default" => OnlineEmParams::default(),
            Some(toml::Value::String(p)) if p == "paper" => OnlineEmParams::paper(),
            Some(other) => {
                return Err(crate::params::TableError {
                    path: "preset".into(),
                    message: format!(
                        "found {other}, expected one of {}",
                        PRESETS
                            .iter()
                            .map(|p| format!("\"{p}\""))
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                })
            }
        };
        let mut full = toml::Table::try_from(&base).expect("the presets serialise to a table");
        for (k, v) in t {
            full.insert(k, v);
        }
        crate::params::from_table(&full)
    }
}

/// Validated parameters for one environment (bounds and action count resolved);
/// made only by [`OnlineEmParams::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedOnlineEm {
    pub(super) mixture: MixtureConfig,
    pub(super) eval: EvalConfig,
    pub(super) lambda: Geometric,
    pub(super) epsilon: Geometric,
    pub(super) gamma: f64,
    pub(super) every_step: bool,
    pub(super) model_decay: f64,
    pub(super) max_stay: u32,
    pub(super) value_method: ValueMethod,
    pub(super) sweep_order: SweepOrder,
    pub(super) refine_backups: usize,
    pub(super) refine_tolerance: f64,
    pub(super) backup: Backup,
    pub(super) stencil_refresh: usize,
    pub(super) solve_every: usize,
    pub(super) readout: ReadoutConfig,
}

impl CheckedOnlineEm {
    /// The mixture's configuration (Σ₀ and the floor scaled to the bounds).
    pub fn mixture(&self) -> &MixtureConfig {
        &self.mixture
    }
    /// The least-squares evaluation's configuration.
    pub fn eval(&self) -> &EvalConfig {
        &self.eval
    }
    /// The readout of Q from the clusters.
    pub fn readout(&self) -> &ReadoutConfig {
        &self.readout
    }
    /// The discount γ.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }
}

impl OnlineEmParams {
    /// Validates the parameters against the environment's bounds and actions.
    pub fn check(
        &self,
        bounds: &Bounds,
        num_actions: usize,
    ) -> Result<CheckedOnlineEm, ParamError> {
        let dim = bounds.dim();
        if dim == 0 || dim > 16 {
            return Err(ParamError::new(
                "bounds",
                format!("{dim} dimensions"),
                "1 to 16 state dimensions",
            ));
        }
        let mut range = Vec::with_capacity(dim);
        for i in 0..dim {
            let r = bounds.range(i);
            if !(r.is_finite() && r > 0.0) {
                return Err(ParamError::new(
                    "bounds",
                    format!("range {r} in dimension {i}"),
                    "finite bounds with high > low",
                ));
            }
            range.push(r);
        }
        check_at_least("num_actions", num_actions, 1)?;
        if self.readout != Readout::Kernel && num_actions > MAX_READOUT_ACTIONS {
            return Err(ParamError::new(
                "readout",
                format!("{:?} with {num_actions} actions", self.readout).to_lowercase(),
                format!("at most {MAX_READOUT_ACTIONS} actions for the normalised and optimistic readouts"),
            ));
        }
        if self.readout == Readout::Kernel && self.solver == Solver::Values {
            return Err(ParamError::new(
                "readout",
                "kernel with solver = \"values\"",
                "normalised or optimistic (Eq. 25's kernel readout needs the weights of Eq. 24: solver = \"incremental\" or \"dense\")",
            ));
        }
        let known_count = check_positive("known_count", self.known_count)?;
        if !self.optimistic_value.is_finite() {
            return Err(ParamError::new(
                "optimistic_value",
                self.optimistic_value,
                "a finite number",
            ));
        }
        let value_tolerance = check_positive("value_tolerance", self.value_tolerance)?;
        let max_backups = check_at_least("max_backups", self.max_backups, 1)?;
        if !(self.bonus.is_finite() && self.bonus >= 0.0) {
            return Err(ParamError::new("bonus", self.bonus, "a finite number >= 0"));
        }
        if self.bonus > 0.0 && self.solver != Solver::Values {
            return Err(ParamError::new(
                "bonus",
                self.bonus,
                "0 unless solver = \"values\" (the bonus enters the values of Eq. 21)",
            ));
        }
        if self.search == Search::Index && self.solver != Solver::Values {
            return Err(ParamError::new(
                "search",
                "\"index\"",
                "\"full-scan\" unless solver = \"values\" (Eq. 24's solvers use every kernel)",
            ));
        }
        if !(self.model_decay > 0.0 && self.model_decay <= 1.0) {
            return Err(ParamError::new(
                "model_decay",
                self.model_decay,
                "a number in (0, 1]",
            ));
        }
        // (the default "hybrid" is ignored by Eq. 24's solvers, as "sweep" is)
        if self.value_method == ValueMethod::Factored && self.solver != Solver::Values {
            return Err(ParamError::new(
                "value_method",
                "\"factored\"",
                "\"sweep\" or \"hybrid\" unless solver = \"values\"",
            ));
        }
        if self.solver == Solver::Values
            && self.value_method == ValueMethod::Hybrid
            && self.sweep_order != SweepOrder::Fifo
        {
            return Err(ParamError::new(
                "sweep_order",
                "\"largest\"",
                "\"fifo\" with value_method = \"hybrid\", the default (it stops a first-in first-out sweep at the direct solve's cost); set value_method = \"sweep\" for largest first",
            ));
        }
        if self.sweep_order == SweepOrder::Largest && self.backup != Backup::Policy {
            return Err(ParamError::new(
                "sweep_order",
                "\"largest\"",
                "\"fifo\" unless backup = \"policy\" (greedy backups keep their own work list)",
            ));
        }
        let refine_tolerance = check_positive("refine_tolerance", self.refine_tolerance)?;
        if self.refine_backups > 0 {
            let why = if self.solver != Solver::Values || self.value_method != ValueMethod::Sweep {
                Some("solver = \"values\" and value_method = \"sweep\" (the default is \"hybrid\")")
            } else if self.sweep_order != SweepOrder::Largest {
                Some("sweep_order = \"largest\" (the refinement spends its backups on the largest residuals)")
            } else if self.backup != Backup::Policy {
                Some("backup = \"policy\"")
            } else {
                None
            };
            if let Some(why) = why {
                return Err(ParamError::new(
                    "refine_backups",
                    self.refine_backups,
                    format!("0 unless {why}"),
                ));
            }
            if !(refine_tolerance < self.value_tolerance) {
                return Err(ParamError::new(
                    "refine_tolerance",
                    refine_tolerance,
                    format!(
                        "a number below value_tolerance ({}) when refine_backups > 0",
                        self.value_tolerance
                    ),
                ));
            }
        }
        let stencil_refresh = check_at_least("stencil_refresh", self.stencil_refresh, 1)?;
        if self.backup != Backup::Policy {
            let why = if self.solver != Solver::Values {
                Some("solver = \"values\"")
            } else if self.readout != Readout::Optimistic {
                Some("readout = \"optimistic\" (the successor's value is its readout)")
            } else if self.value_method != ValueMethod::Sweep {
                Some("value_method = \"sweep\" (the greedy equation is not linear; the default is \"hybrid\")")
            } else if !(self.gamma < 1.0) {
                Some("gamma < 1 (the greedy backup is a contraction only then)")
            } else {
                None
            };
            if let Some(why) = why {
                return Err(ParamError::new(
                    "backup",
                    format!("{:?}", self.backup).to_lowercase(),
                    format!("\"policy\" unless {why}"),
                ));
            }
        }
        let lambda = self.lambda.check("lambda")?;
        if lambda.initial <= 0.0 {
            return Err(ParamError::new(
                "lambda.initial",
                lambda.initial,
                "a number in (0, 1]",
            ));
        }
        let epsilon = self.epsilon.check("epsilon")?;
        let gamma = check_range("gamma", self.gamma, 0.0, 1.0)?;
        if gamma == 0.0 {
            return Err(ParamError::new("gamma", gamma, "a number in (0, 1]"));
        }
        let beta = check_positive("beta", self.beta)?;
        let tolerance = check_positive("tolerance", self.tolerance)?;
        let solve_every = check_at_least("solve_every", self.solve_every, 1)?;
        let refactor_every = check_at_least("refactor_every", self.refactor_every, 1)?;
        let check_every = check_at_least("check_every", self.check_every, 1)?;
        let var = |v: Vec<f64>| {
            v.iter()
                .zip(&range)
                .map(|(f, r)| (f * r) * (f * r))
                .collect::<Vec<_>>()
        };
        let sigma0 = var(self.sigma0.resolve("sigma0", dim)?);
        let floor = var(self.floor.resolve("floor", dim)?);
        let mixture = MixtureParams {
            dim,
            num_actions,
            k_min: self.k_min,
            xi: self.xi,
            pseudo_count: self.pseudo_count,
            sigma0,
            floor,
            max_clusters: self.max_clusters,
            update: self.update,
            soft_threshold: self.soft_threshold,
            estep_uses_pi: self.estep_uses_pi,
            search: self.search,
        }
        .check()?;
        // Every field was checked above under its own name (`value_tolerance` for
        // the values solver's tolerance), so this check cannot fail.
        let eval = EvalParams {
            beta,
            solver: self.solver,
            refactor_every,
            tolerance: if self.solver == Solver::Values {
                value_tolerance
            } else {
                tolerance
            },
            check_every,
            max_backups,
            bonus: self.bonus,
        }
        .check()?;
        Ok(CheckedOnlineEm {
            mixture,
            eval,
            lambda,
            epsilon,
            gamma,
            every_step: self.transitions == Transitions::EveryStep,
            model_decay: self.model_decay,
            max_stay: self.max_stay,
            value_method: self.value_method,
            sweep_order: self.sweep_order,
            refine_backups: self.refine_backups,
            refine_tolerance,
            backup: self.backup,
            stencil_refresh,
            solve_every,
            readout: ReadoutConfig::new(self.readout, known_count, self.optimistic_value),
        })
    }
}
