//! End to end: the closed PBVS loop (the paper's Figures 11–16) through the public API —
//! exact exponential decay with the true pose on a free flyer, convergence of the
//! Catalyst-5T from random starts with every estimator, joint limits, feature loss,
//! determinism, the paper's recordings read back, and scenario errors that name the field.
//! The tests that record or read back a recording need the `record` feature; the others
//! test the simulation core alone (and run in `scripts/mutants.sh`).

use nalgebra::{Translation3, UnitQuaternion};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::PathBuf;
#[cfg(feature = "record")]
use vservo::app::{run_scenario, RunMetrics};
use vservo::geometry::{pose_distance, rpy_from_rotation, Pose};
#[cfg(feature = "record")]
use vservo::record::pbvs::{figure_entries, FIGURES};
#[cfg(feature = "record")]
use vservo::record::readback::read_recording;
#[cfg(feature = "record")]
use vservo::record::Sink;
use vservo::robot::{catalyst5t, RobotModel};
use vservo::scenario::{Scenario, ScenarioError};
use vservo::sim::metrics::{PbvsAccumulator, PbvsRunMetrics};
use vservo::sim::pbvs::{self, PbvsObserver, PbvsRunEnd, PbvsRunStart, PbvsSetup, PbvsStep, StopReason};

// ---------------------------------------------------------------- helpers

fn scenario_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios").join(name)
}

/// A scenario file as JSON, to be edited by a test.
fn scenario_value(name: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(scenario_path(name)).unwrap()).unwrap()
}

fn parse(v: &Value) -> Scenario {
    Scenario::from_json(&v.to_string(), "<test>").unwrap_or_else(|e| panic!("{e}"))
}

fn parse_err(v: &Value) -> ScenarioError {
    match Scenario::from_json(&v.to_string(), "bad.json") {
        Ok(_) => panic!("expected a scenario error for {v}"),
        Err(e) => e,
    }
}

/// The paper's PBVS scenario (EPnP in the loop) on noise-free images.
fn paper_noise_free() -> Value {
    let mut v = scenario_value("paper_pbvs_epnp.json");
    v["noise"] = json!({ "sigma": 0.0 });
    v
}

/// One run as the loop reported it.
struct Run {
    start: PbvsRunStart,
    steps: Vec<PbvsStep>,
    end: PbvsRunEnd,
    metrics: PbvsRunMetrics,
}

impl Run {
    fn name(&self) -> &str {
        &self.start.run.name
    }
    fn last(&self) -> &PbvsStep {
        self.steps.last().expect("a run has at least one step")
    }
}

/// Keeps every step of every run, and the library's own metrics beside them.
struct Collect {
    runs: Vec<Run>,
    current: Option<(PbvsRunStart, Vec<PbvsStep>)>,
    metrics: PbvsAccumulator,
}

impl PbvsObserver for Collect {
    fn run_start(&mut self, run: &PbvsRunStart) -> Result<(), String> {
        self.metrics.run_start(run);
        self.current = Some((run.clone(), Vec::new()));
        Ok(())
    }
    fn step(&mut self, _run: &PbvsRunStart, step: &PbvsStep) -> Result<(), String> {
        self.metrics.step(step);
        self.current.as_mut().ok_or("step outside a run")?.1.push(step.clone());
        Ok(())
    }
    fn run_end(&mut self, _run: &PbvsRunStart, end: &PbvsRunEnd) -> Result<(), String> {
        self.metrics.run_end(end);
        let (start, steps) = self.current.take().ok_or("end outside a run")?;
        let metrics = self.metrics.runs.last().cloned().ok_or("no metrics")?;
        self.runs.push(Run {
            start,
            steps,
            end: end.clone(),
            metrics,
        });
        Ok(())
    }
}

fn limits_of(setup: &PbvsSetup) -> (Vec<f64>, Vec<f64>) {
    match &setup.start {
        RobotModel::Arm(a) => (a.arm().limits().lower().to_vec(), a.arm().limits().upper().to_vec()),
        RobotModel::FreeFlyer(_) => (Vec::new(), Vec::new()),
    }
}

/// Set up and run a scenario's PBVS experiment; every run is checked against the
/// invariants that hold whatever the scenario: consecutive steps, finite numbers
/// everywhere, controller angles within the joint limits (1e-9 rad).
fn simulate(s: &Scenario) -> (PbvsSetup, Vec<Run>) {
    let setup = pbvs::setup(s, s.pbvs.as_ref().expect("a pbvs section"), "<test>").unwrap_or_else(|e| panic!("{e}"));
    let (lower, upper) = limits_of(&setup);
    let mut c = Collect {
        runs: Vec::new(),
        current: None,
        metrics: PbvsAccumulator::new(lower.clone(), upper.clone()).with_image(s.camera.size()),
    };
    let ends = pbvs::run(s, &setup, &mut c).unwrap();
    assert_eq!(ends.len(), setup.runs.len());
    assert_eq!(c.runs.len(), setup.runs.len());
    for (run, end) in c.runs.iter().zip(&ends) {
        assert_eq!(&run.end, end);
        check_invariants(&setup, run, &lower, &upper);
    }
    (setup, c.runs)
}

fn finite_pose(p: &Pose) -> bool {
    p.translation.vector.iter().all(|x| x.is_finite()) && p.rotation.coords.iter().all(|x| x.is_finite())
}

fn check_invariants(setup: &PbvsSetup, run: &Run, lower: &[f64], upper: &[f64]) {
    let name = run.name();
    assert_eq!(run.end.steps, run.steps.len(), "{name}: step count");
    assert!(!run.steps.is_empty(), "{name}: no step");
    assert!(
        finite_pose(&run.start.desired_camera_from_target),
        "{name}: desired pose"
    );
    for (i, s) in run.steps.iter().enumerate() {
        let at = format!("{name} step {i}");
        assert_eq!(s.step, i, "{at}: step index");
        assert!(s.time.is_finite());
        assert!(
            s.q.iter().chain(&s.controller_q).all(|x| x.is_finite()),
            "{at}: joint angles"
        );
        assert!(
            finite_pose(&s.base_from_camera) && finite_pose(&s.camera_from_target),
            "{at}"
        );
        let frames = setup.link_frames(s);
        assert_eq!(frames.len(), setup.link_count() + 1, "{at}: link frames");
        assert!(frames.iter().all(finite_pose), "{at}: link frames");
        let flange = frames.last().expect("the flange frame");
        assert!(
            pose_distance(flange, &s.base_from_flange).0 < 1e-12,
            "{at}: the last frame is the flange"
        );
        assert!(
            s.true_error.0.is_finite() && s.true_error.1.is_finite(),
            "{at}: true error"
        );
        assert!(
            s.observation.pixels.iter().all(|p| p.x.is_finite() && p.y.is_finite()),
            "{at}: pixels"
        );
        if let Some(e) = &s.estimate {
            assert!(
                finite_pose(&e.camera_from_target) && e.reprojection_rms_px.is_none_or(f64::is_finite),
                "{at}: estimate"
            );
        }
        if let Some(c) = &s.control {
            let all = c.error.iter().chain(c.flange_twist_base.iter());
            assert!(all.copied().all(f64::is_finite), "{at}: control output");
            assert!(c.translation_error_m.is_finite() && c.rotation_error_rad.is_finite() && c.gain.is_finite());
        }
        if let Some(m) = &s.motion {
            let all = m
                .joint_rates
                .iter()
                .chain(&m.controller_rates)
                .chain(m.achieved_twist_base.iter())
                .chain(m.least_squares_residual.iter())
                .chain(m.limited_twist_base.iter());
            assert!(all.copied().all(f64::is_finite), "{at}: motion");
            assert!(
                m.saturation_scale > 0.0 && m.saturation_scale <= 1.0,
                "{at}: saturation scale"
            );
            assert!(m.limit_scale >= 0.0 && m.limit_scale <= 1.0, "{at}: limit scale");
            assert!(
                m.clamped.is_empty(),
                "{at}: joints {:?} clamped, not stopped",
                m.clamped
            );
            check_residual(setup, run, s, run.steps.get(i + 1), m, &at);
        }
        // the controller's angles never leave the limits
        assert_eq!(s.controller_q.len(), lower.len(), "{at}");
        for (j, c) in s.controller_q.iter().enumerate() {
            assert!(
                *c >= lower[j] - 1e-9 && *c <= upper[j] + 1e-9,
                "{at}: J{} at {:.6}° outside {:.3}°…{:.3}°",
                j + 1,
                c.to_degrees(),
                lower[j].to_degrees(),
                upper[j].to_degrees()
            );
        }
    }
    // converged: the last `consecutive_frames` control errors within tolerance, and no
    // earlier window of that many in a row
    let n = setup.tolerances.consecutive_frames;
    let within: Vec<bool> = run
        .steps
        .iter()
        .map(|s| s.control.as_ref().is_some_and(|c| setup.tolerances.converged(c)))
        .collect();
    let first_window = within.windows(n).position(|w| w.iter().all(|x| *x));
    if run.end.stop == StopReason::Converged {
        assert_eq!(
            first_window,
            Some(run.steps.len() - n),
            "{name}: stopped at the first {n} in a row"
        );
    } else {
        assert_eq!(first_window, None, "{name}: {n} in a row, yet it went on");
    }
    // the desired-pose bias in the metrics is the desired estimate's error
    let (bt, br) = pose_distance(
        &run.start.desired_camera_from_target,
        &run.start.true_desired_camera_from_target,
    );
    assert!((run.metrics.desired_pose_bias_mm - bt * 1e3).abs() < 1e-9);
    assert!((run.metrics.desired_pose_bias_deg - br.to_degrees()).abs() < 1e-9);
    if run.start.source == pbvs::PoseSource::Truth {
        assert!(bt == 0.0 && br < 1e-15, "{name}: the truth knows the desired pose");
    }
    assert_eq!(run.metrics.steps, run.steps.len());
    // the metrics' counts of held, saturated and limit-stopped steps are the steps'
    let count = |f: &dyn Fn(&vservo::robot::MotionReport) -> bool| {
        run.steps.iter().filter(|s| s.motion.as_ref().is_some_and(f)).count()
    };
    assert_eq!(
        run.metrics.steps_with_joint_held,
        count(&|m| !m.held.is_empty()),
        "{name}"
    );
    assert_eq!(
        run.metrics.steps_saturated,
        count(&|m| m.saturation_scale < 1.0),
        "{name}"
    );
    assert_eq!(
        run.metrics.steps_stopped_at_limit,
        count(&|m| m.limit_scale < 1.0),
        "{name}"
    );
    assert!(
        run.metrics.max_limit_violation_deg <= 1e-9,
        "{name}: metrics report a violation"
    );
    // every step but the last moved the robot; the last did not, unless the run reached
    // the step limit (it moved, then the limit stopped it)
    for s in &run.steps[..run.steps.len() - 1] {
        assert!(s.motion.is_some(), "{name} step {}: no motion before the end", s.step);
    }
    assert_eq!(
        run.last().motion.is_some(),
        run.end.stop == StopReason::MaxSteps,
        "{name}: the last step moved (or not) for {:?}",
        run.end.stop
    );
}

/// The damped least-squares rates `Σ σ/(σ² + μ²)·v·uᵀẋ` by SVD (the solver uses a
/// Cholesky factorisation: an independent route).
fn svd_dls(j: &nalgebra::DMatrix<f64>, twist: &nalgebra::Vector6<f64>, damping: f64) -> nalgebra::DVector<f64> {
    let svd = j.clone().svd(true, true);
    let (u, v_t) = (svd.u.unwrap(), svd.v_t.unwrap());
    let tw = nalgebra::DVector::from_column_slice(twist.as_slice());
    let mut x = nalgebra::DVector::zeros(j.ncols());
    for (k, &sv) in svd.singular_values.iter().enumerate() {
        x += v_t.row(k).transpose() * (sv / (sv * sv + damping) * u.column(k).dot(&tw));
    }
    x
}

/// The motion's residual is `ẋ − J·q̇` for the damped least-squares rates computed here
/// independently, the achieved twist is `J·q̇` of the executed rates, and with nothing
/// held, saturated or stopped `‖J·q̇ − ẋ‖` of the executed rates is the residual. For
/// the free flyer, the achieved twist is the one recovered from the flange's motion to
/// the next step (`Δp/T`, `log(R₁·R₀ᵀ)/T`), and the commanded one splits into achieved +
/// residual + limited.
fn check_residual(
    setup: &PbvsSetup,
    run: &Run,
    s: &PbvsStep,
    next: Option<&PbvsStep>,
    m: &vservo::robot::MotionReport,
    at: &str,
) {
    let RobotModel::Arm(a) = &setup.start else {
        if let Some(n) = next {
            let dt = n.time - s.time;
            let v = (n.base_from_flange.translation.vector - s.base_from_flange.translation.vector) / dt;
            let w = (n.base_from_flange.rotation * s.base_from_flange.rotation.inverse()).scaled_axis() / dt;
            let moved = nalgebra::Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z);
            let scale = 1.0 + moved.norm();
            assert!(
                (m.achieved_twist_base - moved).norm() <= 1e-9 * scale,
                "{at}: the free flyer reports {} but moved by {moved}",
                m.achieved_twist_base
            );
        }
        let sum = m.achieved_twist_base + m.least_squares_residual + m.limited_twist_base;
        assert!((sum - m.commanded_twist_base).norm() <= 1e-12, "{at}");
        return;
    };
    let arm = a.arm();
    let j = arm.jacobian(&s.q);
    let jd = nalgebra::DMatrix::from_fn(6, j.ncols(), |r, c| j[(r, c)]);
    let twist = m.commanded_twist_base;
    if run.start.run.latency_frames == 0 {
        assert_eq!(
            twist,
            s.control.as_ref().unwrap().flange_twist_base,
            "{at}: the law's twist is commanded"
        );
    }
    // controller rates ċ = C·q̇ and J_c = J·C⁻¹: the least-squares problem in ċ
    let jc = &jd * arm.limits().dh_from_controller();
    let free = svd_dls(&jc, &twist, setup.solver.damping);
    let r = twist - nalgebra::Vector6::from_column_slice((&jc * &free).as_slice());
    let scale = 1.0 + twist.norm();
    assert!(
        (m.least_squares_residual - r).norm() <= 1e-9 * scale,
        "{at}: residual {} vs {r}",
        m.least_squares_residual
    );
    let achieved = &jd * nalgebra::DVector::from_column_slice(&m.joint_rates);
    let achieved = nalgebra::Vector6::from_column_slice(achieved.as_slice());
    assert!(
        (achieved - m.achieved_twist_base).norm() <= 1e-12 * scale,
        "{at}: achieved"
    );
    let sum = m.achieved_twist_base + m.least_squares_residual + m.limited_twist_base;
    assert!((sum - twist).norm() <= 1e-12 * scale, "{at}: the parts add up");
    if m.held.is_empty() && m.saturation_scale == 1.0 && m.limit_scale == 1.0 {
        assert!(
            ((achieved - twist).norm() - r.norm()).abs() <= 1e-9 * scale,
            "{at}: ‖J·q̇ − ẋ‖"
        );
    }
}

fn pose_spec(p: &Pose) -> Value {
    let t = p.translation.vector;
    let rpy = rpy_from_rotation(&p.rotation.to_rotation_matrix());
    json!({
        "xyz": [t.x, t.y, t.z],
        "rpy_deg": [rpy[0].to_degrees(), rpy[1].to_degrees(), rpy[2].to_degrees()],
    })
}

#[cfg(feature = "record")]
fn deg(q: &[f64]) -> Vec<f64> {
    q.iter().map(|x| x.to_radians()).collect()
}

fn median(v: &[usize]) -> f64 {
    let mut s = v.to_vec();
    s.sort_unstable();
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2] as f64
    } else {
        (s[n / 2 - 1] + s[n / 2]) as f64 / 2.0
    }
}

// ---------------------------------------------------------------- 1. exact decay

/// A free flyer carrying the camera, the target at the base origin, the true pose in the loop.
fn free_flyer_scenario(mount: Option<Value>) -> Value {
    let mut v = json!({
        "name": "free_flyer_decay",
        "seed": 3,
        "period": 0.04,
        "noise": { "sigma": 0.0 },
        "estimators": ["epnp"],
        "pbvs": {
            "robot": { "model": "free-flyer" },
            "target_pose": { "xyz": [0.0, 0.0, 0.0], "rpy_deg": [10, 0, 0] },
            "desired": { "flange": { "xyz": [0.01, -0.02, -0.5], "rpy_deg": [0, 0, 0] } },
            "start": { "flange": { "xyz": [0.07, -0.06, -0.65], "rpy_deg": [35, -12, 9] } },
            "law": "paper",
            "gain": { "constant": 2.0 },
            "tolerances": { "translation_m": 0.001, "rotation_deg": 0.1 },
            "max_steps": 400,
            "include_truth": true
        }
    });
    if let Some(m) = mount {
        v["pbvs"]["mount"] = m;
    }
    v
}

#[test]
fn true_pose_error_shrinks_by_exactly_one_minus_lambda_t_per_step() {
    for mount in [
        None,
        Some(json!({ "xyz": [0.03, -0.02, 0.08], "rpy_deg": [40, 6, -4] })),
    ] {
        let s = parse(&free_flyer_scenario(mount.clone()));
        let (setup, runs) = simulate(&s);
        let lambda = 2.0;
        let factor = 1.0 - lambda * s.period;
        let truth = runs.iter().find(|r| r.name() == "truth").expect("a truth run");
        assert_eq!(truth.end.stop, StopReason::Converged, "{mount:?}");
        let controls: Vec<_> = truth
            .steps
            .iter()
            .map(|s| s.control.clone().expect("control"))
            .collect();
        let first = &controls[0];
        assert!(first.translation_error_m > 0.1 && first.rotation_error_rad > 30f64.to_radians());
        let mut worst: f64 = 0.0;
        for (k, pair) in controls.windows(2).enumerate() {
            let (prev, now) = (&pair[0], &pair[1]);
            assert_eq!(now.gain, lambda);
            // the whole error vector [t, θu] scales: straight line, fixed axis
            let dev = (now.error - factor * prev.error).norm() / prev.error.norm();
            let dt = now.translation_error_m / (factor * prev.translation_error_m) - 1.0;
            let dr = now.rotation_error_rad / (factor * prev.rotation_error_rad) - 1.0;
            worst = worst.max(dev).max(dt.abs()).max(dr.abs());
            assert!(
                dev <= 1e-9 && dt.abs() <= 1e-9 && dr.abs() <= 1e-9,
                "step {}: {dev:e} {dt:e} {dr:e}",
                k + 1
            );
        }
        // nothing saturates, nothing is held: the twist is executed as commanded
        for st in &truth.steps[..truth.steps.len() - 1] {
            let m = st.motion.as_ref().unwrap();
            assert_eq!(m.saturation_scale, 1.0);
            assert!(m.held.is_empty() && m.clamped.is_empty());
            assert!((m.achieved_twist_base - st.control.as_ref().unwrap().flange_twist_base).norm() == 0.0);
        }
        // it stops on the third consecutive step where both norms are within tolerance
        // (noise-free, the first in tolerance and the two after it)
        let steps_t = (1e-3 / first.translation_error_m).ln() / factor.ln();
        let steps_r = (0.1f64.to_radians() / first.rotation_error_rad).ln() / factor.ln();
        let first_in = steps_t.max(steps_r).ceil() as usize;
        assert_eq!(setup.tolerances.consecutive_frames, 3);
        assert_eq!(truth.steps.len(), first_in + 3, "{mount:?}");
        let in_tolerance = |c: &vservo::control::ControlOutput| setup.tolerances.converged(c);
        assert!(!in_tolerance(&controls[first_in - 1]));
        assert!(controls[first_in..].iter().all(in_tolerance));
        // and the flange truly is where the desired image was taken
        let (t, r) = truth.last().true_error;
        assert!(t <= 1e-3 && r <= 0.1f64.to_radians());
        assert!(
            pose_distance(&truth.last().camera_from_target, &setup.desired_camera_from_target()).0 <= 1.5e-3,
            "the camera sees the desired view"
        );
        // noise-free EPnP in the loop follows the same curve
        let epnp = runs.iter().find(|r| r.name() == "epnp").unwrap();
        assert_eq!(epnp.end.stop, StopReason::Converged);
        assert!(epnp.steps.len().abs_diff(truth.steps.len()) <= 1);
        for (a, b) in epnp.steps.iter().zip(&truth.steps) {
            let (ca, cb) = (a.control.as_ref().unwrap(), b.control.as_ref().unwrap());
            assert!((ca.error - cb.error).norm() <= 1e-6, "step {}", a.step);
        }
        eprintln!(
            "free flyer, mount {mount:?}: {} steps, worst relative deviation from (1 − λT) {worst:.2e}",
            truth.steps.len()
        );
    }
}

// ---------------------------------------------------------------- 2. random starts

/// The paper's desired configuration and target, a seeded random start within ±30° per
/// joint, noise-free images, the four estimators and the truth.
fn random_start_scenario(seed: u64, estimators: Value, ekf_r: Option<f64>) -> Scenario {
    let mut v = paper_noise_free();
    v["seed"] = json!(seed);
    v["estimators"] = estimators;
    v["pbvs"]["start"] = json!({ "random_spread_deg": 30 });
    v["pbvs"]["include_truth"] = json!(true);
    if let Some(r) = ekf_r {
        v["estimator_params"] = json!({ "ekf": { "r": r } });
    }
    parse(&v)
}

/// The flange-frame error of an estimate: how far (m, rad) the controller's idea of the
/// flange is from the true flange, `T_C^E·T_o^C(true)·(T_C^E·T_o^C(est))⁻¹`.
fn flange_estimation_error(setup: &PbvsSetup, step: &PbvsStep) -> (f64, f64) {
    let est = step.estimate.expect("an estimate").camera_from_target;
    let m = setup.flange_from_camera;
    let d = m * step.camera_from_target * (m * est).inverse();
    (d.translation.vector.norm(), d.rotation.angle())
}

#[test]
fn catalyst_converges_from_twenty_random_starts_with_every_estimator() {
    let (tol_t, tol_r) = (1e-3, 0.1f64.to_radians());
    let mut steps: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    let mut ekf_outside = Vec::new();
    let mut starts = Vec::new();
    for seed in 0..20u64 {
        let s = random_start_scenario(seed, json!(["posit", "epnp", "epnp-gn", "ekf"]), None);
        let (setup, runs) = simulate(&s);
        assert_eq!(runs.len(), 5);
        assert_eq!(runs[0].name(), "truth");
        // the start is drawn from the seed, within the spread of the desired configuration
        let q0 = runs[0].steps[0].q.clone();
        let qd = setup.desired.joint_positions();
        assert!(q0
            .iter()
            .zip(qd)
            .all(|(a, b)| (a - b).abs() <= 30f64.to_radians() + 1e-12));
        assert!(
            q0.iter().zip(qd).any(|(a, b)| (a - b).abs() > 5f64.to_radians()),
            "seed {seed}: a real move"
        );
        starts.push(q0.clone());
        for run in &runs {
            let name = run.name();
            assert_eq!(run.steps[0].q, q0, "seed {seed}: every run starts at the same place");
            assert_eq!(run.end.stop, StopReason::Converged, "seed {seed} {name}");
            let (t, r) = run.last().true_error;
            if name == "ekf" {
                // The paper's tuning (R = 1000 px², Q = 0.01) lags noise-free images: the
                // EKF stops on its own estimate, and the true error may exceed the
                // tolerance — but by no more than the filter's own estimation error.
                let c = run.last().control.as_ref().unwrap();
                let (et, er) = flange_estimation_error(&setup, run.last());
                assert!(t <= c.translation_error_m + et + 1e-9, "seed {seed} ekf: {t} vs {et}");
                assert!(r <= c.rotation_error_rad + er + 1e-9, "seed {seed} ekf: {r} vs {er}");
                // and that lag is itself within the tolerance (observed: ≤ 0.29 mm, 0.053°)
                assert!(
                    et <= 0.5 * tol_t && er <= 0.75 * tol_r,
                    "seed {seed} ekf lags by {et} m, {er} rad"
                );
                if t > tol_t || r > tol_r {
                    ekf_outside.push((seed, t * 1e3, r.to_degrees(), et * 1e3, er.to_degrees()));
                }
            } else {
                assert!(
                    t <= tol_t && r <= tol_r,
                    "seed {seed} {name}: true flange error {:.4} mm {:.4}° after {} steps",
                    t * 1e3,
                    r.to_degrees(),
                    run.steps.len()
                );
            }
            steps.entry(name.to_string()).or_default().push(run.steps.len());
        }
    }
    // twenty different starts
    for (i, a) in starts.iter().enumerate() {
        assert!(starts[..i].iter().all(|b| b != a), "seed {i} repeats a start");
    }
    // The EKF with R matched to noise-free images (r = 1 px²) meets the bound everywhere.
    for seed in 0..20u64 {
        let s = random_start_scenario(seed, json!(["ekf"]), Some(1.0));
        let (_, runs) = simulate(&s);
        let run = &runs[1];
        assert_eq!(run.end.stop, StopReason::Converged, "seed {seed} ekf r=1");
        let (t, r) = run.last().true_error;
        assert!(
            t <= tol_t && r <= tol_r,
            "seed {seed} ekf r=1: {:.4} mm {:.4}°",
            t * 1e3,
            r.to_degrees()
        );
        steps
            .entry("ekf (r = 1)".to_string())
            .or_default()
            .push(run.steps.len());
    }
    eprintln!("steps to 1 mm / 0.1° from 20 random starts (±30°), noise-free:");
    for (name, v) in &steps {
        eprintln!(
            "  {name:<12} median {:>5.1}  max {:>3}  min {:>3}",
            median(v),
            v.iter().max().unwrap(),
            v.iter().min().unwrap()
        );
    }
    eprintln!(
        "  ekf (paper tuning) ends outside 1 mm / 0.1° true in {} of 20:",
        ekf_outside.len()
    );
    for (seed, t, r, et, er) in &ekf_outside {
        eprintln!("    seed {seed:2}: true {t:.3} mm {r:.4}°, EKF flange-frame estimation error {et:.4} mm {er:.4}°");
    }
    // The run is deterministic: the truth's steps are pinned, as measured on 2026-12-15
    // (median 69.5, at most 76, at least 57). An independent implementation of the same
    // loop converges in a median of 68 steps, at most 76 (docs/design.md, "Reference
    // figures"); vservo stops after 3 frames in a row within the tolerance.
    let truth = &steps["truth"];
    assert_eq!(
        (
            median(truth),
            *truth.iter().max().unwrap(),
            *truth.iter().min().unwrap()
        ),
        (69.5, 76, 57),
        "{truth:?}"
    );
    for name in ["posit", "epnp", "epnp-gn"] {
        assert_eq!(&steps[name], truth, "{name} on noise-free images steps like the truth");
    }
}

// ---------------------------------------------------------------- 3. joint limits

/// The paper's scenario from a given start, noise-free, truth and EPnP, custom limits.
fn limit_scenario(start_deg: &[f64], lower_deg: Option<[f64; 5]>, upper_deg: Option<[f64; 5]>) -> Scenario {
    let mut v = paper_noise_free();
    v["pbvs"]["start"] = json!({ "q_deg": start_deg });
    v["pbvs"]["include_truth"] = json!(true);
    if let Some(l) = lower_deg {
        v["pbvs"]["robot"]["lower_deg"] = json!(l);
    }
    if let Some(u) = upper_deg {
        v["pbvs"]["robot"]["upper_deg"] = json!(u);
    }
    parse(&v)
}

fn joint_range(run: &Run, j: usize) -> (f64, f64) {
    let it = run.steps.iter().map(|s| s.controller_q[j]);
    (
        it.clone().fold(f64::INFINITY, f64::min),
        it.fold(f64::NEG_INFINITY, f64::max),
    )
}

#[test]
fn joint_limits_hold_even_when_the_servo_pushes_against_them() {
    let lower = catalyst5t::LOWER_DEG;
    let upper = catalyst5t::UPPER_DEG;
    // Case A. From this start the straight-line servo swings the wrist roll J5 from 0.98°
    // up to about 4.8° before bringing it back to the desired 0°. A custom upper limit of
    // 1° on J5 (start and desired inside) blocks that swing.
    let start = [25.75, 106.35, -121.87, 47.10, 0.98];
    let (_, free) = simulate(&limit_scenario(&start, None, None));
    for run in &free {
        assert_eq!(run.end.stop, StopReason::Converged);
        let (_, hi) = joint_range(run, 4);
        assert!(
            hi.to_degrees() > 4.0,
            "{}: J5 reaches only {:.2}°",
            run.name(),
            hi.to_degrees()
        );
        assert_eq!(run.metrics.steps_with_joint_held, 0);
    }
    let mut tight = upper;
    tight[4] = 1.0;
    let (setup, runs) = simulate(&limit_scenario(&start, None, Some(tight)));
    assert_eq!(limits_of(&setup).1[4], 1f64.to_radians());
    for run in &runs {
        let name = run.name();
        let (_, hi) = joint_range(run, 4);
        assert!(hi <= 1f64.to_radians() + 1e-9, "{name}: J5 at {:.6}°", hi.to_degrees());
        let held: Vec<_> = run
            .steps
            .iter()
            .filter(|s| s.motion.as_ref().is_some_and(|m| m.held.contains(&4)))
            .collect();
        assert!(held.len() >= 5, "{name}: J5 held in {} steps", held.len());
        assert_eq!(
            run.metrics.steps_with_joint_held,
            run.steps
                .iter()
                .filter(|s| s.motion.as_ref().is_some_and(|m| !m.held.is_empty()))
                .count()
        );
        assert!(run.metrics.steps_with_joint_held >= held.len());
        // a held joint sits exactly on its limit and does not move
        for s in &held {
            assert!(
                (s.controller_q[4] - 1f64.to_radians()).abs() <= 1e-9,
                "{name} step {}",
                s.step
            );
            assert_eq!(s.motion.as_ref().unwrap().controller_rates[4], 0.0);
        }
        assert_eq!(
            run.end.stop,
            StopReason::Converged,
            "{name}: the other joints get it there"
        );
        let (t, r) = run.last().true_error;
        assert!(t <= 1e-3 && r <= 0.1f64.to_radians(), "{name}");
        eprintln!(
            "J5 ≤ 1°: {name} converged in {} steps (free: {}), J5 held in {} steps, max J5 {:.9}°",
            run.steps.len(),
            free[0].steps.len(),
            held.len(),
            hi.to_degrees()
        );
    }
    // Case B. The desired configuration right at a limit: J3 (CRS3 = θ2 + θ3) is −20° at
    // the desired configuration; with a lower limit of exactly −20° and this start the
    // servo undershoots it on the way in (from −18.75° to about −21.6° when free).
    let start = [-5.35, 109.41, -128.16, 23.35, -24.31];
    let (_, free) = simulate(&limit_scenario(&start, None, None));
    let (lo_free, _) = joint_range(&free[0], 2);
    assert!(
        lo_free.to_degrees() < -21.0,
        "J3 free reaches {:.3}°",
        lo_free.to_degrees()
    );
    let mut at_desired = lower;
    at_desired[2] = -20.0;
    let (setup, runs) = simulate(&limit_scenario(&start, Some(at_desired), None));
    let c_desired = setup.desired.controller_positions()[2];
    assert!(
        (c_desired - (-20f64).to_radians()).abs() < 1e-12,
        "the desired J3 is on the limit"
    );
    for run in &runs {
        let name = run.name();
        let (lo, _) = joint_range(run, 2);
        assert!(
            lo >= (-20f64).to_radians() - 1e-9,
            "{name}: J3 at {:.9}°",
            lo.to_degrees()
        );
        assert!(run.metrics.steps_with_joint_held > 0, "{name}: J3 never held");
        assert_eq!(run.end.stop, StopReason::Converged, "{name}");
        let (t, r) = run.last().true_error;
        assert!(t <= 1e-3 && r <= 0.1f64.to_radians(), "{name}");
        assert!(
            (run.last().controller_q[2] - c_desired).abs() <= 1e-9,
            "{name}: J3 ends on its limit"
        );
        eprintln!(
            "J3 ≥ −20° (desired on the limit): {name} converged in {} steps, {} steps with a joint held",
            run.steps.len(),
            run.metrics.steps_with_joint_held
        );
    }
    // the paper scenarios themselves stay within the default limits (checked by `simulate`)
    for file in ["paper_pbvs_posit.json", "paper_pbvs_epnp.json", "paper_pbvs_ekf.json"] {
        let s = Scenario::load(&scenario_path(file)).unwrap();
        let (_, runs) = simulate(&s);
        assert!(runs.iter().all(|r| r.metrics.max_limit_violation_deg == 0.0));
    }
}

// ---------------------------------------------------------------- 4. feature loss

/// The Catalyst at the paper's desired configuration sees the cube 0.8 m away near the
/// left edge of the image (its centre 550 px left of the principal point). The start is
/// the same configuration with the wrist roll J5 at 170°: the image is turned by 170°
/// about the optical axis, the cube near the right edge. Servoing back, J5 turns the
/// image through 90°, where the cube's corners, 480–630 px from the principal point, are
/// above or below the 1024 px tall image: most of them leave.
#[cfg(feature = "record")]
fn feature_loss_scenario() -> Value {
    let arm = catalyst5t::arm();
    let q_desired = [0.0, 80.0, -100.0, 20.0, 0.0];
    let mount = catalyst5t::flange_from_camera();
    let base_from_camera = arm.base_from_flange(&deg(&q_desired)) * mount;
    let z = 0.8;
    let x = -550.0 / 600.0 * z;
    let camera_from_target = Pose::from_parts(Translation3::new(x, 0.0, z), UnitQuaternion::identity());
    let base_from_target = base_from_camera * camera_from_target;
    let mut v = paper_noise_free();
    v["name"] = json!("feature_loss");
    // The EKF is left out: with the paper's tuning it lags the fast roll by ~10° after
    // one step, which the 1.1 m lever arm to the target turns into a 0.15 m translation
    // error; the arm then takes another path, on which the cube stays in view.
    v["estimators"] = json!(["posit", "epnp", "epnp-gn"]);
    v["pbvs"]["target_pose"] = pose_spec(&base_from_target);
    v["pbvs"]["desired"] = json!({ "q_deg": q_desired });
    v["pbvs"]["start"] = json!({ "q_deg": [0.0, 80.0, -100.0, 20.0, 170.0] });
    v["pbvs"]["include_truth"] = json!(true);
    v
}

#[cfg(feature = "record")]
#[test]
fn features_leaving_the_image_stop_the_run_cleanly() {
    let v = feature_loss_scenario();
    let s = parse(&v);
    let (_, runs) = simulate(&s);
    for run in &runs {
        let name = run.name();
        let first = &run.steps[0];
        assert_eq!(
            first.observation.len(),
            8,
            "{name}: the whole cube is in view at the start"
        );
        if name == "truth" {
            // with the true pose the loop needs no image: it converges, with the cube out of view on the way
            assert_eq!(run.end.stop, StopReason::Converged);
            let fewest = run.steps.iter().map(|s| s.observation.len()).min().unwrap();
            assert!(fewest < 4, "truth run: at least {fewest} features in view");
            assert_eq!(run.last().observation.len(), 8, "the cube is back in view at the end");
            continue;
        }
        let StopReason::FeaturesLost { visible } = run.end.stop else {
            panic!("{name}: stopped with {:?}", run.end.stop);
        };
        let last = run.last();
        assert!(visible < 4 && last.observation.len() == visible, "{name}");
        assert!(last.estimate.is_none() && last.control.is_none() && last.motion.is_none());
        // mid-servo: several steps turned the image before the features left
        assert!(run.steps.len() >= 4, "{name}: lost after {} steps", run.steps.len());
        for s in &run.steps[..run.steps.len() - 1] {
            assert!(s.observation.len() >= 4 && s.estimate.is_some() && s.control.is_some());
        }
        let turned = (170f64.to_radians() - last.controller_q[4]).to_degrees();
        assert!(turned > 20.0 && turned < 150.0, "{name}: J5 turned {turned:.1}°");
        assert!(run.metrics.min_visible_features < 4);
        eprintln!(
            "feature loss: {name} stopped at step {} with {visible} features in view, J5 at {:.1}°",
            last.step,
            last.controller_q[4].to_degrees()
        );
    }
    // the same through the recorder: metrics and recording hold no NaN
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("feature_loss.rrd");
    let (metrics, _) = run_scenario(&s, &Sink::Save(out.clone())).unwrap();
    let RunMetrics::Pbvs(m) = metrics else {
        panic!("PBVS metrics expected")
    };
    let json = serde_json::to_value(&m).unwrap();
    fn all_finite(v: &Value) -> bool {
        match v {
            Value::Number(n) => n.as_f64().is_some_and(f64::is_finite),
            Value::Array(a) => a.iter().all(all_finite),
            // a run that never stayed within its true tolerances has no time to them
            Value::Object(o) => o
                .iter()
                .all(|(k, v)| (k == "time_to_true_tolerance_s" && v.is_null()) || all_finite(v)),
            Value::Null => false,
            _ => true,
        }
    }
    assert!(all_finite(&json), "{json}");
    for r in &m.runs[1..] {
        assert!(r.stop.starts_with("features lost"), "{}: {}", r.run, r.stop);
    }
    let summary = read_recording(&out).unwrap();
    for (entity, values) in &summary.scalars {
        assert!(values.iter().all(|(_, x)| x.is_finite()), "{entity}");
    }
    for run in &runs {
        let series = &summary.scalars[&format!("/plots/fig14_roll/{}", run.name())];
        assert_eq!(series.len(), run.steps.len(), "{}", run.name());
    }
}

// ---------------------------------------------------------------- 5. determinism

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn pose_bits(p: &Pose) -> Vec<u64> {
    let t = p.translation.vector;
    bits(&[t.x, t.y, t.z, p.rotation.i, p.rotation.j, p.rotation.k, p.rotation.w])
}

/// Everything of a step that the simulation determines, as bits.
fn step_bits(s: &PbvsStep) -> Vec<u64> {
    let mut b = vec![s.step as u64, s.time.to_bits()];
    b.extend(bits(&s.q));
    b.extend(bits(&s.controller_q));
    b.extend(pose_bits(&s.camera_from_target));
    b.extend(s.observation.ids.iter().map(|&i| i as u64));
    for p in &s.observation.pixels {
        b.extend(bits(&[p.x, p.y]));
    }
    if let Some(e) = &s.estimate {
        b.extend(pose_bits(&e.camera_from_target));
        b.extend(bits(&[e.reprojection_rms_px.unwrap_or(-1.0), e.iterations as f64]));
    }
    if let Some(c) = &s.control {
        b.extend(bits(c.error.as_slice()));
        b.extend(bits(c.flange_twist_base.as_slice()));
    }
    if let Some(m) = &s.motion {
        b.extend(bits(&m.joint_rates));
        b.extend(bits(&[m.saturation_scale]));
    }
    b.extend(bits(&[s.true_error.0, s.true_error.1]));
    b
}

fn run_bits(runs: &[Run]) -> Vec<(String, Vec<Vec<u64>>, PbvsRunEnd)> {
    runs.iter()
        .map(|r| {
            (
                r.name().to_string(),
                r.steps.iter().map(step_bits).collect(),
                r.end.clone(),
            )
        })
        .collect()
}

#[test]
fn same_scenario_and_seed_give_bitwise_identical_runs() {
    // 1 px noise, all estimators and the truth; and a random start drawn from the seed
    let compare = Scenario::load(&scenario_path("compare_pbvs_estimators.json")).unwrap();
    let mut random = scenario_value("paper_pbvs_epnp.json");
    random["seed"] = json!(42);
    random["estimators"] = json!(["ekf", "epnp-gn", "posit"]);
    random["pbvs"]["start"] = json!({ "random_spread_deg": 25 });
    let random = parse(&random);
    for s in [&compare, &random] {
        let a = run_bits(&simulate(s).1);
        let b = run_bits(&simulate(s).1);
        assert_eq!(
            a.len(),
            s.estimators.len() + usize::from(s.pbvs.as_ref().unwrap().include_truth)
        );
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.0, y.0);
            assert_eq!(x.2, y.2, "{}: the same end", x.0);
            assert_eq!(x.1.len(), y.1.len());
            for (i, (sx, sy)) in x.1.iter().zip(&y.1).enumerate() {
                assert!(sx == sy, "{} {}: step {i} differs between two runs", s.name, x.0);
            }
        }
    }
    // and the comparison sees a difference when there is one: another seed, other noise
    let mut other = scenario_value("compare_pbvs_estimators.json");
    other["seed"] = json!(6);
    let c = run_bits(&simulate(&parse(&other)).1);
    let a = run_bits(&simulate(&compare).1);
    assert_ne!(a[1].1[0], c[1].1[0], "other seed, other pixels");
}

// ---------------------------------------------------------------- 6. paper recordings

#[cfg(feature = "record")]
#[test]
fn paper_scenarios_converge_and_their_recordings_read_back() {
    let dir = tempfile::tempdir().unwrap();
    for file in [
        "paper_pbvs_posit.json",
        "paper_pbvs_epnp.json",
        "paper_pbvs_ekf.json",
        "compare_pbvs_estimators.json",
    ] {
        let scenario = Scenario::load(&scenario_path(file)).unwrap();
        let setup = pbvs::setup(&scenario, scenario.pbvs.as_ref().unwrap(), file).unwrap();
        let out = dir.path().join(file.replace(".json", ".rrd"));
        let (metrics, written) = run_scenario(&scenario, &Sink::Save(out.clone())).unwrap();
        assert_eq!(written.as_deref(), Some(out.as_path()));
        let RunMetrics::Pbvs(m) = metrics else {
            panic!("{file}: PBVS metrics expected")
        };
        assert_eq!(m.runs.len(), setup.runs.len(), "{file}");
        for r in &m.runs {
            assert!(r.converged && r.stop == "converged", "{file} {}: {}", r.run, r.stop);
            // measured on 2026-12-15: at most 2.00 mm and 0.351° (posit in
            // compare_pbvs_estimators.json; the others 1.24–1.81 mm, 0.09–0.22°);
            // margin 1.25
            assert!(
                r.final_flange_error_mm <= 2.5 && r.final_flange_error_deg <= 0.44,
                "{file} {}: {} mm {}°",
                r.run,
                r.final_flange_error_mm,
                r.final_flange_error_deg
            );
            assert_eq!(r.max_limit_violation_deg, 0.0);
            assert_eq!(r.min_visible_features, 8);
        }
        let summary = read_recording(&out).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(summary.blueprints >= 1, "{file}: the blueprint is embedded");
        for entity in ["/meta/scenario", "/meta/metrics"] {
            assert!(
                summary.static_entities.iter().any(|e| e == entity),
                "{file}: {entity} missing"
            );
        }
        let longest = m.runs.iter().map(|r| r.steps).max().unwrap();
        let figures = figure_entries(&setup, "x.rrd");
        assert_eq!(
            figures.iter().map(|f| f.figure).collect::<Vec<_>>(),
            vec![11, 12, 13, 14, 15, 16]
        );
        for (fig, &(number, _, entity, _)) in figures.iter().zip(&FIGURES) {
            assert_eq!(fig.figure, number);
            assert_eq!(fig.view_origin, format!("/plots/{entity}"));
            for (series, path) in &fig.series {
                let steps = if series == "desired" {
                    longest
                } else {
                    m.runs
                        .iter()
                        .find(|r| &r.run == series)
                        .expect("a run per series")
                        .steps
                };
                assert_eq!(path, &format!("/plots/{entity}/{series}"));
                let values = summary
                    .scalars
                    .get(path)
                    .unwrap_or_else(|| panic!("{file}: no series {path}"));
                let ids: Vec<i64> = values.iter().map(|(s, _)| *s).collect();
                assert_eq!(
                    ids,
                    (0..steps as i64).collect::<Vec<_>>(),
                    "{file} {path}: one value per step"
                );
                assert!(values.iter().all(|(_, x)| x.is_finite()), "{file} {path}: NaN");
            }
            assert_eq!(fig.series.len(), setup.runs.len() + 1);
        }
        // the desired series is constant: the true desired pose
        let desired = &summary.scalars["/plots/fig13_z/desired"];
        let z = setup.desired_camera_from_target().translation.vector.z;
        assert!(desired.iter().all(|(_, v)| (v - z).abs() < 1e-12), "{file}");
        // and each run ends on it: Z within 1 mm (measured on 2026-12-15: at most
        // 0.77 mm, posit in compare_pbvs_estimators.json; margin 1.3)
        for r in &m.runs {
            let series = &summary.scalars[&format!("/plots/fig13_z/{}", r.run)];
            let dz = series.last().unwrap().1 - z;
            assert!(dz.abs() < 1e-3, "{file} {}: final Z {dz:e} m from the desired", r.run);
        }
        eprintln!(
            "{file}: {}",
            m.runs
                .iter()
                .map(|r| format!("{} {} steps", r.run, r.steps))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
}

// ---------------------------------------------------------------- 7. scenario errors

#[test]
fn bad_pbvs_sections_name_the_field() {
    let base = scenario_value("paper_pbvs_epnp.json");
    let with = |edit: &dyn Fn(&mut Value)| {
        let mut v = base.clone();
        edit(&mut v);
        parse_err(&v)
    };
    // q_deg of the wrong length
    let e = with(&|v| v["pbvs"]["desired"]["q_deg"] = json!([0, 80, -100, 20]));
    assert_eq!(
        (e.file.as_str(), e.field.as_str()),
        ("bad.json", "pbvs.desired.q_deg"),
        "{e}"
    );
    assert!(e.message.contains("expected 5") && e.message.contains("got 4"), "{e}");
    let e = with(&|v| v["pbvs"]["start"]["q_deg"] = json!([15, 70, -88, 10, 25, 0]));
    assert_eq!(e.field, "pbvs.start.q_deg", "{e}");
    // a start outside the joint limits: CRS3 = θ2 + θ3 = 70° − 60° = +10° > 0
    let e = with(&|v| v["pbvs"]["start"]["q_deg"] = json!([15, 70, -60, 10, 25]));
    assert_eq!(e.field, "pbvs.start.q_deg[2]", "{e}");
    assert!(e.message.contains("J3"), "{e}");
    let e = with(&|v| v["pbvs"]["start"]["q_deg"] = json!([190, 70, -88, 10, 25]));
    assert_eq!(e.field, "pbvs.start.q_deg[0]", "{e}");
    // and a desired configuration outside tightened custom limits
    let e = with(&|v| v["pbvs"]["robot"]["upper_deg"] = json!([180, 110, 0, 110, -5]));
    assert_eq!(e.field, "pbvs.desired.q_deg[4]", "{e}");
    let e = with(&|v| v["pbvs"]["robot"]["upper_deg"] = json!([180, 110, 0]));
    assert_eq!(e.field, "pbvs.robot.upper_deg", "{e}");
    // an unknown law, with the nearest known one
    let e = with(&|v| v["pbvs"]["law"] = json!("ibvz"));
    assert_eq!(e.field, "pbvs.law", "{e}");
    assert!(e.message.contains("did you mean `ibvs`"), "{e}");
    // IBVS options on laws that have none, contradictions, runs
    let e = with(&|v| v["pbvs"]["interaction"] = json!("mean"));
    assert_eq!(e.field, "pbvs.interaction", "{e}");
    let e = with(&|v| {
        v["pbvs"]["law"] = json!("ibvs-desired");
        v["pbvs"]["interaction"] = json!("mean");
    });
    assert_eq!(e.field, "pbvs.interaction", "{e}");
    let e = with(&|v| v["pbvs"]["depth"] = json!("true"));
    assert_eq!(e.field, "pbvs.depth", "{e}");
    let e = with(&|v| v["pbvs"]["interaction"] = json!("middle"));
    assert_eq!(e.field, "pbvs.interaction", "{e}");
    let e = with(&|v| v["pbvs"]["latency_frames"] = json!(1000));
    assert_eq!(e.field, "pbvs.latency_frames", "{e}");
    let e = with(&|v| v["pbvs"]["control_input"] = json!(true));
    assert_eq!(e.field, "pbvs.control_input", "{e}");
    let e = with(&|v| v["pbvs"]["runs"] = json!([{ "law": "2.5d" }, { "law": "ibvs", "control_input": true }]));
    assert_eq!(e.field, "pbvs.runs[1].control_input", "{e}");
    let e = with(&|v| v["pbvs"]["runs"] = json!([{ "law": "2.5d" }, { "law": "2.5d" }]));
    assert_eq!(e.field, "pbvs.runs[1].name", "{e}");
    let e = with(&|v| v["pbvs"]["runs"] = json!([{ "law": "paper", "name": "a/b" }]));
    assert_eq!(e.field, "pbvs.runs[0].name", "{e}");
    let e = with(&|v| v["pbvs"]["runs"] = json!([{ "estimator": "posit" }]));
    assert_eq!(e.field, "pbvs.runs[0].estimator", "{e}");
    let e = with(&|v| v["pbvs"]["runs"] = json!([{ "law": "cMo", "depth": "true" }]));
    assert_eq!(e.field, "pbvs.runs[0].depth", "{e}");
    let e = with(&|v| v["pbvs"]["runs"] = json!([{ "law": "ibvs", "latency_frames": 101 }]));
    assert_eq!(e.field, "pbvs.runs[0].latency_frames", "{e}");
    let e = with(&|v| v["pbvs"]["runs"] = json!([{ "law": "ibvs", "colour": 1 }]));
    assert!(
        e.field.starts_with("pbvs.runs[0]") && e.message.contains("colour"),
        "{e}"
    );
    let e = with(&|v| {
        v["pbvs"]["include_truth"] = json!(true);
        v["pbvs"]["runs"] = json!([{ "law": "ibvs" }]);
    });
    assert_eq!(e.field, "pbvs.include_truth", "{e}");
    // a target not in view at the desired configuration (above the camera, behind it)
    let e = with(&|v| v["pbvs"]["target_pose"]["xyz"] = json!([0.30, 0.02, 1.5]));
    assert_eq!(e.field, "pbvs.desired", "{e}");
    assert!(e.message.contains("in view"), "{e}");
    // … or only partly in view (the cube moved 0.25 m sideways)
    let e = with(&|v| v["pbvs"]["target_pose"]["xyz"] = json!([0.30, 0.27, 0.05]));
    assert_eq!(e.field, "pbvs.desired", "{e}");
    // other fields of the section
    let e = with(&|v| v["pbvs"]["start"] = json!({ "random_spread_deg": 0 }));
    assert_eq!(e.field, "pbvs.start.random_spread_deg", "{e}");
    let e = with(&|v| v["pbvs"]["start"] = json!({ "q_deg": [15, 70, -88, 10, 25], "random_spread_deg": 10 }));
    assert_eq!(e.field, "pbvs.start", "{e}");
    let e = with(&|v| v["pbvs"]["max_steps"] = json!(0));
    assert_eq!(e.field, "pbvs.max_steps", "{e}");
    let e = with(&|v| v["pbvs"]["start"]["q_dgs"] = json!([0]));
    assert_eq!(e.field, "pbvs.start.q_dgs", "{e}");
    // q_crs_deg: the controller's angles, checked in them
    let e = with(&|v| v["pbvs"]["start"] = json!({ "q_crs_deg": [15, 70, 5, 0, 25] }));
    assert_eq!(e.field, "pbvs.start.q_crs_deg[2]", "{e}");
    assert!(e.message.contains("J3"), "{e}");
    let e = with(&|v| v["pbvs"]["start"] = json!({ "q_crs_deg": [15, 70, -18], }));
    assert_eq!(e.field, "pbvs.start.q_crs_deg", "{e}");
    let e =
        with(&|v| v["pbvs"]["start"] = json!({ "q_crs_deg": [15, 70, -18, -8, 25], "q_deg": [15, 70, -88, 10, 25] }));
    assert_eq!(e.field, "pbvs.start", "{e}");
    // stopping and the desired images
    let e = with(&|v| v["pbvs"]["tolerances"]["consecutive_frames"] = json!(0));
    assert_eq!(e.field, "pbvs.tolerances.consecutive_frames", "{e}");
    let e = with(&|v| v["pbvs"]["desired"]["frames"] = json!(0));
    assert_eq!(e.field, "pbvs.desired.frames", "{e}");
    let e = with(&|v| v["pbvs"]["start"]["frames"] = json!(4));
    assert_eq!(e.field, "pbvs.start.frames", "{e}");
    // the unedited file is fine
    parse(&base);
}

// ---------------------------------------------------------------- 8. joint angles, stopping, desired images

#[test]
fn controller_angles_give_the_same_configuration_as_dh_angles() {
    // the paper's start in DH angles (15, 70, −88, 10, 25) is, in CRS angles,
    // CRS3 = θ2 + θ3 = −18, CRS4 = θ2 + θ3 + θ4 = −8
    let dh = scenario_value("paper_pbvs_epnp.json");
    let mut crs = dh.clone();
    crs["pbvs"]["start"] = json!({ "q_crs_deg": [15, 70, -18, -8, 25] });
    crs["pbvs"]["desired"] = json!({ "q_crs_deg": [0, 80, -20, 0, 0] });
    let (a, b) = (parse(&dh), parse(&crs));
    let sa = pbvs::setup(&a, a.pbvs.as_ref().unwrap(), "a").unwrap();
    let sb = pbvs::setup(&b, b.pbvs.as_ref().unwrap(), "b").unwrap();
    for (x, y) in [(&sa.start, &sb.start), (&sa.desired, &sb.desired)] {
        let d = x
            .joint_positions()
            .iter()
            .zip(y.joint_positions())
            .map(|(p, q)| (p - q).abs());
        assert!(d.fold(0.0, f64::max) < 1e-12);
        assert!(pose_distance(&x.base_from_flange(), &y.base_from_flange()).0 < 1e-12);
    }
    let c: Vec<f64> = sb.start.controller_positions().iter().map(|x| x.to_degrees()).collect();
    for (got, want) in c.iter().zip([15.0, 70.0, -18.0, -8.0, 25.0]) {
        assert!((got - want).abs() < 1e-9, "{c:?}");
    }
}

#[test]
fn one_noisy_frame_within_tolerance_does_not_stop_the_run() {
    // the paper's EPnP scenario (0.5 px): with one frame enough the run stops at step 51,
    // its true error then 0.61 mm / 0.16°; three frames in a row take longer
    let mut one = scenario_value("paper_pbvs_epnp.json");
    one["pbvs"]["tolerances"]["consecutive_frames"] = json!(1);
    let (_, first) = simulate(&parse(&one));
    let (_, three) = simulate(&Scenario::load(&scenario_path("paper_pbvs_epnp.json")).unwrap());
    let (a, b) = (&first[0], &three[0]);
    assert_eq!(a.end.stop, StopReason::Converged);
    assert_eq!(b.end.stop, StopReason::Converged);
    assert!(b.steps.len() > a.steps.len(), "{} vs {}", b.steps.len(), a.steps.len());
    // the same run up to the first stop: the same noise, the same motion
    for (x, y) in a.steps.iter().zip(&b.steps) {
        assert_eq!(x.q, y.q);
    }
    eprintln!(
        "paper EPnP, 0.5 px: converged after {} steps with 1 frame within tolerance, {} with 3 in a row",
        a.steps.len(),
        b.steps.len()
    );
}

#[test]
fn averaging_desired_images_shrinks_the_desired_pose_bias() {
    // 1 px noise, EPnP; the bias of K averaged images against one image, over 12 seeds
    let bias = |frames: usize| {
        let mut total = (0.0, 0.0);
        for seed in 0..12u64 {
            let mut v = scenario_value("paper_pbvs_epnp.json");
            v["seed"] = json!(seed);
            v["noise"] = json!({ "sigma": 1.0 });
            v["pbvs"]["desired"]["frames"] = json!(frames);
            v["pbvs"]["max_steps"] = json!(1);
            let (_, runs) = simulate(&parse(&v));
            total.0 += runs[0].metrics.desired_pose_bias_mm;
            total.1 += runs[0].metrics.desired_pose_bias_deg;
        }
        (total.0 / 12.0, total.1 / 12.0)
    };
    let (one, sixteen) = (bias(1), bias(16));
    eprintln!(
        "desired-pose bias at 1 px, mean of 12 seeds: 1 image {:.3} mm / {:.4}°, 16 images {:.3} mm / {:.4}°",
        one.0, one.1, sixteen.0, sixteen.1
    );
    // averaging 16 images divides the pixel noise by 4: the bias by about as much
    assert!(
        sixteen.0 < 0.4 * one.0 && sixteen.1 < 0.4 * one.1,
        "{one:?} {sixteen:?}"
    );
    // K = 1 is the single desired image of before: the same desired pose
    let mut v = scenario_value("paper_pbvs_epnp.json");
    v["pbvs"]["desired"]["frames"] = json!(1);
    let (_, a) = simulate(&parse(&v));
    let (_, b) = simulate(&Scenario::load(&scenario_path("paper_pbvs_epnp.json")).unwrap());
    assert_eq!(
        a[0].start.desired_camera_from_target,
        b[0].start.desired_camera_from_target
    );
}

// ---------------------------------------------------------------- 9. IBVS and 2½-D

/// The truth and EPnP runs of `laws`, on `v`'s scenario.
fn with_law_runs(v: &mut Value, laws: &[&str]) {
    let mut runs = Vec::new();
    for law in laws {
        for estimator in ["truth", "epnp"] {
            runs.push(json!({ "law": law, "estimator": estimator, "name": format!("{law}-{estimator}") }));
        }
    }
    v["estimators"] = json!(["epnp"]);
    v["pbvs"]["include_truth"] = json!(false);
    v["pbvs"]["runs"] = json!(runs);
}

#[test]
fn ibvs_and_two_and_half_d_converge_on_the_arm_from_twenty_random_starts() {
    let (tol_t, tol_r) = (1e-3, 0.1f64.to_radians());
    let mut steps: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for seed in 0..20u64 {
        let mut v = paper_noise_free();
        v["seed"] = json!(seed);
        v["pbvs"]["start"] = json!({ "random_spread_deg": 30 });
        v["pbvs"]["max_steps"] = json!(1000);
        with_law_runs(&mut v, &["ibvs", "ibvs-mean", "2.5d"]);
        let (_, runs) = simulate(&parse(&v));
        assert_eq!(runs.len(), 6);
        for run in &runs {
            let name = run.name();
            assert_eq!(run.end.stop, StopReason::Converged, "seed {seed} {name}");
            let (t, r) = run.last().true_error;
            assert!(
                t <= tol_t && r <= tol_r,
                "seed {seed} {name}: true error {:.4} mm {:.4}°",
                t * 1e3,
                r.to_degrees()
            );
            steps.entry(name.to_string()).or_default().push(run.steps.len());
        }
    }
    eprintln!("the Catalyst-5T, 20 random starts (±30°), noise-free, steps to 1 mm / 0.1° on 3 frames:");
    for (name, v) in &steps {
        eprintln!(
            "  {name:<16} median {:>5.1}  max {:>3}",
            median(v),
            v.iter().max().unwrap()
        );
    }
    // noise-free EPnP gives the true depths: its runs step as the truth's
    for law in ["ibvs", "ibvs-mean", "2.5d"] {
        assert_eq!(steps[&format!("{law}-epnp")], steps[&format!("{law}-truth")], "{law}");
    }
}

#[test]
fn ibvs_and_two_and_half_d_converge_on_the_free_flyer_from_twenty_random_starts() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(77);
    let desired = Pose::from_parts(Translation3::new(0.01, -0.02, -0.5), UnitQuaternion::identity());
    let mut steps: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    let (mut done, mut redrawn) = (0, 0);
    while done < 20 {
        // a start within 8 cm and 40° of the desired pose, the whole cube in view
        let axis = nalgebra::Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let turn = UnitQuaternion::from_scaled_axis(axis.normalize() * rng.random_range(0.0..40f64.to_radians()));
        let shift = Translation3::new(
            rng.random_range(-0.08..0.08),
            rng.random_range(-0.08..0.08),
            rng.random_range(-0.08..0.08),
        );
        let start = Pose::from_parts(shift, UnitQuaternion::identity())
            * desired
            * Pose::from_parts(Translation3::identity(), turn);
        let mut v = free_flyer_scenario(None);
        v["pbvs"]["desired"] = json!({ "flange": pose_spec(&desired) });
        v["pbvs"]["start"] = json!({ "flange": pose_spec(&start) });
        v["pbvs"]["max_steps"] = json!(1000);
        with_law_runs(&mut v, &["ibvs", "ibvs-mean", "ibvs-desired", "2.5d"]);
        let s = match Scenario::from_json(&v.to_string(), "<test>") {
            Ok(s) => s,
            // the cube not wholly in view from this start: draw again; any other
            // rejection is a failure
            Err(e) if e.field == "pbvs.start" && e.message.contains("in view") => {
                // measured: 3 redrawn for 20 kept (13 % of the draws); 10 is 4 standard
                // errors above, so a change that puts the cube out of view far more
                // often fails instead of being drawn around
                redrawn += 1;
                assert!(redrawn <= 10, "{redrawn} starts redrawn for {done} kept");
                continue;
            }
            Err(e) => panic!("start {done}: {e}"),
        };
        done += 1;
        let (_, runs) = simulate(&s);
        for run in &runs {
            let name = run.name();
            assert_eq!(run.end.stop, StopReason::Converged, "start {done} {name}");
            let (t, r) = run.last().true_error;
            assert!(
                t <= 1e-3 && r <= 0.1f64.to_radians(),
                "start {done} {name}: {t} m {r} rad"
            );
            steps.entry(name.to_string()).or_default().push(run.steps.len());
        }
    }
    eprintln!("the free flyer, 20 random starts (±8 cm, ≤ 40°), noise-free, steps to 1 mm / 0.1° on 3 frames ({redrawn} redrawn):");
    for (name, v) in &steps {
        eprintln!(
            "  {name:<16} median {:>5.1}  max {:>3}",
            median(v),
            v.iter().max().unwrap()
        );
    }
}

#[cfg(feature = "record")]
#[test]
fn a_turn_about_the_optical_axis_makes_ibvs_retreat_and_pbvs_features_wander() {
    let file = "compare_servo_laws_optical_axis.json";
    let s = Scenario::load(&scenario_path(file)).unwrap();
    let (setup, runs) = simulate(&s);
    let names: Vec<&str> = runs.iter().map(|r| r.name()).collect();
    assert_eq!(names, ["paper", "cdMc", "ibvs", "ibvs-mean", "2.5d"]);
    let m = |name: &str| &runs.iter().find(|r| r.name() == name).unwrap().metrics;
    for r in &runs {
        assert!(r.metrics.converged, "{}: {}", r.name(), r.metrics.stop);
        eprintln!(
            "optical axis, {:<9} {:>3} steps: retreat {:6.1} mm, closest to the border {:5.1} px, excursion {:5.1} px",
            r.name(),
            r.metrics.steps,
            r.metrics.max_retreat_mm,
            r.metrics.min_border_margin_px,
            r.metrics.feature_excursion_px
        );
    }
    // IBVS retreats, clearly more than 2½-D (measured 122 mm against 0.5)
    assert!(m("ibvs").max_retreat_mm > 50.0, "{}", m("ibvs").max_retreat_mm);
    assert!(m("2.5d").max_retreat_mm < 5.0 && m("ibvs").max_retreat_mm > 20.0 * m("2.5d").max_retreat_mm);
    // PBVS turns the camera in place (no retreat) and the features swing towards the
    // image's shorter side (measured 110 px closer to the border than at either end);
    // 2½-D keeps them in (0 px)
    for pbvs in ["paper", "cdMc"] {
        assert!(m(pbvs).max_retreat_mm < 5.0, "{pbvs}");
        assert!(
            m(pbvs).feature_excursion_px > 50.0,
            "{pbvs}: {}",
            m(pbvs).feature_excursion_px
        );
    }
    assert!(
        m("2.5d").feature_excursion_px < 10.0,
        "{}",
        m("2.5d").feature_excursion_px
    );
    // the retreat is the camera's: the true depth of the target, against the two ends
    let ibvs = runs.iter().find(|r| r.name() == "ibvs").unwrap();
    let depth = |s: &PbvsStep| s.camera_from_target.translation.vector.z;
    let deepest = ibvs.steps.iter().map(depth).fold(f64::NEG_INFINITY, f64::max);
    let ends = depth(&ibvs.steps[0]).max(setup.desired_camera_from_target().translation.vector.z);
    assert!(((deepest - ends) * 1e3 - m("ibvs").max_retreat_mm).abs() < 1e-9);
    // the start is the desired configuration turned about the optical axis
    let start = &ibvs.steps[0];
    let d = setup.desired_camera_from_target().inverse() * start.camera_from_target;
    assert!((d.rotation.angle() - 150f64.to_radians()).abs() < 1e-9);
    // the recording carries the figures of both
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("oa.rrd");
    run_scenario(&s, &Sink::Save(out.clone())).unwrap();
    let summary = read_recording(&out).unwrap();
    for run in &names {
        for series in ["servo/border_margin_px", "servo/image_error_px", "fig13_z"] {
            let values = &summary.scalars[&format!("/plots/{series}/{run}")];
            assert!(
                !values.is_empty() && values.iter().all(|(_, x)| x.is_finite()),
                "{series}/{run}"
            );
        }
    }
    let margins = &summary.scalars["/plots/servo/border_margin_px/paper"];
    let least = margins.iter().map(|(_, x)| *x).fold(f64::INFINITY, f64::min);
    assert!(
        (least - m("paper").min_border_margin_px).abs() < 1e-9,
        "the plot is the metric"
    );
}

#[test]
fn latency_delays_every_command_by_whole_frames() {
    for latency in [0usize, 1, 4] {
        let mut v = scenario_value("paper_pbvs_epnp.json");
        v["pbvs"]["latency_frames"] = json!(latency);
        let (_, runs) = simulate(&parse(&v));
        let run = &runs[0];
        assert_eq!(run.end.stop, StopReason::Converged, "latency {latency}");
        for (k, s) in run.steps[..run.steps.len() - 1].iter().enumerate() {
            let executed = s.motion.as_ref().unwrap().commanded_twist_base;
            if k < latency {
                assert_eq!(
                    executed,
                    nalgebra::Vector6::zeros(),
                    "latency {latency} step {k}: no command yet"
                );
            } else {
                let computed = run.steps[k - latency].control.as_ref().unwrap().flange_twist_base;
                assert_eq!(executed, computed, "latency {latency} step {k}");
            }
        }
        eprintln!("latency {latency} frames: converged in {} steps", run.steps.len());
    }
}

#[test]
fn the_ekf_told_the_camera_motion_tracks_better_with_and_without_latency() {
    let s = Scenario::load(&scenario_path("ekf_control_input.json")).unwrap();
    let (_, runs) = simulate(&s);
    let m = |name: &str| &runs.iter().find(|r| r.name() == name).unwrap().metrics;
    for r in &runs {
        assert!(r.metrics.converged, "{}", r.name());
        eprintln!(
            "{:<11} {:>3} steps, RMS estimation error {:.3} mm / {:.3}°, true error at the stop {:.2} mm / {:.3}°",
            r.name(),
            r.metrics.steps,
            r.metrics.rms_estimation_error_mm,
            r.metrics.rms_estimation_error_deg,
            r.metrics.final_flange_error_mm,
            r.metrics.final_flange_error_deg
        );
    }
    for lag in ["", "-lag5"] {
        let (cv, u, epnp) = (
            m(&format!("ekf{lag}")),
            m(&format!("ekf-u{lag}")),
            m(&format!("epnp{lag}")),
        );
        // measured: 0.104° against 0.205° (no latency), 0.109° against 0.277° (5 frames)
        assert!(u.rms_estimation_error_deg < 0.6 * cv.rms_estimation_error_deg, "{lag}");
        assert!(
            u.rms_estimation_error_deg < 0.7 * epnp.rms_estimation_error_deg,
            "{lag}"
        );
    }
    // without the input, latency makes the constant-velocity EKF lag more
    assert!(m("ekf-lag5").rms_estimation_error_deg > m("ekf").rms_estimation_error_deg);
}

#[cfg(feature = "record")]
#[test]
fn ibvs_and_two_and_half_d_with_every_estimator_and_an_unusual_camera() {
    // fx ≠ fy (10 µm × 12 µm pixels) and an off-centre principal point; noise-free
    let mut v = paper_noise_free();
    v["camera"] = json!({ "pixel_pitch": [1e-5, 1.2e-5], "principal_point": [600, 470] });
    v["estimators"] = json!(["posit", "posit-centroid", "epnp", "epnp-gn", "ekf"]);
    v["estimator_params"] = json!({ "ekf": { "r": 1.0 } });
    v["pbvs"]["max_steps"] = json!(1000);
    let mut runs = Vec::new();
    for law in ["ibvs", "ibvs-mean", "2.5d"] {
        for est in ["posit", "epnp", "epnp-gn", "ekf"] {
            runs.push(json!({ "law": law, "estimator": est }));
        }
    }
    v["pbvs"]["runs"] = json!(runs);
    let (_, runs) = simulate(&parse(&v));
    assert_eq!(runs.len(), 12);
    for run in &runs {
        let name = run.name();
        assert_eq!(run.end.stop, StopReason::Converged, "{name}");
        let (t, r) = run.last().true_error;
        assert!(t <= 1e-3 && r <= 0.1f64.to_radians(), "{name}: {t} m {r} rad");
    }
    // the names come from the law and the estimator
    assert_eq!(runs[0].name(), "ibvs-posit");
    assert_eq!(runs[11].name(), "2.5d-ekf");
    // `compare` makes one run per estimator: a scenario with its own runs is refused
    let mut s = parse(&v);
    let e = vservo::app::compare(
        &mut s,
        &[vservo::estimate::Method::Epnp],
        &Sink::Save("/nonexistent/x.rrd".into()),
    )
    .unwrap_err();
    assert!(e.to_string().contains("pbvs.runs"), "{e}");
}

#[test]
fn ibvs_takes_its_depths_from_the_estimate_or_the_truth() {
    let first_twists = |sigma: f64| {
        let mut v = scenario_value("paper_pbvs_epnp.json");
        v["noise"] = json!({ "sigma": sigma });
        // above the estimates' scatter at 1 px
        v["pbvs"]["tolerances"] = json!({ "translation_m": 0.002, "rotation_deg": 0.3 });
        v["pbvs"]["runs"] = json!([
            { "name": "estimated", "law": "ibvs", "depth": "estimated" },
            { "name": "true", "law": "ibvs", "depth": "true" }
        ]);
        let (_, runs) = simulate(&parse(&v));
        for r in &runs {
            assert_eq!(r.end.stop, StopReason::Converged, "{sigma} px {}", r.name());
        }
        let twist = |r: &Run| r.steps[0].control.as_ref().unwrap().flange_twist_base;
        (twist(&runs[0]), twist(&runs[1]))
    };
    // noise-free EPnP recovers the pose: the estimated depths are the true ones
    let (a, b) = first_twists(0.0);
    assert!((a - b).norm() < 1e-9 * a.norm(), "{a} vs {b}");
    // with noise they differ, a little
    let (a, b) = first_twists(1.0);
    let d = (a - b).norm() / a.norm();
    assert!(d > 1e-5 && d < 0.05, "relative difference {d}");
}

// ---------------------------------------------------------------- 10. the other stop reasons

/// The step limit: a run that needs N steps to converge converges with `max_steps = N`
/// and stops with `MaxSteps` after exactly N − 1 steps with `max_steps = N − 1`, every
/// one of which moved the robot. Five steps stop every run far from the goal.
#[test]
fn the_step_limit_stops_a_run_after_exactly_max_steps() {
    let mut v = paper_noise_free();
    v["estimators"] = json!(["posit", "epnp", "ekf"]);
    v["pbvs"]["include_truth"] = json!(true);
    let (_, full) = simulate(&parse(&v));
    for (i, run) in full.iter().enumerate() {
        assert_eq!(run.end.stop, StopReason::Converged, "{}", run.name());
        let n = run.steps.len();
        for (max_steps, stop) in [(n, StopReason::Converged), (n - 1, StopReason::MaxSteps)] {
            v["pbvs"]["max_steps"] = json!(max_steps);
            let (_, runs) = simulate(&parse(&v));
            let r = &runs[i];
            assert_eq!(
                (&r.end.stop, r.end.steps, r.steps.len()),
                (&stop, max_steps, max_steps),
                "{}",
                r.name()
            );
            // the same steps as the run without the limit, up to it
            for (a, b) in r.steps.iter().zip(&run.steps) {
                assert_eq!(a.q, b.q, "{} step {}", r.name(), a.step);
            }
        }
    }
    v["pbvs"]["max_steps"] = json!(5);
    let (_, runs) = simulate(&parse(&v));
    assert_eq!(runs.len(), 4);
    for r in &runs {
        assert_eq!(r.end.stop, StopReason::MaxSteps, "{}", r.name());
        assert_eq!(r.steps.iter().map(|s| s.step).collect::<Vec<_>>(), vec![0, 1, 2, 3, 4]);
        assert!(
            r.steps.iter().all(|s| s.motion.is_some()),
            "{}: every step moved",
            r.name()
        );
        assert!(r.last().true_error.0 > 0.01, "{}: still far", r.name());
        assert_eq!(r.metrics.stop, "step limit reached");
    }
    assert_eq!(
        serde_json::to_value(&StopReason::MaxSteps).unwrap()["reason"],
        "max-steps"
    );
    assert_eq!(StopReason::MaxSteps.to_string(), "step limit reached");
}

/// A target of five points: a 10 cm square (z = 0) and one point 10 cm above it, seen
/// near the right border of the desired image (x ≈ 1200 of 1280 px). The start is the
/// desired configuration with the wrist rolled by 178°: on the way back the image turns
/// about the principal point and the fifth point passes beyond the top or bottom border
/// (the image is 1024 px high) while the square stays in view. POSIT, left with the four
/// coplanar points — enough features, no pose — stops with `EstimationFailed` at that
/// frame; EPnP (planar case) servos on through the loss and converges.
#[test]
fn an_estimator_error_stops_the_run_with_its_message() {
    let mut v = scenario_value("paper_pbvs_epnp.json");
    v["noise"] = json!({ "sigma": 0.0 });
    v["target"] = json!({ "points": [
        [-0.05, -0.05, 0.0], [0.05, -0.05, 0.0], [0.05, 0.05, 0.0], [-0.05, 0.05, 0.0], [0.128, -0.055, 0.1]
    ] });
    v["estimators"] = json!(["posit", "epnp"]);
    v["pbvs"]["start"] = json!({ "q_deg": [0, 80, -100, 20, 178] });
    let (_, runs) = simulate(&parse(&v));
    let (posit, epnp) = (&runs[0], &runs[1]);
    assert_eq!((posit.name(), epnp.name()), ("posit", "epnp"));
    let StopReason::EstimationFailed { message } = &posit.end.stop else {
        panic!("posit: {:?}", posit.end.stop);
    };
    assert!(message.contains("non-coplanar"), "{message}");
    let last = posit.last();
    // enough features in view (not `FeaturesLost`): the four of the square
    assert_eq!(last.observation.ids, vec![0, 1, 2, 3]);
    assert!(last.observation.len() >= pbvs::MIN_FEATURES);
    assert!(last.estimate.is_none() && last.control.is_none() && last.motion.is_none());
    // before it, all five in view, estimated and moved
    for s in &posit.steps[..posit.steps.len() - 1] {
        assert_eq!(s.observation.len(), 5, "step {}", s.step);
        assert!(s.estimate.is_some() && s.motion.is_some(), "step {}", s.step);
    }
    assert!(posit.steps.len() > 1, "the fifth point leaves during the motion");
    assert_eq!(posit.metrics.stop, format!("estimation failed: {message}"));
    let json = serde_json::to_value(&posit.end.stop).unwrap();
    assert_eq!(json["reason"], "estimation-failed");
    assert_eq!(json["message"], message.as_str());
    // EPnP loses the fifth point too, for some frames, estimates from the square and
    // converges
    let square_only = epnp.steps.iter().filter(|s| s.observation.ids == [0, 1, 2, 3]).count();
    assert!(square_only > 0, "EPnP's run loses the fifth point too");
    assert!(epnp.steps.iter().all(|s| s.estimate.is_some()));
    assert_eq!(epnp.end.stop, StopReason::Converged);
}

/// The robot fails to move: the joint-rate solver is given a negative damping (which
/// the scenario validation refuses; a library user can still put it in a setup). Every
/// run stops at its first step with `RobotFailed` and the solver's message; the control
/// law ran, the robot did not move.
#[test]
fn a_robot_error_stops_the_run_with_its_message() {
    let mut v = paper_noise_free();
    v["pbvs"]["include_truth"] = json!(true);
    v["pbvs"]["solver"] = json!({ "damping": -1.0 });
    let e = parse_err(&v);
    assert_eq!(e.field, "pbvs.solver", "{e}");
    assert!(e.to_string().contains("damping"), "{e}");
    v["pbvs"]["solver"] = json!({ "damping": 1e-4 });
    let s = parse(&v);
    let mut setup = pbvs::setup(&s, s.pbvs.as_ref().unwrap(), "<test>").unwrap();
    setup.solver.damping = -1.0;
    let (lower, upper) = limits_of(&setup);
    let mut c = Collect {
        runs: Vec::new(),
        current: None,
        metrics: PbvsAccumulator::new(lower, upper),
    };
    let ends = pbvs::run(&s, &setup, &mut c).unwrap();
    assert_eq!(ends.len(), 2);
    for run in &c.runs {
        let StopReason::RobotFailed { message } = &run.end.stop else {
            panic!("{}: {:?}", run.name(), run.end.stop);
        };
        assert!(message.contains("damping must be finite and non-negative"), "{message}");
        assert_eq!(run.steps.len(), 1);
        let s0 = &run.steps[0];
        assert!(s0.control.is_some() && s0.motion.is_none(), "{}", run.name());
        assert_eq!(s0.q, setup.start.joint_positions());
        assert_eq!(run.metrics.stop, format!("robot failed: {message}"));
        let json = serde_json::to_value(&run.end.stop).unwrap();
        assert_eq!(json["reason"], "robot-failed");
    }
}

// ---------------------------------------------------------------- 11. the trace

#[cfg(feature = "record")]
/// `--trace FILE.csv` of a PBVS experiment: the header names every column as
/// `src/trace.rs` documents (typed out here), and every row holds the state of its step
/// as the loop reported it: joint angles, the camera in the base frame, the true and
/// estimated poses (RPY of eq. 1), the control error and the four twists, empty where
/// the step has none (the truth run's estimate, the last step's motion).
#[test]
fn the_pbvs_trace_has_the_documented_columns_and_the_step_values() {
    let mut v = scenario_value("paper_pbvs_epnp.json");
    v["pbvs"]["include_truth"] = json!(true);
    let s = parse(&v);
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("t.csv");
    let mut options = vservo::app::RunOptions::new(Sink::Save(dir.path().join("t.rrd")));
    options.trace = Some(trace.clone());
    vservo::app::run_scenario_with(&s, &options).unwrap();
    let text = std::fs::read_to_string(&trace).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut want: Vec<String> = ["run", "step", "time", "q1", "q2", "q3", "q4", "q5"]
        .iter()
        .chain(&[
            "camera_x",
            "camera_y",
            "camera_z",
            "camera_qx",
            "camera_qy",
            "camera_qz",
            "camera_qw",
        ])
        .map(|c| c.to_string())
        .collect();
    for prefix in ["true", "est"] {
        want.extend(["X", "Y", "Z", "roll", "pitch", "yaw"].map(|c| format!("{prefix}_{c}")));
    }
    want.extend(["tx", "ty", "tz", "rx", "ry", "rz"].map(|c| format!("error_{c}")));
    for prefix in ["twist", "achieved", "residual", "limited"] {
        want.extend(["vx", "vy", "vz", "wx", "wy", "wz"].map(|c| format!("{prefix}_{c}")));
    }
    assert_eq!(header, want);
    let (_, runs) = simulate(&s);
    let steps: Vec<(&str, &PbvsStep)> = runs
        .iter()
        .flat_map(|r| r.steps.iter().map(move |st| (r.name(), st)))
        .collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), steps.len());
    assert!(
        runs.iter().any(|r| r.last().motion.is_none()),
        "a run ends without a move"
    );
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let close = |cell: &str, want: f64, what: &str| {
        let got: f64 = cell.parse().unwrap_or_else(|e| panic!("{what}: `{cell}`: {e}"));
        // 9 decimals are written
        assert!((got - want).abs() <= 1e-9, "{what}: {got} against {want}");
    };
    let rpy = |p: &Pose| {
        let t = p.translation.vector;
        let [r, pi, y] = rpy_from_rotation(&p.rotation.to_rotation_matrix());
        [t.x, t.y, t.z, r, pi, y]
    };
    for (row, (run, st)) in rows.iter().zip(&steps) {
        let at = format!("{run} step {}", st.step);
        assert_eq!(row.len(), header.len(), "{at}");
        assert_eq!((row[0], row[1]), (*run, st.step.to_string().as_str()), "{at}");
        close(row[col("time")], st.step as f64 * s.period, &at);
        for j in 0..5 {
            close(row[col(&format!("q{}", j + 1))], st.q[j], &format!("{at} q{}", j + 1));
        }
        let cam = st.base_from_camera;
        let q = cam.rotation.quaternion();
        let t = cam.translation.vector;
        for (name, x) in [
            "camera_x",
            "camera_y",
            "camera_z",
            "camera_qx",
            "camera_qy",
            "camera_qz",
            "camera_qw",
        ]
        .iter()
        .zip([t.x, t.y, t.z, q.i, q.j, q.k, q.w])
        {
            close(row[col(name)], x, &format!("{at} {name}"));
        }
        let names = ["X", "Y", "Z", "roll", "pitch", "yaw"];
        for (c, x) in names.iter().zip(rpy(&st.camera_from_target)) {
            close(row[col(&format!("true_{c}"))], x, &format!("{at} true_{c}"));
        }
        match &st.estimate {
            Some(e) => {
                for (c, x) in names.iter().zip(rpy(&e.camera_from_target)) {
                    close(row[col(&format!("est_{c}"))], x, &format!("{at} est_{c}"));
                }
            }
            None => assert!(names.iter().all(|c| row[col(&format!("est_{c}"))].is_empty()), "{at}"),
        }
        assert_eq!(st.estimate.is_none(), *run == "truth", "{at}");
        let ctl = st.control.as_ref().expect("the control law ran on every step");
        for (c, x) in ["tx", "ty", "tz", "rx", "ry", "rz"].iter().zip(ctl.error.iter()) {
            close(row[col(&format!("error_{c}"))], *x, &format!("{at} error_{c}"));
        }
        let twist_names = ["vx", "vy", "vz", "wx", "wy", "wz"];
        match &st.motion {
            Some(m) => {
                for (prefix, tw) in [
                    ("twist", &m.commanded_twist_base),
                    ("achieved", &m.achieved_twist_base),
                    ("residual", &m.least_squares_residual),
                    ("limited", &m.limited_twist_base),
                ] {
                    for (c, x) in twist_names.iter().zip(tw.iter()) {
                        close(row[col(&format!("{prefix}_{c}"))], *x, &format!("{at} {prefix}_{c}"));
                    }
                }
            }
            None => assert!(row[col("twist_vx")..].iter().all(|c| c.is_empty()), "{at}"),
        }
    }
}

/// A gain high enough that the commanded joint rates exceed the arm's speed limits: the
/// rates are scaled down (direction kept), the steps counted as saturated in the metrics
/// (the invariants check the count against the steps), and the loop still converges.
#[test]
fn a_high_gain_saturates_the_joint_speeds_and_still_converges() {
    let mut v = paper_noise_free();
    v["pbvs"]["gain"] = json!({ "constant": 40.0 });
    let (_, runs) = simulate(&parse(&v));
    for run in &runs {
        assert!(run.metrics.steps_saturated > 0, "{}: never saturated", run.name());
        assert_eq!(run.end.stop, StopReason::Converged, "{}", run.name());
    }
}
