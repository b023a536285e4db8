//! Shared by the fuzz target and tests/fuzz_regressions.rs (which replays the crashes).
//!
//! A scenario the parser accepts runs its whole experiment, to the end the loop itself
//! decides (converged, step limit, features lost, estimator or robot failure), with the
//! invariants checked at every step: finite joint angles within the limits, finite
//! estimates, control outputs and motion reports, finite pixels. The only bound is a
//! work budget: a valid scenario may ask for up to 10⁶ frames of 10⁴ points (the
//! validation limits), seconds of work per input, which would starve the fuzzer; such
//! scenarios run with their step count (or duration) cut to the budget, the rest of the
//! loop unchanged (RANSAC's samples count in the budget: see [`frame_cost`]).
use vservo::estimate::Method;
use vservo::geometry::pose_is_finite;
use vservo::robot::RobotModel;
use vservo::scenario::Scenario;
use vservo::sim::pbvs::{self, PbvsObserver, PbvsRunEnd, PbvsRunStart, PbvsStep};
use vservo::sim::pose_estimation;

/// Point-steps (target points × frames × runs) one input may cost: up to about a second of
/// work (an estimate costs 0.4–4 µs per point; the slowest input of the 2026-12-20
/// campaign, 9 points, 7 estimators and 2 777 frames at σ = 200 px, took 0.7 s of CPU).
pub const WORK_BUDGET: usize = 200_000;

/// Limits' tolerance (rad): the loop stops joints exactly on their limits; the DH ↔
/// controller round trip costs a few ulps.
const LIMIT_TOLERANCE: f64 = 1e-9;

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

struct Checked {
    /// Position limits (controller angles) of the arm, empty for the free flyer.
    lower: Vec<f64>,
    upper: Vec<f64>,
    steps: usize,
}

impl PbvsObserver for Checked {
    fn run_start(&mut self, run: &PbvsRunStart) -> Result<(), String> {
        assert!(pose_is_finite(&run.desired_camera_from_target));
        assert!(pose_is_finite(&run.true_desired_camera_from_target));
        Ok(())
    }
    fn step(&mut self, _run: &PbvsRunStart, step: &PbvsStep) -> Result<(), String> {
        self.steps += 1;
        assert!(step.time.is_finite());
        assert!(
            finite(&step.q) && finite(&step.controller_q),
            "joint angles {:?}",
            step.q
        );
        for (j, c) in step.controller_q.iter().enumerate() {
            assert!(
                *c >= self.lower[j] - LIMIT_TOLERANCE && *c <= self.upper[j] + LIMIT_TOLERANCE,
                "J{} at {c} rad, outside [{}, {}]",
                j + 1,
                self.lower[j],
                self.upper[j]
            );
        }
        assert!(pose_is_finite(&step.base_from_camera) && pose_is_finite(&step.camera_from_target));
        assert!(step
            .observation
            .pixels
            .iter()
            .all(|p| p.x.is_finite() && p.y.is_finite()));
        if let Some(e) = &step.estimate {
            assert!(pose_is_finite(&e.camera_from_target));
            assert!(e.reprojection_rms_px.is_none_or(f64::is_finite));
        }
        if let Some(c) = &step.control {
            assert!(finite(c.error.as_slice()) && finite(c.flange_twist_base.as_slice()));
            assert!(c.translation_error_m.is_finite() && c.rotation_error_rad.is_finite());
        }
        if let Some(m) = &step.motion {
            assert!(finite(&m.joint_rates) && finite(&m.controller_rates));
            assert!(
                m.saturation_scale > 0.0 && m.saturation_scale <= 1.0,
                "{}",
                m.saturation_scale
            );
            assert!(finite(m.achieved_twist_base.as_slice()) && finite(m.least_squares_residual.as_slice()));
        }
        assert!(step.true_error.0.is_finite() && step.true_error.1.is_finite());
        Ok(())
    }
    fn run_end(&mut self, _run: &PbvsRunStart, end: &PbvsRunEnd) -> Result<(), String> {
        assert!(end.steps >= 1);
        Ok(())
    }
}

/// The worst-case work of one frame, in point-steps: every run (each estimator, and the
/// run with the true pose) handles every point once, and RANSAC scores every point once
/// per sample, up to `ransac.max_iterations` samples (up to 10⁶: counting RANSAC as one
/// pass let a 40-point scenario at its iteration limit take 21 s).
pub fn frame_cost(scenario: &Scenario) -> usize {
    let points = scenario.target().points3().len().max(1);
    let ransac = scenario.estimator_params.ransac.max_iterations;
    let passes: usize = 1 + scenario
        .estimators
        .iter()
        .map(|m| if *m == Method::Ransac { 1 + ransac } else { 1 })
        .sum::<usize>()
        .max(1);
    points.saturating_mul(passes)
}

/// The scenario with its length cut so that it costs at most [`WORK_BUDGET`] point-steps
/// (at least one frame). When a single frame would exceed it, RANSAC's iteration limit is
/// lowered until the frame fits (or to one sample): the one place where the budget
/// changes an estimator rather than the experiment's length.
pub fn within_budget(scenario: &Scenario) -> Scenario {
    let mut s = scenario.clone();
    while frame_cost(&s) > WORK_BUDGET && s.estimator_params.ransac.max_iterations > 1 {
        s.estimator_params.ransac.max_iterations /= 2;
    }
    let frames = WORK_BUDGET / frame_cost(&s);
    let too_long = s.pose_estimation_steps() > frames;
    let period = s.period;
    if let Some(pe) = s.pose_estimation.as_mut().filter(|_| too_long) {
        pe.duration = period * frames.saturating_sub(1) as f64;
    }
    if let Some(spec) = s.pbvs.as_mut() {
        spec.max_steps = spec.max_steps.min(frames.max(1));
    }
    s
}

/// Run a valid scenario's whole experiment, checking the invariants at every step.
pub fn run_whole(scenario: &Scenario) {
    let scenario = within_budget(scenario);
    if scenario.pose_estimation.is_some() {
        let frames = scenario.pose_estimation_steps();
        let mut seen = 0;
        let n = pose_estimation::run(&scenario, &mut |state| {
            seen += 1;
            assert!(pose_is_finite(&state.camera_from_target));
            for r in &state.results {
                if let Ok(e) = &r.outcome {
                    assert!(pose_is_finite(&e.camera_from_target));
                    assert!(e.reprojection_rms_px.is_none_or(f64::is_finite));
                }
            }
            Ok(())
        });
        if let Ok(n) = n {
            assert_eq!(n, frames, "the run covers every frame");
            assert_eq!(seen, frames);
        }
    }
    if let Some(spec) = &scenario.pbvs {
        // validation already built the setup once: it must build again
        let setup = pbvs::setup(&scenario, spec, "fuzz.json").expect("a validated scenario sets up");
        let (lower, upper) = match &setup.start {
            RobotModel::Arm(a) => (a.arm().limits().lower().to_vec(), a.arm().limits().upper().to_vec()),
            RobotModel::FreeFlyer(_) => (Vec::new(), Vec::new()),
        };
        let mut checked = Checked { lower, upper, steps: 0 };
        if let Ok(ends) = pbvs::run(&scenario, &setup, &mut checked) {
            assert_eq!(ends.len(), setup.runs.len());
            assert_eq!(checked.steps, ends.iter().map(|e| e.steps).sum::<usize>());
            assert!(ends.iter().all(|e| e.steps <= setup.max_steps));
        }
    }
}

/// Parse `data` (when UTF-8) as a scenario and, if valid, run its whole experiment;
/// panics on a violation.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Scenario::from_json(text, "fuzz.json") {
        Err(e) => {
            assert_eq!(e.file, "fuzz.json");
            assert!(!e.to_string().contains('\n'), "a one-line error: {e:?}");
        }
        Ok(scenario) => {
            let _ = scenario.warnings();
            run_whole(&scenario);
        }
    }
}
