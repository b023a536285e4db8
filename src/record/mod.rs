//! The only code that knows Rerun: it maps the simulation's plain per-step state to
//! Rerun entities, and ships a blueprint so a file opens on a useful layout.
//!
//! Entity tree (`docs/design.md`, "Recordings"):
//! - `world/…` the 3-D scene (robot base frame, or the target frame when there is no
//!   robot): target, camera (Transform3D + Pinhole), estimated targets as ghosts, paths;
//! - `world/camera/image/…` measured and reprojected 2-D features;
//! - `plots/…` time series, one subtree per figure, one leaf per series, so that a
//!   TimeSeriesView with that origin is the paper's figure;
//! - `meta/scenario`, `meta/metrics` the scenario and the run's summary, as text.
//!
//! Timelines: `step` (frame index) and `time` (simulated seconds); no wall-clock
//! `log_time`, so a saved recording holds nothing that changes from run to run.
//!
//! Each scenario's recordings have an application id of their own (`vservo-<name>`):
//! the Rerun viewer keeps one active blueprint per application id, so recordings of
//! different layouts can be open side by side (`vservo view`).

pub mod blueprint;
pub mod content;
pub mod pbvs;
pub mod pose_estimation;
pub mod readback;
pub mod sweep;
pub mod verdict;
pub mod view;

use crate::estimate::Method;
use crate::geometry::Pose;
use crate::target::Target;
use rerun::external::glam;
use rerun::RecordingStream;
use std::path::PathBuf;

/// Where a recording goes.
#[derive(Debug, Clone, PartialEq)]
pub enum Sink {
    /// Save to an `.rrd` file (written to a temporary name and renamed when complete).
    Save(PathBuf),
    /// Start a viewer (the `rerun` executable must be on PATH) and stream to it.
    Spawn,
    /// Stream to a running viewer at this gRPC URL.
    Connect(String),
    /// Stream to Rerun's web viewer served by this process (feature `web`).
    Serve(view::ServeConfig),
}

/// The prefix of the application id of every vservo recording.
pub const APP_ID: &str = "vservo";

/// The application id of the recordings of a scenario (see the module's notes).
pub fn app_id(name: &str) -> String {
    format!("{APP_ID}-{name}")
}

/// A Rerun application id from a name (refused when empty).
pub fn application_id(id: &str) -> Result<rerun::ApplicationId, RecordError> {
    rerun::ApplicationId::try_new(id).map_err(|e| RecordError::InvalidName(format!("application id `{id}`: {e}")))
}

/// The layout a recording opens on: vservo's own blueprint (fixed ids, view
/// properties), or one built with Rerun's `rerun::blueprint` builder.
pub enum Layout {
    /// Built with [`blueprint`].
    Vservo(blueprint::Blueprint),
    /// Built with `rerun::blueprint` (random ids, no view properties).
    Rerun(rerun::blueprint::Blueprint),
}

impl From<blueprint::Blueprint> for Layout {
    fn from(b: blueprint::Blueprint) -> Layout {
        Layout::Vservo(b)
    }
}

impl From<rerun::blueprint::Blueprint> for Layout {
    fn from(b: rerun::blueprint::Blueprint) -> Layout {
        Layout::Rerun(b)
    }
}

/// The fixed recording id of a saved recording named `name` made from `identity`
/// (e.g. the scenario's JSON): the same inputs give the same id, different ones a
/// different id (so two runs opened together in a viewer stay two recordings).
pub fn recording_id(name: &str, identity: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in identity.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{name}-{h:016x}")
}

/// How long the end of a live stream waits for the viewer to take the data.
pub const STREAM_FLUSH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

/// The default URL of a local viewer.
pub const DEFAULT_CONNECT_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// An open recording: the stream and, when saving, the final and temporary file names.
pub struct Recording {
    /// The stream to log to.
    pub rec: RecordingStream,
    /// The final name and the temporary file (removed if the recording is dropped
    /// unfinished, e.g. when the run fails).
    file: Option<(PathBuf, crate::files::PartFile)>,
}

/// A recording error.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Rerun refused to open or write the stream.
    #[error("rerun: {0}")]
    Rerun(#[from] rerun::RecordingStreamError),
    /// The file could not be written or renamed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The stream could not be flushed.
    #[error("could not flush the recording: {0}")]
    Flush(String),
    /// A viewer could not be spawned.
    #[error("could not start the Rerun viewer ({0}); install it with `pip install rerun-sdk==0.36.3` or save a file with --out")]
    NoViewer(String),
    /// Nothing listens at the viewer URL given to `--connect`.
    #[error("{0}")]
    Unreachable(String),
    /// A port to serve the web viewer on is taken (bad input: exit code 2).
    #[error("{0}")]
    PortInUse(String),
    /// A name Rerun refuses as an id.
    #[error("{0}")]
    InvalidName(String),
}

impl From<RecordError> for String {
    fn from(e: RecordError) -> String {
        e.to_string()
    }
}

pub use crate::files::temporary_path;

impl Recording {
    /// Open a recording named `name` (the scenario's name) with a layout.
    pub fn open(name: &str, sink: &Sink, layout: impl Into<Layout>) -> Result<Recording, RecordError> {
        Recording::open_identified(name, name, sink, layout)
    }

    /// [`Recording::open`] for a recording made from `identity` (the scenario's JSON):
    /// a saved recording gets the fixed id [`recording_id`]`(name, identity)`, so the
    /// same run writes the same content; a streamed one a random id (each run of a
    /// watch is a new recording in the viewer).
    pub fn open_identified(
        name: &str,
        identity: &str,
        sink: &Sink,
        layout: impl Into<Layout>,
    ) -> Result<Recording, RecordError> {
        let app = app_id(name);
        let mut builder = rerun::RecordingStreamBuilder::new(application_id(&app)?).recording_name(name);
        let fixed_id = matches!(sink, Sink::Save(_)).then(|| recording_id(name, identity));
        if let Some(id) = &fixed_id {
            // no recording properties (they hold the wall-clock start time); the name
            // is sent below
            builder = builder.recording_id(id.as_str());
        }
        let layout = layout.into();
        let ours = match layout {
            Layout::Rerun(b) => {
                builder = builder.with_blueprint(b);
                None
            }
            Layout::Vservo(b) => Some(b),
        };
        let (rec, file) = match sink {
            Sink::Save(path) => {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir).map_err(|source| RecordError::Io {
                        path: dir.display().to_string(),
                        source,
                    })?;
                }
                let tmp = temporary_path(path);
                // fail early, with the file's name, when the folder is not writable
                std::fs::File::create(&tmp).map_err(|source| RecordError::Io {
                    path: path.display().to_string(),
                    source,
                })?;
                let guard = crate::files::PartFile::new(tmp.clone());
                let rec = builder.save(&tmp)?;
                (rec, Some((path.clone(), guard)))
            }
            Sink::Spawn => {
                if !viewer_on_path() {
                    return Err(RecordError::NoViewer("no `rerun` executable on PATH".into()));
                }
                let rec = builder.spawn().map_err(|e| RecordError::NoViewer(e.to_string()))?;
                (rec, None)
            }
            Sink::Connect(url) => {
                check_viewer_reachable(url)?;
                (builder.connect_grpc_opts(url.clone())?, None)
            }
            Sink::Serve(config) => (open_served(builder, config)?, None),
        };
        rec.set_log_time_enabled(false);
        if let Some(b) = ours {
            let recording = rec
                .store_info()
                .map(|i| i.store_id.recording_id().to_string())
                .unwrap_or_else(|| name.to_string());
            b.send(&rec, &app, &format!("{recording}-blueprint"))?;
        }
        if fixed_id.is_some() {
            rec.send_recording_name(name)?;
        }
        Ok(Recording { rec, file })
    }

    /// Flush everything and, when saving, move the complete file to its final name.
    pub fn finish(self) -> Result<Option<PathBuf>, RecordError> {
        Ok(self.finish_with_status()?.map(|(path, _)| path))
    }

    /// [`Recording::finish`], also telling whether a saved file was left as it was:
    /// when the file already holds the same content ([`content`]), the new one is
    /// dropped and the old one kept untouched (`true`).
    pub fn finish_with_status(self) -> Result<Option<(PathBuf, bool)>, RecordError> {
        if self.file.is_some() {
            self.rec
                .flush_blocking()
                .map_err(|e| RecordError::Flush(e.to_string()))?;
        } else if let Err(e) = self.rec.flush_with_timeout(STREAM_FLUSH_TIMEOUT) {
            // the viewer went away: the SDK's stream would wait for it forever when
            // dropped, so let it go with the process instead of hanging the run
            std::mem::forget(self);
            return Err(RecordError::Flush(format!("{e} (is the Rerun viewer still running?)")));
        }
        let Recording { rec, file } = self;
        drop(rec);
        if let Some((path, tmp)) = file {
            if path.is_file() && content::same_content(tmp.path(), &path).unwrap_or(false) {
                // `tmp` is removed when dropped
                return Ok(Some((path, true)));
            }
            std::fs::rename(tmp.path(), &path).map_err(|source| RecordError::Io {
                path: path.display().to_string(),
                source,
            })?;
            tmp.keep();
            return Ok(Some((path, false)));
        }
        Ok(None)
    }
}

/// A stream into this process's web viewer (the shared server of `--serve`).
#[cfg(feature = "web")]
fn open_served(
    builder: rerun::RecordingStreamBuilder,
    config: &view::ServeConfig,
) -> Result<RecordingStream, RecordError> {
    let server = view::shared(config)?;
    Ok(builder.set_sinks(vec![server.sink()])?)
}

#[cfg(not(feature = "web"))]
fn open_served(_: rerun::RecordingStreamBuilder, _: &view::ServeConfig) -> Result<RecordingStream, RecordError> {
    Err(RecordError::NoViewer(
        "this vservo was built without feature `web` (no embedded web viewer)".into(),
    ))
}

/// Fail fast, with the URL, when nothing listens at a viewer's address (the SDK would
/// otherwise buffer the whole run and wait for it forever).
fn check_viewer_reachable(url: &str) -> Result<(), RecordError> {
    use std::net::{TcpStream, ToSocketAddrs};
    let no_viewer = |why: String| RecordError::Unreachable(format!("no Rerun viewer at {url}: {why}"));
    let authority = url
        .split_once("://")
        .map(|(_, rest)| rest)
        .unwrap_or(url)
        .split('/')
        .next()
        .unwrap_or_default();
    let addrs: Vec<_> = authority
        .to_socket_addrs()
        .map_err(|e| no_viewer(format!("bad address `{authority}` ({e})")))?
        .collect();
    let reachable = addrs
        .iter()
        .any(|a| TcpStream::connect_timeout(a, std::time::Duration::from_secs(2)).is_ok());
    if reachable {
        Ok(())
    } else {
        Err(no_viewer("nothing listens there; start one with `rerun`".into()))
    }
}

/// True when a `rerun` executable is on PATH.
pub fn viewer_on_path() -> bool {
    std::env::var_os("PATH")
        .map(|paths| std::env::split_paths(&paths).any(|dir| dir.join("rerun").is_file()))
        .unwrap_or(false)
}

/// The colour of the ground truth (or the desired value) in every view.
pub const TRUTH_COLOR: [u8; 3] = [235, 235, 235];

/// The colour of the PBVS run with the true pose in the loop.
pub const TRUE_POSE_IN_LOOP_COLOR: [u8; 3] = [240, 200, 40];

/// One colour per estimator, the same in every view (with [`TRUTH_COLOR`] and
/// [`TRUE_POSE_IN_LOOP_COLOR`], every colour of a recording is here).
pub fn method_color(method: Method) -> [u8; 3] {
    match method {
        Method::Posit => [255, 127, 14],
        Method::PositCentroid => [214, 39, 40],
        Method::Epnp => [44, 190, 44],
        Method::EpnpGn => [190, 130, 255],
        Method::Ekf => [60, 150, 255],
        Method::Sqpnp => [0, 190, 190],
        Method::Ippe => [230, 110, 200],
        Method::Ransac => [205, 133, 63],
    }
}

/// A pose as a Rerun transform (`parent_from_child`).
pub fn transform(pose: &Pose) -> rerun::Transform3D {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    rerun::Transform3D::from_translation_rotation(
        glam::Vec3::new(t.x as f32, t.y as f32, t.z as f32),
        glam::Quat::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

/// Log the style (name, colour) of one time series, statically.
pub fn log_series_style(rec: &RecordingStream, path: &str, name: &str, color: [u8; 3]) -> Result<(), RecordError> {
    rec.log_static(
        path,
        &rerun::SeriesLines::new()
            .with_names([name])
            .with_colors([rerun::Color::from_rgb(color[0], color[1], color[2])])
            .with_widths([1.5f32]),
    )?;
    Ok(())
}

/// Set both timelines for a step.
pub fn set_time(rec: &RecordingStream, step: usize, time: f64) {
    rec.set_time_sequence("step", step as i64);
    rec.set_duration_secs("time", time);
}

/// Log a text document statically (markdown).
pub fn log_markdown(rec: &RecordingStream, path: &str, markdown: &str) -> Result<(), RecordError> {
    rec.log_static(path, &rerun::TextDocument::from_markdown(markdown))?;
    Ok(())
}

/// Pixels as the `f32` pairs Rerun takes.
pub fn pixels_f32(pixels: &[nalgebra::Point2<f64>]) -> Vec<[f32; 2]> {
    pixels.iter().map(|p| [p.x as f32, p.y as f32]).collect()
}

/// Log one scalar, skipping non-finite values (a recording never holds a NaN).
pub fn log_scalar(rec: &RecordingStream, path: &str, value: f64) -> Result<(), RecordError> {
    if value.is_finite() {
        rec.log(path, &rerun::Scalars::single(value))?;
    }
    Ok(())
}

/// Log a target's points and edges at an entity, statically.
pub fn log_target(
    rec: &RecordingStream,
    path: &str,
    target: &Target,
    color: [u8; 3],
    radius: f32,
    labels: bool,
) -> Result<(), RecordError> {
    let color = rerun::Color::from_rgb(color[0], color[1], color[2]);
    let points: Vec<[f32; 3]> = target
        .points
        .iter()
        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
        .collect();
    let mut pts = rerun::Points3D::new(points.clone())
        .with_radii([radius * 2.0])
        .with_colors([color]);
    if labels {
        pts = pts.with_labels((0..points.len()).map(|i| i.to_string()));
    }
    rec.log_static(format!("{path}/points"), &pts)?;
    if !target.edges.is_empty() {
        let strips: Vec<Vec<[f32; 3]>> = target.edges.iter().map(|[a, b]| vec![points[*a], points[*b]]).collect();
        rec.log_static(
            format!("{path}/edges"),
            &rerun::LineStrips3D::new(strips)
                .with_radii([radius])
                .with_colors([color]),
        )?;
    }
    Ok(())
}

/// Log a camera model (Pinhole, statically) at `path`, with the image's border drawn
/// as a box at `path/frame` so the image's extent is visible in 2-D and 3-D views.
pub fn log_pinhole(
    rec: &RecordingStream,
    path: &str,
    camera: &crate::camera::Camera,
    image_plane_distance: f32,
) -> Result<(), RecordError> {
    let k = camera.intrinsics();
    let [w, h] = camera.size();
    rec.log_static(
        path,
        &rerun::Pinhole::from_focal_length_and_resolution([k.fx as f32, k.fy as f32], [w as f32, h as f32])
            .with_principal_point([k.cx as f32, k.cy as f32])
            .with_camera_xyz(rerun::components::ViewCoordinates::RDF)
            .with_image_plane_distance(image_plane_distance),
    )?;
    rec.log_static(
        format!("{path}/frame"),
        &rerun::Boxes2D::from_mins_and_sizes([(0.0, 0.0)], [(w as f32, h as f32)])
            .with_colors([rerun::Color::from_rgb(90, 90, 90)]),
    )?;
    Ok(())
}

/// The `report.json` entries of a set of figures (number, component, entity, title):
/// each view's origin `/plots/<entity>` and its series `reference` (`truth` or
/// `desired`) and one per name in `series`.
pub fn figure_entries_of(
    figures: &[(u32, usize, &str, &str)],
    reference: &str,
    series: &[&str],
    recording: &str,
) -> Vec<pose_estimation::FigureEntry> {
    figures
        .iter()
        .map(|&(number, _, entity, title)| {
            let origin = format!("/plots/{entity}");
            let series = std::iter::once(reference)
                .chain(series.iter().copied())
                .map(|name| (name.to_string(), format!("{origin}/{name}")))
                .collect();
            pose_estimation::FigureEntry {
                figure: number,
                title: title.to_string(),
                recording: recording.to_string(),
                view_origin: origin,
                series,
            }
        })
        .collect()
}

/// Log the scenario a recording was made from, as markdown with its JSON, at `meta/scenario`.
pub fn log_scenario(rec: &RecordingStream, scenario: &crate::scenario::Scenario) -> Result<(), RecordError> {
    let json = serde_json::to_string_pretty(scenario).unwrap_or_default();
    log_markdown(
        rec,
        "meta/scenario",
        &format!(
            "# Scenario `{}`\n\n{}\n\n```json\n{json}\n```\n",
            scenario.name, scenario.description
        ),
    )
}

/// Log a run's summary at `meta/metrics`: its table (given without its timing column,
/// `table_with(false)`) and its JSON without the wall-clock timings (fields in µs), which
/// change from run to run and are not results (the terminal and `vservo report`'s
/// `timings.json` have them).
pub fn log_metrics_markdown(
    rec: &RecordingStream,
    table: &str,
    metrics: &impl serde::Serialize,
) -> Result<(), RecordError> {
    let mut json = serde_json::to_value(metrics).unwrap_or_default();
    strip_timings(&mut json);
    let json = serde_json::to_string_pretty(&json).unwrap_or_default();
    log_markdown(
        rec,
        "meta/metrics",
        &format!("# Metrics\n\n```\n{}```\n\n```json\n{json}\n```\n", table),
    )
}

/// Remove every field whose name ends in `time_us` (wall-clock timings), recursively.
pub fn strip_timings(value: &mut serde_json::Value) {
    match value {
        serde_json::Value::Object(map) => {
            map.retain(|k, _| !k.ends_with("time_us"));
            map.values_mut().for_each(strip_timings);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(strip_timings),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timing_fields_are_removed_and_nothing_else() {
        let mut v = serde_json::json!({"runs": [{"steps": 51, "median_step_time_us": 7.3}], "median_time_us": 1});
        strip_timings(&mut v);
        assert_eq!(v, serde_json::json!({"runs": [{"steps": 51}]}));
    }

    #[test]
    fn recording_ids_follow_their_identity() {
        assert_eq!(recording_id("a", "{}"), recording_id("a", "{}"));
        assert_ne!(recording_id("a", "{}"), recording_id("a", "{ }"));
        assert!(recording_id("paper", "x").starts_with("paper-"));
        assert_eq!(app_id("paper_pbvs_epnp"), "vservo-paper_pbvs_epnp");
    }
}
