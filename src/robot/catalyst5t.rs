//! The CRS Catalyst-5T arm: DH table, joint limits, speeds and the eye-in-hand mount.
//!
//! Table 1 of the paper (Abdelhameed et al. 2016) did not survive text extraction; the
//! geometry is the CRS A255 controller's forward kinematics (`docs/design.md`, "The CRS
//! Catalyst-5T"), standard DH:
//!
//! | joint | α | a (m) | d (m) | θ offset |
//! |---|---|---|---|---|
//! | 1 waist | +90° | 0 | 0.254 | 0 |
//! | 2 shoulder | 0 | 0.254 | 0 | 0 |
//! | 3 elbow | 0 | 0.254 | 0 | 0 |
//! | 4 wrist pitch | +90° | 0 | 0 | 0 |
//! | 5 wrist roll | 0 | 0 | 0.051 (flange) | 0 |
//!
//! The controller counts the elbow and the wrist pitch absolutely:
//! CRS1 = θ1, CRS2 = θ2, CRS3 = θ2 + θ3, CRS4 = θ2 + θ3 + θ4, CRS5 = θ5, and its limits
//! and maximum speeds apply to those angles. CRS3 is the forearm's elevation above the
//! horizontal, and CRS4 = 0 points the tool (flange z) straight down whatever the arm's
//! pose. Limits and speeds come from a public model of unstated provenance: they are the
//! defaults here, in this one file, and a scenario may override them
//! ([`arm_with_limits`], [`JointLimits::new`]).

use super::{DhLink, JointLimits, RobotError, SerialArm};
use crate::geometry::Pose;
use nalgebra::DMatrix;
use std::f64::consts::FRAC_PI_2;

/// Number of joints.
pub const DOF: usize = 5;

/// The DH table (metres, radians).
pub const DH_TABLE: [DhLink; DOF] = [
    DhLink {
        alpha: FRAC_PI_2,
        a: 0.0,
        d: 0.254,
        theta_offset: 0.0,
    },
    DhLink {
        alpha: 0.0,
        a: 0.254,
        d: 0.0,
        theta_offset: 0.0,
    },
    DhLink {
        alpha: 0.0,
        a: 0.254,
        d: 0.0,
        theta_offset: 0.0,
    },
    DhLink {
        alpha: FRAC_PI_2,
        a: 0.0,
        d: 0.0,
        theta_offset: 0.0,
    },
    DhLink {
        alpha: 0.0,
        a: 0.0,
        d: 0.051,
        theta_offset: 0.0,
    },
];

/// Lower limits of the CRS joint angles J1…J5 (degrees).
pub const LOWER_DEG: [f64; DOF] = [-180.0, 0.0, -125.0, -110.0, -180.0];

/// Upper limits of the CRS joint angles J1…J5 (degrees).
pub const UPPER_DEG: [f64; DOF] = [180.0, 110.0, 0.0, 110.0, 180.0];

/// Maximum speeds of the CRS joints J1…J5 (degrees per second).
pub const MAX_SPEED_DEG_S: [f64; DOF] = [210.0, 210.0, 210.0, 551.0, 1102.0];

/// The "Ready" configuration in DH angles (rad): q = (0, 90°, −90°, 0, 0). The flange is
/// then at (0.254, 0, 0.457) m with the tool pointing down.
pub const READY: [f64; DOF] = [0.0, FRAC_PI_2, -FRAC_PI_2, 0.0, 0.0];

/// Distance of the camera's optical centre along the flange z axis (m), default mount.
pub const CAMERA_OFFSET_M: f64 = 0.05;

/// The CRS angle map `C` (row i gives CRS(i+1) from θ1…θ5).
pub fn controller_from_dh() -> DMatrix<f64> {
    DMatrix::from_row_slice(
        DOF,
        DOF,
        &[
            1.0, 0.0, 0.0, 0.0, 0.0, //
            0.0, 1.0, 0.0, 0.0, 0.0, //
            0.0, 1.0, 1.0, 0.0, 0.0, //
            0.0, 1.0, 1.0, 1.0, 0.0, //
            0.0, 0.0, 0.0, 0.0, 1.0,
        ],
    )
}

/// The DH table as a vector.
pub fn links() -> Vec<DhLink> {
    DH_TABLE.to_vec()
}

/// The default limits in CRS angles (radians, rad/s) with the CRS angle map.
pub fn limits() -> JointLimits {
    let rad = |d: &[f64; DOF]| d.iter().map(|x| x.to_radians()).collect::<Vec<_>>();
    match JointLimits::new(
        rad(&LOWER_DEG),
        rad(&UPPER_DEG),
        rad(&MAX_SPEED_DEG_S),
        controller_from_dh(),
    ) {
        Ok(l) => l,
        // the constants above are valid; a test holds this
        Err(e) => unreachable!("built-in Catalyst-5T limits are invalid: {e}"),
    }
}

/// The Catalyst-5T with its default limits.
///
/// ```
/// let arm = vservo::robot::catalyst5t::arm();
/// assert_eq!(arm.dof(), 5);
/// ```
pub fn arm() -> SerialArm {
    match SerialArm::new(links(), limits()) {
        Ok(a) => a,
        Err(e) => unreachable!("built-in Catalyst-5T model is invalid: {e}"),
    }
}

/// The Catalyst-5T geometry with other limits (for a scenario's override). The limits
/// are in CRS angles; build them with [`controller_from_dh`] as their map.
pub fn arm_with_limits(limits: JointLimits) -> Result<SerialArm, RobotError> {
    SerialArm::new(links(), limits)
}

/// The default eye-in-hand mount `flange_from_camera` (the paper's T_C^E): camera axes
/// aligned with the flange frame, optical centre [`CAMERA_OFFSET_M`] along flange z, so
/// the camera looks along the tool axis.
pub fn flange_from_camera() -> Pose {
    Pose::translation(0.0, 0.0, CAMERA_OFFSET_M)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn ready_pose_flange_position_and_tool_down() {
        let arm = arm();
        let t = arm.base_from_flange(&READY);
        assert!(
            (t.translation.vector - Vector3::new(0.254, 0.0, 0.457)).norm() < 1e-12,
            "flange at {:?}",
            t.translation.vector
        );
        let tool_z = t.rotation * Vector3::z();
        assert!((tool_z - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        // the camera looks down too, 5 cm below the flange
        let cam = t * flange_from_camera();
        assert!((cam.translation.vector - Vector3::new(0.254, 0.0, 0.407)).norm() < 1e-12);
    }

    #[test]
    fn crs_angle_map_and_round_trip() {
        let l = limits();
        let q = [0.1, 0.2, -0.5, 0.3, -0.7];
        let c = l.controller_angles(&q);
        let expected = [0.1, 0.2, 0.2 - 0.5, 0.2 - 0.5 + 0.3, -0.7];
        for (a, b) in c.iter().zip(expected) {
            assert!((a - b).abs() < 1e-15);
        }
        let back = l.dh_angles(&c);
        for (a, b) in back.iter().zip(q) {
            assert!((a - b).abs() < 1e-15);
        }
        let inv = l.dh_from_controller();
        assert!((inv * l.controller_from_dh() - DMatrix::identity(5, 5)).norm() < 1e-15);
    }

    #[test]
    fn catalyst_limits_in_crs_angles() {
        let l = limits();
        assert!(l.within_limits(&READY, 0.0));
        // q = (0, 90°, −80°, 0, 0): CRS3 = +10° > 0 violates J3
        let q = [0.0, FRAC_PI_2, -80f64.to_radians(), 0.0, 0.0];
        assert_eq!(l.violations(&q, 1e-9), vec![2]);
        // the same θ3 with the shoulder lower is fine: CRS3 = −10°
        let q = [0.0, 70f64.to_radians(), -80f64.to_radians(), 10f64.to_radians(), 0.0];
        assert!(l.within_limits(&q, 0.0));
        // CRS4 = θ2 + θ3 + θ4 = 90 − 90 + 120 = 120° > 110° violates J4 only
        let q = [0.0, FRAC_PI_2, -FRAC_PI_2, 120f64.to_radians(), 0.0];
        assert_eq!(l.violations(&q, 1e-9), vec![3]);
        // J2 below 0, and CRS3 = −0.1 + 0.2 > 0
        let q = [0.0, -0.1, 0.2, 0.0, 0.0];
        assert_eq!(l.violations(&q, 1e-9), vec![1, 2]);
        assert!((l.max_speed()[4] - 1102f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn crs4_zero_points_the_tool_down() {
        let arm = arm();
        for (t2, t3) in [(60.0f64, -100.0f64), (80.0, -100.0), (100.0, -150.0)] {
            let (t2, t3) = (t2.to_radians(), t3.to_radians());
            let q = [0.3, t2, t3, -(t2 + t3), 0.2];
            let z = arm.base_from_flange(&q).rotation * Vector3::z();
            assert!((z - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        }
    }
}
