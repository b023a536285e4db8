//! Output files: an unwritable path is reported before the run (exit code 2), a failed
//! or killed run never leaves a file under its final name, and bad scenarios are one
//! line on stderr with exit code 2.

use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;
use vservo::app::{run_scenario, run_scenario_with, AppError, RunOptions};
use vservo::files::temporary_path;
use vservo::record::Sink;
use vservo::scenario::Scenario;

fn scenario_file(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios").join(name)
}

fn load_json(name: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(scenario_file(name)).unwrap()).unwrap()
}

fn short_pose_estimation() -> Scenario {
    let mut v = load_json("paper_pose_estimation.json");
    v["pose_estimation"]["duration"] = json!(0.2);
    Scenario::from_json(&v.to_string(), "short.json").unwrap()
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn vservo() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vservo"))
}

#[test]
fn unwritable_recording_path_is_bad_input_before_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("plain");
    std::fs::write(&plain, "a regular file").unwrap();
    // a path under a regular file fails for root too
    let out = plain.join("x.rrd");
    let e = run_scenario(&short_pose_estimation(), &Sink::Save(out.clone())).unwrap_err();
    assert!(matches!(e, AppError::Input(_)), "{e}");
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains("x.rrd"), "{e}");
    assert_eq!(files_in(dir.path()), vec!["plain"]);
}

#[test]
fn unwritable_trace_is_reported_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.rrd");
    let mut options = RunOptions::new(Sink::Save(out.clone()));
    options.trace = Some(dir.path().join("missing/trace.csv"));
    let e = run_scenario_with(&short_pose_estimation(), &options).unwrap_err();
    assert_eq!(e.exit_code(), 2, "{e}");
    assert!(e.to_string().contains("trace.csv"), "{e}");
    // the recording was not even started
    assert!(files_in(dir.path()).is_empty(), "{:?}", files_in(dir.path()));
}

/// A run that fails after its recording was opened (POSIT cannot read the desired image
/// of a planar target) leaves neither the final file nor its temporary one.
#[test]
fn a_failed_run_leaves_no_file_under_the_final_name() {
    let mut v = load_json("paper_pbvs_posit.json");
    let h = 0.05;
    v["target"] = json!({ "points": [[-h, -h, h], [h, -h, h], [h, h, h], [-h, h, h]] });
    v["estimators"] = json!(["posit"]);
    let scenario = Scenario::from_json(&v.to_string(), "planar_posit.json").unwrap();
    assert!(!scenario.warnings().is_empty(), "the planar target is worth a warning");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("planar.rrd");
    let trace = dir.path().join("planar.csv");
    let mut options = RunOptions::new(Sink::Save(out.clone()));
    options.trace = Some(trace.clone());
    let e = run_scenario_with(&scenario, &options).unwrap_err();
    assert_eq!(e.exit_code(), 1, "{e}");
    assert!(e.to_string().contains("coplanar"), "{e}");
    assert!(!out.exists() && !trace.exists());
    assert!(!temporary_path(&out).exists() && !temporary_path(&trace).exists());
    assert!(files_in(dir.path()).is_empty(), "{:?}", files_in(dir.path()));
}

/// Killing the process mid-run leaves at most the `.part` file, never the final one.
#[test]
fn a_killed_run_leaves_no_file_under_the_final_name() {
    let dir = tempfile::tempdir().unwrap();
    let mut v = load_json("paper_pose_estimation.json");
    v["pose_estimation"]["duration"] = json!(2000.0); // 50 001 frames: minutes
    let scenario = dir.path().join("long.json");
    std::fs::write(&scenario, v.to_string()).unwrap();
    let out = dir.path().join("long.rrd");
    let mut child = vservo()
        .arg("run")
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .arg("--quiet")
        .spawn()
        .unwrap();
    // wait until the recording is being written, then kill
    let start = std::time::Instant::now();
    while !temporary_path(&out).exists() && start.elapsed().as_secs() < 20 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(
        temporary_path(&out).exists(),
        "the run never started writing {}",
        temporary_path(&out).display()
    );
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run ended before it was killed"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!out.exists(), "a killed run left {}", out.display());
    // SIGKILL gives no chance to clean up: the partial file is what remains
    assert!(
        temporary_path(&out).exists(),
        "the partial recording {} is gone: was the run killed mid-write?",
        temporary_path(&out).display()
    );
}

#[test]
fn cli_reports_bad_input_in_one_line_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(Value, &str)> = {
        let base = load_json("paper_pose_estimation.json");
        let mut typo = base.clone();
        typo["seeed"] = json!(3);
        let mut nested = base.clone();
        nested["camera"]["focal_lenght"] = json!(0.006);
        let mut estimator = base.clone();
        estimator["estimators"] = json!(["posit", "epnpgn"]);
        let mut range = base.clone();
        range["noise"]["outlier_fraction"] = json!(1.5);
        let mut pbvs = load_json("paper_pbvs_epnp.json");
        pbvs["pbvs"]["start"]["q_deg"] = json!([15, 70, 10, -88, 25]);
        let mut law = load_json("paper_pbvs_epnp.json");
        law["pbvs"]["law"] = json!("papr");
        vec![
            (typo, "unknown field `seeed`; did you mean `seed`?"),
            (
                nested,
                "camera.focal_lenght: unknown field `focal_lenght`; did you mean `focal_length`?",
            ),
            (estimator, "unknown variant `epnpgn`; did you mean `epnp-gn`?"),
            (
                range,
                "noise.outlier_fraction: expected a fraction from 0 to 1, got 1.5",
            ),
            (pbvs, "pbvs.start.q_deg[2]: joint J3"),
            (law, "pbvs.law: unknown control law `papr`"),
        ]
    };
    for (i, (v, expected)) in cases.iter().enumerate() {
        let path = dir.path().join(format!("bad{i}.json"));
        std::fs::write(&path, v.to_string()).unwrap();
        let out = vservo()
            .arg("run")
            .arg(&path)
            .arg("--out")
            .arg(dir.path().join("x.rrd"))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "case {i}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "case {i}: one line: {stderr}");
        assert!(
            stderr.contains(&format!("bad{i}.json")),
            "case {i} names the file: {stderr}"
        );
        assert!(stderr.contains(expected), "case {i}: {stderr} lacks {expected}");
    }
    // an unwritable output, before the run
    let out = vservo()
        .arg("run")
        .arg(scenario_file("paper_pose_estimation.json"))
        .arg("--out")
        .arg("/etc/hostname/x.rrd")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(!dir.path().join("x.rrd").exists());
}

/// The shipped degenerate-geometry and noise scenarios run into recordings that read
/// back with every scalar finite, their failures counted in the metrics.
#[test]
fn degenerate_scenarios_record_their_outcome_without_nan() {
    use vservo::app::RunMetrics;
    let dir = tempfile::tempdir().unwrap();
    for name in ["degenerate_planar_target", "pbvs_feature_loss", "noise_outliers"] {
        let scenario = Scenario::load(&scenario_file(&format!("{name}.json"))).unwrap();
        let out = dir.path().join(format!("{name}.rrd"));
        let (metrics, _) = run_scenario(&scenario, &Sink::Save(out.clone())).unwrap();
        let summary = vservo::record::readback::read_recording(&out).unwrap();
        assert!(!summary.scalars.is_empty());
        for (entity, values) in &summary.scalars {
            assert!(
                values.iter().all(|(_, v)| v.is_finite()),
                "{name}: {entity} holds a non-finite value"
            );
        }
        match (name, &metrics) {
            ("degenerate_planar_target", RunMetrics::PoseEstimation(m)) => {
                for (est, e) in &m.estimators {
                    let expected = if est.starts_with("posit") { m.steps } else { 0 };
                    assert_eq!(e.failures, expected, "{est}");
                }
            }
            ("pbvs_feature_loss", RunMetrics::Pbvs(m)) => {
                for r in &m.runs {
                    assert_eq!(
                        r.stop.starts_with("features lost"),
                        r.run != "truth",
                        "{}: {}",
                        r.run,
                        r.stop
                    );
                }
            }
            ("noise_outliers", RunMetrics::PoseEstimation(m)) => {
                assert!(m.estimators.values().all(|e| e.failures == 0));
            }
            _ => panic!("{name}: unexpected metrics"),
        }
    }
}
