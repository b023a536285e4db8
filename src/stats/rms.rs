//! Intervals for an RMS error and for its ratio to a bound.
//!
//! **Method: a CLT interval on the mean of the squares, then the square root.** For n
//! independent errors e with squares x = e², the mean square `m = x̄` estimates E[e²] with
//! standard error `s/√n` (s the sample standard deviation of the squares), and by the
//! central limit theorem `m ± z·s/√n` covers E[e²] with probability → 95 % as n grows. The
//! square root is monotone, so `[√lo, √hi]` (lo clipped at 0) covers the RMS √E[e²] exactly
//! when the first interval covers E[e²]. Divided by a fixed bound b, `[√lo/b, √hi/b]`
//! covers the RMS ÷ b.
//!
//! **Assumptions.** The errors are independent and identically distributed (trials of a
//! sweep are; the frames of one run are not, their noise is but their poses are not
//! independent draws), with a finite fourth moment, and n is large enough for the CLT: the
//! squares of Gaussian errors are skewed (χ²), so at n = 50 the interval covers a little
//! less than 95 %, at n ≥ 200 close to it (the simulation below checks 50, 200 and 1000). Nothing is said for
//! n < 2 (`None`).
//!
//! **A bound that varies per trial** (the Cramér–Rao bound at each trial's own pose): the
//! ratio is `√(Σe²/Σb²)`, a ratio of two means. Its square `R² = x̄/ȳ` (y = b²) gets the
//! delta-method interval of a ratio estimator (Cochran, *Sampling Techniques*, 3rd ed.,
//! 1977, §6.4): `R² ± z·s_d/(√n·ȳ)`, s_d the standard deviation of `d = x − R²·y`. With a
//! constant bound it is the interval above.
//!
//! The sums are kept with Welford's updates (Welford, Technometrics 4, 1962; the
//! bivariate form for the covariance), so memory is constant and no precision is lost to
//! cancellation.

use super::Z95;

/// Streaming sums of squared errors: the RMS and its interval.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MeanSquare {
    n: u64,
    mean: f64,
    m2: f64,
}

fn interval_sqrt(centre: f64, half: f64) -> [f64; 2] {
    [(centre - half).max(0.0).sqrt(), (centre + half).max(0.0).sqrt()]
}

impl MeanSquare {
    /// Add one error (its square is what is averaged); non-finite errors are skipped.
    pub fn add(&mut self, error: f64) {
        if !error.is_finite() {
            return;
        }
        let x = error * error;
        self.n += 1;
        let delta = x - self.mean;
        self.mean += delta / self.n as f64;
        self.m2 += delta * (x - self.mean);
    }

    /// Errors added.
    pub fn len(&self) -> u64 {
        self.n
    }

    /// True when none was added.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The RMS error, `None` when empty.
    pub fn rms(&self) -> Option<f64> {
        (self.n > 0).then(|| self.mean.sqrt())
    }

    /// The 95 % interval of the RMS (see the module header); `None` below 2 errors.
    pub fn rms_ci95(&self) -> Option<[f64; 2]> {
        if self.n < 2 {
            return None;
        }
        let s = (self.m2 / (self.n - 1) as f64).max(0.0).sqrt();
        Some(interval_sqrt(self.mean, Z95 * s / (self.n as f64).sqrt()))
    }

    /// The RMS ÷ a fixed `bound` and its 95 % interval; `None` when the bound is not
    /// positive or below 2 errors.
    pub fn ratio_ci95(&self, bound: f64) -> Option<[f64; 2]> {
        if !(bound > 0.0 && bound.is_finite()) {
            return None;
        }
        self.rms_ci95().map(|[lo, hi]| [lo / bound, hi / bound])
    }
}

/// Streaming sums of squared errors and squared bounds, trial by trial: the ratio
/// `√(Σe²/Σb²)` and its interval (see the module header).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MeanSquareRatio {
    n: u64,
    mean_x: f64,
    mean_y: f64,
    m2_x: f64,
    m2_y: f64,
    c_xy: f64,
}

impl MeanSquareRatio {
    /// Add one trial's error and its bound; skipped unless both are finite.
    pub fn add(&mut self, error: f64, bound: f64) {
        if !(error.is_finite() && bound.is_finite()) {
            return;
        }
        let (x, y) = (error * error, bound * bound);
        self.n += 1;
        let n = self.n as f64;
        let (dx, dy) = (x - self.mean_x, y - self.mean_y);
        self.mean_x += dx / n;
        self.mean_y += dy / n;
        self.m2_x += dx * (x - self.mean_x);
        self.m2_y += dy * (y - self.mean_y);
        self.c_xy += dx * (y - self.mean_y);
    }

    /// Trials added.
    pub fn len(&self) -> u64 {
        self.n
    }

    /// True when none was added.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// `√(Σe²/Σb²)`; `None` when empty or every bound is 0.
    pub fn ratio(&self) -> Option<f64> {
        (self.n > 0 && self.mean_y > 0.0).then(|| (self.mean_x / self.mean_y).sqrt())
    }

    /// Its 95 % interval; `None` below 2 trials or without a positive bound.
    pub fn ratio_ci95(&self) -> Option<[f64; 2]> {
        if self.n < 2 || !(self.mean_y > 0.0) {
            return None;
        }
        let r2 = self.mean_x / self.mean_y;
        let var_d = (self.m2_x - 2.0 * r2 * self.c_xy + r2 * r2 * self.m2_y) / (self.n - 1) as f64;
        let se = var_d.max(0.0).sqrt() / ((self.n as f64).sqrt() * self.mean_y);
        Some(interval_sqrt(r2, Z95 * se))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// The interval against the formula computed by hand with NumPy on fixed data:
    /// `x = e**2; m = x.mean(); s = x.std(ddof=1); sqrt(m ∓ 1.959963984540054*s/sqrt(n))`.
    #[test]
    fn matches_the_formula_on_fixed_data() {
        let e = [0.3, -1.2, 0.8, 2.1, -0.4, 0.05, 1.6, -0.9];
        let mut m = MeanSquare::default();
        e.iter().for_each(|&v| m.add(v));
        // NumPy 2: m = 1.2640625, s = 1.5302602121744806, rms = 1.124305341088443,
        // interval [0.4512934298753075, 1.5246177357460398]
        assert!((m.rms().unwrap() - 1.124305341088443).abs() < 1e-15);
        let [lo, hi] = m.rms_ci95().unwrap();
        assert!((lo - 0.4512934298753075).abs() < 1e-14, "{lo}");
        assert!((hi - 1.5246177357460398).abs() < 1e-14, "{hi}");
        let [rl, rh] = m.ratio_ci95(0.5).unwrap();
        assert!((rl - lo / 0.5).abs() < 1e-15 && (rh - hi / 0.5).abs() < 1e-15);
        // a constant bound: the ratio's interval is the fixed bound's
        let mut r = MeanSquareRatio::default();
        e.iter().for_each(|&v| r.add(v, 0.5));
        let [a, b] = r.ratio_ci95().unwrap();
        assert!(
            (a - rl).abs() < 1e-12 && (b - rh).abs() < 1e-12,
            "{a} {b} against {rl} {rh}"
        );
        assert_eq!(MeanSquare::default().rms_ci95(), None);
        assert_eq!(m.ratio_ci95(0.0), None);
    }

    /// Coverage by simulation (seeded): 3-D Gaussian errors (the distance of an estimate
    /// from the truth), σ = 2, so the RMS is 2√3; a per-trial bound drawn uniformly in
    /// [1, 3] with the error scaled by it, so the ratio is √3·σ_rel exactly.
    #[test]
    fn coverage_by_simulation() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let reps = 2000;
        for n in [50usize, 200, 1000] {
            let (mut hits_rms, mut hits_ratio) = (0, 0);
            for _ in 0..reps {
                let mut m = MeanSquare::default();
                let mut r = MeanSquareRatio::default();
                for _ in 0..n {
                    let v: [f64; 3] = std::array::from_fn(|_| normal.sample(&mut rng));
                    let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                    m.add(2.0 * norm);
                    let b = 1.0 + 2.0 * rand::Rng::random::<f64>(&mut rng);
                    r.add(0.5 * b * norm, b);
                }
                let [lo, hi] = m.rms_ci95().unwrap();
                hits_rms += usize::from(lo <= 2.0 * 3f64.sqrt() && 2.0 * 3f64.sqrt() <= hi);
                let [lo, hi] = r.ratio_ci95().unwrap();
                hits_ratio += usize::from(lo <= 0.5 * 3f64.sqrt() && 0.5 * 3f64.sqrt() <= hi);
            }
            let (c_rms, c_ratio) = (hits_rms as f64 / reps as f64, hits_ratio as f64 / reps as f64);
            // the CLT interval runs a little short of 95 % at n = 50 (skewed squares); the
            // bounds allow ±3.5 binomial standard errors (0.017 at 2000 repetitions) beyond
            let floor = if n == 50 { 0.915 } else { 0.93 };
            assert!(c_rms > floor && c_rms < 0.97, "n = {n}: RMS coverage {c_rms}");
            assert!(c_ratio > floor && c_ratio < 0.97, "n = {n}: ratio coverage {c_ratio}");
        }
    }
}
