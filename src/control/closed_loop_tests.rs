//! Closed-loop kinematic check of the paper's law on the Catalyst-5T with the true pose
//! (no camera, no estimator): compare with the reference PBVS
//! of `docs/design.md`, "Reference figures" (median 68 steps, at most 76).
//!
//! Desired configuration q_d = (0, 80°, −100°, 20°, 0) in DH angles, i.e. CRS angles
//! (0, 80°, −20°, 0, 0): well inside every limit, CRS4 = 0 so the tool and the camera
//! look straight down, the camera 0.316 m above the base plane. The target sits 0.3 m in
//! front of the desired camera (for the paper's law its place cancels out). Starts:
//! q_d + U(−30°, 30°) per DH joint, seeded, kept when within the limits.

use super::test_support::Scene;
use super::{ControlLaw, Gain, JointRateSolver, Tolerances};
use crate::geometry::Pose;
use crate::robot::{catalyst5t, ArmRobot, RobotModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn desired_q() -> [f64; 5] {
    [0.0, 80f64.to_radians(), -100f64.to_radians(), 20f64.to_radians(), 0.0]
}

struct Run {
    steps: usize,
    held_steps: usize,
    saturated_steps: usize,
}

fn run(law: ControlLaw, start: &[f64], max_steps: usize) -> Option<Run> {
    let arm = catalyst5t::arm();
    let mount = catalyst5t::flange_from_camera();
    let desired_flange = arm.base_from_flange(&desired_q());
    let scene = Scene {
        base_from_target: desired_flange * mount * Pose::translation(0.01, -0.02, 0.3),
        flange_from_camera: mount,
    };
    let gain = Gain::Constant(2.0);
    let dt = 0.04;
    let solver = JointRateSolver {
        damping: 1e-4,
        ..Default::default()
    };
    let tol = Tolerances::default();
    let mut robot = RobotModel::Arm(ArmRobot::new(arm.clone(), start).ok()?);
    let (mut held_steps, mut saturated_steps) = (0, 0);
    for k in 0..max_steps {
        let pose = robot.base_from_flange();
        let out = law.compute(&scene.inputs(&pose, &desired_flange), &gain);
        if tol.converged(&out) {
            // converged on the law's error means at the desired flange pose
            let d = desired_flange.inverse() * pose;
            if law == ControlLaw::Paper {
                assert!(d.translation.vector.norm() <= 1e-3 && d.rotation.angle() <= 0.1f64.to_radians());
            }
            return Some(Run {
                steps: k,
                held_steps,
                saturated_steps,
            });
        }
        let rep = robot.apply_twist(&out.flange_twist_base, dt, &solver).ok()?;
        held_steps += usize::from(!rep.held.is_empty());
        saturated_steps += usize::from(rep.saturation_scale < 1.0);
        // limits never exceeded, exactly, in controller angles
        assert!(arm
            .limits()
            .controller_violations(robot.controller_positions(), 0.0)
            .is_empty());
    }
    None
}

fn starts(n: usize, seed: u64) -> Vec<Vec<f64>> {
    let arm = catalyst5t::arm();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let qd = desired_q();
    let mut out = Vec::new();
    while out.len() < n {
        let q: Vec<f64> = qd
            .iter()
            .map(|x| x + rng.random_range(-30f64..30.0).to_radians())
            .collect();
        if arm.limits().within_limits(&q, 0.0) {
            out.push(q);
        }
    }
    out
}

fn median(v: &mut [usize]) -> usize {
    v.sort_unstable();
    v[v.len() / 2]
}

#[test]
fn desired_configuration_is_within_limits_and_looks_down() {
    let arm = catalyst5t::arm();
    assert!(arm.limits().within_limits(&desired_q(), 0.0));
    let t = arm.base_from_flange(&desired_q()) * catalyst5t::flange_from_camera();
    let z = t.rotation * nalgebra::Vector3::z();
    assert!((z + nalgebra::Vector3::z()).norm() < 1e-12);
    assert!((t.translation.vector.z - 0.316).abs() < 1e-3);
}

#[test]
fn paper_law_drives_the_catalyst_to_the_desired_pose() {
    let mut steps = Vec::new();
    let (mut held, mut sat) = (0, 0);
    for (i, q0) in starts(20, 2026).iter().enumerate() {
        let r = run(ControlLaw::Paper, q0, 1000).unwrap_or_else(|| panic!("start {i} ({q0:?}) did not converge"));
        steps.push(r.steps);
        held += r.held_steps;
        sat += r.saturated_steps;
    }
    let max = *steps.iter().max().unwrap_or(&0);
    let med = median(&mut steps);
    println!(
        "paper law, Catalyst-5T, 20 starts: median {med} steps, max {max} \
         (reference: median 68, max 76); steps with a held joint {held}, saturated {sat}"
    );
    assert!((50..=90).contains(&med), "median {med}");
    assert!(max <= 110, "max {max}");
}

#[test]
fn camera_frame_laws_also_drive_the_catalyst() {
    for law in [
        ControlLaw::DesiredCameraFromCamera,
        ControlLaw::CameraFromTarget,
        ControlLaw::TwoAndHalfD,
    ] {
        let mut steps = Vec::new();
        for (i, q0) in starts(20, 2026).iter().enumerate() {
            let r = run(law, q0, 1000).unwrap_or_else(|| panic!("{law}: start {i} ({q0:?}) did not converge"));
            steps.push(r.steps);
        }
        let max = *steps.iter().max().unwrap_or(&0);
        let med = median(&mut steps);
        println!("{law} law, Catalyst-5T, 20 starts: median {med} steps, max {max}");
        assert!(max <= 200, "{law}: max {max}");
    }
}
