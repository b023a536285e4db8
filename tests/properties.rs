//! Property tests (proptest) beyond the estimators' own: every method is exact on
//! noise-free images of the cube, random clouds and planar targets with cameras that are
//! not the paper's (fx ≠ fy, off-centre principal point); SQPnP reaches the Cramér–Rao
//! bound; the EKF tracks random smooth paths; every estimator's error grows with pixel
//! noise and outliers (RANSAC's does not grow with outliers) but stays finite; the
//! kinematics (forward kinematics, Jacobian, controller angles) of the Catalyst-5T and
//! of random DH arms.

use nalgebra::{DMatrix, Isometry3, Matrix6xX, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI};
use vservo::camera::{Camera, ImageNoise, Intrinsics, NoiseModel, PixelNoise};
use vservo::estimate::{
    make_estimator, Ekf, EkfParams, EstimatorParams, Method, PoseEstimator, Refine, SqpnpParams, TargetShape,
};
use vservo::geometry::{pose_distance, pose_from_vector, pose_is_finite, Pose, PoseVector};
use vservo::robot::dh::{DhLink, SerialArm};
use vservo::robot::limits::JointLimits;
use vservo::robot::{catalyst5t, ArmRobot};
use vservo::scenario::SinusoidPath;
use vservo::target::Target;

/// The seed of these property tests: every run draws the same cases (CI is deterministic).
const PROPTEST_SEED: u64 = 2016;

/// `cases` cases drawn by ChaCha from [`PROPTEST_SEED`], no failure file written into the
/// source tree (proptest prints the minimal failing input instead). Proptest's
/// `PROPTEST_RNG_SEED=<u64>` replaces the seed (`PROPTEST_CASES` the count): `proptest!`
/// applies the environment over this configuration. The seed in use is printed to
/// stderr, which the test harness shows with a failure.
fn seeded(cases: u32) -> ProptestConfig {
    use proptest::test_runner::{contextualize_config, RngAlgorithm, RngSeed};
    let config = ProptestConfig {
        cases,
        rng_algorithm: RngAlgorithm::ChaCha,
        rng_seed: RngSeed::Fixed(PROPTEST_SEED),
        failure_persistence: None,
        ..ProptestConfig::default()
    };
    let used = contextualize_config(config.clone());
    eprintln!(
        "proptest: {} cases, ChaCha, seed {} (replay: PROPTEST_RNG_SEED={})",
        used.cases, used.rng_seed, used.rng_seed
    );
    config
}

fn path(mean: [f64; 3], amp: [f64; 6], periods: [f64; 6], phases: [f64; 6]) -> SinusoidPath {
    SinusoidPath {
        mean_xyz: mean,
        mean_rpy_deg: [0.0, 0.0, 0.0],
        amplitude_xyz: [amp[0], amp[1], amp[2]],
        amplitude_rpy_deg: [amp[3], amp[4], amp[5]],
        period_s: periods,
        phase_deg: phases,
    }
}

fn image(truth: &Pose, object: &[Point3<f64>], noise: &ImageNoise, rng: &mut ChaCha8Rng) -> Vec<Point2<f64>> {
    let k = Camera::default().intrinsics();
    object
        .iter()
        .map(|p| noise.perturb(k.project(&(truth * p)), rng).0)
        .collect()
}

// ---------------------------------------------------------------- estimators

/// A 3 × 3 grid of 10 cm and a 10 cm square, both z = 0.
fn planar_targets() -> [Vec<Point3<f64>>; 2] {
    let grid = (0..9)
        .map(|i| Point3::new(0.05 * ((i % 3) as f64 - 1.0), 0.05 * ((i / 3) as f64 - 1.0), 0.0))
        .collect();
    let square = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .iter()
        .map(|&(u, v)| Point3::new(0.05 * u, 0.05 * v, 0.0))
        .collect();
    [grid, square]
}

/// Every method on one noise-free image: exact to 1e-6 m and 1e-6 rad (the reference
/// figures of `docs/design.md`), the EKF also after an update on the same frame. Methods that
/// refuse the target's shape (POSIT a plane, IPPE a 3-D one) must say so; posit-centroid
/// is biased by design and only has to give a finite pose.
fn assert_every_method_exact(k: &Intrinsics, object: &[Point3<f64>], truth: &Pose) -> Result<(), TestCaseError> {
    let image: Vec<Point2<f64>> = object.iter().map(|p| k.project(&(truth * p))).collect();
    let planar = object.iter().all(|p| p.z == 0.0);
    for m in Method::ALL {
        let mut est = make_estimator(m, &EstimatorParams::default(), 0.04);
        let refused = match m.needs() {
            Some(TargetShape::NonCoplanar) => planar,
            Some(TargetShape::Planar) => !planar,
            None => false,
        };
        let result = est.estimate(k, object, &image);
        if refused {
            prop_assert!(result.is_err(), "{m} should refuse this target");
            continue;
        }
        let mut e = result.map_err(|e| TestCaseError::fail(format!("{m}: {e}")))?;
        if m == Method::Ekf {
            e = est
                .estimate(k, object, &image)
                .map_err(|e| TestCaseError::fail(format!("{m}: {e}")))?;
        }
        let (dt, dr) = pose_distance(&e.camera_from_target, truth);
        if m == Method::PositCentroid {
            prop_assert!(pose_is_finite(&e.camera_from_target));
        } else {
            prop_assert!(
                dt < 1e-6 && dr < 1e-6,
                "{m} on {} points: {dt:e} m {dr:e} rad",
                object.len()
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(seeded(200))]

    /// Noise-free images with intrinsics that are not the paper's (fx ≠ fy, principal
    /// point off centre, so swapped or misplaced intrinsics would show): every method is
    /// exact on the cube, on random clouds of 6–30 points and on planar targets (the
    /// grid and the square, within 50° of face-on).
    #[test]
    fn every_method_is_exact_without_noise(
        fx in 300.0..1500.0f64, aspect in 0.8..1.25f64, cx in 400.0..900.0f64, cy in 300.0..700.0f64,
        depth in 0.4..1.5f64, x in -0.2..0.2f64, y in -0.2..0.2f64,
        roll in -PI..PI, pitch in -FRAC_PI_2..FRAC_PI_2, yaw in -PI..PI,
        tilt in prop::array::uniform2(-0.87..0.87f64),
        n in 6usize..=30, seed in any::<u64>(),
    ) {
        let k = Intrinsics { fx, fy: fx * aspect, cx, cy };
        let truth = pose_from_vector(&PoseVector::new(x * depth, y * depth, depth, roll, pitch, yaw));
        assert_every_method_exact(&k, &Target::cube(0.1).points3(), &truth)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let cloud: Vec<Point3<f64>> = (0..n)
            .map(|_| Point3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1)))
            .collect();
        assert_every_method_exact(&k, &cloud, &truth)?;
        // planar targets facing the camera: the plane's normal z within 50° of −z_camera
        let facing = UnitQuaternion::from_euler_angles(tilt[0], tilt[1], 0.0)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
        let planar_truth = Isometry3::from_parts(Translation3::new(x * depth, y * depth, depth), facing);
        for target in planar_targets() {
            assert_every_method_exact(&k, &target, &planar_truth)?;
        }
    }
}

/// SQPnP against the Cramér–Rao bound: 300 seeded trials, 1 px noise, the cube 0.5 m
/// away at random orientations (the paper's camera). The RMS errors are within 1.15× /
/// 1.05× the bound in translation / rotation (the bound from the projection Jacobian,
/// `vservo::crlb::pose_bound`, its RMS over the same poses: about 2.04 mm / 9.30 mrad).
/// The other methods' ratios are printed for the README.
#[test]
fn sqpnp_reaches_the_cramer_rao_bound() {
    let k = Camera::default().intrinsics();
    let cube = Target::cube(0.1).points3();
    let noise = PixelNoise { sigma: 1.0 };
    let mut rng = ChaCha8Rng::seed_from_u64(2020);
    let refined = EstimatorParams {
        sqpnp: SqpnpParams { refine: Refine::Lm },
        ..EstimatorParams::default()
    };
    let mut methods: Vec<(String, Box<dyn PoseEstimator>)> = [
        Method::Sqpnp,
        Method::Epnp,
        Method::EpnpGn,
        Method::Posit,
        Method::Ransac,
    ]
    .iter()
    .map(|&m| (m.to_string(), make_estimator(m, &EstimatorParams::default(), 0.04)))
    .collect();
    methods.push(("sqpnp + lm".into(), make_estimator(Method::Sqpnp, &refined, 0.04)));
    let trials = 300;
    let mut bound = [0.0; 2];
    let mut errors = vec![[0.0; 2]; methods.len()];
    for _ in 0..trials {
        let truth = pose_from_vector(&PoseVector::new(
            0.0,
            0.0,
            0.5,
            rng.random_range(-PI..PI),
            rng.random_range(-FRAC_PI_2..FRAC_PI_2),
            rng.random_range(-PI..PI),
        ));
        let image: Vec<Point2<f64>> = cube
            .iter()
            .map(|p| noise.apply(k.project(&(truth * p)), &mut rng))
            .collect();
        let b = vservo::crlb::pose_bound(&k, &truth, &cube, noise.sigma).unwrap();
        let (bt, br) = (b.translation_rms_m, b.rotation_rms_rad);
        bound[0] += bt * bt;
        bound[1] += br * br;
        for ((name, est), acc) in methods.iter_mut().zip(errors.iter_mut()) {
            let e = est
                .estimate(&k, &cube, &image)
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            let (dt, dr) = pose_distance(&e.camera_from_target, &truth);
            acc[0] += dt * dt;
            acc[1] += dr * dr;
        }
    }
    let bound = [(bound[0] / trials as f64).sqrt(), (bound[1] / trials as f64).sqrt()];
    eprintln!("Cramér–Rao bound: {:.3} mm, {:.3} mrad", bound[0] * 1e3, bound[1] * 1e3);
    let mut ratios = Vec::new();
    for ((name, _), e) in methods.iter().zip(&errors) {
        let rms = [(e[0] / trials as f64).sqrt(), (e[1] / trials as f64).sqrt()];
        let ratio = [rms[0] / bound[0], rms[1] / bound[1]];
        eprintln!(
            "{name:<12} RMS {:.3} mm {:.3} mrad = {:.3}× / {:.3}× the bound",
            rms[0] * 1e3,
            rms[1] * 1e3,
            ratio[0],
            ratio[1]
        );
        ratios.push(ratio);
    }
    // the bound itself: the reference figures of the paper's camera and cube
    assert!(
        (bound[0] / 2.04e-3 - 1.0).abs() < 0.05 && (bound[1] / 9.30e-3 - 1.0).abs() < 0.05,
        "{bound:?}"
    );
    assert!(ratios[0][0] <= 1.15 && ratios[0][1] <= 1.05, "sqpnp: {:?}", ratios[0]);
}

proptest! {
    #![proptest_config(seeded(48))]

    /// The EKF on a random smooth 6-DOF path (noise-free images, R matched to them):
    /// after a second of tracking it stays within 40 µm and 0.01° of the truth; with
    /// 1 px noise and the paper's R, within 2 cm and 2° at every step and 6 mm and 1.2°
    /// RMS over the path, and always finite. Measured over these 48 paths (steps 25–99):
    /// noise-free, at most 13.3 µm and 0.0032°; with noise, at most 12.3 mm and 1.36° at a
    /// step, and a path's RMS at most 3.8 mm and 0.77° (median 2.1 mm, 0.43°). The bounds
    /// are 1.5–3.1× those.
    #[test]
    fn ekf_tracks_a_random_smooth_path(
        x in -0.05..0.05f64, y in -0.05..0.05f64, z in 0.45..0.8f64,
        amp in prop::array::uniform6(0.0..1.0f64),
        periods in prop::array::uniform6(6.0..15.0f64),
        phases in prop::array::uniform6(0.0..360.0f64),
        seed in any::<u64>(),
    ) {
        let amp = [amp[0] * 0.05, amp[1] * 0.05, amp[2] * 0.1, amp[3] * 20.0, amp[4] * 15.0, amp[5] * 20.0];
        let p = path([x, y, z], amp, periods, phases);
        let object = Target::cube(0.1).points3();
        let k = Camera::default().intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for (r, sigma, tol_t, tol_r, rms_t, rms_r) in [
            (1.0, 0.0, 40e-6, 0.01f64.to_radians(), f64::INFINITY, f64::INFINITY),
            (1000.0, 1.0, 2e-2, 2f64.to_radians(), 6e-3, 1.2f64.to_radians()),
        ] {
            let mut sum_sq = (0.0, 0.0);
            let mut ekf = Ekf::new(EkfParams { r, ..EkfParams::default() }, 0.04);
            let noise = ImageNoise::gaussian(sigma);
            for step in 0..100 {
                let truth = p.camera_from_target(step as f64 * 0.04);
                let img = image(&truth, &object, &noise, &mut rng);
                let est = ekf.estimate(&k, &object, &img).unwrap();
                prop_assert!(pose_is_finite(&est.camera_from_target));
                if step >= 25 {
                    let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
                    prop_assert!(dt < tol_t && dr < tol_r, "r {r} sigma {sigma} step {step}: {dt} m {} deg", dr.to_degrees());
                    sum_sq = (sum_sq.0 + dt * dt, sum_sq.1 + dr * dr);
                }
            }
            let (t, rot) = ((sum_sq.0 / 75.0).sqrt(), (sum_sq.1 / 75.0).sqrt());
            prop_assert!(t < rms_t && rot < rms_r, "r {r} sigma {sigma}: RMS {t} m {} deg", rot.to_degrees());
        }
    }

}

/// The outlier fraction of [`noise_and_outliers_never_give_nan`]: 0 (every frame clean),
/// uniform on [0, 0.25) or uniform on [0.25, 1), each with probability ⅓. A frame of the
/// cube's 8 points is clean with probability (1 − f)⁸: ⅓·(1 + 0.411 + 0.011) = 47 % of
/// the frames on average, against 1/9 = 11 % with f uniform on [0, 1); the rest have
/// outliers, few or many.
fn outlier_fraction() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), 0.0..0.25f64, 0.25..1.0f64]
}

/// Every estimator under random pixel noise and outliers: a finite pose or an error,
/// never a panic; the EKF stays finite over a whole sequence. A frame without outliers
/// is well-posed (the cube 0.3–3 m away, σ ≤ 5 px): on it every method but IPPE must
/// succeed, RANSAC up to σ = 4 px (its inlier threshold: above it, fewer than 4 of the 8
/// points may fall within the threshold of any pose, and it finds no consensus), and IPPE
/// must refuse the cube (`NotPlanar`) on every frame. The frames drawn are counted: at
/// least a quarter must be clean and a quarter have outliers (expected 47 % and 53 %, see
/// [`outlier_fraction`]; 404 and 556 of 960 here).
///
/// Measured over 400 such cases of 20 frames (2026-12-21): of the 3551 clean frames, all
/// seven solved each one but RANSAC two, at σ = 4.6 and 5.0 px ("no consensus"); of the
/// 3383 frames with two or more outliers, RANSAC failed 1791 (`Degenerate`), SQPnP 533
/// (`BehindCamera`), POSIT 50, EPnP 34, the EKF 10. With the fraction uniform on [0, 1)
/// instead, the same 400 cases draw 940 clean frames (12 %) and RANSAC failed on none of
/// them. RANSAC's and SQPnP's failures, split by cause on 40 000 frames drawn with the
/// uniform fraction, are in the README's outlier section: most have five or more
/// outliers among the 8 points, or σ above what the 4 px threshold admits.
#[test]
fn noise_and_outliers_never_give_nan() {
    use proptest::test_runner::{contextualize_config, TestRunner};
    let frames = std::cell::Cell::new((0usize, 0usize));
    let ransac_threshold = vservo::estimate::RansacParams::default().threshold_px;
    let strategy = (
        0.0..5.0f64,
        outlier_fraction(),
        0.0..500.0f64,
        0.3..3.0f64,
        any::<u64>(),
    );
    let mut runner = TestRunner::new(contextualize_config(seeded(48)));
    let result = runner.run(&strategy, |(sigma, fraction, offset, z, seed)| {
        let object = Target::cube(0.1).points3();
        let k = Camera::default().intrinsics();
        let noise = ImageNoise {
            sigma,
            outlier_fraction: fraction,
            outlier_offset_px: offset,
        };
        let p = path(
            [0.0, 0.0, z],
            [0.02, 0.02, 0.05, 10.0, 10.0, 10.0],
            [7.0, 8.0, 9.0, 10.0, 11.0, 12.0],
            [0.0; 6],
        );
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut estimators: Vec<(Method, Box<dyn PoseEstimator>)> = Method::ALL
            .iter()
            .map(|&m| (m, make_estimator(m, &EstimatorParams::default(), 0.04)))
            .collect();
        let (mut clean_frames, mut solved_clean, mut excused) = (0, 0, 0);
        for step in 0..20 {
            let truth = p.camera_from_target(step as f64 * 0.04);
            let mut outliers = 0;
            let img: Vec<Point2<f64>> = object
                .iter()
                .map(|q| {
                    let (pixel, outlier) = noise.perturb(k.project(&(truth * q)), &mut rng);
                    outliers += usize::from(outlier);
                    pixel
                })
                .collect();
            clean_frames += usize::from(outliers == 0);
            for (m, e) in estimators.iter_mut() {
                match e.estimate(&k, &object, &img) {
                    Ok(est) => {
                        prop_assert!(*m != Method::Ippe, "ippe accepted the cube");
                        prop_assert!(pose_is_finite(&est.camera_from_target), "{m}");
                        prop_assert!(est.reprojection_rms_px.is_none_or(f64::is_finite), "{m}");
                        solved_clean += usize::from(outliers == 0);
                    }
                    Err(err) if *m == Method::Ippe => {
                        prop_assert_eq!(err, vservo::estimate::EstimateError::NotPlanar { method: "ippe" });
                    }
                    Err(_) if *m == Method::Ransac && outliers == 0 && sigma > ransac_threshold => {
                        excused += 1;
                    }
                    Err(err) => {
                        prop_assert!(
                            outliers > 0,
                            "{m} failed on a frame without outliers (step {step}, σ {sigma} px): {err}"
                        );
                    }
                }
            }
        }
        prop_assert_eq!(solved_clean + excused, 7 * clean_frames);
        let (clean, total) = frames.get();
        frames.set((clean + clean_frames, total + 20));
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    let (clean, total) = frames.get();
    eprintln!("{clean} clean frames of {total}");
    assert!(
        4 * clean >= total && 4 * (total - clean) >= total,
        "{clean} clean frames of {total}"
    );
}

/// Errors grow with pixel noise and with outliers, for every estimator but RANSAC: the
/// RMS pose error over 400 frames of the paper's cube is ordered noise-free < 1 px <
/// 1 px + 10 % outliers (50 px); RANSAC's does not grow with the outliers; nothing is NaN.
#[test]
fn errors_grow_with_noise_and_outliers() {
    let object = Target::cube(0.1).points3();
    let k = Camera::default().intrinsics();
    let p = path(
        [0.0, 0.0, 0.6],
        [0.08, 0.06, 0.15, 30.0, 20.0, 25.0],
        [10.0, 8.0, 12.0, 10.0, 7.0, 9.0],
        [0.0, 90.0, 0.0, 0.0, 45.0, 30.0],
    );
    let levels = [
        ImageNoise::gaussian(0.0),
        ImageNoise::gaussian(1.0),
        ImageNoise {
            sigma: 1.0,
            outlier_fraction: 0.1,
            outlier_offset_px: 50.0,
        },
    ];
    for m in Method::ALL {
        if m.needs() == Some(TargetShape::Planar) {
            continue; // IPPE: the cube is not planar
        }
        let mut rms = Vec::new();
        for noise in &levels {
            let mut rng = ChaCha8Rng::seed_from_u64(2016);
            let mut e = make_estimator(m, &EstimatorParams::default(), 0.04);
            let (mut sum_t, mut sum_r, mut n) = (0.0, 0.0, 0);
            for step in 0..400 {
                let truth = p.camera_from_target(step as f64 * 0.04);
                let img = image(&truth, &object, noise, &mut rng);
                let est = e.estimate(&k, &object, &img).unwrap_or_else(|err| panic!("{m}: {err}"));
                assert!(pose_is_finite(&est.camera_from_target));
                let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
                if step >= 25 {
                    sum_t += dt * dt;
                    sum_r += dr * dr;
                    n += 1;
                }
            }
            rms.push(((sum_t / n as f64).sqrt(), (sum_r / n as f64).sqrt()));
        }
        eprintln!(
            "{m:<15} RMS error (mm, deg): noise-free {:.4}/{:.4}, 1 px {:.3}/{:.3}, 1 px + 10 % outliers {:.3}/{:.3}",
            rms[0].0 * 1e3,
            rms[0].1.to_degrees(),
            rms[1].0 * 1e3,
            rms[1].1.to_degrees(),
            rms[2].0 * 1e3,
            rms[2].1.to_degrees()
        );
        assert!(rms[0].0 < rms[1].0 && rms[0].1 < rms[1].1, "{m}: {rms:?}");
        if m == Method::Ransac {
            // robust: the outliers are rejected and the error stays near that of the
            // noise alone (measured 1.19× / 1.08×: a rejected corner leaves 7 points; the
            // others grow 7–30×)
            assert!(rms[2].0 < 1.3 * rms[1].0 && rms[2].1 < 1.2 * rms[1].1, "{m}: {rms:?}");
        } else {
            assert!(rms[1].0 < rms[2].0 && rms[1].1 < rms[2].1, "{m}: {rms:?}");
        }
    }
}

// ---------------------------------------------------------------- kinematics

/// Central finite differences of the flange pose: `[v; ω]` columns.
fn fd_jacobian(arm: &SerialArm, q: &[f64], h: f64) -> Matrix6xX<f64> {
    let mut j = Matrix6xX::zeros(arm.dof());
    for i in 0..arm.dof() {
        let (mut qp, mut qm) = (q.to_vec(), q.to_vec());
        qp[i] += h;
        qm[i] -= h;
        let (tp, tm) = (arm.base_from_flange(&qp), arm.base_from_flange(&qm));
        let lin = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
        let ang = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(&ang);
    }
    j
}

fn random_arm(params: &[(f64, f64, f64, f64)]) -> SerialArm {
    let links: Vec<DhLink> = params
        .iter()
        .map(|&(alpha, a, d, theta_offset)| DhLink {
            alpha,
            a,
            d,
            theta_offset,
        })
        .collect();
    let n = links.len();
    let pi = std::f64::consts::PI;
    let limits = JointLimits::new(vec![-pi; n], vec![pi; n], vec![3.0; n], DMatrix::identity(n, n)).unwrap();
    SerialArm::new(links, limits).unwrap()
}

proptest! {
    #![proptest_config(seeded(500))]

    /// The Catalyst-5T anywhere within its limits: the Jacobian matches finite
    /// differences to 1e-6; the flange rotation is a rotation; the last link frame is
    /// the flange; controller and DH angles round-trip.
    #[test]
    fn catalyst_kinematics_within_limits(c in prop::array::uniform5(0.0..1.0f64)) {
        let arm = catalyst5t::arm();
        let lim = arm.limits();
        let c: Vec<f64> = (0..5).map(|j| lim.lower()[j] + c[j] * (lim.upper()[j] - lim.lower()[j])).collect();
        let q = lim.dh_angles(&c);
        let back = lim.controller_angles(&q);
        for j in 0..5 {
            prop_assert!((back[j] - c[j]).abs() < 1e-12);
        }
        prop_assert!(ArmRobot::new(arm.clone(), &q).is_ok());
        let err = (arm.jacobian(&q) - fd_jacobian(&arm, &q, 1e-5)).abs().max();
        prop_assert!(err < 1e-6, "Jacobian vs finite differences: {err:e}");
        let t = arm.base_from_flange(&q);
        let r = t.rotation.to_rotation_matrix();
        prop_assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
        prop_assert!((r.matrix().transpose() * r.matrix() - nalgebra::Matrix3::identity()).abs().max() < 1e-12);
        let frames = arm.link_frames(&q);
        prop_assert_eq!(frames.len(), 6);
        let (dt, dr) = pose_distance(&frames[5], &t);
        prop_assert!(dt < 1e-12 && dr < 1e-12);
        // within the arm's reach: a2 + a3 + d5 from the shoulder (0, 0, d1)
        let shoulder = nalgebra::Vector3::new(0.0, 0.0, 0.254);
        prop_assert!((t.translation.vector - shoulder).norm() <= 0.254 + 0.254 + 0.051 + 1e-9);
    }

    /// Random standard-DH arms of 1–7 joints at random configurations: the geometric
    /// Jacobian matches finite differences of the forward kinematics.
    #[test]
    fn random_dh_arm_jacobian_matches_finite_differences(
        links in prop::collection::vec((-3.2..3.2f64, -0.5..0.5f64, -0.5..0.5f64, -3.2..3.2f64), 1..=7),
        q in prop::collection::vec(-3.2..3.2f64, 7),
    ) {
        let arm = random_arm(&links);
        let q = &q[..arm.dof()];
        let err = (arm.jacobian(q) - fd_jacobian(&arm, q, 1e-5)).abs().max();
        prop_assert!(err < 1e-6, "{} joints: {err:e}", arm.dof());
        prop_assert!(pose_is_finite(&arm.base_from_flange(q)));
    }
}
