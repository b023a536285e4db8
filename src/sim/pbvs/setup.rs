//! Scenario → experiment: the [`PbvsSetup`] built from a validated `pbvs` section
//! ([`crate::scenario::pbvs::resolve`] checks it), and the start of each run: the desired
//! image and the desired pose the controller will use.

use super::PbvsRunStart;
use crate::camera::Observation;
use crate::control::features::Depth;
use crate::control::{ControlLaw, Gain, JointRateSolver, Tolerances};
use crate::estimate::{ekf::EkfInit, make_estimator, EstimateError, Method, PoseEstimate, PoseEstimator};
use crate::geometry::Pose;
use crate::robot::RobotModel;
pub use crate::scenario::pbvs::{PbvsRun, PoseSource};
use crate::scenario::{PbvsSpec, Scenario, ScenarioError};
use nalgebra::Point3;
use rand::Rng;

/// Everything fixed for a PBVS experiment, built from a scenario.
#[derive(Debug, Clone)]
pub struct PbvsSetup {
    /// The robot at its start configuration.
    pub start: RobotModel,
    /// The robot at its desired configuration.
    pub desired: RobotModel,
    /// The eye-in-hand mount T_C^E.
    pub flange_from_camera: Pose,
    /// The target in the base frame.
    pub base_from_target: Pose,
    /// The section's control law (each run has its own, in `runs`).
    pub law: ControlLaw,
    /// The section's IBVS depths.
    pub depth: Depth,
    /// The section's latency (frames).
    pub latency_frames: usize,
    /// The section's control input to the EKF.
    pub control_input: bool,
    /// Its gain.
    pub gain: Gain,
    /// The joint-rate solve.
    pub solver: JointRateSolver,
    /// Stopping tolerances.
    pub tolerances: Tolerances,
    /// The tolerances of success, on the true pose (the metrics' `success`).
    pub true_tolerances: crate::scenario::pbvs::TrueTolerances,
    /// The step limit.
    pub max_steps: usize,
    /// Desired images averaged (pixel by pixel) before the desired pose is estimated.
    pub desired_frames: usize,
    /// The runs, in order.
    pub runs: Vec<PbvsRun>,
}

/// Build the experiment from a scenario; errors name the field (a validated scenario
/// has none).
pub fn setup(scenario: &Scenario, spec: &PbvsSpec, file: &str) -> Result<PbvsSetup, ScenarioError> {
    let r = crate::scenario::pbvs::resolve(scenario, spec, file)?;
    Ok(PbvsSetup {
        start: r.start,
        desired: r.desired,
        flange_from_camera: r.flange_from_camera,
        base_from_target: r.base_from_target,
        law: r.law,
        depth: r.depth,
        latency_frames: r.latency_frames,
        control_input: r.control_input,
        gain: r.gain,
        solver: r.solver,
        tolerances: r.tolerances,
        true_tolerances: r.true_tolerances,
        max_steps: r.max_steps,
        desired_frames: r.desired_frames,
        runs: r.runs,
    })
}

impl PbvsSetup {
    /// A run of `source` with the section's law, depths, latency and control input,
    /// named after the source.
    pub fn run_of(&self, source: PoseSource) -> PbvsRun {
        PbvsRun::named_after_source(source, self.law, self.depth, self.latency_frames, self.control_input)
    }

    /// The true desired pose of the target in the camera frame.
    pub fn desired_camera_from_target(&self) -> Pose {
        (self.desired.base_from_flange() * self.flange_from_camera).inverse() * self.base_from_target
    }

    /// The number of moving frames drawn for the robot: the arm's links, 1 for the free
    /// flyer.
    pub fn link_count(&self) -> usize {
        match &self.start {
            RobotModel::Arm(a) => a.arm().dof(),
            RobotModel::FreeFlyer(_) => 1,
        }
    }

    /// The frames to draw at a step (base … flange): the arm's link frames at the step's
    /// joint angles, or `[base, flange]` for the free flyer. Computed on request — the
    /// loop itself never needs them.
    pub fn link_frames(&self, step: &super::PbvsStep) -> Vec<Pose> {
        match &self.start {
            RobotModel::Arm(a) if step.q.len() == a.arm().dof() => a.arm().link_frames(&step.q),
            _ => vec![Pose::identity(), step.base_from_flange],
        }
    }
}

/// The one-shot estimator that reads the desired image for a run.
fn desired_estimator(scenario: &Scenario, method: Method) -> Box<dyn PoseEstimator> {
    let one_shot = match method {
        Method::Ekf => match scenario.estimator_params.ekf.init {
            EkfInit::Epnp => Method::Epnp,
            EkfInit::Posit => Method::Posit,
        },
        m => m,
    };
    make_estimator(one_shot, &scenario.estimator_params, scenario.period)
}

/// Project the target with the camera at `camera_from_target` into `obs`;
/// `points_camera` is scratch space.
pub(super) fn capture_into(
    scenario: &Scenario,
    camera_from_target: &Pose,
    target: &[Point3<f64>],
    points_camera: &mut Vec<Point3<f64>>,
    obs: &mut Observation,
    rng: &mut impl Rng,
) {
    points_camera.clear();
    points_camera.extend(target.iter().map(|p| camera_from_target * p));
    obs.capture_into(&scenario.camera, points_camera, &scenario.noise, rng);
}

/// Estimate from an observation; `object` is scratch space for the visible points.
pub(super) fn estimate_into(
    estimator: &mut dyn PoseEstimator,
    scenario: &Scenario,
    target: &[Point3<f64>],
    obs: &Observation,
    object: &mut Vec<Point3<f64>>,
) -> Result<PoseEstimate, EstimateError> {
    object.clear();
    object.extend(obs.ids.iter().map(|&i| target[i]));
    estimator.estimate(&scenario.camera.intrinsics(), object, &obs.pixels)
}

/// The desired image: `frames` noisy images taken at the desired pose, averaged feature
/// by feature (over the frames that see it). One frame is the image itself.
fn desired_image(
    scenario: &Scenario,
    frames: usize,
    camera_from_target: &Pose,
    target: &[Point3<f64>],
    rng: &mut impl Rng,
) -> Observation {
    let mut scratch = Vec::with_capacity(target.len());
    let mut frame = Observation::default();
    capture_into(scenario, camera_from_target, target, &mut scratch, &mut frame, rng);
    if frames <= 1 {
        return frame;
    }
    let mut sum = vec![(nalgebra::Vector2::zeros(), 0usize, false); target.len()];
    for k in 0..frames {
        if k > 0 {
            capture_into(scenario, camera_from_target, target, &mut scratch, &mut frame, rng);
        }
        for (&id, p) in frame.ids.iter().zip(&frame.pixels) {
            sum[id].0 += p.coords;
            sum[id].1 += 1;
        }
        for &id in &frame.outliers {
            sum[id].2 = true;
        }
    }
    let mut out = Observation::default();
    for (id, (s, n, outlier)) in sum.iter().enumerate().filter(|(_, (_, n, _))| *n > 0) {
        out.ids.push(id);
        out.pixels.push(nalgebra::Point2::from(s / *n as f64));
        if *outlier {
            out.outliers.push(id);
        }
    }
    out
}

/// A run's start: the desired image (the first frame drawn from `rng`), the desired
/// pose estimated from it, and the estimator for the loop (`None` for the truth).
pub(super) fn start_run(
    scenario: &Scenario,
    setup: &PbvsSetup,
    index: usize,
    run: &PbvsRun,
    target: &[Point3<f64>],
    rng: &mut impl Rng,
) -> Result<(PbvsRunStart, Option<Box<dyn PoseEstimator>>), String> {
    let source = run.source;
    let true_desired = setup.desired_camera_from_target();
    let mut scratch = Vec::with_capacity(target.len());
    let desired_observation = desired_image(scenario, setup.desired_frames, &true_desired, target, rng);
    let (estimator, desired_camera_from_target) = match source {
        PoseSource::Truth => (None, true_desired),
        PoseSource::Estimator(m) => {
            let desired = estimate_into(
                desired_estimator(scenario, m).as_mut(),
                scenario,
                target,
                &desired_observation,
                &mut scratch,
            )
            .map_err(|e| format!("{m}: the desired image: {e}"))?;
            (
                Some(make_estimator(m, &scenario.estimator_params, scenario.period)),
                desired.camera_from_target,
            )
        }
    };
    let start = PbvsRunStart {
        index,
        source,
        run: run.clone(),
        desired_observation,
        desired_camera_from_target,
        true_desired_camera_from_target: true_desired,
        desired_base_from_flange: setup.desired.base_from_flange(),
    };
    Ok((start, estimator))
}
