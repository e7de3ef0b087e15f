//! Plots read from results files: learning curves and policy maps.
