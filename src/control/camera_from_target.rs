//! PBVS in the camera frame with the translation of `cMo`: law (b) of the
//! position-based section of Chaumette & Hutchinson, "Visual servo control, Part I:
//! basic approaches", IEEE Robotics & Automation Magazine 13(4), 2006.
//!
//! Notation as in [`super::desired_camera_from_camera`]. `e = (ct_o − c*t_o, θu)`,
//! `v_c = −λ·((c*t_o − ct_o) + [ct_o]×·θu)`, `ω_c = −λ·θu`: the target origin goes in a
//! straight line in the camera frame (it stays in view best).

use super::camera_twist::camera_law_output;
use super::{ControlOutput, Gain, ServoInputs};
use crate::geometry::skew;
use nalgebra::Vector6;

/// Law (b), "cMo": `e = (ct_o − c*t_o, θu)`,
/// `v_c = −λ·((c*t_o − ct_o) + [ct_o]×·θu)`, `ω_c = −λ·θu`.
pub fn compute(inputs: &ServoInputs, gain: &Gain) -> ControlOutput {
    let cd_from_c = inputs.desired_camera_from_target * inputs.camera_from_target.inverse();
    let tu = cd_from_c.rotation.scaled_axis();
    let ct_o = inputs.camera_from_target.translation.vector;
    let cdt_o = inputs.desired_camera_from_target.translation.vector;
    let dt = ct_o - cdt_o;
    let e = Vector6::new(dt.x, dt.y, dt.z, tu.x, tu.y, tu.z);
    let lambda = gain.value(e.norm());
    let v = -lambda * ((cdt_o - ct_o) + skew(&ct_o) * tu);
    let w = -lambda * tu;
    camera_law_output(e, lambda, Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z), inputs)
}

#[cfg(test)]
mod tests {
    use crate::control::test_support::{converges_with_a_free_flyer, exponential_to_first_order};
    use crate::control::ControlLaw;

    #[test]
    fn converges_with_a_free_flyer_from_random_poses() {
        converges_with_a_free_flyer(ControlLaw::CameraFromTarget, 14);
    }

    #[test]
    fn is_exponential_to_first_order() {
        exponential_to_first_order(ControlLaw::CameraFromTarget, 15);
    }
}
