//! The measures the studies need beyond the sweeps' own: the lag of an estimate behind
//! the true path, the jitter of a loop's joint rates, and the Cramér–Rao bound of each
//! component of the paper's pose vector `w = [X, Y, Z, ø, α, φ]`.

use crate::crlb::PoseBound;
use crate::geometry::{rotation_from_rpy, vector_from_pose, Pose};
use nalgebra::{Matrix3, Vector3};
use std::collections::VecDeque;

/// The delay that best aligns an estimated signal with the truth, and whether it lies on
/// the edge of the range searched (then the true delay may be larger).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Lag {
    /// The delay (s): positive when the estimate follows the truth late.
    pub lag_s: f64,
    /// True when the best delay is at ±`max_lag_s` of the search.
    pub at_limit: bool,
}

/// The delay `d` (s) that minimises `Σ_k ‖estimates[k] − truth(times[k] − d)‖²` over
/// `d ∈ [−max_lag_s, max_lag_s]`: how late the estimate follows the truth. The truth is a
/// function of time, so `d` needs no interpolation and is not limited to whole frames.
///
/// The cost is scanned on a grid of `step_s` and its best cell refined by golden-section
/// search to 1 µs. Returns `None` without samples or with a non-finite cost.
///
/// ```
/// use vservo::study::measures::best_lag;
/// let times: Vec<f64> = (0..200).map(|k| k as f64 * 0.04).collect();
/// let truth = |t: f64| [t.sin(), (0.7 * t).cos()];
/// let late: Vec<[f64; 2]> = times.iter().map(|&t| truth(t - 0.1)).collect();
/// let lag = best_lag(&times, &late, truth, 1.0, 0.01).unwrap();
/// assert!((lag.lag_s - 0.1).abs() < 1e-5 && !lag.at_limit);
/// ```
pub fn best_lag<const N: usize>(
    times: &[f64],
    estimates: &[[f64; N]],
    truth: impl Fn(f64) -> [f64; N],
    max_lag_s: f64,
    step_s: f64,
) -> Option<Lag> {
    if times.is_empty() || times.len() != estimates.len() || !(max_lag_s > 0.0) || !(step_s > 0.0) {
        return None;
    }
    let cost = |d: f64| -> f64 {
        times
            .iter()
            .zip(estimates)
            .map(|(&t, e)| {
                let w = truth(t - d);
                (0..N).map(|i| (e[i] - w[i]).powi(2)).sum::<f64>()
            })
            .sum()
    };
    let cells = (max_lag_s / step_s).ceil() as i64;
    let mut best = (f64::INFINITY, 0i64);
    for i in -cells..=cells {
        let c = cost(i as f64 * step_s);
        if !c.is_finite() {
            return None;
        }
        if c < best.0 {
            best = (c, i);
        }
    }
    let at_limit = best.1.abs() == cells;
    // golden-section search in the best cell's neighbourhood
    let (mut a, mut b) = ((best.1 - 1) as f64 * step_s, (best.1 + 1) as f64 * step_s);
    a = a.max(-(cells as f64) * step_s);
    b = b.min(cells as f64 * step_s);
    let ratio = (5f64.sqrt() - 1.0) / 2.0;
    let (mut x1, mut x2) = (b - ratio * (b - a), a + ratio * (b - a));
    let (mut f1, mut f2) = (cost(x1), cost(x2));
    while b - a > 1e-5 {
        if f1 < f2 {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - ratio * (b - a);
            f1 = cost(x1);
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + ratio * (b - a);
            f2 = cost(x2);
        }
    }
    let lag_s = 0.5 * (a + b);
    lag_s.is_finite().then_some(Lag { lag_s, at_limit })
}

/// The jitter of a sequence of joint-rate vectors over its last `window` steps: the RMS
/// of `‖q̇_k − q̇_{k−1}‖ / √2`. For rates that are white noise of covariance `Σ` about a
/// slowly varying command this is `√trace Σ` (the RMS norm of the noise), while a smooth
/// command contributes only its change per step (for an exponential decay at rate λ,
/// `λT·‖q̇‖`).
#[derive(Debug, Clone)]
pub struct JitterWindow {
    window: usize,
    rates: VecDeque<Vec<f64>>,
}

impl JitterWindow {
    /// Keeps the differences of the last `window` steps (at least 1).
    pub fn new(window: usize) -> Self {
        let window = window.max(1);
        JitterWindow {
            window,
            rates: VecDeque::with_capacity(window + 2),
        }
    }

    /// Forget every rate seen (a new run).
    pub fn clear(&mut self) {
        self.rates.clear();
    }

    /// The rates of one more step.
    pub fn push(&mut self, rates: &[f64]) {
        if self.rates.len() == self.window + 1 {
            if let Some(mut oldest) = self.rates.pop_front() {
                oldest.clear();
                oldest.extend_from_slice(rates);
                self.rates.push_back(oldest);
                return;
            }
        }
        self.rates.push_back(rates.to_vec());
    }

    /// The jitter over the window (the unit of the rates), `None` before two steps.
    pub fn jitter(&self) -> Option<f64> {
        let pairs = self.rates.len().checked_sub(1).filter(|&n| n > 0)?;
        let sum: f64 = self
            .rates
            .iter()
            .zip(self.rates.iter().skip(1))
            .map(|(a, b)| a.iter().zip(b).map(|(x, y)| (y - x).powi(2)).sum::<f64>() / 2.0)
            .sum();
        Some((sum / pairs as f64).sqrt())
    }
}

/// The matrix `G = ∂[ø, α, φ]/∂δθ` at `rotation`: how the paper's angles (eq. 1) move
/// under a small rotation `δθ` (θu, camera frame) applied on the left, `R' = exp([δθ]×)·R`
/// — the crlb module's parametrisation. With `R = Rz(ø)·Ry(α)·Rx(φ)`, a change of the
/// angles turns the frame by `δθ = ø̇·z + α̇·Rz(ø)·y + φ̇·Rz(ø)·Ry(α)·x`, so `G` is the
/// inverse of the matrix of those three axes. `None` at gimbal lock (pitch ±90°).
pub fn rpy_from_rotation_jacobian(camera_from_target: &Pose) -> Option<Matrix3<f64>> {
    let w = vector_from_pose(camera_from_target);
    let (roll, pitch) = (w[3], w[4]);
    let axes = Matrix3::from_columns(&[
        Vector3::z(),
        rotation_from_rpy(roll, 0.0, 0.0) * Vector3::y(),
        rotation_from_rpy(roll, pitch, 0.0) * Vector3::x(),
    ]);
    axes.try_inverse()
        .filter(|g| g.iter().all(|x| x.is_finite()) && pitch.cos().abs() > 1e-9)
}

/// The bound on the variance of each component of the pose vector, `[X, Y, Z, ø, α, φ]`
/// (m², rad²), at the bound's noise level: the diagonal of `σ²·M·(JᵀJ)⁻¹·Mᵀ` with `M =
/// blockdiag(I, G)` ([`rpy_from_rotation_jacobian`]). `None` at gimbal lock.
pub fn component_variances(bound: &PoseBound, camera_from_target: &Pose) -> Option<[f64; 6]> {
    let g = rpy_from_rotation_jacobian(camera_from_target)?;
    let c = bound.covariance();
    let ctt = c.fixed_view::<3, 3>(0, 0);
    let crr = c.fixed_view::<3, 3>(3, 3);
    let angles = g * crr * g.transpose();
    Some(std::array::from_fn(|i| {
        if i < 3 {
            ctt[(i, i)].max(0.0)
        } else {
            angles[(i - 3, i - 3)].max(0.0)
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::crlb::pose_bound;
    use crate::geometry::{pose_from_vector, pose_vector_error, PoseVector};
    use crate::sim::rng_from_seed;
    use crate::target::Target;
    use nalgebra::UnitQuaternion;
    use rand::Rng;
    use rand_distr::{Distribution, Normal};

    /// The paper's path's kind of signal: a few sinusoids of different periods.
    fn signal(t: f64) -> [f64; 3] {
        [
            0.08 * (std::f64::consts::TAU * t / 10.0).sin(),
            0.06 * (std::f64::consts::TAU * t / 8.0 + 1.0).sin(),
            0.6 + 0.15 * (std::f64::consts::TAU * t / 12.0).sin(),
        ]
    }

    #[test]
    fn the_lag_of_a_synthetic_delayed_signal_is_its_delay() {
        let times: Vec<f64> = (0..251).map(|k| k as f64 * 0.04).collect();
        let noise = Normal::new(0.0, 0.5e-3).unwrap();
        let mut rng = rng_from_seed(3);
        // delays off the frame grid, both signs, and zero
        for delay in [0.137, -0.052, 0.0, 0.4] {
            let clean: Vec<[f64; 3]> = times.iter().map(|&t| signal(t - delay)).collect();
            let lag = best_lag(&times, &clean, signal, 1.0, 0.01).unwrap();
            // noise-free: the golden-section search's resolution
            assert!((lag.lag_s - delay).abs() < 1e-5, "{delay}: {lag:?}");
            assert!(!lag.at_limit);
            // with 0.5 mm of noise on a signal moving ~50 mm/s the delay is found to a
            // fraction of a ms (measured: within 0.6 ms over these delays and seed;
            // margin 3×)
            let noisy: Vec<[f64; 3]> = clean.iter().map(|w| w.map(|x| x + noise.sample(&mut rng))).collect();
            let lag = best_lag(&times, &noisy, signal, 1.0, 0.01).unwrap();
            assert!((lag.lag_s - delay).abs() < 2e-3, "{delay}: {lag:?}");
        }
        // a delay beyond the range is reported as at the limit
        let late: Vec<[f64; 3]> = times.iter().map(|&t| signal(t - 0.8)).collect();
        let lag = best_lag(&times, &late, signal, 0.5, 0.01).unwrap();
        assert!(lag.at_limit && (lag.lag_s - 0.5).abs() < 0.011, "{lag:?}");
        // no samples, mismatched lengths
        assert!(best_lag(&[], &[] as &[[f64; 3]], signal, 1.0, 0.01).is_none());
        assert!(best_lag(&times[..2], &late[..1], signal, 1.0, 0.01).is_none());
    }

    #[test]
    fn a_low_pass_filter_lags_by_its_group_delay() {
        // an exponential smoother x_k = x_{k-1} + a (u_k − x_{k-1}) delays slow signals
        // by T(1 − a)/a: the lag measure sees what a filter does
        let times: Vec<f64> = (0..2000).map(|k| k as f64 * 0.04).collect();
        let a = 0.2;
        let mut x = signal(0.0);
        let smoothed: Vec<[f64; 3]> = times
            .iter()
            .map(|&t| {
                let u = signal(t);
                for i in 0..3 {
                    x[i] += a * (u[i] - x[i]);
                }
                x
            })
            .collect();
        // after the start-up transient (2 s)
        let lag = best_lag(&times[50..], &smoothed[50..], signal, 1.0, 0.01).unwrap();
        let expected = 0.04 * (1.0 - a) / a;
        // the group delay holds for periods ≫ T (8–12 s here against 0.16 s): measured
        // 0.1593 s against 0.16 s (0.5 %); a 1 % margin
        assert!((lag.lag_s - expected).abs() < 0.01 * expected, "{lag:?} vs {expected}");
    }

    #[test]
    fn jitter_is_the_rms_of_white_noise_and_small_for_a_smooth_decay() {
        let mut rng = rng_from_seed(9);
        let sigma = 0.02;
        let noise = Normal::new(0.0, sigma).unwrap();
        let (lambda, period) = (2.0, 0.04);
        let mut smooth = JitterWindow::new(10);
        let mut noisy = JitterWindow::new(400);
        assert_eq!(smooth.jitter(), None);
        for k in 0..500 {
            let decay = (-lambda * period * k as f64).exp();
            let rates: Vec<f64> = (0..5).map(|j| 0.3 * (j as f64 + 1.0) * decay).collect();
            smooth.push(&rates);
            let with_noise: Vec<f64> = rates.iter().map(|r| r + noise.sample(&mut rng)).collect();
            noisy.push(&with_noise);
        }
        // white noise on 5 joints: √5·σ (measured 0.7 % below it; 400 differences of 5
        // joints know it to about ±2 %, so ±5 %)
        let j = noisy.jitter().unwrap();
        let expected = 5f64.sqrt() * sigma;
        assert!((j - expected).abs() < 0.05 * expected, "{j} vs {expected}");
        // a pure exponential decay: at most λT·‖q̇‖ of its last steps
        let last_norm = (0..5)
            .map(|j| (0.3 * (j as f64 + 1.0) * (-lambda * period * 489.0).exp()).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(smooth.jitter().unwrap() <= lambda * period * last_norm / 2f64.sqrt() * 1.01);
        smooth.clear();
        assert_eq!(smooth.jitter(), None);
    }

    #[test]
    fn the_angle_jacobian_matches_finite_differences() {
        let mut rng = rng_from_seed(4);
        for _ in 0..50 {
            let w = PoseVector::new(
                0.1,
                -0.05,
                0.6,
                rng.random_range(-2.5..2.5),
                rng.random_range(-1.2..1.2),
                rng.random_range(-2.5..2.5),
            );
            let pose = pose_from_vector(&w);
            let g = rpy_from_rotation_jacobian(&pose).unwrap();
            let h = 1e-6;
            for axis in 0..3 {
                let mut d = Vector3::zeros();
                d[axis] = h;
                let turned = |s: f64| {
                    let r = UnitQuaternion::from_scaled_axis(d * s) * pose.rotation;
                    vector_from_pose(&Pose::from_parts(pose.translation, r))
                };
                let diff = pose_vector_error(&turned(1.0), &turned(-1.0)) / (2.0 * h);
                for i in 0..3 {
                    assert!(
                        (diff[3 + i] - g[(i, axis)]).abs() < 1e-6 * (1.0 + g[(i, axis)].abs()),
                        "{w:?} axis {axis}: {} vs {}",
                        diff[3 + i],
                        g[(i, axis)]
                    );
                }
            }
        }
        // gimbal lock
        assert!(rpy_from_rotation_jacobian(&pose_from_vector(&PoseVector::new(
            0.0,
            0.0,
            1.0,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0
        )))
        .is_none());
    }

    #[test]
    fn component_variances_add_up_to_the_bound_and_scale_with_sigma() {
        let k = Camera::default().intrinsics();
        let cube = Target::cube(0.1).points3();
        let pose = pose_from_vector(&PoseVector::new(0.05, -0.02, 0.5, 0.0, 0.0, 0.0));
        let b = pose_bound(&k, &pose, &cube, 1.0).unwrap();
        let v = component_variances(&b, &pose).unwrap();
        // translation: the components' variances sum to the bound's translation RMS²
        let t: f64 = v[..3].iter().sum();
        assert!((t.sqrt() - b.translation_rms_m).abs() < 1e-12 * b.translation_rms_m);
        // rotation: at zero angles G is a permutation (ø about z, α about y, φ about x)
        let r: f64 = v[3..].iter().sum();
        assert!((r.sqrt() - b.rotation_rms_rad).abs() < 1e-9 * b.rotation_rms_rad);
        // depth is the worst-determined component of a small target's translation
        assert!(v[2] > 10.0 * v[0] && v[2] > 10.0 * v[1], "{v:?}");
        let b2 = b.with_sigma(2.0).unwrap();
        let v2 = component_variances(&b2, &pose).unwrap();
        for i in 0..6 {
            assert!((v2[i] - 4.0 * v[i]).abs() <= 1e-12 * v2[i]);
        }
    }
}
