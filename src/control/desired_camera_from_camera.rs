//! PBVS in the camera frame with the translation of `c*Mc`: law (a) of the
//! position-based section of Chaumette & Hutchinson, "Visual servo control, Part I:
//! basic approaches", IEEE Robotics & Automation Magazine 13(4), 2006.
//!
//! Notation: `cMo` = `camera_from_target` (current), `c*Mo` = `desired_camera_from_target`,
//! `c*Mc = c*Mo · cMo⁻¹` = `desiredcamera_from_camera`, `θu` its rotation, `R` its
//! rotation matrix. `e = (c*t_c, θu)`, `v_c = −λ·Rᵀ·c*t_c`, `ω_c = −λ·θu`: the camera
//! centre goes in a straight line to its goal.

use super::camera_twist::camera_law_output;
use super::{ControlOutput, Gain, ServoInputs};
use crate::geometry::translation_theta_u;
use nalgebra::{Vector3, Vector6};

/// Law (a), "c*Mc": `e = (c*t_c, θu)`, `v_c = −λ·Rᵀ·c*t_c`, `ω_c = −λ·θu`.
pub fn compute(inputs: &ServoInputs, gain: &Gain) -> ControlOutput {
    let cd_from_c = inputs.desired_camera_from_target * inputs.camera_from_target.inverse();
    let e = translation_theta_u(&cd_from_c);
    let lambda = gain.value(e.norm());
    let t = Vector3::new(e[0], e[1], e[2]);
    let tu = Vector3::new(e[3], e[4], e[5]);
    let v = -lambda * (cd_from_c.rotation.inverse() * t);
    let w = -lambda * tu;
    camera_law_output(e, lambda, Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z), inputs)
}

#[cfg(test)]
mod tests {
    use crate::control::test_support::{converges_with_a_free_flyer, exponential_to_first_order};
    use crate::control::ControlLaw;

    #[test]
    fn converges_with_a_free_flyer_from_random_poses() {
        converges_with_a_free_flyer(ControlLaw::DesiredCameraFromCamera, 12);
    }

    #[test]
    fn is_exponential_to_first_order() {
        exponential_to_first_order(ControlLaw::DesiredCameraFromCamera, 13);
    }
}
