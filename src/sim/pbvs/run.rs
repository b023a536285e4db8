//! The loop. One step reads like the paper's Figure 4:
//!
//! 1. **project** the target into the current camera (pixel noise, visibility);
//! 2. **estimate** the pose of the target in the camera (or take the truth);
//! 3. **error** and flange twist from the control law (eq. 24–28 for the paper's law);
//! 4. **joint rates** from the twist (damped least squares, limits, saturation);
//! 5. **move** the robot for one period.
//!
//! The step's state lives in one [`PbvsStep`] whose buffers are reused from step to step;
//! the observer is lent it after every step. A run allocates once, at its start.

use super::setup::{capture_into, estimate_into, start_run, PbvsSetup, PoseSource};
use super::{PbvsObserver, PbvsRunEnd, PbvsRunStart, PbvsStep, StopReason, MIN_FEATURES};
use crate::control::ServoInputs;
use crate::estimate::PoseEstimator;
use crate::geometry::{pose_distance, Pose};
use crate::robot::RobotModel;
use crate::scenario::Scenario;
use crate::sim::rng_from_seed;
use nalgebra::Point3;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// Run every run of the experiment, telling `observer` everything as it happens.
pub fn run(scenario: &Scenario, setup: &PbvsSetup, observer: &mut dyn PbvsObserver) -> Result<Vec<PbvsRunEnd>, String> {
    let mut ends = Vec::with_capacity(setup.runs.len());
    for (index, &source) in setup.runs.iter().enumerate() {
        ends.push(run_one(scenario, setup, index, source, observer)?);
    }
    Ok(ends)
}

/// Run one run: `source` in the loop, from `setup.start`, with the scenario's seed (every
/// run sees the same pixel noise). `index` only labels it.
pub fn run_one(
    scenario: &Scenario,
    setup: &PbvsSetup,
    index: usize,
    source: PoseSource,
    observer: &mut dyn PbvsObserver,
) -> Result<PbvsRunEnd, String> {
    let target = scenario.target().points3();
    // the same noise for every run: the same seed
    let mut rng = rng_from_seed(scenario.seed);
    let (start, estimator) = start_run(scenario, setup, index, source, &target, &mut rng)?;
    observer.run_start(&start)?;
    let mut servo = Servo::new(scenario, setup, &start, &target, estimator, rng);
    let mut end = PbvsRunEnd {
        steps: 0,
        stop: StopReason::MaxSteps,
    };
    for k in 0..setup.max_steps {
        end.steps = k + 1;
        let stop = servo.step(k);
        observer.step(&start, &servo.state)?;
        if let Some(reason) = stop {
            end.stop = reason;
            break;
        }
    }
    observer.run_end(&start, &end)?;
    Ok(end)
}

/// One run's loop: what it reads, what it changes, and its scratch space.
struct Servo<'a> {
    scenario: &'a Scenario,
    setup: &'a PbvsSetup,
    run: &'a PbvsRunStart,
    target: &'a [Point3<f64>],
    estimator: Option<Box<dyn PoseEstimator>>,
    robot: RobotModel,
    rng: ChaCha8Rng,
    /// The state the observer is lent.
    state: PbvsStep,
    /// Scratch: target points in the camera frame, visible object points.
    points_camera: Vec<Point3<f64>>,
    object: Vec<Point3<f64>>,
    /// Consecutive frames within tolerance so far.
    in_tolerance: usize,
}

impl<'a> Servo<'a> {
    fn new(
        scenario: &'a Scenario,
        setup: &'a PbvsSetup,
        run: &'a PbvsRunStart,
        target: &'a [Point3<f64>],
        estimator: Option<Box<dyn PoseEstimator>>,
        rng: ChaCha8Rng,
    ) -> Self {
        Servo {
            scenario,
            setup,
            run,
            target,
            estimator,
            robot: setup.start.clone(),
            rng,
            state: PbvsStep::default(),
            points_camera: Vec::with_capacity(target.len()),
            object: Vec::with_capacity(target.len()),
            in_tolerance: 0,
        }
    }

    /// Simulate step `k`; `Some(reason)` when the run stops at it.
    fn step(&mut self, k: usize) -> Option<StopReason> {
        self.read_robot(k);
        // 1. project the target into the current camera
        capture_into(
            self.scenario,
            &self.state.camera_from_target,
            self.target,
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
        // 3. the control error and the flange twist (eq. 24–28)
        let control = self.setup.law.compute(
            &ServoInputs {
                camera_from_target,
                desired_camera_from_target: self.run.desired_camera_from_target,
                flange_from_camera: self.setup.flange_from_camera,
                base_from_flange: self.state.base_from_flange,
                features: &[],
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
        let twist = control.flange_twist_base;
        self.state.control = Some(control);
        self.state.elapsed_ns = clock.elapsed().as_nanos() as u64;
        if tolerances.converged_after(self.in_tolerance) {
            return Some(StopReason::Converged);
        }
        // 4. joint rates and 5. move for one period
        match self.robot.apply_twist(&twist, self.scenario.period, &self.setup.solver) {
            Ok(m) => self.state.motion = Some(m),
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
            self.target,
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
        for (i, &source) in setup.runs.iter().enumerate() {
            let mut one = Count(0);
            let end = run_one(&s, &setup, i, source, &mut one).unwrap();
            assert_eq!(end, ends[i]);
            assert_eq!(one.0, end.steps);
        }
    }
}
