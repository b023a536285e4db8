//! End to end: the paper's pose-estimation scenario into a recording, read back.

use std::path::PathBuf;
use vservo::app::{run_scenario, RunMetrics};
use vservo::record::pose_estimation::figure_entries;
use vservo::record::readback::read_recording;
use vservo::record::Sink;
use vservo::scenario::Scenario;

fn paper_scenario() -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/paper_pose_estimation.json");
    Scenario::load(&path).expect("the paper scenario is valid")
}

#[test]
fn paper_recording_reads_back_with_every_series() {
    let scenario = paper_scenario();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("paper_pose_estimation.rrd");
    let (metrics, written) = run_scenario(&scenario, &Sink::Save(out.clone())).unwrap();
    assert_eq!(written.as_deref(), Some(out.as_path()));
    // no temporary file left beside it
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");

    let steps = scenario.pose_estimation_steps();
    let RunMetrics::PoseEstimation(m) = &metrics else {
        panic!("a pose-estimation scenario gives pose-estimation metrics");
    };
    assert_eq!(m.steps, steps);

    let summary = read_recording(&out).unwrap();
    assert!(summary.blueprints >= 1, "the blueprint is embedded");
    let figures = figure_entries(&scenario.estimators, "paper_pose_estimation.rrd");
    assert_eq!(figures.len(), 6);
    assert_eq!(
        figures.iter().map(|f| f.figure).collect::<Vec<_>>(),
        vec![5, 6, 7, 8, 9, 10]
    );
    for fig in &figures {
        assert!(fig.series.contains_key("truth"));
        for name in ["posit", "ekf", "epnp"] {
            assert!(fig.series.contains_key(name), "figure {} lacks {name}", fig.figure);
        }
        for (name, entity) in &fig.series {
            let values = summary
                .scalars
                .get(entity)
                .unwrap_or_else(|| panic!("figure {}: no series {name} at {entity}", fig.figure));
            assert_eq!(
                values.len(),
                steps,
                "figure {} series {name}: one value per step",
                fig.figure
            );
            let step_ids: Vec<i64> = values.iter().map(|(s, _)| *s).collect();
            assert_eq!(step_ids, (0..steps as i64).collect::<Vec<_>>());
            assert!(
                values.iter().all(|(_, v)| v.is_finite()),
                "figure {} series {name} holds a NaN",
                fig.figure
            );
        }
    }
    // the scene: the camera moves every step; the scenario and metrics are in the file
    assert_eq!(summary.step_rows.get("/world/camera").copied(), Some(steps));
    for entity in [
        "/meta/scenario",
        "/meta/metrics",
        "/world/camera/image",
        "/world/target/points",
    ] {
        assert!(summary.static_entities.iter().any(|e| e == entity), "{entity} missing");
    }
}

/// The recorded truth is the path written in `scenarios/paper_pose_estimation.json`,
/// evaluated here from the file's numbers (not through `SinusoidPath`, the generator the
/// recorder used): X(t) = 0.08·sin(2πt/10), Y(t) = 0.06·sin(2πt/8 + 90°),
/// Z(t) = 0.6 + 0.15·sin(2πt/12), roll(t) = 30°·sin(2πt/10), pitch(t) = 20°·sin(2πt/7 +
/// 45°), yaw(t) = 25°·sin(2πt/9 + 30°), every 0.04 s for 10 s.
#[test]
fn truth_series_is_the_scenario_path() {
    let scenario = paper_scenario();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.rrd");
    run_scenario(&scenario, &Sink::Save(out.clone())).unwrap();
    let summary = read_recording(&out).unwrap();
    use std::f64::consts::TAU;
    type Component = (&'static str, Box<dyn Fn(f64) -> f64>);
    let expected: [Component; 6] = [
        ("/plots/fig05_x/truth", Box::new(|t| 0.08 * (TAU * t / 10.0).sin())),
        (
            "/plots/fig06_y/truth",
            Box::new(|t| 0.06 * (TAU * t / 8.0 + 90f64.to_radians()).sin()),
        ),
        (
            "/plots/fig07_z/truth",
            Box::new(|t| 0.6 + 0.15 * (TAU * t / 12.0).sin()),
        ),
        ("/plots/fig08_roll/truth", Box::new(|t| 30.0 * (TAU * t / 10.0).sin())),
        (
            "/plots/fig09_pitch/truth",
            Box::new(|t| 20.0 * (TAU * t / 7.0 + 45f64.to_radians()).sin()),
        ),
        (
            "/plots/fig10_yaw/truth",
            Box::new(|t| 25.0 * (TAU * t / 9.0 + 30f64.to_radians()).sin()),
        ),
    ];
    for (entity, f) in &expected {
        let series = &summary.scalars[*entity];
        assert_eq!(series.len(), 251, "{entity}: one value per frame of 10 s at 25 Hz");
        for (i, (_, v)) in series.iter().enumerate() {
            let t = i as f64 * 0.04;
            // 1e-9: the recorded value went through RPY → rotation → RPY (measured ≤ 1e-13)
            assert!((v - f(t)).abs() < 1e-9, "{entity} at t = {t}: {v} against {}", f(t));
        }
    }
}

#[test]
fn trace_has_a_header_and_one_row_per_step() {
    let scenario = paper_scenario();
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("t.csv");
    let mut options = vservo::app::RunOptions::new(Sink::Save(dir.path().join("t.rrd")));
    options.trace = Some(trace.clone());
    vservo::app::run_scenario_with(&scenario, &options).unwrap();
    let text = std::fs::read_to_string(&trace).unwrap();
    let rows: Vec<Vec<&str>> = text.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 1 + scenario.pose_estimation_steps());
    let header = &rows[0];
    assert_eq!(&header[..2], ["step", "time"]);
    assert_eq!(header.len(), 2 + 7 + 6 + 6 * scenario.estimators.len());
    assert!(header.contains(&"epnp_Z") && header.contains(&"true_yaw"));
    for (i, row) in rows[1..].iter().enumerate() {
        assert_eq!(row.len(), header.len(), "row {i}");
        assert_eq!(row[0], i.to_string());
        // the true Z matches the scenario's path
        let z: f64 = row[header.iter().position(|h| *h == "true_Z").unwrap()]
            .parse()
            .unwrap();
        let w = scenario
            .pose_estimation
            .as_ref()
            .unwrap()
            .path
            .pose_vector(i as f64 * scenario.period);
        assert!((z - w[2]).abs() < 1e-8);
    }
}
