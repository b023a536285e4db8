//! The paper's extended Kalman filter for pose estimation, eq. (15)–(23).
//!
//! State (eq. 15): `w = [X, Ẋ, Y, Ẏ, Z, Ż, ø, ø̇, α, α̇, φ, φ̇]` — the pose of the target
//! in the camera frame and its rates, angles in the convention of eq. (1).
//! Constant-velocity model (eq. 16): `w_k = A·w_{k−1} + γ_k`, `A` block-diagonal with
//! blocks `[[1, T], [0, 1]]`, `γ ~ N(0, Q)`. Measurement (eq. 17): the pixel
//! coordinates of every visible feature, `z_k = G(w_k) + ϑ_k`, `ϑ ~ N(0, R)`, `G` the
//! perspective projection of eq. (1)–(2). The paper's eq. (17) is garbled by text
//! extraction; we use all visible points, with their target indices.
//!
//! Tuning (`docs/design.md`, "Estimators"): the paper's `r = 1000`, `q = 0.01` read as `R = r·I` (pixel²)
//! and `Q = q·I` on all 12 states. Only `q/r` against the real pixel noise and the
//! period matters; both are configurable.
//!
//! The filter is initialised from a first POSIT or EPnP estimate (zero rates). If a
//! prediction puts a feature behind the camera or an update turns non-finite, it
//! re-initialises from the initialising estimator on that frame. With fewer than 4
//! visible points it still updates (every point constrains the pose); with none it
//! only predicts, and the estimate has no reprojection error (`None`). An update whose
//! pose fails the final checks (points behind the camera) is refused and the prediction
//! kept. Errors on the first frame (from the initialiser) name `ekf`.

use super::{check_input, finish, renamed, Epnp, EstimateError, PoseEstimate, PoseEstimator, Posit, PositParams};
use crate::camera::Intrinsics;
use crate::geometry::{
    pose_from_twist, pose_from_vector, rotation_from_rpy, vector_from_pose, wrap_angle, Pose, PoseVector,
};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix6, Point2, Point3, Rotation3, SMatrix, SVector, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// The 12-dimensional state vector of eq. (15).
pub type EkfState = SVector<f64, 12>;
/// Its 12 × 12 covariance (and the shape of A).
pub type EkfCovariance = SMatrix<f64, 12, 12>;

/// Which estimator gives the EKF its first pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EkfInit {
    /// EPnP (default).
    #[default]
    Epnp,
    /// POSIT with an observed reference point.
    Posit,
}

/// The EKF's tuning.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EkfParams {
    /// Measurement noise variance per pixel coordinate: `R = r·I` (pixel²). Paper: 1000.
    pub r: f64,
    /// Process noise variance on every state: `Q = q·I`. Paper: 0.01.
    pub q: f64,
    /// The estimator of the first pose.
    pub init: EkfInit,
    /// Initial standard deviation of X, Y, Z (m).
    pub initial_position_std: f64,
    /// Initial standard deviation of roll, pitch, yaw (rad).
    pub initial_angle_std: f64,
    /// Initial standard deviation of every rate (m/s or rad/s).
    pub initial_rate_std: f64,
}

impl Default for EkfParams {
    fn default() -> Self {
        EkfParams {
            r: 1000.0,
            q: 0.01,
            init: EkfInit::Epnp,
            initial_position_std: 0.01,
            initial_angle_std: 0.05,
            initial_rate_std: 0.1,
        }
    }
}

/// The extended Kalman filter (stateful: one `estimate` call per camera frame).
#[derive(Debug, Clone)]
pub struct Ekf {
    /// Its tuning.
    pub params: EkfParams,
    /// The frame period T (s).
    pub period: f64,
    state: Option<(EkfState, EkfCovariance)>,
    /// The camera's motion since the last frame, for the next prediction (see
    /// [`Ekf::predict_with_motion`]).
    motion: Option<(Vector6<f64>, f64)>,
}

/// Index in the state of X, Y, Z, roll, pitch, yaw (the rates follow each).
const POSE_INDEX: [usize; 6] = [0, 2, 4, 6, 8, 10];

impl Ekf {
    /// A new, uninitialised filter for frames `period` seconds apart.
    pub fn new(params: EkfParams, period: f64) -> Self {
        Ekf {
            params,
            period,
            state: None,
            motion: None,
        }
    }

    /// The current state and covariance, once initialised.
    pub fn state(&self) -> Option<&(EkfState, EkfCovariance)> {
        self.state.as_ref()
    }

    /// The pose part of a state.
    pub fn pose_of(state: &EkfState) -> Pose {
        pose_from_vector(&PoseVector::from_fn(|i, _| state[POSE_INDEX[i]]))
    }

    /// Start from a pose with zero rates.
    pub fn initialise(&mut self, camera_from_target: &Pose) {
        let w = vector_from_pose(camera_from_target);
        let mut x = EkfState::zeros();
        let mut p = EkfCovariance::zeros();
        for (i, &idx) in POSE_INDEX.iter().enumerate() {
            x[idx] = w[i];
            let std = if i < 3 {
                self.params.initial_position_std
            } else {
                self.params.initial_angle_std
            };
            p[(idx, idx)] = std * std;
            p[(idx + 1, idx + 1)] = self.params.initial_rate_std.powi(2);
        }
        self.state = Some((x, p));
    }

    /// The transition matrix A of eq. (16).
    pub fn transition(&self) -> EkfCovariance {
        let mut a = EkfCovariance::identity();
        for &idx in &POSE_INDEX {
            a[(idx, idx + 1)] = self.period;
        }
        a
    }

    /// Prediction, eq. (18)–(19). Does nothing before initialisation.
    pub fn predict(&mut self) {
        let a = self.transition();
        let q = self.params.q;
        if let Some((x, p)) = self.state.as_mut() {
            *x = a * *x; // eq. (18)
            *p = a * *p * a.transpose() + EkfCovariance::identity() * q; // eq. (19)
        }
    }

    /// One feature's predicted pixel `(u, v)` and its two rows of the measurement
    /// Jacobian restricted to the pose states `[X, Y, Z, ø, α, φ]` (the rate columns of
    /// C are zero). `None` when the point is not in front of the camera.
    fn feature_rows(
        intrinsics: &Intrinsics,
        rotation: &Rotation3<f64>,
        axes: &[Vector3<f64>; 3],
        translation: &Vector3<f64>,
        p_o: &Point3<f64>,
    ) -> Option<([f64; 2], Vector6<f64>, Vector6<f64>)> {
        let rp = rotation * p_o.coords;
        let p_c = rp + translation;
        if !(p_c.z > 1e-9) {
            return None;
        }
        let inv_z = 1.0 / p_c.z;
        let g = [
            intrinsics.fx * p_c.x * inv_z + intrinsics.cx,
            intrinsics.fy * p_c.y * inv_z + intrinsics.cy,
        ];
        // ∂(u, v)/∂P_c
        let du = Vector3::new(intrinsics.fx * inv_z, 0.0, -intrinsics.fx * p_c.x * inv_z * inv_z);
        let dv = Vector3::new(0.0, intrinsics.fy * inv_z, -intrinsics.fy * p_c.y * inv_z * inv_z);
        let mut hu = Vector6::zeros();
        let mut hv = Vector6::zeros();
        for axis in 0..3 {
            // translation: ∂P_c/∂X = e_x, …; rotation: ∂(R·P)/∂angle = axis × (R·P)
            hu[axis] = du[axis];
            hv[axis] = dv[axis];
            let dp = axes[axis].cross(&rp);
            hu[3 + axis] = du.dot(&dp);
            hv[3 + axis] = dv.dot(&dp);
        }
        Some((g, hu, hv))
    }

    /// The rotation of a state and its three rotation axes: `R = Rz(ø)·Ry(α)·Rx(φ)`, so
    /// ∂R/∂ø, ∂R/∂α, ∂R/∂φ turn about z, `Rz(ø)·y` and `Rz(ø)·Ry(α)·x`.
    fn rotation_and_axes(state: &EkfState) -> (Rotation3<f64>, [Vector3<f64>; 3]) {
        let (roll, pitch, yaw) = (state[6], state[8], state[10]);
        let rz = rotation_from_rpy(roll, 0.0, 0.0);
        let rzy = rotation_from_rpy(roll, pitch, 0.0);
        (
            rotation_from_rpy(roll, pitch, yaw),
            [Vector3::z(), rz * Vector3::y(), rzy * Vector3::x()],
        )
    }

    /// The measurement function G (eq. 17) and its full Jacobian C (eq. 20, 2m × 12) at
    /// a state, for the given object points. `None` when a point is not in front of the
    /// camera. (The filter itself never forms C: see [`Ekf::update`].)
    pub fn measurement(
        intrinsics: &Intrinsics,
        state: &EkfState,
        object_points: &[Point3<f64>],
    ) -> Option<(DVector<f64>, DMatrix<f64>)> {
        let (r, axes) = Ekf::rotation_and_axes(state);
        let t = Vector3::new(state[0], state[2], state[4]);
        let m = object_points.len();
        let mut g = DVector::zeros(2 * m);
        let mut c = DMatrix::zeros(2 * m, 12);
        for (j, p_o) in object_points.iter().enumerate() {
            let (gj, hu, hv) = Ekf::feature_rows(intrinsics, &r, &axes, &t, p_o)?;
            g[2 * j] = gj[0];
            g[2 * j + 1] = gj[1];
            for (k, &idx) in POSE_INDEX.iter().enumerate() {
                c[(2 * j, idx)] = hu[k];
                c[(2 * j + 1, idx)] = hv[k];
            }
        }
        Some((g, c))
    }

    /// Update, eq. (20)–(23), with the measured pixels of the given object points.
    /// Returns false (state untouched) when the linearisation or the gain fails.
    ///
    /// The gain of eq. (21), `K = P·Cᵀ·(R + C·P·Cᵀ)⁻¹`, is evaluated in an equivalent
    /// small form. With `R = r·I` and `C = H·Eᵀ` (H: the 2m × 6 pose columns, E selects
    /// the pose states), the push-through identity gives
    /// `K = P·E·(I + M·P_pp)⁻¹·Hᵀ/r` with `M = HᵀH/r` (6 × 6), so eq. (22) is
    /// `w += P·E·G·b` with `G = (I + M·P_pp)⁻¹`, `b = Hᵀ(z − G(w))/r`, and eq. (23) is
    /// `P −= P·E·G·M·Eᵀ·P`. Only 6 × 6 matrices are inverted, whatever the number of
    /// points; a test checks it against the literal eq. (21)–(23).
    pub fn update(
        &mut self,
        intrinsics: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
    ) -> bool {
        let r_var = self.params.r;
        let Some((x, p)) = self.state.as_mut() else {
            return false;
        };
        // eq. (20): linearise about the prediction, accumulating HᵀH and Hᵀ·innovation
        let (rot, axes) = Ekf::rotation_and_axes(x);
        let t = Vector3::new(x[0], x[2], x[4]);
        let mut hth = Matrix6::zeros();
        let mut ht_innov = Vector6::zeros();
        for (p_o, z) in object_points.iter().zip(image_points) {
            let Some((g, hu, hv)) = Ekf::feature_rows(intrinsics, &rot, &axes, &t, p_o) else {
                return false;
            };
            hth += hu * hu.transpose() + hv * hv.transpose();
            ht_innov += hu * (z.x - g[0]) + hv * (z.y - g[1]);
        }
        let m = hth / r_var;
        let b = ht_innov / r_var;
        // P·E (12 × 6) and P_pp (6 × 6)
        let pe = SMatrix::<f64, 12, 6>::from_fn(|i, k| p[(i, POSE_INDEX[k])]);
        let ppp = Matrix6::from_fn(|i, k| pe[(POSE_INDEX[i], k)]);
        // eq. (21) in the small form: G = (I + M·P_pp)⁻¹
        let Some(gain_core) = (Matrix6::identity() + m * ppp).try_inverse() else {
            return false;
        };
        let pe_g = pe * gain_core;
        let new_x = *x + pe_g * b; // eq. (22)
        let mut new_p = *p - pe_g * m * pe.transpose(); // eq. (23)
        new_p = (new_p + new_p.transpose()) * 0.5;
        if !new_x.iter().all(|v| v.is_finite()) || !new_p.iter().all(|v| v.is_finite()) {
            return false;
        }
        *x = new_x;
        *p = new_p;
        true
    }

    fn initial_estimate(
        &self,
        intrinsics: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
    ) -> Result<PoseEstimate, EstimateError> {
        match self.params.init {
            EkfInit::Epnp => Epnp::new().estimate(intrinsics, object_points, image_points),
            EkfInit::Posit => Posit::new(PositParams::default()).estimate(intrinsics, object_points, image_points),
        }
    }
}

impl PoseEstimator for Ekf {
    fn name(&self) -> &'static str {
        "ekf"
    }

    fn estimate(
        &mut self,
        intrinsics: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
    ) -> Result<PoseEstimate, EstimateError> {
        if self.state.is_none() {
            return self.start(intrinsics, object_points, image_points);
        }
        check_input("ekf", 0, intrinsics, object_points, image_points)?;
        match self.motion.take() {
            Some((twist, dt)) => self.predict_with_motion(&twist, dt),
            None => self.predict(),
        }
        if object_points.is_empty() {
            // prediction only: no measurement, so no reprojection error
            let pose = self
                .state
                .as_ref()
                .map(|(x, _)| Ekf::pose_of(x))
                .ok_or(EstimateError::NotInitialised { method: "ekf" })?;
            return Ok(PoseEstimate {
                camera_from_target: pose,
                reprojection_rms_px: None,
                iterations: 0,
                alternative: None,
            });
        }
        let predicted = self.state;
        if !self.update(intrinsics, object_points, image_points) {
            // diverged or degenerate: start again from a fresh estimate
            self.state = None;
            return self.start(intrinsics, object_points, image_points);
        }
        let pose = self
            .state
            .as_ref()
            .map(|(x, _)| Ekf::pose_of(x))
            .ok_or(EstimateError::NotInitialised { method: "ekf" })?;
        let result = finish(intrinsics, pose, object_points, image_points, 1);
        if result.is_err() {
            // the update is refused (e.g. it puts points behind the camera): keep the
            // prediction, as for a measurement that fails a gate
            self.state = predicted;
        }
        result
    }

    fn reset(&mut self) {
        self.state = None;
        self.motion = None;
    }

    fn camera_motion(&mut self, camera_twist: &Vector6<f64>, dt: f64) {
        // only an initialised filter predicts; a motion before the first frame is moot
        self.motion = (self.state.is_some() && camera_twist.iter().all(|x| x.is_finite()) && dt.is_finite())
            .then_some((*camera_twist, dt));
    }
}

impl Ekf {
    /// Initialise from the initialising estimator; its errors name `ekf`.
    fn start(
        &mut self,
        intrinsics: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
    ) -> Result<PoseEstimate, EstimateError> {
        let first = self
            .initial_estimate(intrinsics, object_points, image_points)
            .map_err(|e| renamed(e, "ekf"))?;
        self.initialise(&first.camera_from_target);
        Ok(PoseEstimate { iterations: 0, ..first })
    }
}

/// The prediction with a control input: the camera's own motion.
///
/// The paper's EKF (eq. 16) predicts with a constant-velocity model: the rates in the
/// state must learn the camera's motion from the images, so in a servo loop, where the
/// camera's motion changes every frame, the prediction lags. The loop knows the motion it
/// commanded. Given the camera's twist `[v; ω]` (its own frame) over `dt`, the camera
/// moves by `D = exp(dt·[v; ω])` (`camera_k_from_camera_k+1`, [`pose_from_twist`]) and a
/// static target is seen at `D⁻¹·camera_from_target`: the prediction is
/// `pose_{k+1} = g(pose_k) + T·rates`, `rates_{k+1} = rates_k`, the rates now standing for
/// what the input does not explain (a moving target, a twist not executed). Its Jacobian
/// `F` is `A` with the pose block replaced by `∂g/∂pose`: `R_Dᵀ` on the translation and
/// `E(a')⁻¹·R_Dᵀ·E(a)` on the angles, `E(a)` mapping the rates of the eq. (1) angles to
/// the angular velocity (columns `z`, `Rz(ø)·y`, `Rz(ø)·Ry(α)·x`). Covariance as eq. (19).
impl Ekf {
    /// Prediction with the camera's motion as the control input (see above). Does
    /// nothing before initialisation.
    pub fn predict_with_motion(&mut self, camera_twist: &Vector6<f64>, dt: f64) {
        let mut f = self.transition();
        let (q, period) = (self.params.q, self.period);
        let Some((x, p)) = self.state.as_mut() else {
            return;
        };
        let (next, g) = Ekf::moved_pose(x, camera_twist, dt);
        for i in 0..6 {
            for j in 0..6 {
                f[(POSE_INDEX[i], POSE_INDEX[j])] = g[(i, j)];
            }
        }
        for (i, &idx) in POSE_INDEX.iter().enumerate() {
            x[idx] = next[i] + period * x[idx + 1];
        }
        *p = f * *p * f.transpose() + EkfCovariance::identity() * q;
    }

    /// `g(pose)`: the state's pose as the moved camera sees it (angles kept continuous
    /// with the state's), and `∂g/∂pose` (6 × 6).
    fn moved_pose(x: &EkfState, camera_twist: &Vector6<f64>, dt: f64) -> (PoseVector, Matrix6<f64>) {
        let v = Vector3::new(camera_twist[0], camera_twist[1], camera_twist[2]) * dt;
        let w = Vector3::new(camera_twist[3], camera_twist[4], camera_twist[5]) * dt;
        let next_from_camera = pose_from_twist(&v, &w).inverse();
        let w0 = PoseVector::from_fn(|i, _| x[POSE_INDEX[i]]);
        let mut w1 = vector_from_pose(&(next_from_camera * pose_from_vector(&w0)));
        for i in 3..6 {
            w1[i] = w0[i] + wrap_angle(w1[i] - w0[i]);
        }
        let r_t = next_from_camera.rotation.to_rotation_matrix();
        let mut g = Matrix6::zeros();
        g.fixed_view_mut::<3, 3>(0, 0).copy_from(r_t.matrix());
        let angles = Ekf::angle_axes(w1[3], w1[4])
            .try_inverse()
            .map(|inv| inv * r_t.matrix() * Ekf::angle_axes(w0[3], w0[4]))
            .unwrap_or_else(Matrix3::identity);
        g.fixed_view_mut::<3, 3>(3, 3).copy_from(&angles);
        (w1, g)
    }

    /// `E(ø, α)`: angular velocity from the rates of (roll, pitch, yaw), eq. (1).
    fn angle_axes(roll: f64, pitch: f64) -> Matrix3<f64> {
        let rz = rotation_from_rpy(roll, 0.0, 0.0);
        let rzy = rotation_from_rpy(roll, pitch, 0.0);
        Matrix3::from_columns(&[Vector3::z(), rz * Vector3::y(), rzy * Vector3::x()])
    }
}

#[cfg(test)]
mod control_input_tests {
    use super::*;
    use crate::camera::Camera;
    use crate::target::Target;

    fn twist() -> Vector6<f64> {
        Vector6::new(0.05, -0.03, 0.08, 0.4, -0.3, 0.9)
    }

    /// A static target and a camera moving with a constant twist: the prediction with the
    /// motion is exact (zero rates), the constant-velocity one is not.
    #[test]
    fn prediction_with_the_camera_motion_is_exact() {
        let start = pose_from_vector(&PoseVector::new(0.03, -0.02, 0.5, 0.3, -0.2, 0.1));
        let dt = 0.04;
        let d = pose_from_twist(&(twist().fixed_rows::<3>(0) * dt), &(twist().fixed_rows::<3>(3) * dt));
        let truth = d.inverse() * start;
        let mut with = Ekf::new(EkfParams::default(), dt);
        with.initialise(&start);
        with.predict_with_motion(&twist(), dt);
        let got = Ekf::pose_of(&with.state().unwrap().0);
        let (t, r) = crate::geometry::pose_distance(&got, &truth);
        assert!(t < 1e-12 && r < 1e-12, "{t} {r}");
        let mut cv = Ekf::new(EkfParams::default(), dt);
        cv.initialise(&start);
        cv.predict();
        let (t, r) = crate::geometry::pose_distance(&Ekf::pose_of(&cv.state().unwrap().0), &truth);
        assert!(t > 1e-3 && r > 1e-2, "the constant-velocity prediction lags: {t} {r}");
    }

    /// ∂g/∂pose against central finite differences of g.
    #[test]
    fn motion_jacobian_matches_finite_differences() {
        let mut x = EkfState::zeros();
        for (i, v) in [0.03, -0.02, 0.5, 0.3, -0.2, 0.1].iter().enumerate() {
            x[POSE_INDEX[i]] = *v;
        }
        let (_, g) = Ekf::moved_pose(&x, &twist(), 0.04);
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for j in 0..6 {
            let (mut xp, mut xm) = (x, x);
            xp[POSE_INDEX[j]] += h;
            xm[POSE_INDEX[j]] -= h;
            let col = (Ekf::moved_pose(&xp, &twist(), 0.04).0 - Ekf::moved_pose(&xm, &twist(), 0.04).0) / (2.0 * h);
            worst = worst.max((col - g.column(j)).amax());
        }
        // measured 2.3e-10 (central differences, h = 1e-6); 1e-8 leaves a margin of 40
        assert!(worst < 1e-8, "{worst:e}");
    }

    /// Through the trait: the motion is used once, by the next frame's prediction, and a
    /// filter told the motion tracks a turning camera better than one that is not.
    #[test]
    fn the_trait_hands_the_motion_to_the_next_prediction() {
        let k = Camera::default().intrinsics();
        let cube = Target::cube(0.1).points3();
        let dt = 0.04;
        let mut pose = pose_from_vector(&PoseVector::new(0.03, -0.02, 0.5, 0.3, -0.2, 0.1));
        let (mut with, mut without) = (Ekf::new(EkfParams::default(), dt), Ekf::new(EkfParams::default(), dt));
        let (mut e_with, mut e_without) = (0.0f64, 0.0f64);
        for frame in 0..50 {
            // the camera turns one way then the other: a changing motion
            let tw = twist() * if (frame / 10) % 2 == 0 { 1.0 } else { -1.0 };
            let pixels: Vec<Point2<f64>> = cube.iter().map(|p| k.project(&(pose * p))).collect();
            let a = with.estimate(&k, &cube, &pixels).unwrap();
            let b = without.estimate(&k, &cube, &pixels).unwrap();
            if frame > 5 {
                e_with = e_with.max(crate::geometry::pose_distance(&a.camera_from_target, &pose).1);
                e_without = e_without.max(crate::geometry::pose_distance(&b.camera_from_target, &pose).1);
            }
            with.camera_motion(&tw, dt);
            pose = pose_from_twist(&(tw.fixed_rows::<3>(0) * dt), &(tw.fixed_rows::<3>(3) * dt)).inverse() * pose;
        }
        // noise-free images and the exact motion: the filter told it is exact (measured
        // 1e-15 rad); the constant-velocity one lags by 0.037 rad
        assert!(
            e_with < 1e-9 && e_without > 0.01,
            "with the motion {e_with} rad, without {e_without} rad"
        );
        // used once, by the next frame
        assert!(with.motion.is_some());
        let pixels: Vec<Point2<f64>> = cube.iter().map(|p| k.project(&(pose * p))).collect();
        with.estimate(&k, &cube, &pixels).unwrap();
        assert!(with.motion.is_none());
        with.reset();
        with.camera_motion(&twist(), dt);
        assert!(with.motion.is_none(), "no motion is kept before initialisation");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::geometry::{pose_distance, pose_from_vector, PoseVector};
    use crate::target::Target;

    /// The analytic Jacobian C of eq. (20) against central finite differences, with
    /// fx ≠ fy and an off-centre principal point so that a row built with the other
    /// axis's focal length or principal point differs from the differences (with
    /// `Camera::default()`, fx = fy and an fx/fy mix-up in a row is invisible).
    #[test]
    fn jacobian_matches_finite_differences() {
        let k = Intrinsics {
            fx: 830.0,
            fy: 610.0,
            cx: 371.5,
            cy: 198.25,
        };
        let object = Target::cube(0.1).points3();
        for trial in 0..50 {
            let s = trial as f64;
            let mut x = EkfState::zeros();
            x[0] = 0.1 * (s * 0.7).sin();
            x[2] = -0.08 * (s * 1.3).cos();
            x[4] = 0.5 + 0.2 * (s * 0.4).sin();
            x[6] = (s * 0.9).sin() * 3.0;
            x[8] = (s * 0.5).cos() * 1.2;
            x[10] = (s * 1.7).sin() * 3.0;
            for i in [1, 3, 5, 7, 9, 11] {
                x[i] = 0.3 * (s + i as f64).sin();
            }
            let (_, c) = Ekf::measurement(&k, &x, &object).unwrap();
            let h = 1e-6;
            for col in 0..12 {
                let mut xp = x;
                let mut xm = x;
                xp[col] += h;
                xm[col] -= h;
                let (gp, _) = Ekf::measurement(&k, &xp, &object).unwrap();
                let (gm, _) = Ekf::measurement(&k, &xm, &object).unwrap();
                let fd = (gp - gm) / (2.0 * h);
                for row in 0..c.nrows() {
                    let scale = 1.0 + c[(row, col)].abs();
                    assert!(
                        (fd[row] - c[(row, col)]).abs() < 1e-4 * scale,
                        "trial {trial} C[{row},{col}] = {} vs fd {}",
                        c[(row, col)],
                        fd[row]
                    );
                }
                if col % 2 == 1 {
                    // rates do not enter the measurement
                    assert!(c.column(col).iter().all(|v| *v == 0.0));
                }
            }
        }
    }

    /// The small-form update equals the literal eq. (21)–(23) with the full C.
    #[test]
    fn update_matches_the_literal_equations() {
        let k = Camera::default().intrinsics();
        let object = Target::cube(0.1).points3();
        let truth = pose_from_vector(&PoseVector::new(0.03, -0.02, 0.55, 0.4, -0.3, 0.2));
        let image: Vec<Point2<f64>> = object
            .iter()
            .map(|p| {
                let px = k.project(&(truth * p));
                Point2::new(px.x + 0.7, px.y - 0.4)
            })
            .collect();
        let mut ekf = Ekf::new(EkfParams::default(), 0.04);
        ekf.initialise(&pose_from_vector(&PoseVector::new(
            0.035, -0.015, 0.57, 0.38, -0.31, 0.22,
        )));
        ekf.predict();
        let (x0, p0) = *ekf.state().unwrap();
        assert!(ekf.update(&k, &object, &image));
        let (x1, p1) = *ekf.state().unwrap();
        // literal: K = P·Cᵀ·(R + C·P·Cᵀ)⁻¹, w += K(z − G), P −= K·C·P
        let (g, c) = Ekf::measurement(&k, &x0, &object).unwrap();
        let p = DMatrix::from_column_slice(12, 12, p0.as_slice());
        let s = &c * &p * c.transpose() + DMatrix::identity(16, 16) * ekf.params.r;
        let gain = &p * c.transpose() * s.try_inverse().unwrap();
        let z = DVector::from_iterator(16, image.iter().flat_map(|q| [q.x, q.y]));
        let x_lit = DVector::from_column_slice(x0.as_slice()) + &gain * (z - g);
        let p_lit = &p - &gain * &c * &p;
        for i in 0..12 {
            assert!((x_lit[i] - x1[i]).abs() < 1e-9 * (1.0 + x1[i].abs()), "x[{i}]");
            for j in 0..12 {
                assert!(
                    (p_lit[(i, j)] - p1[(i, j)]).abs() < 1e-9 * (1.0 + p1[(i, j)].abs()),
                    "P[{i},{j}]"
                );
            }
        }
    }

    #[test]
    fn transition_is_constant_velocity() {
        let ekf = Ekf::new(EkfParams::default(), 0.04);
        let a = ekf.transition();
        let mut x = EkfState::zeros();
        x[0] = 1.0;
        x[1] = 2.0;
        let y = a * x;
        assert!((y[0] - 1.08).abs() < 1e-15 && y[1] == 2.0);
    }

    #[test]
    fn degenerate_first_frame_is_an_error_and_state_stays_empty() {
        let k = Camera::default().intrinsics();
        let mut ekf = Ekf::new(EkfParams::default(), 0.04);
        let object = Target::cube(0.1).points3();
        let img = vec![Point2::new(1.0, 2.0); 3];
        assert!(ekf.estimate(&k, &object[..3], &img).is_err());
        assert!(ekf.state().is_none());
    }

    /// The initialiser's errors on the first frame name the EKF, whichever initialiser.
    #[test]
    fn first_frame_errors_name_the_ekf() {
        let k = Camera::default().intrinsics();
        let cube = Target::cube(0.1).points3();
        let img = vec![Point2::new(1.0, 2.0); 3];
        for init in [EkfInit::Epnp, EkfInit::Posit] {
            let mut ekf = Ekf::new(
                EkfParams {
                    init,
                    ..EkfParams::default()
                },
                0.04,
            );
            let err = ekf.estimate(&k, &cube[..3], &img).unwrap_err();
            assert_eq!(
                err,
                EstimateError::InsufficientCorrespondences {
                    method: "ekf",
                    required: 4,
                    actual: 3
                },
                "{init:?}"
            );
            assert!(err.to_string().starts_with("ekf needs"), "{err}");
        }
        // POSIT refuses a coplanar first frame: the error names the EKF too
        let face = &cube[..4];
        let truth = pose_from_vector(&PoseVector::new(0.0, 0.0, 0.5, 0.1, 0.2, 0.3));
        let image: Vec<Point2<f64>> = face.iter().map(|p| k.project(&(truth * p))).collect();
        let mut ekf = Ekf::new(
            EkfParams {
                init: EkfInit::Posit,
                ..EkfParams::default()
            },
            0.04,
        );
        assert_eq!(
            ekf.estimate(&k, face, &image),
            Err(EstimateError::CoplanarPoints { method: "ekf" })
        );
    }

    /// A frame without any visible point only predicts: the estimate is the prediction
    /// and has no reprojection error (not 0.0, which the metrics would average in).
    #[test]
    fn prediction_only_frames_have_no_reprojection_error() {
        let k = Camera::default().intrinsics();
        let cube = Target::cube(0.1).points3();
        let truth = pose_from_vector(&PoseVector::new(0.01, 0.02, 0.6, 0.1, 0.2, 0.3));
        let image: Vec<Point2<f64>> = cube.iter().map(|p| k.project(&(truth * p))).collect();
        let mut ekf = Ekf::new(EkfParams::default(), 0.04);
        let first = ekf.estimate(&k, &cube, &image).unwrap();
        assert!(first.reprojection_rms_px.is_some());
        let mut predicted = ekf.clone();
        predicted.predict();
        let blind = ekf.estimate(&k, &[], &[]).unwrap();
        assert_eq!(blind.reprojection_rms_px, None);
        assert_eq!(blind.iterations, 0);
        assert_eq!(ekf.state(), predicted.state());
        assert_eq!(blind.camera_from_target, Ekf::pose_of(&predicted.state().unwrap().0));
        let seen = ekf.estimate(&k, &cube, &image).unwrap();
        assert!(seen.reprojection_rms_px.is_some_and(|r| r.is_finite()));
    }

    /// An update whose pose puts a point behind the camera is an error, and the filter
    /// keeps its prediction instead of the refused update.
    #[test]
    fn a_refused_update_keeps_the_prediction() {
        let k = Camera::default().intrinsics();
        // the cube 0.5 m ahead and one more point 3 mm in front of the camera
        let start = pose_from_vector(&PoseVector::new(0.0, 0.0, 0.5, 0.0, 0.0, 0.0));
        let mut object = Target::cube(0.1).points3();
        object.push(Point3::new(0.02, 0.0, -0.497));
        // the cube seen where it is, the extra point as if it were at 1 mm: the update
        // linearises 1/z at 3 mm and overshoots through the camera plane
        let mut image: Vec<Point2<f64>> = object[..8].iter().map(|p| k.project(&(start * p))).collect();
        image.push(Point2::new(k.fx * 0.02 / 0.001 + k.cx, k.cy));
        let mut ekf = Ekf::new(
            EkfParams {
                r: 1e-6,
                ..EkfParams::default()
            },
            0.04,
        );
        ekf.initialise(&start);
        let mut predicted = ekf.clone();
        predicted.predict();
        let mut updated = predicted.clone();
        assert!(updated.update(&k, &object, &image), "the update itself succeeds");
        let (x, _) = updated.state().unwrap();
        assert!(
            (Ekf::pose_of(x) * object[8]).z < 0.0,
            "and puts the point behind the camera"
        );
        assert_eq!(ekf.estimate(&k, &object, &image), Err(EstimateError::BehindCamera));
        assert_eq!(ekf.state(), predicted.state(), "the prediction is kept");
    }

    /// A filter that has tracked a moving cube for a while (non-zero rates, a shrunk
    /// covariance), a cube seen somewhere else, and the EPnP estimate of that frame.
    fn tracked_filter_and_a_new_frame() -> (Ekf, Intrinsics, Vec<Point3<f64>>, Vec<Point2<f64>>, Pose) {
        let k = Camera::default().intrinsics();
        let cube = Target::cube(0.1).points3();
        let mut ekf = Ekf::new(EkfParams::default(), 0.04);
        for step in 0..30 {
            let t = step as f64 * 0.04;
            let truth = pose_from_vector(&PoseVector::new(
                0.05 * t,
                -0.02 * t,
                0.6 + 0.1 * t,
                0.2 * t,
                0.1,
                -0.3 * t,
            ));
            let image: Vec<Point2<f64>> = cube.iter().map(|p| k.project(&(truth * p))).collect();
            ekf.estimate(&k, &cube, &image).unwrap();
        }
        let (x, _) = ekf.state().unwrap();
        assert!(
            [1, 3, 5, 7, 11].iter().all(|&i| x[i].abs() > 1e-3),
            "the filter has rates: {x}"
        );
        let elsewhere = pose_from_vector(&PoseVector::new(-0.04, 0.03, 0.45, -0.5, 0.3, 0.8));
        let image: Vec<Point2<f64>> = cube.iter().map(|p| k.project(&(elsewhere * p))).collect();
        let epnp = Epnp::new().estimate(&k, &cube, &image).unwrap().camera_from_target;
        (ekf, k, cube, image, epnp)
    }

    /// The state a fresh filter starts in from `pose`: the pose, zero rates, the
    /// initial covariance.
    fn fresh_state(pose: &Pose) -> (EkfState, EkfCovariance) {
        let mut fresh = Ekf::new(EkfParams::default(), 0.04);
        fresh.initialise(pose);
        *fresh.state().unwrap()
    }

    /// Re-initialisation, both ways in: after `reset`, and when the prediction puts a
    /// feature behind the camera (the update cannot linearise there). Either way the
    /// filter restarts from the measurement: the estimate is the initialising
    /// estimator's (EPnP) on that frame, with 0 iterations, and the state is a fresh
    /// filter's from it (that pose, zero rates, the initial covariance) — not a filtered
    /// step from the old state, which the same frame gives without the re-initialisation.
    #[test]
    fn re_initialisation_restarts_from_the_measurement() {
        let (tracked, k, cube, image, epnp) = tracked_filter_and_a_new_frame();
        // without re-initialisation the same frame is a filter step: not EPnP's pose
        let mut carried_on = tracked.clone();
        let step = carried_on.estimate(&k, &cube, &image).unwrap();
        assert_eq!(step.iterations, 1);
        assert!(pose_distance(&step.camera_from_target, &epnp).0 > 1e-3);
        // reset
        let mut reset = tracked.clone();
        reset.camera_motion(&Vector6::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.2), 0.04);
        reset.reset();
        assert!(reset.state().is_none());
        let e = reset.estimate(&k, &cube, &image).unwrap();
        assert_eq!((e.camera_from_target, e.iterations), (epnp, 0));
        assert_eq!(reset.state(), Some(&fresh_state(&epnp)));
        // a motion told before the reset is forgotten: the next frame predicts from rest
        let mut from_rest = Ekf::new(EkfParams::default(), 0.04);
        from_rest.initialise(&epnp);
        assert_eq!(
            reset.estimate(&k, &cube, &image).unwrap(),
            from_rest.estimate(&k, &cube, &image).unwrap()
        );
        // the prediction behind the camera: the tracked filter's state moved to z < 0
        let mut diverged = tracked.clone();
        let behind = pose_from_vector(&PoseVector::new(0.0, 0.0, -0.5, 0.0, 0.0, 0.0));
        diverged.initialise(&behind);
        let e = diverged.estimate(&k, &cube, &image).unwrap();
        assert_eq!((e.camera_from_target, e.iterations), (epnp, 0));
        assert_eq!(diverged.state(), Some(&fresh_state(&epnp)));
        // and if the fresh estimate fails too, that is the error, and the state is empty
        let mut lost = tracked;
        lost.initialise(&behind);
        let line: Vec<Point3<f64>> = (0..6).map(|i| Point3::new(0.02 * i as f64, 0.0, 0.0)).collect();
        let line_image: Vec<Point2<f64>> = line.iter().map(|p| k.project(&(epnp * p))).collect();
        assert_eq!(
            lost.estimate(&k, &line, &line_image),
            Err(EstimateError::Degenerate {
                what: "the object points are collinear"
            })
        );
        assert!(lost.state().is_none());
    }
}
