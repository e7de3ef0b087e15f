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
    /// The weight of the successor: `n_{j,j'}` as a float.
    pub w: f64,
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
    out: Vec<Vec<Edge>>,
    n: Vec<u64>,
    /// `Σ_{j'} w_{j,j'}` (equal to `n_j`).
    weight: Vec<f64>,
    /// A stay in one cluster that reaches this many steps is recorded as `c → c`
    /// and a new segment starts (`docs/method.md` §3): 1 counts every step as a
    /// transition (`every_step`), `u32::MAX` never cuts (the segment rule).
    stay_limit: u32,
    current: Option<usize>,
    tau: u32,
    g: f64,
    disc: f64,
}

/// The transition model's configuration (`docs/method.md` §3): the discount, the
/// transition rule and the cut of long stays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelConfig {
    /// γ, discounting within a segment.
    pub gamma: f64,
    /// Every step is a transition (self-loops included) instead of the segment rule.
    pub every_step: bool,
    /// A stay of this many steps is recorded as `c → c` (0: never cut).
    pub max_stay: u32,
}

impl ClusterModel {
    /// The model `cfg` describes.
    pub fn from_config(cfg: &ModelConfig) -> Self {
        ClusterModel::new(cfg.gamma, cfg.every_step).with_max_stay(cfg.max_stay)
    }

    /// `gamma` discounts within a segment; `every_step` counts every step as a
    /// transition (self-loops included) instead of the semi-MDP segment rule.
    pub fn new(gamma: f64, every_step: bool) -> Self {
        ClusterModel {
            gamma,
            out: Vec::new(),
            n: Vec::new(),
            weight: Vec::new(),
            stay_limit: if every_step { 1 } else { u32::MAX },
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
        self.weight.push(0.0);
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
            .map_or(0.0, |e| e.w / self.weight[j])
    }
    /// `R̄(j) = Σ_{j'} P(j'|j) R̄(j,j')`, ⊥ included; 0 for a cluster never left.
    pub fn rbar(&self, j: usize) -> f64 {
        if self.n[j] == 0 {
            return 0.0;
        }
        let nj = self.weight[j];
        self.out[j].iter().map(|e| e.w / nj * e.r_mean).sum()
    }
    /// `t̄_j = Σ_{j'} P(j'|j) t̄_{j,j'}`: the mean length of a segment from j
    /// (0 for a cluster never left).
    pub fn mean_duration(&self, j: usize) -> f64 {
        if self.n[j] == 0 {
            return 0.0;
        }
        let nj = self.weight[j];
        self.out[j].iter().map(|e| e.w / nj * e.t_mean).sum()
    }
    /// Row j of H (Eq. 22) as `(column, coefficient)` pairs, the diagonal first:
    /// `H_jj = 1`, `H_{j,j'} −= P(j'|j) γ^{t̄_{j,j'}}` (⊥ has no column).
    pub fn h_row(&self, j: usize, out: &mut Vec<(usize, f64)>) {
        out.clear();
        out.push((j, 1.0));
        if self.n[j] == 0 {
            return;
        }
        let nj = self.weight[j];
        for e in &self.out[j] {
            if e.to == TERMINAL {
                continue;
            }
            let c = e.w / nj * self.gamma.powf(e.t_mean);
            if e.to == j {
                out[0].1 -= c;
            } else {
                out.push((e.to, -c));
            }
        }
    }

    /// Cuts a stay in one cluster at `max_stay` steps (0: never): the stay is
    /// recorded as the self-transition `c → c` and a new segment starts in `c`.
    /// With `every_step` the limit stays 1.
    pub fn with_max_stay(mut self, max_stay: u32) -> Self {
        if max_stay > 0 {
            self.stay_limit = self.stay_limit.min(max_stay);
        }
        self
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
                if j != c || self.tau >= self.stay_limit {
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
        self.weight[c] += 1.0;
        let edges = &mut self.out[c];
        let e = match edges.iter().position(|e| e.to == to) {
            Some(i) => &mut edges[i],
            None => {
                edges.push(Edge {
                    to,
                    n: 0,
                    w: 0.0,
                    t_mean: 0.0,
                    r_mean: 0.0,
                });
                edges.last_mut().expect("just pushed")
            }
        };
        e.n += 1;
        e.w += 1.0;
        let inv = 1.0 / e.w;
        e.t_mean += (tau - e.t_mean) * inv;
        e.r_mean += (g - e.r_mean) * inv;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stay of 2L + 3 steps in cluster 0 (reward −1 each) before moving to 1: with
    /// `max_stay = L` it is two self-transitions of L steps and one of 3 steps to 1,
    /// so `P(0|0) = 2/3`, `H_00 = 1 − (2/3) γ^L`, `R̄(0,0) = −Σ_{i<L} γ^i`; without
    /// the cut it is one segment of 2L + 3 steps.
    #[test]
    fn a_long_stay_is_cut_into_self_transitions() {
        let (gamma, l) = (0.9_f64, 4u32);
        let run = |max_stay: u32| {
            let mut m = ClusterModel::new(gamma, false).with_max_stay(max_stay);
            m.add_cluster();
            m.add_cluster();
            m.begin_episode(0);
            let mut changed = Vec::new();
            for _ in 0..(2 * l + 2) {
                changed.push(m.step(-1.0, Next::Cluster(0)));
            }
            changed.push(m.step(-1.0, Next::Cluster(1)));
            (m, changed)
        };
        let (m, changed) = run(l);
        assert_eq!(m.n(0), 3);
        let cut: Vec<usize> = (0..changed.len())
            .filter(|&i| changed[i].is_some())
            .collect();
        assert_eq!(
            cut,
            vec![l as usize - 1, 2 * l as usize - 1, 2 * l as usize + 2]
        );
        assert!((m.p(0, 0) - 2.0 / 3.0).abs() < 1e-15);
        let seg = |t: u32| -(0..t).map(|i| gamma.powi(i as i32)).sum::<f64>();
        let self_edge = m.edges(0).iter().find(|e| e.to == 0).unwrap();
        assert_eq!((self_edge.n, self_edge.t_mean), (2, f64::from(l)));
        assert!((self_edge.r_mean - seg(l)).abs() < 1e-12);
        let on = m.edges(0).iter().find(|e| e.to == 1).unwrap();
        assert_eq!((on.n, on.t_mean), (1, 3.0));
        assert!((m.rbar(0) - (2.0 * seg(l) + seg(3)) / 3.0).abs() < 1e-12);
        let mut row = Vec::new();
        m.h_row(0, &mut row);
        assert_eq!(row[0].0, 0);
        assert!((row[0].1 - (1.0 - 2.0 / 3.0 * gamma.powi(l as i32))).abs() < 1e-15);
        assert_eq!(row.len(), 2);
        assert!((row[1].1 + gamma.powi(3) / 3.0).abs() < 1e-15);
        // max_stay 0: the semi-MDP rule as printed, one segment of 2L + 3 steps
        let (m, changed) = run(0);
        assert_eq!(m.n(0), 1);
        assert_eq!(changed.iter().filter(|c| c.is_some()).count(), 1);
        assert_eq!(m.edges(0)[0].t_mean, f64::from(2 * l + 3));
        assert!((m.rbar(0) - seg(2 * l + 3)).abs() < 1e-12);
    }
}
