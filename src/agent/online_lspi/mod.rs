//! Online LSPI (Buşoniu, Ernst, De Schutter & Babuška, ACC 2010) over Gaussian RBF grids.
//!
//! `Q(s, a) = φ(s, a)ᵀ θ` with one RBF block per action ([`RbfGrid`]). Every step adds the
//! transition `(s, a, r, s')` to the never-reset statistics
//! `Γ += φ φᵀ`, `Λ += φ φ(s', h(s'))ᵀ`, `z += φ r`, where `h` is the current greedy policy
//! (ties to the lowest action) and `φ(s', ·) = 0` when `s'` is terminal — an absorbing state
//! is never bootstrapped from; a time-limit truncation is not terminal and bootstraps as
//! usual. Every `K_θ` steps (`update_every`, paper: 10) the agent solves
//! `(Γ − γΛ + δI) θ = z` and so makes `h` greedy in the new `θ`. Behaviour is ε-greedy with
//! `ε_k = ε₀ · ε_dᵏ` (paper: ε₀ = 1, ε_d = 0.9962 per step), greedy ties broken at random
//! from the agent's seeded stream.
//!
//! **The fast solve.** `M = Γ − γΛ + δI` receives one rank-1 update `φ vᵀ` per step, with
//! `v = φ − γ φ(s', h(s'))`, both sparse. The default solver (`woodbury`) keeps an explicit
//! inverse `B = M_ref⁻¹` of the matrix at the last refresh and the updates since,
//! `M = M_ref + U Vᵀ` (rank `r`): per step it appends the column `B u` of `W = B U` (a sum
//! of `nnz(φ)` columns of `B`) and one row and column of the `r × r` capacitance matrix
//! `C = I + Vᵀ W`, and keeps `g = B z` current. A solve is then Woodbury's identity,
//! `θ = g − W C⁻¹ (Vᵀ g)`, at `O(n r + r³)`. Once `r` reaches `refresh_rank` the updates are
//! folded into `B ← B − W C⁻¹ (Vᵀ B)` (one rank-`r` matrix product, `O(n² r)`, so `O(n²)`
//! amortised per step at near-peak flop rate instead of a memory-bound Sherman–Morrison
//! pass every step).
//!
//! **Accuracy.** Every solve estimates the relative residual `‖Mθ − z‖/‖z‖` in `O(n)` from
//! 8 Rademacher probes `w_p` whose `Mᵀ w_p` and `w_pᵀ z` are kept current per step
//! (`E[(w_pᵀ r)²] = ‖r‖²`). When the estimate exceeds `residual_tolerance`, and at every
//! refresh, the residual is computed exactly against the dense `M` and θ is refined
//! (`θ += M_W⁻¹ (z − Mθ)`, at most twice; a refinement is confirmed by the probe
//! estimate when that is below a quarter of the tolerance, else exactly, and its
//! correction is carried into `g` so that the next solves do not repeat the error
//! of `B`); if it is still above the tolerance the agent
//! re-inverts `M` densely (LU) and counts the event in
//! [`Diagnostics::ill_conditioned_solves`]; [`Diagnostics::residual`] holds the last exact
//! residual or, between exact checks, the last probe estimate. The `dense` solver (an LU solve of `M` every
//! `K_θ` steps, allocating) is the reference.
//!
//! **Singular systems.** When a dense solve of `M` (the `dense` solver, or the
//! Woodbury fallback) gives a non-finite θ or a relative residual above `1e-4`, `M` is
//! numerically singular even with the ridge (e.g. a tiny δ and a repeated feature): the
//! ridge is raised for good, `δ' = max(δ, 1e-12 s) · 10^k` (`s` the mean |diagonal| of
//! `M`), `k = 0, 1, …, 12`, until the solve is sound, and the event is counted in
//! [`Diagnostics::ill_conditioned_solves`]. Non-finite θ, Q, rewards or observations
//! stop the trial with [`AgentError::NonFinite`] naming the episode and step.

mod woodbury;

use woodbury::{SolverState, Woodbury, PROBES, PROBE_ACCEPT, SINGULAR_RESIDUAL};

use crate::agent::clock::EpisodeClock;
use crate::agent::linalg::DenseLu;
use crate::agent::{argmax_first, Agent, AgentError, Diagnostics};
use crate::env::Bounds;
use crate::features::{RbfGrid, RbfGridParams, SparseVec};
use crate::params::{check_at_least, check_positive, check_range, ParamError};
use crate::schedule::Geometric;
use crate::seed::{derive_seed, rng_from_seed, Rng};
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Accum, Mat, MatRef, Par};
use rand::Rng as _;
use serde::{Deserialize, Serialize};

/// How the agent solves `(Γ − γΛ + δI) θ = z`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LspiSolver {
    /// Explicit inverse with low-rank (Woodbury) updates and periodic refreshes (fast).
    #[default]
    Woodbury,
    /// A dense LU solve every `update_every` steps (the reference; slow for large grids).
    Dense,
}

/// Parameters of online LSPI (serde; validated by [`OnlineLspiAgent::new`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnlineLspiParams {
    /// The RBF grid (replicated per action).
    #[serde(default)]
    pub rbf: RbfGridParams,
    /// Discount factor: 0.99 by default for control; the paper's value is 1.
    #[serde(default = "default_gamma")]
    pub gamma: f64,
    /// Ridge δ on the diagonal of `Γ − γΛ`.
    #[serde(default = "default_ridge")]
    pub ridge: f64,
    /// `K_θ`: steps between solves (policy improvements).
    #[serde(default = "default_update_every")]
    pub update_every: usize,
    /// ε-greedy schedule per step.
    #[serde(default = "default_epsilon")]
    pub epsilon: Geometric,
    /// `woodbury` (default) or `dense`.
    #[serde(default)]
    pub solver: LspiSolver,
    /// Woodbury: steps of low-rank updates folded into the inverse at a time.
    #[serde(default = "default_refresh_rank")]
    pub refresh_rank: usize,
    /// Woodbury: estimate the residual at every solve from 8 random probes kept current
    /// per step (O(n) per solve), and compute it exactly (one dense product with `M`) and
    /// refine when the estimate exceeds the tolerance; otherwise only at refreshes.
    #[serde(default = "default_true")]
    pub check_every_solve: bool,
    /// Relative residual above which θ is refined, then the inverse rebuilt densely.
    #[serde(default = "default_residual_tolerance")]
    pub residual_tolerance: f64,
}

fn default_gamma() -> f64 {
    0.99
}
fn default_ridge() -> f64 {
    1e-3
}
fn default_update_every() -> usize {
    10
}
fn default_epsilon() -> Geometric {
    Geometric {
        initial: 1.0,
        decay: 0.9962,
        min: 0.0,
    }
}
fn default_true() -> bool {
    true
}
/// The largest Woodbury rank between refreshes (`refresh_rank` rounded up to a
/// multiple of `update_every`): its buffers are n × rank and rank × rank.
pub const MAX_WOODBURY_RANK: usize = 4096;

fn default_refresh_rank() -> usize {
    100
}
fn default_residual_tolerance() -> f64 {
    1e-10
}

impl Default for OnlineLspiParams {
    fn default() -> Self {
        OnlineLspiParams {
            rbf: RbfGridParams::default(),
            gamma: default_gamma(),
            ridge: default_ridge(),
            update_every: default_update_every(),
            epsilon: default_epsilon(),
            solver: LspiSolver::Woodbury,
            refresh_rank: default_refresh_rank(),
            check_every_solve: true,
            residual_tolerance: default_residual_tolerance(),
        }
    }
}

impl OnlineLspiParams {
    /// Validates the parameters against the environment's bounds and actions (as
    /// [`OnlineLspiAgent::new`] does, and a saved agent's table is checked) and gives the
    /// RBF grid; the error names the field (`rbf.width`, `gamma`, `refresh_rank`, …).
    pub fn check(&self, bounds: &Bounds, num_actions: usize) -> Result<RbfGrid, ParamError> {
        check_at_least("num_actions", num_actions, 1)?;
        let grid = RbfGrid::new(&self.rbf, bounds, num_actions).map_err(|e| e.within("rbf"))?;
        check_range("gamma", self.gamma, 0.0, 1.0)?;
        check_positive("ridge", self.ridge)?;
        let update_every = check_at_least("update_every", self.update_every, 1)?;
        self.epsilon.check("epsilon")?;
        let refresh_rank = check_at_least("refresh_rank", self.refresh_rank, 1)?;
        // the Woodbury buffers are n × cap and cap × cap, cap = refresh_rank rounded
        // up to a multiple of update_every
        if self.solver == LspiSolver::Woodbury
            && refresh_rank
                .div_ceil(update_every)
                .saturating_mul(update_every)
                > MAX_WOODBURY_RANK
        {
            return Err(ParamError::new(
                "refresh_rank",
                format!("{refresh_rank} (with update_every = {update_every})"),
                format!(
                    "refresh_rank rounded up to a multiple of update_every at most {MAX_WOODBURY_RANK} (the Woodbury buffers are n x that), or solver = \"dense\""
                ),
            ));
        }
        check_positive("residual_tolerance", self.residual_tolerance)?;
        crate::features::rbf::check_dense_features(&grid)?;
        Ok(grid)
    }
}

/// Online LSPI over Gaussian RBFs; method name `online-lspi`.
#[derive(Debug, Clone)]
pub struct OnlineLspiAgent {
    grid: RbfGrid,
    n: usize,
    block: usize,
    num_actions: usize,
    gamma: f64,
    ridge: f64,
    update_every: usize,
    epsilon: Geometric,
    refresh_rank: usize,
    tol: f64,
    /// `M = Γ − γΛ + δI` (dense, column-major).
    m: Mat<f64>,
    z: Vec<f64>,
    theta: Vec<f64>,
    /// The solver (`dense`, or `woodbury` with its inverse).
    solver: SolverState,
    rng: Rng,
    /// Kernels at the current state (block-0 indices) and the current action.
    cur: SparseVec,
    nxt: SparseVec,
    action: usize,
    u: SparseVec,
    v: SparseVec,
    q: Vec<f64>,
    clock: EpisodeClock,
    solves: u64,
    residual: Option<f64>,
    max_abs_q: f64,
    ill_conditioned: u64,
    refinements: u64,
    check_every_solve: bool,
    rbf: RbfGridParams,
    bounds: Bounds,
}

impl OnlineLspiAgent {
    /// Validates the parameters and builds the agent; `seed` drives exploration and tie-breaking.
    pub fn new(
        params: &OnlineLspiParams,
        bounds: &Bounds,
        num_actions: usize,
        seed: u64,
    ) -> Result<OnlineLspiAgent, ParamError> {
        let grid = params.check(bounds, num_actions)?;
        let (gamma, ridge, update_every) = (params.gamma, params.ridge, params.update_every);
        let (epsilon, refresh_rank) = (params.epsilon, params.refresh_rank);
        let tol = params.residual_tolerance;
        let n = grid.num_features();
        let block = grid.block_len();
        let m = Mat::from_fn(n, n, |i, j| if i == j { ridge } else { 0.0 });
        let probes: Vec<f64> = {
            let mut prng = rng_from_seed(derive_seed(
                seed,
                &["online-lspi".into(), "residual-probes".into()],
            ));
            (0..n * PROBES)
                .map(|_| if prng.gen::<bool>() { 1.0 } else { -1.0 })
                .collect()
        };
        let solver = match params.solver {
            LspiSolver::Dense => SolverState::Dense,
            LspiSolver::Woodbury => {
                let cap = refresh_rank.div_ceil(update_every) * update_every;
                SolverState::Woodbury(Box::new(Woodbury {
                    b: Mat::from_fn(n, n, |i, j| if i == j { 1.0 / ridge } else { 0.0 }),
                    w: Mat::zeros(n, cap),
                    c: vec![0.0; cap * cap],
                    cap,
                    us: vec![SparseVec::default(); cap],
                    vs: vec![SparseVec::default(); cap],
                    rank: 0,
                    g: vec![0.0; n],
                    lu: DenseLu::default(),
                    ccompact: Vec::with_capacity(cap * cap),
                    y: Vec::with_capacity(cap),
                    h: Mat::zeros(cap, n),
                    mark: vec![usize::MAX; n],
                    stamp: 0,
                    support: Vec::with_capacity(n),
                    vc: Vec::new(),
                    bs: Vec::new(),
                    resid: Mat::zeros(n, 1),
                    tmp: vec![0.0; n],
                    probes: probes.clone(),
                    pm: probes.iter().map(|w| w * ridge).collect(),
                    pz: [0.0; PROBES],
                    refreshes: 0,
                }))
            }
        };
        Ok(OnlineLspiAgent {
            n,
            block,
            num_actions,
            gamma,
            ridge,
            update_every,
            epsilon,
            refresh_rank,
            tol,
            m,
            z: vec![0.0; n],
            theta: vec![0.0; n],
            solver,
            rng: rng_from_seed(seed),
            cur: SparseVec::with_capacity(grid.num_kernels()),
            nxt: SparseVec::with_capacity(grid.num_kernels()),
            action: 0,
            u: SparseVec::with_capacity(block),
            v: SparseVec::with_capacity(2 * block),
            q: vec![0.0; num_actions],
            clock: EpisodeClock::default(),
            solves: 0,
            residual: None,
            max_abs_q: 0.0,
            ill_conditioned: 0,
            refinements: 0,
            check_every_solve: params.check_every_solve,
            grid,
            rbf: params.rbf.clone(),
            bounds: bounds.clone(),
        })
    }

    /// The weights θ.
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }
    /// The accumulated matrix `M = Γ − γΛ + δI` (dense).
    pub fn system_matrix(&self) -> MatRef<'_, f64> {
        self.m.as_ref()
    }
    /// The accumulated right-hand side `z`.
    pub fn rhs(&self) -> &[f64] {
        &self.z
    }
    /// The feature map.
    pub fn grid(&self) -> &RbfGrid {
        &self.grid
    }
    /// The ridge δ.
    pub fn ridge(&self) -> f64 {
        self.ridge
    }
    /// Refinement steps taken so far (Woodbury).
    pub fn refinements(&self) -> u64 {
        self.refinements
    }
    /// Steps taken so far.
    pub fn total_steps(&self) -> u64 {
        self.clock.total_steps()
    }
    /// Solves done so far.
    pub fn solves(&self) -> u64 {
        self.solves
    }
    /// The current exploration probability.
    pub fn epsilon(&self) -> f64 {
        self.epsilon.at(self.clock.total_steps())
    }

    /// `Q(s, b)` for every `b` from the kernels at `s` (block-0 indices), into `q`.
    fn fill_q(theta: &[f64], kernels: &SparseVec, block: usize, q: &mut [f64]) {
        for (b, qb) in q.iter_mut().enumerate() {
            let off = b * block;
            *qb = kernels.iter().map(|(i, v)| v * theta[off + i]).sum();
        }
    }

    /// ε-greedy at the state whose kernels are `self.nxt`/`self.cur` (given), ties at random.
    fn behaviour(&mut self, use_cur: bool) -> usize {
        let kernels = if use_cur { &self.cur } else { &self.nxt };
        Self::fill_q(&self.theta, kernels, self.block, &mut self.q);
        let eps = self.epsilon.at(self.clock.total_steps());
        let choice = crate::agent::epsilon_greedy(&self.q, eps, &mut self.rng);
        if !choice.explored {
            self.max_abs_q = self.max_abs_q.max(self.q[choice.action].abs());
        }
        choice.action
    }

    /// Adds one transition to `M`, `z` and the Woodbury state (u = φ(s,a), v = u − γ φ').
    fn accumulate(&mut self, reward: f64) {
        // M += u vᵀ (column-major: one column per entry of v).
        for (j, vj) in self.v.iter() {
            let col = self.m.col_as_slice_mut(j);
            for (i, ui) in self.u.iter() {
                col[i] += ui * vj;
            }
        }
        for (i, ui) in self.u.iter() {
            self.z[i] += ui * reward;
        }
        if let SolverState::Woodbury(wb) = &mut self.solver {
            let j = wb.rank;
            debug_assert!(j < wb.cap);
            wb.us[j].clone_from(&self.u);
            wb.vs[j].clone_from(&self.v);
            // W[:, j] = B u.
            {
                let (b, w) = (&wb.b, &mut wb.w);
                let wcol = w.col_as_slice_mut(j);
                wcol.fill(0.0);
                for (i, ui) in self.u.iter() {
                    let bcol = b.col_as_slice(i);
                    for (x, y) in wcol.iter_mut().zip(bcol) {
                        *x += ui * y;
                    }
                }
                // g = B z: z gained r u, so g gains r W[:, j].
                for (gk, wk) in wb.g.iter_mut().zip(wcol.iter()) {
                    *gk += reward * wk;
                }
            }
            // C = I + Vᵀ W: new row j and column j.
            let cap = wb.cap;
            for l in 0..=j {
                let wl = wb.w.col_as_slice(l);
                let row = wb.vs[j].dot(wl);
                wb.c[j * cap + l] = row + if l == j { 1.0 } else { 0.0 };
            }
            let wj = wb.w.col_as_slice(j);
            for l in 0..j {
                wb.c[l * cap + j] = wb.vs[l].dot(wj);
            }
            wb.rank += 1;
            // Probes: Mᵀ W gains v (uᵀ W), Wᵀ z gains r (uᵀ W).
            let mut cu = [0.0; PROBES];
            for (i, ui) in self.u.iter() {
                let w = &wb.probes[i * PROBES..(i + 1) * PROBES];
                for p in 0..PROBES {
                    cu[p] += ui * w[p];
                }
            }
            for (j, vj) in self.v.iter() {
                let row = &mut wb.pm[j * PROBES..(j + 1) * PROBES];
                for p in 0..PROBES {
                    row[p] += vj * cu[p];
                }
            }
            for p in 0..PROBES {
                wb.pz[p] += reward * cu[p];
            }
        }
    }

    /// Solves `M θ = z` (and refreshes the inverse when due).
    fn solve(&mut self) -> Result<(), AgentError> {
        self.solves += 1;
        match &mut self.solver {
            SolverState::Dense => {
                let lu = self.m.partial_piv_lu();
                let mut rhs = Mat::from_fn(self.n, 1, |i, _| self.z[i]);
                lu.solve_in_place(rhs.as_mut());
                self.theta.copy_from_slice(rhs.col_as_slice(0));
                let res = self.relative_residual_alloc();
                self.residual = Some(res);
                if !(res <= SINGULAR_RESIDUAL) || self.theta.iter().any(|t| !t.is_finite()) {
                    self.ill_conditioned += 1;
                    self.raise_ridge();
                }
            }
            SolverState::Woodbury(wb) => {
                let refresh_due = wb.rank >= self.refresh_rank;
                if !wb.solve(&mut self.theta) {
                    self.rebuild_inverse();
                } else {
                    // Every solve: a probe estimate of ‖Mθ − z‖/‖z‖ (O(n)); at a refresh,
                    // or when the estimate is above the tolerance, the exact residual.
                    let mut exact = refresh_due;
                    if self.check_every_solve && !refresh_due {
                        let est = wb.probe_residual(&self.theta, &self.z);
                        self.residual = Some(est);
                        exact = !(est <= self.tol);
                    }
                    if exact {
                        // Refine with the current inverse (θ += M_W⁻¹ (z − Mθ)) up to
                        // twice; rebuild densely if still above the tolerance.
                        let mut res = wb.relative_residual(&self.m, &self.theta, &self.z);
                        let mut k = 0;
                        while !(res <= self.tol) && res.is_finite() && k < 2 {
                            self.refinements += 1;
                            wb.refine(&mut self.theta, &self.z);
                            // A refinement usually lands far below the tolerance: the
                            // O(n) probe estimate confirms it, and only a doubtful
                            // estimate costs another exact product with M.
                            let est = wb.probe_residual(&self.theta, &self.z);
                            res = if est <= PROBE_ACCEPT * self.tol {
                                est
                            } else {
                                wb.relative_residual(&self.m, &self.theta, &self.z)
                            };
                            k += 1;
                        }
                        self.residual = Some(res);
                        if !(res <= self.tol) {
                            self.rebuild_inverse();
                            return self.check_theta();
                        }
                    }
                    if refresh_due {
                        wb.refresh(&self.theta, &self.m, &self.z);
                    }
                }
            }
        }
        self.check_theta()
    }

    fn check_theta(&self) -> Result<(), AgentError> {
        if self.theta.iter().any(|v| !v.is_finite()) {
            return Err(self.clock.non_finite("theta"));
        }
        Ok(())
    }
}

/// `Q(s, b) = φ(s, b)ᵀ θ` for every block `b < out.len()` (`out[b]` accumulates the
/// active kernels in the grid's order). The trained agents and a loaded
/// [`SavedPolicy`](super::saved::SavedPolicy) call this, so their Q values agree exactly.
pub fn linear_q(grid: &RbfGrid, theta: &[f64], observation: &[f64], out: &mut [f64]) {
    out.fill(0.0);
    let block = grid.block_len();
    grid.for_each_active(observation, 0, |i, x| {
        for (b, o) in out.iter_mut().enumerate() {
            *o += x * theta[b * block + i];
        }
    });
}

impl Agent for OnlineLspiAgent {
    fn method(&self) -> &str {
        "online-lspi"
    }

    fn begin_episode(&mut self, observation: &[f64]) -> Result<usize, AgentError> {
        self.clock.begin(observation, self.grid.dim())?;
        self.grid.eval_sparse(observation, 0, &mut self.cur);
        self.action = self.behaviour(true);
        if self.q.iter().any(|q| !q.is_finite()) {
            return Err(self.clock.non_finite("Q"));
        }
        Ok(self.action)
    }

    fn step(
        &mut self,
        reward: f64,
        observation: &[f64],
        terminated: bool,
        truncated: bool,
    ) -> Result<Option<usize>, AgentError> {
        self.clock.step(reward, observation, self.grid.dim())?;
        // u = φ(s, a).
        let off_a = self.action * self.block;
        self.u.clear();
        for (i, x) in self.cur.iter() {
            self.u.push(off_a + i, x);
        }
        // v = u − γ φ(s', h(s')), with φ(s', ·) = 0 at a terminal.
        self.v.clear();
        if terminated {
            self.nxt.clear();
            self.v.clone_from(&self.u);
        } else {
            self.grid.eval_sparse(observation, 0, &mut self.nxt);
            Self::fill_q(&self.theta, &self.nxt, self.block, &mut self.q);
            if self.q.iter().any(|q| !q.is_finite()) {
                return Err(self.clock.non_finite("Q"));
            }
            let h = argmax_first(&self.q);
            let off_h = h * self.block;
            let g = self.gamma;
            if h != self.action {
                // Different blocks: concatenate in index order.
                if self.action < h {
                    for (i, x) in self.u.iter() {
                        self.v.push(i, x);
                    }
                    for (i, x) in self.nxt.iter() {
                        self.v.push(off_h + i, -g * x);
                    }
                } else {
                    for (i, x) in self.nxt.iter() {
                        self.v.push(off_h + i, -g * x);
                    }
                    for (i, x) in self.u.iter() {
                        self.v.push(i, x);
                    }
                }
            } else {
                // Same block: merge two sorted kernel lists.
                let (cu, cn) = (&self.cur, &self.nxt);
                let (mut p, mut q) = (0, 0);
                while p < cu.len() || q < cn.len() {
                    let ip = cu.idx.get(p).copied().unwrap_or(usize::MAX);
                    let iq = cn.idx.get(q).copied().unwrap_or(usize::MAX);
                    if ip < iq {
                        self.v.push(off_h + ip, cu.val[p]);
                        p += 1;
                    } else if iq < ip {
                        self.v.push(off_h + iq, -g * cn.val[q]);
                        q += 1;
                    } else {
                        self.v.push(off_h + ip, cu.val[p] - g * cn.val[q]);
                        p += 1;
                        q += 1;
                    }
                }
            }
        }
        self.accumulate(reward);
        self.clock.count_step();
        if self.clock.total_steps() % self.update_every as u64 == 0 {
            self.solve()?;
        }
        if terminated || truncated {
            self.clock.end();
            return Ok(None);
        }
        std::mem::swap(&mut self.cur, &mut self.nxt);
        self.action = self.behaviour(true);
        if self.q.iter().any(|q| !q.is_finite()) {
            return Err(self.clock.non_finite("Q"));
        }
        Ok(Some(self.action))
    }

    fn q_values(&self, observation: &[f64], out: &mut [f64]) {
        if observation.len() != self.grid.dim() {
            out.fill(f64::NAN);
            return;
        }
        linear_q(&self.grid, &self.theta, observation, out);
    }

    fn num_actions(&self) -> usize {
        self.num_actions
    }

    fn diagnostics(&self) -> Diagnostics {
        Diagnostics {
            basis_size: self.n,
            residual: self.residual,
            max_abs_q: Some(self.max_abs_q),
            ill_conditioned_solves: self.ill_conditioned,
            total_steps: self.clock.total_steps(),
            ..Diagnostics::default()
        }
    }

    fn saved_state(&self) -> Option<super::learned::LearnedState> {
        Some(super::learned::LearnedState::Linear(
            super::learned::LinearState {
                bounds_low: self.bounds.low.clone(),
                bounds_high: self.bounds.high.clone(),
                num_actions: self.num_actions,
                rbf: self.rbf.clone(),
                theta: self.theta.clone(),
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agents_are_send() {
        fn is_send<T: Send>() {}
        is_send::<OnlineLspiAgent>();
        is_send::<crate::agent::LstdAgent>();
    }

    #[test]
    fn greedy_ties_are_broken_at_random_from_the_seed() {
        // θ = 0: every action ties. With ε = 0 the behaviour is greedy, so the first
        // action is a seeded random pick among all four; `greedy_action` stays lowest-index.
        let b = Bounds::new(vec![0.0, 0.0], vec![1.0, 1.0]);
        let p = OnlineLspiParams {
            rbf: RbfGridParams::grid(3, 1.0),
            epsilon: Geometric::constant(0.0),
            ..Default::default()
        };
        let mut seen = [0usize; 4];
        for seed in 0..64 {
            let mut a = OnlineLspiAgent::new(&p, &b, 4, seed).unwrap();
            let first = a.begin_episode(&[0.3, 0.3]).unwrap();
            let mut again = OnlineLspiAgent::new(&p, &b, 4, seed).unwrap();
            assert_eq!(
                again.begin_episode(&[0.3, 0.3]).unwrap(),
                first,
                "reproducible"
            );
            assert_eq!(a.greedy_action(&[0.3, 0.3]), 0);
            seen[first] += 1;
        }
        assert!(seen.iter().all(|c| *c >= 5), "{seen:?}");
    }

    #[test]
    fn parameters_are_checked() {
        let b = Bounds::new(vec![0.0, 0.0], vec![1.0, 1.0]);
        let ok = OnlineLspiParams {
            rbf: RbfGridParams::grid(4, 1.0),
            ..Default::default()
        };
        assert!(OnlineLspiAgent::new(&ok, &b, 4, 0).is_ok());
        let e = OnlineLspiAgent::new(
            &OnlineLspiParams {
                gamma: 1.01,
                ..ok.clone()
            },
            &b,
            4,
            0,
        )
        .unwrap_err();
        assert_eq!(e.field, "gamma");
        let e = OnlineLspiAgent::new(
            &OnlineLspiParams {
                update_every: 0,
                ..ok.clone()
            },
            &b,
            4,
            0,
        )
        .unwrap_err();
        assert_eq!(e.field, "update_every");
        let e = OnlineLspiAgent::new(
            &OnlineLspiParams {
                ridge: -1.0,
                ..ok.clone()
            },
            &b,
            4,
            0,
        )
        .unwrap_err();
        assert_eq!(e.field, "ridge");
        let eps = Geometric {
            initial: 1.0,
            decay: 1.2,
            min: 0.0,
        };
        let e = OnlineLspiAgent::new(
            &OnlineLspiParams {
                epsilon: eps,
                ..ok.clone()
            },
            &b,
            4,
            0,
        )
        .unwrap_err();
        assert_eq!(e.field, "epsilon.decay");
        assert_eq!(
            OnlineLspiAgent::new(&ok, &b, 0, 0).unwrap_err().field,
            "num_actions"
        );
        let p: OnlineLspiParams =
            toml::from_str("gamma = 1.0\nsolver = \"dense\"\n[rbf]\ncounts = [20]\nwidth = 0.8")
                .unwrap();
        assert_eq!(
            (p.gamma, p.solver, p.update_every),
            (1.0, LspiSolver::Dense, 10)
        );
        assert_eq!(
            p.epsilon,
            Geometric {
                initial: 1.0,
                decay: 0.9962,
                min: 0.0
            }
        );
        assert!(toml::from_str::<OnlineLspiParams>("update_evry = 3").is_err());
    }
}
