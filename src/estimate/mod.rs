//! Pose estimators behind one trait: each returns the pose of the target frame in the
//! camera frame (`camera_from_target`, eq. 1: `P^c = R·P^o + T`) from 2-D–3-D
//! correspondences and the camera intrinsics.
//!
//! One file per algorithm: [`posit`] (DeMenthon & Davis 1995), [`epnp`] (Lepetit,
//! Moreno-Noguer & Fua 2009, with an optional Gauss–Newton refinement) and [`ekf`]
//! (the paper's 12-state extended Kalman filter, which keeps state between frames).
//! Adding another solver (SQPnP, IPPE) is one new file and one [`Method`] variant.
//!
//! Invariant: an estimator returns an [`EstimateError`] on degenerate input (too few
//! points, coplanar points for POSIT, non-finite numbers, a solution behind the
//! camera); it never panics and never returns a non-finite pose.

pub mod ekf;
pub mod epnp;
pub mod posit;

use crate::camera::Intrinsics;
use crate::geometry::{pose_is_finite, Pose};
use nalgebra::{Point2, Point3};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

pub use ekf::{Ekf, EkfParams};
pub use epnp::{Epnp, EpnpParams};
pub use posit::{Posit, PositParams, PositReference};

/// A pose estimate and how well it explains the measurements.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseEstimate {
    /// The pose of the target in the camera frame (eq. 1).
    pub camera_from_target: Pose,
    /// Root-mean-square reprojection error over the input points (pixels); `None` when
    /// the estimate explains no measurement (the EKF's prediction-only frames).
    pub reprojection_rms_px: Option<f64>,
    /// Iterations the method used (POSIT iterations, Gauss–Newton steps, EKF updates: 1).
    pub iterations: usize,
}

/// Why an estimator could not produce a pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimateError {
    /// Not enough correspondences for the method.
    #[error("{method} needs at least {required} correspondences, got {actual}")]
    InsufficientCorrespondences {
        /// The method's name.
        method: &'static str,
        /// The minimum number of points.
        required: usize,
        /// The number given.
        actual: usize,
    },
    /// The object and image point lists differ in length.
    #[error("{object} object points but {image} image points")]
    MismatchedLengths {
        /// Number of object points.
        object: usize,
        /// Number of image points.
        image: usize,
    },
    /// An input number is NaN or infinite, or the intrinsics are invalid.
    #[error("non-finite or invalid input: {what}")]
    InvalidInput {
        /// What was wrong.
        what: &'static str,
    },
    /// The object points are (nearly) coplanar or collinear and the method needs a 3-D spread.
    #[error("{method} needs at least 4 non-coplanar object points; these are coplanar or collinear")]
    CoplanarPoints {
        /// The method's name.
        method: &'static str,
    },
    /// The geometry does not determine a pose (e.g. all image points coincide).
    #[error("degenerate configuration: {what}")]
    Degenerate {
        /// What was degenerate.
        what: &'static str,
    },
    /// The best solution puts object points behind the camera.
    #[error("no solution with every point in front of the camera")]
    BehindCamera,
    /// An iterative method stopped at its iteration limit without meeting its tolerance.
    #[error("{method} did not converge in {iterations} iterations")]
    NotConverged {
        /// The method's name.
        method: &'static str,
        /// The iterations done.
        iterations: usize,
    },
    /// A stateful estimator was asked to update before it was initialised.
    #[error("{method} is not initialised")]
    NotInitialised {
        /// The method's name.
        method: &'static str,
    },
}

/// A pose estimator. Stateless methods ignore `reset`; the EKF keeps its state between
/// calls of `estimate`, one call per camera frame.
pub trait PoseEstimator: Send {
    /// The method's name, as in [`Method`]'s text form.
    fn name(&self) -> &'static str;

    /// Estimate `camera_from_target` from `object_points[i]` (target frame, m) seen at
    /// `image_points[i]` (pixels).
    fn estimate(
        &mut self,
        intrinsics: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
    ) -> Result<PoseEstimate, EstimateError>;

    /// Forget any state kept between frames.
    fn reset(&mut self) {}

    /// The camera's own motion since the previous frame, when the caller knows it (a
    /// servo loop knows what it commanded): the twist `[v; ω]` of the camera in its own
    /// frame (m/s, rad/s), held for `dt` seconds. An estimator that predicts (the EKF)
    /// uses it as the control input of its next prediction; the others ignore it.
    fn camera_motion(&mut self, _camera_twist: &nalgebra::Vector6<f64>, _dt: f64) {}
}

/// The estimators vservo offers, by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Method {
    /// POSIT with an observed feature point as the reference point (correct).
    #[serde(rename = "posit")]
    Posit,
    /// POSIT with the image centroid taken as the image of the cube's centre (biased in X, Y).
    #[serde(rename = "posit-centroid")]
    PositCentroid,
    /// EPnP.
    #[serde(rename = "epnp")]
    Epnp,
    /// EPnP followed by Gauss–Newton refinement of the reprojection error.
    #[serde(rename = "epnp-gn")]
    EpnpGn,
    /// The paper's 12-state extended Kalman filter.
    #[serde(rename = "ekf")]
    Ekf,
}

impl Method {
    /// Every method, in display order.
    pub const ALL: [Method; 5] = [
        Method::Posit,
        Method::PositCentroid,
        Method::Epnp,
        Method::EpnpGn,
        Method::Ekf,
    ];

    /// The method's name (`posit`, `posit-centroid`, `epnp`, `epnp-gn`, `ekf`).
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Posit => "posit",
            Method::PositCentroid => "posit-centroid",
            Method::Epnp => "epnp",
            Method::EpnpGn => "epnp-gn",
            Method::Ekf => "ekf",
        }
    }

    /// True for estimators that keep state between frames.
    pub fn is_stateful(self) -> bool {
        matches!(self, Method::Ekf)
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL.iter().copied().find(|m| m.as_str() == s).ok_or_else(|| {
            let names: Vec<&str> = Method::ALL.iter().map(|m| m.as_str()).collect();
            format!("unknown method `{s}`, expected one of {}", names.join(", "))
        })
    }
}

/// Check what every estimator requires of its input: equal lengths, at least
/// `required` points, finite numbers, valid intrinsics.
pub fn check_input(
    method: &'static str,
    required: usize,
    intrinsics: &Intrinsics,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
) -> Result<(), EstimateError> {
    if object_points.len() != image_points.len() {
        return Err(EstimateError::MismatchedLengths {
            object: object_points.len(),
            image: image_points.len(),
        });
    }
    if object_points.len() < required {
        return Err(EstimateError::InsufficientCorrespondences {
            method,
            required,
            actual: object_points.len(),
        });
    }
    if !intrinsics.is_valid() {
        return Err(EstimateError::InvalidInput {
            what: "intrinsics (fx, fy must be positive, all finite)",
        });
    }
    if !object_points.iter().all(|p| p.coords.iter().all(|x| x.is_finite())) {
        return Err(EstimateError::InvalidInput { what: "object point" });
    }
    if !image_points.iter().all(|p| p.coords.iter().all(|x| x.is_finite())) {
        return Err(EstimateError::InvalidInput { what: "image point" });
    }
    Ok(())
}

/// Root-mean-square reprojection error (pixels) of a pose over the correspondences.
/// Returns `None` when a point lands behind the camera.
pub fn reprojection_rms(
    intrinsics: &Intrinsics,
    camera_from_target: &Pose,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
) -> Option<f64> {
    let mut sum = 0.0;
    for (p, m) in object_points.iter().zip(image_points) {
        let pc = camera_from_target * p;
        if !(pc.z > 0.0) {
            return None;
        }
        sum += (intrinsics.project(&pc) - m).norm_squared();
    }
    Some((sum / object_points.len().max(1) as f64).sqrt())
}

/// Wrap up a solution: reject non-finite poses and poses that put points behind the
/// camera, and compute the reprojection error.
pub fn finish(
    intrinsics: &Intrinsics,
    camera_from_target: Pose,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
    iterations: usize,
) -> Result<PoseEstimate, EstimateError> {
    if !pose_is_finite(&camera_from_target) {
        return Err(EstimateError::Degenerate {
            what: "the solution is not finite",
        });
    }
    let rms = reprojection_rms(intrinsics, &camera_from_target, object_points, image_points)
        .ok_or(EstimateError::BehindCamera)?;
    if !rms.is_finite() {
        // finite inputs whose squares overflow (coordinates beyond ~1e150)
        return Err(EstimateError::InvalidInput {
            what: "numbers too large: the reprojection error overflows",
        });
    }
    Ok(PoseEstimate {
        camera_from_target,
        reprojection_rms_px: Some(rms),
        iterations,
    })
}

/// The same error, naming `method` instead of the method that raised it (for estimators
/// that delegate, like the EKF to its initialiser).
pub fn renamed(error: EstimateError, method: &'static str) -> EstimateError {
    match error {
        EstimateError::InsufficientCorrespondences { required, actual, .. } => {
            EstimateError::InsufficientCorrespondences {
                method,
                required,
                actual,
            }
        }
        EstimateError::CoplanarPoints { .. } => EstimateError::CoplanarPoints { method },
        EstimateError::NotInitialised { .. } => EstimateError::NotInitialised { method },
        EstimateError::NotConverged { iterations, .. } => EstimateError::NotConverged { method, iterations },
        other => other,
    }
}

/// Parameters of every estimator, with the paper's values as defaults.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorParams {
    /// POSIT's iteration parameters.
    pub posit: PositParams,
    /// EPnP's parameters (Gauss–Newton is switched on by the `epnp-gn` method).
    pub epnp: EpnpParams,
    /// The EKF's tuning.
    pub ekf: EkfParams,
}

/// Build an estimator by method. `period` is the time between frames (s), used by the EKF.
pub fn make_estimator(method: Method, params: &EstimatorParams, period: f64) -> Box<dyn PoseEstimator> {
    match method {
        Method::Posit => Box::new(Posit::new(PositParams {
            reference: PositReference::ObservedPoint,
            ..params.posit
        })),
        Method::PositCentroid => Box::new(Posit::new(PositParams {
            reference: PositReference::ImageCentroid,
            ..params.posit
        })),
        Method::Epnp => Box::new(Epnp::new(EpnpParams {
            gauss_newton: false,
            ..params.epnp
        })),
        Method::EpnpGn => Box::new(Epnp::new(EpnpParams {
            gauss_newton: true,
            ..params.epnp
        })),
        Method::Ekf => Box::new(Ekf::new(params.ekf, period)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_names_round_trip() {
        for m in Method::ALL {
            assert_eq!(m.as_str().parse::<Method>().unwrap(), m);
            let json = serde_json::to_string(&m).unwrap();
            assert_eq!(json, format!("\"{}\"", m.as_str()));
        }
        assert!("sqpnp".parse::<Method>().unwrap_err().contains("expected one of"));
    }
}
