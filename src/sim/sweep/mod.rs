//! Monte-Carlo sweeps: one experiment repeated over a full grid of estimators, control
//! laws, pixel noise and outliers, each grid cell over the same seeded random starts (the
//! closed PBVS loop) or random poses (the estimators alone), summarised against the
//! Cramér–Rao bound ([`crate::crlb`]).
//!
//! - [`spec`]: the sweep file format and its validation.
//! - [`closed_loop`]: one closed-loop trial (the PBVS loop of [`crate::sim::pbvs`] with an
//!   observer that keeps a few running sums, nothing per step) and a cell's summary.
//! - [`pose`]: one pose-estimation trial and a cell's summary.
//! - [`stats`]: quantiles in bounded memory, and their intervals.
//! - [`compare`]: the paired comparisons of `summary.json`, from `trials.csv` read back.
//!
//! **Determinism and common random numbers.** Trial `i` (its row in `trials.csv`) is a
//! pure function of the sweep and `i`: its seed is [`trial_seed`] of its [`DrawKey`] (the
//! start or pose index, the noise level, the outlier fraction, the model-error case —
//! never the estimator or the law), its random start or pose comes from the sweep's seed
//! and the start's (pose's) index alone. So every cell sees the same starts, and trials
//! that differ only in estimator or law see the same random draws: they are paired.
//! Trials run on all cores through rayon, in blocks; each block's rows are handed on and
//! folded into the cell summaries in trial order, so the outputs are the same, byte for
//! byte, whatever the number of threads. Memory does not grow with the number of trials:
//! rows are streamed and the summaries keep counts ([`stats`]).

pub mod closed_loop;
pub mod compare;
pub mod pose;
pub mod spec;
pub mod stats;

pub use spec::{PosesSpec, StartsSpec, SweepExperiment, SweepSpec};

use super::pbvs::{self, PbvsSetup, PoseSource};
use crate::crlb::visible_pose_bound;
use crate::estimate::Method;
use crate::geometry::Pose;
use crate::scenario::{nearest_name, Scenario, ScenarioError, MAX_PIXELS, MAX_STEPS};
use rayon::prelude::*;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Trials handed on (to the CSV, the summaries, the progress bar) at a time.
pub const BLOCK: usize = 1024;

/// SplitMix64's output function (Steele, Lea & Flood, *Fast splittable pseudorandom
/// number generators*, OOPSLA 2014): a bijective mix of 64 bits.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The streams a sweep draws from, each keyed by an index.
#[derive(Debug, Clone, Copy)]
enum Stream {
    Trial = 1,
    Start = 2,
    Pose = 3,
}

fn stream_seed(seed: u64, stream: Stream, index: u64) -> u64 {
    splitmix64(seed ^ splitmix64(index ^ ((stream as u64) << 56)))
}

/// What a trial's random draws depend on, and all they depend on (see [`trial_seed`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrawKey {
    /// The random start (closed loop) or pose (pose estimation) index.
    pub replicate: u64,
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// Fraction of outliers.
    pub outlier_fraction: f64,
    /// The model-error case (an index into the sweep's list of cases; 0, the only case,
    /// until sweeps take model errors).
    pub model_error_case: u64,
    /// A pose-estimation sweep's distance (m) and off-axis angle (degrees): grid axes that
    /// change the scene, not the method.
    pub pose_cell: Option<(f64, f64)>,
}

/// A number's bits as a seed word, with −0 read as +0 (the two compare equal).
fn seed_word(x: f64) -> u64 {
    (x + 0.0).to_bits()
}

/// The seed of a trial of a sweep seeded `seed`: the scenario seed its run uses, which
/// draws its pixel noise, its outliers and its desired image (the random start, or pose,
/// comes from its own stream keyed by the replicate alone, [`closed_loop::draw_start`],
/// [`pose::random_pose`]).
///
/// **Common random numbers.** The seed is a function of the sweep's seed and the
/// [`DrawKey`] alone — the replicate, the noise level, the outlier fraction, the
/// model-error case (and a pose sweep's distance and angle) — never of the estimator or
/// the law. So trials that differ only in estimator or law see the same draws: the same
/// start, the same desired image, the same noise on the first frame (and on every frame
/// while the features in view are the same), and their outcomes are paired
/// ([`compare`]). This is the one place that guarantees it; `tests/sweep.rs` checks the
/// first frame's image points across estimators and laws.
pub fn trial_seed(seed: u64, key: &DrawKey) -> u64 {
    let (distance, angle) = key.pose_cell.unwrap_or((0.0, 0.0));
    let words = [
        key.replicate,
        seed_word(key.noise_px),
        seed_word(key.outlier_fraction),
        key.model_error_case,
        u64::from(key.pose_cell.is_some()),
        seed_word(distance),
        seed_word(angle),
    ];
    words
        .iter()
        .fold(stream_seed(seed, Stream::Trial, 0), |h, &w| splitmix64(h ^ w))
}

/// One cell of the grid.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellKey {
    /// What estimates the pose (`estimator` in the files: `truth` or a method's name).
    #[serde(rename = "estimator", serialize_with = "serialize_source")]
    pub source: PoseSource,
    /// The control law's name (closed loop).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub law: Option<String>,
    /// Gaussian pixel noise σ (px).
    pub noise_px: f64,
    /// Fraction of outliers.
    pub outlier_fraction: f64,
    /// Distance of the target (m; pose estimation).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_m: Option<f64>,
    /// Off-axis angle of the target (degrees; pose estimation).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub off_axis_deg: Option<f64>,
}

fn serialize_source<S: serde::Serializer>(s: &PoseSource, ser: S) -> Result<S::Ok, S::Error> {
    ser.serialize_str(s.name())
}

/// The closed-loop part of a validated sweep.
#[derive(Debug, Clone)]
pub struct ClosedLoopGrid {
    /// One experiment per law, in the file's order: `(name, setup)`.
    pub laws: Vec<(String, PbvsSetup)>,
    /// The spread of the random starts (degrees per joint).
    pub spread_deg: f64,
    /// Random starts per cell.
    pub starts: usize,
    /// The step limit of every trial.
    pub max_steps: usize,
}

/// The pose-estimation part of a validated sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseGrid {
    /// Random poses per cell.
    pub poses: usize,
    /// Distances (m).
    pub distance_m: Vec<f64>,
    /// Off-axis angles (degrees).
    pub off_axis_deg: Vec<f64>,
    /// The largest rotation from facing the camera (degrees).
    pub rotation_spread_deg: f64,
}

/// What the grid repeats.
#[derive(Debug, Clone)]
pub enum SweepGrid {
    /// The closed loop.
    ClosedLoop(ClosedLoopGrid),
    /// The estimators alone.
    PoseEstimation(PoseGrid),
}

/// A validated sweep: the file, its base scenario and the grid, ready to run.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The file as written.
    pub spec: SweepSpec,
    /// The sweep file (as named in errors).
    pub file: String,
    /// The base scenario's path.
    pub base_path: PathBuf,
    /// The base scenario.
    pub base: Scenario,
    /// The pose sources, in the file's order.
    pub sources: Vec<PoseSource>,
    /// Noise levels (px).
    pub noise_px: Vec<f64>,
    /// Outlier fractions.
    pub outlier_fraction: Vec<f64>,
    /// The sweep's seed.
    pub seed: u64,
    /// The grid.
    pub grid: SweepGrid,
    /// The cells, in trial order.
    pub cells: Vec<CellKey>,
}

fn field_err(file: &str, field: impl Into<String>, message: impl Into<String>) -> ScenarioError {
    ScenarioError {
        file: file.to_string(),
        field: field.into(),
        message: message.into(),
    }
}

/// The names a sweep's `estimators` accepts: `truth` and every [`Method`].
pub fn source_names() -> Vec<&'static str> {
    std::iter::once("truth")
        .chain(Method::ALL.iter().map(|m| m.as_str()))
        .collect()
}

fn parse_source(name: &str, field: &str, file: &str) -> Result<PoseSource, ScenarioError> {
    if name == "truth" {
        return Ok(PoseSource::Truth);
    }
    name.parse::<Method>().map(PoseSource::Estimator).map_err(|e| {
        let names = source_names();
        let hint = match nearest_name(name, names.iter().copied()) {
            Some(best) => format!("; did you mean `{best}`?"),
            None => String::new(),
        };
        field_err(file, field, format!("{e} (or `truth`){hint}"))
    })
}

fn check_list(
    values: &[f64],
    field: &str,
    file: &str,
    ok: impl Fn(f64) -> bool,
    expected: &str,
) -> Result<(), ScenarioError> {
    if values.is_empty() || values.len() > MAX_LIST_LEN {
        return Err(field_err(
            file,
            field,
            format!("expected 1 to {MAX_LIST_LEN} values, got {}", values.len()),
        ));
    }
    for (i, &v) in values.iter().enumerate() {
        if !ok(v) {
            return Err(field_err(
                file,
                format!("{field}[{i}]"),
                format!("expected {expected}, got {v}"),
            ));
        }
        if values[..i].contains(&v) {
            return Err(field_err(file, format!("{field}[{i}]"), format!("{v} is listed twice")));
        }
    }
    Ok(())
}

const MAX_LIST_LEN: usize = spec::MAX_LIST;

impl Sweep {
    /// Read, parse and validate a sweep file and its base scenario.
    pub fn load(path: &Path) -> Result<Sweep, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| field_err(&file, "", format!("cannot read: {e}")))?;
        let spec = SweepSpec::from_json(&text, &file)?;
        let dir = path.parent().unwrap_or(Path::new(""));
        Sweep::from_spec(spec, &file, dir)
    }

    /// Validate a parsed sweep; `base_dir` is the folder its `base` is relative to.
    pub fn from_spec(spec: SweepSpec, file: &str, base_dir: &Path) -> Result<Sweep, ScenarioError> {
        let name = spec.name.trim();
        if name.is_empty()
            || spec.name.chars().count() > crate::scenario::MAX_NAME_CHARS
            || spec.name.chars().any(|c| c.is_control() || c == '/' || c == '\\')
            || name == "."
            || name == ".."
        {
            return Err(field_err(
                file,
                "name",
                format!(
                    "expected a non-empty name of at most {} characters without `/`, `\\` or control characters (it names the output folder), got {:?}",
                    crate::scenario::MAX_NAME_CHARS,
                    spec.name
                ),
            ));
        }
        if spec.base.trim().is_empty() {
            return Err(field_err(file, "base", "expected the path of a scenario file"));
        }
        let base_path = base_dir.join(&spec.base);
        if !base_path.is_file() {
            return Err(field_err(
                file,
                "base",
                format!(
                    "no scenario file at {} (the path is relative to the sweep file)",
                    base_path.display()
                ),
            ));
        }
        let base = Scenario::load(&base_path)?;

        // the pose sources
        if spec.estimators.is_empty() || spec.estimators.len() > MAX_LIST_LEN {
            return Err(field_err(
                file,
                "estimators",
                format!("expected 1 to {MAX_LIST_LEN} names, got {}", spec.estimators.len()),
            ));
        }
        let mut sources = Vec::new();
        for (i, name) in spec.estimators.iter().enumerate() {
            let field = format!("estimators[{i}]");
            let source = parse_source(name, &field, file)?;
            if sources.contains(&source) {
                return Err(field_err(file, field, format!("`{name}` is listed twice")));
            }
            if spec.experiment == SweepExperiment::PoseEstimation {
                match source {
                    PoseSource::Truth => {
                        return Err(field_err(
                            file,
                            field,
                            "`truth` is the true pose in the loop: it has no place in a pose-estimation sweep",
                        ))
                    }
                    PoseSource::Estimator(m) if m.is_stateful() => {
                        return Err(field_err(
                            file,
                            field,
                            format!("`{m}` tracks a sequence of frames; a pose-estimation sweep draws independent poses (sweep it in the closed loop, or run the base scenario)"),
                        ))
                    }
                    _ => {}
                }
            }
            sources.push(source);
        }

        // noise and outliers
        let noise_px = spec.noise_px.clone().unwrap_or_else(|| vec![base.noise.sigma]);
        check_list(
            &noise_px,
            "noise_px",
            file,
            |v| v.is_finite() && (0.0..=MAX_PIXELS).contains(&v),
            &format!("a non-negative number of pixels (at most {MAX_PIXELS})"),
        )?;
        let outlier_fraction = spec
            .outlier_fraction
            .clone()
            .unwrap_or_else(|| vec![base.noise.outlier_fraction]);
        check_list(
            &outlier_fraction,
            "outlier_fraction",
            file,
            |v| v.is_finite() && (0.0..=1.0).contains(&v),
            "a fraction from 0 to 1",
        )?;
        let seed = spec.seed.unwrap_or(base.seed);

        let grid = match spec.experiment {
            SweepExperiment::Pbvs => SweepGrid::ClosedLoop(closed_loop_grid(&spec, &base, file)?),
            SweepExperiment::PoseEstimation => SweepGrid::PoseEstimation(pose_grid(&spec, &base, file)?),
        };

        // the cells, in trial order
        let mut cells = Vec::new();
        for &source in &sources {
            match &grid {
                SweepGrid::ClosedLoop(g) => {
                    for (law, _) in &g.laws {
                        for &noise in &noise_px {
                            for &outliers in &outlier_fraction {
                                cells.push(CellKey {
                                    source,
                                    law: Some(law.clone()),
                                    noise_px: noise,
                                    outlier_fraction: outliers,
                                    distance_m: None,
                                    off_axis_deg: None,
                                });
                            }
                        }
                    }
                }
                SweepGrid::PoseEstimation(g) => {
                    for &noise in &noise_px {
                        for &outliers in &outlier_fraction {
                            for &d in &g.distance_m {
                                for &a in &g.off_axis_deg {
                                    cells.push(CellKey {
                                        source,
                                        law: None,
                                        noise_px: noise,
                                        outlier_fraction: outliers,
                                        distance_m: Some(d),
                                        off_axis_deg: Some(a),
                                    });
                                }
                            }
                        }
                    }
                }
            }
        }
        let sweep = Sweep {
            spec,
            file: file.to_string(),
            base_path,
            base,
            sources,
            noise_px,
            outlier_fraction,
            seed,
            grid,
            cells,
        };
        let trials = sweep.cells.len() as u64 * sweep.replicates() as u64;
        if trials > spec::MAX_TRIALS {
            return Err(field_err(
                file,
                "(top level)",
                format!(
                    "the grid holds {trials} trials, more than {}; split the sweep",
                    spec::MAX_TRIALS
                ),
            ));
        }
        // fail now, not in the middle of the run, when no start can be drawn
        if let SweepGrid::ClosedLoop(g) = &sweep.grid {
            closed_loop::draw_start(&sweep, g, 0).map_err(|m| field_err(file, "starts.random_spread_deg", m))?;
        }
        Ok(sweep)
    }

    /// Trials per cell: random starts or poses.
    pub fn replicates(&self) -> usize {
        match &self.grid {
            SweepGrid::ClosedLoop(g) => g.starts,
            SweepGrid::PoseEstimation(g) => g.poses,
        }
    }

    /// The number of trials.
    pub fn trials(&self) -> u64 {
        self.cells.len() as u64 * self.replicates() as u64
    }

    /// The experiment.
    pub fn experiment(&self) -> SweepExperiment {
        self.spec.experiment
    }

    /// The cell and the start (pose) index of trial `index`.
    pub fn locate(&self, index: u64) -> (usize, usize) {
        let r = self.replicates() as u64;
        ((index / r) as usize, (index % r) as usize)
    }

    /// What the random draws of trial `index` depend on ([`trial_seed`]).
    pub fn draw_key(&self, index: u64) -> DrawKey {
        let (cell, replicate) = self.locate(index);
        let key = &self.cells[cell];
        DrawKey {
            replicate: replicate as u64,
            noise_px: key.noise_px,
            outlier_fraction: key.outlier_fraction,
            model_error_case: 0,
            pose_cell: key.distance_m.zip(key.off_axis_deg),
        }
    }

    /// The seed of trial `index` ([`trial_seed`] of its [`DrawKey`]).
    pub fn seed_of(&self, index: u64) -> u64 {
        trial_seed(self.seed, &self.draw_key(index))
    }

    /// Run trial `index`.
    pub fn run_trial(&self, index: u64) -> Result<TrialRow, String> {
        let (cell, replicate) = self.locate(index);
        let seed = self.seed_of(index);
        let outcome = match &self.grid {
            SweepGrid::ClosedLoop(g) => {
                TrialOutcome::ClosedLoop(closed_loop::run_trial(self, g, cell, replicate, seed)?)
            }
            SweepGrid::PoseEstimation(g) => TrialOutcome::Pose(pose::run_trial(self, g, cell, replicate, seed)),
        };
        Ok(TrialRow {
            index,
            cell,
            replicate,
            seed,
            outcome,
        })
    }

    /// The scenario a closed-loop trial runs: the base with the trial's seed, noise,
    /// estimator, law, start and step limit. The first run `vservo run` makes of it is the
    /// trial's (for a `truth` trial the scenario keeps the base's first estimator, which
    /// runs second: a scenario needs one).
    pub fn trial_scenario(&self, index: u64) -> Result<Scenario, String> {
        let SweepGrid::ClosedLoop(g) = &self.grid else {
            return Err("only closed-loop trials are scenarios".into());
        };
        let (cell, replicate) = self.locate(index);
        let q_deg = closed_loop::draw_start(self, g, replicate)?;
        Ok(closed_loop::trial_scenario(
            self,
            &self.cells[cell],
            q_deg,
            self.seed_of(index),
            g.max_steps,
        ))
    }

    /// The header of `trials.csv`.
    pub fn csv_header(&self) -> &'static [&'static str] {
        match self.grid {
            SweepGrid::ClosedLoop(_) => closed_loop::CSV_HEADER,
            SweepGrid::PoseEstimation(_) => pose::CSV_HEADER,
        }
    }

    /// Write the header line of `trials.csv`.
    pub fn write_csv_header(&self, out: &mut dyn Write) -> std::io::Result<()> {
        writeln!(out, "{}", self.csv_header().join(","))
    }

    /// Write one trial's line of `trials.csv`.
    pub fn write_csv_row(&self, out: &mut dyn Write, row: &TrialRow) -> std::io::Result<()> {
        let cell = &self.cells[row.cell];
        let line = match &row.outcome {
            TrialOutcome::ClosedLoop(t) => t.csv_line(cell, row),
            TrialOutcome::Pose(t) => t.csv_line(cell, row),
        };
        writeln!(out, "{line}")
    }

    /// The Cramér–Rao bound for each noise level: at the true desired pose (closed loop,
    /// the first law's setup — the desired pose does not depend on the law), or at each
    /// nominal pose (distance, off-axis, facing the camera) of a pose-estimation sweep.
    pub fn crlb(&self) -> Vec<CrlbEntry> {
        let target = self.base.target().points3();
        let mut out = Vec::new();
        let poses: Vec<(Pose, Option<f64>, Option<f64>)> = match &self.grid {
            SweepGrid::ClosedLoop(g) => vec![(g.laws[0].1.desired_camera_from_target(), None, None)],
            SweepGrid::PoseEstimation(g) => g
                .distance_m
                .iter()
                .flat_map(|&d| {
                    g.off_axis_deg
                        .iter()
                        .map(move |&a| (pose::nominal_pose(d, a), Some(d), Some(a)))
                })
                .collect(),
        };
        for (pose, distance_m, off_axis_deg) in poses {
            for &noise in &self.noise_px {
                let b = visible_pose_bound(&self.base.camera, &pose, &target, noise).ok();
                out.push(CrlbEntry {
                    noise_px: noise,
                    distance_m,
                    off_axis_deg,
                    translation_mm: b.map(|b| b.translation_rms_m * 1e3),
                    rotation_deg: b.map(|b| b.rotation_rms_rad.to_degrees()),
                });
            }
        }
        out
    }
}

fn closed_loop_grid(spec: &SweepSpec, base: &Scenario, file: &str) -> Result<ClosedLoopGrid, ScenarioError> {
    let base_file = spec.base.as_str();
    let Some(pbvs_spec) = &base.pbvs else {
        return Err(field_err(
            file,
            "base",
            format!(
                "{base_file} has no `pbvs` section; for the estimators alone set \"experiment\": \"pose_estimation\""
            ),
        ));
    };
    if spec.poses.is_some() {
        return Err(field_err(
            file,
            "poses",
            "random poses are for \"experiment\": \"pose_estimation\"; the closed loop takes `starts`",
        ));
    }
    let laws = spec.laws.clone().unwrap_or_else(|| vec![pbvs_spec.law.clone()]);
    if laws.is_empty() || laws.len() > MAX_LIST_LEN {
        return Err(field_err(
            file,
            "laws",
            format!("expected 1 to {MAX_LIST_LEN} names, got {}", laws.len()),
        ));
    }
    let mut setups = Vec::new();
    for (i, law) in laws.iter().enumerate() {
        let field = format!("laws[{i}]");
        if laws[..i].contains(law) {
            return Err(field_err(file, field, format!("`{law}` is listed twice")));
        }
        let mut section = pbvs_spec.clone();
        section.law = law.clone();
        let mut scenario = base.clone();
        scenario.pbvs = Some(section.clone());
        // the law is checked the scenario format's way: its errors name `pbvs.law`
        let setup = pbvs::setup(&scenario, &section, base_file).map_err(|e| {
            if e.field == "pbvs.law" {
                field_err(file, field.clone(), e.message)
            } else {
                field_err(file, field.clone(), format!("with {base_file}: {e}"))
            }
        })?;
        setups.push((law.clone(), setup));
    }
    let Some(starts) = spec.starts else {
        return Err(field_err(
            file,
            "starts",
            "expected `{\"count\": N}` (and `random_spread_deg`): the random starts of the closed loop",
        ));
    };
    if starts.count == 0 || starts.count > spec::MAX_REPLICATES {
        return Err(field_err(
            file,
            "starts.count",
            format!("expected 1 to {}, got {}", spec::MAX_REPLICATES, starts.count),
        ));
    }
    let spread_deg = match starts.random_spread_deg.or(pbvs_spec.start.random_spread_deg) {
        Some(s) => s,
        None => {
            return Err(field_err(
                file,
                "starts.random_spread_deg",
                format!("expected a spread in degrees ({base_file} starts from a fixed configuration)"),
            ))
        }
    };
    if !(spread_deg.is_finite() && spread_deg > 0.0 && spread_deg <= 180.0) {
        return Err(field_err(
            file,
            "starts.random_spread_deg",
            format!("expected 0 < spread ≤ 180 degrees, got {spread_deg}"),
        ));
    }
    if !matches!(setups[0].1.desired, crate::robot::RobotModel::Arm(_)) {
        return Err(field_err(
            file,
            "starts",
            format!("random starts are for arms; {base_file} has the free flyer"),
        ));
    }
    let max_steps = spec.max_steps.unwrap_or(pbvs_spec.max_steps);
    if max_steps == 0 || max_steps > MAX_STEPS {
        return Err(field_err(
            file,
            "max_steps",
            format!("expected 1 to {MAX_STEPS}, got {max_steps}"),
        ));
    }
    Ok(ClosedLoopGrid {
        laws: setups,
        spread_deg,
        starts: starts.count,
        max_steps,
    })
}

fn pose_grid(spec: &SweepSpec, base: &Scenario, file: &str) -> Result<PoseGrid, ScenarioError> {
    for (given, field) in [
        (spec.starts.is_some(), "starts"),
        (spec.laws.is_some(), "laws"),
        (spec.max_steps.is_some(), "max_steps"),
    ] {
        if given {
            return Err(field_err(
                file,
                field,
                "is for the closed loop (\"experiment\": \"pbvs\"); a pose-estimation sweep takes `poses`",
            ));
        }
    }
    let Some(poses) = &spec.poses else {
        return Err(field_err(
            file,
            "poses",
            "expected `{\"count\": N, \"distance_m\": [...]}`: the random poses of the sweep",
        ));
    };
    if poses.count == 0 || poses.count > spec::MAX_REPLICATES {
        return Err(field_err(
            file,
            "poses.count",
            format!("expected 1 to {}, got {}", spec::MAX_REPLICATES, poses.count),
        ));
    }
    let radius = base.target().radius();
    check_list(
        &poses.distance_m,
        "poses.distance_m",
        file,
        |d| d.is_finite() && d > radius && d <= crate::scenario::MAX_TARGET_COORDINATE * 1000.0,
        &format!("a distance beyond the target's radius {radius:.3} m (the target must be in front of the camera)"),
    )?;
    check_list(
        &poses.off_axis_deg,
        "poses.off_axis_deg",
        file,
        |a| a.is_finite() && (0.0..90.0).contains(&a),
        "an angle from 0 to 90 degrees",
    )?;
    let s = poses.rotation_spread_deg;
    if !(s.is_finite() && (0.0..=180.0).contains(&s)) {
        return Err(field_err(
            file,
            "poses.rotation_spread_deg",
            format!("expected 0 to 180 degrees, got {s}"),
        ));
    }
    Ok(PoseGrid {
        poses: poses.count,
        distance_m: poses.distance_m.clone(),
        off_axis_deg: poses.off_axis_deg.clone(),
        rotation_spread_deg: s,
    })
}

/// One trial's result.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRow {
    /// Its index: its row in `trials.csv`, from 0.
    pub index: u64,
    /// Its cell, an index into [`Sweep::cells`].
    pub cell: usize,
    /// Its random start (pose) index.
    pub replicate: usize,
    /// Its seed.
    pub seed: u64,
    /// What happened.
    pub outcome: TrialOutcome,
}

/// What happened in a trial.
#[derive(Debug, Clone, PartialEq)]
pub enum TrialOutcome {
    /// A closed-loop run.
    ClosedLoop(closed_loop::ClosedLoopTrial),
    /// A single-frame estimate.
    Pose(pose::PoseTrial),
}

/// The bound at one noise level (and pose of a pose-estimation sweep).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CrlbEntry {
    /// The pixel noise σ (px).
    pub noise_px: f64,
    /// The target's distance (m; pose estimation).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_m: Option<f64>,
    /// Its off-axis angle (degrees; pose estimation).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub off_axis_deg: Option<f64>,
    /// The smallest possible RMS translation error of the target in the camera frame
    /// (mm); `null` when the features seen do not determine the pose.
    pub translation_mm: Option<f64>,
    /// The smallest possible RMS rotation angle (degrees).
    pub rotation_deg: Option<f64>,
}

/// The summary of one cell.
// one per cell, never per trial: the closed-loop variant's size (its intervals) costs nothing
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum CellSummary {
    /// A closed-loop cell.
    ClosedLoop(closed_loop::ClosedLoopCell),
    /// A pose-estimation cell.
    Pose(pose::PoseCell),
}

/// What a sweep found: `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepSummary {
    /// The sweep's name.
    pub name: String,
    /// What it shows.
    pub description: String,
    /// `pbvs` or `pose_estimation`.
    pub experiment: &'static str,
    /// The base scenario, as named in the sweep file.
    pub base: String,
    /// The sweep's seed.
    pub seed: u64,
    /// The number of trials (rows of `trials.csv`).
    pub trials: u64,
    /// Trials per cell.
    pub trials_per_cell: usize,
    /// The tolerances of success of a closed-loop sweep (the base's
    /// `pbvs.true_tolerances`): a trial succeeds when its final true error is within both.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub true_tolerances: Option<TrueTolerancesMm>,
    /// The Cramér–Rao bound per noise level ([`Sweep::crlb`]).
    pub crlb: Vec<CrlbEntry>,
    /// One summary per cell, in trial order.
    pub cells: Vec<CellSummary>,
    /// The paired comparisons ([`compare`]), when they were made.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub comparisons: Option<compare::Comparisons>,
}

/// True tolerances in report units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrueTolerancesMm {
    /// Translation (mm).
    pub translation_mm: f64,
    /// Rotation (degrees).
    pub rotation_deg: f64,
}

/// A percentage and its interval: `52.5 [45.6–59.3]`.
fn percent_ci(rate: f64, ci: Option<[f64; 2]>) -> String {
    match ci {
        Some([lo, hi]) => format!("{:.1} [{:.1}–{:.1}]", 100.0 * rate, 100.0 * lo, 100.0 * hi),
        None => format!("{:.1}", 100.0 * rate),
    }
}

/// A value and its interval: `1.23 [1.10–1.40]`, `—` for none.
fn value_ci(x: Option<f64>, ci: Option<[f64; 2]>, digits: usize) -> String {
    match (x, ci) {
        (Some(v), Some([lo, hi])) => format!("{v:.digits$} [{lo:.digits$}–{hi:.digits$}]"),
        (Some(v), None) => format!("{v:.digits$}"),
        _ => "—".to_string(),
    }
}

impl SweepSummary {
    /// A plain-text table for the terminal, one line per cell, every rate and median with
    /// its 95 % interval in brackets; then the paired comparisons, when made.
    pub fn table(&self) -> String {
        let opt = |x: Option<f64>, digits: usize| x.map_or("—".to_string(), |v| format!("{v:.digits$}"));
        let mut out = format!(
            "{} — {} trials, {} per cell; [95 % intervals]\n",
            self.name, self.trials, self.trials_per_cell
        );
        if let Some(t) = &self.true_tolerances {
            out.push_str(&format!(
                "converged: the law's stop test fired; success: the final true error within {} mm and {}°\n",
                t.translation_mm, t.rotation_deg
            ));
        }
        let closed_loop = matches!(self.cells.first(), Some(CellSummary::ClosedLoop(_)));
        if closed_loop {
            out.push_str(&format!(
                "{:<15} {:<8} {:>5} {:>5} {:>19} {:>19} {:>14} {:>19} {:>22} {:>20} {:>13}\n",
                "estimator",
                "law",
                "σ px",
                "outl.",
                "converged %",
                "success %",
                "steps p50",
                "true mm p50",
                "true ° p50",
                "to true tol. s p50",
                "est. mm / °"
            ));
        } else {
            out.push_str(&format!(
                "{:<15} {:>5} {:>5} {:>6} {:>5} {:>19} {:>22} {:>20} {:>24} {:>20}\n",
                "estimator", "σ px", "outl.", "dist m", "off °", "fails %", "RMS mm", "÷ CRLB", "RMS °", "÷ CRLB"
            ));
        }
        for c in &self.cells {
            match c {
                CellSummary::ClosedLoop(c) => out.push_str(&format!(
                    "{:<15} {:<8} {:>5} {:>5} {:>19} {:>19} {:>14} {:>19} {:>22} {:>20} {:>13}\n",
                    c.key.source.name(),
                    c.key.law.as_deref().unwrap_or(""),
                    c.key.noise_px,
                    c.key.outlier_fraction,
                    percent_ci(c.converged_rate, c.converged_ci95),
                    percent_ci(c.success_rate, c.success_ci95),
                    match (c.steps_median, c.steps_median_ci95) {
                        (Some(m), Some([lo, hi])) => format!("{m} [{lo}–{hi}]"),
                        (Some(m), None) => m.to_string(),
                        _ => "—".into(),
                    },
                    value_ci(c.final_true_error_mm_median, c.final_true_error_mm_median_ci95, 2),
                    value_ci(c.final_true_error_deg_median, c.final_true_error_deg_median_ci95, 3),
                    value_ci(
                        c.time_to_true_tolerance_s_median,
                        c.time_to_true_tolerance_s_median_ci95,
                        2
                    ),
                    format!(
                        "{}/{}",
                        opt(c.rms_estimation_error_mm_median, 2),
                        opt(c.rms_estimation_error_deg_median, 3)
                    ),
                )),
                CellSummary::Pose(c) => out.push_str(&format!(
                    "{:<15} {:>5} {:>5} {:>6} {:>5} {:>19} {:>22} {:>20} {:>24} {:>20}\n",
                    c.key.source.name(),
                    c.key.noise_px,
                    c.key.outlier_fraction,
                    c.key.distance_m.unwrap_or(0.0),
                    c.key.off_axis_deg.unwrap_or(0.0),
                    percent_ci(c.failure_rate, c.failure_ci95),
                    value_ci(c.rms_translation_mm, c.rms_translation_mm_ci95, 3),
                    value_ci(c.translation_ratio, c.translation_ratio_ci95, 3),
                    value_ci(c.rms_rotation_deg, c.rms_rotation_deg_ci95, 4),
                    value_ci(c.rotation_ratio, c.rotation_ratio_ci95, 3),
                )),
            }
        }
        if let Some(c) = &self.comparisons {
            out.push_str(&c.table());
        }
        out
    }
}

// one per cell, never per trial
#[allow(clippy::large_enum_variant)]
enum CellAccumulator {
    ClosedLoop(closed_loop::CellAccumulator),
    Pose(pose::CellAccumulator),
}

/// Run every trial on `threads` threads (`None`: rayon's default, one per core), handing
/// each row to `on_row` in trial order and telling `on_progress` the trials done after
/// each block of [`BLOCK`]. Returns the summary. The callbacks run on the calling thread.
pub fn run(
    sweep: &Sweep,
    threads: Option<usize>,
    on_row: &mut dyn FnMut(&TrialRow) -> Result<(), String>,
    on_progress: &mut dyn FnMut(u64, u64),
) -> Result<SweepSummary, String> {
    let pool = match threads {
        Some(n) => Some(
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| format!("cannot start {n} threads: {e}"))?,
        ),
        None => None,
    };
    let run_block = |from: u64, to: u64| -> Result<Vec<TrialRow>, String> {
        let block = || (from..to).into_par_iter().map(|i| sweep.run_trial(i)).collect();
        match &pool {
            Some(p) => p.install(block),
            None => block(),
        }
    };
    let total = sweep.trials();
    let mut accumulators: Vec<CellAccumulator> = sweep
        .cells
        .iter()
        .map(|cell| match &sweep.grid {
            SweepGrid::ClosedLoop(g) => CellAccumulator::ClosedLoop(closed_loop::CellAccumulator::new(g, cell)),
            SweepGrid::PoseEstimation(_) => CellAccumulator::Pose(pose::CellAccumulator::default()),
        })
        .collect();
    let mut done = 0u64;
    while done < total {
        let end = (done + BLOCK as u64).min(total);
        let rows = run_block(done, end)?;
        for row in &rows {
            match (&mut accumulators[row.cell], &row.outcome) {
                (CellAccumulator::ClosedLoop(a), TrialOutcome::ClosedLoop(t)) => a.add(t),
                (CellAccumulator::Pose(a), TrialOutcome::Pose(t)) => a.add(t),
                _ => return Err("internal error: a trial of the wrong experiment".into()),
            }
            on_row(row)?;
        }
        done = end;
        on_progress(done, total);
    }
    let crlb = sweep.crlb();
    let bound_at = |noise: f64| {
        crlb.iter()
            .find(|b| b.noise_px == noise && b.distance_m.is_none())
            .and_then(|b| b.translation_mm.zip(b.rotation_deg))
    };
    let cells = accumulators
        .iter()
        .zip(&sweep.cells)
        .map(|(a, key)| match a {
            CellAccumulator::ClosedLoop(a) => CellSummary::ClosedLoop(a.finish(key, bound_at(key.noise_px))),
            CellAccumulator::Pose(a) => CellSummary::Pose(a.finish(key)),
        })
        .collect();
    let true_tolerances = match &sweep.grid {
        SweepGrid::ClosedLoop(g) => g.laws.first().map(|(_, s)| TrueTolerancesMm {
            translation_mm: s.true_tolerances.translation_m * 1e3,
            rotation_deg: s.true_tolerances.rotation_rad.to_degrees(),
        }),
        SweepGrid::PoseEstimation(_) => None,
    };
    Ok(SweepSummary {
        name: sweep.spec.name.clone(),
        description: sweep.spec.description.clone(),
        experiment: sweep.experiment().as_str(),
        base: sweep.spec.base.clone(),
        seed: sweep.seed,
        trials: total,
        trials_per_cell: sweep.replicates(),
        true_tolerances,
        crlb,
        cells,
        comparisons: None,
    })
}

/// A number for a CSV cell: the shortest text that reads back as the same `f64`, or an
/// empty cell for none (or a non-finite value, which never reaches a file).
pub fn csv_number(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v}"),
        _ => String::new(),
    }
}

/// A text for a CSV cell, quoted when it holds a comma, a quote or a line break (RFC 4180).
pub fn csv_text(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_differ_by_stream_and_index_and_do_not_depend_on_anything_else() {
        let mut seen = std::collections::HashSet::new();
        for seed in [0u64, 1, u64::MAX] {
            for i in 0..1000 {
                for stream in [Stream::Trial, Stream::Start, Stream::Pose] {
                    assert!(seen.insert(stream_seed(seed, stream, i)), "collision at {seed} {i}");
                }
            }
        }
        let key = DrawKey {
            replicate: 5,
            noise_px: 0.5,
            outlier_fraction: 0.0,
            model_error_case: 0,
            pose_cell: None,
        };
        assert_eq!(trial_seed(1, &key), trial_seed(1, &key));
        assert_ne!(trial_seed(1, &key), trial_seed(2, &key));
        // every part of the key changes the seed; −0 is +0
        let mut seen = std::collections::HashSet::new();
        for k in [
            key,
            DrawKey { replicate: 6, ..key },
            DrawKey { noise_px: 1.0, ..key },
            DrawKey {
                outlier_fraction: 0.1,
                ..key
            },
            DrawKey {
                model_error_case: 1,
                ..key
            },
            DrawKey {
                pose_cell: Some((0.0, 0.0)),
                ..key
            },
            DrawKey {
                pose_cell: Some((0.5, 0.0)),
                ..key
            },
            DrawKey {
                pose_cell: Some((0.5, 5.0)),
                ..key
            },
        ] {
            assert!(seen.insert(trial_seed(1, &k)), "{k:?}");
        }
        assert_eq!(
            trial_seed(
                1,
                &DrawKey {
                    outlier_fraction: -0.0,
                    ..key
                }
            ),
            trial_seed(1, &key)
        );
        // SplitMix64 of 0 (reference value of the published generator's first output
        // from state 0)
        assert_eq!(splitmix64(0), 0xe220_a839_7b1d_cdaf);
    }

    #[test]
    fn csv_cells() {
        assert_eq!(csv_number(Some(0.5)), "0.5");
        assert_eq!(csv_number(Some(2.0)), "2");
        assert_eq!(csv_number(None), "");
        assert_eq!(csv_number(Some(f64::NAN)), "");
        assert_eq!(csv_text("a, b"), "\"a, b\"");
        assert_eq!(csv_text("say \"x\""), "\"say \"\"x\"\"\"");
        assert_eq!(csv_text("plain"), "plain");
        let x = 0.1 + 0.2;
        assert_eq!(csv_number(Some(x)).parse::<f64>().unwrap(), x);
    }
}
