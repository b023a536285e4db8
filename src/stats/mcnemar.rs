//! McNemar's exact test of paired successes (McNemar, "Note on the sampling error of the
//! difference between correlated proportions or percentages", Psychometrika 12, 1947; the
//! exact binomial form in Agresti, *Categorical Data Analysis*, 3rd ed., 2013, §11.1).
//!
//! Of the pairs (A's trial, B's trial on the same draws), b are those where A succeeded
//! and B did not, c the reverse; the concordant pairs say nothing about a difference.
//! Under "A and B succeed equally often", b ~ Binomial(b + c, 1/2), and the two-sided
//! p-value is `min(1, 2·P(B ≤ min(b, c)))`.

use super::distributions::binomial_half_cdf;
use serde::Serialize;

/// McNemar's test of one pair.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct McNemar {
    /// Pairs where A succeeded and B did not.
    pub b: u64,
    /// Pairs where B succeeded and A did not.
    pub c: u64,
    /// The exact two-sided p-value (1 when b = c, and without discordant pairs).
    pub p: f64,
}

/// McNemar's exact test of `b` against `c` discordant pairs.
pub fn mcnemar_exact(b: u64, c: u64) -> McNemar {
    let n = b + c;
    let p = if n == 0 {
        1.0
    } else {
        (2.0 * binomial_half_cdf(n, b.min(c))).min(1.0)
    };
    McNemar { b, c, p }
}

/// Count b and c from paired outcomes `(a succeeded, b succeeded)`.
pub fn discordant(pairs: impl IntoIterator<Item = (bool, bool)>) -> (u64, u64) {
    pairs.into_iter().fold((0, 0), |(b, c), (x, y)| match (x, y) {
        (true, false) => (b + 1, c),
        (false, true) => (b, c + 1),
        _ => (b, c),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `min(1, 2*scipy.stats.binom.cdf(min(b, c), b + c, 0.5))`, equal to
    /// `scipy.stats.binomtest(min(b, c), b + c, 0.5).pvalue` (SciPy 1.17.1).
    #[test]
    fn matches_scipy() {
        let cases = [
            ((3, 11), 0.057373046875),
            ((0, 5), 0.0625),
            ((7, 7), 1.0),
            ((0, 0), 1.0),
            ((40, 62), 0.037066767438560584),
            ((1200, 1310), 0.029561028111364646),
        ];
        for ((b, c), p) in cases {
            let t = mcnemar_exact(b, c);
            assert!((t.p / p - 1.0).abs() < 1e-10, "b = {b}, c = {c}: {} against {p}", t.p);
            assert_eq!(mcnemar_exact(c, b).p, t.p, "symmetric in b and c");
            assert_eq!((t.b, t.c), (b, c));
        }
        assert_eq!(
            discordant([
                (true, false),
                (true, true),
                (false, true),
                (true, false),
                (false, false)
            ]),
            (2, 1)
        );
    }
}
