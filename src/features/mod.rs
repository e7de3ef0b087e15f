//! Feature maps for the baselines: Gaussian RBF grids and tile codings, replicated per action.

pub mod rbf;
pub mod tiles;

pub use rbf::{RbfGrid, RbfGridParams, SparseVec};
pub use tiles::{TileCoding, TileCodingParams, TilingGroupParams};
