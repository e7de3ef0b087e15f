//! Helpers shared by the integration tests.

/// `‖a − b‖ / ‖b‖` (`‖a − b‖` when `b = 0`): the agreement measure the
/// dense-reference tests hold the incremental solves to.
pub fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt();
    let den: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
    if den == 0.0 {
        num
    } else {
        num / den
    }
}
