//! Claim 3: "the better pose estimation technique has the better response in PBVS".
//!
//! The closed loop of the paper (its arm, law and gain; `compare_pbvs_estimators.json`,
//! 2 mm / 0.3° on 3 consecutive frames) is closed with each estimator, the EKF with and
//! without the commanded camera motion as its control input, and the true pose, from the
//! random starts of a closed-loop sweep ([`crate::sim::sweep`]: the same starts as
//! `vservo sweep` draws from the same seed and spread), at several pixel noise levels.
//! Every estimator of a start and noise level sees the same pixel noise (the same seed),
//! so differences between estimators are not differences of luck. Two experiments:
//!
//! - **to the stop**: the loop as it runs, stopping when its (estimated) error is within
//!   tolerance; success rate, steps to converge, the true flange error at the stop, and
//!   the jitter of the joint rates over the last [`ServoStudyConfig::jitter_window`]
//!   steps ([`super::measures::JitterWindow`]);
//! - **settled**: the same loop with the stop switched off, run for
//!   [`SettleConfig::steps`] steps (long past convergence: the error decays by
//!   (1 − λT) per step), and measured over its last [`SettleConfig::window`] steps: the RMS
//!   true flange error and the joint-rate jitter — the response the tolerance hides —
//!   with one desired image and with several averaged (which divides the desired-pose
//!   bias by about √K), to see how much of the error the desired image makes.

use super::measures::JitterWindow;
use super::{median, median_ci95, stream_seed, Stream};
use crate::estimate::Method;
use crate::robot::{ArmRobot, RobotModel};
use crate::sim::metrics::PbvsAccumulator;
use crate::sim::pbvs::{self, PbvsObserver, PbvsRunEnd, PbvsRunStart, PbvsSetup, PbvsStep, PoseSource};
use crate::sim::sweep::{closed_loop, StartsSpec, Sweep, SweepGrid, SweepSpec};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::{BTreeMap, VecDeque};
use std::path::Path;

/// What closes the loop: a pose source and, for the EKF, whether it is told the motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LoopVariant {
    /// Its name in the tables.
    pub name: &'static str,
    /// The estimator, or the truth.
    #[serde(serialize_with = "serialize_source")]
    pub source: PoseSource,
    /// The EKF predicts with the commanded camera motion.
    pub control_input: bool,
}

fn serialize_source<S: serde::Serializer>(s: &PoseSource, ser: S) -> Result<S::Ok, S::Error> {
    ser.serialize_str(s.name())
}

/// The loops of claim 3, in table order.
pub const VARIANTS: [LoopVariant; 8] = [
    LoopVariant {
        name: "truth",
        source: PoseSource::Truth,
        control_input: false,
    },
    LoopVariant {
        name: "posit",
        source: PoseSource::Estimator(Method::Posit),
        control_input: false,
    },
    LoopVariant {
        name: "posit-centroid",
        source: PoseSource::Estimator(Method::PositCentroid),
        control_input: false,
    },
    LoopVariant {
        name: "epnp",
        source: PoseSource::Estimator(Method::Epnp),
        control_input: false,
    },
    LoopVariant {
        name: "epnp-gn",
        source: PoseSource::Estimator(Method::EpnpGn),
        control_input: false,
    },
    LoopVariant {
        name: "sqpnp",
        source: PoseSource::Estimator(Method::Sqpnp),
        control_input: false,
    },
    LoopVariant {
        name: "ekf",
        source: PoseSource::Estimator(Method::Ekf),
        control_input: false,
    },
    LoopVariant {
        name: "ekf-u",
        source: PoseSource::Estimator(Method::Ekf),
        control_input: true,
    },
];

/// The settled experiment's sizes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SettleConfig {
    /// Pixel noise levels (px).
    pub noise_px: Vec<f64>,
    /// Random starts per cell (the first ones of the stop experiment's).
    pub starts: usize,
    /// Steps per run.
    pub steps: usize,
    /// The last steps measured.
    pub window: usize,
    /// Desired images averaged: each value is a cell.
    pub desired_frames: Vec<usize>,
}

/// The sizes of claim 3's study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ServoStudyConfig {
    /// Pixel noise levels (px).
    pub noise_px: Vec<f64>,
    /// Random starts per cell.
    pub starts: usize,
    /// Their spread per joint about the desired configuration (degrees).
    pub spread_deg: f64,
    /// The step limit.
    pub max_steps: usize,
    /// The last steps of a run whose joint-rate jitter is measured.
    pub jitter_window: usize,
    /// The settled experiment.
    pub settle: SettleConfig,
}

impl ServoStudyConfig {
    /// `vservo verdict`'s sizes.
    pub fn standard() -> Self {
        ServoStudyConfig {
            noise_px: vec![0.0, 0.5, 1.0, 2.0],
            starts: 200,
            spread_deg: 30.0,
            max_steps: 300,
            jitter_window: 10,
            settle: SettleConfig {
                noise_px: vec![0.5, 1.0, 2.0],
                starts: 50,
                steps: 200,
                window: 50,
                desired_frames: vec![1, 16],
            },
        }
    }

    /// A few trials (tests).
    pub fn smoke() -> Self {
        ServoStudyConfig {
            noise_px: vec![0.0, 1.0],
            starts: 2,
            spread_deg: 30.0,
            max_steps: 300,
            jitter_window: 10,
            settle: SettleConfig {
                noise_px: vec![1.0],
                starts: 2,
                steps: 150,
                window: 50,
                desired_frames: vec![1, 16],
            },
        }
    }
}

/// One cell of the stop experiment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StopCell {
    /// The loop.
    pub variant: String,
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// Trials.
    pub trials: u64,
    /// Trials that converged (the loop's stop test fired) ÷ trials: the convergence rate
    /// (named before the terms converged / success were fixed; the sweeps' `success_rate`
    /// is the true one).
    pub success_rate: f64,
    /// Its 95 % Wilson interval.
    pub converged_ci95: Option<[f64; 2]>,
    /// Median steps of the converged trials.
    pub steps_median: Option<f64>,
    /// Its 95 % interval from order statistics (`None` below 6 converged trials).
    pub steps_median_ci95: Option<[f64; 2]>,
    /// Median true flange error at the stop (mm), over all trials.
    pub final_error_mm_median: Option<f64>,
    /// Its 95 % interval.
    pub final_error_mm_median_ci95: Option<[f64; 2]>,
    /// Median true flange angle at the stop (degrees).
    pub final_error_deg_median: Option<f64>,
    /// Its 95 % interval.
    pub final_error_deg_median_ci95: Option<[f64; 2]>,
    /// Median joint-rate jitter over the last steps (deg/s).
    pub jitter_deg_s_median: Option<f64>,
    /// Median over the trials of their RMS estimation error (mm; 0 for the truth).
    pub estimation_error_mm_median: Option<f64>,
    /// The same in degrees.
    pub estimation_error_deg_median: Option<f64>,
    /// Median desired-pose bias (mm; 0 for the truth).
    pub desired_bias_mm_median: Option<f64>,
    /// Median desired-pose bias (degrees).
    pub desired_bias_deg_median: Option<f64>,
    /// Trials per stop reason.
    pub stops: BTreeMap<String, u64>,
}

/// One cell of the settled experiment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SettleCell {
    /// The loop.
    pub variant: String,
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// Desired images averaged.
    pub desired_frames: usize,
    /// Trials.
    pub trials: u64,
    /// Trials that stopped before the last step (features lost, an estimator failure).
    pub stopped_early: u64,
    /// Median over the trials of the RMS true flange error over the window (mm).
    pub error_mm_median: Option<f64>,
    /// The same in degrees.
    pub error_deg_median: Option<f64>,
    /// Median joint-rate jitter over the window (deg/s).
    pub jitter_deg_s_median: Option<f64>,
    /// Median RMS estimation error over the run (mm).
    pub estimation_error_mm_median: Option<f64>,
    /// The same in degrees.
    pub estimation_error_deg_median: Option<f64>,
    /// Median desired-pose bias (mm).
    pub desired_bias_mm_median: Option<f64>,
    /// Median desired-pose bias (degrees).
    pub desired_bias_deg_median: Option<f64>,
}

/// What claim 3's study measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ServoStudy {
    /// The loops, in table order.
    pub variants: Vec<LoopVariant>,
    /// The stopping tolerances (mm, degrees) and frames in a row.
    pub tolerance_mm: f64,
    /// The rotation tolerance (degrees).
    pub tolerance_deg: f64,
    /// Frames in a row within both.
    pub consecutive_frames: usize,
    /// The stop experiment: variant-major, then noise.
    pub stop: Vec<StopCell>,
    /// The settled experiment: variant-major, then noise, then desired frames.
    pub settle: Vec<SettleCell>,
}

impl ServoStudy {
    /// The stop cell of `variant` at `noise_px`.
    pub fn stop_cell(&self, variant: &str, noise_px: f64) -> Option<&StopCell> {
        self.stop
            .iter()
            .find(|c| c.variant == variant && c.noise_px == noise_px)
    }

    /// The settled cell of `variant` at `noise_px` with `desired_frames`.
    pub fn settle_cell(&self, variant: &str, noise_px: f64, desired_frames: usize) -> Option<&SettleCell> {
        self.settle
            .iter()
            .find(|c| c.variant == variant && c.noise_px == noise_px && c.desired_frames == desired_frames)
    }
}

/// What one trial measured.
#[derive(Debug, Clone, PartialEq)]
struct LoopTrial {
    converged: bool,
    stop: String,
    steps: usize,
    final_error: (f64, f64),
    jitter_deg_s: Option<f64>,
    estimation_error: Option<(f64, f64)>,
    desired_bias: (f64, f64),
    /// RMS true flange error over the last steps (mm, degrees).
    window_error: Option<(f64, f64)>,
}

/// Keeps the loop's own metrics and, over the last steps, the joint rates and the true
/// errors.
struct TrialObserver {
    metrics: PbvsAccumulator,
    jitter: JitterWindow,
    errors: VecDeque<(f64, f64)>,
    window: usize,
    estimates: usize,
}

impl PbvsObserver for TrialObserver {
    fn run_start(&mut self, run: &PbvsRunStart) -> Result<(), String> {
        self.metrics.run_start(run);
        Ok(())
    }

    fn step(&mut self, _run: &PbvsRunStart, s: &PbvsStep) -> Result<(), String> {
        self.metrics.step(s);
        self.estimates += usize::from(s.estimate.is_some());
        if let Some(m) = &s.motion {
            let deg: Vec<f64> = m.joint_rates.iter().map(|r| r.to_degrees()).collect();
            self.jitter.push(&deg);
        }
        if self.errors.len() == self.window {
            self.errors.pop_front();
        }
        self.errors
            .push_back((s.true_error.0 * 1e3, s.true_error.1.to_degrees()));
        Ok(())
    }

    fn run_end(&mut self, _run: &PbvsRunStart, end: &PbvsRunEnd) -> Result<(), String> {
        self.metrics.run_end(end);
        Ok(())
    }
}

/// The sweep whose starts claim 3 uses, and its grid.
fn loop_sweep(config: &ServoStudyConfig, seed: u64, scenarios_dir: &Path) -> Result<Sweep, String> {
    let mut estimators: Vec<String> = Vec::new();
    for v in VARIANTS {
        let name = v.source.name().to_string();
        if !estimators.contains(&name) {
            estimators.push(name);
        }
    }
    let mut noise = config.noise_px.clone();
    for n in &config.settle.noise_px {
        if !noise.contains(n) {
            noise.push(*n);
        }
    }
    let spec = SweepSpec {
        name: "verdict_servo".into(),
        description: "claim 3 of docs/verdict.md".into(),
        base: super::LOOP_SCENARIO.into(),
        experiment: Default::default(),
        estimators,
        laws: None,
        noise_px: Some(noise),
        outlier_fraction: Some(vec![0.0]),
        starts: Some(StartsSpec {
            random_spread_deg: Some(config.spread_deg),
            count: config.starts.max(config.settle.starts),
        }),
        poses: None,
        max_steps: Some(config.max_steps.max(config.settle.steps)),
        seed: Some(seed),
    };
    Sweep::from_spec(spec, "vservo verdict (claim 3's sweep)", scenarios_dir).map_err(|e| e.to_string())
}

/// How a trial runs: to the stop, or for a fixed number of steps.
#[derive(Debug, Clone, Copy)]
struct TrialPlan {
    variant: LoopVariant,
    noise_px: f64,
    start: usize,
    seed: u64,
    max_steps: usize,
    /// None: stop on the tolerances; Some: never stop before `max_steps`.
    settle_window: Option<usize>,
    jitter_window: usize,
    desired_frames: usize,
}

fn run_trial(sweep: &Sweep, setup_template: &PbvsSetup, plan: &TrialPlan) -> Result<LoopTrial, String> {
    let SweepGrid::ClosedLoop(grid) = &sweep.grid else {
        return Err("internal error: claim 3's sweep is not a closed loop".into());
    };
    let q_deg = closed_loop::draw_start(sweep, grid, plan.start)?;
    let q: Vec<f64> = q_deg.iter().map(|d| d.to_radians()).collect();
    let RobotModel::Arm(desired) = &setup_template.desired else {
        return Err("random starts are for arms".into());
    };
    let arm = desired.arm().clone();
    let (lower, upper) = (arm.limits().lower().to_vec(), arm.limits().upper().to_vec());
    let mut setup = setup_template.clone();
    setup.start = RobotModel::Arm(ArmRobot::new(arm, &q).map_err(|e| format!("start {}: {e}", plan.start))?);
    setup.max_steps = plan.max_steps;
    setup.desired_frames = plan.desired_frames;
    if plan.settle_window.is_some() {
        // never within tolerance for long enough: the run goes on to its last step
        setup.tolerances.consecutive_frames = plan.max_steps + 1;
    }
    let mut scenario = sweep.base.clone();
    scenario.seed = plan.seed;
    scenario.noise.sigma = plan.noise_px;
    scenario.noise.outlier_fraction = 0.0;
    if let PoseSource::Estimator(m) = plan.variant.source {
        scenario.estimators = vec![m];
    }
    let mut run = setup.run_of(plan.variant.source);
    run.control_input = plan.variant.control_input;
    run.name = plan.variant.name.to_string();
    let window = plan.settle_window.unwrap_or(plan.jitter_window);
    let mut observer = TrialObserver {
        metrics: PbvsAccumulator::new(lower, upper).with_true_tolerances(setup.true_tolerances),
        jitter: JitterWindow::new(window),
        errors: VecDeque::with_capacity(window + 1),
        window,
        estimates: 0,
    };
    pbvs::run_spec(&scenario, &setup, 0, &run, &mut observer)?;
    let m = observer
        .metrics
        .runs
        .pop()
        .ok_or("internal error: the run has no metrics")?;
    let n = observer.errors.len().max(1) as f64;
    let window_error = (plan.settle_window.is_some() && !observer.errors.is_empty()).then(|| {
        let (t, r) = observer
            .errors
            .iter()
            .fold((0.0, 0.0), |(t, r), (a, b)| (t + a * a, r + b * b));
        ((t / n).sqrt(), (r / n).sqrt())
    });
    let estimation_error = match plan.variant.source {
        PoseSource::Truth => Some((0.0, 0.0)),
        PoseSource::Estimator(_) if observer.estimates > 0 => {
            Some((m.rms_estimation_error_mm, m.rms_estimation_error_deg))
        }
        PoseSource::Estimator(_) => None,
    };
    Ok(LoopTrial {
        converged: m.converged,
        stop: m.stop.clone(),
        steps: m.steps,
        final_error: (m.final_flange_error_mm, m.final_flange_error_deg),
        jitter_deg_s: observer.jitter.jitter(),
        estimation_error,
        desired_bias: (m.desired_pose_bias_mm, m.desired_pose_bias_deg),
        window_error,
    })
}

/// Run claim 3's study: the loop of [`super::LOOP_SCENARIO`] in `scenarios_dir` (the
/// sweep's base).
pub fn run(config: &ServoStudyConfig, seed: u64, scenarios_dir: &Path) -> Result<ServoStudy, String> {
    let sweep = loop_sweep(config, seed, scenarios_dir)?;
    let SweepGrid::ClosedLoop(grid) = &sweep.grid else {
        return Err("internal error: claim 3's sweep is not a closed loop".into());
    };
    let setup = grid
        .laws
        .first()
        .map(|(_, s)| s.clone())
        .ok_or("internal error: claim 3's sweep has no law")?;
    // every variant of a start and noise level gets the same seed
    let noise_index = |n: f64| sweep.noise_px.iter().position(|&x| x == n).unwrap_or(0) as u64;
    let replicates = sweep.replicates() as u64;
    let trial_seed =
        |n: f64, start: usize| stream_seed(seed, Stream::LoopTrial, noise_index(n) * replicates + start as u64);

    // to the stop
    let mut plans = Vec::new();
    for v in VARIANTS {
        for &n in &config.noise_px {
            for start in 0..config.starts {
                plans.push(TrialPlan {
                    variant: v,
                    noise_px: n,
                    start,
                    seed: trial_seed(n, start),
                    max_steps: config.max_steps,
                    settle_window: None,
                    jitter_window: config.jitter_window,
                    desired_frames: setup.desired_frames,
                });
            }
        }
    }
    let trials: Vec<LoopTrial> = plans
        .par_iter()
        .map(|p| run_trial(&sweep, &setup, p))
        .collect::<Result<_, _>>()?;
    let per_cell = config.starts.max(1);
    let stop = plans
        .chunks(per_cell)
        .zip(trials.chunks(per_cell))
        .map(|(p, t)| stop_cell(&p[0], t))
        .collect();

    // settled
    let s = &config.settle;
    let mut plans = Vec::new();
    for v in VARIANTS {
        for &n in &s.noise_px {
            for &frames in &s.desired_frames {
                for start in 0..s.starts {
                    plans.push(TrialPlan {
                        variant: v,
                        noise_px: n,
                        start,
                        seed: trial_seed(n, start),
                        max_steps: s.steps,
                        settle_window: Some(s.window),
                        jitter_window: s.window,
                        desired_frames: frames,
                    });
                }
            }
        }
    }
    let trials: Vec<LoopTrial> = plans
        .par_iter()
        .map(|p| run_trial(&sweep, &setup, p))
        .collect::<Result<_, _>>()?;
    let per_cell = s.starts.max(1);
    let settle = plans
        .chunks(per_cell)
        .zip(trials.chunks(per_cell))
        .map(|(p, t)| settle_cell(&p[0], s.steps, t))
        .collect();
    Ok(ServoStudy {
        variants: VARIANTS.to_vec(),
        tolerance_mm: setup.tolerances.translation_m * 1e3,
        tolerance_deg: setup.tolerances.rotation_rad.to_degrees(),
        consecutive_frames: setup.tolerances.consecutive_frames,
        stop,
        settle,
    })
}

fn stop_cell(plan: &TrialPlan, trials: &[LoopTrial]) -> StopCell {
    let converged: Vec<&LoopTrial> = trials.iter().filter(|t| t.converged).collect();
    let mut stops = BTreeMap::new();
    for t in trials {
        *stops.entry(t.stop.clone()).or_insert(0) += 1;
    }
    StopCell {
        variant: plan.variant.name.to_string(),
        noise_px: plan.noise_px,
        trials: trials.len() as u64,
        success_rate: converged.len() as f64 / trials.len().max(1) as f64,
        converged_ci95: crate::stats::wilson_ci95(converged.len() as u64, trials.len() as u64),
        steps_median: median(converged.iter().map(|t| t.steps as f64)),
        steps_median_ci95: median_ci95(converged.iter().map(|t| t.steps as f64)),
        final_error_mm_median: median(trials.iter().map(|t| t.final_error.0)),
        final_error_mm_median_ci95: median_ci95(trials.iter().map(|t| t.final_error.0)),
        final_error_deg_median: median(trials.iter().map(|t| t.final_error.1)),
        final_error_deg_median_ci95: median_ci95(trials.iter().map(|t| t.final_error.1)),
        jitter_deg_s_median: median(trials.iter().filter_map(|t| t.jitter_deg_s)),
        estimation_error_mm_median: median(trials.iter().filter_map(|t| t.estimation_error.map(|e| e.0))),
        estimation_error_deg_median: median(trials.iter().filter_map(|t| t.estimation_error.map(|e| e.1))),
        desired_bias_mm_median: median(trials.iter().map(|t| t.desired_bias.0)),
        desired_bias_deg_median: median(trials.iter().map(|t| t.desired_bias.1)),
        stops,
    }
}

fn settle_cell(plan: &TrialPlan, steps: usize, trials: &[LoopTrial]) -> SettleCell {
    SettleCell {
        variant: plan.variant.name.to_string(),
        noise_px: plan.noise_px,
        desired_frames: plan.desired_frames,
        trials: trials.len() as u64,
        stopped_early: trials.iter().filter(|t| t.steps < steps).count() as u64,
        error_mm_median: median(trials.iter().filter_map(|t| t.window_error.map(|e| e.0))),
        error_deg_median: median(trials.iter().filter_map(|t| t.window_error.map(|e| e.1))),
        jitter_deg_s_median: median(trials.iter().filter_map(|t| t.jitter_deg_s)),
        estimation_error_mm_median: median(trials.iter().filter_map(|t| t.estimation_error.map(|e| e.0))),
        estimation_error_deg_median: median(trials.iter().filter_map(|t| t.estimation_error.map(|e| e.1))),
        desired_bias_mm_median: median(trials.iter().map(|t| t.desired_bias.0)),
        desired_bias_deg_median: median(trials.iter().map(|t| t.desired_bias.1)),
    }
}
