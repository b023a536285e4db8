//! A general serial arm of revolute joints in standard (distal) Denavit–Hartenberg form:
//! forward kinematics and the geometric Jacobian.
//!
//! Link `i` (1-based) carries the transform
//! `link(i−1)_from_link(i) = Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)`, with
//! `θ_i = q_i + theta_offset_i`; joint `i` turns about the z axis of frame `i − 1`.
//! The flange (the paper's end effector E) is the last DH frame. Forward kinematics is
//! the paper's eq. (3), the geometric Jacobian its eq. (4)–(7):
//! column `i` is `[z_{i−1} × (o_n − o_{i−1}); z_{i−1}]` in the base frame, mapping
//! joint rates to `[v; ω]` of the flange origin.

use super::{JointLimits, RobotError};
use crate::geometry::Pose;
use nalgebra::{Isometry3, Matrix6xX, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// One link of a standard (distal) DH table: metres and radians.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhLink {
    /// Twist α_i about x_i (rad).
    pub alpha: f64,
    /// Link length a_i along x_i (m).
    pub a: f64,
    /// Link offset d_i along z_{i−1} (m).
    pub d: f64,
    /// Constant added to the joint variable: θ_i = q_i + theta_offset (rad). Default 0.
    #[serde(default)]
    pub theta_offset: f64,
}

impl DhLink {
    /// `link(i−1)_from_link(i)` at joint value `q` (rad).
    ///
    /// ```
    /// use vservo::robot::DhLink;
    /// let l = DhLink { alpha: 0.0, a: 0.3, d: 0.1, theta_offset: 0.0 };
    /// let t = l.transform(std::f64::consts::FRAC_PI_2);
    /// assert!((t.translation.vector - nalgebra::Vector3::new(0.0, 0.3, 0.1)).norm() < 1e-15);
    /// ```
    pub fn transform(&self, q: f64) -> Pose {
        let theta = q + self.theta_offset;
        let (s, c) = theta.sin_cos();
        let (sa, ca) = (0.5 * self.alpha).sin_cos();
        let (sh, ch) = (0.5 * theta).sin_cos();
        // Rz(θ)·Rx(α) as a quaternion: (ch + sh k)(ca + sa i)
        let rot = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(ch * ca, ch * sa, sh * sa, sh * ca));
        Isometry3::from_parts(Translation3::new(self.a * c, self.a * s, self.d), rot)
    }

    fn is_finite(&self) -> bool {
        self.alpha.is_finite() && self.a.is_finite() && self.d.is_finite() && self.theta_offset.is_finite()
    }
}

/// The serialised form of [`SerialArm`], validated by `SerialArm::try_from`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialArmSpec {
    /// The DH table, base to flange.
    pub links: Vec<DhLink>,
    /// The joint limits (one per link).
    pub limits: JointLimits,
}

/// A serial arm of revolute joints: a DH table and its joint limits.
///
/// The model holds no configuration: every kinematic function takes the DH joint
/// angles `q` (rad) and is pure. Functions taking `q` panic when `q.len() != dof()`
/// (like nalgebra on mismatched dimensions); check configurations that come from user
/// input with [`SerialArm::check_configuration`] first (as [`super::ArmRobot::new`] does).
///
/// ```
/// use vservo::robot::catalyst5t;
/// let arm = catalyst5t::arm();
/// let j = arm.jacobian(&catalyst5t::READY);
/// assert_eq!((j.nrows(), j.ncols()), (6, 5));
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SerialArmSpec", into = "SerialArmSpec")]
pub struct SerialArm {
    links: Vec<DhLink>,
    limits: JointLimits,
}

impl SerialArm {
    /// A validated arm: at least one link, finite parameters, one limit per link.
    pub fn new(links: Vec<DhLink>, limits: JointLimits) -> Result<Self, RobotError> {
        if links.is_empty() {
            return Err(RobotError::NoJoints);
        }
        if links.iter().any(|l| !l.is_finite()) {
            return Err(RobotError::NonFinite { what: "DH table" });
        }
        if limits.dof() != links.len() {
            return Err(RobotError::DimensionMismatch {
                what: "joint limits",
                expected: links.len(),
                actual: limits.dof(),
            });
        }
        Ok(Self { links, limits })
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.links.len()
    }

    /// The DH table, base to flange.
    pub fn links(&self) -> &[DhLink] {
        &self.links
    }

    /// The joint limits.
    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    /// Ok when `q` has `dof()` finite entries (limits are not checked here).
    pub fn check_configuration(&self, q: &[f64]) -> Result<(), RobotError> {
        if q.len() != self.dof() {
            return Err(RobotError::DimensionMismatch {
                what: "joint configuration",
                expected: self.dof(),
                actual: q.len(),
            });
        }
        if q.iter().any(|x| !x.is_finite()) {
            return Err(RobotError::NonFinite {
                what: "joint configuration",
            });
        }
        Ok(())
    }

    fn assert_len(&self, q: &[f64]) {
        assert_eq!(
            q.len(),
            self.dof(),
            "joint configuration of length {} for a {}-joint arm",
            q.len(),
            self.dof()
        );
    }

    /// `base_from_link_i` for i = 0..=n: index 0 is the base itself (identity), index
    /// n the flange.
    pub fn link_frames(&self, q: &[f64]) -> Vec<Pose> {
        self.assert_len(q);
        let mut frames = Vec::with_capacity(self.dof() + 1);
        let mut t = Pose::identity();
        frames.push(t);
        for (link, &qi) in self.links.iter().zip(q) {
            t *= link.transform(qi);
            frames.push(t);
        }
        frames
    }

    /// The flange pose in the base frame (eq. 3).
    pub fn base_from_flange(&self, q: &[f64]) -> Pose {
        self.assert_len(q);
        self.links
            .iter()
            .zip(q)
            .fold(Pose::identity(), |t, (link, &qi)| t * link.transform(qi))
    }

    /// The geometric Jacobian at the flange origin in the base frame, rows `[v; ω]`
    /// (eq. 4–7): `[v; ω] = J(q)·q̇` with q̇ the DH joint rates.
    pub fn jacobian(&self, q: &[f64]) -> Matrix6xX<f64> {
        self.flange_and_jacobian(q).1
    }

    /// The flange pose and the Jacobian in one pass of forward kinematics.
    pub fn flange_and_jacobian(&self, q: &[f64]) -> (Pose, Matrix6xX<f64>) {
        self.assert_len(q);
        let n = self.dof();
        // axes and origins of frames 0..n-1 (joint i+1 turns about z of frame i), kept
        // in the Jacobian's columns (axis below, origin above) until the flange is known
        let mut j = Matrix6xX::zeros(n);
        let mut t = Pose::identity();
        for (i, (link, &qi)) in self.links.iter().zip(q).enumerate() {
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&t.translation.vector);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&(t.rotation * Vector3::z()));
            t *= link.transform(qi);
        }
        let o_n = t.translation.vector;
        for i in 0..n {
            let o: Vector3<f64> = j.fixed_view::<3, 1>(0, i).into_owned();
            let z: Vector3<f64> = j.fixed_view::<3, 1>(3, i).into_owned();
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&z.cross(&(o_n - o)));
        }
        (t, j)
    }

    /// The Jacobian with respect to the controller joint rates, `J_c = J·C⁻¹`, so that
    /// `[v; ω] = J_c·ċ`.
    pub fn controller_jacobian(&self, q: &[f64]) -> Matrix6xX<f64> {
        let j = self.jacobian(q);
        j * self.limits.dh_from_controller()
    }
}

impl TryFrom<SerialArmSpec> for SerialArm {
    type Error = RobotError;
    fn try_from(s: SerialArmSpec) -> Result<Self, RobotError> {
        SerialArm::new(s.links, s.limits)
    }
}

impl From<SerialArm> for SerialArmSpec {
    fn from(a: SerialArm) -> Self {
        SerialArmSpec {
            links: a.links,
            limits: a.limits,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::robot::catalyst5t;
    use nalgebra::DMatrix;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_2, PI};

    /// A Puma-560-like 6-joint table (Corke's standard DH parameters).
    pub(crate) fn puma_like() -> SerialArm {
        let l = |alpha: f64, a: f64, d: f64| DhLink {
            alpha,
            a,
            d,
            theta_offset: 0.0,
        };
        let links = vec![
            l(FRAC_PI_2, 0.0, 0.0),
            l(0.0, 0.4318, 0.0),
            l(-FRAC_PI_2, 0.0203, 0.15005),
            l(FRAC_PI_2, 0.0, 0.4318),
            l(-FRAC_PI_2, 0.0, 0.0),
            l(0.0, 0.0, 0.0),
        ];
        let limits = JointLimits::new(vec![-PI; 6], vec![PI; 6], vec![3.0; 6], DMatrix::identity(6, 6)).unwrap();
        SerialArm::new(links, limits).unwrap()
    }

    /// Central finite differences of FK: linear part from the positions, angular part
    /// from the rotation difference `log(R(q+h)·R(q−h)ᵀ)/(2h)`.
    fn fd_jacobian(arm: &SerialArm, q: &[f64], h: f64) -> Matrix6xX<f64> {
        let mut j = Matrix6xX::zeros(arm.dof());
        for i in 0..arm.dof() {
            let mut qp = q.to_vec();
            let mut qm = q.to_vec();
            qp[i] += h;
            qm[i] -= h;
            let tp = arm.base_from_flange(&qp);
            let tm = arm.base_from_flange(&qm);
            let lin = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let ang = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&ang);
        }
        j
    }

    fn check_jacobian(arm: &SerialArm, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut worst: f64 = 0.0;
        for _ in 0..100 {
            let q: Vec<f64> = (0..arm.dof()).map(|_| rng.random_range(-PI..PI)).collect();
            let j = arm.jacobian(&q);
            let fd = fd_jacobian(arm, &q, 1e-5);
            worst = worst.max((j - fd).abs().max());
        }
        assert!(worst < 1e-6, "Jacobian vs finite differences: {worst:e}");
    }

    #[test]
    fn catalyst_jacobian_matches_finite_differences() {
        check_jacobian(&catalyst5t::arm(), 1);
    }

    #[test]
    fn generic_six_joint_arm_jacobian_matches_finite_differences() {
        check_jacobian(&puma_like(), 2);
    }

    #[test]
    fn theta_offset_is_honoured_and_jacobian_unchanged() {
        let mut links = catalyst5t::links();
        links[1].theta_offset = 0.3;
        let arm = SerialArm::new(links, catalyst5t::limits()).unwrap();
        let q = [0.1, 0.2, -0.4, 0.3, 0.5];
        let mut q2 = q;
        q2[1] += 0.3;
        let a = arm.base_from_flange(&q);
        let b = catalyst5t::arm().base_from_flange(&q2);
        assert!((a.to_homogeneous() - b.to_homogeneous()).norm() < 1e-14);
        check_jacobian(&arm, 3);
    }

    #[test]
    fn link_frames_are_consistent() {
        let arm = puma_like();
        let q = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6];
        let frames = arm.link_frames(&q);
        assert_eq!(frames.len(), 7);
        assert_eq!(frames[0], Pose::identity());
        let f = arm.base_from_flange(&q);
        assert!((frames[6].to_homogeneous() - f.to_homogeneous()).norm() < 1e-15);
        let (f2, _) = arm.flange_and_jacobian(&q);
        assert!((f2.to_homogeneous() - f.to_homogeneous()).norm() < 1e-15);
        // the DH transform equals the product of elementary transforms
        let l = arm.links()[2];
        let th = 0.7;
        let expected = Isometry3::rotation(Vector3::z() * th)
            * Isometry3::translation(0.0, 0.0, l.d)
            * Isometry3::translation(l.a, 0.0, 0.0)
            * Isometry3::rotation(Vector3::x() * l.alpha);
        assert!((l.transform(th).to_homogeneous() - expected.to_homogeneous()).norm() < 1e-15);
    }

    #[test]
    fn serial_arm_serde_and_validation() {
        let arm = catalyst5t::arm();
        let json = serde_json::to_string(&arm).unwrap();
        let back: SerialArm = serde_json::from_str(&json).unwrap();
        // serde_json parses floats to within an ulp or so
        assert_eq!(back.links(), arm.links());
        let (a, b) = (back.limits(), arm.limits());
        for (x, y) in [
            (a.lower(), b.lower()),
            (a.upper(), b.upper()),
            (a.max_speed(), b.max_speed()),
        ] {
            assert!(x.iter().zip(y).all(|(u, v)| (u - v).abs() < 1e-14));
        }
        assert_eq!(a.controller_from_dh(), b.controller_from_dh());
        let bad = r#"{"links":[{"alpha":0,"a":1,"d":0,"twist":2}],
                      "limits":{"lower":[-1],"upper":[1],"max_speed":[1]}}"#;
        assert!(serde_json::from_str::<SerialArm>(bad).is_err());
        let mismatch = r#"{"links":[{"alpha":0,"a":1,"d":0}],
                      "limits":{"lower":[-1,-1],"upper":[1,1],"max_speed":[1,1]}}"#;
        assert!(serde_json::from_str::<SerialArm>(mismatch).is_err());
        let ok = r#"{"links":[{"alpha":0,"a":1,"d":0}],
                      "limits":{"lower":[-1],"upper":[1],"max_speed":[1]}}"#;
        let one: SerialArm = serde_json::from_str(ok).unwrap();
        assert!((one.base_from_flange(&[FRAC_PI_2]).translation.vector.y - 1.0).abs() < 1e-15);
        assert!(arm.check_configuration(&[0.0; 4]).is_err());
        assert!(arm.check_configuration(&[0.0, 0.0, f64::INFINITY, 0.0, 0.0]).is_err());
    }
}
