//! Visual-servo control laws (PBVS, IBVS, 2½-D), the stopping test, and the joint-rate
//! solve.
//!
//! Every law takes the same [`ServoInputs`] (the current estimate of the target in the
//! camera frame, the desired one, the camera mount and the flange pose from forward
//! kinematics) and a [`Gain`], and returns a [`ControlOutput`] whose
//! `flange_twist_base` is the twist `[v; ω]` of the flange origin in the base frame —
//! what [`crate::robot::RobotModel::apply_twist`] executes.
//!
//! - [`paper`]: the paper's law, eq. (24)–(28), servoing the flange in the desired
//!   flange frame (with the task Jacobian of eq. 28 derived and corrected there).
//! - [`desired_camera_from_camera`] and [`camera_from_target`]: the two camera-frame
//!   PBVS laws of Chaumette & Hutchinson (2006), c\*Mc and cMo; [`camera_twist`] maps
//!   their camera twist to the flange.
//! - [`ibvs`]: image-based servoing of point features ([`features`]: their interaction
//!   matrix), Chaumette & Hutchinson (2006).
//! - [`two_and_half_d`]: 2½-D servoing, Malis, Chaumette & Boudet (1999).
//! - [`gain`]: constant or adaptive λ.
//! - [`joint_rates`]: damped least squares in controller angles, joint-limit holding,
//!   direction-keeping saturation.
//!
//! One loop step: `let out = law.compute(&inputs, &gain);` then
//! `robot.apply_twist(&out.flange_twist_base, dt, &solver)`; stop when
//! `tolerances.converged(&out)`.

pub mod camera_from_target;
pub mod camera_twist;
pub mod desired_camera_from_camera;
pub mod features;
pub mod gain;
pub mod ibvs;
pub mod joint_rates;
pub mod paper;
pub mod two_and_half_d;

#[cfg(test)]
mod closed_loop_tests;

pub use gain::{AdaptiveGain, Gain};
pub use joint_rates::{damped_least_squares, JointRateSolver, JointRates};

use crate::geometry::Pose;
use nalgebra::Vector6;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Why a control configuration is invalid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// The gain is unusable.
    #[error("invalid gain: {what}")]
    InvalidGain {
        /// What was wrong.
        what: &'static str,
    },
    /// A stopping tolerance is unusable.
    #[error("invalid tolerance: {what}")]
    InvalidTolerance {
        /// What was wrong.
        what: &'static str,
    },
    /// An unknown control-law name.
    #[error("unknown control law `{0}` (expected paper, c*Mc, cMo, ibvs, ibvs-desired, ibvs-mean or 2.5d)")]
    UnknownLaw(String),
}

/// What every control law needs (frames named `a_from_b`, see [`crate::geometry`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoInputs<'a> {
    /// The current (estimated) pose of the target in the camera frame, the paper's T_o^C.
    pub camera_from_target: Pose,
    /// The desired pose of the target in the camera frame, T_o^Cd.
    pub desired_camera_from_target: Pose,
    /// The eye-in-hand mount, T_C^E.
    pub flange_from_camera: Pose,
    /// The current flange pose in the base frame, from forward kinematics.
    pub base_from_flange: Pose,
    /// The visible point features, current against desired, with the depths the law
    /// uses (IBVS only; the other laws ignore them, and may be given none).
    pub features: &'a [features::PointFeature],
}

/// The output of one control step.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlOutput {
    /// The law's pose error `[t (m), θu (rad)]`, the one the stopping test reads: for
    /// [`ControlLaw::Paper`] the ŵ of eq. (26) (its control error, eq. 27, is `−error`);
    /// for the camera-frame laws Chaumette & Hutchinson's `e`; for IBVS and 2½-D, whose
    /// own errors are in the image, the `[c*t_c, θu]` of `c*Mc` (as c\*Mc's). It tends to
    /// zero.
    pub error: Vector6<f64>,
    /// `‖t‖` of the error (m): for the paper's law, the distance between the current and
    /// desired flange origins; for c*Mc between camera centres; for cMo between the
    /// current and desired target positions in the camera frame.
    pub translation_error_m: f64,
    /// `θ = ‖θu‖` of the error (rad): the angle between the current and desired
    /// orientations (of the flange, or equivalently the camera).
    pub rotation_error_rad: f64,
    /// The gain λ used (s⁻¹).
    pub gain: f64,
    /// The commanded flange twist `[v; ω]` in the base frame: velocity of the flange
    /// origin (m/s) and angular velocity (rad/s).
    pub flange_twist_base: Vector6<f64>,
}

/// The choice of servo law. Serde / CLI names: `"paper"`, `"c*Mc"` (alias
/// `"desired-camera-from-camera"`), `"cMo"` (alias `"camera-from-target"`) — the names
/// Chaumette & Hutchinson and ViSP use for the camera-frame PBVS laws —, `"ibvs"` (alias
/// `"ibvs-current"`), `"ibvs-desired"`, `"ibvs-mean"` (IBVS with the interaction matrix
/// at the current or desired features or their mean) and `"2.5d"`.
///
/// ```
/// use vservo::control::{features::Interaction, ControlLaw};
/// let l: ControlLaw = serde_json::from_str("\"c*Mc\"").unwrap();
/// assert_eq!(l, ControlLaw::DesiredCameraFromCamera);
/// assert_eq!("camera-from-target".parse::<ControlLaw>().unwrap(), ControlLaw::CameraFromTarget);
/// assert_eq!("ibvs-mean".parse::<ControlLaw>().unwrap(), ControlLaw::Ibvs(Interaction::Mean));
/// assert_eq!(ControlLaw::default().name(), "paper");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum ControlLaw {
    /// The paper's law, eq. (24)–(28) ([`paper`]).
    #[default]
    Paper,
    /// Camera-frame law with the translation of `c*Mc` ([`desired_camera_from_camera`]).
    DesiredCameraFromCamera,
    /// Camera-frame law with the translation of `cMo` ([`camera_from_target`]).
    CameraFromTarget,
    /// Image-based servoing of the point features ([`ibvs`]).
    Ibvs(features::Interaction),
    /// 2½-D visual servoing ([`two_and_half_d`]).
    TwoAndHalfD,
}

impl ControlLaw {
    /// Every law, in a fixed order.
    pub const ALL: [ControlLaw; 7] = [
        ControlLaw::Paper,
        ControlLaw::DesiredCameraFromCamera,
        ControlLaw::CameraFromTarget,
        ControlLaw::Ibvs(features::Interaction::Current),
        ControlLaw::Ibvs(features::Interaction::Desired),
        ControlLaw::Ibvs(features::Interaction::Mean),
        ControlLaw::TwoAndHalfD,
    ];

    /// Every name a scenario or the command line accepts (aliases included).
    pub const NAMES: [&'static str; 10] = [
        "paper",
        "c*Mc",
        "cMo",
        "ibvs",
        "ibvs-desired",
        "ibvs-mean",
        "2.5d",
        "desired-camera-from-camera",
        "camera-from-target",
        "ibvs-current",
    ];

    /// The serde / CLI name.
    pub fn name(&self) -> &'static str {
        match self {
            ControlLaw::Paper => "paper",
            ControlLaw::DesiredCameraFromCamera => "c*Mc",
            ControlLaw::CameraFromTarget => "cMo",
            ControlLaw::Ibvs(features::Interaction::Current) => "ibvs",
            ControlLaw::Ibvs(features::Interaction::Desired) => "ibvs-desired",
            ControlLaw::Ibvs(features::Interaction::Mean) => "ibvs-mean",
            ControlLaw::TwoAndHalfD => "2.5d",
        }
    }

    /// True for the laws that servo image features (they need [`ServoInputs::features`]).
    pub fn uses_features(&self) -> bool {
        matches!(self, ControlLaw::Ibvs(_))
    }

    /// Run the law once.
    pub fn compute(&self, inputs: &ServoInputs, gain: &Gain) -> ControlOutput {
        match self {
            ControlLaw::Paper => paper::compute(inputs, gain),
            ControlLaw::DesiredCameraFromCamera => desired_camera_from_camera::compute(inputs, gain),
            ControlLaw::CameraFromTarget => camera_from_target::compute(inputs, gain),
            ControlLaw::Ibvs(interaction) => ibvs::compute(inputs, *interaction, gain),
            ControlLaw::TwoAndHalfD => two_and_half_d::compute(inputs, gain),
        }
    }
}

impl fmt::Display for ControlLaw {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ControlLaw {
    type Err = ControlError;
    fn from_str(s: &str) -> Result<Self, ControlError> {
        use features::Interaction;
        match s {
            "paper" => Ok(ControlLaw::Paper),
            "c*Mc" | "desired-camera-from-camera" => Ok(ControlLaw::DesiredCameraFromCamera),
            "cMo" | "camera-from-target" => Ok(ControlLaw::CameraFromTarget),
            "ibvs" | "ibvs-current" => Ok(ControlLaw::Ibvs(Interaction::Current)),
            "ibvs-desired" => Ok(ControlLaw::Ibvs(Interaction::Desired)),
            "ibvs-mean" => Ok(ControlLaw::Ibvs(Interaction::Mean)),
            "2.5d" => Ok(ControlLaw::TwoAndHalfD),
            other => Err(ControlError::UnknownLaw(other.to_string())),
        }
    }
}

impl TryFrom<String> for ControlLaw {
    type Error = ControlError;
    fn try_from(s: String) -> Result<Self, ControlError> {
        s.parse()
    }
}

impl From<ControlLaw> for String {
    fn from(l: ControlLaw) -> String {
        l.name().to_string()
    }
}

/// The default number of consecutive in-tolerance frames that count as converged.
pub const DEFAULT_CONSECUTIVE_FRAMES: usize = 3;

/// The most consecutive frames a tolerance may ask for.
pub const MAX_CONSECUTIVE_FRAMES: usize = 1000;

/// When to stop: both error norms of a [`ControlOutput`] below these, on
/// `consecutive_frames` frames in a row (one noisy frame that dips under the tolerance is
/// not convergence).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tolerances {
    /// Translation tolerance (m), default 1 mm.
    pub translation_m: f64,
    /// Rotation tolerance (rad), default 0.1°.
    pub rotation_rad: f64,
    /// Frames in a row within both tolerances, default [`DEFAULT_CONSECUTIVE_FRAMES`].
    pub consecutive_frames: usize,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self {
            translation_m: 1e-3,
            rotation_rad: 0.1f64.to_radians(),
            consecutive_frames: DEFAULT_CONSECUTIVE_FRAMES,
        }
    }
}

impl Tolerances {
    /// True when this frame is within tolerance: `translation_error_m ≤ translation_m`
    /// and `rotation_error_rad ≤ rotation_rad`. Convergence is this on
    /// `consecutive_frames` frames in a row ([`Tolerances::converged_after`]).
    pub fn converged(&self, out: &ControlOutput) -> bool {
        out.translation_error_m <= self.translation_m && out.rotation_error_rad <= self.rotation_rad
    }

    /// True when `in_a_row` consecutive frames have been within tolerance.
    pub fn converged_after(&self, in_a_row: usize) -> bool {
        in_a_row >= self.consecutive_frames.max(1)
    }

    /// Ok when both tolerances are positive and finite and `consecutive_frames` is 1 to
    /// [`MAX_CONSECUTIVE_FRAMES`].
    pub fn validate(&self) -> Result<(), ControlError> {
        if self.consecutive_frames == 0 || self.consecutive_frames > MAX_CONSECUTIVE_FRAMES {
            return Err(ControlError::InvalidTolerance {
                what: "consecutive_frames must be 1 to 1000",
            });
        }
        if !(self.translation_m.is_finite() && self.translation_m > 0.0) {
            return Err(ControlError::InvalidTolerance {
                what: "translation_m must be positive and finite",
            });
        }
        if !(self.rotation_rad.is_finite() && self.rotation_rad > 0.0) {
            return Err(ControlError::InvalidTolerance {
                what: "rotation_rad must be positive and finite",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod test_support {
    use super::ServoInputs;
    use crate::geometry::Pose;
    use nalgebra::Vector3;
    use rand::Rng;

    /// A random pose: translation uniform in ±`t` per axis, rotation of random axis and
    /// angle uniform in [0, `max_angle`).
    pub(crate) fn random_pose<R: Rng>(rng: &mut R, t: f64, max_angle: f64) -> Pose {
        let tr = Vector3::new(
            rng.random_range(-t..t),
            rng.random_range(-t..t),
            rng.random_range(-t..t),
        );
        let axis = loop {
            let a = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let n = a.norm();
            if n > 0.1 && n <= 1.0 {
                break a / n;
            }
        };
        Pose::new(tr, axis * rng.random_range(0.0..max_angle))
    }

    /// The law converges with a free flyer from 20 random poses (true poses in the
    /// loop, λ = 2, T = 0.04 s): after 400 steps both error norms are below 1e-9 and the
    /// flange is at the desired pose.
    pub(crate) fn converges_with_a_free_flyer(law: super::ControlLaw, seed: u64) {
        use crate::robot::FreeFlyer;
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let gain = super::Gain::Constant(2.0);
        for _ in 0..20 {
            let scene = Scene {
                base_from_target: random_pose(&mut rng, 0.5, 3.0),
                flange_from_camera: random_pose(&mut rng, 0.1, 1.0),
            };
            let desired = random_pose(&mut rng, 0.5, 3.0);
            let mut flyer = FreeFlyer::new(random_pose(&mut rng, 0.5, 2.5));
            let e0 = law.compute(&scene.inputs(&flyer.base_from_flange, &desired), &gain);
            let mut last = e0.clone();
            for _ in 0..400 {
                let out = law.compute(&scene.inputs(&flyer.base_from_flange, &desired), &gain);
                last = out.clone();
                flyer.integrate(&out.flange_twist_base, 0.04).unwrap();
            }
            assert!(
                last.translation_error_m < 1e-9 && last.rotation_error_rad < 1e-9,
                "{law:?}: {} m, {} rad (from {} m, {} rad)",
                last.translation_error_m,
                last.rotation_error_rad,
                e0.translation_error_m,
                e0.rotation_error_rad
            );
            // converged means the flange is at the desired pose
            let d = desired.inverse() * flyer.base_from_flange;
            assert!(d.translation.vector.norm() < 1e-8 && d.rotation.angle() < 1e-8);
        }
    }

    /// In continuous time the law gives ė = −λe: check the first-order decay of one
    /// small step from 20 random poses.
    pub(crate) fn exponential_to_first_order(law: super::ControlLaw, seed: u64) {
        use crate::robot::FreeFlyer;
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let gain = super::Gain::Constant(1.0);
        let h = 1e-6;
        for _ in 0..20 {
            let scene = Scene {
                base_from_target: random_pose(&mut rng, 0.5, 3.0),
                flange_from_camera: random_pose(&mut rng, 0.1, 1.0),
            };
            let desired = random_pose(&mut rng, 0.5, 3.0);
            let mut flyer = FreeFlyer::new(random_pose(&mut rng, 0.5, 2.5));
            let a = law.compute(&scene.inputs(&flyer.base_from_flange, &desired), &gain);
            flyer.integrate(&a.flange_twist_base, h).unwrap();
            let b = law.compute(&scene.inputs(&flyer.base_from_flange, &desired), &gain);
            let rate = (b.error - a.error) / h;
            assert!((rate + a.error).norm() < 1e-4 * (1.0 + a.error.norm()), "{law:?}");
        }
    }

    /// A fixed target and camera mount: true poses for the control laws.
    #[derive(Debug, Clone, Copy)]
    pub(crate) struct Scene {
        pub(crate) base_from_target: Pose,
        pub(crate) flange_from_camera: Pose,
    }

    impl Scene {
        /// Inputs with the true current and desired target poses in the camera frame.
        pub(crate) fn inputs(&self, base_from_flange: &Pose, base_from_desired_flange: &Pose) -> ServoInputs<'static> {
            let cam = base_from_flange * self.flange_from_camera;
            let cam_d = base_from_desired_flange * self.flange_from_camera;
            ServoInputs {
                camera_from_target: cam.inverse() * self.base_from_target,
                desired_camera_from_target: cam_d.inverse() * self.base_from_target,
                flange_from_camera: self.flange_from_camera,
                base_from_flange: *base_from_flange,
                features: &[],
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn law_names_round_trip() {
        for law in ControlLaw::ALL {
            let json = serde_json::to_string(&law).unwrap();
            assert_eq!(json, format!("\"{}\"", law.name()));
            assert_eq!(serde_json::from_str::<ControlLaw>(&json).unwrap(), law);
            assert_eq!(law.name().parse::<ControlLaw>().unwrap(), law);
        }
        assert!("IBVS".parse::<ControlLaw>().is_err());
        for name in ControlLaw::NAMES {
            assert!(name.parse::<ControlLaw>().is_ok(), "{name}");
        }
        assert!(serde_json::from_str::<ControlLaw>("\"PAPER\"").is_err());
    }

    #[test]
    fn tolerances_defaults_and_converged() {
        let t: Tolerances = serde_json::from_str("{}").unwrap();
        assert_eq!(t, Tolerances::default());
        t.validate().unwrap();
        let mut out = ControlOutput {
            error: Vector6::zeros(),
            translation_error_m: 0.9e-3,
            rotation_error_rad: 0.09f64.to_radians(),
            gain: 1.0,
            flange_twist_base: Vector6::zeros(),
        };
        assert!(t.converged(&out));
        out.rotation_error_rad = 0.11f64.to_radians();
        assert!(!t.converged(&out));
        assert!(serde_json::from_str::<Tolerances>(r#"{"translation": 1}"#).is_err());
        assert!(Tolerances {
            translation_m: 0.0,
            ..t
        }
        .validate()
        .is_err());
    }
}
