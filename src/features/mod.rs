//! Feature maps for the baselines: Gaussian RBF grids, replicated per action.

pub mod rbf;

pub use rbf::{RbfGrid, RbfGridParams, SparseVec};
