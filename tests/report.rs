//! The main job, `vservo report`, on a folder as on a fresh clone: a second run that
//! reproduces every result leaves every file untouched (recordings compared by
//! content, `report.json` by bytes), timings go to `timings.json` only, and a
//! recording whose content changed is written again.

use std::path::Path;
use std::process::Command;
use std::time::SystemTime;

const BIN: &str = env!("CARGO_BIN_EXE_vservo");

fn report(out: &Path) -> String {
    let output = Command::new(BIN)
        .args(["report", "--out-dir", out.to_str().unwrap()])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8_lossy(&output.stdout).into_owned()
}

/// Every file under a folder (its sweep's subfolder too): name relative to it, bytes
/// and modification time.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>, SystemTime)> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<(String, Vec<u8>, SystemTime)>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let path = e.unwrap().path();
            if path.is_dir() {
                walk(root, &path, out);
                continue;
            }
            let name = path.strip_prefix(root).unwrap().to_string_lossy().into_owned();
            let modified = std::fs::metadata(&path).unwrap().modified().unwrap();
            out.push((name, std::fs::read(&path).unwrap(), modified));
        }
    }
    let mut files = Vec::new();
    walk(dir, dir, &mut files);
    files.sort_by(|a, b| a.0.cmp(&b.0));
    files
}

#[test]
fn a_second_report_leaves_every_result_file_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("recordings");
    let first = report(&out);
    assert!(first.contains("(0 unchanged"), "{first}");
    let before = snapshot(&out);
    let names: Vec<&str> = before.iter().map(|f| f.0.as_str()).collect();
    assert!(
        names.contains(&"report.json") && names.contains(&"timings.json"),
        "{names:?}"
    );
    let recordings = names.iter().filter(|n| n.ends_with(".rrd") && !n.contains('/')).count();
    assert_eq!(recordings, vservo::app::REPORT_SCENARIOS.len());
    assert!(
        names.iter().any(|n| n.ends_with("/summary.json")),
        "the report's sweep: {names:?}"
    );

    // no wall-clock timing in report.json; timings.json has them
    let results = std::fs::read_to_string(out.join("report.json")).unwrap();
    assert!(!results.contains("time_us"), "timings in report.json");
    let timings = std::fs::read_to_string(out.join("timings.json")).unwrap();
    assert!(timings.contains("median_step_time_us") && timings.contains("median_time_us"));

    std::thread::sleep(std::time::Duration::from_millis(20));
    let second = report(&out);
    assert!(second.contains(&format!("({recordings} unchanged")), "{second}");
    let after = snapshot(&out);
    for (b, a) in before.iter().zip(&after) {
        assert_eq!(b.0, a.0);
        if b.0 == "timings.json" || b.0.ends_with("trials.csv") {
            continue; // timings: rewritten each run, untracked; trials.csv: streamed again, same bytes
        }
        assert!(b.1 == a.1, "{} was rewritten with other bytes", b.0);
        assert_eq!(b.2, a.2, "{} was written again", b.0);
    }

    // a recording that no longer matches its run (here: another run's) is replaced
    let epnp = out.join("paper_pbvs_epnp.rrd");
    std::fs::copy(out.join("paper_pbvs_posit.rrd"), &epnp).unwrap();
    let third = report(&out);
    assert!(third.contains(&format!("({} unchanged", recordings - 1)), "{third}");
    let restored = snapshot(&out);
    let epnp_after = restored.iter().find(|f| f.0 == "paper_pbvs_epnp.rrd").unwrap();
    let epnp_first = before.iter().find(|f| f.0 == "paper_pbvs_epnp.rrd").unwrap();
    assert!(epnp_after.1 != std::fs::read(out.join("paper_pbvs_posit.rrd")).unwrap());
    assert!(vservo::record::content::same_content(&epnp, &dir.path().join("x")).is_err());
    // same content as the first run's file, not the same bytes (Rerun's row ids differ)
    std::fs::write(dir.path().join("first.rrd"), &epnp_first.1).unwrap();
    assert!(vservo::record::content::same_content(&epnp, &dir.path().join("first.rrd")).unwrap());
}

#[test]
fn contents_differ_when_a_value_differs() {
    // the same scenario with another seed: same entities and row counts, other values
    let dir = tempfile::tempdir().unwrap();
    let run = |seed: &str, name: &str| {
        let out = dir.path().join(name);
        let status = Command::new(BIN)
            .args(["run", "scenarios/paper_pbvs_epnp.json", "-q", "--seed", seed, "--out"])
            .arg(&out)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .status()
            .unwrap();
        assert!(status.success());
        out
    };
    let (a, b, c) = (run("11", "a.rrd"), run("11", "b.rrd"), run("12", "c.rrd"));
    use vservo::record::content::{same_content, Content};
    assert!(same_content(&a, &b).unwrap(), "the same run");
    assert!(!same_content(&a, &c).unwrap(), "another seed");
    let (ca, cc) = (Content::read(&a).unwrap(), Content::read(&c).unwrap());
    // another seed is another recording id, so the stores already differ
    let why = ca.first_difference(&cc).unwrap();
    assert!(why.starts_with("stores"), "{why}");
    assert_eq!(ca.first_difference(&Content::read(&b).unwrap()), None);
    assert!(ca.rows() > 1000, "{}", ca.rows());
}

/// The blueprint of a recording: per entity path of the blueprint store, its chunks.
fn blueprint_chunks(path: &Path) -> std::collections::BTreeMap<String, Vec<rerun::log::Chunk>> {
    use rerun::external::re_log_encoding::DecoderApp;
    let mut out: std::collections::BTreeMap<String, Vec<rerun::log::Chunk>> = Default::default();
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    for msg in DecoderApp::decode_lazy(file) {
        if let rerun::log::LogMsg::ArrowMsg(store, arrow) = msg.unwrap() {
            if store.is_blueprint() {
                let chunk = rerun::log::Chunk::from_arrow_msg(&arrow).unwrap();
                out.entry(chunk.entity_path().to_string()).or_default().push(chunk);
            }
        }
    }
    out
}

/// The first value of a component on an entity of the blueprint.
fn first<C: rerun::external::re_types_core::Component + Clone>(
    chunks: &std::collections::BTreeMap<String, Vec<rerun::log::Chunk>>,
    entity: &str,
    component: rerun::external::re_types_core::ComponentIdentifier,
) -> Option<C> {
    chunks
        .get(entity)?
        .iter()
        .flat_map(|c| c.iter_component::<C>(component).collect::<Vec<_>>())
        .find_map(|row| row.first().cloned())
}

#[test]
fn every_report_recording_opens_on_views_framed_for_its_scene() {
    use rerun::blueprint::components::ViewClass;
    use rerun::components::Position3D;
    use rerun::external::re_sdk_types::blueprint::archetypes::{EyeControls3D, ViewBlueprint, VisualBounds2D};
    use vservo::record::blueprint::{SCENE_VIEW_ASPECT, VIEWER_FOV_Y_DEG};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for (file, _) in vservo::app::REPORT_SCENARIOS {
        let scenario = vservo::scenario::Scenario::load(&root.join("scenarios").join(file)).unwrap();
        let recording = root.join("recordings").join(format!("{}.rrd", scenario.name));
        let chunks = blueprint_chunks(&recording);
        let views: Vec<&String> = chunks
            .keys()
            .filter(|k| k.starts_with("/view/") && k.matches('/').count() == 2)
            .collect();
        let class_of = |view: &str| {
            first::<ViewClass>(&chunks, view, ViewBlueprint::descriptor_class_identifier().component)
                .map(|c| c.0.to_string())
        };
        let spatial_3d: Vec<&&String> = views.iter().filter(|v| class_of(v).as_deref() == Some("3D")).collect();
        let spatial_2d: Vec<&&String> = views.iter().filter(|v| class_of(v).as_deref() == Some("2D")).collect();
        assert!(!spatial_3d.is_empty(), "{}: a 3-D view", scenario.name);
        assert!(!spatial_2d.is_empty(), "{}: a camera image", scenario.name);
        // each 3-D eye: stored in the file, the one the code frames for the scenario
        // and the view's shape, and every point of the scene in view
        let (eyes, points) = if scenario.pose_estimation.is_some() {
            let mut points = vservo::record::pose_estimation::camera_positions(&scenario);
            points.extend(scenario.target().points3().iter().map(|p| [p.x, p.y, p.z]));
            let eye = vservo::record::pose_estimation::scene_eye(&scenario).unwrap();
            (vec![(eye, SCENE_VIEW_ASPECT)], points)
        } else {
            let spec = scenario.pbvs.as_ref().unwrap();
            let setup = vservo::sim::pbvs::setup(&scenario, spec, file).unwrap();
            let eyes = [SCENE_VIEW_ASPECT, vservo::record::pbvs::SERVO_LAWS_SCENE_ASPECT]
                .map(|a| (vservo::record::pbvs::scene_eye_for(&scenario, &setup, a).unwrap(), a));
            (eyes.to_vec(), vservo::record::pbvs::scene_points(&scenario, &setup))
        };
        for view in &spatial_3d {
            let eye_entity = format!("{view}/EyeControls3D");
            let position = first::<Position3D>(&chunks, &eye_entity, EyeControls3D::descriptor_position().component)
                .unwrap_or_else(|| panic!("{}: no eye position at {eye_entity}", scenario.name));
            let target =
                first::<Position3D>(&chunks, &eye_entity, EyeControls3D::descriptor_look_target().component).unwrap();
            let close = |a: [f64; 3], b: rerun::components::Position3D| {
                (0..3).all(|k| (a[k] - f64::from(b.0 .0[k])).abs() < 1e-5)
            };
            let (eye, aspect) = eyes
                .iter()
                .find(|(e, _)| close(e.position, position) && close(e.look_target, target))
                .unwrap_or_else(|| panic!("{}: {view}'s eye is not one the code frames", scenario.name));
            let fill = eye.fill(&points, VIEWER_FOV_Y_DEG, *aspect);
            assert!(
                (0.8..=0.95).contains(&fill),
                "{}: the scene fills {fill} of the view",
                scenario.name
            );
        }
        // each image view shows the whole image, border included
        let [w, h] = scenario.camera.size();
        for view in spatial_2d {
            let bounds = first::<rerun::blueprint::components::VisualBounds2D>(
                &chunks,
                &format!("{view}/VisualBounds2D"),
                VisualBounds2D::descriptor_range().component,
            )
            .unwrap_or_else(|| panic!("{}: {view} has no visual bounds", scenario.name));
            let (x, y) = (bounds.0.x_range.0, bounds.0.y_range.0);
            assert!(
                x[0] < 0.0 && x[1] > w && y[0] < 0.0 && y[1] > h,
                "{}: {x:?} {y:?}",
                scenario.name
            );
            assert!(x[1] - x[0] < 1.2 * w && y[1] - y[0] < 1.2 * h, "and not much more");
        }
    }
}
