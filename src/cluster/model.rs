//! The cluster transition model (Section III-A, `docs/method.md` §3).
//!
//! Clusters are the nodes of a directed graph and the model is a semi-MDP over
//! them. Within an episode the model keeps the current cluster `c`, the steps
//! `τ` and the discounted reward `G = Σ_{i<τ} γ^i r` gathered since `c` was
//! entered; when the winner changes to `j' ≠ c` one transition `c → j'` is
//! recorded (counts, running means of τ and G). A terminal step records
//! `c → ⊥` (the absorbing end, value 0); a time-limit truncation drops the
//! open segment. An option counts every step as a transition (self-loops).
//!
//! Derived: `P(j'|j) = n_{j,j'} / n_j`, `R̄(j) = Σ_{j'} P(j'|j) R̄(j,j')`, and the
//! rows of `H` (Eq. 22): `H_jj = 1`, `H_{j,j'} −= P(j'|j) γ^{t̄_{j,j'}}`.

/// The absorbing end `⊥` as a successor index.
pub const TERMINAL: usize = usize::MAX;

/// One observed successor of a cluster.
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    /// The successor cluster, or [`TERMINAL`].
    pub to: usize,
    /// `n_{j,j'}`.
    pub n: u64,
    /// `t̄_{j,j'}`: the mean number of steps of the segment.
    pub t_mean: f64,
    /// `R̄(j,j')`: the mean discounted reward of the segment.
    pub r_mean: f64,
}

/// What follows the current sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next {
    /// The next sample's winner.
    Cluster(usize),
    /// The episode terminated (value 0 after it).
    Terminal,
    /// The episode was truncated by the time limit (future unknown).
    Truncated,
}

/// Transition statistics between clusters.
#[derive(Debug, Clone)]
pub struct ClusterModel {
    gamma: f64,
    every_step: bool,
    out: Vec<Vec<Edge>>,
    n: Vec<u64>,
    current: Option<usize>,
    tau: u32,
    g: f64,
    disc: f64,
}

impl ClusterModel {
    /// `gamma` discounts within a segment; `every_step` counts every step as a
    /// transition (self-loops included) instead of the semi-MDP segment rule.
    pub fn new(gamma: f64, every_step: bool) -> Self {
        ClusterModel {
            gamma,
            every_step,
            out: Vec::new(),
            n: Vec::new(),
            current: None,
            tau: 0,
            g: 0.0,
            disc: 1.0,
        }
    }

    pub fn gamma(&self) -> f64 {
        self.gamma
    }
    /// Number of clusters known to the model.
    pub fn len(&self) -> usize {
        self.out.len()
    }
    pub fn is_empty(&self) -> bool {
        self.out.is_empty()
    }
    /// Adds a node for a new cluster (no departures yet).
    pub fn add_cluster(&mut self) {
        self.out.push(Vec::new());
        self.n.push(0);
    }
    /// The current cluster of the open segment, if any.
    pub fn current(&self) -> Option<usize> {
        self.current
    }
    /// `n_j`: recorded departures from j.
    pub fn n(&self, j: usize) -> u64 {
        self.n[j]
    }
    /// The observed successors of j.
    pub fn edges(&self, j: usize) -> &[Edge] {
        &self.out[j]
    }
    /// `P(j'|j)` (0 for an unobserved successor or a cluster never left).
    pub fn p(&self, j: usize, to: usize) -> f64 {
        if self.n[j] == 0 {
            return 0.0;
        }
        self.out[j]
            .iter()
            .find(|e| e.to == to)
            .map_or(0.0, |e| e.n as f64 / self.n[j] as f64)
    }
    /// `R̄(j) = Σ_{j'} P(j'|j) R̄(j,j')`, ⊥ included; 0 for a cluster never left.
    pub fn rbar(&self, j: usize) -> f64 {
        if self.n[j] == 0 {
            return 0.0;
        }
        let nj = self.n[j] as f64;
        self.out[j].iter().map(|e| e.n as f64 / nj * e.r_mean).sum()
    }
    /// `t̄_j = Σ_{j'} P(j'|j) t̄_{j,j'}`: the mean length of a segment from j
    /// (0 for a cluster never left).
    pub fn mean_duration(&self, j: usize) -> f64 {
        if self.n[j] == 0 {
            return 0.0;
        }
        let nj = self.n[j] as f64;
        self.out[j].iter().map(|e| e.n as f64 / nj * e.t_mean).sum()
    }
    /// Row j of H (Eq. 22) as `(column, coefficient)` pairs, the diagonal first:
    /// `H_jj = 1`, `H_{j,j'} −= P(j'|j) γ^{t̄_{j,j'}}` (⊥ has no column).
    pub fn h_row(&self, j: usize, out: &mut Vec<(usize, f64)>) {
        out.clear();
        out.push((j, 1.0));
        if self.n[j] == 0 {
            return;
        }
        let nj = self.n[j] as f64;
        for e in &self.out[j] {
            if e.to == TERMINAL {
                continue;
            }
            let c = e.n as f64 / nj * self.gamma.powf(e.t_mean);
            if e.to == j {
                out[0].1 -= c;
            } else {
                out.push((e.to, -c));
            }
        }
    }

    /// Starts a segment in cluster `c` (the winner of an episode's first sample).
    pub fn begin_episode(&mut self, c: usize) {
        self.current = Some(c);
        self.tau = 0;
        self.g = 0.0;
        self.disc = 1.0;
    }

    /// Gathers `reward` (of the last action) and handles what follows. Returns the
    /// cluster whose departures changed (its row of H and its R̄), if any.
    pub fn step(&mut self, reward: f64, next: Next) -> Option<usize> {
        let c = self.current?;
        self.g += self.disc * reward;
        self.disc *= self.gamma;
        self.tau += 1;
        match next {
            Next::Cluster(j) => {
                if j != c || self.every_step {
                    self.record(c, j);
                    self.begin_episode(j);
                    Some(c)
                } else {
                    None
                }
            }
            Next::Terminal => {
                self.record(c, TERMINAL);
                self.current = None;
                Some(c)
            }
            Next::Truncated => {
                self.current = None;
                None
            }
        }
    }

    fn record(&mut self, c: usize, to: usize) {
        let (tau, g) = (f64::from(self.tau), self.g);
        self.n[c] += 1;
        let edges = &mut self.out[c];
        let e = match edges.iter().position(|e| e.to == to) {
            Some(i) => &mut edges[i],
            None => {
                edges.push(Edge {
                    to,
                    n: 0,
                    t_mean: 0.0,
                    r_mean: 0.0,
                });
                edges.last_mut().expect("just pushed")
            }
        };
        e.n += 1;
        let inv = 1.0 / e.n as f64;
        e.t_mean += (tau - e.t_mean) * inv;
        e.r_mean += (g - e.r_mean) * inv;
    }
}
