//! Online-EM's parameters: [`OnlineEmParams`] (serde, the presets "default" and
//! "paper") and their checked form [`CheckedOnlineEm`], validated once by
//! [`OnlineEmParams::check`] so that an invalid configuration cannot start running.
//!
//! The keys are flat (every experiment file and saved agent spells them so); the
//! checked form groups them by what they configure — clustering, model, evaluator
//! (`weights` of Eq. 24 | `values` of Eq. 21), readout, exploration — as enums whose
//! variants carry their own fields. A key that only one variant reads
//! (`read_only_by`) is refused in an experiment table that chose another.

use crate::cluster::evaluation::{EvalParams, WeightsSolver};
use crate::cluster::learner::EvaluatorConfig;
use crate::cluster::mixture::{MixtureConfig, MixtureParams, Search, UpdateMode};
use crate::cluster::model::ModelConfig;
use crate::cluster::readout::{Optimism, Readout, ReadoutConfig, MAX_READOUT_ACTIONS};
use crate::cluster::values::{ValueMethod, ValuesConfig};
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

/// The `solver` key: which evaluator the learner keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Solver {
    /// Eq. 24's weights by Woodbury updates of an explicit inverse.
    Incremental,
    /// Eq. 24's weights by a dense refactorisation at every solve (the reference).
    Dense,
    /// No weights: the cluster values of Eq. 21 by a sparse solve.
    Values,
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
///
/// Each field's last line says who sets it: the default, the paper preset, or a
/// shipped experiment (`experiments/`, the runnable files of `evidence/`).
/// Options measured and not kept were removed in #27 ([`REMOVED`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnlineEmParams {
    /// Kernel threshold for creating a cluster (Eq. 16), default 0.7.
    /// Set by: both presets (0.7); the figures pin it; `known-count-mountain-car` 0.5.
    pub k_min: f64,
    /// ρ of a new cluster's action, default 0.9.
    /// Set by: both presets (0.9); no experiment.
    pub xi: f64,
    /// Pseudo-count mass of a new cluster's action counts, default 1.
    /// Set by: both presets (1); no experiment.
    pub pseudo_count: f64,
    /// Step size λ per episode, `max(min, initial · decay^episode)`; default constant 0.09.
    /// Set by: both presets (constant 0.09, the paper's); no experiment.
    pub lambda: Geometric,
    /// Σ₀ per dimension as a fraction of the state range (std. dev.), default 0.07
    /// (the paper preset: 0.1).
    /// Set by: the default, the paper preset, the figures (0.05 on the robot maps and
    /// chain 13, 0.0066 on chain 98) and `compare-width-*`.
    pub sigma0: PerDim,
    /// Covariance floor per dimension as a fraction of the state range (std. dev.),
    /// default 0.07 (the paper preset: 0.1).
    /// Set by: as `sigma0`.
    pub floor: PerDim,
    /// Cap on the number of clusters, default none.
    /// Set by: `fig3-*` (k capped at the chain's states).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_clusters: Option<usize>,
    /// `winner` (default), `soft` or `stepwise`.
    /// Set by: both presets (`winner`); `soft` and `stepwise` by no experiment (tests,
    /// the fuzzer and `docs/method.md` §2 only).
    pub update: UpdateMode,
    /// Posterior threshold of the soft and stepwise updates, default 1e-3.
    /// Set by: both presets (1e-3), read only by `soft` and `stepwise`.
    pub soft_threshold: f64,
    /// Include π in the E-step (default false, `docs/method.md` §2).
    /// Set by: both presets (false); `true` by no experiment (tests only).
    pub estep_uses_pi: bool,
    /// `segments` (default) or `every-step`.
    /// Set by: both presets (`segments`); `every-step` by no experiment (tests only).
    pub transitions: Transitions,
    /// Ridge β relative to the mean absolute diagonal of ΦᵀHΦ, default 1e-6.
    /// Set by: both presets (1e-6); read by Eq. 24's solvers (the paper preset).
    pub beta: f64,
    /// ε per step, default 0 (greedy; the paper preset: `max(0.001, 0.1 · 0.999^t)`).
    /// Set by: the default, the paper preset, the figures and the `compare-*` files.
    pub epsilon: Geometric,
    /// Discount γ, default 0.99 (control; the chain evaluation sets 1).
    /// Set by: both presets (0.99); `fig3-*` 1, `gamma-puddle` 0.995 and 0.999.
    pub gamma: f64,
    /// Solve Eq. 24 every this many steps (default 1: every step; the values
    /// solver solves every step).
    /// Set by: both presets (1); no experiment.
    pub solve_every: usize,
    /// `values` (the default: Eq. 21 by a sparse solve, `docs/method.md` §4.3),
    /// `incremental` (the paper preset: Eq. 24) or `dense` (a fresh factorisation of
    /// Eq. 24 each solve).
    /// Set by: the default, the paper preset, `compare-exploration-*`.
    pub solver: Solver,
    /// Incremental solves between dense refactorisations, default 2000.
    /// Set by: both presets (2000), read by the paper preset's solver; no experiment.
    pub refactor_every: usize,
    /// Backward error above which an incremental solve is refined, default 1e-15.
    /// Set by: both presets (1e-15), read by the paper preset's solver; no experiment.
    pub tolerance: f64,
    /// `kernel` (Eq. 25), `normalised` or `optimistic` (`docs/method.md` §4.3).
    /// Set by: the default (`optimistic`), the paper preset (`kernel`),
    /// `compare-readout-*`, `compare-exploration-*` and `default-*` (`normalised`).
    pub readout: Readout,
    /// `m`: the known-ness `Σ_j g_j(s) n_{j,a}` at which an action counts as known
    /// (the optimistic readout), default 5.
    /// Set by: both presets (5); `compare-exploration-*`, `default-*`, `known-count-*`.
    pub known_count: f64,
    /// `V_opt`: the value of an unknown action (the optimistic readout), default 0
    /// (`R_max / (1 − γ)` with `R_max = 0`, the largest reward of every paper domain;
    /// a run on a domain with larger rewards, cart-pole's +1, refuses a lower value).
    /// Set by: both presets (0); no experiment.
    pub optimistic_value: f64,
    /// `values` solver: stop when every `|R̄ − Hv|_j ≤ value_tolerance · max|R̄|`,
    /// default 1e-5 (then `‖v − H⁻¹R̄‖_∞ ≤ value_tolerance · max|R̄| / (1 − γ)`).
    /// Set by: the default (1e-5), `value-tolerance-*` (1e-4), the files that pin 1e-6.
    pub value_tolerance: f64,
    /// `values` solver: backups per step at most, default 100 000.
    /// Set by: both presets (100 000); `value-method-*` pin it (`value-method-puddle` 10⁷).
    pub max_backups: usize,
    /// `values` solver: the exploration bonus b, `R̄_j + b t̄_j / √n_j` (MBIE-EB per
    /// step of a segment), default 1 (the paper preset: 0, none).
    /// Set by: the default, the paper preset, `compare-exploration-*`, `default-*`, `robot-*`.
    pub bonus: f64,
    /// A stay of this many steps in one cluster is recorded as the transition
    /// `c → c` and a new segment starts (`docs/method.md` §3): without it a greedy
    /// agent that never leaves a cluster (Mountain Car's car rocking at the valley
    /// bottom) records nothing, its values never change and it stays until the time
    /// limit. Default 50; 0 never cuts a stay (the semi-MDP rule as printed, and the
    /// paper preset).
    /// Set by: the default (50), the paper preset (0), `max-stay-*` (25 … 200).
    pub max_stay: u32,
    /// `values` solver: how `v` is kept: `hybrid` (the default: prioritized sweeping,
    /// and the factored solve for a solve whose sweep would cost more than the
    /// direct solve), `sweep` (prioritized sweeping alone) or `factored` (a sparse LU
    /// of H updated by the Woodbury identity at every solve; γ < 1).
    /// Set by: the default (`hybrid`), the paper preset (`sweep`, not read by its
    /// solver), `value-method-*` (all three).
    pub value_method: ValueMethod,
    /// At most this many incremental solves between checks of the residual against
    /// the true system (two passes over Φ); while solves need refining, and after a
    /// new cluster joins, every solve is checked. Default 4; 1 checks every solve.
    /// Set by: both presets (4); no experiment.
    pub check_every: usize,
    /// How the E-step and the readouts on values find the clusters near a state:
    /// `full-scan` (default) or `index` (a grid over the centres, values solver
    /// only; `docs/method.md` §2.6). The winner and the creation test are the same.
    /// Set by: both presets (`full-scan`); `index` by `kernel-cut-tune-*` (level with
    /// the full scan on the four figure domains), the benches,
    /// `examples/synthetic_profile.rs` and tests.
    pub search: Search,
    /// With `search = "index"`: a kernel below this fraction of its peak counts as 0
    /// in the readout (in the E-step, a likelihood below this fraction of the
    /// winner's: the winner is unchanged), so a query visits only the ball where
    /// kernels reach it (`docs/method.md` §2.6). Default none: the skipped kernels
    /// are bounded in sum by `INDEX_TOLERANCE` (1e-9).
    /// Set by: no preset (it changed Puddle World's learning at every κ tried);
    /// `kernel-cut-tune-*` (1e-6 … 1e-2, `evidence/kernel-cut.md`) and the 4-D bench.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kernel_cut: Option<f64>,
}

/// The named parameter sets of `preset = "…"` in an experiment file's online-em table.
pub const PRESETS: &[&str] = &["default", "paper"];

impl Default for OnlineEmParams {
    /// The reliable learner (`docs/method.md` §5.1): the cluster values of Eq. 21 by
    /// the sparse solver, the optimistic readout, the exploration bonus b = 1 and no
    /// ε-greedy dithering (ε = 0: exploration comes from the optimism of the readout
    /// and the bonus) — chosen by the 30-trial paired comparisons of
    /// `evidence/default-*.toml` (`evidence/compare-default.md`) after those of
    /// `compare-exploration-*` — and clusters of width Σ₀ = floor = 0.07 of each state
    /// range (0.1 in the paper preset), chosen by `compare-width-mountain-car`,
    /// `-puddle` and the robot maps (`evidence/compare-width.md`).
    fn default() -> Self {
        OnlineEmParams {
            solver: Solver::Values,
            readout: Readout::Optimistic,
            bonus: 1.0,
            // 50 ends Mountain Car's whole-episode stays in one cluster and is no
            // worse elsewhere than 0, never cut (evidence/max-stay-*.toml)
            max_stay: 50,
            // the hybrid learns as sweeping does at about half the time per step on
            // Mountain Car and Puddle World and the same on the robot maps
            // (evidence/value-method-hybrid-*.toml)
            value_method: ValueMethod::Hybrid,
            // 1e-5 learns as well as 1e-6 on all four figure domains at 1.6–2.6×
            // less time per step (evidence/value-tolerance-*.toml)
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
            max_stay: 0,
            value_method: ValueMethod::Sweep,
            check_every: 4,
            search: Search::FullScan,
            kernel_cut: None,
        }
    }

    /// Parses an online-em table: `preset = "default" | "paper"` (default: "default")
    /// chooses the base, every other key overrides it. Errors name the key; a key of
    /// [`REMOVED`] is refused with the finding that removed it.
    pub fn from_table(table: &toml::Table) -> Result<OnlineEmParams, crate::params::TableError> {
        if let Some((key, finding)) = REMOVED.iter().find(|(k, _)| table.contains_key(*k)) {
            return Err(removed(key, finding));
        }
        let p = Self::from_checked_table(table)?;
        for key in table.keys() {
            if let Some((choice, readers)) = read_only_by(key) {
                let chosen = p.chosen(choice);
                if !readers.contains(&chosen) {
                    return Err(crate::params::TableError {
                        path: key.clone(),
                        message: format!(
                            "read only with {choice} = {}, and this table has {choice} = \"{chosen}\" \
                             (delete `{key}`, or choose that {choice})",
                            readers
                                .iter()
                                .map(|r| format!("\"{r}\""))
                                .collect::<Vec<_>>()
                                .join(" or ")
                        ),
                    });
                }
            }
        }
        Ok(p)
    }

    /// The variant chosen for `choice` (`solver`, `readout`, `update` or `search`), as the
    /// key spells it.
    fn chosen(&self, choice: &str) -> &'static str {
        match choice {
            "solver" => match self.solver {
                Solver::Incremental => "incremental",
                Solver::Dense => "dense",
                Solver::Values => "values",
            },
            "readout" => match self.readout {
                Readout::Kernel => "kernel",
                Readout::Normalised => "normalised",
                Readout::Optimistic => "optimistic",
            },
            "update" => match self.update {
                UpdateMode::Winner => "winner",
                UpdateMode::Soft => "soft",
                UpdateMode::Stepwise => "stepwise",
            },
            "search" => match self.search {
                Search::FullScan => "full-scan",
                Search::Index => "index",
            },
            _ => unreachable!("read_only_by names solver, readout, update and search"),
        }
    }

    /// Parses the params table of a saved agent: as [`from_table`](Self::from_table),
    /// except that a key of [`REMOVED`] at the value of the behaviour that was kept
    /// (every agent saved before #27 names all six, at those values unless set) is
    /// dropped, since such an agent runs the same without it. Any other value of a
    /// removed key is refused as in an experiment file.
    pub fn from_saved_table(
        table: &toml::Table,
    ) -> Result<OnlineEmParams, crate::params::TableError> {
        let mut t = table.clone();
        for (key, finding) in REMOVED {
            if let Some(v) = t.remove(*key) {
                if !is_kept_behaviour(key, &v) {
                    return Err(removed(key, finding));
                }
            }
        }
        Self::from_checked_table(&t)
    }

    fn from_checked_table(
        table: &toml::Table,
    ) -> Result<OnlineEmParams, crate::params::TableError> {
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

/// The keys that one variant of a choice reads and the others do not: the choice
/// (`solver`, `readout`, `update`, `search`) and the variants that read the key. A key set
/// in an experiment file for a variant that does not read it is refused.
fn read_only_by(key: &str) -> Option<(&'static str, &'static [&'static str])> {
    match key {
        "beta" | "solve_every" | "refactor_every" | "tolerance" => {
            Some(("solver", &["incremental", "dense"]))
        }
        "value_tolerance" | "max_backups" | "bonus" | "value_method" => {
            Some(("solver", &["values"]))
        }
        "known_count" | "optimistic_value" => Some(("readout", &["optimistic"])),
        "soft_threshold" => Some(("update", &["soft", "stepwise"])),
        "kernel_cut" => Some(("search", &["index"])),
        _ => None,
    }
}

/// Online-EM options measured, not kept and removed in #27, each with its finding
/// (the measurements are in `docs/method.md` and `evidence/compare-default.md`).
/// An experiment file that names one is refused with the finding.
pub const REMOVED: &[(&str, &str)] = &[
    (
        "model_decay",
        "decayed transition counts (d = 0.98, 0.95, 0.9) made no difference on Mountain Car \
         (last 30 of 150 episodes −101.3 to −103.0 against −103.5, none resolved; \
         docs/method.md §3); Eq. 20's counts are kept",
    ),
    (
        "sweep_order",
        "largest-residual-first sweeps learned as first-in first-out does and were no cheaper \
         (1 532 backups per solve against 1 224 at k = 400; docs/method.md §4.3); sweeps are \
         first in, first out",
    ),
    (
        "refine_backups",
        "a looser tolerance per step refined by a budget of backups added Puddle World \
         timeouts (141–163 against 98 of 2 550 episodes; docs/method.md §4.3); every step \
         sweeps to value_tolerance",
    ),
    (
        "refine_tolerance",
        "the tolerance of the budgeted refinement (refine_backups), removed with it: a looser \
         tolerance per step added Puddle World timeouts (docs/method.md §4.3)",
    ),
    (
        "backup",
        "greedy backups over the cluster centres (Fitted R-MAX's planning) learned Mountain Car \
         worse (last 30 of 60 episodes −343.8 and −376.2 against −149.3) at 7–17× the time \
         per step (docs/method.md §4.4); Eq. 21's backups are kept",
    ),
    (
        "stencil_refresh",
        "the stencil rebuild interval of the greedy backups (backup), removed with them: they \
         learned Mountain Car worse at 7–17× the time per step (docs/method.md §4.4)",
    ),
];

/// Whether `value` of the removed `key` is the behaviour that was kept (the default
/// before #27), or a value that had no effect with it.
fn is_kept_behaviour(key: &str, value: &toml::Value) -> bool {
    match key {
        "model_decay" => value.as_float() == Some(1.0) || value.as_integer() == Some(1),
        "sweep_order" => value.as_str() == Some("fifo"),
        "refine_backups" => value.as_integer() == Some(0),
        "backup" => value.as_str() == Some("policy"),
        // read only with refine_backups > 0 and with greedy backups
        "refine_tolerance" | "stencil_refresh" => true,
        _ => false,
    }
}

fn removed(key: &str, finding: &str) -> crate::params::TableError {
    crate::params::TableError {
        path: ".".into(),
        message: format!("`{key}` was removed in #27 (delete it): {finding}"),
    }
}

/// Validated parameters for one environment (bounds and action count resolved),
/// grouped by what they configure; made only by [`OnlineEmParams::check`]. Each
/// choice is an enum whose variants carry the fields they read.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedOnlineEm {
    /// The clustering (Eqs. 14–20): the mixture and its step size λ per episode.
    pub(super) mixture: MixtureConfig,
    pub(super) lambda: Geometric,
    /// The transition model (`docs/method.md` §3).
    pub(super) model: ModelConfig,
    /// Eq. 24's weights or Eq. 21's values.
    pub(super) evaluator: EvaluatorConfig,
    /// Q from the clusters.
    pub(super) readout: ReadoutConfig,
    /// Exploration: ε per step.
    pub(super) epsilon: Geometric,
}

impl CheckedOnlineEm {
    /// The mixture's configuration (Σ₀ and the floor scaled to the bounds).
    pub fn mixture(&self) -> &MixtureConfig {
        &self.mixture
    }
    /// The transition model's configuration.
    pub fn model(&self) -> &ModelConfig {
        &self.model
    }
    /// The evaluation's configuration.
    pub fn evaluator(&self) -> &EvaluatorConfig {
        &self.evaluator
    }
    /// The readout of Q from the clusters.
    pub fn readout(&self) -> &ReadoutConfig {
        &self.readout
    }
    /// The discount γ.
    pub fn gamma(&self) -> f64 {
        self.model.gamma
    }
}

impl OnlineEmParams {
    /// Validates the parameters against the environment's bounds and actions. Only
    /// the fields of the chosen `solver`, `readout` and `update` are read (an
    /// experiment file that sets another variant's key is refused by
    /// [`from_table`](Self::from_table)).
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
        let readout = self.check_readout(num_actions)?;
        let evaluator = self.check_evaluator()?;
        let values = matches!(evaluator, EvaluatorConfig::Values(_));
        if readout == ReadoutConfig::Kernel && values {
            return Err(ParamError::new(
                "readout",
                "kernel with solver = \"values\"",
                "normalised or optimistic (Eq. 25's kernel readout needs the weights of Eq. 24: solver = \"incremental\" or \"dense\")",
            ));
        }
        if self.search == Search::Index && !values {
            return Err(ParamError::new(
                "search",
                "\"index\"",
                "\"full-scan\" unless solver = \"values\" (Eq. 24's solvers use every kernel)",
            ));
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
        // A fraction of the range, as a variance; named by the value given when the
        // variance overflows or underflows (`sigma0 = 1e308` is not "found inf").
        let var = |name: &str, v: Vec<f64>| -> Result<Vec<f64>, ParamError> {
            v.iter()
                .zip(&range)
                .map(|(f, r)| {
                    let s = (f * r) * (f * r);
                    if s.is_finite() && s > 0.0 {
                        Ok(s)
                    } else {
                        let shown = if f.abs() >= 1e6 || f.abs() < 1e-4 {
                            format!("{f:e}")
                        } else {
                            f.to_string()
                        };
                        Err(ParamError::new(
                            name,
                            shown,
                            format!(
                                "a fraction of the state range (here {r}) whose variance \
                                 ({name} × range)² is a finite number > 0"
                            ),
                        ))
                    }
                })
                .collect()
        };
        let sigma0 = var("sigma0", self.sigma0.resolve("sigma0", dim)?)?;
        let floor = var("floor", self.floor.resolve("floor", dim)?)?;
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
            kernel_cut: self.kernel_cut,
        }
        .check()?;
        Ok(CheckedOnlineEm {
            mixture,
            lambda,
            model: ModelConfig {
                gamma,
                every_step: self.transitions == Transitions::EveryStep,
                max_stay: self.max_stay,
            },
            evaluator,
            readout,
            epsilon,
        })
    }

    /// The chosen readout with its fields.
    fn check_readout(&self, num_actions: usize) -> Result<ReadoutConfig, ParamError> {
        if self.readout != Readout::Kernel && num_actions > MAX_READOUT_ACTIONS {
            return Err(ParamError::new(
                "readout",
                format!("{:?} with {num_actions} actions", self.readout).to_lowercase(),
                format!("at most {MAX_READOUT_ACTIONS} actions for the normalised and optimistic readouts"),
            ));
        }
        Ok(match self.readout {
            Readout::Kernel => ReadoutConfig::Kernel,
            Readout::Normalised => ReadoutConfig::Normalised,
            Readout::Optimistic => {
                let known_count = check_positive("known_count", self.known_count)?;
                if !self.optimistic_value.is_finite() {
                    return Err(ParamError::new(
                        "optimistic_value",
                        self.optimistic_value,
                        "a finite number",
                    ));
                }
                ReadoutConfig::Optimistic(Optimism::new(known_count, self.optimistic_value))
            }
        })
    }

    /// The chosen evaluator with its fields.
    fn check_evaluator(&self) -> Result<EvaluatorConfig, ParamError> {
        let check_every = check_at_least("check_every", self.check_every, 1)?;
        let solver = match self.solver {
            Solver::Incremental => WeightsSolver::Incremental,
            Solver::Dense => WeightsSolver::Dense,
            Solver::Values => {
                let value_tolerance = check_positive("value_tolerance", self.value_tolerance)?;
                let max_backups = check_at_least("max_backups", self.max_backups, 1)?;
                if !(self.bonus.is_finite() && self.bonus >= 0.0) {
                    return Err(ParamError::new("bonus", self.bonus, "a finite number >= 0"));
                }
                return Ok(EvaluatorConfig::Values(ValuesConfig::new(
                    value_tolerance,
                    max_backups,
                    check_every,
                    self.bonus,
                    self.value_method,
                )));
            }
        };
        let eval = EvalParams {
            beta: self.beta,
            solver,
            solve_every: self.solve_every,
            refactor_every: self.refactor_every,
            tolerance: self.tolerance,
            check_every,
        }
        .check()?;
        Ok(EvaluatorConfig::Weights(eval))
    }
}
