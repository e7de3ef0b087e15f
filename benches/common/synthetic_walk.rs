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
