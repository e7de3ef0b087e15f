//! Experiments: files that describe a figure, seeded parallel trials, results.
