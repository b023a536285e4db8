//! Camera-frame twists on an eye-in-hand camera: the laws of Chaumette & Hutchinson,
//! "Visual servo control, Part I: basic approaches", IEEE Robotics & Automation Magazine
//! 13(4), 2006, command the camera's twist `[v_c; ω_c]` in the current camera frame; the
//! robot executes a flange twist in the base frame. [`flange_twist_from_camera_twist`]
//! turns one into the other.

use super::{ControlOutput, ServoInputs};
use crate::geometry::Pose;
use nalgebra::{Vector3, Vector6};

/// The flange twist in the base frame `[v_flange; ω]` from a camera twist
/// `[v_c; ω_c]` expressed in the camera frame, for a camera rigidly mounted on the
/// flange: `ω = R_B^C·ω_c`, `v_flange = R_B^C·v_c + ω × (p_flange − p_camera)`.
pub fn flange_twist_from_camera_twist(
    camera_twist_camera: &Vector6<f64>,
    base_from_flange: &Pose,
    flange_from_camera: &Pose,
) -> Vector6<f64> {
    let base_from_camera = base_from_flange * flange_from_camera;
    let v_c = Vector3::new(camera_twist_camera[0], camera_twist_camera[1], camera_twist_camera[2]);
    let w_c = Vector3::new(camera_twist_camera[3], camera_twist_camera[4], camera_twist_camera[5]);
    let w = base_from_camera.rotation * w_c;
    let lever = base_from_flange.translation.vector - base_from_camera.translation.vector;
    let v = base_from_camera.rotation * v_c + w.cross(&lever);
    Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

/// The inverse of [`flange_twist_from_camera_twist`]: the camera's twist `[v_c; ω_c]` in
/// its own frame when the flange moves with `[v_flange; ω]` (base frame).
pub fn camera_twist_from_flange_twist(
    flange_twist_base: &Vector6<f64>,
    base_from_flange: &Pose,
    flange_from_camera: &Pose,
) -> Vector6<f64> {
    let base_from_camera = base_from_flange * flange_from_camera;
    let v_f = Vector3::new(flange_twist_base[0], flange_twist_base[1], flange_twist_base[2]);
    let w = Vector3::new(flange_twist_base[3], flange_twist_base[4], flange_twist_base[5]);
    let lever = base_from_camera.translation.vector - base_from_flange.translation.vector;
    let to_camera = base_from_camera.rotation.inverse();
    let v_c = to_camera * (v_f + w.cross(&lever));
    let w_c = to_camera * w;
    Vector6::new(v_c.x, v_c.y, v_c.z, w_c.x, w_c.y, w_c.z)
}

/// The output of a camera-frame law: its error `[t, θu]`, gain and camera twist.
pub(crate) fn camera_law_output(
    error: Vector6<f64>,
    lambda: f64,
    camera_twist: Vector6<f64>,
    inputs: &ServoInputs,
) -> ControlOutput {
    ControlOutput {
        error,
        translation_error_m: Vector3::new(error[0], error[1], error[2]).norm(),
        rotation_error_rad: Vector3::new(error[3], error[4], error[5]).norm(),
        gain: lambda,
        flange_twist_base: flange_twist_from_camera_twist(
            &camera_twist,
            &inputs.base_from_flange,
            &inputs.flange_from_camera,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::test_support::random_pose;
    use crate::robot::FreeFlyer;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn camera_twist_conversion_moves_the_camera_as_asked() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..20 {
            let base_from_flange = random_pose(&mut rng, 0.5, 3.0);
            let mount = random_pose(&mut rng, 0.1, 1.0);
            let tw_c = Vector6::from_fn(|_, _| rand::Rng::random_range(&mut rng, -1.0..1.0));
            let tw_f = flange_twist_from_camera_twist(&tw_c, &base_from_flange, &mount);
            // move the flange a tiny step and look at the camera's motion
            let h = 1e-6;
            let mut f = FreeFlyer::new(base_from_flange);
            f.integrate(&tw_f, h).unwrap();
            let c0 = base_from_flange * mount;
            let c1 = f.base_from_flange * mount;
            let v_c = c0.rotation.inverse() * (c1.translation.vector - c0.translation.vector) / h;
            let w_c = (c0.rotation.inverse() * c1.rotation).scaled_axis() / h;
            let got = Vector6::new(v_c.x, v_c.y, v_c.z, w_c.x, w_c.y, w_c.z);
            assert!((got - tw_c).norm() < 1e-5, "{got} vs {tw_c}");
            // and back
            let back = camera_twist_from_flange_twist(&tw_f, &base_from_flange, &mount);
            assert!((back - tw_c).norm() < 1e-12 * (1.0 + tw_c.norm()));
        }
    }
}
