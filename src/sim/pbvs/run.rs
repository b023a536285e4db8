//! The loop. One step reads like the paper's Figure 4:
//!
//! 1. **project** the target into the current camera (pixel noise, visibility);
//! 2. **estimate** the pose of the target in the camera (or take the truth);
//! 3. **error** and flange twist from the control law (eq. 24–28 for the paper's law;
//!    IBVS reads the image features, 2½-D the pose and the target origin's image);
//! 4. **joint rates** from the twist (damped least squares, limits, saturation);
//! 5. **move** the robot for one period.
//!
//! With `latency_frames = L` the command computed from frame k is executed at step
//! k + L (the robot holds still for the first L steps); with `control_input` the
//! estimator is told the camera motion each step executed (the EKF predicts with it).
//!
//! The step's state lives in one [`PbvsStep`] whose buffers are reused from step to step;
//! the observer is lent it after every step. A run allocates at its start.

use super::setup::{capture_into, estimate_into, start_run, PbvsRun, PbvsSetup, PoseSource};
use super::{PbvsObserver, PbvsRunEnd, PbvsRunStart, PbvsStep, StopReason, MIN_FEATURES};
use crate::control::camera_twist::camera_twist_from_flange_twist;
use crate::control::features::{normalised_pixel, normalised_point, Depth, PointFeature};
use crate::control::ServoInputs;
use crate::estimate::PoseEstimator;
use crate::geometry::{pose_distance, Pose};
use crate::robot::RobotModel;
use crate::scenario::Scenario;
use crate::sim::rng_from_seed;
use nalgebra::{Point2, Point3, Vector6};
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::time::Instant;

/// Run every run of the experiment, telling `observer` everything as it happens.
pub fn run(scenario: &Scenario, setup: &PbvsSetup, observer: &mut dyn PbvsObserver) -> Result<Vec<PbvsRunEnd>, String> {
    let mut ends = Vec::with_capacity(setup.runs.len());
    for (index, run) in setup.runs.iter().enumerate() {
        ends.push(run_spec(scenario, setup, index, run, observer)?);
    }
    Ok(ends)
}

/// Run `source` in the loop with the section's law, depths, latency and control input
/// ([`PbvsSetup::run_of`]), from `setup.start`, with the scenario's seed. `index` only
/// labels it.
pub fn run_one(
    scenario: &Scenario,
    setup: &PbvsSetup,
    index: usize,
    source: PoseSource,
    observer: &mut dyn PbvsObserver,
) -> Result<PbvsRunEnd, String> {
    run_spec(scenario, setup, index, &setup.run_of(source), observer)
}

/// Run one run as `run` says, from `setup.start`, with the scenario's seed (every run
/// sees the same pixel noise).
pub fn run_spec(
    scenario: &Scenario,
    setup: &PbvsSetup,
    index: usize,
    run: &PbvsRun,
    observer: &mut dyn PbvsObserver,
) -> Result<PbvsRunEnd, String> {
    let mut servo = Servo::new(scenario, setup, index, run)?;
    observer.run_start(&servo.run)?;
    let mut end = PbvsRunEnd {
        steps: 0,
        stop: StopReason::MaxSteps,
    };
    for k in 0..setup.max_steps {
        end.steps = k + 1;
        let stop = servo.step(k);
        observer.step(&servo.run, &servo.state)?;
        if let Some(reason) = stop {
            end.stop = reason;
            break;
        }
    }
    observer.run_end(&servo.run, &end)?;
    Ok(end)
}

/// A desired feature: its normalised image and its depth, estimated and true.
#[derive(Debug, Clone, Copy)]
struct DesiredFeature {
    image: Point2<f64>,
    estimated_depth: f64,
    true_depth: f64,
}

/// One run's loop: what it reads, what it changes, and its scratch space. [`run_spec`]
/// drives it; a caller that wants the steps one by one (a benchmark, a sweep that keeps
/// only metrics) can too: [`Servo::new`], then [`Servo::step`] with k = 0, 1, … until it
/// returns a stop, reading [`Servo::state`] after each.
pub struct Servo<'a> {
    scenario: &'a Scenario,
    setup: &'a PbvsSetup,
    run: PbvsRunStart,
    target: Vec<Point3<f64>>,
    estimator: Option<Box<dyn PoseEstimator>>,
    robot: RobotModel,
    rng: ChaCha8Rng,
    /// The state the observer is lent.
    state: PbvsStep,
    /// Scratch: target points in the camera frame, visible object points, features.
    points_camera: Vec<Point3<f64>>,
    object: Vec<Point3<f64>>,
    features: Vec<PointFeature>,
    /// The desired image of each target point (IBVS), by target index.
    desired: Vec<Option<DesiredFeature>>,
    /// Commands waiting out the latency, oldest first (flange twists, base frame).
    pending: VecDeque<Vector6<f64>>,
    /// Consecutive frames within tolerance so far.
    in_tolerance: usize,
}

impl<'a> Servo<'a> {
    /// A run at its start: the desired image taken and the desired pose estimated from
    /// it (the first random numbers of the scenario's seed), the robot at `setup.start`.
    /// Fails when the estimator cannot read the desired image.
    pub fn new(scenario: &'a Scenario, setup: &'a PbvsSetup, index: usize, run: &PbvsRun) -> Result<Self, String> {
        let target = scenario.target().points3();
        // the same noise for every run: the same seed
        let mut rng = rng_from_seed(scenario.seed);
        let (run, estimator) = start_run(scenario, setup, index, run, &target, &mut rng)?;
        let mut desired = vec![None; target.len()];
        if run.run.law.uses_features() {
            let k = scenario.camera.intrinsics();
            let truth = run.source == PoseSource::Truth;
            for (&id, pixel) in run.desired_observation.ids.iter().zip(&run.desired_observation.pixels) {
                let p_true = run.true_desired_camera_from_target * target[id];
                let p_est = run.desired_camera_from_target * target[id];
                desired[id] = Some(DesiredFeature {
                    // the truth run sees noise-free features
                    image: if truth {
                        normalised_point(&p_true)
                    } else {
                        normalised_pixel(&k, pixel)
                    },
                    estimated_depth: p_est.z,
                    true_depth: p_true.z,
                });
            }
        }
        let n = target.len();
        let latency = run.run.latency_frames;
        Ok(Servo {
            scenario,
            setup,
            run,
            target,
            estimator,
            robot: setup.start.clone(),
            rng,
            state: PbvsStep::default(),
            points_camera: Vec::with_capacity(n),
            object: Vec::with_capacity(n),
            features: Vec::with_capacity(n),
            desired,
            pending: VecDeque::with_capacity(latency + 1),
            in_tolerance: 0,
        })
    }

    /// What is known of the run before its first step.
    pub fn start(&self) -> &PbvsRunStart {
        &self.run
    }

    /// The state of the last step simulated.
    pub fn state(&self) -> &PbvsStep {
        &self.state
    }

    /// Simulate step `k` (the steps of a run are 0, 1, 2, …); `Some(reason)` when the
    /// run stops at it.
    pub fn step(&mut self, k: usize) -> Option<StopReason> {
        let law = self.run.run.law;
        self.read_robot(k);
        // 1. project the target into the current camera
        capture_into(
            self.scenario,
            &self.state.camera_from_target,
            &self.target,
            &mut self.points_camera,
            &mut self.state.observation,
            &mut self.rng,
        );
        let clock = Instant::now();
        // 2. estimate the pose
        let camera_from_target = match self.estimate() {
            Ok(pose) => pose,
            Err(reason) => return Some(reason),
        };
        if law.uses_features() {
            if self.state.observation.len() < MIN_FEATURES {
                return Some(StopReason::FeaturesLost {
                    visible: self.state.observation.len(),
                });
            }
            self.collect_features(&camera_from_target);
        }
        // 3. the control error and the flange twist (eq. 24–28 for the paper's law)
        let control = law.compute(
            &ServoInputs {
                camera_from_target,
                desired_camera_from_target: self.run.desired_camera_from_target,
                flange_from_camera: self.setup.flange_from_camera,
                base_from_flange: self.state.base_from_flange,
                features: &self.features,
            },
            &self.setup.gain,
        );
        // converged: within tolerance on enough frames in a row
        let tolerances = &self.setup.tolerances;
        self.in_tolerance = if tolerances.converged(&control) {
            self.in_tolerance + 1
        } else {
            0
        };
        self.pending.push_back(control.flange_twist_base);
        self.state.control = Some(control);
        self.state.elapsed_ns = clock.elapsed().as_nanos() as u64;
        if tolerances.converged_after(self.in_tolerance) {
            return Some(StopReason::Converged);
        }
        // the command of `latency_frames` frames ago, if there is one yet
        let twist = if self.pending.len() > self.run.run.latency_frames {
            self.pending.pop_front().unwrap_or_else(Vector6::zeros)
        } else {
            Vector6::zeros()
        };
        // 4. joint rates and 5. move for one period
        match self.robot.apply_twist(&twist, self.scenario.period, &self.setup.solver) {
            Ok(m) => {
                if self.run.run.control_input {
                    if let Some(estimator) = self.estimator.as_mut() {
                        let camera_twist = camera_twist_from_flange_twist(
                            &m.achieved_twist_base,
                            &self.state.base_from_flange,
                            &self.setup.flange_from_camera,
                        );
                        estimator.camera_motion(&camera_twist, self.scenario.period);
                    }
                }
                self.state.motion = Some(m);
            }
            Err(e) => return Some(StopReason::RobotFailed { message: e.to_string() }),
        }
        None
    }

    /// Where the robot is at step `k` (forward kinematics) and what that means: the true
    /// camera and target poses, the true error; the rest of the state is cleared.
    fn read_robot(&mut self, k: usize) {
        let s = &mut self.state;
        s.step = k;
        s.time = k as f64 * self.scenario.period;
        s.q.clear();
        s.q.extend_from_slice(self.robot.joint_positions());
        s.controller_q.clear();
        s.controller_q.extend_from_slice(self.robot.controller_positions());
        s.base_from_flange = self.robot.base_from_flange();
        s.base_from_camera = s.base_from_flange * self.setup.flange_from_camera;
        s.camera_from_target = s.base_from_camera.inverse() * self.setup.base_from_target;
        s.true_error = pose_distance(&s.base_from_flange, &self.run.desired_base_from_flange);
        s.estimate = None;
        s.control = None;
        s.motion = None;
        s.elapsed_ns = 0;
    }

    /// The pose in the loop: the truth, or the estimator's on this frame.
    fn estimate(&mut self) -> Result<Pose, StopReason> {
        let s = &mut self.state;
        let Some(estimator) = self.estimator.as_mut() else {
            return Ok(s.camera_from_target);
        };
        if s.observation.len() < MIN_FEATURES {
            return Err(StopReason::FeaturesLost {
                visible: s.observation.len(),
            });
        }
        match estimate_into(
            estimator.as_mut(),
            self.scenario,
            &self.target,
            &s.observation,
            &mut self.object,
        ) {
            Ok(e) => {
                s.estimate = Some(e);
                Ok(e.camera_from_target)
            }
            Err(e) => Err(StopReason::EstimationFailed { message: e.to_string() }),
        }
    }

    /// The visible features against their desired images, with the run's depths: the
    /// measured pixels (the true projections for the truth run), depths from the pose in
    /// the loop or the true ones.
    fn collect_features(&mut self, camera_from_target: &Pose) {
        let k = self.scenario.camera.intrinsics();
        let truth = self.run.source == PoseSource::Truth;
        let obs = &self.state.observation;
        self.features.clear();
        for (&id, pixel) in obs.ids.iter().zip(&obs.pixels) {
            let Some(d) = self.desired[id] else {
                continue;
            };
            let p_true = self.state.camera_from_target * self.target[id];
            let (current_depth, desired_depth) = match self.run.run.depth {
                Depth::Estimated => ((camera_from_target * self.target[id]).z, d.estimated_depth),
                Depth::True => (p_true.z, d.true_depth),
            };
            self.features.push(PointFeature {
                id,
                current: if truth {
                    normalised_point(&p_true)
                } else {
                    normalised_pixel(&k, pixel)
                },
                current_depth,
                desired: d.image,
                desired_depth,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    /// An observer that keeps nothing but counts.
    struct Count(usize);
    impl PbvsObserver for Count {
        fn run_start(&mut self, _: &PbvsRunStart) -> Result<(), String> {
            Ok(())
        }
        fn step(&mut self, _: &PbvsRunStart, _: &PbvsStep) -> Result<(), String> {
            self.0 += 1;
            Ok(())
        }
        fn run_end(&mut self, _: &PbvsRunStart, _: &PbvsRunEnd) -> Result<(), String> {
            Ok(())
        }
    }

    #[test]
    fn run_one_is_the_run_of_the_whole_experiment() {
        let text = include_str!("../../../scenarios/compare_pbvs_estimators.json");
        let s = Scenario::from_json(text, "compare_pbvs_estimators.json").unwrap();
        let setup = super::super::setup(&s, s.pbvs.as_ref().unwrap(), "x").unwrap();
        let mut all = Count(0);
        let ends = run(&s, &setup, &mut all).unwrap();
        assert_eq!(all.0, ends.iter().map(|e| e.steps).sum::<usize>());
        for (i, r) in setup.runs.iter().enumerate() {
            let mut one = Count(0);
            let end = run_one(&s, &setup, i, r.source, &mut one).unwrap();
            assert_eq!(end, ends[i]);
            assert_eq!(one.0, end.steps);
        }
    }
}
