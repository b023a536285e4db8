//! Benchmarks of the robot kinematics and the control step: FK + Jacobian of the
//! Catalyst-5T, the paper's PBVS law, and the damped-least-squares joint-rate solve.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::Vector6;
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
    c.bench_function("control/dls_joint_rates", |b| {
        b.iter(|| solver.solve(&arm, black_box(&q), black_box(&twist)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
