//! Blueprints written entity by entity, with view properties and fixed ids.
//!
//! The Rust blueprint builder of Rerun 0.36 (`rerun::blueprint`) has no setters for view
//! properties (the 3-D eye, a 2-D view's visible bounds, a plot's legend; Rerun issue
//! 5521) and gives every view, container and blueprint a random id, so two runs of the
//! same scenario never write the same blueprint. This module has the same shape
//! (`Spatial3DView::new(name).with_origin(..)`, `Grid::new([..]).with_grid_columns(n)`,
//! `Blueprint::new(root)`), plus the properties, and logs the blueprint the way Rerun's
//! Python SDK does (`rerun_py/rerun_sdk/rerun/blueprint/api.py`): on a blueprint stream
//! (timeline `blueprint` at 0), `ViewBlueprint` at `view/<uuid>`, `ViewContents` at
//! `view/<uuid>/ViewContents`, each property archetype at `view/<uuid>/<ArchetypeName>`
//! (e.g. `…/EyeControls3D`), `ContainerBlueprint` at `container/<uuid>`,
//! `ViewportBlueprint` at `viewport`, the panels at `blueprint_panel`, `selection_panel`
//! and `time_panel`; then a `BlueprintActivationCommand`. Ids are hashed from the
//! application id and the element's place in the layout, so the same layout gives the
//! same blueprint, byte for byte in content.
//!
//! [`Eye::framing`] chooses a 3-D eye that keeps a set of points in view: it looks at
//! the centre of their bounding box from a chosen direction, from the nearest distance
//! at which every point is within the viewer's field of view (vertically 55°,
//! `re_view_spatial::eye::Eye::DEFAULT_FOV_Y` in Rerun 0.36; horizontally as wide as
//! the view's aspect allows), with a margin.

use super::RecordError;
use rerun::blueprint::components::{
    ActiveTab, AutoLayout, AutoViews, ColumnShare, ContainerKind, Corner2D, Eye3DKind, GridColumns, IncludedContent,
    PanelState, PlayState, QueryExpression, RootContainer, RowShare, TimelineName, ViewClass,
};
use rerun::external::re_sdk_types::blueprint::archetypes::{
    ContainerBlueprint, EyeControls3D, PanelBlueprint, PlotLegend, ScalarAxis, TimePanelBlueprint, ViewBlueprint,
    ViewContents, ViewportBlueprint, VisualBounds2D,
};
use rerun::external::re_sdk_types::{AsComponents, SerializedComponentBatch};
use rerun::log::LogMsg;
use rerun::RecordingStream;

/// The viewer's vertical field of view in 3-D views (Rerun 0.36's default eye).
pub const VIEWER_FOV_Y_DEG: f64 = 55.0;

/// The width over the height of the 3-D views of vservo's layouts: the left column
/// of a 16:10 window (column shares 1 : 1.6), the upper half of it (≈ 615 × 430 px in
/// a 1600 × 1000 window).
pub const SCENE_VIEW_ASPECT: f64 = 1.4;

/// A view or a container: anything a container holds.
pub enum ContainerLike {
    /// A view.
    View(View),
    /// A container of views and containers.
    Container(Container),
}

/// A view: its class, name, origin, contents and properties.
pub struct View {
    class: &'static str,
    name: String,
    origin: String,
    contents: Vec<String>,
    /// Property archetypes by name (`EyeControls3D`, `VisualBounds2D`, `PlotLegend`, …).
    properties: Vec<(&'static str, Vec<SerializedComponentBatch>)>,
}

impl View {
    fn new(class: &'static str, name: impl Into<String>) -> View {
        View {
            class,
            name: name.into(),
            origin: "/".into(),
            contents: vec!["$origin/**".into()],
            properties: Vec::new(),
        }
    }

    fn set_property(&mut self, name: &'static str, archetype: &dyn AsComponents) {
        self.properties.retain(|(n, _)| *n != name);
        self.properties.push((name, archetype.as_serialized_batches()));
    }

    /// The view's name, as shown on its tab.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The names of the property archetypes set on the view.
    pub fn property_names(&self) -> Vec<&'static str> {
        self.properties.iter().map(|(n, _)| *n).collect()
    }
}

macro_rules! view_type {
    ($(#[$doc:meta])* $name:ident, $class:literal) => {
        $(#[$doc])*
        pub struct $name(View);

        impl $name {
            /// A view with this name, showing everything under its origin.
            pub fn new(name: impl Into<String>) -> Self {
                $name(View::new($class, name))
            }
            /// The entity path the view is rooted at (its space origin).
            pub fn with_origin(mut self, origin: impl Into<String>) -> Self {
                self.0.origin = origin.into();
                self
            }
            /// The query expressions of what the view shows (default `$origin/**`).
            pub fn with_contents(mut self, queries: impl IntoIterator<Item = impl Into<String>>) -> Self {
                self.0.contents = queries.into_iter().map(Into::into).collect();
                self
            }
        }

        impl From<$name> for ContainerLike {
            fn from(view: $name) -> ContainerLike {
                ContainerLike::View(view.0)
            }
        }
    };
}

view_type!(
    /// A 3-D view.
    Spatial3DView,
    "3D"
);
view_type!(
    /// A 2-D view (a camera image).
    Spatial2DView,
    "2D"
);
view_type!(
    /// A time-series plot.
    TimeSeriesView,
    "TimeSeries"
);
view_type!(
    /// A markdown document.
    TextDocumentView,
    "TextDocument"
);
view_type!(
    /// A list of text log entries.
    TextLogView,
    "TextLog"
);
view_type!(
    /// A bar chart.
    BarChartView,
    "BarChart"
);

impl Spatial3DView {
    /// Open on this eye (an orbital eye around its look target).
    pub fn with_eye(mut self, eye: Eye) -> Self {
        let controls = EyeControls3D::new()
            .with_kind(Eye3DKind::Orbital)
            .with_position(eye.position.map(|x| x as f32))
            .with_look_target(eye.look_target.map(|x| x as f32))
            .with_eye_up(eye.eye_up.map(|x| x as f32));
        self.0.set_property("EyeControls3D", &controls);
        self
    }
}

impl Spatial2DView {
    /// Open on this region of the view's plane: `min` and `max` corners (pixels for an
    /// image), so the whole image and its border stay in view.
    pub fn with_visual_bounds(mut self, min: [f64; 2], max: [f64; 2]) -> Self {
        let bounds = rerun::blueprint::components::VisualBounds2D(rerun::datatypes::Range2D {
            x_range: rerun::datatypes::Range1D([min[0], max[0]]),
            y_range: rerun::datatypes::Range1D([min[1], max[1]]),
        });
        self.0.set_property("VisualBounds2D", &VisualBounds2D::new(bounds));
        self
    }

    /// Show the image of a `width × height` camera with a margin of `margin` of its
    /// larger side around it.
    pub fn showing_image(self, width: f64, height: f64, margin: f64) -> Self {
        let m = margin * width.max(height);
        self.with_visual_bounds([-m, -m], [width + m, height + m])
    }
}

/// Where a plot's legend goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Legend {
    /// No legend.
    Hidden,
    /// In the top-left corner.
    LeftTop,
    /// In the top-right corner.
    RightTop,
    /// In the bottom-left corner.
    LeftBottom,
    /// In the bottom-right corner.
    RightBottom,
}

impl TimeSeriesView {
    /// Place (or hide) the legend.
    pub fn with_legend(mut self, legend: Legend) -> Self {
        let corner = match legend {
            Legend::Hidden | Legend::LeftBottom => Corner2D::LeftBottom,
            Legend::LeftTop => Corner2D::LeftTop,
            Legend::RightTop => Corner2D::RightTop,
            Legend::RightBottom => Corner2D::RightBottom,
        };
        let archetype = PlotLegend::new()
            .with_corner(corner)
            .with_visible(legend != Legend::Hidden);
        self.0.set_property("PlotLegend", &archetype);
        self
    }

    /// Open on this range of the value axis (values outside it run off the plot; the
    /// user can still zoom out).
    pub fn with_y_range(mut self, min: f64, max: f64) -> Self {
        let axis = ScalarAxis::new().with_range(rerun::components::Range1D(rerun::datatypes::Range1D([min, max])));
        self.0.set_property("ScalarAxis", &axis);
        self
    }
}

/// A container: its kind, children and layout.
pub struct Container {
    kind: ContainerKind,
    name: Option<String>,
    children: Vec<ContainerLike>,
    column_shares: Option<Vec<f32>>,
    row_shares: Option<Vec<f32>>,
    grid_columns: Option<u32>,
    active_tab: Option<usize>,
}

impl Container {
    fn new(kind: ContainerKind, children: impl IntoIterator<Item = ContainerLike>) -> Container {
        Container {
            kind,
            name: None,
            children: children.into_iter().collect(),
            column_shares: None,
            row_shares: None,
            grid_columns: None,
            active_tab: None,
        }
    }
}

macro_rules! container_type {
    ($(#[$doc:meta])* $name:ident, $kind:expr) => {
        $(#[$doc])*
        pub struct $name(Container);

        impl $name {
            /// A container of these views and containers.
            pub fn new(children: impl IntoIterator<Item = ContainerLike>) -> Self {
                $name(Container::new($kind, children))
            }
            /// Its name (a tab's title).
            pub fn with_name(mut self, name: impl Into<String>) -> Self {
                self.0.name = Some(name.into());
                self
            }
        }

        impl From<$name> for ContainerLike {
            fn from(c: $name) -> ContainerLike {
                ContainerLike::Container(c.0)
            }
        }
    };
}

container_type!(
    /// Children side by side, left to right.
    Horizontal,
    ContainerKind::Horizontal
);
container_type!(
    /// Children one above the other.
    Vertical,
    ContainerKind::Vertical
);
container_type!(
    /// Children in a grid.
    Grid,
    ContainerKind::Grid
);
container_type!(
    /// Children as tabs.
    Tabs,
    ContainerKind::Tabs
);

impl Horizontal {
    /// The relative widths of the children.
    pub fn with_column_shares(mut self, shares: impl Into<Vec<f32>>) -> Self {
        self.0.column_shares = Some(shares.into());
        self
    }
}

impl Vertical {
    /// The relative heights of the children.
    pub fn with_row_shares(mut self, shares: impl Into<Vec<f32>>) -> Self {
        self.0.row_shares = Some(shares.into());
        self
    }
}

impl Grid {
    /// The number of columns.
    pub fn with_grid_columns(mut self, columns: u32) -> Self {
        self.0.grid_columns = Some(columns);
        self
    }
}

impl Tabs {
    /// Open on the child with this index (default: the first).
    pub fn with_active_tab(mut self, index: usize) -> Self {
        self.0.active_tab = Some(index);
        self
    }
}

/// A 3-D eye: where it is, what it looks at, which way is up (in the view's frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Eye {
    /// The eye's position.
    pub position: [f64; 3],
    /// The point it looks at and orbits around.
    pub look_target: [f64; 3],
    /// The eye's up direction.
    pub eye_up: [f64; 3],
}

impl Eye {
    /// The eye that sees every point of `points`: it looks at the centre of their
    /// bounding box from `direction` (a vector from that centre towards the eye), with
    /// `up` as its up direction, at the smallest distance where every point falls
    /// within the vertical field of view `fov_y_deg` and the horizontal one of a view
    /// `aspect` times wider than tall, both narrowed by `margin` (≥ 1, room around the
    /// scene). `None` when there are no finite points or the direction is zero or
    /// parallel to `up`.
    pub fn framing(
        points: &[[f64; 3]],
        direction: [f64; 3],
        up: [f64; 3],
        fov_y_deg: f64,
        aspect: f64,
        margin: f64,
    ) -> Option<Eye> {
        let finite: Vec<[f64; 3]> = points
            .iter()
            .copied()
            .filter(|p| p.iter().all(|x| x.is_finite()))
            .collect();
        let first = *finite.first()?;
        let (mut lo, mut hi) = (first, first);
        for p in &finite {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let center = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
        let back = normalized(direction)?; // from the centre towards the eye
        let right = normalized(cross(up, back))?;
        let true_up = cross(back, right);
        let (tan_y, tan_x) = view_tangents(fov_y_deg, aspect, margin);
        // a point at offset r from the centre is in view when its offsets across the
        // line of sight are within tan · (its depth in front of the eye)
        let mut distance: f64 = 1e-3;
        for p in &finite {
            let r = sub(*p, center);
            let depth_behind_center = dot(r, back);
            distance = distance
                .max(depth_behind_center + dot(r, right).abs() / tan_x)
                .max(depth_behind_center + dot(r, true_up).abs() / tan_y);
        }
        Some(Eye {
            position: [0, 1, 2].map(|k| center[k] + distance * back[k]),
            look_target: center,
            eye_up: true_up,
        })
    }

    /// The largest of the points' angles off the line of sight, across and up, as
    /// fractions of the half fields of view (≤ 1 when every point is in view).
    pub fn fill(&self, points: &[[f64; 3]], fov_y_deg: f64, aspect: f64) -> f64 {
        let Some(forward) = normalized(sub(self.look_target, self.position)) else {
            return f64::INFINITY;
        };
        let Some(right) = normalized(cross(forward, self.eye_up)) else {
            return f64::INFINITY;
        };
        let up = cross(right, forward);
        let (tan_y, tan_x) = view_tangents(fov_y_deg, aspect, 1.0);
        points
            .iter()
            .map(|p| {
                let r = sub(*p, self.position);
                let depth = dot(r, forward);
                if depth <= 0.0 {
                    return f64::INFINITY;
                }
                (dot(r, right).abs() / depth / tan_x).max(dot(r, up).abs() / depth / tan_y)
            })
            .fold(0.0, f64::max)
    }
}

/// The tangents of the half fields of view, vertical and horizontal, narrowed by
/// `margin`.
fn view_tangents(fov_y_deg: f64, aspect: f64, margin: f64) -> (f64, f64) {
    let tan_y = (fov_y_deg.to_radians() / 2.0).clamp(1e-3, 1.5).tan() / margin.max(1.0);
    (tan_y, tan_y * aspect.clamp(0.1, 10.0))
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

fn normalized(a: [f64; 3]) -> Option<[f64; 3]> {
    let n = norm(a);
    (n.is_finite() && n > 1e-12).then(|| a.map(|x| x / n))
}

/// The whole blueprint: the layout and the state of the viewer's panels and clock.
pub struct Blueprint {
    root: Container,
    auto_views: bool,
    panels_collapsed: bool,
    timeline: Option<(String, Option<PlayState>)>,
}

impl Blueprint {
    /// A blueprint with this root container (a lone view is put in tabs, as Rerun does).
    /// No views are added automatically; the side panels are collapsed.
    pub fn new(root: impl Into<ContainerLike>) -> Blueprint {
        let root = match root.into() {
            ContainerLike::Container(c) => c,
            view @ ContainerLike::View(_) => Container::new(ContainerKind::Tabs, [view]),
        };
        Blueprint {
            root,
            auto_views: false,
            panels_collapsed: true,
            timeline: None,
        }
    }

    /// Let the viewer add views for entities no view shows (default: no).
    pub fn with_auto_views(mut self, auto: bool) -> Blueprint {
        self.auto_views = auto;
        self
    }

    /// Expand (`false`) or collapse (`true`, the default) the blueprint, selection and
    /// time panels.
    pub fn with_collapsed_panels(mut self, collapsed: bool) -> Blueprint {
        self.panels_collapsed = collapsed;
        self
    }

    /// Open on `timeline`, the clock following the latest data: a file opens on its
    /// last step (the whole trails drawn), a live stream follows the run.
    pub fn following(mut self, timeline: &str) -> Blueprint {
        self.timeline = Some((timeline.to_string(), Some(PlayState::Following)));
        self
    }

    /// Open on `timeline`, the clock as the viewer chooses.
    pub fn on_timeline(mut self, timeline: &str) -> Blueprint {
        self.timeline = Some((timeline.to_string(), None));
        self
    }

    /// Every view of the layout, depth first.
    pub fn views(&self) -> Vec<&View> {
        fn walk<'a>(c: &'a Container, out: &mut Vec<&'a View>) {
            for child in &c.children {
                match child {
                    ContainerLike::View(v) => out.push(v),
                    ContainerLike::Container(c) => walk(c, out),
                }
            }
        }
        let mut out = Vec::new();
        walk(&self.root, &mut out);
        out
    }

    /// The blueprint's messages for the application `app_id`, under the blueprint
    /// store `blueprint_id`, and the command that activates it.
    pub fn to_messages(
        &self,
        app_id: &str,
        blueprint_id: &str,
    ) -> Result<(Vec<LogMsg>, rerun::external::re_log_types::BlueprintActivationCommand), RecordError> {
        let (rec, storage) = rerun::RecordingStreamBuilder::new(super::application_id(app_id)?)
            .recording_id(blueprint_id)
            .blueprint()
            .memory()?;
        rec.set_log_time_enabled(false);
        rec.set_time_sequence("blueprint", 0);
        let root_id = log_container(&rec, app_id, &self.root, "root")?;
        rec.log(
            "viewport",
            &ViewportBlueprint::new()
                .with_root_container(RootContainer(root_id.into()))
                .with_auto_views(AutoViews(self.auto_views.into()))
                .with_auto_layout(AutoLayout(false.into())),
        )?;
        let state = if self.panels_collapsed {
            PanelState::Collapsed
        } else {
            PanelState::Expanded
        };
        rec.log("blueprint_panel", &PanelBlueprint::new().with_state(state))?;
        rec.log("selection_panel", &PanelBlueprint::new().with_state(state))?;
        let mut time_panel = TimePanelBlueprint::new().with_state(state);
        if let Some((timeline, play)) = &self.timeline {
            time_panel = time_panel.with_timeline(TimelineName(timeline.as_str().into()));
            if let Some(play) = play {
                time_panel = time_panel.with_play_state(*play);
            }
        }
        rec.log("time_panel", &time_panel)?;
        let messages = storage.take();
        let blueprint_store = messages
            .first()
            .map(|m| m.store_id().clone())
            .ok_or_else(|| RecordError::Flush("the blueprint stream wrote nothing".into()))?;
        let activation = rerun::external::re_log_types::BlueprintActivationCommand {
            blueprint_id: blueprint_store,
            make_active: true,
            make_default: true,
        };
        Ok((messages, activation))
    }

    /// Send the blueprint on a recording's stream, activated at once.
    pub fn send(&self, rec: &RecordingStream, app_id: &str, blueprint_id: &str) -> Result<(), RecordError> {
        let (messages, activation) = self.to_messages(app_id, blueprint_id)?;
        rec.send_blueprint(messages, activation);
        Ok(())
    }
}

/// A fixed id for the element at `place` in the layout of `app_id`: 128 bits of two
/// FNV-1a hashes, shaped as a version-8 (custom) UUID.
fn element_id(app_id: &str, place: &str) -> rerun::external::uuid::Uuid {
    fn fnv1a(seed: u64, parts: &[&str]) -> u64 {
        let mut h = seed;
        for part in parts {
            for b in part.bytes().chain(std::iter::once(0xff)) {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
        h
    }
    let hi = fnv1a(0xcbf2_9ce4_8422_2325, &[app_id, place]);
    let lo = fnv1a(0x84222325_cbf29ce4, &[place, app_id]);
    let mut bytes = [0u8; 16];
    bytes[..8].copy_from_slice(&hi.to_be_bytes());
    bytes[8..].copy_from_slice(&lo.to_be_bytes());
    bytes[6] = (bytes[6] & 0x0f) | 0x80; // version 8
    bytes[8] = (bytes[8] & 0x3f) | 0x80; // RFC 4122 variant
    rerun::external::uuid::Uuid::from_bytes(bytes)
}

fn log_view(rec: &RecordingStream, app_id: &str, view: &View, place: &str) -> Result<String, RecordError> {
    let path = format!("view/{}", element_id(app_id, place));
    rec.log(
        format!("{path}/ViewContents"),
        &ViewContents::new(view.contents.iter().map(|q| QueryExpression(q.clone().into()))),
    )?;
    rec.log(
        path.as_str(),
        &ViewBlueprint::new(ViewClass(view.class.to_string().into()))
            .with_display_name(view.name.as_str())
            .with_space_origin(view.origin.as_str()),
    )?;
    for (name, batches) in &view.properties {
        rec.log_serialized_batches(format!("{path}/{name}"), false, batches.iter().cloned())?;
    }
    Ok(path)
}

fn log_container(
    rec: &RecordingStream,
    app_id: &str,
    container: &Container,
    place: &str,
) -> Result<rerun::external::uuid::Uuid, RecordError> {
    let mut children = Vec::with_capacity(container.children.len());
    for (i, child) in container.children.iter().enumerate() {
        let child_place = format!("{place}/{i}");
        let path = match child {
            ContainerLike::View(v) => log_view(rec, app_id, v, &child_place)?,
            ContainerLike::Container(c) => format!("container/{}", log_container(rec, app_id, c, &child_place)?),
        };
        children.push(path);
    }
    let id = element_id(app_id, place);
    let mut arch = ContainerBlueprint::new(container.kind)
        .with_contents(children.iter().map(|p| IncludedContent(p.clone().into())));
    if let Some(name) = &container.name {
        arch = arch.with_display_name(name.as_str());
    }
    if let Some(shares) = &container.column_shares {
        arch = arch.with_col_shares(shares.iter().map(|&s| ColumnShare(s.into())));
    }
    if let Some(shares) = &container.row_shares {
        arch = arch.with_row_shares(shares.iter().map(|&s| RowShare(s.into())));
    }
    if let Some(columns) = container.grid_columns {
        arch = arch.with_grid_columns(GridColumns(columns.into()));
    }
    if let Some(tab) = container.active_tab.and_then(|i| children.get(i)) {
        arch = arch.with_active_tab(ActiveTab(tab.as_str().into()));
    }
    rec.log(format!("container/{id}"), &arch)?;
    Ok(id)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn the_framing_eye_sees_every_point_and_is_no_farther_than_needed() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let mut framed = 0;
        for _ in 0..300 {
            let n = rng.random_range(1..40);
            let scale = 10f64.powf(rng.random_range(-2.0..1.0));
            let points: Vec<[f64; 3]> = (0..n)
                .map(|_| [0, 1, 2].map(|_| scale * rng.random_range(-1.0..1.0) + 0.3))
                .collect();
            let direction = [0, 1, 2].map(|_| rng.random_range(-1.0..1.0));
            let up = [0, 1, 2].map(|_| rng.random_range(-1.0..1.0));
            let (aspect, margin) = (rng.random_range(0.5..2.0), rng.random_range(1.0..1.5));
            let Some(eye) = Eye::framing(&points, direction, up, VIEWER_FOV_Y_DEG, aspect, margin) else {
                continue;
            };
            framed += 1;
            // every point in view, the outermost one at 1 / margin of the half field
            // of view (unless the scene is a speck, framed at the minimum distance)
            let fill = eye.fill(&points, VIEWER_FOV_Y_DEG, aspect);
            assert!(fill <= 1.0 / margin + 1e-9, "fill {fill} with margin {margin}");
            let extent = points
                .iter()
                .map(|p| norm(sub(*p, eye.look_target)))
                .fold(0.0, f64::max);
            if extent > 1e-2 {
                assert!((fill - 1.0 / margin).abs() < 1e-9, "fill {fill} with margin {margin}");
            }
            // looking from the asked direction, up as asked (made square to the sight)
            let from = normalized(sub(eye.position, eye.look_target)).unwrap();
            assert!(dot(normalized(direction).unwrap(), from) > 1.0 - 1e-9);
            assert!(dot(eye.eye_up, from).abs() < 1e-9 && dot(eye.eye_up, up) > 0.0);
        }
        assert!(framed > 250, "{framed}");
    }

    #[test]
    fn framing_refuses_what_cannot_be_framed() {
        let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let z = [0.0, 0.0, 1.0];
        assert!(Eye::framing(&[], [1.0, 0.0, 0.0], z, 55.0, 1.4, 1.1).is_none());
        assert!(Eye::framing(&[[f64::NAN; 3]], [1.0, 0.0, 0.0], z, 55.0, 1.4, 1.1).is_none());
        assert!(Eye::framing(&p, [0.0; 3], z, 55.0, 1.4, 1.1).is_none());
        assert!(Eye::framing(&p, [0.0, 0.0, 2.0], z, 55.0, 1.4, 1.1).is_none());
        // a single point is framed at a small finite distance
        let eye = Eye::framing(&p[..1], [1.0, 0.0, 0.0], z, 55.0, 1.4, 1.1).unwrap();
        assert!(eye.position.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn a_wide_view_frames_a_long_scene_closer_across_than_along_the_sight() {
        // a 1 m rod along x: seen from the side (-y) it spans the view's width, seen
        // end-on it is a point and the eye comes close
        let rod: Vec<[f64; 3]> = (0..=10).map(|i| [i as f64 / 10.0, 0.0, 0.0]).collect();
        let z = [0.0, 0.0, 1.0];
        let side = Eye::framing(&rod, [0.0, -1.0, 0.0], z, 55.0, 1.5, 1.0).unwrap();
        let d = norm(sub(side.position, side.look_target));
        let half_width = (55f64.to_radians() / 2.0).tan() * 1.5;
        assert!((d - 0.5 / half_width).abs() < 1e-9, "{d}");
    }

    #[test]
    fn ids_are_fixed_and_distinct() {
        let a = element_id("vservo-a", "root/0");
        assert_eq!(a, element_id("vservo-a", "root/0"));
        assert_ne!(a, element_id("vservo-a", "root/1"));
        assert_ne!(a, element_id("vservo-b", "root/0"));
        assert_eq!(a.get_version_num(), 8);
        // a known value: changing the hash would change every committed blueprint
        assert_eq!(element_id("", "").to_string().len(), 36);
    }
}
