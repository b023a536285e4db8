//! The control gain λ (s⁻¹): constant, or adaptive in the error norm as in ViSP's
//! `vpAdaptiveGain`: `λ(x) = (λ0 − λ∞)·exp(−λ'0·x/(λ0 − λ∞)) + λ∞`, with `x = ‖e‖`
//! the Euclidean norm of the law's 6-vector error `[t (m), θu (rad)]`.
//!
//! λ0 is the gain at zero error, λ∞ the gain for a very large error, λ'0 the magnitude
//! of the slope at zero: a high gain near convergence speeds up the tail of the
//! exponential decay without large velocities at the start.

use super::ControlError;
use serde::{Deserialize, Serialize};

/// The parameters of an adaptive gain (s⁻¹).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveGain {
    /// λ0: the gain at zero error.
    pub zero: f64,
    /// λ∞: the gain as the error grows without bound (≤ λ0).
    pub infinity: f64,
    /// λ'0: minus the slope of λ(x) at x = 0 (≥ 0).
    pub slope_at_zero: f64,
}

/// The control gain. Serde form: `{"constant": 2.0}` or
/// `{"adaptive": {"zero": 4, "infinity": 0.4, "slope_at_zero": 30}}`.
///
/// ```
/// use vservo::control::Gain;
/// let g: Gain = serde_json::from_str(r#"{"adaptive": {"zero": 4, "infinity": 0.4, "slope_at_zero": 30}}"#).unwrap();
/// assert!((g.value(0.0) - 4.0).abs() < 1e-12);
/// assert!((g.value(1e3) - 0.4).abs() < 1e-12);
/// assert_eq!(Gain::Constant(2.0).value(5.0), 2.0);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Gain {
    /// λ constant (s⁻¹).
    Constant(f64),
    /// λ(‖e‖) adaptive.
    Adaptive(AdaptiveGain),
}

impl Default for Gain {
    /// λ = 2 s⁻¹ (the reference PBVS of `docs/design.md`, "Reference figures").
    fn default() -> Self {
        Gain::Constant(2.0)
    }
}

impl Gain {
    /// Ok when the gain is usable: finite, λ > 0; adaptive: λ0 ≥ λ∞ > 0, λ'0 ≥ 0.
    pub fn validate(&self) -> Result<(), ControlError> {
        let bad = |what: &'static str| Err(ControlError::InvalidGain { what });
        match *self {
            Gain::Constant(l) => {
                if !(l.is_finite() && l > 0.0) {
                    return bad("a constant gain must be positive and finite");
                }
            }
            Gain::Adaptive(a) => {
                if !(a.zero.is_finite() && a.infinity.is_finite() && a.slope_at_zero.is_finite()) {
                    return bad("adaptive gain parameters must be finite");
                }
                if a.infinity <= 0.0 {
                    return bad("adaptive gain: `infinity` must be positive");
                }
                if a.zero < a.infinity {
                    return bad("adaptive gain: `zero` must be at least `infinity`");
                }
                if a.slope_at_zero < 0.0 {
                    return bad("adaptive gain: `slope_at_zero` must be non-negative");
                }
            }
        }
        Ok(())
    }

    /// λ for an error of norm `error_norm`. With λ0 = λ∞ the adaptive gain is constant.
    pub fn value(&self, error_norm: f64) -> f64 {
        match *self {
            Gain::Constant(l) => l,
            Gain::Adaptive(a) => {
                let span = a.zero - a.infinity;
                if span <= 0.0 {
                    return a.infinity;
                }
                span * (-a.slope_at_zero * error_norm.abs() / span).exp() + a.infinity
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adaptive_gain_shape() {
        let g = Gain::Adaptive(AdaptiveGain {
            zero: 4.0,
            infinity: 0.4,
            slope_at_zero: 30.0,
        });
        g.validate().unwrap();
        assert!((g.value(0.0) - 4.0).abs() < 1e-15);
        let h = 1e-7;
        let slope = (g.value(h) - g.value(0.0)) / h;
        assert!((slope + 30.0).abs() < 1e-3, "slope {slope}");
        assert!((g.value(10.0) - 0.4).abs() < 1e-12);
        // monotone decreasing
        assert!(g.value(0.01) > g.value(0.02));
        let flat = Gain::Adaptive(AdaptiveGain {
            zero: 1.0,
            infinity: 1.0,
            slope_at_zero: 5.0,
        });
        assert_eq!(flat.value(0.3), 1.0);
    }

    #[test]
    fn gain_serde_and_validation() {
        let c: Gain = serde_json::from_str(r#"{"constant": 2.0}"#).unwrap();
        assert_eq!(c, Gain::Constant(2.0));
        assert_eq!(serde_json::to_string(&c).unwrap(), r#"{"constant":2.0}"#);
        assert!(serde_json::from_str::<Gain>(r#"{"adaptive": {"zero": 4, "infinity": 0.4}}"#).is_err());
        assert!(serde_json::from_str::<Gain>(
            r#"{"adaptive": {"zero": 4, "infinity": 0.4, "slope_at_zero": 1, "x": 0}}"#
        )
        .is_err());
        assert!(Gain::Constant(-1.0).validate().is_err());
        assert!(Gain::Constant(f64::NAN).validate().is_err());
        assert!(Gain::Adaptive(AdaptiveGain {
            zero: 0.1,
            infinity: 0.4,
            slope_at_zero: 1.0
        })
        .validate()
        .is_err());
    }
}
