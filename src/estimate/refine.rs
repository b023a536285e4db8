//! One refinement for every estimator: Levenberg–Marquardt on the reprojection error.
//!
//! K. Levenberg, "A method for the solution of certain non-linear problems in least
//! squares", Q. Appl. Math. 2(2), 1944; D. W. Marquardt, "An algorithm for least-squares
//! estimation of nonlinear parameters", J. SIAM 11(2), 1963; the damping update and the
//! gain ratio of K. Madsen, H. B. Nielsen & O. Tingleff, *Methods for Non-Linear Least
//! Squares Problems* (2nd ed., 2004), algorithm 3.16.
//!
//! It minimises the sum of squared reprojection errors in pixels,
//! `F = Σ_i |π(R·p_i + t) − m_i|²`, over the full 6-DOF pose, from any estimator's pose.
//! The perturbation is `R ← exp([ω]×)·R`, `t ← exp([ω]×)·t + v`, so that to first order
//! every camera-frame point moves by `v + ω × p_c`; the Jacobian of the pinhole
//! projection in those 6 parameters is analytic ([`normal_equations`]). Each step solves
//! `(JᵀJ + μ·diag(JᵀJ))·h = −Jᵀr` (Marquardt's scaling, so metres and radians need no
//! common unit); a step is taken only when it lowers `F`, so the refined pose never
//! reprojects worse than its start; `μ` shrinks after good steps and grows after refused
//! ones. It stops when a step turns by less than [`LmParams::tolerance`] rad and moves by
//! less than that fraction of the target's distance, or after
//! [`LmParams::max_iterations`] steps (the pose is then the best found so far).
//!
//! Used as `"refine": "lm"` in an estimator's parameters, `--refine lm` on the command
//! line, inside RANSAC on its inliers, and by the `epnp-gn` method (EPnP + this).
//! [`PoseEstimate::iterations`] of a refined estimate adds the accepted steps to the
//! method's own iterations.

#![allow(clippy::needless_range_loop)]

use super::linalg::solve_spd;
use super::{finish, renamed, AlternativePose, EstimateError, PoseEstimate, PoseEstimator};
use crate::camera::Intrinsics;
use crate::geometry::Pose;
use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Whether (and how) an estimator's pose is refined afterwards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Refine {
    /// No refinement (default).
    #[default]
    None,
    /// Levenberg–Marquardt on the reprojection error ([`refine`]).
    Lm,
}

impl std::str::FromStr for Refine {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "none" => Ok(Refine::None),
            "lm" => Ok(Refine::Lm),
            _ => Err(format!("unknown refinement `{s}`, expected lm or none")),
        }
    }
}

/// The refinement's parameters (`estimator_params.lm` in a scenario).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LmParams {
    /// Steps at most.
    pub max_iterations: usize,
    /// Converged when a step turns by less than this (rad) and moves by less than this
    /// fraction of the target's distance.
    pub tolerance: f64,
}

impl Default for LmParams {
    fn default() -> Self {
        LmParams {
            max_iterations: 20,
            tolerance: 1e-8,
        }
    }
}

/// The outcome of [`refine`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refinement {
    /// The refined pose (the start when no step lowered the error).
    pub pose: Pose,
    /// Sum of squared reprojection errors at `pose` (pixels²).
    pub cost: f64,
    /// Steps taken (each lowered the error).
    pub iterations: usize,
    /// True when the last step was below the tolerance (false: stopped at the limit, or
    /// no step could lower the error further).
    pub converged: bool,
}

/// The sum of squared reprojection errors `F` (pixels²) at a pose, its Gauss–Newton
/// matrix `JᵀJ` and its half gradient `Jᵀr` for the perturbation `p_c ← p_c + v + ω × p_c`
/// (parameters ordered `v, ω`). `None` when a point is not in front of the camera.
pub fn normal_equations(
    k: &Intrinsics,
    pose: &Pose,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
) -> Option<(f64, [[f64; 6]; 6], [f64; 6])> {
    let r = pose.rotation.to_rotation_matrix();
    let t = pose.translation.vector;
    let (fx, fy) = (k.fx, k.fy);
    let mut cost = 0.0;
    let mut jtj = [[0.0; 6]; 6];
    let mut jtr = [0.0; 6];
    for (p, m) in object_points.iter().zip(image_points) {
        let pc = r * p.coords + t;
        if !(pc.z > 0.0) {
            return None;
        }
        let iz = 1.0 / pc.z;
        let (x, y) = (pc.x * iz, pc.y * iz);
        let ru = fx * x + k.cx - m.x;
        let rv = fy * y + k.cy - m.y;
        cost += ru * ru + rv * rv;
        // d(u, v)/d(v, ω): ∂u/∂p_c = (fx/z, 0, −fx·x/z), and ∂p_c/∂ω = −[p_c]×
        let ju = [fx * iz, 0.0, -fx * x * iz, -fx * x * y, fx * (1.0 + x * x), -fx * y];
        let jv = [0.0, fy * iz, -fy * y * iz, -fy * (1.0 + y * y), fy * x * y, fy * x];
        for a in 0..6 {
            for b in 0..6 {
                jtj[a][b] += ju[a] * ju[b] + jv[a] * jv[b];
            }
            jtr[a] += ju[a] * ru + jv[a] * rv;
        }
    }
    Some((cost, jtj, jtr))
}

/// The pose moved by the parameters `[v, ω]` (see the module documentation).
pub fn perturb(pose: &Pose, delta: &[f64; 6]) -> Pose {
    let v = Vector3::new(delta[0], delta[1], delta[2]);
    let w = Vector3::new(delta[3], delta[4], delta[5]);
    Isometry3::from_parts(Translation3::from(v), UnitQuaternion::from_scaled_axis(w)) * pose
}

/// Levenberg–Marquardt from `pose` on the given correspondences.
pub fn refine(
    k: &Intrinsics,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
    pose: Pose,
    params: &LmParams,
) -> Refinement {
    let mut result = Refinement {
        pose,
        cost: f64::INFINITY,
        iterations: 0,
        converged: false,
    };
    let Some((mut cost, mut jtj, mut jtr)) = normal_equations(k, &pose, object_points, image_points) else {
        return result;
    };
    result.cost = cost;
    // μ relative to the diagonal (Marquardt's scaling): small, as the start is good
    let mut mu = 1e-6;
    let mut nu = 2.0;
    let mut steps = 0;
    while steps < params.max_iterations {
        steps += 1;
        let scale = (0..6).fold(0.0f64, |m, i| m.max(jtj[i][i]));
        let mut damped = jtj;
        for i in 0..6 {
            damped[i][i] += mu * jtj[i][i].max(1e-12 * scale);
        }
        let Some(h) = solve_spd(damped, jtr.map(|g| -g)) else {
            // singular even with damping: more damping, or give up
            mu *= nu;
            nu *= 2.0;
            if !mu.is_finite() || mu > 1e12 {
                break;
            }
            continue;
        };
        let candidate = perturb(&result.pose, &h);
        // the decrease of F the linear model predicts: |r|² − |r + Jh|² = −2hᵀJᵀr − hᵀJᵀJh
        let mut predicted = 0.0;
        for a in 0..6 {
            let mut jh = 0.0;
            for b in 0..6 {
                jh += jtj[a][b] * h[b];
            }
            predicted -= 2.0 * h[a] * jtr[a] + h[a] * jh;
        }
        match normal_equations(k, &candidate, object_points, image_points) {
            Some(sys) if sys.0 < cost && predicted > 0.0 => {
                let rho = (cost - sys.0) / predicted;
                mu *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                nu = 2.0;
                result.pose = candidate;
                (cost, jtj, jtr) = sys;
                result.cost = cost;
                result.iterations += 1;
                let turn = (h[3] * h[3] + h[4] * h[4] + h[5] * h[5]).sqrt();
                let shift = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
                if turn <= params.tolerance && shift <= params.tolerance * result.pose.translation.vector.norm() {
                    result.converged = true;
                    break;
                }
            }
            Some(sys) if sys.0 == cost => {
                // no change at all: at the optimum to rounding
                result.converged = true;
                break;
            }
            _ => {
                mu *= nu;
                nu *= 2.0;
                if !mu.is_finite() || mu > 1e12 {
                    // no step lowers the error: the start is a (local) minimum to rounding
                    result.converged = true;
                    break;
                }
            }
        }
    }
    result
}

/// An estimator followed by the Levenberg–Marquardt refinement of its pose (and of its
/// alternative pose, if it has one; the two are ranked again afterwards).
pub struct Refined {
    inner: Box<dyn PoseEstimator>,
    name: &'static str,
    params: LmParams,
}

impl Refined {
    /// `inner` refined; the result and its errors carry `name`.
    pub fn new(inner: Box<dyn PoseEstimator>, name: &'static str, params: LmParams) -> Self {
        Refined { inner, name, params }
    }
}

impl PoseEstimator for Refined {
    fn name(&self) -> &'static str {
        self.name
    }

    fn estimate(
        &mut self,
        intrinsics: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
    ) -> Result<PoseEstimate, EstimateError> {
        let first = self
            .inner
            .estimate(intrinsics, object_points, image_points)
            .map_err(|e| renamed(e, self.name))?;
        let best = refine(
            intrinsics,
            object_points,
            image_points,
            first.camera_from_target,
            &self.params,
        );
        let mut estimate = finish(
            intrinsics,
            best.pose,
            object_points,
            image_points,
            first.iterations + best.iterations,
        )?;
        if let Some(alternative) = first.alternative {
            let other = refine(
                intrinsics,
                object_points,
                image_points,
                alternative.camera_from_target,
                &self.params,
            );
            if let Ok(alt) = finish(intrinsics, other.pose, object_points, image_points, 0) {
                let rms = |e: &PoseEstimate| e.reprojection_rms_px.unwrap_or(f64::INFINITY);
                let mut other = AlternativePose {
                    camera_from_target: alt.camera_from_target,
                    reprojection_rms_px: rms(&alt),
                };
                if rms(&alt) < rms(&estimate) {
                    // the refinement swapped the ranking
                    std::mem::swap(&mut other.camera_from_target, &mut estimate.camera_from_target);
                    other.reprojection_rms_px = rms(&estimate);
                    estimate.reprojection_rms_px = alt.reprojection_rms_px;
                }
                estimate.alternative = Some(other);
            }
        }
        Ok(estimate)
    }

    fn inliers(&self) -> Option<&[bool]> {
        self.inner.inliers()
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    fn camera_motion(&mut self, camera_twist: &nalgebra::Vector6<f64>, dt: f64) {
        self.inner.camera_motion(camera_twist, dt);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, PixelNoise};
    use crate::estimate::{make_estimator, Epnp, EstimatorParams, Method};
    use crate::geometry::{pose_distance, pose_from_vector, PoseVector};
    use crate::target::Target;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    fn cost(k: &Intrinsics, pose: &Pose, object: &[Point3<f64>], image: &[Point2<f64>]) -> f64 {
        crate::estimate::squared_reprojection(k, pose, object, image).unwrap_or(f64::INFINITY)
    }

    /// Central finite differences of F along the 6 parameters (independent of the
    /// analytic Jacobian).
    fn numeric_gradient(k: &Intrinsics, pose: &Pose, object: &[Point3<f64>], image: &[Point2<f64>]) -> [f64; 6] {
        let h = 1e-7;
        std::array::from_fn(|i| {
            let mut d = [0.0; 6];
            d[i] = h;
            let plus = cost(k, &perturb(pose, &d), object, image);
            d[i] = -h;
            let minus = cost(k, &perturb(pose, &d), object, image);
            (plus - minus) / (2.0 * h)
        })
    }

    fn norm(v: &[f64; 6]) -> f64 {
        v.iter().map(|x| x * x).sum::<f64>().sqrt()
    }

    /// Nelder–Mead on F over the 6 parameters about `start`, to a tiny simplex: a
    /// brute-force minimiser that uses no derivative at all.
    fn nelder_mead(f: impl Fn(&[f64; 6]) -> f64, scale: f64) -> f64 {
        let mut simplex: Vec<([f64; 6], f64)> = (0..7)
            .map(|i| {
                let mut x = [0.0; 6];
                if i > 0 {
                    x[i - 1] = scale;
                }
                (x, f(&x))
            })
            .collect();
        for _ in 0..20_000 {
            simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
            let (best, worst) = (simplex[0].1, simplex[6].1);
            if worst - best <= 1e-15 * best.abs() + 1e-300 {
                break;
            }
            let centroid: [f64; 6] = std::array::from_fn(|j| simplex[..6].iter().map(|(x, _)| x[j]).sum::<f64>() / 6.0);
            let along =
                |t: f64| -> [f64; 6] { std::array::from_fn(|j| centroid[j] + t * (simplex[6].0[j] - centroid[j])) };
            let reflected = along(-1.0);
            let fr = f(&reflected);
            if fr < simplex[0].1 {
                let expanded = along(-2.0);
                let fe = f(&expanded);
                simplex[6] = if fe < fr { (expanded, fe) } else { (reflected, fr) };
            } else if fr < simplex[5].1 {
                simplex[6] = (reflected, fr);
            } else {
                let contracted = if fr < worst { along(-0.5) } else { along(0.5) };
                let fc = f(&contracted);
                if fc < worst.min(fr) {
                    simplex[6] = (contracted, fc);
                } else {
                    // shrink towards the best
                    let x0 = simplex[0].0;
                    for v in simplex.iter_mut().skip(1) {
                        v.0 = std::array::from_fn(|j| x0[j] + 0.5 * (v.0[j] - x0[j]));
                        v.1 = f(&v.0);
                    }
                }
            }
        }
        simplex.iter().map(|v| v.1).fold(f64::INFINITY, f64::min)
    }

    /// The refinement reaches the optimum: from EPnP's pose on the noisy cube (fx ≠ fy,
    /// off-centre principal point), the gradient of F, by finite differences, is zero to
    /// 1e-7 of its size at the true pose (measured over 40 trials: at most 3.2e-8), and F
    /// is no higher than what Nelder–Mead reaches started from the truth, to rounding
    /// (measured: at most 8e-13 px² above it, F being about 16 px²). A wrong Jacobian
    /// still lowers F, and fails both.
    #[test]
    fn refinement_reaches_the_optimum() {
        let k = Intrinsics {
            fx: 610.0,
            fy: 580.0,
            cx: 655.0,
            cy: 498.0,
        };
        let cube = Target::cube(0.1).points3();
        let noise = PixelNoise { sigma: 1.0 };
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let (mut worst_gradient, mut worst_excess) = (0.0f64, f64::NEG_INFINITY);
        for _ in 0..40 {
            let truth = pose_from_vector(&PoseVector::new(
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.05..0.05),
                rng.random_range(0.4..0.8),
                rng.random_range(-PI..PI),
                rng.random_range(-1.5..1.5),
                rng.random_range(-PI..PI),
            ));
            let image: Vec<Point2<f64>> = cube
                .iter()
                .map(|p| noise.apply(k.project(&(truth * p)), &mut rng))
                .collect();
            let start = Epnp::new().estimate(&k, &cube, &image).unwrap().camera_from_target;
            let refined = refine(&k, &cube, &image, start, &LmParams::default());
            assert!(refined.converged, "{refined:?}");
            assert!(refined.cost <= cost(&k, &start, &cube, &image));
            let g = norm(&numeric_gradient(&k, &refined.pose, &cube, &image));
            let g_truth = norm(&numeric_gradient(&k, &truth, &cube, &image));
            worst_gradient = worst_gradient.max(g / g_truth);
            let brute = nelder_mead(|d| cost(&k, &perturb(&truth, d), &cube, &image), 1e-3);
            worst_excess = worst_excess.max(refined.cost - brute);
        }
        println!("gradient at most {worst_gradient:e} of the truth's; F − F(Nelder–Mead) at most {worst_excess:e} px²");
        assert!(worst_gradient < 1e-7, "{worst_gradient:e}");
        assert!(worst_excess <= 1e-11, "{worst_excess:e}");
    }

    /// Noise-free from a perturbed pose: the truth, to rounding.
    #[test]
    fn noise_free_converges_to_the_truth() {
        let k = Camera::default().intrinsics();
        let cube = Target::cube(0.1).points3();
        let truth = pose_from_vector(&PoseVector::new(0.03, -0.02, 0.6, 0.4, -0.3, 1.2));
        let image: Vec<Point2<f64>> = cube.iter().map(|p| k.project(&(truth * p))).collect();
        let start = perturb(&truth, &[0.01, -0.01, 0.02, 0.05, -0.03, 0.04]);
        let r = refine(&k, &cube, &image, start, &LmParams::default());
        let (dt, dr) = pose_distance(&r.pose, &truth);
        assert!(dt < 1e-12 && dr < 1e-12, "{dt} {dr}");
        assert!(r.converged && r.iterations >= 2);
        // zero steps allowed: the start comes back
        let none = refine(
            &k,
            &cube,
            &image,
            start,
            &LmParams {
                max_iterations: 0,
                ..LmParams::default()
            },
        );
        assert_eq!(none.pose, start);
        assert!(!none.converged);
    }

    /// The analytic Jacobian against central finite differences of the projection.
    #[test]
    fn jacobian_matches_finite_differences() {
        let k = Intrinsics {
            fx: 610.0,
            fy: 580.0,
            cx: 655.0,
            cy: 498.0,
        };
        let cube = Target::cube(0.1).points3();
        let pose = pose_from_vector(&PoseVector::new(0.05, -0.03, 0.5, 0.7, -0.4, 2.0));
        // with image points 0 the residuals are the projections; JᵀJ and Jᵀr follow
        // from J, which the finite differences of the projection give directly
        let image = vec![Point2::new(0.0, 0.0); 8];
        let (_, jtj, jtr) = normal_equations(&k, &pose, &cube, &image).unwrap();
        let h = 1e-6;
        let mut fd_jtj = [[0.0; 6]; 6];
        let mut fd_jtr = [0.0; 6];
        for p in &cube {
            let proj = |d: &[f64; 6]| k.project(&(perturb(&pose, d) * p));
            let r = proj(&[0.0; 6]);
            let col: [Point2<f64>; 6] = std::array::from_fn(|i| {
                let mut d = [0.0; 6];
                d[i] = h;
                let a = proj(&d);
                d[i] = -h;
                let b = proj(&d);
                Point2::new((a.x - b.x) / (2.0 * h), (a.y - b.y) / (2.0 * h))
            });
            for a in 0..6 {
                for b in 0..6 {
                    fd_jtj[a][b] += col[a].x * col[b].x + col[a].y * col[b].y;
                }
                fd_jtr[a] += col[a].x * r.x + col[a].y * r.y;
            }
        }
        for a in 0..6 {
            assert!((fd_jtr[a] - jtr[a]).abs() < 1e-6 * jtr[a].abs().max(1.0), "Jᵀr[{a}]");
            for b in 0..6 {
                assert!(
                    (fd_jtj[a][b] - jtj[a][b]).abs() < 1e-6 * jtj[a][b].abs().max(1.0),
                    "JᵀJ[{a}][{b}]"
                );
            }
        }
    }

    /// The wrapper refines IPPE's two poses and ranks them again; its name and errors
    /// are the method's.
    #[test]
    fn refined_wrapper_keeps_names_and_alternatives() {
        let k = Camera::default().intrinsics();
        let square: Vec<Point3<f64>> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|&(u, v)| Point3::new(0.05 * u, 0.05 * v, 0.0))
            .collect();
        let mut params = EstimatorParams::default();
        params.ippe.refine = Refine::Lm;
        let mut est = make_estimator(Method::Ippe, &params, 0.04);
        assert_eq!(est.name(), "ippe");
        let noise = PixelNoise { sigma: 1.0 };
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        for _ in 0..100 {
            let truth = pose_from_vector(&PoseVector::new(0.0, 0.01, 0.7, rng.random_range(-PI..PI), 0.3, -0.2));
            let image: Vec<Point2<f64>> = square
                .iter()
                .map(|p| noise.apply(k.project(&(truth * p)), &mut rng))
                .collect();
            let plain = crate::estimate::Ippe::new().estimate(&k, &square, &image).unwrap();
            let refined = est.estimate(&k, &square, &image).unwrap();
            let alt = refined.alternative.expect("the second pose, refined");
            assert!(refined.reprojection_rms_px.unwrap() <= alt.reprojection_rms_px);
            assert!(refined.reprojection_rms_px.unwrap() <= plain.reprojection_rms_px.unwrap() + 1e-12);
        }
        assert!(matches!(
            est.estimate(&k, &square[..3], &[Point2::new(0.0, 0.0); 3]),
            Err(EstimateError::InsufficientCorrespondences { method: "ippe", .. })
        ));
        let gn = make_estimator(Method::EpnpGn, &EstimatorParams::default(), 0.04);
        assert_eq!(gn.name(), "epnp-gn");
    }

    /// The wrapper keeps the method's name and names it in errors; it never reprojects
    /// worse than the method alone.
    #[test]
    fn refined_wrapper_keeps_names() {
        let k = Camera::default().intrinsics();
        let cube = Target::cube(0.1).points3();
        let mut params = EstimatorParams::default();
        params.posit.refine = Refine::Lm;
        let mut est = make_estimator(Method::Posit, &params, 0.04);
        assert_eq!(est.name(), "posit");
        let noise = PixelNoise { sigma: 1.0 };
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        for _ in 0..100 {
            let truth = pose_from_vector(&PoseVector::new(0.0, 0.01, 0.7, rng.random_range(-PI..PI), 0.3, -0.2));
            let image: Vec<Point2<f64>> = cube
                .iter()
                .map(|p| noise.apply(k.project(&(truth * p)), &mut rng))
                .collect();
            let plain = crate::estimate::Posit::new(Default::default())
                .estimate(&k, &cube, &image)
                .unwrap();
            let refined = est.estimate(&k, &cube, &image).unwrap();
            assert!(refined.reprojection_rms_px.unwrap() <= plain.reprojection_rms_px.unwrap() + 1e-12);
            assert!(refined.iterations > plain.iterations);
        }
        assert!(matches!(
            est.estimate(&k, &cube[..3], &[Point2::new(0.0, 0.0); 3]),
            Err(EstimateError::InsufficientCorrespondences { method: "posit", .. })
        ));
        let mut gn = make_estimator(Method::EpnpGn, &EstimatorParams::default(), 0.04);
        assert_eq!(gn.name(), "epnp-gn");
        assert!(matches!(
            gn.estimate(&k, &cube[..3], &[Point2::new(0.0, 0.0); 3]),
            Err(EstimateError::InsufficientCorrespondences { method: "epnp-gn", .. })
        ));
    }
}
