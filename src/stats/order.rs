//! Distribution-free intervals for a quantile from order statistics (Conover, *Practical
//! Nonparametric Statistics*, 3rd ed., 1999, §3.2; Hahn & Meeker, *Statistical
//! Intervals*, 1991, §5.2).
//!
//! **Rank convention.** Ranks are 1-based: `x₍₁₎ ≤ … ≤ x₍ₙ₎`. For a continuous
//! distribution whose q-quantile is ξ, the number B of the n values below ξ is
//! Binomial(n, q), and `x₍ₗ₎ ≤ ξ < x₍ᵤ₎` exactly when `l ≤ B ≤ u − 1`. So the interval
//! `[x₍ₗ₎, x₍ᵤ₎]` covers ξ with probability at least
//! `P(l ≤ B ≤ u − 1) = F(u − 1) − F(l − 1)` (F the binomial distribution function), whatever
//! the distribution: with ties the coverage can only grow.
//!
//! **The pair.** The narrowest pair (smallest `u − l`) with `1 ≤ l < u ≤ n` whose coverage
//! reaches the level; of the pairs that narrow, the one with the largest coverage, and of
//! those (a symmetric binomial makes two equal) the one with the smaller l. There is none
//! when even `[x₍₁₎, x₍ₙ₎]` falls short: a 95 % interval for the median needs n ≥ 6, for
//! the 95th percentile n ≥ 59 (`1 − 0.95⁵⁹ ≥ 0.95`). E.g. the median of 200 values:
//! `[x₍₈₆₎, x₍₁₁₄₎]`, coverage 0.9520.
//!
//! The search: for a width w the coverage of `[l, l + w]` is a sum of w consecutive
//! binomial probabilities; the binomial is unimodal, so over l it rises while
//! `P(l + w) > P(l)` and falls after, and its largest value is found by bisection; the
//! largest coverage grows with w, so the narrowest width is found by bisection too.

use super::distributions::BinomialWindow;

/// An interval's ranks and its coverage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrderInterval {
    /// The lower end's rank l (1-based).
    pub lower_rank: u64,
    /// The upper end's rank u (1-based, ≤ n).
    pub upper_rank: u64,
    /// `P(l ≤ B ≤ u − 1)`, B ~ Binomial(n, q): the least probability that the interval
    /// covers the quantile.
    pub coverage: f64,
}

/// The ranks of the interval for quantile `q` (0 < q < 1) of `n` values at `level` (e.g.
/// 0.95), see the module header; `None` when n is too small.
pub fn quantile_interval_ranks(n: u64, q: f64, level: f64) -> Option<OrderInterval> {
    if n < 2 || !(q > 0.0 && q < 1.0) || !(level > 0.0 && level < 1.0) {
        return None;
    }
    let b = BinomialWindow::new(n, q);
    let coverage = |l: u64, u: u64| b.cdf(u as i64 - 1) - b.cdf(l as i64 - 1);
    // the l in 1..=n−w where the coverage of [l, l + w] is largest
    let best_l = |w: u64| -> u64 {
        let (mut lo, mut hi) = (1u64, n - w);
        // invariant: the maximum is at some l in [lo, hi]; it rises at l while
        // P(l + w) > P(l) (beyond a relative 1e-12, so that equal halves of a symmetric
        // binomial count as equal and the smaller l wins)
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            let (up, down) = (b.pmf((mid + w) as i64), b.pmf(mid as i64));
            // both outside the window: rising left of it, falling right of it
            let rising = if up == 0.0 && down == 0.0 {
                ((mid + w) as i64) < b.lo as i64
            } else {
                up > down * (1.0 + 1e-12)
            };
            if rising {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        lo
    };
    let best = |w: u64| {
        let l = best_l(w);
        (l, coverage(l, l + w))
    };
    if best(n - 1).1 < level {
        return None;
    }
    let (mut lo, mut hi) = (1u64, n - 1);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if best(mid).1 >= level {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    let (l, c) = best(lo);
    Some(OrderInterval {
        lower_rank: l,
        upper_rank: l + lo,
        coverage: c,
    })
}

/// The 95 % interval of quantile `q` of sorted `values`: `[x₍ₗ₎, x₍ᵤ₎]`.
pub fn quantile_ci95_sorted(sorted: &[f64], q: f64) -> Option<[f64; 2]> {
    let r = quantile_interval_ranks(sorted.len() as u64, q, super::LEVEL95)?;
    Some([sorted[r.lower_rank as usize - 1], sorted[r.upper_rank as usize - 1]])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::LEVEL95;
    use rand::{Rng, SeedableRng};

    /// Pairs found by brute force in Python over every (l, u) with the coverage from
    /// `scipy.stats.binom.cdf(u − 1, n, q) − scipy.stats.binom.cdf(l − 1, n, q)` (SciPy
    /// 1.17.1): the narrowest reaching 0.95, the largest coverage, the smaller l.
    #[test]
    fn pairs_match_a_brute_force_search_with_scipy() {
        type Case = ((u64, f64), Option<(u64, u64, f64)>);
        let cases: [Case; 11] = [
            ((200, 0.5), Some((86, 114, 0.951998533946168))),
            ((59, 0.95), Some((50, 59, 0.9508618638358861))),
            ((58, 0.95), None),
            ((100, 0.95), Some((91, 100, 0.9658911766162497))),
            ((1000, 0.95), Some((937, 964, 0.9504167703041977))),
            ((20, 0.5), Some((6, 15, 0.9586105346679688))),
            ((5, 0.5), None),
            ((6, 0.5), Some((1, 6, 0.96875))),
            ((30, 0.1), Some((1, 9, 0.9555890127195255))),
            ((500, 0.5), Some((228, 272, 0.9507837562597026))),
            ((1024, 0.95), Some((959, 987, 0.9557995290840134))),
        ];
        for ((n, q), expected) in cases {
            let got = quantile_interval_ranks(n, q, LEVEL95);
            match (got, expected) {
                (None, None) => {}
                (Some(g), Some((l, u, c))) => {
                    assert_eq!((g.lower_rank, g.upper_rank), (l, u), "n = {n}, q = {q}");
                    assert!(
                        (g.coverage - c).abs() < 1e-12,
                        "n = {n}, q = {q}: {} against {c}",
                        g.coverage
                    );
                }
                _ => panic!("n = {n}, q = {q}: {got:?} against {expected:?}"),
            }
        }
    }

    /// For many n and q: the coverage reaches the level, and no narrower pair does
    /// (checked over every pair of the next smaller width).
    #[test]
    fn the_pair_is_the_narrowest_that_reaches_the_level() {
        for n in [6u64, 7, 10, 13, 25, 59, 60, 77, 150, 301] {
            for q in [0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95] {
                let b = BinomialWindow::new(n, q);
                let cov = |l: u64, u: u64| b.cdf(u as i64 - 1) - b.cdf(l as i64 - 1);
                let Some(r) = quantile_interval_ranks(n, q, LEVEL95) else {
                    assert!(cov(1, n) < LEVEL95, "n = {n}, q = {q}: an interval exists");
                    continue;
                };
                assert!(r.coverage >= LEVEL95 && r.lower_rank >= 1 && r.upper_rank <= n);
                assert!((cov(r.lower_rank, r.upper_rank) - r.coverage).abs() < 1e-15);
                let w = r.upper_rank - r.lower_rank;
                for l in 1..=n - (w - 1) {
                    assert!(
                        cov(l, l + w - 1) < LEVEL95,
                        "n = {n}, q = {q}: [{l}, {}] is narrower",
                        l + w - 1
                    );
                }
                for l in 1..=n - w {
                    assert!(
                        cov(l, l + w) <= r.coverage + 1e-12,
                        "n = {n}, q = {q}: [{l}, {}] covers more",
                        l + w
                    );
                }
            }
        }
    }

    /// The interval covers the true quantile of a distribution at its stated coverage: over
    /// 4000 samples of 80 exponential values each (seeded), for the median and the 90th
    /// percentile, within 3.5 binomial standard errors of `P(l ≤ B ≤ u − 1)`.
    #[test]
    fn it_covers_the_true_quantile_by_simulation() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20);
        for q in [0.5f64, 0.9] {
            let truth = -(1.0 - q).ln();
            let r = quantile_interval_ranks(80, q, LEVEL95).unwrap();
            let reps = 4000;
            let mut hits = 0;
            for _ in 0..reps {
                let mut v: Vec<f64> = (0..80).map(|_| -(1.0 - rng.random::<f64>()).ln()).collect();
                v.sort_by(f64::total_cmp);
                let [lo, hi] = quantile_ci95_sorted(&v, q).unwrap();
                hits += usize::from(lo <= truth && truth <= hi);
            }
            let observed = hits as f64 / reps as f64;
            // 3.5 binomial standard errors of the stated coverage
            let se = (r.coverage * (1.0 - r.coverage) / reps as f64).sqrt();
            assert!(
                (observed - r.coverage).abs() < 3.5 * se,
                "q = {q}: {observed} against {}",
                r.coverage
            );
        }
    }

    #[test]
    fn large_n_is_fast_and_centred() {
        let r = quantile_interval_ranks(10_000_000, 0.5, LEVEL95).unwrap();
        // ±1.96·√(n/4) ≈ ±3099 about n/2
        let half = (r.upper_rank - r.lower_rank) as f64 / 2.0;
        assert!((half - 3099.0).abs() < 3.0, "{r:?}");
        assert!(r.coverage >= 0.95 && r.coverage < 0.9502);
        assert_eq!(quantile_interval_ranks(1, 0.5, LEVEL95), None);
        assert_eq!(quantile_interval_ranks(100, 1.0, LEVEL95), None);
    }
}
