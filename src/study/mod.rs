//! The paper's three conclusions, tested (no Rerun here). Abdelhameed et al. conclude
//! that (1) POSIT estimates orientation well but translation poorly, because of the
//! scaled-orthographic approximation; (2) the EKF estimates better, its accuracy
//! depending on r and q; (3) a better pose estimate gives a better PBVS response.
//!
//! - [`estimators`]: claim 1 — POSIT and its variants against EPnP, EPnP+GN, SQPnP and the
//!   Cramér–Rao bound, per component, on the paper's path and over a sweep of distance
//!   and off-axis angle ([`crate::sim::sweep`]'s pose-estimation sweep).
//! - [`ekf_tuning`]: claim 2 — the EKF over a grid of r and q, noise levels and path
//!   speeds: RMS errors and the lag behind the path, against the single-frame
//!   estimators and the bound.
//! - [`servo_response`]: claim 3 — the closed PBVS loop with every estimator from the
//!   sweep's random starts: success, steps, final true error, joint-rate jitter; and the
//!   loop run on past convergence, to see the response without the stopping tolerance.
//! - [`measures`]: the lag, the jitter, the bound per component.
//! - [`findings`]: the figures each verdict rests on, and the criteria of the verdicts.
//! - [`report`]: the generated blocks of `docs/verdict.md` and the check against them.
//!
//! Every study is a pure function of its configuration ([`VerdictConfig`]) and the
//! scenarios it starts from: seeds come from the configuration's seed and an index
//! alone, work is spread over threads with rayon and collected in order, so the numbers
//! are the same whatever the number of threads.

pub mod ekf_tuning;
pub mod estimators;
pub mod findings;
pub mod measures;
pub mod report;
pub mod servo_response;

use crate::camera::Observation;
use crate::geometry::Pose;
use crate::scenario::{Scenario, SinusoidPath};
use crate::sim::rng_from_seed;
use crate::sim::sweep::splitmix64;
use nalgebra::Point3;
use serde::Serialize;
use std::path::Path;

/// The scenario of the paper's first experiment (its camera, cube, path and EKF), which
/// claims 1 and 2 start from; relative to the scenarios folder.
pub const PATH_SCENARIO: &str = "paper_pose_estimation.json";

/// The scenario of the closed loop (the paper's arm, law and gain, the tolerances for
/// noisy images), which claim 3 starts from; relative to the scenarios folder.
pub const LOOP_SCENARIO: &str = "compare_pbvs_estimators.json";

/// Everything the studies vary and how large they are.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VerdictConfig {
    /// The seed every random number of the studies comes from.
    pub seed: u64,
    /// Claim 1.
    pub estimators: estimators::EstimatorStudyConfig,
    /// Claim 2.
    pub ekf: ekf_tuning::EkfStudyConfig,
    /// Claim 3.
    pub servo: servo_response::ServoStudyConfig,
}

impl VerdictConfig {
    /// The sizes `vservo verdict` runs and `docs/verdict.md` reports: as large as fits
    /// CI's budget (about a minute of two cores).
    pub fn standard() -> Self {
        VerdictConfig {
            seed: 2016,
            estimators: estimators::EstimatorStudyConfig::standard(),
            ekf: ekf_tuning::EkfStudyConfig::standard(),
            servo: servo_response::ServoStudyConfig::standard(),
        }
    }

    /// The same grids' corners at a few trials each, for tests (a second or two).
    pub fn smoke() -> Self {
        VerdictConfig {
            seed: 2016,
            estimators: estimators::EstimatorStudyConfig::smoke(),
            ekf: ekf_tuning::EkfStudyConfig::smoke(),
            servo: servo_response::ServoStudyConfig::smoke(),
        }
    }
}

/// What the three studies measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verdict {
    /// The configuration they ran with.
    pub config: VerdictConfig,
    /// Claim 1.
    pub estimators: estimators::EstimatorStudy,
    /// Claim 2.
    pub ekf: ekf_tuning::EkfStudy,
    /// Claim 3.
    pub servo: servo_response::ServoStudy,
}

/// Run the three studies, reading the scenarios they start from in `scenarios_dir`;
/// `progress` is told the name of each study as it starts. Errors are one line naming
/// the file.
pub fn run(config: &VerdictConfig, scenarios_dir: &Path, progress: &mut dyn FnMut(&str)) -> Result<Verdict, String> {
    let load = |name: &str| Scenario::load(&scenarios_dir.join(name)).map_err(|e| e.to_string());
    let path_scenario = load(PATH_SCENARIO)?;
    progress("claim 1: POSIT against EPnP, SQPnP and the bound");
    let estimators = estimators::run(&config.estimators, config.seed, &path_scenario, scenarios_dir)?;
    progress("claim 2: the EKF over r and q");
    let ekf = ekf_tuning::run(&config.ekf, config.seed, &path_scenario)?;
    progress("claim 3: the PBVS loop with each estimator");
    let servo = servo_response::run(&config.servo, config.seed, scenarios_dir)?;
    Ok(Verdict {
        config: config.clone(),
        estimators,
        ekf,
        servo,
    })
}

/// The independent random streams of the studies, each keyed by an index.
#[derive(Debug, Clone, Copy)]
enum Stream {
    PathFrames = 1,
    EkfFrames = 2,
    LoopTrial = 3,
}

/// The seed of `stream`'s item `index` (SplitMix64-mixed, as the sweeps' seeds).
fn stream_seed(seed: u64, stream: Stream, index: u64) -> u64 {
    splitmix64(seed ^ splitmix64(index ^ ((stream as u64) << 56) ^ 0x5645_5244_4943_5400))
}

/// One frame of a path: the true pose and the noisy features in view.
#[derive(Debug, Clone)]
pub struct PathFrame {
    /// Time (s).
    pub time: f64,
    /// The true `camera_from_target`.
    pub camera_from_target: Pose,
    /// The features seen.
    pub observation: Observation,
}

/// The frames of `scenario`'s camera moving along `path` for `frames` frames, with
/// Gaussian pixel noise `sigma_px` drawn from `seed` (eq. 2, as the pose-estimation
/// experiment makes them).
pub fn path_frames(
    scenario: &Scenario,
    path: &SinusoidPath,
    frames: usize,
    sigma_px: f64,
    seed: u64,
) -> Vec<PathFrame> {
    let target = scenario.target().points3();
    let mut noise = scenario.noise;
    noise.sigma = sigma_px;
    noise.outlier_fraction = 0.0;
    let mut rng = rng_from_seed(seed);
    let mut points: Vec<Point3<f64>> = Vec::with_capacity(target.len());
    (0..frames)
        .map(|k| {
            let time = k as f64 * scenario.period;
            let camera_from_target = path.camera_from_target(time);
            points.clear();
            points.extend(target.iter().map(|p| camera_from_target * p));
            let observation = Observation::capture(&scenario.camera, &points, &noise, &mut rng);
            PathFrame {
                time,
                camera_from_target,
                observation,
            }
        })
        .collect()
}

/// The path `speed` times as fast: every period divided by `speed`.
pub fn faster_path(path: &SinusoidPath, speed: f64) -> SinusoidPath {
    let mut p = path.clone();
    for period in &mut p.period_s {
        *period /= speed;
    }
    p
}

/// The median of some values (the mean of the middle two for an even count); `None`
/// when there are none. Non-finite values are left out.
pub fn median(values: impl IntoIterator<Item = f64>) -> Option<f64> {
    let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// The 95 % distribution-free interval of the median of some values (order statistics,
/// [`crate::stats::order`]); `None` below 6 values. Non-finite values are left out.
pub fn median_ci95(values: impl IntoIterator<Item = f64>) -> Option<[f64; 2]> {
    let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    crate::stats::order::quantile_ci95_sorted(&v, 0.5)
}

/// Sums of an error per component, for its mean (the bias) and RMS.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ComponentSums {
    /// Samples added.
    pub n: u64,
    /// Sum per component.
    pub sum: [f64; 6],
    /// Sum of squares per component.
    pub sum_sq: [f64; 6],
}

impl ComponentSums {
    /// Add one error vector.
    pub fn add(&mut self, e: &[f64; 6]) {
        self.n += 1;
        for ((sum, sum_sq), x) in self.sum.iter_mut().zip(&mut self.sum_sq).zip(e) {
            *sum += x;
            *sum_sq += x * x;
        }
    }

    /// The mean per component (`None` without samples).
    pub fn mean(&self) -> Option<[f64; 6]> {
        (self.n > 0).then(|| self.sum.map(|s| s / self.n as f64))
    }

    /// The RMS per component.
    pub fn rms(&self) -> Option<[f64; 6]> {
        (self.n > 0).then(|| self.sum_sq.map(|s| (s / self.n as f64).sqrt()))
    }

    /// The standard error of the mean per component: `√((mean sq − mean²)/n)`.
    pub fn standard_error(&self) -> Option<[f64; 6]> {
        let (m, r) = (self.mean()?, self.rms()?);
        Some(std::array::from_fn(|i| {
            ((r[i] * r[i] - m[i] * m[i]).max(0.0) / self.n as f64).sqrt()
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians_and_component_sums() {
        assert_eq!(median([3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median([4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median([f64::NAN]), None);
        assert_eq!(median(Vec::new()), None);
        let mut s = ComponentSums::default();
        assert_eq!(s.mean(), None);
        s.add(&[1.0, -1.0, 2.0, 0.0, 0.0, 3.0]);
        s.add(&[3.0, 1.0, 2.0, 0.0, 0.0, -3.0]);
        assert_eq!(s.mean().unwrap(), [2.0, 0.0, 2.0, 0.0, 0.0, 0.0]);
        let r = s.rms().unwrap();
        assert!((r[0] - 5f64.sqrt()).abs() < 1e-12 && (r[5] - 3.0).abs() < 1e-12);
        let se = s.standard_error().unwrap();
        assert!((se[0] - (1.0f64 / 2.0).sqrt()).abs() < 1e-12 && se[2] == 0.0);
    }

    #[test]
    fn seeds_differ_by_stream_and_index() {
        let mut seen = std::collections::HashSet::new();
        for i in 0..500 {
            for s in [Stream::PathFrames, Stream::EkfFrames, Stream::LoopTrial] {
                assert!(seen.insert(stream_seed(1, s, i)));
            }
        }
        assert_ne!(
            stream_seed(1, Stream::LoopTrial, 3),
            stream_seed(2, Stream::LoopTrial, 3)
        );
    }
}
