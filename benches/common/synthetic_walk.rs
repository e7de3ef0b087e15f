//! The synthetic 2-D stream of `benches/online_em_step.rs` and
//! `examples/synthetic_profile.rs`: one step of a noisy walk towards the goal corner
//! (1, 1) of the unit square.

use rand::Rng;

/// Moves `s` by `0.5 w` towards (1, 1) plus noise `0.4 w` per coordinate, clamped to
/// the unit square; true when `s` is then within 0.05 of the goal.
pub fn walk_step(s: &mut [f64; 2], w: f64, rng: &mut impl Rng) -> bool {
    let (dx, dy) = (1.0 - s[0], 1.0 - s[1]);
    let norm = (dx * dx + dy * dy).sqrt().max(1e-12);
    s[0] = (s[0] + 0.5 * w * dx / norm + 0.4 * w * (2.0 * rng.gen::<f64>() - 1.0)).clamp(0.0, 1.0);
    s[1] = (s[1] + 0.5 * w * dy / norm + 0.4 * w * (2.0 * rng.gen::<f64>() - 1.0)).clamp(0.0, 1.0);
    ((1.0 - s[0]).powi(2) + (1.0 - s[1]).powi(2)).sqrt() < 0.05
}

/// (observation, reward of the step that led to it, terminated, truncated, start).
#[allow(dead_code)]
pub type Entry = (Vec<f64>, f64, bool, bool, bool);

/// The synthetic stream: episodes from a uniformly random start, each step
/// `0.5 w` towards the goal corner (1, 1) plus noise `0.4 w` per coordinate
/// (`w = 1/√k`), clamped to the unit square, ending within 0.05 of the goal
/// (terminal) or after `4/w` steps (truncated); at least `n` entries, seeded by k.
#[allow(dead_code)]
pub fn synthetic_stream(k: usize, n: usize) -> Vec<Entry> {
    let w = 1.0 / (k as f64).sqrt();
    let mut rng = emrl::seed::rng_from_seed(k as u64);
    let mut steps = Vec::with_capacity(n);
    let limit = (4.0 / w) as usize;
    while steps.len() < n {
        let mut s = [rng.gen::<f64>(), rng.gen::<f64>()];
        steps.push((s.to_vec(), 0.0, false, false, true));
        for t in 1..=limit {
            let goal = walk_step(&mut s, w, &mut rng);
            steps.push((s.to_vec(), -1.0, goal, !goal && t == limit, false));
            if goal {
                break;
            }
        }
    }
    steps
}

/// The walk of [`walk_step`] in the unit cube of `s.len()` dimensions: `s` moves by
/// `0.5 w` towards the corner (1, …, 1) plus noise `0.4 w` per coordinate, clamped;
/// true when it is then within 0.05 of the corner.
#[allow(dead_code)]
pub fn walk_step_in(s: &mut [f64], w: f64, rng: &mut impl Rng) -> bool {
    let norm = s
        .iter()
        .map(|x| (1.0 - x) * (1.0 - x))
        .sum::<f64>()
        .sqrt()
        .max(1e-12);
    for x in s.iter_mut() {
        let pull = 0.5 * w * (1.0 - *x) / norm;
        *x = (*x + pull + 0.4 * w * (2.0 * rng.gen::<f64>() - 1.0)).clamp(0.0, 1.0);
    }
    s.iter().map(|x| (1.0 - x) * (1.0 - x)).sum::<f64>().sqrt() < 0.05
}

/// The synthetic stream in `dim` dimensions: as [`synthetic_stream`] with the step
/// `w = k^(−1/dim)` (the spacing of k centres filling the cube) and episodes of at most
/// `4 √dim / w` steps; at least `n` entries, seeded by k and dim.
#[allow(dead_code)]
pub fn synthetic_stream_in(k: usize, n: usize, dim: usize) -> Vec<Entry> {
    let w = (k as f64).powf(-1.0 / dim as f64);
    let mut rng = emrl::seed::rng_from_seed((k as u64) << 8 | dim as u64);
    let mut steps = Vec::with_capacity(n);
    let limit = (4.0 * (dim as f64).sqrt() / w) as usize;
    while steps.len() < n {
        let mut s: Vec<f64> = (0..dim).map(|_| rng.gen::<f64>()).collect();
        steps.push((s.clone(), 0.0, false, false, true));
        for t in 1..=limit {
            let goal = walk_step_in(&mut s, w, &mut rng);
            steps.push((s.clone(), -1.0, goal, !goal && t == limit, false));
            if goal {
                break;
            }
        }
    }
    steps
}
