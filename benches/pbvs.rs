//! The closed PBVS loop: (a) one step of the loop built from the public pieces —
//! projection of the 8 cube corners with 1 px noise, EPnP, the paper's law, forward
//! kinematics + Jacobian + damped-least-squares solve + integration (target ≤ 10 µs);
//! (b) one step of the loop itself (`sim::pbvs::Servo::step`) with the paper's law, IBVS
//! and 2½-D on the Catalyst-5T (target ≤ 10 µs each); (c) a whole paper PBVS run recorded
//! to an `.rrd` file (target ≤ 0.5 s).

use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion};
use nalgebra::Point3;
use std::path::PathBuf;
use std::time::Duration;
use vservo::app::run_scenario;
use vservo::camera::{Observation, PixelNoise};
use vservo::control::{ControlLaw, ServoInputs};
use vservo::estimate::{Epnp, PoseEstimator};
use vservo::geometry::Pose;
use vservo::record::Sink;
use vservo::robot::{MotionReport, RobotModel};
use vservo::scenario::Scenario;
use vservo::sim::pbvs::{self, PbvsSetup};
use vservo::sim::rng_from_seed;

fn paper_scenario() -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/paper_pbvs_epnp.json");
    Scenario::load(&path).expect("the paper scenario is valid")
}

/// One step of the loop: image → EPnP → paper law → joint rates → motion.
fn step(
    scenario: &Scenario,
    setup: &PbvsSetup,
    desired_camera_from_target: &Pose,
    target: &[Point3<f64>],
    epnp: &mut Epnp,
    robot: &mut RobotModel,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> MotionReport {
    let noise = PixelNoise { sigma: 1.0 };
    let base_from_flange = robot.base_from_flange();
    let camera_from_target = (base_from_flange * setup.flange_from_camera).inverse() * setup.base_from_target;
    let points: Vec<Point3<f64>> = target.iter().map(|p| camera_from_target * p).collect();
    let obs = Observation::capture(&scenario.camera, &points, &noise, rng);
    let object: Vec<Point3<f64>> = obs.ids.iter().map(|&i| target[i]).collect();
    let estimate = epnp
        .estimate(&scenario.camera.intrinsics(), &object, &obs.pixels)
        .expect("the cube is in view");
    let control = ControlLaw::Paper.compute(
        &ServoInputs {
            camera_from_target: estimate.camera_from_target,
            desired_camera_from_target: *desired_camera_from_target,
            flange_from_camera: setup.flange_from_camera,
            base_from_flange,
            features: &[],
        },
        &setup.gain,
    );
    robot
        .apply_twist(&control.flange_twist_base, scenario.period, &setup.solver)
        .expect("the arm moves")
}

fn bench(c: &mut Criterion) {
    let scenario = paper_scenario();
    let setup = pbvs::setup(&scenario, scenario.pbvs.as_ref().unwrap(), "paper_pbvs_epnp.json").unwrap();
    let target = scenario.target().points3();
    let mut epnp = Epnp::new();
    let mut rng = rng_from_seed(7);
    // fixed for a run: computed once, as the loop does
    let desired = setup.desired_camera_from_target();

    c.bench_function("pbvs/closed_loop_step_epnp_1px", |b| {
        b.iter_batched_ref(
            || setup.start.clone(),
            |robot| black_box(step(&scenario, &setup, &desired, &target, &mut epnp, robot, &mut rng)),
            BatchSize::SmallInput,
        )
    });

    // the same step's parts, to see where the time goes
    let noise = PixelNoise { sigma: 1.0 };
    let base_from_flange = setup.start.base_from_flange();
    let camera_from_target = (base_from_flange * setup.flange_from_camera).inverse() * setup.base_from_target;
    let points: Vec<Point3<f64>> = target.iter().map(|p| camera_from_target * p).collect();
    let k = scenario.camera.intrinsics();
    let obs = Observation::capture(&scenario.camera, &points, &noise, &mut rng);
    let estimate = epnp.estimate(&k, &target, &obs.pixels).unwrap();
    let inputs = ServoInputs {
        camera_from_target: estimate.camera_from_target,
        desired_camera_from_target: setup.desired_camera_from_target(),
        flange_from_camera: setup.flange_from_camera,
        base_from_flange,
        features: &[],
    };
    let control = ControlLaw::Paper.compute(&inputs, &setup.gain);
    c.bench_function("pbvs/step_part/capture_8_points_1px", |b| {
        b.iter(|| Observation::capture(&scenario.camera, black_box(&points), &noise, &mut rng))
    });
    c.bench_function("pbvs/step_part/epnp", |b| {
        b.iter(|| epnp.estimate(&k, black_box(&target), black_box(&obs.pixels)))
    });
    c.bench_function("pbvs/step_part/paper_law", |b| {
        b.iter(|| ControlLaw::Paper.compute(black_box(&inputs), &setup.gain))
    });
    c.bench_function("pbvs/step_part/apply_twist", |b| {
        b.iter_batched_ref(
            || setup.start.clone(),
            |robot| robot.apply_twist(black_box(&control.flange_twist_base), scenario.period, &setup.solver),
            BatchSize::SmallInput,
        )
    });

    // one step of the loop itself (sim::pbvs::Servo) on the arm, per law, 1 px noise,
    // EPnP in the loop: projection, EPnP, the law (IBVS: features and their interaction
    // matrices), the convergence test, DLS, integration
    let mut noisy = scenario.clone();
    noisy.noise.sigma = 1.0;
    for (name, law) in [
        ("paper", ControlLaw::Paper),
        (
            "ibvs",
            ControlLaw::Ibvs(vservo::control::features::Interaction::Current),
        ),
        ("2.5d", ControlLaw::TwoAndHalfD),
    ] {
        let mut run = setup.run_of(vservo::sim::pbvs::PoseSource::Estimator(vservo::estimate::Method::Epnp));
        run.law = law;
        // steady state: one run stepped on and on (its buffers grown at the first steps;
        // past convergence the loop goes on servoing about the goal, at the same cost)
        let mut servo = pbvs::Servo::new(&noisy, &setup, 0, &run).expect("the desired image is read");
        let mut k = 0;
        for _ in 0..3 {
            servo.step(k);
            k += 1;
        }
        c.bench_function(&format!("pbvs/servo_step_{name}_epnp_1px"), |b| {
            b.iter(|| {
                k += 1;
                black_box(servo.step(k))
            })
        });
    }

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("paper_pbvs_epnp.rrd");
    let mut group = c.benchmark_group("pbvs");
    group.sample_size(10).measurement_time(Duration::from_secs(8));
    group.bench_function("paper_run_recorded_to_rrd", |b| {
        b.iter(|| run_scenario(black_box(&scenario), &Sink::Save(out.clone())).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
