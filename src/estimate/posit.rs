//! POSIT — Pose from Orthography and Scaling with ITerations (DeMenthon & Davis,
//! "Model-based object pose in 25 lines of code", IJCV 15, 1995), eq. (8)–(14) of the paper.
//!
//! With a reference point `M0` and the others `Mi`, the rows of the rotation (eq. 8)
//! are the camera axes `i, j, k` in the target frame. Under scaled orthographic
//! projection (eq. 3) corrected by `εi = (Mi − M0)·k / Z0` (eq. 12):
//! `(Mi − M0)·I = xi(1 + εi) − x0` (eq. 10) and `(Mi − M0)·J = yi(1 + εi) − y0`
//! (eq. 11), solved for `I = s·i`, `J = s·j` in the least-squares sense; the scale is
//! `s = (|I| + |J|)/2` (eq. 13), `i = I/|I|`, `j = J/|J|`, `k = i × j` (eq. 14), and
//! `Z0 = f/s`; the translation of the reference point follows from eq. (9),
//! `T0 = (Z0/f)·(x0, y0, f)`. Iterate until the `εi` change by less than a tolerance.
//!
//! The reference point must be a point whose image is known (eq. 9). Two variants:
//! - [`PositReference::ObservedPoint`] (`posit`): the first correspondence is `M0`;
//!   the pose is shifted to the target frame by `t = T0 − R·M0`. Exact on noise-free
//!   perspective images once converged.
//! - [`PositReference::ImageCentroid`] (`posit-centroid`): the centroid of the object
//!   points is `M0` and the centroid of the image points is taken as its image. It is
//!   not (perspective does not preserve centroids), so X and Y are biased by about
//!   `δ·Z/f` (δ = the offset of the image centroid from the centre's true image), while
//!   rotation and Z are untouched — one reading of the paper's finding that POSIT is
//!   good in orientation and poor in translation.
//!
//! POSIT needs at least 4 non-coplanar points; coplanar input is refused with
//! [`EstimateError::CoplanarPoints`].

use super::{check_input, finish, EstimateError, PoseEstimate, PoseEstimator, Refine};
use crate::camera::Intrinsics;
use crate::geometry::Pose;
use nalgebra::{Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Which point POSIT uses as its reference point `M0`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PositReference {
    /// The first observed correspondence (correct POSIT).
    #[default]
    ObservedPoint,
    /// The object centroid, whose image is taken to be the image centroid (biased).
    ImageCentroid,
}

/// POSIT's parameters. Stopping at `max_iterations` before the `εi` settle to within
/// `tolerance` is an error ([`EstimateError::NotConverged`]), not a pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PositParams {
    /// Stop when no `εi` changes by more than this between iterations.
    pub tolerance: f64,
    /// Stop after this many iterations at the most.
    pub max_iterations: usize,
    /// The reference point (set by the method name: `posit` or `posit-centroid`).
    #[serde(skip)]
    pub reference: PositReference,
    /// Refine the pose afterwards on the reprojection error (`"lm"`).
    pub refine: Refine,
}

impl Default for PositParams {
    fn default() -> Self {
        PositParams {
            tolerance: 1e-9,
            max_iterations: 100,
            reference: PositReference::ObservedPoint,
            refine: Refine::None,
        }
    }
}

/// The POSIT estimator (stateless).
#[derive(Debug, Clone)]
pub struct Posit {
    /// Its parameters.
    pub params: PositParams,
}

impl Posit {
    /// A new estimator.
    ///
    /// ```
    /// use vservo::estimate::{Posit, PositParams, PoseEstimator};
    /// use vservo::camera::Camera;
    /// use vservo::geometry::{pose_from_vector, pose_distance, PoseVector};
    /// let k = Camera::default().intrinsics();
    /// let object = vservo::target::Target::cube(0.1).points3();
    /// let truth = pose_from_vector(&PoseVector::new(0.02, -0.01, 0.5, 0.3, 0.2, -0.1));
    /// let image: Vec<_> = object.iter().map(|p| k.project(&(truth * p))).collect();
    /// let est = Posit::new(PositParams::default()).estimate(&k, &object, &image).unwrap();
    /// let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
    /// assert!(dt < 1e-9 && dr < 1e-9);
    /// ```
    pub fn new(params: PositParams) -> Self {
        Posit { params }
    }
}

const MIN_POINTS: usize = 4;

impl PoseEstimator for Posit {
    fn name(&self) -> &'static str {
        match self.params.reference {
            PositReference::ObservedPoint => "posit",
            PositReference::ImageCentroid => "posit-centroid",
        }
    }

    fn estimate(
        &mut self,
        intrinsics: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
    ) -> Result<PoseEstimate, EstimateError> {
        let name = self.name();
        check_input(name, MIN_POINTS, intrinsics, object_points, image_points)?;
        let n = object_points.len();
        // normalised image coordinates (f = 1)
        let normalized: Vec<Point2<f64>> = image_points.iter().map(|p| intrinsics.normalize(p)).collect();
        let (m0, x0, y0) = match self.params.reference {
            PositReference::ObservedPoint => (object_points[0], normalized[0].x, normalized[0].y),
            PositReference::ImageCentroid => {
                let mc = object_points.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n as f64;
                let ic = normalized
                    .iter()
                    .fold(Vector3::zeros(), |s, p| s + Vector3::new(p.x, p.y, 0.0))
                    / n as f64;
                (Point3::from(mc), ic.x, ic.y)
            }
        };
        // object vectors Mi − M0 (the rows of the paper's object matrix A)
        let rows: Vec<Vector3<f64>> = object_points.iter().map(|p| p - m0).collect();
        let ata = rows.iter().fold(Matrix3::zeros(), |s, r| s + r * r.transpose());
        // non-coplanarity: the spread must be 3-D. det(AᵀA) is the product of its
        // eigenvalues, (trace/3)³ bounds it: their ratio is ~0 for coplanar points
        let trace = ata.trace();
        if !(trace > 0.0) || ata.determinant() <= 1e-9 * (trace / 3.0).powi(3) {
            return Err(EstimateError::CoplanarPoints { method: name });
        }
        let ata_inv = ata
            .try_inverse()
            .ok_or(EstimateError::CoplanarPoints { method: name })?;
        // the object matrix B = (AᵀA)⁻¹Aᵀ, one column per point
        let b: Vec<Vector3<f64>> = rows.iter().map(|r| ata_inv * r).collect();

        let mut eps = vec![0.0; n];
        let mut iterations = 0;
        let (mut i_row, mut j_row, mut k_row, mut z0);
        loop {
            iterations += 1;
            // eq. (10), (11): I = B·x', J = B·y'
            let (mut big_i, mut big_j) = (Vector3::zeros(), Vector3::zeros());
            for idx in 0..n {
                let xp = normalized[idx].x * (1.0 + eps[idx]) - x0;
                let yp = normalized[idx].y * (1.0 + eps[idx]) - y0;
                big_i += b[idx] * xp;
                big_j += b[idx] * yp;
            }
            // eq. (13), (14)
            let (s1, s2) = (big_i.norm(), big_j.norm());
            if !(s1 > 1e-300 && s2 > 1e-300 && s1.is_finite() && s2.is_finite()) {
                return Err(EstimateError::Degenerate {
                    what: "the image points do not spread (zero scale)",
                });
            }
            let s = 0.5 * (s1 + s2);
            i_row = big_i / s1;
            j_row = big_j / s2;
            k_row = i_row.cross(&j_row);
            let k_norm = k_row.norm();
            if !(k_norm > 1e-12) {
                return Err(EstimateError::Degenerate {
                    what: "the image axes are parallel",
                });
            }
            k_row /= k_norm;
            z0 = 1.0 / s;
            // eq. (12): new εi
            let mut change: f64 = 0.0;
            for idx in 0..n {
                let e = rows[idx].dot(&k_row) / z0;
                change = change.max((e - eps[idx]).abs());
                eps[idx] = e;
            }
            if change < self.params.tolerance {
                break;
            }
            if iterations >= self.params.max_iterations {
                // the last iterate of an iteration that has not settled is no answer
                return Err(EstimateError::NotConverged {
                    method: name,
                    iterations,
                });
            }
        }
        // eq. (8): the rows of R are i, j, k. i and j are unit vectors but not quite
        // orthogonal with noise: replace them by the orthonormal pair symmetric about
        // their bisectors (a = i + j and b = i − j are orthogonal since |i| = |j| = 1)
        let (a, b) = (i_row + j_row, i_row - j_row);
        let (na, nb) = (a.norm(), b.norm());
        if !(na > 1e-12 && nb > 1e-12) {
            return Err(EstimateError::Degenerate {
                what: "POSIT's axes do not form a rotation",
            });
        }
        let (a, b) = (a / na, b / nb);
        let i_row = (a + b) * std::f64::consts::FRAC_1_SQRT_2;
        let j_row = (a - b) * std::f64::consts::FRAC_1_SQRT_2;
        let k_row = i_row.cross(&j_row);
        let r = Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
            i_row.transpose(),
            j_row.transpose(),
            k_row.transpose(),
        ]));
        // eq. (9): the reference point at T0 = Z0·(x0, y0, 1); the target origin at T0 − R·M0
        let t0 = Vector3::new(x0 * z0, y0 * z0, z0);
        let t = t0 - r * m0.coords;
        let pose: Pose = Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&r));
        finish(intrinsics, pose, object_points, image_points, iterations)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::geometry::{pose_distance, pose_from_vector, PoseVector};
    use crate::target::Target;
    use proptest::prelude::*;

    fn project(k: &Intrinsics, pose: &Pose, pts: &[Point3<f64>]) -> Vec<Point2<f64>> {
        pts.iter().map(|p| k.project(&(pose * p))).collect()
    }

    proptest! {
        #![proptest_config(crate::estimate::proptest_seed::config(2000))]
        /// Noise-free perspective images: POSIT recovers the pose to 1e-6 m and 1e-6 rad.
        #[test]
        fn noise_free_recovery(x in -0.15..0.15f64, y in -0.15..0.15f64, z in 0.35..1.5f64,
                               roll in -3.1..3.1f64, pitch in -1.5..1.5f64, yaw in -3.1..3.1f64) {
            let k = Camera::default().intrinsics();
            let object = Target::cube(0.1).points3();
            let truth = pose_from_vector(&PoseVector::new(x, y, z, roll, pitch, yaw));
            let image = project(&k, &truth, &object);
            let est = Posit::new(PositParams::default()).estimate(&k, &object, &image).unwrap();
            let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
            prop_assert!(dt < 1e-6 && dr < 1e-6, "dt {dt} dr {dr} after {} iterations", est.iterations);
            prop_assert!(est.reprojection_rms_px.unwrap() < 1e-6);
        }
    }

    /// The image centroid as the reference: the translation is biased, the rotation is not.
    #[test]
    fn centroid_variant_biases_translation_not_rotation() {
        let k = Camera::default().intrinsics();
        let object = Target::cube(0.1).points3();
        // off-axis, tilted: the image centroid is not the image of the centre
        let truth = pose_from_vector(&PoseVector::new(0.12, -0.08, 0.45, 0.3, 0.4, -0.3));
        let image = project(&k, &truth, &object);
        let mut centroid = Posit::new(PositParams {
            reference: PositReference::ImageCentroid,
            ..PositParams::default()
        });
        let est = centroid.estimate(&k, &object, &image).unwrap();
        let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
        assert!(dt > 1e-4, "the centroid variant should be biased, dt = {dt}");
        // the cube's points are centred on its centre, so the object matrix sums to zero
        // over them and a shifted reference image leaves the rotation as it is: exact but
        // for POSIT's stopping tolerance (measured 3.7e-10 rad here, 7e-10 at most in
        // tests/core_edges.rs, which also checks the translation's bias)
        assert!(dr < 5e-9, "rotation untouched, dr = {dr}");
    }

    #[test]
    fn reports_iterations() {
        let k = Camera::default().intrinsics();
        let object = Target::cube(0.1).points3();
        let truth = pose_from_vector(&PoseVector::new(0.0, 0.0, 0.5, 0.1, 0.2, 0.3));
        let est = Posit::new(PositParams::default())
            .estimate(&k, &object, &project(&k, &truth, &object))
            .unwrap();
        assert!(est.iterations > 1 && est.iterations < 100, "{}", est.iterations);
    }

    /// Stopping at the iteration limit before the εi settle is an error, not a pose;
    /// one more iteration gives the pose.
    #[test]
    fn stopping_at_the_iteration_limit_is_an_error() {
        let k = Camera::default().intrinsics();
        let object = Target::cube(0.1).points3();
        let truth = pose_from_vector(&PoseVector::new(0.03, 0.02, 0.5, 0.1, 0.2, 0.3));
        let image = project(&k, &truth, &object);
        for reference in [PositReference::ObservedPoint, PositReference::ImageCentroid] {
            let with_limit = |max_iterations| {
                Posit::new(PositParams {
                    max_iterations,
                    reference,
                    ..PositParams::default()
                })
            };
            let converged = with_limit(100).estimate(&k, &object, &image).unwrap();
            let needed = converged.iterations;
            assert!(needed >= 2, "{reference:?}: {needed}");
            let mut short = with_limit(needed - 1);
            let name = short.name();
            assert_eq!(
                short.estimate(&k, &object, &image),
                Err(EstimateError::NotConverged {
                    method: name,
                    iterations: needed - 1
                })
            );
            assert_eq!(with_limit(needed).estimate(&k, &object, &image), Ok(converged));
        }
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let k = Camera::default().intrinsics();
        let mut posit = Posit::new(PositParams::default());
        let cube = Target::cube(0.1).points3();
        let truth = pose_from_vector(&PoseVector::new(0.0, 0.0, 0.5, 0.1, 0.2, 0.3));
        let image = project(&k, &truth, &cube);
        // too few points
        assert!(matches!(
            posit.estimate(&k, &cube[..3], &image[..3]),
            Err(EstimateError::InsufficientCorrespondences {
                required: 4,
                actual: 3,
                ..
            })
        ));
        // mismatched
        assert!(matches!(
            posit.estimate(&k, &cube, &image[..5]),
            Err(EstimateError::MismatchedLengths { .. })
        ));
        // coplanar: one face of the cube
        assert!(matches!(
            posit.estimate(&k, &cube[..4], &image[..4]),
            Err(EstimateError::CoplanarPoints { .. })
        ));
        // NaN
        let mut bad = image.clone();
        bad[2].x = f64::NAN;
        assert!(matches!(
            posit.estimate(&k, &cube, &bad),
            Err(EstimateError::InvalidInput { .. })
        ));
        // all image points identical
        let same = vec![Point2::new(640.0, 512.0); 8];
        assert!(posit.estimate(&k, &cube, &same).is_err());
        // identical object points
        let pts = vec![Point3::new(0.1, 0.1, 0.1); 8];
        assert!(matches!(
            posit.estimate(&k, &pts, &image),
            Err(EstimateError::CoplanarPoints { .. })
        ));
    }
}
