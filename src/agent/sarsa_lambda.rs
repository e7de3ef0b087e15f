//! Sarsa(λ) with replacing traces over a tile coding: the canonical baseline (Sutton &
//! Barto, 2nd ed., §10.1 and the pseudocode box of §12.7, their Mountain Car learner).
//!
//! `Q(s, a) = Σ_{i ∈ F(s,a)} w_i`, `F(s, a)` the `T` active tiles of `s` in action block `a`
//! ([`TileCoding`]); the weights start at zero (optimistic when the rewards are ≤ 0). After
//! action `A` in `S` gave `R` and `S'`:
//!
//! ```text
//! δ ← R − Σ_{i∈F(S,A)} w_i;   z_i ← 1 for i ∈ F(S,A)          (replacing traces)
//! S' terminal:   w ← w + α δ z; the episode ends
//! otherwise:     A' ← ε-greedy(Q(S', ·)); δ ← δ + γ Σ_{i∈F(S',A')} w_i
//!                w ← w + α δ z;  z ← γλ z;  S ← S', A ← A'
//! ```
//!
//! with `α = alpha / T` (`alpha` is given per tiling, the textbook's "α = 0.5/8"). The
//! greedy choice breaks ties at random from the agent's seeded stream (with `ε = 0` and
//! zero weights the first choices are random). **Truncation.** At a time limit the state
//! `S'` is not terminal: the last update bootstraps from `S'` and an action `A'` chosen
//! there as above (it is never taken), then the traces are reset with the episode.
//!
//! **Cost.** The non-zero traces are kept in a list (the dense trace vector is cleared
//! through it, lazily, at the end of an episode), and a trace that decays below
//! `trace_min` is set to zero and dropped, so a step costs `O(T·M)` for the Q values plus
//! the live traces, at most `T · ⌈ln(trace_min)/ln(γλ)⌉` — independent of the number of
//! tiles. `trace_min = 0` keeps every trace until it underflows to zero (the exact update;
//! each dropped trace changes an update by less than `α |δ| trace_min`).
//!
//! Non-finite rewards, observations, Q values or TD errors stop the trial with
//! [`AgentError::NonFinite`] naming the episode and step.

use crate::agent::clock::EpisodeClock;
use crate::agent::{Agent, AgentError, Diagnostics};
use crate::env::Bounds;
use crate::features::{TileCoding, TileCodingParams};
use crate::params::{check_range, ParamError};
use crate::schedule::Geometric;
use crate::seed::{rng_from_seed, Rng};
use serde::{Deserialize, Serialize};

/// Parameters of Sarsa(λ) (serde; validated by [`SarsaLambdaParams::check`]). The
/// defaults are the canonical Mountain Car settings: 8 tilings of 8 × 8 tiles over the
/// domain's bounds, `alpha = 0.5` (per tiling: the step is 0.5/8), λ = 0.9, ε = 0, γ = 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SarsaLambdaParams {
    /// The tile coding (replicated per action).
    #[serde(default)]
    pub tiles: TileCodingParams,
    /// The step size per tiling: each weight moves by `alpha / tilings · δ · z` (the
    /// textbook's "α × number of tilings", which its Fig. 12.10 varies up to 2; a step too
    /// large for the domain diverges, and stops the trial with a non-finite error).
    #[serde(default = "default_alpha")]
    pub alpha: f64,
    /// The trace decay λ.
    #[serde(default = "default_lambda")]
    pub lambda: f64,
    /// The discount factor γ.
    #[serde(default = "default_gamma")]
    pub gamma: f64,
    /// ε-greedy schedule per step (default: ε = 0, greedy with random ties).
    #[serde(default = "default_epsilon")]
    pub epsilon: Geometric,
    /// Traces that decay below this are set to zero and dropped (0: only at underflow).
    #[serde(default = "default_trace_min")]
    pub trace_min: f64,
}

fn default_alpha() -> f64 {
    0.5
}
fn default_lambda() -> f64 {
    0.9
}
fn default_gamma() -> f64 {
    1.0
}
fn default_epsilon() -> Geometric {
    Geometric::constant(0.0)
}
fn default_trace_min() -> f64 {
    1e-4
}

impl Default for SarsaLambdaParams {
    fn default() -> Self {
        SarsaLambdaParams {
            tiles: TileCodingParams::default(),
            alpha: default_alpha(),
            lambda: default_lambda(),
            gamma: default_gamma(),
            epsilon: default_epsilon(),
            trace_min: default_trace_min(),
        }
    }
}

/// Validated parameters for one environment (the tile coding built).
///
/// Built only by [`SarsaLambdaParams::check`]; the fields are read through the accessors.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedSarsaLambda {
    coding: TileCoding,
    /// `alpha / T`.
    step: f64,
    lambda: f64,
    gamma: f64,
    epsilon: Geometric,
    trace_min: f64,
}

impl CheckedSarsaLambda {
    /// The tile coding built for the environment.
    pub fn coding(&self) -> &TileCoding {
        &self.coding
    }

    /// Each weight's step, `alpha / tilings`.
    pub fn step(&self) -> f64 {
        self.step
    }

    pub fn lambda(&self) -> f64 {
        self.lambda
    }

    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    pub fn epsilon(&self) -> Geometric {
        self.epsilon
    }

    pub fn trace_min(&self) -> f64 {
        self.trace_min
    }
}

impl SarsaLambdaParams {
    /// Validates the parameters against the environment's bounds and actions; the error
    /// names the field (`tiles.tilings`, `alpha`, `lambda`, `gamma`, `epsilon.initial`, …).
    pub fn check(
        &self,
        bounds: &Bounds,
        num_actions: usize,
    ) -> Result<CheckedSarsaLambda, ParamError> {
        if num_actions == 0 {
            return Err(ParamError::new("num_actions", 0, "an integer >= 1"));
        }
        let coding =
            TileCoding::new(&self.tiles, bounds, num_actions).map_err(|e| e.within("tiles"))?;
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return Err(ParamError::new(
                "alpha",
                self.alpha,
                "a finite number > 0 (the step per tiling; each weight's step is alpha / tilings)",
            ));
        }
        let lambda = check_range("lambda", self.lambda, 0.0, 1.0)?;
        let gamma = check_range("gamma", self.gamma, 0.0, 1.0)?;
        let epsilon = self.epsilon.check("epsilon")?;
        if !(self.trace_min.is_finite() && self.trace_min >= 0.0 && self.trace_min < 1.0) {
            return Err(ParamError::new(
                "trace_min",
                self.trace_min,
                "a finite number in [0, 1)",
            ));
        }
        Ok(CheckedSarsaLambda {
            step: self.alpha / coding.tilings() as f64,
            coding,
            lambda,
            gamma,
            epsilon,
            trace_min: self.trace_min,
        })
    }
}

/// Sarsa(λ) with replacing traces over a tile coding; method name `sarsa-lambda`.
#[derive(Debug, Clone)]
pub struct SarsaLambdaAgent {
    coding: TileCoding,
    block: usize,
    num_actions: usize,
    step: f64,
    gamma: f64,
    /// γλ.
    decay: f64,
    epsilon: Geometric,
    trace_min: f64,
    w: Vec<f64>,
    /// Traces (dense); non-zero exactly at the indices in `live`.
    z: Vec<f64>,
    live: Vec<usize>,
    /// Active tiles of the current state (block 0) and of the next.
    cur: Vec<usize>,
    nxt: Vec<usize>,
    action: usize,
    q: Vec<f64>,
    rng: Rng,
    clock: EpisodeClock,
    max_abs_q: f64,
    tiles: TileCodingParams,
    bounds: Bounds,
}

/// `Q(s, b) = Σ_{i ∈ F(s, b)} w_i` for every block `b < out.len()` (tilings summed in
/// order). The trained agent and a loaded [`SavedPolicy`](super::saved::SavedPolicy)
/// call this, so their Q values agree exactly.
pub fn tile_q(coding: &TileCoding, w: &[f64], observation: &[f64], out: &mut [f64]) {
    out.fill(0.0);
    let block = coding.block_len();
    coding.for_each_active(observation, 0, |i| {
        for (b, o) in out.iter_mut().enumerate() {
            *o += w[b * block + i];
        }
    });
}

impl SarsaLambdaAgent {
    /// Validates the parameters and builds the agent; `seed` drives exploration and
    /// tie-breaking.
    pub fn new(
        params: &SarsaLambdaParams,
        bounds: &Bounds,
        num_actions: usize,
        seed: u64,
    ) -> Result<SarsaLambdaAgent, ParamError> {
        let c = params.check(bounds, num_actions)?;
        let n = c.coding.num_features();
        let t = c.coding.tilings();
        Ok(SarsaLambdaAgent {
            block: c.coding.block_len(),
            num_actions,
            step: c.step,
            gamma: c.gamma,
            decay: c.gamma * c.lambda,
            epsilon: c.epsilon,
            trace_min: c.trace_min,
            w: vec![0.0; n],
            z: vec![0.0; n],
            live: Vec::with_capacity(n.min(4096)),
            cur: vec![0; t],
            nxt: vec![0; t],
            action: 0,
            q: vec![0.0; num_actions],
            rng: rng_from_seed(seed),
            clock: EpisodeClock::default(),
            max_abs_q: 0.0,
            tiles: params.tiles.clone(),
            bounds: bounds.clone(),
            coding: c.coding,
        })
    }

    /// The weights `w` (action blocks in order).
    pub fn weights(&self) -> &[f64] {
        &self.w
    }
    /// The eligibility traces (dense).
    pub fn traces(&self) -> &[f64] {
        &self.z
    }
    /// The number of non-zero traces.
    pub fn live_traces(&self) -> usize {
        self.live.len()
    }
    /// The tile coding.
    pub fn coding(&self) -> &TileCoding {
        &self.coding
    }
    /// The step per weight, `alpha / T`.
    pub fn step_size(&self) -> f64 {
        self.step
    }
    /// The current exploration probability.
    pub fn epsilon(&self) -> f64 {
        self.epsilon.at(self.clock.total_steps())
    }

    /// Zeroes the live traces (the dense vector is touched only where it is non-zero).
    fn clear_traces(&mut self) {
        for &i in &self.live {
            self.z[i] = 0.0;
        }
        self.live.clear();
    }

    /// ε-greedy at the state whose block-0 tiles are `tiles`, ties at random; fills `q`.
    fn behaviour(&mut self, use_cur: bool) -> Result<usize, AgentError> {
        let tiles = if use_cur { &self.cur } else { &self.nxt };
        self.q.fill(0.0);
        for &i in tiles {
            for (b, q) in self.q.iter_mut().enumerate() {
                *q += self.w[b * self.block + i];
            }
        }
        if self.q.iter().any(|q| !q.is_finite()) {
            return Err(self.clock.non_finite("Q"));
        }
        let eps = self.epsilon.at(self.clock.total_steps());
        let choice = crate::agent::epsilon_greedy(&self.q, eps, &mut self.rng);
        if !choice.explored {
            self.max_abs_q = self.max_abs_q.max(self.q[choice.action].abs());
        }
        Ok(choice.action)
    }
}

impl Agent for SarsaLambdaAgent {
    fn method(&self) -> &str {
        "sarsa-lambda"
    }

    fn begin_episode(&mut self, observation: &[f64]) -> Result<usize, AgentError> {
        self.clear_traces();
        self.clock.begin(observation, self.coding.dim())?;
        self.coding.active(observation, 0, &mut self.cur);
        self.action = self.behaviour(true)?;
        Ok(self.action)
    }

    fn step(
        &mut self,
        reward: f64,
        observation: &[f64],
        terminated: bool,
        truncated: bool,
    ) -> Result<Option<usize>, AgentError> {
        self.clock.step(reward, observation, self.coding.dim())?;
        // δ = R − Q(S, A); replacing traces on F(S, A).
        let off = self.action * self.block;
        let mut delta = reward;
        for &i in &self.cur {
            let j = off + i;
            delta -= self.w[j];
            if self.z[j] == 0.0 {
                self.live.push(j);
            }
            self.z[j] = 1.0;
        }
        // Bootstrap from (S', A') unless S' is terminal (a truncation bootstraps too).
        let mut next = None;
        if !terminated {
            self.coding.active(observation, 0, &mut self.nxt);
            let a = self.behaviour(false)?;
            delta += self.gamma * self.q[a];
            next = Some(a);
        }
        if !delta.is_finite() {
            return Err(self.clock.non_finite("TD error"));
        }
        // w += α δ z; z ← γλ z, dropping traces below trace_min.
        let sd = self.step * delta;
        let (w, z, decay, min) = (&mut self.w, &mut self.z, self.decay, self.trace_min);
        self.live.retain(|&j| {
            w[j] += sd * z[j];
            let zj = z[j] * decay;
            if zj > min {
                z[j] = zj;
                true
            } else {
                z[j] = 0.0;
                false
            }
        });
        self.clock.count_step();
        match next {
            Some(a) if !truncated => {
                std::mem::swap(&mut self.cur, &mut self.nxt);
                self.action = a;
                Ok(Some(a))
            }
            _ => {
                self.clear_traces();
                self.clock.end();
                Ok(None)
            }
        }
    }

    fn q_values(&self, observation: &[f64], out: &mut [f64]) {
        if observation.len() != self.coding.dim() {
            out.fill(f64::NAN);
            return;
        }
        tile_q(&self.coding, &self.w, observation, out);
    }

    fn num_actions(&self) -> usize {
        self.num_actions
    }

    fn diagnostics(&self) -> Diagnostics {
        Diagnostics {
            basis_size: self.coding.num_features(),
            residual: None,
            max_abs_q: Some(self.max_abs_q),
            ill_conditioned_solves: 0,
            total_steps: self.clock.total_steps(),
            ..Diagnostics::default()
        }
    }

    fn saved_state(&self) -> Option<super::learned::LearnedState> {
        Some(super::learned::LearnedState::Tiles(
            super::learned::TileState {
                bounds_low: self.bounds.low.clone(),
                bounds_high: self.bounds.high.clone(),
                num_actions: self.num_actions,
                tiles: self.tiles.clone(),
                weights: self.w.clone(),
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Bounds {
        Bounds::new(vec![0.0, 0.0], vec![1.0, 1.0])
    }

    #[test]
    fn agent_is_send() {
        fn is_send<T: Send>() {}
        is_send::<SarsaLambdaAgent>();
    }

    #[test]
    fn defaults_are_the_canonical_settings() {
        let p = SarsaLambdaParams::default();
        assert_eq!((p.tiles.tilings, p.tiles.tiles.clone()), (8, vec![8]));
        assert_eq!((p.alpha, p.lambda, p.gamma), (0.5, 0.9, 1.0));
        assert_eq!(p.epsilon, Geometric::constant(0.0));
        let c = p.check(&square(), 3).unwrap();
        assert_eq!(c.step, 0.5 / 8.0);
        let p: SarsaLambdaParams =
            toml::from_str("alpha = 0.3\n[tiles]\ntilings = 4\ntiles = [10]").unwrap();
        assert_eq!((p.alpha, p.tiles.tilings, p.lambda), (0.3, 4, 0.9));
        assert_eq!(p.check(&square(), 4).unwrap().step, 0.3 / 4.0);
        assert!(toml::from_str::<SarsaLambdaParams>("lamda = 0.5").is_err());
    }

    #[test]
    fn parameters_are_checked_and_named() {
        let b = square();
        let err = |p: SarsaLambdaParams| SarsaLambdaAgent::new(&p, &b, 4, 0).unwrap_err().field;
        let ok = SarsaLambdaParams::default();
        assert_eq!(
            err(SarsaLambdaParams {
                alpha: 0.0,
                ..ok.clone()
            }),
            "alpha"
        );
        assert_eq!(
            err(SarsaLambdaParams {
                alpha: f64::NAN,
                ..ok.clone()
            }),
            "alpha"
        );
        assert_eq!(
            err(SarsaLambdaParams {
                lambda: 1.5,
                ..ok.clone()
            }),
            "lambda"
        );
        assert_eq!(
            err(SarsaLambdaParams {
                gamma: -0.1,
                ..ok.clone()
            }),
            "gamma"
        );
        assert_eq!(
            err(SarsaLambdaParams {
                epsilon: Geometric::constant(2.0),
                ..ok.clone()
            }),
            "epsilon.initial"
        );
        assert_eq!(
            err(SarsaLambdaParams {
                trace_min: 1.0,
                ..ok.clone()
            }),
            "trace_min"
        );
        assert_eq!(
            err(SarsaLambdaParams {
                tiles: TileCodingParams {
                    tilings: 0,
                    ..Default::default()
                },
                ..ok.clone()
            }),
            "tiles.tilings"
        );
        assert_eq!(
            SarsaLambdaAgent::new(&ok, &b, 0, 0).unwrap_err().field,
            "num_actions"
        );
    }

    #[test]
    fn non_finite_inputs_are_errors() {
        let mut a = SarsaLambdaAgent::new(&SarsaLambdaParams::default(), &square(), 2, 1).unwrap();
        assert_eq!(
            a.step(0.0, &[0.5, 0.5], false, false),
            Err(AgentError::NotInEpisode)
        );
        assert!(matches!(
            a.begin_episode(&[f64::NAN, 0.5]),
            Err(AgentError::NonFinite { .. })
        ));
        a.begin_episode(&[0.5, 0.5]).unwrap();
        match a.step(f64::INFINITY, &[0.5, 0.5], false, false) {
            Err(AgentError::NonFinite { quantity, .. }) => assert_eq!(quantity, "reward"),
            other => panic!("{other:?}"),
        }
        a.begin_episode(&[0.5, 0.5]).unwrap();
        assert!(matches!(
            a.step(-1.0, &[0.5], false, false),
            Err(AgentError::ObservationDim { .. })
        ));
        // Huge rewards overflow the weights: the next TD error is not finite, an error.
        let mut a = SarsaLambdaAgent::new(&SarsaLambdaParams::default(), &square(), 1, 1).unwrap();
        a.begin_episode(&[0.5, 0.5]).unwrap();
        let mut failed = None;
        for _ in 0..5000 {
            match a.step(-f64::MAX, &[0.5, 0.5], false, false) {
                Ok(_) => {}
                Err(e) => {
                    failed = Some(e);
                    break;
                }
            }
        }
        assert!(
            matches!(failed, Some(AgentError::NonFinite { .. })),
            "{failed:?}"
        );
    }
}
