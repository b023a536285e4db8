//! The paper's PBVS law, eq. (24)–(28): the flange is servoed in the desired flange frame.
//!
//! With the mount `flange_from_camera` (the paper's T_C^E), the current estimate
//! `camera_from_target` (T_o^C) and the desired `desired_camera_from_target` (T_o^Cd),
//! eq. (24) gives
//!
//! `T_E^Ed = (T_C^E·T_o^Cd)·(T_C^E·T_o^C)⁻¹ = desiredflange_from_target · target_from_flange
//!        = desiredflange_from_flange`,
//!
//! whose `[t, θu]` (eq. 26, θu the "total rotation angle form") is the feedback ŵ; the
//! control error is `−ŵ` (eq. 27). `t` is the current flange origin in the desired
//! flange frame and `θu` the rotation `R = desiredflange_R_flange` as axis × angle.
//!
//! # The task Jacobian of eq. (28), derived
//!
//! The printed eq. (28), `[[R_B^Ed, I], [I, R_B^Ed]]`, is garbled by text extraction.
//! Write `base_from_flange = base_from_desiredflange · desiredflange_from_flange`. The
//! desired frame is fixed in the base, so the flange origin's velocity in the base is
//! `v_B = R_B^Ed·ṫ` and the angular velocity `ω_B = R_B^Ed·ω_Ed`, with `Ṙ = [ω_Ed]×·R`.
//! Asking `ṫ = −λt` and `ω_Ed = −λθu` (u is R's own axis, so `exp(−λT[θu]×)·R` keeps
//! the axis and has angle `(1 − λT)θ`) gives
//!
//! `[v_B; ω_B] = λ · diag(R_B^Ed, R_B^Ed) · (−ŵ)`,
//!
//! i.e. `J_task = diag(R_B^Ed, R_B^Ed)` (the printed off-diagonal blocks are zeros), with
//! `R_B^Ed = R_B^E · R_E^Ed` from forward kinematics and the estimate (never from the
//! desired robot configuration, which the loop need not know). Executed exactly (the
//! free flyer), both `‖t‖` and `θ` shrink by exactly `(1 − λT)` per step.

use super::{ControlOutput, Gain, ServoInputs};
use crate::geometry::{translation_theta_u, Pose};
use nalgebra::{Matrix6, Rotation3, Vector3, Vector6};

/// `desiredflange_from_flange` (the paper's T_E^Ed, eq. 24).
pub fn desired_flange_from_flange(inputs: &ServoInputs) -> Pose {
    let desired_flange_from_target = inputs.flange_from_camera * inputs.desired_camera_from_target;
    let flange_from_target = inputs.flange_from_camera * inputs.camera_from_target;
    desired_flange_from_target * flange_from_target.inverse()
}

/// The task Jacobian of eq. (28), `diag(R_B^Ed, R_B^Ed)`: maps a `[v; ω]` expressed in
/// the desired flange frame to the base frame.
pub fn task_jacobian(base_r_desired_flange: &Rotation3<f64>) -> Matrix6<f64> {
    let mut j = Matrix6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(base_r_desired_flange.matrix());
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(base_r_desired_flange.matrix());
    j
}

/// The paper's law: error `ŵ = [t, θu]` of `desiredflange_from_flange`, flange twist in
/// the base frame `λ·J_task·(−ŵ)`, λ from `gain` at `‖ŵ‖`.
pub fn compute(inputs: &ServoInputs, gain: &Gain) -> ControlOutput {
    let ed_from_e = desired_flange_from_flange(inputs);
    let w_hat = translation_theta_u(&ed_from_e);
    let lambda = gain.value(w_hat.norm());
    // R_B^Ed = R_B^E · R_E^Ed
    let r_b_ed = inputs.base_from_flange.rotation * ed_from_e.rotation.inverse();
    let twist = task_jacobian(&r_b_ed.to_rotation_matrix()) * (-lambda * w_hat);
    ControlOutput {
        error: w_hat,
        translation_error_m: Vector3::new(w_hat[0], w_hat[1], w_hat[2]).norm(),
        rotation_error_rad: Vector3::new(w_hat[3], w_hat[4], w_hat[5]).norm(),
        gain: lambda,
        flange_twist_base: Vector6::from(twist),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::test_support::{random_pose, Scene};
    use crate::robot::{catalyst5t, FreeFlyer};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// With the true pose and the free flyer, ‖t‖ and θ shrink by exactly (1 − λT).
    #[test]
    fn free_flyer_error_shrinks_by_one_minus_lambda_t_per_step() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (lambda, dt) = (2.0, 0.04);
        let factor = 1.0 - lambda * dt;
        let gain = Gain::Constant(lambda);
        let mut worst: f64 = 0.0;
        for _ in 0..50 {
            let scene = Scene {
                base_from_target: random_pose(&mut rng, 0.5, 3.0),
                flange_from_camera: random_pose(&mut rng, 0.1, 1.0),
            };
            let desired = random_pose(&mut rng, 0.5, 3.0);
            let mut flyer = FreeFlyer::new(random_pose(&mut rng, 0.5, 3.0));
            let mut prev = compute(&scene.inputs(&flyer.base_from_flange, &desired), &gain);
            for _ in 0..40 {
                flyer.integrate(&prev.flange_twist_base, dt).unwrap();
                let now = compute(&scene.inputs(&flyer.base_from_flange, &desired), &gain);
                let rt = now.translation_error_m / (factor * prev.translation_error_m) - 1.0;
                let rr = now.rotation_error_rad / (factor * prev.rotation_error_rad) - 1.0;
                worst = worst.max(rt.abs()).max(rr.abs());
                // the whole error vector scales (straight-line, fixed-axis motion)
                assert!((now.error - factor * prev.error).norm() <= 1e-9 * prev.error.norm());
                prev = now;
            }
        }
        assert!(worst < 1e-9, "worst relative deviation {worst:e}");
    }

    #[test]
    fn zero_error_at_the_desired_pose_and_target_cancels() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let scene = Scene {
            base_from_target: random_pose(&mut rng, 0.5, 3.0),
            flange_from_camera: catalyst5t::flange_from_camera(),
        };
        let desired = random_pose(&mut rng, 0.5, 3.0);
        let out = compute(&scene.inputs(&desired, &desired), &Gain::Constant(1.0));
        assert!(out.error.norm() < 1e-12 && out.flange_twist_base.norm() < 1e-12);
        // the error is desiredflange_from_flange whatever the target's place
        let current = random_pose(&mut rng, 0.5, 3.0);
        let other = Scene {
            base_from_target: random_pose(&mut rng, 0.5, 3.0),
            ..scene
        };
        let a = compute(&scene.inputs(&current, &desired), &Gain::Constant(1.0));
        let b = compute(&other.inputs(&current, &desired), &Gain::Constant(1.0));
        assert!((a.error - b.error).norm() < 1e-12);
        let expected = translation_theta_u(&(desired.inverse() * current));
        assert!((a.error - expected).norm() < 1e-12);
    }
}
