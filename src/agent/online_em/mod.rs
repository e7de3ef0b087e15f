//! The paper's agent (`online-em`, Algorithm 1, `docs/method.md` §5).
//!
//! Each step: observe `s'`, choose `a' = argmax_l Q(s', l)` ε-greedily (ties at
//! random), cluster `x' = (s', a')` (create or update, Eqs. 14–20), update the
//! cluster transition statistics (Section III-A) and recompute the weights of
//! Eq. 24; `Q(s, a) = φ(s, a)ᵀ w` (Eq. 25) with `φ_j(s, a) = K((s, a), j)`.
//! Policy evaluation runs the same loop on a 1-action environment (the policy
//! folded in), and `V(s) = Q(s, 0)`.
//!
//! All parameters live in [`OnlineEmParams`] (serde, the spec's defaults),
//! validated once by [`OnlineEmParams::check`].

mod params;

pub use params::{CheckedOnlineEm, OnlineEmParams, PerDim, Solver, Transitions, PRESETS, REMOVED};

use super::clock::EpisodeClock;
use super::{Agent, AgentError, Diagnostics};
use crate::cluster::evaluation::WeightsSolver;
use crate::cluster::learner::{ClusterLearner, Evaluator, NotThisEvaluator};
use crate::cluster::mixture::Search;
pub use crate::cluster::readout::{
    cluster_q, cluster_q_normalised, cluster_q_optimistic, cluster_readout, Optimism, Readout,
    ReadoutConfig, MAX_READOUT_ACTIONS,
};
use crate::env::Bounds;
use crate::params::ParamError;
use crate::seed::{rng_from_seed, Rng};
use std::time::Instant;
/// One cluster as the plots read it.
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterSnapshot {
    pub mu: Vec<f64>,
    /// Row-major d×d.
    pub sigma: Vec<f64>,
    pub rho: Vec<f64>,
    pub pi: f64,
    /// Action counts (Eq. 20).
    pub counts: Vec<f64>,
    /// `n_j`: recorded departures (Section III-A).
    pub departures: u64,
    /// The weight `w_j`.
    pub weight: f64,
}

/// Wall-clock time spent in `begin_episode` / `step`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepTiming {
    pub steps: u64,
    pub total_seconds: f64,
    pub last_seconds: f64,
    pub max_seconds: f64,
}

impl StepTiming {
    pub fn mean_seconds(&self) -> f64 {
        if self.steps == 0 {
            0.0
        } else {
            self.total_seconds / self.steps as f64
        }
    }
}

/// The on-line EM agent.
#[derive(Debug, Clone)]
pub struct OnlineEmAgent {
    p: CheckedOnlineEm,
    learner: ClusterLearner,
    num_actions: usize,
    rng: Rng,
    clock: EpisodeClock,
    lambda_now: f64,
    q: Vec<f64>,
    /// `(Φw)_j`, the clusters' values, kept for the readouts on values when the
    /// weights of Eq. 24 are solved (the `values` solver holds `v` itself).
    cluster_values: Vec<f64>,
    /// Known-ness `W_a(s)` of the last choice (the optimistic readout).
    known: Vec<f64>,
    /// This episode's greedy choices, and those of an unknown action (`W_a < m`).
    episode_choices: u64,
    episode_unknown: u64,
    max_abs_q: f64,
    timing: StepTiming,
    bounds: Bounds,
}

impl OnlineEmAgent {
    /// Builds the agent for an environment with `bounds` and `num_actions`;
    /// `seed` seeds its own random stream (ε-greedy and ties).
    pub fn new(
        params: &OnlineEmParams,
        bounds: &Bounds,
        num_actions: usize,
        seed: u64,
    ) -> Result<OnlineEmAgent, ParamError> {
        let p = params.check(bounds, num_actions)?;
        let learner = ClusterLearner::new(p.mixture.clone(), p.model, p.evaluator);
        Ok(OnlineEmAgent {
            lambda_now: p.lambda.at(0),
            p,
            learner,
            num_actions,
            rng: rng_from_seed(seed),
            clock: EpisodeClock::default(),
            q: vec![0.0; num_actions],
            cluster_values: Vec::new(),
            known: vec![0.0; num_actions],
            episode_choices: 0,
            episode_unknown: 0,
            max_abs_q: 0.0,
            timing: StepTiming::default(),
            bounds: bounds.clone(),
        })
    }

    /// The mixture, model and evaluation (read-only).
    pub fn learner(&self) -> &ClusterLearner {
        &self.learner
    }
    /// The weights of Eq. 24 (empty with `solver = "values"`).
    pub fn weights(&self) -> &[f64] {
        self.learner.weights()
    }
    /// The ridge β in use (for a dense reference solve of the same system), `None`
    /// with `solver = "values"`.
    pub fn beta_in_use(&self) -> Option<f64> {
        self.learner.eval().map(|e| e.beta_in_use())
    }
    /// Switches the solver of Eq. 24 (`incremental` / `dense`), e.g. to time a
    /// dense re-solve from the same state.
    pub fn set_solver(&mut self, solver: WeightsSolver) -> Result<(), NotThisEvaluator> {
        self.learner.set_solver(solver)
    }
    /// Switches the mixture's search (full scan or the spatial index,
    /// `docs/method.md` §2.6), e.g. to time the two from the same state.
    pub fn set_search(&mut self, search: Search) {
        self.learner.set_search(search);
    }
    /// Switches how the values solver keeps `v` (sweeping or factored), e.g. to
    /// time the two from the same state.
    pub fn set_value_method(
        &mut self,
        method: crate::cluster::values::ValueMethod,
    ) -> Result<(), NotThisEvaluator> {
        self.learner.set_value_method(method)
    }
    /// Sets the values solver's cap of backups per step (`max_backups`), e.g. to
    /// time a budget from the same state.
    pub fn set_max_backups(&mut self, max_backups: usize) -> Result<(), NotThisEvaluator> {
        self.learner.set_max_backups(max_backups)
    }
    /// Number of clusters.
    pub fn num_clusters(&self) -> usize {
        self.learner.mixture().len()
    }
    /// Wall-clock time per step.
    pub fn timing(&self) -> StepTiming {
        self.timing
    }
    /// `V(s) = Q(s, 0)` (policy evaluation on a 1-action environment).
    pub fn value(&self, observation: &[f64]) -> f64 {
        let mut q = [0.0];
        self.q_into(observation, &mut q);
        q[0]
    }
    /// The clusters (μ, Σ, ρ, π, counts, departures, weight) for plots.
    pub fn clusters(&self) -> Vec<ClusterSnapshot> {
        let mix = self.learner.mixture();
        let w = self.learner.weights();
        let pi = mix.pi();
        (0..mix.len())
            .map(|j| ClusterSnapshot {
                mu: mix.mu(j).to_vec(),
                sigma: mix.sigma(j).to_vec(),
                rho: mix.rho(j).to_vec(),
                pi: pi[j],
                counts: mix.counts(j).to_vec(),
                departures: self.learner.model().n(j),
                weight: w.get(j).copied().unwrap_or(0.0),
            })
            .collect()
    }

    /// The values the readouts on values read: `v` (solver `values`) or `(Φw)_j`.
    fn values_for_readout(&self) -> &[f64] {
        match self.learner.values() {
            Some(v) => v.values(),
            None => &self.cluster_values,
        }
    }

    /// Q(s, ·) by the configured readout; `known` receives `W_a(s)` (optimistic only).
    fn q_known_into(&self, s: &[f64], out: &mut [f64], known: Option<&mut [f64]>) {
        cluster_readout(
            self.learner.mixture(),
            self.learner.weights(),
            self.values_for_readout(),
            &self.p.readout,
            self.num_actions,
            s,
            out,
            known,
        )
    }

    fn q_into(&self, s: &[f64], out: &mut [f64]) {
        self.q_known_into(s, out, None)
    }

    /// The clusters' values: `v` of Eq. 21 (solver `values`) or `(Φw)_j`, as of the
    /// last solve.
    pub fn cluster_values(&self) -> Vec<f64> {
        let mut c = Vec::new();
        self.learner.cluster_values(&mut c);
        c
    }

    /// The 10th and 90th percentiles of the clusters' values (lock-in shows as a
    /// narrow spread near −1/(1−γ)); `None` without clusters. Computes `(Φw)_j`
    /// afresh (O(k²)) with Eq. 24's solvers: call it per episode, not per step.
    pub fn values_spread(&self) -> Option<(f64, f64)> {
        let mut v = self.cluster_values();
        if v.is_empty() {
            return None;
        }
        v.sort_by(|a, b| a.total_cmp(b));
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        Some((at(0.1), at(0.9)))
    }

    /// After the learner moved: refresh what the readout needs.
    fn refresh_readout(&mut self) {
        if self.p.readout != ReadoutConfig::Kernel {
            if let Some(e) = self.learner.eval() {
                e.cluster_values(&mut self.cluster_values);
            }
        }
    }

    /// ε-greedy argmax of Q(s, ·), ties broken at random.
    fn choose(&mut self, s: &[f64]) -> Result<usize, AgentError> {
        let mut q = std::mem::take(&mut self.q);
        let mut known = std::mem::take(&mut self.known);
        let optimism = match self.p.readout {
            ReadoutConfig::Optimistic(o) => Some(o),
            ReadoutConfig::Kernel | ReadoutConfig::Normalised => None,
        };
        let optimistic = optimism.is_some();
        // the E-step of (s, a) follows on the same clusters: compute the distances once
        self.learner.prepare_query(s);
        self.q_known_into(s, &mut q, optimistic.then_some(&mut known[..]));
        self.known = known;
        if q.iter().any(|x| !x.is_finite()) {
            self.q = q;
            return Err(self.clock.non_finite("Q"));
        }
        let eps = self.p.epsilon.at(self.clock.total_steps());
        let choice = crate::agent::epsilon_greedy(&q, eps, &mut self.rng);
        let a = choice.action;
        if !choice.explored {
            self.max_abs_q = self.max_abs_q.max(q[a].abs());
            self.episode_choices += 1;
            if optimism.is_some_and(|o| self.known[a] < o.known_count()) {
                self.episode_unknown += 1;
            }
        }
        self.q = q;
        Ok(a)
    }

    fn record_time(&mut self, start: Instant) {
        let dt = start.elapsed().as_secs_f64();
        self.timing.steps += 1;
        self.timing.total_seconds += dt;
        self.timing.last_seconds = dt;
        self.timing.max_seconds = self.timing.max_seconds.max(dt);
    }

    fn weights_error(&self) -> AgentError {
        self.clock.non_finite("weights")
    }
}

impl Agent for OnlineEmAgent {
    fn method(&self) -> &str {
        "online-em"
    }

    fn begin_episode(&mut self, observation: &[f64]) -> Result<usize, AgentError> {
        let start = Instant::now();
        // an abandoned episode's open segment is dropped; the new one opens only once
        // its first action is chosen and learned from
        self.clock.restart();
        self.episode_choices = 0;
        self.episode_unknown = 0;
        self.clock.check(observation, self.p.mixture.dim())?;
        self.lambda_now = self.p.lambda.at(self.clock.episode() as u64);
        let a = self.choose(observation)?;
        self.learner
            .begin(observation, a, self.lambda_now)
            .map_err(|_| self.weights_error())?;
        self.refresh_readout();
        self.clock.open();
        self.record_time(start);
        Ok(a)
    }

    fn step(
        &mut self,
        reward: f64,
        observation: &[f64],
        terminated: bool,
        truncated: bool,
    ) -> Result<Option<usize>, AgentError> {
        self.clock.next_step()?;
        let start = Instant::now();
        if !reward.is_finite() {
            return Err(self.clock.non_finite("reward"));
        }
        self.clock.count_step();
        // the observation after an episode's last step is not looked at
        if terminated || truncated {
            self.learner
                .end(reward, terminated)
                .map_err(|_| self.weights_error())?;
            self.refresh_readout();
            self.clock.end();
            self.record_time(start);
            return Ok(None);
        }
        self.clock.check(observation, self.p.mixture.dim())?;
        let a = self.choose(observation)?;
        self.learner
            .next(reward, observation, a, self.lambda_now)
            .map_err(|_| self.weights_error())?;
        self.refresh_readout();
        self.record_time(start);
        Ok(Some(a))
    }

    fn q_values(&self, observation: &[f64], out: &mut [f64]) {
        if observation.len() != self.p.mixture.dim() {
            out.iter_mut().for_each(|x| *x = f64::NAN);
            return;
        }
        self.q_into(observation, out);
    }

    fn num_actions(&self) -> usize {
        self.num_actions
    }

    fn optimism(&self) -> Option<crate::agent::Optimism> {
        match self.p.readout() {
            ReadoutConfig::Optimistic(o) => Some(crate::agent::Optimism {
                value: o.optimistic_value(),
                gamma: self.p.gamma(),
                key: "optimistic_value",
            }),
            _ => None,
        }
    }

    fn diagnostics(&self) -> Diagnostics {
        let (solves, residual, ill) = match self.learner.evaluator() {
            Evaluator::Values(v) => (
                v.stats().solves,
                v.stats().residual,
                v.stats().capped + v.stats().singular_rows,
            ),
            Evaluator::Weights(e) => {
                let st = e.stats();
                (st.solves, st.residual, st.ill_conditioned)
            }
        };
        let values = self.values_spread();
        Diagnostics {
            basis_size: self.learner.mixture().len(),
            residual: (solves > 0).then_some(residual),
            max_abs_q: Some(self.max_abs_q),
            ill_conditioned_solves: ill,
            total_steps: self.clock.total_steps(),
            value_p10: values.map(|v| v.0),
            value_p90: values.map(|v| v.1),
            unknown_share: (self.p.readout.readout() == Readout::Optimistic
                && self.episode_choices > 0)
                .then(|| self.episode_unknown as f64 / self.episode_choices as f64),
        }
    }

    fn saved_state(&self) -> Option<super::learned::LearnedState> {
        let mix = self.learner.mixture();
        let k = mix.len();
        let mut weights = self.learner.weights().to_vec();
        weights.resize(k, 0.0);
        Some(super::learned::LearnedState::Clusters(
            super::learned::ClusterState {
                bounds_low: self.bounds.low.clone(),
                bounds_high: self.bounds.high.clone(),
                num_actions: self.num_actions,
                mixture: mix.state(),
                departures: (0..k).map(|j| self.learner.model().n(j)).collect(),
                weights,
                cluster_values: (self.p.readout.readout() != Readout::Kernel)
                    .then(|| self.values_for_readout().to_vec()),
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng as _;

    fn unit_box() -> Bounds {
        Bounds::new(vec![0.0, 0.0], vec![1.0, 1.0])
    }

    #[test]
    fn params_default_to_the_spec_and_reject_unknown_fields() {
        let p: OnlineEmParams = toml::from_str("").unwrap();
        assert_eq!(p, OnlineEmParams::default());
        assert_eq!(p.k_min, 0.7);
        assert_eq!(p.gamma, 0.99);
        let p: OnlineEmParams = toml::from_str(
            "floor = [0.05, 0.1]\nsigma0 = 0.05\nmax_clusters = 26\nupdate = \"soft\"",
        )
        .unwrap();
        let c = p.check(&unit_box(), 4).unwrap();
        assert!(
            (c.mixture.floor()[0] - 0.0025).abs() < 1e-15
                && (c.mixture.floor()[1] - 0.01).abs() < 1e-15
        );
        assert_eq!(c.mixture.max_clusters(), Some(26));
        let e = toml::from_str::<OnlineEmParams>("k_minn = 0.5").unwrap_err();
        assert!(e.to_string().contains("k_minn"));
    }

    /// The options removed in #27: an experiment table that names one is refused
    /// with the key and its finding; a saved agent's table (which named all six)
    /// loads when they hold the behaviour that was kept, and is refused otherwise.
    #[test]
    fn removed_options_are_refused_with_their_finding() {
        let table = |text: &str| -> toml::Table { toml::from_str(text).unwrap() };
        for (key, finding) in REMOVED {
            for text in [format!("{key} = 1"), format!("{key} = \"x\"\nk_min = 0.5")] {
                let e = OnlineEmParams::from_table(&table(&text)).unwrap_err();
                let msg = e.to_string();
                assert!(
                    msg.contains(&format!("`{key}` was removed in #27")),
                    "{msg}"
                );
                assert!(msg.contains(finding), "{msg}");
            }
        }
        let before = "model_decay = 1.0\nsweep_order = \"fifo\"\nrefine_backups = 0\n\
                      refine_tolerance = 1e-6\nbackup = \"policy\"\nstencil_refresh = 200\n\
                      k_min = 0.5";
        let p = OnlineEmParams::from_saved_table(&table(before)).unwrap();
        assert_eq!(
            p,
            OnlineEmParams {
                k_min: 0.5,
                ..OnlineEmParams::default()
            }
        );
        assert!(OnlineEmParams::from_table(&table(before)).is_err());
        for (text, key) in [
            ("model_decay = 0.9", "model_decay"),
            ("sweep_order = \"largest\"", "sweep_order"),
            ("refine_backups = 30", "refine_backups"),
            ("backup = \"greedy\"", "backup"),
        ] {
            let e = OnlineEmParams::from_saved_table(&table(text)).unwrap_err();
            assert!(
                e.to_string()
                    .contains(&format!("`{key}` was removed in #27")),
                "{e}"
            );
        }
    }

    #[test]
    fn invalid_params_name_the_field() {
        let b = unit_box();
        let bad = |f: fn(&mut OnlineEmParams)| {
            let mut p = OnlineEmParams::default();
            f(&mut p);
            OnlineEmAgent::new(&p, &b, 4, 0).unwrap_err().field
        };
        assert_eq!(bad(|p| p.gamma = 1.5), "gamma");
        assert_eq!(bad(|p| p.k_min = 0.0), "k_min");
        assert_eq!(bad(|p| p.floor = PerDim::Each(vec![0.1])), "floor");
        assert_eq!(bad(|p| p.sigma0 = PerDim::All(-1.0)), "sigma0");
        assert_eq!(bad(|p| p.epsilon.decay = 2.0), "epsilon.decay");
        assert_eq!(bad(|p| p.max_clusters = Some(0)), "max_clusters");
        assert_eq!(bad(|p| p.value_tolerance = 0.0), "value_tolerance");
        assert_eq!(bad(|p| p.bonus = -1.0), "bonus");
        assert_eq!(bad(|p| p.known_count = 0.0), "known_count");
        let bad_paper = |f: fn(&mut OnlineEmParams)| {
            let mut p = OnlineEmParams::paper();
            f(&mut p);
            OnlineEmAgent::new(&p, &b, 4, 0).unwrap_err().field
        };
        assert_eq!(bad_paper(|p| p.solve_every = 0), "solve_every");
        assert_eq!(bad_paper(|p| p.beta = f64::NAN), "beta");
        assert_eq!(bad_paper(|p| p.refactor_every = 0), "refactor_every");
    }

    /// The check reads only the chosen variants' fields: the presets become the
    /// evaluator and readout they name, each with its own fields, and a field of
    /// another variant is not read.
    #[test]
    fn check_builds_the_chosen_variants_with_their_fields() {
        use crate::cluster::learner::EvaluatorConfig;
        use crate::cluster::values::ValueMethod;
        let c = OnlineEmParams::default().check(&unit_box(), 4).unwrap();
        match c.evaluator() {
            EvaluatorConfig::Values(v) => {
                assert_eq!(v.tolerance(), 1e-5);
                assert_eq!(v.bonus(), 1.0);
                assert_eq!(v.method(), ValueMethod::Hybrid);
            }
            other => panic!("the default evaluates by values, got {other:?}"),
        }
        match c.readout() {
            ReadoutConfig::Optimistic(o) => assert_eq!(o.known_count(), 5.0),
            other => panic!("the default reads out optimistically, got {other:?}"),
        }
        let c = OnlineEmParams::paper().check(&unit_box(), 4).unwrap();
        match c.evaluator() {
            EvaluatorConfig::Weights(e) => {
                assert_eq!(e.tolerance(), 1e-15);
                assert_eq!(e.refactor_every(), 2000);
            }
            other => panic!("the paper preset solves Eq. 24, got {other:?}"),
        }
        assert_eq!(*c.readout(), ReadoutConfig::Kernel);
        // the values solver's fields are not read by Eq. 24's solver
        let p = OnlineEmParams {
            bonus: f64::NAN,
            max_backups: 0,
            known_count: -1.0,
            ..OnlineEmParams::paper()
        };
        assert_eq!(p.check(&unit_box(), 4).unwrap(), c);
    }

    /// A setting of one evaluator asked of a learner with the other is an error
    /// naming the setting, not a silent no-op.
    #[test]
    fn a_setting_of_the_other_evaluator_is_an_error() {
        use crate::cluster::values::ValueMethod;
        let mut values = OnlineEmAgent::new(&OnlineEmParams::default(), &unit_box(), 4, 0).unwrap();
        let mut weights = OnlineEmAgent::new(&OnlineEmParams::paper(), &unit_box(), 4, 0).unwrap();
        assert_eq!(
            values.set_solver(WeightsSolver::Dense).unwrap_err().setting,
            "solver"
        );
        assert_eq!(
            weights
                .set_value_method(ValueMethod::Sweep)
                .unwrap_err()
                .setting,
            "value_method"
        );
        assert_eq!(
            weights.set_max_backups(10).unwrap_err().setting,
            "max_backups"
        );
        values.set_value_method(ValueMethod::Sweep).unwrap();
        values.set_max_backups(10).unwrap();
        weights.set_solver(WeightsSolver::Dense).unwrap();
        assert_eq!(values.beta_in_use(), None);
        assert!(weights.beta_in_use().is_some());
    }

    /// A key of one variant set in a table that chose another is refused with the
    /// key and the variants that read it; the same key for its own variant loads.
    #[test]
    fn a_key_of_another_variant_is_refused_with_the_variant_that_reads_it() {
        let table = |text: &str| -> toml::Table { toml::from_str(text).unwrap() };
        for (text, key, reader) in [
            (
                "refactor_every = 100",
                "refactor_every",
                "solver = \"incremental\" or \"dense\"",
            ),
            (
                "solve_every = 2",
                "solve_every",
                "solver = \"incremental\" or \"dense\"",
            ),
            (
                "preset = \"paper\"\nbonus = 1.0",
                "bonus",
                "solver = \"values\"",
            ),
            (
                "preset = \"paper\"\nvalue_method = \"factored\"",
                "value_method",
                "solver = \"values\"",
            ),
            (
                "readout = \"normalised\"\nknown_count = 3",
                "known_count",
                "readout = \"optimistic\"",
            ),
            (
                "soft_threshold = 0.01",
                "soft_threshold",
                "update = \"soft\" or \"stepwise\"",
            ),
        ] {
            let e = OnlineEmParams::from_table(&table(text)).unwrap_err();
            assert_eq!(e.path, key, "{text}: {e}");
            assert!(e.message.contains(reader), "{text}: {e}");
        }
        for text in [
            "preset = \"paper\"\nrefactor_every = 100",
            "solver = \"dense\"\nbeta = 1e-5",
            "bonus = 2.0\nvalue_method = \"sweep\"",
            "readout = \"optimistic\"\nknown_count = 3",
            "update = \"soft\"\nsoft_threshold = 0.01",
        ] {
            OnlineEmParams::from_table(&table(text)).unwrap();
        }
    }

    /// The normalised readout (`docs/method.md` §4) at hand-computed sums: a
    /// kernel-weighted average of the clusters' values `(Φw)_j`, which are Φ's
    /// rows (Eq. 23) times the weights of Eq. 24.
    #[test]
    fn normalised_readout_is_the_kernel_weighted_average_of_the_cluster_values() {
        let p = OnlineEmParams {
            readout: Readout::Normalised,
            ..OnlineEmParams::paper()
        };
        let mut a = OnlineEmAgent::new(&p, &unit_box(), 3, 5).unwrap();
        let mut rng = rng_from_seed(9);
        for _ in 0..20 {
            let mut s = [rng.gen::<f64>(), rng.gen::<f64>()];
            a.begin_episode(&s).unwrap();
            for t in 0..30 {
                s = [
                    (s[0] + rng.gen_range(-0.08..0.08)).clamp(0.0, 1.0),
                    (s[1] + rng.gen_range(-0.08..0.08)).clamp(0.0, 1.0),
                ];
                let end = s[0] > 0.9 && s[1] > 0.9;
                if a.step(-1.0, &s, end, t == 29).unwrap().is_none() {
                    break;
                }
            }
        }
        let mix = a.learner().mixture();
        let k = mix.len();
        assert!(k > 5, "{k} clusters");
        let w = a.weights();
        let c = a.cluster_values();
        for j in 0..k {
            let cj: f64 = (0..k).map(|jp| mix.phi_entry(j, jp) * w[jp]).sum();
            assert!((c[j] - cj).abs() <= 1e-12 * cj.abs().max(1.0), "{j}");
        }
        let (lo, hi) = c
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
                (l.min(x), h.max(x))
            });
        let mut q = [0.0; 3];
        let mut q_kernel = [0.0; 3];
        for s in [[0.2, 0.3], [0.5, 0.5], [0.95, 0.1]] {
            a.q_values(&s, &mut q);
            cluster_q(mix, w, 3, &s, &mut q_kernel);
            for act in 0..3 {
                let (mut num, mut den) = (0.0, 0.0);
                for j in 0..k {
                    let kj = mix.gauss_kernel(&s, j) * mix.rho(j)[act];
                    num += kj * c[j];
                    den += kj;
                }
                assert!((q[act] - num / den).abs() <= 1e-12 * (num / den).abs().max(1.0));
                assert!(
                    q[act] >= lo - 1e-9 && q[act] <= hi + 1e-9,
                    "{q:?} outside [{lo}, {hi}]"
                );
            }
            assert_ne!(q, q_kernel, "the readouts should differ");
        }
        // where every kernel vanishes the readout is 0, not NaN
        a.q_values(&[1e6, -1e6], &mut q);
        assert_eq!(q, [0.0; 3]);
    }

    #[test]
    fn bad_input_gives_errors_not_panics() {
        let mut a = OnlineEmAgent::new(&OnlineEmParams::default(), &unit_box(), 4, 1).unwrap();
        assert_eq!(
            a.step(0.0, &[0.5, 0.5], false, false),
            Err(AgentError::NotInEpisode)
        );
        assert_eq!(
            a.begin_episode(&[0.5]),
            Err(AgentError::ObservationDim {
                found: 1,
                expected: 2
            })
        );
        assert!(matches!(
            a.begin_episode(&[f64::NAN, 0.5]),
            Err(AgentError::NonFinite { .. })
        ));
        a.begin_episode(&[0.5, 0.5]).unwrap();
        assert!(matches!(
            a.step(f64::INFINITY, &[0.5, 0.5], false, false),
            Err(AgentError::NonFinite { .. })
        ));
        assert!(matches!(
            a.step(-1.0, &[0.5, f64::NAN], false, false),
            Err(AgentError::NonFinite { .. })
        ));
        // an observation far outside the bounds is fine
        assert!(a.step(-1.0, &[1e6, -1e6], false, false).unwrap().is_some());
        assert_eq!(a.step(-1.0, &[0.0, 0.0], true, false).unwrap(), None);
        assert_eq!(a.method(), "online-em");
        let d = a.diagnostics();
        assert_eq!(d.basis_size, 2);
        assert!(d.residual.is_some());
        let p = OnlineEmParams {
            check_every: 0,
            ..OnlineEmParams::default()
        };
        let e = OnlineEmAgent::new(&p, &unit_box(), 4, 1).unwrap_err();
        assert!(e.to_string().contains("check_every"), "{e}");
        let p = OnlineEmParams {
            readout: Readout::Normalised,
            ..OnlineEmParams::default()
        };
        let e = OnlineEmAgent::new(&p, &unit_box(), MAX_READOUT_ACTIONS + 1, 1).unwrap_err();
        assert!(e.to_string().contains("readout"), "{e}");
    }
}
