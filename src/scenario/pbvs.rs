//! The `pbvs` section of a scenario, checked and resolved into the core's types: the arm
//! (its DH table and limits), the start and desired robot models, the camera mount, the
//! target's pose, the law, gain, solver and tolerances.
//!
//! Validation lives here, with the scenario: [`resolve`] checks every field and returns
//! a [`ResolvedPbvs`], or the first problem as a [`ScenarioError`] naming the field.
//! The simulation (`sim::pbvs::setup`) builds its experiment from a resolved section;
//! nothing here calls into the simulation.

use super::{ConfigurationSpec, PbvsSpec, RobotKind, Scenario, ScenarioError, MAX_STEPS};
use crate::control::features::{Depth, Interaction};
use crate::control::{ControlLaw, Gain, JointRateSolver, Tolerances};
use crate::estimate::Method;
use crate::geometry::Pose;
use crate::robot::{catalyst5t, ArmRobot, DhLink, FreeFlyer, JointLimits, RobotModel, SerialArm};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The most links of a scenario's `dh` arm.
pub const MAX_LINKS: usize = 32;

/// The most desired images a scenario may average.
pub const MAX_DESIRED_FRAMES: usize = 1000;

/// The random-start stream's seed offset: the start has a stream of its own, so drawing
/// it does not change the pixel noise.
const START_STREAM: u64 = 0x5eed_57a7_0000_0001;

/// The most frames of latency a scenario may ask for.
pub const MAX_LATENCY_FRAMES: usize = 100;

/// What is in the loop: an estimator, or the true pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum PoseSource {
    /// The true relative pose (a reference run).
    Truth,
    /// An estimator on the camera's images.
    Estimator(Method),
}

impl PoseSource {
    /// `truth` or the estimator's name.
    pub fn name(&self) -> &'static str {
        match self {
            PoseSource::Truth => "truth",
            PoseSource::Estimator(m) => m.as_str(),
        }
    }
}

/// One run of a PBVS experiment: what is in the loop and how it is servoed.
#[derive(Debug, Clone, PartialEq)]
pub struct PbvsRun {
    /// Its name in the metrics, the plots' legends and the recording's entity paths:
    /// letters, digits, `.`, `-` and `_` only.
    pub name: String,
    /// The estimator in the loop, or the truth.
    pub source: PoseSource,
    /// The law.
    pub law: ControlLaw,
    /// Where IBVS takes its depths (other laws ignore it).
    pub depth: Depth,
    /// Whole frames between an image and the command computed from it.
    pub latency_frames: usize,
    /// The estimator is told the camera's commanded motion (the EKF uses it).
    pub control_input: bool,
}

impl PbvsRun {
    /// A run named after its source (`truth` or the estimator), with these settings.
    pub fn named_after_source(
        source: PoseSource,
        law: ControlLaw,
        depth: Depth,
        latency_frames: usize,
        control_input: bool,
    ) -> Self {
        PbvsRun {
            name: source.name().to_string(),
            source,
            law,
            depth,
            latency_frames,
            control_input,
        }
    }

    /// Its name.
    pub fn name(&self) -> &str {
        &self.name
    }
}

/// True for a usable run name: 1 to 64 letters, digits, `.`, `-` or `_` (it becomes
/// part of the recording's entity paths).
pub fn is_run_name(name: &str) -> bool {
    (1..=64).contains(&name.len())
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_'))
}

/// A law's part of a default run name: its name, `cdMc` for c\*Mc (as ViSP writes it).
fn law_part(law: ControlLaw) -> &'static str {
    match law {
        ControlLaw::DesiredCameraFromCamera => "cdMc",
        other => other.name(),
    }
}

/// A checked `pbvs` section in the core's types.
#[derive(Debug, Clone)]
pub struct ResolvedPbvs {
    /// The robot at its start configuration (a random start drawn from the seed).
    pub start: RobotModel,
    /// The robot at its desired configuration.
    pub desired: RobotModel,
    /// The eye-in-hand mount T_C^E.
    pub flange_from_camera: Pose,
    /// The target in the base frame.
    pub base_from_target: Pose,
    /// The control law.
    pub law: ControlLaw,
    /// Its gain.
    pub gain: Gain,
    /// The joint-rate solve.
    pub solver: JointRateSolver,
    /// Stopping tolerances.
    pub tolerances: Tolerances,
    /// The tolerances of success, on the true pose.
    pub true_tolerances: TrueTolerances,
    /// The step limit.
    pub max_steps: usize,
    /// Desired images averaged before the desired pose is estimated.
    pub desired_frames: usize,
    /// The section's IBVS depths, latency and control input (each run has its own).
    pub depth: Depth,
    /// The section's latency (frames).
    pub latency_frames: usize,
    /// The section's control input.
    pub control_input: bool,
    /// The runs, in order.
    pub runs: Vec<PbvsRun>,
}

fn field_err(file: &str, field: &str, message: impl Into<String>) -> ScenarioError {
    ScenarioError {
        file: file.to_string(),
        field: field.to_string(),
        message: message.into(),
    }
}

fn degrees(v: &[f64]) -> Vec<f64> {
    v.iter().map(|d| d.to_radians()).collect()
}

/// Check the `pbvs` section (called by [`Scenario::validate`]).
pub fn validate(scenario: &Scenario, spec: &PbvsSpec, file: &str) -> Result<(), ScenarioError> {
    resolve(scenario, spec, file).map(|_| ())
}

/// Check the `pbvs` section and resolve it; errors name the field.
pub fn resolve(scenario: &Scenario, spec: &PbvsSpec, file: &str) -> Result<ResolvedPbvs, ScenarioError> {
    let arm = build_arm(spec, file)?;
    let flange_from_camera = match &spec.mount {
        Some(m) => {
            m.check("pbvs.mount", file)?;
            m.pose()
        }
        None => catalyst5t::flange_from_camera(),
    };
    spec.target_pose.check("pbvs.target_pose", file)?;
    let base_from_target = spec.target_pose.pose();
    let law = parse_law(&spec.law, "pbvs.law", file)?;
    let law = with_interaction(law, spec.interaction, "pbvs.interaction", file)?;
    spec.gain
        .validate()
        .map_err(|e| field_err(file, "pbvs.gain", e.to_string()))?;
    // the discrete loop shrinks the error by (1 − λT) per step: λT ≥ 2 diverges
    let lambda_max = match spec.gain {
        Gain::Constant(l) => l,
        Gain::Adaptive(a) => a.zero.max(a.infinity),
    };
    if !(lambda_max * scenario.period < 2.0) {
        return Err(field_err(
            file,
            "pbvs.gain",
            format!(
                "λ·period = {lambda_max}·{} = {:.3}; expected below 2 (the discrete loop's error is multiplied by 1 − λ·period each step and diverges beyond)",
                scenario.period,
                lambda_max * scenario.period
            ),
        ));
    }
    spec.solver
        .validate()
        .map_err(|e| field_err(file, "pbvs.solver", e.to_string()))?;
    let tolerances = Tolerances {
        translation_m: spec.tolerances.translation_m,
        rotation_rad: spec.tolerances.rotation_deg.to_radians(),
        consecutive_frames: spec.tolerances.consecutive_frames,
    };
    tolerances.validate().map_err(|e| {
        let n = tolerances.consecutive_frames;
        let field = if n == 0 || n > crate::control::MAX_CONSECUTIVE_FRAMES {
            "pbvs.tolerances.consecutive_frames"
        } else {
            "pbvs.tolerances"
        };
        field_err(file, field, e.to_string())
    })?;
    let true_tolerances = true_tolerances(spec, file)?;
    if spec.max_steps == 0 || spec.max_steps > MAX_STEPS {
        return Err(field_err(
            file,
            "pbvs.max_steps",
            format!("expected 1 to {MAX_STEPS}, got {}", spec.max_steps),
        ));
    }
    let desired_frames = spec.desired.frames.unwrap_or(1);
    if desired_frames == 0 || desired_frames > MAX_DESIRED_FRAMES {
        return Err(field_err(
            file,
            "pbvs.desired.frames",
            format!("expected 1 to {MAX_DESIRED_FRAMES} desired images, got {desired_frames}"),
        ));
    }
    if spec.start.frames.is_some() {
        return Err(field_err(
            file,
            "pbvs.start.frames",
            "`frames` (desired images averaged) is for the desired configuration only",
        ));
    }
    let desired = configuration(&arm, &spec.desired, "pbvs.desired", file)?.ok_or_else(|| {
        field_err(
            file,
            "pbvs.desired",
            "the desired configuration must be given, not random",
        )
    })?;
    if !target_in_view(
        scenario,
        &desired.base_from_flange(),
        &flange_from_camera,
        &base_from_target,
        0.0,
    ) {
        return Err(field_err(
            file,
            "pbvs.desired",
            "the whole target must be in view at the desired configuration",
        ));
    }
    let start = match configuration(&arm, &spec.start, "pbvs.start", file)? {
        Some(s) => s,
        None => random_start(scenario, spec, &desired, &flange_from_camera, &base_from_target, file)?,
    };
    if !target_in_view(
        scenario,
        &start.base_from_flange(),
        &flange_from_camera,
        &base_from_target,
        0.0,
    ) {
        return Err(field_err(
            file,
            "pbvs.start",
            "the whole target must be in view at the start",
        ));
    }
    if spec.latency_frames > MAX_LATENCY_FRAMES {
        return Err(field_err(
            file,
            "pbvs.latency_frames",
            format!("expected 0 to {MAX_LATENCY_FRAMES} frames, got {}", spec.latency_frames),
        ));
    }
    let runs = resolve_runs(scenario, spec, law, file)?;
    Ok(ResolvedPbvs {
        depth: spec.depth.unwrap_or_default(),
        latency_frames: spec.latency_frames,
        control_input: spec.control_input,
        runs,
        start,
        desired,
        flange_from_camera,
        base_from_target,
        law,
        gain: spec.gain,
        solver: spec.solver,
        tolerances,
        true_tolerances,
        max_steps: spec.max_steps,
        desired_frames,
    })
}

/// How close to the true desired pose a run must end to be a success: the camera's
/// distance (m) and angle (rad) from where it sees the target at the true desired pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueTolerances {
    /// Translation (m).
    pub translation_m: f64,
    /// Rotation (rad).
    pub rotation_rad: f64,
}

impl TrueTolerances {
    /// True when a true error of `translation_m` and `rotation_rad` is within both.
    pub fn within(&self, translation_m: f64, rotation_rad: f64) -> bool {
        translation_m <= self.translation_m && rotation_rad <= self.rotation_rad
    }
}

impl Default for TrueTolerances {
    /// The default pose tolerances, 1 mm and 0.1°.
    fn default() -> Self {
        let t = Tolerances::default();
        TrueTolerances {
            translation_m: t.translation_m,
            rotation_rad: t.rotation_rad,
        }
    }
}

fn true_tolerances(spec: &PbvsSpec, file: &str) -> Result<TrueTolerances, ScenarioError> {
    let given = spec.true_tolerances.unwrap_or_default();
    let translation_m = given.translation_m.unwrap_or(spec.tolerances.translation_m);
    let rotation_deg = given.rotation_deg.unwrap_or(spec.tolerances.rotation_deg);
    for (v, field) in [
        (translation_m, "pbvs.true_tolerances.translation_m"),
        (rotation_deg, "pbvs.true_tolerances.rotation_deg"),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(field_err(file, field, format!("expected a positive number, got {v}")));
        }
    }
    Ok(TrueTolerances {
        translation_m,
        rotation_rad: rotation_deg.to_radians(),
    })
}

fn parse_law(name: &str, field: &str, file: &str) -> Result<ControlLaw, ScenarioError> {
    name.parse().map_err(|e: crate::control::ControlError| {
        let hint = match super::nearest_name(name, ControlLaw::NAMES) {
            Some(best) => format!("; did you mean `{best}`?"),
            None => String::new(),
        };
        field_err(file, field, format!("{e}{hint}"))
    })
}

/// The law with an IBVS interaction choice applied; an error for other laws or a
/// contradiction (`"law": "ibvs-mean", "interaction": "desired"`).
fn with_interaction(
    law: ControlLaw,
    interaction: Option<Interaction>,
    field: &str,
    file: &str,
) -> Result<ControlLaw, ScenarioError> {
    match (law, interaction) {
        (_, None) => Ok(law),
        (ControlLaw::Ibvs(given), Some(i)) if given == i || given == Interaction::Current => Ok(ControlLaw::Ibvs(i)),
        (ControlLaw::Ibvs(given), Some(i)) => Err(field_err(
            file,
            field,
            format!("the law `{}` already evaluates the interaction matrix at `{given}`, not `{i}`; use `\"law\": \"ibvs\"`", law.name()),
        )),
        (other, Some(_)) => Err(field_err(
            file,
            field,
            format!("only the ibvs law has an interaction matrix, not `{}`", other.name()),
        )),
    }
}

/// The runs: one per estimator (and the truth) with the section's settings, or the
/// section's `runs`.
fn resolve_runs(
    scenario: &Scenario,
    spec: &PbvsSpec,
    law: ControlLaw,
    file: &str,
) -> Result<Vec<PbvsRun>, ScenarioError> {
    let depth = spec.depth.unwrap_or_default();
    let mut runs: Vec<PbvsRun> = Vec::new();
    if spec.runs.is_empty() {
        if spec.include_truth {
            runs.push(PbvsRun::named_after_source(
                PoseSource::Truth,
                law,
                depth,
                spec.latency_frames,
                spec.control_input,
            ));
        }
        for &m in &scenario.estimators {
            runs.push(PbvsRun::named_after_source(
                PoseSource::Estimator(m),
                law,
                depth,
                spec.latency_frames,
                spec.control_input,
            ));
        }
    } else {
        if spec.include_truth {
            return Err(field_err(
                file,
                "pbvs.include_truth",
                "with `runs`, add a run with `\"estimator\": \"truth\"` instead",
            ));
        }
        if spec.runs.len() > MAX_RUNS {
            return Err(field_err(
                file,
                "pbvs.runs",
                format!("expected at most {MAX_RUNS} runs, got {}", spec.runs.len()),
            ));
        }
        for (i, r) in spec.runs.iter().enumerate() {
            let at = |f: &str| format!("pbvs.runs[{i}].{f}");
            let source = match r.estimator.as_deref() {
                Some("truth") => PoseSource::Truth,
                Some(name) => {
                    let m: Method = name.parse().map_err(|e: String| field_err(file, &at("estimator"), e))?;
                    if !scenario.estimators.contains(&m) {
                        return Err(field_err(
                            file,
                            &at("estimator"),
                            format!("`{m}` is not in the scenario's `estimators`"),
                        ));
                    }
                    PoseSource::Estimator(m)
                }
                None if scenario.estimators.len() == 1 => PoseSource::Estimator(scenario.estimators[0]),
                None => {
                    return Err(field_err(
                        file,
                        &at("estimator"),
                        "expected the run's estimator (or `truth`): the scenario lists several",
                    ))
                }
            };
            let run_law = match &r.law {
                Some(name) => parse_law(name, &at("law"), file)?,
                None => law,
            };
            let run_law = with_interaction(run_law, r.interaction, &at("interaction"), file)?;
            if r.depth.is_some() && !run_law.uses_features() {
                return Err(field_err(
                    file,
                    &at("depth"),
                    format!("only the ibvs laws use depths, not `{}`", run_law.name()),
                ));
            }
            let latency_frames = r.latency_frames.unwrap_or(spec.latency_frames);
            if latency_frames > MAX_LATENCY_FRAMES {
                return Err(field_err(
                    file,
                    &at("latency_frames"),
                    format!("expected 0 to {MAX_LATENCY_FRAMES} frames, got {latency_frames}"),
                ));
            }
            if r.control_input == Some(true) && source != PoseSource::Estimator(Method::Ekf) {
                return Err(field_err(
                    file,
                    &at("control_input"),
                    format!("only the ekf predicts with a control input, not `{}`", source.name()),
                ));
            }
            let control_input = r.control_input.unwrap_or(spec.control_input);
            let name = match &r.name {
                Some(n) => {
                    if !is_run_name(n) {
                        return Err(field_err(
                            file,
                            &at("name"),
                            format!("expected 1 to 64 letters, digits, `.`, `-` or `_` (it names entities in the recording), got {n:?}"),
                        ));
                    }
                    n.clone()
                }
                None => {
                    let mut n = law_part(run_law).to_string();
                    if scenario.estimators.len() > 1 || source == PoseSource::Truth {
                        n.push('-');
                        n.push_str(source.name());
                    }
                    if control_input && source == PoseSource::Estimator(Method::Ekf) {
                        n.push_str("-u");
                    }
                    if latency_frames > 0 {
                        n.push_str(&format!("-lag{latency_frames}"));
                    }
                    n
                }
            };
            let run = PbvsRun {
                name,
                source,
                law: run_law,
                depth: r.depth.or(spec.depth).unwrap_or_default(),
                latency_frames,
                control_input,
            };
            if let Some(j) = runs.iter().position(|o| o.name == run.name) {
                return Err(field_err(
                    file,
                    &at("name"),
                    format!(
                        "runs {j} and {i} have the same name `{}`; give each its own `name`",
                        run.name
                    ),
                ));
            }
            runs.push(run);
        }
    }
    if spec.depth.is_some() && !runs.iter().any(|r| r.law.uses_features()) {
        return Err(field_err(
            file,
            "pbvs.depth",
            "only the ibvs laws use depths, and no run uses one",
        ));
    }
    if spec.control_input && !runs.iter().any(|r| r.source == PoseSource::Estimator(Method::Ekf)) {
        return Err(field_err(
            file,
            "pbvs.control_input",
            "only the ekf predicts with a control input, and no run uses it",
        ));
    }
    Ok(runs)
}

/// The most runs of a `runs` list.
pub const MAX_RUNS: usize = 32;

/// Build the arm a scenario describes (`None` for the free flyer).
fn build_arm(spec: &PbvsSpec, file: &str) -> Result<Option<SerialArm>, ScenarioError> {
    let r = &spec.robot;
    let (links, default_limits) = match r.model {
        RobotKind::FreeFlyer => {
            if !r.links.is_empty() || r.lower_deg.is_some() || r.upper_deg.is_some() || r.max_speed_deg_s.is_some() {
                return Err(field_err(file, "pbvs.robot", "the free flyer takes no links or limits"));
            }
            return Ok(None);
        }
        RobotKind::Catalyst5t => {
            if !r.links.is_empty() {
                return Err(field_err(
                    file,
                    "pbvs.robot.links",
                    "the Catalyst-5T has its own DH table; use model `dh` for yours",
                ));
            }
            (catalyst5t::links(), Some(catalyst5t::limits()))
        }
        RobotKind::Dh => {
            if r.links.is_empty() {
                return Err(field_err(
                    file,
                    "pbvs.robot.links",
                    "expected at least one DH link with model `dh`",
                ));
            }
            if r.links.len() > MAX_LINKS {
                return Err(field_err(
                    file,
                    "pbvs.robot.links",
                    format!("expected at most {MAX_LINKS} links, got {}", r.links.len()),
                ));
            }
            let mut links = Vec::new();
            for (i, l) in r.links.iter().enumerate() {
                for (name, v) in [
                    ("alpha_deg", l.alpha_deg),
                    ("a", l.a),
                    ("d", l.d),
                    ("theta_offset_deg", l.theta_offset_deg),
                ] {
                    if !v.is_finite() {
                        return Err(field_err(
                            file,
                            &format!("pbvs.robot.links[{i}].{name}"),
                            format!("expected a finite number, got {v}"),
                        ));
                    }
                }
                links.push(DhLink {
                    alpha: l.alpha_deg.to_radians(),
                    a: l.a,
                    d: l.d,
                    theta_offset: l.theta_offset_deg.to_radians(),
                });
            }
            (links, None)
        }
    };
    let n = links.len();
    let base = default_limits.clone();
    let pick = |given: &Option<Vec<f64>>,
                name: &str,
                default: Option<Vec<f64>>,
                fallback: f64|
     -> Result<Vec<f64>, ScenarioError> {
        match given {
            Some(v) => {
                if v.len() != n {
                    return Err(field_err(
                        file,
                        &format!("pbvs.robot.{name}"),
                        format!("expected {n} values, one per joint, got {}", v.len()),
                    ));
                }
                if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                    return Err(field_err(
                        file,
                        &format!("pbvs.robot.{name}[{i}]"),
                        "expected a finite number",
                    ));
                }
                Ok(degrees(v))
            }
            None => Ok(default.unwrap_or_else(|| vec![fallback; n])),
        }
    };
    let lower = pick(
        &r.lower_deg,
        "lower_deg",
        base.as_ref().map(|l| l.lower().to_vec()),
        -std::f64::consts::PI,
    )?;
    let upper = pick(
        &r.upper_deg,
        "upper_deg",
        base.as_ref().map(|l| l.upper().to_vec()),
        std::f64::consts::PI,
    )?;
    let speed = pick(
        &r.max_speed_deg_s,
        "max_speed_deg_s",
        base.as_ref().map(|l| l.max_speed().to_vec()),
        std::f64::consts::PI,
    )?;
    let c = base
        .as_ref()
        .map(|l| l.controller_from_dh().clone())
        .unwrap_or_else(|| DMatrix::identity(n, n));
    let limits = JointLimits::new(lower, upper, speed, c).map_err(|e| {
        use crate::robot::RobotError;
        let field = match &e {
            RobotError::InvalidLimits { joint, .. } => format!(
                "pbvs.robot.{}[{joint}]",
                if r.lower_deg.is_some() {
                    "lower_deg"
                } else {
                    "upper_deg"
                }
            ),
            RobotError::InvalidSpeed { joint, .. } => format!("pbvs.robot.max_speed_deg_s[{joint}]"),
            _ => "pbvs.robot".to_string(),
        };
        field_err(file, &field, e.to_string())
    })?;
    SerialArm::new(links, limits)
        .map(Some)
        .map_err(|e| field_err(file, "pbvs.robot", e.to_string()))
}

/// True when every target point is in the camera's image at this flange pose, at least
/// `margin_px` from the border.
pub fn target_in_view(
    scenario: &Scenario,
    base_from_flange: &Pose,
    mount: &Pose,
    base_from_target: &Pose,
    margin_px: f64,
) -> bool {
    let camera_from_target = (base_from_flange * mount).inverse() * base_from_target;
    let k = scenario.camera.intrinsics();
    let [w, h] = scenario.camera.size();
    scenario.target().points3().iter().all(|p| {
        let pc = camera_from_target * p;
        if !(pc.z > crate::camera::MIN_DEPTH) {
            return false;
        }
        let px = k.project(&pc);
        px.x >= margin_px && px.x < w - margin_px && px.y >= margin_px && px.y < h - margin_px
    })
}

/// A configuration of the robot; `Ok(None)` for a random start (drawn later, around the
/// desired configuration).
fn configuration(
    arm: &Option<SerialArm>,
    spec: &ConfigurationSpec,
    field: &str,
    file: &str,
) -> Result<Option<RobotModel>, ScenarioError> {
    let given = [
        spec.q_deg.is_some(),
        spec.q_crs_deg.is_some(),
        spec.flange.is_some(),
        spec.random_spread_deg.is_some(),
    ];
    if given.iter().filter(|g| **g).count() != 1 {
        return Err(field_err(
            file,
            field,
            "expected exactly one of `q_deg`, `q_crs_deg`, `flange`, `random_spread_deg`",
        ));
    }
    let angles = match (&spec.q_deg, &spec.q_crs_deg) {
        (Some(q), _) => Some((q, "q_deg", false)),
        (_, Some(c)) => Some((c, "q_crs_deg", true)),
        _ => None,
    };
    match (arm, angles, spec) {
        (Some(arm), Some((given, name, controller)), _) => {
            if given.len() != arm.dof() {
                return Err(field_err(
                    file,
                    &format!("{field}.{name}"),
                    format!("expected {} joint angles, got {}", arm.dof(), given.len()),
                ));
            }
            if let Some(i) = given.iter().position(|x| !x.is_finite()) {
                return Err(field_err(
                    file,
                    &format!("{field}.{name}[{i}]"),
                    "expected a finite number",
                ));
            }
            let q = if controller {
                arm.limits().dh_angles(&degrees(given))
            } else {
                degrees(given)
            };
            if let Some(&j) = arm.limits().violations(&q, crate::robot::LIMIT_TOLERANCE).first() {
                let c = arm.limits().controller_angles(&q);
                return Err(field_err(
                    file,
                    &format!("{field}.{name}[{j}]"),
                    format!(
                        "joint J{} is at {:.2}° in controller angles, outside its limits {:.1}°…{:.1}°",
                        j + 1,
                        c[j].to_degrees(),
                        arm.limits().lower()[j].to_degrees(),
                        arm.limits().upper()[j].to_degrees()
                    ),
                ));
            }
            let robot = ArmRobot::new(arm.clone(), &q)
                .map_err(|e| field_err(file, &format!("{field}.{name}"), e.to_string()))?;
            Ok(Some(RobotModel::Arm(robot)))
        }
        (None, None, ConfigurationSpec { flange: Some(p), .. }) => {
            p.check(&format!("{field}.flange"), file)?;
            Ok(Some(RobotModel::FreeFlyer(FreeFlyer::new(p.pose()))))
        }
        (
            _,
            None,
            ConfigurationSpec {
                random_spread_deg: Some(s),
                ..
            },
        ) => {
            if arm.is_none() {
                return Err(field_err(
                    file,
                    &format!("{field}.random_spread_deg"),
                    "random starts are for arms; give `flange` for the free flyer",
                ));
            }
            if !(s.is_finite() && *s > 0.0 && *s <= 180.0) {
                return Err(field_err(
                    file,
                    &format!("{field}.random_spread_deg"),
                    format!("expected 0 < spread ≤ 180 degrees, got {s}"),
                ));
            }
            Ok(None)
        }
        (Some(_), _, _) => Err(field_err(
            file,
            field,
            "an arm's configuration is given as `q_deg` or `q_crs_deg`",
        )),
        (None, _, _) => Err(field_err(
            file,
            field,
            "the free flyer's configuration is given as `flange`",
        )),
    }
}

/// A seeded random start within the spread of the desired configuration, within limits
/// and with the whole target in view (20 px from the border).
fn random_start(
    scenario: &Scenario,
    spec: &PbvsSpec,
    desired: &RobotModel,
    mount: &Pose,
    base_from_target: &Pose,
    file: &str,
) -> Result<RobotModel, ScenarioError> {
    let RobotModel::Arm(arm_robot) = desired else {
        return Err(field_err(file, "pbvs.start", "random starts are for arms"));
    };
    let spread = spec.start.random_spread_deg.unwrap_or(0.0).to_radians();
    let arm = arm_robot.arm();
    let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed ^ START_STREAM);
    for _ in 0..10_000 {
        let q: Vec<f64> = arm_robot
            .q()
            .iter()
            .map(|q| q + rng.random_range(-spread..=spread))
            .collect();
        if !arm.limits().within_limits(&q, 0.0) {
            continue;
        }
        if target_in_view(scenario, &arm.base_from_flange(&q), mount, base_from_target, 20.0) {
            if let Ok(r) = ArmRobot::new(arm.clone(), &q) {
                return Ok(RobotModel::Arm(r));
            }
        }
    }
    Err(field_err(
        file,
        "pbvs.start.random_spread_deg",
        "no configuration within the spread keeps the joints within limits and the target in view (10000 draws)",
    ))
}
