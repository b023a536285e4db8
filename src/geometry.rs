//! Poses, the paper's roll–pitch–yaw convention, θu, and small helpers on nalgebra types.
//!
//! # Frame naming convention (used everywhere in vservo)
//!
//! A rigid transform is named `a_from_b`: it maps the coordinates of a point in frame
//! `b` to its coordinates in frame `a`, `p_a = a_from_b * p_b`. Transforms compose
//! like matrices: `a_from_c = a_from_b * b_from_c`. The paper's `T_o^C` (the pose of
//! the object in the camera frame, eq. 1: `P^c = R·P^o + T`) is `camera_from_target`.
//!
//! Frames: `base` (robot base, z up), `flange` (the arm's last DH frame, the paper's
//! end effector E), `camera` (optical centre, x right, y down, z along the optical
//! axis), `target` (the observed object, the cube's centre), `world` (the 3-D scene of
//! a recording: the robot base, or the target when there is no robot).

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};

/// A rigid transform `a_from_b` (see the module documentation for the naming).
pub type Pose = Isometry3<f64>;

/// The paper's pose vector `w = [X, Y, Z, roll ø, pitch α, yaw φ]` (metres, radians).
pub type PoseVector = Vector6<f64>;

/// The paper's rotation of eq. (1): `R(ø, α, φ) = Rz(ø) · Ry(α) · Rx(φ)`.
///
/// Roll `ø` turns about z (the optical axis), pitch `α` about y, yaw `φ` about x.
///
/// ```
/// use vservo::geometry::rotation_from_rpy;
/// let r = rotation_from_rpy(0.3, 0.0, 0.0);
/// // a pure roll turns about z
/// assert!((r[(0, 0)] - 0.3f64.cos()).abs() < 1e-12 && r[(2, 2)] == 1.0);
/// ```
pub fn rotation_from_rpy(roll: f64, pitch: f64, yaw: f64) -> Rotation3<f64> {
    let (s_r, c_r) = roll.sin_cos();
    let (s_p, c_p) = pitch.sin_cos();
    let (s_y, c_y) = yaw.sin_cos();
    Rotation3::from_matrix_unchecked(Matrix3::new(
        c_r * c_p,
        c_r * s_p * s_y - s_r * c_y,
        c_r * s_p * c_y + s_r * s_y,
        s_r * c_p,
        s_r * s_p * s_y + c_r * c_y,
        s_r * s_p * c_y - c_r * s_y,
        -s_p,
        c_p * s_y,
        c_p * c_y,
    ))
}

/// Inverse of [`rotation_from_rpy`]: `[roll, pitch, yaw]` with pitch in [−π/2, π/2].
///
/// At pitch = ±π/2 (gimbal lock) roll and yaw are not separable; yaw is then set to 0.
pub fn rpy_from_rotation(r: &Rotation3<f64>) -> [f64; 3] {
    let m = r.matrix();
    let pitch = (-m[(2, 0)]).atan2((m[(0, 0)].powi(2) + m[(1, 0)].powi(2)).sqrt());
    if m[(0, 0)].abs() < 1e-12 && m[(1, 0)].abs() < 1e-12 {
        // gimbal lock: R = Rz(roll ∓ yaw)·Ry(±π/2); put everything in roll
        let roll = (-m[(0, 1)]).atan2(m[(1, 1)]);
        return [roll, pitch, 0.0];
    }
    let roll = m[(1, 0)].atan2(m[(0, 0)]);
    let yaw = m[(2, 1)].atan2(m[(2, 2)]);
    [roll, pitch, yaw]
}

/// A pose from the paper's pose vector `[X, Y, Z, roll, pitch, yaw]`.
pub fn pose_from_vector(w: &PoseVector) -> Pose {
    let rotation = rotation_from_rpy(w[3], w[4], w[5]);
    Isometry3::from_parts(
        Translation3::new(w[0], w[1], w[2]),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// The paper's pose vector `[X, Y, Z, roll, pitch, yaw]` of a pose.
pub fn vector_from_pose(pose: &Pose) -> PoseVector {
    let t = pose.translation.vector;
    let [roll, pitch, yaw] = rpy_from_rotation(&pose.rotation.to_rotation_matrix());
    PoseVector::new(t.x, t.y, t.z, roll, pitch, yaw)
}

/// `[t, θu]` of a pose: translation and the rotation as axis × angle, θ ∈ [0, π]
/// (the "total rotation angle form" of eq. 26).
pub fn translation_theta_u(pose: &Pose) -> Vector6<f64> {
    let t = pose.translation.vector;
    let tu = pose.rotation.scaled_axis();
    Vector6::new(t.x, t.y, t.z, tu.x, tu.y, tu.z)
}

/// Wrap an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

/// `wrap_angle(a)` when `is_angle`, else `a` (for mixed translation/angle vectors).
pub fn wrap_angle_if(is_angle: bool, a: f64) -> f64 {
    if is_angle {
        wrap_angle(a)
    } else {
        a
    }
}

/// Component-wise difference of two pose vectors, angles wrapped to (−π, π].
pub fn pose_vector_error(estimate: &PoseVector, truth: &PoseVector) -> PoseVector {
    let mut e = estimate - truth;
    for i in 3..6 {
        e[i] = wrap_angle(e[i]);
    }
    e
}

/// Translation distance (m) and rotation angle (rad) between two poses.
pub fn pose_distance(a: &Pose, b: &Pose) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle())
}

/// The skew-symmetric matrix `[v]×`, with `[v]× w = v × w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The rotation nearest (in the Frobenius norm) to a 3×3 matrix, by SVD (Procrustes).
/// Returns `None` when the matrix has no well-defined nearest rotation (rank < 2 or
/// non-finite entries).
pub fn nearest_rotation(m: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    if !m.iter().all(|x| x.is_finite()) {
        return None;
    }
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    if svd.singular_values[1] <= 1e-12 * svd.singular_values[0].max(1e-300) {
        return None;
    }
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Some(Rotation3::from_matrix_unchecked(u * d * v_t))
}

/// True when every component of the pose is a finite number.
pub fn pose_is_finite(pose: &Pose) -> bool {
    pose.translation.vector.iter().all(|x| x.is_finite()) && pose.rotation.coords.iter().all(|x| x.is_finite())
}

/// The rigid motion of a body that moves for unit time with the constant twist `[v; ω]`
/// expressed in its own (moving) frame: the SE(3) exponential, `start_from_end`.
/// Rotation `exp([ω]×)`, translation `V·v` with
/// `V = I + (1 − cos θ)/θ²·[ω]× + (θ − sin θ)/θ³·[ω]×²`, θ = ‖ω‖ (series near 0).
/// Scale `v` and `ω` by a duration to move for that long.
pub fn pose_from_twist(v: &Vector3<f64>, w: &Vector3<f64>) -> Pose {
    let theta = w.norm();
    let k = skew(w);
    let (a, b) = if theta < 1e-6 {
        let t2 = theta * theta;
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t2 = theta * theta;
        ((1.0 - theta.cos()) / t2, (theta - theta.sin()) / (t2 * theta))
    };
    let v_matrix = Matrix3::identity() + k * a + k * k * b;
    Isometry3::from_parts(Translation3::from(v_matrix * v), UnitQuaternion::from_scaled_axis(*w))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `pose_from_twist` composes: n steps of twist/n are one step of the twist, and a
    /// tiny step moves as the twist says (velocity v and angular velocity ω, own frame).
    #[test]
    fn pose_from_twist_is_the_exponential() {
        let v = Vector3::new(0.3, -0.2, 0.5);
        let w = Vector3::new(0.4, 1.1, -0.7);
        let whole = pose_from_twist(&v, &w);
        let n = 1000;
        let step = pose_from_twist(&(v / n as f64), &(w / n as f64));
        let mut composed = Pose::identity();
        for _ in 0..n {
            composed *= step;
        }
        let d = whole.inverse() * composed;
        assert!(d.translation.vector.norm() < 1e-12 && d.rotation.angle() < 1e-12);
        let h = 1e-7;
        let tiny = pose_from_twist(&(v * h), &(w * h));
        assert!((tiny.translation.vector / h - v).norm() < 1e-6);
        assert!((tiny.rotation.scaled_axis() / h - w).norm() < 1e-6);
        // the series near θ = 0 joins the closed form
        let small = Vector3::new(1e-7, -2e-7, 3e-7);
        let a = pose_from_twist(&v, &small);
        let b = pose_from_twist(&v, &(small * 1.0000001));
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-12);
    }
    use std::f64::consts::FRAC_PI_2;

    /// Eq. (1) is Rz(ø)·Ry(α)·Rx(φ): nalgebra's elementary rotations composed, an
    /// independent route to the matrix. (The test this replaces compared the
    /// implementation with the printed matrix typed in as the same expression, which
    /// could not fail; the printed matrix at given angles, evaluated outside vservo, is
    /// the next test.)
    #[test]
    fn eq1_matrix_is_rz_ry_rx() {
        for &(ro, al, ph) in &[(0.3, -0.7, 1.1), (-2.0, 0.4, -0.2), (1.0, 1.2, 3.0)] {
            let r = rotation_from_rpy(ro, al, ph);
            let composed = Rotation3::from_axis_angle(&Vector3::z_axis(), ro)
                * Rotation3::from_axis_angle(&Vector3::y_axis(), al)
                * Rotation3::from_axis_angle(&Vector3::x_axis(), ph);
            assert!((r.matrix() - composed.matrix()).norm() < 1e-14);
        }
    }

    /// The printed matrix of eq. (1) evaluated outside vservo and typed in, so that the
    /// check does not share an expression with the implementation: (ø, α, φ) = (30°,
    /// 45°, 60°) by hand in Python's `math`, 15 decimals; and the elementary rotations,
    /// which say which axis each angle turns about (roll about the optical axis z).
    #[test]
    // the typed values are the point: 0.7071… is −sin 45°, not a constant to name
    #[allow(clippy::approx_constant)]
    fn eq1_matrix_at_given_angles_matches_values_computed_independently() {
        let r = rotation_from_rpy(30f64.to_radians(), 45f64.to_radians(), 60f64.to_radians());
        #[rustfmt::skip]
        let expected = Matrix3::new(
            0.612372435695795, 0.280330085889911, 0.739198919740117,
            0.353553390593274, 0.739198919740117, -0.573223304703363,
            -0.707106781186547, 0.612372435695795, 0.353553390593274,
        );
        assert!((r.matrix() - expected).abs().max() < 1e-14, "{}", r.matrix());
        let quarter = FRAC_PI_2;
        #[rustfmt::skip]
        let cases = [
            // roll 90°: x turns onto y, about z
            ((quarter, 0.0, 0.0), Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)),
            // pitch 90°: z turns onto x, about y
            ((0.0, quarter, 0.0), Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0)),
            // yaw 90°: y turns onto z, about x
            ((0.0, 0.0, quarter), Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0)),
            // roll then pitch: Rz(90°)·Ry(90°), the order of eq. (1)
            ((quarter, quarter, 0.0), Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.0)),
        ];
        for ((ro, al, ph), m) in cases {
            let r = rotation_from_rpy(ro, al, ph);
            assert!(
                (r.matrix() - m).abs().max() < 1e-15,
                "({ro}, {al}, {ph}): {}",
                r.matrix()
            );
        }
    }

    #[test]
    fn rpy_round_trip() {
        for i in 0..200 {
            let x = i as f64;
            let roll = wrap_angle(x * 0.37 - 3.0);
            let pitch = (x * 0.11).sin() * (FRAC_PI_2 - 1e-3);
            let yaw = wrap_angle(x * 0.53 + 1.0);
            let [r2, p2, y2] = rpy_from_rotation(&rotation_from_rpy(roll, pitch, yaw));
            assert!(wrap_angle(r2 - roll).abs() < 1e-9, "roll {roll} -> {r2}");
            assert!((p2 - pitch).abs() < 1e-9);
            assert!(wrap_angle(y2 - yaw).abs() < 1e-9);
        }
    }

    #[test]
    fn gimbal_lock_gives_the_same_rotation() {
        let r = rotation_from_rpy(0.4, FRAC_PI_2, 0.3);
        let [a, b, c] = rpy_from_rotation(&r);
        assert!((rotation_from_rpy(a, b, c).matrix() - r.matrix()).norm() < 1e-9);
    }

    #[test]
    fn pose_vector_round_trip_and_eq1() {
        let w = PoseVector::new(0.1, -0.2, 0.6, 0.3, -0.2, 0.5);
        let pose = pose_from_vector(&w);
        assert!((vector_from_pose(&pose) - w).norm() < 1e-12);
        // P^c = R·P^o + T (eq. 1)
        let p_o = nalgebra::Point3::new(0.05, -0.05, 0.05);
        let expected = rotation_from_rpy(w[3], w[4], w[5]) * p_o + Vector3::new(w[0], w[1], w[2]);
        assert!(((pose * p_o) - expected).norm() < 1e-12);
    }

    #[test]
    fn wrap_angle_range() {
        for &a in &[-7.0, -3.2, -std::f64::consts::PI, 0.0, 3.2, 7.0, 100.0] {
            let w = wrap_angle(a);
            assert!(w > -std::f64::consts::PI - 1e-15 && w <= std::f64::consts::PI);
            assert!(
                ((a - w) / std::f64::consts::TAU).fract().abs() < 1e-9
                    || (1.0 - ((a - w) / std::f64::consts::TAU).fract().abs()) < 1e-9
            );
        }
    }

    #[test]
    fn nearest_rotation_recovers_a_rotation() {
        let r = rotation_from_rpy(0.2, 0.3, -0.4);
        let noisy = r.matrix() * 1.3;
        let n = nearest_rotation(&noisy).unwrap();
        assert!((n.matrix() - r.matrix()).norm() < 1e-12);
        assert!(nearest_rotation(&Matrix3::zeros()).is_none());
    }
}
