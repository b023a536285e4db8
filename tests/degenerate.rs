//! Degenerate geometry, each with its documented outcome: coplanar and near-collinear
//! targets, targets very close and very far, points behind the camera, feature loss
//! while servoing, singular arm configurations and joint limits. Every estimator
//! returns an error or a finite pose, never a NaN, never a panic.

use nalgebra::{Point2, Point3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use vservo::camera::{Camera, Intrinsics, PixelNoise};
use vservo::control::JointRateSolver;
use vservo::estimate::{make_estimator, EstimateError, EstimatorParams, Method, PoseEstimate};
use vservo::geometry::{pose_distance, pose_from_vector, pose_is_finite, Pose, PoseVector};
use vservo::robot::{catalyst5t, ArmRobot, RobotModel};
use vservo::scenario::Scenario;
use vservo::sim::pbvs::{self, PbvsObserver, PbvsRunEnd, PbvsRunStart, PbvsStep, StopReason};
use vservo::target::Target;

fn k() -> Intrinsics {
    Camera::default().intrinsics()
}

fn project(pose: &Pose, object: &[Point3<f64>]) -> Vec<Point2<f64>> {
    object.iter().map(|p| k().project(&(pose * p))).collect()
}

fn pose(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Pose {
    pose_from_vector(&PoseVector::new(x, y, z, roll, pitch, yaw))
}

/// Every estimator once on the same input (the EKF's first call: its initialisation).
fn all_estimators(object: &[Point3<f64>], image: &[Point2<f64>]) -> Vec<(Method, Result<PoseEstimate, EstimateError>)> {
    Method::ALL
        .iter()
        .map(|&m| {
            let mut e = make_estimator(m, &EstimatorParams::default(), 0.04);
            (m, e.estimate(&k(), object, image))
        })
        .collect()
}

/// The invariant: an error, or a finite pose with a finite reprojection error and every
/// point in front of the camera.
fn assert_error_or_finite(results: &[(Method, Result<PoseEstimate, EstimateError>)], object: &[Point3<f64>]) {
    for (m, r) in results {
        if let Ok(est) = r {
            assert!(pose_is_finite(&est.camera_from_target), "{m}: non-finite pose");
            assert!(
                est.reprojection_rms_px.is_none_or(f64::is_finite),
                "{m}: non-finite RMS"
            );
            for p in object {
                assert!((est.camera_from_target * p).z > 0.0, "{m}: a point behind the camera");
            }
        }
    }
}

fn scenario_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios").join(name)
}

/// Coplanar targets: POSIT (and the centroid variant) refuse with `CoplanarPoints`;
/// EPnP's planar case (3 control points) recovers the pose exactly; the EKF, initialised
/// by EPnP, too.
#[test]
fn coplanar_targets_posit_refuses_epnp_solves() {
    let square = [[-0.05, -0.05], [0.05, -0.05], [0.05, 0.05], [-0.05, 0.05]];
    let grid: Vec<[f64; 2]> = (0..9)
        .map(|i| [0.05 * ((i % 3) as f64 - 1.0), 0.05 * ((i / 3) as f64 - 1.0)])
        .collect();
    for points in [square.to_vec(), grid] {
        let object: Vec<Point3<f64>> = points.iter().map(|p| Point3::new(p[0], p[1], 0.0)).collect();
        for truth in [
            pose(0.02, -0.01, 0.5, 0.3, 0.4, -0.2),
            pose(-0.05, 0.03, 0.8, -1.0, 0.2, 0.5),
        ] {
            let image = project(&truth, &object);
            let results = all_estimators(&object, &image);
            assert_error_or_finite(&results, &object);
            for (m, r) in &results {
                match m {
                    Method::Posit | Method::PositCentroid => {
                        assert!(matches!(r, Err(EstimateError::CoplanarPoints { .. })), "{m}: {r:?}");
                        let msg = r.as_ref().unwrap_err().to_string();
                        assert!(msg.contains("non-coplanar"), "{msg}");
                    }
                    _ => {
                        let est = r.as_ref().unwrap_or_else(|e| panic!("{m}: {e}"));
                        let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
                        assert!(
                            dt < 1e-6 && dr < 1e-6,
                            "{m} on {} points: {dt} m {dr} rad",
                            object.len()
                        );
                    }
                }
            }
        }
    }
    // the shipped scenario is valid (coplanar is a warning, not an error) and says so
    let s = Scenario::load(&scenario_path("degenerate_planar_target.json")).unwrap();
    assert!(
        s.warnings().iter().any(|w| w.contains("coplanar")),
        "{:?}",
        s.warnings()
    );
}

/// Collinear and nearly collinear points: an error from every estimator (never a NaN);
/// slightly off the line, an error or a finite pose.
#[test]
fn near_collinear_points_are_errors_never_nan() {
    let truth = pose(0.01, 0.02, 0.6, 0.2, 0.3, 0.1);
    for offset in [0.0, 1e-12, 1e-9, 1e-7] {
        let object: Vec<Point3<f64>> = (0..6)
            .map(|i| {
                let t = i as f64 * 0.03 - 0.075;
                Point3::new(t, 0.5 * t + offset * (i % 2) as f64, -0.2 * t + offset * (i % 3) as f64)
            })
            .collect();
        let image = project(&truth, &object);
        let results = all_estimators(&object, &image);
        for (m, r) in &results {
            assert!(r.is_err(), "{m} at offset {offset}: {r:?}");
        }
    }
    // off the line by 1e-4 of its length: whatever each estimator does, nothing NaN
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for offset in [1e-5, 1e-4, 1e-3] {
        let object: Vec<Point3<f64>> = (0..8)
            .map(|i| {
                let t = i as f64 * 0.02 - 0.07;
                Point3::new(
                    t,
                    offset * rng.random_range(-1.0..1.0),
                    offset * rng.random_range(-1.0..1.0),
                )
            })
            .collect();
        let image = project(&truth, &object);
        assert_error_or_finite(&all_estimators(&object, &image), &object);
    }
}

/// Very close (a 2 cm cube 6 cm away) and very far (the 10 cm cube 50 m away, ~1.2 px
/// across): noise-free, POSIT, EPnP, SQPnP and RANSAC are still exact up to the
/// conditioning (IPPE refuses the cube: not planar); with 1 px noise far away the
/// estimate is poor, but an error or a finite pose.
#[test]
fn targets_very_close_and_very_far() {
    let close = Target::cube(0.02).points3();
    let truth = pose(0.002, -0.001, 0.06, 0.3, 0.2, -0.1);
    for (m, r) in all_estimators(&close, &project(&truth, &close)) {
        if m == Method::Ippe {
            // IPPE is for planar targets
            assert_eq!(r, Err(EstimateError::NotPlanar { method: "ippe" }));
            continue;
        }
        let est = r.unwrap_or_else(|e| panic!("{m} close: {e}"));
        let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
        let tol = if m == Method::PositCentroid { 5e-3 } else { 1e-6 };
        assert!(dt < tol && dr < 0.05, "{m} close: {dt} m {dr} rad");
    }
    let cube = Target::cube(0.1).points3();
    let far = pose(0.5, -0.3, 50.0, 0.3, 0.2, -0.1);
    let image = project(&far, &cube);
    let results = all_estimators(&cube, &image);
    assert_error_or_finite(&results, &cube);
    for (m, r) in &results {
        if let (Method::Epnp | Method::EpnpGn | Method::Posit | Method::Sqpnp | Method::Ransac, Ok(est)) = (m, r) {
            let (dt, _) = pose_distance(&est.camera_from_target, &far);
            assert!(dt < 0.5, "{m} far, noise-free: {dt} m");
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(50);
    let noise = PixelNoise { sigma: 1.0 };
    for _ in 0..50 {
        let noisy: Vec<Point2<f64>> = image.iter().map(|p| noise.apply(*p, &mut rng)).collect();
        assert_error_or_finite(&all_estimators(&cube, &noisy), &cube);
    }
}

/// Points behind the camera: the camera never reports them (`Observation::capture`
/// drops them), and an image made of their (mirrored) projections gives every estimator
/// either `BehindCamera`, another error, or a finite pose with the points in front.
#[test]
fn points_behind_the_camera() {
    let cube = Target::cube(0.1).points3();
    let cam = Camera::default();
    let behind = pose(0.0, 0.0, -0.5, 0.2, 0.1, 0.0);
    let points: Vec<Point3<f64>> = cube.iter().map(|p| behind * p).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let obs = vservo::camera::Observation::capture(&cam, &points, &PixelNoise { sigma: 0.0 }, &mut rng);
    assert!(obs.is_empty(), "points behind the camera are not seen");
    let mut outcomes = Vec::new();
    for truth in [
        behind,
        pose(0.05, 0.0, -0.3, 1.0, 0.2, 0.4),
        pose(0.0, 0.0, 0.02, 0.0, 0.0, 0.0), // straddling the camera centre
    ] {
        let image = project(&truth, &cube);
        let results = all_estimators(&cube, &image);
        assert_error_or_finite(&results, &cube);
        outcomes.extend(results.into_iter().map(|(_, r)| r.err()));
    }
    assert!(outcomes.iter().any(|e| e.is_some()), "some estimator notices");
}

struct Collect {
    steps: Vec<(String, PbvsStep)>,
    ends: Vec<(String, PbvsRunEnd)>,
}

impl PbvsObserver for Collect {
    fn run_start(&mut self, _run: &PbvsRunStart) -> Result<(), String> {
        Ok(())
    }
    fn step(&mut self, run: &PbvsRunStart, step: &PbvsStep) -> Result<(), String> {
        self.steps.push((run.source.name().to_string(), step.clone()));
        Ok(())
    }
    fn run_end(&mut self, run: &PbvsRunStart, end: &PbvsRunEnd) -> Result<(), String> {
        self.ends.push((run.source.name().to_string(), end.clone()));
        Ok(())
    }
}

fn run_pbvs(s: &Scenario) -> Collect {
    let setup = pbvs::setup(s, s.pbvs.as_ref().unwrap(), "test").unwrap();
    let mut c = Collect {
        steps: Vec::new(),
        ends: Vec::new(),
    };
    pbvs::run(s, &setup, &mut c).unwrap();
    c
}

fn assert_steps_finite(c: &Collect) {
    for (run, s) in &c.steps {
        assert!(s.q.iter().all(|v| v.is_finite()), "{run} step {}", s.step);
        if let Some(e) = &s.estimate {
            assert!(pose_is_finite(&e.camera_from_target), "{run} step {}", s.step);
        }
        if let Some(ctl) = &s.control {
            assert!(ctl.error.iter().all(|v| v.is_finite()), "{run} step {}", s.step);
        }
        if let Some(m) = &s.motion {
            assert!(m.joint_rates.iter().all(|v| v.is_finite()), "{run} step {}", s.step);
        }
    }
}

/// Feature loss while servoing (`scenarios/pbvs_feature_loss.json`): the wrist rolls the
/// off-centre target out of the image; every estimator-driven run stops with
/// `features-lost`, the truth run goes on (it needs no image) and converges.
#[test]
fn feature_loss_stops_the_run_cleanly() {
    let s = Scenario::load(&scenario_path("pbvs_feature_loss.json")).unwrap();
    let c = run_pbvs(&s);
    assert_steps_finite(&c);
    for (run, end) in &c.ends {
        if run == "truth" {
            assert_eq!(end.stop, StopReason::Converged, "{run}");
            let min_visible = c
                .steps
                .iter()
                .filter(|(r, _)| r == "truth")
                .map(|(_, st)| st.observation.len())
                .min()
                .unwrap();
            assert!(min_visible < pbvs::MIN_FEATURES, "the target does leave the view");
        } else {
            assert!(
                matches!(end.stop, StopReason::FeaturesLost { visible } if visible < pbvs::MIN_FEATURES),
                "{run}: {:?}",
                end.stop
            );
            let json = serde_json::to_value(&end.stop).unwrap();
            assert_eq!(json["reason"], "features-lost");
        }
    }
}

/// The arm stretched straight out (CRS J2 = J3 = 0, the elbow singular, within limits):
/// damped least squares keeps ‖ċ‖ ≤ ‖ẋ‖/(2μ) and every joint within its speed, for
/// any twist, including the one along the lost direction; undamped (μ = 0) the SVD
/// fallback still returns finite rates.
#[test]
fn singular_configuration_keeps_rates_bounded() {
    let arm = catalyst5t::arm();
    let q = arm.limits().dh_angles(&[0.0, 0.0, 0.0, 0.0, 0.0]);
    let robot = ArmRobot::new(arm.clone(), &q).unwrap();
    let jc = arm.controller_jacobian(robot.q());
    let sv = nalgebra::DMatrix::from_fn(6, 5, |r, c| jc[(r, c)]).singular_values();
    assert!(sv.min() < 1e-9, "singular: {sv}");
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for damping in [1e-4, 1e-2, 0.0] {
        let solver = JointRateSolver {
            damping,
            ..JointRateSolver::default()
        };
        for i in 0..200 {
            // i = 0: straight out along the arm, the direction the arm cannot move in
            let tw = if i == 0 {
                Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            } else {
                Vector6::from_fn(|_, _| rng.random_range(-1.0..1.0))
            };
            let r = solver.solve(&arm, robot.q(), &tw).unwrap();
            assert!(r.controller.iter().all(|v| v.is_finite()));
            for (v, max) in r.controller.iter().zip(arm.limits().max_speed()) {
                assert!(v.abs() <= max * (1.0 + 1e-12));
            }
            if damping > 0.0 {
                let raw = vservo::control::joint_rates::damped_least_squares(&jc, &tw, damping).unwrap();
                assert!(raw.norm() <= tw.norm() / (2.0 * damping.sqrt()) * (1.0 + 1e-9));
            }
        }
    }
}

/// Joint limits reached: a twist that keeps pushing joints outward for 10 s drives them
/// onto their limits, where they are held or clamped (reported), never beyond.
#[test]
fn joint_limits_are_held_never_exceeded() {
    let arm = catalyst5t::arm();
    let limits = arm.limits().clone();
    let q = limits.dh_angles(&[10f64.to_radians(), 100f64.to_radians(), -20f64.to_radians(), 0.0, 0.0]);
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let solver = JointRateSolver::default();
    let mut stopped = std::collections::BTreeSet::new();
    for trial in 0..6 {
        let mut robot = RobotModel::Arm(ArmRobot::new(arm.clone(), &q).unwrap());
        let tw = Vector6::from_fn(|_, _| rng.random_range(-0.3..0.3));
        for _ in 0..250 {
            let m = robot.apply_twist(&tw, 0.04, &solver).unwrap();
            stopped.extend(m.held.iter().chain(&m.clamped).copied());
            let c = robot.controller_positions();
            for (j, &cj) in c.iter().enumerate() {
                assert!(
                    cj >= limits.lower()[j] && cj <= limits.upper()[j],
                    "trial {trial}: J{} at {}° outside {}…{}",
                    j + 1,
                    cj.to_degrees(),
                    limits.lower()[j].to_degrees(),
                    limits.upper()[j].to_degrees()
                );
            }
        }
    }
    assert!(!stopped.is_empty(), "some joint reached a limit");
}
