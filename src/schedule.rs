//! Schedules for exploration (ε) and the clustering step size (λ).
//!
//! Both are geometric decays with a floor: `x_t = max(x_min, x₀ · d^t)`, where `t`
//! counts steps (ε) or episodes (λ). A decay of 1 keeps the value constant.

use crate::params::{check_range, ParamError};
use serde::{Deserialize, Serialize};

/// A geometric schedule `max(min, initial · decay^t)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometric {
    pub initial: f64,
    pub decay: f64,
    #[serde(default)]
    pub min: f64,
}

impl Geometric {
    /// A constant schedule.
    pub fn constant(value: f64) -> Self {
        Geometric {
            initial: value,
            decay: 1.0,
            min: 0.0,
        }
    }

    /// Checks `0 <= min <= initial <= 1` and `0 < decay <= 1` (for probabilities and step sizes).
    pub fn check(&self, field: &str) -> Result<Self, ParamError> {
        check_range(&format!("{field}.initial"), self.initial, 0.0, 1.0)?;
        check_range(&format!("{field}.min"), self.min, 0.0, self.initial)?;
        if !(self.decay.is_finite() && self.decay > 0.0 && self.decay <= 1.0) {
            return Err(ParamError::new(
                format!("{field}.decay"),
                self.decay,
                "a number in (0, 1]",
            ));
        }
        Ok(*self)
    }

    /// The value at time `t`.
    pub fn at(&self, t: u64) -> f64 {
        let t = i32::try_from(t).unwrap_or(i32::MAX);
        (self.initial * self.decay.powi(t)).max(self.min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geometric_decays_to_its_floor() {
        let s = Geometric {
            initial: 0.1,
            decay: 0.999,
            min: 0.001,
        };
        assert_eq!(s.at(0), 0.1);
        assert!((s.at(1) - 0.0999).abs() < 1e-15);
        assert_eq!(s.at(1_000_000), 0.001);
        assert_eq!(Geometric::constant(0.09).at(500), 0.09);
        assert!(Geometric {
            initial: 0.1,
            decay: 1.5,
            min: 0.0
        }
        .check("epsilon")
        .is_err());
        assert!(Geometric {
            initial: 0.1,
            decay: 0.9,
            min: 0.2
        }
        .check("epsilon")
        .is_err());
    }
}
