//! Shared by the fuzz target and tests/fuzz_regressions.rs (which replays the crashes).
use vservo::geometry::pose_is_finite;
use vservo::scenario::Scenario;
use vservo::sim::pbvs::{self, PbvsObserver, PbvsRunEnd, PbvsRunStart, PbvsStep};
use vservo::sim::pose_estimation;

const STOP: &str = "enough steps";

struct Bounded {
    left: usize,
}

impl PbvsObserver for Bounded {
    fn run_start(&mut self, run: &PbvsRunStart) -> Result<(), String> {
        assert!(pose_is_finite(&run.desired_camera_from_target));
        Ok(())
    }
    fn step(&mut self, _run: &PbvsRunStart, step: &PbvsStep) -> Result<(), String> {
        assert!(step.q.iter().all(|v| v.is_finite()));
        if let Some(e) = &step.estimate {
            assert!(pose_is_finite(&e.camera_from_target));
        }
        if let Some(c) = &step.control {
            assert!(c.error.iter().all(|v| v.is_finite()));
        }
        self.left = self.left.saturating_sub(1);
        if self.left == 0 {
            Err(STOP.into())
        } else {
            Ok(())
        }
    }
    fn run_end(&mut self, _run: &PbvsRunStart, _end: &PbvsRunEnd) -> Result<(), String> {
        Ok(())
    }
}

/// Run at most `steps` steps of a valid scenario's experiment.
pub fn run_first_steps(scenario: &Scenario, steps: usize) {
    if scenario.pose_estimation.is_some() {
        let mut left = steps;
        let _ = pose_estimation::run(scenario, &mut |state| {
            for r in &state.results {
                if let Ok(e) = &r.outcome {
                    assert!(pose_is_finite(&e.camera_from_target));
                    assert!(e.reprojection_rms_px.is_none_or(f64::is_finite));
                }
            }
            left -= 1;
            if left == 0 {
                Err(STOP.into())
            } else {
                Ok(())
            }
        });
    }
    if let Some(spec) = &scenario.pbvs {
        // validation already built the setup once: it must build again
        let setup = pbvs::setup(scenario, spec, "fuzz.json").expect("a validated scenario sets up");
        let _ = pbvs::run(scenario, &setup, &mut Bounded { left: steps });
    }
}

/// Parse `data` (when UTF-8) as a scenario and, if valid, run its first steps; panics on
/// a violation.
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
            run_first_steps(&scenario, 3);
        }
    }
}
