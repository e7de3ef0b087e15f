//! The paper's Section III: on-line EM clustering of state-action pairs, the
//! cluster transition model (Section III-A) and the least-squares evaluation
//! over the clusters (Eqs. 21–25).

pub mod evaluation;
pub mod learner;
pub mod mixture;
pub mod model;
