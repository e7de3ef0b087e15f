//! Feature maps for the baselines: Gaussian RBF grids, replicated per action.
