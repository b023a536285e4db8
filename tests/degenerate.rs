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

/// An outcome in a word: `ok`, or the kind of error (the variant of [`EstimateError`]).
fn kind(r: &Result<PoseEstimate, EstimateError>) -> &'static str {
    match r {
        Ok(_) => "ok",
        Err(EstimateError::InsufficientCorrespondences { .. }) => "insufficient",
        Err(EstimateError::MismatchedLengths { .. }) => "mismatched",
        Err(EstimateError::InvalidInput { .. }) => "invalid",
        Err(EstimateError::CoplanarPoints { .. }) => "coplanar",
        Err(EstimateError::NotPlanar { .. }) => "not-planar",
        Err(EstimateError::Degenerate { .. }) => "degenerate",
        Err(EstimateError::BehindCamera) => "behind",
        Err(EstimateError::NotConverged { .. }) => "not-converged",
        Err(EstimateError::NotInitialised { .. }) => "not-initialised",
    }
}

/// Each method's outcome is the one expected (`expected[i]` for `Method::ALL[i]`: `ok`
/// or an error kind of [`kind`]), and every pose returned is finite, with a finite
/// reprojection error and every point in front of the camera. Returns how many
/// succeeded (the count `expected` implies, checked here too).
fn assert_outcomes(
    results: &[(Method, Result<PoseEstimate, EstimateError>)],
    object: &[Point3<f64>],
    expected: &[&str; 8],
    case: &str,
) -> usize {
    assert_eq!(results.len(), expected.len());
    let got: Vec<(Method, &str)> = results.iter().map(|(m, r)| (*m, kind(r))).collect();
    let want: Vec<(Method, &str)> = Method::ALL.iter().copied().zip(expected.iter().copied()).collect();
    assert_eq!(got, want, "{case}: {results:?}");
    let mut ok = 0;
    for (m, r) in results {
        if let Ok(est) = r {
            ok += 1;
            assert!(pose_is_finite(&est.camera_from_target), "{case} {m}: non-finite pose");
            assert!(
                est.reprojection_rms_px.is_none_or(f64::is_finite),
                "{case} {m}: non-finite RMS"
            );
            for p in object {
                assert!(
                    (est.camera_from_target * p).z > 0.0,
                    "{case} {m}: a point behind the camera"
                );
            }
        }
    }
    assert_eq!(ok, expected.iter().filter(|k| **k == "ok").count());
    ok
}

fn scenario_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios").join(name)
}

/// `Method::ALL`'s outcomes on a planar target: POSIT and its centroid variant refuse.
const COPLANAR: [&str; 8] = ["coplanar", "coplanar", "ok", "ok", "ok", "ok", "ok", "ok"];
/// On the cube (not planar), noise-free or not: IPPE refuses, every other method solves.
const CUBE: [&str; 8] = ["ok", "ok", "ok", "ok", "ok", "ok", "not-planar", "ok"];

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
            let case = format!("coplanar, {} points", object.len());
            let ok = assert_outcomes(&results, &object, &COPLANAR, &case);
            assert_eq!(ok, 6, "{case}");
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

/// Collinear and nearly collinear points (off the line by ≤ 1e-7 m): POSIT says
/// `CoplanarPoints`, every other method `Degenerate` (never a NaN). Off the line by
/// 1e-5 and 1e-4 (of a 14 cm line), POSIT still refuses as coplanar, IPPE as not planar,
/// and EPnP, EPnP+GN, the EKF, SQPnP and RANSAC recover the pose (measured on
/// 2026-12-15: worst 5.2e-12 m / 4.2e-9 rad, EPnP at 1e-5; tolerance 1e-8, about 2.4×,
/// because these are rounding-level); at 1e-3 every method but IPPE solves.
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
        let expected = [
            "coplanar",
            "coplanar",
            "degenerate",
            "degenerate",
            "degenerate",
            "degenerate",
            "degenerate",
            "degenerate",
        ];
        assert_eq!(
            assert_outcomes(&results, &object, &expected, &format!("offset {offset}")),
            0
        );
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
        let results = all_estimators(&object, &image);
        let case = format!("off the line by {offset}");
        let expected = if offset < 1e-3 {
            ["coplanar", "coplanar", "ok", "ok", "ok", "ok", "not-planar", "ok"]
        } else {
            CUBE
        };
        assert_outcomes(&results, &object, &expected, &case);
        for (m, r) in &results {
            if let (Method::Epnp | Method::EpnpGn | Method::Ekf | Method::Sqpnp | Method::Ransac, Ok(est)) = (m, r) {
                let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
                assert!(dt < 1e-8 && dr < 1e-8, "{case} {m}: {dt:e} m {dr:e} rad");
            }
        }
    }
}

/// Very close (a 2 cm cube 6 cm away) and very far (the 10 cm cube 50 m away, ~1.2 px
/// across), noise-free: every method but IPPE (which refuses the cube: not planar)
/// succeeds and is exact up to rounding, in translation and rotation; posit-centroid
/// keeps its bias (the centroid is not the image of the centre), in translation only.
/// Measured on 2026-12-15: close, worst 1.3e-11 m / 1.0e-10 rad (POSIT), posit-centroid
/// 7.28e-5 m; far, worst 2.4e-10 m (POSIT) / 5.4e-11 rad, posit-centroid 5.83e-7 m. The
/// tolerances: 1e-9 for the rounding-level values (≥ 4× the worst: rounding moves with
/// the platform), 1.4× and 1.7× the posit-centroid biases. With 1 px noise far away the
/// estimate is poor, but all 50 noisy frames give the same outcomes: a finite pose from
/// each of the seven, IPPE's refusal.
#[test]
fn targets_very_close_and_very_far() {
    let close = Target::cube(0.02).points3();
    let truth = pose(0.002, -0.001, 0.06, 0.3, 0.2, -0.1);
    let results = all_estimators(&close, &project(&truth, &close));
    assert_eq!(assert_outcomes(&results, &close, &CUBE, "close"), 7);
    assert_eq!(results[6].1, Err(EstimateError::NotPlanar { method: "ippe" }));
    for (m, r) in &results {
        let Ok(est) = r else { continue };
        let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
        let tol_t = if *m == Method::PositCentroid { 1e-4 } else { 1e-9 };
        assert!(dt < tol_t && dr < 1e-9, "{m} close: {dt:e} m {dr:e} rad");
    }
    let cube = Target::cube(0.1).points3();
    let far = pose(0.5, -0.3, 50.0, 0.3, 0.2, -0.1);
    let image = project(&far, &cube);
    let results = all_estimators(&cube, &image);
    assert_eq!(assert_outcomes(&results, &cube, &CUBE, "far"), 7);
    for (m, r) in &results {
        let Ok(est) = r else { continue };
        let (dt, dr) = pose_distance(&est.camera_from_target, &far);
        let tol_t = if *m == Method::PositCentroid { 1e-6 } else { 1e-9 };
        assert!(dt < tol_t && dr < 1e-9, "{m} far, noise-free: {dt:e} m {dr:e} rad");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(50);
    let noise = PixelNoise { sigma: 1.0 };
    let mut solved = 0;
    for frame in 0..50 {
        let noisy: Vec<Point2<f64>> = image.iter().map(|p| noise.apply(*p, &mut rng)).collect();
        solved += assert_outcomes(
            &all_estimators(&cube, &noisy),
            &cube,
            &CUBE,
            &format!("far, 1 px, {frame}"),
        );
    }
    assert_eq!(solved, 7 * 50);
}

/// Points behind the camera: the camera never reports them (`Observation::capture`
/// drops them). An image made of their (mirrored) projections: EPnP (and EPnP+GN, the
/// EKF it initialises) finds no pose (`Degenerate`); POSIT, posit-centroid, SQPnP and
/// RANSAC return the mirrored pose with every point in front; IPPE refuses the cube.
/// A cube straddling the camera centre (z from −0.03 to 0.07 m): EPnP, EPnP+GN, the EKF,
/// SQPnP and RANSAC say `BehindCamera`, POSIT does not converge. 16 errors of 24.
#[test]
fn points_behind_the_camera() {
    let cube = Target::cube(0.1).points3();
    let cam = Camera::default();
    let behind = pose(0.0, 0.0, -0.5, 0.2, 0.1, 0.0);
    let points: Vec<Point3<f64>> = cube.iter().map(|p| behind * p).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let obs = vservo::camera::Observation::capture(&cam, &points, &PixelNoise { sigma: 0.0 }, &mut rng);
    assert!(obs.is_empty(), "points behind the camera are not seen");
    let mirrored = [
        "ok",
        "ok",
        "degenerate",
        "degenerate",
        "degenerate",
        "ok",
        "not-planar",
        "ok",
    ];
    let straddling = [
        "not-converged",
        "not-converged",
        "behind",
        "behind",
        "behind",
        "behind",
        "not-planar",
        "behind",
    ];
    let mut solved = 0;
    for (truth, expected, case) in [
        (behind, mirrored, "behind"),
        (pose(0.05, 0.0, -0.3, 1.0, 0.2, 0.4), mirrored, "behind, turned"),
        (pose(0.0, 0.0, 0.02, 0.0, 0.0, 0.0), straddling, "straddling"),
    ] {
        let image = project(&truth, &cube);
        solved += assert_outcomes(&all_estimators(&cube, &image), &cube, &expected, case);
    }
    assert_eq!(solved, 8, "16 of the 24 calls fail");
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
