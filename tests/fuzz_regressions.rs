//! Every crash the fuzz targets found (`fuzz/regressions/<target>/`, raw fuzzer inputs)
//! replayed through the targets' own checks, plus each one written out as a plain case.
//! Run the fuzzers with `scripts/fuzz.sh`.

#[path = "../fuzz/fuzz_targets/common/estimators.rs"]
#[allow(dead_code)]
mod estimators_target;
#[path = "../fuzz/fuzz_targets/common/scenario.rs"]
#[allow(dead_code)]
mod scenario_target;

use nalgebra::{Point2, Point3};
use std::path::PathBuf;
use vservo::camera::Intrinsics;
use vservo::estimate::{make_estimator, EstimateError, EstimatorParams, Method};
use vservo::scenario::Scenario;

fn inputs(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/regressions")
        .join(target);
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| {
            let p = e.unwrap().path();
            (p.display().to_string(), std::fs::read(&p).unwrap())
        })
        .collect();
    v.sort();
    v
}

#[test]
fn scenario_parser_crashes_replay_clean() {
    let all = inputs("scenario_parser");
    assert!(!all.is_empty());
    for (name, data) in all {
        eprintln!("{name}");
        scenario_target::run(&data);
    }
}

/// The fuzzer's seed corpus, the shipped scenarios, runs whole under the target's
/// per-step checks (the sweep files are not scenarios: they give one-line errors).
#[test]
fn shipped_scenarios_run_whole_under_the_fuzz_checks() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut ran = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let data = std::fs::read(&path).unwrap();
        eprintln!("{}", path.display());
        scenario_target::run(&data);
        ran += 1;
    }
    assert!(ran >= 10, "{ran} scenarios");
}

/// The fuzz target's work budget counts RANSAC's samples (a noise-and-outliers path with
/// RANSAC at its iteration limit on every frame took 21 s of one input): the shipped
/// scenario (8 points, 6 estimators and the truth, RANSAC up to 1000 samples: 8 056
/// point-steps a frame) is cut from 251 frames to 24; at 10⁶ samples even one frame is over
/// the budget, so RANSAC's limit is halved until a frame fits (15 625 samples), one frame.
#[test]
fn the_fuzz_budget_counts_ransac_samples() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/noise_outliers.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let shipped = Scenario::from_json(&text, "noise_outliers.json").unwrap();
    assert_eq!(shipped.pose_estimation_steps(), 251);
    assert_eq!(scenario_target::frame_cost(&shipped), 8 * (1 + 5 + 1001));
    let cut = scenario_target::within_budget(&shipped);
    assert_eq!(cut.pose_estimation_steps(), 24);
    assert_eq!(cut.estimator_params.ransac.max_iterations, 1000);
    assert!(cut.pose_estimation_steps() * scenario_target::frame_cost(&cut) <= scenario_target::WORK_BUDGET);

    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["estimator_params"]["ransac"] = serde_json::json!({"max_iterations": 1_000_000});
    let heavy = Scenario::from_json(&v.to_string(), "heavy.json").unwrap();
    let cut = scenario_target::within_budget(&heavy);
    assert_eq!(cut.estimator_params.ransac.max_iterations, 15_625);
    assert_eq!(cut.pose_estimation_steps(), 1);
    assert!(scenario_target::frame_cost(&cut) <= scenario_target::WORK_BUDGET);
}

#[test]
fn estimator_crashes_replay_clean() {
    let all = inputs("estimators");
    assert!(!all.is_empty());
    for (name, data) in all {
        eprintln!("{name}");
        estimators_target::run(&data);
    }
}

/// Found by `scenario_parser`: an unknown field whose name holds newlines and backticks
/// gave a multi-line error, and the "did you mean" rewrite cut the name at its first
/// backtick. Now the error is one line (control characters escaped) and the name whole.
#[test]
fn unknown_field_with_newlines_and_backticks_is_one_line() {
    let text = "{\"name\": \"t\", \"wn field `x\\n= 1: `, expected\": 3}";
    let e = Scenario::from_json(text, "f.json").unwrap_err();
    let line = e.to_string();
    assert!(!line.contains('\n'), "{line}");
    assert!(
        line.contains("unknown field `wn field `x\\n= 1: `, expected`"),
        "{line}"
    );
    assert!(line.contains("expected one of `name`"), "{line}");
}

/// Found by `estimators` (crash-07a675aa…): a camera with fy ≈ 1e281 and points at
/// ~5e25 m made EPnP return a pose whose reprojection error overflowed to infinity.
/// `finish` now refuses a non-finite reprojection error: `InvalidInput`.
#[test]
fn overflowing_reprojection_is_an_error_not_an_infinite_rms() {
    let k = Intrinsics {
        fx: 5.142912663207646e25,
        fy: 9.65262584207888e280,
        cx: -3.3126265572765444e-206,
        cy: -1.075675313938059e-204,
    };
    let t = 1.075675313938059e-204;
    let big = 5.142912663207646e25;
    let object = [
        Point3::new(-t, t, -t),
        Point3::new(-t, -t, 5.142912663225307e25),
        Point3::new(2.4180113663308847e24, 3.659489569257044e25, 5.141968189911072e25),
        Point3::new(big, big, 5.05e-319),
    ];
    let image = [
        Point2::new(6.63621026516e-313, -t),
        Point2::new(-1.0756749337197457e-204, -t),
        Point2::new(big, big),
        Point2::new(big, -4.181122535411742e-235),
    ];
    for m in Method::ALL {
        match make_estimator(m, &EstimatorParams::default(), 0.04).estimate(&k, &object, &image) {
            Ok(e) => assert!(
                e.reprojection_rms_px.is_none_or(f64::is_finite),
                "{m}: RMS {:?}",
                e.reprojection_rms_px
            ),
            Err(e) => {
                if matches!(m, Method::Epnp | Method::EpnpGn) {
                    assert!(matches!(e, EstimateError::InvalidInput { .. }), "{m}: {e}");
                }
            }
        }
    }
}
