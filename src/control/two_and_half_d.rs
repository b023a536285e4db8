//! 2½-D visual servoing: Malis, Chaumette & Boudet, "2-1/2-D visual servoing", IEEE
//! Transactions on Robotics and Automation 15(2), 1999 (also Chaumette & Hutchinson,
//! "Visual servo control, Part II: advanced approaches", IEEE Robotics & Automation
//! Magazine 14(1), 2007, § "2-1/2-D visual servo").
//!
//! The task error mixes the image and the pose:
//! `e = (x − x*, y − y*, log(Z/Z*), θu)` with `(x, y)` the normalised image of a
//! reference point of depth `Z` (starred: in the desired view) and `θu` the rotation of
//! `c*Mc`. Its interaction matrix is block-triangular,
//!
//! ```text
//! L = | L_v  L_vω |   L_v  = (1/Z)·| −1  0  x |   L_vω = | x·y    −(1 + x²)  y |
//!     |  0   L_ω  |                |  0 −1  y |          | 1 + y²   −x·y     −x |
//!                                  |  0  0 −1 |          |  −y        x      0 |
//! ```
//!
//! and `L_ω·θu = θu`, so `ė = −λe` is obtained exactly by `ω_c = −λ·θu` and
//! `v_c = −L_v⁻¹·(λ·e_t + L_vω·ω_c)`, `L_v⁻¹ = Z·| −1 0 −x; 0 −1 −y; 0 0 −1 |`. The rotation
//! is decoupled, the reference point goes in a straight line in the image and its depth
//! ratio decays exponentially: the camera neither retreats (IBVS on a rotation about the
//! optical axis) nor lets the features wander (PBVS).
//!
//! Here the reference point is the origin of the target frame (the cube's centre) and its
//! image, depth and `c*Mc` come from the pose in the loop; Malis et al. take them from a
//! homography between the current and desired images, which needs no model of the target
//! — with a model, the pose gives them directly. For the stopping test
//! [`ControlOutput::error`] is the pose error `[c*t_c, θu]` of `c*Mc`, as for IBVS.

use super::camera_twist::camera_law_output;
use super::{ControlOutput, Gain, ServoInputs};
use crate::geometry::translation_theta_u;
use nalgebra::{Matrix3, Vector3, Vector6};

/// The smallest depth (m) the law divides by: a reference point at or behind the camera
/// is treated as this close (the loop stops before: its features leave the image).
const MIN_DEPTH: f64 = 1e-6;

/// The 2½-D task error `e = (x − x*, y − y*, log(Z/Z*), θu)` of the target origin.
pub fn task_error(inputs: &ServoInputs) -> Vector6<f64> {
    let p = inputs.camera_from_target.translation.vector;
    let pd = inputs.desired_camera_from_target.translation.vector;
    let (z, zd) = (p.z.max(MIN_DEPTH), pd.z.max(MIN_DEPTH));
    let tu = (inputs.desired_camera_from_target * inputs.camera_from_target.inverse())
        .rotation
        .scaled_axis();
    Vector6::new(
        p.x / z - pd.x / zd,
        p.y / z - pd.y / zd,
        (z / zd).ln(),
        tu.x,
        tu.y,
        tu.z,
    )
}

/// 2½-D: `ω_c = −λ·θu`, `v_c = −L_v⁻¹·(λ·e_t + L_vω·ω_c)`; λ from `gain` at `‖e‖`.
pub fn compute(inputs: &ServoInputs, gain: &Gain) -> ControlOutput {
    let e = task_error(inputs);
    let lambda = gain.value(e.norm());
    let p = inputs.camera_from_target.translation.vector;
    let z = p.z.max(MIN_DEPTH);
    let (x, y) = (p.x / z, p.y / z);
    let tu = Vector3::new(e[3], e[4], e[5]);
    let w = -lambda * tu;
    let l_vw = Matrix3::new(x * y, -(1.0 + x * x), y, 1.0 + y * y, -x * y, -x, -y, x, 0.0);
    let l_v_inv = Matrix3::new(-1.0, 0.0, -x, 0.0, -1.0, -y, 0.0, 0.0, -1.0) * z;
    let e_t = Vector3::new(e[0], e[1], e[2]);
    let v = -(l_v_inv * (lambda * e_t + l_vw * w));
    let cd_from_c = inputs.desired_camera_from_target * inputs.camera_from_target.inverse();
    camera_law_output(
        translation_theta_u(&cd_from_c),
        lambda,
        Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z),
        inputs,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::test_support::{random_pose, Scene};
    use crate::control::ControlLaw;
    use crate::geometry::Pose;
    use crate::robot::FreeFlyer;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// ė = −λ·e to first order, from random poses (the target in front of both cameras).
    /// Draws with the target less than 0.1 m in front of the current camera are skipped,
    /// counted and bounded (`skip`).
    #[test]
    fn task_error_decays_exponentially_to_first_order() {
        let mut rng = ChaCha8Rng::seed_from_u64(51);
        let gain = Gain::Constant(1.0);
        let h = 1e-7;
        let (mut tested, mut skipped) = (0, 0);
        while tested < 50 {
            let mount = random_pose(&mut rng, 0.1, 1.0);
            let desired = random_pose(&mut rng, 0.5, 3.0);
            let ahead = Pose::translation(0.05, -0.02, 0.6);
            let scene = Scene {
                base_from_target: desired * mount * ahead * random_pose(&mut rng, 0.02, 1.0),
                flange_from_camera: mount,
            };
            let current = desired * random_pose(&mut rng, 0.1, 2.5);
            let a_in = scene.inputs(&current, &desired);
            if a_in.camera_from_target.translation.vector.z < 0.1 {
                skip(&mut skipped, 50);
                continue;
            }
            tested += 1;
            let a = compute(&a_in, &gain);
            let mut flyer = FreeFlyer::new(current);
            flyer.integrate(&a.flange_twist_base, h).unwrap();
            let (e0, e1) = (
                task_error(&a_in),
                task_error(&scene.inputs(&flyer.base_from_flange, &desired)),
            );
            let rate = (e1 - e0) / h;
            assert!((rate + e0).norm() < 1e-5 * (1.0 + e0.norm()), "{rate} vs {e0}");
        }
        eprintln!("{skipped} draws skipped for 50 tested");
    }

    /// Counts a draw skipped because the target is behind or too close to the current
    /// camera, and fails when more draws were skipped than `wanted` are tested: at most
    /// half the draws may be skipped. Measured: 21 skipped for 50 tested and 4 for 20
    /// (26 % of the draws pooled); half is 5 and 4 standard errors above it for these
    /// two tests' sizes. A change that puts the target behind the camera more often (a
    /// wrong composition of the poses) then fails instead of being drawn around.
    fn skip(skipped: &mut usize, wanted: usize) {
        *skipped += 1;
        assert!(*skipped <= wanted, "{skipped} draws skipped, for {wanted} to test");
    }

    /// From 20 random poses (up to 2.5 rad away, the target ahead), 400 steps of
    /// T = 0.04 s bring the free flyer onto the desired pose.
    #[test]
    fn converges_with_a_free_flyer_from_random_poses() {
        let mut rng = ChaCha8Rng::seed_from_u64(52);
        let gain = Gain::Constant(2.0);
        let (mut tried, mut skipped) = (0, 0);
        while tried < 20 {
            let mount = random_pose(&mut rng, 0.1, 1.0);
            let desired = random_pose(&mut rng, 0.5, 3.0);
            let scene = Scene {
                base_from_target: desired
                    * mount
                    * Pose::translation(0.05, -0.02, 0.6)
                    * random_pose(&mut rng, 0.02, 1.0),
                flange_from_camera: mount,
            };
            let current = desired * random_pose(&mut rng, 0.1, 2.5);
            if scene.inputs(&current, &desired).camera_from_target.translation.vector.z < 0.1 {
                skip(&mut skipped, 20);
                continue;
            }
            tried += 1;
            let mut flyer = FreeFlyer::new(current);
            for _ in 0..400 {
                let out = ControlLaw::TwoAndHalfD.compute(&scene.inputs(&flyer.base_from_flange, &desired), &gain);
                flyer.integrate(&out.flange_twist_base, 0.04).unwrap();
            }
            let d = desired.inverse() * flyer.base_from_flange;
            assert!(d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-9, "{d}");
        }
        eprintln!("{skipped} draws skipped for 20 tried");
    }

    /// The reference point's image goes in a straight line: with a small period its
    /// largest distance from the chord start → goal is a tiny fraction of the chord; under
    /// c*Mc PBVS (the camera centre goes straight) it is not.
    #[test]
    fn the_reference_point_moves_on_a_straight_image_line() {
        let mut rng = ChaCha8Rng::seed_from_u64(53);
        let gain = Gain::Constant(1.0);
        let mut pbvs_worst: f64 = 0.0;
        for _ in 0..10 {
            let mount = random_pose(&mut rng, 0.1, 1.0);
            let desired = random_pose(&mut rng, 0.5, 3.0);
            let scene = Scene {
                base_from_target: desired * mount * Pose::translation(0.05, -0.02, 0.6),
                flange_from_camera: mount,
            };
            let current = desired * random_pose(&mut rng, 0.1, 2.5);
            let image = |f: &Pose| {
                let e = task_error(&scene.inputs(f, &desired));
                nalgebra::Vector2::new(e[0], e[1])
            };
            let start = image(&current);
            let chord = -start;
            let off_chord = |law: ControlLaw| {
                let mut flyer = FreeFlyer::new(current);
                let mut worst: f64 = 0.0;
                for _ in 0..4000 {
                    let out = law.compute(&scene.inputs(&flyer.base_from_flange, &desired), &gain);
                    flyer.integrate(&out.flange_twist_base, 0.002).unwrap();
                    let p = image(&flyer.base_from_flange) - start;
                    worst = worst.max((p.x * chord.y - p.y * chord.x).abs() / chord.norm());
                }
                worst / chord.norm()
            };
            let worst = off_chord(ControlLaw::TwoAndHalfD);
            // measured ≤ 5.4e-4 of the chord over these 10 with T = 2 ms (the discrete
            // steps bend it slightly); 1.5e-3 leaves a margin of 3
            assert!(worst < 1.5e-3, "{worst} of the chord off it");
            pbvs_worst = pbvs_worst.max(off_chord(ControlLaw::DesiredCameraFromCamera));
        }
        assert!(pbvs_worst > 0.05, "c*Mc: {pbvs_worst} of the chord");
    }
}
