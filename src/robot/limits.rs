//! Joint position and speed limits, expressed in the controller's joint angles.
//!
//! A robot controller need not count joint angles the way the DH convention does: the
//! CRS controller, for instance, reports the elbow and wrist pitch absolutely
//! (CRS3 = θ2 + θ3, CRS4 = θ2 + θ3 + θ4). A constant invertible matrix `C`
//! (`controller_from_dh`) maps DH angles to controller angles, `c = C·q`; the same map
//! takes DH rates to controller rates, `ċ = C·q̇`. Position limits and maximum speeds
//! are checked in controller angles. For a generic arm `C = I`.

use super::RobotError;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// The serialised form of [`JointLimits`] (radians, rad/s), validated by
/// `JointLimits::try_from`.
///
/// `controller_from_dh` is a list of rows; omitted, it is the identity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointLimitsSpec {
    /// Lower position limit of each controller joint (rad).
    pub lower: Vec<f64>,
    /// Upper position limit of each controller joint (rad).
    pub upper: Vec<f64>,
    /// Maximum speed of each controller joint (rad/s), positive.
    pub max_speed: Vec<f64>,
    /// The n×n matrix mapping DH joint angles to controller joint angles, as rows.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_from_dh: Option<Vec<Vec<f64>>>,
}

/// Validated joint limits of an n-joint arm, with the DH ↔ controller angle map.
///
/// Build with [`JointLimits::new`] or from a [`JointLimitsSpec`] (also the serde form).
///
/// ```
/// use vservo::robot::JointLimits;
/// use nalgebra::DMatrix;
/// let lim = JointLimits::new(vec![-1.0; 2], vec![1.0; 2], vec![2.0; 2], DMatrix::identity(2, 2)).unwrap();
/// assert!(lim.within_limits(&[0.5, -0.5], 0.0));
/// assert_eq!(lim.violations(&[1.5, 0.0], 1e-9), vec![0]);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "JointLimitsSpec", into = "JointLimitsSpec")]
pub struct JointLimits {
    lower: Vec<f64>,
    upper: Vec<f64>,
    max_speed: Vec<f64>,
    controller_from_dh: DMatrix<f64>,
    dh_from_controller: DMatrix<f64>,
}

impl JointLimits {
    /// Validated limits: equal lengths, finite numbers, `lower ≤ upper`, speeds `> 0`,
    /// `controller_from_dh` square of the same size and invertible.
    pub fn new(
        lower: Vec<f64>,
        upper: Vec<f64>,
        max_speed: Vec<f64>,
        controller_from_dh: DMatrix<f64>,
    ) -> Result<Self, RobotError> {
        let n = lower.len();
        if n == 0 {
            return Err(RobotError::NoJoints);
        }
        for (what, len) in [
            ("upper limits", upper.len()),
            ("maximum speeds", max_speed.len()),
            ("controller_from_dh rows", controller_from_dh.nrows()),
            ("controller_from_dh columns", controller_from_dh.ncols()),
        ] {
            if len != n {
                return Err(RobotError::DimensionMismatch {
                    what,
                    expected: n,
                    actual: len,
                });
            }
        }
        if lower.iter().chain(&upper).chain(&max_speed).any(|x| !x.is_finite())
            || controller_from_dh.iter().any(|x| !x.is_finite())
        {
            return Err(RobotError::NonFinite { what: "joint limits" });
        }
        for j in 0..n {
            if lower[j] > upper[j] {
                return Err(RobotError::InvalidLimits {
                    joint: j,
                    lower: lower[j],
                    upper: upper[j],
                });
            }
            if max_speed[j] <= 0.0 {
                return Err(RobotError::InvalidSpeed {
                    joint: j,
                    speed: max_speed[j],
                });
            }
        }
        let dh_from_controller = invert(&controller_from_dh)?;
        Ok(Self {
            lower,
            upper,
            max_speed,
            controller_from_dh,
            dh_from_controller,
        })
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.lower.len()
    }

    /// Lower position limits of the controller joints (rad).
    pub fn lower(&self) -> &[f64] {
        &self.lower
    }

    /// Upper position limits of the controller joints (rad).
    pub fn upper(&self) -> &[f64] {
        &self.upper
    }

    /// Maximum speeds of the controller joints (rad/s).
    pub fn max_speed(&self) -> &[f64] {
        &self.max_speed
    }

    /// The matrix `C` with `c = C·q` (controller angles from DH angles).
    pub fn controller_from_dh(&self) -> &DMatrix<f64> {
        &self.controller_from_dh
    }

    /// The matrix `C⁻¹` with `q = C⁻¹·c`.
    pub fn dh_from_controller(&self) -> &DMatrix<f64> {
        &self.dh_from_controller
    }

    /// Controller angles (or rates) from DH angles (or rates): `c = C·q`.
    ///
    /// # Panics
    /// If `q.len() != dof()`.
    pub fn controller_angles(&self, q: &[f64]) -> Vec<f64> {
        mul(&self.controller_from_dh, q)
    }

    /// DH angles (or rates) from controller angles (or rates): `q = C⁻¹·c`.
    ///
    /// # Panics
    /// If `c.len() != dof()`.
    pub fn dh_angles(&self, c: &[f64]) -> Vec<f64> {
        mul(&self.dh_from_controller, c)
    }

    /// [`dh_angles`](Self::dh_angles) into `q`, whose buffer is reused.
    ///
    /// # Panics
    /// If `c.len() != dof()`.
    pub fn dh_angles_into(&self, c: &[f64], q: &mut Vec<f64>) {
        assert_eq!(
            c.len(),
            self.dh_from_controller.ncols(),
            "joint vector of the wrong length"
        );
        q.clear();
        q.extend((0..self.dh_from_controller.nrows()).map(|i| dot_row(&self.dh_from_controller, i, c)));
    }

    /// The controller joints (0-based, ascending) whose angle is outside
    /// `[lower − tol, upper + tol]` at the DH configuration `q`.
    ///
    /// # Panics
    /// If `q.len() != dof()`.
    pub fn violations(&self, q: &[f64], tol: f64) -> Vec<usize> {
        self.controller_violations(&self.controller_angles(q), tol)
    }

    /// Like [`violations`](Self::violations), for controller angles `c`.
    pub fn controller_violations(&self, c: &[f64], tol: f64) -> Vec<usize> {
        c.iter()
            .enumerate()
            .filter(|&(j, &x)| x.is_nan() || x < self.lower[j] - tol || x > self.upper[j] + tol)
            .map(|(j, _)| j)
            .collect()
    }

    /// True when every controller angle at the DH configuration `q` is within its limits
    /// widened by `tol`.
    pub fn within_limits(&self, q: &[f64], tol: f64) -> bool {
        q.len() == self.dof() && self.violations(q, tol).is_empty()
    }

    /// Controller angles clamped to the limits, and the joints that were clamped.
    pub fn clamp_controller(&self, c: &[f64]) -> (Vec<f64>, Vec<usize>) {
        let mut out = c.to_vec();
        let clamped = self.clamp_controller_in_place(&mut out);
        (out, clamped)
    }

    /// [`clamp_controller`](Self::clamp_controller) in place; returns the joints clamped.
    pub fn clamp_controller_in_place(&self, c: &mut [f64]) -> Vec<usize> {
        let mut clamped = Vec::new();
        for (j, x) in c.iter_mut().enumerate() {
            if *x > self.upper[j] {
                clamped.push(j);
                *x = self.upper[j];
            } else if *x < self.lower[j] {
                clamped.push(j);
                *x = self.lower[j];
            }
        }
        clamped
    }
}

fn mul(m: &DMatrix<f64>, x: &[f64]) -> Vec<f64> {
    assert_eq!(x.len(), m.ncols(), "joint vector of the wrong length");
    // (one allocation, the result; the sums run over the columns in ascending order,
    // as nalgebra's product does)
    (0..m.nrows()).map(|i| dot_row(m, i, x)).collect()
}

/// Row `i` of `m` times `x`, summed over the columns in ascending order.
fn dot_row(m: &DMatrix<f64>, i: usize, x: &[f64]) -> f64 {
    x.iter().enumerate().fold(0.0, |s, (j, &xj)| s + m[(i, j)] * xj)
}

/// Inverse of a square matrix, or an error when it is (numerically) singular.
fn invert(m: &DMatrix<f64>) -> Result<DMatrix<f64>, RobotError> {
    let n = m.nrows();
    let svd = m.clone().svd(false, false);
    let max = svd.singular_values.max();
    let min = svd.singular_values.min();
    if min.is_nan() || min <= 1e-12 * max.max(1e-300) {
        return Err(RobotError::SingularControllerMap);
    }
    let inv = m.clone().lu().try_inverse().ok_or(RobotError::SingularControllerMap)?;
    // one step of iterative refinement keeps integer maps exact to the ulp
    let refined = &inv + &inv * (DMatrix::identity(n, n) - m * &inv);
    Ok(refined)
}

impl TryFrom<JointLimitsSpec> for JointLimits {
    type Error = RobotError;
    fn try_from(s: JointLimitsSpec) -> Result<Self, RobotError> {
        let n = s.lower.len();
        let c = match s.controller_from_dh {
            None => DMatrix::identity(n, n),
            Some(rows) => {
                if rows.len() != n {
                    return Err(RobotError::DimensionMismatch {
                        what: "controller_from_dh rows",
                        expected: n,
                        actual: rows.len(),
                    });
                }
                if let Some(r) = rows.iter().find(|r| r.len() != n) {
                    return Err(RobotError::DimensionMismatch {
                        what: "controller_from_dh row",
                        expected: n,
                        actual: r.len(),
                    });
                }
                DMatrix::from_fn(n, n, |i, j| rows[i][j])
            }
        };
        JointLimits::new(s.lower, s.upper, s.max_speed, c)
    }
}

impl From<JointLimits> for JointLimitsSpec {
    fn from(l: JointLimits) -> Self {
        let c = &l.controller_from_dh;
        let rows = (0..c.nrows())
            .map(|i| (0..c.ncols()).map(|j| c[(i, j)]).collect())
            .collect();
        JointLimitsSpec {
            lower: l.lower,
            upper: l.upper,
            max_speed: l.max_speed,
            controller_from_dh: Some(rows),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_limits_are_rejected() {
        let id = DMatrix::identity(2, 2);
        assert!(matches!(
            JointLimits::new(vec![0.0, 1.0], vec![1.0, 0.0], vec![1.0; 2], id.clone()),
            Err(RobotError::InvalidLimits { joint: 1, .. })
        ));
        assert!(matches!(
            JointLimits::new(vec![0.0; 2], vec![1.0; 2], vec![1.0, 0.0], id.clone()),
            Err(RobotError::InvalidSpeed { joint: 1, .. })
        ));
        assert!(matches!(
            JointLimits::new(vec![0.0; 2], vec![1.0; 3], vec![1.0; 2], id),
            Err(RobotError::DimensionMismatch { .. })
        ));
        let singular = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        assert!(matches!(
            JointLimits::new(vec![0.0; 2], vec![1.0; 2], vec![1.0; 2], singular),
            Err(RobotError::SingularControllerMap)
        ));
        assert!(matches!(
            JointLimits::new(vec![], vec![], vec![], DMatrix::zeros(0, 0)),
            Err(RobotError::NoJoints)
        ));
    }

    #[test]
    fn serde_round_trip_and_unknown_fields() {
        let json = r#"{"lower":[-1,-2],"upper":[1,2],"max_speed":[3,4],
                       "controller_from_dh":[[1,0],[1,1]]}"#;
        let l: JointLimits = serde_json::from_str(json).unwrap();
        assert_eq!(l.controller_angles(&[0.5, 0.25]), vec![0.5, 0.75]);
        assert_eq!(l.dh_angles(&[0.5, 0.75]), vec![0.5, 0.25]);
        let back: JointLimits = serde_json::from_str(&serde_json::to_string(&l).unwrap()).unwrap();
        assert_eq!(back, l);
        // identity by default
        let l2: JointLimits = serde_json::from_str(r#"{"lower":[-1],"upper":[1],"max_speed":[3]}"#).unwrap();
        assert_eq!(l2.controller_from_dh()[(0, 0)], 1.0);
        assert!(
            serde_json::from_str::<JointLimits>(r#"{"lower":[-1],"upper":[1],"max_speed":[3],"speed":[1]}"#).is_err()
        );
        // validation runs on deserialisation
        assert!(serde_json::from_str::<JointLimits>(r#"{"lower":[1],"upper":[-1],"max_speed":[3]}"#).is_err());
    }

    #[test]
    fn clamping_reports_the_joints() {
        let l = JointLimits::new(vec![-1.0; 3], vec![1.0; 3], vec![1.0; 3], DMatrix::identity(3, 3)).unwrap();
        let (c, j) = l.clamp_controller(&[2.0, 0.5, -3.0]);
        assert_eq!(c, vec![1.0, 0.5, -1.0]);
        assert_eq!(j, vec![0, 2]);
        assert!(!l.within_limits(&[0.0, 0.0], 0.0));
        assert_eq!(l.controller_violations(&[f64::NAN, 0.0, 0.0], 0.0), vec![0]);
    }
}
