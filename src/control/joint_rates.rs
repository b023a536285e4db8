//! Joint rates from a flange twist: damped least squares in controller coordinates,
//! joint-limit holding and direction-keeping speed saturation.
//!
//! With `J` the geometric Jacobian (base frame, rows `[v; ω]`) and `C` the constant
//! controller-from-DH map, the controller Jacobian is `J_c = J·C⁻¹`, so `ẋ = J_c·ċ`.
//! The solve, in controller rates (where limits and speeds live):
//!
//! 1. **Damped least squares** (Nakamura & Hanafusa 1986, Wampler 1986):
//!    `ċ = (J_cᵀJ_c + μ²I)⁻¹ J_cᵀ ẋ`. [`JointRateSolver::damping`] *is* μ² (the number
//!    added to the diagonal), default `1e-4` — the "damping μ² = 1e-4" of the reference PBVS in
//!    `docs/design.md` ("Reference figures"), μ = 0.01. For the 5-joint Catalyst and a 6-component task
//!    this is, for small μ, the least-squares projection of the commanded twist; near a
//!    singularity it bounds the rates: `‖ċ‖ ≤ ‖ẋ‖ / (2μ)`.
//! 2. **Holding at position limits**: a controller joint at a limit (within
//!    [`JointRateSolver::limit_tolerance`]) that the solution drives outward is *held*:
//!    its column is removed and the rest re-solved, repeated until no free joint at a
//!    limit is driven outward. Held joints are reported, never silently dropped.
//! 3. **Saturation keeping the direction**: when some `|ċ_j|` exceeds its maximum speed,
//!    the whole vector is scaled by `s = min_j(max_speed_j / |ċ_j|)`, and `s` reported.
//! 4. **Stopping at a position limit** ([`JointRateSolver::solve_step`], which knows the
//!    step's length `dt`): when a joint would pass a limit within `dt`, the whole vector
//!    is scaled (direction kept again) by `min_j(room_j / (|ċ_j|·dt))`, so that the
//!    nearest joint arrives exactly on its limit instead of overshooting and being clamped;
//!    at the next step it is held (2.) if still driven outward.
//!
//! The DH rates are `q̇ = C⁻¹·ċ`. The twist `ẋ` splits in three: what the rates produce
//! (`J_c·ċ`), what no joint rates can produce ([`JointRates::least_squares_residual`],
//! `ẋ − J_c·ċ_free` with `ċ_free` the damped least-squares solution with every joint
//! free — for the 5-joint arm, the part of `ẋ` outside the Jacobian's range), and what
//! holding, stopping at limits and saturation removed (the rest).

use crate::robot::{RobotError, SerialArm};
use nalgebra::{DMatrix, DVector, Matrix6xX, Vector6};
use serde::{Deserialize, Serialize};

/// Parameters of the joint-rate solve.
///
/// ```
/// use vservo::control::JointRateSolver;
/// let s: JointRateSolver = serde_json::from_str(r#"{"damping": 1e-4}"#).unwrap();
/// assert_eq!(s, JointRateSolver::default());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JointRateSolver {
    /// μ², the damping added to the diagonal of `J_cᵀJ_c` (≥ 0; default 1e-4). Units:
    /// those of `J_cᵀJ_c`, m²/rad² on the translation rows and 1 on the rotation rows.
    pub damping: f64,
    /// How close (rad) to a position limit a controller joint counts as *at* it
    /// (default 1e-9: the arm is clamped exactly onto its limits).
    pub limit_tolerance: f64,
}

impl Default for JointRateSolver {
    fn default() -> Self {
        Self {
            damping: 1e-4,
            limit_tolerance: 1e-9,
        }
    }
}

/// The joint rates of one solve.
#[derive(Debug, Clone, PartialEq)]
pub struct JointRates {
    /// Controller joint rates (rad/s), after holding, saturation and the limit stop.
    pub controller: DVector<f64>,
    /// DH joint rates (rad/s), `C⁻¹·controller`.
    pub dh: DVector<f64>,
    /// Controller joints held at a position limit (0-based, ascending).
    pub held: Vec<usize>,
    /// The saturation scale in (0, 1]; 1 when no joint exceeded its maximum speed.
    pub saturation_scale: f64,
    /// The scale in [0, 1] that stops the nearest joint on its position limit at the end
    /// of the step ([`JointRateSolver::solve_step`]); 1 when no joint reaches one.
    pub limit_scale: f64,
    /// Controller joints that arrive on a position limit at the end of the step (0-based,
    /// ascending; with [`JointRateSolver::solve_step`] only).
    pub reaching_limit: Vec<usize>,
    /// `J_c·ċ`: the flange twist (base frame) the returned rates produce.
    pub achieved_twist_base: Vector6<f64>,
    /// `J_c`, the controller Jacobian the solve used (at the configuration given).
    pub controller_jacobian: Matrix6xX<f64>,
    /// `ẋ − J_c·ċ_free`, with `ċ_free` the damped least-squares rates with every joint
    /// free (before holding, saturation and the limit stop): the part of the commanded
    /// twist no joint rates can produce — for the 5-joint arm, its component outside the
    /// Jacobian's range (plus the tiny share the damping leaves).
    pub least_squares_residual: Vector6<f64>,
}

/// Damped least squares `(JᵀJ + damping·I)⁻¹Jᵀẋ` for a 6×m Jacobian (m ≥ 0).
///
/// Uses a Cholesky factorisation; if that fails (zero damping at a singular `J`) it falls
/// back to the SVD form `Σ σ_i/(σ_i² + damping)·v_i·u_iᵀẋ`, dropping singular values
/// below `1e-12·σ_max` (the pseudo-inverse when `damping = 0`).
pub fn damped_least_squares(
    j: &Matrix6xX<f64>,
    twist: &Vector6<f64>,
    damping: f64,
) -> Result<DVector<f64>, RobotError> {
    let m = j.ncols();
    if m == 0 {
        return Ok(DVector::zeros(0));
    }
    // JᵀJ + λI and Jᵀ·twist without forming Jᵀ (each sum over the 6 rows in order)
    let mut a = DMatrix::from_fn(m, m, |r, c| (0..6).fold(0.0, |s, k| s + j[(k, r)] * j[(k, c)]));
    for i in 0..m {
        a[(i, i)] += damping;
    }
    let mut x = DVector::from_fn(m, |r, _| (0..6).fold(0.0, |s, k| s + j[(k, r)] * twist[k]));
    if let Some(ch) = a.cholesky() {
        ch.solve_mut(&mut x);
        if x.iter().all(|v| v.is_finite()) {
            return Ok(x);
        }
    }
    let jd = DMatrix::from_fn(6, m, |r, c| j[(r, c)]);
    let svd = jd.try_svd(true, true, 1e-15, 1000).ok_or(RobotError::SingularSolve)?;
    let (u, v_t) = match (&svd.u, &svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => return Err(RobotError::SingularSolve),
    };
    let s_max = svd.singular_values.max();
    let tw = DVector::from_column_slice(twist.as_slice());
    let mut x = DVector::zeros(m);
    for (k, &s) in svd.singular_values.iter().enumerate() {
        if s <= 1e-12 * s_max || s == 0.0 {
            continue;
        }
        let coef = s / (s * s + damping) * u.column(k).dot(&tw);
        x += coef * v_t.row(k).transpose();
    }
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err(RobotError::SingularSolve)
    }
}

/// `J·ċ` as a fixed-size twist (each sum over the columns in ascending order, as
/// nalgebra's product does, without its heap-allocated result).
fn jacobian_times(j: &Matrix6xX<f64>, rates: &DVector<f64>) -> Vector6<f64> {
    Vector6::from_fn(|r, _| (0..j.ncols()).fold(0.0, |s, k| s + j[(r, k)] * rates[k]))
}

impl JointRateSolver {
    /// Ok when `damping ≥ 0` and `limit_tolerance ≥ 0`, both finite.
    pub fn validate(&self) -> Result<(), RobotError> {
        if !(self.damping.is_finite() && self.damping >= 0.0) {
            return Err(RobotError::InvalidSolver {
                what: "damping must be finite and non-negative",
            });
        }
        if !(self.limit_tolerance.is_finite() && self.limit_tolerance >= 0.0) {
            return Err(RobotError::InvalidSolver {
                what: "limit_tolerance must be finite and non-negative",
            });
        }
        Ok(())
    }

    /// Joint rates of `arm` at DH configuration `q` for the flange twist `twist_base`
    /// (`[v; ω]` of the flange origin, base frame): steps 1–3 of the module
    /// documentation, without a step length (no stop at a limit).
    pub fn solve(&self, arm: &SerialArm, q: &[f64], twist_base: &Vector6<f64>) -> Result<JointRates, RobotError> {
        self.solve_inner(arm, q, twist_base, None, None)
    }

    /// [`solve`](Self::solve) for a step of `dt` seconds: also scales the rates so that
    /// no joint passes a position limit within `dt` (step 4).
    pub fn solve_step(
        &self,
        arm: &SerialArm,
        q: &[f64],
        twist_base: &Vector6<f64>,
        dt: f64,
    ) -> Result<JointRates, RobotError> {
        if !dt.is_finite() || dt < 0.0 {
            return Err(RobotError::InvalidTimeStep(dt));
        }
        self.solve_inner(arm, q, twist_base, Some(dt), None)
    }

    /// [`solve_step`](Self::solve_step) with the arm's DH Jacobian at `q` already
    /// computed (an [`ArmRobot`](crate::robot::ArmRobot) keeps it for its configuration).
    pub(crate) fn solve_step_with_jacobian(
        &self,
        arm: &SerialArm,
        q: &[f64],
        jacobian: &Matrix6xX<f64>,
        twist_base: &Vector6<f64>,
        dt: f64,
    ) -> Result<JointRates, RobotError> {
        if !dt.is_finite() || dt < 0.0 {
            return Err(RobotError::InvalidTimeStep(dt));
        }
        self.solve_inner(arm, q, twist_base, Some(dt), Some(jacobian))
    }

    fn solve_inner(
        &self,
        arm: &SerialArm,
        q: &[f64],
        twist_base: &Vector6<f64>,
        dt: Option<f64>,
        jacobian: Option<&Matrix6xX<f64>>,
    ) -> Result<JointRates, RobotError> {
        self.validate()?;
        arm.check_configuration(q)?;
        if twist_base.iter().any(|x| !x.is_finite()) {
            return Err(RobotError::NonFinite {
                what: "commanded twist",
            });
        }
        let limits = arm.limits();
        let n = arm.dof();
        let c = limits.controller_angles(q);
        let jc = match jacobian {
            // the same product as `controller_jacobian`'s
            Some(j) => j * arm.limits().dh_from_controller(),
            None => arm.controller_jacobian(q),
        };
        let tol = self.limit_tolerance;
        let mut free = vec![true; n];
        // (set by the first pass, which has every joint free)
        let mut rates = DVector::zeros(0);
        let mut least_squares_residual = None;
        loop {
            if free.iter().all(|&f| f) {
                // every joint free (the usual case): no copy of the Jacobian
                rates = damped_least_squares(&jc, twist_base, self.damping)?;
            } else {
                let cols: Vec<usize> = (0..n).filter(|&j| free[j]).collect();
                let sub = Matrix6xX::from_fn(cols.len(), |r, k| jc[(r, cols[k])]);
                let x = damped_least_squares(&sub, twist_base, self.damping)?;
                rates.fill(0.0);
                for (k, &j) in cols.iter().enumerate() {
                    rates[j] = x[k];
                }
            }
            // the first pass has every joint free: its residual is the arm's own
            if least_squares_residual.is_none() {
                least_squares_residual = Some(twist_base - jacobian_times(&jc, &rates));
            }
            let mut changed = false;
            // (the joints free in this pass: `free[j]` changes only for `j` itself)
            for j in 0..n {
                if !free[j] {
                    continue;
                }
                let at_upper = c[j] >= limits.upper()[j] - tol && rates[j] > 0.0;
                let at_lower = c[j] <= limits.lower()[j] + tol && rates[j] < 0.0;
                if at_upper || at_lower {
                    free[j] = false;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let held: Vec<usize> = (0..n).filter(|&j| !free[j]).collect();
        let mut scale: f64 = 1.0;
        for (r, vmax) in rates.iter().zip(limits.max_speed()) {
            if r.abs() > *vmax {
                scale = scale.min(vmax / r.abs());
            }
        }
        if scale < 1.0 {
            rates *= scale;
        }
        // 4. no joint passes a limit within dt: the nearest one arrives on it
        let mut limit_scale: f64 = 1.0;
        let mut reaching_limit = Vec::new();
        if let Some(dt) = dt.filter(|dt| *dt > 0.0) {
            let room = |j: usize, r: f64| {
                if r > 0.0 {
                    (limits.upper()[j] - c[j]).max(0.0)
                } else {
                    (c[j] - limits.lower()[j]).max(0.0)
                }
            };
            for (j, &r) in rates.iter().enumerate() {
                if r != 0.0 && r.abs() * dt > room(j, r) {
                    limit_scale = limit_scale.min(room(j, r) / (r.abs() * dt));
                }
            }
            if limit_scale < 1.0 {
                rates *= limit_scale;
                for (j, &r) in rates.iter().enumerate() {
                    if r != 0.0 && r.abs() * dt >= room(j, r) * (1.0 - 1e-12) {
                        reaching_limit.push(j);
                    }
                }
            }
        }
        let dh = limits.dh_from_controller() * &rates;
        let achieved = jacobian_times(&jc, &rates);
        let least_squares_residual = least_squares_residual.unwrap_or(*twist_base);
        Ok(JointRates {
            controller: rates,
            dh,
            held,
            saturation_scale: scale,
            limit_scale,
            reaching_limit,
            achieved_twist_base: achieved,
            least_squares_residual,
            controller_jacobian: jc,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{catalyst5t, dh::tests::puma_like, ArmRobot, RobotModel};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn deg(x: f64) -> f64 {
        x.to_radians()
    }

    fn random_twist(rng: &mut ChaCha8Rng, s: f64) -> Vector6<f64> {
        Vector6::from_fn(|_, _| rng.random_range(-s..s))
    }

    fn crs_config(c_deg: [f64; 5]) -> Vec<f64> {
        let c: Vec<f64> = c_deg.iter().map(|x| x.to_radians()).collect();
        catalyst5t::limits().dh_angles(&c)
    }

    #[test]
    fn six_joint_arm_reproduces_the_twist() {
        let arm = puma_like();
        let solver = JointRateSolver {
            damping: 1e-14,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let q = [0.3, -0.6, 0.4, 0.5, 0.8, -0.2];
        for _ in 0..20 {
            let tw = random_twist(&mut rng, 0.05);
            let r = solver.solve(&arm, &q, &tw).unwrap();
            assert!(r.held.is_empty() && r.saturation_scale == 1.0);
            let back = arm.jacobian(&q) * &r.dh;
            assert!((Vector6::from_column_slice(back.as_slice()) - tw).norm() < 1e-9 * (1.0 + tw.norm()));
            assert!(r.least_squares_residual.norm() < 1e-9);
        }
    }

    #[test]
    fn catalyst_residual_is_the_least_squares_one() {
        let arm = catalyst5t::arm();
        let solver = JointRateSolver {
            damping: 1e-14,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let q = crs_config([10.0, 80.0, -20.0, 5.0, 30.0]);
        let jc = arm.controller_jacobian(&q);
        let jd = DMatrix::from_fn(6, 5, |r, c| jc[(r, c)]);
        let pinv = jd.clone().pseudo_inverse(1e-12).unwrap();
        for _ in 0..20 {
            let tw = random_twist(&mut rng, 0.05);
            let r = solver.solve(&arm, &q, &tw).unwrap();
            let expected = &pinv * DVector::from_column_slice(tw.as_slice());
            assert!((&r.controller - &expected).norm() < 1e-7 * (1.0 + expected.norm()));
            // the residual is orthogonal to the range of J_c and not zero (5 < 6)
            let jt_r = jd.transpose() * DVector::from_column_slice(r.least_squares_residual.as_slice());
            assert!(jt_r.norm() < 1e-9);
            assert!(r.least_squares_residual.norm() > 1e-6);
        }
        // with the default damping the rates stay close to the pseudo-inverse ones
        let tw = random_twist(&mut rng, 0.05);
        let r = JointRateSolver::default().solve(&arm, &q, &tw).unwrap();
        let expected = &pinv * DVector::from_column_slice(tw.as_slice());
        assert!((&r.controller - &expected).norm() < 0.05 * expected.norm());
    }

    #[test]
    fn rates_stay_bounded_near_a_singularity() {
        let arm = catalyst5t::arm();
        // the elbow straight (θ3 = 0): the wrist centre cannot move along the arm. The
        // arm pointing up (θ2 = 90°) is outside J3 (CRS3 = 90°): limits do not matter to
        // the solve itself, only the Jacobian does
        for q in [
            vec![0.0, deg(90.0), 0.0, 0.0, 0.0],
            vec![0.0, deg(45.0), 1e-7, deg(45.0), 0.0],
        ] {
            let j = arm.controller_jacobian(&q);
            let sv = DMatrix::from_fn(6, 5, |r, c| j[(r, c)]).singular_values();
            assert!(sv.min() < 1e-6, "not singular: {sv}");
            let solver = JointRateSolver::default();
            let mu = solver.damping.sqrt();
            let mut rng = ChaCha8Rng::seed_from_u64(23);
            for _ in 0..50 {
                let tw = random_twist(&mut rng, 0.1);
                let x = damped_least_squares(&j, &tw, solver.damping).unwrap();
                assert!(x.norm() <= tw.norm() / (2.0 * mu) * (1.0 + 1e-9));
            }
        }
        // undamped the rates would blow up: compare at a nearly singular pose
        let q = [0.0, deg(45.0), 1e-9, deg(45.0), 0.0];
        let j = arm.controller_jacobian(&q);
        let sv = DMatrix::from_fn(6, 5, |r, c| j[(r, c)]).svd(true, true);
        // a twist along the weakest direction the arm can barely produce
        let k = sv.singular_values.imin();
        let u = sv.u.unwrap().column(k).into_owned();
        let tw = Vector6::from_column_slice(u.as_slice()) * 0.01;
        let undamped = damped_least_squares(&j, &tw, 0.0).unwrap();
        let damped = damped_least_squares(&j, &tw, 1e-4).unwrap();
        assert!(undamped.norm() > 1e3 * damped.norm());
    }

    #[test]
    fn saturation_keeps_the_direction_and_respects_max_speed() {
        let arm = catalyst5t::arm();
        let q = crs_config([10.0, 80.0, -20.0, 5.0, 30.0]);
        let solver = JointRateSolver::default();
        let mut rng = ChaCha8Rng::seed_from_u64(24);
        let mut saturated = 0;
        for _ in 0..50 {
            let tw = random_twist(&mut rng, 10.0);
            let r = solver.solve(&arm, &q, &tw).unwrap();
            let raw = damped_least_squares(&arm.controller_jacobian(&q), &tw, solver.damping).unwrap();
            let ratio: Vec<f64> = r
                .controller
                .iter()
                .zip(arm.limits().max_speed())
                .map(|(x, m)| x.abs() / m)
                .collect();
            let worst = ratio.iter().cloned().fold(0.0, f64::max);
            assert!(worst <= 1.0 + 1e-12);
            if r.saturation_scale < 1.0 {
                saturated += 1;
                assert!((worst - 1.0).abs() < 1e-12, "the limiting joint runs at max speed");
                // parallel: r = s·raw
                assert!((&r.controller - &raw * r.saturation_scale).norm() < 1e-12 * raw.norm());
                let cos = r.controller.dot(&raw) / (r.controller.norm() * raw.norm());
                assert!((cos - 1.0).abs() < 1e-12);
                // the DH rates keep their direction too
                let raw_dh = arm.limits().dh_from_controller() * &raw;
                assert!((&r.dh - &raw_dh * r.saturation_scale).norm() < 1e-12 * raw_dh.norm());
            } else {
                assert_eq!(r.controller, raw);
            }
        }
        assert!(saturated > 10);
    }

    #[test]
    fn a_joint_at_its_limit_commanded_outward_is_held() {
        let arm = catalyst5t::arm();
        // J2 at its upper limit, 110°
        let q = crs_config([0.0, 110.0, -20.0, 0.0, 0.0]);
        let jc = arm.controller_jacobian(&q);
        // a twist that moves controller joint 2 outward (and joint 1 a little)
        let mut dc = DVector::zeros(5);
        dc[1] = 0.5;
        dc[0] = 0.1;
        let tw = Vector6::from_column_slice((&jc * &dc).as_slice());
        let solver = JointRateSolver::default();
        let r = solver.solve(&arm, &q, &tw).unwrap();
        assert_eq!(r.held, vec![1]);
        assert_eq!(r.controller[1], 0.0);
        // consistent: no free joint at a limit is driven outward
        let c = arm.limits().controller_angles(&q);
        for (j, &cj) in c.iter().enumerate().filter(|&(j, _)| j != 1) {
            let up = cj >= arm.limits().upper()[j] - 1e-9 && r.controller[j] > 0.0;
            let lo = cj <= arm.limits().lower()[j] + 1e-9 && r.controller[j] < 0.0;
            assert!(!(up || lo));
        }
        // commanded inward it is free
        let r_in = solver.solve(&arm, &q, &(-tw)).unwrap();
        assert!(r_in.held.is_empty());
        assert!(r_in.controller[1] < 0.0);

        // integrated, the arm never crosses the limit; start just below it
        let start = crs_config([0.0, 109.0, -20.0, 0.0, 0.0]);
        let mut robot = RobotModel::Arm(ArmRobot::new(arm.clone(), &start).unwrap());
        let mut saw_reach = 0;
        let mut saw_held = false;
        for _ in 0..50 {
            let before = robot.controller_positions()[1];
            let rep = robot.apply_twist(&tw, 0.04, &solver).unwrap();
            // the rate is bounded so that the joint stops on its limit: nothing is clamped
            assert!(rep.clamped.is_empty(), "clamped {:?}", rep.clamped);
            if rep.reached_limit.contains(&1) {
                saw_reach += 1;
                assert!(rep.limit_scale < 1.0);
                // the executed rate is the one that lands on the limit
                let expected = (deg(110.0) - before) / 0.04;
                assert!((rep.controller_rates[1] - expected).abs() < 1e-9);
            }
            saw_held |= rep.held.contains(&1);
            let c = robot.controller_positions();
            assert!(arm.limits().controller_violations(c, 0.0).is_empty(), "{c:?}");
            assert!(arm.limits().within_limits(robot.joint_positions(), 1e-12));
            assert!(c[1] <= deg(110.0));
            if rep.held.contains(&1) || rep.reached_limit.contains(&1) {
                // a held or arriving joint sits exactly on its limit
                assert_eq!(c[1], deg(110.0));
            }
        }
        assert!(saw_reach == 1 && saw_held, "reached {saw_reach} times");
    }

    #[test]
    fn solver_rejects_bad_input() {
        let arm = catalyst5t::arm();
        let s = JointRateSolver::default();
        assert!(s.solve(&arm, &[0.0; 4], &Vector6::zeros()).is_err());
        assert!(s.solve(&arm, &catalyst5t::READY, &Vector6::repeat(f64::NAN)).is_err());
        let bad = JointRateSolver {
            damping: -1.0,
            ..Default::default()
        };
        assert!(bad.solve(&arm, &catalyst5t::READY, &Vector6::zeros()).is_err());
        assert!(serde_json::from_str::<JointRateSolver>(r#"{"mu": 0.1}"#).is_err());
    }
}
