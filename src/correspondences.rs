//! A pose from a user's 2-D–3-D correspondences: what `vservo estimate` reads, checks and
//! prints, in the simulation core so that the command line (`app`) and the Python package
//! (`python/`) share it.
//!
//! The output is the pose of the object in the camera frame, `camera_from_target`
//! (`P_c = R·P_o + t`, see [`crate::geometry`]), as rotation rows, translation and the
//! eq. (1) angles, with the reprojection error, the iterations, and what some methods add
//! (IPPE's second planar pose, RANSAC's inlier flags).

use crate::camera::Intrinsics;
use crate::estimate::{make_estimator, EstimateError, EstimatorParams, Method, PoseEstimate, Refine};
use crate::geometry::{rpy_from_rotation, vector_from_pose, Pose};
use nalgebra::{Point2, Point3};
use serde::{Deserialize, Serialize};

/// The input of `vservo estimate`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimateInput {
    /// Intrinsics in pixels.
    pub camera: Intrinsics,
    /// Points in the object frame (m).
    pub object_points: Vec<[f64; 3]>,
    /// Their pixels.
    pub image_points: Vec<[f64; 2]>,
    /// The estimators' parameters, as in a scenario (optional; defaults otherwise).
    #[serde(default)]
    pub estimator_params: EstimatorParams,
}

/// A pose of the object in the camera frame, as `vservo estimate` prints it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimatedPose {
    /// The rotation of `camera_from_object`, as three rows.
    pub rotation: [[f64; 3]; 3],
    /// Its translation (m).
    pub translation: [f64; 3],
    /// `[roll, pitch, yaw]` (rad), `R = Rz(roll)·Ry(pitch)·Rx(yaw)` (eq. 1).
    pub rpy: [f64; 3],
    /// RMS reprojection error (pixels).
    pub reprojection_rms_px: Option<f64>,
}

impl EstimatedPose {
    /// The printed form of `pose` and its reprojection error.
    pub fn new(pose: &Pose, reprojection_rms_px: Option<f64>) -> Self {
        let r = pose.rotation.to_rotation_matrix();
        let m = r.matrix();
        let t = vector_from_pose(pose);
        EstimatedPose {
            rotation: std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])),
            translation: [t[0], t[1], t[2]],
            rpy: rpy_from_rotation(&r),
            reprojection_rms_px,
        }
    }
}

/// The output of `vservo estimate`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimateOutput {
    /// The method used.
    pub method: String,
    /// `"lm"` when the pose was refined afterwards (absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refine: Option<String>,
    /// The estimate.
    #[serde(flatten)]
    pub pose: EstimatedPose,
    /// Iterations the method used.
    pub iterations: usize,
    /// The second solution, ranked by reprojection error (IPPE's other planar pose).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alternative: Option<EstimatedPose>,
    /// One flag per correspondence: an inlier of the estimate (RANSAC).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inliers: Option<Vec<bool>>,
}

impl EstimateOutput {
    /// The printed form of an estimator's result: `refined` when a Levenberg–Marquardt
    /// refinement followed the method, `inliers` the estimator's flags (RANSAC).
    pub fn new(method: Method, refined: bool, estimate: &PoseEstimate, inliers: Option<&[bool]>) -> Self {
        EstimateOutput {
            method: method.as_str().to_string(),
            refine: refined.then(|| "lm".to_string()),
            pose: EstimatedPose::new(&estimate.camera_from_target, estimate.reprojection_rms_px),
            iterations: estimate.iterations,
            alternative: estimate
                .alternative
                .map(|a| EstimatedPose::new(&a.camera_from_target, Some(a.reprojection_rms_px))),
            inliers: inliers.map(|f| f.to_vec()),
        }
    }
}

/// Why no pose was estimated from the correspondences.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CorrespondenceError {
    /// The method keeps state between frames (the EKF): it is not for one set of points.
    #[error(
        "method `{method}` tracks a sequence of frames; use one of {} on one set of correspondences",
        one_shot_methods().join(", ")
    )]
    Stateful {
        /// The method asked for.
        method: Method,
    },
    /// The estimator failed on these correspondences.
    #[error("{0}")]
    Estimate(#[from] EstimateError),
}

/// The names of the methods that estimate a pose from one set of correspondences.
pub fn one_shot_methods() -> Vec<&'static str> {
    Method::ALL
        .iter()
        .filter(|m| !m.is_stateful())
        .map(|m| m.as_str())
        .collect()
}

/// Deserialize JSON text; on failure the path of the field (`ransac.threshold_px`) and
/// serde's message, with a suggestion when a name is misspelt.
fn from_json<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, (String, String)> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        (path, crate::scenario::suggest_known_name(&e.into_inner().to_string()))
    })
}

/// Parse `vservo estimate` input; `source` names it in errors.
pub fn parse_estimate_input(text: &str, source: &str) -> Result<EstimateInput, String> {
    let input: EstimateInput = from_json(text).map_err(|(path, message)| format!("{source}: {path}: {message}"))?;
    input
        .estimator_params
        .validate()
        .map_err(|(field, message)| format!("{source}: estimator_params.{field}: {message}"))?;
    Ok(input)
}

/// Parse and check `estimator_params` alone (a JSON object, as in a scenario); `source`
/// names it in errors, which give the field relative to it.
pub fn parse_estimator_params(text: &str, source: &str) -> Result<EstimatorParams, String> {
    let params: EstimatorParams = from_json(text).map_err(|(path, message)| format!("{source}.{path}: {message}"))?;
    params
        .validate()
        .map_err(|(field, message)| format!("{source}.{field}: {message}"))?;
    Ok(params)
}
/// Run one estimator on a user's correspondences; `refine` (`--refine lm`) asks for the
/// Levenberg–Marquardt refinement after it, on top of the input's `estimator_params`.
pub fn estimate(method: Method, refine: Refine, input: &EstimateInput) -> Result<EstimateOutput, CorrespondenceError> {
    if method.is_stateful() {
        return Err(CorrespondenceError::Stateful { method });
    }
    let object: Vec<Point3<f64>> = input
        .object_points
        .iter()
        .map(|p| Point3::new(p[0], p[1], p[2]))
        .collect();
    let image: Vec<Point2<f64>> = input.image_points.iter().map(|p| Point2::new(p[0], p[1])).collect();
    let mut params = input.estimator_params;
    if refine == Refine::Lm {
        params.set_refine(method, Refine::Lm);
    }
    let mut estimator = make_estimator(method, &params, 1.0);
    let est = estimator.estimate(&input.camera, &object, &image)?;
    let refined =
        params.refine_for(method) == Refine::Lm || (method == Method::Ransac && params.ransac.refine == Refine::Lm);
    Ok(EstimateOutput::new(method, refined, &est, estimator.inliers()))
}
