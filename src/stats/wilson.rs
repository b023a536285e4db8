//! The Wilson score interval of a binomial rate (Wilson, "Probable inference, the law of
//! succession, and statistical inference", JASA 22, 1927; recommended over the Wald
//! interval by Agresti & Coull, "Approximate is better than 'exact' for interval
//! estimation of binomial proportions", Am. Stat. 52, 1998):
//!
//! `centre = (p̂ + z²/2n)/(1 + z²/n)`, `half = z·√(p̂(1 − p̂)/n + z²/4n²)/(1 + z²/n)`,
//! with `p̂ = k/n`. Unlike `p̂ ± z·√(p̂(1 − p̂)/n)` it stays within [0, 1] and does not
//! collapse to a point at k = 0 or k = n.

use super::Z95;

/// The Wilson interval of `successes` in `trials` at `z` standard errors; `None` without
/// trials.
pub fn wilson_interval(successes: u64, trials: u64, z: f64) -> Option<[f64; 2]> {
    if trials == 0 || successes > trials {
        return None;
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = z * z;
    let denominator = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denominator;
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denominator;
    // at k = 0 (k = n) the lower (upper) end is 0 (1) exactly; rounding may leave 1e-17
    let lo = if successes == 0 { 0.0 } else { (centre - half).max(0.0) };
    let hi = if successes == trials {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    Some([lo, hi])
}

/// The 95 % Wilson interval ([`Z95`]).
pub fn wilson_ci95(successes: u64, trials: u64) -> Option<[f64; 2]> {
    wilson_interval(successes, trials, Z95)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 2], b: [f64; 2]) -> bool {
        (a[0] - b[0]).abs() < 1e-15 && (a[1] - b[1]).abs() < 1e-15
    }

    /// `scipy.stats.binomtest(k, n).proportion_ci(method="wilson")`, SciPy 1.17.1.
    #[test]
    fn matches_scipy() {
        let cases = [
            ((105, 200), [0.4559739601468475, 0.5930837735342891]),
            ((0, 20), [0.0, 0.16112515805281935]),
            ((20, 20), [0.8388748419471808, 1.0]),
            ((1, 3), [0.06149194472039626, 0.7923403991979523]),
            ((57, 59), [0.8845642924988925, 0.9906540909083387]),
        ];
        for ((k, n), expected) in cases {
            let got = wilson_ci95(k, n).unwrap();
            assert!(close(got, expected), "{k}/{n}: {got:?} against {expected:?}");
        }
        assert_eq!(wilson_ci95(0, 0), None);
        assert_eq!(wilson_ci95(3, 2), None);
    }

    /// The interval's coverage, computed exactly over every outcome of Binomial(n, p):
    /// near 95 % (Agresti & Coull's figures: within about ±1.5 % away from the ends).
    #[test]
    fn coverage_is_near_the_level() {
        use crate::stats::distributions::BinomialWindow;
        for &(n, p) in &[(50u64, 0.3), (200, 0.5), (200, 0.1), (1000, 0.9)] {
            let w = BinomialWindow::new(n, p);
            let coverage: f64 = (0..=n)
                .filter(|&k| {
                    let [lo, hi] = wilson_ci95(k, n).unwrap();
                    lo <= p && p <= hi
                })
                .map(|k| w.pmf(k as i64))
                .sum();
            assert!((coverage - 0.95).abs() < 0.015, "n = {n}, p = {p}: {coverage}");
        }
    }
}
