//! Edge cases of the simulation core that mutation testing (`scripts/mutants.sh`) found
//! unchecked: each test pins a boundary or a branch that a mutant changed without any
//! other test noticing.

use nalgebra::Point3;
use vservo::camera::{Camera, ImageNoise, MIN_DEPTH};

#[test]
fn a_point_exactly_at_the_minimum_depth_is_not_visible() {
    let cam = Camera::default();
    // on the optical axis, so the pixel is the principal point, inside the image
    assert!(cam.project_visible(&Point3::new(0.0, 0.0, MIN_DEPTH)).is_none());
    assert!(cam
        .project_visible(&Point3::new(0.0, 0.0, MIN_DEPTH * (1.0 + 1e-9)))
        .is_some());
}

#[test]
fn noise_serialises_without_its_defaults_and_with_what_differs() {
    let default = serde_json::to_value(ImageNoise {
        sigma: 1.0,
        ..ImageNoise::default()
    })
    .unwrap();
    assert_eq!(default, serde_json::json!({"sigma": 1.0}));
    let other = ImageNoise {
        sigma: 1.0,
        outlier_fraction: 0.1,
        outlier_offset_px: 20.0,
    };
    let v = serde_json::to_value(other).unwrap();
    assert_eq!(
        v,
        serde_json::json!({"sigma": 1.0, "outlier_fraction": 0.1, "outlier_offset_px": 20.0})
    );
    // and it reads back as it was
    assert_eq!(serde_json::from_value::<ImageNoise>(v).unwrap(), other);
}

#[test]
fn a_joint_at_its_lower_limit_commanded_outward_is_held() {
    use nalgebra::{DVector, Vector6};
    use vservo::control::joint_rates::JointRateSolver;
    use vservo::robot::catalyst5t;
    let arm = catalyst5t::arm();
    let limits = arm.limits();
    // controller J4 exactly on its lower limit (−110°), the others inside theirs
    let c = [0.0, 60.0, -60.0, -110.0, 0.0].map(|d: f64| d.to_radians());
    let q = limits.dh_angles(&c);
    let jc = arm.controller_jacobian(&q);
    // a twist that drives controller J4 outward (negative) and J1 a little
    let mut dc = DVector::zeros(5);
    dc[3] = -0.5;
    dc[0] = 0.1;
    let twist = Vector6::from_column_slice((&jc * &dc).as_slice());
    let solver = JointRateSolver::default();
    let r = solver.solve(&arm, &q, &twist).unwrap();
    assert_eq!(r.held, vec![3]);
    assert_eq!(r.controller[3], 0.0);
    // commanded inward it is free
    let r_in = solver.solve(&arm, &q, &(-twist)).unwrap();
    assert!(
        r_in.held.is_empty() && r_in.controller[3] > 0.0,
        "{:?}",
        r_in.controller
    );
}

#[test]
fn posit_centroid_reads_the_centre_of_the_image_points_noise_free() {
    use vservo::estimate::{make_estimator, EstimatorParams, Method};
    use vservo::geometry::{pose_distance, pose_from_vector, PoseVector};
    use vservo::target::Target;
    let cam = Camera::default();
    let k = cam.intrinsics();
    let cube = Target::cube(0.1).points3();
    let mut est = make_estimator(Method::PositCentroid, &EstimatorParams::default(), 0.04);
    // Off the axis the centroid of the image points is not the image of the cube's
    // centre. The reading's whole error follows from that: the cube's points are centred
    // on its centre, so the object matrix B of eq. (10)–(11) sums to zero over the points
    // and a reference image shifted by (δx, δy) leaves I, J, the εi and so the rotation
    // and the depth Z₀ as with the true image of the centre; the translation is then
    // Z₀·(x̄, ȳ, 1) with (x̄, ȳ) the normalised image centroid, against Z₀·(x_c, y_c, 1).
    // Expected error Z₀·‖(x̄ − x_c, ȳ − y_c)‖, computed here from the projected points:
    // 0.4115, 1.0073 and 0.0093 mm for these poses, matched to 1e-10 m (measured 1.3e-12 m
    // at most: POSIT stops when no εi moves by more than 1e-9). The rotation is exact to
    // 7e-10 rad (measured; bound 5e-9).
    for (x, y, z) in [(0.05, -0.03, 0.6), (-0.08, 0.06, 0.5), (0.0, 0.0, 0.7)] {
        let truth = pose_from_vector(&PoseVector::new(x, y, z, 0.3, -0.2, 0.25));
        let image: Vec<_> = cube.iter().map(|p| k.project(&(truth * p))).collect();
        let e = est.estimate(&k, &cube, &image).unwrap();
        let (dt, dr) = pose_distance(&e.camera_from_target, &truth);
        let n = image.len() as f64;
        let (xm, ym) = image
            .iter()
            .map(|p| ((p.x - k.cx) / k.fx, (p.y - k.cy) / k.fy))
            .fold((0.0, 0.0), |(a, b), (u, v)| (a + u / n, b + v / n));
        let expected = z * (xm - x / z).hypot(ym - y / z);
        assert!(
            (dt - expected).abs() < 1e-10 && dr < 5e-9,
            "at ({x}, {y}, {z}): {dt} m (expected {expected}), {dr} rad"
        );
    }
}

#[test]
fn the_interaction_choices_print_as_the_scenario_names_them() {
    use vservo::control::features::Interaction;
    let names: Vec<String> = [Interaction::Current, Interaction::Desired, Interaction::Mean]
        .iter()
        .map(|i| i.to_string())
        .collect();
    assert_eq!(names, ["current", "desired", "mean"]);
    for n in &names {
        assert_eq!(n.parse::<Interaction>().unwrap().to_string(), *n);
    }
}

#[test]
#[should_panic(expected = "joint configuration of length 4 for a 5-joint arm")]
fn a_configuration_of_the_wrong_length_is_a_programming_error() {
    // the checked entry point is `check_configuration` (an error); the kinematics
    // assert the length, since a short slice would silently read past the arm
    let arm = vservo::robot::catalyst5t::arm();
    assert!(arm.check_configuration(&[0.0; 4]).is_err());
    let _ = arm.base_from_flange(&[0.0; 4]);
}

#[test]
fn report_units_are_mm_for_the_translation_and_degrees_for_the_angles() {
    use vservo::sim::metrics::{report_scale, COMPONENTS};
    for (i, name) in COMPONENTS.iter().enumerate() {
        let expected = if name.ends_with("_mm") {
            1000.0
        } else {
            1f64.to_degrees()
        };
        assert_eq!(report_scale(i), expected, "{name}");
    }
}

#[test]
fn the_setup_counts_the_links_it_draws() {
    let dir = env!("CARGO_MANIFEST_DIR");
    let load =
        |f: &str| vservo::scenario::Scenario::load(std::path::Path::new(&format!("{dir}/scenarios/{f}"))).unwrap();
    let arm = load("paper_pbvs_epnp.json");
    let setup = vservo::sim::pbvs::setup(&arm, arm.pbvs.as_ref().unwrap(), "paper_pbvs_epnp.json").unwrap();
    assert_eq!(setup.link_count(), 5);
}

#[test]
fn the_refinement_recovers_from_a_poor_start_by_raising_its_damping() {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    use vservo::estimate::refine::refine;
    use vservo::estimate::LmParams;
    use vservo::geometry::{pose_distance, pose_from_vector, PoseVector};
    use vservo::target::Target;
    let k = Camera::default().intrinsics();
    let cube = Target::cube(0.1).points3();
    let truth = pose_from_vector(&PoseVector::new(0.03, -0.02, 0.5, 0.3, -0.2, 0.25));
    let image: Vec<_> = cube.iter().map(|p| k.project(&(truth * p))).collect();
    // starts far enough (30 cm aside, 40 cm farther) that the first undamped steps
    // overshoot and are rejected, so the damping must grow before a step is taken
    // (measured: 7–13 iterations to 1e-12; stopping at the first rejection would leave
    // the start's 0.5 m error)
    for turn in [0.3, 0.5, 0.9] {
        let axis = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -1.0, 0.2).normalize() * turn);
        let start = Isometry3::from_parts(Translation3::new(0.3, -0.3, 0.4), axis) * truth;
        let params = LmParams {
            max_iterations: 100,
            ..LmParams::default()
        };
        let r = refine(&k, &cube, &image, start, &params);
        let (dt, dr) = pose_distance(&r.pose, &truth);
        assert!(
            dt < 1e-9 && dr < 1e-9,
            "turn {turn} rad: {dt} m, {dr} rad after {} iterations",
            r.iterations
        );
    }
}

#[test]
fn the_refinement_names_parse_as_the_command_line_gives_them() {
    use vservo::estimate::Refine;
    assert_eq!("none".parse::<Refine>().unwrap(), Refine::None);
    assert_eq!("lm".parse::<Refine>().unwrap(), Refine::Lm);
    assert!("gn".parse::<Refine>().is_err());
}

#[test]
fn ransac_keeps_as_inliers_the_points_within_its_threshold_in_pixels() {
    use vservo::estimate::{make_estimator, EstimatorParams, Method};
    use vservo::geometry::{pose_from_vector, PoseVector};
    let k = Camera::default().intrinsics();
    // 20 points of a 3-D cloud, noise-free but for one 3.5 px off (within the default
    // 4 px threshold: an inlier) and one 30 px off (an outlier)
    let object: Vec<Point3<f64>> = (0..20)
        .map(|i| {
            let t = i as f64;
            Point3::new(0.06 * (1.3 * t).sin(), 0.05 * (0.7 * t).cos(), 0.04 * (2.1 * t).sin())
        })
        .collect();
    let truth = pose_from_vector(&PoseVector::new(0.02, -0.01, 0.5, 0.2, -0.1, 0.3));
    let mut image: Vec<_> = object.iter().map(|p| k.project(&(truth * p))).collect();
    image[3].x += 3.5;
    image[11].y -= 30.0;
    let params = EstimatorParams::default();
    assert_eq!(params.ransac.threshold_px, 4.0);
    let mut est = make_estimator(Method::Ransac, &params, 0.04);
    est.estimate(&k, &object, &image).unwrap();
    let flags = est.inliers().unwrap().to_vec();
    let expected: Vec<bool> = (0..20).map(|i| i != 11).collect();
    assert_eq!(flags, expected);
}
