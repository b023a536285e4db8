//! Image-based visual servoing (IBVS) with point features: Chaumette & Hutchinson,
//! "Visual servo control, Part I: basic approaches", IEEE Robotics & Automation Magazine
//! 13(4), 2006, eq. (1)–(5) and (11).
//!
//! The task error is the image error `e = s − s*` of the visible points (normalised
//! coordinates, [`super::features`]); the camera twist is `v_c = −λ·L̂⁺·e` with `L̂` the
//! stacked interaction matrices evaluated at the current features, at the desired ones,
//! or their mean ([`Interaction`]), and `L̂⁺ = (L̂ᵀL̂)⁻¹L̂ᵀ` its pseudo-inverse — computed
//! here from the 6 × 6 normal matrix `Σ LᵢᵀLᵢ` accumulated point by point, so a step
//! allocates nothing whatever the number of points. With three points `L̂` is square and
//! the image error decays as `ė = −λe`; with more it is the least-squares twist.
//!
//! The camera twist goes to the flange through [`super::camera_twist`], and on the
//! Catalyst-5T through the damped least-squares joint solve, as for every law.
//!
//! IBVS has no pose error of its own; for the stopping test [`ControlOutput::error`] is
//! the pose error `[c*t_c, θu]` of `c*Mc` from the pose in the loop, as for the c\*Mc PBVS
//! law, so that every law stops on the same tolerances.

use super::camera_twist::camera_law_output;
use super::features::Interaction;
use super::{ControlOutput, Gain, ServoInputs};
use crate::geometry::translation_theta_u;
use nalgebra::{Matrix6, Vector2, Vector6};

/// `x` with `A·x = b` for the symmetric positive semi-definite normal matrix `A`: by
/// Cholesky, or (rank-deficient, e.g. fewer than three points) the pseudo-inverse from
/// its eigen decomposition, eigenvalues below `1e-12·λ_max` dropped. Never NaN.
pub fn solve_normal_equations(a: &Matrix6<f64>, b: &Vector6<f64>) -> Vector6<f64> {
    if let Some(ch) = a.cholesky() {
        let x = ch.solve(b);
        if x.iter().all(|v| v.is_finite()) {
            return x;
        }
    }
    let eig = a.symmetric_eigen();
    let max = eig.eigenvalues.amax();
    let mut x = Vector6::zeros();
    if !(max > 0.0) || !max.is_finite() {
        return x;
    }
    for (k, &l) in eig.eigenvalues.iter().enumerate() {
        if l > 1e-12 * max {
            let v = eig.eigenvectors.column(k);
            x += v * (v.dot(b) / l);
        }
    }
    x
}

/// The camera twist `−L̂⁺·e` per unit gain and the image error norm `‖e‖` of the
/// features (features with a non-finite or non-positive depth are left out).
pub fn camera_twist_per_unit_gain(inputs: &ServoInputs, interaction: Interaction) -> (Vector6<f64>, f64) {
    let mut a = Matrix6::zeros();
    let mut b = Vector6::zeros();
    let mut e2 = 0.0;
    for f in inputs.features {
        let depths_ok = match interaction {
            Interaction::Current => f.current_depth > 0.0,
            Interaction::Desired => f.desired_depth > 0.0,
            Interaction::Mean => f.current_depth > 0.0 && f.desired_depth > 0.0,
        };
        if !depths_ok {
            continue;
        }
        let l = interaction.matrix(f);
        let e = Vector2::new(f.current.x - f.desired.x, f.current.y - f.desired.y);
        if !(l.iter().all(|x| x.is_finite()) && e.iter().all(|x| x.is_finite())) {
            continue;
        }
        // LᵀL and Lᵀe as two rank-one updates, one per row of L
        let (r0, r1) = (l.row(0).transpose(), l.row(1).transpose());
        a += r0 * r0.transpose() + r1 * r1.transpose();
        b += r0 * e.x + r1 * e.y;
        e2 += e.norm_squared();
    }
    (-solve_normal_equations(&a, &b), e2.sqrt())
}

/// IBVS: `v_c = −λ·L̂⁺·(s − s*)`, λ from `gain` at the image error norm (normalised
/// coordinates).
pub fn compute(inputs: &ServoInputs, interaction: Interaction, gain: &Gain) -> ControlOutput {
    let cd_from_c = inputs.desired_camera_from_target * inputs.camera_from_target.inverse();
    let pose_error = translation_theta_u(&cd_from_c);
    let (direction, image_error) = camera_twist_per_unit_gain(inputs, interaction);
    let lambda = gain.value(image_error);
    camera_law_output(pose_error, lambda, direction * lambda, inputs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::features::{interaction_matrix, normalised_point, PointFeature};
    use crate::control::test_support::{random_pose, Scene};
    use crate::geometry::Pose;
    use crate::robot::FreeFlyer;
    use nalgebra::{DMatrix, DVector, Point3};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The features of `points` (target frame) seen from the current and desired
    /// cameras, with true depths.
    fn features(cam: &Pose, cam_d: &Pose, points: &[Point3<f64>]) -> Vec<PointFeature> {
        points
            .iter()
            .enumerate()
            .map(|(id, p)| {
                let (pc, pd) = (cam * p, cam_d * p);
                PointFeature {
                    id,
                    current: normalised_point(&pc),
                    current_depth: pc.z,
                    desired: normalised_point(&pd),
                    desired_depth: pd.z,
                }
            })
            .collect()
    }

    /// A scene with the target 0.5 m in front of the desired camera, and a current pose
    /// near it.
    fn scene(rng: &mut ChaCha8Rng) -> (Scene, Pose, Pose) {
        let mount = random_pose(rng, 0.1, 1.0);
        let desired = random_pose(rng, 0.5, 3.0);
        let cam_d = desired * mount;
        let turn = random_pose(rng, 0.01, 0.5).rotation.scaled_axis();
        let target = cam_d * Pose::new(nalgebra::Vector3::new(0.02, -0.03, 0.5), turn);
        let current = desired * random_pose(rng, 0.05, 0.3);
        (
            Scene {
                base_from_target: target,
                flange_from_camera: mount,
            },
            current,
            desired,
        )
    }

    /// With three points and the current interaction L is square: ė = −λ·e to first
    /// order. With eight points, for every interaction choice, the twist is −λ·L⁺e with
    /// L⁺ the pseudo-inverse computed another way (SVD).
    #[test]
    fn the_twist_is_minus_lambda_l_pseudo_inverse_e() {
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        let gain = Gain::Constant(1.0);
        let cube = crate::target::Target::cube(0.1).points3();
        let h = 1e-7;
        for _ in 0..20 {
            let (scene, current, desired) = scene(&mut rng);
            let cam = |f: &Pose| (f * scene.flange_from_camera).inverse() * scene.base_from_target;
            // three points: exponential to first order
            let three = &cube[..3];
            let f0 = features(&cam(&current), &cam(&desired), three);
            let mut inputs = scene.inputs(&current, &desired);
            inputs.features = &f0;
            let out = compute(&inputs, Interaction::Current, &gain);
            let mut flyer = FreeFlyer::new(current);
            flyer.integrate(&out.flange_twist_base, h).unwrap();
            let f1 = features(&cam(&flyer.base_from_flange), &cam(&desired), three);
            for (a, b) in f0.iter().zip(&f1) {
                let (e0, e1) = (a.current - a.desired, b.current - b.desired);
                let rate = (e1 - e0) / h;
                assert!((rate + e0).norm() < 1e-5 * (1.0 + e0.norm()), "{rate} vs {e0}");
            }
            // eight points and each interaction: −λ·L⁺e with an SVD pseudo-inverse
            let f8 = features(&cam(&current), &cam(&desired), &cube);
            inputs.features = &f8;
            for choice in Interaction::ALL {
                let out = compute(&inputs, choice, &gain);
                let l = DMatrix::from_fn(16, 6, |r, c| choice.matrix(&f8[r / 2])[(r % 2, c)]);
                let e = DVector::from_fn(16, |r, _| {
                    let d = f8[r / 2].current - f8[r / 2].desired;
                    d[r % 2]
                });
                let expected = -(l.pseudo_inverse(1e-12).unwrap() * e);
                let (twist, _) = camera_twist_per_unit_gain(&inputs, choice);
                let expected = Vector6::from_column_slice(expected.as_slice());
                assert!((twist - expected).norm() < 1e-9 * (1.0 + expected.norm()), "{choice}");
                assert_eq!(out.gain, 1.0);
            }
        }
    }

    /// IBVS drives a free flyer to the desired view from 20 random nearby poses: the
    /// image error and the pose vanish together (the cube's 8 points fix the pose).
    #[test]
    fn converges_with_a_free_flyer() {
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let gain = Gain::Constant(2.0);
        let cube = crate::target::Target::cube(0.1).points3();
        for choice in Interaction::ALL {
            for _ in 0..20 {
                let (scene, current, desired) = scene(&mut rng);
                let cam = |f: &Pose| (f * scene.flange_from_camera).inverse() * scene.base_from_target;
                let mut flyer = FreeFlyer::new(current);
                for _ in 0..600 {
                    let f = features(&cam(&flyer.base_from_flange), &cam(&desired), &cube);
                    let mut inputs = scene.inputs(&flyer.base_from_flange, &desired);
                    inputs.features = &f;
                    let out = compute(&inputs, choice, &gain);
                    flyer.integrate(&out.flange_twist_base, 0.04).unwrap();
                }
                let d = desired.inverse() * flyer.base_from_flange;
                assert!(
                    d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-9,
                    "{choice}: {} m {} rad",
                    d.translation.vector.norm(),
                    d.rotation.angle()
                );
            }
        }
    }

    #[test]
    fn degenerate_inputs_give_finite_twists() {
        let a = Matrix6::zeros();
        assert_eq!(solve_normal_equations(&a, &Vector6::repeat(1.0)), Vector6::zeros());
        // one point: rank 2, the minimum-norm twist, finite
        let l = interaction_matrix(0.1, 0.2, 0.5);
        let x = solve_normal_equations(&(l.transpose() * l), &(l.transpose() * Vector2::new(0.01, 0.0)));
        assert!(x.iter().all(|v| v.is_finite()) && x.norm() > 0.0);
        assert!((l * x - Vector2::new(0.01, 0.0)).norm() < 1e-12);
    }
}
