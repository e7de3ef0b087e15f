//! LSTD(0) policy evaluation (Boyan 2002; the paper's Eq. 10) over an RBF grid.
//!
//! The evaluated policy is folded into the environment, which has one action, so the
//! features are `φ(s)` (one block) and `V(s) = Q(s, 0) = φ(s)ᵀ w`. Every transition adds
//! `A += φ(s) (φ(s) − γ φ(s'))ᵀ` and `b += φ(s) r`, with `φ(s') = 0` when `s'` is terminal
//! (a time-limit truncation bootstraps from `s'` as usual). The weights
//! `w = (A + δI)⁻¹ b` are recomputed after every episode (option: after every step);
//! the small ridge `δ` keeps the system solvable before every feature has been seen.
//!
//! **Ill-conditioned solves.** A solve is counted in
//! [`Diagnostics::ill_conditioned_solves`] when the ridge decides it: the smallest LU
//! pivot of `A + δI` is at most `10 δ` (A is singular or nearly so along some
//! direction), or the factorisation fails or is numerically singular (pivot ratio below
//! `1e-14`, e.g. for a tiny δ and a repeated feature). In the latter case the ridge of
//! that solve is raised, `δ' = max(δ, 1e-12 s) · 10^k` (`s` the mean |diagonal| of A),
//! `k = 0, 1, …, 12`, until the factorisation is sound; if none is, the previous weights
//! are kept. Non-finite weights, rewards or observations stop the trial with
//! [`AgentError::NonFinite`] naming the episode and step.

use crate::agent::clock::EpisodeClock;
use crate::agent::linalg::DenseLu;
use crate::agent::{Agent, AgentError, Diagnostics};
use crate::env::Bounds;
use crate::features::{RbfGrid, RbfGridParams, SparseVec};
use crate::params::{check_positive, check_range, ParamError};
use serde::{Deserialize, Serialize};

/// When LSTD recomputes its weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SolveEvery {
    /// After every episode (the default).
    #[default]
    Episode,
    /// After every step.
    Step,
}

/// Parameters of the LSTD agent (serde; validated by [`LstdAgent::new`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LstdParams {
    /// The feature map (one block).
    #[serde(default)]
    pub rbf: RbfGridParams,
    /// Discount factor (the paper's chain: 1).
    #[serde(default = "default_gamma")]
    pub gamma: f64,
    /// Ridge δ added to the diagonal of `A`.
    #[serde(default = "default_ridge")]
    pub ridge: f64,
    /// `episode` or `step`.
    #[serde(default)]
    pub solve_every: SolveEvery,
}

fn default_gamma() -> f64 {
    1.0
}
fn default_ridge() -> f64 {
    1e-3
}

impl Default for LstdParams {
    fn default() -> Self {
        LstdParams {
            rbf: RbfGridParams::default(),
            gamma: default_gamma(),
            ridge: default_ridge(),
            solve_every: SolveEvery::Episode,
        }
    }
}

impl LstdParams {
    /// Validates the parameters against the environment's bounds and actions (as
    /// [`LstdAgent::new`] does, and a saved agent's table is checked) and gives the RBF
    /// grid; the error names the field (`rbf.width`, `gamma`, `ridge`, …).
    pub fn check(&self, bounds: &Bounds, num_actions: usize) -> Result<RbfGrid, ParamError> {
        if num_actions != 1 {
            return Err(ParamError::new(
                "num_actions",
                num_actions,
                "1 (LSTD evaluates a policy folded into the environment, which then has one action)",
            ));
        }
        let grid = RbfGrid::new(&self.rbf, bounds, 1).map_err(|e| e.within("rbf"))?;
        check_range("gamma", self.gamma, 0.0, 1.0)?;
        check_positive("ridge", self.ridge)?;
        crate::features::rbf::check_dense_features(&grid)?;
        Ok(grid)
    }
}

/// LSTD(0) over Gaussian RBFs; method name `lstd`.
#[derive(Debug, Clone)]
pub struct LstdAgent {
    grid: RbfGrid,
    gamma: f64,
    ridge: f64,
    solve_every: SolveEvery,
    n: usize,
    /// `A` (row-major, without the ridge).
    a: Vec<f64>,
    b: Vec<f64>,
    w: Vec<f64>,
    cur: SparseVec,
    nxt: SparseVec,
    clock: EpisodeClock,
    lu: DenseLu,
    scratch: Vec<f64>,
    residual: Option<f64>,
    ill_conditioned: u64,
    rbf: RbfGridParams,
    bounds: Bounds,
}

impl LstdAgent {
    /// Validates the parameters and builds the agent for an environment with the given
    /// bounds and `num_actions` (which must be 1: the policy is folded into the
    /// environment). LSTD is deterministic; `seed` is accepted for the common constructor.
    pub fn new(
        params: &LstdParams,
        bounds: &Bounds,
        num_actions: usize,
        seed: u64,
    ) -> Result<LstdAgent, ParamError> {
        let _ = seed;
        let grid = params.check(bounds, num_actions)?;
        let (gamma, ridge) = (params.gamma, params.ridge);
        let n = grid.num_features();
        Ok(LstdAgent {
            grid,
            gamma,
            ridge,
            solve_every: params.solve_every,
            n,
            a: vec![0.0; n * n],
            b: vec![0.0; n],
            w: vec![0.0; n],
            cur: SparseVec::with_capacity(n),
            nxt: SparseVec::with_capacity(n),
            clock: EpisodeClock::default(),
            lu: DenseLu::default(),
            scratch: vec![0.0; n],
            residual: None,
            ill_conditioned: 0,
            rbf: params.rbf.clone(),
            bounds: bounds.clone(),
        })
    }

    /// The weights `w` (V(s) = φ(s)ᵀ w).
    pub fn weights(&self) -> &[f64] {
        &self.w
    }
    /// The feature map.
    pub fn grid(&self) -> &RbfGrid {
        &self.grid
    }
    /// `V(s)`.
    pub fn value(&self, s: &[f64]) -> f64 {
        let mut v = 0.0;
        self.grid.for_each_active(s, 0, |i, x| v += x * self.w[i]);
        v
    }

    /// Recomputes `w = (A + δI)⁻¹ b` (Eq. 10 with the ridge).
    fn solve(&mut self) -> Result<(), AgentError> {
        let n = self.n;
        self.scratch.clear();
        self.scratch.extend_from_slice(&self.a);
        // Re-use `scratch` as the ridged matrix (n² entries).
        let mut m = std::mem::take(&mut self.scratch);
        for i in 0..n {
            m[i * n + i] += self.ridge;
        }
        let sound = |lu: &DenseLu| {
            let (lo, hi) = lu.pivot_range();
            lo >= 1e-14 * hi
        };
        let mut ok = self.lu.factor(&m, n) && sound(&self.lu);
        if ok {
            if self.lu.pivot_range().0 <= 10.0 * self.ridge {
                self.ill_conditioned += 1;
            }
        } else {
            // Numerically singular even with the ridge: raise the ridge of this solve.
            self.ill_conditioned += 1;
            let mut s = (0..n).map(|i| self.a[i * n + i].abs()).sum::<f64>() / n.max(1) as f64;
            if !(s.is_finite() && s > 0.0) {
                s = 1.0;
            }
            let base = self.ridge.max(1e-12 * s);
            for k in 0..=12 {
                let ridge = base * 10f64.powi(k);
                for i in 0..n {
                    m[i * n + i] = self.a[i * n + i] + ridge;
                }
                if self.lu.factor(&m, n) && sound(&self.lu) {
                    ok = true;
                    break;
                }
            }
        }
        if !ok {
            // Nothing sound: keep the previous weights (counted above).
            self.scratch = m;
            return Ok(());
        }
        let mut w = std::mem::take(&mut self.w);
        w.copy_from_slice(&self.b);
        self.lu.solve(&mut w);
        if w.iter().any(|v| !v.is_finite()) {
            self.w = w;
            self.scratch = m;
            return Err(self.clock.non_finite("weights"));
        }
        // Relative residual ‖(A + δI) w − b‖ / ‖b‖.
        let (mut r2, mut b2) = (0.0, 0.0);
        for i in 0..n {
            let row = &m[i * n..i * n + n];
            let r: f64 = row.iter().zip(&w).map(|(x, y)| x * y).sum::<f64>() - self.b[i];
            r2 += r * r;
            b2 += self.b[i] * self.b[i];
        }
        self.residual = Some(if b2 > 0.0 {
            (r2 / b2).sqrt()
        } else {
            r2.sqrt()
        });
        self.w = w;
        self.scratch = m;
        Ok(())
    }
}

impl Agent for LstdAgent {
    fn method(&self) -> &str {
        "lstd"
    }

    fn begin_episode(&mut self, observation: &[f64]) -> Result<usize, AgentError> {
        self.clock.begin(observation, self.grid.dim())?;
        self.grid.eval_sparse(observation, 0, &mut self.cur);
        Ok(0)
    }

    fn step(
        &mut self,
        reward: f64,
        observation: &[f64],
        terminated: bool,
        truncated: bool,
    ) -> Result<Option<usize>, AgentError> {
        self.clock.step(reward, observation, self.grid.dim())?;
        if terminated {
            self.nxt.clear(); // φ of the terminal state is 0
        } else {
            self.grid.eval_sparse(observation, 0, &mut self.nxt);
        }
        let n = self.n;
        // A += φ φᵀ − γ φ φ'ᵀ ; b += φ r.
        for (i, ui) in self.cur.iter() {
            let row = &mut self.a[i * n..i * n + n];
            for (j, vj) in self.cur.iter() {
                row[j] += ui * vj;
            }
            for (j, vj) in self.nxt.iter() {
                row[j] -= self.gamma * ui * vj;
            }
            self.b[i] += ui * reward;
        }
        self.clock.count_step();
        std::mem::swap(&mut self.cur, &mut self.nxt);
        let done = terminated || truncated;
        if self.solve_every == SolveEvery::Step || done {
            self.solve()?;
        }
        if done {
            self.clock.end();
            Ok(None)
        } else {
            Ok(Some(0))
        }
    }

    fn q_values(&self, observation: &[f64], out: &mut [f64]) {
        out[0] = if observation.len() == self.grid.dim() {
            self.value(observation)
        } else {
            f64::NAN
        };
    }

    fn num_actions(&self) -> usize {
        1
    }

    fn diagnostics(&self) -> Diagnostics {
        Diagnostics {
            basis_size: self.n,
            residual: self.residual,
            max_abs_q: None,
            ill_conditioned_solves: self.ill_conditioned,
            total_steps: self.clock.total_steps(),
            ..Diagnostics::default()
        }
    }

    fn saved_state(&self) -> Option<crate::agent::learned::LearnedState> {
        Some(crate::agent::learned::LearnedState::Linear(
            crate::agent::learned::LinearState {
                bounds_low: self.bounds.low.clone(),
                bounds_high: self.bounds.high.clone(),
                num_actions: 1,
                rbf: self.rbf.clone(),
                theta: self.w.clone(),
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_are_checked() {
        let b = Bounds::new(vec![0.0], vec![13.0]);
        assert_eq!(
            LstdAgent::new(&LstdParams::default(), &b, 2, 0)
                .unwrap_err()
                .field,
            "num_actions"
        );
        let p = LstdParams {
            gamma: 1.5,
            ..Default::default()
        };
        assert_eq!(LstdAgent::new(&p, &b, 1, 0).unwrap_err().field, "gamma");
        let p = LstdParams {
            ridge: 0.0,
            ..Default::default()
        };
        assert_eq!(LstdAgent::new(&p, &b, 1, 0).unwrap_err().field, "ridge");
        let p = LstdParams {
            rbf: RbfGridParams {
                width: -1.0,
                ..Default::default()
            },
            ..Default::default()
        };
        assert_eq!(LstdAgent::new(&p, &b, 1, 0).unwrap_err().field, "rbf.width");
        let p: LstdParams =
            toml::from_str("gamma = 1.0\nsolve_every = \"step\"\n[rbf]\ncounts = [13]").unwrap();
        assert_eq!(p.solve_every, SolveEvery::Step);
        assert!(toml::from_str::<LstdParams>("gama = 1.0").is_err());
    }

    /// A two-state chain 2 → 1 → end with rewards −1, −2 and tabular features:
    /// LSTD must give V(2) = −3, V(1) = −2 (up to the ridge).
    #[test]
    fn tabular_chain_is_solved_exactly() {
        let b = Bounds::new(vec![0.0], vec![3.0]);
        // width 0.01 spacing: the kernels do not overlap at integer states.
        let p = LstdParams {
            rbf: RbfGridParams {
                threshold: 0.0,
                ..RbfGridParams::explicit_1d(vec![1.0, 2.0], 0.01)
            },
            ridge: 1e-9,
            ..Default::default()
        };
        let mut agent = LstdAgent::new(&p, &b, 1, 0).unwrap();
        for _ in 0..3 {
            assert_eq!(agent.begin_episode(&[2.0]).unwrap(), 0);
            assert_eq!(agent.step(-1.0, &[1.0], false, false).unwrap(), Some(0));
            assert_eq!(agent.step(-2.0, &[0.0], true, false).unwrap(), None);
        }
        assert!(
            (agent.value(&[2.0]) + 3.0).abs() < 1e-6,
            "{}",
            agent.value(&[2.0])
        );
        assert!((agent.value(&[1.0]) + 2.0).abs() < 1e-6);
        assert_eq!(
            agent.step(0.0, &[1.0], false, false),
            Err(AgentError::NotInEpisode)
        );
        assert!(matches!(
            agent.begin_episode(&[1.0, 2.0]),
            Err(AgentError::ObservationDim { .. })
        ));
        let d = agent.diagnostics();
        assert_eq!((d.basis_size, d.total_steps), (2, 6));
        assert!(d.residual.unwrap() < 1e-12);
    }

    /// A truncated episode bootstraps from its last state instead of treating it as terminal.
    #[test]
    fn truncation_bootstraps() {
        let b = Bounds::new(vec![0.0], vec![3.0]);
        let p = LstdParams {
            rbf: RbfGridParams {
                threshold: 0.0,
                ..RbfGridParams::explicit_1d(vec![1.0, 2.0], 0.01)
            },
            ridge: 1e-9,
            gamma: 0.5,
            ..Default::default()
        };
        let mut agent = LstdAgent::new(&p, &b, 1, 0).unwrap();
        // State 1 always gives −2 and ends; state 2 gives −1 and moves to 1, but the
        // episode is truncated there: V(2) = −1 + 0.5 · V(1) = −2, not −1.
        for _ in 0..2 {
            agent.begin_episode(&[1.0]).unwrap();
            agent.step(-2.0, &[0.0], true, false).unwrap();
            agent.begin_episode(&[2.0]).unwrap();
            assert_eq!(agent.step(-1.0, &[1.0], false, true).unwrap(), None);
        }
        assert!(
            (agent.value(&[2.0]) + 2.0).abs() < 1e-6,
            "{}",
            agent.value(&[2.0])
        );
    }
}
