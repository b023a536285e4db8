//! Recording of the pose-estimation experiment: the paper's Figures 5–10 and more.

use super::blueprint::{
    Blueprint, Eye, Grid, Horizontal, Legend, Spatial2DView, Spatial3DView, Tabs, TextDocumentView, TextLogView,
    TimeSeriesView, Vertical,
};
use super::{
    log_pinhole, log_scalar, log_scenario, log_series_style, log_target, method_color, pixels_f32, set_time, transform,
    RecordError, TRUTH_COLOR,
};
use crate::estimate::Method;
use crate::geometry::{pose_vector_error, vector_from_pose};
use crate::scenario::Scenario;
use crate::sim::metrics::report_scale;
use crate::sim::pose_estimation::PoseStep;
use crate::target::Target;
use rerun::RecordingStream;
use serde::Serialize;
use std::collections::BTreeMap;

/// The paper's figures of this experiment: number, component index, entity name, title.
pub const FIGURES: [(u32, usize, &str, &str); 6] = [
    (5, 0, "fig05_x", "Fig. 5 — X translation (m)"),
    (6, 1, "fig06_y", "Fig. 6 — Y translation (m)"),
    (7, 2, "fig07_z", "Fig. 7 — Z translation (m)"),
    (8, 3, "fig08_roll", "Fig. 8 — roll ø (deg)"),
    (9, 4, "fig09_pitch", "Fig. 9 — pitch α (deg)"),
    (10, 5, "fig10_yaw", "Fig. 10 — yaw φ (deg)"),
];

/// Error plot entity names and titles, per component.
pub const ERRORS: [(&str, &str); 6] = [
    ("x", "X error (mm)"),
    ("y", "Y error (mm)"),
    ("z", "Z error (mm)"),
    ("roll", "roll error (deg)"),
    ("pitch", "pitch error (deg)"),
    ("yaw", "yaw error (deg)"),
];

/// Scale from SI to plot units: metres stay metres, radians become degrees.
fn plot_scale(component: usize) -> f64 {
    if component < 3 {
        1.0
    } else {
        180.0 / std::f64::consts::PI
    }
}

/// One figure in `recordings/report.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FigureEntry {
    /// The paper's figure number.
    pub figure: u32,
    /// Its title (as the view's).
    pub title: String,
    /// The recording file, relative to `recordings/`.
    pub recording: String,
    /// The entity path of the view's origin.
    pub view_origin: String,
    /// Series name (`truth`, `posit`, `ekf`, `epnp`, …) → entity path.
    pub series: BTreeMap<String, String>,
}

/// The index entries of Figures 5–10 for a recording file.
pub fn figure_entries(methods: &[Method], recording: &str) -> Vec<FigureEntry> {
    let names: Vec<&str> = methods.iter().map(|m| m.as_str()).collect();
    super::figure_entries_of(&FIGURES, "truth", &names, recording)
}

/// The camera's positions along the scenario's path, in the target frame (empty
/// without a pose-estimation section).
pub fn camera_positions(scenario: &Scenario) -> Vec<[f64; 3]> {
    let Some(spec) = &scenario.pose_estimation else {
        return Vec::new();
    };
    (0..scenario.pose_estimation_steps())
        .map(|i| {
            let p = spec
                .path
                .camera_from_target(i as f64 * scenario.period)
                .inverse()
                .translation
                .vector;
            [p.x, p.y, p.z]
        })
        .collect()
}

/// The 3-D view's eye: the camera's whole path and the cube in view, seen from the
/// side and above (the target frame is x right, y down, z away from the camera).
pub fn scene_eye(scenario: &Scenario) -> Option<Eye> {
    let mut points = camera_positions(scenario);
    points.extend(scenario.target().points3().iter().map(|p| [p.x, p.y, p.z]));
    Eye::framing(
        &points,
        [1.0, -0.7, -0.45],
        [0.0, -1.0, 0.0],
        super::blueprint::VIEWER_FOV_Y_DEG,
        super::blueprint::SCENE_VIEW_ASPECT,
        // room for the camera's frustum and the cube's labels
        1.12,
    )
}

/// The blueprint: 3-D scene and camera image beside the six figures; errors and the
/// scenario in further tabs.
pub fn blueprint(scenario: &Scenario) -> Blueprint {
    let [width, height] = scenario.camera.size();
    let figures: Vec<_> = FIGURES
        .iter()
        .enumerate()
        .map(|(i, &(_, _, entity, title))| {
            TimeSeriesView::new(title)
                .with_origin(format!("/plots/{entity}"))
                .with_legend(if i == 0 { Legend::RightTop } else { Legend::Hidden })
                .into()
        })
        .collect();
    let errors: Vec<_> = ERRORS
        .iter()
        .map(|&(entity, title)| {
            TimeSeriesView::new(title)
                .with_origin(format!("/plots/error/{entity}"))
                .into()
        })
        .collect();
    let mut scene_view = Spatial3DView::new("3-D scene (target frame)").with_origin("/world");
    if let Some(eye) = scene_eye(scenario) {
        scene_view = scene_view.with_eye(eye);
    }
    let scene = Vertical::new([
        scene_view.into(),
        Spatial2DView::new("Camera image (px)")
            .with_origin("/world/camera/image")
            .showing_image(width, height, 0.03)
            .into(),
    ]);
    let main = Horizontal::new([scene.into(), Grid::new(figures).with_grid_columns(2).into()])
        .with_column_shares([1.0, 1.6])
        .with_name("Figures 5–10");
    let error_tab = Grid::new(errors).with_grid_columns(2).with_name("Estimation error");
    let about = Horizontal::new([
        TextDocumentView::new("Scenario").with_origin("/meta/scenario").into(),
        TextDocumentView::new("Metrics").with_origin("/meta/metrics").into(),
        TextLogView::new("Estimator failures").with_origin("/log").into(),
    ])
    .with_name("Scenario and metrics");
    Blueprint::new(Tabs::new([main.into(), error_tab.into(), about.into()])).following("time")
}

/// Log what does not change: coordinates, the target, the camera model, series styles,
/// the camera's path and the scenario.
pub fn log_static(rec: &RecordingStream, scenario: &Scenario) -> Result<(), RecordError> {
    let target = scenario.target();
    let methods = &scenario.estimators;
    rec.log_static("world", &rerun::ViewCoordinates::RDF())?;
    log_target(rec, "world/target", &target, TRUTH_COLOR, 0.002, true)?;
    rec.log_static("world/target", &rerun::TransformAxes3D::new(0.05))?;
    log_pinhole(rec, "world/camera/image", &scenario.camera, 0.08)?;
    rec.log_static("world/camera", &rerun::TransformAxes3D::new(0.04))?;
    rec.log_static(
        "world/camera/image/measured",
        &rerun::Points2D::update_fields().with_colors([rerun::Color::from_rgb(
            TRUTH_COLOR[0],
            TRUTH_COLOR[1],
            TRUTH_COLOR[2],
        )]),
    )?;
    for m in methods {
        let c = method_color(*m);
        log_target(rec, &format!("world/estimates/{m}"), &target, c, 0.001, false)?;
    }
    // the camera's whole path, known in advance from the scenario
    let positions: Vec<[f32; 3]> = camera_positions(scenario).iter().map(|p| p.map(|x| x as f32)).collect();
    if !positions.is_empty() {
        rec.log_static(
            "world/camera_path",
            &rerun::LineStrips3D::new([positions])
                .with_radii([0.0015f32])
                .with_colors([rerun::Color::from_rgb(160, 160, 160)]),
        )?;
    }
    for &(_, _, entity, _) in &FIGURES {
        log_series_style(rec, &format!("plots/{entity}/truth"), "truth", TRUTH_COLOR)?;
        for m in methods {
            log_series_style(rec, &format!("plots/{entity}/{m}"), m.as_str(), method_color(*m))?;
        }
    }
    for &(entity, _) in &ERRORS {
        for m in methods {
            log_series_style(rec, &format!("plots/error/{entity}/{m}"), m.as_str(), method_color(*m))?;
        }
    }
    log_scenario(rec, scenario)?;
    Ok(())
}

/// Log one frame: the camera's pose, the measured and reprojected features, each
/// estimator's ghost target, and the values of Figures 5–10 and the errors.
pub fn log_step(
    rec: &RecordingStream,
    scenario: &Scenario,
    target: &Target,
    state: &PoseStep,
) -> Result<(), RecordError> {
    set_time(rec, state.step, state.time);
    let target_points = target.points3();
    let world_from_camera = state.camera_from_target.inverse(); // world = target frame
    rec.log("world/camera", &transform(&world_from_camera))?;
    let measured = pixels_f32(&state.observation.pixels);
    rec.log(
        "world/camera/image/measured",
        &rerun::Points2D::new(measured)
            .with_radii([4.0f32])
            .with_labels(state.observation.ids.iter().map(|i| i.to_string())),
    )?;
    if scenario.noise.outlier_fraction > 0.0 {
        // the outliers among the measured features, ringed in red (an empty list clears)
        let outliers: Vec<[f32; 2]> = state
            .observation
            .ids
            .iter()
            .zip(&state.observation.pixels)
            .filter(|(id, _)| state.observation.outliers.contains(id))
            .map(|(_, p)| [p.x as f32, p.y as f32])
            .collect();
        rec.log(
            "world/camera/image/outliers",
            &rerun::Points2D::new(outliers)
                .with_radii([8.0f32])
                .with_colors([rerun::Color::from_rgb(230, 30, 30)]),
        )?;
    }
    let k = scenario.camera.intrinsics();
    let truth = vector_from_pose(&state.camera_from_target);
    for (i, &(_, comp, entity, _)) in FIGURES.iter().enumerate() {
        debug_assert_eq!(i, comp);
        log_scalar(rec, &format!("plots/{entity}/truth"), truth[comp] * plot_scale(comp))?;
    }
    for r in &state.results {
        let m = r.method;
        let est = match &r.outcome {
            Ok(est) => est,
            Err(e) => {
                // no estimate this frame: clear the ghost so a stale pose is not shown,
                // and say why (the failures are counted in the metrics)
                rec.log(format!("world/estimates/{m}"), &rerun::Transform3D::clear_fields())?;
                rec.log(
                    format!("log/{m}"),
                    &rerun::TextLog::new(format!("{m}: {e}")).with_level(rerun::TextLogLevel::WARN),
                )?;
                continue;
            }
        };
        rec.log(
            format!("world/estimates/{m}"),
            &transform(&(world_from_camera * est.camera_from_target)),
        )?;
        let reprojected = pixels_f32(&k.project_points(&est.camera_from_target, &target_points));
        let c = method_color(m);
        rec.log(
            format!("world/camera/image/{m}"),
            &rerun::Points2D::new(reprojected)
                .with_radii([2.0f32])
                .with_colors([rerun::Color::from_rgb(c[0], c[1], c[2])]),
        )?;
        let w = vector_from_pose(&est.camera_from_target);
        let err = pose_vector_error(&w, &truth);
        for &(_, comp, entity, _) in &FIGURES {
            // angles continuous with the truth, so a wrap at ±180° does not jump
            let value = if comp < 3 { w[comp] } else { truth[comp] + err[comp] };
            log_scalar(rec, &format!("plots/{entity}/{m}"), value * plot_scale(comp))?;
            log_scalar(
                rec,
                &format!("plots/error/{}/{m}", ERRORS[comp].0),
                err[comp] * report_scale(comp),
            )?;
        }
    }
    Ok(())
}

/// Log the run's summary metrics (JSON and a table), statically.
pub fn log_metrics(
    rec: &RecordingStream,
    metrics: &crate::sim::metrics::PoseEstimationMetrics,
) -> Result<(), RecordError> {
    super::log_metrics_markdown(rec, &metrics.table_with(false), metrics)
}
