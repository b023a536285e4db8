//! Summary statistics that need memory bounded whatever the number of trials: exact
//! counts of integers (steps) and a log-binned sketch of non-negative reals (errors), both
//! answering nearest-rank quantiles.
//!
//! A quantile `p` is nearest-rank: the smallest value `x` such that at least `⌈p·n⌉` of the
//! `n` values are ≤ `x` (so the median of an even count is the lower middle value). For
//! integers it is exact. For reals the sketch keeps the values themselves up to
//! [`LogSketch::EXACT_LIMIT`] of them (a cell of up to 1024 trials gets exact quantiles),
//! then counts in bins of equal width in log10 (1000 per decade) and answers the
//! geometric centre of the bin that holds the nearest-rank value, clamped to the smallest
//! and largest value seen: within [`LogSketch::RELATIVE_ERROR`] (0.12 %) of the exact
//! answer. Binned values below [`LogSketch::SMALLEST`] count as that value.
//!
//! **Intervals.** A quantile's 95 % interval is `[x₍ₗ₎, x₍ᵤ₎]`, the order statistics at the
//! ranks of [`crate::stats::order`] (distribution-free; `None` when there are too few
//! values, e.g. under 59 for the 95th percentile). Both structures answer a value at any
//! rank ([`IntCounts::at_rank`], [`LogSketch::at_rank`]): exactly for integers and up to
//! 1024 reals, and within the sketch's 0.12 % beyond, at each end of the interval — so the
//! interval's ends are the exact order statistics up to that relative error, and its
//! coverage is the stated one for any value within 0.12 % of them.

use std::collections::BTreeMap;

/// The rank (1-based) of quantile `p` in `n` values, nearest-rank.
fn nearest_rank(p: f64, n: u64) -> u64 {
    ((p.clamp(0.0, 1.0) * n as f64).ceil() as u64).clamp(1, n)
}

/// The 95 % interval of quantile `p` of `n` values from a function that reads the value at
/// a 1-based rank; `None` when n is too small (see the module header).
pub fn quantile_ci95<T>(n: u64, p: f64, at_rank: impl Fn(u64) -> Option<T>) -> Option<[T; 2]> {
    let r = crate::stats::quantile_interval_ranks(n, p, crate::stats::LEVEL95)?;
    Some([at_rank(r.lower_rank)?, at_rank(r.upper_rank)?])
}

/// Exact counts of non-negative integers; memory grows with the number of distinct values.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IntCounts {
    counts: BTreeMap<u64, u64>,
    n: u64,
}

impl IntCounts {
    /// Count one value.
    pub fn add(&mut self, value: u64) {
        *self.counts.entry(value).or_insert(0) += 1;
        self.n += 1;
    }

    /// The number of values counted.
    pub fn len(&self) -> u64 {
        self.n
    }

    /// True when nothing was counted.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The nearest-rank quantile `p` (0 to 1), `None` when empty.
    pub fn quantile(&self, p: f64) -> Option<u64> {
        if self.n == 0 {
            return None;
        }
        self.at_rank(nearest_rank(p, self.n))
    }

    /// The value at 1-based `rank` in sorted order (`None` outside 1…n).
    pub fn at_rank(&self, rank: u64) -> Option<u64> {
        if rank == 0 || rank > self.n {
            return None;
        }
        let mut seen = 0;
        for (&value, &count) in &self.counts {
            seen += count;
            if seen >= rank {
                return Some(value);
            }
        }
        self.counts.keys().next_back().copied()
    }

    /// The 95 % interval of quantile `p` ([`quantile_ci95`]).
    pub fn quantile_ci95(&self, p: f64) -> Option<[u64; 2]> {
        quantile_ci95(self.n, p, |r| self.at_rank(r))
    }
}

/// A log-binned sketch of non-negative reals (see the module header).
#[derive(Debug, Clone, PartialEq)]
pub struct LogSketch {
    /// The values, while there are at most [`Self::EXACT_LIMIT`].
    exact: Vec<f64>,
    /// Counts per bin `⌊log10(x)·BINS_PER_DECADE⌋`, once binned.
    bins: BTreeMap<i32, u64>,
    /// Values counted as exactly zero.
    zeros: u64,
    n: u64,
    min: f64,
    max: f64,
}

impl Default for LogSketch {
    fn default() -> Self {
        LogSketch {
            exact: Vec::new(),
            bins: BTreeMap::new(),
            zeros: 0,
            n: 0,
            min: f64::INFINITY,
            max: 0.0,
        }
    }
}

impl LogSketch {
    /// The most values kept as they are before they are binned.
    pub const EXACT_LIMIT: usize = 1024;
    /// Bins per factor of ten.
    pub const BINS_PER_DECADE: f64 = 1000.0;
    /// The largest relative error of a quantile: half a bin, 10^(1/2000) − 1.
    pub const RELATIVE_ERROR: f64 = 1.2e-3;
    /// Smaller positive values count as this one (keeps the number of bins bounded).
    pub const SMALLEST: f64 = 1e-12;
    /// Larger values count as this one.
    pub const LARGEST: f64 = 1e12;

    /// Count one value; negative, infinite and NaN values are not counted (the callers
    /// pass distances, which are never negative).
    pub fn add(&mut self, value: f64) {
        if !(value >= 0.0) || !value.is_finite() {
            return;
        }
        self.n += 1;
        self.min = self.min.min(value);
        self.max = self.max.max(value);
        if self.n as usize <= Self::EXACT_LIMIT {
            self.exact.push(value);
            return;
        }
        for v in std::mem::take(&mut self.exact) {
            self.bin(v);
        }
        self.bin(value);
    }

    fn bin(&mut self, value: f64) {
        if value == 0.0 {
            self.zeros += 1;
            return;
        }
        let v = value.clamp(Self::SMALLEST, Self::LARGEST);
        let bin = (v.log10() * Self::BINS_PER_DECADE).floor() as i32;
        *self.bins.entry(bin).or_insert(0) += 1;
    }

    /// The number of values counted.
    pub fn len(&self) -> u64 {
        self.n
    }

    /// True when nothing was counted.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The nearest-rank quantile `p` (0 to 1), within [`Self::RELATIVE_ERROR`]; `None`
    /// when empty.
    pub fn quantile(&self, p: f64) -> Option<f64> {
        if self.n == 0 {
            return None;
        }
        self.at_rank(nearest_rank(p, self.n))
    }

    /// The 95 % interval of quantile `p` ([`quantile_ci95`]), its ends within
    /// [`Self::RELATIVE_ERROR`] of the order statistics once binned.
    pub fn quantile_ci95(&self, p: f64) -> Option<[f64; 2]> {
        if self.n as usize <= Self::EXACT_LIMIT {
            let mut sorted = self.exact.clone();
            sorted.sort_by(f64::total_cmp);
            return quantile_ci95(self.n, p, |r| sorted.get(r as usize - 1).copied());
        }
        quantile_ci95(self.n, p, |r| self.at_rank(r))
    }

    /// The value at 1-based `rank` in sorted order, within [`Self::RELATIVE_ERROR`] once
    /// binned (`None` outside 1…n).
    pub fn at_rank(&self, rank: u64) -> Option<f64> {
        if rank == 0 || rank > self.n {
            return None;
        }
        if self.n as usize <= Self::EXACT_LIMIT {
            let mut sorted = self.exact.clone();
            sorted.sort_by(f64::total_cmp);
            return sorted.get(rank as usize - 1).copied();
        }
        if rank <= self.zeros {
            return Some(0.0);
        }
        let mut seen = self.zeros;
        for (&bin, &count) in &self.bins {
            seen += count;
            if seen >= rank {
                let centre = 10f64.powf((bin as f64 + 0.5) / Self::BINS_PER_DECADE);
                return Some(centre.clamp(self.min, self.max));
            }
        }
        Some(self.max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn exact(values: &[f64], p: f64) -> f64 {
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        v[(nearest_rank(p, v.len() as u64) - 1) as usize]
    }

    #[test]
    fn integer_quantiles_are_exact_nearest_rank() {
        let mut c = IntCounts::default();
        assert_eq!(c.quantile(0.5), None);
        for v in [5, 1, 3, 3, 9, 7] {
            c.add(v);
        }
        // sorted 1 3 3 5 7 9: rank ⌈0.5·6⌉ = 3 → 3; ⌈0.95·6⌉ = 6 → 9
        assert_eq!(c.quantile(0.5), Some(3));
        assert_eq!(c.quantile(0.95), Some(9));
        assert_eq!(c.quantile(0.0), Some(1));
        assert_eq!(c.len(), 6);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let values: Vec<u64> = (0..1001).map(|_| rng.random_range(20..300)).collect();
        let mut c = IntCounts::default();
        values.iter().for_each(|&v| c.add(v));
        let as_f: Vec<f64> = values.iter().map(|&v| v as f64).collect();
        for p in [0.1, 0.5, 0.95, 1.0] {
            assert_eq!(c.quantile(p).unwrap() as f64, exact(&as_f, p));
        }
    }

    #[test]
    fn sketch_quantiles_are_within_the_stated_error() {
        // log-normal errors over several decades, with zeros mixed in
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let mut values: Vec<f64> = (0..20_000).map(|_| 10f64.powf(rng.random_range(-4.0..3.0))).collect();
        values.extend(std::iter::repeat_n(0.0, 500));
        let mut s = LogSketch::default();
        values.iter().for_each(|&v| s.add(v));
        let mut worst: f64 = 0.0;
        for i in 0..=100 {
            let p = i as f64 / 100.0;
            let (a, e) = (s.quantile(p).unwrap(), exact(&values, p));
            if e == 0.0 {
                assert_eq!(a, 0.0, "p = {p}");
            } else {
                worst = worst.max((a / e - 1.0).abs());
            }
        }
        // measured: 1.15e-3 (half a bin); the bound is the bin's half width
        assert!(worst <= LogSketch::RELATIVE_ERROR, "{worst}");
        assert!(worst > 1e-5, "a sketch this exact is not binning: {worst}");
        // up to the limit, quantiles are exact
        let mut small = LogSketch::default();
        values[..LogSketch::EXACT_LIMIT].iter().for_each(|&v| small.add(v));
        for p in [0.0, 0.25, 0.5, 0.95, 1.0] {
            assert_eq!(small.quantile(p), Some(exact(&values[..LogSketch::EXACT_LIMIT], p)));
        }
        let mut one = LogSketch::default();
        one.add(0.123456);
        assert_eq!(one.quantile(0.5), Some(0.123456));
        // NaN and negative values are not counted
        one.add(f64::NAN);
        one.add(-1.0);
        assert_eq!(one.len(), 1);
        assert_eq!(LogSketch::default().quantile(0.5), None);
    }

    /// The intervals read the order statistics at the ranks of `stats::order`: exactly up to
    /// the exact limit and for integers, within the sketch's error beyond.
    #[test]
    fn intervals_are_the_order_statistics_at_the_ranks() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let values: Vec<f64> = (0..5000).map(|_| 10f64.powf(rng.random_range(-2.0..2.0))).collect();
        let mut sorted = values.clone();
        sorted.sort_by(f64::total_cmp);
        let mut s = LogSketch::default();
        values.iter().for_each(|&v| s.add(v));
        let mut c = IntCounts::default();
        values.iter().for_each(|&v| c.add((v * 10.0) as u64));
        let mut ints: Vec<u64> = values.iter().map(|&v| (v * 10.0) as u64).collect();
        ints.sort_unstable();
        for p in [0.5, 0.95] {
            let r = crate::stats::quantile_interval_ranks(5000, p, 0.95).unwrap();
            let [lo, hi] = s.quantile_ci95(p).unwrap();
            let (elo, ehi) = (sorted[r.lower_rank as usize - 1], sorted[r.upper_rank as usize - 1]);
            assert!((lo / elo - 1.0).abs() <= LogSketch::RELATIVE_ERROR, "{lo} {elo}");
            assert!((hi / ehi - 1.0).abs() <= LogSketch::RELATIVE_ERROR, "{hi} {ehi}");
            assert!(lo <= s.quantile(p).unwrap() && s.quantile(p).unwrap() <= hi);
            assert_eq!(
                c.quantile_ci95(p).unwrap(),
                [ints[r.lower_rank as usize - 1], ints[r.upper_rank as usize - 1]]
            );
            // exact below the limit
            let mut small = LogSketch::default();
            values[..100].iter().for_each(|&v| small.add(v));
            let mut sv = values[..100].to_vec();
            sv.sort_by(f64::total_cmp);
            let r = crate::stats::quantile_interval_ranks(100, p, 0.95).unwrap();
            assert_eq!(
                small.quantile_ci95(p).unwrap(),
                [sv[r.lower_rank as usize - 1], sv[r.upper_rank as usize - 1]]
            );
        }
        // too few for a p95 interval
        let mut few = LogSketch::default();
        values[..58].iter().for_each(|&v| few.add(v));
        assert_eq!(few.quantile_ci95(0.95), None);
        assert!(few.quantile_ci95(0.5).is_some());
        assert_eq!(c.at_rank(0), None);
        assert_eq!(c.at_rank(5001), None);
    }
}
