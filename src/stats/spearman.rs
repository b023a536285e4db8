//! Spearman's rank correlation with a permutation p-value (Spearman, "The proof and
//! measurement of association between two things", Am. J. Psychol. 15, 1904; the
//! permutation test as in Good, *Permutation, Parametric, and Bootstrap Tests of
//! Hypotheses*, 3rd ed., 2005, §3.6, with the Monte-Carlo p-value of Phipson & Smyth,
//! "Permutation p-values should never be zero", SAGMB 9, 2010).
//!
//! ρ is Pearson's correlation of the average ranks of x and of y (ties share their mean
//! rank). Under "no association" every pairing of the y's with the x's is equally likely;
//! the two-sided p-value is `min(1, 2·min(P(ρ* ≥ ρ), P(ρ* ≤ ρ)))` over the pairings ρ*
//! (SciPy's `permutation_test` convention, with its relative tolerance of 1e-14 for
//! equality). Up to [`EXACT_MAX`] points every pairing is enumerated (8! = 40 320); beyond,
//! `resamples` random pairings from a seeded ChaCha8 generator, and each side's probability
//! is `(1 + count)/(1 + resamples)`, so the p-value is never 0 and the test keeps its level.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::Serialize;

/// Up to this many points the p-value enumerates every pairing.
pub const EXACT_MAX: usize = 8;

/// Average ranks (1-based).
pub fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut out = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i + 1;
        while j < order.len() && values[order[j]] == values[order[i]] {
            j += 1;
        }
        for &k in &order[i..j] {
            out[k] = (i + 1 + j) as f64 / 2.0;
        }
        i = j;
    }
    out
}

fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    let d = (sxx * syy).sqrt();
    (d > 0.0).then(|| (sxy / d).clamp(-1.0, 1.0))
}

/// Spearman's ρ of paired x and y; `None` with fewer than 3 pairs, lengths that differ, a
/// NaN, or all x (or all y) equal.
pub fn spearman_rho(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() != y.len() || x.len() < 3 || x.iter().chain(y).any(|v| v.is_nan()) {
        return None;
    }
    pearson(&ranks(x), &ranks(y))
}

/// ρ and its permutation p-value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpearmanTest {
    /// Spearman's ρ.
    pub rho: f64,
    /// The two-sided permutation p-value.
    pub p: f64,
    /// True when every pairing was enumerated.
    pub exact: bool,
    /// Pairings drawn (the number enumerated when exact).
    pub permutations: u64,
}

/// Visit every permutation of `v` (Heap's algorithm, iterative).
fn for_each_permutation(v: &mut [f64], mut f: impl FnMut(&[f64])) {
    let n = v.len();
    let mut c = vec![0usize; n];
    f(v);
    let mut i = 0;
    while i < n {
        if c[i] < i {
            if i % 2 == 0 {
                v.swap(0, i);
            } else {
                v.swap(c[i], i);
            }
            f(v);
            c[i] += 1;
            i = 0;
        } else {
            c[i] = 0;
            i += 1;
        }
    }
}

/// Spearman's ρ with its permutation p-value: exact up to [`EXACT_MAX`] pairs, else
/// `resamples` (≥ 1) pairings drawn with `seed`. `None` as for [`spearman_rho`].
pub fn spearman_permutation(x: &[f64], y: &[f64], resamples: u64, seed: u64) -> Option<SpearmanTest> {
    spearman_permutation_with(x, y, resamples, seed, EXACT_MAX)
}

fn spearman_permutation_with(
    x: &[f64],
    y: &[f64],
    resamples: u64,
    seed: u64,
    exact_max: usize,
) -> Option<SpearmanTest> {
    let rho = spearman_rho(x, y)?;
    let rx = ranks(x);
    let mut ry = ranks(y);
    let tol = (1e-14 * rho).abs();
    let (mut ge, mut le, mut count) = (0u64, 0u64, 0u64);
    let mut tally = |r: &[f64]| {
        let v = pearson(&rx, r).unwrap_or(0.0);
        ge += u64::from(v >= rho - tol);
        le += u64::from(v <= rho + tol);
        count += 1;
    };
    let exact = x.len() <= exact_max;
    let (p_ge, p_le) = if exact {
        for_each_permutation(&mut ry, &mut tally);
        (ge as f64 / count as f64, le as f64 / count as f64)
    } else {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..resamples.max(1) {
            ry.shuffle(&mut rng);
            tally(&ry);
        }
        let n = count as f64 + 1.0;
        ((ge as f64 + 1.0) / n, (le as f64 + 1.0) / n)
    };
    Some(SpearmanTest {
        rho,
        p: (2.0 * p_ge.min(p_le)).min(1.0),
        exact,
        permutations: count,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const XA: [f64; 7] = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];
    const YA: [f64; 7] = [0.3, 0.1, 0.5, 0.4, 0.9, 0.7, 0.8];
    const XC: [f64; 9] = [0.12, 0.45, 0.31, 0.77, 0.52, 0.91, 0.05, 0.66, 0.28];
    const YC: [f64; 9] = [1.1, 0.9, 1.4, 0.8, 1.6, 1.0, 0.7, 1.3, 1.2];

    /// ρ = `scipy.stats.spearmanr(x, y).statistic`; the exact p-value =
    /// `scipy.stats.permutation_test((x, y), rho, permutation_type="pairings",
    /// n_resamples=numpy.inf, alternative="two-sided").pvalue` (SciPy 1.17.1).
    #[test]
    fn matches_scipy() {
        let t = spearman_permutation(&XA, &YA, 0, 0).unwrap();
        assert!((t.rho - 0.8214285714285715).abs() < 1e-15, "{}", t.rho);
        assert!(t.exact && t.permutations == 5040);
        assert!((t.p - 0.034126984126984124).abs() < 1e-15, "{}", t.p);
        // ties share their mean rank: ρ of x with ties against a reversed y
        let r = spearman_rho(&[0.2, 0.5, 0.5, 1.0], &[3.0, 2.0, 2.0, 1.0]).unwrap();
        assert!((r + 1.0).abs() < 1e-15);
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![3.5, 1.0, 3.5, 2.0]);
        assert_eq!(spearman_rho(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]), None);
        assert_eq!(spearman_rho(&[1.0, 2.0], &[1.0, 2.0]), None);
    }

    /// The Monte-Carlo p-value (seeded) is within 4 binomial standard errors of the exact
    /// one over all 9! pairings, and is the same for the same seed.
    #[test]
    fn monte_carlo_p_is_near_the_exact_one() {
        let exact = spearman_permutation_with(&XC, &YC, 0, 0, 9).unwrap();
        assert!(exact.exact && exact.permutations == 362_880);
        let mc = spearman_permutation(&XC, &YC, 20_000, 11).unwrap();
        assert!(!mc.exact && mc.rho == exact.rho);
        let se = (exact.p * (1.0 - exact.p) / 20_000.0).sqrt() * 2.0;
        assert!((mc.p - exact.p).abs() < 4.0 * se, "{} against {}", mc.p, exact.p);
        assert_eq!(spearman_permutation(&XC, &YC, 20_000, 11), Some(mc));
        // never 0 for a perfect correlation beyond the exact size
        let x: Vec<f64> = (0..12).map(f64::from).collect();
        let t = spearman_permutation(&x, &x, 999, 1).unwrap();
        assert_eq!((t.rho, t.p), (1.0, 2.0 / 1000.0));
    }
}
