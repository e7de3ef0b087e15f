//! The paper's Section III: on-line EM clustering of state-action pairs, the
//! cluster transition model (Section III-A) and the least-squares evaluation
//! over the clusters (Eqs. 21–25).
//!
//! * [`mixture`] — the on-line mixture (Eqs. 11–20): E-step, winner, creation rule, updates;
//! * [`gauss`] — the Gaussian part: Mahalanobis distance, the covariance floor, the whitened spectral bound;
//! * [`index`] — grid hashing of the cluster centres for the indexed E-step and readouts;
//! * [`model`] — transition statistics between clusters (n, t̄, R̄; P and R̄(j); rows of H);
//! * [`evaluation`] — Φ (Eq. 23), H, R̄ and the weights of Eq. 24, incrementally, plus a dense reference;
//! * [`values`] — the cluster values of Eq. 21 by prioritized sweeping on the sparse H (`solver = "values"`);
//! * [`readout`] — Q(s, a) from the clusters: Eq. 25, and the readouts on the values (normalised, optimistic);
//! * [`learner`] — the three wired in the order of Algorithm 1 (the agent adds action selection).

pub mod evaluation;
pub mod gauss;
pub mod index;
pub mod learner;
pub mod mixture;
pub mod model;
pub mod readout;
pub mod values;
