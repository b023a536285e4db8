//! One pose-estimation trial of a sweep, and the summary of a cell of them.
//!
//! A trial: random pose `k` of the target (see [`super::PosesSpec`]) at the cell's
//! distance and off-axis angle → its image with the cell's pixel noise and outliers
//! (eq. 2, seeded by the trial's seed) → the cell's estimator on the features in view →
//! the error of the estimate against the truth, and the Cramér–Rao bound at the true pose
//! for the features in view ([`crate::crlb::visible_pose_bound`]).
//!
//! A cell compares the RMS error of its trials with `√(mean of the per-trial bounds²)`:
//! the bound on the mean squared error over the same poses, so the ratio is ≥ 1 for an
//! unbiased estimator up to the sampling error of the mean (≈ 1/√(2n) relative for n
//! trials dominated by one direction).

use super::stats::LogSketch;
use super::{csv_number, csv_text, stream_seed, CellKey, PoseGrid, Stream, Sweep, TrialRow};
use crate::camera::Observation;
use crate::crlb::visible_pose_bound;
use crate::estimate::make_estimator;
use crate::geometry::{pose_distance, pose_vector_error, vector_from_pose, Pose};
use crate::sim::metrics::{report_scale, ComponentValues};
use crate::sim::pbvs::PoseSource;
use crate::sim::rng_from_seed;
use crate::stats::{MeanSquare, MeanSquareRatio};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::Rng;
use serde::Serialize;

/// The columns of a pose-estimation sweep's `trials.csv`.
pub const CSV_HEADER: &[&str] = &[
    "estimator",
    "noise_px",
    "outlier_fraction",
    "distance_m",
    "off_axis_deg",
    "pose",
    "seed",
    "visible",
    "ok",
    "error_x_mm",
    "error_y_mm",
    "error_z_mm",
    "error_roll_deg",
    "error_pitch_deg",
    "error_yaw_deg",
    "translation_error_mm",
    "rotation_error_deg",
    "crlb_translation_mm",
    "crlb_rotation_deg",
    "reprojection_rms_px",
    "failure",
];

/// What one pose-estimation trial measured.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseTrial {
    /// Features in view.
    pub visible: usize,
    /// The estimate's error, or why there is none.
    pub outcome: Result<PoseError, String>,
    /// The bound at the true pose for the features in view: (mm, degrees); `None` when
    /// they do not determine the pose.
    pub crlb: Option<(f64, f64)>,
}

/// The error of one estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseError {
    /// Estimate minus truth per component of the paper's pose vector (eq. 1): X, Y, Z (mm),
    /// roll, pitch, yaw (degrees, wrapped).
    pub components: [f64; 6],
    /// Distance of the estimated target origin from the true one (mm).
    pub translation_mm: f64,
    /// Angle of the estimated rotation from the true one (degrees).
    pub rotation_deg: f64,
    /// RMS reprojection error of the estimate (px), when the estimator reports one.
    pub reprojection_rms_px: Option<f64>,
}

impl PoseTrial {
    /// The trial's line of `trials.csv` (columns [`CSV_HEADER`]).
    pub fn csv_line(&self, cell: &CellKey, row: &TrialRow) -> String {
        let e = self.outcome.as_ref().ok();
        let mut cells = vec![
            csv_text(cell.source.name()),
            csv_number(Some(cell.noise_px)),
            csv_number(Some(cell.outlier_fraction)),
            csv_number(cell.distance_m),
            csv_number(cell.off_axis_deg),
            row.replicate.to_string(),
            row.seed.to_string(),
            self.visible.to_string(),
            e.is_some().to_string(),
        ];
        for i in 0..6 {
            cells.push(csv_number(e.map(|e| e.components[i])));
        }
        cells.push(csv_number(e.map(|e| e.translation_mm)));
        cells.push(csv_number(e.map(|e| e.rotation_deg)));
        cells.push(csv_number(self.crlb.map(|b| b.0)));
        cells.push(csv_number(self.crlb.map(|b| b.1)));
        cells.push(csv_number(e.and_then(|e| e.reprojection_rms_px)));
        cells.push(csv_text(self.outcome.as_ref().err().map(String::as_str).unwrap_or("")));
        cells.join(",")
    }
}

/// The target's centre `distance_m` from the camera, `off_axis_deg` from the optical axis
/// towards +x (image right), facing the camera: the pose at which the sweep's `crlb` list
/// is computed, and the centre of every random pose of the cell. A fixed direction keeps
/// a bias along X (the `posit-centroid` reading's) from averaging out over the poses.
pub fn nominal_pose(distance_m: f64, off_axis_deg: f64) -> Pose {
    let a = off_axis_deg.to_radians();
    Pose::translation(distance_m * a.sin(), 0.0, distance_m * a.cos())
}

/// Random pose `k` of a cell (see [`super::PosesSpec`]): the target's centre at the
/// nominal position ([`nominal_pose`]), turned by a rotation drawn from the sweep's seed
/// and `k` alone, so every cell's pose `k` has the same rotation.
pub fn random_pose(sweep: &Sweep, grid: &PoseGrid, k: usize, distance_m: f64, off_axis_deg: f64) -> Pose {
    let mut rng = rng_from_seed(stream_seed(sweep.seed, Stream::Pose, k as u64));
    // a uniformly random axis: z uniform in [−1, 1], its azimuth uniform
    let z: f64 = rng.random_range(-1.0..=1.0);
    let phi = rng.random_range(0.0..std::f64::consts::TAU);
    let r = (1.0 - z * z).max(0.0).sqrt();
    let axis = Vector3::new(r * phi.cos(), r * phi.sin(), z);
    let angle = rng.random_range(0.0..=1.0) * grid.rotation_spread_deg.to_radians();
    let centre = nominal_pose(distance_m, off_axis_deg).translation;
    Pose::from_parts(centre, UnitQuaternion::from_scaled_axis(axis * angle))
}

/// Run one pose-estimation trial: cell `cell`, random pose `k`, seed `seed`.
pub fn run_trial(sweep: &Sweep, grid: &PoseGrid, cell: usize, k: usize, seed: u64) -> PoseTrial {
    let key = &sweep.cells[cell];
    let (distance, off_axis) = (key.distance_m.unwrap_or(1.0), key.off_axis_deg.unwrap_or(0.0));
    let camera_from_target = random_pose(sweep, grid, k, distance, off_axis);
    let base = &sweep.base;
    let target = base.target().points3();
    let mut noise = base.noise;
    noise.sigma = key.noise_px;
    noise.outlier_fraction = key.outlier_fraction;
    let mut rng = rng_from_seed(seed);
    // project the target (eq. 2) with the cell's noise
    let points_camera: Vec<Point3<f64>> = target.iter().map(|p| camera_from_target * p).collect();
    let observation = Observation::capture(&base.camera, &points_camera, &noise, &mut rng);
    let object: Vec<Point3<f64>> = observation.ids.iter().map(|&i| target[i]).collect();
    let crlb = visible_pose_bound(&base.camera, &camera_from_target, &target, key.noise_px)
        .ok()
        .map(|b| (b.translation_rms_m * 1e3, b.rotation_rms_rad.to_degrees()));
    let PoseSource::Estimator(method) = key.source else {
        return PoseTrial {
            visible: observation.len(),
            outcome: Err("the truth is not an estimator".into()),
            crlb,
        };
    };
    let mut estimator = make_estimator(method, &base.estimator_params, base.period);
    let outcome = estimator
        .estimate(&base.camera.intrinsics(), &object, &observation.pixels)
        .map(|est| {
            let e = pose_vector_error(
                &vector_from_pose(&est.camera_from_target),
                &vector_from_pose(&camera_from_target),
            );
            let (dt, dr) = pose_distance(&est.camera_from_target, &camera_from_target);
            PoseError {
                components: std::array::from_fn(|i| e[i] * report_scale(i)),
                translation_mm: dt * 1e3,
                rotation_deg: dr.to_degrees(),
                reprojection_rms_px: est.reprojection_rms_px,
            }
        })
        .map_err(|e| e.to_string());
    PoseTrial {
        visible: observation.len(),
        outcome,
        crlb,
    }
}

/// The summary of one pose-estimation cell in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseCell {
    /// The cell.
    #[serde(flatten)]
    pub key: CellKey,
    /// Trials in the cell.
    pub trials: u64,
    /// Trials where the estimator returned an error.
    pub failures: u64,
    /// `failures / trials`.
    pub failure_rate: f64,
    /// Its 95 % Wilson interval.
    pub failure_ci95: Option<[f64; 2]>,
    /// RMS distance of the estimated target origin from the true one (mm), over the
    /// trials with an estimate.
    pub rms_translation_mm: Option<f64>,
    /// Its 95 % CLT interval ([`crate::stats::rms`]).
    pub rms_translation_mm_ci95: Option<[f64; 2]>,
    /// RMS rotation angle error (degrees).
    pub rms_rotation_deg: Option<f64>,
    /// Its 95 % CLT interval.
    pub rms_rotation_deg_ci95: Option<[f64; 2]>,
    /// The bound for the same trials: `√(mean of the per-trial bounds²)` (mm).
    pub crlb_translation_mm: Option<f64>,
    /// The same for the rotation (degrees).
    pub crlb_rotation_deg: Option<f64>,
    /// `rms_translation_mm / crlb_translation_mm` (`null` without noise).
    pub translation_ratio: Option<f64>,
    /// Its 95 % interval: the delta-method interval of a ratio of two means (the error's
    /// and the bound's, both per trial; [`crate::stats::rms`]), over the trials with an
    /// estimate and a bound.
    pub translation_ratio_ci95: Option<[f64; 2]>,
    /// `rms_rotation_deg / crlb_rotation_deg`.
    pub rotation_ratio: Option<f64>,
    /// Its 95 % interval.
    pub rotation_ratio_ci95: Option<[f64; 2]>,
    /// Median distance error (mm).
    pub median_translation_mm: Option<f64>,
    /// Its 95 % distribution-free interval.
    pub median_translation_mm_ci95: Option<[f64; 2]>,
    /// Median rotation angle error (degrees).
    pub median_rotation_deg: Option<f64>,
    /// Its 95 % distribution-free interval.
    pub median_rotation_deg_ci95: Option<[f64; 2]>,
    /// Mean error per component of the pose vector (estimate − truth; mm, degrees): the
    /// bias. `null` without estimates.
    pub bias: Option<ComponentValues>,
    /// RMS error per component (mm, degrees).
    pub rms: Option<ComponentValues>,
}

/// Folds a cell's trials into its summary.
#[derive(Debug, Clone, Default)]
pub struct CellAccumulator {
    trials: u64,
    failures: u64,
    estimates: u64,
    sum_sq: (f64, f64),
    components_sum: [f64; 6],
    components_sum_sq: [f64; 6],
    bounded: u64,
    bound_sum_sq: (f64, f64),
    translation: LogSketch,
    rotation: LogSketch,
    ms_translation: MeanSquare,
    ms_rotation: MeanSquare,
    ratio_translation: MeanSquareRatio,
    ratio_rotation: MeanSquareRatio,
}

impl CellAccumulator {
    /// Add one trial.
    pub fn add(&mut self, t: &PoseTrial) {
        self.trials += 1;
        match &t.outcome {
            Ok(e) => {
                self.estimates += 1;
                self.sum_sq.0 += e.translation_mm.powi(2);
                self.sum_sq.1 += e.rotation_deg.powi(2);
                for i in 0..6 {
                    self.components_sum[i] += e.components[i];
                    self.components_sum_sq[i] += e.components[i].powi(2);
                }
                self.translation.add(e.translation_mm);
                self.rotation.add(e.rotation_deg);
                self.ms_translation.add(e.translation_mm);
                self.ms_rotation.add(e.rotation_deg);
                // the bound of the trials the RMS is over
                if let Some((bt, br)) = t.crlb {
                    self.bounded += 1;
                    self.bound_sum_sq.0 += bt * bt;
                    self.bound_sum_sq.1 += br * br;
                    self.ratio_translation.add(e.translation_mm, bt);
                    self.ratio_rotation.add(e.rotation_deg, br);
                }
            }
            Err(_) => self.failures += 1,
        }
    }

    /// The summary.
    pub fn finish(&self, key: &CellKey) -> PoseCell {
        let mean = |sum: f64, n: u64| (n > 0).then(|| sum / n as f64);
        let rms = |sum_sq: f64, n: u64| mean(sum_sq, n).map(f64::sqrt);
        let rms_t = rms(self.sum_sq.0, self.estimates);
        let rms_r = rms(self.sum_sq.1, self.estimates);
        let crlb_t = rms(self.bound_sum_sq.0, self.bounded);
        let crlb_r = rms(self.bound_sum_sq.1, self.bounded);
        let ratio = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) if b > 0.0 => Some(a / b),
            _ => None,
        };
        PoseCell {
            key: key.clone(),
            trials: self.trials,
            failures: self.failures,
            failure_rate: self.failures as f64 / self.trials.max(1) as f64,
            failure_ci95: crate::stats::wilson_ci95(self.failures, self.trials),
            rms_translation_mm: rms_t,
            rms_translation_mm_ci95: self.ms_translation.rms_ci95(),
            rms_rotation_deg: rms_r,
            rms_rotation_deg_ci95: self.ms_rotation.rms_ci95(),
            crlb_translation_mm: crlb_t,
            crlb_rotation_deg: crlb_r,
            translation_ratio: ratio(rms_t, crlb_t),
            translation_ratio_ci95: ratio(rms_t, crlb_t).and(self.ratio_translation.ratio_ci95()),
            rotation_ratio: ratio(rms_r, crlb_r),
            rotation_ratio_ci95: ratio(rms_r, crlb_r).and(self.ratio_rotation.ratio_ci95()),
            median_translation_mm: self.translation.quantile(0.5),
            median_translation_mm_ci95: self.translation.quantile_ci95(0.5),
            median_rotation_deg: self.rotation.quantile(0.5),
            median_rotation_deg_ci95: self.rotation.quantile_ci95(0.5),
            bias: (self.estimates > 0).then(|| {
                ComponentValues::from_array(std::array::from_fn(|i| self.components_sum[i] / self.estimates as f64))
            }),
            rms: (self.estimates > 0).then(|| {
                ComponentValues::from_array(std::array::from_fn(|i| {
                    (self.components_sum_sq[i] / self.estimates as f64).sqrt()
                }))
            }),
        }
    }
}
