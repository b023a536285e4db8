//! Summary metrics of a run: per estimator and pose component, RMS and maximum error,
//! failures, and the median time per estimate.

use crate::estimate::Method;
use crate::geometry::{pose_vector_error, vector_from_pose, Pose};
use crate::scenario::pbvs::TrueTolerances;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The six pose components, in the paper's order, with the units used in reports.
pub const COMPONENTS: [&str; 6] = ["x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg"];

/// Scale from SI (m, rad) to report units (mm, degrees) per component.
pub fn report_scale(component: usize) -> f64 {
    if component < 3 {
        1000.0
    } else {
        180.0 / std::f64::consts::PI
    }
}

/// One value per pose component, in report units (mm, degrees).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ComponentValues {
    /// X (mm).
    pub x_mm: f64,
    /// Y (mm).
    pub y_mm: f64,
    /// Z (mm).
    pub z_mm: f64,
    /// Roll ø (degrees).
    pub roll_deg: f64,
    /// Pitch α (degrees).
    pub pitch_deg: f64,
    /// Yaw φ (degrees).
    pub yaw_deg: f64,
}

impl ComponentValues {
    /// From six values in report units.
    pub fn from_array(v: [f64; 6]) -> Self {
        ComponentValues {
            x_mm: v[0],
            y_mm: v[1],
            z_mm: v[2],
            roll_deg: v[3],
            pitch_deg: v[4],
            yaw_deg: v[5],
        }
    }

    /// The six values in report units.
    pub fn to_array(&self) -> [f64; 6] {
        [
            self.x_mm,
            self.y_mm,
            self.z_mm,
            self.roll_deg,
            self.pitch_deg,
            self.yaw_deg,
        ]
    }
}

/// The summary of one estimator over a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimatorMetrics {
    /// Frames with an estimate.
    pub estimates: usize,
    /// Frames where the estimator returned an error.
    pub failures: usize,
    /// RMS error per component (mm, degrees).
    pub rms_error: ComponentValues,
    /// Largest absolute error per component (mm, degrees).
    pub max_error: ComponentValues,
    /// Mean reprojection error (pixels) over the estimates that have one.
    pub mean_reprojection_px: f64,
    /// Median wall time per estimate (µs); machine-dependent, not compared across runs.
    pub median_time_us: f64,
}

/// Accumulates errors of one estimator.
#[derive(Debug, Clone, Default)]
pub struct ErrorAccumulator {
    sum_sq: [f64; 6],
    max_abs: [f64; 6],
    reprojection_sum: f64,
    /// Estimates with a reprojection error (the EKF's prediction-only frames have none).
    reprojected: usize,
    estimates: usize,
    failures: usize,
    times_ns: Vec<u64>,
}

impl ErrorAccumulator {
    /// Add one estimate against the truth; `reprojection_px` is `None` when the
    /// estimate explains no measurement (it is then left out of the mean).
    pub fn add(&mut self, estimate: &Pose, truth: &Pose, reprojection_px: Option<f64>, elapsed_ns: u64) {
        let e = pose_vector_error(&vector_from_pose(estimate), &vector_from_pose(truth));
        for i in 0..6 {
            let v = e[i] * report_scale(i);
            self.sum_sq[i] += v * v;
            self.max_abs[i] = self.max_abs[i].max(v.abs());
        }
        if let Some(r) = reprojection_px {
            self.reprojection_sum += r;
            self.reprojected += 1;
        }
        self.estimates += 1;
        self.times_ns.push(elapsed_ns);
    }

    /// Count a frame without an estimate.
    pub fn add_failure(&mut self) {
        self.failures += 1;
    }

    /// The summary.
    pub fn finish(&self) -> EstimatorMetrics {
        let n = self.estimates.max(1) as f64;
        let mut times = self.times_ns.clone();
        times.sort_unstable();
        let median = if times.is_empty() {
            0.0
        } else {
            times[times.len() / 2] as f64 / 1000.0
        };
        EstimatorMetrics {
            estimates: self.estimates,
            failures: self.failures,
            rms_error: ComponentValues::from_array(std::array::from_fn(|i| (self.sum_sq[i] / n).sqrt())),
            max_error: ComponentValues::from_array(self.max_abs),
            mean_reprojection_px: self.reprojection_sum / self.reprojected.max(1) as f64,
            median_time_us: median,
        }
    }
}

/// How far (degrees) a joint angle `q` (rad) lies beyond its limits `[lower, upper]`
/// (rad); 0 within them.
pub fn limit_excess_deg(q: f64, lower: f64, upper: f64) -> f64 {
    (lower - q).max(q - upper).max(0.0).to_degrees()
}

/// The metrics of a pose-estimation run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseEstimationMetrics {
    /// The scenario's name.
    pub scenario: String,
    /// Frames simulated.
    pub steps: usize,
    /// One summary per estimator, by name.
    pub estimators: BTreeMap<String, EstimatorMetrics>,
}

impl PoseEstimationMetrics {
    /// A plain-text table, one row per estimator (RMS / max error, failures, time).
    pub fn table(&self) -> String {
        self.table_with(true)
    }

    /// The table, with or without the wall-clock timing column (a recording holds it
    /// without: timings change from run to run, results do not).
    pub fn table_with(&self, timings: bool) -> String {
        let mut out = String::new();
        out.push_str(&format!(
            "{} — {} frames; RMS (max) error per component\n",
            self.scenario, self.steps
        ));
        out.push_str(&format!(
            "{:<15} {:>15} {:>15} {:>15} {:>15} {:>15} {:>15} {:>6}",
            "estimator", "X mm", "Y mm", "Z mm", "roll deg", "pitch deg", "yaw deg", "fails"
        ));
        out.push_str(&if timings {
            format!(" {:>9}\n", "time µs")
        } else {
            "\n".into()
        });
        for (name, m) in &self.estimators {
            out.push_str(&format!("{name:<15}"));
            let (rms, max) = (m.rms_error.to_array(), m.max_error.to_array());
            for i in 0..6 {
                out.push_str(&format!(" {:>15}", format!("{:.3} ({:.3})", rms[i], max[i])));
            }
            out.push_str(&format!(" {:>6}", m.failures));
            out.push_str(&if timings {
                format!(" {:>9.2}\n", m.median_time_us)
            } else {
                "\n".into()
            });
        }
        out
    }
}

/// Build the metrics of a pose-estimation run from per-method accumulators.
pub fn pose_estimation_metrics(
    scenario: &str,
    steps: usize,
    accumulators: &[(Method, ErrorAccumulator)],
) -> PoseEstimationMetrics {
    PoseEstimationMetrics {
        scenario: scenario.to_string(),
        steps,
        estimators: accumulators
            .iter()
            .map(|(m, a)| (m.as_str().to_string(), a.finish()))
            .collect(),
    }
}

/// The summary of one closed-loop run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PbvsRunMetrics {
    /// The run's name (`truth` or the estimator's).
    pub run: String,
    /// Why it stopped (`converged`, `max-steps`, `features-lost`, …).
    pub stop: String,
    /// True when it stopped because the control error was within tolerance.
    pub converged: bool,
    /// Steps simulated.
    pub steps: usize,
    /// Simulated time to the last step (s).
    pub duration_s: f64,
    /// The true error at the stop: the distance of the flange from its true desired pose
    /// at the last step (mm).
    pub final_flange_error_mm: f64,
    /// The true error at the stop: the angle of the flange from its true desired pose
    /// (degrees).
    pub final_flange_error_deg: f64,
    /// The true error at the stop, against the true desired pose: the distance (mm) of the
    /// camera from where it sees the target at the true desired pose (the camera's pose
    /// relative to the target, not the flange's in the base frame).
    #[serde(default)]
    pub final_true_error_mm: f64,
    /// The angle (degrees) between the camera's true orientation and its true desired one.
    #[serde(default)]
    pub final_true_error_deg: f64,
    /// The first time (s) after which the true error stayed within the true tolerances
    /// (`pbvs.true_tolerances`) until the run ended; `null` if it never did.
    #[serde(default)]
    pub time_to_true_tolerance_s: Option<f64>,
    /// Success: the final true error within the true tolerances (whatever the law's own
    /// stop test said; `converged` is that test).
    #[serde(default)]
    pub success: bool,
    /// The desired-pose bias: how far the desired pose the controller uses (estimated from
    /// the desired image or images) is from the true one — the distance between the
    /// target's positions in the camera frame (mm); 0 with the truth in the loop.
    pub desired_pose_bias_mm: f64,
    /// The desired-pose bias in orientation (degrees).
    pub desired_pose_bias_deg: f64,
    /// The control error at the end (mm, degrees).
    pub final_control_error_mm: f64,
    /// The control error at the end (degrees).
    pub final_control_error_deg: f64,
    /// RMS estimation error over the run (mm); 0 with the truth in the loop.
    pub rms_estimation_error_mm: f64,
    /// RMS estimation error over the run (degrees).
    pub rms_estimation_error_deg: f64,
    /// Fewest features in view over the run.
    pub min_visible_features: usize,
    /// Steps where a joint was held at a limit.
    pub steps_with_joint_held: usize,
    /// Steps where joint rates were scaled down to the speed limits.
    pub steps_saturated: usize,
    /// Steps where joint rates were scaled down so that a joint stops on a position limit.
    pub steps_stopped_at_limit: usize,
    /// The largest linear part of the twist the arm cannot execute (the least-squares
    /// residual, mm/s), over the run.
    pub max_residual_linear_mm_s: f64,
    /// The largest angular part of that residual (deg/s).
    pub max_residual_angular_deg_s: f64,
    /// At the first step, the residual relative to the commanded twist, `‖r_v‖/‖v‖`
    /// (linear parts). Later ratios are dominated by noise once the command is small.
    pub start_residual_linear_fraction: f64,
    /// At the first step, `‖r_ω‖/‖ω‖` (angular parts).
    pub start_residual_angular_fraction: f64,
    /// Largest excursion beyond a joint limit over the run (degrees; 0 = never).
    pub max_limit_violation_deg: f64,
    /// The camera's largest retreat (mm): how much farther from the target (its depth
    /// `Z` in the camera frame) the camera went than at the start or at the goal, whichever
    /// is farther. IBVS retreats on a large rotation about the optical axis.
    pub max_retreat_mm: f64,
    /// The closest any visible feature came to the image border over the run (px).
    pub min_border_margin_px: f64,
    /// The features' largest excursion towards the border (px): how much closer to it than
    /// in the first and the desired image, whichever is closer. PBVS lets features wander.
    pub feature_excursion_px: f64,
    /// Median wall time of estimation and control per step (µs); machine-dependent.
    pub median_step_time_us: f64,
}

/// The metrics of a PBVS experiment: one entry per run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PbvsMetrics {
    /// The scenario's name.
    pub scenario: String,
    /// One summary per run, in order.
    pub runs: Vec<PbvsRunMetrics>,
}

impl PbvsMetrics {
    /// A plain-text table, one row per run: how it stopped, the true error at the stop
    /// (flange), the desired-pose bias, the estimation error, the fewest features seen.
    pub fn table(&self) -> String {
        self.table_with(true)
    }

    /// The table, with or without the wall-clock timing column.
    pub fn table_with(&self, timings: bool) -> String {
        let mut out = format!("{} — closed-loop PBVS\n", self.scenario);
        out.push_str(&format!(
            "{:<10} {:<30} {:>6} {:>8} {:>14} {:>14} {:>16} {:>16} {:>8}",
            "run", "stop", "steps", "time s", "flange mm", "flange deg", "desired bias", "est. RMS mm/deg", "min feat",
        ));
        out.push_str(&if timings {
            format!(" {:>9}\n", "step µs")
        } else {
            "\n".into()
        });
        for r in &self.runs {
            out.push_str(&format!(
                "{:<10} {:<30} {:>6} {:>8.2} {:>14.4} {:>14.4} {:>16} {:>16} {:>8}",
                r.run,
                r.stop,
                r.steps,
                r.duration_s,
                r.final_flange_error_mm,
                r.final_flange_error_deg,
                format!("{:.2}/{:.3}", r.desired_pose_bias_mm, r.desired_pose_bias_deg),
                format!("{:.2}/{:.3}", r.rms_estimation_error_mm, r.rms_estimation_error_deg),
                r.min_visible_features,
            ));
            out.push_str(&if timings {
                format!(" {:>9.2}\n", r.median_step_time_us)
            } else {
                "\n".into()
            });
        }
        out
    }
}

/// Accumulates the metrics of PBVS runs from the loop's state.
#[derive(Debug, Clone, Default)]
pub struct PbvsAccumulator {
    current: Option<PbvsRunMetrics>,
    /// The image size (px), for the border margins; none: margins are not measured.
    image_size: Option<[f64; 2]>,
    /// The depth of the target at the start and at the goal, the margins of the first and
    /// the desired image (this run).
    depths: (Option<f64>, f64),
    margins: (Option<f64>, f64),
    sum_sq: (f64, f64, usize),
    times: Vec<u64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// The tolerances of success and, this run, the true desired pose of the camera in the
    /// target's frame and the time since which the true error has been within them.
    true_tolerances: TrueTolerances,
    true_desired_camera_from_target: Option<Pose>,
    within_since: Option<f64>,
    last_true_error: Option<(f64, f64)>,
    /// The finished runs.
    pub runs: Vec<PbvsRunMetrics>,
}

/// The camera's true error against its true desired pose, from the true poses of the
/// target in the camera frame: its distance (m) and angle (rad).
pub fn true_camera_error(camera_from_target: &Pose, true_desired_camera_from_target: &Pose) -> (f64, f64) {
    crate::geometry::pose_distance(
        &camera_from_target.inverse(),
        &true_desired_camera_from_target.inverse(),
    )
}

impl PbvsAccumulator {
    /// With the joint limits (controller angles, rad) to check violations against.
    pub fn new(lower: Vec<f64>, upper: Vec<f64>) -> Self {
        PbvsAccumulator {
            lower,
            upper,
            ..Default::default()
        }
    }

    /// Judge success and the time to true tolerance against these (default: 1 mm, 0.1°;
    /// a scenario's are its `PbvsSetup::true_tolerances`).
    pub fn with_true_tolerances(mut self, t: TrueTolerances) -> Self {
        self.true_tolerances = t;
        self
    }

    /// Measure the features' margins to the border of an image of this size (px).
    pub fn with_image(mut self, size: [f64; 2]) -> Self {
        self.image_size = Some(size);
        self
    }

    fn margin(&self, pixels: &[nalgebra::Point2<f64>]) -> Option<f64> {
        let [w, h] = self.image_size?;
        pixels
            .iter()
            .map(|p| p.x.min(w - p.x).min(p.y).min(h - p.y))
            .reduce(f64::min)
    }

    /// A run begins.
    pub fn run_start(&mut self, run: &crate::sim::pbvs::PbvsRunStart) {
        self.depths = (None, run.true_desired_camera_from_target.translation.vector.z);
        self.margins = (
            None,
            self.margin(&run.desired_observation.pixels).unwrap_or(f64::INFINITY),
        );
        let (bias_m, bias_rad) =
            crate::geometry::pose_distance(&run.desired_camera_from_target, &run.true_desired_camera_from_target);
        self.current = Some(PbvsRunMetrics {
            run: run.run.name.clone(),
            stop: String::new(),
            converged: false,
            steps: 0,
            duration_s: 0.0,
            final_flange_error_mm: 0.0,
            final_flange_error_deg: 0.0,
            final_true_error_mm: 0.0,
            final_true_error_deg: 0.0,
            time_to_true_tolerance_s: None,
            success: false,
            desired_pose_bias_mm: bias_m * 1000.0,
            desired_pose_bias_deg: bias_rad.to_degrees(),
            final_control_error_mm: 0.0,
            final_control_error_deg: 0.0,
            rms_estimation_error_mm: 0.0,
            rms_estimation_error_deg: 0.0,
            min_visible_features: usize::MAX,
            steps_with_joint_held: 0,
            steps_saturated: 0,
            steps_stopped_at_limit: 0,
            max_residual_linear_mm_s: 0.0,
            max_residual_angular_deg_s: 0.0,
            start_residual_linear_fraction: 0.0,
            start_residual_angular_fraction: 0.0,
            max_limit_violation_deg: 0.0,
            max_retreat_mm: 0.0,
            min_border_margin_px: f64::INFINITY,
            feature_excursion_px: 0.0,
            median_step_time_us: 0.0,
        });
        self.sum_sq = (0.0, 0.0, 0);
        self.times.clear();
        self.true_desired_camera_from_target = Some(run.true_desired_camera_from_target);
        self.within_since = None;
        self.last_true_error = None;
    }

    /// A step was simulated.
    pub fn step(&mut self, s: &crate::sim::pbvs::PbvsStep) {
        let margin = self.margin(&s.observation.pixels);
        let depth = s.camera_from_target.translation.vector.z;
        let first_depth = *self.depths.0.get_or_insert(depth);
        let farthest_end = first_depth.max(self.depths.1);
        let first_margin = match (self.margins.0, margin) {
            (Some(f), _) => Some(f),
            (None, m) => {
                self.margins.0 = m;
                m
            }
        };
        let Some(m) = self.current.as_mut() else {
            return;
        };
        m.max_retreat_mm = m.max_retreat_mm.max((depth - farthest_end) * 1000.0);
        if let Some(margin) = margin {
            m.min_border_margin_px = m.min_border_margin_px.min(margin);
            let closest_end = first_margin.unwrap_or(margin).min(self.margins.1);
            m.feature_excursion_px = m.feature_excursion_px.max(closest_end - margin);
        }
        m.steps = s.step + 1;
        m.duration_s = s.time;
        m.final_flange_error_mm = s.true_error.0 * 1000.0;
        m.final_flange_error_deg = s.true_error.1.to_degrees();
        let desired = self.true_desired_camera_from_target.unwrap_or_else(Pose::identity);
        let (dt, dr) = true_camera_error(&s.camera_from_target, &desired);
        self.last_true_error = Some((dt, dr));
        m.final_true_error_mm = dt * 1000.0;
        m.final_true_error_deg = dr.to_degrees();
        if self.true_tolerances.within(dt, dr) {
            self.within_since.get_or_insert(s.time);
        } else {
            self.within_since = None;
        }
        if let Some(c) = &s.control {
            m.final_control_error_mm = c.translation_error_m * 1000.0;
            m.final_control_error_deg = c.rotation_error_rad.to_degrees();
        }
        if let Some(e) = &s.estimate {
            let (dt, dr) = crate::geometry::pose_distance(&e.camera_from_target, &s.camera_from_target);
            self.sum_sq.0 += (dt * 1000.0).powi(2);
            self.sum_sq.1 += dr.to_degrees().powi(2);
            self.sum_sq.2 += 1;
        }
        m.min_visible_features = m.min_visible_features.min(s.observation.len());
        if let Some(motion) = &s.motion {
            if !motion.held.is_empty() {
                m.steps_with_joint_held += 1;
            }
            if motion.saturation_scale < 1.0 {
                m.steps_saturated += 1;
            }
            if motion.limit_scale < 1.0 {
                m.steps_stopped_at_limit += 1;
            }
            let r = &motion.least_squares_residual;
            let c = &motion.commanded_twist_base;
            let (rv, rw) = (r.fixed_rows::<3>(0).norm(), r.fixed_rows::<3>(3).norm());
            let (cv, cw) = (c.fixed_rows::<3>(0).norm(), c.fixed_rows::<3>(3).norm());
            m.max_residual_linear_mm_s = m.max_residual_linear_mm_s.max(rv * 1000.0);
            m.max_residual_angular_deg_s = m.max_residual_angular_deg_s.max(rw.to_degrees());
            if s.step == 0 {
                m.start_residual_linear_fraction = if cv > 0.0 { rv / cv } else { 0.0 };
                m.start_residual_angular_fraction = if cw > 0.0 { rw / cw } else { 0.0 };
            }
        }
        for (j, c) in s.controller_q.iter().enumerate() {
            let (lo, hi) = (
                self.lower.get(j).copied().unwrap_or(f64::NEG_INFINITY),
                self.upper.get(j).copied().unwrap_or(f64::INFINITY),
            );
            m.max_limit_violation_deg = m.max_limit_violation_deg.max(limit_excess_deg(*c, lo, hi));
        }
        self.times.push(s.elapsed_ns);
    }

    /// A run ended.
    pub fn run_end(&mut self, end: &crate::sim::pbvs::PbvsRunEnd) {
        if let Some(mut m) = self.current.take() {
            m.stop = end.stop.to_string();
            m.converged = end.stop == crate::sim::pbvs::StopReason::Converged;
            m.time_to_true_tolerance_s = self.within_since;
            m.success = self
                .last_true_error
                .is_some_and(|(dt, dr)| self.true_tolerances.within(dt, dr));
            let n = self.sum_sq.2.max(1) as f64;
            m.rms_estimation_error_mm = (self.sum_sq.0 / n).sqrt();
            m.rms_estimation_error_deg = (self.sum_sq.1 / n).sqrt();
            if m.min_visible_features == usize::MAX {
                m.min_visible_features = 0;
            }
            if !m.min_border_margin_px.is_finite() {
                m.min_border_margin_px = 0.0;
            }
            let mut t = self.times.clone();
            t.sort_unstable();
            m.median_step_time_us = t.get(t.len() / 2).map(|x| *x as f64 / 1000.0).unwrap_or(0.0);
            self.runs.push(m);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Estimates without a reprojection error (the EKF's prediction-only frames) count
    /// as estimates but stay out of the mean reprojection error.
    #[test]
    fn estimates_without_reprojection_stay_out_of_its_mean() {
        let pose = Pose::identity();
        let mut acc = ErrorAccumulator::default();
        acc.add(&pose, &pose, Some(2.0), 10);
        acc.add(&pose, &pose, None, 10);
        acc.add(&pose, &pose, Some(4.0), 10);
        let m = acc.finish();
        assert_eq!(m.estimates, 3);
        assert_eq!(m.mean_reprojection_px, 3.0);
        assert_eq!(ErrorAccumulator::default().finish().mean_reprojection_px, 0.0);
    }

    /// RMS and maximum errors per component over estimates of poses that are not the
    /// identity, against values worked out by hand. The poses are built with nalgebra's
    /// own Euler angles (`from_euler_angles(φ, α, ø)` is `Rz(ø)·Ry(α)·Rx(φ)`, the paper's
    /// eq. 1), not with vservo's pose vector; each estimate is its truth with the
    /// components offset by a known amount (mm, degrees). The second frame's roll crosses
    /// ±180° (179° + 3°, read back as −178°): its error is 3°, not −357°. Expected, from
    /// the offsets below: RMS x = √(25/3), y = √3, z = √(100/3) mm, roll = √(14/3),
    /// pitch = √2, yaw = √½ degrees; maxima 4, 2, 8 mm, 3, 2, 1 degrees (the largest x
    /// and z offsets are negative).
    #[test]
    fn rms_and_max_errors_of_poses_that_are_not_the_identity() {
        use nalgebra::{Translation3, UnitQuaternion};
        // [x, y, z] m and [roll ø, pitch α, yaw φ] degrees of each truth, and the offsets
        // of its estimate in mm and degrees
        let frames: [([f64; 3], [f64; 3], [f64; 6]); 3] = [
            (
                [0.12, -0.05, 0.6],
                [40.0, -25.0, 60.0],
                [3.0, -1.0, 0.0, 2.0, -1.0, 0.5],
            ),
            (
                [-0.2, 0.1, 1.1],
                [179.0, 30.0, -120.0],
                [-4.0, 2.0, 6.0, 3.0, 1.0, -0.5],
            ),
            (
                [0.05, 0.3, 0.8],
                [-90.0, 70.0, 150.0],
                [0.0, -2.0, -8.0, -1.0, 2.0, 1.0],
            ),
        ];
        let pose = |t: [f64; 3], rpy_deg: [f64; 3]| {
            let [roll, pitch, yaw] = rpy_deg.map(f64::to_radians);
            Pose::from_parts(
                Translation3::new(t[0], t[1], t[2]),
                UnitQuaternion::from_euler_angles(yaw, pitch, roll),
            )
        };
        let mut acc = ErrorAccumulator::default();
        for (t, rpy, d) in frames {
            let truth = pose(t, rpy);
            let estimate = pose(
                [t[0] + d[0] * 1e-3, t[1] + d[1] * 1e-3, t[2] + d[2] * 1e-3],
                [rpy[0] + d[3], rpy[1] + d[4], rpy[2] + d[5]],
            );
            acc.add(&estimate, &truth, Some(0.5), 10);
        }
        let m = acc.finish();
        let rms = [
            (25.0f64 / 3.0).sqrt(),
            3f64.sqrt(),
            (100.0f64 / 3.0).sqrt(),
            (14.0f64 / 3.0).sqrt(),
            2f64.sqrt(),
            0.5f64.sqrt(),
        ];
        let max = [4.0, 2.0, 8.0, 3.0, 2.0, 1.0];
        let (got_rms, got_max) = (m.rms_error.to_array(), m.max_error.to_array());
        for i in 0..6 {
            assert!(
                (got_rms[i] - rms[i]).abs() < 1e-9,
                "{}: RMS {} against {}",
                COMPONENTS[i],
                got_rms[i],
                rms[i]
            );
            assert!(
                (got_max[i] - max[i]).abs() < 1e-9,
                "{}: max {} against {}",
                COMPONENTS[i],
                got_max[i],
                max[i]
            );
        }
        assert_eq!((m.estimates, m.failures), (3, 0));
    }

    #[test]
    fn failures_are_counted_apart_from_the_estimates() {
        let pose = Pose::identity();
        let mut acc = ErrorAccumulator::default();
        acc.add_failure();
        acc.add(&pose, &pose, Some(1.0), 10);
        acc.add_failure();
        let m = acc.finish();
        assert_eq!((m.estimates, m.failures), (1, 2));
    }

    #[test]
    fn limit_excess_is_the_distance_beyond_either_limit() {
        let (lo, hi) = (-1.0_f64, 2.0_f64);
        assert_eq!(limit_excess_deg(0.5, lo, hi), 0.0);
        assert_eq!(limit_excess_deg(lo, lo, hi), 0.0);
        assert!((limit_excess_deg(-1.5, lo, hi) - 0.5_f64.to_degrees()).abs() < 1e-12);
        assert!((limit_excess_deg(2.25, lo, hi) - 0.25_f64.to_degrees()).abs() < 1e-12);
        // the Catalyst-5T's J1 (±175°) at +10°: well within
        assert_eq!(
            limit_excess_deg(10f64.to_radians(), -175f64.to_radians(), 175f64.to_radians()),
            0.0
        );
    }

    /// The time to true tolerance is the start of the last stretch within the true
    /// tolerances that lasts to the end; success is the last step's true error within
    /// them; the true error is the camera's from its true desired pose.
    #[test]
    fn the_time_to_true_tolerance_is_the_entry_into_the_last_stretch_within() {
        use crate::control::{features::Depth, ControlLaw};
        use crate::sim::pbvs::{PbvsRun, PbvsRunEnd, PbvsRunStart, PbvsStep, PoseSource, StopReason};
        let desired = Pose::translation(0.01, -0.02, 0.5);
        let start = PbvsRunStart {
            index: 0,
            source: PoseSource::Truth,
            run: PbvsRun::named_after_source(PoseSource::Truth, ControlLaw::Paper, Depth::default(), 0, false),
            desired_observation: Default::default(),
            desired_camera_from_target: desired,
            true_desired_camera_from_target: desired,
            desired_base_from_flange: Pose::identity(),
        };
        let run = |offsets_mm: &[f64], tolerance_mm: f64| {
            let mut acc = PbvsAccumulator::new(Vec::new(), Vec::new()).with_true_tolerances(TrueTolerances {
                translation_m: tolerance_mm * 1e-3,
                rotation_rad: 0.1f64.to_radians(),
            });
            acc.run_start(&start);
            for (k, &d) in offsets_mm.iter().enumerate() {
                // the camera d mm along its x axis from its desired pose: the target seen
                // d mm the other way
                let step = PbvsStep {
                    step: k,
                    time: 0.04 * k as f64,
                    camera_from_target: Pose::translation(-d * 1e-3, 0.0, 0.0) * desired,
                    ..Default::default()
                };
                acc.step(&step);
            }
            acc.run_end(&PbvsRunEnd {
                steps: offsets_mm.len(),
                stop: StopReason::MaxSteps,
            });
            acc.runs.pop().unwrap()
        };
        let m = run(&[5.0, 0.5, 2.0, 0.5, 0.2], 1.0);
        assert_eq!(m.time_to_true_tolerance_s, Some(0.04 * 3.0));
        assert!(m.success && !m.converged);
        assert!((m.final_true_error_mm - 0.2).abs() < 1e-9, "{}", m.final_true_error_mm);
        assert!(m.final_true_error_deg.abs() < 1e-9);
        // out again at the end: never stayed, no success
        let m = run(&[0.5, 0.2, 3.0], 1.0);
        assert_eq!((m.time_to_true_tolerance_s, m.success), (None, false));
        // within from the first step
        let m = run(&[0.5, 0.2, 0.1], 1.0);
        assert_eq!(m.time_to_true_tolerance_s, Some(0.0));
        // the tolerance decides: 2 mm takes the first step in
        let m = run(&[1.5, 1.2], 2.0);
        assert_eq!((m.time_to_true_tolerance_s, m.success), (Some(0.0), true));
    }

    /// The table a recording holds does not depend on the wall-clock timings, however wide
    /// the errors' cells (a row wider than its header once broke a column cut by position).
    #[test]
    fn the_table_without_timings_does_not_depend_on_them() {
        let mut acc = ErrorAccumulator::default();
        let off = Pose::from_parts(
            nalgebra::Translation3::new(0.123456, 1.234567, 12.345678),
            nalgebra::UnitQuaternion::from_euler_angles(2.5, 0.1, -2.9),
        );
        acc.add(&off, &Pose::identity(), Some(1.0), 1500);
        let mut m = PoseEstimationMetrics {
            scenario: "s".into(),
            steps: 1,
            estimators: BTreeMap::from([("wide".to_string(), acc.finish())]),
        };
        let before = m.table_with(false);
        assert!(!before.contains("µs") && m.table().contains("time µs"), "{before}");
        m.estimators.get_mut("wide").unwrap().median_time_us = 123456.78;
        assert_eq!(m.table_with(false), before);
        assert_ne!(m.table_with(true), before);
    }
}
