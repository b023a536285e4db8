//! The normal and binomial distributions the tests and intervals need.
//!
//! - Standard normal: `Φ(x) = erfc(−x/√2)/2` (Abramowitz & Stegun, *Handbook of
//!   Mathematical Functions*, 1964, 26.2.29), with `erfc` from the `libm` crate (a port of
//!   musl's, accurate to about 1 ulp).
//! - Binomial: `P(B = k) = C(n, k)·p^k·(1 − p)^(n−k)`. The probabilities are built from the
//!   mode outwards by the ratio `P(k + 1)/P(k) = (n − k)/(k + 1) · p/(1 − p)`, the mode's own
//!   from `ln Γ` (`libm::lgamma`). Outside a window of the mean ± (12σ + 12) the mass is
//!   below 1e-30 and is left out; the window is normalised to sum to 1.

/// Φ(x), the standard normal's distribution function.
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// 1 − Φ(x), computed without cancellation for large x.
pub fn normal_sf(x: f64) -> f64 {
    0.5 * libm::erfc(x / std::f64::consts::SQRT_2)
}

/// `ln C(n, k)` from `ln Γ`.
pub fn ln_choose(n: u64, k: u64) -> f64 {
    let (n, k) = (n as f64, k as f64);
    libm::lgamma(n + 1.0) - libm::lgamma(k + 1.0) - libm::lgamma(n - k + 1.0)
}

/// The probabilities of Binomial(n, p) over a window `[lo, lo + pmf.len())` that holds all
/// but a negligible part of the mass (see the module header).
#[derive(Debug, Clone, PartialEq)]
pub struct BinomialWindow {
    /// The trials.
    pub n: u64,
    /// The first value of the window.
    pub lo: u64,
    /// `P(B = lo + i)`.
    pub pmf: Vec<f64>,
    /// `P(B ≤ lo + i)`.
    pub cdf: Vec<f64>,
}

impl BinomialWindow {
    /// The window of Binomial(n, p), 0 ≤ p ≤ 1.
    pub fn new(n: u64, p: f64) -> Self {
        let p = p.clamp(0.0, 1.0);
        let mean = n as f64 * p;
        let sd = (mean * (1.0 - p)).sqrt();
        let reach = 12.0 * sd + 12.0;
        let lo = (mean - reach).floor().max(0.0) as u64;
        let hi = ((mean + reach).ceil() as u64).min(n);
        let mut pmf = vec![0.0; (hi - lo + 1) as usize];
        if p == 0.0 || p == 1.0 {
            let k = if p == 0.0 { 0 } else { n };
            pmf[(k - lo) as usize] = 1.0;
        } else {
            // from the mode outwards (no underflow: the mode's probability is the largest)
            let mode = (((n + 1) as f64 * p).floor() as u64).clamp(lo, hi);
            let ratio = p / (1.0 - p);
            let start = (ln_choose(n, mode) + mode as f64 * p.ln() + (n - mode) as f64 * (1.0 - p).ln()).exp();
            pmf[(mode - lo) as usize] = start;
            let mut v = start;
            for k in mode..hi {
                // P(k + 1) = P(k) · (n − k)/(k + 1) · p/(1 − p)
                v *= (n - k) as f64 / (k + 1) as f64 * ratio;
                pmf[(k + 1 - lo) as usize] = v;
            }
            let mut v = start;
            for k in (lo + 1..=mode).rev() {
                // P(k − 1) = P(k) · k/(n − k + 1) · (1 − p)/p
                v *= k as f64 / (n - k + 1) as f64 / ratio;
                pmf[(k - 1 - lo) as usize] = v;
            }
            // the window holds all but 1e-30 of the mass: normalising it removes the
            // relative error of ln Γ at the mode (about 1e-8 at n = 10⁷)
            let total: f64 = pmf.iter().sum();
            pmf.iter_mut().for_each(|v| *v /= total);
        }
        let mut cdf = Vec::with_capacity(pmf.len());
        let mut sum = 0.0;
        for &v in &pmf {
            sum += v;
            cdf.push(sum.min(1.0));
        }
        BinomialWindow { n, lo, pmf, cdf }
    }

    /// `P(B = k)`.
    pub fn pmf(&self, k: i64) -> f64 {
        if k < self.lo as i64 {
            return 0.0;
        }
        self.pmf.get((k - self.lo as i64) as usize).copied().unwrap_or(0.0)
    }

    /// `P(B ≤ k)` (0 for k < 0).
    pub fn cdf(&self, k: i64) -> f64 {
        if k < self.lo as i64 {
            return 0.0;
        }
        match self.cdf.get((k - self.lo as i64) as usize) {
            Some(&c) => c,
            None => *self.cdf.last().unwrap_or(&1.0),
        }
    }
}

/// `P(B ≤ k)` for B ~ Binomial(n, 1/2), summed from k down (for McNemar's test, k ≤ n/2):
/// exact products for n ≤ 1000, `ln Γ` for the first term beyond.
pub fn binomial_half_cdf(n: u64, k: u64) -> f64 {
    if k >= n {
        return 1.0;
    }
    let mut term = if n <= 1000 {
        // C(n, k)/2^n by the product from 2^−n
        let mut v = 0.5f64.powi(n as i32);
        for i in 0..k {
            v *= (n - i) as f64 / (i + 1) as f64;
        }
        v
    } else {
        (ln_choose(n, k) - n as f64 * std::f64::consts::LN_2).exp()
    };
    let mut sum = 0.0;
    let mut i = k;
    loop {
        sum += term;
        if i == 0 || term < sum * 1e-18 {
            break;
        }
        // P(i − 1) = P(i) · i/(n − i + 1)
        term *= i as f64 / (n - i + 1) as f64;
        i -= 1;
    }
    sum.min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_distribution_matches_scipy() {
        // scipy.stats.norm.cdf(1.959963984540054) = 0.975
        assert!((normal_cdf(1.959963984540054) - 0.975).abs() < 1e-15);
        // scipy.stats.norm.cdf(-1.5) = 0.06680720126885807
        assert!((normal_cdf(-1.5) - 0.06680720126885807).abs() < 1e-16);
        // scipy.stats.norm.sf(8.0) = 6.22096057427174e-16
        assert!((normal_sf(8.0) / 6.22096057427174e-16 - 1.0).abs() < 1e-12);
    }

    #[test]
    fn binomial_matches_scipy() {
        // scipy.stats.binom.cdf(113, 200, 0.5) - scipy.stats.binom.cdf(85, 200, 0.5)
        //   = 0.951998533946168
        let w = BinomialWindow::new(200, 0.5);
        assert!((w.cdf(113) - w.cdf(85) - 0.951998533946168).abs() < 1e-13);
        // scipy.stats.binom.pmf(57, 59, 0.95) = 0.22984524294117187
        let w = BinomialWindow::new(59, 0.95);
        assert!((w.pmf(57) / 0.22984524294117187 - 1.0).abs() < 1e-12);
        // scipy.stats.binom.cdf(49_700, 100_000, 0.5) = 0.029098676555095182
        let w = BinomialWindow::new(100_000, 0.5);
        assert!(
            (w.cdf(49_700) / 0.029098676555095182 - 1.0).abs() < 1e-8,
            "{}",
            w.cdf(49_700)
        );
        // scipy.stats.binom.cdf(9_420_000, 10_000_000, 0.95) = 0.0 to double precision
        // (the window holds it as 0) and binom.cdf(9_499_000, 10_000_000, 0.95)
        //   = 0.07353103946816245
        let w = BinomialWindow::new(10_000_000, 0.95);
        assert_eq!(w.cdf(9_420_000), 0.0);
        assert!(
            (w.cdf(9_499_000) / 0.07353103946816245 - 1.0).abs() < 1e-6,
            "{}",
            w.cdf(9_499_000)
        );
        assert!((w.cdf(10_000_000) - 1.0).abs() < 1e-9);
        // p at the ends
        assert_eq!(BinomialWindow::new(10, 0.0).cdf(0), 1.0);
        assert_eq!(BinomialWindow::new(10, 1.0).cdf(9), 0.0);
        // scipy.stats.binom.cdf(3, 14, 0.5) = 0.0286865234375
        assert!((binomial_half_cdf(14, 3) - 0.0286865234375).abs() < 1e-16);
        // scipy.stats.binom.cdf(4_900, 10_000, 0.5) = 0.023292763852473225
        assert!((binomial_half_cdf(10_000, 4_900) / 0.023292763852473225 - 1.0).abs() < 1e-9);
        assert_eq!(binomial_half_cdf(5, 5), 1.0);
    }
}
