//! Robot models: a standard-DH serial arm, the CRS Catalyst-5T instance, and a free-flying body.
//!
//! - [`dh`]: a general standard (distal) Denavit–Hartenberg arm of revolute joints,
//!   forward kinematics and the geometric Jacobian of the paper's eq. (4)–(7).
//! - [`limits`]: joint position and speed limits, checked in the *controller's* joint
//!   angles, which a constant matrix maps from the DH angles.
//! - [`catalyst5t`]: the CRS Catalyst-5T (`docs/design.md`, "The CRS Catalyst-5T"), its defaults in one place.
//! - [`free_flyer`]: a body that executes any 6-DOF twist (validation, as in ViSP's and
//!   the Corke toolbox's simulators).
//!
//! The simulation loop drives either kind of robot through one enum, [`RobotModel`]:
//! read [`RobotModel::base_from_flange`], compute a flange twist in the base frame
//! (see [`crate::control`]), then call [`RobotModel::apply_twist`], which for an arm
//! solves for joint rates ([`crate::control::JointRateSolver`]), saturates them,
//! integrates over `dt` and clamps to the position limits, and returns a
//! [`MotionReport`] saying what it did.
//!
//! Invariants: forward kinematics is a pure function of the joint angles (no cached
//! state); an [`ArmRobot`]'s configuration never leaves its position limits; joint
//! indices are 0-based in code and printed `J1…Jn` in messages.

pub mod catalyst5t;
pub mod dh;
pub mod free_flyer;
pub mod limits;

pub use dh::{DhLink, SerialArm};
pub use free_flyer::FreeFlyer;
pub use limits::{JointLimits, JointLimitsSpec};

use crate::control::JointRateSolver;
use crate::geometry::Pose;
use nalgebra::{DVector, Matrix6xX, Vector6};

/// Tolerance (rad) used when checking a configuration against its limits: the round
/// trip DH ↔ controller angles costs a few ulps, which must not count as a violation.
pub const LIMIT_TOLERANCE: f64 = 1e-9;

/// Why a robot model, a configuration or a motion request is invalid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    /// A vector or table has the wrong number of entries.
    #[error("{what}: expected {expected} entries, got {actual}")]
    DimensionMismatch {
        /// What was measured.
        what: &'static str,
        /// The number expected (the arm's joint count, or the matrix size).
        expected: usize,
        /// The number given.
        actual: usize,
    },
    /// A serial arm needs at least one joint.
    #[error("a serial arm needs at least one joint")]
    NoJoints,
    /// A number is NaN or infinite.
    #[error("{what} contains a non-finite number")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// A joint's lower position limit is above its upper one.
    #[error("joint J{}: lower limit {lower} rad is above the upper limit {upper} rad", joint + 1)]
    InvalidLimits {
        /// 0-based joint index.
        joint: usize,
        /// Lower limit (rad).
        lower: f64,
        /// Upper limit (rad).
        upper: f64,
    },
    /// A joint's maximum speed is not positive.
    #[error("joint J{}: maximum speed {speed} rad/s must be positive", joint + 1)]
    InvalidSpeed {
        /// 0-based joint index.
        joint: usize,
        /// The speed given (rad/s).
        speed: f64,
    },
    /// The controller-from-DH joint map is not invertible.
    #[error("the controller_from_dh joint map is not invertible")]
    SingularControllerMap,
    /// A configuration is outside the joint limits (controller angles).
    #[error(
        "joint J{}: controller angle {value} rad is outside its limits [{lower}, {upper}] rad",
        joint + 1
    )]
    OutsideLimits {
        /// 0-based joint index (controller joint).
        joint: usize,
        /// The controller angle (rad).
        value: f64,
        /// Lower limit (rad).
        lower: f64,
        /// Upper limit (rad).
        upper: f64,
    },
    /// A solver parameter is invalid.
    #[error("invalid joint-rate solver parameter: {what}")]
    InvalidSolver {
        /// What was wrong.
        what: &'static str,
    },
    /// A time step is negative or not finite.
    #[error("invalid time step {0} s: it must be finite and non-negative")]
    InvalidTimeStep(f64),
    /// The joint-rate least-squares system could not be solved.
    #[error("the joint-rate least-squares system could not be solved")]
    SingularSolve,
}

/// A serial arm with its current configuration, kept within its position limits.
///
/// The state is stored twice, in DH angles `q` (for kinematics) and in controller
/// angles `c = C·q` (for the limits), so that a joint clamped at a limit sits exactly
/// on it.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmRobot {
    arm: SerialArm,
    q: Vec<f64>,
    c: Vec<f64>,
    /// The flange pose and the DH Jacobian at `q`, from one pass of forward kinematics
    /// each time `q` changes (a servo step reads both: no second pass).
    flange: Pose,
    jacobian: Matrix6xX<f64>,
}

impl ArmRobot {
    /// An arm at the DH configuration `q` (rad). Fails when `q` has the wrong length,
    /// a non-finite entry, or lies outside the limits (by more than [`LIMIT_TOLERANCE`]).
    ///
    /// ```
    /// use vservo::robot::{catalyst5t, ArmRobot};
    /// let robot = ArmRobot::new(catalyst5t::arm(), &catalyst5t::READY).unwrap();
    /// assert!((robot.base_from_flange().translation.vector.z - 0.457).abs() < 1e-12);
    /// assert!(ArmRobot::new(catalyst5t::arm(), &[0.0; 4]).is_err());
    /// ```
    pub fn new(arm: SerialArm, q: &[f64]) -> Result<Self, RobotError> {
        arm.check_configuration(q)?;
        let c = arm.limits().controller_angles(q);
        let limits = arm.limits();
        if let Some(&j) = limits.violations(q, LIMIT_TOLERANCE).first() {
            return Err(RobotError::OutsideLimits {
                joint: j,
                value: c[j],
                lower: limits.lower()[j],
                upper: limits.upper()[j],
            });
        }
        // snap the few-ulp overshoots onto the limit
        let c = limits.clamp_controller(&c).0;
        let q = limits.dh_angles(&c);
        let (flange, jacobian) = arm.flange_and_jacobian(&q);
        Ok(Self {
            arm,
            q,
            c,
            flange,
            jacobian,
        })
    }

    /// The arm model.
    pub fn arm(&self) -> &SerialArm {
        &self.arm
    }

    /// The DH joint angles (rad).
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// The controller joint angles (rad), the ones the limits apply to.
    pub fn controller_angles(&self) -> &[f64] {
        &self.c
    }

    /// The flange pose in the base frame (forward kinematics, done when `q` last changed).
    pub fn base_from_flange(&self) -> Pose {
        self.flange
    }

    /// Every link frame in the base frame (index 0 is the base, `n` the flange).
    pub fn link_frames(&self) -> Vec<Pose> {
        self.arm.link_frames(&self.q)
    }

    /// Integrate controller joint rates `c_dot` (rad/s) over `dt` (s), clamping every
    /// controller angle to its limits. Returns the joints stopped at a limit.
    ///
    /// The rates are applied as given (no speed check: that is the solver's job).
    pub fn integrate_controller_rates(&mut self, c_dot: &[f64], dt: f64) -> Result<Vec<usize>, RobotError> {
        self.integrate_onto_limits(c_dot, dt, &[])
    }

    /// [`integrate_controller_rates`](Self::integrate_controller_rates), with the joints
    /// `arriving` (whose rates were bounded to stop on a limit at the end of the step)
    /// put exactly on that limit. Returns the joints that still had to be clamped.
    pub fn integrate_onto_limits(
        &mut self,
        c_dot: &[f64],
        dt: f64,
        arriving: &[usize],
    ) -> Result<Vec<usize>, RobotError> {
        if c_dot.len() != self.c.len() {
            return Err(RobotError::DimensionMismatch {
                what: "controller joint rates",
                expected: self.c.len(),
                actual: c_dot.len(),
            });
        }
        if !dt.is_finite() || dt < 0.0 {
            return Err(RobotError::InvalidTimeStep(dt));
        }
        if c_dot.iter().any(|x| !x.is_finite()) {
            return Err(RobotError::NonFinite { what: "joint rates" });
        }
        let limits = self.arm.limits();
        // the new angles in the old ones' buffer
        let mut next = std::mem::take(&mut self.c);
        for (c, v) in next.iter_mut().zip(c_dot) {
            *c += v * dt;
        }
        let n = next.len();
        for &j in arriving.iter().filter(|&&j| j < n) {
            if c_dot[j] > 0.0 {
                next[j] = limits.upper()[j];
            } else if c_dot[j] < 0.0 {
                next[j] = limits.lower()[j];
            }
        }
        let clamped = limits.clamp_controller_in_place(&mut next);
        limits.dh_angles_into(&next, &mut self.q);
        self.c = next;
        (self.flange, self.jacobian) = self.arm.flange_and_jacobian(&self.q);
        Ok(clamped)
    }
}

/// What [`RobotModel::apply_twist`] did during one step.
///
/// The commanded twist splits exactly into three parts:
/// `commanded_twist_base = achieved_twist_base + least_squares_residual + limited_twist_base`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MotionReport {
    /// DH joint rates executed (rad/s), after clamping; empty for the free flyer.
    pub joint_rates: Vec<f64>,
    /// Controller joint rates executed (rad/s), the ones the speed limits apply to:
    /// the change of the controller angles over the step divided by its length;
    /// empty for the free flyer.
    pub controller_rates: Vec<f64>,
    /// Controller joints held at a position limit by the joint-rate solve because the
    /// twist commanded them outward (0-based, ascending).
    pub held: Vec<usize>,
    /// Controller joints whose rates were bounded so that they stop exactly on a
    /// position limit at the end of the step (0-based, ascending).
    pub reached_limit: Vec<usize>,
    /// Controller joints that would still have passed a position limit and were clamped
    /// onto it (0-based, ascending). The limit stop makes this empty; it is reported,
    /// never silently applied.
    pub clamped: Vec<usize>,
    /// The factor in (0, 1] by which the whole rate vector was scaled to respect the
    /// maximum speeds (1: no saturation).
    pub saturation_scale: f64,
    /// The factor in [0, 1] by which it was scaled to stop the nearest joint on its
    /// position limit (1: no joint reached one).
    pub limit_scale: f64,
    /// The flange twist `[v; ω]` (base frame) the robot was asked for.
    pub commanded_twist_base: Vector6<f64>,
    /// The flange twist in the base frame, `[v; ω]`, that the executed rates produce at
    /// the start of the step, `J_c·ċ` (the commanded one for the free flyer).
    pub achieved_twist_base: Vector6<f64>,
    /// The part of the command no joint rates can produce, `ẋ − J_c·ċ_free` (the damped
    /// least-squares residual with every joint free; zero for the free flyer). For the
    /// 5-joint arm, the twist's component outside the Jacobian's range.
    pub least_squares_residual: Vector6<f64>,
    /// What holding joints at limits, stopping them on limits, saturation and clamping
    /// removed from what the arm could have done: `J_c·ċ_free − achieved_twist_base`.
    pub limited_twist_base: Vector6<f64>,
}

/// Either kind of robot the simulation loop can drive.
// (the arm, with its kinematics kept, is some 300 bytes against the free flyer's 56; a
// loop holds one robot, so boxing it would only add an indirection to every step)
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum RobotModel {
    /// A serial arm (e.g. the Catalyst-5T) moved by joint rates.
    Arm(ArmRobot),
    /// A free-flying body that executes any twist exactly.
    FreeFlyer(FreeFlyer),
}

impl RobotModel {
    /// The flange pose in the base frame.
    pub fn base_from_flange(&self) -> Pose {
        match self {
            RobotModel::Arm(a) => a.base_from_flange(),
            RobotModel::FreeFlyer(f) => f.base_from_flange,
        }
    }

    /// The DH joint angles (rad); empty for the free flyer.
    pub fn joint_positions(&self) -> &[f64] {
        match self {
            RobotModel::Arm(a) => a.q(),
            RobotModel::FreeFlyer(_) => &[],
        }
    }

    /// The controller joint angles (rad); empty for the free flyer.
    pub fn controller_positions(&self) -> &[f64] {
        match self {
            RobotModel::Arm(a) => a.controller_angles(),
            RobotModel::FreeFlyer(_) => &[],
        }
    }

    /// Frames to draw: the arm's link frames (base … flange), or `[base, flange]` for
    /// the free flyer.
    pub fn link_frames(&self) -> Vec<Pose> {
        match self {
            RobotModel::Arm(a) => a.link_frames(),
            RobotModel::FreeFlyer(f) => vec![Pose::identity(), f.base_from_flange],
        }
    }

    /// Move for `dt` seconds under the flange twist `twist_base = [v; ω]` (velocity of
    /// the flange origin and angular velocity, both in the base frame).
    ///
    /// The free flyer executes it exactly ([`FreeFlyer::integrate`]). The arm solves for
    /// joint rates with `solver` (damped least squares in controller angles, joints at a
    /// limit commanded outward held, direction-keeping saturation), integrates them and
    /// clamps to the position limits.
    pub fn apply_twist(
        &mut self,
        twist_base: &Vector6<f64>,
        dt: f64,
        solver: &JointRateSolver,
    ) -> Result<MotionReport, RobotError> {
        if !dt.is_finite() || dt < 0.0 {
            return Err(RobotError::InvalidTimeStep(dt));
        }
        match self {
            RobotModel::FreeFlyer(f) => {
                f.integrate(twist_base, dt)?;
                Ok(MotionReport {
                    saturation_scale: 1.0,
                    limit_scale: 1.0,
                    commanded_twist_base: *twist_base,
                    achieved_twist_base: *twist_base,
                    ..MotionReport::default()
                })
            }
            RobotModel::Arm(a) => {
                let rates = solver.solve_step_with_jacobian(a.arm(), a.q(), &a.jacobian, twist_base, dt)?;
                let before = a.c.clone();
                let clamped = a.integrate_onto_limits(rates.controller.as_slice(), dt, &rates.reaching_limit)?;
                // the rates actually executed: as solved, but for the joints put onto a
                // limit (by the limit stop or, never expected, a clamp): their change / dt
                let mut executed = to_vec(&rates.controller);
                if dt > 0.0 {
                    for &j in rates.reaching_limit.iter().chain(&clamped) {
                        executed[j] = (a.c[j] - before[j]) / dt;
                    }
                }
                let dh = a.arm().limits().dh_angles(&executed);
                let achieved = if rates.reaching_limit.is_empty() && clamped.is_empty() {
                    rates.achieved_twist_base
                } else {
                    let a = &rates.controller_jacobian * DVector::from_column_slice(&executed);
                    Vector6::from_column_slice(a.as_slice())
                };
                let possible = twist_base - rates.least_squares_residual;
                Ok(MotionReport {
                    joint_rates: dh,
                    controller_rates: executed,
                    held: rates.held,
                    reached_limit: rates.reaching_limit,
                    clamped,
                    saturation_scale: rates.saturation_scale,
                    limit_scale: rates.limit_scale,
                    commanded_twist_base: *twist_base,
                    achieved_twist_base: achieved,
                    least_squares_residual: rates.least_squares_residual,
                    limited_twist_base: possible - achieved,
                })
            }
        }
    }
}

fn to_vec(v: &DVector<f64>) -> Vec<f64> {
    v.iter().copied().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn arm_robot_rejects_bad_configurations() {
        let arm = catalyst5t::arm();
        assert!(matches!(
            ArmRobot::new(arm.clone(), &[0.0; 3]),
            Err(RobotError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            ArmRobot::new(arm.clone(), &[f64::NAN, FRAC_PI_2, -FRAC_PI_2, 0.0, 0.0]),
            Err(RobotError::NonFinite { .. })
        ));
        // CRS3 = θ2 + θ3 = +10° > 0
        let q = [0.0, FRAC_PI_2, -80f64.to_radians(), 0.0, 0.0];
        match ArmRobot::new(arm, &q) {
            Err(RobotError::OutsideLimits { joint, .. }) => assert_eq!(joint, 2),
            other => panic!("expected OutsideLimits, got {other:?}"),
        }
    }

    /// The damped least-squares rates by another route than the solver's Cholesky: the
    /// SVD form `Σ σ/(σ² + μ²)·v·uᵀẋ` of the controller Jacobian.
    fn svd_dls(jc: &nalgebra::Matrix6xX<f64>, twist: &Vector6<f64>, damping: f64) -> DVector<f64> {
        let jd = nalgebra::DMatrix::from_fn(6, jc.ncols(), |r, c| jc[(r, c)]);
        let svd = jd.svd(true, true);
        let (u, v_t) = (svd.u.unwrap(), svd.v_t.unwrap());
        let tw = DVector::from_column_slice(twist.as_slice());
        let mut x = DVector::zeros(jc.ncols());
        for (k, &sv) in svd.singular_values.iter().enumerate() {
            x += v_t.row(k).transpose() * (sv / (sv * sv + damping) * u.column(k).dot(&tw));
        }
        x
    }

    /// The reported residual is `ẋ − J·q̇` for the least-squares rates computed
    /// independently; with nothing limited it is the executed rates' own; the three parts
    /// add up to the command.
    #[test]
    fn residual_is_the_least_squares_one_and_the_parts_add_up() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(31);
        let solver = JointRateSolver::default();
        let arm = catalyst5t::arm();
        let (mut free_steps, mut limited_steps) = (0, 0);
        for _ in 0..200 {
            let c: Vec<f64> = (0..5)
                .map(|j| rng.random_range(arm.limits().lower()[j]..=arm.limits().upper()[j]))
                .collect();
            let q = arm.limits().dh_angles(&c);
            let mut robot = RobotModel::Arm(ArmRobot::new(arm.clone(), &q).unwrap());
            let scale = if rng.random_bool(0.5) { 0.05 } else { 5.0 };
            let tw = Vector6::from_fn(|_, _| rng.random_range(-scale..scale));
            let m = robot.apply_twist(&tw, 0.04, &solver).unwrap();
            // independently: J (DH) · q̇ (DH) from the least-squares rates by SVD
            let jc = arm.controller_jacobian(&q);
            let free = svd_dls(&jc, &tw, solver.damping);
            let r = tw - Vector6::from_column_slice((&jc * &free).as_slice());
            assert!(
                (m.least_squares_residual - r).norm() <= 1e-9 * (1.0 + r.norm()),
                "{} vs {}",
                m.least_squares_residual,
                r
            );
            assert!(r.norm() > 1e-6, "5 joints cannot produce every twist");
            let sum = m.achieved_twist_base + m.least_squares_residual + m.limited_twist_base;
            assert!((sum - tw).norm() <= 1e-12 * (1.0 + tw.norm()));
            // the achieved twist is the executed DH rates through the DH Jacobian
            let j = arm.jacobian(&q);
            let a = &j * DVector::from_column_slice(&m.joint_rates);
            assert!(
                (Vector6::from_column_slice(a.as_slice()) - m.achieved_twist_base).norm() <= 1e-12 * (1.0 + tw.norm())
            );
            if m.held.is_empty() && m.saturation_scale == 1.0 && m.limit_scale == 1.0 {
                free_steps += 1;
                // ‖J·q̇ − ẋ‖ with the executed rates is the residual
                let back = Vector6::from_column_slice(a.as_slice()) - tw;
                assert!((back.norm() - m.least_squares_residual.norm()).abs() <= 1e-9 * (1.0 + tw.norm()));
                assert!(m.limited_twist_base.norm() <= 1e-9 * (1.0 + tw.norm()));
            } else {
                limited_steps += 1;
                assert!(m.limited_twist_base.norm() > 0.0);
            }
            assert!(m.clamped.is_empty());
            assert!(arm
                .limits()
                .controller_violations(robot.controller_positions(), 0.0)
                .is_empty());
        }
        assert!(
            free_steps > 20 && limited_steps > 20,
            "{free_steps} free, {limited_steps} limited"
        );
    }

    /// Rates applied as given ([`ArmRobot::integrate_controller_rates`]: no speed check,
    /// no limit stop) over a long period, from a start on a limit: the final clamp is
    /// what keeps the joints within their limits. Controller J2 starts on its upper limit
    /// (110°) and is driven outward; J3 (−20°, limit 0°) is driven 2 rad past its upper
    /// limit; J4 (0°, limits ±110°) 2 rad past its lower one; J1 moves inward and J5 not
    /// at all. The clamped joints sit exactly on their limits and are reported; the
    /// others moved by rate × period.
    #[test]
    fn integrated_rates_past_a_limit_are_clamped_onto_it() {
        let arm = catalyst5t::arm();
        let limits = arm.limits().clone();
        let deg = |d: f64| d.to_radians();
        let start_c = [deg(10.0), deg(110.0), deg(-20.0), deg(0.0), deg(30.0)];
        let mut robot = ArmRobot::new(arm.clone(), &limits.dh_angles(&start_c)).unwrap();
        assert_eq!(robot.controller_angles()[1], deg(110.0), "J2 starts on its limit");
        let dt = 2.0;
        let rates = [-0.1, 0.5, (deg(20.0) + 2.0) / dt, -(deg(110.0) + 2.0) / dt, 0.0];
        let start = robot.controller_angles().to_vec();
        let clamped = robot.integrate_controller_rates(&rates, dt).unwrap();
        assert_eq!(clamped, vec![1, 2, 3]);
        let c = robot.controller_angles();
        assert_eq!(c[1], limits.upper()[1]);
        assert_eq!(c[2], limits.upper()[2]);
        assert_eq!(c[3], limits.lower()[3]);
        for j in [0, 4] {
            assert!((c[j] - (start[j] + rates[j] * dt)).abs() < 1e-15, "J{}", j + 1);
        }
        assert!(limits.controller_violations(c, 0.0).is_empty(), "{c:?}");
        // the DH angles and the kinematics follow the clamped controller angles
        assert_eq!(robot.q(), limits.dh_angles(c).as_slice());
        assert_eq!(robot.base_from_flange(), arm.base_from_flange(robot.q()));
        // within the limits nothing is clamped
        let back = robot
            .integrate_controller_rates(&[0.0, -0.1, -0.1, 0.1, 0.0], 0.5)
            .unwrap();
        assert!(back.is_empty(), "{back:?}");
        assert!(limits.controller_violations(robot.controller_angles(), 0.0).is_empty());
    }

    /// In the servo loop ([`RobotModel::apply_twist`]) the limit stop bounds the rates so
    /// that no joint passes a limit within the step: the final clamp then removes at most
    /// a rounding error. From starts with joints on their limits, with periods up to 10 s
    /// and twists far above the speed limits, every step ends within the limits (tolerance
    /// 0), and what the clamp removed, recomputed from the same solve, is below 1e-12 rad.
    #[test]
    fn the_servo_step_stops_on_limits_and_the_clamp_removes_only_rounding() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(32);
        let arm = catalyst5t::arm();
        let limits = arm.limits().clone();
        let (mut steps, mut reached, mut clamps) = (0, 0, 0);
        let mut worst_overshoot: f64 = 0.0;
        for _ in 0..300 {
            let mut c: Vec<f64> = (0..5)
                .map(|j| rng.random_range(limits.lower()[j]..=limits.upper()[j]))
                .collect();
            for _ in 0..rng.random_range(1..=2) {
                let j = rng.random_range(0..5);
                c[j] = if rng.random_bool(0.5) {
                    limits.upper()[j]
                } else {
                    limits.lower()[j]
                };
            }
            let mut robot = RobotModel::Arm(ArmRobot::new(arm.clone(), &limits.dh_angles(&c)).unwrap());
            let solver = JointRateSolver {
                limit_tolerance: if rng.random_bool(0.5) { 1e-9 } else { 0.0 },
                ..JointRateSolver::default()
            };
            let dt = [0.04, 0.5, 2.0, 10.0][rng.random_range(0..4)];
            let scale = if rng.random_bool(0.5) { 0.2 } else { 5.0 };
            let tw = Vector6::from_fn(|_, _| rng.random_range(-scale..scale));
            for _ in 0..5 {
                let (q, before) = (robot.joint_positions().to_vec(), robot.controller_positions().to_vec());
                let r = solver.solve_step(&arm, &q, &tw, dt).unwrap();
                let m = robot.apply_twist(&tw, dt, &solver).unwrap();
                steps += 1;
                reached += usize::from(!m.reached_limit.is_empty());
                clamps += m.clamped.len();
                let after = robot.controller_positions();
                assert!(limits.controller_violations(after, 0.0).is_empty(), "{after:?}");
                for &j in &m.clamped {
                    let free = before[j] + r.controller[j] * dt;
                    let overshoot = (free - limits.upper()[j]).max(limits.lower()[j] - free);
                    worst_overshoot = worst_overshoot.max(overshoot);
                }
            }
        }
        eprintln!(
            "{steps} steps, {reached} stopped on a limit, {clamps} clamps, worst overshoot {worst_overshoot:e} rad"
        );
        assert!(reached > 100, "{reached} steps stopped on a limit");
        assert!(worst_overshoot < 1e-12, "{worst_overshoot}");
    }

    /// The free flyer's report against what it did: the twist recovered from the pose
    /// change over the step (`Δp/dt` and `log(R₁·R₀ᵀ)/dt`, exact for a twist held over
    /// the step in the base frame), from a pose that is not the identity, is the
    /// achieved twist of the report; with nothing unreachable or limited, the commanded
    /// twist splits into achieved + residual + limited.
    #[test]
    fn free_flyer_model_reports_the_twist_it_executed() {
        let start = Pose::new(Vector3::new(0.3, -0.2, 0.5), Vector3::new(0.4, -0.7, 1.1));
        let mut m = RobotModel::FreeFlyer(FreeFlyer::new(start));
        let tw = Vector6::new(0.1, -0.05, 0.2, 0.3, -0.2, 0.4);
        let dt = 0.5;
        let before = m.base_from_flange();
        let r = m.apply_twist(&tw, dt, &JointRateSolver::default()).unwrap();
        let after = m.base_from_flange();
        let v = (after.translation.vector - before.translation.vector) / dt;
        let w = (after.rotation * before.rotation.inverse()).scaled_axis() / dt;
        let executed = Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z);
        assert!((executed - tw).norm() < 1e-12, "{executed} against {tw}");
        assert!((r.achieved_twist_base - executed).norm() < 1e-12);
        assert_eq!(r.commanded_twist_base, tw);
        let sum = r.achieved_twist_base + r.least_squares_residual + r.limited_twist_base;
        assert!((sum - r.commanded_twist_base).norm() < 1e-15);
        assert!(m.joint_positions().is_empty() && r.joint_rates.is_empty());
        assert!(m.apply_twist(&tw, f64::NAN, &JointRateSolver::default()).is_err());
        assert_eq!(m.base_from_flange(), after, "a refused step does not move");
    }
}
