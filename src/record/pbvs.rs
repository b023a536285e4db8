//! Recording of the closed PBVS loop: the arm, the cameras, the images with their
//! trails, the paper's Figures 11–16 and the arm's and controller's curves.
//!
//! Every run has a subtree of its own: `world/<run>/robot/l1/…/lN` is the arm as a
//! Transform3D chain (each DH frame drawn as small axes), the camera hangs under the
//! last link through the mount, `world/<run>/links` draws the links between joint
//! origins, and `plots/<figure>/<run>` holds the run's series beside `…/desired`.

use super::blueprint::{
    Blueprint, Eye, Grid, Horizontal, Legend, Spatial2DView, Spatial3DView, Tabs, TextDocumentView, TimeSeriesView,
    Vertical,
};
use super::pose_estimation::FigureEntry;
use super::{
    log_pinhole, log_scalar, log_scenario, log_series_style, log_target, method_color, pixels_f32, set_time, transform,
    RecordError, TRUE_POSE_IN_LOOP_COLOR, TRUTH_COLOR,
};
use crate::geometry::{pose_distance, vector_from_pose, Pose};
use crate::scenario::Scenario;
use crate::sim::pbvs::{PbvsRunEnd, PbvsRunStart, PbvsSetup, PbvsStep, PoseSource};
use rerun::RecordingStream;

/// Figures 11–16: number, component, entity name, title.
pub const FIGURES: [(u32, usize, &str, &str); 6] = [
    (11, 0, "fig11_x", "Fig. 11 — X of the target in the camera (m)"),
    (12, 1, "fig12_y", "Fig. 12 — Y of the target in the camera (m)"),
    (13, 2, "fig13_z", "Fig. 13 — Z of the target in the camera (m)"),
    (14, 3, "fig14_roll", "Fig. 14 — roll ø (deg)"),
    (15, 4, "fig15_pitch", "Fig. 15 — pitch α (deg)"),
    (16, 5, "fig16_yaw", "Fig. 16 — yaw φ (deg)"),
];

/// Error views: entity name and title.
const ERROR_VIEWS: [(&str, &str); 11] = [
    ("control_error/translation_mm", "Control error ‖t‖ (mm)"),
    ("control_error/rotation_deg", "Control error θ (deg)"),
    ("true_error/translation_mm", "True flange error ‖t‖ (mm)"),
    ("true_error/rotation_deg", "True flange error θ (deg)"),
    ("estimation_error/translation_mm", "Estimation error ‖t‖ (mm)"),
    ("estimation_error/rotation_deg", "Estimation error θ (deg)"),
    (
        "unexecuted/least_squares_linear_mm_s",
        "Twist the arm cannot execute (least-squares residual) ‖v‖ (mm/s)",
    ),
    (
        "unexecuted/least_squares_angular_deg_s",
        "Twist the arm cannot execute (least-squares residual) ‖ω‖ (deg/s)",
    ),
    (
        "unexecuted/limited_linear_mm_s",
        "Twist removed by joint limits and saturation ‖v‖ (mm/s)",
    ),
    (
        "unexecuted/limited_angular_deg_s",
        "Twist removed by joint limits and saturation ‖ω‖ (deg/s)",
    ),
    ("visible_features", "Features in view"),
];

/// The servo-law views: entity name and title.
const SERVO_VIEWS: [(&str, &str); 2] = [
    (
        "servo/border_margin_px",
        "Closest feature to the image border (px): the features' excursion",
    ),
    (
        "servo/image_error_px",
        "Image error: RMS distance of the features to the desired ones (px)",
    ),
];

/// The colour of a source: the estimator's, or the truth's.
pub fn source_color(source: PoseSource) -> [u8; 3] {
    match source {
        PoseSource::Truth => TRUE_POSE_IN_LOOP_COLOR,
        PoseSource::Estimator(m) => method_color(m),
    }
}

/// Colours for runs that differ by more than their estimator (Okabe & Ito's palette, a
/// purple added).
const RUN_PALETTE: [[u8; 3]; 7] = [
    [230, 159, 0],
    [86, 180, 233],
    [0, 158, 115],
    [204, 121, 167],
    [148, 103, 189],
    [213, 94, 0],
    [120, 120, 120],
];

/// The colour of each run: its estimator's when the runs are one per estimator, a
/// palette's when they differ otherwise (laws, latency, control input).
pub fn run_colors(setup: &PbvsSetup) -> Vec<[u8; 3]> {
    let by_source = setup.runs.iter().all(|r| r.name == r.source.name());
    setup
        .runs
        .iter()
        .enumerate()
        .map(|(i, r)| {
            if by_source || r.source == PoseSource::Truth {
                source_color(r.source)
            } else {
                RUN_PALETTE[i % RUN_PALETTE.len()]
            }
        })
        .collect()
}

fn plot_scale(component: usize) -> f64 {
    if component < 3 {
        1.0
    } else {
        180.0 / std::f64::consts::PI
    }
}

/// Entity path of link frame `i` (0 = the base) of a run's arm chain.
pub fn link_path(run: &str, i: usize) -> String {
    let mut p = format!("world/{run}/robot");
    for k in 1..=i {
        p.push_str(&format!("/l{k}"));
    }
    p
}

/// Entity path of a run's camera (under the last link).
pub fn camera_path(run: &str, links: usize) -> String {
    format!("{}/camera", link_path(run, links))
}

/// The index entries of Figures 11–16 for a recording.
pub fn figure_entries(setup: &PbvsSetup, recording: &str) -> Vec<FigureEntry> {
    let runs: Vec<&str> = setup.runs.iter().map(|r| r.name.as_str()).collect();
    super::figure_entries_of(&FIGURES, "desired", &runs, recording)
}

/// What the 3-D view must show: the arm at its start and desired configurations (every
/// link frame), the camera at both, and the target's points, in the base frame.
pub fn scene_points(scenario: &Scenario, setup: &PbvsSetup) -> Vec<[f64; 3]> {
    let mut points: Vec<nalgebra::Point3<f64>> = Vec::new();
    for robot in [&setup.start, &setup.desired] {
        let frames = robot.link_frames();
        points.extend(frames.iter().map(|f| nalgebra::Point3::from(f.translation.vector)));
        let camera = robot.base_from_flange() * setup.flange_from_camera;
        points.push(nalgebra::Point3::from(camera.translation.vector));
    }
    points.extend(scenario.target().points3().iter().map(|p| setup.base_from_target * p));
    points.iter().map(|p| [p.x, p.y, p.z]).collect()
}

/// The 3-D view's eye: the whole arm, the cube and the camera's path in view, seen
/// from the front-right and above (the arm swings in the base's x–z plane).
pub fn scene_eye(scenario: &Scenario, setup: &PbvsSetup) -> Option<Eye> {
    scene_eye_for(scenario, setup, super::blueprint::SCENE_VIEW_ASPECT)
}

/// The width over the height of the 3-D view in the servo-laws tab: the left 60 % of
/// the window, half its height (≈ 960 × 450 px in a 1600 × 1000 window).
pub const SERVO_LAWS_SCENE_ASPECT: f64 = 2.1;

/// [`scene_eye`] for a 3-D view `aspect` times wider than tall.
pub fn scene_eye_for(scenario: &Scenario, setup: &PbvsSetup, aspect: f64) -> Option<Eye> {
    Eye::framing(
        &scene_points(scenario, setup),
        [0.55, -1.0, 0.55],
        [0.0, 0.0, 1.0],
        super::blueprint::VIEWER_FOV_Y_DEG,
        aspect,
        // room for the link frames' axes and the links' thickness
        1.2,
    )
}

/// The 3-D view of the scene, rooted at `/world`, on the eye [`scene_eye`] frames for
/// a view `aspect` times wider than tall.
fn scene_view(scenario: &Scenario, setup: &PbvsSetup, name: &str, aspect: f64) -> Spatial3DView {
    let view = Spatial3DView::new(name).with_origin("/world");
    match scene_eye_for(scenario, setup, aspect) {
        Some(eye) => view.with_eye(eye),
        None => view,
    }
}

/// The blueprint: scene and image(s) beside Figures 11–16; the arm; the errors; the scenario.
pub fn blueprint(scenario: &Scenario, setup: &PbvsSetup) -> Blueprint {
    let links = setup.link_count();
    let [width, height] = scenario.camera.size();
    let figures: Vec<_> = FIGURES
        .iter()
        .enumerate()
        .map(|(i, &(_, _, e, t))| {
            TimeSeriesView::new(t)
                .with_origin(format!("/plots/{e}"))
                .with_legend(if i == 0 { Legend::RightTop } else { Legend::Hidden })
                .into()
        })
        .collect();
    let images: Vec<_> = setup
        .runs
        .iter()
        .map(|r| {
            Spatial2DView::new(format!("Camera image — {} (px)", r.name))
                .with_origin(format!("/{}/image", camera_path(&r.name, links)))
                .showing_image(width, height, 0.03)
                .into()
        })
        .collect();
    let image_block: super::blueprint::ContainerLike = if images.len() == 1 {
        Vertical::new(images).into()
    } else {
        Tabs::new(images).into()
    };
    let scene = Vertical::new([
        scene_view(
            scenario,
            setup,
            "3-D scene (robot base frame)",
            super::blueprint::SCENE_VIEW_ASPECT,
        )
        .into(),
        image_block,
    ]);
    let main = Horizontal::new([scene.into(), Grid::new(figures).with_grid_columns(2).into()])
        .with_column_shares([1.0, 1.6])
        .with_name("Figures 11–16");
    let joints = setup.start.joint_positions().len();
    let mut arm_views: Vec<super::blueprint::ContainerLike> = (1..=joints)
        .map(|j| {
            TimeSeriesView::new(format!("J{j} angle (deg, controller)"))
                .with_origin(format!("/plots/joints/J{j}"))
                .into()
        })
        .collect();
    arm_views.extend((1..=joints).map(|j| {
        TimeSeriesView::new(format!("J{j} rate (deg/s)"))
            .with_origin(format!("/plots/joint_rates/J{j}"))
            .into()
    }));
    let errors: Vec<_> = ERROR_VIEWS
        .iter()
        .map(|&(e, t)| TimeSeriesView::new(t).with_origin(format!("/plots/{e}")).into())
        .collect();
    let about = Horizontal::new([
        TextDocumentView::new("Scenario").with_origin("/meta/scenario").into(),
        TextDocumentView::new("Metrics").with_origin("/meta/metrics").into(),
    ])
    .with_name("Scenario and metrics");
    let mut tabs: Vec<super::blueprint::ContainerLike> = Vec::new();
    if let Some(laws) = servo_laws_tab(scenario, setup, links) {
        tabs.push(laws);
    } else if let Some(estimation) = estimation_tab(scenario, setup, links) {
        tabs.push(estimation);
    }
    tabs.push(main.into());
    if joints > 0 {
        tabs.push(
            Grid::new(arm_views)
                .with_grid_columns(joints as u32)
                .with_name("Joints")
                .into(),
        );
    }
    tabs.push(Grid::new(errors).with_grid_columns(4).with_name("Errors").into());
    tabs.push(about.into());
    Blueprint::new(Tabs::new(tabs)).following("time")
}

/// When the runs servo with more than one law, the tab the recording opens on: the 3-D
/// scene (the cameras' paths) and every run's image (the features' trails against the
/// desired ones) beside the camera's depth to the target (Fig. 13: IBVS's retreat), the
/// features' closest approach to the image border (PBVS's excursion), the image error
/// and the control error.
fn servo_laws_tab(scenario: &Scenario, setup: &PbvsSetup, links: usize) -> Option<super::blueprint::ContainerLike> {
    let [width, height] = scenario.camera.size();
    let first = setup.runs.first()?.law;
    if setup.runs.iter().all(|r| r.law == first) {
        return None;
    }
    let images: Vec<super::blueprint::ContainerLike> = setup
        .runs
        .iter()
        .map(|r| {
            Spatial2DView::new(format!("{} — camera image (px)", r.name))
                .with_origin(format!("/{}/image", camera_path(&r.name, links)))
                .showing_image(width, height, 0.03)
                .into()
        })
        .collect();
    let columns = if images.len() > 4 { 3 } else { 2 };
    let scene = Vertical::new([
        scene_view(
            scenario,
            setup,
            "3-D scene: the cameras' paths (robot base frame)",
            SERVO_LAWS_SCENE_ASPECT,
        )
        .into(),
        Grid::new(images).with_grid_columns(columns).into(),
    ]);
    let mut plots: Vec<super::blueprint::ContainerLike> =
        vec![TimeSeriesView::new("Depth of the target Z (m): the camera's retreat")
            .with_origin("/plots/fig13_z")
            .into()];
    plots.extend(
        SERVO_VIEWS
            .iter()
            .map(|&(e, t)| TimeSeriesView::new(t).with_origin(format!("/plots/{e}")).into()),
    );
    plots.push(
        TimeSeriesView::new("Control error ‖t‖ (mm)")
            .with_origin("/plots/control_error/translation_mm")
            .into(),
    );
    Some(
        Horizontal::new([scene.into(), Vertical::new(plots).into()])
            .with_column_shares([1.5, 1.0])
            .with_name("Servo laws")
            .into(),
    )
}

/// When the runs differ in latency or in the EKF's control input, the tab the recording
/// opens on: the scene and images beside the estimation error (how well each estimator
/// tracks the moving camera) and the true error.
fn estimation_tab(scenario: &Scenario, setup: &PbvsSetup, links: usize) -> Option<super::blueprint::ContainerLike> {
    let [width, height] = scenario.camera.size();
    if !setup.runs.iter().any(|r| r.latency_frames > 0 || r.control_input) {
        return None;
    }
    let images: Vec<super::blueprint::ContainerLike> = setup
        .runs
        .iter()
        .map(|r| {
            Spatial2DView::new(format!("{} — camera image (px)", r.name))
                .with_origin(format!("/{}/image", camera_path(&r.name, links)))
                .showing_image(width, height, 0.03)
                .into()
        })
        .collect();
    let scene = Vertical::new([
        scene_view(
            scenario,
            setup,
            "3-D scene (robot base frame)",
            super::blueprint::SCENE_VIEW_ASPECT,
        )
        .into(),
        Tabs::new(images).into(),
    ]);
    let plots: Vec<super::blueprint::ContainerLike> = [
        ("estimation_error/rotation_deg", "Estimation error θ (deg)"),
        ("estimation_error/translation_mm", "Estimation error ‖t‖ (mm)"),
        ("true_error/rotation_deg", "True flange error θ (deg)"),
        ("true_error/translation_mm", "True flange error ‖t‖ (mm)"),
    ]
    .iter()
    .map(|&(e, t)| TimeSeriesView::new(t).with_origin(format!("/plots/{e}")).into())
    .collect();
    Some(
        Horizontal::new([scene.into(), Grid::new(plots).with_grid_columns(2).into()])
            .with_column_shares([1.0, 1.6])
            .with_name("Estimation in the loop")
            .into(),
    )
}

/// Logs a PBVS experiment as it runs (see [`crate::sim::pbvs::PbvsObserver`]).
pub struct PbvsRecorder<'a> {
    rec: &'a RecordingStream,
    scenario: &'a Scenario,
    setup: &'a PbvsSetup,
    links: usize,
    colors: Vec<[u8; 3]>,
    /// The last step at which the shared series (desired, limits) were logged.
    shared_until: Option<usize>,
    trails: Vec<Vec<[f32; 2]>>,
    target_points: Vec<nalgebra::Point3<f64>>,
    camera_trail: Vec<[f32; 3]>,
    lower_deg: Vec<f64>,
    upper_deg: Vec<f64>,
    /// The run's desired pixel of each target point.
    desired_pixels: Vec<Option<nalgebra::Point2<f64>>>,
}

impl<'a> PbvsRecorder<'a> {
    /// Log what does not change and get ready for the runs.
    pub fn new(rec: &'a RecordingStream, scenario: &'a Scenario, setup: &'a PbvsSetup) -> Result<Self, RecordError> {
        rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        rec.log_static("world/target", &transform(&setup.base_from_target))?;
        rec.log_static("world/target", &rerun::TransformAxes3D::new(0.05))?;
        log_target(rec, "world/target", &scenario.target(), TRUTH_COLOR, 0.002, false)?;
        let links = setup.link_count();
        let colors = run_colors(setup);
        for &(_, _, entity, _) in &FIGURES {
            log_series_style(rec, &format!("plots/{entity}/desired"), "desired", TRUTH_COLOR)?;
        }
        let (lower_deg, upper_deg) = match &setup.start {
            crate::robot::RobotModel::Arm(a) => (
                a.arm().limits().lower().iter().map(|x| x.to_degrees()).collect(),
                a.arm().limits().upper().iter().map(|x| x.to_degrees()).collect(),
            ),
            crate::robot::RobotModel::FreeFlyer(_) => (Vec::new(), Vec::new()),
        };
        for j in 1..=lower_deg.len() {
            log_series_style(rec, &format!("plots/joints/J{j}/lower"), "lower limit", [150, 150, 150])?;
            log_series_style(rec, &format!("plots/joints/J{j}/upper"), "upper limit", [150, 150, 150])?;
        }
        for (run, &color) in setup.runs.iter().zip(&colors) {
            let name = run.name.as_str();
            for &(_, _, entity, _) in &FIGURES {
                log_series_style(rec, &format!("plots/{entity}/{name}"), name, color)?;
            }
            for j in 1..=lower_deg.len() {
                log_series_style(rec, &format!("plots/joints/J{j}/{name}"), name, color)?;
                log_series_style(rec, &format!("plots/joint_rates/J{j}/{name}"), name, color)?;
            }
            for &(entity, _) in ERROR_VIEWS.iter().chain(&SERVO_VIEWS) {
                log_series_style(rec, &format!("plots/{entity}/{name}"), name, color)?;
            }
            // the arm's frames as small axes, the camera model under the last link
            for i in 0..=links {
                rec.log_static(
                    link_path(name, i),
                    &rerun::TransformAxes3D::new(if i == 0 { 0.08 } else { 0.04 }),
                )?;
            }
            let cam = camera_path(name, links);
            rec.log_static(cam.as_str(), &transform(&setup.flange_from_camera))?;
            log_pinhole(rec, &format!("{cam}/image"), &scenario.camera, 0.05)?;
            // the desired camera as a ghost frustum
            let desired_camera = setup.desired.base_from_flange() * setup.flange_from_camera;
            rec.log_static(format!("world/{name}/desired_camera"), &transform(&desired_camera))?;
            log_pinhole(
                rec,
                &format!("world/{name}/desired_camera/image"),
                &scenario.camera,
                0.05,
            )?;
        }
        log_scenario(rec, scenario)?;
        Ok(PbvsRecorder {
            rec,
            scenario,
            setup,
            links,
            colors,
            shared_until: None,
            trails: Vec::new(),
            target_points: scenario.target().points3(),
            camera_trail: Vec::new(),
            lower_deg,
            upper_deg,
            desired_pixels: Vec::new(),
        })
    }

    /// A run begins: its desired image.
    pub fn run_start(&mut self, run: &PbvsRunStart) -> Result<(), RecordError> {
        let name = run.run.name.as_str();
        let cam = camera_path(name, self.links);
        let c = TRUTH_COLOR;
        let desired = pixels_f32(&run.desired_observation.pixels);
        self.rec.log_static(
            format!("{cam}/image/desired"),
            &rerun::Points2D::new(desired.clone())
                .with_radii([5.0f32])
                .with_colors([rerun::Color::from_unmultiplied_rgba(c[0], c[1], c[2], 110)])
                .with_labels(run.desired_observation.ids.iter().map(|i| format!("{i}*"))),
        )?;
        self.trails = vec![Vec::new(); self.scenario.target().points.len()];
        self.camera_trail.clear();
        self.desired_pixels = vec![None; self.trails.len()];
        for (&id, p) in run.desired_observation.ids.iter().zip(&run.desired_observation.pixels) {
            if let Some(slot) = self.desired_pixels.get_mut(id) {
                *slot = Some(*p);
            }
        }
        Ok(())
    }

    /// Log one step of a run.
    pub fn step(&mut self, run: &PbvsRunStart, s: &PbvsStep) -> Result<(), RecordError> {
        let rec = self.rec;
        let name = run.run.name.as_str();
        let color = self.colors.get(run.index).copied().unwrap_or(TRUTH_COLOR);
        let rgb = rerun::Color::from_rgb(color[0], color[1], color[2]);
        set_time(rec, s.step, s.time);
        // the arm: the chain of link transforms, and the links between joint origins
        let link_frames = self.setup.link_frames(s);
        for i in 1..link_frames.len() {
            let parent_from_child = link_frames[i - 1].inverse() * link_frames[i];
            rec.log(link_path(name, i), &transform(&parent_from_child))?;
        }
        let origins: Vec<[f32; 3]> = link_frames
            .iter()
            .chain(std::iter::once(&s.base_from_camera))
            .map(|f| {
                let t = f.translation.vector;
                [t.x as f32, t.y as f32, t.z as f32]
            })
            .collect();
        rec.log(
            format!("world/{name}/links"),
            &rerun::LineStrips3D::new([origins])
                .with_radii([0.006f32])
                .with_colors([rgb]),
        )?;
        let t = s.base_from_camera.translation.vector;
        self.camera_trail.push([t.x as f32, t.y as f32, t.z as f32]);
        rec.log(
            format!("world/{name}/camera_path"),
            &rerun::LineStrips3D::new([self.camera_trail.clone()])
                .with_radii([0.0015f32])
                .with_colors([rgb]),
        )?;
        // the image: current features, their trails, the estimate reprojected
        let cam = camera_path(name, self.links);
        let pixels = pixels_f32(&s.observation.pixels);
        rec.log(
            format!("{cam}/image/measured"),
            &rerun::Points2D::new(pixels.clone())
                .with_radii([4.0f32])
                .with_colors([rgb])
                .with_labels(s.observation.ids.iter().map(|i| i.to_string())),
        )?;
        for (&id, p) in s.observation.ids.iter().zip(&pixels) {
            if let Some(trail) = self.trails.get_mut(id) {
                trail.push(*p);
            }
        }
        let strips: Vec<Vec<[f32; 2]>> = self.trails.iter().filter(|t| t.len() > 1).cloned().collect();
        rec.log(
            format!("{cam}/image/trails"),
            &rerun::LineStrips2D::new(strips).with_radii([1.0f32]).with_colors([rgb]),
        )?;
        // Figures 11–16: desired (shared by all runs) against the run's true current pose
        let current = vector_from_pose(&s.camera_from_target);
        let desired = vector_from_pose(&run.true_desired_camera_from_target);
        let first_time_here = self.shared_until.is_none_or(|u| s.step > u);
        for &(_, comp, entity, _) in &FIGURES {
            let scale = plot_scale(comp);
            // keep angles continuous with the desired value across ±180°
            let value = desired[comp] + crate::geometry::wrap_angle_if(comp >= 3, current[comp] - desired[comp]);
            log_scalar(rec, &format!("plots/{entity}/{name}"), value * scale)?;
            if first_time_here {
                log_scalar(rec, &format!("plots/{entity}/desired"), desired[comp] * scale)?;
            }
        }
        // the joints against their limits, and their rates
        for (j, c) in s.controller_q.iter().enumerate() {
            log_scalar(rec, &format!("plots/joints/J{}/{name}", j + 1), c.to_degrees())?;
            if first_time_here {
                log_scalar(rec, &format!("plots/joints/J{}/lower", j + 1), self.lower_deg[j])?;
                log_scalar(rec, &format!("plots/joints/J{}/upper", j + 1), self.upper_deg[j])?;
            }
        }
        if let Some(m) = &s.motion {
            for (j, r) in m.controller_rates.iter().enumerate() {
                log_scalar(rec, &format!("plots/joint_rates/J{}/{name}", j + 1), r.to_degrees())?;
            }
            // what the arm did not execute, in two parts: what no joint rates can produce
            // (5 joints, 6-component twist) and what limits and saturation removed
            let r = &m.least_squares_residual;
            let l = &m.limited_twist_base;
            for (entity, value) in [
                ("least_squares_linear_mm_s", r.fixed_rows::<3>(0).norm() * 1000.0),
                ("least_squares_angular_deg_s", r.fixed_rows::<3>(3).norm().to_degrees()),
                ("limited_linear_mm_s", l.fixed_rows::<3>(0).norm() * 1000.0),
                ("limited_angular_deg_s", l.fixed_rows::<3>(3).norm().to_degrees()),
            ] {
                log_scalar(rec, &format!("plots/unexecuted/{entity}/{name}"), value)?;
            }
        }
        if first_time_here {
            self.shared_until = Some(s.step);
        }
        if let Some(c) = &s.control {
            log_scalar(
                rec,
                &format!("plots/control_error/translation_mm/{name}"),
                c.translation_error_m * 1000.0,
            )?;
            log_scalar(
                rec,
                &format!("plots/control_error/rotation_deg/{name}"),
                c.rotation_error_rad.to_degrees(),
            )?;
        }
        log_scalar(
            rec,
            &format!("plots/true_error/translation_mm/{name}"),
            s.true_error.0 * 1000.0,
        )?;
        log_scalar(
            rec,
            &format!("plots/true_error/rotation_deg/{name}"),
            s.true_error.1.to_degrees(),
        )?;
        if let Some(e) = &s.estimate {
            let (dt, dr) = pose_distance(&e.camera_from_target, &s.camera_from_target);
            log_scalar(
                rec,
                &format!("plots/estimation_error/translation_mm/{name}"),
                dt * 1000.0,
            )?;
            log_scalar(
                rec,
                &format!("plots/estimation_error/rotation_deg/{name}"),
                dr.to_degrees(),
            )?;
            let reprojected = pixels_f32(
                &self
                    .scenario
                    .camera
                    .intrinsics()
                    .project_points(&e.camera_from_target, &self.target_points),
            );
            rec.log(
                format!("{cam}/image/estimate"),
                &rerun::Points2D::new(reprojected)
                    .with_radii([2.0f32])
                    .with_colors([rerun::Color::from_rgb(255, 255, 255)]),
            )?;
        }
        log_scalar(
            rec,
            &format!("plots/visible_features/{name}"),
            s.observation.len() as f64,
        )?;
        // the features against the border and against the desired ones
        let [w, h] = self.scenario.camera.size();
        let margin = s
            .observation
            .pixels
            .iter()
            .map(|p| p.x.min(w - p.x).min(p.y).min(h - p.y))
            .reduce(f64::min);
        if let Some(m) = margin {
            log_scalar(rec, &format!("plots/servo/border_margin_px/{name}"), m)?;
        }
        let (sum, n) = s
            .observation
            .ids
            .iter()
            .zip(&s.observation.pixels)
            .filter_map(|(&id, p)| {
                self.desired_pixels
                    .get(id)
                    .copied()
                    .flatten()
                    .map(|d| (p - d).norm_squared())
            })
            .fold((0.0, 0usize), |(s, n), d2| (s + d2, n + 1));
        if n > 0 {
            log_scalar(
                rec,
                &format!("plots/servo/image_error_px/{name}"),
                (sum / n as f64).sqrt(),
            )?;
        }
        Ok(())
    }

    /// A run ended: nothing to log beyond the metrics, written at the end.
    pub fn run_end(&mut self, _run: &PbvsRunStart, _end: &PbvsRunEnd) -> Result<(), RecordError> {
        Ok(())
    }
}

/// The desired flange pose's distance from a pose (for tests and metrics).
pub fn flange_error(base_from_flange: &Pose, desired: &Pose) -> (f64, f64) {
    pose_distance(base_from_flange, desired)
}
