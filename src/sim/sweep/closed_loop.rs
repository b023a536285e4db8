//! One closed-loop trial of a sweep, and the summary of a cell of them.
//!
//! A trial is one run of the PBVS loop ([`crate::sim::pbvs::run_one`]) of the base scenario
//! with the trial's seed, the cell's noise, outliers, estimator and law, from random start
//! `k` and with the sweep's step limit: exactly the run `vservo run` makes of
//! [`super::Sweep::trial_scenario`] (a test checks it). An observer keeps a handful of
//! running values (the last true error, sums of squared estimation errors, extrema),
//! nothing per step.
//!
//! Random start `k` is drawn the way a scenario's `"start": {"random_spread_deg": s}` is:
//! each joint uniform within ±s degrees of the desired configuration, redrawn until the
//! configuration is within the joint limits and the whole target is in view 20 px from
//! the image border (at most 10 000 draws), from a stream of its own keyed by `k`, so
//! every cell sees the same starts.

use super::stats::{IntCounts, LogSketch};
use super::{csv_number, csv_text, stream_seed, CellKey, ClosedLoopGrid, Stream, Sweep, TrialRow};
use crate::camera::Camera;
use crate::geometry::{pose_distance, Pose};
use crate::robot::{ArmRobot, RobotModel};
use crate::scenario::{ConfigurationSpec, Scenario};
use crate::sim::metrics::{true_camera_error, PbvsAccumulator};
use crate::sim::pbvs::{self, PbvsObserver, PbvsRunEnd, PbvsRunStart, PbvsStep, PoseSource, StopReason};
use crate::sim::rng_from_seed;
use crate::stats::MeanSquare;
use nalgebra::Point3;
use rand::Rng;
use serde::Serialize;
use std::collections::BTreeMap;

/// The columns of a closed-loop sweep's `trials.csv`.
pub const CSV_HEADER: &[&str] = &[
    "estimator",
    "law",
    "noise_px",
    "outlier_fraction",
    "start",
    "seed",
    "converged",
    "success",
    "stop",
    "steps",
    "final_true_error_mm",
    "final_true_error_deg",
    "time_to_true_tolerance_s",
    "final_flange_error_mm",
    "final_flange_error_deg",
    "rms_estimation_error_mm",
    "rms_estimation_error_deg",
    "max_feature_excursion_px",
    "min_joint_margin_deg",
];

/// How far inside the image border (px) a random start must see the whole target.
pub const START_MARGIN_PX: f64 = 20.0;

/// The most draws for one random start.
pub const START_DRAWS: usize = 10_000;

/// The stop reason of a trial whose desired image the estimator could not read.
pub const DESIRED_IMAGE_FAILED: &str = "desired-estimation-failed";

/// What one closed-loop trial measured.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopTrial {
    /// Converged: the law's own stop test fired (its control error within tolerance).
    pub converged: bool,
    /// Success: the final true error within the true tolerances.
    pub success: bool,
    /// Why it stopped: `converged`, `max-steps`, `features-lost`, `estimation-failed`,
    /// `robot-failed` or [`DESIRED_IMAGE_FAILED`].
    pub stop: &'static str,
    /// Steps simulated.
    pub steps: usize,
    /// The true error at the stop: the camera's distance (mm) and angle (degrees) from its
    /// true desired pose relative to the target (the run metrics' `final_true_error`).
    pub final_true_error: (f64, f64),
    /// The first time (s) after which the true error stayed within the true tolerances
    /// until the run ended; `None` if it never did.
    pub time_to_true_tolerance_s: Option<f64>,
    /// True distance (mm) and angle (degrees) of the flange from its desired pose at the
    /// last step.
    pub final_flange_error: (f64, f64),
    /// RMS over the steps with an estimate of the distance (mm) and angle (degrees) of the
    /// estimate from the true pose; zero with the truth in the loop, `None` when no step
    /// had an estimate.
    pub rms_estimation_error: Option<(f64, f64)>,
    /// The features' largest excursion towards the image border (px): how much closer to
    /// it a feature came than in the first and the desired image, whichever is closer (the
    /// loop metrics' `feature_excursion_px`).
    pub max_feature_excursion_px: Option<f64>,
    /// The smallest distance (degrees) of a joint from its nearest position limit, in the
    /// controller's angles, over the run; `None` for the free flyer.
    pub min_joint_margin_deg: Option<f64>,
}

impl ClosedLoopTrial {
    /// The trial's line of `trials.csv` (columns [`CSV_HEADER`]).
    pub fn csv_line(&self, cell: &CellKey, row: &TrialRow) -> String {
        let cells = [
            csv_text(cell.source.name()),
            csv_text(cell.law.as_deref().unwrap_or("")),
            csv_number(Some(cell.noise_px)),
            csv_number(Some(cell.outlier_fraction)),
            row.replicate.to_string(),
            row.seed.to_string(),
            self.converged.to_string(),
            self.success.to_string(),
            self.stop.to_string(),
            self.steps.to_string(),
            csv_number(Some(self.final_true_error.0)),
            csv_number(Some(self.final_true_error.1)),
            csv_number(self.time_to_true_tolerance_s),
            csv_number(Some(self.final_flange_error.0)),
            csv_number(Some(self.final_flange_error.1)),
            csv_number(self.rms_estimation_error.map(|e| e.0)),
            csv_number(self.rms_estimation_error.map(|e| e.1)),
            csv_number(self.max_feature_excursion_px),
            csv_number(self.min_joint_margin_deg),
        ];
        cells.join(",")
    }
}

/// The name of a stop reason in `trials.csv` and `summary.json` (kebab case, as the
/// metrics' JSON spells it).
pub fn stop_name(stop: &StopReason) -> &'static str {
    match stop {
        StopReason::Converged => "converged",
        StopReason::MaxSteps => "max-steps",
        StopReason::FeaturesLost { .. } => "features-lost",
        StopReason::EstimationFailed { .. } => "estimation-failed",
        StopReason::RobotFailed { .. } => "robot-failed",
    }
}

/// True when every target point is in front of the camera and its image lies at least
/// `margin_px` inside the border.
fn target_in_view(camera: &Camera, camera_from_target: &Pose, target: &[Point3<f64>], margin_px: f64) -> bool {
    let k = camera.intrinsics();
    let [w, h] = camera.size();
    target.iter().all(|p| {
        let pc = camera_from_target * p;
        if !(pc.z > crate::camera::MIN_DEPTH) {
            return false;
        }
        let px = k.project(&pc);
        px.x >= margin_px && px.x < w - margin_px && px.y >= margin_px && px.y < h - margin_px
    })
}

/// Random start `k` of a sweep: DH joint angles in degrees (see the module header).
pub fn draw_start(sweep: &Sweep, grid: &ClosedLoopGrid, k: usize) -> Result<Vec<f64>, String> {
    let setup = &grid.laws[0].1;
    let RobotModel::Arm(desired) = &setup.desired else {
        return Err("random starts are for arms".into());
    };
    let arm = desired.arm();
    let desired_deg: Vec<f64> = desired.q().iter().map(|q| q.to_degrees()).collect();
    let target = sweep.base.target().points3();
    let spread = grid.spread_deg;
    let mut rng = rng_from_seed(stream_seed(sweep.seed, Stream::Start, k as u64));
    for _ in 0..START_DRAWS {
        let q_deg: Vec<f64> = desired_deg
            .iter()
            .map(|q| q + rng.random_range(-spread..=spread))
            .collect();
        let q: Vec<f64> = q_deg.iter().map(|d| d.to_radians()).collect();
        if !arm.limits().within_limits(&q, 0.0) {
            continue;
        }
        let camera_from_target =
            (arm.base_from_flange(&q) * setup.flange_from_camera).inverse() * setup.base_from_target;
        if target_in_view(&sweep.base.camera, &camera_from_target, &target, START_MARGIN_PX) {
            return Ok(q_deg);
        }
    }
    Err(format!(
        "start {k}: no configuration within ±{spread}° per joint keeps the joints within limits and the target in view ({START_DRAWS} draws)"
    ))
}

/// The scenario of a closed-loop trial (see [`Sweep::trial_scenario`]).
pub fn trial_scenario(sweep: &Sweep, cell: &CellKey, start_q_deg: Vec<f64>, seed: u64, max_steps: usize) -> Scenario {
    let mut s = sweep.base.clone();
    s.name = format!("{}_trial", sweep.spec.name);
    s.seed = seed;
    s.noise.sigma = cell.noise_px;
    s.noise.outlier_fraction = cell.outlier_fraction;
    if let Some(p) = s.pbvs.as_mut() {
        p.law = cell.law.clone().unwrap_or_default();
        p.start = ConfigurationSpec {
            q_deg: Some(start_q_deg),
            ..ConfigurationSpec::default()
        };
        p.max_steps = max_steps;
        // the sweep's grid makes the runs; the base's own list is not used
        p.runs.clear();
        match cell.source {
            PoseSource::Truth => p.include_truth = true,
            PoseSource::Estimator(m) => {
                p.include_truth = false;
                s.estimators = vec![m];
            }
        }
    }
    if cell.source == PoseSource::Truth {
        // the truth run comes first; one estimator keeps the scenario valid
        s.estimators.truncate(1);
    }
    s
}

/// Keeps what a trial reports, step by step, without storing steps: the loop's own
/// metrics ([`PbvsAccumulator`], so a trial's numbers mean what `vservo run`'s do), the
/// number of estimates and the smallest joint margin.
struct TrialObserver<'a> {
    metrics: PbvsAccumulator,
    lower: &'a [f64],
    upper: &'a [f64],
    estimates: usize,
    margin: Option<f64>,
    stop: Option<&'static str>,
}

impl PbvsObserver for TrialObserver<'_> {
    fn run_start(&mut self, run: &PbvsRunStart) -> Result<(), String> {
        self.metrics.run_start(run);
        Ok(())
    }

    fn step(&mut self, _run: &PbvsRunStart, s: &PbvsStep) -> Result<(), String> {
        self.metrics.step(s);
        self.estimates += usize::from(s.estimate.is_some());
        for (j, c) in s.controller_q.iter().enumerate() {
            if let (Some(lo), Some(hi)) = (self.lower.get(j), self.upper.get(j)) {
                let m = (c - lo).min(hi - c).to_degrees();
                self.margin = Some(self.margin.map_or(m, |x: f64| x.min(m)));
            }
        }
        Ok(())
    }

    fn run_end(&mut self, _run: &PbvsRunStart, end: &PbvsRunEnd) -> Result<(), String> {
        self.metrics.run_end(end);
        self.stop = Some(stop_name(&end.stop));
        Ok(())
    }
}

/// Run one closed-loop trial: cell `cell`, random start `start`, scenario seed `seed`.
pub fn run_trial(
    sweep: &Sweep,
    grid: &ClosedLoopGrid,
    cell: usize,
    start: usize,
    seed: u64,
) -> Result<ClosedLoopTrial, String> {
    let key = &sweep.cells[cell];
    let law = grid
        .laws
        .iter()
        .find(|(name, _)| Some(name) == key.law.as_ref())
        .map(|(_, s)| s)
        .ok_or("internal error: a cell's law is not in the grid")?;
    let q_deg = draw_start(sweep, grid, start)?;
    let q: Vec<f64> = q_deg.iter().map(|d| d.to_radians()).collect();
    let RobotModel::Arm(desired) = &law.desired else {
        return Err("random starts are for arms".into());
    };
    let arm = desired.arm().clone();
    let (lower, upper) = (arm.limits().lower().to_vec(), arm.limits().upper().to_vec());
    let mut setup = law.clone();
    setup.start = RobotModel::Arm(ArmRobot::new(arm, &q).map_err(|e| format!("start {start}: {e}"))?);
    setup.max_steps = grid.max_steps;
    let mut scenario = sweep.base.clone();
    scenario.seed = seed;
    scenario.noise.sigma = key.noise_px;
    scenario.noise.outlier_fraction = key.outlier_fraction;
    if let PoseSource::Estimator(m) = key.source {
        scenario.estimators = vec![m];
    }
    let mut observer = TrialObserver {
        metrics: PbvsAccumulator::new(lower.clone(), upper.clone())
            .with_image(scenario.camera.size())
            .with_true_tolerances(setup.true_tolerances),
        lower: &lower,
        upper: &upper,
        estimates: 0,
        margin: None,
        stop: None,
    };
    match pbvs::run_one(&scenario, &setup, 0, key.source, &mut observer) {
        Ok(_) => {}
        Err(_) if observer.stop.is_none() && observer.metrics.runs.is_empty() => {
            // the estimator could not read the desired image: the run never started
            let (dt, dr) = pose_distance(&setup.start.base_from_flange(), &setup.desired.base_from_flange());
            let start_camera_from_target =
                (setup.start.base_from_flange() * setup.flange_from_camera).inverse() * setup.base_from_target;
            let (ct, cr) = true_camera_error(&start_camera_from_target, &setup.desired_camera_from_target());
            return Ok(ClosedLoopTrial {
                converged: false,
                success: setup.true_tolerances.within(ct, cr),
                stop: DESIRED_IMAGE_FAILED,
                steps: 0,
                final_true_error: (ct * 1e3, cr.to_degrees()),
                time_to_true_tolerance_s: None,
                final_flange_error: (dt * 1e3, dr.to_degrees()),
                rms_estimation_error: None,
                max_feature_excursion_px: None,
                min_joint_margin_deg: None,
            });
        }
        Err(e) => return Err(e),
    }
    let stop = observer.stop.ok_or("internal error: the run did not end")?;
    let m = observer
        .metrics
        .runs
        .pop()
        .ok_or("internal error: the run has no metrics")?;
    let rms_estimation_error = match key.source {
        PoseSource::Truth => Some((0.0, 0.0)),
        PoseSource::Estimator(_) if observer.estimates > 0 => {
            Some((m.rms_estimation_error_mm, m.rms_estimation_error_deg))
        }
        PoseSource::Estimator(_) => None,
    };
    Ok(ClosedLoopTrial {
        converged: m.converged,
        success: m.success,
        stop,
        steps: m.steps,
        final_true_error: (m.final_true_error_mm, m.final_true_error_deg),
        time_to_true_tolerance_s: m.time_to_true_tolerance_s,
        final_flange_error: (m.final_flange_error_mm, m.final_flange_error_deg),
        rms_estimation_error,
        max_feature_excursion_px: m.feature_excursion_px.is_finite().then_some(m.feature_excursion_px),
        min_joint_margin_deg: observer.margin,
    })
}

/// A fixed histogram of the final flange error: bins of half the translation tolerance
/// up to five times it, and one more for everything beyond.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ErrorHistogram {
    /// The width of a bin (mm); bin `i` holds errors in `[i·w, (i+1)·w)`.
    pub bin_mm: f64,
    /// Trials per bin; the last bin holds every error of `(counts.len() − 1)·w` or more.
    pub counts: Vec<u64>,
}

/// Bins of the final-error histogram below its overflow bin.
pub const HISTOGRAM_BINS: usize = 10;

impl ErrorHistogram {
    fn new(tolerance_mm: f64) -> Self {
        ErrorHistogram {
            bin_mm: tolerance_mm / 2.0,
            counts: vec![0; HISTOGRAM_BINS + 1],
        }
    }

    fn add(&mut self, error_mm: f64) {
        let i = (error_mm / self.bin_mm).floor();
        let i = if i.is_finite() && i >= 0.0 {
            (i as usize).min(HISTOGRAM_BINS)
        } else {
            HISTOGRAM_BINS
        };
        self.counts[i] += 1;
    }
}

/// A rate and its 95 % Wilson interval ([`crate::stats::wilson`]).
fn rate(k: u64, n: u64) -> (f64, Option<[f64; 2]>) {
    (k as f64 / n.max(1) as f64, crate::stats::wilson_ci95(k, n))
}

/// The summary of one closed-loop cell in `summary.json`. Every rate has its 95 % Wilson
/// interval (`_ci95`), every median and 95th percentile its 95 % distribution-free interval
/// from order statistics (`null` when the cell has too few values: 6 for a median, 59 for
/// a 95th percentile), every RMS its CLT interval ([`crate::stats::rms`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClosedLoopCell {
    /// The cell.
    #[serde(flatten)]
    pub key: CellKey,
    /// Trials in the cell.
    pub trials: u64,
    /// Trials that converged: the law's own stop test fired.
    pub converged: u64,
    /// `converged / trials`.
    pub converged_rate: f64,
    /// Its 95 % Wilson interval.
    pub converged_ci95: Option<[f64; 2]>,
    /// Trials that succeeded: the final true error within the true tolerances.
    pub successes: u64,
    /// `successes / trials`.
    pub success_rate: f64,
    /// Its 95 % Wilson interval.
    pub success_ci95: Option<[f64; 2]>,
    /// Median steps to converge, over the converged trials (`null` when none did).
    pub steps_median: Option<u64>,
    /// Its 95 % interval.
    pub steps_median_ci95: Option<[u64; 2]>,
    /// 95th percentile of the steps to converge, over the converged trials.
    pub steps_p95: Option<u64>,
    /// Its 95 % interval.
    pub steps_p95_ci95: Option<[u64; 2]>,
    /// Trials whose true error came within the true tolerances and stayed there.
    pub reached_true_tolerance: u64,
    /// Median time to true tolerance (s), over the trials that reached it.
    pub time_to_true_tolerance_s_median: Option<f64>,
    /// Its 95 % interval.
    pub time_to_true_tolerance_s_median_ci95: Option<[f64; 2]>,
    /// Its 95th percentile (s).
    pub time_to_true_tolerance_s_p95: Option<f64>,
    /// Its 95 % interval.
    pub time_to_true_tolerance_s_p95_ci95: Option<[f64; 2]>,
    /// Median final true error over all trials (mm).
    pub final_true_error_mm_median: Option<f64>,
    /// Its 95 % interval.
    pub final_true_error_mm_median_ci95: Option<[f64; 2]>,
    /// Its 95th percentile (mm).
    pub final_true_error_mm_p95: Option<f64>,
    /// Its 95 % interval.
    pub final_true_error_mm_p95_ci95: Option<[f64; 2]>,
    /// Median final true angle error over all trials (degrees).
    pub final_true_error_deg_median: Option<f64>,
    /// Its 95 % interval.
    pub final_true_error_deg_median_ci95: Option<[f64; 2]>,
    /// Its 95th percentile (degrees).
    pub final_true_error_deg_p95: Option<f64>,
    /// Its 95 % interval.
    pub final_true_error_deg_p95_ci95: Option<[f64; 2]>,
    /// Median final true flange error over all trials (mm).
    pub final_flange_error_mm_median: Option<f64>,
    /// Its 95 % interval.
    pub final_flange_error_mm_median_ci95: Option<[f64; 2]>,
    /// Its 95th percentile (mm).
    pub final_flange_error_mm_p95: Option<f64>,
    /// Its 95 % interval.
    pub final_flange_error_mm_p95_ci95: Option<[f64; 2]>,
    /// Median final true flange angle error over all trials (degrees).
    pub final_flange_error_deg_median: Option<f64>,
    /// Its 95 % interval.
    pub final_flange_error_deg_median_ci95: Option<[f64; 2]>,
    /// Its 95th percentile (degrees).
    pub final_flange_error_deg_p95: Option<f64>,
    /// Its 95 % interval.
    pub final_flange_error_deg_p95_ci95: Option<[f64; 2]>,
    /// Median over the trials of their RMS estimation error (mm).
    pub rms_estimation_error_mm_median: Option<f64>,
    /// Its 95 % interval.
    pub rms_estimation_error_mm_median_ci95: Option<[f64; 2]>,
    /// Median over the trials of their RMS estimation error (degrees).
    pub rms_estimation_error_deg_median: Option<f64>,
    /// Its 95 % interval.
    pub rms_estimation_error_deg_median_ci95: Option<[f64; 2]>,
    /// The RMS estimation error over the trials (mm): √ of the mean over the trials of
    /// their mean squared error, each trial one unit.
    pub rms_estimation_error_mm: Option<f64>,
    /// Its 95 % CLT interval.
    pub rms_estimation_error_mm_ci95: Option<[f64; 2]>,
    /// The same in degrees.
    pub rms_estimation_error_deg: Option<f64>,
    /// Its 95 % CLT interval.
    pub rms_estimation_error_deg_ci95: Option<[f64; 2]>,
    /// `rms_estimation_error_mm` ÷ the Cramér–Rao bound at the desired pose at this noise
    /// (`null` without noise).
    pub estimation_error_mm_crlb_ratio: Option<f64>,
    /// Its 95 % interval (the bound fixed).
    pub estimation_error_mm_crlb_ratio_ci95: Option<[f64; 2]>,
    /// The same in degrees.
    pub estimation_error_deg_crlb_ratio: Option<f64>,
    /// Its 95 % interval.
    pub estimation_error_deg_crlb_ratio_ci95: Option<[f64; 2]>,
    /// Trials per stop reason.
    pub stops: BTreeMap<&'static str, u64>,
    /// The distribution of the final true flange error.
    pub final_error_histogram: ErrorHistogram,
}

/// Folds a cell's trials, in trial order, into its summary.
#[derive(Debug, Clone)]
pub struct CellAccumulator {
    trials: u64,
    converged: u64,
    successes: u64,
    steps: IntCounts,
    time_to_true: LogSketch,
    true_mm: LogSketch,
    true_deg: LogSketch,
    final_mm: LogSketch,
    final_deg: LogSketch,
    estimation_mm: LogSketch,
    estimation_deg: LogSketch,
    estimation_ms_mm: MeanSquare,
    estimation_ms_deg: MeanSquare,
    stops: BTreeMap<&'static str, u64>,
    histogram: ErrorHistogram,
}

impl CellAccumulator {
    /// For a cell of `grid` (its law's tolerance sets the histogram's bins).
    pub fn new(grid: &ClosedLoopGrid, cell: &CellKey) -> Self {
        let tolerance_mm = grid
            .laws
            .iter()
            .find(|(name, _)| Some(name) == cell.law.as_ref())
            .map(|(_, s)| s.tolerances.translation_m * 1e3)
            .unwrap_or(1.0);
        CellAccumulator {
            trials: 0,
            converged: 0,
            successes: 0,
            steps: IntCounts::default(),
            time_to_true: LogSketch::default(),
            true_mm: LogSketch::default(),
            true_deg: LogSketch::default(),
            final_mm: LogSketch::default(),
            final_deg: LogSketch::default(),
            estimation_mm: LogSketch::default(),
            estimation_deg: LogSketch::default(),
            estimation_ms_mm: MeanSquare::default(),
            estimation_ms_deg: MeanSquare::default(),
            stops: BTreeMap::new(),
            histogram: ErrorHistogram::new(tolerance_mm),
        }
    }

    /// Add one trial.
    pub fn add(&mut self, t: &ClosedLoopTrial) {
        self.trials += 1;
        if t.converged {
            self.converged += 1;
            self.steps.add(t.steps as u64);
        }
        self.successes += u64::from(t.success);
        if let Some(s) = t.time_to_true_tolerance_s {
            self.time_to_true.add(s);
        }
        self.true_mm.add(t.final_true_error.0);
        self.true_deg.add(t.final_true_error.1);
        self.final_mm.add(t.final_flange_error.0);
        self.final_deg.add(t.final_flange_error.1);
        if let Some((mm, deg)) = t.rms_estimation_error {
            self.estimation_mm.add(mm);
            self.estimation_deg.add(deg);
            // a trial's RMS squared is its mean squared error: the mean over trials of
            // those is the pooled mean square with each trial one unit
            self.estimation_ms_mm.add(mm);
            self.estimation_ms_deg.add(deg);
        }
        *self.stops.entry(t.stop).or_insert(0) += 1;
        self.histogram.add(t.final_flange_error.0);
    }

    /// The summary; `crlb` is the bound at the desired pose at the cell's noise (mm,
    /// degrees), for the ratios.
    pub fn finish(&self, key: &CellKey, crlb: Option<(f64, f64)>) -> ClosedLoopCell {
        let (converged_rate, converged_ci95) = rate(self.converged, self.trials);
        let (success_rate, success_ci95) = rate(self.successes, self.trials);
        let ratio = |ms: &MeanSquare, bound: Option<f64>| match bound {
            Some(b) if b > 0.0 => (ms.rms().map(|r| r / b), ms.ratio_ci95(b)),
            _ => (None, None),
        };
        let (mm_ratio, mm_ratio_ci) = ratio(&self.estimation_ms_mm, crlb.map(|b| b.0));
        let (deg_ratio, deg_ratio_ci) = ratio(&self.estimation_ms_deg, crlb.map(|b| b.1));
        ClosedLoopCell {
            key: key.clone(),
            trials: self.trials,
            converged: self.converged,
            converged_rate,
            converged_ci95,
            successes: self.successes,
            success_rate,
            success_ci95,
            steps_median: self.steps.quantile(0.5),
            steps_median_ci95: self.steps.quantile_ci95(0.5),
            steps_p95: self.steps.quantile(0.95),
            steps_p95_ci95: self.steps.quantile_ci95(0.95),
            reached_true_tolerance: self.time_to_true.len(),
            time_to_true_tolerance_s_median: self.time_to_true.quantile(0.5),
            time_to_true_tolerance_s_median_ci95: self.time_to_true.quantile_ci95(0.5),
            time_to_true_tolerance_s_p95: self.time_to_true.quantile(0.95),
            time_to_true_tolerance_s_p95_ci95: self.time_to_true.quantile_ci95(0.95),
            final_true_error_mm_median: self.true_mm.quantile(0.5),
            final_true_error_mm_median_ci95: self.true_mm.quantile_ci95(0.5),
            final_true_error_mm_p95: self.true_mm.quantile(0.95),
            final_true_error_mm_p95_ci95: self.true_mm.quantile_ci95(0.95),
            final_true_error_deg_median: self.true_deg.quantile(0.5),
            final_true_error_deg_median_ci95: self.true_deg.quantile_ci95(0.5),
            final_true_error_deg_p95: self.true_deg.quantile(0.95),
            final_true_error_deg_p95_ci95: self.true_deg.quantile_ci95(0.95),
            final_flange_error_mm_median: self.final_mm.quantile(0.5),
            final_flange_error_mm_median_ci95: self.final_mm.quantile_ci95(0.5),
            final_flange_error_mm_p95: self.final_mm.quantile(0.95),
            final_flange_error_mm_p95_ci95: self.final_mm.quantile_ci95(0.95),
            final_flange_error_deg_median: self.final_deg.quantile(0.5),
            final_flange_error_deg_median_ci95: self.final_deg.quantile_ci95(0.5),
            final_flange_error_deg_p95: self.final_deg.quantile(0.95),
            final_flange_error_deg_p95_ci95: self.final_deg.quantile_ci95(0.95),
            rms_estimation_error_mm_median: self.estimation_mm.quantile(0.5),
            rms_estimation_error_mm_median_ci95: self.estimation_mm.quantile_ci95(0.5),
            rms_estimation_error_deg_median: self.estimation_deg.quantile(0.5),
            rms_estimation_error_deg_median_ci95: self.estimation_deg.quantile_ci95(0.5),
            rms_estimation_error_mm: self.estimation_ms_mm.rms(),
            rms_estimation_error_mm_ci95: self.estimation_ms_mm.rms_ci95(),
            rms_estimation_error_deg: self.estimation_ms_deg.rms(),
            rms_estimation_error_deg_ci95: self.estimation_ms_deg.rms_ci95(),
            estimation_error_mm_crlb_ratio: mm_ratio,
            estimation_error_mm_crlb_ratio_ci95: mm_ratio_ci,
            estimation_error_deg_crlb_ratio: deg_ratio,
            estimation_error_deg_crlb_ratio_ci95: deg_ratio_ci,
            stops: self.stops.clone(),
            final_error_histogram: self.histogram.clone(),
        }
    }
}
