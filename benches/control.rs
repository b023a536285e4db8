//! Benchmarks of the robot kinematics and the control step: FK + Jacobian of the
//! Catalyst-5T, the paper's PBVS law, IBVS on the cube's 8 points and 2½-D, and the
//! damped-least-squares joint-rate solve.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::Vector6;
use vservo::control::features::{normalised_point, Interaction, PointFeature};
use vservo::control::{ControlLaw, Gain, JointRateSolver, ServoInputs};
use vservo::geometry::Pose;
use vservo::robot::catalyst5t;

fn bench(c: &mut Criterion) {
    let arm = catalyst5t::arm();
    let q = [0.1, 80f64.to_radians(), -100f64.to_radians(), 20f64.to_radians(), 0.2];
    let q_d = [0.0, 80f64.to_radians(), -100f64.to_radians(), 20f64.to_radians(), 0.0];
    let mount = catalyst5t::flange_from_camera();
    let base_from_flange = arm.base_from_flange(&q);
    let base_from_target = arm.base_from_flange(&q_d) * mount * Pose::translation(0.01, -0.02, 0.3);
    let cam = base_from_flange * mount;
    let cam_d = arm.base_from_flange(&q_d) * mount;
    let inputs = ServoInputs {
        camera_from_target: cam.inverse() * base_from_target,
        desired_camera_from_target: cam_d.inverse() * base_from_target,
        flange_from_camera: mount,
        base_from_flange,
        features: &[],
    };
    let gain = Gain::Constant(2.0);
    let solver = JointRateSolver::default();
    let twist = Vector6::new(0.02, -0.01, 0.015, 0.1, -0.05, 0.2);

    c.bench_function("catalyst5t/fk_and_jacobian", |b| {
        b.iter(|| arm.flange_and_jacobian(black_box(&q)))
    });
    c.bench_function("control/paper_law", |b| {
        b.iter(|| ControlLaw::Paper.compute(black_box(&inputs), &gain))
    });
    // the image-based laws: the cube's 8 corners, current against desired, true depths
    let cube = vservo::target::Target::cube(0.1).points3();
    let features: Vec<PointFeature> = cube
        .iter()
        .enumerate()
        .map(|(id, p)| {
            let (pc, pd) = (inputs.camera_from_target * p, inputs.desired_camera_from_target * p);
            PointFeature {
                id,
                current: normalised_point(&pc),
                current_depth: pc.z,
                desired: normalised_point(&pd),
                desired_depth: pd.z,
            }
        })
        .collect();
    let with_features = ServoInputs {
        features: &features,
        ..inputs
    };
    for (name, law) in [
        ("ibvs_8_points", ControlLaw::Ibvs(Interaction::Current)),
        ("ibvs_mean_8_points", ControlLaw::Ibvs(Interaction::Mean)),
        ("two_and_half_d", ControlLaw::TwoAndHalfD),
    ] {
        c.bench_function(&format!("control/{name}"), |b| {
            b.iter(|| law.compute(black_box(&with_features), &gain))
        });
    }
    c.bench_function("control/dls_joint_rates", |b| {
        b.iter(|| solver.solve(&arm, black_box(&q), black_box(&twist)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
