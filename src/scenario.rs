//! The JSON scenario format, with validation errors that name the file and the field.
//!
//! A scenario fixes everything a run depends on: camera, target, pixel noise, frame
//! period, seed, the estimators and their parameters, and one experiment section
//! (`pose_estimation` for the paper's Figures 5–10). The same scenario and seed give
//! the same numbers every time. The format is documented in `docs/scenarios.md`.

use crate::camera::{Camera, ImageNoise};
use crate::estimate::{EstimatorParams, Method};
use crate::geometry::{pose_from_vector, Pose, PoseVector};
use crate::target::Target;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub mod pbvs;

/// A scenario error: the file, the field's path in it, and what was expected. It
/// displays as one line: control characters (a newline in a field name, say) are
/// escaped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {}{}", one_line(file), field_prefix(field), one_line(message))]
pub struct ScenarioError {
    /// The scenario file (or `<input>`).
    pub file: String,
    /// The field's path, e.g. `camera.focal_length` or `estimators[2]`.
    pub field: String,
    /// What is wrong, and what was expected.
    pub message: String,
}

/// A whole scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// A short name, used for the recording's application id and default file name.
    pub name: String,
    /// What the scenario shows (free text).
    #[serde(default)]
    pub description: String,
    /// Seed of the random number generator (pixel noise).
    #[serde(default)]
    pub seed: u64,
    /// Time between camera frames (s).
    #[serde(default = "default_period")]
    pub period: f64,
    /// The camera (default: the paper's).
    #[serde(default)]
    pub camera: Camera,
    /// The target (default: the paper's 0.1 m cube).
    #[serde(default)]
    pub target: TargetSpec,
    /// Image noise: Gaussian `sigma` (pixels) and outliers (`outlier_fraction`,
    /// `outlier_offset_px`).
    #[serde(default)]
    pub noise: ImageNoise,
    /// The estimators to run, by name (`posit`, `posit-centroid`, `epnp`, `epnp-gn`, `ekf`).
    pub estimators: Vec<Method>,
    /// Their parameters (defaults: the paper's).
    #[serde(default)]
    pub estimator_params: EstimatorParams,
    /// The pose-estimation experiment (Figures 5–10).
    #[serde(default)]
    pub pose_estimation: Option<PoseEstimationSpec>,
    /// The closed PBVS loop (Figures 11–16): one run per estimator in `estimators`.
    #[serde(default)]
    pub pbvs: Option<PbvsSpec>,
}

/// A pose in a scenario file: translation (m) and roll–pitch–yaw (degrees, eq. 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    /// Translation (m).
    pub xyz: [f64; 3],
    /// Roll ø, pitch α, yaw φ (degrees): R = Rz(ø)·Ry(α)·Rx(φ).
    #[serde(default)]
    pub rpy_deg: [f64; 3],
}

impl PoseSpec {
    /// The pose it describes.
    pub fn pose(&self) -> Pose {
        pose_from_vector(&PoseVector::new(
            self.xyz[0],
            self.xyz[1],
            self.xyz[2],
            self.rpy_deg[0].to_radians(),
            self.rpy_deg[1].to_radians(),
            self.rpy_deg[2].to_radians(),
        ))
    }

    /// Check that every number is finite; `field` names it in the error.
    pub fn check(&self, field: &str, file: &str) -> Result<(), ScenarioError> {
        for (i, x) in self.xyz.iter().chain(self.rpy_deg.iter()).enumerate() {
            if !x.is_finite() {
                let name = if i < 3 {
                    format!("{field}.xyz[{i}]")
                } else {
                    format!("{field}.rpy_deg[{}]", i - 3)
                };
                return Err(ScenarioError {
                    file: file.into(),
                    field: name,
                    message: format!("expected a finite number, got {x}"),
                });
            }
        }
        Ok(())
    }
}

/// The robot carrying the camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// `catalyst5t` (the DH table and limits of `docs/design.md`), `free-flyer` (executes any
    /// twist) or `dh` (your own table in `links`, limits in DH angles).
    pub model: RobotKind,
    /// With `dh`: the standard DH table (α, θ offset in degrees; a, d in metres).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub links: Vec<DhLinkSpec>,
    /// Lower joint limits (degrees; controller angles for the Catalyst-5T).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower_deg: Option<Vec<f64>>,
    /// Upper joint limits (degrees).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper_deg: Option<Vec<f64>>,
    /// Maximum joint speeds (degrees per second).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_speed_deg_s: Option<Vec<f64>>,
}

/// The kinds of robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RobotKind {
    /// The CRS Catalyst-5T of `docs/design.md`.
    Catalyst5t,
    /// A free-flying camera carrier.
    FreeFlyer,
    /// A standard-DH arm given in the scenario.
    Dh,
}

/// One row of a DH table in a scenario (angles in degrees).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhLinkSpec {
    /// Link twist α (degrees).
    pub alpha_deg: f64,
    /// Link length a (m).
    pub a: f64,
    /// Link offset d (m).
    pub d: f64,
    /// Joint angle offset (degrees).
    #[serde(default)]
    pub theta_offset_deg: f64,
}

/// A robot configuration: joint angles (arms) or a flange pose (free flyer).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigurationSpec {
    /// DH joint angles (degrees).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_deg: Option<Vec<f64>>,
    /// The controller's joint angles (degrees), in which the limits are given: for the
    /// Catalyst-5T the CRS angles (CRS3 = θ2 + θ3, CRS4 = θ2 + θ3 + θ4); for a `dh` arm
    /// the DH angles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_crs_deg: Option<Vec<f64>>,
    /// The flange pose in the base frame (free flyer).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flange: Option<PoseSpec>,
    /// A seeded random configuration within ±`spread_deg` per joint of the desired one,
    /// within limits, with the whole target in view (arms only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub random_spread_deg: Option<f64>,
    /// Desired configuration only: the number of desired images averaged (pixel by
    /// pixel) before the desired pose is estimated (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<usize>,
}

/// The closed-loop PBVS experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PbvsSpec {
    /// The robot.
    pub robot: RobotSpec,
    /// The camera on the flange, `flange_from_camera` (default: that of `docs/design.md`, 0.05 m along z).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mount: Option<PoseSpec>,
    /// The target in the base frame, `base_from_target`.
    pub target_pose: PoseSpec,
    /// Where the desired image is taken.
    pub desired: ConfigurationSpec,
    /// Where the servo starts.
    pub start: ConfigurationSpec,
    /// The control law: `paper` (eq. 24–28), `c*Mc`, `cMo`, `ibvs` (`ibvs-desired`,
    /// `ibvs-mean`) or `2.5d`.
    #[serde(default = "default_law")]
    pub law: String,
    /// IBVS: where the interaction matrix is evaluated, `current` (default), `desired`
    /// or `mean` (with `"law": "ibvs"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interaction: Option<crate::control::features::Interaction>,
    /// IBVS: the depths of the interaction matrix, `estimated` (default, from the pose in
    /// the loop) or `true`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<crate::control::features::Depth>,
    /// Whole frames between an image and the command computed from it (default 0).
    #[serde(default, skip_serializing_if = "is_zero_usize")]
    pub latency_frames: usize,
    /// The EKF takes the camera's commanded motion as the control input of its
    /// prediction (default false: constant velocity, the paper's eq. 16).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub control_input: bool,
    /// The runs, when they differ by more than the estimator: each may set its own
    /// `estimator` (or `truth`), `law`, `interaction`, `depth`, `latency_frames`,
    /// `control_input` and `name`; unset, the section's. Empty (default): one run per
    /// estimator (and `truth` with `include_truth`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub runs: Vec<RunSpec>,
    /// λ: `{"constant": 2.0}` or `{"adaptive": {"zero": …, "infinity": …, "slope_at_zero": …}}`.
    #[serde(default)]
    pub gain: crate::control::Gain,
    /// The damped-least-squares solve (`damping` μ², `limit_tolerance`).
    #[serde(default)]
    pub solver: crate::control::JointRateSolver,
    /// Stop when the control error is below both (m, degrees).
    #[serde(default)]
    pub tolerances: TolerancesSpec,
    /// What counts as success: the true pose at the stop within these of the true desired
    /// pose (m, degrees; each defaults to the pose tolerance of `tolerances`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub true_tolerances: Option<TrueTolerancesSpec>,
    /// Stop after this many steps at the most.
    #[serde(default = "default_max_steps")]
    pub max_steps: usize,
    /// Also run with the true pose in the loop (the reference run `truth`).
    #[serde(default)]
    pub include_truth: bool,
}

/// One run of a PBVS experiment with `runs`: what differs from the section.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    /// The run's name in the recording and the metrics (default: from its law and
    /// estimator).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The estimator in the loop, one of the scenario's `estimators`, or `truth`
    /// (default: the scenario's estimator when it lists one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimator: Option<String>,
    /// The law (default: the section's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub law: Option<String>,
    /// IBVS interaction (default: the section's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interaction: Option<crate::control::features::Interaction>,
    /// IBVS depths (default: the section's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<crate::control::features::Depth>,
    /// Latency in frames (default: the section's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latency_frames: Option<usize>,
    /// The EKF's control input (default: the section's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_input: Option<bool>,
}

fn is_zero_usize(x: &usize) -> bool {
    *x == 0
}

impl PbvsSpec {
    /// A section with these four and every other field at its default (the paper's
    /// law, λ = 2, 1 mm / 0.1° on 3 frames, 500 steps, no truth run).
    pub fn new(robot: RobotSpec, target_pose: PoseSpec, desired: ConfigurationSpec, start: ConfigurationSpec) -> Self {
        PbvsSpec {
            robot,
            mount: None,
            target_pose,
            desired,
            start,
            law: default_law(),
            interaction: None,
            depth: None,
            latency_frames: 0,
            control_input: false,
            runs: Vec::new(),
            gain: Default::default(),
            solver: Default::default(),
            tolerances: TolerancesSpec::default(),
            true_tolerances: None,
            max_steps: default_max_steps(),
            include_truth: false,
        }
    }
}

fn default_law() -> String {
    "paper".into()
}

fn default_max_steps() -> usize {
    500
}

/// Stopping tolerances in scenario units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TolerancesSpec {
    /// Translation (m).
    pub translation_m: f64,
    /// Rotation (degrees).
    pub rotation_deg: f64,
    /// Converged means within both tolerances on this many consecutive frames (default 3).
    pub consecutive_frames: usize,
}

impl Default for TolerancesSpec {
    fn default() -> Self {
        TolerancesSpec {
            translation_m: 1e-3,
            rotation_deg: 0.1,
            consecutive_frames: crate::control::DEFAULT_CONSECUTIVE_FRAMES,
        }
    }
}

/// The true tolerances in scenario units: how close to the true desired pose the camera
/// must end for a run to count as a success, whatever its law's own stop test said.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrueTolerancesSpec {
    /// Translation (m; default: `tolerances.translation_m`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation_m: Option<f64>,
    /// Rotation (degrees; default: `tolerances.rotation_deg`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_deg: Option<f64>,
}

fn default_period() -> f64 {
    0.04
}

/// The target: a cube of a given side, or a list of points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    /// Side of a cube centred on the target frame (m); its 8 corners are the features.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cube_side: Option<f64>,
    /// Feature points in the target frame (m), instead of a cube.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub points: Option<Vec<[f64; 3]>>,
    /// Edges to draw between points (indices), with `points`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub edges: Vec<[usize; 2]>,
}

impl Default for TargetSpec {
    fn default() -> Self {
        TargetSpec {
            cube_side: Some(0.1),
            points: None,
            edges: Vec::new(),
        }
    }
}

impl TargetSpec {
    /// The target it describes (validated scenarios only).
    pub fn target(&self) -> Target {
        match (&self.points, self.cube_side) {
            (Some(points), _) => Target {
                points: points.clone(),
                edges: self.edges.clone(),
            },
            (None, Some(side)) => Target::cube(side),
            (None, None) => Target::default(),
        }
    }
}

/// The pose-estimation experiment: the camera moves along a path relative to the target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseEstimationSpec {
    /// Length of the run (s); the run has `round(duration / period) + 1` frames.
    pub duration: f64,
    /// The camera's path relative to the target.
    pub path: SinusoidPath,
}

/// A smooth 6-DOF path of the relative pose `camera_from_target`, component by component:
/// `w_i(t) = mean_i + amplitude_i · sin(2π·t / period_i + phase_i)` for
/// `w = [X, Y, Z, roll, pitch, yaw]`. Translations in metres, angles in degrees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SinusoidPath {
    /// Mean X, Y, Z of the target in the camera frame (m).
    pub mean_xyz: [f64; 3],
    /// Mean roll, pitch, yaw (degrees, eq. 1 convention).
    pub mean_rpy_deg: [f64; 3],
    /// Amplitudes of X, Y, Z (m).
    pub amplitude_xyz: [f64; 3],
    /// Amplitudes of roll, pitch, yaw (degrees).
    pub amplitude_rpy_deg: [f64; 3],
    /// Period of each of the six components (s).
    pub period_s: [f64; 6],
    /// Phase of each of the six components (degrees).
    pub phase_deg: [f64; 6],
}

impl SinusoidPath {
    /// The pose vector at time `t` (m, rad).
    pub fn pose_vector(&self, t: f64) -> PoseVector {
        let mut w = PoseVector::zeros();
        for i in 0..6 {
            let (mean, amp) = if i < 3 {
                (self.mean_xyz[i], self.amplitude_xyz[i])
            } else {
                (
                    self.mean_rpy_deg[i - 3].to_radians(),
                    self.amplitude_rpy_deg[i - 3].to_radians(),
                )
            };
            let phase = std::f64::consts::TAU * t / self.period_s[i] + self.phase_deg[i].to_radians();
            w[i] = mean + amp * phase.sin();
        }
        w
    }

    /// `camera_from_target` at time `t`.
    pub fn camera_from_target(&self, t: f64) -> Pose {
        pose_from_vector(&self.pose_vector(t))
    }
}

/// The most frames a run may have (keeps memory and files bounded).
pub const MAX_STEPS: usize = 1_000_000;

/// The longest scenario name (characters).
pub const MAX_NAME_CHARS: usize = 200;

/// The longest time between frames (s).
pub const MAX_PERIOD: f64 = 60.0;

/// The most target points.
pub const MAX_TARGET_POINTS: usize = 10_000;

/// The most target edges.
pub const MAX_TARGET_EDGES: usize = 100_000;

/// The largest target coordinate or cube side (m).
pub const MAX_TARGET_COORDINATE: f64 = 1000.0;

/// The largest pixel noise or outlier displacement (pixels).
pub const MAX_PIXELS: f64 = 1e6;

/// Two target points closer than this (m) count as one.
pub const DISTINCT_POINTS: f64 = 1e-9;

/// The number of distinct points (closer than [`DISTINCT_POINTS`] counts as one).
pub fn distinct_points(points: &[[f64; 3]]) -> usize {
    let mut sorted: Vec<[f64; 3]> = points.to_vec();
    sorted.sort_by(|a, b| a[0].total_cmp(&b[0]));
    let mut kept: Vec<[f64; 3]> = Vec::new();
    for p in sorted {
        // points equal within the tolerance have x within it: look back only that far
        let dup = kept
            .iter()
            .rev()
            .take_while(|q| p[0] - q[0] <= DISTINCT_POINTS)
            .any(|q| (0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f64>().sqrt() <= DISTINCT_POINTS);
        if !dup {
            kept.push(p);
        }
    }
    kept.len()
}

/// The shape of a set of points: their spreads (√eigenvalues of the covariance, largest
/// first) tell a 3-D cloud from a plane or a line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointSpread {
    /// A 3-D spread: every estimator but IPPE can use it.
    Spatial,
    /// (Nearly) in one plane: POSIT refuses it; EPnP, SQPnP and IPPE handle it.
    Planar,
    /// (Nearly) on one line: no estimator can recover a pose.
    Collinear,
}

/// Classify points as [`PointSpread`]; `ratio` is the smallest spread relative to the
/// largest that still counts (EPnP's 1e-5).
pub fn point_spread(points: &[[f64; 3]], ratio: f64) -> PointSpread {
    let n = points.len().max(1) as f64;
    let c = points
        .iter()
        .fold(nalgebra::Vector3::zeros(), |s, p| s + nalgebra::Vector3::from(*p))
        / n;
    let mut cov = nalgebra::Matrix3::zeros();
    for p in points {
        let d = nalgebra::Vector3::from(*p) - c;
        cov += d * d.transpose();
    }
    let mut e: Vec<f64> = cov.symmetric_eigenvalues().iter().map(|v| v.max(0.0).sqrt()).collect();
    e.sort_by(|a, b| b.total_cmp(a));
    if !(e[0] > 0.0) || e[1] <= ratio * e[0] {
        PointSpread::Collinear
    } else if e[2] <= ratio * e[0] {
        PointSpread::Planar
    } else {
        PointSpread::Spatial
    }
}

/// The edit distance (Levenshtein, by characters) between two words.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = if ca == *cb { prev } else { 1 + prev.min(cur).min(row[j]) };
            prev = cur;
        }
    }
    row[b.len()]
}

/// The known name nearest to `word`, when it is close enough to be a likely typo (an
/// edit distance of at most a third of the longer name, at least 1; case ignored).
pub fn nearest_name<'a>(word: &str, known: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let lower = word.to_lowercase();
    known
        .into_iter()
        .map(|k| (edit_distance(&lower, &k.to_lowercase()), k))
        .filter(|(d, k)| *d <= (word.chars().count().max(k.chars().count()) / 3).max(1))
        .min_by_key(|(d, _)| *d)
        .map(|(_, k)| k)
}

/// `text` on one line: control characters (newlines, tabs, escapes) written as Rust
/// escapes (`\n`), everything else unchanged.
///
/// ```
/// assert_eq!(vservo::scenario::one_line("a\nb"), "a\\nb");
/// ```
pub fn one_line(text: &str) -> String {
    if !text.chars().any(char::is_control) {
        return text.to_string();
    }
    text.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

/// `"FIELD: "`, or nothing for an error about the whole file.
fn field_prefix(field: &str) -> String {
    if field.is_empty() {
        String::new()
    } else {
        format!("{}: ", one_line(field))
    }
}

/// Rewrite serde's "unknown field `x`, expected one of `a`, `b`…" (and "unknown
/// variant …") into "unknown field `x`; did you mean `a`?" when a known name is close,
/// keeping serde_json's position (" at line L column C"). Other messages are unchanged.
pub fn suggest_known_name(message: &str) -> String {
    for kind in ["unknown field `", "unknown variant `"] {
        let Some(start) = message.find(kind) else {
            continue;
        };
        let rest = &message[start + kind.len()..];
        // serde_json's position, if any, ends the message; the user's word (which may
        // hold backticks) ends at the last "`, expected" or "`, there are no" before it
        let (rest, position) = match rest.rfind(" at line ") {
            Some(i) => (&rest[..i], &rest[i..]),
            None => (rest, ""),
        };
        let Some(end) = rest.rfind("`, expected ").or_else(|| rest.rfind("`, there are no ")) else {
            continue;
        };
        let word = &rest[..end];
        let expected = &rest[end + 1..];
        let known: Vec<&str> = expected.split('`').skip(1).step_by(2).collect();
        let what = kind.trim_end_matches(" `");
        let prefix = &message[..start];
        return match nearest_name(word, known.iter().copied()) {
            Some(best) => format!("{prefix}{what} `{word}`; did you mean `{best}`?{position}"),
            None if known.is_empty() => message.to_string(),
            None => format!(
                "{prefix}{what} `{word}`; expected one of {}{position}",
                known.iter().map(|k| format!("`{k}`")).collect::<Vec<_>>().join(", ")
            ),
        };
    }
    message.to_string()
}

impl Scenario {
    /// Read, parse and validate a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: file.clone(),
            field: String::new(),
            message: format!("cannot read: {e}"),
        })?;
        Scenario::from_json(&text, &file)
    }

    /// Parse and validate a scenario from JSON text; `file` names it in errors.
    pub fn from_json(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let scenario: Scenario = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            // serde_json appends " at line L column C": keep it, it helps
            let message = suggest_known_name(&inner.to_string());
            ScenarioError {
                file: file.to_string(),
                field: if path == "." || path.is_empty() {
                    "(top level)".into()
                } else {
                    path
                },
                message,
            }
        })?;
        scenario.validate(file)?;
        Ok(scenario)
    }

    /// The target described by the scenario.
    pub fn target(&self) -> Target {
        self.target.target()
    }

    /// Check ranges and consistency; the first problem found is returned.
    pub fn validate(&self, file: &str) -> Result<(), ScenarioError> {
        let err = |field: &str, message: String| ScenarioError {
            file: file.to_string(),
            field: field.to_string(),
            message,
        };
        let positive = |field: &str, x: f64| -> Result<(), ScenarioError> {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(err(field, format!("expected a positive number, got {x}")))
            }
        };
        let finite = |field: String, x: f64| -> Result<(), ScenarioError> {
            if x.is_finite() {
                Ok(())
            } else {
                Err(err(&field, format!("expected a finite number, got {x}")))
            }
        };
        if self.name.trim().is_empty() {
            return Err(err("name", "expected a non-empty name".into()));
        }
        // the name becomes a file name (`vservo report`) and the recording's name
        if self.name.chars().count() > MAX_NAME_CHARS
            || self.name.chars().any(|c| c.is_control() || c == '/' || c == '\\')
            || self.name == "."
            || self.name == ".."
        {
            return Err(err(
                "name",
                format!(
                    "expected a name of at most {MAX_NAME_CHARS} characters without `/`, `\\` or control characters, usable as a file name, got {:?}",
                    self.name
                ),
            ));
        }
        positive("period", self.period)?;
        if self.period > MAX_PERIOD {
            return Err(err(
                "period",
                format!("expected at most {MAX_PERIOD} s between frames, got {}", self.period),
            ));
        }
        let cam = &self.camera;
        positive("camera.focal_length", cam.focal_length)?;
        positive("camera.pixel_pitch[0]", cam.pixel_pitch[0])?;
        positive("camera.pixel_pitch[1]", cam.pixel_pitch[1])?;
        for (i, &r) in cam.resolution.iter().enumerate() {
            if r == 0 || r > 100_000 {
                return Err(err(
                    &format!("camera.resolution[{i}]"),
                    format!("expected 1 to 100000 pixels, got {r}"),
                ));
            }
        }
        for i in 0..2 {
            let c = cam.principal_point[i];
            if !(c.is_finite() && c >= 0.0 && c <= cam.resolution[i] as f64) {
                return Err(err(
                    &format!("camera.principal_point[{i}]"),
                    format!(
                        "expected a point inside the image (0 to {}), got {c}",
                        cam.resolution[i]
                    ),
                ));
            }
        }
        let k = cam.intrinsics();
        for (i, f) in [k.fx, k.fy].into_iter().enumerate() {
            if !(f.is_finite() && (1.0..=1e7).contains(&f)) {
                return Err(err(
                    "camera.focal_length",
                    format!(
                        "focal_length / pixel_pitch[{i}] = {f} pixels; expected 1 to 1e7 pixels (e.g. 0.006 m / 1e-5 m = 600)"
                    ),
                ));
            }
        }
        // target
        match (&self.target.points, self.target.cube_side) {
            (Some(_), Some(_)) => {
                return Err(err("target", "give either `cube_side` or `points`, not both".into()));
            }
            (None, Some(side)) => {
                positive("target.cube_side", side)?;
                if side > MAX_TARGET_COORDINATE {
                    return Err(err(
                        "target.cube_side",
                        format!("expected at most {MAX_TARGET_COORDINATE} m, got {side}"),
                    ));
                }
            }
            (Some(points), None) => {
                if points.len() < 4 || points.len() > MAX_TARGET_POINTS {
                    return Err(err(
                        "target.points",
                        format!("expected 4 to {MAX_TARGET_POINTS} points, got {}", points.len()),
                    ));
                }
                for (i, p) in points.iter().enumerate() {
                    for (j, x) in p.iter().enumerate() {
                        finite(format!("target.points[{i}][{j}]"), *x)?;
                        if x.abs() > MAX_TARGET_COORDINATE {
                            return Err(err(
                                &format!("target.points[{i}][{j}]"),
                                format!("expected a coordinate within ±{MAX_TARGET_COORDINATE} m, got {x}"),
                            ));
                        }
                    }
                }
                let distinct = distinct_points(points);
                if distinct < 4 {
                    return Err(err(
                        "target.points",
                        format!(
                            "expected at least 4 distinct points, got {distinct} (of {} given): no estimator can use fewer",
                            points.len()
                        ),
                    ));
                }
                if self.target.edges.len() > MAX_TARGET_EDGES {
                    return Err(err(
                        "target.edges",
                        format!(
                            "expected at most {MAX_TARGET_EDGES} edges, got {}",
                            self.target.edges.len()
                        ),
                    ));
                }
                for (i, e) in self.target.edges.iter().enumerate() {
                    for (j, &idx) in e.iter().enumerate() {
                        if idx >= points.len() {
                            return Err(err(
                                &format!("target.edges[{i}][{j}]"),
                                format!("expected a point index below {}, got {idx}", points.len()),
                            ));
                        }
                    }
                }
            }
            (None, None) => return Err(err("target", "expected `cube_side` or `points`".into())),
        }
        if self.target.points.is_none() && !self.target.edges.is_empty() {
            return Err(err("target.edges", "edges are given with `points` only".into()));
        }
        if !(self.noise.sigma.is_finite() && self.noise.sigma >= 0.0 && self.noise.sigma <= MAX_PIXELS) {
            return Err(err(
                "noise.sigma",
                format!(
                    "expected a non-negative number of pixels (at most {MAX_PIXELS}), got {}",
                    self.noise.sigma
                ),
            ));
        }
        let f = self.noise.outlier_fraction;
        if !(f.is_finite() && (0.0..=1.0).contains(&f)) {
            return Err(err(
                "noise.outlier_fraction",
                format!("expected a fraction from 0 to 1, got {f}"),
            ));
        }
        let o = self.noise.outlier_offset_px;
        if !(o.is_finite() && (0.0..=MAX_PIXELS).contains(&o)) {
            return Err(err(
                "noise.outlier_offset_px",
                format!("expected a non-negative number of pixels (at most {MAX_PIXELS}), got {o}"),
            ));
        }
        if self.estimators.is_empty() {
            return Err(err("estimators", "expected at least one estimator".into()));
        }
        for (i, m) in self.estimators.iter().enumerate() {
            if self.estimators[..i].contains(m) {
                return Err(err(&format!("estimators[{i}]"), format!("`{m}` is listed twice")));
            }
        }
        self.estimator_params
            .validate()
            .map_err(|(field, message)| err(&format!("estimator_params.{field}"), message))?;

        let experiments = [self.pose_estimation.is_some(), self.pbvs.is_some()];
        if experiments.iter().filter(|x| **x).count() != 1 {
            return Err(err(
                "(top level)",
                "expected exactly one experiment section: `pose_estimation` or `pbvs`".into(),
            ));
        }
        if let Some(spec) = &self.pbvs {
            pbvs::validate(self, spec, file)?;
        }
        if let Some(pe) = &self.pose_estimation {
            positive("pose_estimation.duration", pe.duration)?;
            let steps = pe.duration / self.period;
            if steps > MAX_STEPS as f64 {
                return Err(err(
                    "pose_estimation.duration",
                    format!("gives {steps:.0} frames, more than {MAX_STEPS}"),
                ));
            }
            let path = &pe.path;
            for i in 0..3 {
                finite(format!("pose_estimation.path.mean_xyz[{i}]"), path.mean_xyz[i])?;
                finite(format!("pose_estimation.path.mean_rpy_deg[{i}]"), path.mean_rpy_deg[i])?;
                finite(
                    format!("pose_estimation.path.amplitude_xyz[{i}]"),
                    path.amplitude_xyz[i],
                )?;
                finite(
                    format!("pose_estimation.path.amplitude_rpy_deg[{i}]"),
                    path.amplitude_rpy_deg[i],
                )?;
            }
            for i in 0..6 {
                positive(&format!("pose_estimation.path.period_s[{i}]"), path.period_s[i])?;
                finite(format!("pose_estimation.path.phase_deg[{i}]"), path.phase_deg[i])?;
            }
            // the target must stay in front of the camera along the whole path
            let radius = self.target().radius();
            let n = (pe.duration / self.period).round() as usize;
            for k in 0..=n {
                let t = k as f64 * self.period;
                let z = path.pose_vector(t)[2];
                if z <= radius {
                    return Err(err(
                        "pose_estimation.path",
                        format!("at t = {t:.2} s the target centre is {z:.3} m in front of the camera, closer than its radius {radius:.3} m"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// What a valid scenario will do that the user may not expect: degenerate target
    /// geometry that some estimators refuse (they fail on every frame, counted in the
    /// metrics). Not errors: such runs are worth recording. One line each.
    pub fn warnings(&self) -> Vec<String> {
        use crate::estimate::ekf::EkfInit;
        let mut out = Vec::new();
        let target = self.target();
        let posit: Vec<&str> = self
            .estimators
            .iter()
            .filter(|m| {
                matches!(m, Method::Posit | Method::PositCentroid)
                    || (**m == Method::Ekf && self.estimator_params.ekf.init == EkfInit::Posit)
            })
            .map(|m| m.as_str())
            .collect();
        match point_spread(&target.points, 1e-5) {
            PointSpread::Collinear => out.push(
                "target.points: the points are (nearly) collinear: no estimator can recover a pose from them".into(),
            ),
            PointSpread::Planar if !posit.is_empty() => out.push(format!(
                "target.points: the points are coplanar: {} will refuse every frame (POSIT needs non-coplanar points); EPnP, SQPnP and IPPE handle planar targets",
                posit.join(", ")
            )),
            PointSpread::Spatial if self.estimators.contains(&Method::Ippe) => out.push(
                "target.points: the points are not coplanar: ippe will refuse every frame (IPPE is for planar targets)".into(),
            ),
            _ => {}
        }
        if self.noise.outlier_fraction > 0.0 && self.noise.outlier_offset_px == 0.0 {
            out.push("noise.outlier_offset_px is 0: outliers are not displaced".into());
        }
        out
    }

    /// Number of frames of the pose-estimation experiment.
    pub fn pose_estimation_steps(&self) -> usize {
        self.pose_estimation
            .as_ref()
            .map(|pe| (pe.duration / self.period).round() as usize + 1)
            .unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"{
        "name": "t", "estimators": ["posit", "epnp"],
        "pose_estimation": {"duration": 1.0, "path": {
            "mean_xyz": [0, 0, 0.5], "mean_rpy_deg": [0, 0, 0],
            "amplitude_xyz": [0.05, 0.05, 0.1], "amplitude_rpy_deg": [10, 10, 10],
            "period_s": [4, 5, 6, 7, 8, 9], "phase_deg": [0, 0, 0, 0, 0, 0]}}
    }"#;

    #[test]
    fn minimal_scenario_parses_with_paper_defaults() {
        let s = Scenario::from_json(MINIMAL, "m.json").unwrap();
        assert_eq!(s.camera, Camera::default());
        assert_eq!(s.target().points.len(), 8);
        assert_eq!(s.period, 0.04);
        assert_eq!(s.pose_estimation_steps(), 26);
        assert_eq!(s.estimator_params.ekf.r, 1000.0);
    }

    #[test]
    fn errors_name_the_file_and_field() {
        let bad = MINIMAL.replace(
            "\"estimators\": [\"posit\", \"epnp\"]",
            "\"estimators\": [\"posit\", \"sqpnpp\"]",
        );
        let e = Scenario::from_json(&bad, "m.json").unwrap_err();
        assert_eq!(e.file, "m.json");
        assert_eq!(e.field, "estimators[1]");
        assert!(e.message.contains("sqpnpp"), "{e}");

        let bad = MINIMAL.replace(
            "\"name\": \"t\",",
            "\"name\": \"t\", \"camera\": {\"focal_length\": -1},",
        );
        let e = Scenario::from_json(&bad, "m.json").unwrap_err();
        assert_eq!(e.field, "camera.focal_length", "{e}");

        let bad = MINIMAL.replace("\"period_s\": [4, 5,", "\"period_s\": [4, 0,");
        let e = Scenario::from_json(&bad, "m.json").unwrap_err();
        assert_eq!(e.field, "pose_estimation.path.period_s[1]", "{e}");

        let bad = MINIMAL.replace("\"name\": \"t\",", "\"name\": \"t\", \"seeed\": 3,");
        let e = Scenario::from_json(&bad, "m.json").unwrap_err();
        assert!(e.message.contains("unknown field `seeed`"), "{e}");

        let bad = MINIMAL.replace("[0, 0, 0.5]", "[0, 0, 0.05]");
        let e = Scenario::from_json(&bad, "m.json").unwrap_err();
        assert_eq!(e.field, "pose_estimation.path", "{e}");

        let e = Scenario::from_json("{", "m.json").unwrap_err();
        assert!(e.message.contains("EOF"), "{e}");
    }

    #[test]
    fn unknown_names_get_the_nearest_known_one() {
        let bad = MINIMAL.replace("\"name\": \"t\",", "\"name\": \"t\", \"seeed\": 3,");
        let e = Scenario::from_json(&bad, "m.json").unwrap_err();
        assert!(
            e.message
                .starts_with("unknown field `seeed`; did you mean `seed`? at line"),
            "{e}"
        );
        let bad = MINIMAL.replace(
            "\"name\": \"t\",",
            "\"name\": \"t\", \"camera\": {\"resolutoin\": [1, 1]},",
        );
        let e = Scenario::from_json(&bad, "m.json").unwrap_err();
        assert!(e.message.contains("did you mean `resolution`?"), "{e}");
        assert_eq!(e.field, "camera.resolutoin", "{e}");
        let bad = MINIMAL.replace("[\"posit\", \"epnp\"]", "[\"POSIT\", \"epnp\"]");
        let e = Scenario::from_json(&bad, "m.json").unwrap_err();
        assert!(
            e.message.contains("unknown variant `POSIT`; did you mean `posit`?"),
            "{e}"
        );
        // nothing close: the list of known names
        let bad = MINIMAL.replace("\"name\": \"t\",", "\"name\": \"t\", \"zzzzzzzz\": 3,");
        let e = Scenario::from_json(&bad, "m.json").unwrap_err();
        assert!(e.message.contains("expected one of `name`, `description`"), "{e}");
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(nearest_name("epnpgn", ["posit", "epnp", "epnp-gn"]), Some("epnp-gn"));
        assert_eq!(suggest_known_name("invalid type: string"), "invalid type: string");
    }

    #[test]
    fn every_range_is_checked() {
        let field_of = |from: &str, to: &str| {
            let bad = MINIMAL.replace(from, to);
            assert_ne!(bad, MINIMAL, "{from}");
            Scenario::from_json(&bad, "m.json").unwrap_err().field
        };
        let with = |extra: &str| field_of("\"name\": \"t\",", &format!("\"name\": \"t\", {extra},"));
        assert_eq!(with("\"period\": 0"), "period");
        assert_eq!(with("\"period\": 1000"), "period");
        assert_eq!(with("\"camera\": {\"resolution\": [0, 10]}"), "camera.resolution[0]");
        assert_eq!(
            with("\"camera\": {\"principal_point\": [640, 2000]}"),
            "camera.principal_point[1]"
        );
        assert_eq!(
            with("\"camera\": {\"pixel_pitch\": [1e-5, 0]}"),
            "camera.pixel_pitch[1]"
        );
        assert_eq!(with("\"camera\": {\"focal_length\": 1e-9}"), "camera.focal_length");
        assert_eq!(with("\"noise\": {\"sigma\": -1}"), "noise.sigma");
        assert_eq!(
            with("\"noise\": {\"sigma\": 1, \"outlier_fraction\": 2}"),
            "noise.outlier_fraction"
        );
        assert_eq!(
            with("\"noise\": {\"sigma\": 1, \"outlier_fraction\": 0.1, \"outlier_offset_px\": -5}"),
            "noise.outlier_offset_px"
        );
        assert_eq!(with("\"target\": {\"cube_side\": 0}"), "target.cube_side");
        assert_eq!(
            with("\"target\": {\"points\": [[0,0,0],[0,0,0],[0.1,0,0],[0,0.1,0],[0.1,0,0]]}"),
            "target.points"
        );
        assert_eq!(
            with("\"target\": {\"points\": [[0,0,0],[1e9,0,0],[0.1,0,0],[0,0.1,0]]}"),
            "target.points[1][0]"
        );
        assert_eq!(
            with("\"target\": {\"points\": [[0,0,0],[0.1,0,0],[0,0.1,0],[0,0,0.1]], \"edges\": [[0, 4]]}"),
            "target.edges[0][1]"
        );
        assert_eq!(field_of("\"name\": \"t\"", "\"name\": \"../x\""), "name");
        assert_eq!(
            with("\"estimator_params\": {\"lm\": {\"tolerance\": 0}}"),
            "estimator_params.lm.tolerance"
        );
        assert_eq!(
            with("\"estimator_params\": {\"ransac\": {\"confidence\": 1.0}}"),
            "estimator_params.ransac.confidence"
        );
        assert_eq!(
            with("\"estimator_params\": {\"ransac\": {\"threshold_px\": -1}}"),
            "estimator_params.ransac.threshold_px"
        );
        assert_eq!(
            with("\"estimator_params\": {\"ransac\": {\"max_iterations\": 0}}"),
            "estimator_params.ransac.max_iterations"
        );
        assert_eq!(
            with("\"estimator_params\": {\"sqpnp\": {\"refine\": \"gn\"}}"),
            "estimator_params.sqpnp.refine"
        );
        assert_eq!(
            with("\"estimator_params\": {\"epnp\": {\"gn_tolerance\": 0}}"),
            "estimator_params.epnp.gn_tolerance"
        );
        assert_eq!(
            with("\"estimator_params\": {\"ekf\": {\"r\": 0}}"),
            "estimator_params.ekf.r"
        );
        assert_eq!(
            field_of("\"duration\": 1.0", "\"duration\": 1e9"),
            "pose_estimation.duration"
        );
        assert_eq!(
            field_of("[\"posit\", \"epnp\"]", "[\"epnp\", \"epnp\"]"),
            "estimators[1]"
        );
        assert_eq!(field_of("[\"posit\", \"epnp\"]", "[]"), "estimators");
        // JSON has no NaN; a number out of range is a parse error naming the field
        assert_eq!(
            field_of("\"duration\": 1.0", "\"duration\": 1e999"),
            "pose_estimation.duration"
        );
    }

    #[test]
    fn degenerate_targets_are_warnings_not_errors() {
        let planar = MINIMAL.replace(
            "\"name\": \"t\",",
            "\"name\": \"t\", \"target\": {\"points\": [[0,0,0],[0.1,0,0],[0,0.1,0],[0.1,0.1,0]]},",
        );
        let s = Scenario::from_json(&planar, "m.json").unwrap();
        let w = s.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("coplanar") && w[0].contains("posit"), "{w:?}");
        let line = MINIMAL.replace(
            "\"name\": \"t\",",
            "\"name\": \"t\", \"target\": {\"points\": [[0,0,0],[0.1,0,0],[0.2,0,0],[0.3,0,0]]},",
        );
        let s = Scenario::from_json(&line, "m.json").unwrap();
        assert!(s.warnings()[0].contains("collinear"));
        assert!(Scenario::from_json(MINIMAL, "m.json").unwrap().warnings().is_empty());
        // IPPE on the cube
        let ippe = MINIMAL.replace(
            "\"estimators\": [\"posit\", \"epnp\"]",
            "\"estimators\": [\"ippe\", \"epnp\"]",
        );
        let w = Scenario::from_json(&ippe, "m.json").unwrap().warnings();
        assert!(
            w.len() == 1 && w[0].contains("not coplanar") && w[0].contains("ippe"),
            "{w:?}"
        );
        assert_eq!(point_spread(&Target::cube(0.1).points, 1e-5), PointSpread::Spatial);
        assert_eq!(distinct_points(&[[0.0; 3], [0.0; 3], [1.0, 0.0, 0.0]]), 2);
    }
}
