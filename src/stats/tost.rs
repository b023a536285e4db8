//! Two one-sided tests (TOST) for equivalence within a margin (Schuirmann, "A comparison
//! of the two one-sided tests procedure and the power approach for assessing the
//! equivalence of average bioavailability", J. Pharmacokin. Biopharm. 15, 1987), here with
//! Wilcoxon's signed-rank test as each one-sided test (the nonparametric form: Wellek,
//! *Testing Statistical Hypotheses of Equivalence and Noninferiority*, 2nd ed., 2010, §5.4).
//!
//! For paired differences d and a margin δ > 0, equivalence is the alternative
//! `−δ < median(d) < δ`; the null is its complement, rejected when both
//! - `H₀⁻: median ≤ −δ` is rejected by the one-sided test of `d + δ` (alternative: above 0), and
//! - `H₀⁺: median ≥ δ` is rejected by the one-sided test of `d − δ` (alternative: below 0).
//!
//! The TOST p-value is the larger of the two; equivalence at α is `p ≤ α`, and it holds the
//! error rate at α without a correction (Berger & Hsu, Statist. Sci. 11, 1996). A p-value
//! above α says nothing for "a difference": the null is never accepted. Zeros of the shifted
//! differences are handled by `zero` ([`ZeroMethod`]); the signed-rank tests are those of
//! [`super::signed_rank`].

use super::signed_rank::{signed_rank_test, Alternative, ZeroMethod};
use serde::Serialize;

/// The two one-sided tests of one set of differences.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tost {
    /// The margin δ.
    pub margin: f64,
    /// The p-value of `H₀⁻: median ≤ −δ`.
    pub p_lower: f64,
    /// The p-value of `H₀⁺: median ≥ δ`.
    pub p_upper: f64,
    /// `max(p_lower, p_upper)`.
    pub p: f64,
}

impl Tost {
    /// Equivalence at `alpha`: both one-sided nulls rejected.
    pub fn equivalent(&self, alpha: f64) -> bool {
        self.p <= alpha
    }
}

/// TOST of `d` with margin `margin` (> 0, finite); `None` when empty, a difference is
/// NaN, or the margin is not positive.
pub fn tost_signed_rank(d: &[f64], margin: f64, zero: ZeroMethod) -> Option<Tost> {
    if !(margin > 0.0 && margin.is_finite()) {
        return None;
    }
    let up: Vec<f64> = d.iter().map(|x| x + margin).collect();
    let down: Vec<f64> = d.iter().map(|x| x - margin).collect();
    let lower = signed_rank_test(&up, zero, Alternative::Greater)?;
    let upper = signed_rank_test(&down, zero, Alternative::Less)?;
    Some(Tost {
        margin,
        p_lower: lower.p,
        p_upper: upper.p,
        p: lower.p.max(upper.p),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `scipy.stats.wilcoxon(d + m, alternative="greater", correction=False)` and
    /// `scipy.stats.wilcoxon(d - m, alternative="less", correction=False)` (SciPy 1.17.1;
    /// exact for the 9 differences, `method="asymptotic"` for the 60).
    #[test]
    fn matches_scipy_and_takes_both_outcomes() {
        let d1 = [0.952, -0.147, 1.022, 0.43, 0.62, 0.59, 0.49, -0.08, 0.01];
        let t = tost_signed_rank(&d1, 1.0, ZeroMethod::Wilcox).unwrap();
        assert_eq!((t.p_lower, t.p_upper), (0.001953125, 0.00390625));
        assert!(t.equivalent(0.05));
        let d4 = super::super::signed_rank::tests_data::D4;
        let t = tost_signed_rank(&d4, 0.5, ZeroMethod::Wilcox).unwrap();
        assert!((t.p_lower / 2.1286677047357068e-05 - 1.0).abs() < 1e-10, "{t:?}");
        assert!((t.p_upper / 0.0007741118048289271 - 1.0).abs() < 1e-10, "{t:?}");
        assert!(t.equivalent(0.05));
        // a margin too narrow for the spread: not shown equivalent
        let t = tost_signed_rank(&d4, 0.2, ZeroMethod::Wilcox).unwrap();
        assert!((t.p_lower / 0.026427629957093086 - 1.0).abs() < 1e-10, "{t:?}");
        assert!((t.p_upper / 0.11942691369482278 - 1.0).abs() < 1e-10, "{t:?}");
        assert_eq!(t.p, t.p_upper);
        assert!(!t.equivalent(0.05));
        assert_eq!(tost_signed_rank(&d1, 0.0, ZeroMethod::Wilcox), None);
        assert_eq!(tost_signed_rank(&[], 1.0, ZeroMethod::Wilcox), None);
    }
}
