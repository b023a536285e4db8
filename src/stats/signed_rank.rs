//! Wilcoxon's signed-rank test of paired differences and the Hodges–Lehmann estimate with
//! its distribution-free interval (Hollander, Wolfe & Chicken, *Nonparametric Statistical
//! Methods*, 3rd ed., 2014, ch. 3: §3.1 the test, §3.2 the estimate, §3.3 the interval).
//!
//! **The test.** The differences d are ranked by |d| (average ranks for ties); `T⁺` is the
//! sum of the ranks of the positive ones, `T⁻` of the negative. Zeros:
//! - [`ZeroMethod::Wilcox`] drops them before ranking (Wilcoxon 1945);
//! - [`ZeroMethod::Pratt`] ranks them with the others and then leaves their ranks out of
//!   both sums (Pratt 1959), with the normal approximation's mean and variance corrected
//!   for them (Cureton 1967).
//!
//! The p-value is exact — the distribution of `T⁺` over the 2ⁿ equally likely sign
//! patterns — when at most 50 differences are ranked and there are no ties and no zeros
//! left among them. Otherwise it is the normal approximation without continuity
//! correction: `z = (T⁺ − μ)/σ`, `μ = n(n + 1)/4`, `σ² = [n(n + 1)(2n + 1) − Σ(t³ − t)/2]/24`
//! over the tie groups of size t (with Pratt, μ and σ² less the zeros' own share, and the
//! zeros no tie group). These are SciPy's `scipy.stats.wilcoxon` definitions with
//! `method="exact"` or `"asymptotic"` and `correction=False`, which the tests compare with.
//! Differences may be ±∞ (a trial that never got there, see [`crate::sim::sweep::compare`]):
//! they take the largest ranks, tied with each other.
//!
//! **The estimate.** The Hodges–Lehmann estimate of the median difference is the median of
//! the n(n + 1)/2 Walsh averages `(dᵢ + dⱼ)/2`, i ≤ j (all differences, zeros included).
//! Its 95 % interval is `[W₍ₖ₎, W₍ₙ₊₁₋ₖ₎]` over the sorted Walsh averages (N of them), with
//! k the largest rank such that `P(T⁺ ≤ k − 1) ≤ 0.025` under the null distribution of n:
//! exact up to n = 200, beyond it `k = ⌊n(n + 1)/4 − z·√(n(n + 1)(2n + 1)/24) + ½⌋`, which
//! at n = 100–300 is one rank below the exact k (one Walsh average wider). Without ties the
//! interval covers the median of a symmetric distribution with probability at least
//! `1 − 2·P(T⁺ ≤ k − 1)` ≥ 95 %, whatever the distribution. For large n the averages are
//! not stored: the k-th is selected by bisection on its value, counting the averages
//! below a value in O(n) with two pointers, then sorting the few left in the last bracket.

use super::distributions::{normal_cdf, normal_sf};
use super::Z95;
use serde::Serialize;

/// What to do with zero differences (see the module header).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ZeroMethod {
    /// Drop them (Wilcoxon).
    Wilcox,
    /// Rank them, then leave them out of the sums (Pratt).
    Pratt,
}

/// The alternative hypothesis about the differences' median.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Alternative {
    /// It is not 0.
    TwoSided,
    /// It is above 0.
    Greater,
    /// It is below 0.
    Less,
}

/// The signed-rank test of one set of differences.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SignedRank {
    /// Differences ranked (zeros excluded with Wilcox, included with Pratt).
    pub n: u64,
    /// Zero differences.
    pub zeros: u64,
    /// The sum of the ranks of the positive differences.
    pub r_plus: f64,
    /// The sum of the ranks of the negative differences.
    pub r_minus: f64,
    /// True for the exact distribution, false for the normal approximation.
    pub exact: bool,
    /// The normal approximation's z (`None` when exact, or when nothing is left to rank).
    pub z: Option<f64>,
    /// The p-value (1 when every difference is zero).
    pub p: f64,
}

/// The exact null distribution of `T⁺` for n ranks 1…n: `P(T⁺ = s)`, s = 0…n(n + 1)/2.
/// Each step halves, so for n ≤ 50 every probability is exact (a multiple of 2⁻ⁿ below
/// 2⁵³·2⁻ⁿ).
pub fn exact_null(n: usize) -> Vec<f64> {
    let total = n * (n + 1) / 2;
    let mut p = vec![0.0; total + 1];
    p[0] = 1.0;
    let mut top = 0;
    for k in 1..=n {
        top += k;
        for s in (0..=top).rev() {
            let with = if s >= k { p[s - k] } else { 0.0 };
            p[s] = 0.5 * (p[s] + with);
        }
    }
    p
}

/// Average ranks (1-based) of `values` and the sizes of their tie groups.
fn average_ranks(values: &[f64]) -> (Vec<f64>, Vec<usize>) {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut ranks = vec![0.0; values.len()];
    let mut groups = Vec::new();
    let mut i = 0;
    while i < order.len() {
        let mut j = i + 1;
        while j < order.len() && values[order[j]] == values[order[i]] {
            j += 1;
        }
        let rank = (i + 1 + j) as f64 / 2.0;
        for &k in &order[i..j] {
            ranks[k] = rank;
        }
        groups.push(j - i);
        i = j;
    }
    (ranks, groups)
}

/// Wilcoxon's signed-rank test of `d` (see the module header); `None` when empty or a
/// difference is NaN.
pub fn signed_rank_test(d: &[f64], zero: ZeroMethod, alternative: Alternative) -> Option<SignedRank> {
    if d.is_empty() || d.iter().any(|x| x.is_nan()) {
        return None;
    }
    let zeros = d.iter().filter(|&&x| x == 0.0).count();
    let ranked: Vec<f64> = match zero {
        ZeroMethod::Wilcox => d.iter().copied().filter(|&x| x != 0.0).collect(),
        ZeroMethod::Pratt => d.to_vec(),
    };
    let n = ranked.len();
    let abs: Vec<f64> = ranked.iter().map(|x| x.abs()).collect();
    let (ranks, groups) = average_ranks(&abs);
    let (mut r_plus, mut r_minus) = (0.0, 0.0);
    for (x, r) in ranked.iter().zip(&ranks) {
        if *x > 0.0 {
            r_plus += r;
        } else if *x < 0.0 {
            r_minus += r;
        }
    }
    let nonzero = n - if zero == ZeroMethod::Pratt { zeros } else { 0 };
    let mut out = SignedRank {
        n: n as u64,
        zeros: zeros as u64,
        r_plus,
        r_minus,
        exact: false,
        z: None,
        p: 1.0,
    };
    if nonzero == 0 {
        return Some(out);
    }
    let ties = groups.iter().any(|&t| t > 1);
    let zeros_ranked = zero == ZeroMethod::Pratt && zeros > 0;
    if n <= 50 && !ties && !zeros_ranked {
        let null = exact_null(n);
        let t = r_plus.round() as usize;
        let cdf: f64 = null[..=t].iter().sum();
        let sf: f64 = null[t..].iter().sum();
        out.exact = true;
        out.p = match alternative {
            Alternative::Less => cdf,
            Alternative::Greater => sf,
            Alternative::TwoSided => (2.0 * cdf.min(sf)).min(1.0),
        };
        return Some(out);
    }
    let nf = n as f64;
    let mut mean = nf * (nf + 1.0) / 4.0;
    let mut var24 = nf * (nf + 1.0) * (2.0 * nf + 1.0);
    let mut tie_sum: f64 = groups.iter().map(|&t| (t as f64).powi(3) - t as f64).sum();
    if zeros_ranked {
        let z0 = zeros as f64;
        mean -= z0 * (z0 + 1.0) / 4.0;
        var24 -= z0 * (z0 + 1.0) * (2.0 * z0 + 1.0);
        // the zeros are the first group of the sorted |d|, and no tie group
        tie_sum -= z0.powi(3) - z0;
    }
    let sd = ((var24 - tie_sum / 2.0) / 24.0).max(0.0).sqrt();
    if !(sd > 0.0) {
        return Some(out);
    }
    let z = (r_plus - mean) / sd;
    out.z = Some(z);
    out.p = match alternative {
        Alternative::Less => normal_cdf(z),
        Alternative::Greater => normal_sf(z),
        Alternative::TwoSided => (2.0 * normal_cdf(-z.abs())).min(1.0),
    };
    Some(out)
}

/// The Hodges–Lehmann estimate of a median difference and its interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HodgesLehmann {
    /// Differences.
    pub n: u64,
    /// The median of the Walsh averages.
    pub estimate: f64,
    /// `[W₍ₖ₎, W₍ₙ₊₁₋ₖ₎]`; `None` when n is too small for 95 % (n < 6).
    pub ci95: Option<[f64; 2]>,
    /// The interval's coverage without ties: exact up to n = 200, nominal beyond.
    pub coverage: Option<f64>,
}

fn walsh(a: f64, b: f64) -> f64 {
    0.5 * (a + b)
}

/// The Walsh averages ≤ t of sorted `x` (O(n), two pointers).
fn walsh_count_le(x: &[f64], t: f64) -> u64 {
    let n = x.len();
    let mut j = n;
    let mut total = 0u64;
    for i in 0..n {
        while j > i && walsh(x[i], x[j - 1]) > t {
            j -= 1;
        }
        if j <= i {
            break;
        }
        total += (j - i) as u64;
    }
    total
}

/// The Walsh averages materialised at most: beyond, they are selected.
const WALSH_STORED: u64 = 1 << 20;

/// The k-th smallest (1-based) Walsh average of sorted `x`.
fn walsh_kth(x: &[f64], k: u64, stored: u64) -> f64 {
    let n = x.len();
    let total = (n * (n + 1) / 2) as u64;
    if total <= stored {
        let mut all = Vec::with_capacity(total as usize);
        for i in 0..n {
            for j in i..n {
                all.push(walsh(x[i], x[j]));
            }
        }
        all.sort_by(f64::total_cmp);
        return all[(k - 1) as usize];
    }
    // invariant: count(≤ lo) < k ≤ count(≤ hi)
    let (mut lo, mut hi) = (x[0], x[n - 1]);
    let mut below = walsh_count_le(x, lo);
    if below >= k {
        return lo;
    }
    loop {
        let in_bracket = walsh_count_le(x, hi) - below;
        let mid = lo + (hi - lo) / 2.0;
        if in_bracket <= (4 * n as u64).max(4096) || mid <= lo || mid >= hi {
            break;
        }
        let c = walsh_count_le(x, mid);
        if c >= k {
            hi = mid;
        } else {
            lo = mid;
            below = c;
        }
    }
    // the averages in (lo, hi]: for each i, the j ≥ i between two bounds
    let mut left = Vec::new();
    for i in 0..n {
        let from = i + x[i..].partition_point(|&v| walsh(x[i], v) <= lo);
        let to = i + x[i..].partition_point(|&v| walsh(x[i], v) <= hi);
        left.extend((from..to).map(|j| walsh(x[i], x[j])));
    }
    left.sort_by(f64::total_cmp);
    left[(k - below - 1) as usize]
}

/// The rank k of the interval's lower end and its coverage, for n differences.
fn interval_rank(n: usize) -> Option<(u64, f64)> {
    let total = (n * (n + 1) / 2) as u64;
    if n <= 200 {
        let null = exact_null(n);
        let mut cdf = 0.0;
        let mut k = 0u64;
        // k = the largest with P(T⁺ ≤ k − 1) ≤ 0.025
        for (s, p) in null.iter().enumerate() {
            if cdf + p > 0.025 {
                // P(T⁺ ≤ s) exceeds it, P(T⁺ ≤ s − 1) = cdf does not: k − 1 = s − 1
                k = s as u64;
                break;
            }
            cdf += p;
        }
        return (k >= 1 && 2 * k <= total + 1).then_some((k, 1.0 - 2.0 * cdf));
    }
    let nf = n as f64;
    let k = (nf * (nf + 1.0) / 4.0 - Z95 * (nf * (nf + 1.0) * (2.0 * nf + 1.0) / 24.0).sqrt() + 0.5).floor();
    (k >= 1.0).then_some((k as u64, super::LEVEL95))
}

/// The Hodges–Lehmann estimate of the median of `d` and its 95 % interval (see the
/// module header); `None` when empty or a difference is not finite.
pub fn hodges_lehmann(d: &[f64]) -> Option<HodgesLehmann> {
    hodges_lehmann_with(d, WALSH_STORED)
}

fn hodges_lehmann_with(d: &[f64], stored: u64) -> Option<HodgesLehmann> {
    if d.is_empty() || d.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let mut x = d.to_vec();
    x.sort_by(f64::total_cmp);
    let n = x.len();
    let total = (n * (n + 1) / 2) as u64;
    let estimate = if total % 2 == 1 {
        walsh_kth(&x, total / 2 + 1, stored)
    } else {
        0.5 * (walsh_kth(&x, total / 2, stored) + walsh_kth(&x, total / 2 + 1, stored))
    };
    let rank = interval_rank(n);
    Some(HodgesLehmann {
        n: n as u64,
        estimate,
        ci95: rank.map(|(k, _)| [walsh_kth(&x, k, stored), walsh_kth(&x, total + 1 - k, stored)]),
        coverage: rank.map(|(_, c)| c),
    })
}

#[cfg(test)]
pub(crate) mod tests_data {
    /// `numpy.round(numpy.random.default_rng(5).normal(0.3, 1, 60), 6)`.
    pub const D4: [f64; 60] = [
        -0.501931, -1.024359, 0.051638, 0.720445, 1.436047, 0.409706, -0.252647, -0.48478, 1.048746, 1.934783,
        0.572769, -0.933329, -0.658265, 1.900019, 0.502882, -1.432135, 0.216304, -0.863226, -0.329288, -0.188006,
        -0.413313, 0.853378, 0.236914, -0.289431, 0.709638, 1.129855, -1.343023, 0.04327, -0.680747, 0.126845,
        -0.989419, 0.32069, 0.262114, -0.004338, -0.747927, -0.09619, -0.791329, -1.055209, 0.524786, -0.80935,
        1.470296, 1.016588, -1.697817, 0.572129, -0.801717, 0.333057, 0.343632, -1.68843, 0.066577, 0.04421, 1.262001,
        -0.881447, 1.038042, -0.798973, -0.031291, -0.540473, 1.748731, 0.868213, 2.731733, 0.941916,
    ];
}

#[cfg(test)]
mod tests {
    use super::tests_data::D4;
    use super::*;
    use rand::{Rng, SeedableRng};

    const D1: [f64; 9] = [0.952, -0.147, 1.022, 0.43, 0.62, 0.59, 0.49, -0.08, 0.01];
    const D2: [f64; 12] = [0.5, -1.2, 2.0, 2.0, -0.3, 1.1, 0.0, 3.3, -0.7, 1.6, 2.2, 0.9];

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-300)
    }

    /// `scipy.stats.wilcoxon(d, method="exact", alternative=…)` (SciPy 1.17.1): D1 two-sided
    /// statistic 5 (min(T⁺, T⁻)), p 0.0390625; greater T⁺ = 40, p 0.01953125; less
    /// 0.986328125.
    #[test]
    fn exact_matches_scipy() {
        let t = signed_rank_test(&D1, ZeroMethod::Wilcox, Alternative::TwoSided).unwrap();
        assert!(t.exact);
        assert_eq!((t.r_plus, t.r_minus), (40.0, 5.0));
        assert!(close(t.p, 0.0390625, 1e-15), "{}", t.p);
        let g = signed_rank_test(&D1, ZeroMethod::Wilcox, Alternative::Greater).unwrap();
        assert!(close(g.p, 0.01953125, 1e-15));
        let l = signed_rank_test(&D1, ZeroMethod::Wilcox, Alternative::Less).unwrap();
        assert!(close(l.p, 0.986328125, 1e-15));
        // a zero dropped leaves 9 untied: exact, as scipy's method="exact" with
        // zero_method="wilcox": statistic 5, p 0.0390625
        let d3 = [1.5, -0.2, 0.0, 2.3, 0.7, -1.1, 3.1, 0.4, 2.9, 1.8];
        let t = signed_rank_test(&d3, ZeroMethod::Wilcox, Alternative::TwoSided).unwrap();
        assert!(t.exact && t.n == 9 && t.zeros == 1 && t.r_minus == 5.0);
        assert!(close(t.p, 0.0390625, 1e-15));
        // with Pratt the zero is ranked: normal approximation
        assert!(
            !signed_rank_test(&d3, ZeroMethod::Pratt, Alternative::TwoSided)
                .unwrap()
                .exact
        );
        // n = 50 (rng = numpy.random.default_rng(5); D4 drawn first, then D5 =
        // numpy.round(rng.normal(0.2, 1, 50), 6)): statistic 625, p 0.9085978224870299
        let t = signed_rank_test(&D5, ZeroMethod::Wilcox, Alternative::TwoSided).unwrap();
        assert!(t.exact && t.r_plus.min(t.r_minus) == 625.0);
        assert!(close(t.p, 0.9085978224870299, 1e-13), "{}", t.p);
    }

    /// `scipy.stats.wilcoxon(D2, zero_method=…, method="asymptotic", correction=False)`:
    /// wilcox statistic 10, p 0.04076025391056936, z −2.045960532487017 (greater
    /// 0.02038012695528468, less 0.9796198730447153); pratt statistic 13, p
    /// 0.04520985139754179, z −2.0026967170102976 (greater 0.022604925698770897).
    /// D4 (n = 60, `numpy.round(numpy.random.default_rng(5).normal(0.3, 1, 60), 6)`):
    /// statistic 845, p 0.606334867988235.
    #[test]
    fn normal_approximation_matches_scipy() {
        let w = signed_rank_test(&D2, ZeroMethod::Wilcox, Alternative::TwoSided).unwrap();
        assert!(!w.exact && w.n == 11 && w.zeros == 1);
        assert_eq!(w.r_plus.min(w.r_minus), 10.0);
        assert!(close(w.p, 0.04076025391056936, 1e-12), "{}", w.p);
        assert!(close(w.z.unwrap().abs(), 2.045960532487017, 1e-12));
        let g = signed_rank_test(&D2, ZeroMethod::Wilcox, Alternative::Greater).unwrap();
        assert!(close(g.p, 0.02038012695528468, 1e-12));
        let l = signed_rank_test(&D2, ZeroMethod::Wilcox, Alternative::Less).unwrap();
        assert!(close(l.p, 0.9796198730447153, 1e-12));
        let p = signed_rank_test(&D2, ZeroMethod::Pratt, Alternative::TwoSided).unwrap();
        assert!(p.n == 12 && p.r_plus.min(p.r_minus) == 13.0);
        assert!(close(p.p, 0.04520985139754179, 1e-12), "{}", p.p);
        assert!(close(p.z.unwrap().abs(), 2.0026967170102976, 1e-12));
        let pg = signed_rank_test(&D2, ZeroMethod::Pratt, Alternative::Greater).unwrap();
        assert!(close(pg.p, 0.022604925698770897, 1e-12));
        let t = signed_rank_test(&D4, ZeroMethod::Wilcox, Alternative::TwoSided).unwrap();
        assert!(!t.exact && t.r_plus.min(t.r_minus) == 845.0);
        assert!(close(t.p, 0.606334867988235, 1e-12), "{}", t.p);
    }

    #[test]
    fn edge_cases() {
        let t = signed_rank_test(&[0.0, 0.0], ZeroMethod::Wilcox, Alternative::TwoSided).unwrap();
        assert_eq!((t.n, t.p, t.z), (0, 1.0, None));
        let t = signed_rank_test(&[0.0, 0.0], ZeroMethod::Pratt, Alternative::TwoSided).unwrap();
        assert_eq!(t.p, 1.0);
        assert_eq!(signed_rank_test(&[], ZeroMethod::Wilcox, Alternative::TwoSided), None);
        assert_eq!(
            signed_rank_test(&[1.0, f64::NAN], ZeroMethod::Wilcox, Alternative::TwoSided),
            None
        );
        // infinite differences take the largest ranks, tied: 1, 2, then 3.5 and 3.5
        let t = signed_rank_test(
            &[0.5, -1.0, f64::INFINITY, f64::INFINITY],
            ZeroMethod::Wilcox,
            Alternative::TwoSided,
        )
        .unwrap();
        assert_eq!((t.r_plus, t.r_minus), (8.0, 2.0));
        assert!(!t.exact, "tied");
        let t = signed_rank_test(
            &[0.5, f64::NEG_INFINITY, 0.25],
            ZeroMethod::Wilcox,
            Alternative::TwoSided,
        )
        .unwrap();
        assert_eq!((t.r_plus, t.r_minus), (3.0, 3.0));
        // the exact null distribution: n = 3 → sums 0..6 with counts 1 1 1 2 1 1 1
        let null = exact_null(3);
        assert_eq!(
            null.iter().map(|p| p * 8.0).collect::<Vec<_>>(),
            vec![1.0, 1.0, 1.0, 2.0, 1.0, 1.0, 1.0]
        );
    }

    /// The Hodges–Lehmann estimate of D1 is 0.46 (the median of the 45 Walsh averages); the
    /// intervals below by brute force in Python: the sorted Walsh averages
    /// `sorted((d[i] + d[j])/2 for i <= j)` at ranks k and N + 1 − k, k the largest with
    /// `scipy.stats._wilcoxon.WilcoxonDistribution(n).cdf(k - 1) <= 0.025` (SciPy 1.17.1).
    #[test]
    fn hodges_lehmann_matches_a_brute_force_computation() {
        let h = hodges_lehmann(&D1).unwrap();
        assert!((h.estimate - 0.46).abs() < 1e-15, "{}", h.estimate);
        for (d, estimate, [lo, hi], coverage) in hl_cases() {
            let h = hodges_lehmann(d).unwrap();
            assert!(
                (h.estimate - estimate).abs() < 1e-12,
                "{} against {estimate}",
                h.estimate
            );
            let [a, b] = h.ci95.unwrap();
            assert!(
                (a - lo).abs() < 1e-12 && (b - hi).abs() < 1e-12,
                "[{a}, {b}] against [{lo}, {hi}]"
            );
            assert!((h.coverage.unwrap() - coverage).abs() < 1e-12);
        }
        assert_eq!(hodges_lehmann(&[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap().ci95, None);
        assert!(hodges_lehmann(&[1.0; 6]).unwrap().ci95.is_some());
        assert_eq!(hodges_lehmann(&[1.0, f64::INFINITY]), None);
    }

    /// The selection of a Walsh average without storing them gives the stored ones' answer,
    /// with ties and at every rank tried.
    #[test]
    fn walsh_selection_equals_sorting() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for n in [1usize, 2, 7, 300, 2001] {
            let mut x: Vec<f64> = (0..n).map(|_| (rng.random_range(-50..50) as f64) * 0.25).collect();
            x.sort_by(f64::total_cmp);
            let total = (n * (n + 1) / 2) as u64;
            for k in [1, total / 3 + 1, total / 2 + 1, total] {
                assert_eq!(walsh_kth(&x, k, 0), walsh_kth(&x, k, u64::MAX), "n = {n}, k = {k}");
            }
        }
        // a large sample: 4.5·10⁶ averages, selected, against sorting them
        let d: Vec<f64> = (0..3000).map(|_| rng.random::<f64>() - 0.3).collect();
        let h = hodges_lehmann(&d).unwrap();
        let [lo, hi] = h.ci95.unwrap();
        // the centre of U(−0.3, 0.7) is 0.2; the interval's half width ≈ 1.96·0.289·√(π/3)/√n
        assert!(lo < 0.2 && 0.2 < hi && hi - lo < 0.04, "{h:?}");
        assert_eq!(h, hodges_lehmann_with(&d, u64::MAX).unwrap());
    }
    const D5: [f64; 50] = [
        1.044993, 1.040683, -0.406612, 0.129972, 1.550389, -0.196551, 0.3888, 0.178777, 0.809216, -0.164909, 0.047638,
        0.442381, 0.303023, -0.664973, 1.095783, -1.098481, -1.001116, -1.082492, 1.166972, -0.160608, -0.771036,
        -0.936021, 0.621131, -0.854841, -1.072078, 0.813993, -0.996708, -0.122438, 0.193238, -0.245335, 0.145906,
        1.538773, -0.316894, -1.059307, -1.636746, -0.004766, -0.152257, 0.465091, -0.264245, -0.278638, -0.521316,
        -0.31976, 0.360227, -0.180353, 0.300442, 2.101187, 0.679118, -1.37609, 1.93353, 0.54781,
    ];
    const D6: [f64; 250] = [
        0.409929, 0.048001, 0.309676, 0.388355, -0.306511, 0.535737, 0.091328, -0.345919, -2.7508, -0.203866, 0.25861,
        0.043749, -0.081671, 0.132359, -0.117828, 1.162998, 0.237973, 0.749443, -2.105932, 0.548803, 0.625219,
        1.800064, -0.785761, -0.464806, -0.122455, 0.651162, -0.035423, -0.0472, -0.519816, 0.881208, 0.349127,
        1.41567, -0.404591, 0.301712, 0.025927, -1.1691, -2.110465, -0.8757, 1.003914, -0.479216, 0.374841, 0.388348,
        -0.76466, 0.297589, 0.510876, -0.167178, 0.643334, 0.17896, -0.437674, -0.01404, -0.545646, -0.172055,
        -0.182166, 0.096263, 0.221532, 0.253122, 0.116304, 0.295833, 0.119339, 0.171704, 0.6226, 0.697712, -0.254172,
        0.014511, 0.789023, 0.596665, 0.06269, 0.505075, -1.084746, 0.565135, 0.698746, -0.638502, -0.116257, 0.457683,
        0.129478, -2.189894, 0.362957, -0.796526, 0.715275, 0.726798, -0.489719, 0.776011, 0.624512, 1.867793,
        0.467705, -0.318491, -0.127457, 0.183029, -0.783752, 0.879249, 0.409815, -0.127239, 1.50012, -0.023691,
        0.024745, 0.91128, 0.3357, -0.497509, 0.313021, 0.579359, -0.107612, 0.516175, 0.556872, -0.859418, -0.249631,
        -0.035097, 1.432547, -0.337957, 0.135815, -0.349096, -1.044569, 0.628852, -0.352115, -0.043598, 0.002895,
        -0.292649, -0.01269, -0.417478, -1.203998, 1.532229, 0.751215, 1.221009, 1.23303, -0.72848, -1.009502,
        -0.051773, 0.013737, -0.86163, 1.220687, 0.127186, -0.194554, -0.190069, -0.251714, 1.142255, -1.025005,
        0.668584, -1.024119, 0.651808, 0.406344, 0.379707, 0.05168, 0.285302, 0.010928, 0.026173, 0.621207, -0.250504,
        -0.862037, -0.287003, 1.031314, 0.001073, -0.179249, -0.552234, 0.807424, 0.515339, 0.041839, 0.614505,
        0.004705, -0.211838, -0.294005, -0.988949, -0.029566, -0.004404, 0.044217, -0.33129, -0.89197, -0.072449,
        -0.449309, 0.098216, -0.30859, -0.301612, -0.475835, 0.105356, 0.403543, 1.42374, -0.571391, -0.73944,
        0.336029, -3.687734, 0.365051, 0.183291, 0.23839, 0.645445, 0.856731, -0.112994, 0.210045, -0.145558,
        -0.727602, 0.095211, 0.648429, -2.362518, -0.02794, -0.509977, -0.188855, -0.836448, -0.159616, -0.860769,
        0.948122, 0.393967, 0.956006, -0.412748, 0.043097, 0.095923, 0.439993, -0.102609, 0.144383, -0.513528,
        5.982371, 0.197895, 0.524454, 0.5059, 0.141881, -0.130249, -0.621732, -0.206219, 0.354692, -0.496355, 0.249277,
        0.645064, 0.333755, 0.22076, -1.053681, 1.001516, -0.695663, 0.531268, 0.290994, 0.026061, -0.65213, 0.55057,
        1.196745, -0.15729, 0.332945, -0.011342, -0.031358, 1.097556, 0.176371, 1.688171, 0.276456, -0.233222,
        0.919816, -0.434886, 0.376486, 0.165679, -0.452592, -0.668654, 1.155357, -0.079079, -0.276434, -0.738637,
        0.12929, -0.049028,
    ];

    /// `(differences, estimate, interval, coverage)`, computed as the test above says; D6 is
    /// `numpy.round(numpy.random.default_rng(6).standard_t(3, 250)*0.5 + 0.1, 6)` (n = 250,
    /// beyond the exact ranks: k from the normal formula).
    fn hl_cases() -> Vec<(&'static [f64], f64, [f64; 2], f64)> {
        vec![
            (&D1, 0.45999999999999996, [0.01, 0.786], 0.9609375),
            (&D2, 0.9750000000000001, [0.0, 1.9000000000000001], 0.95751953125),
            (
                &D5,
                0.014164499999999997,
                [-0.23488700000000007, 0.267353],
                0.9505535931993983,
            ),
            (&D4, 0.05273675, [-0.206814, 0.3121275], 0.9507184940156387),
            (&D6, 0.07359750000000001, [-0.003699000000000001, 0.1529075], 0.95),
        ]
    }
}
