//! Pose estimators behind one trait: each returns the pose of the target frame in the
//! camera frame (`camera_from_target`, eq. 1: `P^c = R·P^o + T`) from 2-D–3-D
//! correspondences and the camera intrinsics.
//!
//! One file per algorithm: [`posit`] (DeMenthon & Davis 1995), [`epnp`] (Lepetit,
//! Moreno-Noguer & Fua 2009), [`sqpnp`] (Terzakis & Lourakis 2020, the global minimum
//! of an object-space error), [`ippe`] (Collins & Bartoli 2014, planar targets, both
//! solutions), [`ransac`] (RANSAC over the [`p3p`] solver of Persson & Nordberg 2018,
//! robust to outliers) and [`ekf`] (the paper's 12-state extended Kalman filter, which
//! keeps state between frames). [`refine`] is the one Levenberg–Marquardt refinement any
//! of them can be followed by (`"refine": "lm"`; `epnp-gn` is EPnP with it); `linalg`
//! holds the small dense kernels they share. A new solver is one new file, one
//! [`Method`] variant and one arm in [`make_estimator`].
//!
//! Invariant: an estimator returns an [`EstimateError`] on degenerate input (too few
//! points, coplanar points for POSIT, non-coplanar points for IPPE, non-finite numbers,
//! a solution behind the camera); it never panics and never returns a non-finite pose.

pub mod ekf;
pub mod epnp;
pub mod ippe;
mod linalg;
pub mod p3p;
pub mod posit;
pub mod ransac;
pub mod refine;
pub mod sqpnp;

use crate::camera::Intrinsics;
use crate::geometry::{pose_is_finite, Pose};
use nalgebra::{Matrix3, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

pub use ekf::{Ekf, EkfParams};
pub use epnp::{Epnp, EpnpParams};
pub use ippe::{Ippe, IppeParams};
pub use posit::{Posit, PositParams, PositReference};
pub use ransac::{Ransac, RansacFinal, RansacParams};
pub use refine::{LmParams, Refine, Refined};
pub use sqpnp::{Sqpnp, SqpnpParams};

/// A pose estimate and how well it explains the measurements.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseEstimate {
    /// The pose of the target in the camera frame (eq. 1).
    pub camera_from_target: Pose,
    /// Root-mean-square reprojection error over the input points (pixels); `None` when
    /// the estimate explains no measurement (the EKF's prediction-only frames).
    pub reprojection_rms_px: Option<f64>,
    /// Iterations the method used (POSIT iterations, SQP steps, RANSAC samples, EKF
    /// updates: 1), plus the refinement's steps when it is refined.
    pub iterations: usize,
    /// The other solution of an ambiguous problem, ranked second by reprojection error:
    /// IPPE's second planar pose (the "flip"). `None` for the other methods.
    pub alternative: Option<AlternativePose>,
}

/// A pose that also explains the measurements, less well than the estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlternativePose {
    /// The pose of the target in the camera frame.
    pub camera_from_target: Pose,
    /// Its root-mean-square reprojection error (pixels).
    pub reprojection_rms_px: f64,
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
    /// The method is for planar targets and the object points are not coplanar.
    #[error("{method} needs coplanar object points (a planar target); these spread in 3-D")]
    NotPlanar {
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

    /// For estimators that reject outliers (RANSAC): which correspondences of the last
    /// successful `estimate` are inliers, one flag each. `None` for the others.
    fn inliers(&self) -> Option<&[bool]> {
        None
    }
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
    /// EPnP followed by the Levenberg–Marquardt refinement of the reprojection error.
    #[serde(rename = "epnp-gn")]
    EpnpGn,
    /// The paper's 12-state extended Kalman filter.
    #[serde(rename = "ekf")]
    Ekf,
    /// SQPnP: the global minimum of an object-space error, planar or not.
    #[serde(rename = "sqpnp")]
    Sqpnp,
    /// IPPE: planar targets only; both solutions, ranked.
    #[serde(rename = "ippe")]
    Ippe,
    /// RANSAC over P3P, robust to outliers, refined on its inliers.
    #[serde(rename = "ransac")]
    Ransac,
}

impl Method {
    /// Every method, in display order.
    pub const ALL: [Method; 8] = [
        Method::Posit,
        Method::PositCentroid,
        Method::Epnp,
        Method::EpnpGn,
        Method::Ekf,
        Method::Sqpnp,
        Method::Ippe,
        Method::Ransac,
    ];

    /// The method's name (`posit`, `posit-centroid`, `epnp`, `epnp-gn`, `ekf`, `sqpnp`,
    /// `ippe`, `ransac`).
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Posit => "posit",
            Method::PositCentroid => "posit-centroid",
            Method::Epnp => "epnp",
            Method::EpnpGn => "epnp-gn",
            Method::Ekf => "ekf",
            Method::Sqpnp => "sqpnp",
            Method::Ippe => "ippe",
            Method::Ransac => "ransac",
        }
    }

    /// True for estimators that keep state between frames.
    pub fn is_stateful(self) -> bool {
        matches!(self, Method::Ekf)
    }

    /// What the method needs of the target's shape: POSIT a 3-D spread, IPPE a plane.
    pub fn needs(self) -> Option<TargetShape> {
        match self {
            Method::Posit | Method::PositCentroid => Some(TargetShape::NonCoplanar),
            Method::Ippe => Some(TargetShape::Planar),
            _ => None,
        }
    }
}

/// A requirement on the target's points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetShape {
    /// Points spread in 3-D (POSIT).
    NonCoplanar,
    /// Coplanar points (IPPE).
    Planar,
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
        alternative: None,
    })
}

/// Sum of squared reprojection errors (pixels²), `None` when a point is not in front.
pub(crate) fn squared_reprojection(
    k: &Intrinsics,
    pose: &Pose,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
) -> Option<f64> {
    let r = pose.rotation.to_rotation_matrix();
    let t = pose.translation.vector;
    let mut sum = 0.0;
    for (p, m) in object_points.iter().zip(image_points) {
        let pc = r * p.coords + t;
        if !(pc.z > 0.0) {
            return None;
        }
        let iz = 1.0 / pc.z;
        let du = k.fx * pc.x * iz + k.cx - m.x;
        let dv = k.fy * pc.y * iz + k.cy - m.y;
        sum += du * du + dv * dv;
    }
    Some(sum)
}

/// Object points whose smallest spread (√eigenvalue of the covariance) is below this
/// fraction of the largest are treated as planar; a second spread below it means
/// collinear points.
pub(crate) const FLAT_RATIO: f64 = 1e-5;

/// All object points count as one when their spread is below this fraction of
/// (1 m + the distance of their centroid from the origin).
const COINCIDENT: f64 = 1e-10;

/// The centroid and principal axes of the object points (EPnP's control points, SQPnP's
/// and IPPE's plane frame).
#[derive(Debug, Clone)]
pub(crate) struct PrincipalFrame {
    /// Centroid of the object points.
    pub centroid: Vector3<f64>,
    /// Principal directions, largest spread first (unit vectors, right-handed).
    pub axes: [Vector3<f64>; 3],
    /// The spread along each axis, √eigenvalue of the covariance.
    pub spread: [f64; 3],
    /// True when the third spread vanishes (below [`FLAT_RATIO`] of the first).
    pub planar: bool,
}

/// The principal frame of checked (finite) points; an error when they coincide or are
/// collinear.
pub(crate) fn principal_frame(points: &[Point3<f64>]) -> Result<PrincipalFrame, EstimateError> {
    let n = points.len() as f64;
    let centroid = points.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p.coords - centroid;
        cov += d * d.transpose();
    }
    cov /= n;
    // nalgebra's eigenvectors: for a target whose covariance has equal eigenvalues (the
    // cube) the axes are arbitrary, and EPnP's control points, hence its estimates under
    // noise, depend on this choice; keep it
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let spread = order.map(|i| eig.eigenvalues[i].max(0.0).sqrt());
    let mut axes = order.map(|i| eig.eigenvectors.column(i).into_owned());
    if !spread.iter().all(|s| s.is_finite()) || !axes.iter().all(|a| a.iter().all(|x| x.is_finite())) {
        return Err(EstimateError::InvalidInput { what: "object points" });
    }
    if spread[0] <= COINCIDENT * (1.0 + centroid.norm()) {
        return Err(EstimateError::Degenerate {
            what: "all object points coincide",
        });
    }
    if spread[1] <= FLAT_RATIO * spread[0] {
        return Err(EstimateError::Degenerate {
            what: "the object points are collinear",
        });
    }
    if axes[0].cross(&axes[1]).dot(&axes[2]) < 0.0 {
        axes[2] = -axes[2];
    }
    Ok(PrincipalFrame {
        centroid,
        axes,
        spread,
        planar: spread[2] <= FLAT_RATIO * spread[0],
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
    /// EPnP's parameters (the `epnp-gn` method always refines).
    pub epnp: EpnpParams,
    /// The EKF's tuning.
    pub ekf: EkfParams,
    /// SQPnP's parameters.
    pub sqpnp: SqpnpParams,
    /// IPPE's parameters.
    pub ippe: IppeParams,
    /// RANSAC's parameters.
    pub ransac: RansacParams,
    /// The Levenberg–Marquardt refinement's parameters, for every `"refine": "lm"`.
    pub lm: LmParams,
}

impl EstimatorParams {
    /// Check ranges; on failure, the field (relative to `estimator_params`) and what
    /// was expected.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let fail = |field: &str, message: String| Err((field.to_string(), message));
        let positive = |field: &str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                fail(field, format!("expected a positive number, got {x}"))
            }
        };
        let count = |field: &str, x: usize, low: usize, high: usize| {
            if (low..=high).contains(&x) {
                Ok(())
            } else {
                fail(field, format!("expected {low} to {high}, got {x}"))
            }
        };
        positive("posit.tolerance", self.posit.tolerance)?;
        count("posit.max_iterations", self.posit.max_iterations, 1, 10_000)?;
        positive("ekf.r", self.ekf.r)?;
        if !(self.ekf.q.is_finite() && self.ekf.q >= 0.0) {
            return fail("ekf.q", format!("expected a non-negative number, got {}", self.ekf.q));
        }
        positive("ekf.initial_position_std", self.ekf.initial_position_std)?;
        positive("ekf.initial_angle_std", self.ekf.initial_angle_std)?;
        positive("ekf.initial_rate_std", self.ekf.initial_rate_std)?;
        count("lm.max_iterations", self.lm.max_iterations, 0, 1000)?;
        positive("lm.tolerance", self.lm.tolerance)?;
        let r = &self.ransac;
        positive("ransac.threshold_px", r.threshold_px)?;
        if !(r.confidence > 0.0 && r.confidence < 1.0) {
            return fail(
                "ransac.confidence",
                format!(
                    "expected a probability between 0 and 1 (exclusive), got {}",
                    r.confidence
                ),
            );
        }
        count("ransac.max_iterations", r.max_iterations, 1, 1_000_000)?;
        Ok(())
    }

    /// Ask for `refine` after `method` (what `--refine` does): in the method's own
    /// parameters (RANSAC's final refinement on its inliers); `epnp-gn` always refines
    /// and the EKF never does.
    pub fn set_refine(&mut self, method: Method, refine: Refine) {
        match method {
            Method::Posit | Method::PositCentroid => self.posit.refine = refine,
            Method::Epnp => self.epnp.refine = refine,
            Method::Sqpnp => self.sqpnp.refine = refine,
            Method::Ippe => self.ippe.refine = refine,
            Method::Ransac => self.ransac.refine = refine,
            Method::EpnpGn | Method::Ekf => {}
        }
    }

    /// The refinement asked for after `method` (`epnp-gn` always refines; RANSAC refines
    /// on its inliers itself, the EKF is never refined).
    pub fn refine_for(&self, method: Method) -> Refine {
        match method {
            Method::Posit | Method::PositCentroid => self.posit.refine,
            Method::Epnp => self.epnp.refine,
            Method::EpnpGn => Refine::Lm,
            Method::Sqpnp => self.sqpnp.refine,
            Method::Ippe => self.ippe.refine,
            Method::Ekf | Method::Ransac => Refine::None,
        }
    }
}

/// Build an estimator by method. `period` is the time between frames (s), used by the EKF.
pub fn make_estimator(method: Method, params: &EstimatorParams, period: f64) -> Box<dyn PoseEstimator> {
    let base: Box<dyn PoseEstimator> = match method {
        Method::Posit => Box::new(Posit::new(PositParams {
            reference: PositReference::ObservedPoint,
            ..params.posit
        })),
        Method::PositCentroid => Box::new(Posit::new(PositParams {
            reference: PositReference::ImageCentroid,
            ..params.posit
        })),
        Method::Epnp | Method::EpnpGn => Box::new(Epnp::new()),
        Method::Sqpnp => Box::new(Sqpnp::new()),
        Method::Ippe => Box::new(Ippe::new()),
        Method::Ransac => Box::new(Ransac::new(params.ransac, params.lm)),
        Method::Ekf => Box::new(Ekf::new(params.ekf, period)),
    };
    match params.refine_for(method) {
        Refine::None => base,
        Refine::Lm => Box::new(Refined::new(base, method.as_str(), params.lm)),
    }
}

/// The estimators' property tests run the same cases on every run (CI is deterministic).
#[cfg(test)]
pub(crate) mod proptest_seed {
    use proptest::test_runner::{contextualize_config, Config, RngAlgorithm, RngSeed};

    /// The seed of the estimators' property tests.
    pub const SEED: u64 = 2016;

    /// `cases` cases drawn by ChaCha from [`SEED`], no failure file written (the
    /// minimal failing input is printed instead). Proptest's `PROPTEST_RNG_SEED=<u64>`
    /// replaces the seed (and `PROPTEST_CASES` the count): `proptest!` applies the
    /// environment over this configuration. The seed in use is printed to stderr, which
    /// the test harness shows with a failure.
    pub fn config(cases: u32) -> Config {
        let config = Config {
            cases,
            rng_algorithm: RngAlgorithm::ChaCha,
            rng_seed: RngSeed::Fixed(SEED),
            failure_persistence: None,
            ..Config::default()
        };
        let used = contextualize_config(config.clone());
        eprintln!(
            "proptest: {} cases, ChaCha, seed {} (replay: PROPTEST_RNG_SEED={})",
            used.cases, used.rng_seed, used.rng_seed
        );
        config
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
        assert!("sqpn".parse::<Method>().unwrap_err().contains("expected one of"));
    }
}
