//! The closed PBVS loop (the paper's Figures 11–16).
//!
//! - [`setup`](mod@setup): a resolved scenario section → [`PbvsSetup`] (what is fixed for
//!   the experiment), and each run's start (the desired image and the desired pose).
//! - [`run`](mod@run): the loop itself, one step as the paper's Figure 4: project →
//!   estimate → error → joint rates → move.
//!
//! The desired image is taken at the desired configuration (with the same pixel noise)
//! and the desired pose estimated from it by the run's estimator (the EKF's by its
//! initialising estimator), as a real system would. Each estimator in the scenario is a
//! separate run from the same start with the same seed; `include_truth` adds a run with
//! the true pose in the loop. A run stops when the control error is within tolerance,
//! at the step limit, when fewer than [`MIN_FEATURES`] features remain in view, or when
//! the estimator fails — with the reason recorded, never a NaN.
//!
//! The loop tells a [`PbvsObserver`] everything as it happens, lending it the step's
//! state ([`PbvsStep`]); the state's buffers are reused from step to step, and what only
//! a drawing needs (the arm's link frames) is computed on request
//! ([`PbvsSetup::link_frames`]).

pub mod run;
pub mod setup;

pub use crate::scenario::pbvs::MAX_LINKS;
pub use run::{run, run_one, run_spec, Servo};
pub use setup::{setup, PbvsRun, PbvsSetup, PoseSource};

use crate::camera::Observation;
use crate::control::ControlOutput;
use crate::estimate::PoseEstimate;
use crate::geometry::Pose;
use crate::robot::MotionReport;
use serde::Serialize;
use std::fmt;

/// The fewest features an estimator-driven run goes on with.
pub const MIN_FEATURES: usize = 4;

/// Why a run stopped.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "reason", rename_all = "kebab-case")]
pub enum StopReason {
    /// The control error fell within the tolerances.
    Converged,
    /// The step limit was reached.
    MaxSteps,
    /// Too few features remained in the image.
    FeaturesLost {
        /// Features still visible.
        visible: usize,
    },
    /// The estimator returned an error.
    EstimationFailed {
        /// Its message.
        message: String,
    },
    /// The robot could not move (a solve or integration error).
    RobotFailed {
        /// Its message.
        message: String,
    },
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopReason::Converged => write!(f, "converged"),
            StopReason::MaxSteps => write!(f, "step limit reached"),
            StopReason::FeaturesLost { visible } => {
                write!(f, "features lost: {visible} in view, {MIN_FEATURES} needed")
            }
            StopReason::EstimationFailed { message } => write!(f, "estimation failed: {message}"),
            StopReason::RobotFailed { message } => write!(f, "robot failed: {message}"),
        }
    }
}

/// What is known about a run before its first step.
#[derive(Debug, Clone)]
pub struct PbvsRunStart {
    /// Index of the run.
    pub index: usize,
    /// What is in the loop (also `run.source`).
    pub source: PoseSource,
    /// The run: its name, law, depths, latency and control input.
    pub run: PbvsRun,
    /// The desired image (noisy features of the desired configuration).
    pub desired_observation: Observation,
    /// The desired pose the controller uses (estimated from the desired image).
    pub desired_camera_from_target: Pose,
    /// The true desired pose.
    pub true_desired_camera_from_target: Pose,
    /// The desired flange pose.
    pub desired_base_from_flange: Pose,
}

/// One step of the loop, as the observer is lent it.
#[derive(Debug, Clone)]
pub struct PbvsStep {
    /// Step index, from 0.
    pub step: usize,
    /// Simulated time (s).
    pub time: f64,
    /// DH joint angles (rad; empty for the free flyer).
    pub q: Vec<f64>,
    /// Controller joint angles (rad; empty for the free flyer).
    pub controller_q: Vec<f64>,
    /// The true flange pose (forward kinematics).
    pub base_from_flange: Pose,
    /// The true camera pose.
    pub base_from_camera: Pose,
    /// The true pose of the target in the camera frame.
    pub camera_from_target: Pose,
    /// The measured features.
    pub observation: Observation,
    /// The estimate used, or `None` when the truth is in the loop or estimation failed.
    pub estimate: Option<PoseEstimate>,
    /// The control law's output, when it ran.
    pub control: Option<ControlOutput>,
    /// What the robot did (not on the last step of a run).
    pub motion: Option<MotionReport>,
    /// True distance (m) and angle (rad) from the flange to its desired pose.
    pub true_error: (f64, f64),
    /// Wall time of estimation and control (ns); not deterministic.
    pub elapsed_ns: u64,
}

impl Default for PbvsStep {
    /// Step 0 at time 0, every pose the identity, nothing measured, estimated or moved.
    fn default() -> Self {
        PbvsStep {
            step: 0,
            time: 0.0,
            q: Vec::new(),
            controller_q: Vec::new(),
            base_from_flange: Pose::identity(),
            base_from_camera: Pose::identity(),
            camera_from_target: Pose::identity(),
            observation: Observation::default(),
            estimate: None,
            control: None,
            motion: None,
            true_error: (0.0, 0.0),
            elapsed_ns: 0,
        }
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PbvsRunEnd {
    /// Steps simulated.
    pub steps: usize,
    /// Why it stopped.
    pub stop: StopReason,
}

/// A sink for the loop's state: told of each run's start, each step, each run's end.
pub trait PbvsObserver {
    /// A run begins.
    fn run_start(&mut self, run: &PbvsRunStart) -> Result<(), String>;
    /// A step was simulated. The state is lent: its buffers are reused for the next step.
    fn step(&mut self, run: &PbvsRunStart, step: &PbvsStep) -> Result<(), String>;
    /// A run ended.
    fn run_end(&mut self, run: &PbvsRunStart, end: &PbvsRunEnd) -> Result<(), String>;
}
