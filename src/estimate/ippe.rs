//! IPPE — T. Collins & A. Bartoli, "Infinitesimal Plane-Based Pose Estimation", IJCV
//! 109(3):252–286, 2014 — for planar targets.
//!
//! # The method
//!
//! - **Canonical frame.** The object points must be coplanar: they are expressed in
//!   their principal frame, centred on their centroid, as 2-D points `(a, b)` of the
//!   plane `z = 0`.
//! - **Homography.** `H` maps the plane to the normalised image, `(x, y, 1) ~ H·(a, b, 1)`,
//!   fitted by linear least squares with `H₃₃ = 1` on normalised coordinates (exact for
//!   4 points; the centroid maps to a finite point, so `H₃₃ ≠ 0`).
//! - **The infinitesimal problem.** At the centroid, `v = (H₁₃, H₂₃)` is its image and
//!   `J = ∂(x, y)/∂(a, b)` the homography's Jacobian. The rotation `R_v` turns the optical
//!   axis onto the ray through `v`; with `B = [I₂ | −v]·R_v[:, :2]` and `A = B⁻¹J`, the
//!   largest singular value `γ` of `A` is the inverse depth scale, and the two rotations
//!   that map the plane's first two axes consistently with `J` are
//!   `R = R_v·[[A/γ, ±c], [±bᵀ, a]]` (the 3 × 3 completion of the 2 × 2 block `A/γ`,
//!   the paper's Algorithm 1). They are the two poses a planar target cannot tell apart
//!   when seen small: mirror images about the line of sight, the "flip".
//! - **Translations.** For each rotation, the translation minimising the algebraic image
//!   error over all points (a 3 × 3 linear system).
//! - **Ranking.** Both poses are kept, ranked by reprojection error (pixels): the
//!   estimate is the better one, [`PoseEstimate::alternative`] the other. When the target
//!   is seen nearly fronto-parallel or small the two errors are close and noise can swap
//!   them from one frame to the next: the pose "flips".
//!
//! IPPE needs at least 4 coplanar points; points that spread in 3-D are refused with
//! [`EstimateError::NotPlanar`]. [`PoseEstimate::iterations`] is 0 (closed form).
#![allow(clippy::needless_range_loop)]

use super::linalg::solve_spd;
use super::{
    check_input, finish, principal_frame, squared_reprojection, AlternativePose, EstimateError, PoseEstimate,
    PoseEstimator, Refine,
};
use crate::camera::Intrinsics;
use crate::geometry::Pose;
use nalgebra::{
    Isometry3, Matrix2, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
};
use serde::{Deserialize, Serialize};

/// IPPE's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IppeParams {
    /// Refine both poses afterwards on the reprojection error (`"lm"`) and rank them again.
    pub refine: Refine,
}

/// The IPPE estimator (stateless).
#[derive(Debug, Clone, Default)]
pub struct Ippe;

impl Ippe {
    /// A new estimator.
    ///
    /// ```
    /// use nalgebra::Point3;
    /// use vservo::estimate::{Ippe, PoseEstimator};
    /// use vservo::camera::Camera;
    /// use vservo::geometry::{pose_from_vector, pose_distance, PoseVector};
    /// let k = Camera::default().intrinsics();
    /// let square = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(x, y)| Point3::new(0.05 * x, 0.05 * y, 0.0));
    /// let truth = pose_from_vector(&PoseVector::new(0.02, -0.01, 0.5, 0.3, 0.4, -0.2));
    /// let image: Vec<_> = square.iter().map(|p| k.project(&(truth * p))).collect();
    /// let est = Ippe::new().estimate(&k, &square, &image).unwrap();
    /// let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
    /// assert!(dt < 1e-9 && dr < 1e-9);
    /// // the other planar pose, which reprojects worse
    /// let flip = est.alternative.unwrap();
    /// assert!(flip.reprojection_rms_px > est.reprojection_rms_px.unwrap());
    /// ```
    pub fn new() -> Self {
        Ippe
    }
}

const MIN_POINTS: usize = 4;

impl PoseEstimator for Ippe {
    fn name(&self) -> &'static str {
        "ippe"
    }

    fn estimate(
        &mut self,
        intrinsics: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
    ) -> Result<PoseEstimate, EstimateError> {
        let name = self.name();
        check_input(name, MIN_POINTS, intrinsics, object_points, image_points)?;
        let [first, second] = ippe_poses(intrinsics, object_points, image_points, name)?;
        // rank by reprojection error; a pose with points behind the camera ranks last
        let error = |pose: &Pose| squared_reprojection(intrinsics, pose, object_points, image_points);
        let (best, other) = match (error(&first), error(&second)) {
            (Some(e1), Some(e2)) if e2 < e1 => (second, Some(first)),
            (Some(_), _) => (first, Some(second)),
            (None, Some(_)) => (second, None),
            (None, None) => return Err(EstimateError::BehindCamera),
        };
        let mut estimate = finish(intrinsics, best, object_points, image_points, 0)?;
        estimate.alternative = other
            .and_then(|pose| finish(intrinsics, pose, object_points, image_points, 0).ok())
            .map(|alt| AlternativePose {
                camera_from_target: alt.camera_from_target,
                reprojection_rms_px: alt.reprojection_rms_px.unwrap_or(f64::INFINITY),
            });
        Ok(estimate)
    }
}

/// IPPE's two poses on checked input (unranked).
fn ippe_poses(
    k: &Intrinsics,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
    name: &'static str,
) -> Result<[Pose; 2], EstimateError> {
    let frame = principal_frame(object_points)?;
    if !frame.planar {
        return Err(EstimateError::NotPlanar { method: name });
    }
    // the plane's frame: p = c + E·(a, b, 0)
    let e = Matrix3::from_columns(&frame.axes);
    let plane: Vec<Vector2<f64>> = object_points
        .iter()
        .map(|p| {
            let d = p.coords - frame.centroid;
            Vector2::new(frame.axes[0].dot(&d), frame.axes[1].dot(&d))
        })
        .collect();
    let image: Vec<Vector2<f64>> = image_points
        .iter()
        .map(|m| Vector2::new((m.x - k.cx) / k.fx, (m.y - k.cy) / k.fy))
        .collect();
    let h = homography(&plane, &image).ok_or(EstimateError::Degenerate {
        what: "the image points do not determine a homography",
    })?;
    // the Jacobian of the homography at the centroid (0, 0), and the centroid's image
    let v = Vector2::new(h[(0, 2)], h[(1, 2)]);
    let j = Matrix2::new(
        h[(0, 0)] - h[(2, 0)] * h[(0, 2)],
        h[(0, 1)] - h[(2, 1)] * h[(0, 2)],
        h[(1, 0)] - h[(2, 0)] * h[(1, 2)],
        h[(1, 1)] - h[(2, 1)] * h[(1, 2)],
    );
    let (r1, r2) = rotations(&v, &j).ok_or(EstimateError::Degenerate {
        what: "the image of the plane does not determine its orientation",
    })?;
    let mut poses = [Pose::identity(); 2];
    for (slot, r) in poses.iter_mut().zip([r1, r2]) {
        let t = translation(&plane, &image, &r).ok_or(EstimateError::Degenerate {
            what: "the image points do not determine a translation",
        })?;
        // p_c = R·Eᵀ(p − c) + t
        let rotation = r * e.transpose();
        let t = t - rotation * frame.centroid;
        if !(rotation.iter().chain(t.iter()).all(|x| x.is_finite())) {
            return Err(EstimateError::Degenerate {
                what: "the solution is not finite",
            });
        }
        *slot = Isometry3::from_parts(
            Translation3::from(t),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rotation)),
        );
    }
    Ok(poses)
}

/// The homography `(x, y, 1) ~ H·(a, b, 1)` with `H₃₃ = 1`, by linear least squares on
/// coordinates centred and scaled to unit RMS radius (Hartley's normalisation).
fn homography(plane: &[Vector2<f64>], image: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let n = plane.len() as f64;
    let rms =
        |pts: &[Vector2<f64>], c: &Vector2<f64>| (pts.iter().map(|p| (p - c).norm_squared()).sum::<f64>() / n).sqrt();
    let plane_scale = rms(plane, &Vector2::zeros());
    let mean = image.iter().fold(Vector2::zeros(), |s, p| s + p) / n;
    let image_scale = rms(image, &mean);
    if !(plane_scale > 0.0 && image_scale > 0.0 && plane_scale.is_finite() && image_scale.is_finite()) {
        return None;
    }
    let (sp, si) = (1.0 / plane_scale, 1.0 / image_scale);
    // normal equations of the 2n rows
    // [a b 1 0 0 0 −xa −xb]·h = x, [0 0 0 a b 1 −ya −yb]·h = y
    let mut ata = [[0.0; 8]; 8];
    let mut atb = [0.0; 8];
    for (p, m) in plane.iter().zip(image) {
        let (a, b) = (p.x * sp, p.y * sp);
        let (x, y) = ((m.x - mean.x) * si, (m.y - mean.y) * si);
        let rows = [
            ([a, b, 1.0, 0.0, 0.0, 0.0, -x * a, -x * b], x),
            ([0.0, 0.0, 0.0, a, b, 1.0, -y * a, -y * b], y),
        ];
        for (row, rhs) in rows {
            for i in 0..8 {
                for j in 0..8 {
                    ata[i][j] += row[i] * row[j];
                }
                atb[i] += row[i] * rhs;
            }
        }
    }
    let h = solve_spd(ata, atb)?;
    let normalised = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0);
    // undo the normalisations: H = T_image⁻¹ · H' · T_plane
    let t_plane = Matrix3::new(sp, 0.0, 0.0, 0.0, sp, 0.0, 0.0, 0.0, 1.0);
    let t_image_inv = Matrix3::new(image_scale, 0.0, mean.x, 0.0, image_scale, mean.y, 0.0, 0.0, 1.0);
    let full = t_image_inv * normalised * t_plane;
    let h33 = full[(2, 2)];
    (h33.abs() > 0.0 && full.iter().all(|x| x.is_finite())).then(|| full / h33)
}

/// IPPE's two rotations (plane frame → camera) from the image `v` of the plane's origin
/// and the homography's Jacobian `J` there (the paper's Algorithm 1).
fn rotations(v: &Vector2<f64>, j: &Matrix2<f64>) -> Option<(Matrix3<f64>, Matrix3<f64>)> {
    // R_v turns the optical axis onto the ray (v, 1): about the axis z × (v, 1)
    let t = v.norm();
    let rv = if t <= f64::EPSILON {
        Matrix3::identity()
    } else {
        let s = (v.norm_squared() + 1.0).sqrt();
        let (cos, sin) = (1.0 / s, t / s);
        let k = Matrix3::new(0.0, 0.0, v.x / t, 0.0, 0.0, v.y / t, -v.x / t, -v.y / t, 0.0);
        Matrix3::identity() + k * sin + k * k * (1.0 - cos)
    };
    let b = Matrix2::new(
        rv[(0, 0)] - v.x * rv[(2, 0)],
        rv[(0, 1)] - v.x * rv[(2, 1)],
        rv[(1, 0)] - v.y * rv[(2, 0)],
        rv[(1, 1)] - v.y * rv[(2, 1)],
    );
    let a = b.try_inverse()? * j;
    // γ: the largest singular value of A
    let aat = a * a.transpose();
    let gamma2 =
        0.5 * (aat[(0, 0)] + aat[(1, 1)] + ((aat[(0, 0)] - aat[(1, 1)]).powi(2) + 4.0 * aat[(0, 1)].powi(2)).sqrt());
    let gamma = gamma2.sqrt();
    if !(gamma > 0.0 && gamma.is_finite()) {
        return None;
    }
    let r22 = a / gamma;
    // the third row's first two entries b: I − R22ᵀR22 = b·bᵀ (clamped against rounding)
    let h = Matrix2::identity() - r22.transpose() * r22;
    let mut bvec = Vector2::new(h[(0, 0)].max(0.0).sqrt(), h[(1, 1)].max(0.0).sqrt());
    if h[(0, 1)] < 0.0 {
        bvec.y = -bvec.y;
    }
    // the third column from the cross product of the first two
    let col1 = Vector3::new(r22[(0, 0)], r22[(1, 0)], bvec.x);
    let col2 = Vector3::new(r22[(0, 1)], r22[(1, 1)], bvec.y);
    let d = col1.cross(&col2);
    let (c, a33) = (Vector2::new(d.x, d.y), d.z);
    let first = Matrix3::new(
        r22[(0, 0)],
        r22[(0, 1)],
        c.x,
        r22[(1, 0)],
        r22[(1, 1)],
        c.y,
        bvec.x,
        bvec.y,
        a33,
    );
    let second = Matrix3::new(
        r22[(0, 0)],
        r22[(0, 1)],
        -c.x,
        r22[(1, 0)],
        r22[(1, 1)],
        -c.y,
        -bvec.x,
        -bvec.y,
        a33,
    );
    Some((rv * first, rv * second))
}

/// The translation minimising the algebraic image error for a rotation `r` of the
/// plane's frame: for each point `q = R·(a, b, 0)`, the rows `t_x − x·t_z = x·q_z − q_x`
/// and `t_y − y·t_z = y·q_z − q_y`, solved through their 3 × 3 normal equations.
fn translation(plane: &[Vector2<f64>], image: &[Vector2<f64>], r: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let mut ata = [[0.0; 3]; 3];
    let mut atb = [0.0; 3];
    for (p, m) in plane.iter().zip(image) {
        let q = r.column(0) * p.x + r.column(1) * p.y;
        let rows = [([1.0, 0.0, -m.x], m.x * q.z - q.x), ([0.0, 1.0, -m.y], m.y * q.z - q.y)];
        for (row, rhs) in rows {
            for i in 0..3 {
                for j in 0..3 {
                    ata[i][j] += row[i] * row[j];
                }
                atb[i] += row[i] * rhs;
            }
        }
    }
    solve_spd(ata, atb).map(Vector3::from)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::PixelNoise;
    use crate::geometry::{pose_distance, pose_from_vector, PoseVector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    /// fx ≠ fy and an off-centre principal point, so swapped intrinsics would show.
    fn intrinsics() -> Intrinsics {
        Intrinsics {
            fx: 610.0,
            fy: 580.0,
            cx: 655.0,
            cy: 498.0,
        }
    }

    fn square() -> Vec<Point3<f64>> {
        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|&(u, v)| Point3::new(0.05 * u, 0.05 * v, 0.0))
            .collect()
    }

    /// A 3 × 3 grid on a plane that is not z = 0 in the object frame.
    fn tilted_grid() -> Vec<Point3<f64>> {
        let n = Vector3::new(0.3, -0.5, 0.8).normalize();
        let u = n.cross(&Vector3::x()).normalize();
        let w = n.cross(&u);
        (0..9)
            .map(|i| {
                let (a, b) = ((i % 3) as f64 - 1.0, (i / 3) as f64 - 1.0);
                Point3::from(u * (0.05 * a) + w * (0.04 * b) + Vector3::new(0.1, 0.0, -0.05))
            })
            .collect()
    }

    /// A pose that shows the plane with normal `n` (object frame) within `tilt` of
    /// face-on, `depth` ahead.
    fn facing_pose(rng: &mut ChaCha8Rng, object: &[Point3<f64>], depth: f64, tilt: f64) -> Pose {
        let frame = principal_frame(object).unwrap();
        let n = frame.axes[2];
        let face_on = UnitQuaternion::rotation_between(&n, &-Vector3::z()).unwrap_or_else(UnitQuaternion::identity);
        let spin = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.random_range(-PI..PI));
        let lean = UnitQuaternion::from_euler_angles(rng.random_range(-tilt..tilt), rng.random_range(-tilt..tilt), 0.0);
        let rotation = lean * spin * face_on;
        let centre = Vector3::new(
            rng.random_range(-0.2..0.2) * depth,
            rng.random_range(-0.2..0.2) * depth,
            depth,
        );
        Isometry3::from_parts(Translation3::from(centre - rotation * frame.centroid), rotation)
    }

    /// Noise-free planar targets within 57° of face-on: exact (measured worst 3.1e-14 m,
    /// 4.8e-13 rad over 2000 views), and the second pose reprojects worse.
    #[test]
    fn noise_free_planar_targets_are_exact() {
        let k = intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (mut worst_t, mut worst_r) = (0.0f64, 0.0f64);
        for object in [square(), tilted_grid()] {
            for _ in 0..1000 {
                let depth = rng.random_range(0.3..1.5);
                let truth = facing_pose(&mut rng, &object, depth, 1.0);
                let image: Vec<Point2<f64>> = object.iter().map(|p| k.project(&(truth * p))).collect();
                let est = Ippe::new().estimate(&k, &object, &image).unwrap();
                let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
                worst_t = worst_t.max(dt);
                worst_r = worst_r.max(dr);
                assert!(est.reprojection_rms_px.unwrap() < 1e-6);
                if let Some(alt) = est.alternative {
                    assert!(alt.reprojection_rms_px >= est.reprojection_rms_px.unwrap());
                }
            }
        }
        println!("worst {worst_t:e} m {worst_r:e} rad");
        assert!(worst_t < 1e-12 && worst_r < 1e-11);
    }

    /// The two solutions are the two poses a planar target cannot tell apart well: with
    /// 1 px noise on the 10 cm square 0.6–1.2 m away within 29° of face-on, the better
    /// of the two is always near the truth (measured: within 0.373 rad), and in some
    /// frames it is the second one — the ranking swaps, the pose "flips" (measured: 68
    /// of 500 frames).
    #[test]
    fn the_second_solution_is_the_flip() {
        let k = intrinsics();
        let noise = PixelNoise { sigma: 1.0 };
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let object = square();
        let (mut swaps, mut both_close, mut worst_better) = (0, 0, 0.0f64);
        let trials = 500;
        for _ in 0..trials {
            let depth = rng.random_range(0.6..1.2);
            let truth = facing_pose(&mut rng, &object, depth, 0.5);
            let image: Vec<Point2<f64>> = object
                .iter()
                .map(|p| noise.apply(k.project(&(truth * p)), &mut rng))
                .collect();
            let est = Ippe::new().estimate(&k, &object, &image).unwrap();
            let alt = est.alternative.expect("two solutions");
            let (_, r_est) = pose_distance(&est.camera_from_target, &truth);
            let (_, r_alt) = pose_distance(&alt.camera_from_target, &truth);
            worst_better = worst_better.max(r_est.min(r_alt));
            if r_alt < r_est {
                swaps += 1;
            }
            if r_est < 0.35 && r_alt < 0.35 {
                both_close += 1;
            }
        }
        println!("{swaps} swaps, {both_close} with both solutions near the truth, of {trials}; the better within {worst_better} rad");
        assert!(worst_better < 0.45, "{worst_better}");
        assert!((40..=100).contains(&swaps), "{swaps}");
    }

    #[test]
    fn non_planar_and_degenerate_targets_are_refused() {
        let k = intrinsics();
        let cube = crate::target::Target::cube(0.1).points3();
        let truth = pose_from_vector(&PoseVector::new(0.0, 0.0, 0.5, 0.1, 0.2, 0.3));
        let image: Vec<Point2<f64>> = cube.iter().map(|p| k.project(&(truth * p))).collect();
        assert_eq!(
            Ippe::new().estimate(&k, &cube, &image),
            Err(EstimateError::NotPlanar { method: "ippe" })
        );
        assert!(EstimateError::NotPlanar { method: "ippe" }
            .to_string()
            .contains("coplanar"));
        let line: Vec<Point3<f64>> = (0..5).map(|i| Point3::new(0.02 * i as f64, 0.0, 0.0)).collect();
        assert!(matches!(
            Ippe::new().estimate(&k, &line, &image[..5]),
            Err(EstimateError::Degenerate { .. })
        ));
        assert!(matches!(
            Ippe::new().estimate(&k, &square()[..3], &image[..3]),
            Err(EstimateError::InsufficientCorrespondences { required: 4, .. })
        ));
        // every image point at the same pixel: an error, not a NaN
        let same = vec![Point2::new(640.0, 512.0); 4];
        assert!(Ippe::new().estimate(&k, &square(), &same).is_err());
    }
}
