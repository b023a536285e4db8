//! The recordings behind `docs/verdict.md`, one per claim, each opening on its figures:
//!
//! - `verdict_estimators.rrd` (claim 1): `posit-centroid`'s noise-free X bias against
//!   the noise (the bound on X at 1 px) along the off-axis angle, one line per distance;
//!   then, one tab per distance, every estimator's RMS errors ÷ the bound;
//! - `verdict_ekf.rrd` (claim 2): per noise level and path speed, heat maps over r × q of
//!   the RMS translation and rotation errors and the rotation's lag, the paper's cell
//!   (r = 1000, q = 0.01) outlined, and the same against q/r as curves, one per r (they
//!   coincide: only q/r matters), with the single-frame estimators and the bound as
//!   lines and the paper's cell as a large point;
//! - `verdict_servo.rrd` (claim 3): the loop's success rate, steps, final error,
//!   jitter and estimation error against pixel noise, one line per estimator, and the
//!   settled experiment's errors.
//!
//! Each has a tab with the claim's generated text and tables. Plots run along sequence
//! timelines that stand for their x axis: `off_axis_deg`, `log10_q_over_r`, `noise_mpx`
//! (σ in millipixels, as the sweep's recordings).

use super::blueprint::{Blueprint, ContainerLike, Grid, Legend, Spatial2DView, Tabs, TextDocumentView, TimeSeriesView};
use super::sweep::{noise_mpx, NOISE_TIMELINE, TRUTH_IN_LOOP_COLOR};
use super::{log_markdown, method_color, RecordError, Recording, Sink, TRUTH_COLOR};
use crate::estimate::Method;
use crate::sim::pbvs::PoseSource;
use crate::study::findings::{PAPER_Q, PAPER_R};
use crate::study::Verdict;
use rerun::components::MarkerShape;
use rerun::RecordingStream;
use std::path::{Path, PathBuf};

/// The x axis of claim 1's plots: the off-axis angle in degrees.
pub const OFF_AXIS_TIMELINE: &str = "off_axis_deg";

/// The x axis of claim 2's curves: log₁₀(q/r).
pub const RATIO_TIMELINE: &str = "log10_q_over_r";

/// The file names of the three recordings in an output folder.
pub const FILES: [&str; 3] = ["verdict_estimators.rrd", "verdict_ekf.rrd", "verdict_servo.rrd"];

fn style(
    rec: &RecordingStream,
    path: &str,
    name: &str,
    color: [u8; 3],
    marker: MarkerShape,
    size: f32,
) -> Result<(), RecordError> {
    let color = rerun::Color::from_rgb(color[0], color[1], color[2]);
    rec.log_static(
        path,
        &[
            &rerun::SeriesLines::new()
                .with_names([name])
                .with_colors([color])
                .with_widths([2.0f32]) as &dyn rerun::AsComponents,
            &rerun::SeriesPoints::new()
                .with_names([name])
                .with_colors([color])
                .with_markers([marker])
                .with_marker_sizes([size]),
        ],
    )?;
    Ok(())
}

/// A series' points: the x axis' sequence value and the value, if any.
type Series = Vec<(i64, Option<f64>)>;

/// Send a series along `timeline`, skipping missing and non-finite values (also the
/// sweep's recording's).
pub(super) fn send(
    rec: &RecordingStream,
    path: &str,
    timeline: &'static str,
    points: &[(i64, Option<f64>)],
) -> Result<(), RecordError> {
    let (x, y): (Vec<i64>, Vec<f64>) = points
        .iter()
        .filter_map(|&(x, v)| v.filter(|v| v.is_finite()).map(|v| (x, v)))
        .unzip();
    if x.is_empty() {
        return Ok(());
    }
    rec.send_columns(
        path,
        [rerun::TimeColumn::new_sequence(timeline, x)],
        rerun::Scalars::new(y)
            .columns_of_unit_batches()
            .map_err(rerun::RecordingStreamError::from)?,
    )?;
    Ok(())
}

/// A name as one part of an entity path.
fn part(name: &str) -> String {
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

/// A colour from cool to warm for item `i` of `n` (distances, r values): viridis from
/// a fifth of its range, whose darkest purple is hard to see on the viewer's black.
fn ramp(i: usize, n: usize) -> [u8; 3] {
    let t = if n > 1 { i as f64 / (n - 1) as f64 } else { 0.0 };
    viridis(0.2 + 0.8 * t)
}

/// An approximation of the viridis colour map (perceptually uniform, readable by
/// colour-blind readers): five stops, linearly interpolated; `t` in [0, 1].
pub fn viridis(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let x = t * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    std::array::from_fn(|c| (STOPS[i][c] + f * (STOPS[i + 1][c] - STOPS[i][c])).round() as u8)
}

/// The colour of a study's estimator or loop by its name.
fn estimator_color(name: &str) -> [u8; 3] {
    let shade = |c: [u8; 3], t: f64| c.map(|x| (x as f64 * (1.0 - t)).round() as u8);
    let light = |c: [u8; 3], t: f64| c.map(|x| (x as f64 + (255.0 - x as f64) * t).round() as u8);
    match name {
        "truth" => TRUTH_IN_LOOP_COLOR,
        "pos" => shade(method_color(Method::Posit), 0.45),
        "pos-centroid" => shade(method_color(Method::PositCentroid), 0.45),
        "ekf-u" => light(method_color(Method::Ekf), 0.5),
        other => match other.parse::<Method>() {
            Ok(m) => method_color(m),
            Err(_) => TRUTH_COLOR,
        },
    }
}

fn text_tab(title: &str, origin: &str) -> ContainerLike {
    TextDocumentView::new(title).with_origin(origin).into()
}

/// Claim 1's recording.
pub fn record_estimators(v: &Verdict, text: &str, sink: &Sink, identity: &str) -> Result<Option<PathBuf>, RecordError> {
    let study = &v.estimators;
    let mut distances: Vec<f64> = study.sweep.bounds.iter().map(|b| b.distance_m).collect();
    distances.dedup();
    let noise = v.config.estimators.noise_px.iter().copied().fold(0.0, f64::max);
    let mut tabs: Vec<ContainerLike> = vec![Grid::new([
        TimeSeriesView::new(
            "posit-centroid: noise-free X bias ÷ the bound on X at 1 px, vs the off-axis angle (°); 1 = the noise",
        )
        .with_origin("/centroid/ratio")
        .with_legend(Legend::LeftTop)
        .into(),
        TimeSeriesView::new("posit-centroid: noise-free X bias (mm), vs the off-axis angle (°)")
            .with_origin("/centroid/bias_mm")
            .with_legend(Legend::LeftTop)
            .into(),
    ])
    .with_grid_columns(2)
    .with_name("Centroid bias against the noise")
    .into()];
    let plots = [
        ("x", "RMS X error ÷ bound"),
        ("y", "RMS Y error ÷ bound"),
        ("translation", "RMS translation error ÷ bound"),
        ("rotation", "RMS rotation error ÷ bound"),
    ];
    for (di, d) in distances.iter().enumerate() {
        let views: Vec<ContainerLike> = plots
            .iter()
            .map(|(entity, title)| {
                TimeSeriesView::new(format!("{title} at {noise} px, {d} m, vs the off-axis angle (°)"))
                    .with_origin(format!("/ratios/d{di}/{entity}"))
                    .with_legend(Legend::LeftTop)
                    .into()
            })
            .collect();
        tabs.push(Grid::new(views).with_grid_columns(2).with_name(format!("{d} m")).into());
    }
    tabs.push(text_tab("Claim 1: what was measured", "/meta/verdict"));
    let blueprint = Blueprint::new(Tabs::new(tabs)).on_timeline(OFF_AXIS_TIMELINE);
    let recording = Recording::open_identified("verdict_estimators", identity, sink, blueprint)?;
    let rec = &recording.rec;
    let deg = |a: f64| a.round() as i64;
    // the centroid's bias against the noise
    for (di, &d) in distances.iter().enumerate() {
        let color = ramp(di, distances.len());
        let name = format!("{d} m");
        let bounds: Vec<_> = study.sweep.bounds.iter().filter(|b| b.distance_m == d).collect();
        let ratio: Vec<(i64, Option<f64>)> = bounds
            .iter()
            .map(|b| {
                let bias = study
                    .sweep
                    .row("posit-centroid", 0.0, d, b.off_axis_deg)
                    .and_then(|r| r.bias)
                    .map(|x| x[0]);
                (deg(b.off_axis_deg), bias.map(|x| x.abs() / b.rms_1px[0]))
            })
            .collect();
        let bias: Vec<(i64, Option<f64>)> = bounds
            .iter()
            .map(|b| {
                let bias = study
                    .sweep
                    .row("posit-centroid", 0.0, d, b.off_axis_deg)
                    .and_then(|r| r.bias)
                    .map(|x| x[0]);
                (deg(b.off_axis_deg), bias)
            })
            .collect();
        for (path, points) in [
            (format!("centroid/ratio/d{di}"), ratio),
            (format!("centroid/bias_mm/d{di}"), bias),
        ] {
            style(rec, &path, &name, color, MarkerShape::Circle, 4.0)?;
            send(rec, &path, OFF_AXIS_TIMELINE, &points)?;
        }
    }
    let angles: Vec<i64> = {
        let mut a: Vec<i64> = study.sweep.bounds.iter().map(|b| deg(b.off_axis_deg)).collect();
        a.sort_unstable();
        a.dedup();
        a
    };
    style(
        rec,
        "centroid/ratio/noise",
        "1 px of noise",
        TRUTH_COLOR,
        MarkerShape::Circle,
        1.0,
    )?;
    send(
        rec,
        "centroid/ratio/noise",
        OFF_AXIS_TIMELINE,
        &angles.iter().map(|&a| (a, Some(1.0))).collect::<Vec<_>>(),
    )?;
    // every estimator against the bound
    for (di, &d) in distances.iter().enumerate() {
        for e in &study.estimators {
            let cells: Vec<_> = study
                .sweep
                .rows
                .iter()
                .filter(|r| r.estimator == e.name && r.noise_px == noise && r.distance_m == d)
                .collect();
            let component = |i: usize| -> Vec<(i64, Option<f64>)> {
                cells
                    .iter()
                    .map(|c| {
                        let b = study.sweep.bound(d, c.off_axis_deg);
                        let value = match (c.rms, b) {
                            (Some(rms), Some(b)) => Some(rms[i] / (noise * b.rms_1px[i])),
                            _ => None,
                        };
                        (deg(c.off_axis_deg), value)
                    })
                    .collect()
            };
            let series: [(&str, Series); 4] = [
                (
                    "translation",
                    cells
                        .iter()
                        .map(|c| (deg(c.off_axis_deg), c.translation_ratio))
                        .collect(),
                ),
                (
                    "rotation",
                    cells.iter().map(|c| (deg(c.off_axis_deg), c.rotation_ratio)).collect(),
                ),
                ("x", component(0)),
                ("y", component(1)),
            ];
            for (entity, points) in series {
                let path = format!("ratios/d{di}/{entity}/{}", part(e.name));
                style(rec, &path, e.name, estimator_color(e.name), MarkerShape::Circle, 4.0)?;
                send(rec, &path, OFF_AXIS_TIMELINE, &points)?;
            }
        }
        for (entity, _) in plots {
            let path = format!("ratios/d{di}/{entity}/bound");
            style(rec, &path, "the bound", TRUTH_COLOR, MarkerShape::Circle, 1.0)?;
            send(
                rec,
                &path,
                OFF_AXIS_TIMELINE,
                &angles.iter().map(|&a| (a, Some(1.0))).collect::<Vec<_>>(),
            )?;
        }
    }
    log_markdown(rec, "meta/verdict", text)?;
    recording.finish()
}

/// The heat map of one metric over r × q: an image of cells coloured on a log scale,
/// each labelled with its value, the paper's cell outlined, the axes labelled.
struct HeatMap<'a> {
    rs: &'a [f64],
    qs: &'a [f64],
    values: Vec<Vec<Option<f64>>>,
    digits: usize,
}

/// A heat map's cell in pixels of its image (the view scales it; the labels are drawn
/// on top at the viewer's font size).
const CELL: [u32; 2] = [24, 12];
/// Room for the axis labels left of and above the cells (image pixels).
const AXIS_MARGIN: f64 = 18.0;

fn decade_label(x: f64) -> String {
    let l = x.log10();
    if (l - l.round()).abs() < 1e-9 {
        format!("1e{}", l.round() as i64)
    } else {
        format!("{x}")
    }
}

impl HeatMap<'_> {
    fn size(&self) -> [u32; 2] {
        [CELL[0] * self.qs.len() as u32, CELL[1] * self.rs.len() as u32]
    }

    fn log(&self, rec: &RecordingStream, path: &str) -> Result<(), RecordError> {
        let [w, h] = self.size();
        let finite: Vec<f64> = self
            .values
            .iter()
            .flatten()
            .flatten()
            .copied()
            .filter(|v| v.is_finite() && *v > 0.0)
            .collect();
        let (lo, hi) = finite
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
        let scale = |v: f64| {
            if hi > lo {
                (v.ln() - lo.ln()) / (hi.ln() - lo.ln())
            } else {
                0.5
            }
        };
        let mut bytes = vec![40u8; (w * h * 3) as usize];
        let mut centres = Vec::new();
        let mut labels = Vec::new();
        for (ri, row) in self.values.iter().enumerate() {
            for (qi, v) in row.iter().enumerate() {
                let color = match v {
                    Some(v) if v.is_finite() && *v > 0.0 => viridis(scale(*v)),
                    _ => [40, 40, 40],
                };
                for y in 0..CELL[1] {
                    for x in 0..CELL[0] {
                        // one dark pixel between cells
                        let edge = x == 0 || y == 0;
                        let px = (qi as u32 * CELL[0] + x) as usize;
                        let py = (ri as u32 * CELL[1] + y) as usize;
                        let o = (py * w as usize + px) * 3;
                        let c = if edge { [20, 20, 20] } else { color };
                        bytes[o..o + 3].copy_from_slice(&c);
                    }
                }
                centres.push([
                    ((qi as f64 + 0.5) * CELL[0] as f64) as f32,
                    ((ri as f64 + 0.5) * CELL[1] as f64) as f32,
                ]);
                labels.push(match v {
                    Some(v) if v.is_finite() => format!("{v:.prec$}", prec = self.digits),
                    _ => "—".into(),
                });
            }
        }
        rec.log_static(
            format!("{path}/image"),
            &rerun::Image::from_rgb24(bytes, [w, h]).with_draw_order(0.0),
        )?;
        rec.log_static(
            format!("{path}/values"),
            &rerun::Points2D::new(centres)
                .with_radii([0.1f32])
                .with_colors([rerun::Color::from_rgb(255, 255, 255)])
                .with_labels(labels)
                .with_show_labels(true)
                .with_draw_order(10.0),
        )?;
        // the axes: r down the left side, q along the top
        let mut axis_points = Vec::new();
        let mut axis_labels = Vec::new();
        for (ri, r) in self.rs.iter().enumerate() {
            axis_points.push([(-AXIS_MARGIN / 2.0) as f32, ((ri as f64 + 0.5) * CELL[1] as f64) as f32]);
            axis_labels.push(format!("r = {}", decade_label(*r)));
        }
        for (qi, q) in self.qs.iter().enumerate() {
            axis_points.push([((qi as f64 + 0.5) * CELL[0] as f64) as f32, (-AXIS_MARGIN / 3.0) as f32]);
            axis_labels.push(format!("q = {}", decade_label(*q)));
        }
        rec.log_static(
            format!("{path}/axes"),
            &rerun::Points2D::new(axis_points)
                .with_radii([0.1f32])
                .with_colors([rerun::Color::from_rgb(200, 200, 200)])
                .with_labels(axis_labels)
                .with_show_labels(true)
                .with_draw_order(10.0),
        )?;
        // the paper's cell
        if let (Some(ri), Some(qi)) = (
            self.rs.iter().position(|&r| r == PAPER_R),
            self.qs.iter().position(|&q| q == PAPER_Q),
        ) {
            rec.log_static(
                format!("{path}/paper"),
                &rerun::Boxes2D::from_mins_and_sizes(
                    [((qi as u32 * CELL[0]) as f32 + 0.5, (ri as u32 * CELL[1]) as f32 + 0.5)],
                    [(CELL[0] as f32 - 1.0, CELL[1] as f32 - 1.0)],
                )
                .with_colors([rerun::Color::from_rgb(255, 60, 60)])
                .with_radii([0.4f32])
                .with_draw_order(20.0),
            )?;
        }
        Ok(())
    }
}

/// Claim 2's recording.
pub fn record_ekf(v: &Verdict, text: &str, sink: &Sink, identity: &str) -> Result<Option<PathBuf>, RecordError> {
    let k = &v.ekf;
    let (rs, qs) = (&v.config.ekf.r, &v.config.ekf.q);
    let conditions: Vec<(f64, f64)> = k.bounds.iter().map(|b| (b.noise_px, b.speed)).collect();
    // the paper's own condition first: the tab the file opens on
    let mut order: Vec<usize> = (0..conditions.len()).collect();
    order.sort_by_key(|&i| !(conditions[i].0 == 1.0 && conditions[i].1 == 1.0));
    let heat_maps: [(&str, &str, usize); 3] = [
        ("rms_translation", "RMS translation error (mm)", 2),
        ("rms_rotation", "RMS rotation error (°)", 2),
        ("lag_rotation", "lag of the rotation behind the path (ms)", 0),
    ];
    let curves: [(&str, &str); 3] = [
        (
            "rms_translation",
            "RMS translation error (mm) vs log10(q/r), one curve per r; POSIT, EPnP+GN, the bound as lines",
        ),
        ("rms_rotation", "RMS rotation error (°) vs log10(q/r), one curve per r"),
        (
            "lag_rotation",
            "lag of the rotation (ms) vs log10(q/r), one curve per r",
        ),
    ];
    let probe = HeatMap {
        rs,
        qs,
        values: Vec::new(),
        digits: 0,
    };
    let [w, h] = probe.size();
    let mut tabs: Vec<ContainerLike> = Vec::new();
    for &c in &order {
        let (n, s) = conditions[c];
        let mut views: Vec<ContainerLike> = heat_maps
            .iter()
            .map(|(entity, title, _)| {
                Spatial2DView::new(format!("{title} over r (px²) × q; the paper's cell in red"))
                    .with_origin(format!("/heat/c{c}/{entity}"))
                    .with_visual_bounds(
                        [-AXIS_MARGIN * 1.3, -AXIS_MARGIN * 0.6],
                        [w as f64 + 2.0, h as f64 + 2.0],
                    )
                    .into()
            })
            .collect();
        // zoomed on the useful part: up to a few times POSIT's error, the paper's lag
        let posit = k.reference("posit", n, s);
        let paper_lag = k
            .cell(PAPER_R, PAPER_Q, n, s)
            .and_then(|cell| cell.errors.lag_rotation)
            .map_or(100.0, |l| 1e3 * l.lag_s);
        let top = |entity: &str| match entity {
            "rms_translation" => posit.map_or(10.0, |p| 3.5 * p.errors.rms_translation_mm),
            "rms_rotation" => posit.map_or(2.0, |p| 3.5 * p.errors.rms_rotation_deg),
            _ => (4.0 * paper_lag).max(20.0),
        };
        views.extend(curves.iter().map(|(entity, title)| -> ContainerLike {
            TimeSeriesView::new(*title)
                .with_origin(format!("/curves/c{c}/{entity}"))
                .with_legend(Legend::RightTop)
                .with_y_range(
                    if *entity == "lag_rotation" {
                        -0.05 * top(entity)
                    } else {
                        0.0
                    },
                    top(entity),
                )
                .into()
        }));
        tabs.push(
            Grid::new(views)
                .with_grid_columns(3)
                .with_name(format!("σ = {n} px, speed × {s}"))
                .into(),
        );
    }
    tabs.push(text_tab("Claim 2: what was measured", "/meta/verdict"));
    let blueprint = Blueprint::new(Tabs::new(tabs)).on_timeline(RATIO_TIMELINE);
    let recording = Recording::open_identified("verdict_ekf", identity, sink, blueprint)?;
    let rec = &recording.rec;
    let exponent = |x: f64| x.log10().round() as i64;
    for (c, &(n, s)) in conditions.iter().enumerate() {
        let value = |cell: &crate::study::ekf_tuning::EkfCell, metric: &str| -> Option<f64> {
            match metric {
                "rms_translation" => Some(cell.errors.rms_translation_mm),
                "rms_rotation" => Some(cell.errors.rms_rotation_deg),
                _ => cell.errors.lag_rotation.map(|l| 1e3 * l.lag_s),
            }
        };
        for (entity, _, digits) in heat_maps {
            let values = rs
                .iter()
                .map(|&r| {
                    qs.iter()
                        .map(|&q| k.cell(r, q, n, s).and_then(|cell| value(cell, entity)))
                        .collect()
                })
                .collect();
            HeatMap { rs, qs, values, digits }.log(rec, &format!("heat/c{c}/{entity}"))?;
        }
        // the curves: one per r along q/r
        let ratios: Vec<i64> = {
            let mut v: Vec<i64> = rs
                .iter()
                .flat_map(|&r| qs.iter().map(move |&q| exponent(q / r)))
                .collect();
            v.sort_unstable();
            v.dedup();
            v
        };
        for (entity, _) in curves {
            for (ri, &r) in rs.iter().enumerate() {
                let path = format!("curves/c{c}/{entity}/r_{}", part(&decade_label(r)));
                style(
                    rec,
                    &path,
                    &format!("EKF, r = {}", decade_label(r)),
                    ramp(ri, rs.len()),
                    MarkerShape::Circle,
                    3.0,
                )?;
                let points: Vec<(i64, Option<f64>)> = qs
                    .iter()
                    .map(|&q| (exponent(q / r), k.cell(r, q, n, s).and_then(|cell| value(cell, entity))))
                    .collect();
                send(rec, &path, RATIO_TIMELINE, &points)?;
            }
            let flat = |v: Option<f64>| ratios.iter().map(|&x| (x, v)).collect::<Vec<_>>();
            for name in ["posit", "epnp-gn"] {
                let reference = k.reference(name, n, s).and_then(|r| match entity {
                    "rms_translation" => Some(r.errors.rms_translation_mm),
                    "rms_rotation" => Some(r.errors.rms_rotation_deg),
                    _ => r.errors.lag_rotation.map(|l| 1e3 * l.lag_s),
                });
                let path = format!("curves/c{c}/{entity}/{}", part(name));
                style(rec, &path, name, estimator_color(name), MarkerShape::Circle, 1.0)?;
                send(rec, &path, RATIO_TIMELINE, &flat(reference))?;
            }
            if entity != "lag_rotation" {
                let bound = k.bound(n, s).map(|b| {
                    if entity == "rms_translation" {
                        b.translation_mm
                    } else {
                        b.rotation_deg
                    }
                });
                let path = format!("curves/c{c}/{entity}/bound");
                style(
                    rec,
                    &path,
                    "single-frame Cramér–Rao bound",
                    TRUTH_COLOR,
                    MarkerShape::Circle,
                    1.0,
                )?;
                send(rec, &path, RATIO_TIMELINE, &flat(bound))?;
            }
            let path = format!("curves/c{c}/{entity}/paper");
            style(
                rec,
                &path,
                &format!("paper: r = {PAPER_R}, q = {PAPER_Q}"),
                [255, 60, 60],
                MarkerShape::Diamond,
                9.0,
            )?;
            let paper = k.cell(PAPER_R, PAPER_Q, n, s).and_then(|cell| value(cell, entity));
            send(rec, &path, RATIO_TIMELINE, &[(exponent(PAPER_Q / PAPER_R), paper)])?;
        }
    }
    log_markdown(rec, "meta/verdict", text)?;
    recording.finish()
}

/// Claim 3's recording.
pub fn record_servo(v: &Verdict, text: &str, sink: &Sink, identity: &str) -> Result<Option<PathBuf>, RecordError> {
    let s = &v.servo;
    let stop_plots: [(&str, &str); 6] = [
        ("success", "success rate (%)"),
        ("steps", "steps to converge (median of the converged)"),
        ("final_mm", "true flange error at the stop (mm, median)"),
        ("jitter", "joint-rate jitter over the last steps (°/s, median)"),
        (
            "estimation_deg",
            "RMS rotation estimation error in the loop (°, median)",
        ),
        (
            "estimation_mm",
            "RMS translation estimation error in the loop (mm, median)",
        ),
    ];
    let mut frames: Vec<usize> = s.settle.iter().map(|c| c.desired_frames).collect();
    frames.sort_unstable();
    frames.dedup();
    let settle_plots: Vec<(String, String)> = frames
        .iter()
        .map(|k| {
            (
                format!("error_mm_k{k}"),
                format!("settled true flange error (mm, median), {k} desired image(s)"),
            )
        })
        .chain(frames.iter().map(|k| {
            (
                format!("error_deg_k{k}"),
                format!("settled true flange error (°, median), {k} desired image(s)"),
            )
        }))
        .chain(std::iter::once((
            "jitter".to_string(),
            format!(
                "settled joint-rate jitter (°/s, median), {} desired image(s)",
                frames.first().copied().unwrap_or(1)
            ),
        )))
        .collect();
    let views = |prefix: &str, plots: &[(String, String)]| -> Vec<ContainerLike> {
        plots
            .iter()
            .map(|(entity, title)| {
                TimeSeriesView::new(format!("{title} vs σ (millipixels)"))
                    .with_origin(format!("/{prefix}/{entity}"))
                    .with_legend(Legend::LeftTop)
                    .into()
            })
            .collect()
    };
    let stop_owned: Vec<(String, String)> = stop_plots.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect();
    let tabs: Vec<ContainerLike> = vec![
        Grid::new(views("stop", &stop_owned))
            .with_grid_columns(3)
            .with_name("To the stop")
            .into(),
        Grid::new(views("settled", &settle_plots))
            .with_grid_columns(3)
            .with_name("Settled, without the stop")
            .into(),
        text_tab("Claim 3: what was measured", "/meta/verdict"),
    ];
    let blueprint = Blueprint::new(Tabs::new(tabs)).on_timeline(NOISE_TIMELINE);
    let recording = Recording::open_identified("verdict_servo", identity, sink, blueprint)?;
    let rec = &recording.rec;
    for variant in &s.variants {
        let name = variant.name;
        let color = estimator_color(name);
        let marker = if variant.source == PoseSource::Truth {
            MarkerShape::Square
        } else {
            MarkerShape::Circle
        };
        let cells: Vec<_> = s.stop.iter().filter(|c| c.variant == name).collect();
        for (entity, _) in stop_plots {
            let path = format!("stop/{entity}/{}", part(name));
            style(rec, &path, name, color, marker, 4.0)?;
            let points: Vec<(i64, Option<f64>)> = cells
                .iter()
                .map(|c| {
                    let v = match entity {
                        "success" => Some(100.0 * c.success_rate),
                        "steps" => c.steps_median,
                        "final_mm" => c.final_error_mm_median,
                        "jitter" => c.jitter_deg_s_median,
                        "estimation_deg" => c.estimation_error_deg_median,
                        _ => c.estimation_error_mm_median,
                    };
                    (noise_mpx(c.noise_px), v)
                })
                .collect();
            send(rec, &path, NOISE_TIMELINE, &points)?;
        }
        for (entity, _) in &settle_plots {
            let path = format!("settled/{entity}/{}", part(name));
            style(rec, &path, name, color, marker, 4.0)?;
            let points: Vec<(i64, Option<f64>)> = s
                .settle
                .iter()
                .filter(|c| c.variant == name)
                .filter_map(|c| {
                    let v = if entity == "jitter" {
                        (c.desired_frames == frames.first().copied().unwrap_or(1)).then_some(c.jitter_deg_s_median)?
                    } else if entity == &format!("error_mm_k{}", c.desired_frames) {
                        c.error_mm_median
                    } else if entity == &format!("error_deg_k{}", c.desired_frames) {
                        c.error_deg_median
                    } else {
                        return None;
                    };
                    Some((noise_mpx(c.noise_px), v))
                })
                .collect();
            send(rec, &path, NOISE_TIMELINE, &points)?;
        }
    }
    log_markdown(rec, "meta/verdict", text)?;
    recording.finish()
}

/// Write the three recordings into `dir`; `texts` are the claims' Markdown (tables and
/// findings), `identity` what the recordings were made from (their fixed ids).
pub fn record_all(v: &Verdict, texts: [&str; 3], dir: &Path, identity: &str) -> Result<Vec<PathBuf>, RecordError> {
    let sink = |name: &str| Sink::Save(dir.join(name));
    let written = [
        record_estimators(v, texts[0], &sink(FILES[0]), identity)?,
        record_ekf(v, texts[1], &sink(FILES[1]), identity)?,
        record_servo(v, texts[2], &sink(FILES[2]), identity)?,
    ];
    Ok(written.into_iter().flatten().collect())
}
