//! The summary recording of a sweep: plots against pixel noise and bar charts of the
//! final-error distribution, built from the sweep's summary (no trial is recorded).
//!
//! Pixel noise is the x axis of every plot: a sequence timeline `noise_mpx`, σ in
//! millipixels (1000 = 1 px), since Rerun's plots run along a timeline. Entities:
//! - `plots/<tab>/<metric>/<series>`: one series per estimator (and law, when the sweep
//!   has several), with the Cramér–Rao bound as its own series `crlb` under the
//!   estimation-error metrics; `…/<series>/ci95_low` and `ci95_high`: the ends of each
//!   value's 95 % interval, thin lines in the series' colour (the rates' Wilson intervals,
//!   the medians' from order statistics, the RMS errors' and ratios' CLT intervals);
//! - `hist/<tab>/<series>/sigma_<σ in mpx>mpx`: the final flange error's distribution, one bar chart
//!   per noise level, overlaid in one view per series (closed loop);
//! - `meta/sweep`, `meta/summary`: the sweep file and a table of every cell.
//!
//! A tab is an outlier fraction (closed loop) or an outlier fraction, distance and
//! off-axis angle (pose estimation).

use super::blueprint::{
    BarChartView, Blueprint, ContainerLike, Grid, Tabs, TextDocumentView, TimeSeriesView, Vertical,
};
use super::{log_markdown, method_color, RecordError, Recording, Sink, TRUTH_COLOR};
use crate::sim::pbvs::PoseSource;
use crate::sim::sweep::closed_loop::ClosedLoopCell;
use crate::sim::sweep::pose::PoseCell;
use crate::sim::sweep::{CellKey, CellSummary, Sweep, SweepGrid, SweepSummary};
use rerun::RecordingStream;
use std::path::PathBuf;

/// The timeline every plot runs along: σ in millipixels.
pub const NOISE_TIMELINE: &str = "noise_mpx";

/// σ (px) on [`NOISE_TIMELINE`].
pub fn noise_mpx(sigma_px: f64) -> i64 {
    (sigma_px * 1000.0).round() as i64
}

/// The colour of the true pose in the loop (yellow, as in the PBVS recordings).
pub const TRUTH_IN_LOOP_COLOR: [u8; 3] = [240, 220, 60];

fn source_color(source: PoseSource) -> [u8; 3] {
    match source {
        PoseSource::Truth => TRUTH_IN_LOOP_COLOR,
        PoseSource::Estimator(m) => method_color(m),
    }
}

/// A name usable as one part of an entity path (letters, digits, `-`, `_`).
fn entity_part(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// A series of the plots: an estimator and, when the sweep has several, a law (its index
/// in the sweep's list picks the series' shade and marker).
#[derive(Debug, Clone, PartialEq)]
struct Series {
    source: PoseSource,
    law: Option<String>,
    law_index: usize,
}

/// The markers that tell the laws of one estimator apart.
const LAW_MARKERS: [rerun::components::MarkerShape; 6] = [
    rerun::components::MarkerShape::Circle,
    rerun::components::MarkerShape::Diamond,
    rerun::components::MarkerShape::Square,
    rerun::components::MarkerShape::Cross,
    rerun::components::MarkerShape::Up,
    rerun::components::MarkerShape::Asterisk,
];

impl Series {
    /// The estimator's colour, lighter for each further law.
    fn color(&self) -> [u8; 3] {
        let base = source_color(self.source);
        let t = (self.law_index % 3) as f64 * 0.3;
        base.map(|c| (c as f64 + (255.0 - c as f64) * t).round() as u8)
    }

    fn marker(&self) -> rerun::components::MarkerShape {
        LAW_MARKERS[self.law_index % LAW_MARKERS.len()]
    }

    fn entity(&self) -> String {
        match &self.law {
            Some(l) => format!("{}__{}", entity_part(self.source.name()), entity_part(l)),
            None => entity_part(self.source.name()),
        }
    }

    fn label(&self) -> String {
        match &self.law {
            Some(l) => format!("{} · {l}", self.source.name()),
            None => self.source.name().to_string(),
        }
    }
}

/// One tab: the cells of one outlier fraction (and pose) across noise and series.
struct Tab {
    entity: String,
    title: String,
    matches: Box<dyn Fn(&CellKey) -> bool>,
}

fn tabs(sweep: &Sweep) -> Vec<Tab> {
    let mut out = Vec::new();
    for (oi, &o) in sweep.outlier_fraction.iter().enumerate() {
        let outliers = if o > 0.0 {
            format!("{} % outliers", o * 100.0)
        } else {
            "no outliers".to_string()
        };
        match &sweep.grid {
            SweepGrid::ClosedLoop(_) => out.push(Tab {
                entity: format!("o{oi}"),
                title: outliers,
                matches: Box::new(move |k: &CellKey| k.outlier_fraction == o),
            }),
            SweepGrid::PoseEstimation(g) => {
                for (di, &d) in g.distance_m.iter().enumerate() {
                    for (ai, &a) in g.off_axis_deg.iter().enumerate() {
                        out.push(Tab {
                            entity: format!("o{oi}_d{di}_a{ai}"),
                            title: format!("{d} m, {a}° off axis, {outliers}"),
                            matches: Box::new(move |k: &CellKey| {
                                k.outlier_fraction == o && k.distance_m == Some(d) && k.off_axis_deg == Some(a)
                            }),
                        });
                    }
                }
            }
        }
    }
    out
}

fn series_of(sweep: &Sweep) -> Vec<Series> {
    let laws: Vec<Option<String>> = match &sweep.grid {
        SweepGrid::ClosedLoop(g) if g.laws.len() > 1 => g.laws.iter().map(|(l, _)| Some(l.clone())).collect(),
        _ => vec![None],
    };
    sweep
        .sources
        .iter()
        .flat_map(|&source| {
            laws.iter().enumerate().map(move |(law_index, law)| Series {
                source,
                law: law.clone(),
                law_index,
            })
        })
        .collect()
}

fn in_series(s: &Series, k: &CellKey) -> bool {
    k.source == s.source && (s.law.is_none() || s.law == k.law)
}

/// The plots of each kind of sweep: (entity, title). Every value is drawn with its 95 %
/// interval as two thin lines of the series' colour (`…/<series>/ci95_low`, `ci95_high`):
/// Wilson for the rates, order statistics for the medians, the CLT for the RMS errors.
const CLOSED_LOOP_PLOTS: [(&str, &str); 8] = [
    ("converged_rate", "converged: the law's stop test (%, 95 % CI)"),
    (
        "success_rate",
        "success: final true error within the true tolerances (%, 95 % CI)",
    ),
    ("steps_median", "steps to converge (median of the converged, 95 % CI)"),
    (
        "time_to_true_tolerance",
        "time to true tolerance (s, median of those that got there, 95 % CI)",
    ),
    ("final_true_error_mm", "final true error (mm, median, 95 % CI)"),
    ("final_true_error_deg", "final true error (°, median, 95 % CI)"),
    (
        "estimation_error_mm",
        "RMS estimation error (mm, median, 95 % CI) and the CRLB",
    ),
    (
        "estimation_error_deg",
        "RMS estimation error (°, median, 95 % CI) and the CRLB",
    ),
];

const POSE_PLOTS: [(&str, &str); 6] = [
    ("translation_mm", "RMS translation error (mm, 95 % CI) and the CRLB"),
    ("rotation_deg", "RMS rotation error (°, 95 % CI) and the CRLB"),
    ("translation_ratio", "translation error ÷ CRLB (95 % CI)"),
    ("rotation_ratio", "rotation error ÷ CRLB (95 % CI)"),
    ("failure_rate", "failures (%, 95 % CI)"),
    ("translation_bias_mm", "translation bias ‖mean error‖ (mm)"),
];

/// A plotted value and its 95 % interval.
type Plotted = (Option<f64>, Option<[f64; 2]>);

fn percent(rate: f64, ci: Option<[f64; 2]>) -> Plotted {
    (Some(100.0 * rate), ci.map(|[a, b]| [100.0 * a, 100.0 * b]))
}

fn closed_loop_value(plot: &str, c: &ClosedLoopCell) -> Plotted {
    match plot {
        "converged_rate" => percent(c.converged_rate, c.converged_ci95),
        "success_rate" => percent(c.success_rate, c.success_ci95),
        "steps_median" => (
            c.steps_median.map(|s| s as f64),
            c.steps_median_ci95.map(|[a, b]| [a as f64, b as f64]),
        ),
        "time_to_true_tolerance" => (
            c.time_to_true_tolerance_s_median,
            c.time_to_true_tolerance_s_median_ci95,
        ),
        "final_true_error_mm" => (c.final_true_error_mm_median, c.final_true_error_mm_median_ci95),
        "final_true_error_deg" => (c.final_true_error_deg_median, c.final_true_error_deg_median_ci95),
        "estimation_error_mm" => (c.rms_estimation_error_mm_median, c.rms_estimation_error_mm_median_ci95),
        "estimation_error_deg" => (
            c.rms_estimation_error_deg_median,
            c.rms_estimation_error_deg_median_ci95,
        ),
        _ => (None, None),
    }
}

fn pose_value(plot: &str, c: &PoseCell) -> Plotted {
    match plot {
        "translation_mm" => (c.rms_translation_mm, c.rms_translation_mm_ci95),
        "rotation_deg" => (c.rms_rotation_deg, c.rms_rotation_deg_ci95),
        "translation_ratio" => (c.translation_ratio, c.translation_ratio_ci95),
        "rotation_ratio" => (c.rotation_ratio, c.rotation_ratio_ci95),
        "failure_rate" => percent(c.failure_rate, c.failure_ci95),
        "translation_bias_mm" => (
            c.bias
                .map(|b| (b.x_mm.powi(2) + b.y_mm.powi(2) + b.z_mm.powi(2)).sqrt()),
            None,
        ),
        _ => (None, None),
    }
}

fn style(
    rec: &RecordingStream,
    path: &str,
    name: &str,
    color: [u8; 3],
    width: f32,
    marker: rerun::components::MarkerShape,
) -> Result<(), RecordError> {
    let color = rerun::Color::from_rgb(color[0], color[1], color[2]);
    rec.log_static(
        path,
        &[
            &rerun::SeriesLines::new()
                .with_names([name])
                .with_colors([color])
                .with_widths([width]) as &dyn rerun::AsComponents,
            &rerun::SeriesPoints::new()
                .with_names([name])
                .with_colors([color])
                .with_markers([marker])
                .with_marker_sizes([4.0f32]),
        ],
    )?;
    Ok(())
}

/// Send one series (noise → value), skipping missing and non-finite values.
fn send_series(rec: &RecordingStream, path: &str, points: &[(f64, Option<f64>)]) -> Result<(), RecordError> {
    let points: Vec<(i64, Option<f64>)> = points.iter().map(|&(n, v)| (noise_mpx(n), v)).collect();
    super::verdict::send(rec, path, NOISE_TIMELINE, &points)
}

/// A colour per noise level: from green (low noise) through yellow to red (high noise).
fn noise_color(i: usize, n: usize) -> rerun::Color {
    let t = if n > 1 { i as f64 / (n - 1) as f64 } else { 1.0 };
    let (r, g) = if t < 0.5 {
        (80.0 + 350.0 * t, 220.0)
    } else {
        (255.0, 220.0 - 330.0 * (t - 0.5))
    };
    rerun::Color::from_rgb(r.round() as u8, g.round() as u8, 60)
}

/// The leaf of a noise level's bar chart, σ in millipixels, zero-padded so that the
/// viewer's legend lists them in order: `sigma_0000mpx`, `sigma_0500mpx`, `sigma_2000mpx`.
fn noise_leaf(sigma_px: f64) -> String {
    format!("sigma_{:04}mpx", noise_mpx(sigma_px))
}

/// The blueprint: one tab per outlier fraction (and pose), plots then bar charts; a last
/// tab with the sweep file and the table of cells.
pub fn blueprint(sweep: &Sweep) -> Blueprint {
    let series = series_of(sweep);
    let mut tab_views: Vec<ContainerLike> = Vec::new();
    for tab in tabs(sweep) {
        let plots: &[(&str, &str)] = match sweep.grid {
            SweepGrid::ClosedLoop(_) => &CLOSED_LOOP_PLOTS,
            SweepGrid::PoseEstimation(_) => &POSE_PLOTS,
        };
        let views: Vec<ContainerLike> = plots
            .iter()
            .map(|&(entity, title)| {
                TimeSeriesView::new(format!("{title} vs σ (millipixels)"))
                    .with_origin(format!("/plots/{}/{entity}", tab.entity))
                    .into()
            })
            .collect();
        let columns = match sweep.grid {
            SweepGrid::ClosedLoop(_) => 4,
            SweepGrid::PoseEstimation(_) => 3,
        };
        let plots_grid = Grid::new(views).with_grid_columns(columns);
        let container: ContainerLike = match sweep.grid {
            SweepGrid::ClosedLoop(_) => {
                let bars: Vec<ContainerLike> = series
                    .iter()
                    .map(|s| {
                        BarChartView::new(format!(
                            "{}: final flange error (mm), % of trials, per σ (green → red)",
                            s.label()
                        ))
                        .with_origin(format!("/hist/{}/{}", tab.entity, s.entity()))
                        .into()
                    })
                    .collect();
                let columns = bars.len().clamp(1, 5) as u32;
                Vertical::new([plots_grid.into(), Grid::new(bars).with_grid_columns(columns).into()])
                    .with_row_shares([2.0, 1.0])
                    .with_name(tab.title.clone())
                    .into()
            }
            SweepGrid::PoseEstimation(_) => plots_grid.with_name(tab.title.clone()).into(),
        };
        tab_views.push(container);
    }
    tab_views.push(
        Vertical::new([
            TextDocumentView::new("Cells").with_origin("/meta/summary").into(),
            TextDocumentView::new("Sweep").with_origin("/meta/sweep").into(),
        ])
        .with_name("Sweep and summary")
        .into(),
    );
    Blueprint::new(Tabs::new(tab_views)).on_timeline(NOISE_TIMELINE)
}

/// Write the summary recording of a sweep to `sink`.
pub fn record(sweep: &Sweep, summary: &SweepSummary, table: &str, sink: &Sink) -> Result<Option<PathBuf>, RecordError> {
    let recording = Recording::open(&summary.name, sink, blueprint(sweep))?;
    let rec = &recording.rec;
    let series = series_of(sweep);
    for tab in tabs(sweep) {
        let cells: Vec<&CellSummary> = summary.cells.iter().filter(|c| (tab.matches)(cell_key(c))).collect();
        let plots: &[(&str, &str)] = match sweep.grid {
            SweepGrid::ClosedLoop(_) => &CLOSED_LOOP_PLOTS,
            SweepGrid::PoseEstimation(_) => &POSE_PLOTS,
        };
        for &(plot, _) in plots {
            for s in &series {
                let path = format!("plots/{}/{plot}/{}", tab.entity, s.entity());
                style(rec, &path, &s.label(), s.color(), 2.0, s.marker())?;
                let values: Vec<(f64, Plotted)> = cells
                    .iter()
                    .filter(|c| in_series(s, cell_key(c)))
                    .map(|c| {
                        let v = match c {
                            CellSummary::ClosedLoop(c) => closed_loop_value(plot, c),
                            CellSummary::Pose(c) => pose_value(plot, c),
                        };
                        (cell_key(c).noise_px, v)
                    })
                    .collect();
                let points: Vec<(f64, Option<f64>)> = values.iter().map(|&(n, (v, _))| (n, v)).collect();
                send_series(rec, &path, &points)?;
                // the interval's ends, thin, in the series' colour
                if values.iter().any(|(_, (_, ci))| ci.is_some()) {
                    for (end, name) in [(0, "ci95_low"), (1, "ci95_high")] {
                        let ci_path = format!("{path}/{name}");
                        let label = format!("{} 95 % CI", s.label());
                        style(rec, &ci_path, &label, s.color(), 0.75, s.marker())?;
                        let ends: Vec<(f64, Option<f64>)> =
                            values.iter().map(|&(n, (_, ci))| (n, ci.map(|c| c[end]))).collect();
                        send_series(rec, &ci_path, &ends)?;
                    }
                }
            }
            // the bound, as its own line
            let bound: Vec<(f64, Option<f64>)> = match (&sweep.grid, plot) {
                (SweepGrid::ClosedLoop(_), "estimation_error_mm") => {
                    summary.crlb.iter().map(|b| (b.noise_px, b.translation_mm)).collect()
                }
                (SweepGrid::ClosedLoop(_), "estimation_error_deg") => {
                    summary.crlb.iter().map(|b| (b.noise_px, b.rotation_deg)).collect()
                }
                (SweepGrid::PoseEstimation(_), "translation_mm" | "rotation_deg") => {
                    // the bound over the first estimator's trials (the same poses for all)
                    let first = sweep.sources[0];
                    cells
                        .iter()
                        .filter_map(|c| match c {
                            CellSummary::Pose(p) if p.key.source == first => Some(p),
                            _ => None,
                        })
                        .map(|p| {
                            let b = if plot == "translation_mm" {
                                p.crlb_translation_mm
                            } else {
                                p.crlb_rotation_deg
                            };
                            (p.key.noise_px, b)
                        })
                        .collect()
                }
                (SweepGrid::PoseEstimation(_), "translation_ratio" | "rotation_ratio") => {
                    sweep.noise_px.iter().map(|&n| (n, (n > 0.0).then_some(1.0))).collect()
                }
                _ => Vec::new(),
            };
            if !bound.is_empty() {
                let path = format!("plots/{}/{plot}/crlb", tab.entity);
                // wide, so it shows behind an estimator that reaches it
                let name = match sweep.grid {
                    SweepGrid::ClosedLoop(_) => "Cramér–Rao bound at the desired pose",
                    SweepGrid::PoseEstimation(_) => "Cramér–Rao bound",
                };
                style(
                    rec,
                    &path,
                    name,
                    TRUTH_COLOR,
                    6.0,
                    rerun::components::MarkerShape::Circle,
                )?;
                send_series(rec, &path, &bound)?;
            }
        }
        // the final-error distributions (closed loop)
        for s in &series {
            let of_series: Vec<&ClosedLoopCell> = cells
                .iter()
                .filter_map(|c| match c {
                    CellSummary::ClosedLoop(c) if in_series(s, &c.key) => Some(c),
                    _ => None,
                })
                .collect();
            let n = of_series.len();
            for (i, c) in of_series.iter().enumerate() {
                let h = &c.final_error_histogram;
                let group = h.bin_mm / (n as f64 + 1.0);
                let abscissa: Vec<f64> = (0..h.counts.len())
                    .map(|b| b as f64 * h.bin_mm + (i as f64 + 1.0) * group)
                    .collect();
                let total = c.trials.max(1) as f64;
                let percent: Vec<f64> = h.counts.iter().map(|&k| 100.0 * k as f64 / total).collect();
                rec.log_static(
                    format!("hist/{}/{}/{}", tab.entity, s.entity(), noise_leaf(c.key.noise_px)),
                    &rerun::BarChart::new(percent)
                        .with_abscissa(abscissa)
                        .with_widths(vec![group as f32; h.counts.len()])
                        .with_color(noise_color(i, n)),
                )?;
            }
        }
    }
    let json = serde_json::to_string_pretty(&sweep.spec).unwrap_or_default();
    log_markdown(
        rec,
        "meta/sweep",
        &format!(
            "# Sweep `{}`\n\n{}\n\nBase scenario: `{}`; {} trials ({} per cell).\n\n```json\n{json}\n```\n",
            summary.name, summary.description, summary.base, summary.trials, summary.trials_per_cell
        ),
    )?;
    log_markdown(rec, "meta/summary", &format!("# Cells\n\n```\n{table}```\n"))?;
    recording.finish()
}

fn cell_key(c: &CellSummary) -> &CellKey {
    match c {
        CellSummary::ClosedLoop(c) => &c.key,
        CellSummary::Pose(c) => &c.key,
    }
}
