//! The command line as users run it: `vservo estimate` on correspondences of a known pose
//! (with fx ≠ fy and an off-centre principal point, which the paper's camera never has),
//! `vservo compare` on a short PBVS scenario, and `vservo report --compare` failing when a
//! committed metric no longer matches.

use serde_json::{json, Value};
use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use vservo::geometry::{pose_from_vector, PoseVector};

fn vservo() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vservo"))
}

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// The cube's corners seen from a known pose by a camera with fx ≠ fy and an off-centre
/// principal point: `(input JSON, true translation, true rotation rows)`.
fn known_pose_input() -> (Value, [f64; 3], [[f64; 3]; 3]) {
    let (fx, fy, cx, cy) = (820.0, 610.0, 701.5, 433.25);
    let camera_from_target = pose_from_vector(&PoseVector::new(0.04, -0.03, 0.55, 0.3, -0.2, 0.25));
    let mut object = Vec::new();
    let mut image = Vec::new();
    for i in 0..8 {
        let p = nalgebra::Point3::new(
            if i & 1 == 0 { -0.05 } else { 0.05 },
            if i & 2 == 0 { -0.05 } else { 0.05 },
            if i & 4 == 0 { -0.05 } else { 0.05 },
        );
        let c = camera_from_target * p;
        object.push(json!([p.x, p.y, p.z]));
        image.push(json!([fx * c.x / c.z + cx, fy * c.y / c.z + cy]));
    }
    let t = camera_from_target.translation.vector;
    let r = camera_from_target.rotation.to_rotation_matrix();
    let m = r.matrix();
    let rows = [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ];
    (
        json!({"camera": {"fx": fx, "fy": fy, "cx": cx, "cy": cy}, "object_points": object, "image_points": image}),
        [t.x, t.y, t.z],
        rows,
    )
}

fn check_pose(out: &Value, t: &[f64; 3], rows: &[[f64; 3]; 3], method: &str) {
    let translation: Vec<f64> = serde_json::from_value(out["translation"].clone()).unwrap();
    let rotation: Vec<Vec<f64>> = serde_json::from_value(out["rotation"].clone()).unwrap();
    for i in 0..3 {
        // noise-free input: exact to 1e-6 m (the estimators reach ~1e-12)
        assert!(
            (translation[i] - t[i]).abs() < 1e-6,
            "{method}: t = {translation:?}, truth {t:?}"
        );
        for j in 0..3 {
            assert!(
                (rotation[i][j] - rows[i][j]).abs() < 1e-6,
                "{method}: R = {rotation:?}, truth {rows:?}"
            );
        }
    }
    assert_eq!(out["method"], method);
}

#[test]
fn estimate_recovers_a_known_pose_from_a_file_and_from_stdin() {
    let (input, t, rows) = known_pose_input();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("points.json");
    std::fs::write(&file, input.to_string()).unwrap();
    for method in ["posit", "epnp", "epnp-gn", "sqpnp", "ransac"] {
        let out = vservo()
            .args(["estimate", "--method", method, "--input"])
            .arg(&file)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{method}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: Value = serde_json::from_slice(&out.stdout).expect("estimate prints JSON");
        check_pose(&v, &t, &rows, method);
    }
    // the same through standard input
    let mut child = vservo()
        .args(["estimate", "--method", "epnp", "--input", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    check_pose(&serde_json::from_slice(&out.stdout).unwrap(), &t, &rows, "epnp");
}

/// `--refine lm` refines (and says so), IPPE prints its second planar pose, RANSAC its
/// inlier flags with the outlier marked.
#[test]
fn estimate_refines_prints_the_second_planar_pose_and_the_inliers() {
    let (input, t, rows) = known_pose_input();
    let run = |args: &[&str], input: &Value| -> Value {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("points.json");
        std::fs::write(&file, input.to_string()).unwrap();
        let out = vservo()
            .arg("estimate")
            .args(args)
            .arg("--input")
            .arg(&file)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let v = run(&["--method", "sqpnp", "--refine", "lm"], &input);
    check_pose(&v, &t, &rows, "sqpnp");
    assert_eq!(v["refine"], "lm");
    assert!(v.get("alternative").is_none() && v.get("inliers").is_none(), "{v}");
    // a planar target: the square z = 0 of the same camera and pose
    let mut planar = input.clone();
    let corners = [
        [-0.05, -0.05, 0.0],
        [0.05, -0.05, 0.0],
        [0.05, 0.05, 0.0],
        [-0.05, 0.05, 0.0],
    ];
    let (fx, fy, cx, cy) = (820.0, 610.0, 701.5, 433.25);
    let pose = pose_from_vector(&PoseVector::new(0.04, -0.03, 0.55, 0.3, -0.2, 0.25));
    planar["object_points"] = json!(corners);
    planar["image_points"] = json!(corners
        .iter()
        .map(|p| {
            let c = pose * nalgebra::Point3::new(p[0], p[1], p[2]);
            [fx * c.x / c.z + cx, fy * c.y / c.z + cy]
        })
        .collect::<Vec<_>>());
    let v = run(&["--method", "ippe"], &planar);
    check_pose(&v, &t, &rows, "ippe");
    let alt = &v["alternative"];
    for key in ["rotation", "translation", "rpy", "reprojection_rms_px"] {
        assert!(!alt[key].is_null(), "alternative.{key} in {v}");
    }
    assert!(alt["reprojection_rms_px"].as_f64().unwrap() > v["reprojection_rms_px"].as_f64().unwrap());
    // RANSAC with corner 5 moved by 60 px
    let mut outlier = input.clone();
    outlier["image_points"][5][0] = json!(outlier["image_points"][5][0].as_f64().unwrap() + 60.0);
    let v = run(&["--method", "ransac"], &outlier);
    check_pose(&v, &t, &rows, "ransac");
    let flags: Vec<bool> = serde_json::from_value(v["inliers"].clone()).unwrap();
    assert_eq!(flags, [true, true, true, true, true, false, true, true]);
    assert_eq!(v["refine"], "lm");
}

#[test]
fn estimate_rejects_bad_input_in_one_line_with_exit_code_2() {
    let (input, _, _) = known_pose_input();
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.json");
    std::fs::write(&good, input.to_string()).unwrap();
    let mut short = input.clone();
    short["image_points"] = json!([[1.0, 2.0]]);
    let short_file = dir.path().join("short.json");
    std::fs::write(&short_file, short.to_string()).unwrap();
    let mut typo = input.clone();
    typo["camera"]["fz"] = json!(3.0);
    let typo_file = dir.path().join("typo.json");
    std::fs::write(&typo_file, typo.to_string()).unwrap();
    let mut bad_params = input.clone();
    bad_params["estimator_params"] = json!({"ransac": {"confidence": 1.5}});
    let bad_params_file = dir.path().join("params.json");
    std::fs::write(&bad_params_file, bad_params.to_string()).unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "--method".into(),
                "ransac".into(),
                "--input".into(),
                bad_params_file.display().to_string(),
            ],
            "estimator_params.ransac.confidence",
        ),
        (
            vec![
                "--method".into(),
                "epnp".into(),
                "--refine".into(),
                "lmm".into(),
                "--input".into(),
                good.display().to_string(),
            ],
            "--refine",
        ),
        (
            vec![
                "--method".into(),
                "epnpp".into(),
                "--input".into(),
                good.display().to_string(),
            ],
            "epnpp",
        ),
        (
            vec![
                "--method".into(),
                "epnp".into(),
                "--input".into(),
                short_file.display().to_string(),
            ],
            "short.json",
        ),
        (
            vec![
                "--method".into(),
                "epnp".into(),
                "--input".into(),
                typo_file.display().to_string(),
            ],
            "fz",
        ),
        (
            vec![
                "--method".into(),
                "epnp".into(),
                "--input".into(),
                dir.path().join("missing.json").display().to_string(),
            ],
            "missing.json",
        ),
    ];
    for (args, needle) in cases {
        let out = vservo().arg("estimate").args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: one line, got {stderr}");
        assert!(stderr.starts_with("error: "), "{stderr}");
        assert!(stderr.contains(needle), "{args:?}: `{needle}` not in {stderr}");
        assert!(out.stdout.is_empty(), "nothing on stdout after an error");
    }
}

/// A short PBVS scenario (the paper's, 40 steps at most) in a temporary folder.
fn short_pbvs(dir: &std::path::Path) -> PathBuf {
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(repo("scenarios/paper_pbvs_epnp.json")).unwrap()).unwrap();
    v["pbvs"]["max_steps"] = json!(40);
    let path = dir.join("short_pbvs.json");
    std::fs::write(&path, v.to_string()).unwrap();
    path
}

#[test]
fn compare_writes_one_recording_and_a_table_of_every_estimator() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = short_pbvs(dir.path());
    let out_file = dir.path().join("cmp.rrd");
    let out = vservo()
        .arg("compare")
        .arg(&scenario)
        .args(["--estimators", "posit,epnp", "--out"])
        .arg(&out_file)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        out_file.exists(),
        "the recording {} was not written",
        out_file.display()
    );
    let summary = vservo::record::readback::read_recording(&out_file).unwrap();
    for run in ["posit", "epnp"] {
        assert!(
            summary.scalars.contains_key(&format!("/plots/fig11_x/{run}")),
            "no Figure 11 series for {run}: {:?}",
            summary
                .scalars
                .keys()
                .filter(|k| k.contains("fig11"))
                .collect::<Vec<_>>()
        );
        assert!(stdout.contains(run), "the table names {run}: {stdout}");
    }
    // an unknown estimator is bad input
    let bad = vservo()
        .arg("compare")
        .arg(&scenario)
        .args(["--estimators", "posit,epnq", "--out"])
        .arg(dir.path().join("bad.rrd"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("epnq"), "{stderr}");
    assert!(!dir.path().join("bad.rrd").exists());
}

/// The first run's first number in the committed report (a PBVS step count, an RMS
/// error…): its JSON pointer.
fn first_metric(report: &Value) -> String {
    fn walk(v: &Value, path: String) -> Option<String> {
        match v {
            Value::Number(_) if !path.ends_with("time_us") => Some(path),
            Value::Object(m) => m.iter().find_map(|(k, w)| walk(w, format!("{path}/{k}"))),
            Value::Array(a) => a.iter().enumerate().find_map(|(i, w)| walk(w, format!("{path}/{i}"))),
            _ => None,
        }
    }
    walk(&report["runs"][0]["metrics"], "/runs/0/metrics".into()).expect("the report has a number")
}

#[test]
fn report_compare_fails_when_a_committed_metric_differs() {
    let committed: Value =
        serde_json::from_str(&std::fs::read_to_string(repo("recordings/report.json")).unwrap()).unwrap();
    let pointer = first_metric(&committed);
    let mut changed = committed.clone();
    let old = changed.pointer(&pointer).and_then(Value::as_f64).unwrap();
    *changed.pointer_mut(&pointer).unwrap() = json!(old * 1.01 + 1e-3);
    let dir = tempfile::tempdir().unwrap();
    let changed_file = dir.path().join("report.json");
    std::fs::write(&changed_file, changed.to_string()).unwrap();
    let out = vservo()
        .args(["report", "--quiet", "--out-dir"])
        .arg(dir.path().join("out"))
        .arg("--scenarios")
        .arg(repo("scenarios"))
        .arg("--compare")
        .arg(&changed_file)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "a changed metric ({pointer}) must fail the comparison"
    );
    // the message names the metric that moved
    let leaf = pointer.rsplit('/').next().unwrap();
    assert!(stderr.contains(leaf), "`{leaf}` not named in: {stderr}");
    // and the unchanged report passes
    let same = vservo()
        .args(["report", "--quiet", "--out-dir"])
        .arg(dir.path().join("out2"))
        .arg("--scenarios")
        .arg(repo("scenarios"))
        .arg("--compare")
        .arg(repo("recordings/report.json"))
        .output()
        .unwrap();
    assert!(same.status.success(), "{}", String::from_utf8_lossy(&same.stderr));
}
